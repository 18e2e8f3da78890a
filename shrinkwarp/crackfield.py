"""Stress field ahead of a straight crack versus adhesion (MODEL.md section 6, paper Fig. 2).

The experiment: a lattice of radius ``R`` (default 120) with a straight crack of half-length
``l_c`` (default 50) through the centre along a diagonal; every beam whose centroid segment
``c_i -> c_j`` intersects the crack segment is removed. Breaking is off and the layer is shrunk
to ``eps_s = 0.007``. The longitudinal force ``F_n = D_b (L - l)`` of the beams that cross the
crack's line beyond either tip is averaged in bins of the distance ``x`` from the tip, divided
by the background force ``F_n^0``, and fitted with ``<F_n>/F_n^0 = A x^-1 + 1``; then
``A(D_s/<D_b>) = c (D_s/<D_b>)^-kappa`` is fitted on log-log axes (paper: kappa = 0.30 +- 0.04,
A = 0.25 at D_s/<D_b> = 5 and 3.1 at 1e-3).

Choices, written down here:

* **Quasi-static state = linear static response.** Without breaking the model is a network of
  linear springs and beams on linear substrate springs; its only nonlinearity is geometric, of
  relative size ``eps_s`` (< 1 % at 0.007, where rotations are ~1e-3 rad). The crack faces open
  under shrinkage, so contact never acts. The paper's slow dynamic shrinkage at this strain
  therefore tracks the equilibria ``u = eps u_1`` of ``K u = -eps g``
  (:func:`shrinkwarp.preload.unit_shrinkage_response`, the same construction the preload uses,
  here with the crack's beams masked out); ``tests/test_preload.py`` checks that slow dynamic
  loading does follow ``eps u_1``. ``F_n = D_b (|r0 + du| - l0 (1 - eps))`` is then evaluated
  with the model's exact (not linearised) length, at the static displacements.
* **Background force** ``F_n^0`` is the force of the *same beams in the uncracked layer* at the
  same strain and adhesion (same lattice, all beams intact). In each bin the ratio is
  ``sum F_n / sum F_n^0`` over its beams. This removes the beam-to-beam disorder (``F_n`` is
  about ``eps S0`` and ``S0`` varies widely) and the decay of the stress towards the free edge
  at weak adhesion, so the ratio measures the crack's effect alone and tends to 1 exactly far
  from the crack (the paper finds ``B = 1`` for all adhesions).
* **Beams ahead of a tip**: intact beams whose centroid segment crosses the crack's line at a
  point at distance ``s > l_c`` from the centre. ``x = s - s_tip``, with ``s_tip`` the crossing
  point of the outermost removed beam on that side (the end of the cut, see
  :func:`beams_ahead_of_tips`). Both tips are pooled.
* **Length unit** of ``x``: the lattice spacing ``a = 1``, the paper's average polygon size
  ``l0`` (MODEL.md "Units"; the paper measures ``R`` in the same unit). The mean beam rest
  length is about 1.11 a at delta = 0.5 and is written to the output, so that ``A`` in units
  of it is ``A / <l0_beam>``.
* **Averages and errors**: one unit of data is one (realisation, tip). Per unit and bin the
  ratio of sums is formed; the profile is the mean over the units that have beams in the bin
  and its error the standard error over them. ``x`` of a bin is the mean ``x`` of its beams.
* **Fits**: ``A`` by unweighted least squares of ``A / x + 1`` over the bins in
  ``(0, x_max)`` (``scipy.optimize.curve_fit``; the error is scaled by the residual variance,
  so it measures how well the form fits rather than the statistics alone). Unweighted because
  the form is not exact: at strong adhesion the far bins equal 1 to ~1e-9 and would, weighted
  by their standard errors, drive A to zero whatever the tip region does; unweighted, the
  ``1/x^2`` leverage makes A a measure of the excess near the tip, which is what A is meant to
  be. ``weighted=True`` is available. ``kappa`` by weighted least squares of
  ``log A = log c - kappa log(D_s/<D_b>)`` with ``sigma(log A) = sigma_A / A``, error scaled by
  the reduced chi^2; the local slopes between neighbouring adhesions are written too. A free
  fit ``A' x^-eta + B`` is reported as a diagnostic of the paper's functional form.
* ``D_s = (D_s/<D_b>) <D_b>`` with ``<D_b>`` of the intact lattice, as in
  :mod:`shrinkwarp.model`. Realisation ``k`` uses lattice seed
  ``shrinkwarp.run.lattice_seed(seed, k)``, the lattices of ``shrinkwarp run --seed``; the same
  lattices serve every adhesion.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from .params import ParameterError, Params

__all__ = [
    "PAPER_FIG2",
    "DEFAULT_ADHESIONS",
    "crack_segment",
    "crack_crossing_beams",
    "beams_ahead_of_tips",
    "static_beam_forces",
    "binned_profile",
    "fit_profile",
    "fit_adhesion_exponent",
    "crack_field_experiment",
    "plot_crack_field",
    "Profile",
    "ProfileFit",
    "AdhesionResult",
    "ExponentFit",
    "CrackFieldResult",
]

# The paper's numbers (Fig. 2 and text), for comparison in plots and reports.
PAPER_FIG2 = {"A": {0.001: 3.1, 5.0: 0.25}, "kappa": 0.30, "kappa_err": 0.04}

DEFAULT_ADHESIONS = (1e-3, 8e-3, 0.08, 1.0, 5.0)


# --------------------------------------------------------------------------------------------
# Geometry


def crack_segment(half_length: float, *, angle: float = math.pi / 4) -> np.ndarray:
    """(2, 2) endpoints ``-l_c d`` and ``+l_c d`` of a crack through the origin, ``d = (cos, sin)(angle)``."""
    d = np.array([math.cos(angle), math.sin(angle)])
    return np.stack([-half_length * d, half_length * d])


def _line_crossings(lattice, segment):
    """Where each beam's centroid segment crosses the infinite line of ``segment``.

    Returns ``(crosses, s)``: ``crosses`` (NB,) bool, the two centroids on different sides of the
    line (or one on it); ``s`` (NB,) the signed coordinate of the crossing point along the line,
    measured from the segment's midpoint (NaN where it does not cross).
    """
    p, q = np.asarray(segment, dtype=float)
    mid = 0.5 * (p + q)
    d = (q - p) / np.linalg.norm(q - p)
    a = lattice.cell_centroid[lattice.beam_cells[:, 0]] - mid
    b = lattice.cell_centroid[lattice.beam_cells[:, 1]] - mid
    ha = d[0] * a[:, 1] - d[1] * a[:, 0]  # signed distances from the line
    hb = d[0] * b[:, 1] - d[1] * b[:, 0]
    crosses = (ha * hb <= 0.0) & (ha != hb)  # ha == hb == 0: along the line, measure zero
    with np.errstate(invalid="ignore", divide="ignore"):
        t = ha / (ha - hb)
    point = a + t[:, None] * (b - a)
    s = np.where(crosses, point @ d, np.nan)
    return crosses, s


def crack_crossing_beams(lattice, segment) -> np.ndarray:
    """(NB,) bool: beams whose centroid segment ``c_i -> c_j`` intersects the closed crack segment."""
    p, q = np.asarray(segment, dtype=float)
    crosses, s = _line_crossings(lattice, segment)
    half = 0.5 * np.linalg.norm(q - p)
    return crosses & (np.abs(np.nan_to_num(s, nan=np.inf)) <= half)


def beams_ahead_of_tips(lattice, segment):
    """Beams crossing the crack's line beyond either tip, and their distance from that tip.

    The tip is the end of the cut: the crossing point of the outermost removed beam on that side
    (within one crossing spacing, about 0.5 a, inside the nominal ``l_c``). Measuring ``x`` from
    it rather than from ``l_c`` keeps the first intact beam at the same typical distance
    whatever ``l_c`` is relative to the lattice; with ``A x^-1`` that matters.

    Returns:
        ``(beams, x, tip)``: indices of the intact beams whose centroid segment crosses the line
        beyond the segment, the distance ``x > 0`` of their crossing point from the tip on their
        side (lattice spacings), and ``tip`` = +1 beyond the segment's second endpoint, -1 beyond
        its first.
    """
    p, q = np.asarray(segment, dtype=float)
    crosses, s = _line_crossings(lattice, segment)
    half = 0.5 * np.linalg.norm(q - p)
    s = np.where(crosses, s, 0.0)
    cut = crosses & (np.abs(s) <= half)
    end_plus = s[cut & (s >= 0)].max(initial=0.0)
    end_minus = s[cut & (s <= 0)].min(initial=0.0)
    beams = np.flatnonzero(crosses & (np.abs(s) > half))
    sb = s[beams]
    tip = np.where(sb > 0, 1, -1).astype(np.int64)
    x = np.where(sb > 0, sb - end_plus, end_minus - sb)
    return beams, x, tip


# --------------------------------------------------------------------------------------------
# Static state


def static_beam_forces(lattice, substrate_stiffness: float, strain: float, *, beam_mask=None):
    """Static state at shrinkage ``strain`` and its longitudinal beam forces.

    Args:
        lattice: The :class:`~shrinkwarp.lattice.Lattice`.
        substrate_stiffness: ``D_s`` (absolute, not relative to ``<D_b>``).
        strain: Shrinkage strain ``eps_s``.
        beam_mask: Optional ``(NB,)`` bool of the intact beams (default: all).

    Returns:
        ``(force, u, phi)``: ``force`` (NB,) ``F_n = D_b (L - l)`` with ``L = |r0 + du|`` and
        ``l = l0 (1 - eps)``, NaN for removed beams (units of E h a); ``u`` (N, 2) and ``phi``
        (N,) the displacements and rotations ``eps u_1``, ``eps phi_1`` of the linear response.
    """
    from .preload import unit_shrinkage_response

    u1, phi1 = unit_shrinkage_response(lattice, substrate_stiffness, beam_mask=beam_mask)
    u, phi = strain * u1, strain * phi1
    i, j = lattice.beam_cells[:, 0], lattice.beam_cells[:, 1]
    r = lattice.cell_centroid[j] - lattice.cell_centroid[i] + u[j] - u[i]
    l0 = lattice.beam_rest_length
    force = lattice.beam_stiffness * (np.hypot(r[:, 0], r[:, 1]) - l0 * (1.0 - strain))
    if beam_mask is not None:
        force = np.where(beam_mask, force, np.nan)
    return force, u, phi


# --------------------------------------------------------------------------------------------
# Profile and fits (pure functions over arrays)


@dataclass(frozen=True)
class Profile:
    """Binned ``<F_n>/F_n^0`` ahead of the tips.

    Attributes:
        edges: (n + 1,) bin edges in x (lattice spacings).
        x: (n,) mean x of the beams in each bin (NaN for an empty bin).
        mean: (n,) mean over units of the per-unit ratio ``sum F_n / sum F_n^0``.
        error: (n,) standard error of ``mean`` over units (NaN with fewer than 2 units).
        count: (n,) number of beams in the bin, all units together.
        units: (n,) number of units (realisation, tip) with beams in the bin.
        force: (n,) mean ``F_n`` of the bin's beams (E h a).
        reference: (n,) mean ``F_n^0`` of the same beams (E h a).
    """

    edges: np.ndarray
    x: np.ndarray
    mean: np.ndarray
    error: np.ndarray
    count: np.ndarray
    units: np.ndarray
    force: np.ndarray
    reference: np.ndarray


def binned_profile(x, force, reference, unit, *, bin_width: float = 1.0, x_max: float) -> Profile:
    """Bin ``force / reference`` by ``x`` in ``[0, x_max)``, one ratio of sums per unit and bin.

    Args:
        x: (M,) distance of each beam from its tip (> 0).
        force: (M,) ``F_n`` of each beam in the cracked layer.
        reference: (M,) ``F_n^0`` of each beam (its force in the uncracked layer).
        unit: (M,) integer label of the independent unit (realisation, tip) of each beam.
        bin_width: Bin width in the units of ``x``, > 0.
        x_max: Upper end of the last bin, > bin_width.

    Raises:
        ValueError: For arrays of different lengths, non-finite values or bad bin settings.
    """
    x, force, reference = (np.asarray(a, dtype=float) for a in (x, force, reference))
    unit = np.asarray(unit)
    if not (x.ndim == 1 and x.shape == force.shape == reference.shape == unit.shape):
        raise ValueError("x, force, reference and unit must be 1-d arrays of one length")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(force)) and np.all(np.isfinite(reference))):
        raise ValueError("x, force and reference must be finite")
    if not (bin_width > 0 and x_max > bin_width):
        raise ValueError(f"need bin_width > 0 and x_max > bin_width, got {bin_width}, {x_max}")
    nbin = int(math.ceil(x_max / bin_width - 1e-9))
    edges = bin_width * np.arange(nbin + 1, dtype=float)
    b = np.floor(x / bin_width).astype(np.int64)
    keep = (x >= 0) & (b < nbin)
    b, x, force, reference, unit = b[keep], x[keep], force[keep], reference[keep], unit[keep]
    _, u = np.unique(unit, return_inverse=True)
    nunit = int(u.max()) + 1 if u.size else 0

    key = u * nbin + b
    sum_f = np.bincount(key, weights=force, minlength=nunit * nbin).reshape(nunit, nbin)
    sum_r = np.bincount(key, weights=reference, minlength=nunit * nbin).reshape(nunit, nbin)
    present = np.bincount(key, minlength=nunit * nbin).reshape(nunit, nbin) > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(present, sum_f / sum_r, np.nan)
        units = present.sum(axis=0)
        mean = np.nanmean(np.where(present, ratio, np.nan), axis=0) if nunit else np.full(nbin, np.nan)
        std = np.sqrt(np.nansum((ratio - mean) ** 2, axis=0) / np.maximum(units - 1, 1))
        error = np.where(units >= 2, std / np.sqrt(np.maximum(units, 1)), np.nan)
        count = np.bincount(b, minlength=nbin)
        xbin = np.bincount(b, weights=x, minlength=nbin) / count
        fbin = np.bincount(b, weights=force, minlength=nbin) / count
        rbin = np.bincount(b, weights=reference, minlength=nbin) / count
    mean = np.where(units > 0, mean, np.nan)
    return Profile(edges=edges, x=xbin, mean=mean, error=error, count=count, units=units,
                   force=fbin, reference=rbin)


@dataclass(frozen=True)
class ProfileFit:
    """Fit of ``<F_n>/F_n^0 = A x^-1 + 1``, and the free form ``A' x^-eta + B`` as a diagnostic.

    Attributes:
        A, A_err: amplitude and its error (x in the units of the profile).
        rms_residual: root mean square of ``mean - (A / x + 1)`` over the bins used.
        chi2_dof: reduced chi^2 with the bins' standard errors (NaN where a bin has none);
            a measure of how far the form is from the data, not used by the unweighted fit.
        weighted: whether the fit used the errors as sigma.
        points: number of bins used.
        free_A, free_eta, free_B (and ``*_err``): the free fit (NaN where it fails).
    """

    A: float
    A_err: float
    rms_residual: float
    chi2_dof: float
    weighted: bool
    points: int
    free_A: float = math.nan
    free_A_err: float = math.nan
    free_eta: float = math.nan
    free_eta_err: float = math.nan
    free_B: float = math.nan
    free_B_err: float = math.nan


def _weights(error, n):
    """Sigma for curve_fit: the errors where all are finite and > 0, else None (unweighted)."""
    error = np.asarray(error, dtype=float)
    if error.shape == (n,) and np.all(np.isfinite(error)) and np.all(error > 0):
        return error
    return None


def fit_profile(x, mean, error=None, *, weighted: bool = False) -> ProfileFit:
    """Least-squares fit of ``A / x + 1`` to a profile (NaN bins are skipped).

    Args:
        x: (n,) bin positions (> 0).
        mean: (n,) ``<F_n>/F_n^0``.
        error: (n,) standard errors of ``mean`` (optional): used for ``chi2_dof`` and, with
            ``weighted``, as sigma.
        weighted: Weight the bins by their errors; bins without a finite error > 0 are then
            left out (see the module docstring for why the default is unweighted).

    Returns:
        The :class:`ProfileFit`; the error of A is scaled by the residual variance.

    Raises:
        ValueError: With fewer than 2 usable bins or a bin at x <= 0.
    """
    from scipy.optimize import curve_fit

    x, mean = np.asarray(x, dtype=float), np.asarray(mean, dtype=float)
    error = np.full_like(x, np.nan) if error is None else np.asarray(error, dtype=float)
    if not x.shape == mean.shape == error.shape or x.ndim != 1:
        raise ValueError("x, mean and error must be 1-d arrays of one length")
    ok = np.isfinite(x) & np.isfinite(mean)
    if weighted:
        ok &= np.isfinite(error) & (error > 0)
    x, mean, error = x[ok], mean[ok], error[ok]
    if x.size < 2:
        raise ValueError(f"need at least 2 bins to fit A x^-1 + 1, got {x.size}")
    if np.any(x <= 0):
        raise ValueError("bin positions x must be > 0")
    sigma = error if weighted else None
    popt, pcov = curve_fit(lambda xx, a: a / xx + 1.0, x, mean, p0=[1.0], sigma=sigma, absolute_sigma=False)
    resid = mean - (popt[0] / x + 1.0)
    valid = _weights(error, x.size)
    chi2_dof = float(np.sum((resid / valid) ** 2) / (x.size - 1)) if valid is not None else math.nan
    free = {}
    if x.size >= 4:
        import warnings

        from scipy.optimize import OptimizeWarning

        try:
            with warnings.catch_warnings():  # an ill-determined diagnostic fit gives NaN/inf errors, no warning
                warnings.simplefilter("ignore", OptimizeWarning)
                fp, fc = curve_fit(lambda xx, a, eta, b: a * xx ** (-eta) + b, x, mean, p0=[popt[0], 1.0, 1.0],
                                   sigma=sigma, absolute_sigma=False, max_nfev=10000,
                                   bounds=([-np.inf, 0.0, -np.inf], [np.inf, 5.0, np.inf]))
            fe = np.sqrt(np.diag(fc))
            free = dict(free_A=fp[0], free_A_err=fe[0], free_eta=fp[1], free_eta_err=fe[1],
                        free_B=fp[2], free_B_err=fe[2])
        except (RuntimeError, ValueError):
            pass
    return ProfileFit(A=float(popt[0]), A_err=float(np.sqrt(pcov[0, 0])),
                      rms_residual=float(np.sqrt(np.mean(resid**2))), chi2_dof=chi2_dof, weighted=bool(weighted),
                      points=int(x.size),
                      **{k: float(v) for k, v in free.items()})


@dataclass(frozen=True)
class ExponentFit:
    """``A = c (D_s/<D_b>)^-kappa``, fitted on log-log axes."""

    kappa: float
    kappa_err: float
    prefactor: float
    prefactor_err: float
    points: int


def fit_adhesion_exponent(adhesion, amplitude, amplitude_err=None) -> ExponentFit:
    """Weighted least squares of ``log A = log c - kappa log a``; points with A <= 0 are skipped.

    Args:
        adhesion: (n,) ``D_s/<D_b>`` (> 0).
        amplitude: (n,) ``A`` at each adhesion.
        amplitude_err: (n,) errors of ``A``; ``sigma(log A) = A_err / A`` (unweighted if missing).

    Returns:
        The :class:`ExponentFit`; errors scaled by the reduced chi^2 (NaN with only 2 points).

    Raises:
        ValueError: With fewer than 2 usable points.
    """
    from scipy.optimize import curve_fit

    a, amp = np.asarray(adhesion, dtype=float), np.asarray(amplitude, dtype=float)
    err = np.full_like(amp, np.nan) if amplitude_err is None else np.asarray(amplitude_err, dtype=float)
    ok = np.isfinite(a) & (a > 0) & np.isfinite(amp) & (amp > 0)
    a, amp, err = a[ok], amp[ok], err[ok]
    if a.size < 2:
        raise ValueError(f"need at least 2 adhesions with A > 0 to fit kappa, got {a.size}")
    sigma = _weights(err / amp, a.size)
    la, ly = np.log(a), np.log(amp)
    if a.size == 2:
        kappa = -(ly[1] - ly[0]) / (la[1] - la[0])
        return ExponentFit(kappa=float(kappa), kappa_err=math.nan, prefactor=float(np.exp(ly[0] + kappa * la[0])),
                           prefactor_err=math.nan, points=2)
    popt, pcov = curve_fit(lambda t, logc, k: logc - k * t, la, ly, p0=[0.0, 0.3], sigma=sigma, absolute_sigma=False)
    perr = np.sqrt(np.diag(pcov))
    c = math.exp(popt[0])
    return ExponentFit(kappa=float(popt[1]), kappa_err=float(perr[1]), prefactor=c, prefactor_err=c * float(perr[0]),
                       points=int(a.size))


# --------------------------------------------------------------------------------------------
# The experiment


@dataclass
class AdhesionResult:
    """Profile and fit at one adhesion."""

    adhesion: float
    profile: Profile
    fit: ProfileFit


@dataclass
class CrackFieldResult:
    """Everything :func:`crack_field_experiment` measured; ``to_dict`` is the JSON layout."""

    parameters: dict
    lattice: dict
    results: list
    exponent: ExponentFit | None
    exponent_error: str | None = None
    snapshot: dict | None = field(default=None, repr=False)  # beams of one realisation, for the inset

    def to_dict(self) -> dict:
        def clean(v):
            if isinstance(v, np.ndarray):
                return [clean(t) for t in v.tolist()]
            if isinstance(v, (list, tuple)):
                return [clean(t) for t in v]
            if isinstance(v, float) and not math.isfinite(v):
                return None  # JSON has no NaN
            if isinstance(v, (np.floating, np.integer)):
                return clean(v.item())
            return v

        per = []
        for r in self.results:
            p = r.profile
            per.append({
                "adhesion": r.adhesion,
                "A": clean(r.fit.A), "A_err": clean(r.fit.A_err), "rms_residual": clean(r.fit.rms_residual),
                "chi2_dof": clean(r.fit.chi2_dof), "weighted_fit": r.fit.weighted,
                "A_per_mean_beam_length": clean(r.fit.A / self.lattice["mean_beam_rest_length"]),
                "fit_points": r.fit.points,
                "free_fit": {k[5:]: clean(v) for k, v in asdict(r.fit).items() if k.startswith("free_")},
                "profile": {"x_edges": clean(p.edges), "x": clean(p.x), "mean": clean(p.mean),
                            "error": clean(p.error), "count": clean(p.count), "units": clean(p.units),
                            "mean_force": clean(p.force), "mean_reference_force": clean(p.reference)},
            })
        exponent = None if self.exponent is None else {k: clean(v) for k, v in asdict(self.exponent).items()}
        local = []
        for r0, r1 in zip(self.results, self.results[1:]):
            if r0.fit.A > 0 and r1.fit.A > 0:
                slope = -math.log(r1.fit.A / r0.fit.A) / math.log(r1.adhesion / r0.adhesion)
                local.append({"adhesions": [r0.adhesion, r1.adhesion], "kappa": slope})
        paper = {"A": {str(k): v for k, v in PAPER_FIG2["A"].items()}, "kappa": PAPER_FIG2["kappa"],
                 "kappa_err": PAPER_FIG2["kappa_err"]}
        return {"experiment": "crack-field (MODEL.md 6, paper Fig. 2)", "parameters": clean(self.parameters),
                "lattice": clean(self.lattice), "adhesions": per, "kappa": exponent,
                "kappa_error": self.exponent_error, "local_kappa": local, "paper": paper}


def _check(value, name, accepted, ok):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not ok(value):
        raise ParameterError(name, accepted, value)
    return value


def validate_parameters(*, radius, half_length, strain, adhesions, samples, seed, delta, x_max, bin_width) -> dict:
    """Checked parameters of :func:`crack_field_experiment` (ParameterError names the bad one)."""
    _check(radius, "radius", "a number > 0", lambda v: v > 0)
    _check(half_length, "half_length", f"a number in (0, radius = {radius:g})", lambda v: 0 < v < radius)
    _check(strain, "strain", "a number in (0, 0.1] (the linear regime)", lambda v: 0 < v <= 0.1)
    adhesions = tuple(adhesions)
    if not adhesions:
        raise ParameterError("adhesions", "a non-empty list of numbers > 0", adhesions)
    for a in adhesions:
        _check(a, "adhesions", "a list of numbers > 0", lambda v: v > 0)
    if len(set(adhesions)) != len(adhesions):
        raise ParameterError("adhesions", "distinct numbers > 0", adhesions)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ParameterError("samples", "an integer >= 1", samples)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError("seed", "an integer >= 0", seed)
    _check(delta, "delta", "in (0, 1]", lambda v: 0 < v <= 1)
    _check(bin_width, "bin_width", "a number > 0", lambda v: v > 0)
    room = radius - half_length
    _check(x_max, "x_max", f"a number in ({bin_width:g}, radius - half_length = {room:g}]",
           lambda v: bin_width < v <= room)
    return dict(radius=float(radius), half_length=float(half_length), strain=float(strain),
                adhesions=sorted(float(a) for a in adhesions), samples=samples, seed=seed, delta=float(delta),
                x_max=float(x_max), bin_width=float(bin_width))


def default_x_max(radius: float, half_length: float) -> float:
    """Half the room between a tip and the edge, ``(R - l_c) / 2``: 35 at the paper's R = 120, l_c = 50."""
    return 0.5 * (radius - half_length)


