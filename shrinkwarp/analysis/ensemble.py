"""Ensemble averages over realisations on a common damage grid, and the critical damage d_c(R).

Every realisation's fragment history is a step function of damage; it is sampled on one grid
(``0, step, 2 step, ...`` up to the smallest final damage of the ensemble, so that every point
averages all K realisations) and averaged with its standard error. d_c(R) is the position of the
maximum of <M_av>(d), refined by a parabola through the highest grid point and its neighbours,
with a bootstrap error over realisations (MODEL.md section 6). A maximum at an end of the grid
is no measurement (the peak lies beyond the smallest final damage, or there is none): d_c is
then NaN, and the share of bootstrap resamples that peak at an end is recorded, since their
spread understates the error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fragments import FragmentHistory

__all__ = ["EnsembleCurves", "ensemble_curves", "peak_position", "peak_on_edge", "peak_bootstrap", "CriticalDamage",
           "critical_damage", "critical_from_rows", "curve_statistics"]

CURVES = ("m_max", "m_second", "m_av", "m_av_m0", "n_fragments")


@dataclass(frozen=True)
class EnsembleCurves:
    """Ensemble means and standard errors on a damage grid.

    Attributes:
        damage: (G,) grid.
        samples: number of realisations averaged (K).
        m_max, m_second: <M_max>/M0 and <M_max^2nd>/M0.
        m_av: <M_av> in units of the mean cell mass (the quantity of the scaling analysis).
        m_av_m0: <M_av>/M0 (the paper's Fig. 5).
        n_fragments: mean number of fragments.
        errors: name -> (G,) standard error of the mean of each curve.
        per_realisation: name -> (K, G) the curve of every realisation (for bootstraps).
    """

    damage: np.ndarray
    samples: int
    m_max: np.ndarray
    m_second: np.ndarray
    m_av: np.ndarray
    m_av_m0: np.ndarray
    n_fragments: np.ndarray
    errors: dict
    per_realisation: dict


def _sampled(histories, grid) -> dict:
    """Per-realisation curves on the grid: name -> (K, G)."""
    rows = {name: [] for name in CURVES}
    for h in histories:
        at = h.at(grid)
        rows["m_max"].append(at["m_max"] / h.total_mass)
        rows["m_second"].append(at["m_second"] / h.total_mass)
        rows["m_av"].append(at["m_av"] / h.mean_cell_mass)
        rows["m_av_m0"].append(at["m_av"] / h.total_mass)
        rows["n_fragments"].append(at["n_fragments"])
    return {name: np.array(values) for name, values in rows.items()}


def damage_grid(histories, step: float) -> np.ndarray:
    """Grid 0, step, ... up to the smallest final damage of the ensemble."""
    if not histories:
        raise ValueError("no realisations to average")
    if not (0 < step < 1):
        raise ValueError(f"step must be in (0, 1), got {step}")
    top = min(h.final_damage for h in histories)
    return np.arange(0.0, top + 0.5 * step, step)[: int(np.floor(top / step + 1e-9)) + 1]


def ensemble_curves(histories: list[FragmentHistory], *, step: float = 0.002) -> EnsembleCurves:
    """Average the fragment histories of K realisations on a damage grid of spacing ``step``."""
    grid = damage_grid(histories, step)
    return curve_statistics(grid, _sampled(histories, grid))


def curve_statistics(grid, per: dict) -> EnsembleCurves:
    """Means and standard errors of the per-realisation curves ``per`` (name -> (K, G), every
    name of ``CURVES``) on ``grid``."""
    k = len(per["m_av"])
    means = {name: per[name].mean(axis=0) for name in CURVES}
    errors = {name: (per[name].std(axis=0, ddof=1) / np.sqrt(k) if k > 1 else np.full(len(grid), np.nan))
              for name in CURVES}
    return EnsembleCurves(damage=grid, samples=k, errors=errors, per_realisation={n: per[n] for n in CURVES}, **means)


def peak_on_edge(y: np.ndarray) -> bool:
    """Whether the (first) maximum of y lies at its first or last point: no peak inside the range."""
    k = int(np.argmax(y))
    return k == 0 or k == len(y) - 1


def peak_position(x: np.ndarray, y: np.ndarray) -> float:
    """Position of the maximum of y(x), refined by the parabola through the top point and its
    neighbours; a maximum at an end point (``peak_on_edge``) is returned as that point."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(x) < 3 or len(x) != len(y) or not np.all(np.isfinite(y)):
        raise ValueError("peak_position needs at least 3 finite points of equal-length x and y")
    k = int(np.argmax(y))
    if peak_on_edge(y):
        return float(x[k])  # no bracket to refine
    x0, x1, x2 = x[k - 1 : k + 2]
    y0, y1, y2 = y[k - 1 : k + 2]
    denom = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / denom
    b = (x2**2 * (y0 - y1) + x1**2 * (y2 - y0) + x0**2 * (y1 - y2)) / denom
    if a >= 0:
        return float(x1)
    return float(np.clip(-b / (2 * a), x0, x2))


CALIBRATED_SAMPLES = 10  # realisations from which the bootstrap error of d_c is about right


@dataclass(frozen=True)
class CriticalDamage:
    """d_c from the maximum of <M_av> and, for comparison, the maximum of <M_max^2nd>.

    Errors are bootstrap standard deviations over realisations (``n_boot`` resamples; NaN for
    fewer than 2 realisations, where every resample is the same). A maximum of the ensemble curve
    at an end of the damage grid (``d_c_on_edge``, ``d_second_on_edge``) gives NaN for the
    position and its error. ``boot_on_edge``: the fraction of resamples whose <M_av> peaks at an
    end of the grid (they enter ``boot_d_c`` at the end point, so where it is not 0 the spread
    understates the error); ``boot_percentiles``: the 16th, 50th and 84th percentiles of
    ``boot_d_c`` (the bootstrap distribution may have two peaks, which a standard deviation hides).
    ``samples``: the realisations K (0: not known). For small K the bootstrap error runs low:
    against the spread of d_c over independent percolation ensembles at R = 20 it was 10% low at
    K = 4, 9% low at 10 and 7% high at 25, noisy figures that bound the bias by about 10% from
    K = 10 on; below ``CALIBRATED_SAMPLES`` ``warnings`` says so. It is not corrected, so that the
    stored errors stay plain bootstrap ones.
    """

    d_c: float
    d_c_err: float
    d_second: float
    d_second_err: float
    peak_m_av: float
    n_boot: int
    boot_d_c: np.ndarray
    d_c_on_edge: bool = False
    d_second_on_edge: bool = False
    boot_on_edge: float = 0.0
    boot_percentiles: tuple = (float("nan"),) * 3
    samples: int = 0

    def warnings(self) -> list[str]:
        """What a reader of d_c should be told: a peak at the grid's end, resamples there, K < 2."""
        out = []
        if self.d_c_on_edge:
            out.append("the maximum of <M_av> lies at an end of the damage grid: no peak inside the range "
                       "(run to a larger d_max, or d_c is beyond the smallest final damage); d_c is NaN")
        elif self.boot_on_edge > 0:
            out.append(f"{self.boot_on_edge:.1%} of the {self.n_boot} bootstrap resamples peak at an end of the "
                       "damage grid: the error of d_c is understated")
        if self.n_boot > 0 and not np.isfinite(self.d_c_err) and not self.d_c_on_edge:
            out.append("fewer than 2 realisations: no error for d_c")
        elif 2 <= self.samples < CALIBRATED_SAMPLES and self.n_boot > 0:
            out.append(f"{self.samples} realisations: the bootstrap error of d_c runs low below "
                       f"{CALIBRATED_SAMPLES} (by about 10% at 4 in a calibration against independent ensembles)")
        return out


def peak_bootstrap(grid, rows, *, n_boot: int = 200, seed: int = 0) -> dict:
    """The peak of the mean of ``rows`` (K, G) on ``grid`` and its bootstrap over the K rows.

    Returns ``position`` (NaN when the mean peaks at an end of the grid), ``err`` (the resamples'
    standard deviation; NaN there, or for K < 2), ``on_edge``, ``boot`` (each resample's peak, at
    the end point where it lies there) and ``boot_on_edge`` (the share of such resamples).
    """
    rows = np.asarray(rows, dtype=float)
    k, nan = len(rows), float("nan")
    on_edge = peak_on_edge(rows.mean(axis=0))
    rng = np.random.default_rng(seed)
    boot, edge = np.empty(n_boot), np.zeros(n_boot, bool)
    for b in range(n_boot):
        curve = rows[rng.integers(0, k, k)].mean(axis=0)
        boot[b], edge[b] = peak_position(grid, curve), peak_on_edge(curve)
    return {"position": nan if on_edge else peak_position(grid, rows.mean(axis=0)),
            "err": float(np.std(boot, ddof=1)) if n_boot > 1 and k > 1 and not on_edge else nan,
            "on_edge": on_edge, "boot": boot, "boot_on_edge": float(edge.mean()) if n_boot else 0.0}


def critical_damage(histories, *, step: float = 0.002, n_boot: int = 200, seed: int = 0) -> CriticalDamage:
    """d_c(R) with a bootstrap over realisations."""
    grid = damage_grid(histories, step)
    per = _sampled(histories, grid)
    return critical_from_rows(grid, per["m_av"], per["m_second"], n_boot=n_boot, seed=seed)


def critical_from_rows(grid, m_av, m_second, *, n_boot: int = 200, seed: int = 0) -> CriticalDamage:
    """d_c from the per-realisation curves (K, G) of <M_av> and <M_max^2nd> on ``grid``, as
    ``critical_damage`` computes it from the fragment histories (and ``analysis.pool`` from the
    rows of statistics files)."""
    m_av = np.asarray(m_av, dtype=float)
    # the same resamples for both peaks: the generator of one seed draws the same picks
    c = peak_bootstrap(grid, m_av, n_boot=n_boot, seed=seed)
    s = peak_bootstrap(grid, m_second, n_boot=n_boot, seed=seed)
    c_edge, s_edge, boot_c, nan = c["on_edge"], s["on_edge"], c["boot"], float("nan")
    return CriticalDamage(
        d_c=c["position"],
        d_c_err=c["err"],
        d_second=s["position"],
        d_second_err=s["err"],
        peak_m_av=float(m_av.mean(axis=0).max()),
        n_boot=n_boot,
        boot_d_c=boot_c,
        d_c_on_edge=c_edge,
        d_second_on_edge=s_edge,
        boot_on_edge=c["boot_on_edge"],
        boot_percentiles=tuple(float(v) for v in np.percentile(boot_c, [16, 50, 84])) if n_boot else (nan,) * 3,
        samples=len(m_av),
    )
