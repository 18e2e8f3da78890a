"""Finite-size scaling analysis (shrinkwarp.analysis.scaling) on synthetic curves of known scaling.

The synthetic families use scaling functions and exponents unlike percolation's, so that a pass
cannot come from defaults that happen to match 2D percolation. Grids are kept small: the whole file
must run in well under a minute on two cores.
"""

import math
import warnings

import numpy as np
import pytest

from shrinkwarp.analysis.scaling import (
    BootstrapStats,
    Curves,
    Profile,
    bootstrap_collapse,
    fit_collapse,
    fit_dc_shift,
    fit_joint,
    make_curves,
    one_percent_errors,
    profile,
    quality,
    rescale,
    resample_from_errors,
)

SIZES = (30, 60, 90, 120)
STEP = 0.005  # damage grid step, as in the simulations' common damage grid


def phi(x):
    """Order-parameter scaling function: 1 deep in the damage phase, 0 deep in fragmentation."""
    return 1.0 / (1.0 + np.exp(x))


def psi(x):
    """Susceptibility scaling function: a peak at the critical point."""
    return np.exp(-(x**2))


def damage_grid(d_c, half_width):
    """Grid points of step STEP within d_c +- half_width (d_c itself lies on the grid)."""
    k = np.arange(round((d_c - half_width) / STEP), round((d_c + half_width) / STEP) + 1)
    return k * STEP


def family(kind, d_c, inv_nu, exponent, half_width, *, noise=0.0, z=None):
    """Curves y = R^a F((d - d_c) R^(1/nu)), optionally times (1 + noise * z) point by point."""
    F, a = (phi, -exponent) if kind == "order" else (psi, exponent)
    d = damage_grid(d_c, half_width)
    ys = []
    for i, R in enumerate(SIZES):
        y = R**a * F((d - d_c) * R**inv_nu)
        if noise:
            y = y * (1.0 + noise * z[i, : len(d)])
        ys.append(y)
    return make_curves(SIZES, [d] * len(SIZES), ys)


def box(truth, rel):
    return (truth * (1 - rel), truth * (1 + rel))


def fit_family(curves, kind, d_c, inv_nu, exponent, **kw):
    """A fit whose search box is +-0.05 in d_c and +-30% in the exponents around the truth."""
    kw.setdefault("grid", (7, 7, 7))
    ranges = dict(d_c=(d_c - 0.05, d_c + 0.05), inv_nu=box(inv_nu, 0.3), exponent=box(exponent, 0.3))
    return fit_collapse(curves, kind=kind, **ranges, **kw)


def fit_joint_family(order, sus, d_c, inv_nu, beta_nu, gamma_nu):
    """A joint fit, same box as fit_family (+-50% for the small beta/nu)."""
    ranges = dict(d_c=(d_c - 0.05, d_c + 0.05), inv_nu=box(inv_nu, 0.3))
    return fit_joint(order, sus, **ranges, beta_nu=box(beta_nu, 0.5), gamma_nu=box(gamma_nu, 0.3), grid=(5, 5, 5, 5))


def assert_close(fitted: dict, truth: dict, rel):
    for name, value in truth.items():
        assert fitted[name] == pytest.approx(value, rel=rel), f"{name}: fitted {fitted[name]:.5g}, truth {value:.5g}"


# (kind, d_c, 1/nu, exponent, half width of the damage window)
SINGLE_SETS = [
    ("order", 0.30, 0.5, 0.25, 0.30),
    ("order", 0.60, 1.1, 0.05, 0.06),
    ("susceptibility", 0.20, 0.6, 1.2, 0.20),
    ("susceptibility", 0.45, 0.9, 2.1, 0.10),
]
EXPONENT = {"order": "beta_nu", "susceptibility": "gamma_nu"}


def truth_of(kind, d_c, inv_nu, exponent):
    return {"d_c": d_c, "inv_nu": inv_nu, EXPONENT[kind]: exponent}


