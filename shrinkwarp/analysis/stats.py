"""``shrinkwarp analyze``: from a run file to a statistics file (HDF5) and quick-look pictures.

Statistics file layout (format ``shrinkwarp.stats``, version 1)::

    /               attrs: format, format_version, complete, source, sources_json (every run
                    file pooled, a JSON list), sources_relative_to (only where they are
                    relative to this file's folder: "statistics folder"), source_mode, radius,
                    adhesion, samples, delta, step, n_boot, shrinkwarp_version, params_json,
                    excluded_json (the diverged realisations left out, a JSON list)
    /curves/        damage, m_max, m_second, m_av, m_av_m0, n_fragments and <name>_err
                    (standard errors): <M_max>/M0, <M_max^2nd>/M0, <M_av> in mean cell masses,
                    <M_av>/M0, <number of fragments>
    /per_realisation/  m_max, m_av: (K, G) the curve of every realisation (for bootstraps);
                       since commit 3843f67 (2026-12-24) also m_second, m_av_m0,
                       n_fragments, so that the statistics of disjoint realisations pool
                       exactly (``analysis.pool``);
                       lattice_seed: (K,) which realisation each row is (for pairing);
                       final_step, final_damage, final_strain, stop_reason: (K,) how each run
                       ended; strain: (K, G) the shrinkage at which each realisation reached
                       each damage of the grid (``strain_at_damage``, float32; NaN at d = 0). Each only
                       where every run file pooled records it: final_strain and strain not
                       from percolation runs, which have no shrinkage; files written before
                       2026-12-21 have none of these five
    /critical       attrs d_c, d_c_err, d_second, d_second_err, peak_m_av, n_boot, d_c_on_edge,
                    d_second_on_edge, boot_on_edge, boot_p16, boot_p50, boot_p84 (see
                    ``CriticalDamage``; files written before these were added lack them);
                    dataset boot_d_c (the bootstrap values of d_c)
    /distributions/<k>/  (none in a file pooled from statistics files: attribute
                    distributions_note says why) attrs damage, fit range, log-normal mu, sigma (+ errors), power-law tau
                    (+ error), log-likelihoods, AIC of both, preferred; bootstrap_power_law_tau_err,
                    bootstrap_lognormal_mu_err, bootstrap_lognormal_sigma_err (over resampled
                    realisations), bootstrap_n_boot, bootstrap_failed; the power law on the
                    range whose lower end the KS distance chose (``ks_power_law``; files written
                    since 2026-12-25): ks_m_min, ks_power_law_tau, ks_power_law_tau_err, ks_n,
                    ks_distance, ks_p_value, ks_on_edge, ks_candidates, ks_rule,
                    ks_bootstrap_power_law_tau_err, ks_bootstrap_m_min_p16 / _p84 (each
                    resample chooses its lower end again), ks_bootstrap_failed; or ks_error;
                    datasets edges, centres, density, density_err, counts
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..io import RunFileError, atomic_h5, attr_text, open_checked
from .ensemble import CURVES, critical_damage, ensemble_curves
from .fragments import fragment_labels, fragment_masses
from .load import RunData, load_runs

__all__ = ["STATS_FORMAT", "analyze_run", "write_stats", "read_stats", "resolve_source", "pooled_masses",
           "ks_power_law", "ks_candidates", "KS_RULE", "KS_MIN_P", "ks_power_law_accepted", "mass_distribution",
           "strain_at_damage", "realisation_records", "write_body"]

STATS_FORMAT = "shrinkwarp.stats"
STATS_VERSION = 1


def pooled_masses(run: RunData, damage: float, *, per_realisation: bool = False):
    """Masses of all fragments of all realisations at one damage value, in mean cell masses
    (``per_realisation``: a list of one array per realisation instead of one array)."""
    out = []
    for real, hist in zip(run.realisations, run.histories):
        n = int(np.floor(damage * hist.num_beams + 1e-9))
        if n >= len(hist.m_max):
            raise ValueError(f"damage {damage} was not reached by realisation {real['name']}")
        intact = np.ones(hist.num_beams, dtype=bool)
        intact[real["break_order"][:n]] = False
        labels = fragment_labels(hist.num_cells, real["beam_cells"], intact)
        out.append(fragment_masses(labels, real["cell_area"]) / hist.mean_cell_mass)
    return out if per_realisation else np.concatenate(out)


def _resamples(groups: list, n_boot: int, seed: int):
    """``n_boot`` bootstrap resamples of the realisations: each the fragments of len(groups)
    realisations drawn with replacement, pooled (the same sequence for the same seed)."""
    rng = np.random.default_rng(seed)
    for _ in range(n_boot):
        yield np.concatenate([groups[k] for k in rng.integers(0, len(groups), len(groups))])


def _half_range(values) -> float:
    """Half the 16-84 percentile range (the standard deviation for a normal distribution)."""
    return float(np.subtract(*np.percentile(values, [84, 16])) / 2)


def mass_distribution(masses, *, m_min: float, m_max: float | None, bins_per_decade: int = 5,
                      fit: bool = True, n_boot: int = 0, seed: int = 0) -> dict:
    """Log-binned p(m) and the two fits of MODEL.md section 6 on the range [m_min, m_max].

    ``masses``: one array, or a list of one array per realisation. With a list and ``n_boot``
    >= 2, ``result["bootstrap"]`` holds the spreads of tau, mu and sigma over ``n_boot`` refits
    to the fragments of resampled realisations: the fragments of one realisation are not
    independent (one avalanche makes many), which the fits' own errors (from the likelihood of
    independent masses) assume they are. The spread is half the 16-84 percentile range (the
    standard deviation for a normal distribution), robust to the runaway refits of a log-normal
    that fits a power law (sigma and -mu without bound).
    """
    from . import distributions as dist

    groups = masses if isinstance(masses, list) else None
    pooled = np.concatenate(groups) if groups is not None else masses
    hist = dist.log_histogram(pooled, bins_per_decade=bins_per_decade)
    result = {"histogram": hist, "m_min": m_min, "m_max": np.nan if m_max is None else m_max}
    if not fit:
        return result
    try:
        result["comparison"] = dist.compare_fits(pooled, m_min=m_min, m_max=m_max)
    except ValueError as exc:  # too few fragments in range: keep the histogram, say why
        result["fit_error"] = str(exc)
        return result
    if groups is not None and n_boot >= 2 and len(groups) >= 2:
        values = {"power_law_tau": [], "lognormal_mu": [], "lognormal_sigma": []}
        failed = 0
        for m in _resamples(groups, n_boot, seed):
            try:
                power, normal = dist.fit_power_law(m, m_min=m_min, m_max=m_max), dist.fit_lognormal(m, m_min=m_min, m_max=m_max)
            except ValueError:  # too few fragments in range in this resample
                failed += 1
                continue
            values["power_law_tau"].append(power.tau)
            values["lognormal_mu"].append(normal.mu)
            values["lognormal_sigma"].append(normal.sigma)
        ok = n_boot - failed
        result["bootstrap"] = {"n_boot": n_boot, "failed": failed,
                               **{f"{k}_err": _half_range(v) if ok >= 2
                                  else float("nan") for k, v in values.items()}}
    return result


@dataclass
class Analysis:
    """Everything ``analyze_run`` computed (also written by ``write_stats``)."""

    run: RunData
    curves: object
    critical: object
    distributions: list[dict]
    step: float
    skipped_damages: list[float]


def analyze_run(path, *, step: float = 0.002, n_boot: int = 200, pm_damages=None, seed: int = 0) -> Analysis:
    """Fragment histories -> ensemble curves, d_c with bootstrap error, p(m) with fits.

    ``pm_damages`` defaults to 0.5 d_c, d_c and 1.5 d_c (those reached by every realisation).
    The power-law fit covers [2.5 cell masses, <M_max^2nd>(d)] (the paper notes the cutoff of the
    power-law regime sits near <M_max^2nd>; the range also keeps the largest fragments out);
    the log-normal is fitted on the same range so that the two can be compared by AIC. A second
    power-law fit (``entry["ks"]``, ``ks_power_law``) starts where the Kolmogorov-Smirnov
    distance puts the lower end (at least 2.5, at most <M_max^2nd> / 4): below d_c the layers
    hold a hump of fragments of a typical size that the first fit's range takes in.
    Realisations that diverged are left out (``run.excluded``). ``path`` may also be a list of
    run files, the jobs of one grid point of a sweep, which are pooled (``load_runs``).
    """
    run = load_runs(path)
    curves = ensemble_curves(run.histories, step=step)
    critical = critical_damage(run.histories, step=step, n_boot=n_boot, seed=seed)
    if pm_damages is None:  # none without a d_c (its warning says why)
        pm_damages = [f * critical.d_c for f in (0.5, 1.0, 1.5)] if np.isfinite(critical.d_c) else []
    top = curves.damage[-1]
    distributions, skipped = [], []
    for d in pm_damages:
        if not 0 <= d <= top:
            skipped.append(float(d))
            continue
        masses = pooled_masses(run, d, per_realisation=True)
        second = float(np.interp(d, curves.damage, curves.m_second)) * np.mean([h.num_cells for h in run.histories])
        # Fragment masses lump at whole numbers of cells (a cell's mass varies by 25 % at delta =
        # 1): a cut half-way between lumps, not through the lump of 2-cell fragments. On masses
        # drawn as sums of this lattice's cell areas with a power law of tau = 2 in the number of
        # cells, m_min = 2 fits tau = 2.040 +- 0.015 and m_min = 2.5 fits 2.000 +- 0.017.
        m_min = 2.5
        if second <= 4 * m_min:
            # the power-law range ends at <M_max^2nd>; below a few cell masses there is no range,
            # and an open range would take in the largest fragments of the realisations
            entry = mass_distribution(masses, m_min=m_min, m_max=second, fit=False)
            entry["fit_error"] = f"<M_max^2nd> = {second:.3g} cell masses leaves no fit range above {m_min:g}"
        else:
            # n_boot refits: both fits of a million fragments take 0.09 s on the 2-core development machine
            entry = mass_distribution(masses, m_min=m_min, m_max=second, n_boot=n_boot, seed=seed)
            entry["ks"] = ks_power_law(masses, m_lo=m_min, m_max=second, n_boot=n_boot, seed=seed)
        entry["damage"] = float(d)
        distributions.append(entry)
    return Analysis(
        run=run, curves=curves, critical=critical, distributions=distributions, step=step, skipped_damages=skipped
    )


KS_RULE = ("lower end by the KS distance (CSN 2009 sec. 3.3) among 2.5, 3.5, ..., 9.5 cell masses (between "
           "the lumps of whole cells) and 10^(k/20) from 10, up to <M_max^2nd> / 4, leaving >= 50 fragments; "
           "upper end <M_max^2nd>")


def ks_candidates(m_lo: float, top: float) -> np.ndarray:
    """The lower ends ``ks_power_law`` tries: half-way between the lumps of whole cells below 10
    cell masses (m_lo, m_lo + 1, ...; a fragment's mass is a sum of cell areas of about 1 each),
    then 20 per decade from 10, up to ``top``."""
    from . import distributions as dist

    low = np.arange(m_lo, min(10.0, top + 1e-9), 1.0)
    high = dist.power_law_candidates(10.0, top) if top >= 10.0 else np.array([])
    return np.concatenate([low, high])


KS_MIN_P = 0.1
"""Below this p-value of the KS test (an upper bound, ``select_power_law_range``) the data reject
the power law on the range the KS distance chose."""


def ks_power_law_accepted(entry: dict) -> bool:
    """Whether a p(m) entry of a statistics file has a KS-range power law worth drawing: fitted,
    its range not set by the limits of the choice (``ks_on_edge``) and not rejected by the KS
    test (``ks_p_value`` >= KS_MIN_P; entries written before these were stored count as fitted)."""
    if "ks_power_law_tau" not in entry:
        return False
    return not int(entry.get("ks_on_edge", 0)) and float(entry.get("ks_p_value", 1.0)) >= KS_MIN_P


def ks_power_law(masses, *, m_lo: float, m_max: float, n_boot: int = 200, seed: int = 0) -> dict:
    """The power law on [m_min, m_max] whose lower end ``distributions.select_power_law_range``
    chooses among ``ks_candidates(m_lo, m_max / 4)``: ``m_min``, ``power_law_tau``,
    ``power_law_tau_err`` (the likelihood's, m_min fixed), ``n``, ``distance`` (KS), ``p_value``
    (the Kolmogorov distribution's, an upper bound: small means the data reject the power law on
    this range), ``on_edge`` (1 where m_min is the last candidate the limits allowed: the range is
    then theirs, not the data's), ``candidates``, ``rule`` (in words), and over ``n_boot``
    resamples of the realisations (``masses`` a list of one array per realisation), each choosing
    its lower end again: ``bootstrap_power_law_tau_err`` (half the 16-84 % range of tau),
    ``bootstrap_m_min_p16`` / ``_p84`` and ``bootstrap_failed``; or ``error``, in words, where no
    range could be chosen."""
    from . import distributions as dist

    groups = masses if isinstance(masses, list) else [masses]
    pooled = np.concatenate(groups)
    top = m_max / 4.0
    try:
        if not m_lo <= top:
            raise ValueError(f"<M_max^2nd> / 4 = {top:.3g} cell masses leaves no range above {m_lo:g}")
        candidates = ks_candidates(m_lo, top)
        chosen = dist.select_power_law_range(pooled, m_max=m_max, candidates=candidates)
    except ValueError as exc:
        return {"error": str(exc), "rule": KS_RULE}
    fit = chosen.fit
    out = {"m_min": chosen.m_min, "power_law_tau": fit.tau, "power_law_tau_err": fit.tau_err, "n": fit.n,
           "distance": chosen.ks_distance, "p_value": chosen.ks_p_value, "on_edge": int(chosen.on_edge),
           "candidates": chosen.candidates, "rule": KS_RULE}
    if n_boot >= 2 and len(groups) >= 2:
        taus, starts, failed = [], [], 0
        for m in _resamples(groups, n_boot, seed):
            try:
                again = dist.select_power_law_range(m, m_max=m_max, candidates=candidates)
            except ValueError:  # too few fragments in range in this resample
                failed += 1
                continue
            taus.append(again.fit.tau)
            starts.append(again.m_min)
        ok = len(taus) >= 2
        out["bootstrap_power_law_tau_err"] = _half_range(taus) if ok else float("nan")
        out["bootstrap_m_min_p16"], out["bootstrap_m_min_p84"] = (
            (float(np.percentile(starts, 16)), float(np.percentile(starts, 84))) if ok else (float("nan"), float("nan")))
        out["bootstrap_failed"] = failed
    return out


def strain_at_damage(break_strain, num_beams: int, damage):
    """The shrinkage at which a realisation reached each of ``damage`` (an array, or one number
    for a number): that of its break number ``floor(d N_B)``, the state the fragment curves give
    at d (``FragmentHistory.at``); NaN at d = 0 (no break yet), beyond its last break, and where
    the run records no shrinkage (percolation)."""
    strain = np.asarray(break_strain, dtype=float)
    n = np.floor(np.asarray(damage, dtype=float) * num_beams + 1e-9).astype(np.int64)
    out = np.full(n.shape, np.nan)
    ok = (n >= 1) & (n <= len(strain))
    out[ok] = strain[n[ok] - 1]
    return float(out) if out.ndim == 0 else out


def realisation_records(run: RunData, damage) -> dict:
    """Per realisation of ``run`` (rows as in its analysis): ``lattice_seed`` (for pairing),
    ``final_step``, ``final_damage``, ``final_strain``, ``stop_reason`` and the ``strain`` (K, G)
    at each damage of the grid, each where every realisation records it (``final_strain`` not in
    percolation files, ``strain`` only where some break has a shrinkage)."""
    rows = run.realisations
    out = {}
    for key, dtype in (("lattice_seed", np.int64), ("final_step", np.int64), ("final_damage", np.float64),
                       ("final_strain", np.float64)):
        values = [r["attrs"].get(key) for r in rows]
        if all(v is not None for v in values):
            out[key] = np.asarray(values, dtype=dtype)
    reasons = [r["attrs"].get("stop_reason") for r in rows]
    if all(v is not None for v in reasons):
        out["stop_reason"] = [attr_text(v) for v in reasons]
    strains = [r.get("break_strain") for r in rows]
    if all(x is not None for x in strains) and any(np.isfinite(x).any() for x in strains):
        # N_B as the curves count it (the fragment history's)
        out["strain"] = np.array([strain_at_damage(x, h.num_beams, damage) for x, h in zip(strains, run.histories)])
    return out


def _flatten(prefix, obj, attrs):
    if is_dataclass(obj):
        obj = asdict(obj)
    for key, value in obj.items():
        if isinstance(value, dict):
            _flatten(f"{prefix}{key}_", value, attrs)
        elif isinstance(value, (tuple, list)) and len(value) == 2 and all(np.isscalar(v) for v in value):
            attrs[f"{prefix}{key}_minus"], attrs[f"{prefix}{key}_plus"] = value
        elif np.isscalar(value) or value is None:
            attrs[f"{prefix}{key}"] = "none" if value is None else value


def write_stats(analysis: Analysis, path, *, relative_sources: bool = True) -> Path:
    """Write the statistics file atomically.

    The run files it came from are recorded relative to the statistics file's folder (a file kept
    beside its runs, or committed with a results folder, names them without this machine's paths;
    the attribute ``sources_relative_to = "statistics folder"`` says so), or as absolute paths
    with ``relative_sources=False``; ``resolve_source`` reads either back.
    Links are followed on both sides. A run file with no relative path from there (another
    drive) is recorded as an absolute path.
    """
    path = Path(path)
    run = analysis.run
    base = os.path.dirname(os.path.realpath(path))

    def recorded(p):
        if relative_sources:
            try:
                return os.path.relpath(os.path.realpath(p), base)
            except ValueError:  # no relative path between them (Windows drives)
                pass
        return os.path.abspath(p)

    sources = [recorded(p) for p in run.paths]
    # a pooled run names its diverged realisations "path:name"
    excluded = list(run.excluded)
    if len(run.paths) > 1:
        excluded = [f"{recorded(file)}:{name}" for file, _, name in (e.rpartition(":") for e in excluded)]
    with atomic_h5(path, STATS_FORMAT, STATS_VERSION) as f:
        f.attrs["source"] = recorded(run.path)
        f.attrs["sources_json"] = json.dumps(sources)
        if relative_sources:
            f.attrs["sources_relative_to"] = "statistics folder"
        f.attrs["source_mode"] = run.attrs.get("mode", "simulation")
        if "solver_version" in run.attrs:  # the dynamic solver's (sweep --dry-run --done compares it)
            f.attrs["solver_version"] = int(run.attrs["solver_version"])
        f.attrs["params_json"] = json.dumps(run.params, sort_keys=True)
        for key in ("radius", "adhesion", "delta"):
            f.attrs[key] = run.params.get(key, np.nan)
        f.attrs["samples"] = len(run.histories)
        f.attrs["excluded_json"] = json.dumps(excluded)  # diverged realisations left out
        f.attrs["step"] = analysis.step
        f.attrs["shrinkwarp_version"] = __version__
        write_body(f, analysis.curves, realisation_records(run, analysis.curves.damage), analysis.critical,
                   analysis.distributions)
    return path


def write_body(f, curves, records: dict, crit, distributions) -> None:
    """The groups of a statistics file below its root attributes: /curves, /per_realisation (every
    curve of ``CURVES`` and the ``records`` of ``realisation_records``), /critical and
    /distributions (``analyze_run``'s entries; none for a pooled file)."""
    g = f.create_group("curves")
    g["damage"] = curves.damage
    for name in CURVES:
        g[name] = getattr(curves, name)
        g[name + "_err"] = curves.errors[name]
    per = f.create_group("per_realisation")
    for name in CURVES:
        per.create_dataset(name, data=curves.per_realisation[name], compression="gzip")
    # which realisation each row is (for pairing), how its run ended and when it reached each
    # damage: the run details of a study whose run files are gone (kept on a GPU machine, say)
    for name, value in records.items():
        if name == "stop_reason":
            per.create_dataset(name, data=np.array(value, dtype=object), dtype=h5py.string_dtype())
        elif name == "strain":  # (K, G): single precision is ample for a shrinkage, and half the bytes
            per.create_dataset(name, data=np.asarray(value).astype(np.float32), compression="gzip", shuffle=True)
        else:
            per.create_dataset(name, data=value)
    c = f.create_group("critical")
    for key in ("d_c", "d_c_err", "d_second", "d_second_err", "peak_m_av", "n_boot", "d_c_on_edge",
                "d_second_on_edge", "boot_on_edge"):
        c.attrs[key] = getattr(crit, key)
    for q, value in zip((16, 50, 84), crit.boot_percentiles):
        c.attrs[f"boot_p{q}"] = value
    c["boot_d_c"] = crit.boot_d_c
    dists = f.create_group("distributions")
    for k, entry in enumerate(distributions):
        h = dists.create_group(f"{k:02d}")
        h.attrs["damage"] = entry["damage"]
        h.attrs["fit_m_min"] = entry["m_min"]
        h.attrs["fit_m_max"] = entry["m_max"]
        hist = entry["histogram"]
        for name in ("edges", "centres", "density", "density_err", "counts"):
            h[name] = getattr(hist, name)
        if "comparison" in entry:
            attrs = {}
            _flatten("", entry["comparison"], attrs)
            for key, value in attrs.items():
                h.attrs[key] = value
            for key, value in entry.get("bootstrap", {}).items():
                h.attrs[f"bootstrap_{key}"] = value
            for key, value in entry.get("ks", {}).items():
                h.attrs[f"ks_{key}"] = value
        else:
            h.attrs["fit_error"] = entry["fit_error"]


def resolve_source(stats_path, source, attrs) -> Path:
    """A run file named in a statistics file (``source`` or an entry of ``sources_json``; ``attrs``
    the file's attributes) as a path to open: where the file says its sources are relative to its
    folder (``write_stats(..., relative_sources=True)``), from there, links followed; otherwise as
    recorded (an older file's relative names, cut by hand, are relative to where its runs were
    made, the folder the caller works in)."""
    source = Path(source)
    if source.is_absolute() or attr_text(attrs.get("sources_relative_to", "")) != "statistics folder":
        return source
    # the folder has no links left, so its ".." can be folded
    return Path(os.path.normpath(os.path.join(os.path.dirname(os.path.realpath(stats_path)), source)))


def read_stats(path) -> dict:
    """Read a statistics file: {'attrs', 'curves': {name: array}, 'per_realisation': {name: array},
    'critical': {...}, 'distributions': [...]}; text datasets (``stop_reason``) as arrays of str."""
    with open_checked(path, STATS_FORMAT, "statistics") as f:
        for group in ("curves", "per_realisation", "critical", "distributions"):
            if group not in f:
                raise RunFileError(f"{path}: /{group} is missing (written by an older shrinkwarp? rerun analyze)")
        out = {
            "attrs": dict(f.attrs),
            "curves": {k: v[()] for k, v in f["curves"].items()},
            "per_realisation": {k: (v.asstr()[()] if h5py.check_string_dtype(v.dtype) else v[()])
                                for k, v in f["per_realisation"].items()},
            "critical": {**dict(f["critical"].attrs), "boot_d_c": f["critical"]["boot_d_c"][()]},
            "distributions": [
                {**dict(g.attrs), **{k: v[()] for k, v in g.items()}} for _, g in sorted(f["distributions"].items())
            ],
        }
    return out
