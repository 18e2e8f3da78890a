"""`shrinkwarp lean`: break logs without lattices and states give the statistics of the run file."""

import json
import runpy
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import make_figures

from shrinkwarp import cli
from shrinkwarp.analysis.stats import read_stats

RUN = ["--radius", "5", "--rate", "1e-3", "--d-max", "0.45", "--seed", "4", "--quiet", "--no-plot"]
ANALYZE = ["--step", "0.002", "--bootstrap", "30"]


def _equal(a, b, what):
    np.testing.assert_array_equal(b, a, err_msg=what)
    assert np.asarray(a).dtype == np.asarray(b).dtype, what


def _same_statistics(a, b, *, fitted=True):
    for group in ("curves", "per_realisation"):
        assert set(a[group]) == set(b[group]), group
        for key, value in a[group].items():
            _equal(value, b[group][key], f"{group}/{key}")
    assert set(a["critical"]) == set(b["critical"])
    for key, value in a["critical"].items():
        _equal(value, b["critical"][key], key)
    assert len(a["distributions"]) == len(b["distributions"]) > 0
    for da, db in zip(a["distributions"], b["distributions"]):
        assert set(da) == set(db)
        for key, value in da.items():
            _equal(value, db[key], key)
    # the fits and their bootstrap are compared too, not only histograms
    assert not fitted or any("power_law_tau" in d and "bootstrap_power_law_tau_err" in d for d in a["distributions"])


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
        assert path.stat().st_size < 0.4 * run.stat().st_size
        with h5py.File(path) as f:
            g = f["realisations"][sorted(f["realisations"])[0]]
            assert list(g["lattice"]) == ["cell_area"] and "snapshots" not in g and "final" not in g
            assert g["breaks"]["beam"].dtype == np.int32 and f.attrs["lean"]
    # one job, two pooled (with the pictures: the pattern drawn on the lattice rebuilt from its
    # seed), and a lean file pooled with a full one
    for sources, name in (([runs[0]], "one"), (runs, "both"), ([runs[0], lean[1]], "mixed")):
        full, slim = tmp_path / f"{name}_full_stats.h5", tmp_path / f"{name}_lean_stats.h5"
        assert cli.main(["analyze", *map(str, runs[: len(sources)]), "-o", str(full), *ANALYZE, "--no-plot"]) == 0
        leans = [lean[runs.index(r)] if r in runs else r for r in sources]
        assert cli.main(["analyze", *map(str, leans), "-o", str(slim), *ANALYZE]) == 0
        _same_statistics(read_stats(full), read_stats(slim), fitted=name != "one")
    assert (tmp_path / "both_lean_stats_pattern.png").stat().st_size > 10_000


def test_rebuilt_vertices_that_differ_do_not_change_the_masses(runs, tmp_path, monkeypatch):
    """A lattice rebuilt by another NumPy or SciPy may place its vertices otherwise in the last
    bits, and so its areas: the lean file's own areas keep the statistics those of the run."""
    import shrinkwarp.lattice as lattice_module

    lean = tmp_path / "lean.h5"
    assert cli.main(["lean", str(runs[1]), "-o", str(lean)]) == 0
    build = lattice_module.build_lattice
    calls = []

    def shifted(*args, **kwargs):
        calls.append(kwargs.get("seed"))
        lat = build(*args, **kwargs)
        area = np.array(lat.cell_area, dtype=float)
        area[10:12] += (0.05, -0.05)  # area moved between two cells: the same total
        object.__setattr__(lat, "cell_area", area)  # a frozen dataclass
        return lat

    monkeypatch.setattr(lattice_module, "build_lattice", shifted)
    assert not np.array_equal(shifted(5.0, delta=1.0, seed=1).cell_area, build(5.0, delta=1.0, seed=1).cell_area)
    a, b = tmp_path / "a_stats.h5", tmp_path / "b_stats.h5"
    assert cli.main(["analyze", str(runs[1]), "-o", str(a), *ANALYZE, "--no-plot"]) == 0
    calls.clear()
    assert cli.main(["analyze", str(lean), "-o", str(b), *ANALYZE, "--no-plot"]) == 0
    assert len(calls) == 2  # the two lattices of the job were rebuilt by the shifted builder
    _same_statistics(read_stats(a), read_stats(b), fitted=False)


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
    for key, value in (("lattice_topology_sha256", "0" * 64), ("lattice_num_cells", 7), ("lattice_seed", 12345)):
        bad = tmp_path / f"bad_{key}.h5"
        bad.write_bytes(lean.read_bytes())
        with h5py.File(bad, "r+") as f:
            f["realisations/00001"].attrs[key] = value
        capsys.readouterr()
        assert cli.main(["analyze", str(bad), "-o", str(tmp_path / "x_stats.h5"), "--no-plot"]) == 2
        assert "has not the cell graph the run had" in capsys.readouterr().err, key
    # a lean file of a lean file, or over its own run file: refused
    assert cli.main(["lean", str(lean), "-o", str(tmp_path / "again.h5")]) == 2
    assert "already a lean run file" in capsys.readouterr().err
    assert cli.main(["lean", str(runs[0]), "-o", str(runs[0])]) == 2
    assert "a file other than the run file" in capsys.readouterr().err


