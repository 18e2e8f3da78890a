"""CUDA only: graph replay equals eager launches, GPU runs repeat bit for bit, and a GPU run
stopped at a chunk end and resumed gives the results of one never stopped."""

import numpy as np
import pytest

from helpers import StopAtChunk, make_solver
from shrinkwarp.params import Params
from shrinkwarp.run import RunStopped, checkpoint_path, run_ensemble
from test_run import FAST, _datasets, assert_same_datasets


def _state_arrays(solver):
    s = solver.state
    return [a.numpy() for a in (s.gear_u, s.gear_phi, s.beam_break_step, s.beam_break_value, s.sample_broken)]


def test_graph_replay_equals_eager(cuda_device):
    kwargs = dict(radius=6.0, samples=3, device=cuda_device, rate=1e-3, d_max=0.3)
    graph, eager = make_solver(**kwargs), make_solver(**kwargs)
    for _ in range(4):
        graph.simulate(250, use_graph=True)
        eager.simulate(250, use_graph=False)
    assert graph.counters()["broken"].sum() > 0
    for a, b in zip(_state_arrays(graph), _state_arrays(eager)):
        np.testing.assert_array_equal(a, b)


def test_gpu_runs_repeat_bit_for_bit(cuda_device, tmp_path):
    paths = [tmp_path / "a.h5", tmp_path / "b.h5"]
    for p in paths:
        run_ensemble(Params(samples=4, seed=3, device=cuda_device, **FAST), p, progress=False)
    first, second = _datasets(paths[0]), _datasets(paths[1])
    assert len(first["realisations/00000/breaks/beam"]) > 0
    for key in first:
        np.testing.assert_array_equal(first[key], second[key], err_msg=key)


def test_a_gpu_run_stopped_and_resumed_equals_one_never_stopped(cuda_device, tmp_path):
    """What a campaign slice cut by its time limit relies on (SIGTERM -> stop at the chunk's end
    -> checkpoint -> resume in the next call): the resumed run's CUDA graphs, rebuilt from the
    checkpoint, carry on to the same bits."""
    params = Params(samples=3, seed=5, device=cuda_device, **FAST)
    reference, out = tmp_path / "reference.h5", tmp_path / "run.h5"
    run_ensemble(params, reference, progress=False)
    request = StopAtChunk(5)
    with pytest.raises(RunStopped):
        run_ensemble(params, out, progress=False, stop=request)
    assert request.asked == 5 and checkpoint_path(out).exists() and not out.exists()
    run_ensemble(params, out, progress=False, resume=True)
    assert_same_datasets(reference, out)