# --------------------------------------------------------------------------------------------------
# Exact synthetic data: recovery within 2%
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind, d_c, inv_nu, exponent, half", SINGLE_SETS)
@pytest.mark.parametrize("interp, log", [("linear", False), ("cubic", True)])
def test_single_fit_recovers_exact_parameters(kind, d_c, inv_nu, exponent, half, interp, log):
    curves = family(kind, d_c, inv_nu, exponent, half)
    fit = fit_family(curves, kind, d_c, inv_nu, exponent, interp=interp, log=log)
    assert fit.kind == kind and fit.on_edge == ()
    assert_close(fit.params, truth_of(kind, d_c, inv_nu, exponent), rel=0.02)
    # The reported quality is the measure at the reported parameters, and close to a perfect 0
    # (what is left is the error of interpolating curves sampled every ~0.4 in x, for R = 120).
    again = quality(curves, fit.d_c, fit.inv_nu, fit.exponent, kind=kind, log=log, interp=interp)
    assert fit.quality == pytest.approx(again)
    assert fit.quality < (0.02 if interp == "linear" else 1e-3)
    assert set(fit.errors) == set(fit.params)
    assert all(m >= 0 and p >= 0 for m, p in fit.errors.values())


# (d_c, 1/nu, beta/nu, gamma/nu, half width for the order parameter, for the susceptibility)
JOINT_SETS = [(0.30, 0.5, 0.25, 1.2, 0.30, 0.20), (0.45, 0.9, 0.10, 2.1, 0.10, 0.10)]


@pytest.mark.parametrize("d_c, inv_nu, beta_nu, gamma_nu, half_o, half_s", JOINT_SETS)
def test_joint_fit_recovers_exact_parameters(d_c, inv_nu, beta_nu, gamma_nu, half_o, half_s):
    order = family("order", d_c, inv_nu, beta_nu, half_o)
    sus = family("susceptibility", d_c, inv_nu, gamma_nu, half_s)
    fit = fit_joint_family(order, sus, d_c, inv_nu, beta_nu, gamma_nu)
    assert fit.kind == "joint"
    truth = {"d_c": d_c, "inv_nu": inv_nu, "beta_nu": beta_nu, "gamma_nu": gamma_nu}
    assert_close(fit.params, truth, rel=0.02)
    assert set(fit.errors) == set(truth)
    assert fit.quality == pytest.approx(0.5 * (fit.components["order"] + fit.components["susceptibility"]))
    assert fit.beta == pytest.approx(beta_nu / inv_nu, rel=0.03)
    assert fit.gamma == pytest.approx(gamma_nu / inv_nu, rel=0.03)


# --------------------------------------------------------------------------------------------------
# Noisy data: the 1% rule widens with the noise, the fit stays near the truth
# --------------------------------------------------------------------------------------------------


def assert_wider(small_noise_fit, large_noise_fit, factor=1.3):
    """Every 1%-rule error bar (minus + plus) is at least ``factor`` times wider with more noise."""
    for name, (minus, plus) in small_noise_fit.errors.items():
        small, large = minus + plus, sum(large_noise_fit.errors[name])
        assert large > factor * small > 0, f"{name}: width {small:.3g} with less noise, {large:.3g} with more"


# The susceptibility sets only: alone, the featureless, monotonic Phi constrains (d_c, 1/nu,
# beta/nu) so weakly that with 6% noise a fit can drift 10-30% (the joint fit below pins them).
@pytest.mark.parametrize("kind, d_c, inv_nu, exponent, half", [s for s in SINGLE_SETS if s[0] == "susceptibility"])
def test_noise_widens_one_percent_errors_single(kind, d_c, inv_nu, exponent, half):
    # The same normal deviates at both noise levels, so that only the amplitude differs.
    z = np.random.default_rng(7).standard_normal((len(SIZES), 200))
    fits = {}
    for s in (0.02, 0.06):
        fits[s] = fit_family(family(kind, d_c, inv_nu, exponent, half, noise=s, z=z), kind, d_c, inv_nu, exponent)
    truth = truth_of(kind, d_c, inv_nu, exponent)
    assert_close(fits[0.02].params, truth, rel=0.03)
    assert_close(fits[0.06].params, truth, rel=0.05)
    assert_wider(fits[0.02], fits[0.06])
    assert fits[0.06].quality > fits[0.02].quality