def test_patterns_of_a_lean_file_are_those_of_its_run(runs, tmp_path):
    """Figs. 3 and 4 draw undeformed cells coloured by fragment: the lattice rebuilt from the seed
    and the lean file's break log give the run file's pattern (no snapshots)."""
    from shrinkwarp.figures import read_pattern

    lean = tmp_path / "lean.h5"
    assert cli.main(["lean", str(runs[0]), "-o", str(lean)]) == 0
    for k in range(3):
        full, slim = read_pattern(runs[0], k), read_pattern(lean, k)
        for name in ("cell_centroid", "cell_vertex_start", "vertex_position", "cell_generator", "cell_area",
                     "beam_cells", "beam_width", "beam_edge", "break_order"):
            np.testing.assert_array_equal(getattr(slim, name), getattr(full, name), err_msg=name)
        np.testing.assert_allclose(slim.break_strain, full.break_strain, rtol=1e-6)  # float32 there
        assert (slim.radius, slim.adhesion, slim.index, slim.mode) == (full.radius, full.adhesion, full.index, full.mode)
        assert len(full.snapshot_damage) > 0 and len(slim.snapshot_damage) == 0
        d = 0.9 * full.final_damage
        np.testing.assert_array_equal(slim.intact_at(d), full.intact_at(d))
        assert slim.strain_at(d) == pytest.approx(full.strain_at(d), rel=1e-6)
    # a cell graph that is not the run's is refused, as for the statistics
    with h5py.File(lean, "r+") as f:
        g = f["realisations"][sorted(f["realisations"])[1]]
        g.attrs["lattice_topology_sha256"] = "0" * 64
    with pytest.raises(ValueError, match="not the cell graph the run had"):
        read_pattern(lean, 1)


def test_make_figures_draws_patterns_from_lean_runs(runs, tmp_path):
    folder = tmp_path / "lean_only"
    folder.mkdir()
    for run in runs:
        assert cli.main(["lean", str(run), "-o", str(folder / run.name)]) == 0
    rc, stdout, stderr = make_figures([str(folder), "-o", str(tmp_path / "figs"), "--only",
                                      "3,4,5,10", "--bootstrap", "30"])
    text = stdout + stderr
    assert rc == 0, text
    assert "analysing 2 run file(s)" in text and "Fig. 10: wrote" in text
    assert "Fig. 3: wrote" in text and "Fig. 4: wrote" in text
    assert (tmp_path / "figs" / "fig04_adhesion_patterns.png").stat().st_size > 10_000
    stats = read_stats(next((tmp_path / "figs" / "stats").glob("*_stats.h5")))
    assert stats["attrs"]["samples"] == 5
    assert [Path(x).name for x in json.loads(stats["attrs"]["sources_json"])] == [r.name for r in runs]


def test_make_figures_counts_a_job_once_beside_its_lean_file(runs, tmp_path):
    """``shrinkwarp lean RUN`` writes RUN_lean.h5 beside the run file: the full file counts, once,
    and draws the patterns."""
    import shutil

    folder = tmp_path / "both"
    folder.mkdir()
    for run in runs:
        shutil.copy(run, folder)
    assert cli.main(["lean", str(folder / runs[0].name)]) == 0  # -> job_s00000_lean.h5
    rc, stdout, stderr = make_figures([str(folder), "-o", str(tmp_path / "figs"), "--only",
                                      "3,5", "--bootstrap", "30"])
    text = stdout + stderr
    assert rc == 0, text
    assert "left out the lean run file(s) job_s00000_lean.h5" in text and "analysing 2 run file(s)" in text
    assert "Fig. 3: wrote" in text


def test_lattice_fingerprints_tell_machines_apart(tmp_path, capsys):
    """scripts/lattice_fingerprints.py: the same lattices built twice agree; a differing hash is named."""
    script = runpy.run_path(str(Path(__file__).resolve().parents[1] / "scripts" / "lattice_fingerprints.py"))
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert script["main"](["-o", str(a), "--radii", "4,6", "--samples", "2,1"]) == 0
    assert script["main"](["-o", str(b), "--radii", "4", "--samples", "2"]) == 0
    capsys.readouterr()
    assert script["main"](["--compare", str(a), str(b)]) == 0
    assert "2 lattices in both" in capsys.readouterr().out
    other = json.loads(b.read_text())
    other["lattices"]["R4_k1"]["cell_area"] = "0" * 64
    b.write_text(json.dumps(other))
    assert script["main"](["--compare", str(a), str(b)]) == 1
    assert "cell_area: 1 the same, differ: R4_k1" in capsys.readouterr().out
    c = tmp_path / "c.json"  # other radii only: nothing in common is not agreement
    assert script["main"](["-o", str(c), "--radii", "5", "--samples", "1"]) == 0
    capsys.readouterr()
    assert script["main"](["--compare", str(a), str(c)]) == 1
    assert "no lattice in common" in capsys.readouterr().out
