"""Tests of shrinkwarp.analysis.distributions: histograms, log-normal and power-law fits."""

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, stats

from shrinkwarp.analysis.distributions import (
    MIN_FIT_POINTS,
    compare_fits,
    fit_lognormal,
    fit_power_law,
    log_histogram,
    pdf_lognormal,
    pdf_power_law,
    power_law_ks_distance,
    select_power_law_range,
)

MU, SIGMA, N = 2.0, 0.7, 20000


def power_law_sample(rng, tau, n, m_min=1.0, m_max=None):
    """Inverse-CDF sample of p(m) ~ m^-tau on [m_min, m_max] (m_max None: unbounded)."""
    u = rng.random(n)
    if m_max is None:
        return m_min * (1.0 - u) ** (-1.0 / (tau - 1.0))
    a, b = m_min ** (1.0 - tau), m_max ** (1.0 - tau)
    return (a - u * (a - b)) ** (1.0 / (1.0 - tau))


def power_law_cdf(m, tau, m_min, m_max=None):
    a = m_min ** (1.0 - tau)
    b = 0.0 if m_max is None else m_max ** (1.0 - tau)
    return (a - np.asarray(m, dtype=float) ** (1.0 - tau)) / (a - b)


def truncated_lognormal_loglik(m, mu, sigma, m_min, m_max):
    dist = stats.lognorm(s=sigma, scale=math.exp(mu))
    lo = 0.0 if m_min is None else dist.cdf(m_min)
    hi = 1.0 if m_max is None else dist.cdf(m_max)
    return float(dist.logpdf(m).sum() - m.size * math.log(hi - lo))


def within(value, true, err, k=3.0):
    return abs(value - true) < k * err


@pytest.fixture(scope="module")
def lognormal_masses():
    return np.random.default_rng(20240601).lognormal(MU, SIGMA, N)


# --------------------------------------------------------------------------- log-normal fits


def test_lognormal_closed_form(lognormal_masses):
    m = lognormal_masses
    fit = fit_lognormal(m)
    assert not fit.truncated and fit.converged and fit.n == N
    assert within(fit.mu, MU, fit.mu_err) and within(fit.sigma, SIGMA, fit.sigma_err)
    assert fit.mu == pytest.approx(np.log(m).mean(), rel=1e-12)
    assert fit.sigma == pytest.approx(np.log(m).std(), rel=1e-12)  # 1/n MLE variance
    assert fit.mu_err == pytest.approx(SIGMA / math.sqrt(N), rel=0.03)
    assert fit.sigma_err == pytest.approx(SIGMA / math.sqrt(2 * N), rel=0.03)
    ll = float(stats.lognorm(s=fit.sigma, scale=math.exp(fit.mu)).logpdf(m).sum())
    assert fit.log_likelihood == pytest.approx(ll, rel=1e-12)
    assert fit.aic == pytest.approx(4.0 - 2.0 * ll, rel=1e-12)


@pytest.mark.parametrize(
    "m_min, m_max",
    [(math.exp(1.5), math.exp(3.0)), (math.exp(2.5), None), (None, math.exp(1.8)), (3.0, 40.0)],
)
def test_lognormal_truncated_subrange(lognormal_masses, m_min, m_max):
    m = lognormal_masses
    fit = fit_lognormal(m, m_min=m_min, m_max=m_max)
    inside = m[(m >= (m_min or 0.0)) & (m <= (m_max or np.inf))]
    assert fit.truncated and fit.converged, fit.message
    assert fit.n == inside.size
    assert within(fit.mu, MU, fit.mu_err), (fit.mu, fit.mu_err)
    assert within(fit.sigma, SIGMA, fit.sigma_err), (fit.sigma, fit.sigma_err)
    # truncation throws information away: errors exceed the untruncated sigma/sqrt(n) ones
    assert fit.mu_err > SIGMA / math.sqrt(fit.n)
    ll = truncated_lognormal_loglik(inside, fit.mu, fit.sigma, m_min, m_max)
    assert fit.log_likelihood == pytest.approx(ll, rel=1e-10)
    # the maximum: nudging either parameter by a fraction of its error lowers the likelihood
    for dmu, dsig in [(0.2, 0), (-0.2, 0), (0, 0.2), (0, -0.2)]:
        worse = truncated_lognormal_loglik(
            inside, fit.mu + dmu * fit.mu_err, fit.sigma + dsig * fit.sigma_err, m_min, m_max
        )
        assert worse < fit.log_likelihood


