"""``shrinkwarp sweep --serial``: a campaign run in this process, where Dask is not installed."""

import json
import sys

from shrinkwarp import cli
from shrinkwarp.sweep import expand_jobs, is_complete, load_campaign

CAMPAIGN = """
[campaign]
name = "t"
output_dir = "out"
samples = 4
samples_per_job = 2

[base]
rate = 1e-4
d_max = 0.25
chunk_steps = 50

[grid]
radius = [5, 6]
"""


def test_serial_sweep_without_dask(tmp_path, capsys, monkeypatch):
    """--serial runs the jobs one after another with Dask unimportable: the job files, a rerun
    that does nothing, and stale files refused as the Dask path refuses them."""
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now raises
    campaign = tmp_path / "campaign.toml"
    campaign.write_text(CAMPAIGN)
    # the options of the Dask path are refused beside --serial, before any job is looked at
    assert cli.main(["sweep", str(campaign), "--serial", "--workers", "2"]) == 2
    assert "--serial" in capsys.readouterr().err
    jobs = expand_jobs(load_campaign(campaign), root=campaign.parent)
    record = tmp_path / "record.json"
    assert cli.main(["sweep", str(campaign), "--serial", "--quiet", "--jobs", "t_radius5_*", "--record", str(record)]) == 0
    assert capsys.readouterr().out.strip().endswith("2 jobs: 2 ran\nwrote " + str(record))
    timing = json.loads(record.read_text())["timing"]
    assert list(timing["per_worker"]) == ["main"] and timing["per_worker"]["main"]["jobs"] == 2
    assert 0 < timing["mean_busy_fraction"] <= 1 and timing["cell_steps"] > 0
    assert [is_complete(j.path) for j in jobs] == [True, True, False, False]
    assert cli.main(["sweep", str(campaign), "--serial", "--quiet", "--jobs", "t_radius5_*"]) == 0
    assert capsys.readouterr().out.strip().endswith("2 jobs: 2 skipped")
    campaign.write_text(CAMPAIGN.replace("d_max = 0.25", "d_max = 0.3"))
    assert cli.main(["sweep", str(campaign), "--serial", "--quiet"]) == 2
    assert "move them away" in capsys.readouterr().err and not jobs[2].path.exists()


def test_a_resumed_job_records_this_calls_time(tmp_path, monkeypatch):
    """The run file's wall time of a resumed job includes its earlier attempts, as do the run's
    cell-steps (run_wall_time, run_cell_steps: what the dry run rates it by); the job record's
    wall_time and cell_steps (which the busy fractions and the sweep's timing add up) are this
    call's only."""
    import time

    from shrinkwarp import run
    from shrinkwarp.sweep import run_job

    campaign = tmp_path / "campaign.toml"
    campaign.write_text(CAMPAIGN)
    job = expand_jobs(load_campaign(campaign), root=campaign.parent)[0]
    job.path.parent.mkdir(parents=True)
    run.checkpoint_path(job.path).write_text("")  # a checkpoint there: the job resumes

    class Summary:  # 500 s and 9e8 cell-steps: earlier attempts included
        wall_time, solve_time, cell_steps_per_second, cell_steps = 500.0, 0.05, 2e6, 9e8

    monkeypatch.setattr(run, "run_ensemble", lambda *a, **k: time.sleep(0.1) or Summary())
    r = run_job(job)
    assert r["status"] == "resumed" and r["run_wall_time"] == 500.0 and r["cell_steps"] == 100000
    assert r["run_cell_steps"] == 900000000
    assert 0.1 <= r["wall_time"] == r["finished"] - r["started"] < 5


def test_the_gpu_of_a_worker():
    from shrinkwarp.sweep import cuda_device_for

    assert [cuda_device_for(name, 4) for name in ("0", "3", "5")] == ["cuda:0", "cuda:3", "cuda:1"]
    # one GPU seen (a worker pinned by CUDA_VISIBLE_DEVICES): cuda:0 whatever its name
    assert cuda_device_for("2", 1) == "cuda:0" and cuda_device_for("tcp://10.0.0.1:4242", 4) == "cuda:0"


def _run_job_failing_second(calls, exc):
    """A stand-in for sweep.run_job: each call appended to ``calls``; the second raises ``exc()``."""

    def fake_run_job(job, stop=None):
        calls.append(job.name)
        if len(calls) == 2:
            raise exc(job)
        return {"job": job.name, "status": "ran", "worker": "main", "device": "cpu", "wall_time": 1.0,
                "started": 0.0, "finished": 1.0, "cell_steps": 1000}

    return fake_run_job


