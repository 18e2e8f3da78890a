"""The shrinking rate on the same lattices, realisation by realisation (issue 6, items 2 and 3).

Statistics files of one parameter set at several rates (one file per rate, its realisations
identified by lattice seed) -> a JSON summary and a figure of the peaks of <M_av> against the rate:

    python scripts/rate_study.py a_rate5e-06_stats.h5 a_rate1e-05_stats.h5 a_rate2e-05_stats.h5 \\
        --rest ../validation_R30_K20/a0p08_rate1e-05_stats.h5 --out rate_summary.json --plot rate_peaks.png

``--param damping`` (or any other numeric parameter of ``Params``) does the same for files that
differ in that parameter instead: the summary's list is then ``values`` and a pair's ends ``low``
and ``high`` (for the rate: ``rates``, ``slow`` and ``fast``). Parameters other than the one
studied that differ between the files are named on stderr and in the description, and left out
of the title.

Per rate: the pooled d_c with its bootstrap error, each realisation's peak of <M_av> on the damage
grid, their mean and standard error. Per pair of neighbouring rates (and the slowest and fastest
rates with as many realisations as the most, and any ``--pair SLOW:FAST``): the paired differences
of the peaks on their common lattices and ``compare_stats`` (reference: the faster rate); a pair
that cannot be compared gets its reason. ``--limit N``: a straight line through the mean peaks of
the N lowest values against the value, over the lattices those files share (least squares; the
errors of its intercept, the s -> 0 limit, and of its slope from bootstrap resamples of the
lattices, drawn alike at every value), for peaks that shift in proportion to the rate. Each
realisation's steps, final shrinkage, shrinkage at its peak and wall time are read from its run
file where that is here (``resolve_source``); where it is not, the row of the summary being
replaced (``--out``, same statistics file name, same lattice seed and peak) is kept, then the
statistics file's own record of its runs (written by ``analyze`` since 2026-12-21: no wall time,
``file`` null, ``"from": "statistics file"``), and lattice seeds with none of these are listed
under ``realisations_missing``. (Rows kept from a summary made before 2026-12-21 may give the
shrinkage at the peak one break off: it was then the break ``round(d N_B)``, now ``floor(d N_B)``
as the curves count it.)
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import h5py
import numpy as np

from shrinkwarp.analysis.compare import (
    common_realisations,
    compare_stats,
    realisation_peaks as peaks,
    realisation_seeds,
)
from shrinkwarp.analysis.stats import read_stats, resolve_source, strain_at_damage
from shrinkwarp.params import Params, saved_params


def _r(x, nd=4):
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


def _sem(x: np.ndarray):
    """The standard error of a mean (None for one value)."""
    return _r(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else None


# what the summary calls the list of files, and the two ends of a pair (the reference is the higher value)
_WORDS = {"rate": ("rates", "slow", "fast")}
_AXIS = {"rate": "shrinking rate s (strain per unit time)", "damping": "damping gamma",
         "adhesion": "adhesion D_s/<D_b>"}
# parameters that may differ between the files of one study
_BOOKKEEPING = {"samples", "first_sample", "device", "chunk_steps", "snapshot_damages", "on_divergence"}


def _words(param: str) -> tuple[str, str, str]:
    return _WORDS.get(param, ("values", "low", "high"))


def _params(stats: dict) -> dict:
    """The parameters a statistics file (as ``read_stats`` gives it) records, with those its runs
    predate filled in as they ran (``saved_params``)."""
    return saved_params(json.loads(stats["attrs"]["params_json"]))


def run_details(path: Path, peak_by_seed: dict) -> dict:
    """Steps, stop and shrinkage of the realisations of one run file that are in ``peak_by_seed``
    (lattice seed -> damage of its peak), with the shrinkage at that peak; by lattice seed."""
    out = {}
    with h5py.File(path, "r") as f:
        groups = [f["realisations"][name] for name in sorted(f["realisations"])]
        for g in groups:
            seed = int(g.attrs["lattice_seed"])
            if seed not in peak_by_seed:
                continue
            at_peak = strain_at_damage(g["breaks/strain"][()], int(g.attrs["num_beams"]), peak_by_seed[seed])
            row = {"file": path.name, "lattice_seed": seed, "final_step": int(g.attrs["final_step"]),
                   "final_damage": _r(g.attrs["final_damage"]),
                   "final_strain": _r(g.attrs.get("final_strain", float("nan"))),
                   "stop_reason": str(g.attrs["stop_reason"]), "strain_at_peak": _r(at_peak)}
            # the file's wall time is a realisation's only where the file holds one
            row["wall_time_s" if len(groups) == 1 else "file_wall_time_s"] = _r(f.attrs.get("wall_time", float("nan")), 1)
            out[seed] = row
    return out


def summarise(path: Path, previous: dict, param: str = "rate") -> dict:
    stats = read_stats(path)
    value = _params(stats).get(param)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SystemExit(f"{path}: its parameters record no number for {param} ({value!r})")
    p = peaks(stats)
    crit = stats["critical"]
    entry = {param: value, "stats": path.name, "K": len(p), "d_c": _r(crit["d_c"]),
             "d_c_err": _r(crit["d_c_err"]), "peaks_per_realisation": [_r(x, 3) for x in p],
             "peaks_mean": _r(p.mean(), 3), "peaks_sem": _sem(p)}
    seeds = realisation_seeds(stats)
    if seeds is None:
        return entry
    seeds = [int(x) for x in seeds]
    entry["lattice_seeds"] = seeds
    peak_by_seed = {seed: float(p[k]) for k, seed in enumerate(seeds)}
    attrs = stats["attrs"]
    names = json.loads(attrs["sources_json"]) if "sources_json" in attrs else [attrs.get("source", "")]
    details = {}
    for name in filter(None, names):  # from the run files that are here
        src = resolve_source(path, name, attrs)
        if src.is_file():
            try:
                details.update(run_details(src, peak_by_seed))
            except (OSError, KeyError) as exc:
                print(f"rate_study: {src}: not read ({exc})", file=sys.stderr)
    # the rest from the summary being replaced, row by row, where its row had the same peak
    old = previous.get(path.name, {})
    for k, row in enumerate(old.get("realisations", [])):
        seed = row.get("lattice_seed")
        old_peaks = old.get("peaks_per_realisation", [])
        if seed in peak_by_seed and seed not in details and k < len(old_peaks) \
                and old_peaks[k] == _r(peak_by_seed[seed], 3):
            details[seed] = row
    # the rest from the statistics file's own record of its runs (files written since 2026-12-21)
    per = stats["per_realisation"]
    if "final_step" in per:
        top = np.argmax(per["m_av"], axis=1)
        for k, seed in enumerate(seeds):
            if seed in details:
                continue
            row = {"file": None, "lattice_seed": seed, "final_step": int(per["final_step"][k])}
            for key in ("final_damage", "final_strain"):  # the keys of a run file's row, None where absent
                row[key] = _r(per[key][k]) if key in per else None
            row["stop_reason"] = str(per["stop_reason"][k]) if "stop_reason" in per else None
            row["strain_at_peak"] = _r(per["strain"][k, top[k]]) if "strain" in per else None
            row["from"] = "statistics file"
            details[seed] = row
    missing = [seed for seed in seeds if seed not in details]
    if len(missing) < len(seeds):
        entry["realisations"] = [details[seed] for seed in seeds if seed in details]  # the statistics' row order
    if missing:
        entry["realisations_missing"] = missing
        print(f"rate_study: {path.name}: no run details for lattice seeds {missing}", file=sys.stderr)
    return entry


def pair(slow: Path, fast: Path, param: str = "rate") -> dict:
    """``slow`` (the lower value of ``param``) against ``fast`` (the higher one, the reference)."""
    _, lo, hi = _words(param)
    a, b = read_stats(fast), read_stats(slow)
    out = {lo: _params(b)[param], hi: _params(a)[param]}
    rows = common_realisations(a, b)
    if rows is None:
        return {**out, "error": f"{slow.name} and {fast.name} cannot be paired (no lattice seeds in common, "
                "or other radius, seed or disorder)"}
    diff = peaks(b)[rows[1]] - peaks(a)[rows[0]]
    try:
        cmp = compare_stats(fast, slow)
    except ValueError as exc:
        return {**out, "error": str(exc)}
    keep = {"paired": cmp["paired"], "realisations": list(cmp["realisations"])}
    for name in ("m_av", "m_max"):
        keep[name] = {k: _r(cmp[name][k]) for k in ("p_value", "within_2", "median_z")}
    keep["d_c"] = {k: _r(v) for k, v in cmp["d_c"].items()}
    return {**out, "rows": len(diff),
            f"peak_difference_{lo}_minus_{hi}": [_r(x, 3) for x in diff], "mean": _r(diff.mean(), 3),
            "sem": _sem(diff),
            f"compare_stats(reference={hi}, other={lo})": keep}


def linear_limit(paths: list[Path], param: str = "rate", resamples: int = 4000, seed: int = 0) -> dict:
    """The mean peaks of ``paths`` (one file per value of ``param``) against the value: a line."""
    stats = [read_stats(p) for p in paths]
    x = np.array([float(_params(s)[param]) for s in stats])
    seeds = [realisation_seeds(s) for s in stats]
    if any(s is None for s in seeds):
        raise SystemExit("rate_study: --limit: a file records no lattice seeds, the peaks cannot be paired")
    rows = [{int(v): k for k, v in enumerate(t)} for t in seeds]  # lattice seed -> row, per file
    common = [v for v in rows[0] if all(v in r for r in rows[1:])]
    if len(common) < 2:
        raise SystemExit("rate_study: --limit: fewer than two lattices in common")
    table = np.array([peaks(s)[[r[v] for v in common]] for s, r in zip(stats, rows)])
    fit = np.polyfit(x, table.mean(axis=1), 1)
    rng = np.random.default_rng(seed)
    boot = np.array([np.polyfit(x, table[:, rng.integers(0, len(common), len(common))].mean(axis=1), 1)
                     for _ in range(resamples)])
    resid = table.mean(axis=1) - np.polyval(fit, x)
    return {param + "s" if param != "rate" else "rates": [float(v) for v in x], "lattices": len(common),
            "mean_peaks": [_r(v) for v in table.mean(axis=1)], "intercept": _r(fit[1]),
            "intercept_err": _r(boot[:, 1].std(ddof=1)), "slope": _r(fit[0], 1),
            "slope_err": _r(boot[:, 0].std(ddof=1), 1),
            "largest_residual": _r(float(np.abs(resid).max())), "resamples": resamples}


def plot(summary: dict, rest: dict | None, path: Path, title: str, param: str = "rate"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = summary[_words(param)[0]]
    full = max(e["K"] for e in rates)
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=100)
    by_seed: dict[int, list] = {}  # one grey line per lattice (per row where no seeds are recorded)
    for e in rates:
        for k, pk in enumerate(e["peaks_per_realisation"]):
            by_seed.setdefault(e["lattice_seeds"][k] if "lattice_seeds" in e else k, []).append((e[param], pk))
    for pts in by_seed.values():
        x, y = zip(*sorted(pts))
        ax.plot(x, y, ".-", color="0.7", lw=0.9, ms=4, zorder=1)
    fulls = [e for e in rates if e["K"] == full]
    ax.errorbar([e[param] for e in fulls], [e["peaks_mean"] for e in fulls], [e["peaks_sem"] for e in fulls],
                fmt="o-", color="C3", capsize=3, zorder=3, label=f"mean of the {full} realisations' peaks (+- s.e.)")
    partial = [e for e in rates if e["K"] < full]
    if partial:
        ax.errorbar([e[param] for e in partial], [e["peaks_mean"] for e in partial],
                    [e["peaks_sem"] or 0 for e in partial], fmt="o", mfc="none", color="C3", capsize=3, zorder=3,
                    label="mean of the peaks where fewer ran")
    note = "; at " + ", ".join(f"{e[param]:g}: K = {e['K']}" + (", no bar" if e["K"] <= 2 else "")
                               for e in partial) if partial else ""
    for e in rates:
        err = e["d_c_err"] if e["K"] > 2 else None  # a bootstrap over two realisations takes two values
        ax.errorbar(e[param] * 1.06, e["d_c"], err, fmt="s", mfc="none", color="C0", capsize=3, zorder=2,
                    label=f"pooled d_c (bootstrap{note})" if e is rates[0] else None)
    if rest is not None:
        ax.errorbar(rest[param] * 0.9, rest["d_c"], rest["d_c_err"], fmt="D", mfc="none", color="0.3", capsize=3,
                    label=rest["label"])
    if all(e[param] > 0 for e in rates):
        ax.set_xscale("log")
    ax.set_xticks([e[param] for e in rates], [f"{e[param]:g}" for e in rates],
                  rotation=45 if len(rates) > 5 else 0)  # neighbours a fifth of a decade apart overlap flat
    ax.minorticks_off()
    ax.set_xlabel(_AXIS.get(param, param))
    ax.set_ylabel(r"$d_c$ (peak of $\langle M_{av}\rangle$)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# parameters the description names by themselves
_NAMED = {"radius", "adhesion", "contact_outlines", "seed", "delta"}


def _describe(path: Path, param: str = "rate", differing=()) -> dict:
    params = _params(read_stats(path))
    device = params.get("device", "?")
    # the rest of what sets these runs apart from the defaults (in the first file; those that differ
    # between the files are named apart)
    other = {k: saved for k, (saved, _) in Params().differences(params).items()
             if k not in _NAMED | _BOOKKEEPING | {param} | set(differing)}
    return {"R": params.get("radius"), "a": params.get("adhesion"), "outlines": params["contact_outlines"],
            "device": "CPU" if device == "cpu" else device, "seed": params.get("seed"), "delta": params.get("delta"),
            "other": ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in other.items())}


def _index_of(rates: list, param: str, text: str, spec: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise SystemExit(f"rate_study: --pair {spec}: {text!r} is not a number") from None
    for i, e in enumerate(rates):
        if math.isclose(e[param], value, rel_tol=1e-9):
            return i
    known = ", ".join(f"{e[param]:g}" for e in rates)
    raise SystemExit(f"rate_study: --pair {spec}: no statistics file at {param} {value:g} ({known})")


def _shown(canonical: str) -> str:
    """A value of ``_differing`` as text: 30 for 30.0, rest for "rest"."""
    v = json.loads(canonical)
    return f"{v:g}" if isinstance(v, float) else str(v)


def _differing(paths: list[Path], param: str) -> dict:
    """Parameters other than ``param`` (and bookkeeping) that are not the same in every file."""
    def canonical(v):  # 30 and 30.0 are one radius
        return json.dumps(float(v) if isinstance(v, int) and not isinstance(v, bool) else v)

    params = [_params(read_stats(p)) for p in paths]
    seen = {k: sorted({canonical(p.get(k)) for p in params}) for k in set().union(*params) - _BOOKKEEPING - {param}}
    return {k: v for k, v in sorted(seen.items()) if len(v) > 1}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stats", type=Path, nargs="+", help="statistics files, one per rate (per value of --param)")
    ap.add_argument("--param", default="rate", help="the parameter that differs between the files (default: rate)")
    ap.add_argument("--rest", type=Path, default=None, help="a reference statistics file drawn as one point")
    ap.add_argument("--rest-label", default=None, help="its legend (default: its outlines, K and rate)")
    ap.add_argument("--out", type=Path, required=True, help="the JSON summary")
    ap.add_argument("--plot", type=Path, default=None, help="the figure (PNG)")
    ap.add_argument("--title", default=None, help="the figure's title (default: R, adhesion, outlines where one value, device)")
    ap.add_argument("--what", default=None, help="the summary's description (default: from the parameters)")
    ap.add_argument("--pair", action="append", default=[], metavar="SLOW:FAST",
                    help="compare these two rates (values) as well (repeatable), e.g. 1e-5:4e-5")
    ap.add_argument("--limit", type=int, default=None, metavar="N",
                    help="a line through the mean peaks of the N lowest values (its intercept: the limit at 0)")
    args = ap.parse_args(argv)
    names = [p.name for p in args.stats]
    if len(set(names)) < len(names):
        raise SystemExit("rate_study: statistics files of the same name (the summary names them by file name)")
    param = args.param
    listed, lo, hi = _words(param)
    previous = {}
    if args.out.is_file():
        previous = {e["stats"]: e for e in json.loads(args.out.read_text()).get(listed, [])}
    entries = sorted(((summarise(p, previous, param), p) for p in args.stats), key=lambda ep: ep[0][param])
    for (e1, p1), (e2, p2) in itertools.pairwise(entries):
        if e1[param] == e2[param]:
            raise SystemExit(f"rate_study: {p1} and {p2} are both at {param} {e1[param]:g}: one statistics file "
                             f"per {param}")
    differing = _differing(args.stats, param)
    for key, values in differing.items():
        print(f"rate_study: warning: {key} differs between the files: {', '.join(map(_shown, values))}", file=sys.stderr)
    rates = [e for e, _ in entries]
    pairs = [(i, i + 1) for i in range(len(entries) - 1)]
    full = [i for i, e in enumerate(rates) if e["K"] == max(x["K"] for x in rates)]
    if len(full) >= 2 and (full[0], full[-1]) not in pairs:
        pairs.append((full[0], full[-1]))
    for spec in args.pair:
        slow, sep, fast = spec.partition(":")
        if not sep:
            raise SystemExit(f"rate_study: --pair {spec}: give two rates as SLOW:FAST")
        i, j = _index_of(rates, param, slow, spec), _index_of(rates, param, fast, spec)
        if rates[i][param] >= rates[j][param]:
            raise SystemExit(f"rate_study: --pair {spec}: the lower value comes first (SLOW:FAST)")
        if (i, j) not in pairs:
            pairs.append((i, j))
    d = _describe(args.stats[0], param, differing)
    but = f"the defaults but the {param}" + (f", and {d['other']}" if d["other"] else "")
    if differing:
        but += " (" + "; ".join(f"{k} {', '.join(map(_shown, v))} in different files"
                                for k, v in differing.items()) + ")"
    # the parameters named by themselves, but those that are not one value in every file
    varies = set(differing) | {param}
    head = {"adhesion": f"D_s/<D_b> = {d['a']:g}", "radius": f"R = {d['R']:g}", "seed": f"seed {d['seed']}",
            "delta": f"delta {d['delta']:g}", "contact_outlines": f"{d['outlines']} outlines"}
    head = {k: v for k, v in head.items() if k not in varies}
    what = args.what or ("".join(f"{v}, " for v in head.values()) + f"{but}; peak of <M_av> per realisation "
                         "(in each statistics file's row order, lattice_seeds) and the pooled d_c with its bootstrap "
                         "error")
    summary = {"what": what, listed: rates, "pairs": [pair(entries[i][1], entries[j][1], param) for i, j in pairs]}
    if args.limit is not None:
        if not 2 <= args.limit <= len(entries):
            raise SystemExit(f"rate_study: --limit {args.limit}: give 2 to {len(entries)} (the files' values)")
        summary["linear_limit"] = linear_limit([p for _, p in entries[:args.limit]], param)
    args.out.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"wrote {args.out}")
    for entry in summary["pairs"]:
        if "error" in entry:
            print(f"rate_study: pair {entry[lo]:g} / {entry[hi]:g}: {entry['error']}", file=sys.stderr)
    if args.plot:
        rest = None
        if args.rest:
            r = read_stats(args.rest)
            rp = _params(r)
            label = args.rest_label or (f"{rp['contact_outlines']} outlines, K = {r['attrs']['samples']}, "
                                        f"{param} {rp[param]:g}")
            rest = {param: rp[param], "d_c": r["critical"]["d_c"], "d_c_err": r["critical"]["d_c_err"], "label": label}
        shown = ", ".join(head[k] for k in ("radius", "adhesion", "contact_outlines") if k in head)
        title = args.title or f"{shown} ({d['device']}); grey: one lattice"
        plot(summary, rest, args.plot, title, param)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