def crack_field_experiment(*, radius: float = 120.0, half_length: float = 50.0, strain: float = 0.007,
                           adhesions=DEFAULT_ADHESIONS, samples: int = 4, seed: int = 0,
                           delta: float | None = None, x_max: float | None = None, bin_width: float = 1.0,
                           angle: float = math.pi / 4, progress: bool = False,
                           keep_snapshot: bool = False) -> CrackFieldResult:
    """Run the crack-tip stress experiment (see the module docstring for every choice).

    Args:
        radius: Sample radius R (lattice spacings).
        half_length: Crack half-length l_c (lattice spacings), < R.
        strain: Shrinkage strain eps_s (the ratio is independent of it in the linear regime).
        adhesions: Values of D_s/<D_b>.
        samples: Number K of lattice realisations.
        seed: Base seed; realisation k uses ``shrinkwarp.run.lattice_seed(seed, k)``.
        delta: Voronoi disorder (default: ``Params().delta``).
        x_max: Profile range in x (default ``(R - l_c) / 2``).
        bin_width: Bin width in x (lattice spacings).
        angle: Crack direction (radians; default the diagonal pi/4).
        progress: Show a tqdm bar over the static solves.
        keep_snapshot: Keep the beam forces of realisation 0 at the weakest adhesion (for the
            inset of :func:`plot_crack_field`).

    Returns:
        The :class:`CrackFieldResult`.

    Raises:
        ParameterError: For a parameter outside its range.
    """
    from tqdm.auto import tqdm

    from .lattice import build_lattice
    from .run import lattice_seed

    delta = Params().delta if delta is None else delta
    x_max = default_x_max(radius, half_length) if x_max is None else x_max
    params = validate_parameters(radius=radius, half_length=half_length, strain=strain, adhesions=adhesions,
                                 samples=samples, seed=seed, delta=delta, x_max=x_max, bin_width=bin_width)
    params["angle"] = float(angle)
    adhesions = params["adhesions"]
    segment = crack_segment(params["half_length"], angle=angle)
    gathered = {a: {"x": [], "force": [], "reference": [], "unit": []} for a in adhesions}
    info = {"lattice_seeds": [], "num_cells": [], "num_beams": [], "removed_beams": [], "ahead_beams": [],
            "mean_beam_stiffness": [], "mean_beam_rest_length": []}
    snapshot = None
    bar = tqdm(total=samples * len(adhesions) * 2, unit="solve", disable=not progress, leave=False)
    for k in range(samples):
        lat_seed = lattice_seed(seed, k)
        bar.set_description(f"lattice {k + 1}/{samples}")
        lattice = build_lattice(params["radius"], delta=params["delta"], seed=lat_seed)
        crack = crack_crossing_beams(lattice, segment)
        intact = ~crack
        ahead, x, tip = beams_ahead_of_tips(lattice, segment)
        for name, value in (("lattice_seeds", lat_seed), ("num_cells", lattice.num_cells),
                            ("num_beams", lattice.num_beams), ("removed_beams", int(crack.sum())),
                            ("ahead_beams", int(ahead.size)), ("mean_beam_stiffness", lattice.mean_beam_stiffness),
                            ("mean_beam_rest_length", float(lattice.beam_rest_length.mean()))):
            info[name].append(value)
        for a in adhesions:
            d_s = a * lattice.mean_beam_stiffness
            bar.set_postfix_str(f"D_s/<D_b> = {a:g}")
            force, _, _ = static_beam_forces(lattice, d_s, params["strain"], beam_mask=intact)
            bar.update()
            reference, _, _ = static_beam_forces(lattice, d_s, params["strain"])
            bar.update()
            g = gathered[a]
            g["x"].append(x)
            g["force"].append(force[ahead])
            g["reference"].append(reference[ahead])
            g["unit"].append(2 * k + (tip > 0))
            if keep_snapshot and k == 0 and a == min(adhesions):
                snapshot = {"adhesion": a, "lattice": lattice, "intact": intact, "force": force,
                            "reference": reference, "segment": segment}
    bar.close()

    results = []
    for a in adhesions:
        g = {key: np.concatenate(v) for key, v in gathered[a].items()}
        profile = binned_profile(g["x"], g["force"], g["reference"], g["unit"], bin_width=params["bin_width"],
                                 x_max=params["x_max"])
        results.append(AdhesionResult(adhesion=a, profile=profile, fit=fit_profile(profile.x, profile.mean,
                                                                                    profile.error)))
    exponent, exponent_error = None, None
    try:
        exponent = fit_adhesion_exponent([r.adhesion for r in results], [r.fit.A for r in results],
                                         [r.fit.A_err for r in results])
    except ValueError as exc:
        exponent_error = str(exc)
    lattice_info = dict(info)
    lattice_info["mean_beam_rest_length"] = float(np.mean(info["mean_beam_rest_length"]))
    lattice_info["x_unit"] = "lattice spacing (= the paper's average polygon size l0)"
    lattice_info["reference_force"] = "F_n^0: force of the same beam in the uncracked layer (same strain, adhesion)"
    return CrackFieldResult(parameters=params, lattice=lattice_info, results=results, exponent=exponent,
                            exponent_error=exponent_error, snapshot=snapshot)