def test_a_killed_sweep_keeps_the_records_of_its_finished_jobs(tmp_path, monkeypatch):
    """The record is written after every job: a sweep stopped in its second job (here by a
    KeyboardInterrupt, which no job handler catches) leaves the first job's record and names the
    jobs still pending."""
    import pytest

    from shrinkwarp import sweep

    campaign = tmp_path / "campaign.toml"
    campaign.write_text(CAMPAIGN)
    jobs = expand_jobs(load_campaign(campaign), root=campaign.parent)[:3]
    calls = []
    monkeypatch.setattr(sweep, "run_job", _run_job_failing_second(calls, lambda job: KeyboardInterrupt()))
    record = tmp_path / "record.json"
    with pytest.raises(KeyboardInterrupt):
        sweep.run_serial(jobs, progress=False, record=record)
    data = json.loads(record.read_text())
    assert [r["job"] for r in data["records"]] == [jobs[0].name]
    assert data["pending"] == [jobs[1].name, jobs[2].name]
    assert data["timing"]["jobs_run"] == 1 and data["timing"]["cell_steps"] == 1000
    assert data["earlier"] == []
    # a second sweep into the same file keeps the first's records under "earlier" (they were
    # overwritten), outside its own timing; a third keeps both
    calls.append("x")  # the fake no longer interrupts
    for n, before in ((2, 1), (3, 4)):
        sweep.run_serial(jobs, progress=False, record=record)
        data = json.loads(record.read_text())
        assert len(data["records"]) == 3 and len(data["earlier"]) == before, n
        assert data["timing"]["jobs_run"] == 3 and data["timing"]["cell_steps"] == 3000
    assert [r["job"] for r in data["earlier"]] == [jobs[0].name] + [j.name for j in jobs]


def test_a_stopped_sweep_records_the_stopped_job_as_pending(tmp_path, monkeypatch):
    """A job stopped by a signal (RunStopped, its checkpoint saved) is recorded as "stopped" and
    stays pending with the jobs after it, which do not start; the sweep raises RunStopped, and
    ``sweep --serial`` exits with 128 + the signal's number, saying how to go on."""
    import pytest

    from shrinkwarp import sweep
    from shrinkwarp.run import RunStopped

    campaign = tmp_path / "campaign.toml"
    campaign.write_text(CAMPAIGN)
    jobs = expand_jobs(load_campaign(campaign), root=campaign.parent)[:3]
    calls = []
    stopped = lambda job: RunStopped(job.path.with_suffix(".h5.ckpt"), "SIGTERM")  # noqa: E731
    monkeypatch.setattr(sweep, "run_job", _run_job_failing_second(calls, stopped))
    record = tmp_path / "record.json"
    with pytest.raises(RunStopped):
        sweep.run_serial(jobs, progress=False, record=record)
    assert calls == [jobs[0].name, jobs[1].name]
    data = json.loads(record.read_text())
    assert [(r["job"], r["status"]) for r in data["records"]] == [(jobs[0].name, "ran"), (jobs[1].name, "stopped")]
    assert data["records"][1]["reason"] == "SIGTERM" and data["records"][1]["checkpoint"] == f"{jobs[1].path.name}.ckpt"
    assert data["pending"] == [jobs[1].name, jobs[2].name] and data["timing"]["jobs_run"] == 1
    calls.clear()
    assert cli.main(["sweep", str(campaign), "--serial", "--quiet", "--record", str(record)]) == 143


def test_a_serial_sweep_hands_its_stop_request_to_the_running_job(tmp_path, monkeypatch):
    """run_serial's stop request reaches run_ensemble: a request at the job's third chunk leaves
    its checkpoint (no run file) and a "stopped" record; the next sweep resumes it to the file of
    an uninterrupted run."""
    from contextlib import contextmanager

    import pytest

    from shrinkwarp import run, sweep
    from helpers import StopAtChunk
    from shrinkwarp.run import RunStopped
    from test_run import assert_same_datasets

    campaign = tmp_path / "campaign.toml"
    campaign.write_text(CAMPAIGN)
    job = expand_jobs(load_campaign(campaign), root=campaign.parent)[0]
    reference = tmp_path / "reference.h5"
    run.run_ensemble(job.params, reference, progress=False)

    @contextmanager
    def fake_signals():
        yield StopAtChunk(3)

    with monkeypatch.context() as m:
        m.setattr(run, "stop_on_signals", fake_signals)
        record = tmp_path / "record.json"
        with pytest.raises(RunStopped):
            sweep.run_serial([job], progress=False, record=record)
    assert not job.path.exists() and run.checkpoint_path(job.path).exists()
    assert [r["status"] for r in json.loads(record.read_text())["records"]] == ["stopped"]
    assert [r["status"] for r in sweep.run_serial([job], progress=False)] == ["resumed"]
    assert_same_datasets(reference, job.path)