def test_noise_widens_one_percent_errors_joint():
    d_c, inv_nu, beta_nu, gamma_nu, half_o, half_s = JOINT_SETS[0]
    z = np.random.default_rng(3).standard_normal((2 * len(SIZES), 200))
    fits = {}
    for s in (0.02, 0.06):
        order = family("order", d_c, inv_nu, beta_nu, half_o, noise=s, z=z[: len(SIZES)])
        sus = family("susceptibility", d_c, inv_nu, gamma_nu, half_s, noise=s, z=z[len(SIZES) :])
        fits[s] = fit_joint_family(order, sus, d_c, inv_nu, beta_nu, gamma_nu)
    truth = {"d_c": d_c, "inv_nu": inv_nu, "beta_nu": beta_nu, "gamma_nu": gamma_nu}
    assert_close(fits[0.02].params, truth, rel=0.03)
    assert_close(fits[0.06].params, truth, rel=0.08)
    assert_wider(fits[0.02], fits[0.06])


def test_joint_one_percent_errors_are_one_percent_of_each_family():
    """beta/nu moved by its error raises the order parameter's P_b by 1%, gamma/nu the
    susceptibility's; d_c and 1/nu raise the mean of the two relative rises by 1% (the rule on
    the mean P_b held the exponents to the rise of the mean, i.e. more than 1% of the smaller)."""
    d_c, inv_nu, beta_nu, gamma_nu, half_o, half_s = JOINT_SETS[0]
    z = np.random.default_rng(3).standard_normal((2 * len(SIZES), 200))
    order = family("order", d_c, inv_nu, beta_nu, half_o, noise=0.04, z=z[: len(SIZES)])
    sus = family("susceptibility", d_c, inv_nu, gamma_nu, half_s, noise=0.04, z=z[len(SIZES) :])
    fit = fit_joint_family(order, sus, d_c, inv_nu, beta_nu, gamma_nu)
    p_o, p_s = fit.components["order"], fit.components["susceptibility"]

    def parts(dc=fit.d_c, nu=fit.inv_nu, b=fit.exponent, g=fit.exponent2):
        return (quality(order, dc, nu, b, kind="order"), quality(sus, dc, nu, g, kind="susceptibility"))

    assert parts() == pytest.approx((p_o, p_s), rel=1e-12)
    for k, sign in ((0, -1), (1, +1)):
        b = fit.exponent + sign * fit.errors["beta_nu"][k]
        g = fit.exponent2 + sign * fit.errors["gamma_nu"][k]
        assert parts(b=b)[0] == pytest.approx(1.01 * p_o, rel=2e-4)
        assert parts(g=g)[1] == pytest.approx(1.01 * p_s, rel=2e-4)
        for name in ("d_c", "inv_nu"):
            moved = parts(**{"dc" if name == "d_c" else "nu": fit.params[name] + sign * fit.errors[name][k]})
            assert 0.5 * (moved[0] / p_o + moved[1] / p_s) == pytest.approx(1.01, rel=2e-4)


# --------------------------------------------------------------------------------------------------
# The measure itself
# --------------------------------------------------------------------------------------------------


