"""Runs that survive: checkpoints and resume after SIGKILL, diverging realisations."""

import os
import random
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from helpers import make_solver
from shrinkwarp.params import Params
from shrinkwarp.run import checkpoint_path, run_ensemble
from test_run import _datasets

ARGS = ["--radius", "6", "--samples", "2", "--seed", "11", "--rate", "1e-4", "--d-max", "0.3",
        "--chunk-steps", "100", "--snapshot-damages", "0.1,0.2", "--quiet", "--no-plot"]
PARAMS = Params(radius=6.0, samples=2, seed=11, rate=1e-4, d_max=0.3, chunk_steps=100, snapshot_damages=(0.1, 0.2))


def _cli(args, cwd):
    return subprocess.Popen([sys.executable, "-m", "shrinkwarp.cli", "run", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_killed_run_resumes_to_identical_results(tmp_path):
    reference = tmp_path / "reference.h5"
    run_ensemble(PARAMS, reference, progress=False)
    out = tmp_path / "run.h5"
    proc = _cli([*ARGS, "--checkpoint-every", "1", "-o", str(out)], tmp_path)
    ckpt = checkpoint_path(out)
    deadline = time.time() + 120
    while not ckpt.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    time.sleep(random.Random(os.getpid()).uniform(0.0, 0.8))  # a random moment, checkpoint writes included
    assert proc.poll() is None, "the run finished before it could be killed; make it longer"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not out.exists() and ckpt.exists()
    resumed = _cli([*ARGS, "--checkpoint-every", "1", "--resume", "-o", str(out)], tmp_path)
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert not ckpt.exists()
    first, second = _datasets(reference), _datasets(out)
    assert first.keys() == second.keys()
    for key in first:
        np.testing.assert_array_equal(first[key], second[key], err_msg=key)


def test_resume_refuses_other_parameters(tmp_path, capsys):
    from shrinkwarp import cli

    out = tmp_path / "run.h5"
    assert cli.main(["run", *ARGS, "--resume", "-o", str(out)]) == 2
    assert "no checkpoint to resume from" in capsys.readouterr().err
    solver_params = PARAMS.replace(rate=3e-4)
    from shrinkwarp.run import save_checkpoint

    save_checkpoint(checkpoint_path(out), solver_params, make_solver(6.0, samples=2), wall_time=0.0)
    assert cli.main(["run", *ARGS, "--resume", "-o", str(out)]) == 2
    assert "other parameters (rate 0.0003 there, 0.0001 here)" in capsys.readouterr().err
    # a checkpoint of another version of the dynamic solver: refused, named
    with h5py.File(checkpoint_path(out), "a") as f:
        f.attrs["solver_version"] = 99
    assert cli.main(["run", *ARGS, "--rate", "3e-4", "--resume", "-o", str(out)]) == 2
    assert "solver_version 99 there" in capsys.readouterr().err
    # a fresh run would throw the checkpoint away: refused without --resume
    assert cli.main(["run", *ARGS, "-o", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err and checkpoint_path(out).is_file()
    # --resume alone: the checkpoint's parameters (rate 3e-4), not the defaults; a checkpoint
    # at step 0 of those parameters' own lattices
    from shrinkwarp.model import build_model
    from shrinkwarp.run import build_lattices
    from shrinkwarp.solver import Solver

    lattices, seeds, omegas = build_lattices(solver_params)
    solver = Solver(build_model(lattices, solver_params, lattice_seeds=seeds, omega_max=omegas))
    save_checkpoint(checkpoint_path(out), solver_params, solver, wall_time=0.0)
    assert cli.main(["run", "--resume", "--quiet", "--no-plot", "-o", str(out)]) == 0
    assert not checkpoint_path(out).is_file()
    with h5py.File(out) as f:
        assert float(f.attrs["rate"]) == 3e-4 and int(f.attrs["samples"]) == 2


def test_diverging_realisation_stops_alone():
    solver = make_solver(5.0, samples=2, rate=1e-3, d_max=0.2)
    dt = solver.model.sample_dt.numpy()
    dt[0] *= 30  # omega_max dt = 3: far beyond Gear-6's stability limit
    solver.model.sample_dt.assign(dt)
    solver.run(progress=False)
    c = solver.counters()
    assert c["diverged"][0] > 0 and c["diverged"][1] == -1
    assert not c["active"].any() and c["broken"][1] >= 0.2 * solver.model.samples[1].num_beams


def test_divergence_is_reported_and_results_kept(tmp_path):
    messages = []
    out = tmp_path / "div.h5"
    run_ensemble(PARAMS.replace(dt=3.0), out, progress=False, log=messages.append)
    assert len(messages) == 2 and "diverged at step" in messages[0] and "time step" in messages[0]
    with h5py.File(out) as f:
        assert f.attrs["complete"]
        for g in f["realisations"].values():
            assert g.attrs["stop_reason"] == "diverged" and g.attrs["diverged_step"] > 0


def test_stop_run_on_divergence(tmp_path):
    messages = []
    params = PARAMS.replace(dt=3.0, on_divergence="stop-run", samples=1)
    run_ensemble(params, tmp_path / "stop.h5", progress=False, log=messages.append)
    assert messages
    with pytest.raises(ValueError, match="on_divergence"):
        PARAMS.replace(on_divergence="ignore")


def test_resume_accepts_another_device_or_chunk_length(tmp_path):
    """A sweep job retried on another worker may get another GPU; the physics is the same."""
    from shrinkwarp.run import load_checkpoint, save_checkpoint

    path = tmp_path / "x.ckpt"
    save_checkpoint(path, PARAMS.replace(device="cpu", chunk_steps=50), make_solver(6.0, samples=2), wall_time=1.5)
    arrays, wall = load_checkpoint(path, PARAMS.replace(device="cuda:1", chunk_steps=100))
    assert wall == 1.5 and "gear_u" in arrays


def test_preloaded_start_is_recorded_and_survives_a_checkpoint(tmp_path):
    """The steps a static preload skips are counted in final_step but recorded as start_step, so
    that the integrated steps (final_step - start_step) are known; a checkpoint keeps them, and a
    checkpoint of an older version without them loads with start 0."""
    from shrinkwarp.run import apply_preload, load_checkpoint, save_checkpoint

    params = PARAMS.replace(preload=0.9)
    out = tmp_path / "pre.h5"
    run_ensemble(params, out, progress=False)
    from shrinkwarp.model import build_model
    from shrinkwarp.run import build_lattices
    from shrinkwarp.solver import Solver

    def solver_of(p):
        lattices, seeds, omega = build_lattices(p)
        return Solver(build_model(lattices, p, lattice_seeds=seeds, omega_max=omega))

    solver = solver_of(params)
    start = apply_preload(solver)["load_step"]
    assert (start > 0).all()
    with h5py.File(out) as f:
        groups = sorted(f["realisations"].values(), key=lambda g: g.attrs["index"])
        np.testing.assert_array_equal([g.attrs["start_step"] for g in groups], start)
        assert all(g.attrs["final_step"] > g.attrs["start_step"] for g in groups)
    path = tmp_path / "pre.ckpt"
    save_checkpoint(path, params, solver, wall_time=0.0)
    arrays, _ = load_checkpoint(path, params)
    fresh = solver_of(params)
    fresh.load_state(arrays)
    np.testing.assert_array_equal(fresh.state.sample_start_step.numpy(), start)
    del arrays["sample_start_step"]  # as written before the field existed
    fresh.load_state(arrays)
    assert not fresh.state.sample_start_step.numpy().any()
