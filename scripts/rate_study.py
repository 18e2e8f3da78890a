"""The shrinking rate on the same lattices, realisation by realisation (issue 6, item 2).

Statistics files of one parameter set at several rates (one file per rate, its realisations
identified by lattice seed) -> a JSON summary and a figure of the peaks of <M_av> against the rate:

    python scripts/rate_study.py a_rate5e-06_stats.h5 a_rate1e-05_stats.h5 a_rate2e-05_stats.h5 \\
        --rest ../validation_R30_K20/a0p08_rate1e-05_stats.h5 --out rate_summary.json --plot rate_peaks.png

Per rate: the pooled d_c with its bootstrap error, each realisation's peak of <M_av> on the damage
grid, their mean and standard error. Per pair of neighbouring rates (and the slowest and fastest
rates with as many realisations as the most): the paired differences of the peaks on their common
lattices and ``compare_stats`` (reference: the faster rate). Where a statistics file's run files are
present (a relative source is taken from the statistics file's folder) each run's steps, final
shrinkage, shrinkage at its peak and wall time are read from them; where they are not, those of the
summary being replaced (``--out``, if it exists and lists the same file) are kept.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import h5py
import numpy as np

from shrinkwarp.analysis.compare import common_realisations, compare_stats
from shrinkwarp.analysis.stats import read_stats, resolve_source


def _r(x, nd=4):
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


def _rate(stats: dict) -> float:
    return json.loads(stats["attrs"]["params_json"])["rate"]


def peaks(stats: dict) -> np.ndarray:
    """Each realisation's damage of its largest <M_av> on the grid."""
    return stats["curves"]["damage"][np.argmax(stats["per_realisation"]["m_av"], axis=1)]


def run_details(path: Path, peak: float) -> list[dict]:
    """Steps, stop and shrinkage of every realisation of one run file; shrinkage at ``peak``."""
    out = []
    with h5py.File(path, "r") as f:
        for name in sorted(f["realisations"]):
            g = f["realisations"][name]
            strains = g["breaks/strain"][()]
            n = round(peak * int(g.attrs["num_beams"]))
            out.append({
                "file": path.name, "lattice_seed": int(g.attrs["lattice_seed"]),
                "final_step": int(g.attrs["final_step"]), "final_damage": _r(g.attrs["final_damage"]),
                "final_strain": _r(g.attrs.get("final_strain", float("nan"))), "stop_reason": str(g.attrs["stop_reason"]),
                "strain_at_peak": _r(strains[min(max(n, 1), len(strains)) - 1]) if len(strains) else None,
                "wall_time_s": _r(f.attrs.get("wall_time", float("nan")), 1),
            })
    return out


def summarise(path: Path, previous: dict) -> dict:
    stats = read_stats(path)
    params = json.loads(stats["attrs"]["params_json"])
    p = peaks(stats)
    crit = stats["critical"]
    entry = {"rate": params["rate"], "stats": path.name, "K": len(p), "d_c": _r(crit["d_c"]),
             "d_c_err": _r(crit["d_c_err"]), "peaks_per_realisation": [_r(x, 3) for x in p],
             "peaks_mean": _r(p.mean(), 3), "peaks_sem": _r(p.std(ddof=1) / np.sqrt(len(p))) if len(p) > 1 else None}
    seeds = [int(s) for s in stats["per_realisation"].get("lattice_seed", [])]
    if seeds:
        entry["lattice_seeds"] = seeds
    sources = [resolve_source(path, s) for s in json.loads(stats["attrs"]["sources_json"])]
    if seeds and sources and all(s.is_file() for s in sources):
        details = {}
        for s in sources:
            for row in run_details(s, 0.0):
                details[row["lattice_seed"]] = (s, row)
        entry["realisations"] = []
        for k, seed in enumerate(seeds):  # the statistics' row order, with the shrinkage at each row's peak
            src, _ = details[seed]
            row = next(r for r in run_details(src, float(p[k])) if r["lattice_seed"] == seed)
            entry["realisations"].append(row)
    elif previous.get(path.name, {}).get("realisations"):
        entry["realisations"] = previous[path.name]["realisations"]
    return entry