def test_lognormal_truncated_on_enclosing_range_matches_closed_form(lognormal_masses):
    full = fit_lognormal(lognormal_masses)
    wide = fit_lognormal(lognormal_masses, m_min=1e-6, m_max=1e8)
    assert wide.converged
    assert wide.mu == pytest.approx(full.mu, abs=1e-6)
    assert wide.sigma == pytest.approx(full.sigma, abs=1e-6)
    assert wide.mu_err == pytest.approx(full.mu_err, rel=1e-3)
    assert wide.sigma_err == pytest.approx(full.sigma_err, rel=1e-3)
    assert wide.cov_mu_sigma == pytest.approx(0.0, abs=1e-3 * full.mu_err * full.sigma_err)
    assert wide.log_likelihood == pytest.approx(full.log_likelihood, abs=1e-6)


def test_lognormal_truncated_errors_match_sample_spread():
    """The inverse-Hessian errors agree with the scatter of fits over independent samples."""
    rng = np.random.default_rng(7)
    lo, hi = math.exp(1.5), math.exp(3.0)
    fits = [fit_lognormal(rng.lognormal(MU, SIGMA, 2000), m_min=lo, m_max=hi) for _ in range(60)]
    mu, sig = np.array([f.mu for f in fits]), np.array([f.sigma for f in fits])
    assert all(f.converged for f in fits)
    assert np.std(mu) == pytest.approx(np.mean([f.mu_err for f in fits]), rel=0.25)
    assert np.std(sig) == pytest.approx(np.mean([f.sigma_err for f in fits]), rel=0.25)
    assert abs(mu.mean() - MU) < 4 * mu.std() / math.sqrt(mu.size)


# --------------------------------------------------------------------------- power-law fits


@pytest.mark.parametrize("tau", [2.0, 2.5])
def test_power_law_unbounded(tau):
    m = power_law_sample(np.random.default_rng(11), tau, N)
    fit = fit_power_law(m, m_min=1.0)
    y = np.log(m)
    assert fit.n == N and fit.m_max is None
    assert fit.tau == pytest.approx(1.0 + N / y.sum(), rel=1e-12)  # CSN eq. 3.1
    assert within(fit.tau, tau, fit.tau_err)
    assert fit.tau_err == pytest.approx((fit.tau - 1.0) / math.sqrt(N), rel=1e-12)
    assert fit.tau_err == pytest.approx((tau - 1.0) / math.sqrt(N), rel=0.03)
    ll = float(np.sum(np.log(pdf_power_law(m, fit.tau, 1.0))))
    assert fit.log_likelihood == pytest.approx(ll, rel=1e-12)
    assert fit.aic == pytest.approx(2.0 - 2.0 * ll, rel=1e-12)
    # a numerically truncated fit with an enormous m_max is the CSN estimate
    far = fit_power_law(m, m_min=1.0, m_max=1e200)
    assert far.tau == pytest.approx(fit.tau, rel=1e-9)
    assert far.tau_err == pytest.approx(fit.tau_err, rel=1e-6)
    assert far.log_likelihood == pytest.approx(fit.log_likelihood, rel=1e-9)


@pytest.mark.parametrize("tau", [2.0, 2.5])
def test_power_law_truncated(tau):
    m = power_law_sample(np.random.default_rng(12), tau, N, 1.0, 1e3)
    fit = fit_power_law(m, m_min=1.0, m_max=1e3)
    assert fit.n == N and fit.m_max == 1e3
    assert within(fit.tau, tau, fit.tau_err)
    assert fit.tau_err == pytest.approx((tau - 1.0) / math.sqrt(N), rel=0.1)
    ll = float(np.sum(np.log(pdf_power_law(m, fit.tau, 1.0, 1e3))))
    assert fit.log_likelihood == pytest.approx(ll, rel=1e-12)
    # the score vanishes: the likelihood is lower on either side
    for d in (-0.1, 0.1):
        other = np.sum(np.log(pdf_power_law(m, fit.tau + d * fit.tau_err, 1.0, 1e3)))
        assert other < fit.log_likelihood