def test_pair_without_overlap_contributes_nothing():
    rng = np.random.default_rng(0)
    d_near = np.linspace(0.0, 1.0, 30)
    d_far = np.linspace(2.0, 3.0, 30)  # rescaled to x in [11, 16]; the others end at x = 4.5
    ys = [1.0 + 0.3 * rng.random(30) for _ in range(3)]
    three = make_curves((10, 20, 30), [d_near, d_near, d_far], ys)
    two = make_curves((10, 20), [d_near, d_near], ys[:2])
    args = dict(d_c=0.0, inv_nu=0.5, exponent=0.2)
    for log in (False, True):
        p_two = quality(two, **args, log=log)
        assert 0 < p_two < math.inf
        assert quality(three, **args, log=log) == pytest.approx(p_two, rel=1e-12)
    # No pair overlapping at all: P_b = inf.
    apart = make_curves((10, 30), [d_near, d_far], ys[:2])
    assert quality(apart, **args) == math.inf


def test_quality_is_dimensionless_and_zero_for_a_perfect_collapse():
    curves = family("susceptibility", 0.2, 0.6, 1.2, 0.2)
    assert quality(curves, 0.2, 0.6, 1.2, kind="susceptibility", interp="cubic") < 1e-5
    off = quality(curves, 0.21, 0.6, 1.2, kind="susceptibility")
    scaled = make_curves(curves.sizes, curves.x, [1e3 * y for y in curves.y])
    assert quality(scaled, 0.21, 0.6, 1.2, kind="susceptibility") == pytest.approx(off, rel=1e-12)
    # kind only fixes the sign of the power of R: "raw" takes a itself.
    assert quality(curves, 0.21, 0.6, 1.2, kind="raw") == pytest.approx(off)
    assert quality(curves, 0.2, -0.6, 1.2) == math.inf
    x, Y = rescale(curves, 0.2, 0.6, 1.2, kind="susceptibility")[3]
    np.testing.assert_allclose(Y, psi(x), atol=1e-12)


def test_log_needs_positive_data():
    curves = make_curves((10, 20), [[0.0, 1.0], [0.0, 1.0]], [[1.0, 0.0], [1.0, 2.0]])
    with pytest.raises(ValueError, match="y > 0"):
        quality(curves, 0.0, 1.0, 0.0, log=True)


# --------------------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "sizes, x, y, message",
    [
        ((30,), [[0.0, 0.1]], [[1.0, 2.0]], "at least 2 curves"),
        ((30, 60), [[0.0, 0.1]], [[1.0, 2.0]], "x has 1 curves but there are 2 sizes"),
        ((30, 60), [[0.0, 0.1], [0.0, 0.1]], [[1.0, 2.0], [1.0, 2.0, 3.0]], "x has 2 points but y has 3"),
        ((30, 60), [[0.0, 0.1], [0.0, 0.1]], [[1.0, np.nan], [1.0, 2.0]], "NaN or inf"),
        ((30, 60), [[0.0, np.inf], [0.0, 0.1]], [[1.0, 2.0], [1.0, 2.0]], "NaN or inf"),
        ((30, 60), [[0.0, 0.2, 0.1], [0.0, 0.1, 0.2]], [[1, 2, 3], [1, 2, 3]], "strictly increasing"),
        ((30, 60), [[0.0, 0.1, 0.1], [0.0, 0.1, 0.2]], [[1, 2, 3], [1, 2, 3]], "strictly increasing"),
        ((30, 0), [[0.0, 0.1], [0.0, 0.1]], [[1.0, 2.0], [1.0, 2.0]], "sizes must be > 0"),
        ((30, 60), [[0.0], [0.0, 0.1]], [[1.0], [1.0, 2.0]], "at least 2 are needed"),
    ],
)
def test_bad_inputs_raise(sizes, x, y, message):
    with pytest.raises(ValueError, match=message):
        make_curves(sizes, x, y)


