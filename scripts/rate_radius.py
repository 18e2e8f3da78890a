"""The shrinking rate at several radii: is d_c a function of s R alone? (issue 6, items 2 and 4)

Statistics files of one parameter set at several rates and radii -> a JSON summary and a figure of
the mean peak of <M_av> (and the pooled d_c) against the rate s and against s R:

    python scripts/rate_radius.py ../validation_R60_K20_shrunk/a0p08_rate*_stats.h5 \\
        ../outlines_R30_K8_a0p08/a0p08_rate*_shrunk_stats.h5 --out rate_radius.json --plot rate_radius.png

s R is the shrinkage the layer takes while a sound wave crosses it, up to the wave speed (the same
at every radius: it depends on the beams' constants alone); if the loading is too fast for the
layer to follow, runs of the same s R break alike. Per file: radius, rate, s R, K, the mean and
standard error of the realisations' peaks (each realisation's damage of its largest <M_av> on the
grid) and the pooled d_c with its bootstrap error. Per pair of files of different radius at the
same s R (relative difference below 1e-6), per pair at the same s, and per pair at the same s R^2
(the variable of a relaxation by diffusion, for comparison): the difference of the mean peaks
(larger radius minus smaller) with its error, sqrt(sem_1^2 + sem_2^2) (different lattices, so
unpaired), and the same for the pooled d_c; and per list a tally of the peaks' z (number of
pairs, mean z, sum of z^2, how many within 2). Parameters other than the rate, the radius and the
bookkeeping that differ between the files are named on stderr and in the summary.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np

from shrinkwarp.analysis.compare import realisation_peaks
from shrinkwarp.analysis.stats import read_stats
from shrinkwarp.params import saved_params

# parameters that may differ between the files besides the two studied
_FREE = {"rate", "radius", "samples", "first_sample", "device", "chunk_steps", "snapshot_damages", "on_divergence",
         "seed", "d_max", "eps_max"}


def _r(x, nd=6):
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


def entry(path: Path) -> tuple[dict, dict]:
    stats = read_stats(path)
    params = saved_params(json.loads(stats["attrs"]["params_json"]))
    p = realisation_peaks(stats)
    crit = stats["critical"]
    sem = float(p.std(ddof=1) / np.sqrt(len(p))) if len(p) > 1 else float("nan")
    return {"stats": str(path), "radius": float(params["radius"]), "rate": float(params["rate"]),
            "rate_times_radius": float(params["rate"]) * float(params["radius"]), "K": int(len(p)),
            "peaks_mean": _r(p.mean()), "peaks_sem": _r(sem), "d_c": _r(crit["d_c"]),
            "d_c_err": _r(crit["d_c_err"])}, params


def difference(a: dict, b: dict) -> dict:
    """``b`` (the larger radius) minus ``a``, mean peaks and pooled d_c, each with its error and z."""
    out = {"radii": [a["radius"], b["radius"]], "rates": [a["rate"], b["rate"]],
           "rate_times_radius": [a["rate_times_radius"], b["rate_times_radius"]]}
    for key, err in (("peaks_mean", "peaks_sem"), ("d_c", "d_c_err")):
        if None in (a[key], b[key], a[err], b[err]):
            out[key] = None
            continue
        d, e = b[key] - a[key], math.hypot(a[err], b[err])
        out[key] = {"difference": _r(d), "error": _r(e), "z": _r(d / e, 2) if e > 0 else None}
    return out


def tally(rows: list[dict]) -> dict:
    """How a list of pairs sits: their number, the mean of the peaks' z, the sum of its squares and
    how many lie within 2 (the pairs share files, so they are not independent)."""
    z = [d["peaks_mean"]["z"] for d in rows if d["peaks_mean"] and d["peaks_mean"]["z"] is not None]
    return {"pairs": len(z), "mean_z": _r(float(np.mean(z)), 2) if z else None,
            "sum_z2": _r(float(np.sum(np.square(z))), 2), "within_2": int(sum(abs(v) <= 2 for v in z))}


def _close(x: float, y: float) -> bool:
    return math.isclose(x, y, rel_tol=1e-6)


def plot(entries: list[dict], path: Path, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), dpi=100, sharey=True)
    radii = sorted({e["radius"] for e in entries})
    for k, radius in enumerate(radii):
        rows = sorted((e for e in entries if e["radius"] == radius), key=lambda e: e["rate"])
        for ax, key in zip(axes, ("rate", "rate_times_radius")):
            x = np.array([e[key] for e in rows])
            ax.errorbar(x, [e["peaks_mean"] for e in rows], [e["peaks_sem"] or 0 for e in rows], fmt="o-",
                        color=f"C{k}", capsize=3, label=f"R = {radius:g}: mean of the peaks (K = "
                        + ", ".join(str(k) for k in sorted({e['K'] for e in rows})) + ")")
            ax.errorbar(x * 1.04, [e["d_c"] for e in rows], [e["d_c_err"] or 0 for e in rows], fmt="s", mfc="none",
                        color=f"C{k}", capsize=2, alpha=0.7, label=f"R = {radius:g}: pooled d_c")
    axes[0].set_xlabel("shrinking rate s")
    axes[1].set_xlabel("s R (proportional to the shrinkage per sound crossing)")
    axes[0].set_ylabel(r"$d_c$ (peak of $\langle M_{av}\rangle$)")
    for ax in axes:
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stats", type=Path, nargs="+", help="statistics files, one per rate and radius")
    ap.add_argument("--out", type=Path, required=True, help="the JSON summary")
    ap.add_argument("--plot", type=Path, default=None, help="the figure (PNG)")
    ap.add_argument("--title", default=None, help="the figure's title (default: the adhesion and outlines)")
    args = ap.parse_args(argv)
    read = [entry(p) for p in args.stats]
    entries = sorted((e for e, _ in read), key=lambda e: (e["radius"], e["rate"]))
    for a, b in itertools.pairwise(entries):
        if a["radius"] == b["radius"] and a["rate"] == b["rate"]:
            raise SystemExit(f"rate_radius: {a['stats']} and {b['stats']} are both at R = {a['radius']:g}, "
                             f"rate {a['rate']:g}: one statistics file per radius and rate")
    if len({e["radius"] for e in entries}) < 2:
        raise SystemExit("rate_radius: the files are all of one radius (rate_study.py compares rates at one)")
    differing = {}
    for key in sorted(set().union(*(p.keys() for _, p in read)) - _FREE):
        values = {json.dumps(p.get(key), sort_keys=True) for _, p in read}
        if len(values) > 1:
            differing[key] = sorted(values)
            print(f"rate_radius: warning: {key} differs between the files: {', '.join(sorted(values))}",
                  file=sys.stderr)
    pairs = [(a, b) for a, b in itertools.combinations(entries, 2) if a["radius"] != b["radius"]]
    summary = {
        "what": "peaks of <M_av> (mean over realisations, +- s.e.) and pooled d_c (+- bootstrap error) against "
                "the rate s and s R; differences: larger radius minus smaller, errors combined in quadrature",
        "differing_parameters": differing, "entries": entries,
        "same_rate_times_radius": [difference(a, b) for a, b in pairs
                                   if _close(a["rate_times_radius"], b["rate_times_radius"])],
        "same_rate": [difference(a, b) for a, b in pairs if _close(a["rate"], b["rate"])],
        # the other candidate: relaxation by diffusion, a time growing as R^2
        "same_rate_times_radius_squared": [difference(a, b) for a, b in pairs
                                           if _close(a["rate"] * a["radius"] ** 2, b["rate"] * b["radius"] ** 2)]}
    summary["tally"] = {key: tally(summary[key]) for key in ("same_rate_times_radius", "same_rate",
                                                              "same_rate_times_radius_squared")}
    args.out.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"wrote {args.out}")
    for key, name in (("same_rate_times_radius", "same s R"), ("same_rate", "same s"),
                      ("same_rate_times_radius_squared", "same s R^2")):
        t = summary["tally"][key]
        if t["pairs"]:
            print(f"{name}: {t['pairs']} pairs, mean z {t['mean_z']}, sum z^2 {t['sum_z2']}, {t['within_2']} within 2")
    for name, rows in (("same s R", summary["same_rate_times_radius"]), ("same s", summary["same_rate"])):
        for d in rows:
            pk = d["peaks_mean"]
            print(f"{name}: R = {d['radii'][0]:g} at {d['rates'][0]:g} / R = {d['radii'][1]:g} at {d['rates'][1]:g}: "
                  + (f"peaks {pk['difference']:+.4f} +- {pk['error']:.4f} (z {pk['z']})" if pk else "peaks: no error"))
    if args.plot:
        _, params = read[0]
        shown = [f"D_s/<D_b> = {params['adhesion']:g}", f"{params['contact_outlines']} outlines",
                 f"c_dt {params['c_dt']:g}", f"damping {params['damping']:g}"]
        keys = ["adhesion", "contact_outlines", "c_dt", "damping"]
        title = args.title or ", ".join(
            text if key not in differing else f"{key} " + ", ".join(differing[key]) for text, key in zip(shown, keys))
        plot(entries, args.plot, title)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