@pytest.mark.parametrize("tau", [2.0, 2.5])
def test_power_law_truncated_fit_on_subrange(tau):
    m = power_law_sample(np.random.default_rng(13), tau, 4 * N)
    fit = fit_power_law(m, m_min=3.0, m_max=300.0)
    assert fit.n == np.count_nonzero((m >= 3.0) & (m <= 300.0))
    assert within(fit.tau, tau, fit.tau_err)


def test_power_law_truncated_errors_match_sample_spread():
    rng = np.random.default_rng(14)
    fits = [fit_power_law(power_law_sample(rng, 2.0, 2000, 1.0, 100.0), m_min=1.0, m_max=100.0)
            for _ in range(200)]
    taus = np.array([f.tau for f in fits])
    assert np.std(taus) == pytest.approx(np.mean([f.tau_err for f in fits]), rel=0.15)
    assert abs(taus.mean() - 2.0) < 4 * taus.std() / math.sqrt(taus.size)


def test_power_law_truncated_allows_shallow_exponents():
    m = power_law_sample(np.random.default_rng(15), 0.5, 5000, 1.0, 50.0)
    fit = fit_power_law(m, m_min=1.0, m_max=50.0)
    assert within(fit.tau, 0.5, fit.tau_err)


# --------------------------------------------------------------------------- comparison


def test_compare_prefers_lognormal_on_lognormal_data(lognormal_masses):
    for m_min, m_max in [(1.0, None), (3.0, 60.0)]:
        c = compare_fits(lognormal_masses, m_min=m_min, m_max=m_max)
        assert c.preferred == "lognormal" and c.vuong_preferred == "lognormal"
        assert c.weight_lognormal > 0.999 and c.p_value < 1e-6
        assert c.log_likelihood_ratio < 0 and c.normalized_ratio < -5
        assert c.lognormal.converged and within(c.lognormal.mu, MU, c.lognormal.mu_err)
        assert c.n == c.lognormal.n == c.power_law.n
        assert c.delta_aic == pytest.approx(abs(c.aic_lognormal - c.aic_power_law))
        assert c.weight_lognormal + c.weight_power_law == pytest.approx(1.0)


@pytest.mark.parametrize(
    "tau, m_max, seed", [(2.0, None, 101), (2.5, None, 102), (2.0, 1e3, 103), (2.5, 1e3, 105)]
)
def test_compare_prefers_power_law_on_power_law_data(tau, m_max, seed):
    # AIC picks the log-normal on about 8 % of pure power-law samples (its extra curvature fits
    # noise; see compare_fits), e.g. seed 104 here: these seeds are ordinary draws, and the rate
    # itself is tested below
    m = power_law_sample(np.random.default_rng(seed), tau, N, 1.0, m_max)
    c = compare_fits(m, m_min=1.0, m_max=m_max)
    assert c.preferred == "power_law" and c.weight_power_law > 0.5
    assert c.vuong_preferred != "lognormal"
    assert within(c.power_law.tau, tau, c.power_law.tau_err)
    # the truncated log-normal contains the power law as its sigma -> inf limit: it can only
    # match or slightly beat the power law's likelihood, never fall far below it
    gain = c.lognormal.log_likelihood - c.power_law.log_likelihood
    assert -1e-2 < gain < 3.0


def test_compare_power_law_preference_rate():
    """AIC prefers the power law on most pure power-law samples (expected rate about 92 %)."""
    rng = np.random.default_rng(25)
    picks = [compare_fits(power_law_sample(rng, 2.0, 3000, 1.0, 1e3), m_min=1.0, m_max=1e3)
             for _ in range(20)]
    assert sum(c.preferred == "power_law" for c in picks) >= 15
    assert sum(c.vuong_preferred == "lognormal" for c in picks) <= 4


# --------------------------------------------------------------------------- histogram


