"""Do two ensembles give the same curves within their statistical errors?

The validation studies (time step, rate, damping, loading protocol: issue 6) each compare a run
against a reference run, usually of the same realisations (the same lattices). Two measures:

- Point by point: on the common damage grid the difference of each ensemble curve divided by the
  combined standard error; ``within_2`` is the fraction of points within 2. The points of a curve
  are strongly correlated along the damage axis, so this fraction is not a test: two halves of one
  ensemble of 20 give anywhere from 55 % to 100 % (docs/validation.md).
- A permutation test of the whole curve (``p_value``): the statistic is the mean over the grid of
  the squared standardised difference of the means. When both files hold the same realisations
  the test is paired: each realisation's two curves are swapped at random (a sign flip of its
  difference), which keeps what a lattice does to both runs out of the noise; otherwise the
  realisations of both files are pooled and relabelled. ``scipy.stats.permutation_test`` does the
  resampling; a small p says the ensemble means differ somewhere on the grid.

d_c is compared by its difference over the combined bootstrap error and, for the same
realisations, over the error of a paired bootstrap (both ensembles resampled with the same picks).

Which realisations a file holds is known from the lattice seed of each row (recorded since
2026-12-18; for an older file analysed from one run file with nothing left out it follows from
the run's seed, first_sample and samples). When every realisation of one file is among the
other's (8 realisations run on the CPU against the 20 of a GPU reference, say), both are compared
on those common realisations, paired: the curves and d_c of each side are then recomputed from
those rows (``<M_max^2nd>``, stored per realisation only since commit 3843f67, drops out of
files older than that). Each curve that both files hold per realisation gets the permutation test.
"""

from __future__ import annotations

import json

import numpy as np
from scipy.stats import permutation_test

from ..run import lattice_seed
from .ensemble import peak_bootstrap, peak_on_edge, peak_position
from .stats import read_stats

__all__ = ["common_realisations", "compare_stats", "curve_test", "paired_d_c", "realisation_peaks", "realisation_seeds"]

CURVES = ("m_max", "m_second", "m_av")


def _per_realisation(stats: dict) -> tuple:
    """The curves of ``CURVES`` that ``stats`` holds per realisation (m_second since 3843f67)."""
    return tuple(name for name in CURVES if name in stats["per_realisation"])


def realisation_peaks(stats: dict) -> np.ndarray:
    """Each realisation's damage of its largest <M_av> on the grid (one per row of a statistics
    file, as ``read_stats`` gives it): the d_c of a single realisation."""
    return stats["curves"]["damage"][np.argmax(stats["per_realisation"]["m_av"], axis=1)]


def realisation_seeds(stats: dict) -> np.ndarray | None:
    """The lattice seed of each row of a statistics file (as ``read_stats`` gives it), or None.

    A file written since the seeds are recorded holds them (``per_realisation/lattice_seed``);
    for an older one analysed from a single run file with no realisation left out they follow
    from its seed, first_sample and samples; an older pooled file does not say which rows it holds.
    """
    per = stats["per_realisation"]
    if "lattice_seed" in per:
        return np.asarray(per["lattice_seed"], dtype=np.int64)
    attrs = stats["attrs"]
    try:
        params = json.loads(attrs["params_json"])
        one_source = len(json.loads(attrs.get("sources_json", "[null]"))) == 1
        complete = not json.loads(attrs.get("excluded_json", "[]")) and int(attrs["samples"]) == int(params["samples"])
        if not (one_source and complete):
            return None
        first = int(params.get("first_sample", 0))
        return np.array([lattice_seed(int(params["seed"]), first + k) for k in range(int(params["samples"]))],
                        dtype=np.int64)
    except (KeyError, TypeError, ValueError):
        return None


