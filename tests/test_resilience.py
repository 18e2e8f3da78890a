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

from helpers import StopAtChunk, make_solver
from shrinkwarp.params import Params
from shrinkwarp.run import checkpoint_path, run_ensemble
from test_run import assert_same_datasets

ARGS = ["--radius", "6", "--samples", "2", "--seed", "11", "--rate", "1e-4", "--d-max", "0.3",
        "--chunk-steps", "100", "--snapshot-damages", "0.1,0.2", "--quiet", "--no-plot"]
PARAMS = Params(radius=6.0, samples=2, seed=11, rate=1e-4, d_max=0.3, chunk_steps=100, snapshot_damages=(0.1, 0.2))


def _cli(args, cwd):
    return subprocess.Popen([sys.executable, "-m", "shrinkwarp.cli", "run", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _cli_past_its_first_checkpoint(out, cwd):
    """`shrinkwarp run` writing ``out`` with a checkpoint every chunk, once its first is written."""
    proc = _cli([*ARGS, "--checkpoint-every", "1", "-o", str(out)], cwd)
    deadline = time.time() + 120
    while not checkpoint_path(out).exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    return proc


def test_killed_run_resumes_to_identical_results(tmp_path):
    reference = tmp_path / "reference.h5"
    run_ensemble(PARAMS, reference, progress=False)
    out = tmp_path / "run.h5"
    proc = _cli_past_its_first_checkpoint(out, tmp_path)
    ckpt = checkpoint_path(out)
    time.sleep(random.Random(os.getpid()).uniform(0.0, 0.8))  # a random moment, checkpoint writes included
    assert proc.poll() is None, "the run finished before it could be killed; make it longer"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not out.exists() and ckpt.exists()
    resumed = _cli([*ARGS, "--checkpoint-every", "1", "--resume", "-o", str(out)], tmp_path)
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert not ckpt.exists()
    assert_same_datasets(reference, out)


def test_a_stop_request_saves_a_checkpoint_at_a_chunk_end_and_resumes_identically(tmp_path):
    """``stop``: asked at every chunk end; once True, the state goes to OUTPUT.ckpt (without any
    checkpoint option), RunStopped is raised and no run file written; resuming gives the results
    of a run never stopped, and the whole run's cell-steps in its summary (this call's are fewer)."""
    from shrinkwarp.run import RunStopped

    reference = tmp_path / "reference.h5"
    whole = run_ensemble(PARAMS, reference, progress=False)
    assert whole.cell_steps == pytest.approx(whole.cell_steps_per_second * whole.solve_time, rel=1e-9)
    out = tmp_path / "run.h5"
    request = StopAtChunk(3)
    with pytest.raises(RunStopped, match="stopped by SIGTERM") as stopped:
        run_ensemble(PARAMS, out, progress=False, stop=request)
    assert request.asked == 3 and stopped.value.checkpoint == checkpoint_path(out) and stopped.value.reason == "SIGTERM"
    assert not out.exists() and checkpoint_path(out).exists()
    resumed = run_ensemble(PARAMS, out, progress=False, resume=True)
    assert not checkpoint_path(out).exists()
    assert_same_datasets(reference, out)
    assert resumed.cell_steps == whole.cell_steps
    with h5py.File(reference) as f:  # this call's: all but the first three chunks of both realisations
        before = 3 * PARAMS.chunk_steps * sum(int(g.attrs["num_cells"]) for g in f["realisations"].values())
    assert resumed.cell_steps_per_second * resumed.solve_time == pytest.approx(whole.cell_steps - before, rel=1e-9)


def test_a_stop_in_the_chunk_of_a_stop_run_divergence_ends_the_run_as_without(tmp_path, monkeypatch):
    """on_divergence "stop-run" ends the run at the chunk of the divergence; a stop request in that
    chunk must not turn this into a checkpoint (whose resume would run on past the divergence,
    which it already reported): the run file is that of a run without the request."""
    import shrinkwarp.model as model
    from shrinkwarp.run import StopRequest

    build = model.build_model

    def first_too_fast(*args, **kwargs):  # realisation 0 diverges within a few steps, 1 runs on
        m = build(*args, **kwargs)
        dt = m.sample_dt.numpy()
        dt[0] *= 30
        m.sample_dt.assign(dt)
        return m

    monkeypatch.setattr(model, "build_model", first_too_fast)
    params = PARAMS.replace(on_divergence="stop-run")
    reference = tmp_path / "reference.h5"
    run_ensemble(params, reference, progress=False, log=lambda message: None)
    request = StopRequest()

    def log(message):  # a signal arriving in the chunk of the divergence
        request.reason = "SIGTERM"

    out = tmp_path / "run.h5"
    run_ensemble(params, out, progress=False, log=log, stop=request)
    assert request() and out.exists() and not checkpoint_path(out).exists()
    assert_same_datasets(reference, out)


def test_sigterm_stops_a_run_with_a_checkpoint_that_resumes(tmp_path):
    """`shrinkwarp run` under SIGTERM (what `timeout` sends): it stops at the end of its chunk,
    saves its state, exits 143 saying how to go on, and --resume finishes it as if never stopped
    (without the handler SIGTERM would kill it: return code -15 and no message)."""
    reference = tmp_path / "reference.h5"
    run_ensemble(PARAMS, reference, progress=False)
    out = tmp_path / "run.h5"
    proc = _cli_past_its_first_checkpoint(out, tmp_path)  # the first chunk is done: the handler is in place
    ckpt = checkpoint_path(out)
    assert proc.poll() is None, "the run finished before it could be stopped; make it longer"
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "stopped by SIGTERM" in err and "--resume" in err
    assert not out.exists() and ckpt.exists()
    resumed = _cli([*ARGS, "--checkpoint-every", "1", "--resume", "-o", str(out)], tmp_path)
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert_same_datasets(reference, out)


def test_stop_on_signals_asks_once_then_acts_and_restores_the_handlers():
    from shrinkwarp.run import stop_on_signals

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with stop_on_signals() as request:
        assert not request() and request.reason is None
        signal.raise_signal(signal.SIGINT)
        assert request() and request.reason == "SIGINT"
        with pytest.raises(KeyboardInterrupt):  # the second one acts at once
            signal.raise_signal(signal.SIGINT)
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    # GNU timeout sends SIGTERM to the process and then to its group: the echo is the same request
    with stop_on_signals() as request:
        signal.raise_signal(signal.SIGTERM)
        signal.raise_signal(signal.SIGTERM)
        assert request.reason == "SIGTERM"  # and this process is still alive
    assert signal.getsignal(signal.SIGTERM) == before[1]


def test_checkpoints_by_the_clock(tmp_path, monkeypatch):
    """checkpoint_seconds: a checkpoint at the end of every chunk when the interval is tiny, none
    in a run shorter than the interval; either way the results are those of a run without."""
    import shrinkwarp.run as run_module

    reference = tmp_path / "reference.h5"
    run_ensemble(PARAMS, reference, progress=False)
    written = []
    save = run_module.save_checkpoint
    monkeypatch.setattr(run_module, "save_checkpoint", lambda *a, **k: written.append(save(*a, **k)))
    for seconds, expect_many in ((1e-9, True), (1e9, False)):
        written.clear()
        out = tmp_path / f"run_{seconds:g}.h5"
        run_ensemble(PARAMS, out, progress=False, checkpoint_seconds=seconds)
        steps = max(g.attrs["final_step"] for g in h5py.File(out)["realisations"].values())
        chunks = -(-steps // PARAMS.chunk_steps)
        # every chunk while a realisation is active: all but the last (after which none is)
        assert len(written) == (chunks - 1 if expect_many else 0) and not checkpoint_path(out).exists()
        assert_same_datasets(reference, out)
    # by a clock that advances 1 s a chunk: with 2.5 s, one checkpoint every third chunk, each
    # interval counted from the last checkpoint
    from types import SimpleNamespace

    from shrinkwarp.solver import Solver

    clock = [0.0]
    monkeypatch.setattr(run_module, "time", SimpleNamespace(perf_counter=lambda: clock[0]))
    simulate = Solver.simulate

    def timed(self, *args, **kwargs):
        clock[0] += 1.0
        return simulate(self, *args, **kwargs)

    monkeypatch.setattr(Solver, "simulate", timed)
    written.clear()
    run_ensemble(PARAMS, tmp_path / "clock.h5", progress=False, checkpoint_seconds=2.5)
    assert len(written) == (chunks - 1) // 3 >= 2
    with pytest.raises(ValueError, match="not both"):
        run_ensemble(PARAMS, tmp_path / "x.h5", progress=False, checkpoint_every=1, checkpoint_seconds=1.0)
    with pytest.raises(ValueError, match=">= 0"):
        run_ensemble(PARAMS, tmp_path / "x.h5", progress=False, checkpoint_seconds=-1.0)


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
    assert "): cell " in messages[0] and "beams intact" in messages[0]
    with h5py.File(out) as f:
        assert f.attrs["complete"]
        for g in f["realisations"].values():
            assert g.attrs["stop_reason"] == "diverged" and g.attrs["diverged_step"] > 0
            # which test of the guard failed, and where: dt 3 blows the state up within a step or two
            cause = str(g.attrs["diverged_cause"])
            assert ("not finite" in cause or "in one step" in cause) and 0 <= g.attrs["diverged_cell"] < g.attrs["num_cells"]
            assert cause.startswith(f"cell {g.attrs['diverged_cell']}:") and "beams intact" in cause


def test_divergence_cause_names_the_failed_tests():
    from shrinkwarp.kernels.step import STEP_LIMIT

    from shrinkwarp.run import divergence_cause

    n = 5
    u, phi, du, dphi = np.zeros((n, 2)), np.zeros(n), np.zeros((n, 2)), np.zeros(n)
    assert divergence_cause(u, phi, du, dphi, 3.0)[:2] == (-1, [])
    cases = [
        ("u", 2, (0.0, 3.5), "displacement", "displacement 3.5, beyond the guard's 3"),
        ("du", 1, (2 * STEP_LIMIT, 0.0), "move in one step", "move in one step 0.2, beyond the guard's 0.1"),
        ("dphi", 3, 3 * STEP_LIMIT, "turn in one step", "turn in one step 0.3 rad"),
        ("phi", 0, np.nan, "not finite", "a value not finite"),
    ]
    for name, cell, value, test, text in cases:
        arrays = {"u": u.copy(), "phi": phi.copy(), "du": du.copy(), "dphi": dphi.copy()}
        arrays[name][cell] = value
        found, failed, cause = divergence_cause(arrays["u"], arrays["phi"], arrays["du"], arrays["dphi"], 3.0)
        assert found == cell and failed == [test] and cause.startswith(f"cell {cell}: ") and text in cause, cause
    # no bound on a rotation itself (a loose cell may turn any amount)
    phi[4] = 7.0
    assert divergence_cause(u, phi, du, dphi, 3.0)[:2] == (-1, [])
    # a blow-up: one cell beyond an absolute and a per-step limit is named with both, and the
    # per-step test comes first; another cell beyond the displacement limit is in the list of tests
    u[2], dphi[2] = (4.0, 0.0), 1.0
    u[4] = (0.0, 3.2)
    found, failed, cause = divergence_cause(u, phi, du, dphi, 3.0)
    assert found == 2 and failed == ["turn in one step", "displacement"]
    assert "turn in one step 1 rad" in cause and "displacement 4," in cause
    # a value not finite comes before everything else
    u[1] = (np.inf, 0.0)
    assert divergence_cause(u, phi, du, dphi, 3.0)[:2] == (1, ["not finite", "turn in one step", "displacement"])
    # compared in the state's precision: float32(0.1), above 0.1 in float64, passes the guard's 0.1
    zeros32 = np.zeros(n, np.float32)
    du32 = np.zeros((n, 2), np.float32)
    du32[0] = (STEP_LIMIT, 0.0)
    assert float(du32[0, 0]) > STEP_LIMIT
    assert divergence_cause(np.zeros((n, 2), np.float32), zeros32, du32, zeros32, 3.0)[0] == -1


def test_divergence_message_blames_the_time_step_only_for_an_instability():
    from types import SimpleNamespace

    from shrinkwarp.run import divergence_message

    info = SimpleNamespace(index=7, dt=0.01, omega_max=10.0)
    for failed, dt_blamed in ((["not finite"], True), (["turn in one step", "displacement"], True),
                              (["displacement"], False)):
        text = divergence_message(info, 120, 3, failed, "cell 3: ...")
        assert text.startswith("realisation 7 diverged at step 120 (t = 1.2): cell 3: ...; ")
        assert ("time step" in text) == dt_blamed and ("substrate spring" in text) != dt_blamed, text
    assert "no cell is beyond the guard" in divergence_message(info, 120, -1, [], "no cell")


def test_a_loose_cell_may_turn_past_a_radian_a_fast_turn_is_named_with_its_cell():
    """Through the kernel: a cell of the second realisation (local index != global) turned by
    1.2 rad at rest is no divergence (a loose cell has nothing holding its orientation); a cell
    turning by 0.2 rad per step is, and the cause names the turn, the cell and its beams, all
    intact (breaking is off, or a turn of that size would break every one of them in that step)."""
    from helpers import set_state

    from shrinkwarp.run import diverged_realisation

    solver = make_solver(5.0, samples=2, rate=1e-4, d_max=0.2, breaking=False)
    n0, n1 = (s.num_cells for s in solver.model.samples)
    cell = n1 // 2
    phi = np.zeros(solver.model.num_cells)
    phi[n0 + cell] = 1.2
    solver.state.beam_break_step.assign(np.zeros(solver.model.num_beams, dtype=np.int32))  # every beam broken
    set_state(solver, np.zeros((solver.model.num_cells, 2)), phi)
    solver.run(progress=False, max_chunks=1)
    assert (solver.counters()["diverged"] == -1).all()

    solver = make_solver(5.0, samples=2, rate=1e-4, d_max=0.2, breaking=False)
    dt = solver.model.samples[1].dt
    omega = np.zeros(solver.model.num_cells)
    omega[n0 + cell] = 0.2 / dt
    set_state(solver, np.zeros((solver.model.num_cells, 2)), np.zeros(solver.model.num_cells), omega=omega,
              velocity=np.zeros((solver.model.num_cells, 2)))
    solver.run(progress=False, max_chunks=1)
    c = solver.counters()
    assert c["diverged"][1] == 1 and c["diverged"][0] == -1
    found, failed, cause = diverged_realisation(solver.model, solver, 1)
    beams = int((solver.model.lattices[1].beam_cells == cell).any(axis=1).sum())
    assert found == cell and failed == ["turn in one step"] and beams >= 3
    assert cause.startswith(f"cell {cell}: turn in one step 0.") and f"({beams} of its {beams} beams intact)" in cause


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
    that the integrated steps (final_step - start_step) are known, and the run's cell-steps are
    those integrated; a checkpoint keeps them, and a checkpoint of an older version without them
    loads with start 0."""
    from shrinkwarp.run import apply_preload, load_checkpoint, save_checkpoint

    params = PARAMS.replace(preload=0.9)
    out = tmp_path / "pre.h5"
    summary = run_ensemble(params, out, progress=False)
    assert summary.cell_steps == pytest.approx(summary.cell_steps_per_second * summary.solve_time, rel=1e-9)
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