def test_histogram_lognormal_normalised_and_matches_pdf():
    m = np.random.default_rng(31).lognormal(MU, SIGMA, 200_000)
    h = log_histogram(m, bins_per_decade=8)
    widths = np.diff(h.edges)
    assert h.n_total == m.size and h.counts.sum() == m.size
    assert np.sum(h.density * widths) == pytest.approx(1.0, rel=1e-12)
    assert h.edges[0] == m.min() and h.edges[-1] == m.max()
    assert np.allclose(np.diff(np.log10(h.edges)), np.diff(np.log10(h.edges))[0])
    assert np.diff(np.log10(h.edges))[0] <= 1.0 / 8 + 1e-12
    assert np.allclose(h.centres, np.sqrt(h.edges[:-1] * h.edges[1:]))
    assert np.allclose(h.density_err, np.sqrt(h.counts) / (h.n_total * widths))
    # against the bin averages of the analytic pdf (normalised on the histogram range)
    dist = stats.lognorm(s=SIGMA, scale=math.exp(MU))
    expected = np.diff(dist.cdf(h.edges)) / widths / (dist.cdf(h.edges[-1]) - dist.cdf(h.edges[0]))
    ok = h.counts >= 25
    pulls = (h.density[ok] - expected[ok]) / h.density_err[ok]
    assert ok.sum() >= 15
    assert np.all(np.abs(pulls) < 4.0), pulls
    assert np.mean(pulls**2) < 2.0
    # and the pdf at the geometric centres, for narrow bins, within a few errors plus 1 %
    fine = log_histogram(m, bins_per_decade=20, m_min=2.0, m_max=40.0)
    model = pdf_lognormal(fine.centres, MU, SIGMA, m_min=2.0, m_max=40.0)
    assert np.all(np.abs(fine.density - model) < 4 * fine.density_err + 0.01 * model)


def test_histogram_power_law_range_and_pdf():
    m = power_law_sample(np.random.default_rng(32), 2.0, 200_000)
    h = log_histogram(m, bins_per_decade=5, m_min=1.0, m_max=1e3)
    assert h.edges.size == 16 and h.edges[0] == 1.0 and h.edges[-1] == 1e3
    assert np.allclose(h.edges, np.logspace(0, 3, 16))
    assert h.n_total == np.count_nonzero(m <= 1e3) < m.size  # the tail above 1e3 is left out
    widths = np.diff(h.edges)
    assert np.sum(h.density * widths) == pytest.approx(1.0, rel=1e-12)
    expected = np.diff(power_law_cdf(h.edges, 2.0, 1.0, 1e3)) / widths
    pulls = (h.density - expected) / h.density_err
    assert np.all(np.abs(pulls) < 4.0), pulls
    # fitted line over the histogram: the bin averages of pdf_power_law
    fit = fit_power_law(m, m_min=1.0, m_max=1e3)
    avg = [integrate.quad(fit.pdf, a, b)[0] / (b - a) for a, b in zip(h.edges[:-1], h.edges[1:])]
    assert np.all(np.abs(h.density - avg) < 4.0 * h.density_err)


def test_histogram_edge_cases():
    h = log_histogram([5.0, 5.0, 5.0], bins_per_decade=4)
    assert h.counts.tolist() == [3] and h.edges[0] < 5.0 < h.edges[-1]
    assert np.sum(h.density * h.widths) == pytest.approx(1.0)
    h = log_histogram([1.0, 10.0, 100.0], bins_per_decade=1, m_min=1.0, m_max=100.0)
    assert h.counts.tolist() == [1, 2]  # the right edge belongs to the last bin
    h = log_histogram([0.5, 2.0, 3.0, 500.0], m_min=1.0, m_max=10.0)
    assert h.n_total == 2 and h.counts.sum() == 2
    h = log_histogram([1.0, 2.0, 4.0], m_min=4.0)  # one mass at m_min: one bin above it
    assert h.n_total == 1 and h.edges[0] == 4.0 and h.edges[-1] > 4.0
    h = log_histogram([1.0, 2.0, 4.0], m_max=1.0)
    assert h.n_total == 1 and h.edges[-1] == 1.0 and h.edges[0] < 1.0


# --------------------------------------------------------------------------- densities


@pytest.mark.parametrize("m_min, m_max", [(None, None), (2.0, 30.0), (5.0, None), (None, 4.0)])
def test_pdf_lognormal_normalised(m_min, m_max):
    lo, hi = (m_min or 0.0), (m_max or np.inf)
    total = sum(
        integrate.quad(lambda t: pdf_lognormal(t, MU, SIGMA, m_min=m_min, m_max=m_max), a, b,
                       limit=200)[0]
        for a, b in [(lo, min(hi, 7.4)), (min(hi, 7.4), hi)] if b > a
    )
    assert total == pytest.approx(1.0, rel=1e-7)
    outside = [x for x in (lo * 0.5, hi * 2.0, -1.0) if 0 < x < np.inf and not lo <= x <= hi]
    assert np.all(pdf_lognormal(outside, MU, SIGMA, m_min=m_min, m_max=m_max) == 0.0)
    m = np.array([[1.0, 3.0], [7.0, 20.0]])
    assert pdf_lognormal(m, MU, SIGMA).shape == (2, 2)
    reference = stats.lognorm(s=SIGMA, scale=math.exp(MU)).pdf(m)
    assert np.allclose(pdf_lognormal(m, MU, SIGMA), reference, rtol=1e-12)


