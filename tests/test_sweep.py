"""Sweeps on a 2-worker dask LocalCluster: completion, a worker killed mid-job, reruns that do no work."""

import contextlib
import json
import os
import signal
import socket
import threading
import time
import warnings

import h5py
import numpy as np
import pytest

from shrinkwarp.params import DYNAMIC_SOLVER_VERSION, ParameterError, Params
from shrinkwarp.io import RunFileError
from shrinkwarp.run import checkpoint_path, load_checkpoint, run_ensemble
from shrinkwarp.sweep import expand_jobs, load_campaign, local_cluster, run_sweep
from test_run import _datasets

distributed = pytest.importorskip("distributed")

CAMPAIGN = """
[campaign]
name = "t"
output_dir = "out"
samples = 4
samples_per_job = 2
checkpoint_every = 1

[base]
rate = 1e-4
d_max = 0.25
chunk_steps = 50
snapshot_damages = [0.1]

[grid]
radius = [5, 6]
"""


@pytest.fixture
def campaign(tmp_path):
    path = tmp_path / "campaign.toml"
    path.write_text(CAMPAIGN)
    return path


def test_expand_jobs(campaign):
    jobs = expand_jobs(load_campaign(campaign), root=campaign.parent)
    assert [j.name for j in jobs] == ["t_radius5_s00000", "t_radius5_s00002", "t_radius6_s00000", "t_radius6_s00002"]
    assert [(j.params.radius, j.params.first_sample, j.params.samples) for j in jobs] == [
        (5, 0, 2), (5, 2, 2), (6, 0, 2), (6, 2, 2)]
    assert all(j.path.parent == campaign.parent / "out" for j in jobs)


def test_checkpoint_seconds_instead_of_chunks(tmp_path, campaign):
    """[campaign] checkpoint_seconds: each job checkpoints by the clock (checkpoint_every 0); with
    checkpoint_every beside it, or not a number >= 0, the file is refused, naming the key."""
    path = tmp_path / "by_clock.toml"
    path.write_text(CAMPAIGN.replace("checkpoint_every = 1", "checkpoint_seconds = 30"))
    jobs = expand_jobs(load_campaign(path), root=tmp_path)
    assert {(j.checkpoint_every, j.checkpoint_seconds) for j in jobs} == {(0, 30.0)}
    assert {j.checkpoint_seconds for j in expand_jobs(load_campaign(campaign), root=tmp_path)} == {0.0}
    path.write_text(CAMPAIGN.replace("checkpoint_every = 1", "checkpoint_every = 0\ncheckpoint_seconds = 30"))
    assert {(j.checkpoint_every, j.checkpoint_seconds) for j in expand_jobs(load_campaign(path), root=tmp_path)} == {
        (0, 30.0)}  # as the command line takes --checkpoint-every 0 beside --checkpoint-seconds
    for text, why in (("checkpoint_every = 1\ncheckpoint_seconds = 30", "no checkpoint_every beside it"),
                      ("checkpoint_seconds = -1", "a number >= 0"), ("checkpoint_seconds = true", "a number >= 0"),
                      ("checkpoint_seconds = 'x'", "a number >= 0")):
        path.write_text(CAMPAIGN.replace("checkpoint_every = 1", text))
        with pytest.raises(ParameterError, match=why) as info:
            expand_jobs(load_campaign(path), root=tmp_path)
        assert "checkpoint_seconds" in str(info.value)


def test_job_names_keep_every_digit_of_a_grid_value(tmp_path):
    """%g kept 6 digits: seeds 20240101 and 20240102 were both seed2.02401e+07, one file, and
    the second job skipped as done; short values keep their short names."""
    path = tmp_path / "c.toml"
    path.write_text("[campaign]\nname = 'c'\nsamples = 1\n[grid]\nseed = [20240101, 20240102]\nadhesion = [0.08, 1e-3, 5.0]\n")
    names = [j.name for j in expand_jobs(load_campaign(path), root=tmp_path)]
    assert len(set(names)) == 6
    assert "c_adhesion0.08_seed20240101_s00000" in names and "c_adhesion0.001_seed20240102_s00000" in names
    assert "c_adhesion5_seed20240101_s00000" in names


