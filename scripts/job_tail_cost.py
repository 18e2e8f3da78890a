"""What a job's tail costs: a batch runs until its slowest realisation stops.

    python scripts/job_tail_cost.py RUN_OR_LEAN_FILES... [--threshold 1.5]

Each realisation takes its own number of steps (dt = c_dt / omega_max of its lattice, so the
lattices with the smallest dt take the most), and a job's launches go on until the last of its
realisations stops, its finished ones no longer counted in cell-steps. For every grid point (the
run files whose parameters differ only in ``first_sample`` and ``samples``) this prints

- the jobs' summed "most steps" (each job's slowest realisation), and what that sum would be if the
  point's realisations were put into jobs of the same sizes by their dt (the smallest together),
  and the correlation of each realisation's steps with 1 / dt;
- with three jobs or more, a least-squares fit of each job's ``solve_time`` to
  ``a * most_steps + b * cell_steps``: ``a`` the cost of a step that does not scale with the
  realisations still running (launches, the finished realisations' threads), ``b`` the cost of a
  cell-step, and the solve time the dt-sorted jobs would save by ``a``.

A job resumed from a checkpoint records the solve time of its last call only: a job whose
cell-steps per second of solve exceed ``--threshold`` times its point's median is reported as
such and left out of the fit (a point of one or two jobs has no such comparison: its resumed jobs
go unflagged). Jobs of one point that ran on different cards are taken as different points. The
dt-sorted jobs keep the jobs' sizes, filled in the order of the files' names: the best split for
jobs of equal size, a heuristic otherwise. Run files and their lean files (``shrinkwarp lean``)
both serve.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

import numpy as np

from shrinkwarp.io import attr_text, open_run


def read_job(path: Path) -> dict:
    with open_run(path) as f:  # a complete run file (or lean file), else RunFileError (a ValueError)
        params = json.loads(attr_text(f.attrs.get("params_json", "{}")))
        names = sorted(f["realisations"]) if "realisations" in f else []
        if not names:
            raise ValueError(f"{path}: no realisations")
        steps, dt, cells = [], [], []
        for name in names:
            a = f["realisations"][name].attrs
            try:
                steps.append(int(a["final_step"]) - int(a["start_step"]))
                dt.append(float(a["dt"]))
                cells.append(int(a["num_cells"]))
            except KeyError as err:
                raise ValueError(f"{path}: realisation {name} lacks {err}") from None
        device = attr_text(f.attrs.get("device_name", "?"))
        same = {k: v for k, v in params.items() if k not in ("first_sample", "samples")}
        return {
            "path": path,
            "point": json.dumps({**same, "device_name": device}, sort_keys=True),
            "order": (float(params.get("radius", 0)), float(params.get("adhesion", 0)), json.dumps(same, sort_keys=True)),
            "label": f"R = {params.get('radius')}, adhesion {params.get('adhesion')}, c_dt {params.get('c_dt')}",
            "device": device,
            "solve_time": float(f.attrs.get("solve_time", np.nan)),
            "steps": np.array(steps), "dt": np.array(dt), "cells": np.array(cells),
        }


def point_report(jobs: list[dict], threshold: float) -> list[str]:
    jobs = sorted(jobs, key=lambda j: str(j["path"]))
    steps = np.concatenate([j["steps"] for j in jobs])
    dt = np.concatenate([j["dt"] for j in jobs])
    most = np.array([j["steps"].max() for j in jobs], float)
    cell_steps = np.array([(j["steps"] * j["cells"]).sum() for j in jobs], float)
    order = np.argsort(dt, kind="stable")
    sorted_most, start = [], 0
    for j in jobs:
        n = len(j["steps"])
        sorted_most.append(steps[order[start:start + n]].max())
        start += n
    sorted_most = float(np.sum(sorted_most))
    corr = np.corrcoef(steps, 1.0 / dt)[0, 1] if len(steps) > 1 and np.ptp(dt) > 0 else float("nan")
    devices = ", ".join(sorted({j["device"] for j in jobs}))
    lines = [f"{jobs[0]['label']} ({devices}): {len(jobs)} job(s), {len(steps)} realisations; "
             f"summed most steps {most.sum() / 1e6:.2f} million, by dt {sorted_most / 1e6:.2f} million "
             f"({100 * (1 - sorted_most / most.sum()):.0f} % fewer); corr(steps, 1/dt) {corr:.2f}"]
    rate = cell_steps / np.array([j["solve_time"] for j in jobs])
    with np.errstate(invalid="ignore"):
        resumed = rate > threshold * np.nanmedian(rate) if np.isfinite(rate).any() else np.zeros(len(jobs), bool)
    for j, r, flag in zip(jobs, rate, resumed):
        lines.append(f"  {j['path'].name}: most steps {j['steps'].max() / 1e6:.2f} million, "
                     f"{(j['steps'] * j['cells']).sum():.3g} cell-steps, solve {j['solve_time']:.1f} s "
                     f"({r:.3g}/s){'  resumed? left out of the fit' if flag else ''}")
    keep = ~resumed & np.isfinite(rate)
    if keep.sum() >= 3:
        solve = np.array([j["solve_time"] for j in jobs])[keep]
        (a, b), *_ = np.linalg.lstsq(np.c_[most[keep], cell_steps[keep]], solve, rcond=None)
        if a > 0 and b > 0:
            saved = a * (most.sum() - sorted_most)
            total = a * most.sum() + b * cell_steps.sum()
            lines.append(f"  fit over {keep.sum()} jobs: a = {a * 1e6:.0f} us per step, b = {b * 1e12:.0f} ps per "
                         f"cell-step (1/b = {1 / b:.3g} cell-steps/s); by dt the point would save {saved:.0f} s "
                         f"of a fitted {total:.0f} s of solve ({100 * saved / total:.0f} %)")
        else:
            lines.append(f"  fit over {keep.sum()} jobs: a = {a * 1e6:.0f} us per step, b = {b * 1e12:.0f} ps per "
                         "cell-step: not physical (a cost below zero), no saving estimated")
    else:
        lines.append("  no fit (fewer than three jobs with a solve time of the whole run)")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+", type=Path, help="run files or lean files of finished jobs")
    ap.add_argument("--threshold", type=float, default=1.5,
                    help="a job faster than this times its point's median is taken as resumed (default 1.5)")
    args = ap.parse_args(argv)
    if not args.threshold > 1:
        ap.error(f"--threshold must be above 1, got {args.threshold}")
    points = collections.defaultdict(list)
    for path in args.files:
        try:
            job = read_job(path)
        except (OSError, ValueError, KeyError) as err:
            print(f"job_tail_cost: {err}", file=sys.stderr)
            return 2
        points[job["point"]].append(job)
    for jobs in sorted(points.values(), key=lambda js: (js[0]["order"], js[0]["device"])):
        print("\n".join(point_report(jobs, args.threshold)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
