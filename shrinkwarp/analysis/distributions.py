"""Fragment mass distributions: logarithmic histograms and maximum-likelihood fits.

At a given damage the fragment masses of many realisations are pooled and p(m) is studied. The
paper fits a log-normal above the critical damage,

    p(m) = 1 / (m sigma sqrt(2 pi)) exp(-(ln m - mu)^2 / (2 sigma^2)),

and a power law p(m) ~ m^-tau (tau ~ 2) over a range of m below it. This module provides

* :func:`log_histogram`: density-normalised histogram on logarithmic bins with Poisson errors;
* :func:`fit_lognormal`: maximum-likelihood log-normal, truncated to [m_min, m_max] when a range
  is given;
* :func:`fit_power_law`: maximum-likelihood exponent on [m_min, m_max] (Clauset, Shalizi and
  Newman, SIAM Review 51, 661 (2009), "CSN" below, for m_max = None);
* :func:`compare_fits`: both fits on the same data and range, AIC, Akaike weights and the Vuong
  likelihood-ratio test of CSN section 5;
* :func:`select_power_law_range`: the lower end of a power-law range below a given m_max, chosen
  as in CSN section 3.3 (the fit closest to the data by the Kolmogorov-Smirnov distance), and
  :func:`power_law_ks_distance`, that distance for one fit;
* :func:`pdf_lognormal`, :func:`pdf_power_law`: the fitted densities, normalised on the fit range,
  for drawing fitted lines over histograms.

Masses are treated as continuous. In the simulations a fragment mass is a sum of Voronoi cell
areas of about 1 each, so masses are nearly but not exactly integers; the continuous likelihoods
are accurate where the range starts at several cell areas (the discrete power law of CSN is not
implemented). A fit on [m_min, m_max] uses only the masses with m_min <= m <= m_max, normalises
its density on that range and reports their number as ``n``. To overlay a fitted density on a
:class:`Histogram` taken over a wider range, scale it by ``fit.n / hist.n_total``.

All results are frozen dataclasses; all invalid input raises ValueError naming the problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, special

__all__ = [
    "MIN_FIT_POINTS",
    "Histogram",
    "LognormalFit",
    "PowerLawFit",
    "Comparison",
    "log_histogram",
    "fit_lognormal",
    "fit_power_law",
    "compare_fits",
    "PowerLawRange",
    "power_law_candidates",
    "select_power_law_range",
    "power_law_ks_distance",
    "pdf_lognormal",
    "pdf_power_law",
]

MIN_FIT_POINTS = 10
"""Fewest masses in the fit range that a fit accepts."""

_POWER_LAW_LIMIT = 30.0
"""A truncated log-normal fit whose sigma exceeds this many times the spread of ln m in the range
is reported as unconverged: it has degenerated to (nearly) a power law, mu and sigma are not
determined and only its likelihood is meaningful."""

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_SQRT2 = math.sqrt(2.0)

LOGNORMAL = "lognormal"
POWER_LAW = "power_law"


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class Histogram:
    """Density-normalised histogram on logarithmic bins (arrays are read-only).

    Attributes:
        edges: Bin edges, shape (nbins + 1,), geometrically spaced from m_min to m_max.
        centres: Geometric bin centres sqrt(edges[i] * edges[i + 1]).
        density: counts / (n_total * width), so that sum(density * width) = 1.
        density_err: Poisson error sqrt(counts) / (n_total * width) (0 for empty bins).
        counts: Number of masses in each bin (the last bin includes its right edge).
        n_total: Number of masses counted, those with m_min <= m <= m_max.
    """

    edges: np.ndarray
    centres: np.ndarray
    density: np.ndarray
    density_err: np.ndarray
    counts: np.ndarray
    n_total: int

    @property
    def widths(self) -> np.ndarray:
        """Bin widths edges[i + 1] - edges[i]."""
        return np.diff(self.edges)


@dataclass(frozen=True)
class LognormalFit:
    """Maximum-likelihood log-normal fit.

    Attributes:
        mu: Mean of ln m of the (untruncated) log-normal.
        sigma: Standard deviation of ln m of the (untruncated) log-normal.
        mu_err: Standard error of mu from the inverse observed Fisher information.
        sigma_err: Standard error of sigma, likewise.
        cov_mu_sigma: Covariance of (mu, sigma), likewise.
        log_likelihood: Maximised log-likelihood of the masses in the range (density in m).
        aic: Akaike information criterion 2 k - 2 log_likelihood with k = 2.
        n: Number of masses in the fit range.
        m_min: Lower end of the truncation range (None: untruncated below).
        m_max: Upper end of the truncation range (None: untruncated above).
        converged: False when the numerical fit did not reach a well-determined interior
            maximum (positive definite Hessian, vanishing score); then the errors are NaN or
            meaningless. A truncated log-normal approaches a power law as sigma -> inf (with
            mu -> -inf), so on power-law data the fit runs off towards large sigma (more than
            30 times the spread of ln m) and is reported unconverged, while its log_likelihood
            is still the supremum and can be compared with the power law's.
        message: How the fit ended.
    """

    mu: float
    sigma: float
    mu_err: float
    sigma_err: float
    cov_mu_sigma: float
    log_likelihood: float
    aic: float
    n: int
    m_min: float | None
    m_max: float | None
    converged: bool
    message: str

    @property
    def truncated(self) -> bool:
        """Whether the likelihood was truncated to [m_min, m_max]."""
        return self.m_min is not None or self.m_max is not None

    def pdf(self, m) -> np.ndarray:
        """The fitted density, normalised on the fit range (see :func:`pdf_lognormal`)."""
        return pdf_lognormal(m, self.mu, self.sigma, m_min=self.m_min, m_max=self.m_max)


@dataclass(frozen=True)
class PowerLawFit:
    """Maximum-likelihood power-law fit p(m) ~ m^-tau on [m_min, m_max].

    Attributes:
        tau: Fitted exponent.
        tau_err: Standard error of tau: (tau - 1) / sqrt(n) for m_max = None (CSN eq. 3.7), the
            inverse Fisher information for a finite m_max.
        log_likelihood: Maximised log-likelihood of the masses in the range (density in m).
        aic: Akaike information criterion 2 k - 2 log_likelihood with k = 1.
        n: Number of masses in the fit range.
        m_min: Lower end of the range.
        m_max: Upper end of the range (None: unbounded).
    """

    tau: float
    tau_err: float
    log_likelihood: float
    aic: float
    n: int
    m_min: float
    m_max: float | None

    def pdf(self, m) -> np.ndarray:
        """The fitted density, normalised on the fit range (see :func:`pdf_power_law`)."""
        return pdf_power_law(m, self.tau, self.m_min, self.m_max)


@dataclass(frozen=True)
class Comparison:
    """Log-normal against power law on the same masses and range.

    Attributes:
        lognormal: The truncated log-normal fit on [m_min, m_max].
        power_law: The power-law fit on [m_min, m_max].
        aic_lognormal: AIC of the log-normal (k = 2).
        aic_power_law: AIC of the power law (k = 1).
        delta_aic: AIC of the worse model minus that of the better one (>= 0).
        weight_lognormal: Akaike weight of the log-normal.
        weight_power_law: Akaike weight of the power law (the two weights sum to 1).
        log_likelihood_ratio: R = sum_i [ln p_pl(m_i) - ln p_ln(m_i)]; R > 0 favours the power law
            (the sign convention of CSN section 5).
        normalized_ratio: R / (sqrt(n) s), s the standard deviation of the pointwise terms; about
            standard normal when both models are equally far from the truth.
        p_value: Two-sided Vuong p-value erfc(|R| / sqrt(2 n s^2)); when it is large (CSN use
            0.1) the sign of R is not significant and the data cannot tell the models apart.
        preferred: "lognormal" or "power_law", the model of lower AIC.
        vuong_preferred: The model favoured by the sign of R when p_value < alpha, else None
            (the Vuong test is inconclusive).
        alpha: Significance level used for vuong_preferred.
        n: Number of masses in the range.
        m_min: Lower end of the range.
        m_max: Upper end of the range (None: unbounded).
    """

    lognormal: LognormalFit
    power_law: PowerLawFit
    aic_lognormal: float
    aic_power_law: float
    delta_aic: float
    weight_lognormal: float
    weight_power_law: float
    log_likelihood_ratio: float
    normalized_ratio: float
    p_value: float
    preferred: str
    vuong_preferred: str | None
    alpha: float
    n: int
    m_min: float
    m_max: float | None


# --------------------------------------------------------------------------- validation


def _as_masses(masses, name: str = "masses") -> np.ndarray:
    """Flattened float64 copy of positive finite masses, or ValueError."""
    try:
        arr = np.asarray(masses, dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers ({exc})") from None
    if arr.size == 0:
        raise ValueError(f"{name} is empty")
    bad = ~np.isfinite(arr)
    if bad.any():
        raise ValueError(
            f"{name} contain {int(bad.sum())} non-finite values (NaN or inf), "
            f"the first at index {int(np.argmax(bad))}"
        )
    nonpos = arr <= 0.0
    if nonpos.any():
        raise ValueError(
            f"{name} must be positive: {int(nonpos.sum())} values <= 0 "
            f"(smallest {arr.min()!r})"
        )
    return arr


def _as_bound(value, name: str) -> float | None:
    """None, or a positive finite float; ValueError otherwise."""
    if value is None:
        return None
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a positive finite number (got {value!r})")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number (got {value!r})") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive finite number (got {value!r})")
    return v


def _check_range(m_min: float | None, m_max: float | None) -> None:
    if m_min is not None and m_max is not None and not m_min < m_max:
        raise ValueError(f"m_min ({m_min!r}) must be smaller than m_max ({m_max!r})")


def _as_real(value, name: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a finite number (got {value!r})")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number (got {value!r})") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number (got {value!r})")
    return v


def _range_desc(m_min: float | None, m_max: float | None) -> str:
    lo = "0" if m_min is None else f"{m_min:g}"
    hi = "inf" if m_max is None else f"{m_max:g}"
    return f"[{lo}, {hi}]"


def _select(arr: np.ndarray, m_min: float | None, m_max: float | None) -> np.ndarray:
    """Masses with m_min <= m <= m_max; ValueError if fewer than MIN_FIT_POINTS."""
    keep = np.ones(arr.shape, dtype=bool)
    if m_min is not None:
        keep &= arr >= m_min
    if m_max is not None:
        keep &= arr <= m_max
    sel = arr[keep]
    if sel.size < MIN_FIT_POINTS:
        raise ValueError(
            f"too few masses in the fit range {_range_desc(m_min, m_max)}: {sel.size} of "
            f"{arr.size}; a fit needs at least {MIN_FIT_POINTS}"
        )
    return sel


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------- histogram


def log_histogram(masses, *, bins_per_decade: int = 5, m_min=None, m_max=None) -> Histogram:
    """Histogram of masses on logarithmic bins, normalised as a probability density.

    The range [m_min, m_max] (default: smallest and largest mass) is cut into
    ceil(bins_per_decade * log10(m_max / m_min)) geometrically equal bins, so that each spans at
    most 1 / bins_per_decade decades and the edges start at m_min. Masses outside the range are
    not counted and do not enter the normalisation. A range that would be empty (all masses
    equal, or only one mass at a given m_min / m_max) is widened to one bin of
    1 / bins_per_decade decades.

    Args:
        masses: Positive finite fragment masses (any shape, flattened).
        bins_per_decade: Bins per decade of m, a positive integer.
        m_min: Lower edge of the first bin (default: smallest mass).
        m_max: Upper edge of the last bin (default: largest mass).

    Returns:
        Histogram whose density satisfies sum(density * widths) = 1.

    Raises:
        ValueError: For invalid masses, bins_per_decade or range, or no mass in the range.
    """
    arr = _as_masses(masses)
    if isinstance(bins_per_decade, bool) or not isinstance(bins_per_decade, (int, np.integer)):
        raise ValueError(f"bins_per_decade must be a positive integer (got {bins_per_decade!r})")
    if bins_per_decade < 1:
        raise ValueError(f"bins_per_decade must be a positive integer (got {bins_per_decade!r})")
    lo = _as_bound(m_min, "m_min")
    hi = _as_bound(m_max, "m_max")
    _check_range(lo, hi)
    step = 10.0 ** (1.0 / bins_per_decade)
    if lo is None and hi is None and arr.min() == arr.max():
        # all masses equal: one bin of 1 / bins_per_decade decades around them
        lo, hi = float(arr.min()) / math.sqrt(step), float(arr.max()) * math.sqrt(step)
    if lo is None:
        lo = float(arr.min())
        if hi is not None and lo > hi:
            raise ValueError(f"no mass is at or below m_max ({hi!r})")
        if hi is not None and lo == hi:
            lo = hi / step
    if hi is None:
        hi = float(arr.max())
        if hi < lo:
            raise ValueError(f"no mass is at or above m_min ({lo!r})")
        if hi == lo:
            hi = lo * step
    nbins = max(1, math.ceil(bins_per_decade * math.log10(hi / lo) - 1e-9))
    edges = np.geomspace(lo, hi, nbins + 1)
    edges[0], edges[-1] = lo, hi
    inside = arr[(arr >= lo) & (arr <= hi)]
    if inside.size == 0:
        raise ValueError(f"no mass lies in the histogram range [{lo:g}, {hi:g}]")
    counts, _ = np.histogram(inside, bins=edges)
    n_total = int(inside.size)
    widths = np.diff(edges)
    density = counts / (n_total * widths)
    density_err = np.sqrt(counts) / (n_total * widths)
    centres = np.sqrt(edges[:-1] * edges[1:])
    return Histogram(
        edges=_readonly(edges),
        centres=_readonly(centres),
        density=_readonly(density),
        density_err=_readonly(density_err),
        counts=_readonly(counts.astype(np.int64)),
        n_total=n_total,
    )


# --------------------------------------------------------------------------- log-normal core
#
# With x = ln m, the log-normal is a normal in x. For numerical stability (a truncated
# log-normal whose sigma -> inf, mu -> -inf approaches a power law), it is written about a
# reference point x0:  u = x - x0,  s = (mu - x0) / sigma^2, so that
#     ln p_x(x) = -u^2 / (2 sigma^2) + s u - ln(sigma sqrt(2 pi)) - K,
#     K = ln[Phi(b) - Phi(a)] + s^2 sigma^2 / 2,
#     a = ua / sigma - s sigma,  b = ub / sigma - s sigma,
# where ua, ub are the window ends in u. K is computed with erfcx so that the large s^2 sigma^2 / 2
# cancels analytically; every term above stays O(1) for data inside the window.


def _log_mass_shifted(ua: float, ub: float, s: float, sigma: float) -> float:
    """K = ln(Phi(b) - Phi(a)) + s^2 sigma^2 / 2 for the window [ua, ub] (may be infinite)."""
    a = -math.inf if ua == -math.inf else ua / sigma - s * sigma
    b = math.inf if ub == math.inf else ub / sigma - s * sigma
    if a >= 0.0:
        # both ends in the upper tail: Phi(b) - Phi(a) = Q(a) - Q(b),
        # Q(t) = erfcx(t / sqrt 2) / 2 e^{-t^2 / 2}
        head = math.log(0.5 * special.erfcx(a / _SQRT2)) - ua * ua / (2.0 * sigma * sigma) + s * ua
        if b == math.inf:
            return head
        d = (
            math.log(special.erfcx(b / _SQRT2))
            - math.log(special.erfcx(a / _SQRT2))
            - ((ub * ub - ua * ua) / (2.0 * sigma * sigma) - s * (ub - ua))
        )
        return head + math.log(-math.expm1(d))
    if b <= 0.0:
        # both ends in the lower tail: Phi(t) = erfcx(-t / sqrt 2) / 2 e^{-t^2 / 2}
        head = math.log(0.5 * special.erfcx(-b / _SQRT2)) - ub * ub / (2.0 * sigma * sigma) + s * ub
        if a == -math.inf:
            return head
        d = (
            math.log(special.erfcx(-a / _SQRT2))
            - math.log(special.erfcx(-b / _SQRT2))
            - ((ua * ua - ub * ub) / (2.0 * sigma * sigma) - s * (ua - ub))
        )
        return head + math.log(-math.expm1(d))
    # a < 0 < b: the window contains the mode of the normal in x
    eb = 1.0 if b == math.inf else math.erf(b / _SQRT2)
    ea = 1.0 if a == -math.inf else math.erf(-a / _SQRT2)
    return math.log(0.5 * (eb + ea)) + 0.5 * (s * sigma) ** 2


def _lognormal_logpdf_x(u: np.ndarray, s: float, sigma: float, ua: float, ub: float) -> np.ndarray:
    """ln p_x at u = x - x0 for the truncated normal in x (see the note above)."""
    k = _log_mass_shifted(ua, ub, s, sigma)
    return -u * u / (2.0 * sigma * sigma) + s * u - math.log(sigma) - _LOG_SQRT_2PI - k


def _window(m_min: float | None, m_max: float | None, x0: float) -> tuple[float, float]:
    ua = -math.inf if m_min is None else math.log(m_min) - x0
    ub = math.inf if m_max is None else math.log(m_max) - x0
    return ua, ub


def _lognormal_loglik_points(m: np.ndarray, mu: float, sigma: float, m_min, m_max) -> np.ndarray:
    """Pointwise ln p(m) of the (truncated) log-normal, stable for large sigma."""
    x = np.log(m)
    x0 = float(x.mean())
    ua, ub = _window(m_min, m_max, x0)
    s = (mu - x0) / (sigma * sigma)
    return _lognormal_logpdf_x(x - x0, s, sigma, ua, ub) - x


def fit_lognormal(masses, *, m_min=None, m_max=None) -> LognormalFit:
    """Maximum-likelihood log-normal fit, truncated to [m_min, m_max] when a range is given.

    Without a range the closed form applies: mu = mean(ln m), sigma^2 = mean((ln m - mu)^2) (the
    1/n maximum-likelihood variance), with errors sigma / sqrt(n) and sigma / sqrt(2 n). With
    m_min and/or m_max only the masses in the range are used and the likelihood is that of the
    log-normal truncated to the range, p(m) / [F(m_max) - F(m_min)]; it is maximised numerically
    (scipy.optimize L-BFGS-B from the untruncated moments and, with m_min, from near the
    power-law limit) and the errors come from the inverse of the numerical
    Hessian of -ln L (observed Fisher information). mu and sigma are always those of the
    untruncated log-normal.

    Args:
        masses: Positive finite fragment masses (any shape, flattened).
        m_min: Lower end of the truncation range, or None.
        m_max: Upper end of the truncation range, or None.

    Returns:
        LognormalFit.

    Raises:
        ValueError: For invalid masses or range, fewer than MIN_FIT_POINTS masses in the range,
            or masses in the range that are all equal.
    """
    arr = _as_masses(masses)
    lo = _as_bound(m_min, "m_min")
    hi = _as_bound(m_max, "m_max")
    _check_range(lo, hi)
    m = _select(arr, lo, hi)
    n = int(m.size)
    x = np.log(m)
    x0 = float(x.mean())
    u = x - x0
    var = float(np.mean(u * u))
    if not var > 0.0:
        raise ValueError(
            f"all {n} masses in the fit range {_range_desc(lo, hi)} are equal; "
            "sigma cannot be fitted"
        )
    sx = math.sqrt(var)

    if lo is None and hi is None:
        mu, sigma = x0, sx
        loglik = -float(x.sum()) - n * (math.log(sigma) + _LOG_SQRT_2PI + 0.5)
        return LognormalFit(
            mu=mu, sigma=sigma, mu_err=sigma / math.sqrt(n), sigma_err=sigma / math.sqrt(2 * n),
            cov_mu_sigma=0.0, log_likelihood=loglik, aic=4.0 - 2.0 * loglik, n=n,
            m_min=None, m_max=None, converged=True, message="closed form",
        )

    ua, ub = _window(lo, hi, x0)
    sum_u = float(u.sum())
    sum_u2 = float((u * u).sum())
    sum_x = float(x.sum())

    def nll(s: float, v: float) -> float:
        """-ln L as a function of s and v = ln sigma (total over the n masses)."""
        sigma = math.exp(v)
        k = _log_mass_shifted(ua, ub, s, sigma)
        return (
            sum_u2 / (2.0 * sigma * sigma) - s * sum_u
            + n * (v + _LOG_SQRT_2PI + k) + sum_x
        )

    def objective(theta: np.ndarray) -> float:
        try:
            val = nll(float(theta[0]), float(theta[1])) / n
        except (ValueError, OverflowError):  # log(0) or overflow far from the optimum
            return 1e300
        return val if math.isfinite(val) else 1e300

    v_lo, v_hi = math.log(sx) - 10.0, math.log(sx) + 12.0
    bounds = [(None, None), (v_lo, v_hi)]
    # start 1: the untruncated moments; start 2: near the power-law limit with the CSN slope
    starts = [np.array([0.0, math.log(sx)])]
    if lo is not None:
        y_mean = float(np.mean(x - math.log(lo)))
        if y_mean > 0.0:
            starts.append(np.array([-1.0 / y_mean, math.log(sx) + 3.0]))
    best = None
    for start in starts:
        res = optimize.minimize(
            objective, start, method="L-BFGS-B", bounds=bounds,
            options={"ftol": 1e-15, "gtol": 1e-10, "maxiter": 2000},
        )
        if best is None or res.fun < best.fun:
            best = res
    s_hat, v_hat = float(best.x[0]), float(best.x[1])
    sigma = math.exp(v_hat)
    mu = x0 + s_hat * sigma * sigma
    loglik = -nll(s_hat, v_hat)

    # observed information in (s, v), where the problem is well conditioned, then mapped to
    # (mu, sigma) with the Jacobian of mu = x0 + s e^{2v}, sigma = e^v
    at_bound = v_hat > v_hi - 1e-6 or v_hat < v_lo + 1e-6
    h = np.array([1e-3 / sx, 1e-3])
    theta = np.array([s_hat, v_hat])
    hess = np.empty((2, 2))
    f0 = nll(*theta)
    for i in range(2):
        ei = np.zeros(2)
        ei[i] = h[i]
        hess[i, i] = (nll(*(theta + ei)) - 2.0 * f0 + nll(*(theta - ei))) / h[i] ** 2
        for j in range(i + 1, 2):
            ej = np.zeros(2)
            ej[j] = h[j]
            hess[i, j] = hess[j, i] = (
                nll(*(theta + ei + ej)) - nll(*(theta + ei - ej))
                - nll(*(theta - ei + ej)) + nll(*(theta - ei - ej))
            ) / (4.0 * h[i] * h[j])
    grad = np.array([
        (nll(*(theta + np.eye(2)[i] * h[i])) - nll(*(theta - np.eye(2)[i] * h[i]))) / (2 * h[i])
        for i in range(2)
    ])
    mu_err = sigma_err = cov = math.nan
    converged = False
    span = float(x.max() - x.min())
    if at_bound and v_hat < v_lo + 1e-6:
        message = "sigma reached its lower bound"
    elif at_bound or sigma > _POWER_LAW_LIMIT * max(span, sx):
        message = (
            f"sigma -> inf (sigma = {sigma:.3g} against a spread of ln m of {span:.3g}): the "
            "truncated log-normal degenerates to a power law on this range"
        )
    else:
        try:
            np.linalg.cholesky(hess)
            pd = True
        except np.linalg.LinAlgError:
            pd = False
        if not pd or not np.all(np.isfinite(hess)):
            message = "Hessian of -ln L is not positive definite at the optimum"
        else:
            cov_sv = np.linalg.inv(hess)
            jac = np.array([[sigma * sigma, 2.0 * s_hat * sigma * sigma], [0.0, sigma]])
            cov_ms = jac @ cov_sv @ jac.T
            mu_err = math.sqrt(cov_ms[0, 0])
            sigma_err = math.sqrt(cov_ms[1, 1])
            cov = float(cov_ms[0, 1])
            # Newton decrement: distance to the true optimum in units of the standard errors
            decrement = float(np.sqrt(abs(grad @ cov_sv @ grad)))
            converged = decrement < 1e-3
            message = "converged" if converged else (
                f"maximum not reached: {decrement:.2g} standard errors away "
                f"(optimizer: {best.message})"
            )
    return LognormalFit(
        mu=float(mu), sigma=float(sigma), mu_err=float(mu_err), sigma_err=float(sigma_err),
        cov_mu_sigma=float(cov), log_likelihood=float(loglik), aic=4.0 - 2.0 * float(loglik),
        n=n, m_min=lo, m_max=hi, converged=converged, message=message,
    )


# --------------------------------------------------------------------------- power-law core
#
# With y = ln(m / m_min) in [0, L], L = ln(m_max / m_min), and k = tau - 1:
#     ln p(m) = -ln m_min - tau y - ln I,   I = integral_0^L e^{-k t} dt = L g(k L),
#     g(z) = (1 - e^{-z}) / z  (g(0) = 1).
# The likelihood is an exponential family in tau: the MLE matches the model mean of y to the
# sample mean, and the Fisher information n Var(y) equals the observed one.


def _log_g(z: float) -> float:
    """ln((1 - e^{-z}) / z), stable for all real z."""
    if abs(z) < 1e-8:
        return -0.5 * z
    if z > 0.0:
        return math.log(-math.expm1(-z)) - math.log(z)
    w = -z
    return w + math.log(-math.expm1(-w)) - math.log(w)


def _mean_frac(z: float) -> float:
    """Mean of t / L for density ~ e^{-z t / L} on [0, L]: 1/z - 1/(e^z - 1)."""
    if abs(z) < 1e-4:
        return 0.5 - z / 12.0 + z**3 / 720.0
    if z > 700.0:
        return 1.0 / z
    return 1.0 / z - 1.0 / math.expm1(z)


def _var_frac(z: float) -> float:
    """Variance of t / L for density ~ e^{-z t / L} on [0, L]: 1/z^2 - 1/(4 sinh^2(z/2))."""
    if abs(z) < 1e-3:
        return 1.0 / 12.0 - z * z / 240.0
    if abs(z) > 700.0:
        return 1.0 / (z * z)
    return 1.0 / (z * z) - 1.0 / (4.0 * math.sinh(0.5 * z) ** 2)


def _power_law_logpdf(m: np.ndarray, tau: float, m_min: float, m_max: float | None) -> np.ndarray:
    y = np.log(m / m_min)
    if m_max is None:
        return math.log(tau - 1.0) - math.log(m_min) - tau * y
    big_l = math.log(m_max / m_min)
    return -math.log(m_min) - tau * y - math.log(big_l) - _log_g((tau - 1.0) * big_l)


def fit_power_law(masses, *, m_min, m_max=None, discrete: bool = False) -> PowerLawFit:
    """Maximum-likelihood exponent of p(m) ~ m^-tau on [m_min, m_max].

    For m_max = None this is CSN eq. (3.1) and (3.7): tau = 1 + n / sum ln(m_i / m_min) with error
    (tau - 1) / sqrt(n), using the masses m >= m_min. For a finite m_max the density is normalised
    on [m_min, m_max] (tau may then take any real value) and the likelihood equation, which
    matches the model mean of ln(m / m_min) to the sample mean, is solved with scipy.optimize
    (Brent); the error is the inverse square root of the Fisher information n Var(ln m), which
    for this exponential family equals the observed information.

    Args:
        masses: Positive finite fragment masses (any shape, flattened).
        m_min: Lower end of the range (required, > 0).
        m_max: Upper end of the range, or None for an unbounded power law.
        discrete: Must be False: masses are treated as continuous (see the module docstring).

    Returns:
        PowerLawFit.

    Raises:
        ValueError: For invalid masses or range, fewer than MIN_FIT_POINTS masses in the range,
            or masses in the range that are all equal.
        NotImplementedError: For discrete=True.
    """
    if discrete:
        raise NotImplementedError(
            "the discrete power law is not implemented; masses are treated as continuous"
        )
    arr = _as_masses(masses)
    if m_min is None:
        raise ValueError("m_min is required for a power-law fit")
    lo = _as_bound(m_min, "m_min")
    hi = _as_bound(m_max, "m_max")
    _check_range(lo, hi)
    m = _select(arr, lo, hi)
    n = int(m.size)
    y = np.log(m / lo)
    sum_y = float(y.sum())
    if hi is None:
        if not sum_y > 0.0:
            raise ValueError(
                f"all {n} masses in the fit range are equal to m_min ({lo!r}); tau cannot be fitted"
            )
        tau = 1.0 + n / sum_y
        tau_err = (tau - 1.0) / math.sqrt(n)
    else:
        big_l = math.log(hi / lo)
        target = sum_y / n / big_l  # sample mean of t / L, in (0, 1)
        if not 0.0 < target < 1.0 or float(y.max() - y.min()) == 0.0:
            raise ValueError(
                f"all {n} masses in the fit range {_range_desc(lo, hi)} are equal; "
                "tau cannot be fitted"
            )

        def score(z: float) -> float:
            return _mean_frac(z) - target

        # _mean_frac decreases from 1 (z -> -inf) to 0 (z -> inf); bracket the root
        z_lo, z_hi = -1.0, 1.0
        while score(z_lo) < 0.0:
            z_lo *= 2.0
            if z_lo < -1e7:
                raise ValueError("masses pile up at m_max; tau cannot be fitted")
        while score(z_hi) > 0.0:
            z_hi *= 2.0
            if z_hi > 1e7:
                raise ValueError("masses pile up at m_min; tau cannot be fitted")
        z = optimize.brentq(score, z_lo, z_hi, xtol=1e-14, rtol=1e-14, maxiter=500)
        tau = 1.0 + z / big_l
        tau_err = 1.0 / (math.sqrt(n * _var_frac(z)) * big_l)
    loglik = float(_power_law_logpdf(m, tau, lo, hi).sum())
    return PowerLawFit(
        tau=float(tau), tau_err=float(tau_err), log_likelihood=loglik, aic=2.0 - 2.0 * loglik,
        n=n, m_min=lo, m_max=hi,
    )


def _power_law_cdf(m: np.ndarray, tau: float, m_min: float, m_max: float | None) -> np.ndarray:
    """CDF on [m_min, m_max] of the power law normalised there (``_power_law_logpdf``), written
    so that no term overflows: (e^{a t} - 1) / (e^{a L} - 1) with a = 1 - tau, t = ln(m / m_min),
    L = ln(m_max / m_min), for a L > 0 as e^{a (t - L)} (1 - e^{-a t}) / (1 - e^{-a L})."""
    t = np.log(m / m_min)
    a = 1.0 - tau
    if m_max is None:  # tau > 1
        return -np.expm1(a * t)
    big_l = math.log(m_max / m_min)
    if abs(a * big_l) < 1e-10:
        return t / big_l
    if a * big_l > 0.0:
        return np.exp(a * (t - big_l)) * (-np.expm1(-a * t)) / -math.expm1(-a * big_l)
    return np.expm1(a * t) / math.expm1(a * big_l)


def _ks_sorted(m: np.ndarray, fit: PowerLawFit) -> float:
    model = _power_law_cdf(m, fit.tau, fit.m_min, fit.m_max)
    i = np.arange(1, m.size + 1)
    return float(max(np.max(i / m.size - model), np.max(model - (i - 1) / m.size)))


def power_law_ks_distance(masses, fit: PowerLawFit) -> float:
    """Kolmogorov-Smirnov distance, max |S(m) - P(m)|, between the masses in ``fit``'s range
    [m_min, m_max] (their empirical CDF S) and the fitted power law's CDF P on that range (CSN
    eq. 3.9)."""
    return _ks_sorted(np.sort(_select(_as_masses(masses), fit.m_min, fit.m_max)), fit)


@dataclass(frozen=True)
class PowerLawRange:
    """The lower end of a power-law range that ``select_power_law_range`` chose.

    Attributes:
        m_min: The chosen lower end.
        ks_distance: Kolmogorov-Smirnov distance D of the masses in [m_min, m_max] to the power
            law fitted to them (the smallest over the candidates).
        ks_p_value: The Kolmogorov distribution's probability of a distance beyond D for n
            masses drawn from a fully specified law (``scipy.stats.kstwobign`` at D sqrt(n)). With
            tau fitted to these masses and m_min chosen among the candidates, a power law gives
            smaller distances than that, so this p is an upper bound: where it is small (below
            0.1, say) the data reject the power law on this range. CSN's p-value (their section
            4.1, a bootstrap over synthetic data sets) is stricter, and not computed here.
        on_edge: Whether m_min is the last candidate that the span (``min_span``) or the number
            of masses (``min_points``) allowed: the distance was still falling there, so the range
            is set by those limits, not by the data.
        fit: The power-law fit on [m_min, m_max].
        candidates: How many lower ends were tried (those leaving enough masses in range).
    """

    m_min: float
    ks_distance: float
    ks_p_value: float
    on_edge: bool
    fit: PowerLawFit
    candidates: int


def power_law_candidates(m_lo: float, top: float, per_decade: int = 20) -> np.ndarray:
    """The default lower ends of ``select_power_law_range``: m_lo * 10^(k / per_decade) for
    k = 0, 1, ... up to ``top`` (both ends included)."""
    count = int(math.floor(per_decade * math.log10(top / m_lo) + 1e-9)) + 1
    return m_lo * 10.0 ** (np.arange(count) / per_decade)


def select_power_law_range(masses, *, m_max, m_lo=None, candidates=None, min_span: float = 4.0,
                           per_decade: int = 20, min_points: int = 50) -> PowerLawRange:
    """Choose the lower end of a power law's range below ``m_max`` by the method of CSN section
    3.3: of the candidate lower ends up to m_max / min_span that leave at least ``min_points``
    masses in [m_min, m_max], the one whose power-law fit on that range lies closest to the
    masses there by the Kolmogorov-Smirnov distance.

    The candidates are ``candidates`` (any increasing positive values) or, by default,
    ``power_law_candidates(m_lo, m_max / min_span, per_decade)``.

    A fixed lower end takes in whatever lies above it: fragments of a typical size make a hump
    that a power law fitted across it cannot describe (its exponent then depends on the range,
    not on the tail). The KS choice starts the range where the masses follow one power law up
    to m_max, if they do: check ``ks_p_value`` and ``on_edge`` (a choice is always made). The
    upper end stays fixed (truncation, as in ``fit_power_law``), unlike CSN's unbounded tail.

    Raises:
        ValueError: For invalid masses, bounds or candidates, or when no candidate leaves
            ``min_points`` masses in its range or none of those can be fitted (masses all equal).
    """
    from scipy import stats as _stats

    arr = _as_masses(masses)
    hi = _as_bound(m_max, "m_max")
    if hi is None:
        raise ValueError("m_max is required")
    span_ok = (isinstance(min_span, (int, float, np.integer, np.floating)) and not isinstance(min_span, bool)
               and math.isfinite(min_span) and min_span > 1.0)
    if not span_ok:
        raise ValueError(f"min_span must be a finite number > 1, got {min_span!r}")
    if not (isinstance(per_decade, (int, np.integer)) and not isinstance(per_decade, bool) and per_decade >= 1):
        raise ValueError(f"per_decade must be an integer >= 1, got {per_decade!r}")
    if not (isinstance(min_points, (int, np.integer)) and not isinstance(min_points, bool)
            and min_points >= MIN_FIT_POINTS):
        raise ValueError(f"min_points must be an integer >= {MIN_FIT_POINTS}, got {min_points!r}")
    top = hi / float(min_span)
    if candidates is None:
        lo = _as_bound(m_lo, "m_lo")
        if lo is None:
            raise ValueError("m_lo or candidates is required")
        if not lo <= top:
            raise ValueError(f"m_lo ({lo:g}) leaves no range of a factor {float(min_span):g} below m_max ({hi:g})")
        starts = power_law_candidates(lo, top, per_decade)
    else:
        starts = np.asarray(candidates, dtype=float).ravel()
        if starts.size == 0 or not (np.all(np.isfinite(starts)) and np.all(starts > 0)) or np.any(np.diff(starts) <= 0):
            raise ValueError("candidates must be increasing positive finite numbers")
        starts = starts[starts <= top * (1 + 1e-12)]
        if starts.size == 0:
            raise ValueError(f"no candidate leaves a range of a factor {float(min_span):g} below m_max ({hi:g})")
    inside = np.sort(arr[arr <= hi])
    best, best_k, tried, last = None, -1, 0, -1
    for k, start in enumerate(starts):
        first = int(np.searchsorted(inside, start, side="left"))
        if inside.size - first < min_points:
            break  # fewer still above the next ones
        last = k
        try:
            fit = fit_power_law(inside[first:], m_min=float(start), m_max=hi)
        except ValueError:  # all equal
            continue
        tried += 1
        distance = _ks_sorted(inside[first:], fit)
        if best is None or distance < best[0]:
            best, best_k = (distance, float(start), fit), k
    if best is None:
        raise ValueError(
            f"no candidate lower end in [{starts[0]:g}, {starts[-1]:g}] leaves {min_points} masses "
            f"of different values below m_max ({hi:g}) to fit"
        )
    distance, start, fit = best
    return PowerLawRange(m_min=start, ks_distance=distance,
                         ks_p_value=float(_stats.kstwobign.sf(distance * math.sqrt(fit.n))),
                         on_edge=best_k == last, fit=fit, candidates=tried)


# --------------------------------------------------------------------------- comparison


def compare_fits(masses, *, m_min, m_max=None, alpha: float = 0.1) -> Comparison:
    """Fit a truncated log-normal and a power law to the masses in [m_min, m_max] and compare.

    Both models are normalised on the same range and see the same masses. Besides AIC, its
    difference and the Akaike weights w_i = exp(-Delta_i / 2) / sum_j exp(-Delta_j / 2), the Vuong
    test of CSN section 5 is reported: R = sum of pointwise log-likelihood ratios (power law minus
    log-normal), its normalised value R / (sqrt(n) s) and the two-sided p-value. ``preferred`` is
    the model of lower AIC; ``vuong_preferred`` says whether the data really discriminate.
    A truncated log-normal tends to a power law as sigma -> inf, so on power-law data the two
    maximised likelihoods nearly coincide: the power law then wins on AIC by its smaller number
    of parameters (delta AIC close to 2) and the Vuong test is inconclusive. Since the log-normal
    can also bend, it gains likelihood from sampling noise: on pure power-law samples AIC still
    prefers it with a probability of about 8 percent (half the chi^2_1 tail beyond 2).

    Args:
        masses: Positive finite fragment masses (any shape, flattened).
        m_min: Lower end of the range (required, > 0).
        m_max: Upper end of the range, or None.
        alpha: Significance level of the Vuong test for ``vuong_preferred`` (0 < alpha < 1;
            CSN use 0.1).

    Returns:
        Comparison.

    Raises:
        ValueError: As for :func:`fit_lognormal` and :func:`fit_power_law`.
    """
    arr = _as_masses(masses)
    if m_min is None:
        raise ValueError("m_min is required for compare_fits")
    alpha = _as_real(alpha, "alpha")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must lie in (0, 1) (got {alpha!r})")
    lo = _as_bound(m_min, "m_min")
    hi = _as_bound(m_max, "m_max")
    _check_range(lo, hi)
    m = _select(arr, lo, hi)
    ln_fit = fit_lognormal(m, m_min=lo, m_max=hi)
    pl_fit = fit_power_law(m, m_min=lo, m_max=hi)
    n = int(m.size)

    ell = _power_law_logpdf(m, pl_fit.tau, lo, hi) - _lognormal_loglik_points(
        m, ln_fit.mu, ln_fit.sigma, lo, hi
    )
    r = float(ell.sum())
    s = float(ell.std())
    if s > 0.0 and math.isfinite(s):
        normalized = r / (math.sqrt(n) * s)
        p_value = float(special.erfc(abs(normalized) / _SQRT2))
    else:
        normalized, p_value = 0.0, 1.0

    aics = np.array([ln_fit.aic, pl_fit.aic])
    delta = aics - aics.min()
    w = np.exp(-0.5 * delta)
    w /= w.sum()
    preferred = LOGNORMAL if ln_fit.aic < pl_fit.aic else POWER_LAW
    vuong_preferred = None
    if p_value < alpha:
        vuong_preferred = POWER_LAW if r > 0.0 else LOGNORMAL
    return Comparison(
        lognormal=ln_fit, power_law=pl_fit, aic_lognormal=ln_fit.aic, aic_power_law=pl_fit.aic,
        delta_aic=float(delta.max()), weight_lognormal=float(w[0]), weight_power_law=float(w[1]),
        log_likelihood_ratio=r, normalized_ratio=float(normalized), p_value=p_value,
        preferred=preferred, vuong_preferred=vuong_preferred, alpha=alpha, n=n,
        m_min=lo, m_max=hi,
    )


# --------------------------------------------------------------------------- densities


def _as_points(m) -> np.ndarray:
    try:
        arr = np.asarray(m, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"m must be an array of numbers ({exc})") from None
    if np.isnan(arr).any():
        raise ValueError("m contains NaN")
    return arr


def pdf_lognormal(m, mu, sigma, *, m_min=None, m_max=None) -> np.ndarray:
    """Log-normal density in m, normalised on [m_min, m_max] (default (0, inf)).

    p(m) = exp(-(ln m - mu)^2 / (2 sigma^2)) / (m sigma sqrt(2 pi) Z), Z = F(m_max) - F(m_min) the
    log-normal probability of the range; 0 outside the range and for m <= 0.

    Args:
        m: Points at which to evaluate (any shape).
        mu: Mean of ln m.
        sigma: Standard deviation of ln m (> 0).
        m_min: Lower end of the normalisation range, or None.
        m_max: Upper end of the normalisation range, or None.

    Returns:
        Array of the shape of m.

    Raises:
        ValueError: For non-finite mu, sigma <= 0, an invalid range or NaN in m.
    """
    arr = _as_points(m)
    mu = _as_real(mu, "mu")
    sigma = _as_real(sigma, "sigma")
    if sigma <= 0.0:
        raise ValueError(f"sigma must be positive (got {sigma!r})")
    lo = _as_bound(m_min, "m_min")
    hi = _as_bound(m_max, "m_max")
    _check_range(lo, hi)
    xa = -math.inf if lo is None else math.log(lo)
    xb = math.inf if hi is None else math.log(hi)
    x0 = min(max(mu, xa), xb)  # reference point inside the window keeps every term O(1)
    out = np.zeros(arr.shape)
    inside = arr > 0.0
    if lo is not None:
        inside &= arr >= lo
    if hi is not None:
        inside &= arr <= hi
    x = np.log(arr[inside])
    s = (mu - x0) / (sigma * sigma)
    out[inside] = np.exp(_lognormal_logpdf_x(x - x0, s, sigma, xa - x0, xb - x0) - x)
    return out


def pdf_power_law(m, tau, m_min, m_max=None) -> np.ndarray:
    """Power-law density proportional to m^-tau, normalised on [m_min, m_max], 0 outside.

    For m_max = None, p(m) = (tau - 1) / m_min (m / m_min)^-tau, which needs tau > 1; for a finite
    m_max any real tau is allowed.

    Args:
        m: Points at which to evaluate (any shape).
        tau: Exponent.
        m_min: Lower end of the range (> 0).
        m_max: Upper end of the range, or None.

    Returns:
        Array of the shape of m.

    Raises:
        ValueError: For non-finite tau, tau <= 1 with m_max = None, an invalid range or NaN in m.
    """
    arr = _as_points(m)
    tau = _as_real(tau, "tau")
    if m_min is None:
        raise ValueError("m_min is required for the power-law density")
    lo = _as_bound(m_min, "m_min")
    hi = _as_bound(m_max, "m_max")
    _check_range(lo, hi)
    if hi is None and tau <= 1.0:
        raise ValueError(f"tau must be > 1 for a power law without m_max (got {tau!r})")
    out = np.zeros(arr.shape)
    inside = arr >= lo
    if hi is not None:
        inside &= arr <= hi
    out[inside] = np.exp(_power_law_logpdf(arr[inside], tau, lo, hi))
    return out