@pytest.mark.parametrize("text, name", [
    ("[grid]\nradius = 5\n", "grid.radius"),
    ("[grid]\nfrobnicate = [1]\n", "grid"),
    ("[base]\nsamples = 3\n", "base"),
    ("[campaign]\nsamples = 0\n", "campaign.samples"),
    ("[extra]\n", "campaign"),
    ("[grid]\nradius = [5]\n[[override]]\nset = {d_max = 0.8}\n", "override[0]"),
    ("[grid]\nradius = [5]\n[[override]]\nwhere = {radius = 5}\n", "override[0]"),
    ("[grid]\nradius = [5]\n[[override]]\nwhere = {radius = 7}\nset = {d_max = 0.8}\n", "override[0].where.radius"),
    ("[grid]\nradius = [5]\n[[override]]\nwhere = {radius = [5, 7]}\nset = {d_max = 0.8}\n", "override[0].where.radius"),
    ("[grid]\nradius = [5]\n[[override]]\nwhere = {radius = '5'}\nset = {d_max = 0.8}\n", "override[0].where.radius"),
    ("[grid]\nradius = [5]\n[[override]]\nwhere = {radius = 5}\nset = {d_max = 1.5}\n", "override[0].set.d_max"),
    ("[grid]\nradius = [5]\n[[override]]\nwhere = {radius = 5}\nset = {first-sample = 2}\n", "override[0].set"),
    ("[grid]\nradius = [5]\n[[override]]\nwhere = {adhesion = 1.0}\nset = {d_max = 0.8}\n", "override[0].where"),
    ("[grid]\nradius = [5]\n[[override]]\nwhere = {radius = 5}\nset = {radius = 6}\n", "override[0].set"),
    ("[grid]\nradius = [5]\n[[override]]\nwhere = {radius = 5}\nset = {frobnicate = 1}\n", "override[0].set"),
    ("[grid]\nradius = [5]\n[[override]]\nwhere = {radius = 5}\nstrain_estimate = 2\n", "override[0].strain_estimate"),
    ("[grid]\nradius = [5, 5.0]\n", "grid"),  # one value twice: two jobs, one file
])
def test_bad_campaigns(tmp_path, text, name):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ParameterError) as info:
        expand_jobs(load_campaign(path), root=tmp_path)
    assert info.value.name == name


def test_sweep_survives_a_killed_worker_and_reruns_do_nothing(campaign):
    jobs = expand_jobs(load_campaign(campaign), root=campaign.parent)
    cluster = local_cluster(2)
    client = distributed.Client(cluster)
    killed = []

    def kill_a_busy_worker():
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            busy = [w for w, tasks in client.processing().items() if tasks]
            if busy and any(checkpoint_path(j.path).exists() for j in jobs):
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            time.sleep(0.05)

    killer = threading.Thread(target=kill_a_busy_worker)
    killer.start()
    try:
        records = run_sweep(jobs, scheduler=cluster.scheduler_address, progress=False)
    finally:
        killer.join()
        client.close()
        cluster.close()
    assert killed, "no worker was killed mid-job"
    assert sorted(r["status"] for r in records) in (["ran"] * 3 + ["resumed"], ["ran"] * 4)
    for job in jobs:
        assert job.path.exists() and not checkpoint_path(job.path).exists()
        reference = job.path.with_name("reference.h5")
        run_ensemble(job.params, reference, progress=False)
        first, second = _datasets(reference), _datasets(job.path)
        assert first.keys() == second.keys()
        for key in first:
            np.testing.assert_array_equal(first[key], second[key], err_msg=f"{job.name}: {key}")
        reference.unlink()
    again = run_sweep(jobs, progress=False)
    assert [r["status"] for r in again] == ["skipped"] * 4


def _report_spawn(queue):
    from shrinkwarp.run import can_spawn_processes

    queue.put(can_spawn_processes())


