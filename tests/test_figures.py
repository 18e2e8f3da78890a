"""The figure layer: every paper figure drawn from a tiny campaign by scripts/make_figures.py."""

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from figure_data import make_tiny_campaign
from helpers import MAKE_FIGURES, make_figures

from shrinkwarp import cli, figures
from shrinkwarp.analysis.stats import read_stats, resolve_source

def crack_field_json(adhesions=(0.001, 0.08, 5.0)):
    """A crack-field result as `shrinkwarp crack-field` describes it: per adhesion x, mean, err, A, A_err; kappa."""
    out = {"adhesions": {}, "kappa": 0.3, "kappa_err": 0.04}
    x = np.arange(1.0, 30.0, 2.0)
    for a in adhesions:
        amplitude = 0.7 * a**-0.3
        out["adhesions"][f"{a:g}"] = {"x": x.tolist(), "mean": (amplitude / x + 1).tolist(),
                                      "err": (0.02 * np.ones_like(x)).tolist(), "A": amplitude, "A_err": 0.05}
    return out


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    root = make_tiny_campaign(tmp_path_factory.mktemp("campaign"))
    (root / "crack_field.json").write_text(json.dumps(crack_field_json()))
    return root


@pytest.fixture(scope="module")
def drawn(campaign, tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    rc, stdout, stderr = make_figures([campaign, "-o", out, "--step", "0.005",
                                       "--bootstrap", "10", "--dpi", "60"])
    assert rc == 0, stdout + stderr
    return out, stdout


def _nontrivial(png: Path):
    import matplotlib.image as mpimg

    assert png.is_file(), f"{png.name} was not written"
    assert png.stat().st_size > 5000, f"{png.name} is only {png.stat().st_size} bytes"
    rgb = mpimg.imread(png)[..., :3].reshape(-1, 3)
    colours = np.unique((rgb * 255).astype(np.uint8), axis=0)
    assert len(colours) > 20, f"{png.name} has {len(colours)} colours: next to blank"


def test_every_figure_is_drawn(drawn):
    out, stdout = drawn
    for number, name in MAKE_FIGURES["FIGURES"].items():
        _nontrivial(out / f"{name}.png")
        assert f"Fig. {number}: wrote" in stdout
    assert "skipped" not in stdout
    # the tiny curves have <M_av> = 0 (no fragment yet) within 0.04 of d_c, which a log collapse
    # cannot take: the window is narrowed, and it says so
    assert "collapse of adhesion0.08: half-window narrowed to" in stdout


def test_comparison_table_next_to_the_paper(drawn):
    out, stdout = drawn
    table = (out / "comparison.md").read_text()
    assert table.strip() in stdout
    assert "| d_c(R = 8) (paper: R = 120) | 0.08 |" in table and "| 0.171 |" in table
    for row in ("| d_c(inf), joint collapse of R = 5, 6, 8 | 0.08 |", "| 1/nu | 0.08 |", "| beta/nu | 1 |", "| gamma/nu | 1 |",
                "| 1/nu | bond percolation (this lattice) |", "| tau (p(m) below d_c) | 0.08 |"):
        assert row in table
    assert json.loads((out / "collapse_adhesion0.08.json").read_text())["sizes"] == [5.0, 6.0, 8.0]


def test_grid_points_use_the_statistics_that_cover_them_and_pool_jobs(campaign, drawn):
    out, _ = drawn
    # R = 5 at 0.08 was analysed beside its run file: used as it is, not redone
    assert not (out / "stats" / "tiny_adhesion0.08_radius5_stats.h5").exists()
    # R = 8 at 0.08 is two jobs: analysed together
    stats_path = out / "stats" / "tiny_adhesion0.08_radius8_stats.h5"
    pooled = read_stats(stats_path)
    assert pooled["attrs"]["samples"] == 4
    sources = json.loads(pooled["attrs"]["sources_json"])
    assert len(sources) == 2
    # named relative to the statistics folder (no machine's path in a file that may be committed),
    # and they lead back to the campaign's run files
    assert pooled["attrs"]["sources_relative_to"] == "statistics folder"
    for source in sources:
        assert not Path(source).is_absolute()
        assert resolve_source(stats_path, source, pooled["attrs"]).is_file()
    again, stdout2, _ = make_figures([campaign, "-o", out, "--only", "1", "--step", "0.005"])
    assert again == 0 and "reused" in stdout2 and "analysing" not in stdout2


def test_pooled_jobs_equal_one_big_run(tmp_path):
    # percolation: the same realisations as one run of 4 or as two jobs of 2 (first_sample offsets)
    from shrinkwarp.analysis.stats import analyze_run

    whole, a, b = tmp_path / "whole.h5", tmp_path / "a.h5", tmp_path / "b.h5"
    for path, first, count in ((whole, 0, 4), (a, 0, 2), (b, 2, 2)):
        assert cli.main(["percolate", "--radius", "6", "--samples", str(count), "--first-sample", str(first),
                         "--quiet", "-o", str(path)]) == 0
    one = analyze_run(whole, step=0.01, n_boot=5)
    two = analyze_run([a, b], step=0.01, n_boot=5)
    np.testing.assert_array_equal(one.curves.m_av, two.curves.m_av)
    assert one.critical.d_c == two.critical.d_c
    from shrinkwarp.analysis.load import load_runs
    from shrinkwarp.io import RunFileError

    with pytest.raises(RunFileError, match="count twice"):
        load_runs([a, a])


def test_clear_errors(tmp_path, campaign):
    rc, _, err = make_figures([tmp_path / "nowhere", "-o", tmp_path / "o"])
    assert rc == 2 and "no such file or folder" in err
    foreign = tmp_path / "foreign.h5"
    import h5py

    with h5py.File(foreign, "w") as f:
        f.attrs["format"] = "something.else"
    rc, _, err = make_figures([foreign, "-o", tmp_path / "o"])
    assert rc == 2 and "neither a shrinkwarp run file nor a statistics file" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, _, err = make_figures([empty, "-o", tmp_path / "o"])
    assert rc == 2 and "no run, statistics or crack-field files" in err
    # two parameter sets at one grid point (here percolation runs to different d_max)
    for d_max, name in (("0.5", "p1.h5"), ("0.9", "p2.h5")):
        assert cli.main(["percolate", "--radius", "5", "--samples", "2", "--d-max", d_max, "--quiet",
                         "-o", str(tmp_path / name)]) == 0
    rc, _, err = make_figures([tmp_path / "p1.h5", tmp_path / "p2.h5", "-o", tmp_path / "o"])
    assert rc == 2 and "differ in d_max" in err
    rc, _, err = make_figures([campaign, "-o", tmp_path / "o", "--only", "12"])
    assert rc == 2 and "--only" in err


def test_skips_what_has_no_data(tmp_path):
    path = tmp_path / "cf.json"
    path.write_text(json.dumps(crack_field_json()))
    rc, stdout, _ = make_figures([path, "-o", tmp_path / "o"])
    assert rc == 0
    assert "Fig. 1: wrote" in stdout and "Fig. 2: wrote" in stdout
    assert "Fig. 7: skipped: no adhesion with statistics of two radii or more" in stdout
    assert "Fig. 3: skipped: no simulation statistics" in stdout


def test_crack_field_figure_is_tolerant():
    from matplotlib.figure import Figure

    # a list layout, nested profile and fit, no kappa (fitted here), one entry without a profile
    data = {"profiles": [
        {"adhesion": 0.01, "profile": {"x": [1, 2, 4], "mean": [2.0, 1.5, 1.2]}, "fit": {"A": 1.0}},
        {"adhesion": 1.0, "A": 0.4, "A_err": 0.1},
    ]}
    entries, summary = figures.crack_field_entries(data)
    assert [e["adhesion"] for e in entries] == [0.01, 1.0] and not np.isfinite(summary["kappa"])
    fig = figures.fig2_crack_field(data, Figure())
    assert any("fitted here" in t.get_text() for ax in fig.axes for t in ax.get_legend().get_texts())
    with pytest.raises(ValueError, match="no force profile"):
        figures.fig2_crack_field({"kappa": 0.3}, Figure())
    # the layout the crack-field experiment writes as this is made: a list of adhesions, the profile
    # nested with "error", NaN written as null, kappa as a dict of the exponent fit
    data = {"adhesions": [{"adhesion": a, "A": 0.7 * a**-0.3, "A_err": None,
                           "profile": {"x": [0.5, 1.5, None, 3.5], "mean": [2.0, 1.4, None, 1.1],
                                       "error": [0.1, None, None, 0.05]}} for a in (0.001, 0.08, 5.0)],
            "kappa": {"kappa": 0.3, "kappa_err": 0.02, "prefactor": 0.7, "prefactor_err": 0.01, "points": 3},
            "kappa_error": None, "paper": {"A": {"0.001": 3.1, "5.0": 0.25}, "kappa": 0.3}}
    entries, summary = figures.crack_field_entries(data)
    assert len(entries) == 3 and summary == {"kappa": 0.3, "kappa_err": 0.02, "prefactor": 0.7}
    assert np.isnan(entries[0]["mean"][2]) and np.isnan(entries[0]["A_err"])
    figures.fig2_crack_field(data, Figure())


def test_collapse_inset_goes_where_the_curves_are_not():
    from matplotlib.figure import Figure

    ax = Figure().add_subplot(1, 1, 1)
    ax.set_xlim(0, 1)
    ax.set_yscale("log")
    ax.set_ylim(1e-3, 1e3)
    # a curve through the upper left corner only: its points lie at axes fractions x < 0.5, y > 0.6
    x = np.linspace(0.0, 0.45, 50)
    curve = (x, 10 ** (0.6 * 6 - 3 + x))
    order = figures._emptiest_corners(ax, [curve], "upper left")
    assert order[0] != "upper left" and order[-1] == "upper left"
    assert figures._emptiest_corners(ax, [curve], "lower right")[0] == "lower right"
    # nothing drawn (and values a log axis cannot show): the preferred corner
    assert figures._emptiest_corners(ax, [(x, np.zeros_like(x))], "upper left")[0] == "upper left"
    # limits left to autoscale (still pending when the corners are chosen): a rising diagonal
    ax = Figure().add_subplot(1, 1, 1)
    ax.plot(10 * x, 100 + x)
    assert figures._emptiest_corners(ax, [(10 * x, 100 + x)], "lower left")[:2] == ["upper left", "lower right"]
    # what counts is the length of line in a corner, not its number of points: a long straight
    # stretch through the lower right outweighs a short, finely sampled wiggle in the upper left
    ax = Figure().add_subplot(1, 1, 1)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    long_line = ([0.6, 0.95], [0.15, 0.45])
    wiggle = (np.linspace(0.2, 0.3, 60), 0.8 + 0.002 * np.sin(np.arange(60)))
    assert figures._emptiest_corners(ax, [long_line, wiggle], "upper left")[2:] == ["upper left", "lower right"]
    # a NaN, or a value a log axis cannot show, breaks the line: no segment bridges it
    for y in ([0.97, np.nan, 0.05], [0.97, 0.0, 0.05]):
        ax.set_yscale("log" if y[1] == 0 else "linear")
        ax.set_ylim(0.01 if y[1] == 0 else 0, 1)
        gap = ([0.05, 0.5, 0.97], y)
        assert figures._emptiest_corners(ax, [gap], "lower right")[0] == "lower right"
        assert figures._emptiest_corners(ax, [gap], "upper left")[0] == "upper left"
    # a band that runs off the bottom of a log axis below a curve that passes between the corners:
    # the curve alone leaves every corner empty, the band covers the lower left
    ax = Figure().add_subplot(1, 1, 1)
    x = np.linspace(0.0, 0.45, 20)
    # at axes fraction 0.523, its band's upper edge (twice the curve) at 0.548: above the lower
    # corners (up to 0.52), below the upper ones (from 0.55)
    y = np.full_like(x, 10 ** (0.523 * 12 - 6))
    figures._band(ax, x, y, 1.0001 * y, colour="C0", label="y", log=True)
    ax.set_xlim(0, 1)
    ax.set_yscale("log")
    ax.set_ylim(1e-6, 1e6)
    assert figures._emptiest_corners(ax, [(x, y)], "lower left")[0] == "lower left"
    order = figures._emptiest_corners(ax, [(x, y)], "lower left", bands=ax.collections)
    assert order == ["upper left", "upper right", "lower right", "lower left"]


def test_critical_shift_drawn_for_an_approach_from_below():
    """Fig. 9 on log axes: d_c(R) rising towards d_c(inf) (as at adhesion 5, R = 30 and 60) is
    drawn as |d_c(R) - d_c(inf)| with open markers, the fit line as |A| R^(-1/nu)."""
    from matplotlib.figure import Figure

    result = {"fits": {"joint": {"params": {"d_c": 0.4647, "inv_nu": 0.88}}},
              "sizes": [30.0, 60.0, 90.0], "d_c_of_R": [0.430, 0.452, np.nan], "d_c_err_of_R": [0.005, 0.004, 0.01],
              "dc_shift_fixed_limit": {"A": -0.7, "A_err": 0.1, "inv_nu": 0.88, "inv_nu_err": 0.05}}
    ax = figures.fig9_critical_shift(result, Figure()).axes[0]
    points = [c for c in ax.containers]  # the errorbar containers: one, of the open markers
    assert len(points) == 1
    line = points[0].lines[0]
    assert line.get_markerfacecolor() == "none"
    np.testing.assert_allclose(line.get_ydata(), [0.4647 - 0.430, 0.4647 - 0.452])
    fit = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-" and len(ln.get_xdata()) == 50][0]
    np.testing.assert_allclose(fit.get_ydata()[0], 0.7 * 30.0 ** -0.88)
    assert "open" in " ".join(t.get_text() for t in ax.get_legend().get_texts())
    assert "R = 90" in ax.get_title()  # no d_c there
    # one size above, one below: a filled and an open set
    result["d_c_of_R"] = [0.480, 0.452, 0.47]
    ax = figures.fig9_critical_shift(result, Figure()).axes[0]
    faces = sorted(str(c.lines[0].get_markerfacecolor()) for c in ax.containers)
    assert len(faces) == 2 and "none" in faces and ax.get_title() == "shifts of both signs"
    result["d_c_of_R"] = [0.4647, np.nan, np.nan]
    with pytest.raises(ValueError, match="no radius"):
        figures.fig9_critical_shift(result, Figure())


def test_fig11_sets_a_collapse_of_two_radii_apart():
    """Fig. 11: an adhesion whose collapse has only two radii is drawn in grey diamonds, labelled,
    and the others as before, each at its own adhesion."""
    from matplotlib.figure import Figure

    def result(sizes, inv_nu):
        return {"fits": {"joint": {"params": {"d_c": 0.3, "inv_nu": inv_nu, "beta_nu": 0.1, "gamma_nu": 1.6},
                                   "errors_1pct": {"inv_nu": [0.01, 0.02]}}}, "sizes": sizes}

    fig = figures.fig11_exponents({0.3: result([30.0, 60.0], 0.6), 1.0: result([30.0, 60.0, 90.0], 0.62),
                                   5.0: result([30.0, 60.0, 90.0, 120.0], 0.86)}, Figure(), derived=False)
    ax = fig.axes[0]
    sets = {c.get_label(): c.lines[0] for c in ax.containers}
    assert set(sets) == {"this work", "two radii only"}
    np.testing.assert_allclose(sets["two radii only"].get_xdata(), [0.3])
    np.testing.assert_allclose(sets["two radii only"].get_ydata(), [0.6])
    assert sets["two radii only"].get_marker() == "D"
    np.testing.assert_allclose(sets["this work"].get_xdata(), [1.0, 5.0])
    np.testing.assert_allclose(sets["this work"].get_ydata(), [0.62, 0.86])
    assert "two radii only" in [t.get_text() for t in ax.get_legend().get_texts()]
    # a result without sizes is drawn as a full one; with only two-radius ones "this work" is not in the legend
    ax = figures.fig11_exponents({1.0: {"fits": result([], 0.62)["fits"]}}, Figure(), derived=False).axes[0]
    assert [c.get_label() for c in ax.containers] == ["this work"]
    ax = figures.fig11_exponents({0.3: result([30.0, 60.0], 0.6)}, Figure(), derived=False).axes[0]
    assert "this work" not in [t.get_text() for t in ax.get_legend().get_texts()]


def test_fig5_breaks_a_radius_line_at_an_adhesion_it_lacks():
    """Fig. 5 (b): R = 90 measured at 0.08 and 5 but not at 1, where R = 30 was: its line has a gap
    at 1 instead of running from 0.08 to 5 as if it had passed there."""
    from matplotlib.figure import Figure

    def point(radius, adhesion, d_c):
        damage = np.linspace(0.0, 0.5, 11)
        return {"attrs": {"radius": radius, "adhesion": adhesion},
                "curves": {"damage": damage, "m_av_m0": np.full(11, 0.01), "m_av_m0_err": np.full(11, 0.001)},
                "critical": {"d_c": d_c, "d_c_err": 0.005}}

    data = [point(30, 0.08, 0.19), point(30, 1.0, 0.29), point(30, 5.0, 0.44),
            point(90, 0.08, 0.22), point(90, 5.0, 0.45)]

    def lines_of(data):
        ax_b = figures.fig5_average_mass(data, Figure()).axes[1]
        return {c.get_label(): c.lines[0] for c in ax_b.containers}

    def data_of(line):
        return np.asarray(line.get_xdata(), dtype=float), np.asarray(line.get_ydata(), dtype=float)

    lines = lines_of(data)
    np.testing.assert_allclose(data_of(lines["R = 30"])[1], [0.19, 0.29, 0.44])
    x, y = data_of(lines["R = 90"])
    np.testing.assert_allclose(x, [0.08, 1.0, 5.0])
    np.testing.assert_allclose(y, [0.22, np.nan, 0.45])  # the gap at 1
    # an adhesion that differs in the last bits is the same adhesion (no second gap)
    data[3]["attrs"]["adhesion"] = 0.1 * 0.8
    x, y = data_of(lines_of(data)["R = 90"])
    np.testing.assert_allclose(y, [0.22, np.nan, 0.45])
    del data[0]["attrs"]["adhesion"]
    with pytest.raises(ValueError, match="adhesion"):
        figures.fig5_average_mass(data, Figure())


def test_log_band_reaches_below_the_axis_where_the_error_exceeds_the_mean():
    from matplotlib.figure import Figure

    ax = Figure().add_subplot(1, 1, 1)
    x = np.linspace(0.0, 1.0, 6)
    y = np.array([0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0])
    err = np.array([0.0, 1e-4 * (1 - 1e-15), 2e-3, 1e-3, 1e-2, 0.1])  # mean - error: 0, round-off, < 0, > 0
    figures._band(ax, x, y, err, colour="C0", label="y", log=True)
    ax.set_yscale("log")
    figures._log_bottom(ax, [y])
    (band,) = ax.collections
    (polygon,) = [p.vertices for p in band.get_paths()]  # one run: the first point (y + error = 0) left out
    lower = polygon[: len(polygon) // 2]
    assert np.allclose(lower[:, 0], x[1:])
    # the axis: from a third of the smallest positive mean to just above the largest upper edge,
    # not stretched towards 1e-300 or the round-off lower edge
    bottom, top = ax.get_ylim()
    assert bottom == pytest.approx(1e-4 / 3) and 1.1 < top < 2.0
    # the lower edges that were 1e-300 and round-off: three decades below the axis, not further
    np.testing.assert_allclose(lower[:2, 1], bottom * 1e-3, rtol=1e-12)
    np.testing.assert_allclose(lower[2:, 1], [1e-2 - 1e-3, 1e-1 - 1e-2, 0.9], rtol=1e-12)
    # nothing to draw: a line without a band, no error
    ax = Figure().add_subplot(1, 1, 1)
    figures._band(ax, np.array([]), np.array([]), np.array([]), colour="C0", label="none", log=True)
    assert not ax.collections[0].get_paths()


def test_figure_functions_take_loaded_data(drawn, campaign):
    from matplotlib.figure import Figure

    out, _ = drawn
    perc = read_stats(out / "stats" / "perc_radius12_stats.h5")
    fig = figures.fig10_mass_distributions(perc, Figure())
    # the power law on the range the KS distance chose, where the statistics hold one the data
    # do not reject, scaled by the fraction of the fragments in that range
    from shrinkwarp.analysis import distributions as dist
    from shrinkwarp.analysis.stats import ks_power_law_accepted

    entries = sorted(perc["distributions"], key=lambda e: float(e["damage"]))
    dashed = {line.get_color(): line for line in fig.axes[0].lines if line.get_linestyle() == "--"}
    assert any(ks_power_law_accepted(d) for d in entries)
    for k, d in enumerate(entries):
        line = dashed.get(f"C{k}")
        if not ks_power_law_accepted(d):
            assert line is None
            continue
        x, y = line.get_xdata(), line.get_ydata()
        assert x[0] == pytest.approx(d["ks_m_min"]) and f"{d['ks_m_min']:.3g}, KS)" in line.get_label()
        expected = d["ks_n"] / np.sum(d["counts"]) * dist.pdf_power_law(x[:1], d["ks_power_law_tau"], d["ks_m_min"],
                                                                         d["fit_m_max"])
        assert y[0] == pytest.approx(expected[0])
    # a rejected range is not drawn
    rejected = [{**d, "ks_p_value": 0.01} for d in entries]
    fig = figures.fig10_mass_distributions({**perc, "distributions": rejected}, Figure())
    assert not any(line.get_linestyle() == "--" for line in fig.axes[0].lines)
    pattern = figures.read_pattern(campaign / "tiny_adhesion0.08_radius8_s00002.h5", 1)
    assert pattern.index == 3 and pattern.intact_at(0.0).all()
    assert (~pattern.intact_at(0.2)).sum() == int(np.floor(0.2 * pattern.num_beams + 1e-9))
    with pytest.raises(ValueError, match="was not reached"):
        figures.fig3_time_evolution(pattern, [0.1, 0.9], Figure())
    # Fig. 6 on log axes (shared by its panels): the bottom a third below the smallest mean
    points = [read_stats(f) for f in sorted((out / "stats").glob("tiny_adhesion0.08_radius*_stats.h5"))[:2]]
    fig = figures.fig6_largest_fragments(points, Figure(), log=True)
    smallest = min(np.nanmin(np.where(y > 0, y, np.nan)) for p in points
                   for y in (figures._curve(p, "m_max")[1], figures._curve(p, "m_second")[1]))
    assert len(fig.axes) == 2 and fig.axes[1].get_ylim()[0] == pytest.approx(smallest / 3)
    bands = [c for a in fig.axes for c in a.collections if getattr(c, "log_band", False)]
    assert {b.axes for b in bands} == set(fig.axes)  # both panels' bands raised, not just the first's
    lowest = min(p.vertices[:, 1].min() for b in bands for p in b.get_paths())
    assert lowest == pytest.approx(smallest / 3 * 1e-3)
    result = json.loads((out / "collapse_adhesion0.08.json").read_text())
    p = figures.collapse_parameters(result)
    assert p["fit"] == "joint" and np.isfinite(p["gamma_nu"]) and len(p["sizes"]) == 3
    with pytest.raises(ValueError, match="no 'nope' fit"):
        figures.collapse_parameters(result, fit="nope")


@pytest.mark.filterwarnings("ignore:Data has no positive values")
def test_a_job_file_from_before_contact_outlines_pools_with_a_new_one(tmp_path):
    """A run file written before Params.contact_outlines existed (no such key in params_json) ran
    with the rest outlines: it pools with a new job of the same grid point (rest outlines), in the
    analysis and in make_figures, instead of "differs from None"; not with one of the shrunk
    outlines, the default now."""
    import json

    import h5py

    from shrinkwarp.analysis.load import load_runs
    from shrinkwarp.io import RunFileError

    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    shrunk = tmp_path / "c.h5"
    for path, first, outlines in ((a, 0, "rest"), (b, 1, "rest"), (shrunk, 2, "shrunk")):
        assert cli.main(["run", "--radius", "4", "--samples", "1", "--first-sample", str(first), "--rate", "1e-3",
                         "--d-max", "0.2", "--snapshot-damages", "", "--contact-outlines", outlines, "--quiet",
                         "-o", str(path)]) == 0
    with h5py.File(a, "r+") as f:
        params = json.loads(f.attrs["params_json"])
        del params["contact_outlines"]
        f.attrs["params_json"] = json.dumps(params)
    pooled = load_runs([a, b])
    assert len(pooled.realisations) == 2 and pooled.params["contact_outlines"] == "rest"
    with pytest.raises(RunFileError, match="contact_outlines"):
        load_runs([a, shrunk])
    rc, out, err = make_figures([a, b, "-o", tmp_path / "figs", "--only", "5"])
    assert rc == 0, err
    # a grid point of another size with the other outlines: not set beside them in one figure
    other = tmp_path / "d.h5"
    assert cli.main(["run", "--radius", "5", "--samples", "1", "--rate", "1e-3", "--d-max", "0.2",
                     "--snapshot-damages", "", "--quiet", "-o", str(other)]) == 0
    rc, out, err = make_figures([a, b, other, "-o", tmp_path / "figs2", "--only", "5"])
    assert rc != 0 and "contact_outlines ('rest' and 'shrunk')" in err


def test_a_point_finds_its_run_from_the_statistics_folder(tmp_path, monkeypatch):
    """_source_run: sources marked relative to the statistics folder are found from there, from
    any working folder; an unmarked relative name (older files) from the working folder."""
    Point, source_run = MAKE_FIGURES["Point"], MAKE_FIGURES["_source_run"]
    (tmp_path / "stats").mkdir()
    (tmp_path / "runs").mkdir()
    run = tmp_path / "runs" / "r.h5"
    run.write_bytes(b"")
    stats_path = tmp_path / "stats" / "s_stats.h5"
    marked = {"attrs": {"source": "../runs/r.h5", "sources_relative_to": "statistics folder"}}
    unmarked = {"attrs": {"source": "runs/r.h5"}}
    monkeypatch.chdir(tmp_path / "stats")
    assert source_run(Point("simulation", 8, 0.08, stats_path, marked, [])) == run.resolve()
    assert source_run(Point("simulation", 8, 0.08, stats_path, unmarked, [])) is None
    monkeypatch.chdir(tmp_path)
    assert source_run(Point("simulation", 8, 0.08, stats_path, unmarked, [])) == Path("runs/r.h5")


def test_comparison_table_takes_tau_from_the_ks_range_where_the_file_has_it():
    from types import SimpleNamespace

    from helpers import MAKE_FIGURES

    def table(**extra):
        entry = {"damage": 0.15, "m_max": 500.0, "power_law_tau": 0.7, "bootstrap_power_law_tau_err": 0.01, **extra}
        stats = {"critical": {"d_c": 0.2, "d_c_err": 0.01}, "distributions": [entry], "attrs": {}}
        ctx = SimpleNamespace(simulations=lambda: {("simulation", 120.0, 0.08): SimpleNamespace(stats=stats)},
                              collapses={})
        return [line for line in MAKE_FIGURES["comparison_table"](ctx).splitlines() if line.startswith("| tau")][0]

    assert "| 0.7 ± 0.01 at d = 0.150, R = 120 |" in table()
    ks = dict(ks_power_law_tau=2.05, ks_bootstrap_power_law_tau_err=0.03, ks_m_min=63.1, ks_on_edge=0, ks_p_value=0.5)
    assert "| 2.05 ± 0.03 on [63.1, 500] (KS), at d = 0.150, R = 120 |" in table(**ks)
    # a range the data reject, one the limits set, none: said, no tau
    assert "| no power-law range at d = 0.150, R = 120 (KS p = 0.01 < 0.1) |" in table(**{**ks, "ks_p_value": 0.01})
    assert "(its lower end on the last candidate) |" in table(**{**ks, "ks_on_edge": 1})
    assert "(too few) |" in table(ks_error="too few")