def common_realisations(a: dict, b: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """Rows ``(rows_a, rows_b)`` of the realisations two statistics files share, in a's order, when
    every realisation of one of them is in the other (same radius, delta and lattice seeds) and
    there are at least 2; otherwise None (nothing to pair)."""
    seeds_a, seeds_b = realisation_seeds(a), realisation_seeds(b)
    if seeds_a is None or seeds_b is None:
        return None
    try:
        pa, pb = json.loads(a["attrs"]["params_json"]), json.loads(b["attrs"]["params_json"])
    except (KeyError, TypeError, ValueError):
        return None
    if any(key not in pa or float(pa[key]) != float(pb.get(key, "nan")) for key in ("radius", "delta")):
        return None
    where_b = {int(v): k for k, v in enumerate(seeds_b)}
    rows_a = np.array([k for k, v in enumerate(seeds_a) if int(v) in where_b], dtype=int)
    if len(rows_a) < 2 or len(rows_a) != min(len(seeds_a), len(seeds_b)):
        return None
    return rows_a, np.array([where_b[int(seeds_a[k])] for k in rows_a], dtype=int)


def _restricted(stats: dict, rows: np.ndarray) -> dict:
    """``stats`` with only ``rows`` of its realisations: curves and d_c recomputed from them."""
    per = {name: np.asarray(v)[rows] for name, v in stats["per_realisation"].items()}
    grid = stats["curves"]["damage"]
    curves = {"damage": grid}
    for name in _per_realisation(stats):
        curves[name] = per[name].mean(axis=0)
        curves[name + "_err"] = per[name].std(axis=0, ddof=1) / np.sqrt(len(rows))
    peak = peak_bootstrap(grid[: per["m_av"].shape[1]], per["m_av"], n_boot=int(stats["critical"].get("n_boot", 200)))
    return {**stats, "per_realisation": per, "curves": curves,
            "critical": {"d_c": peak["position"], "d_c_err": peak["err"]}}


def _paired_statistic(x, y, axis):
    d = x - y
    mean = d.mean(axis=axis)
    scale = np.sqrt((d * d).mean(axis=axis) / d.shape[axis])  # unchanged by the sign flips
    z2 = np.where(scale > 0, (mean / np.where(scale > 0, scale, 1.0)) ** 2, 0.0)
    return z2.mean(axis=-1)


def _independent_statistic(x, y, axis):
    # the variance of the pooled sample: the same for every relabelling, like the paired scale
    na, nb = x.shape[axis], y.shape[axis]
    var = np.concatenate([x, y], axis=axis).var(axis=axis, ddof=1) * (1.0 / na + 1.0 / nb)
    diff = x.mean(axis=axis) - y.mean(axis=axis)
    z2 = np.where(var > 0, diff**2 / np.where(var > 0, var, 1.0), 0.0)
    return z2.mean(axis=-1)


def curve_test(a: np.ndarray, b: np.ndarray, *, paired: bool, n_resamples: int = 1999, seed: int = 0) -> dict:
    """Permutation test that two ensembles of curves, ``(K, G)`` arrays, have the same mean curve.

    Grid points where every curve of both ensembles has the same value (and, paired, where every
    realisation's two curves agree) carry no information and are left out. ``paired``: row k of
    ``a`` and of ``b`` come from the same realisation. Returns the p-value, the statistic (of order
    1 for equal means) and the number of points used. With few realisations the smallest p the
    test can give is large (paired: 2 / 2^K, e.g. 0.03 for K = 6).
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.ndim != 2 or b.ndim != 2:
        raise ValueError("curve_test needs (realisations, grid points) arrays")
    n = min(a.shape[1], b.shape[1])
    a, b = a[:, :n], b[:, :n]
    if paired and a.shape[0] != b.shape[0]:
        raise ValueError(f"a paired test needs the same realisations, got {a.shape[0]} and {b.shape[0]}")
    if min(a.shape[0], b.shape[0]) < 2:
        raise ValueError("curve_test needs at least 2 realisations on each side")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("curve_test got non-finite curve values")
    if paired:
        informative = np.any(a != b, axis=0)
    else:
        both = np.vstack([a, b])
        informative = both.max(axis=0) > both.min(axis=0)
    if not informative.any():
        return {"p_value": 1.0, "statistic": 0.0, "points": 0, "paired": paired}
    a, b = a[:, informative], b[:, informative]
    result = permutation_test((a, b), _paired_statistic if paired else _independent_statistic,
                              permutation_type="samples" if paired else "independent", vectorized=True,
                              n_resamples=n_resamples, alternative="greater", axis=0, batch=200,
                              random_state=np.random.default_rng(seed))
    return {"p_value": float(result.pvalue), "statistic": float(result.statistic),
            "points": int(informative.sum()), "paired": paired}


def paired_d_c(grid_a, m_av_a, grid_b, m_av_b, *, n_boot: int = 1000, seed: int = 0) -> dict:
    """d_c(b) - d_c(a) with a bootstrap that resamples the realisations of both runs together.

    Each run's peak is taken on its own grid (the grids may end at different damages), so the
    difference is that of the two files' d_c; NaN when either mean curve peaks at an end of its
    grid (no d_c there, as in ``critical_damage``).
    """
    m_av_a, m_av_b = np.asarray(m_av_a, dtype=float), np.asarray(m_av_b, dtype=float)
    grid_a, grid_b = np.asarray(grid_a)[: m_av_a.shape[1]], np.asarray(grid_b)[: m_av_b.shape[1]]
    k = m_av_a.shape[0]
    if m_av_b.shape[0] != k or k < 2:
        raise ValueError("paired_d_c needs the same realisations (at least 2) in both runs")
    if peak_on_edge(m_av_a.mean(axis=0)) or peak_on_edge(m_av_b.mean(axis=0)):
        return {"difference": float("nan"), "err": float("nan"), "z": float("nan")}
    diff = peak_position(grid_b, m_av_b.mean(axis=0)) - peak_position(grid_a, m_av_a.mean(axis=0))
    rng = np.random.default_rng(seed)
    boot = np.empty(n_boot)
    for i in range(n_boot):
        pick = rng.integers(0, k, k)
        boot[i] = peak_position(grid_b, m_av_b[pick].mean(axis=0)) - peak_position(grid_a, m_av_a[pick].mean(axis=0))
    err = float(boot.std(ddof=1))
    return {"difference": float(diff), "err": err, "z": float(abs(diff) / err) if err > 0 else float("nan")}


def compare_stats(path_a, path_b, *, n_resamples: int = 1999) -> dict:
    """Compare two statistics files: per curve the point-by-point z and a permutation p-value; d_c."""
    a, b = read_stats(path_a), read_stats(path_b)
    da, db = a["curves"]["damage"], b["curves"]["damage"]
    n = min(len(da), len(db))
    if not np.allclose(da[:n], db[:n]):
        raise ValueError("the two statistics files use different damage grids (analyze both with the same --step)")
    rows = common_realisations(a, b)
    paired = rows is not None
    sizes = (len(a["per_realisation"]["m_av"]), len(b["per_realisation"]["m_av"]))
    if paired and len(rows[0]) == sizes[0] == sizes[1]:  # the same realisations: b's rows in a's order
        b = {**b, "per_realisation": {k: np.asarray(v)[rows[1]] for k, v in b["per_realisation"].items()}}
    elif paired:  # one file's realisations among the other's: both on those, in a's order
        a, b = _restricted(a, rows[0]), _restricted(b, rows[1])
    out = {"points": n, "paired": paired, "realisations": (len(rows[0]),) * 2 if paired else sizes}
    for name in CURVES:
        if name not in a["curves"] or name not in b["curves"]:
            continue  # <M_max^2nd> of a subset of an older file's realisations: not recomputed
        ya, yb = a["curves"][name][:n], b["curves"][name][:n]
        err = np.hypot(a["curves"][name + "_err"][:n], b["curves"][name + "_err"][:n])
        ok = err > 0
        z = np.abs(ya - yb)[ok] / err[ok]
        out[name] = {"max_z": float(z.max()) if z.size else float("nan"),
                     "median_z": float(np.median(z)) if z.size else float("nan"),
                     "within_2": float(np.mean(z <= 2)) if z.size else float("nan")}
        if name in _per_realisation(a) and name in _per_realisation(b):
            test = curve_test(a["per_realisation"][name], b["per_realisation"][name],  # on the common grid
                              paired=paired, n_resamples=n_resamples)
            out[name]["p_value"] = test["p_value"]
            out[name]["statistic"] = test["statistic"]
    ca, cb = a["critical"], b["critical"]
    sigma = float(np.hypot(ca["d_c_err"], cb["d_c_err"]))
    out["d_c"] = {"a": float(ca["d_c"]), "b": float(cb["d_c"]), "difference": float(cb["d_c"] - ca["d_c"]),
                  "z": float(abs(cb["d_c"] - ca["d_c"]) / sigma) if sigma > 0 else float("nan")}
    if paired:
        p = paired_d_c(da, a["per_realisation"]["m_av"], db, b["per_realisation"]["m_av"])
        out["d_c"]["paired_err"] = p["err"]
        out["d_c"]["paired_z"] = p["z"]
    return out