# --------------------------------------------------------------------------------------------
# Figure


def plot_crack_field(result: CrackFieldResult, path):
    """PNG like the paper's Fig. 2: (a) profiles with their fits, (b) A vs adhesion with kappa.

    With ``result.snapshot`` an inset of panel (a) shows the beams around the crack coloured by
    ``F_n / F_n^0`` (realisation 0, weakest adhesion).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.5, 4.6))
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(result.results)))
    for r, c in zip(result.results, colours):
        p = r.profile
        ok = np.isfinite(p.mean)
        ax.errorbar(p.x[ok], p.mean[ok], yerr=np.nan_to_num(p.error[ok]), fmt="o", ms=3, color=c, capsize=0,
                    label=f"$D_s/\\langle D_b\\rangle$ = {r.adhesion:g}, A = {r.fit.A:.2f}")
        xx = np.linspace(np.nanmin(p.x[ok]), np.nanmax(p.x[ok]), 200)
        ax.plot(xx, r.fit.A / xx + 1.0, color=c, lw=1)
    ax.axhline(1.0, color="0.6", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_xlabel("$x / l_0$")
    ax.set_ylabel(r"$\langle F_n\rangle / F_n^0$")
    ax.set_title("(a) force ahead of the crack tips", loc="left", fontsize=10)
    snap = result.snapshot
    ax.legend(fontsize=7, loc="lower right" if snap is not None else "upper right")
    if snap is not None:
        lat, seg = snap["lattice"], snap["segment"]
        ins = ax.inset_axes([0.52, 0.5, 0.4, 0.46])
        c = lat.cell_centroid
        i, j = lat.beam_cells[:, 0], lat.beam_cells[:, 1]
        mid = 0.5 * (c[i] + c[j])
        size = np.abs(seg[1]).max() * 1.6
        near = snap["intact"] & (np.abs(mid[:, 0]) < size) & (np.abs(mid[:, 1]) < size)
        ratio = snap["force"][near] / np.maximum(snap["reference"][near], 1e-300)
        lines = LineCollection(np.stack([c[i[near]], c[j[near]]], axis=1), array=ratio, cmap="inferno",
                               linewidths=0.35)
        lines.set_clim(0.0, max(2.0, np.nanpercentile(ratio, 99.5)))
        ins.add_collection(lines)
        ins.plot(seg[:, 0], seg[:, 1], color="c", lw=0.8)
        ins.set_xlim(-size, size)
        ins.set_ylim(-size, size)
        ins.set_aspect("equal")
        ins.set_xticks([])
        ins.set_yticks([])
        ins.set_title(f"$F_n/F_n^0$, $D_s/\\langle D_b\\rangle$ = {snap['adhesion']:g}", fontsize=6)
        fig.colorbar(lines, cax=ins.inset_axes([1.03, 0.0, 0.05, 1.0])).ax.tick_params(labelsize=5)

    a = np.array([r.adhesion for r in result.results])
    amp = np.array([r.fit.A for r in result.results])
    err = np.array([r.fit.A_err for r in result.results])
    bx.errorbar(a, amp, yerr=err, fmt="o", color="k", label="shrinkwarp (static)")
    paper = PAPER_FIG2["A"]
    bx.plot(list(paper), list(paper.values()), "s", mfc="none", color="tab:red", label="paper (text values)")
    e = result.exponent
    if e is not None:
        aa = np.geomspace(a.min(), a.max(), 50)
        label = f"$c\\,(D_s/\\langle D_b\\rangle)^{{-\\kappa}}$, $\\kappa$ = {e.kappa:.2f} $\\pm$ {e.kappa_err:.2f}"
        bx.plot(aa, e.prefactor * aa ** (-e.kappa), color="k", lw=1, label=label)
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xlabel(r"$D_s/\langle D_b\rangle$")
    bx.set_ylabel("A")
    bx.set_title(f"(b) R = {result.parameters['radius']:g}, $l_c$ = {result.parameters['half_length']:g}, "
                 f"K = {result.parameters['samples']}", loc="left", fontsize=10)
    bx.legend(fontsize=7)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.12, top=0.92, wspace=0.22)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