def test_pdf_lognormal_power_law_limit_is_stable():
    """A huge-sigma log-normal on a window is a power law of slope -1 - (ln m - mu) / sigma^2."""
    sigma = 1e3
    mu = -1.0 * sigma**2  # local slope -2 at m = 1
    p = pdf_lognormal(np.logspace(0, 3, 7), mu, sigma, m_min=1.0, m_max=1e3)
    q = pdf_power_law(np.logspace(0, 3, 7), 2.0, 1.0, 1e3)
    assert np.all(np.isfinite(p)) and np.allclose(p, q, rtol=1e-4)


@pytest.mark.parametrize(
    "tau, m_max", [(2.0, None), (2.5, None), (2.0, 1e3), (1.0, 50.0), (0.3, 50.0)]
)
def test_pdf_power_law_normalised(tau, m_max):
    hi = np.inf if m_max is None else m_max
    total = sum(integrate.quad(lambda t: pdf_power_law(t, tau, 1.0, m_max), a, b, limit=200)[0]
                for a, b in [(1.0, 10.0), (10.0, min(hi, 1e3)), (min(hi, 1e3), hi)] if b > a)
    assert total == pytest.approx(1.0, rel=1e-7)
    assert pdf_power_law(0.5, tau, 1.0, m_max) == 0.0
    if m_max is not None:
        assert pdf_power_law(2 * m_max, tau, 1.0, m_max) == 0.0


# --------------------------------------------------------------------------- validation


GOOD = np.arange(1.0, 101.0)


