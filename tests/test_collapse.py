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
    assert cli.main(["collapse", *map(str, stats_files), "--bootstrap", "2", "--profile", "3", "-o", str(out)]) == 0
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


def test_collapse_profiles_the_joint_fit_along_d_c(stats_files, tmp_path, capsys):
    """``--profile N``: N values over the d_c box and the joint fit's own d_c, the lowest P_b of
    the profile that of the joint fit (within 1 %), two intervals around it; 0: none; 1 refused."""
    import numpy as np

    out = tmp_path / "c.json"
    assert cli.main(["collapse", *map(str, stats_files), "--bootstrap", "0", "--profile", "6", "--no-plot",
                     "-o", str(out)]) == 0
    assert "joint P_b along d_c" in capsys.readouterr().out
    result = json.loads(out.read_text())
    prof, joint = result["profile"], result["fits"]["joint"]
    values, q = np.array(prof["values"]), np.array(prof["quality"])
    assert prof["parameter"] == "d_c" and len(values) in (6, 7) and np.all(np.diff(values) > 0)
    assert joint["params"]["d_c"] in values and len(q) == len(values) == len(prof["inv_nu"])
    assert q.min() <= 1.01 * joint["quality"]
    assert len(set(prof["inv_nu"])) > 1 and len(prof["on_edge"]) == len(values)  # 1/nu refitted at each d_c
    for rise in ("0.01", "0.05"):
        low, high = prof["intervals"][rise]["d_c"]
        assert values[0] <= low <= joint["params"]["d_c"] <= high <= values[-1]
    assert cli.main(["collapse", *map(str, stats_files), "--bootstrap", "0", "--profile", "0", "--no-plot",
                     "-o", str(out)]) == 0
    assert "joint P_b along" not in capsys.readouterr().out and json.loads(out.read_text())["profile"] is None
    assert cli.main(["collapse", *map(str, stats_files), "--profile", "1", "-o", str(out)]) == 2
    assert "profile" in capsys.readouterr().err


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


def test_derived_errors_of_nu_beta_gamma():
    """nu from the ends of the 1/nu interval (inf where it reaches 0), beta and gamma in
    quadrature; an infinite error stays infinite, beta/nu = 0 gives finite errors, not NaN."""
    import numpy as np

    from shrinkwarp.analysis.collapse import _derived_errors
    from shrinkwarp.analysis.scaling import CollapseFit

    def fit(inv_errors, b=0.1, b_errors=(0.01, 0.02)):
        return CollapseFit(d_c=0.6, inv_nu=0.75, exponent=b, quality=0.1, kind="order",
                           errors={"d_c": (0.001, 0.001), "inv_nu": inv_errors, "beta_nu": b_errors})

    nu, (lo, hi) = _derived_errors(fit((0.05, 0.1)))["nu"]
    assert nu == pytest.approx(4 / 3) and lo == pytest.approx(4 / 3 - 1 / 0.85) and hi == pytest.approx(1 / 0.7 - 4 / 3)
    beta, (blo, bhi) = _derived_errors(fit((0.05, 0.1)))["beta"]
    assert beta == pytest.approx(0.1 * 4 / 3)
    assert blo == pytest.approx(np.hypot(4 / 3 * 0.01, 0.1 * lo)) and bhi == pytest.approx(np.hypot(4 / 3 * 0.02, 0.1 * hi))
    # the 1/nu interval reaching 0 (its minus error inf, or larger than 1/nu): nu and beta unbounded above
    for minus in (np.inf, 0.8):
        d = _derived_errors(fit((minus, 0.1)))
        assert d["nu"][1][1] == np.inf and d["beta"][1][1] == np.inf
        assert d["nu"][1][0] == pytest.approx(4 / 3 - 1 / 0.85)
    # beta/nu = 0 at the lower edge of its box: beta = 0 with finite errors from beta/nu alone
    beta, (blo, bhi) = _derived_errors(fit((0.05, 0.1), b=0.0, b_errors=(0.0, 0.03)))["beta"]
    assert beta == 0 and blo == 0 and bhi == pytest.approx(4 / 3 * 0.03)
    beta, (blo, bhi) = _derived_errors(fit((np.inf, 0.1), b=0.0, b_errors=(0.0, 0.03)))["beta"]
    assert bhi == pytest.approx(4 / 3 * 0.03)  # 0 * inf: no contribution


def test_fixed_limit_shift_without_a_power_law_is_no_fit():
    """The paper's Fig. 9 fit with d_c(inf) from the collapse: bond percolation's d_c(R), flat
    within errors and on both sides of d_c(inf), ran (unbounded) to 1/nu = 8.4 with NaN errors;
    at a bound of 1/nu it is no fit. Shifts that follow a power law are fitted."""
    from types import SimpleNamespace

    import numpy as np

    from shrinkwarp.analysis.collapse import _shift_with_fixed_limit

    sizes = np.array([30.0, 60.0, 90.0, 120.0, 240.0])
    flat = SimpleNamespace(sizes=sizes, d_c=np.array([0.6620, 0.6541, 0.6602, 0.6572, 0.6586]),
                           d_c_err=np.array([0.0063, 0.0036, 0.0016, 0.0017, 0.0008]))
    assert np.all(np.isnan(_shift_with_fixed_limit(flat, 0.6603)))
    shifted = SimpleNamespace(sizes=sizes, d_c=0.15 + 0.9 * sizes ** -0.75, d_c_err=np.full(5, 1e-4))
    a, a_err, x, x_err = _shift_with_fixed_limit(shifted, 0.15)
    assert a == pytest.approx(0.9, rel=1e-4) and x == pytest.approx(0.75, rel=1e-4) and 0 < x_err < 0.01