def test_window_and_errors_are_validated_and_applied():
    x = [np.linspace(0, 1, 11)] * 2
    y = [np.ones(11)] * 2
    curves = make_curves((10, 20), x, y, [0.1 * np.ones(11)] * 2, window=(0.25, 0.75))
    assert all(len(xi) == 5 and xi[0] == pytest.approx(0.3) for xi in curves.x)
    assert all(len(e) == 5 for e in curves.y_err)
    with pytest.raises(ValueError, match="leaves curve R=10 with 1 point"):
        make_curves((10, 20), x, y, window=(0.45, 0.55))
    with pytest.raises(ValueError, match="y_err .* must be >= 0"):
        make_curves((10, 20), x, y, [-np.ones(11)] * 2)
    with pytest.raises(ValueError, match="kind must be"):
        fit_collapse(curves, kind="joint", d_c=(0, 1), inv_nu=(0.5, 1), exponent=(0, 1))
    with pytest.raises(ValueError, match="inv_nu range must be > 0"):
        fit_collapse(curves, d_c=(0, 1), inv_nu=(0, 1), exponent=(0, 1))
    with pytest.raises(TypeError, match="Curves"):
        quality({"x": x}, 0.0, 1.0, 0.0)


# --------------------------------------------------------------------------------------------------
# Options of the fit
# --------------------------------------------------------------------------------------------------


def test_fixed_parameter_window_width_and_edge_warning():
    kind, d_c, inv_nu, exponent, half = SINGLE_SETS[2]
    curves = family(kind, d_c, inv_nu, exponent, half)
    # d_c held fixed (a number instead of a range): it gets no error bar.
    ranges = dict(inv_nu=box(inv_nu, 0.3), exponent=box(exponent, 0.3))
    fit = fit_collapse(curves, kind=kind, d_c=d_c, **ranges, grid=(1, 7, 7), window_width=2.0)
    assert fit.d_c == d_c and all(math.isnan(e) for e in fit.errors["d_c"])
    assert_close(fit.params, truth_of(kind, d_c, inv_nu, exponent), rel=0.02)
    # A box that excludes the truth: the best value sits on its edge, and the fit says so.
    with pytest.warns(UserWarning, match="edge of the search box for gamma_nu"):
        fit = fit_collapse(curves, kind=kind, d_c=(0.15, 0.25), inv_nu=ranges["inv_nu"], exponent=(1.3, 1.5),
                           grid=(5, 5, 5), errors=False)
    assert fit.on_edge == ("gamma_nu",) and fit.errors == {}


def test_one_percent_rule_is_asymmetric():
    # f = 1 + 4 t^2 below the minimum and 1 + t^2 above: f rises by 1% at t = -0.05 and t = +0.1.
    def f(p):
        t = p["t"] - 1.0
        return 1.0 + (4.0 if t < 0 else 1.0) * t**2 + 0.0 * p["s"]

    errs = one_percent_errors(f, {"t": 1.0, "s": 0.0}, names=["t"])
    assert errs["t"][0] == pytest.approx(0.05, rel=1e-3) and errs["t"][1] == pytest.approx(0.1, rel=1e-3)
    # A parameter the measure ignores never raises it: infinite error.
    assert one_percent_errors(f, {"t": 1.0, "s": 0.0}, names=["s"], max_doublings=20)["s"] == (math.inf, math.inf)
    assert one_percent_errors(f, {"t": 1.0, "s": 0.0}, rise=0.04, names=["t"])["t"][1] == pytest.approx(0.2, rel=1e-3)


# --------------------------------------------------------------------------------------------------
# d_c(R) shift and bootstrap
# --------------------------------------------------------------------------------------------------


def test_fit_dc_shift_recovers_exact_parameters():
    sizes = np.array([30.0, 60.0, 90.0, 120.0])
    d_c_inf, A, inv_nu = 0.42, -0.9, 0.65
    d_c = d_c_inf + A * sizes ** (-inv_nu)
    fit = fit_dc_shift(sizes, d_c)
    assert (fit.d_c_inf, fit.A, fit.inv_nu) == pytest.approx((d_c_inf, A, inv_nu), rel=1e-6)
    np.testing.assert_allclose(fit.residuals, 0.0, atol=1e-10)
    fit = fit_dc_shift(sizes, d_c, d_c_err=np.full(4, 1e-3))
    assert fit.inv_nu == pytest.approx(inv_nu, rel=1e-6) and 0 < fit.inv_nu_err < 1
    assert fit.nu == pytest.approx(1 / inv_nu, rel=1e-6)
    assert not fit.degenerate and fit.dof == 1 and fit.chi2 == pytest.approx(0.0, abs=1e-8)
    with pytest.raises(ValueError, match="at least 3 sizes"):
        fit_dc_shift(sizes[:2], d_c[:2])