def pair(slow: Path, fast: Path) -> dict:
    a, b = read_stats(fast), read_stats(slow)
    rows = common_realisations(a, b)
    if rows is None:
        raise SystemExit(f"{slow.name} and {fast.name} share no recorded lattice seeds: nothing to pair")
    diff = peaks(b)[rows[1]] - peaks(a)[rows[0]]
    cmp = compare_stats(fast, slow)
    keep = {"paired": cmp["paired"], "realisations": list(cmp["realisations"])}
    for name in ("m_av", "m_max"):
        keep[name] = {k: _r(cmp[name][k]) for k in ("p_value", "within_2", "median_z")}
    keep["d_c"] = {k: _r(v) for k, v in cmp["d_c"].items()}
    return {"slow": _rate(b), "fast": _rate(a), "rows": len(diff),
            "peak_difference_slow_minus_fast": [_r(x, 3) for x in diff], "mean": _r(diff.mean(), 3),
            "sem": _r(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else None,
            "compare_stats(reference=fast, other=slow)": keep}


def plot(summary: dict, rest: dict | None, path: Path, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = summary["rates"]
    full = max(e["K"] for e in rates)
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=100)
    by_seed: dict[int, list] = {}  # one grey line per lattice (per row where no seeds are recorded)
    for e in rates:
        for k, pk in enumerate(e["peaks_per_realisation"]):
            by_seed.setdefault(e["lattice_seeds"][k] if "lattice_seeds" in e else k, []).append((e["rate"], pk))
    for pts in by_seed.values():
        x, y = zip(*sorted(pts))
        ax.plot(x, y, ".-", color="0.7", lw=0.9, ms=4, zorder=1)
    fulls = [e for e in rates if e["K"] == full]
    ax.errorbar([e["rate"] for e in fulls], [e["peaks_mean"] for e in fulls], [e["peaks_sem"] for e in fulls],
                fmt="o-", color="C3", capsize=3, zorder=3, label=f"mean of the {full} realisations' peaks (+- s.e.)")
    partial = [e for e in rates if e["K"] < full]
    note = "; at " + ", ".join(f"{e['rate']:g}: K = {e['K']}" for e in partial) if partial else ""
    for e in rates:
        err = e["d_c_err"] if e["K"] > 2 else None  # a bootstrap over two realisations takes two values
        ax.errorbar(e["rate"] * 1.06, e["d_c"], err, fmt="s", mfc="none", color="C0", capsize=3, zorder=2,
                    label=f"pooled d_c (bootstrap{note})" if e is rates[0] else None)
    if rest is not None:
        ax.errorbar(rest["rate"] * 0.9, rest["d_c"], rest["d_c_err"], fmt="D", mfc="none", color="0.3", capsize=3,
                    label=rest["label"])
    ax.set_xscale("log")
    ax.set_xticks([e["rate"] for e in rates], [f"{e['rate']:g}" for e in rates])
    ax.minorticks_off()
    ax.set_xlabel("shrinking rate s (strain per unit time)")
    ax.set_ylabel(r"$d_c$ (peak of $\langle M_{av}\rangle$)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stats", type=Path, nargs="+", help="statistics files, one per rate")
    ap.add_argument("--rest", type=Path, default=None, help="a reference statistics file drawn as one point")
    ap.add_argument("--rest-label", default="rest outlines, K = 20, rate 1e-5 (H200)")
    ap.add_argument("--out", type=Path, required=True, help="the JSON summary")
    ap.add_argument("--plot", type=Path, default=None, help="the figure (PNG)")
    ap.add_argument("--title", default="R = 30, D_s/<D_b> = 0.08, shrunk outlines (CPU); grey: one lattice")
    ap.add_argument("--what", default="D_s/<D_b> = 0.08, R = 30, seed 0, delta 1, shrunk outlines, the defaults but "
                    "the rate; peak of <M_av> per realisation (rows: realisations 0..K-1 in order) and the pooled "
                    "d_c with its bootstrap error")
    args = ap.parse_args(argv)
    previous = {}
    if args.out.is_file():
        previous = {e["stats"]: e for e in json.loads(args.out.read_text()).get("rates", [])}
    rates = sorted((summarise(p, previous) for p in args.stats), key=lambda e: e["rate"])
    by_rate = {e["rate"]: p for p in args.stats for e in rates if e["stats"] == p.name}
    order = [e["rate"] for e in rates]
    pairs = [(order[i], order[i + 1]) for i in range(len(order) - 1)]
    full = [e["rate"] for e in rates if e["K"] == max(x["K"] for x in rates)]
    if len(full) > 2 and (full[0], full[-1]) not in pairs:
        pairs.append((full[0], full[-1]))
    summary = {"what": args.what, "rates": rates, "pairs": [pair(by_rate[s], by_rate[f]) for s, f in pairs]}
    args.out.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"wrote {args.out}")
    if args.plot:
        rest = None
        if args.rest:
            r = read_stats(args.rest)
            rest = {"rate": json.loads(r["attrs"]["params_json"])["rate"], "d_c": r["critical"]["d_c"],
                    "d_c_err": r["critical"]["d_c_err"], "label": args.rest_label}
        plot(summary, rest, args.plot, args.title)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