@pytest.mark.parametrize(
    "masses, match",
    [
        ([], "empty"),
        ([1.0, -2.0, 3.0], "positive"),
        ([1.0, 0.0, 3.0], "positive"),
        ([1.0, np.nan, 3.0], "NaN"),
        ([1.0, np.inf], "non-finite"),
        (["a", "b"], "numbers"),
    ],
)
@pytest.mark.parametrize(
    "call",
    [
        lambda m: log_histogram(m),
        lambda m: fit_lognormal(m),
        lambda m: fit_power_law(m, m_min=1.0),
        lambda m: compare_fits(m, m_min=1.0),
    ],
    ids=["histogram", "lognormal", "power_law", "compare"],
)
def test_bad_masses(call, masses, match):
    with pytest.raises(ValueError, match=match):
        call(masses)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: fit_lognormal(GOOD, m_min=10.0, m_max=10.0), "m_min .* smaller than m_max"),
        (lambda: fit_lognormal(GOOD, m_min=20.0, m_max=10.0), "m_min .* smaller than m_max"),
        (lambda: fit_power_law(GOOD, m_min=20.0, m_max=10.0), "m_min .* smaller than m_max"),
        (lambda: compare_fits(GOOD, m_min=20.0, m_max=10.0), "m_min .* smaller than m_max"),
        (lambda: log_histogram(GOOD, m_min=20.0, m_max=10.0), "m_min .* smaller than m_max"),
        (lambda: fit_lognormal(GOOD, m_min=-1.0), "m_min must be a positive"),
        (lambda: fit_power_law(GOOD, m_min=0.0), "m_min must be a positive"),
        (lambda: fit_power_law(GOOD, m_min=1.0, m_max=np.nan), "m_max must be a positive"),
        (lambda: fit_power_law(GOOD, m_min="x"), "m_min must be a positive"),
        (lambda: fit_power_law(GOOD, m_min=None), "m_min is required"),
        (lambda: fit_lognormal(GOOD, m_min=95.0), "too few masses"),
        (lambda: fit_power_law(GOOD, m_min=1.0, m_max=5.0), "too few masses"),
        (lambda: compare_fits(GOOD, m_min=200.0), "too few masses"),
        (lambda: fit_lognormal(GOOD[: MIN_FIT_POINTS - 1]), "too few masses"),
        (lambda: fit_lognormal(np.full(50, 3.0)), "are equal"),
        (lambda: fit_power_law(np.full(50, 3.0), m_min=3.0), "equal to m_min"),
        (lambda: fit_power_law(np.full(50, 3.0), m_min=1.0, m_max=9.0), "are equal"),
        (lambda: log_histogram(GOOD, bins_per_decade=0), "bins_per_decade"),
        (lambda: log_histogram(GOOD, bins_per_decade=2.5), "bins_per_decade"),
        (lambda: log_histogram(GOOD, m_min=500.0, m_max=900.0), "no mass"),
        (lambda: log_histogram(GOOD, m_min=500.0), "no mass"),
        (lambda: compare_fits(GOOD, m_min=1.0, alpha=1.5), "alpha"),
        (lambda: pdf_lognormal(GOOD, 1.0, 0.0), "sigma must be positive"),
        (lambda: pdf_lognormal(GOOD, np.nan, 1.0), "mu must be a finite"),
        (lambda: pdf_lognormal([1.0, np.nan], 1.0, 1.0), "NaN"),
        (lambda: pdf_power_law(GOOD, 1.0, 1.0), "tau must be > 1"),
        (lambda: pdf_power_law(GOOD, 2.0, 5.0, 2.0), "m_min .* smaller than m_max"),
    ],
)
def test_bad_options(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_discrete_not_implemented():
    with pytest.raises(NotImplementedError, match="continuous"):
        fit_power_law(GOOD, m_min=1.0, discrete=True)


def test_options_are_keyword_only():
    with pytest.raises(TypeError):
        fit_power_law(GOOD, 1.0)
    with pytest.raises(TypeError):
        log_histogram(GOOD, 5)


def test_results_are_frozen(lognormal_masses):
    h = log_histogram(lognormal_masses)
    results = [h, fit_lognormal(lognormal_masses), fit_power_law(lognormal_masses, m_min=10.0),
               compare_fits(lognormal_masses, m_min=10.0)]
    for r in results:
        with pytest.raises(dataclasses.FrozenInstanceError):
            r.n_total = 0
    with pytest.raises(ValueError):
        h.density[0] = 1.0  # arrays are read-only


def test_realisation_bootstrap_of_the_fits_sees_correlated_fragments():
    """mass_distribution with one array per realisation: the spread of tau over resampled
    realisations. Realisations that share tau: about the likelihood's error of independent
    masses. Realisations whose fragments share a tau of their own (as one avalanche's do): the
    likelihood's error is too small, the bootstrap's is not."""
    from shrinkwarp.analysis.stats import mass_distribution

    rng = np.random.default_rng(4)
    same = [power_law_sample(rng, 2.0, 400, m_min=2.5, m_max=300.0) for _ in range(40)]
    own = [power_law_sample(rng, 2.0 + 0.15 * rng.normal(), 400, m_min=2.5, m_max=300.0) for _ in range(40)]
    for groups, low, high in ((same, 0.6, 1.5), (own, 2.0, 10.0)):
        result = mass_distribution(groups, m_min=2.5, m_max=300.0, n_boot=100)
        fisher = result["comparison"].power_law.tau_err
        boot = result["bootstrap"]
        assert boot["n_boot"] == 100 and boot["failed"] == 0
        assert low < boot["power_law_tau_err"] / fisher < high
        assert np.isfinite(boot["lognormal_mu_err"]) and np.isfinite(boot["lognormal_sigma_err"])
    # one pooled array: no realisations to resample
    assert "bootstrap" not in mass_distribution(np.concatenate(same), m_min=2.5, m_max=300.0, n_boot=100)


# --------------------------------------------------------------------------- the KS range


@pytest.mark.parametrize("tau, seed, m_max", [(0.6, 1, 2000.0), (1.2, 2, 2000.0), (1.5, 3, 2000.0), (2.0, 4, 2000.0),
                                          (2.5, 5, 2000.0), (2.0, 6, None), (3.0, 7, None)])
def test_ks_distance_is_scipy_kstest_against_the_fitted_law(tau, seed, m_max):
    m = power_law_sample(np.random.default_rng(seed), tau, 3000, m_min=3.0, m_max=3000.0 if m_max else None)
    fit = fit_power_law(m, m_min=5.0, m_max=m_max)
    inside = m[(m >= 5.0) & (m <= (m_max or np.inf))]
    test = stats.kstest(inside, lambda x: power_law_cdf(x, fit.tau, 5.0, m_max))
    assert power_law_ks_distance(m, fit) == pytest.approx(test.statistic, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("tau, m_max", [(-3.0, 1e4), (0.3, 1e4), (1.0, 1e4), (1.0 + 1e-12, 1e4), (2.0, 1e4),
                                        (150.0, 1e4), (-150.0, 1e4), (2.0, None)])
def test_power_law_cdf_integrates_the_density(tau, m_max):
    from shrinkwarp.analysis.distributions import _power_law_cdf

    top = m_max or 1e6
    points = np.geomspace(2.0, top, 9)
    expected = [integrate.quad(lambda x: float(pdf_power_law(x, tau, 2.0, m_max)[()]), 2.0, x,
                               points=np.geomspace(2.0, x, 20)[1:-1], limit=400)[0] for x in points]
    got = _power_law_cdf(points, tau, 2.0, m_max)
    assert np.all(np.isfinite(got))  # no overflow, however steep
    np.testing.assert_allclose(got, expected, atol=1e-9)


def test_candidate_lower_ends_include_both_ends():
    from shrinkwarp.analysis.distributions import power_law_candidates

    grid = power_law_candidates(2.5, 100.0, 20)
    assert grid.size == 33 and grid[0] == 2.5 and grid[-1] == pytest.approx(2.5 * 10 ** (32 / 20))
    np.testing.assert_allclose(np.diff(np.log10(grid)), 1 / 20)
    assert power_law_candidates(1.0, 10.0, 5)[-1] == pytest.approx(10.0)  # an end on the grid is kept


def test_ks_range_of_a_pure_power_law_starts_low_and_finds_its_exponent():
    m = power_law_sample(np.random.default_rng(6), 2.0, 20000, m_min=2.5, m_max=5000.0)
    chosen = select_power_law_range(m, m_max=5000.0, m_lo=2.5)
    assert chosen.m_min < 50.0  # a single power law down to m_lo: no reason to start high
    assert within(chosen.fit.tau, 2.0, chosen.fit.tau_err)
    assert chosen.fit.m_min == chosen.m_min and chosen.fit.m_max == 5000.0
    assert chosen.ks_distance == pytest.approx(power_law_ks_distance(m, chosen.fit))
    assert chosen.ks_p_value > 0.1 and not chosen.on_edge
    # every candidate up to 5000 / 4 with 50 masses in range was tried, and the best of them kept
    from shrinkwarp.analysis.distributions import power_law_candidates

    grid = power_law_candidates(2.5, 1250.0, 20)
    enough = [g for g in grid if np.count_nonzero((m >= g) & (m <= 5000.0)) >= 50]
    assert chosen.candidates == len(enough) and chosen.m_min in enough
    distances = [power_law_ks_distance(m, fit_power_law(m, m_min=g, m_max=5000.0)) for g in enough]
    assert chosen.ks_distance == pytest.approx(min(distances)) and chosen.m_min == enough[int(np.argmin(distances))]
    # explicit candidates: only those up to m_max / min_span count
    few = select_power_law_range(m, m_max=5000.0, candidates=[2.5, 3.5, 10.0, 2000.0])
    assert few.candidates == 3 and few.m_min in (2.5, 3.5, 10.0)


def test_ks_range_flags_data_that_are_no_power_law():
    # a log-normal: the distance falls all the way to the last candidate, and the test rejects it
    m = np.random.default_rng(9).lognormal(math.log(30.0), 0.8, 40000)
    chosen = select_power_law_range(m, m_max=400.0, m_lo=2.5)
    assert chosen.on_edge and chosen.m_min == pytest.approx(2.5 * 10 ** (np.floor(20 * np.log10(40)) / 20))
    # (over a short enough range any smooth density passes for a power law: the flag, not the
    # p-value, is what tells this one)


def test_ks_range_starts_above_a_hump_that_a_fixed_range_takes_in():
    # fragments of a typical size (a log-normal hump near 40) under a power-law tail of tau = 2,
    # as in a layer below d_c: the fit from 2.5 is ruined by the hump, the KS range is not
    rng = np.random.default_rng(7)
    m = np.concatenate([rng.lognormal(math.log(40.0), 0.5, 20000),
                        power_law_sample(rng, 2.0, 8000, m_min=100.0, m_max=5000.0)])
    fixed = fit_power_law(m, m_min=2.5, m_max=5000.0)
    assert abs(fixed.tau - 2.0) > 0.5
    chosen = select_power_law_range(m, m_max=5000.0, m_lo=2.5)
    assert chosen.m_min >= 100.0
    assert within(chosen.fit.tau, 2.0, chosen.fit.tau_err)


def test_ks_range_refuses_what_it_cannot_choose():
    m = power_law_sample(np.random.default_rng(8), 2.0, 200, m_min=2.5, m_max=100.0)
    with pytest.raises(ValueError, match="leaves no range"):
        select_power_law_range(m, m_max=8.0, m_lo=2.5)  # m_max / 4 < m_lo
    with pytest.raises(ValueError, match="leaves 5000 masses"):
        select_power_law_range(m, m_max=100.0, m_lo=2.5, min_points=5000)
    for bad in ({"min_span": 1.0}, {"min_span": "4"}, {"per_decade": 0}, {"min_points": 3}, {"candidates": [3.0, 2.5]},
                {"candidates": []}, {"candidates": [50.0]}, {"m_lo": None}):
        with pytest.raises(ValueError):
            select_power_law_range(m, **{"m_max": 100.0, "m_lo": 2.5, **bad})
    with pytest.raises(ValueError, match="required"):
        select_power_law_range(m, m_max=None, m_lo=2.5)
    with pytest.raises(ValueError, match="of different values"):  # enough masses, all equal
        select_power_law_range(np.full(100, 5.0), m_max=100.0, m_lo=2.5)


def test_ks_power_law_of_a_statistics_file_entry():
    from shrinkwarp.analysis.stats import KS_MIN_P, ks_candidates, ks_power_law, ks_power_law_accepted

    grid = ks_candidates(2.5, 500.0)
    np.testing.assert_allclose(grid[:8], np.arange(2.5, 10.0, 1.0))  # between the lumps of whole cells
    assert grid[8] == 10.0 and grid[-1] <= 500.0 < grid[-1] * 10 ** (1 / 20)
    np.testing.assert_allclose(ks_candidates(2.5, 8.0), [2.5, 3.5, 4.5, 5.5, 6.5, 7.5])
    rng = np.random.default_rng(11)
    groups = [np.concatenate([rng.lognormal(math.log(40.0), 0.5, 1000),
                              power_law_sample(rng, 2.0, 400, m_min=100.0, m_max=5000.0)]) for _ in range(20)]
    out = ks_power_law(groups, m_lo=2.5, m_max=5000.0, n_boot=40, seed=3)
    chosen = select_power_law_range(np.concatenate(groups), m_max=5000.0, candidates=ks_candidates(2.5, 1250.0))
    assert out["m_min"] == chosen.m_min >= 100.0 and out["power_law_tau"] == chosen.fit.tau and out["n"] == chosen.fit.n
    assert out["distance"] == chosen.ks_distance and out["p_value"] == chosen.ks_p_value > KS_MIN_P
    assert out["on_edge"] == 0 and out["candidates"] == chosen.candidates and "CSN" in out["rule"]
    assert within(out["power_law_tau"], 2.0, out["bootstrap_power_law_tau_err"])
    # each resample chose its lower end again, above the hump as the whole did
    assert 60.0 <= out["bootstrap_m_min_p16"] <= out["m_min"] * 1.5 and out["bootstrap_m_min_p84"] >= out["bootstrap_m_min_p16"]
    assert out["bootstrap_failed"] == 0 and out["bootstrap_power_law_tau_err"] > 0
    assert ks_power_law_accepted({f"ks_{k}": v for k, v in out.items()})
    # no range: said, in words
    assert "leaves no range" in ks_power_law(groups, m_lo=2.5, m_max=8.0)["error"]
    for entry, accepted in (({}, False), ({"ks_error": "x"}, False), ({"ks_power_law_tau": 2.0}, True),
                            ({"ks_power_law_tau": 2.0, "ks_on_edge": 1, "ks_p_value": 0.9}, False),
                            ({"ks_power_law_tau": 2.0, "ks_on_edge": 0, "ks_p_value": 0.05}, False)):
        assert ks_power_law_accepted(entry) is accepted