def test_fit_dc_shift_flags_a_fit_without_a_shift():
    """d_c(R) of bond percolation on this lattice (R = 30 ... 240, K = 100): no shift beyond the
    errors, so the free fit runs to a bound of 1/nu (unbounded, it went to 1/nu = 16.5 with
    d_c_inf = 0.6585 +- 0.0007, a weighted mean posing as an extrapolation): flagged, no errors."""
    sizes = np.array([30.0, 60.0, 90.0, 120.0, 240.0])
    d_c = np.array([0.6620, 0.6541, 0.6602, 0.6572, 0.6586])
    err = np.array([0.0063, 0.0036, 0.0016, 0.0017, 0.0008])
    fit = fit_dc_shift(sizes, d_c, d_c_err=err)
    assert fit.degenerate and fit.inv_nu == pytest.approx(5.0) and np.isnan(fit.d_c_inf_err)
    assert fit.dof == 2 and np.isfinite(fit.chi2)


def test_bootstrap_intervals_contain_the_truth():
    kind, d_c, inv_nu, exponent, half = SINGLE_SETS[2]
    d = damage_grid(d_c, half)
    n_real = 16
    rng = np.random.default_rng(11)
    # n_real noisy "realisations" per size (10% each); a resample redraws them with replacement.
    realisations = [
        R**exponent * psi((d - d_c) * R**inv_nu) * (1 + 0.1 * rng.standard_normal((n_real, len(d)))) for R in SIZES
    ]

    def sample(rng):
        means = [r[rng.integers(0, n_real, n_real)].mean(axis=0) for r in realisations]
        return make_curves(SIZES, [d] * len(SIZES), means)

    # A narrow box around the truth (as one would around the fit of the full data) keeps it fast.
    ranges = dict(d_c=box(d_c, 0.15), inv_nu=box(inv_nu, 0.2), exponent=box(exponent, 0.15))
    rng = np.random.default_rng(5)
    stats = bootstrap_collapse(sample, 20, rng=rng, kind=kind, **ranges, grid=(5, 5, 5), n_starts=1)
    truth = truth_of(kind, d_c, inv_nu, exponent) | {"nu": 1 / inv_nu, "gamma": exponent / inv_nu}
    assert set(stats) == set(truth)
    for name, value in truth.items():
        s = stats[name]
        assert isinstance(s, BootstrapStats) and len(s.samples) == 20 and s.percentiles == (16.0, 50.0, 84.0)
        assert s.low <= s.median <= s.high and s.std > 0
        # A 3-sigma band around the bootstrap median: the spread is statistical, the truth inside it.
        assert abs(s.median - value) <= 3 * s.std, f"{name}: {s.median:.4g} +- {s.std:.2g}, truth {value:.4g}"


