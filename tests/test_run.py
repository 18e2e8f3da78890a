"""Whole runs: batching does not change a realisation, runs repeat exactly, files are complete."""

import os

import h5py
import numpy as np
import pytest

from shrinkwarp.io import open_run, RunFileError
from shrinkwarp.params import Params
from shrinkwarp.run import run_ensemble

FAST = dict(radius=5.0, rate=1e-3, d_max=0.2, snapshot_damages=(0.05, 0.1), chunk_steps=200)


def _datasets(path):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


def assert_same_datasets(a, b):
    """Two HDF5 files hold the same datasets, bit for bit."""
    first, second = _datasets(a), _datasets(b)
    assert first.keys() == second.keys()
    for key in first:
        np.testing.assert_array_equal(first[key], second[key], err_msg=key)


@pytest.fixture(scope="module")
def batch_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "batch.h5"
    run_ensemble(Params(samples=4, seed=7, **FAST), path, progress=False)
    return path


def test_realisation_alone_equals_realisation_in_batch(batch_file, tmp_path):
    alone = tmp_path / "alone.h5"
    run_ensemble(Params(samples=1, seed=7, first_sample=2, **FAST), alone, progress=False)
    batch, single = _datasets(batch_file), _datasets(alone)
    group = "realisations/00002/"
    keys = [k for k in single if k.startswith(group)]
    assert len(keys) > 20
    assert len(single[group + "breaks/beam"]) > 0
    for key in keys:
        np.testing.assert_array_equal(batch[key], single[key], err_msg=key)


def test_same_seed_same_file_contents(batch_file, tmp_path):
    again = tmp_path / "again.h5"
    run_ensemble(Params(samples=4, seed=7, **FAST), again, progress=False)
    assert_same_datasets(batch_file, again)
    with h5py.File(batch_file) as f, h5py.File(again) as g:
        assert f.attrs["params_json"] == g.attrs["params_json"]


def test_file_layout_and_break_log(batch_file):
    with open_run(batch_file) as f:
        assert f.attrs["complete"] and f.attrs["mode"] == "simulation"
        assert f.attrs["radius"] == 5.0 and f.attrs["samples"] == 4 and f.attrs["dt"] == "auto"
        assert len(f["realisations"]) == 4
        for name in f["realisations"]:
            g = f["realisations"][name]
            nb = g.attrs["num_beams"]
            breaks = g["breaks"]
            step, value, beam = breaks["step"][()], breaks["value"][()], breaks["beam"][()]
            assert len(beam) == len(np.unique(beam)) >= np.ceil(0.2 * nb)
            assert g.attrs["final_damage"] == pytest.approx(len(beam) / nb)
            assert g.attrs["stop_reason"] == "d_max"
            # break order: step ascending, then criterion value descending
            same = step[1:] == step[:-1]
            assert np.all(np.diff(step) >= 0) and np.all(value[1:][same] <= value[:-1][same])
            assert np.all(value >= 1.0)
            assert np.allclose(breaks["time"][()], step * g.attrs["dt"])
            assert np.all(np.isin(breaks["mode"][()], (1, 2)))
            assert np.all(np.diff(breaks["strain"][()]) >= 0)
            # snapshots: taken at the first step at which the damage reached the requested value
            snaps = g["snapshots"]
            for s, d in enumerate(snaps["damage"][()]):
                t = snaps["step"][s]
                intact = snaps["intact"][s]
                assert t in step and np.sum(step <= t) == nb - intact.sum()
                assert (nb - intact.sum()) / nb >= d > np.sum(step < t) / nb
                assert np.abs(snaps["displacement"][s]).max() > 0
            assert np.array_equal(g["final/intact"][()], ~np.isin(np.arange(nb), beam))


def test_open_run_rejects_foreign_and_unfinished_files(tmp_path):
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = 1
    with pytest.raises(RunFileError, match="not a shrinkwarp run"):
        open_run(foreign)
    unfinished = tmp_path / "unfinished.h5"
    with h5py.File(unfinished, "w") as f:
        f.attrs["format"] = "shrinkwarp.run"
        f.attrs["complete"] = False
    with pytest.raises(RunFileError, match="did not finish"):
        open_run(unfinished)
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 10)
    with pytest.raises(RunFileError, match="not an HDF5 file"):
        open_run(truncated)


