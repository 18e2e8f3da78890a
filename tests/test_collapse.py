"""`shrinkwarp collapse` end to end on small percolation ensembles."""

import json

import pytest

from shrinkwarp import cli


@pytest.fixture(scope="module")
def stats_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("collapse")
    paths = []
    for radius in (8, 12, 16):
        run = root / f"perc{radius}.h5"
        stats = root / f"perc{radius}_stats.h5"
        assert cli.main(["percolate", "--radius", str(radius), "--samples", "30", "--quiet", "-o", str(run)]) == 0
        assert cli.main(["analyze", str(run), "-o", str(stats), "--step", "0.005", "--bootstrap", "10", "--no-plot"]) == 0
        paths.append(stats)
    return paths


def test_collapse_table_json_and_picture(stats_files, tmp_path, capsys):
    out = tmp_path / "collapse.json"
    assert cli.main(["collapse", *map(str, stats_files), "--bootstrap", "2", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("order collapse", "susceptibility collapse", "joint collapse", "d_c(inf)", "exact 2D percolation"):
        assert word in text
    result = json.loads(out.read_text())
    joint = result["fits"]["joint"]["params"]
    assert set(joint) == {"d_c", "inv_nu", "beta_nu", "gamma_nu"}
    assert 0.55 < joint["d_c"] < 0.75  # percolation of the cell graph: about 2/3
    assert 0.3 < joint["inv_nu"] < 1.5 and 1.0 < joint["gamma_nu"] < 2.5
    assert set(result["bootstrap"]["joint"]) >= {"d_c", "nu", "beta", "gamma"}
    assert result["dc_shift"] is not None
    assert out.with_suffix(".png").stat().st_size > 10_000


def test_collapse_rejects_one_radius(stats_files, capsys):
    assert cli.main(["collapse", str(stats_files[0]), str(stats_files[0])]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "different radii" in err


def test_collapse_rejects_a_run_file(tmp_path, capsys):
    run = tmp_path / "run.h5"
    assert cli.main(["percolate", "--radius", "4", "--samples", "2", "--quiet", "-o", str(run)]) == 0
    assert cli.main(["collapse", str(run), str(run)]) == 2
    assert "not a shrinkwarp statistics file" in capsys.readouterr().err


def test_a_size_without_d_c_stays_out_of_the_window_and_the_shift_fits(stats_files):
    """A size whose <M_av> peaks at the end of its grid has d_c = NaN: the collapses still take
    its curves, the window and the d_c(R) fits do not take its d_c (before: a NaN window)."""
    import dataclasses

    import numpy as np

    from shrinkwarp.analysis.collapse import collapse_analysis, load_scaling_data

    data = load_scaling_data(stats_files)
    full = collapse_analysis(data, n_boot=0, grid=5)
    assert full["dc_shift"] is not None and np.isfinite(full["dc_shift_fixed"][0])
    lost = dataclasses.replace(data, d_c=np.array([data.d_c[0], np.nan, data.d_c[2]]),
                               d_c_err=np.array([data.d_c_err[0], np.nan, data.d_c_err[2]]))
    result = collapse_analysis(lost, n_boot=0, grid=5)
    assert result["window"] == pytest.approx((min(data.d_c[[0, 2]]) - 0.1, max(data.d_c[[0, 2]]) + 0.1))
    assert result["dc_shift"] is None and np.isnan(result["dc_shift_fixed"][0])  # two sizes left: no fit
    assert 0.55 < result["fits"]["joint"].d_c < 0.75
    with pytest.raises(ValueError, match="no size has a d_c"):
        collapse_analysis(dataclasses.replace(data, d_c=np.full(3, np.nan)), n_boot=0, grid=5)