def test_parametric_resampler_uses_the_errors():
    curves = make_curves((10, 20), [[0.0, 1.0, 2.0]] * 2, [[1.0, 2.0, 3.0]] * 2, [[0.1, 0.1, 0.1]] * 2)
    sample = resample_from_errors(curves)(np.random.default_rng(0))
    assert isinstance(sample, Curves)
    diffs = np.concatenate([a - b for a, b in zip(sample.y, curves.y)])
    assert 0 < np.abs(diffs).max() < 0.6
    with pytest.raises(ValueError, match="needs curves with y_err"):
        resample_from_errors(make_curves((10, 20), [[0.0, 1.0]] * 2, [[1.0, 2.0]] * 2))
    with pytest.raises(TypeError, match="Generator"):
        bootstrap_collapse(lambda r: curves, 2, rng=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # importing / using the module must not warn on good input
        quality(curves, 0.0, 1.0, 0.0)


# --------------------------------------------------------------------------------------------------
# Profile of P_b along one parameter
# --------------------------------------------------------------------------------------------------


def test_profile_of_exact_joint_data_is_lowest_at_the_truth():
    """Along d_c, with 1/nu and both exponents refitted at each value, the joint P_b of exact data
    is lowest at the true d_c, rises away from it on both sides, and its 1 % interval holds the
    truth inside the scanned range; each value's fit keeps that d_c."""
    import functools

    d_c, inv_nu, beta_nu, gamma_nu, half_o, half_s = JOINT_SETS[0]
    order = family("order", d_c, inv_nu, beta_nu, half_o)
    sus = family("susceptibility", d_c, inv_nu, gamma_nu, half_s)
    fit = functools.partial(fit_joint, order, sus, inv_nu=box(inv_nu, 0.3), beta_nu=box(beta_nu, 0.5),
                            gamma_nu=box(gamma_nu, 0.3), grid=(1, 5, 5, 5), errors=False)
    values = d_c + np.array([-0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03])
    prof = profile(fit, "d_c", values)
    assert isinstance(prof, Profile) and prof.name == "d_c" and len(prof.fits) == len(values)
    assert [f.d_c for f in prof.fits] == pytest.approx(values)
    k = int(np.argmin(prof.quality))
    assert values[k] == pytest.approx(d_c)
    assert np.all(np.diff(prof.quality[: k + 1]) < 0) and np.all(np.diff(prof.quality[k:]) > 0)
    assert prof.fits[k].inv_nu == pytest.approx(inv_nu, rel=0.02)
    low, high, open_low, open_high = prof.interval(0.01)
    assert values[0] < low <= d_c <= high < values[-1] and not (open_low or open_high)


def test_profile_interval_interpolates_and_flags_open_ends():
    def made(q):
        return Profile("d_c", np.arange(len(q), dtype=float), np.array(q, dtype=float), (None,) * len(q))

    # limit 1.1: 1.1 (index 1) is inside, 2.0 outside; on the right 1.05 in, 1.5 out (3 + 0.05 / 0.45)
    assert made([2.0, 1.1, 1.0, 1.05, 1.5]).interval(0.1) == pytest.approx((1.0, 3 + 0.05 / 0.45, False, False))
    low, high, open_low, open_high = made([1.0, 1.001, 1.5]).interval(0.01)
    assert (low, open_low, open_high) == (0.0, True, False) and high == pytest.approx(1 + 0.009 / 0.499)
    assert made([3.0, 2.0, 1.0]).interval(0.0) == (2.0, 2.0, False, True)
    # no finite P_b next to the run (no overlapping curves there): an open end, not a closed one
    assert made([np.inf, 1.0, 1.001, np.inf]).interval(0.01) == (1.0, 2.0, True, True)
    with pytest.raises(ValueError, match="rise"):
        made([1.0, 2.0]).interval(-0.1)
    with pytest.raises(ValueError, match="no finite"):
        made([np.inf, np.inf]).interval()


def test_profile_rejects_bad_values_and_names():
    kind, d_c, inv_nu, exponent, half = SINGLE_SETS[2]
    curves = family(kind, d_c, inv_nu, exponent, half)

    def fit(**kw):
        ranges = dict(d_c=box(d_c, 0.1), inv_nu=box(inv_nu, 0.2), exponent=box(exponent, 0.2)) | kw
        return fit_collapse(curves, kind=kind, **ranges, grid=(3, 3, 3), errors=False)

    for values in ([d_c], [d_c, d_c], [d_c + 0.01, d_c], [d_c, np.nan]):
        with pytest.raises(ValueError, match="increasing"):
            profile(fit, "d_c", values)
    with pytest.raises(ValueError, match="not a parameter"):
        profile(fit, "exponent", [exponent, exponent * 1.1])  # fitted, but named gamma_nu in the fit
