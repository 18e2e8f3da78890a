"""`shrinkwarp analyze` and `shrinkwarp percolate` end to end on small ensembles."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from shrinkwarp import cli
from shrinkwarp.analysis.stats import read_stats


@pytest.fixture(scope="module")
def perc_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("perc") / "perc.h5"
    assert cli.main(["percolate", "--radius", "12", "--samples", "8", "--seed", "5", "--quiet", "-o", str(path)]) == 0
    return path


def test_percolate_writes_the_run_layout(perc_file):
    with h5py.File(perc_file) as f:
        assert f.attrs["mode"] == "percolation" and f.attrs["complete"]
        g = f["realisations/00000"]
        nb = g.attrs["num_beams"]
        beams = g["breaks/beam"][()]
        assert len(beams) == np.ceil(0.9 * nb) and len(np.unique(beams)) == len(beams)
        np.testing.assert_array_equal(g["breaks/step"][()], np.arange(1, len(beams) + 1))


def test_analyze_writes_stats_and_pictures(perc_file, tmp_path, capsys):
    out = tmp_path / "stats.h5"
    assert cli.main(["analyze", str(perc_file), "-o", str(out), "--step", "0.005", "--bootstrap", "20"]) == 0
    stats = read_stats(out)
    curves, crit = stats["curves"], stats["critical"]
    assert stats["attrs"]["source_mode"] == "percolation" and stats["attrs"]["samples"] == 8
    # which realisation each row is: the lattice seeds of the run's rule, in file order
    from shrinkwarp.run import lattice_seed

    assert list(stats["per_realisation"]["lattice_seed"]) == [lattice_seed(5, k) for k in range(8)]
    assert curves["m_max"][0] == pytest.approx(1.0) and np.all(np.diff(curves["m_max"]) <= 1e-12)
    assert 0.55 < crit["d_c"] < 0.75 and crit["d_c_err"] > 0 and len(crit["boot_d_c"]) == 20
    # 0.5, 1 and 1.5 d_c by default; 1.5 d_c lies beyond d_max = 0.9 and is reported as skipped
    assert [round(d["damage"] / crit["d_c"], 6) for d in stats["distributions"]] == [0.5, 1.0]
    assert "skipped: beyond the smallest final damage" in capsys.readouterr().out
    # beside the fit from 2.5 cell masses, the power law on the range the KS distance chose
    fitted = [d for d in stats["distributions"] if "power_law_tau" in d]
    assert fitted and all("ks_power_law_tau" in d for d in fitted)
    for d in fitted:
        assert 2.5 <= d["ks_m_min"] <= d["fit_m_max"] / 4 and d["ks_n"] >= 50 and d["ks_candidates"] >= 1
        assert d["ks_bootstrap_power_law_tau_err"] > 0 and 0 < d["ks_distance"] < 1 and 0 <= d["ks_p_value"] <= 1
        assert d["ks_on_edge"] in (0, 1) and d["ks_bootstrap_failed"] == 0 and "CSN" in d["ks_rule"]
        assert d["ks_bootstrap_m_min_p16"] <= d["ks_bootstrap_m_min_p84"]
    for png in ("curves", "pm", "pattern"):
        assert (tmp_path / f"stats_{png}.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p: None, "no such file"),
        (lambda p: p.write_bytes(b"not hdf5 at all"), "not an HDF5 file"),
        (lambda p: h5py.File(p, "w").close(), "not a shrinkwarp run"),
    ],
)
def test_analyze_rejects_bad_files_with_one_line(tmp_path, capsys, make, message):
    bad = tmp_path / "bad.h5"
    make(bad)
    assert cli.main(["analyze", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err


def test_analyze_rejects_a_run_file_with_a_missing_group(perc_file, tmp_path, capsys):
    broken = tmp_path / "broken.h5"
    broken.write_bytes(perc_file.read_bytes())
    with h5py.File(broken, "a") as f:
        del f["realisations/00003/breaks"]
    assert cli.main(["analyze", str(broken)]) == 2
    err = capsys.readouterr().err
    assert "breaks is missing" in err and len(err.strip().splitlines()) == 1


def test_analyze_leaves_out_diverged_realisations(perc_file, tmp_path, capsys):
    marked = tmp_path / "marked.h5"
    marked.write_bytes(perc_file.read_bytes())
    with h5py.File(marked, "a") as f:
        f["realisations/00002"].attrs["stop_reason"] = "diverged"
    out = tmp_path / "marked_stats.h5"
    assert cli.main(["analyze", str(marked), "-o", str(out), "--bootstrap", "5", "--no-plot"]) == 0
    assert "left out 1 diverged realisation(s): 00002" in capsys.readouterr().err
    assert read_stats(out)["attrs"]["samples"] == 7
    assert json.loads(read_stats(out)["attrs"]["excluded_json"]) == ["00002"]
    from shrinkwarp.run import lattice_seed

    assert list(read_stats(out)["per_realisation"]["lattice_seed"]) == [lattice_seed(5, k) for k in (0, 1, 3, 4, 5, 6, 7)]


def test_analyze_of_an_ensemble_stopped_before_its_peak(tmp_path, capsys):
    """Percolation stopped at d = 0.55, before the peak of <M_av> near 2/3 (these 8 realisations'
    mean curve is highest at the end): no d_c (NaN, with a warning) instead of the grid's end
    with an error of 0; no p(m) at multiples of it; the pattern drawn at the end of the grid."""
    run, out = tmp_path / "short.h5", tmp_path / "short_stats.h5"
    assert cli.main(["percolate", "--radius", "12", "--samples", "8", "--seed", "1", "--d-max", "0.55", "--quiet",
                     "-o", str(run)]) == 0
    assert cli.main(["analyze", str(run), "-o", str(out), "--step", "0.01", "--bootstrap", "10"]) == 0
    captured = capsys.readouterr()
    assert "d_c = nan" in captured.out and "no peak inside the range" in captured.err
    crit = read_stats(out)["critical"]
    assert np.isnan(crit["d_c"]) and np.isnan(crit["d_c_err"]) and crit["d_c_on_edge"]
    assert crit["boot_on_edge"] > 0.5 and not read_stats(out)["distributions"]
    assert (tmp_path / "short_stats_pattern.png").stat().st_size > 10_000


def test_analyze_refuses_to_write_over_a_run_file(perc_file, tmp_path, capsys):
    """`analyze RUN -o RUN` (or -o another run file) would replace raw results by statistics."""
    run = tmp_path / "run.h5"
    run.write_bytes(perc_file.read_bytes())
    before = run.read_bytes()
    for target in (run, perc_file):
        assert cli.main(["analyze", str(run), "-o", str(target), "--bootstrap", "5", "--no-plot"]) == 2
        assert "not an existing run file" in capsys.readouterr().err
    assert run.read_bytes() == before
    # an existing statistics file is replaced as before
    out = tmp_path / "stats.h5"
    for _ in range(2):
        assert cli.main(["analyze", str(run), "-o", str(out), "--bootstrap", "5", "--no-plot"]) == 0


def test_analyze_pools_run_files_and_records_them_relative(perc_file, tmp_path, capsys):
    """Realisations 0-3 and 4-7 run apart, analysed together, are the eight of one run (same
    lattices, same rows, same d_c and bootstrap); --relative-sources names the runs from the
    statistics file's folder (the default), links followed (written through a linked folder, read
    from its target), which resolve_source turns back into the files; --absolute-sources names
    them as absolute paths."""
    runs = tmp_path / "runs"
    runs.mkdir()
    parts = [runs / "a.h5", runs / "b.h5"]
    for first, part in zip((0, 4), parts):
        assert cli.main(["percolate", "--radius", "12", "--samples", "4", "--first-sample", str(first), "--seed", "5",
                         "--quiet", "-o", str(part)]) == 0
    (tmp_path / "deep" / "stats").mkdir(parents=True)
    (tmp_path / "link").symlink_to(tmp_path / "deep" / "stats")
    one, both = tmp_path / "one.h5", tmp_path / "link" / "both.h5"
    common = ["--step", "0.005", "--bootstrap", "20", "--no-plot"]
    assert cli.main(["analyze", str(perc_file), "-o", str(one), "--absolute-sources", *common]) == 0
    assert cli.main(["analyze", *map(str, parts), "-o", str(both), *common]) == 0
    a, b = read_stats(one), read_stats(both)
    np.testing.assert_array_equal(a["per_realisation"]["lattice_seed"], b["per_realisation"]["lattice_seed"])
    np.testing.assert_array_equal(a["per_realisation"]["m_av"], b["per_realisation"]["m_av"])
    np.testing.assert_array_equal(a["critical"]["boot_d_c"], b["critical"]["boot_d_c"])
    assert b["attrs"]["samples"] == 8 and a["critical"]["d_c"] == b["critical"]["d_c"]
    from shrinkwarp.analysis.stats import resolve_source

    sources = json.loads(b["attrs"]["sources_json"])
    assert sources == ["../../runs/a.h5", "../../runs/b.h5"] and b["attrs"]["source"] == "../../runs/a.h5"
    assert b["attrs"]["sources_relative_to"] == "statistics folder"
    for where in (both, tmp_path / "deep" / "stats" / "both.h5"):
        assert [resolve_source(where, s, b["attrs"]) for s in sources] == [p.resolve() for p in parts]
        assert all(resolve_source(where, s, b["attrs"]).is_file() for s in sources)
    # beside its runs a statistics file names them bare
    beside = runs / "ab_stats.h5"
    assert cli.main(["analyze", *map(str, parts), "-o", str(beside), "--relative-sources", *common]) == 0
    assert json.loads(read_stats(beside)["attrs"]["sources_json"]) == ["a.h5", "b.h5"]
    # absolute on request; a relative name without the marker (older files, cut by hand) is
    # taken as recorded, from the caller's folder
    assert json.loads(a["attrs"]["sources_json"]) == [str(perc_file.resolve())]
    assert "sources_relative_to" not in a["attrs"]
    assert resolve_source(one, a["attrs"]["source"], a["attrs"]) == perc_file.resolve()
    assert resolve_source(both, "runs/x.h5", {}) == Path("runs/x.h5")
    # several run files need an output name
    capsys.readouterr()
    assert cli.main(["analyze", *map(str, parts), *common]) == 2
    assert "given (-o) when several run files are pooled" in capsys.readouterr().err


def test_stats_record_how_each_run_ended_and_when_it_reached_each_damage(perc_file, tmp_path):
    """Two run files pooled, one realisation marked diverged: per realisation left in, the
    statistics file keeps its run file's final step, damage, shrinkage and stop reason, and the
    shrinkage at each damage of the grid, which is that of the last break counted by the fragment
    curves there (counted here by a search over the break damages); a percolation file has no
    shrinkage, so neither has its statistics file."""
    common = ["--radius", "5", "--d-max", "0.35", "--rate", "4e-4", "--eps-max", "0.1", "--snapshot-damages", "",
              "--device", "cpu", "--no-plot", "--quiet"]
    runs = [tmp_path / "a.h5", tmp_path / "b.h5"]
    assert cli.main(["run", *common, "--samples", "2", "-o", str(runs[0])]) == 0
    assert cli.main(["run", *common, "--samples", "2", "--first-sample", "2", "-o", str(runs[1])]) == 0
    with h5py.File(runs[1], "r+") as f:  # rows must follow the realisations left in
        f["realisations"][sorted(f["realisations"])[0]].attrs["stop_reason"] = "diverged"
    out = tmp_path / "ab_stats.h5"
    assert cli.main(["analyze", *map(str, runs), "-o", str(out), "--step", "0.005", "--bootstrap", "5",
                     "--no-plot"]) == 0
    stats = read_stats(out)
    per, damage = stats["per_realisation"], stats["curves"]["damage"]
    groups = []
    for run in runs:
        with h5py.File(run) as f:
            groups += [(dict(g.attrs), g["breaks/strain"][()]) for _, g in sorted(f["realisations"].items())
                       if g.attrs["stop_reason"] != "diverged"]
    assert len(groups) == 3 and per["strain"].shape == (3, len(damage))
    for k, (attrs, strain) in enumerate(groups):
        assert per["lattice_seed"][k] == attrs["lattice_seed"] and per["final_step"][k] == attrs["final_step"]
        assert per["final_damage"][k] == attrs["final_damage"] and per["final_strain"][k] == attrs["final_strain"]
        assert per["stop_reason"][k] == attrs["stop_reason"] == "d_max"
        # breaks counted at d: those with i / N_B <= d (i = 1, 2, ...)
        counted = np.searchsorted(np.arange(1, len(strain) + 1) / attrs["num_beams"], damage + 1e-12, side="right")
        expected = np.where(counted > 0, strain[np.maximum(counted, 1) - 1], np.nan)
        np.testing.assert_array_equal(per["strain"][k], expected.astype(np.float32))  # stored in single precision
        reached = per["strain"][k][counted > 0]  # NaN before the first break only
        assert np.isnan(per["strain"][k, 0]) and len(reached) > 0.9 * len(damage) and np.all(np.diff(reached) >= 0)
        assert per["strain"][k, -1] <= np.float32(attrs["final_strain"])
    perc = tmp_path / "perc_stats.h5"
    assert cli.main(["analyze", str(perc_file), "-o", str(perc), "--step", "0.01", "--bootstrap", "5", "--no-plot"]) == 0
    per = read_stats(perc)["per_realisation"]
    assert len(per["final_step"]) == 8 and set(per["stop_reason"]) == {"d_max"}
    assert "strain" not in per and "final_strain" not in per
