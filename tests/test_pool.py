"""`shrinkwarp pool`: statistics files of jobs analysed apart give the statistics of all."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import make_figures

from shrinkwarp import cli
from shrinkwarp.analysis.ensemble import CURVES
from shrinkwarp.analysis.pool import NO_DISTRIBUTIONS
from shrinkwarp.analysis.stats import read_stats

# three jobs of a small dynamic grid point, realisations 0-1, 2-4 and 5
JOBS = ((0, 2), (2, 3), (5, 1))
RUN = ["--radius", "5", "--rate", "1e-3", "--d-max", "0.45", "--seed", "3", "--quiet", "--no-plot"]
ANALYZE = ["--step", "0.002", "--bootstrap", "30", "--no-plot"]


@pytest.fixture(scope="module")
def jobs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("jobs")
    runs = []
    for first, samples in JOBS:
        runs.append(folder / f"point_s{first:05d}.h5")
        assert cli.main(["run", *RUN, "--first-sample", str(first), "--samples", str(samples),
                         "-o", str(runs[-1])]) == 0
    stats = []
    for run in runs:  # each job analysed alone, as on the machine where it ran
        stats.append(run.with_name(run.stem + "_stats.h5"))
        assert cli.main(["analyze", str(run), "-o", str(stats[-1]), *ANALYZE]) == 0
    together = folder / "together_stats.h5"
    assert cli.main(["analyze", *map(str, runs), "-o", str(together), *ANALYZE]) == 0
    return runs, stats, together


def test_pooled_statistics_equal_the_analysis_of_all_run_files(jobs, tmp_path, capsys):
    runs, stats, together = jobs
    grids = [len(read_stats(s)["curves"]["damage"]) for s in stats]
    assert len(set(grids)) > 1  # the jobs end at different smallest damages: the pool cuts to the shortest
    out = tmp_path / "pooled_stats.h5"
    assert cli.main(["pool", *map(str, stats), "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    a, b = read_stats(together), read_stats(out)
    assert b["attrs"]["samples"] == a["attrs"]["samples"] == 6
    assert set(b["curves"]) == set(a["curves"])
    for key in a["curves"]:
        np.testing.assert_array_equal(b["curves"][key], a["curves"][key], err_msg=key)
    assert set(b["per_realisation"]) == set(a["per_realisation"]) >= {*CURVES, "lattice_seed", "strain", "stop_reason"}
    for key, value in a["per_realisation"].items():
        np.testing.assert_array_equal(b["per_realisation"][key], value, err_msg=key)
    assert np.isfinite(a["critical"]["d_c"]) and len(a["critical"]["boot_d_c"]) == 30
    assert set(b["critical"]) == set(a["critical"])
    for key, value in a["critical"].items():
        np.testing.assert_array_equal(b["critical"][key], value, err_msg=key)
    params_a, params_b = json.loads(a["attrs"]["params_json"]), json.loads(b["attrs"]["params_json"])
    assert params_a == params_b
    # the runs are recorded relative to the pooled file's folder (found from there, wherever the
    # caller works), and the statistics files pooled by name
    from shrinkwarp.analysis.stats import resolve_source

    recorded = json.loads(b["attrs"]["sources_json"])
    assert [resolve_source(out, x, b["attrs"]) for x in recorded] == [r.resolve() for r in runs]
    assert not Path(recorded[0]).is_absolute()
    assert json.loads(b["attrs"]["pooled_from_json"]) == [s.name for s in stats]
    # runs that are not here (they stayed where the jobs ran) are named, to be found beside the file
    for run in runs:
        run.rename(run.with_suffix(".away"))
    try:
        assert cli.main(["pool", *map(str, stats), "-o", str(tmp_path / "away_stats.h5")]) == 0
    finally:
        for run in runs:
            run.with_suffix(".away").rename(run)
    away = read_stats(tmp_path / "away_stats.h5")
    assert json.loads(away["attrs"]["sources_json"]) == [r.name for r in runs]
    assert resolve_source(tmp_path / "away_stats.h5", runs[0].name, away["attrs"]) == tmp_path / runs[0].name
    assert b["distributions"] == [] and b["attrs"]["distributions_note"] == NO_DISTRIBUTIONS
    assert a["distributions"]  # ... which analyze of the run files has


def test_pool_refuses_what_does_not_pool(jobs, tmp_path, capsys):
    runs, stats, together = jobs
    out = tmp_path / "pooled_stats.h5"

    def refused(*files, match):
        assert cli.main(["pool", *map(str, files), "-o", str(out)]) == 2
        assert match in capsys.readouterr().err
        assert not out.exists()

    refused(stats[0], together, match="also in")  # realisations 0 and 1 twice
    refused(stats[0], stats[0], match="count twice")

    def changed(name, edit):
        path = tmp_path / name
        path.write_bytes(stats[1].read_bytes())
        with h5py.File(path, "r+") as f:
            edit(f)
        return path

    def params(f, **changes):
        f.attrs["params_json"] = json.dumps({**json.loads(f.attrs["params_json"]), **changes})

    refused(stats[0], changed("adh.h5", lambda f: params(f, adhesion=5.0)), match="adhesion = 5.0 differs")
    refused(stats[0], changed("step.h5", lambda f: f.attrs.modify("step", 0.01)), match="damage step")
    refused(stats[0], changed("boot.h5", lambda f: f["critical"].attrs.modify("n_boot", 10)), match="bootstrap")
    refused(stats[0], changed("old.h5", lambda f: f["per_realisation"].__delitem__("m_second")),
            match="no per-realisation m_second")
    refused(stats[0], runs[1], match="not a shrinkwarp statistics file")
    # the output may not be one of the inputs, nor a run file
    assert cli.main(["pool", *map(str, stats), "-o", str(stats[0])]) == 2
    assert cli.main(["pool", *map(str, stats), "-o", str(runs[0])]) == 2
    # a job's grid point with the batch parameters changed still pools (device, chunks)
    other = changed("dev.h5", lambda f: params(f, device="cuda:0", chunk_steps=500))
    assert cli.main(["pool", str(stats[0]), str(other), "-o", str(out)]) == 0


def test_make_figures_pools_the_statistics_of_a_point_without_run_files(jobs, tmp_path):
    """A folder of the jobs' statistics files alone (their runs stayed where they ran): the grid
    point is their pool, the same numbers as the analysis of the run files; a file whose
    realisations are also in another is left out, and the figures needing p(m) say it is missing."""
    import shutil

    _, stats, together = jobs
    folder = tmp_path / "stats_only"
    folder.mkdir()
    for s in stats:
        shutil.copy(s, folder)
    # a copy of the first job's statistics under another name: overlaps, is left out
    shutil.copy(stats[0], folder / "again_stats.h5")
    out = tmp_path / "figures"
    rc, stdout, stderr = make_figures([str(folder), "-o", str(out), "--only", "5,10"])
    text = stdout + stderr
    assert rc == 0, text
    # of the two copies of the first job's statistics, one is pooled and the other named as left out
    assert "pooled 3 statistics files" in text
    assert "left out: point_s00000_stats.h5 (realisations also in another)" in text
    pooled = read_stats(out / "stats" / "point_pooled_stats.h5")
    a = read_stats(together)
    np.testing.assert_array_equal(pooled["per_realisation"]["m_av"], a["per_realisation"]["m_av"])
    assert pooled["critical"]["d_c"] == a["critical"]["d_c"]
    assert (out / "fig05_average_mass.png").is_file()
    assert "Fig. 10: skipped" in text


def test_make_figures_pools_the_runs_here_with_the_statistics_of_other_jobs(jobs, tmp_path):
    """The run file of one job beside the statistics files of the others (analysed in earlier
    leases): the point is all six realisations, those of the run analysed here first."""
    import shutil

    runs, stats, together = jobs
    folder = tmp_path / "mixed"
    folder.mkdir()
    shutil.copy(runs[0], folder)
    for s in stats[1:]:
        shutil.copy(s, folder)
    out = tmp_path / "figures"
    rc, stdout, stderr = make_figures([str(folder), "-o", str(out), "--only", "5,10", "--bootstrap", "30"])
    text = stdout + stderr
    assert rc == 0, text
    assert "analysing 1 run file(s)" in text and "pooled 3 statistics files" in text
    pooled = read_stats(out / "stats" / "point_pooled_stats.h5")
    a = read_stats(together)
    np.testing.assert_array_equal(pooled["per_realisation"]["lattice_seed"], a["per_realisation"]["lattice_seed"])
    np.testing.assert_array_equal(pooled["curves"]["m_av"], a["curves"]["m_av"])
    assert "pooled from statistics files" in text  # why Fig. 10 has no p(m) there
    # analysed here with another bootstrap size than the jobs were: not pooled, and the note says why
    rc, stdout, stderr = make_figures([str(folder), "-o", str(tmp_path / "other"), "--only", "5"])
    text = stdout + stderr
    assert rc == 0 and "do not pool" in text and "bootstrap resamples" in text
