"""`shrinkwarp lean`: break logs without lattices and states give the statistics of the run file."""

import contextlib
import io
import json
import runpy
from pathlib import Path

import h5py
import numpy as np
import pytest

from shrinkwarp import cli
from shrinkwarp.analysis.stats import read_stats

RUN = ["--radius", "5", "--rate", "1e-3", "--d-max", "0.45", "--seed", "4", "--quiet", "--no-plot"]
ANALYZE = ["--step", "0.002", "--bootstrap", "30"]


def _same_statistics(a, b):
    for group in ("curves", "per_realisation"):
        assert set(a[group]) == set(b[group]), group
        for key, value in a[group].items():
            np.testing.assert_array_equal(b[group][key], value, err_msg=f"{group}/{key}")
    assert set(a["critical"]) == set(b["critical"])
    for key, value in a["critical"].items():
        np.testing.assert_array_equal(b["critical"][key], value, err_msg=key)
    assert len(a["distributions"]) == len(b["distributions"]) > 0
    for da, db in zip(a["distributions"], b["distributions"]):
        assert set(da) == set(db)
        for key, value in da.items():
            np.testing.assert_array_equal(db[key], value, err_msg=key)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lean")
    out = []
    for first, samples in ((0, 3), (3, 2)):
        out.append(folder / f"job_s{first:05d}.h5")
        assert cli.main(["run", *RUN, "--first-sample", str(first), "--samples", str(samples), "-o", str(out[-1])]) == 0
    return out


def test_lean_run_gives_the_statistics_of_the_run_file(runs, tmp_path, capsys):
    lean = [tmp_path / r.name.replace(".h5", "_lean.h5") for r in runs]
    for run, path in zip(runs, lean):
        assert cli.main(["lean", str(run), "-o", str(path)]) == 0
        assert "wrote" in capsys.readouterr().out
        assert path.stat().st_size < 0.3 * run.stat().st_size
        with h5py.File(path) as f:
            g = f["realisations"][sorted(f["realisations"])[0]]
            assert "lattice" not in g and "snapshots" not in g and "final" not in g
            assert g["breaks"]["beam"].dtype == np.int32 and f.attrs["lean"]
    # one job, with its pictures (the pattern from the lattice rebuilt from its seed), and two pooled
    for sources, name in (([runs[0]], "one"), (runs, "both")):
        full, slim = tmp_path / f"{name}_full_stats.h5", tmp_path / f"{name}_lean_stats.h5"
        assert cli.main(["analyze", *map(str, sources), "-o", str(full), *ANALYZE, "--no-plot"]) == 0
        leans = [lean[runs.index(r)] for r in sources]
        assert cli.main(["analyze", *map(str, leans), "-o", str(slim), *ANALYZE]) == 0
        _same_statistics(read_stats(full), read_stats(slim))
    assert (tmp_path / "both_lean_stats_pattern.png").stat().st_size > 10_000


def test_percolation_lean_file(tmp_path):
    run, lean = tmp_path / "perc.h5", tmp_path / "perc_lean.h5"
    assert cli.main(["percolate", "--radius", "8", "--samples", "3", "--quiet", "-o", str(run)]) == 0
    assert cli.main(["lean", str(run), "-o", str(lean)]) == 0
    a, b = tmp_path / "a_stats.h5", tmp_path / "b_stats.h5"
    assert cli.main(["analyze", str(run), "-o", str(a), *ANALYZE, "--no-plot"]) == 0
    assert cli.main(["analyze", str(lean), "-o", str(b), *ANALYZE, "--no-plot"]) == 0
    _same_statistics(read_stats(a), read_stats(b))


def test_a_lattice_that_is_not_the_runs_is_refused(runs, tmp_path, capsys):
    lean = tmp_path / "lean.h5"
    assert cli.main(["lean", str(runs[0]), "-o", str(lean)]) == 0
    for key, value in (("lattice_topology_sha256", "0" * 64), ("lattice_area_sum", 1.0), ("lattice_seed", 12345)):
        bad = tmp_path / f"bad_{key}.h5"
        bad.write_bytes(lean.read_bytes())
        with h5py.File(bad, "r+") as f:
            f["realisations/00001"].attrs[key] = value
        capsys.readouterr()
        assert cli.main(["analyze", str(bad), "-o", str(tmp_path / "x_stats.h5"), "--no-plot"]) == 2
        assert "is not the one the run had" in capsys.readouterr().err, key
    # a lean file of a lean file, or over its own run file: refused
    assert cli.main(["lean", str(lean), "-o", str(tmp_path / "again.h5")]) == 2
    assert "already a lean run file" in capsys.readouterr().err
    assert cli.main(["lean", str(runs[0]), "-o", str(runs[0])]) == 2


def test_make_figures_skips_patterns_of_a_lean_run(runs, tmp_path):
    folder = tmp_path / "lean_only"
    folder.mkdir()
    for run in runs:
        assert cli.main(["lean", str(run), "-o", str(folder / run.name)]) == 0
    script = Path(__file__).resolve().parents[1] / "scripts" / "make_figures.py"
    log = io.StringIO()
    with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        rc = runpy.run_path(str(script))["main"]([str(folder), "-o", str(tmp_path / "figs"), "--only", "3,4,5,10",
                                                  "--bootstrap", "30"])
    text = log.getvalue()
    assert rc == 0, text
    assert "analysing 2 run file(s)" in text and "Fig. 10: wrote" in text
    assert "Fig. 3: skipped" in text and "is lean" in text
    stats = read_stats(next((tmp_path / "figs" / "stats").glob("*_stats.h5")))
    assert stats["attrs"]["samples"] == 5
    assert [Path(x).name for x in json.loads(stats["attrs"]["sources_json"])] == [r.name for r in runs]