def test_crash_during_write_leaves_no_finished_looking_file(tmp_path, monkeypatch):
    import shrinkwarp.io as io

    def explode(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(io.json, "dumps", explode)
    out = tmp_path / "crash.h5"
    with pytest.raises(RuntimeError):
        run_ensemble(Params(samples=1, **FAST), out, progress=False)
    assert not out.exists() and not list(tmp_path.glob("crash.h5*.tmp"))


def test_hold_protocol_pauses_loading_during_avalanches(tmp_path):
    """hold_steps = n: no loading step while a beam broke within the last n steps (MODEL.md 5)."""
    from helpers import make_solver

    held = make_solver(5.0, rate=1e-3, d_max=0.3, hold_steps=50)
    steady = make_solver(5.0, rate=1e-3, d_max=0.3)
    for solver in (held, steady):
        solver.run(progress=False)
    ch, cs = held.counters(), steady.counters()
    assert ch["broken"][0] >= 0.3 * held.model.samples[0].num_beams
    assert cs["load_step"][0] == cs["step"][0]  # constant rate: every step loads
    assert ch["load_step"][0] < ch["step"][0] - 50  # held at least once, for 50 steps
    # strain at each break comes from the loading steps, so it never decreases
    strain = held.state.beam_break_strain.numpy()
    step = held.state.beam_break_step.numpy()
    order = np.argsort(step[step >= 0], kind="stable")
    assert np.all(np.diff(strain[step >= 0][order]) >= 0)


def test_hold_protocol_holds_exactly_hold_steps_states():
    """A break in state S keeps the shrinkage of S for the next n = hold_steps states; S + n + 1 loads."""
    from helpers import make_solver

    n = 5
    solver = make_solver(5.0, rate=1e-3, d_max=0.3, hold_steps=n)
    loads, lasts = [], []
    while solver.counters()["active"][0] and len(loads) < 20000:
        solver.step()
        c = solver.counters()
        loads.append(int(c["load_step"][0]))
        lasts.append(int(solver.state.sample_last_break.numpy()[0]))
    loads, lasts = np.array(loads), np.array(lasts)  # entry t: state t + 1
    steps = solver.state.beam_break_step.numpy()
    break_states = np.unique(steps[steps > 0])
    checked = 0
    for s in break_states:
        later = break_states[(break_states > s) & (break_states <= s + n + 1)]
        if later.size or s + n + 1 > len(loads):
            continue  # another break inside the window, or the run ended
        load_s = loads[s - 1]
        assert np.all(loads[s : s + n] == load_s), (s, loads[s - 1 : s + n + 1])  # states S+1 .. S+n
        assert loads[s + n] == load_s + 1  # state S + n + 1
        checked += 1
    assert checked >= 3


@pytest.mark.parametrize("limit", ["d_max", "eps_max"])
def test_final_state_is_checked(limit):
    """A realisation stops at the first checked state that reached d_max or eps_max: applying the
    rule to its final state again breaks nothing, and at d_max the final step is that of the last break."""
    from helpers import make_solver

    extra = {"d_max": 0.3} if limit == "d_max" else {"d_max": 0.95, "eps_max": 0.02}
    solver = make_solver(5.0, rate=1e-3, **extra)
    solver.run(progress=False)
    c = solver.counters()
    info = solver.model.samples[0]
    if limit == "d_max":
        assert c["broken"][0] >= info.max_broken
        assert c["step"][0] == solver.state.beam_break_step.numpy().max()
    else:
        assert c["load_step"][0] == info.max_load_step and c["broken"][0] > 0
    before = solver.state.beam_break_step.numpy().copy()
    solver.check_breaking()
    np.testing.assert_array_equal(solver.state.beam_break_step.numpy(), before)


def test_stop_progress_counts_each_realisation_to_its_own_stop(capsys, monkeypatch):
    """The bar's fraction: per realisation the nearer of d_max and eps_max, a stopped one done;
    over a run it never falls and ends at 1 (two realisations stopping at different steps)."""
    import functools

    import tqdm.auto
    from helpers import make_solver

    # the bar redraws at every chunk, not after tqdm's 0.1 s (this run can be shorter than that)
    monkeypatch.setattr(tqdm.auto, "tqdm", functools.partial(tqdm.auto.tqdm, mininterval=0))

    from shrinkwarp.solver import stop_progress

    counters = {"broken": np.array([50, 10, 3, 0]), "load_step": np.array([10, 30, 5, 0]),
                "active": np.array([True, True, False, True])}
    # 50/40 of the beams at d_max -> done; 30/100 of the loading beats 10/40; stopped; not started
    assert stop_progress(counters, np.array([40, 40, 40, 40]), np.array([100] * 4)) == pytest.approx((1 + 0.3 + 1 + 0) / 4)

    solver = make_solver(5.0, samples=2, rate=1e-3, d_max=0.3, chunk_steps=100)
    info = solver.model.samples
    seen = []
    solver.run(progress=True, on_chunk=lambda c: seen.append(
        stop_progress(c, np.array([s.max_broken for s in info]), np.array([s.max_load_step for s in info]))))
    assert len(seen) > 3 and np.all(np.diff(seen) >= 0) and 0 < seen[0] < 1 and seen[-1] == 1.0
    err = capsys.readouterr().err  # the bar: a percentage, then the step and strain beside it
    assert "%|" in err and "step=" in err and "strain=" in err


def test_temporary_files_are_per_writer_and_a_dead_writers_are_removed(tmp_path):
    """Two processes writing one output (overlapping sweeps) each write their own temporary file;
    the leftover of a writer that died on this host goes, a live one's and another host's stay."""
    import socket
    import subprocess
    import sys

    from shrinkwarp.io import temporary_path

    out = tmp_path / "run.h5"
    host = socket.gethostname()
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = tmp_path / f"run.h5.{host}-{int(gone.stdout)}.tmp"
    alive = tmp_path / f"run.h5.{host}-{os.getppid()}.tmp"
    elsewhere = tmp_path / "run.h5.otherhost-1.tmp"
    for f in (dead, alive, elsewhere):
        f.write_bytes(b"partial")
    mine = temporary_path(out)
    assert mine.name == f"run.h5.{host}-{os.getpid()}.tmp"
    assert not dead.exists() and alive.exists() and elsewhere.exists()


def test_finished_files_are_synced_before_and_after_the_rename(tmp_path, monkeypatch):
    """The temporary file reaches the disk before it takes the final name, and the directory
    after: a machine crash leaves the whole file or none under the name, not an empty one."""
    import stat

    import shrinkwarp.io as io

    synced = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(io.os, "fsync", lambda fd: (synced.append(("fsync", stat.S_ISDIR(os.fstat(fd).st_mode))),
                                                    real_fsync(fd))[1])
    monkeypatch.setattr(io.os, "replace", lambda a, b: (synced.append(("replace", None)), real_replace(a, b))[1])
    with io.atomic_h5(tmp_path / "f.h5", "test", 1) as f:
        f.attrs["x"] = 1
    assert synced == [("fsync", False), ("replace", None), ("fsync", True)]


def test_a_log_line_after_a_writers_cut_line_is_whole(tmp_path):
    """append_line (validate.py's summary.jsonl, appended to by studies sharing a folder): a last
    line left unfinished by a killed writer stays one bad line; the next record starts on its own."""
    import json

    from shrinkwarp.io import append_line

    log = tmp_path / "summary.jsonl"
    append_line(log, json.dumps({"case": "a"}))
    with open(log, "a") as f:
        f.write('{"case": "b", "par')  # killed mid-line
    append_line(log, json.dumps({"case": "c"}) + "\n")  # a trailing line break is not doubled
    lines = log.read_text().split("\n")
    assert lines == ['{"case": "a"}', '{"case": "b", "par', '{"case": "c"}', ""]


def test_a_file_from_before_a_parameter_existed_means_its_old_behaviour():
    """Params fields added later (ADDED_FIELDS: contact_outlines, absent = the rest outlines
    every earlier run used): a stored to_dict() without them compares and resumes as that value,
    whatever the default; one that names another value differs."""
    import json

    from shrinkwarp.params import ADDED_FIELDS, saved_params

    old = {k: v for k, v in json.loads(json.dumps(Params().to_dict())).items() if k not in ADDED_FIELDS}
    assert Params(contact_outlines="rest").differences(old) == {}
    # the default changed to shrunk outlines: an old file is not a run of the new default
    assert Params().differences(old) == {"contact_outlines": ("rest", "shrunk")}
    assert Params(**saved_params(old)).contact_outlines == "rest"
    assert Params(contact_outlines="rest").differences({**old, "contact_outlines": "shrunk"}) != {}
