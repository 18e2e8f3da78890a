"""Finite-size scaling: data collapse rated by the Bhattacharjee-Seno measure (MODEL.md section 6).

Curves ``y(d, R)`` measured at several system sizes ``R`` are assumed to obey

    y = R^a F((d - d_c) R^(1/nu)),

with ``a = -beta/nu`` for the order parameter ``<M_max>/M0`` (kind ``"order"``) and ``a = +gamma/nu``
for the susceptibility ``<M_av>`` (kind ``"susceptibility"``). A trial ``(d_c, 1/nu, a)`` maps every
curve to ``(x, Y) = ((d - d_c) R^(1/nu), y R^-a)``; the collapse quality ``P_b`` of Bhattacharjee and
Seno (J. Phys. A 34, 6375 (2001)) is the mean absolute deviation between each rescaled curve and the
interpolation of every other curve, taken only where their rescaled abscissae overlap. The best
parameters minimise ``P_b`` (coarse grid, then Nelder-Mead); the error of each parameter is how far
it can move alone, each direction separately, before ``P_b`` rises 1% above its minimum.

Choices made here (see :func:`quality`):

* Normalisation. ``P_b`` is made dimensionless, so that values can be compared across parameters
  and data sets and the 1% rule means the same everywhere. With ``log=False`` the summed absolute
  deviations are divided by the summed magnitudes of the values compared,
  ``P_b = sum|Y_p - Y_q| / sum (|Y_p| + |Y_q|) / 2``: a relative deviation that is invariant under
  ``y -> c y`` and, unlike a pointwise relative deviation, does not blow up where the scaling
  function goes to zero (the tails of ``Psi``, the fragmented side of ``Phi``); it weights the
  region where the curves are large. With ``log=True`` (positive data only) curves are compared as
  ``log Y``, and ``P_b`` is the mean of ``|log Y_p - log Y_q|``, a relative deviation that weights
  every decade alike; use it for data spanning orders of magnitude, keeping in mind that it also
  amplifies noise where ``y`` is small.
* Interpolation. Curve ``q`` is interpolated in its own variable ``d`` at the points
  ``d = d_c + x_p R_q^(-1/nu)``. All offered schemes (linear, PCHIP, not-a-knot cubic spline) commute
  with an affine change of abscissa and a rescaling of the ordinate, so this equals interpolating
  the rescaled curve, and each interpolant is built once instead of once per trial.
* No overlap. A pair of curves whose rescaled abscissae do not overlap contributes nothing; if no
  pair overlaps, ``P_b = inf`` (not nan), so that minimisers simply treat it as the worst value.

SciPy is imported inside the functions that use it, so that importing this module stays light.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Curves",
    "make_curves",
    "rescale",
    "quality",
    "CollapseFit",
    "fit_collapse",
    "fit_joint",
    "one_percent_errors",
    "BootstrapStats",
    "bootstrap_collapse",
    "resample_from_errors",
    "Profile",
    "profile",
    "DcShiftFit",
    "fit_dc_shift",
]

KINDS = ("order", "susceptibility")
INTERPOLATIONS = ("linear", "pchip", "cubic")
# Name of the exponent of each kind, as used in CollapseFit.params and CollapseFit.errors.
EXPONENT_NAME = {"order": "beta_nu", "susceptibility": "gamma_nu"}


# --------------------------------------------------------------------------------------------------
# Input container
# --------------------------------------------------------------------------------------------------


def _as_1d(values, what: str) -> np.ndarray:
    arr = np.array(values, dtype=float)  # a copy: the container must not alias caller arrays
    if arr.ndim != 1:
        raise ValueError(f"{what} must be one-dimensional, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} contains NaN or inf")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Curves:
    """Validated curves ``y(d)`` at several system sizes; build it with :func:`make_curves`.

    Attributes:
        sizes: (n_R,) system sizes R, all > 0.
        x: per size, the control parameter d (strictly increasing, at least 2 points).
        y: per size, the measured quantity at each d.
        y_err: per size, the (non-negative) standard error of y, or None.
    """

    sizes: np.ndarray
    x: list[np.ndarray]
    y: list[np.ndarray]
    y_err: list[np.ndarray] | None = None

    def __post_init__(self):
        # Validation lives here so that a Curves built directly is as safe as one from make_curves.
        sizes = _as_1d(self.sizes, "sizes")
        if len(sizes) < 2:
            raise ValueError(f"finite-size scaling needs at least 2 curves, got {len(sizes)}")
        if np.any(sizes <= 0):
            raise ValueError(f"sizes must be > 0, got {sizes.tolist()}")
        n = len(sizes)
        lists = {"x": self.x, "y": self.y} | ({} if self.y_err is None else {"y_err": self.y_err})
        for name, seq in lists.items():
            if isinstance(seq, np.ndarray) and seq.ndim == 1:
                raise ValueError(f"{name} must be a sequence of one array per size, not one flat array")
            if len(seq) != n:
                raise ValueError(f"{name} has {len(seq)} curves but there are {n} sizes")
        xs, ys, errs = [], [], []
        for i, R in enumerate(sizes):
            x = _as_1d(self.x[i], f"x of curve R={R:g}")
            y = _as_1d(self.y[i], f"y of curve R={R:g}")
            if len(y) != len(x):
                raise ValueError(f"curve R={R:g}: x has {len(x)} points but y has {len(y)}")
            if len(x) < 2:
                raise ValueError(f"curve R={R:g} has {len(x)} point(s); at least 2 are needed")
            if np.any(np.diff(x) <= 0):
                raise ValueError(f"x of curve R={R:g} must be strictly increasing")
            xs.append(x)
            ys.append(y)
            if self.y_err is not None:
                e = _as_1d(self.y_err[i], f"y_err of curve R={R:g}")
                if len(e) != len(x):
                    raise ValueError(f"curve R={R:g}: x has {len(x)} points but y_err has {len(e)}")
                if np.any(e < 0):
                    raise ValueError(f"y_err of curve R={R:g} must be >= 0")
                errs.append(e)
        object.__setattr__(self, "sizes", sizes)
        object.__setattr__(self, "x", xs)
        object.__setattr__(self, "y", ys)
        object.__setattr__(self, "y_err", errs if self.y_err is not None else None)

    def __len__(self) -> int:
        return len(self.sizes)

    def restrict(self, lo: float, hi: float) -> Curves:
        """The same curves with only the points ``lo <= d <= hi`` (each must keep 2 points)."""
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"window must be finite with lo < hi, got ({lo}, {hi})")
        keep = [(x >= lo) & (x <= hi) for x in self.x]
        for R, k in zip(self.sizes, keep):
            if k.sum() < 2:
                raise ValueError(f"window ({lo}, {hi}) leaves curve R={R:g} with {k.sum()} point(s); need >= 2")
        return Curves(
            self.sizes,
            [x[k] for x, k in zip(self.x, keep)],
            [y[k] for y, k in zip(self.y, keep)],
            None if self.y_err is None else [e[k] for e, k in zip(self.y_err, keep)],
        )


def make_curves(sizes, x, y, y_err=None, *, window: tuple[float, float] | None = None) -> Curves:
    """Validated :class:`Curves` from per-size arrays.

    Args:
        sizes: (n_R,) system sizes R.
        x: one array of control-parameter values d per size, strictly increasing.
        y: one array of measured values per size, same lengths as ``x``.
        y_err: optional standard errors of ``y``, same layout.
        window: optional ``(lo, hi)``: keep only the points with ``lo <= d <= hi``.

    Raises:
        ValueError: fewer than 2 curves, mismatched lengths, NaN/inf, non-increasing x, sizes <= 0,
            or a window that leaves a curve with fewer than 2 points.
    """
    curves = Curves(sizes, x, y, y_err)
    if window is not None:
        lo, hi = window
        curves = curves.restrict(float(lo), float(hi))
    return curves


# --------------------------------------------------------------------------------------------------
# The collapse measure
# --------------------------------------------------------------------------------------------------


def _power_of_R(kind: str, exponent: float) -> float:
    """The power ``a`` in ``y = R^a F`` for an exponent quoted the way ``kind`` quotes it."""
    if kind == "order":
        return -exponent
    if kind in ("susceptibility", "raw"):
        return exponent
    raise ValueError(f"kind must be 'order', 'susceptibility' or 'raw', got {kind!r}")


def rescale(curves: Curves, d_c: float, inv_nu: float, exponent: float, *, kind: str = "order"):
    """Rescaled curves ``(x, Y) = ((d - d_c) R^(1/nu), y R^-a)``, e.g. for a collapse plot.

    Args:
        curves: the data.
        d_c, inv_nu: critical point and 1/nu.
        exponent: beta/nu (kind "order", ``a = -exponent``), gamma/nu (kind "susceptibility",
            ``a = +exponent``) or ``a`` itself (kind "raw").

    Returns:
        A list of ``(x, Y)`` array pairs, one per size.
    """
    a = _power_of_R(kind, exponent)
    return [((x - d_c) * R**inv_nu, y * R ** (-a)) for R, x, y in zip(curves.sizes, curves.x, curves.y)]


def _interpolant(x: np.ndarray, v: np.ndarray, scheme: str):
    if scheme == "linear":
        return lambda t: np.interp(t, x, v)
    if scheme == "pchip":
        from scipy.interpolate import PchipInterpolator

        return PchipInterpolator(x, v, extrapolate=False)
    if scheme == "cubic":
        from scipy.interpolate import CubicSpline

        return CubicSpline(x, v)  # not-a-knot; only ever evaluated inside [x[0], x[-1]]
    raise ValueError(f"interp must be one of {INTERPOLATIONS}, got {scheme!r}")


class _Measure:
    """``P_b`` of one set of curves as a fast function of ``(d_c, inv_nu, a)``.

    Everything that does not depend on the trial parameters (logs, interpolants, the index of the
    points of all *other* curves for each curve) is prepared once, because the fits evaluate the
    measure thousands of times.
    """

    def __init__(self, curves: Curves, *, log: bool, interp: str, x_window: float | None):
        if not isinstance(curves, Curves):
            raise TypeError(f"expected a Curves object (see make_curves), got {type(curves).__name__}")
        if log and any(np.any(y <= 0) for y in curves.y):
            raise ValueError("log=True needs y > 0 everywhere")
        if x_window is not None and not (np.isfinite(x_window) and x_window > 0):
            raise ValueError(f"window_width must be a positive number, got {x_window}")
        self.log = bool(log)
        self.x_window = x_window
        values = [np.log(y) if log else y for y in curves.y]
        self._interps = [_interpolant(x, v, interp) for x, v in zip(curves.x, values)]
        self._lo = np.array([x[0] for x in curves.x])
        self._hi = np.array([x[-1] for x in curves.x])
        self._logR = np.log(curves.sizes)
        counts = [len(x) for x in curves.x]
        ends = np.cumsum(counts)
        self._own = [slice(e - n, e) for e, n in zip(ends, counts)]  # each curve's block of points
        self._x = np.concatenate(curves.x)
        self._v = np.concatenate(values)
        self._logR_pt = np.repeat(self._logR, counts)

    def __call__(self, d_c: float, inv_nu: float, a: float) -> float:
        if not (np.isfinite(d_c) and np.isfinite(inv_nu) and np.isfinite(a)) or inv_nu <= 0:
            return math.inf
        X = (self._x - d_c) * np.exp(inv_nu * self._logR_pt)  # rescaled abscissa of every point
        Y = self._v - a * self._logR_pt if self.log else self._v * np.exp(-a * self._logR_pt)
        keep = None if self.x_window is None else np.abs(X) <= self.x_window
        num = den = 0.0
        count = 0
        for q, interp in enumerate(self._interps):
            # Rescaled abscissa x_p read on curve q's own axis d: d = d_c + x_p R_q^(-1/nu).
            d_on_q = d_c + X * math.exp(-inv_nu * self._logR[q])
            inside = (d_on_q >= self._lo[q]) & (d_on_q <= self._hi[q])
            inside[self._own[q]] = False  # a curve is not compared with itself
            if keep is not None:
                inside &= keep
            idx = np.flatnonzero(inside)
            if len(idx) == 0:
                continue  # no overlap with curve q: those pairs contribute nothing
            vq = interp(d_on_q[idx])
            Yq = vq - a * self._logR[q] if self.log else vq * math.exp(-a * self._logR[q])
            Yp = Y[idx]
            num += np.abs(Yp - Yq).sum()
            den += 0.5 * (np.abs(Yp).sum() + np.abs(Yq).sum())
            count += len(Yp)
        if count == 0:
            return math.inf
        if self.log:
            value = num / count
        elif den > 0:
            value = num / den
        else:  # every compared value is exactly zero: a perfect (if empty) collapse
            value = 0.0 if num == 0 else math.inf
        return value if np.isfinite(value) else math.inf


def quality(
    curves: Curves,
    d_c: float,
    inv_nu: float,
    exponent: float,
    *,
    kind: str = "order",
    log: bool = False,
    interp: str = "linear",
    x_window: float | None = None,
) -> float:
    """Bhattacharjee-Seno collapse measure ``P_b`` (0 for a perfect collapse).

    Each curve ``p`` is rescaled to ``(x_p, Y_p)``; for every other curve ``q`` the rescaled ``Y_q`` is
    interpolated at those ``x_p`` that lie inside q's rescaled abscissa range. With ``log=False``,
    ``P_b = sum |Y_p - Y_q(x_p)| / sum (|Y_p| + |Y_q(x_p)|) / 2`` over all such points of all ordered
    pairs, i.e. the mean absolute deviation divided by the mean magnitude of the values compared.
    With ``log=True`` (y > 0), ``P_b`` is the mean of ``|log Y_p - log Y_q(x_p)|``.

    Args:
        curves: the data.
        d_c, inv_nu: trial critical point and 1/nu (> 0).
        exponent: trial beta/nu for kind "order" (``y = R^-exponent Phi``), gamma/nu for kind
            "susceptibility" (``y = R^+exponent Psi``), or the power of R itself for kind "raw".
        log: compare ``log Y`` instead of ``Y`` (see the module docstring for when).
        interp: "linear" (default; robust to noise), "pchip" or "cubic".
        x_window: if given, only points with ``|x_p| <= x_window`` are compared.

    Returns:
        ``P_b``; ``inf`` if no pair of curves overlaps (or inv_nu <= 0).
    """
    return _Measure(curves, log=log, interp=interp, x_window=x_window)(d_c, inv_nu, _power_of_R(kind, exponent))


# --------------------------------------------------------------------------------------------------
# Error bars: the paper's 1% rule
# --------------------------------------------------------------------------------------------------


def one_percent_errors(
    func: Callable[[dict], float],
    best: Mapping[str, float],
    *,
    rise: float = 0.01,
    names: Sequence[str] | None = None,
    step: Mapping[str, float] | None = None,
    max_doublings: int = 60,
    rtol: float = 1e-4,
) -> dict[str, tuple[float, float]]:
    """Asymmetric error bars by the paper's 1% rule (MODEL.md section 6).

    Each parameter is moved alone away from ``best``, in each direction separately, until ``func``
    rises to ``(1 + rise)`` times its value at ``best``. The crossing is bracketed by steps that
    double from ``step`` (so the nearest crossing is found on a rugged, noisy surface) and then
    located by bisection, which unlike Brent's method copes with ``inf`` returned for invalid
    parameters.

    Args:
        func: the measure, called with a dict of all parameters (same keys as ``best``).
        best: the minimum.
        rise: relative rise that defines the error (0.01 for the paper's 1%).
        names: parameters to treat (default: all keys of ``best``).
        step: first trial displacement per parameter (default ``1e-3 * max(|value|, 1e-2)``).
        max_doublings: give up (error ``inf``) if no crossing within ``step * 2**max_doublings``.
        rtol: relative precision of each error.

    Returns:
        ``{name: (minus, plus)}``, both non-negative; ``inf`` where the measure never rises enough,
        or only rises by becoming non-finite (e.g. running into ``inv_nu <= 0``).
    """
    if not rise > 0:
        raise ValueError(f"rise must be > 0, got {rise}")
    best = {k: float(v) for k, v in best.items()}
    f0 = float(func(dict(best)))
    if not np.isfinite(f0):
        raise ValueError(f"the measure is not finite at the minimum ({f0})")
    target = (1.0 + rise) * f0
    names = list(best) if names is None else list(names)

    def excess(name, t):
        trial = dict(best)
        trial[name] = best[name] + t
        value = float(func(trial))
        return value - target if np.isfinite(value) else math.inf

    errors = {}
    for name in names:
        h0 = (step or {}).get(name, 1e-3 * max(abs(best[name]), 1e-2))
        if not h0 > 0:
            raise ValueError(f"step for {name} must be > 0, got {h0}")
        pair = []
        for sign in (-1.0, 1.0):
            lo, hi, f_hi = 0.0, h0, excess(name, sign * h0)
            for _ in range(max_doublings):
                if f_hi > 0:
                    break
                lo, hi = hi, 2.0 * hi
                f_hi = excess(name, sign * hi)
            if not f_hi > 0:
                pair.append(math.inf)
                continue
            # Invariant: excess(lo) <= 0 < excess(hi) (hi may be a non-finite, invalid point).
            for _ in range(200):
                if hi - lo <= rtol * hi:
                    break
                mid = 0.5 * (lo + hi)
                f_mid = excess(name, sign * mid)
                if f_mid > 0:
                    hi, f_hi = mid, f_mid
                else:
                    lo = mid
            pair.append(0.5 * (lo + hi) if np.isfinite(f_hi) else math.inf)
        errors[name] = (pair[0], pair[1])
    return errors


# --------------------------------------------------------------------------------------------------
# Fits
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CollapseFit:
    """Best data collapse.

    Attributes:
        d_c: critical point d_c(inf).
        inv_nu: 1/nu.
        exponent: beta/nu (kinds "order" and "joint") or gamma/nu (kind "susceptibility").
        quality: ``P_b`` at the minimum (for "joint": the mean of the two families' ``P_b``).
        errors: ``{name: (minus, plus)}`` by the 1% rule, names as in :attr:`params`; ``nan`` for a
            parameter held fixed; empty if the fit was asked for no errors.
        kind: "order", "susceptibility" or "joint".
        exponent2: gamma/nu of a joint fit, else None.
        components: for "joint", ``P_b`` of each family: ``{"order": .., "susceptibility": ..}``.
        on_edge: parameters whose best value lies on the edge of the search box (widen the box).
        log: the ``log`` option(s) used.
    """

    d_c: float
    inv_nu: float
    exponent: float
    quality: float
    errors: dict
    kind: str
    exponent2: float | None = None
    components: dict = field(default_factory=dict)
    on_edge: tuple = ()
    log: bool | tuple = False

    @property
    def params(self) -> dict[str, float]:
        """The fitted parameters by name: d_c, inv_nu and beta_nu and/or gamma_nu."""
        out = {"d_c": self.d_c, "inv_nu": self.inv_nu}
        if self.kind == "joint":
            out |= {"beta_nu": self.exponent, "gamma_nu": self.exponent2}
        else:
            out[EXPONENT_NAME[self.kind]] = self.exponent
        return out

    @property
    def nu(self) -> float:
        return 1.0 / self.inv_nu

    @property
    def beta(self) -> float | None:
        """beta = (beta/nu) nu, or None if this fit has no order-parameter exponent."""
        b = self.params.get("beta_nu")
        return None if b is None else b / self.inv_nu

    @property
    def gamma(self) -> float | None:
        """gamma = (gamma/nu) nu, or None if this fit has no susceptibility exponent."""
        g = self.params.get("gamma_nu")
        return None if g is None else g / self.inv_nu


def _box(value, name: str) -> tuple[float, float]:
    """A search interval; a single number fixes the parameter."""
    if np.ndim(value) == 0:
        lo = hi = float(value)
    else:
        if len(value) != 2:
            raise ValueError(f"{name} must be a number or a (lo, hi) pair, got {value!r}")
        lo, hi = float(value[0]), float(value[1])
    if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
        raise ValueError(f"{name} range must be finite with lo <= hi, got ({lo}, {hi})")
    return lo, hi


def _axis(box: tuple[float, float], n: int) -> np.ndarray:
    lo, hi = box
    return np.array([lo]) if lo == hi else np.linspace(lo, hi, n)


def _check_grid(grid, n: int) -> tuple[int, ...]:
    if len(grid) != n or any(int(g) != g or g < 1 for g in grid):
        raise ValueError(f"grid must be {n} positive integers, got {grid!r}")
    return tuple(int(g) for g in grid)


def _best_starts(values: np.ndarray, n_starts: int) -> list[tuple[int, ...]]:
    """Multi-indices of the ``n_starts`` smallest finite values (the seeds of the refinement)."""
    flat = np.argsort(values, axis=None)
    flat = flat[np.isfinite(values.ravel()[flat])][:n_starts]
    if len(flat) == 0:
        raise ValueError("no trial point of the grid gives overlapping curves: check the ranges")
    return [np.unravel_index(i, values.shape) for i in flat]


# Tolerances in box-normalised units: 1e-6 of each search range is far below any error bar, and
# fatol is absolute, so it must be tiny for exact data whose P_b minimum is itself ~1e-10.
_NELDER_MEAD = {"xatol": 1e-6, "fatol": 1e-12, "maxiter": 4000, "maxfev": 4000}


def _refine(objective, boxes: list[tuple[float, float]], grid: tuple[int, ...], starts: list[np.ndarray]):
    """Nelder-Mead from each start, in box-normalised coordinates; the best result wins.

    Working in ``u = (p - lo) / (hi - lo)`` gives every parameter the same scale, so that one
    tolerance fits all and the initial simplex can be one grid step along each axis. Fixed
    parameters (lo == hi) are left out. A second run from the first one's result restarts a simplex
    that may have collapsed prematurely, a common weakness of Nelder-Mead on rugged surfaces.
    """
    from scipy.optimize import minimize

    free = [i for i, (lo, hi) in enumerate(boxes) if hi > lo]
    lo = np.array([boxes[i][0] for i in free])
    width = np.array([boxes[i][1] - boxes[i][0] for i in free])
    h = np.array([1.0 / (grid[i] - 1) if grid[i] > 1 else 0.1 for i in free])

    def full(u, base):
        p = np.array(base, dtype=float)
        p[free] = lo + np.clip(u, 0.0, 1.0) * width
        return p

    best_p, best_f = None, math.inf
    for start in starts:
        f_start = objective(start)
        if f_start < best_f:
            best_p, best_f = np.array(start, dtype=float), f_start
        if not free:
            continue
        u = (np.asarray(start)[free] - lo) / width
        for scale in (1.0, 0.1):
            simplex = [u]
            for k in range(len(free)):
                e = np.zeros(len(free))
                e[k] = scale * h[k] * (1.0 if u[k] + scale * h[k] <= 1.0 else -1.0)
                simplex.append(np.clip(u + e, 0.0, 1.0))
            res = minimize(
                lambda w: objective(full(w, start)),
                u,
                method="Nelder-Mead",
                bounds=[(0.0, 1.0)] * len(free),
                options={"initial_simplex": np.array(simplex), **_NELDER_MEAD},
            )
            u = np.clip(res.x, 0.0, 1.0)
            if res.fun < best_f:
                best_p, best_f = full(u, start), float(res.fun)
    tol = 1e-6 * width
    gap = [min(best_p[i] - boxes[i][0], boxes[i][1] - best_p[i]) for i in free]
    on_edge = [i for i, g, t in zip(free, gap, tol) if g <= t]
    return best_p, best_f, on_edge


def _errors(objective, names, boxes, best_p, rise):
    """1%-rule errors of the free parameters; fixed ones get (nan, nan)."""
    best = dict(zip(names, best_p))
    free = [n for n, (lo, hi) in zip(names, boxes) if hi > lo]
    # First step: a small fraction of the search box, the natural scale of each parameter.
    step = {n: 1e-3 * (hi - lo) for n, (lo, hi) in zip(names, boxes) if hi > lo}
    errs = one_percent_errors(
        lambda p: objective(np.array([p[n] for n in names])), best, rise=rise, names=free, step=step
    )
    return {n: errs.get(n, (math.nan, math.nan)) for n in names}


def _joint_errors(parts, names, boxes, best_p, rise, at_best):
    """1%-rule errors of a joint fit, each family's P_b by its own minimum (see :func:`fit_joint`)."""
    p_o, p_s = at_best
    if not (np.isfinite(p_o) and np.isfinite(p_s) and p_o > 0 and p_s > 0):
        # no relative rise to speak of: the rule on the mean of the two
        return _errors(lambda p: 0.5 * sum(parts(p)), names, boxes, best_p, rise)

    def only(free):  # the boxes with every other parameter held at its best value
        return [box if n in free else (v, v) for n, box, v in zip(names, boxes, best_p)]

    def relative(p):
        po, ps = parts(p)
        return 0.5 * (po / p_o + ps / p_s)

    shared = _errors(relative, names, only({"d_c", "inv_nu"}), best_p, rise)
    beta = _errors(lambda p: parts(p)[0], names, only({"beta_nu"}), best_p, rise)
    gamma = _errors(lambda p: parts(p)[1], names, only({"gamma_nu"}), best_p, rise)
    return {"d_c": shared["d_c"], "inv_nu": shared["inv_nu"], "beta_nu": beta["beta_nu"], "gamma_nu": gamma["gamma_nu"]}


def _warn_edges(on_edge, names):
    if on_edge:
        edge = ", ".join(names[i] for i in on_edge)
        warnings.warn(f"best collapse on the edge of the search box for {edge}: widen the range", stacklevel=3)


def fit_collapse(
    curves: Curves,
    *,
    kind: str = "order",
    d_c,
    inv_nu,
    exponent,
    grid: tuple[int, int, int] = (11, 11, 11),
    log: bool = False,
    window_width: float | None = None,
    interp: str = "linear",
    n_starts: int = 3,
    errors: bool = True,
    rise: float = 0.01,
) -> CollapseFit:
    """Best collapse of one family of curves: minimise ``P_b`` over ``(d_c, 1/nu, exponent)``.

    A coarse grid over the box is evaluated, then Nelder-Mead refines from the ``n_starts`` best grid
    points (several starts guard against a secondary minimum), staying inside the box.

    Args:
        curves: the data.
        kind: "order" (``y = R^-exponent Phi``, exponent = beta/nu) or "susceptibility"
            (``y = R^+exponent Psi``, exponent = gamma/nu).
        d_c, inv_nu, exponent: search ranges ``(lo, hi)``; a single number holds that parameter fixed.
        grid: number of grid points along each of the three ranges.
        log: compare ``log Y`` (see :func:`quality`).
        window_width: compare only points with ``|(d - d_c) R^(1/nu)| <= window_width`` (the window
            follows the trial parameters, so the collapse is always judged on the same part of the
            scaling function).
        interp: interpolation scheme, see :func:`quality`.
        n_starts: number of grid points refined.
        errors: compute the 1%-rule errors (skip them, e.g., inside a bootstrap).
        rise: relative rise of ``P_b`` that defines the errors.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    measure = _Measure(curves, log=log, interp=interp, x_window=window_width)
    names = ["d_c", "inv_nu", EXPONENT_NAME[kind]]
    boxes = [_box(d_c, "d_c"), _box(inv_nu, "inv_nu"), _box(exponent, "exponent")]
    if boxes[1][0] <= 0:
        raise ValueError(f"inv_nu range must be > 0, got {boxes[1]}")
    grid = _check_grid(grid, 3)
    sign = _power_of_R(kind, 1.0)

    def objective(p):
        return measure(p[0], p[1], sign * p[2])

    axes = [_axis(b, n) for b, n in zip(boxes, grid)]
    values = np.array([[[measure(dc, nu, sign * e) for e in axes[2]] for nu in axes[1]] for dc in axes[0]])
    starts = [np.array([axes[k][i[k]] for k in range(3)]) for i in _best_starts(values, n_starts)]
    best_p, best_f, on_edge = _refine(objective, boxes, grid, starts)
    _warn_edges(on_edge, names)
    errs = _errors(objective, names, boxes, best_p, rise) if errors else {}
    return CollapseFit(
        d_c=float(best_p[0]),
        inv_nu=float(best_p[1]),
        exponent=float(best_p[2]),
        quality=float(best_f),
        errors=errs,
        kind=kind,
        on_edge=tuple(names[i] for i in on_edge),
        log=bool(log),
    )


def _pair(value, name):
    """One option for both families, or an (order, susceptibility) pair."""
    if isinstance(value, (tuple, list)):
        if len(value) != 2:
            raise ValueError(f"{name} must be one value or an (order, susceptibility) pair, got {value!r}")
        return tuple(value)
    return value, value


def fit_joint(
    order_curves: Curves,
    susceptibility_curves: Curves,
    *,
    d_c,
    inv_nu,
    beta_nu,
    gamma_nu,
    grid: tuple[int, int, int, int] = (11, 11, 11, 11),
    log: bool | tuple[bool, bool] = False,
    window_width: float | tuple | None = None,
    interp: str = "linear",
    n_starts: int = 3,
    errors: bool = True,
    rise: float = 0.01,
) -> CollapseFit:
    """Joint collapse of the order parameter and the susceptibility with a shared d_c and 1/nu.

    The measure is the mean of the two families' ``P_b`` (each is dimensionless, so they can be
    averaged; the mean rather than the sum keeps it on the scale of a single ``P_b``). For fixed
    ``(d_c, 1/nu)`` the two terms depend on different exponents, so the grid search minimises each
    over its own exponent axis: the grid costs ``n_dc n_nu (n_beta + n_gamma)`` evaluations, not a
    four-dimensional product.

    The 1% rule is applied to each family's own ``P_b``: beta/nu is moved until the order
    parameter's ``P_b`` rises by ``rise``, gamma/nu until the susceptibility's does, and the shared
    d_c and 1/nu until the mean of the two relative rises reaches ``rise``. (The rule on the mean
    ``P_b`` itself would hold each exponent to a rise of its own family's ``P_b`` by ``rise``
    times the ratio of the sum to that family's ``P_b``: 4% and 1.3% on percolation data, where
    the order parameter's ``P_b`` is a quarter of the sum.)

    Args:
        order_curves: ``<M_max>/M0`` curves (``y = R^-beta_nu Phi``).
        susceptibility_curves: ``<M_av>`` curves (``y = R^+gamma_nu Psi``).
        d_c, inv_nu, beta_nu, gamma_nu: search ranges ``(lo, hi)`` or fixed numbers.
        grid: grid points along the four ranges.
        log, window_width: as in :func:`fit_collapse`; one value or an (order, susceptibility) pair.
        interp, n_starts, errors, rise: as in :func:`fit_collapse`.

    Returns:
        A :class:`CollapseFit` of kind "joint": ``exponent`` = beta/nu, ``exponent2`` = gamma/nu.
    """
    logs = _pair(log, "log")
    wins = _pair(window_width, "window_width")
    m_order = _Measure(order_curves, log=logs[0], interp=interp, x_window=wins[0])
    m_sus = _Measure(susceptibility_curves, log=logs[1], interp=interp, x_window=wins[1])
    names = ["d_c", "inv_nu", "beta_nu", "gamma_nu"]
    boxes = [_box(d_c, "d_c"), _box(inv_nu, "inv_nu"), _box(beta_nu, "beta_nu"), _box(gamma_nu, "gamma_nu")]
    if boxes[1][0] <= 0:
        raise ValueError(f"inv_nu range must be > 0, got {boxes[1]}")
    grid = _check_grid(grid, 4)

    def parts(p):
        return m_order(p[0], p[1], -p[2]), m_sus(p[0], p[1], p[3])

    def objective(p):
        return 0.5 * sum(parts(p))

    axes = [_axis(b, n) for b, n in zip(boxes, grid)]
    values = np.empty((len(axes[0]), len(axes[1])))
    best_exp = np.empty((len(axes[0]), len(axes[1]), 2))
    for i, dc in enumerate(axes[0]):
        for j, nu in enumerate(axes[1]):
            po = np.array([m_order(dc, nu, -b) for b in axes[2]])
            ps = np.array([m_sus(dc, nu, g) for g in axes[3]])
            ko, ks = int(np.argmin(po)), int(np.argmin(ps))
            values[i, j] = 0.5 * (po[ko] + ps[ks])
            best_exp[i, j] = axes[2][ko], axes[3][ks]
    starts = [np.array([axes[0][i], axes[1][j], *best_exp[i, j]]) for i, j in _best_starts(values, n_starts)]
    best_p, best_f, on_edge = _refine(objective, boxes, grid, starts)
    _warn_edges(on_edge, names)
    p_order, p_sus = parts(best_p)
    errs = _joint_errors(parts, names, boxes, best_p, rise, (p_order, p_sus)) if errors else {}
    return CollapseFit(
        d_c=float(best_p[0]),
        inv_nu=float(best_p[1]),
        exponent=float(best_p[2]),
        quality=float(best_f),
        errors=errs,
        kind="joint",
        exponent2=float(best_p[3]),
        components={"order": float(p_order), "susceptibility": float(p_sus)},
        on_edge=tuple(names[i] for i in on_edge),
        log=(bool(logs[0]), bool(logs[1])),
    )


# --------------------------------------------------------------------------------------------------
# Bootstrap (beyond the paper)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BootstrapStats:
    """Bootstrap distribution of one parameter.

    Attributes:
        low, median, high: the requested percentiles (by default 16, 50, 84: a 68% interval).
        std: standard deviation of the bootstrap values.
        percentiles: the percentiles that ``low, median, high`` are.
        samples: all bootstrap values.
    """

    low: float
    median: float
    high: float
    std: float
    percentiles: tuple
    samples: np.ndarray


def bootstrap_collapse(
    sample_curves_fn: Callable,
    n_boot: int,
    *,
    rng: np.random.Generator,
    percentiles: tuple[float, float, float] = (16.0, 50.0, 84.0),
    **fit_kwargs,
) -> dict[str, BootstrapStats]:
    """Bootstrap spread of the collapse parameters: refit on resampled data ``n_boot`` times.

    The 1% rule measures how sharp the minimum of ``P_b`` is, not how much the minimum would move
    with new data; resampling the realisations answers the latter. The caller resamples, since
    only the caller has the realisations (e.g. draw K of the K realisations with replacement and
    average them again; :func:`resample_from_errors` is a parametric fallback).

    Args:
        sample_curves_fn: called as ``sample_curves_fn(rng)``; returns a :class:`Curves` (refit
            with :func:`fit_collapse`) or an ``(order, susceptibility)`` pair of them (refit with
            :func:`fit_joint`).
        n_boot: number of resamples (>= 2).
        rng: the random generator handed to ``sample_curves_fn``.
        percentiles: the three percentiles reported.
        **fit_kwargs: passed to the fit (ranges, grid, kind, log, ...); a narrow box around the
            fit of the full data keeps this fast. Errors are never computed for the resamples.

    Returns:
        ``{name: BootstrapStats}`` for every fitted parameter (as in ``CollapseFit.params``) and for
        the derived ``nu`` and ``beta`` and/or ``gamma``.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator (np.random.default_rng(seed))")
    if int(n_boot) != n_boot or n_boot < 2:
        raise ValueError(f"n_boot must be an integer >= 2, got {n_boot}")
    if len(percentiles) != 3:
        raise ValueError(f"percentiles must be three numbers, got {percentiles!r}")
    fit_kwargs["errors"] = False
    draws: dict[str, list[float]] = {}
    for _ in range(int(n_boot)):
        sample = sample_curves_fn(rng)
        if isinstance(sample, Curves):
            fit = fit_collapse(sample, **fit_kwargs)
        elif isinstance(sample, (tuple, list)) and len(sample) == 2:
            fit = fit_joint(*sample, **fit_kwargs)
        else:
            raise TypeError("sample_curves_fn must return a Curves or an (order, susceptibility) pair of Curves")
        values = fit.params | {"nu": fit.nu}
        values |= {k: v for k, v in (("beta", fit.beta), ("gamma", fit.gamma)) if v is not None}
        for name, v in values.items():
            draws.setdefault(name, []).append(v)
    out = {}
    for name, vals in draws.items():
        vals = np.asarray(vals)
        low, med, high = np.percentile(vals, percentiles)
        std = float(vals.std(ddof=1))
        out[name] = BootstrapStats(float(low), float(med), float(high), std, tuple(percentiles), vals)
    return out


def resample_from_errors(curves: Curves) -> Callable[[np.random.Generator], Curves]:
    """A parametric resampler for :func:`bootstrap_collapse`: ``y + y_err * N(0, 1)`` per point.

    Use it when only means and standard errors are at hand; resampling the realisations themselves
    is better, as it keeps the correlations between neighbouring d of one realisation.
    """
    if curves.y_err is None:
        raise ValueError("resample_from_errors needs curves with y_err")

    def sample(rng: np.random.Generator) -> Curves:
        ys = [y + e * rng.standard_normal(len(y)) for y, e in zip(curves.y, curves.y_err)]
        return Curves(curves.sizes, curves.x, ys, curves.y_err)

    return sample


# --------------------------------------------------------------------------------------------------
# Profile of P_b along one parameter (beyond the paper)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Profile:
    """``P_b`` against one parameter, every other parameter refitted at each of its values.

    The 1% rule moves one parameter with the others held at their best values. Where two
    parameters trade off, e.g. d_c against 1/nu when d_c(R) hardly shifts with R, ``P_b`` has a
    valley along which the fit can slide with little cost; the profile follows the valley, and
    :meth:`interval` is the 1% rule along it.

    Attributes:
        name: the profiled parameter (a key of :attr:`CollapseFit.params`).
        values: its values, increasing.
        quality: the smallest ``P_b`` found at each value.
        fits: the :class:`CollapseFit` at each value (where the other parameters make ``P_b``
            smallest; their ``on_edge`` says where the search box bounded one of them).
    """

    name: str
    values: np.ndarray
    quality: np.ndarray
    fits: tuple

    def interval(self, rise: float = 0.01) -> tuple[float, float, bool, bool]:
        """The run of values around the profile's minimum whose ``P_b`` stays within ``rise``
        (relative) of that minimum: ``(low, high, open_low, open_high)``.

        The ends are interpolated linearly between neighbouring values; ``open_low`` /
        ``open_high`` is True where the run reaches the first / last value scanned or a value
        without a finite ``P_b`` (no overlapping curves), so the interval may extend beyond it.
        """
        if not (np.isfinite(rise) and rise >= 0):
            raise ValueError(f"rise must be a number >= 0, got {rise}")
        v, q = self.values, self.quality
        if not np.any(np.isfinite(q)):
            raise ValueError("the profile has no finite P_b")
        k = int(np.nanargmin(np.where(np.isfinite(q), q, np.nan)))
        limit = q[k] * (1.0 + rise)

        def end(step):
            i = k
            while 0 <= i + step < len(v) and q[i + step] <= limit:
                i += step
            j = i + step
            if not 0 <= j < len(v):
                return float(v[i]), True
            if not np.isfinite(q[j]):
                return float(v[i]), True
            return float(v[i] + (limit - q[i]) * (v[j] - v[i]) / (q[j] - q[i])), False

        (low, open_low), (high, open_high) = end(-1), end(+1)
        return low, high, open_low, open_high


def profile(fit: Callable[..., CollapseFit], name: str, values) -> Profile:
    """Profile ``P_b`` along ``name``: ``fit(**{name: value})`` at each of ``values``.

    ``fit`` is a fit with every other argument bound, e.g.
    ``functools.partial(fit_joint, order, sus, inv_nu=(0.2, 2), beta_nu=(0, 0.6), gamma_nu=(0.5, 3),
    errors=False)``; the value passed fixes the parameter (its grid axis is a single point), so
    the remaining ones are searched over their boxes as in a full fit. The fits' edge warnings are
    silenced (each profile fit records ``on_edge``).
    """
    vals = np.asarray(values, dtype=float)
    if vals.ndim != 1 or len(vals) < 2 or not np.all(np.isfinite(vals)) or np.any(np.diff(vals) <= 0):
        raise ValueError(f"values must be at least 2 finite, increasing numbers, got {values!r}")
    fits = []
    for v in vals:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f = fit(**{name: float(v)})
        if name not in f.params:
            raise ValueError(f"{name!r} is not a parameter of a {f.kind} fit: {sorted(f.params)}")
        fits.append(f)
    return Profile(name, vals, np.array([f.quality for f in fits]), tuple(fits))


# --------------------------------------------------------------------------------------------------
# Shift of the finite-size critical point
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DcShiftFit:
    """Fit of ``d_c(R) = d_c_inf + A R^(-1/nu)``.

    Attributes:
        d_c_inf, A, inv_nu: the parameters.
        d_c_inf_err, A_err, inv_nu_err: their standard errors from the covariance (nan when it
            cannot be estimated: three sizes without ``d_c_err``, whose fit is exact, or a
            degenerate fit).
        covariance: (3, 3) covariance of (d_c_inf, A, inv_nu).
        residuals: data minus fit, per size.
        chi2: the weighted sum of squared residuals (unweighted without ``d_c_err``); dof: sizes - 3.
        degenerate: the fit says nothing about d_c_inf: 1/nu at a bound of its range
            (``INV_NU_RANGE``: A R^(-1/nu) is then a constant or a step, and d_c_inf a weighted
            mean of some sizes), or the fit failed; its errors are nan.
    """

    d_c_inf: float
    A: float
    inv_nu: float
    d_c_inf_err: float
    A_err: float
    inv_nu_err: float
    covariance: np.ndarray
    residuals: np.ndarray
    chi2: float = float("nan")
    dof: int = 0
    degenerate: bool = False

    @property
    def nu(self) -> float:
        return 1.0 / self.inv_nu


INV_NU_RANGE = (0.05, 5.0)  # 1/nu of a d_c(R) fit: 2D percolation has 0.75, the paper fits 0.75


def fit_dc_shift(sizes, d_c_of_R, *, d_c_err=None) -> DcShiftFit:
    """Fit ``d_c(R) = d_c_inf + A R^(-1/nu)`` to the critical points of finite systems.

    The model is linear in ``(d_c_inf, A)`` for fixed ``1/nu``, so a scan of ``1/nu`` over
    ``INV_NU_RANGE`` with linear least squares gives a starting point from which
    ``scipy.optimize.curve_fit``, bounded to the same range, cannot wander off to a poor local
    minimum. A best 1/nu at a bound, or a fit that fails, is flagged ``degenerate``.

    Args:
        sizes: (n,) system sizes, n >= 3.
        d_c_of_R: (n,) critical point of each size (e.g. the position of the maximum of <M_av>).
        d_c_err: optional (n,) standard errors; then the errors are absolute (``absolute_sigma``),
            otherwise they are scaled by the scatter of the residuals.
    """
    from scipy.optimize import OptimizeWarning, curve_fit

    R = _as_1d(sizes, "sizes")
    dc = _as_1d(d_c_of_R, "d_c_of_R")
    if len(dc) != len(R):
        raise ValueError(f"sizes has {len(R)} entries but d_c_of_R has {len(dc)}")
    if len(R) < 3:
        raise ValueError(f"fitting 3 parameters needs at least 3 sizes, got {len(R)}")
    if np.any(R <= 0):
        raise ValueError("sizes must be > 0")
    sigma = None
    if d_c_err is not None:
        sigma = _as_1d(d_c_err, "d_c_err")
        if len(sigma) != len(R) or np.any(sigma <= 0):
            raise ValueError("d_c_err must have one entry > 0 per size")
    w = np.ones_like(R) if sigma is None else 1.0 / sigma

    def model(r, d_inf, A, inv_nu):
        return d_inf + A * r ** (-inv_nu)

    lo, hi = INV_NU_RANGE
    best = None
    for inv_nu in np.geomspace(lo, hi, 400):
        design = np.column_stack([np.ones_like(R), R ** (-inv_nu)])
        coef, *_ = np.linalg.lstsq(design * w[:, None], dc * w, rcond=None)
        chi2 = float(np.sum(((design @ coef - dc) * w) ** 2))
        if best is None or chi2 < best[0]:
            best = (chi2, coef[0], coef[1], inv_nu)
    p0 = np.array(best[1:])
    p0[2] = np.clip(p0[2], lo * (1 + 1e-9), hi * (1 - 1e-9))  # curve_fit wants a start inside the bounds
    failed = False
    try:
        with warnings.catch_warnings():
            # with three sizes and no sigma the fit is exact and the covariance undefined: nan errors
            warnings.simplefilter("ignore", OptimizeWarning)
            popt, pcov = curve_fit(model, R, dc, p0=p0, sigma=sigma, absolute_sigma=sigma is not None,
                                   bounds=([-np.inf, -np.inf, lo], [np.inf, np.inf, hi]), maxfev=20000)
    except (RuntimeError, ValueError):
        popt, pcov, failed = np.array(best[1:]), np.full((3, 3), np.nan), True
    pcov = np.asarray(pcov, dtype=float)
    degenerate = failed or not (lo * 1.001 < popt[2] < hi / 1.001)
    if degenerate:
        pcov = np.full((3, 3), np.nan)
    errs = np.sqrt(np.where(np.isfinite(np.diag(pcov)) & (np.diag(pcov) >= 0), np.diag(pcov), np.nan))
    residuals = dc - model(R, *popt)
    return DcShiftFit(
        d_c_inf=float(popt[0]),
        A=float(popt[1]),
        inv_nu=float(popt[2]),
        d_c_inf_err=float(errs[0]),
        A_err=float(errs[1]),
        inv_nu_err=float(errs[2]),
        covariance=pcov,
        residuals=residuals,
        chi2=float(np.sum((residuals * w) ** 2)),
        dof=len(R) - 3,
        degenerate=bool(degenerate),
    )