def test_no_process_pool_inside_daemonic_workers():
    """Dask workers are daemonic and may not start children: lattices are then built serially."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    worker = ctx.Process(target=_report_spawn, args=(queue,), daemon=True)
    worker.start()
    worker.join(60)
    assert queue.get(timeout=10) is False
    from shrinkwarp.run import can_spawn_processes

    assert can_spawn_processes()


@pytest.mark.parametrize("extra, named", [
    (["--throughput", "1e6"], "--throughput"),  # read by the dry run only
    (["--strain-estimate", "0.02"], "--strain-estimate"),
    (["--dry-run", "--strain-estimate", "7"], "strain_estimate"),  # out of (0, 1), dry run or not
    (["--dry-run", "--record", "r.json"], "--record"),  # a dry run runs nothing to record
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),  # sizes the local cluster only
])
def test_sweep_refuses_options_it_would_ignore(campaign, capsys, extra, named):
    from shrinkwarp import cli

    assert cli.main(["sweep", str(campaign), "--quiet", *extra]) == 2
    assert named in capsys.readouterr().err
    assert not (campaign.parent / "out").exists()  # nothing ran


def test_dry_run_estimates_time(campaign, capsys):
    from shrinkwarp import cli

    assert cli.main(["sweep", str(campaign), "--dry-run", "--throughput", "1e6"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 5 and out[-1].startswith("4 jobs, 4 to run") and "h of one worker" in out[-1]
    assert all("cell-steps" in line and "[to run]" in line for line in out[:4])
    assert cli.main(["sweep", str(campaign), "--dry-run", "--throughput", "fast"]) == 2
    # a bench file: its two phases, as many steps in each (the harmonic mean of their rates), not
    # the comparison phase of --compare-screen
    phases = {"intact": 3e6, "cracked": 1e6, "cracked_without_screen": 1e3}
    bench = campaign.parent / "bench.json"
    bench.write_text(json.dumps({"phases": {k: {"cell_steps_per_second": v} for k, v in phases.items()}}))
    capsys.readouterr()
    assert cli.main(["sweep", str(campaign), "--dry-run", "--throughput", str(bench)]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].endswith("(every R at 1.5e+06 cell-steps/s)")
    # a job with a checkpoint (an interrupted piece of a campaign) is said to resume if the run would
    # resume it (load_checkpoint agrees), and otherwise that the job fails until it is removed
    job = expand_jobs(load_campaign(campaign), root=campaign.parent)[1]
    job.path.parent.mkdir(parents=True, exist_ok=True)
    ckpt = checkpoint_path(job.path)

    def checkpoint(version=DYNAMIC_SOLVER_VERSION, drop=(), **changed):
        attrs = {"format": "shrinkwarp.checkpoint", "solver_version": version, "wall_time": 12.5,
                 "params_json": json.dumps({**job.params.to_dict(), **changed})}
        with h5py.File(ckpt, "w") as f:
            f.attrs.update({k: v for k, v in attrs.items() if k not in drop})

    def second_line(resumes):
        capsys.readouterr()
        assert cli.main(["sweep", str(campaign), "--dry-run"]) == 0
        out = capsys.readouterr().out.splitlines()
        assert out[1].startswith(job.name) and out[0].endswith("[to run]") and out[-1].startswith("4 jobs, 4 to run")
        assert ("will not resume" in out[-1]) is not resumes
        if resumes:
            assert load_checkpoint(ckpt, job.params) == ({}, 12.5)
        else:
            with pytest.raises(RunFileError):
                load_checkpoint(ckpt, job.params)
        return out[1]

    refused = f": the job fails; remove {ckpt.name} to run afresh]"
    checkpoint(device="cuda:3", chunk_steps=7)  # another device, other chunks: the same physics
    assert second_line(True).endswith("[to resume from its checkpoint]")
    checkpoint(contact_outlines="rest")  # made before shrunk outlines were the default
    assert second_line(False).endswith("[its checkpoint will not resume, made with other parameters "
                                       "(contact_outlines 'rest' there, 'shrunk' here)" + refused)
    checkpoint(version=DYNAMIC_SOLVER_VERSION + 1)
    assert f"(solver_version {DYNAMIC_SOLVER_VERSION + 1} there" in second_line(False)
    for drop in ("params_json", "wall_time"):
        checkpoint(drop=(drop,))
        assert second_line(False).endswith(f"[its checkpoint will not resume (an incomplete checkpoint (no {drop}))"
                                           + refused)
    ckpt.write_text("")
    assert second_line(False).endswith("[its checkpoint will not resume (not a readable checkpoint)" + refused)


def test_dry_run_counts_jobs_done_elsewhere(campaign, capsys, tmp_path):
    """--done: statistics files of jobs that ran on a machine whose run files are gone (a lent
    GPU) make those jobs done, if the file's system is the job's; otherwise the job runs again."""
    from shrinkwarp import cli
    from shrinkwarp.analysis.stats import STATS_FORMAT

    jobs = expand_jobs(load_campaign(campaign), root=campaign.parent)

    def stats(path, sources, *, seeds=None, attrs=(), **changed):  # what done_elsewhere reads of one
        params = {**jobs[0].params.to_dict(), "samples": 4, "first_sample": 0, "device": "cuda:0", **changed}
        path.parent.mkdir(parents=True, exist_ok=True)
        with h5py.File(path, "w") as f:
            f.attrs.update({"format": STATS_FORMAT, "complete": True, "sources_json": json.dumps(sources),
                            "params_json": json.dumps(params), **dict(attrs)})
            if seeds is not None:
                f.create_group("per_realisation")["lattice_seed"] = np.asarray(seeds, dtype=np.int64)
        return path

    # a grid point pooled from its two jobs (lean files keep the run files' names), and a job of
    # R = 6 analysed with another rate
    pooled = stats(tmp_path / "done" / "t_radius5_stats.h5", ["t_radius5_s00000.h5", "lean/t_radius5_s00002.h5"])
    stats(tmp_path / "done" / "t_radius6_s00000_stats.h5", ["t_radius6_s00000.h5"], radius=6, rate=2e-4)
    stats(tmp_path / "done" / "unrelated_stats.h5", ["other_s00000.h5"])

    def dry(*args):
        code = cli.main(["sweep", str(campaign), "--dry-run", *args])
        return code, capsys.readouterr()

    code, out = dry("--done", str(tmp_path / "done"))
    lines = out.out.strip().splitlines()
    assert code == 0, out.err
    assert lines[0].endswith(f"[done elsewhere: {pooled}]") and lines[1].endswith(f"[done elsewhere: {pooled}]")
    assert "[stale elsewhere: " in lines[2] and "rate 0.0002 there, 0.0001 in the campaign" in lines[2]
    assert lines[3].endswith("[to run]")
    assert lines[-1].startswith("4 jobs, 2 to run (2 done elsewhere, by --done), ")
    code, out = dry("--done", str(pooled))  # a file as well as a folder
    assert code == 0 and out.out.strip().splitlines()[-1].startswith("4 jobs, 2 to run (2 done elsewhere")
    # what cannot be read is an error, not a job silently left to run
    not_stats = tmp_path / "x_stats.h5"
    with h5py.File(not_stats, "w") as f:
        f.attrs["format"] = "something else"
    for bad in (tmp_path / "missing", not_stats):
        code, out = dry("--done", str(bad))
        assert code == 2 and "--done" in out.err and str(bad) in out.err
    assert cli.main(["sweep", str(campaign), "--done", str(pooled)]) == 2  # a dry run's option only
    assert "--dry-run beside it" in capsys.readouterr().err

    # which realisations a file holds (by lattice seed): the name s00000 means other realisations
    # under another job size, so a file of realisations 0-1 does not cover a job of 0-3 ...
    from shrinkwarp.run import lattice_seed

    seeds = [lattice_seed(0, k) for k in range(4)]
    part = stats(tmp_path / "part" / "t_radius5_stats.h5", ["t_radius5_s00000.h5"], seeds=seeds[:1])
    code, out = dry("--done", str(part))
    assert "[stale elsewhere: " in out.out.splitlines()[0] and "1 of the job's 2 realisations missing" in out.out
    # ... unless the one missing diverged and was left out; and a covering file wins over a stale
    # one, whatever their order; a percolation run's statistics or another solver's cover nothing
    diverged = stats(tmp_path / "div" / "t_radius5_stats.h5", ["t_radius5_s00000.h5"], seeds=seeds[:1],
                     attrs={"excluded_json": json.dumps(["realisation_00001"])})
    assert dry("--done", str(diverged))[1].out.splitlines()[0].endswith(f"[done elsewhere: {diverged}]")
    for order in ((part, pooled), (pooled, part)):
        code, out = dry(*[a for f in order for a in ("--done", str(f))])
        assert out.out.splitlines()[0].endswith(f"[done elsewhere: {pooled}]"), order
    perc = stats(tmp_path / "perc" / "t_radius5_stats.h5", ["t_radius5_s00000.h5"], attrs={"source_mode": "percolation"})
    assert "has mode 'percolation'" in dry("--done", str(perc))[1].out.splitlines()[0]
    other = stats(tmp_path / "other" / "t_radius5_stats.h5", ["t_radius5_s00000.h5"],
                  attrs={"solver_version": DYNAMIC_SOLVER_VERSION + 1})
    assert f"solver_version {DYNAMIC_SOLVER_VERSION + 1} there" in dry("--done", str(other))[1].out.splitlines()[0]
    # a job that runs again shows, as any job to run, whether its checkpoint will resume
    job = jobs[0]
    job.path.parent.mkdir(parents=True, exist_ok=True)
    checkpoint_path(job.path).write_bytes(b"not a checkpoint")
    code, out = dry("--done", str(part))
    assert "[stale elsewhere: " in out.out and "its checkpoint will not resume" in out.out.splitlines()[0]
    assert "1 with a checkpoint that will not resume" in out.out.splitlines()[-1]


def test_dry_run_throughput_from_a_sweep_record(campaign, capsys, tmp_path):
    import json

    from shrinkwarp import cli
    from shrinkwarp.sweep import estimate_cell_steps

    jobs = expand_jobs(load_campaign(campaign), root=campaign.parent)  # on the CPU, R = 5 and 6
    cost = [estimate_cell_steps(j, strain=0.03) for j in jobs]

    def dry(*throughputs, jobs=None):
        args = ["sweep", str(campaign), "--dry-run"] + [a for t in throughputs for a in ("--throughput", str(t))]
        assert cli.main(args + (["--jobs", jobs] if jobs else [])) == 0
        return capsys.readouterr().out.strip().splitlines()

    record = tmp_path / "record.json"
    ran = {"status": "ran", "device": "cpu"}
    record.write_text(json.dumps({"records": [
        {"job": "t_radius5_s00000", **ran, "cell_steps": 3e6, "solve_time": 0.5, "wall_time": 1.0},
        # resumed: by its whole run (every attempt); this call's tail (2e5 in 0.5 s) is not the job's rate
        {"job": "t_radius5_s00002", **ran, "status": "resumed", "cell_steps": 2e5, "wall_time": 0.5,
         "run_cell_steps": 3e6, "run_wall_time": 5.0},
        # resumed, from before run_cell_steps: only its tail, left out
        {"job": "t_radius5_s00002", **ran, "status": "resumed", "cell_steps": 1e6, "solve_time": 3.0},
        {"job": "t_radius6_s00000", "status": "failed", "error": "boom"},
        {"job": "t_radius6_s00002", **ran, "cell_steps": 0, "solve_time": 2.0},       # no rate from it
        {"job": "t_radius6_s00000", **ran, "device": "cuda:0", "cell_steps": 1e9, "solve_time": 1.0},
        {"job": "other_campaign_job", **ran, "cell_steps": 1e9, "solve_time": 1.0}]}))
    # R = 5 at the pooled 6e6 cell-steps / 6 s of wall time (the first job's, not its 0.5 s of
    # solve, and the resumed job's whole run; not the mean of the jobs' rates, 1.8e6); R = 6 has
    # no CPU throughput (its record is of a GPU, the other made no cell-steps): no time for it.
    # These records name no parameters (as before 2026-12-24): they rate their radius, but their
    # times are not shown as the jobs' of the same name, which may be others
    out = dry(record)
    assert f"~{cost[0] / 1e6:.0f} s ->" in out[0] and "recorded" not in out[0] + out[1]
    assert ", ~" not in out[3].split("cell-steps")[1]
    assert f"~{(cost[0] + cost[1]) / 1e6 / 3600:.2f} h of one worker (recorded: R = 5 (cpu) at 1e+06 cell-steps/s)" in out[-1]
    assert out[-1].endswith("; the jobs of R = 6 have no throughput (no record of that radius and device, "
                            "no number or bench file) and no time")
    # a number beside it rates the other radii
    hours = ((cost[0] + cost[1]) / 1e6 + (cost[2] + cost[3]) / 2e6) / 3600
    assert f"~{hours:.2f} h of one worker (recorded: R = 5 (cpu) at 1e+06; other R at 2e+06 cell-steps/s)" in \
        dry("2e6", record)[-1]
    # a slice none of whose radii has a throughput: no estimate, and no word of the other radii
    out = dry(record, jobs="t_radius6_*")
    assert out[-1] == "2 jobs, 2 to run, ~%.3g cell-steps; no time estimate; the jobs of R = 6 have no " \
        "throughput (no record of that radius and device, no number or bench file) and no time" % (cost[2] + cost[3])
    assert dry("2e6", jobs="t_radius6_*")[-1].endswith(f"~{(cost[2] + cost[3]) / 2e6 / 3600:.2f} h of one worker "
                                                       "(every R at 2e+06 cell-steps/s)")
    # a record that names its job's parameters counts as that job's only if they are the job's (a
    # job of the same name but another size, an older job of 2 realisations against a later
    # file's 4); its cell-steps rate its own radius either way, even for a job the file lost
    params = {j.name: j.params for j in jobs}
    same = params["t_radius5_s00000"].to_dict()
    other = params["t_radius5_s00002"].replace(samples=1).to_dict()
    lost = params["t_radius6_s00000"].replace(seed=99).to_dict()
    record.write_text(json.dumps({"records": [
        {"job": "t_radius5_s00000", **ran, "cell_steps": 3e6, "solve_time": 1.0, "params": same,
         "solver_version": DYNAMIC_SOLVER_VERSION + 1},
        {"job": "t_radius5_s00002", **ran, "cell_steps": 1e6, "solve_time": 3.0, "params": other},
        {"job": "gone_job", **ran, "cell_steps": 4e6, "solve_time": 2.0, "params": lost},
        {"job": "t_radius6_s00002", **ran, "cell_steps": 4e6, "solve_time": 2.0, "params": None},  # R = 6 by name
        {"job": "gone_too", **ran, "cell_steps": 1e9, "solve_time": 1.0, "params": {"rate": 1}}]}))  # no radius: none
    out = dry(record)
    assert "(recorded: 3e+06 cell-steps in 1 s)" not in out[0]  # of another version of the solver
    record.write_text(record.read_text().replace(f'"solver_version": {DYNAMIC_SOLVER_VERSION + 1}',
                                                 f'"solver_version": {DYNAMIC_SOLVER_VERSION}'))
    out = dry(record)
    assert "(recorded: 3e+06 cell-steps in 1 s)" in out[0] and "recorded" not in out[1]
    assert "recorded: R = 5 (cpu) at 1e+06; R = 6 (cpu) at 2e+06 cell-steps/s" in out[-1]
    record.write_text("{\"records\": [{\"job\": 1}]}")
    assert cli.main(["sweep", str(campaign), "--dry-run", "--throughput", str(record)]) == 2
    assert "sweep --record" in capsys.readouterr().err


def test_a_slice_of_the_jobs(campaign, capsys, monkeypatch):
    from shrinkwarp import cli, sweep

    assert cli.main(["sweep", str(campaign), "--dry-run", "--jobs", "t_radius6_*"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert [line.split(":")[0] for line in out[:-1]] == ["t_radius6_s00000", "t_radius6_s00002"]
    assert out[-1].startswith("2 jobs, 2 to run")
    ran = []
    monkeypatch.setattr(sweep, "run_sweep", lambda jobs, **kw: ran.extend(jobs) or [])
    assert cli.main(["sweep", str(campaign), "--jobs", "t_radius5_s00002, t_radius6_s00000"]) == 0
    assert [j.name for j in ran] == ["t_radius5_s00002", "t_radius6_s00000"]
    assert cli.main(["sweep", str(campaign), "--dry-run", "--jobs", "t_radius7_*"]) == 2
    assert "--jobs" in capsys.readouterr().err
    # one pattern of several matching nothing (a typo) is an error, not a smaller slice
    assert cli.main(["sweep", str(campaign), "--dry-run", "--jobs", "t_radius6_*,t_radus5_*"]) == 2
    err = capsys.readouterr().err
    assert "t_radus5_*" in err and "t_radius6_*" not in err.split("(got")[-1]


def test_paper_campaign_expands():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "paper_campaign.toml"
    jobs = expand_jobs(load_campaign(path), root=path.parent)
    # jobs of 25, but R = 30 in one job of 100, except at 1e-3 and 1.6e-3, in two of 50 as R = 60 at
    # those and 8e-3, 0.02, 0.3; checkpoints once a minute
    assert len(jobs) == 4 * 8 * 4 - 6 * 3 - 7 * 2
    assert {(j.checkpoint_every, j.checkpoint_seconds) for j in jobs} == {(0, 60.0)}
    assert {j.params.radius for j in jobs} == {30, 60, 90, 120}
    for radius in (30, 60, 90, 120):
        for adhesion in (0.001, 0.0016, 0.008, 0.02, 0.08, 0.3, 1.0, 5.0):
            point = [j.params for j in jobs if j.params.radius == radius and j.params.adhesion == adhesion]
            assert sum(p.samples for p in point) == 100
            whole = radius == 30 and adhesion not in (0.001, 0.0016)
            halves = (radius == 30 and adhesion in (0.001, 0.0016)) or (radius == 60 and adhesion not in (0.08, 1.0, 5.0))
            expected = [100] if whole else [50, 50] if halves else [25] * 4
            assert [p.samples for p in point] == expected, (radius, adhesion)


def test_rate_radius_campaign_holds_s_r_and_the_paper_lattices():
    """scripts/rate_radius_campaign.toml: R = 60, 90, 120 at 0.08 with s R = 3e-4 (R = 30's at
    1e-5), K = 100 each, on the lattices of the paper campaign's jobs at each radius, job for job,
    so that each pairs with its twin; the jobs already run keep their names."""
    from pathlib import Path

    scripts = Path(__file__).resolve().parents[1] / "scripts"
    jobs = expand_jobs(load_campaign(scripts / "rate_radius_campaign.toml"), root=scripts)
    paper = expand_jobs(load_campaign(scripts / "paper_campaign.toml"), root=scripts)
    assert sorted({j.params.radius for j in jobs}) == [60, 90, 120] and len(jobs) == 12
    assert {f"rate_radius_radius{r}_s00000" for r in (60, 90, 120)} <= {j.name for j in jobs}
    for job in jobs:
        p = job.params
        assert p.rate * p.radius == pytest.approx(3e-4, rel=1e-12) and p.adhesion == 0.08
        (twin,) = [j.params for j in paper if j.params.radius == p.radius and j.params.adhesion == 0.08
                   and j.params.first_sample == p.first_sample]
        assert (p.seed, p.samples, p.delta) == (twin.seed, twin.samples, twin.delta)
        # the same parameters but the rate, so only the rate tells the pair apart
        assert p.replace(rate=twin.rate) == twin


def test_overrides_set_parameters_of_matching_points(tmp_path):
    path = tmp_path / "o.toml"
    path.write_text(
        "[campaign]\nname = 'o'\nsamples = 2\n[base]\nd_max = 0.4\n[grid]\nradius = [5, 6]\nadhesion = [0.08, 1.0, 5.0]\n"
        "[[override]]\nwhere = {adhesion = [1.0, 5.0]}\nset = {d_max = 0.8}\nstrain_estimate = 0.014\n"
        "[[override]]\nwhere = {adhesion = 5.0, radius = 6}\nset = {rate = 2e-5}\n"
    )
    jobs = {(j.params.radius, j.params.adhesion): j for j in expand_jobs(load_campaign(path), root=tmp_path)}
    assert jobs[5, 0.08].params.d_max == 0.4 and jobs[5, 0.08].strain_estimate is None
    assert jobs[5, 1.0].params.d_max == 0.8 and jobs[6, 5.0].params.d_max == 0.8
    assert jobs[5, 5.0].params.rate == 1e-5 and jobs[6, 5.0].params.rate == 2e-5  # later overrides add to earlier
    assert jobs[6, 5.0].strain_estimate == 0.014


def test_overrides_set_the_job_size_of_matching_points(tmp_path):
    path = tmp_path / "j.toml"
    path.write_text(
        "[campaign]\nname = 'j'\nsamples = 10\nsamples_per_job = 4\n[grid]\nradius = [5, 6]\n"
        "[[override]]\nwhere = {radius = 5}\nsamples_per_job = 10\n"
    )
    jobs = expand_jobs(load_campaign(path), root=tmp_path)
    sizes = {r: [(j.params.first_sample, j.params.samples) for j in jobs if j.params.radius == r] for r in (5, 6)}
    assert sizes == {5: [(0, 10)], 6: [(0, 4), (4, 4), (8, 2)]}
    assert [j.name for j in jobs if j.params.radius == 5] == ["j_radius5_s00000"]
    for bad in ("0", "2.5", "true", "'4'"):
        path.write_text(f"[campaign]\nsamples = 4\n[grid]\nradius = [5]\n[[override]]\nwhere = {{radius = 5}}\n"
                        f"samples_per_job = {bad}\n")
        with pytest.raises(ParameterError) as info:
            load_campaign(path)
        assert info.value.name == "override[0].samples_per_job"


def test_paper_campaign_damage_ranges():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "paper_campaign.toml"
    expected = {0.001: 0.4, 0.0016: 0.4, 0.008: 0.4, 0.02: 0.4, 0.08: 0.4, 0.3: 0.8, 1.0: 0.8, 5.0: 0.8}
    # shrunk contact outlines: weak adhesion stops at the shrinkage limit 0.1, its <M_av> peak long
    # before (R = 60, K = 20; docs/validation.md); the others keep the default limit, and so do
    # R = 30 at 1e-3 and 1.6e-3, whose damage hardly grows past its peaks by 0.1 (R = 30, K = 20)
    eps_max = {a: 0.1 if a <= 0.02 else Params().eps_max for a in expected}
    strain = {0.001: 0.1, 0.0016: 0.1, 0.008: 0.1, 0.02: 0.1, 0.08: 0.034, 0.3: 0.069, 1.0: 0.029, 5.0: 0.014}
    long_weak = {(30, 0.001), (30, 0.0016)}
    jobs = expand_jobs(load_campaign(path), root=path.parent)
    assert all(j.params.d_max == expected[j.params.adhesion] for j in jobs)
    for j in jobs:
        at = (j.params.radius, j.params.adhesion)
        assert j.params.eps_max == (Params().eps_max if at in long_weak else eps_max[j.params.adhesion]), at
        assert j.strain_estimate == (0.3 if at in long_weak else strain[j.params.adhesion]), at
    assert {j.params.adhesion for j in jobs} == set(expected)


def test_keys_may_use_hyphens_everywhere(tmp_path):
    path = tmp_path / "h.toml"
    path.write_text("[campaign]\nsamples = 1\n[grid]\nd-max = [0.3, 0.4]\n"
                    "[[override]]\nwhere = {d-max = 0.3}\nset = {eps-max = 0.2}\n")
    jobs = expand_jobs(load_campaign(path), root=tmp_path)
    assert [(j.params.d_max, j.params.eps_max) for j in jobs] == [(0.3, 0.2), (0.4, 0.3)]
    path.write_text("[grid]\nd_max = [0.3]\n[[override]]\nwhere = {d_max = 0.3}\nset = {d-max = 0.9}\n")
    with pytest.raises(ParameterError) as info:  # the grid's own value may not be overridden
        load_campaign(path)
    assert info.value.name == "override[0].set"


def test_finished_files_of_other_parameters_are_stale(campaign, capsys):
    from shrinkwarp import cli
    from shrinkwarp.run import run_ensemble
    from shrinkwarp.sweep import stale_reason

    jobs = expand_jobs(load_campaign(campaign), root=campaign.parent)
    first = jobs[0]
    first.path.parent.mkdir(parents=True, exist_ok=True)
    run_ensemble(first.params.replace(d_max=0.05), first.path, progress=False)
    assert "d_max 0.05 in the file" in stale_reason(first)
    assert stale_reason(jobs[1]) is None  # not finished: nothing to compare
    assert cli.main(["sweep", str(campaign), "--dry-run"]) == 0
    assert "[stale: d_max 0.05 in the file" in capsys.readouterr().out
    assert cli.main(["sweep", str(campaign), "--quiet"]) == 2  # refuses before running anything
    assert "move them away" in capsys.readouterr().err
    assert not jobs[1].path.exists()
    # a file of the campaign's parameters made by another version of the dynamic solver: stale
    import h5py

    from shrinkwarp.params import DYNAMIC_SOLVER_VERSION

    run_ensemble(first.params, first.path, progress=False)
    assert stale_reason(first) is None
    with h5py.File(first.path, "a") as f:
        assert f.attrs["solver_version"] == DYNAMIC_SOLVER_VERSION
        f.attrs["solver_version"] = DYNAMIC_SOLVER_VERSION + 1
    assert f"solver_version {DYNAMIC_SOLVER_VERSION + 1} in the file" in stale_reason(first)
    with h5py.File(first.path, "a") as f:  # written before the version was recorded: version 1
        del f.attrs["solver_version"]
    assert (stale_reason(first) is None) == (DYNAMIC_SOLVER_VERSION == 1)


def test_sweep_timing_accounts_for_every_worker():
    from shrinkwarp.sweep import sweep_timing

    def job(name, worker, start, end, cell_steps):
        return {"job": name, "status": "ran", "worker": worker, "device": "cuda:" + worker,
                "started": start, "finished": end, "wall_time": end - start, "cell_steps": cell_steps}

    records = [job("a", "0", 102.0, 110.0, 8e9), job("b", "0", 110.0, 118.0, 8e9), job("c", "1", 103.0, 111.0, 8e9),
               {"job": "d", "status": "skipped"}, {"job": "e", "status": "failed", "error": "x"}]
    t = sweep_timing(records, 100.0, 120.0, ["0", "1", "2"])  # worker 2 got no job
    assert t["makespan"] == 20.0 and t["workers"] == 3 and (t["jobs_run"], t["jobs_skipped"], t["jobs_failed"]) == (2 + 1, 1, 1)
    assert t["cell_steps"] == 24e9 and t["cell_steps_per_second"] == 24e9 / 20 and t["cell_steps_per_second_per_worker"] == 24e9 / 60
    w0, w1, w2 = (t["per_worker"][k] for k in "012")
    assert (w0["jobs"], w0["busy_time"], w0["busy_fraction"], w0["idle_before_first"], w0["idle_after_last"]) == (2, 16.0, 0.8, 2.0, 2.0)
    assert (w1["busy_fraction"], w1["idle_before_first"], w1["idle_after_last"], w1["devices"]) == (0.4, 3.0, 9.0, ["cuda:1"])
    assert (w2["jobs"], w2["busy_fraction"], w2["idle_before_first"]) == (0, 0.0, 20.0)
    assert t["mean_busy_fraction"] == pytest.approx((0.8 + 0.4 + 0.0) / 3)


def test_sweep_record_and_gpu_count(campaign, capsys, monkeypatch):
    """--record writes each job's record and the timing of a 2-worker run; --gpus is checked
    against the GPUs Warp sees and refused for CPU jobs and beside --workers / --serial."""
    import json

    from shrinkwarp import cli, device, sweep

    record = campaign.parent / "record.json"
    # with port 8787 taken (as by another sweep's cluster), the sweep's cluster starts without a warning
    taken = socket.socket()
    with contextlib.suppress(OSError):
        taken.bind(("127.0.0.1", 8787))
        taken.listen()
    with taken, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cli.main(["sweep", str(campaign), "--quiet", "--workers", "2", "--jobs", "t_radius5_*",
                         "--record", str(record)]) == 0
    assert not [w for w in caught if "already in use" in str(w.message)]
    assert capsys.readouterr().out.strip().endswith(f"wrote {record}")
    data = json.loads(record.read_text())
    t = data["timing"]
    assert data["mode"] == "dask" and data["jobs"] == ["t_radius5_s00000", "t_radius5_s00002"]
    assert t["workers"] == 2 and sorted(t["per_worker"]) == ["0", "1"] and t["jobs_run"] == 2
    assert sum(w["jobs"] for w in t["per_worker"].values()) == 2 and t["cell_steps"] > 0
    jobs = {j.name: j for j in expand_jobs(load_campaign(campaign), root=campaign.parent)}
    for r in data["records"]:
        assert r["device"] == "cpu" and t["started"] <= r["started"] < r["finished"] <= t["finished"]
        # the job's parameters, which the dry run matches a later campaign's job against
        assert jobs[r["job"]].params.differences(r["params"], solver_version=r["solver_version"]) == {}
    assert 0 < t["mean_busy_fraction"] < 1
    # a rerun that has nothing to do keeps the record
    before = record.read_text()
    assert cli.main(["sweep", str(campaign), "--quiet", "--jobs", "t_radius5_*", "--record", str(record)]) == 0
    assert record.read_text() == before and "wrote" not in capsys.readouterr().out
    # --gpus: CPU jobs have none to use; more than Warp sees; beside --workers or --serial
    assert cli.main(["sweep", str(campaign), "--quiet", "--gpus", "1"]) == 2
    assert "CUDA jobs" in capsys.readouterr().err
    for extra, named in ((["--gpus", "1", "--workers", "2"], "--gpus"), (["--gpus", "1", "--serial"], "--serial"),
                         (["--gpus", "0"], "--gpus")):
        assert cli.main(["sweep", str(campaign), "--quiet", *extra]) == 2
        assert capsys.readouterr().err.startswith(f"shrinkwarp: error: {named}")
    monkeypatch.setattr(device, "available_devices", lambda: ["cpu", "cuda:0", "cuda:1"])
    cuda_jobs = [j.__class__(j.name, j.params.replace(device="cuda"), j.path, j.checkpoint_every)
                 for j in expand_jobs(load_campaign(campaign), root=campaign.parent) if "radius6" in j.name]
    with pytest.raises(ParameterError, match="1 to the 2 GPU"):
        sweep.run_sweep(cuda_jobs, device_count=3, progress=False)
    with pytest.raises(ParameterError, match="one worker per GPU"):  # --workers would be ignored
        sweep.run_sweep(cuda_jobs, workers=2, progress=False)
