"""Validation studies of issue 6: time step, loading rate, damping, loading protocol, d_c(adhesion),
contact, the quasi-static limit (event-driven, CPU: studies quasistatic and quasistatic-contact0),
and the dependence of d_c on the breaking thresholds and the disorder.

Each study is a list of cases, each case a set of parameters that differ from the package defaults,
compared with a reference case of the same realisations (same seed, lattices and adhesion). A case
is run, analysed on a damage grid of 0.002, and its statistics file written to OUT; the raw run
file goes to WORK and is deleted once analysed. A case whose statistics file exists in OUT is not
run again, so a study interrupted by a lost machine resumes where it stopped. Every case appends one
line to OUT/summary.jsonl (parameters, device, steps to the stop, throughput, d_c); ``--report``
writes OUT/report.md: each case against its reference (``shrinkwarp.analysis.compare``).

    python scripts/validate.py rate dt damping protocol --radius 60 --samples 40 --device cuda:0 \\
        --out docs/results/validation --budget 540
    python scripts/validate.py --report --out docs/results/validation
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

REFERENCE_RATE = 1e-5  # the slowest constant rate: the reference of the rate and protocol studies
# Weak adhesion needs about 4x the shrinkage of D_s/<D_b> = 0.08 to reach d = 0.4 with rest contact
# outlines (R = 15: strain 0.11 against 0.03) while its d_c is small; its cases stop at d = 0.3 to
# halve their cost. With shrunk outlines (the default) R = 15 reaches only d = 0.18-0.24 by the
# shrinkage limit eps_max = 0.3, which then bounds the cost (2.9x the rest case's steps there).
WEAK_ADHESION, WEAK_D_MAX = 2e-3, 0.3
# Strong adhesion reaches d = 0.4 at a third of that shrinkage, but its transition lies near bond
# percolation (d_c = 0.66 on this lattice): its cases go on to d = 0.8 (R = 10 and 15: strain 0.014).
STRONG_ADHESION, STRONG_D_MAX = 1.0, 0.8


def d_max_for(adhesion: float) -> dict:
    """The damage a case of this adhesion stops at, where it differs from --d-max."""
    if adhesion <= WEAK_ADHESION:
        return {"d_max": WEAK_D_MAX}
    if adhesion >= STRONG_ADHESION:
        return {"d_max": STRONG_D_MAX}
    return {}


@dataclass(frozen=True)
class Case:
    name: str
    overrides: dict = field(default_factory=dict)
    reference: str | None = None  # name of the case to compare with


def _adh(a: float) -> str:
    return f"{a:g}".replace(".", "p").replace("-", "m")


def studies(adhesions=(1e-3, 0.08, 5.0), d_max=None, damping=None, outlines=None,
            eps_max=None, c_dt=None) -> dict[str, list[Case]]:
    """Every study's cases; names encode the parameters so that studies share reference runs.

    ``d_max``: every case stops there; None: at 0.4, or where ``d_max_for`` says for its adhesion.
    ``damping``: the gamma of every case (None: the package default); the damping study varies it
    by a factor 2 either way. ``outlines``: the contact outlines of every case (None: the package
    default); the outlines study runs the other one beside them. ``eps_max``: the shrinkage limit
    of every case (None: the package default). ``c_dt``: the time-step factor of every case (None:
    the package default); the dt study runs the others of 0.05, 0.1, 0.2, 0.3 beside it. Names
    encode none of the four: results of another gamma, other outlines, another eps_max or another
    c_dt belong in another OUT (the stale check refuses to mix them).
    """
    from shrinkwarp.params import Params

    out: dict[str, list[Case]] = {}
    gamma = Params().damping if damping is None else damping
    own_c_dt = Params().c_dt if c_dt is None else c_dt
    own = Params().contact_outlines if outlines is None else outlines
    other = {"rest": "shrunk", "shrunk": "rest"}[own]

    def base(a, **more):
        fixed = {} if damping is None else {"damping": damping}
        if outlines is not None:
            fixed["contact_outlines"] = outlines
        if eps_max is not None:
            fixed["eps_max"] = eps_max
        if c_dt is not None:
            fixed["c_dt"] = c_dt
        return {"adhesion": a, **(d_max_for(a) if d_max is None else {"d_max": d_max}), **fixed, **more}

    def ref(a):
        return Case(f"a{_adh(a)}_rate1e-05", base(a, rate=REFERENCE_RATE))

    out["rate"] = []
    for a in adhesions:
        out["rate"].append(ref(a))
        for s in (5e-6, 2e-5, 4e-5, 8e-5):
            out["rate"].append(Case(f"a{_adh(a)}_rate{s:.0e}", base(a, rate=s), ref(a).name))
    # a quarter of the reference, against its neighbour 5e-6: does the halving converge there? (last:
    # the costliest cases, so that a --budget spends itself on the others first)
    out["rate"] += [Case(f"a{_adh(a)}_rate2p5e-06", base(a, rate=2.5e-6), f"a{_adh(a)}_rate5e-06") for a in adhesions]
    # d_c against adhesion (item 5), and at 0.08 and R = 120 the calibration point (item 4)
    out["adhesion"] = [ref(a) for a in adhesions]
    middle = ref(0.08)
    # the time step (item 1) at each adhesion: the other factors of 0.05, 0.1, 0.2, 0.3 (halving the
    # default 0.2 is 0.1); the cost of every run is proportional to 1 / c_dt, and undamped Gear-6 is
    # stable up to omega dt ~ 0.31
    out["dt"] = []
    for a in adhesions:
        out["dt"].append(ref(a))
        out["dt"] += [Case(f"{ref(a).name}_cdt{_adh(c)}", base(a, rate=REFERENCE_RATE, c_dt=c), ref(a).name)
                      for c in (0.05, 0.1, 0.2, 0.3) if c != own_c_dt]

    def damped_name(g):
        return middle.name if g == gamma else f"{middle.name}_damp{_adh(g)}"

    def damped(g, reference):
        """The middle case with gamma = g (the middle case itself at the studies' gamma)."""
        if g == gamma:
            return middle
        return Case(damped_name(g), base(0.08, rate=REFERENCE_RATE, damping=g), reference)

    out["damping"] = [middle] + [damped(g, middle.name) for g in (gamma / 2, gamma * 2)]
    # gamma from 0.05 to 3.2 in factors of 2 (the default among them), each case against its
    # neighbour towards the default: where the curves stop depending on gamma
    ladder = sorted({0.05 * 2**n for n in range(7)} | {gamma})
    centre = ladder.index(gamma)
    out["damping-ladder"] = [damped(g, damped_name(ladder[n + 1] if n < centre else ladder[n - 1]))
                             for n, g in enumerate(ladder)]
    out["protocol"] = [middle]
    for a in adhesions:
        r = ref(a)
        if r not in out["protocol"]:
            out["protocol"].append(r)
        for s in (4e-5, 1e-4):
            out["protocol"].append(
                Case(f"a{_adh(a)}_rate{s:.0e}_hold1000", base(a, rate=s, hold_steps=1000), r.name))
        out["protocol"].append(
            Case(f"a{_adh(a)}_rate1e-04_hold1000_preload0p9",
                 base(a, rate=1e-4, hold_steps=1000, preload=0.9), r.name))
        # the preload alone, at the reference rate: the elastic phase is skipped, nothing else changes
        out["protocol"].append(Case(f"a{_adh(a)}_rate1e-05_preload0p9", base(a, rate=REFERENCE_RATE, preload=0.9), r.name))
    # how d_c depends on the breaking thresholds and the disorder (issue 6 item 4), each varied
    # alone around the defaults, at D_s/<D_b> = 0.08 with the fast protocol (rate 1e-4, hold 1000)
    fast = dict(rate=1e-4, hold_steps=1000)
    centre = Case("a0p08_rate1e-04_hold1000", base(0.08, **fast))
    out["sensitivity"] = [centre] + [
        Case(f"a0p08_rate1e-04_hold1000_{name}{_adh(value)}", base(0.08, **fast, **{key: value}), centre.name)
        for name, key, values in (("epsth", "eps_th", (0.005, 0.02)), ("thetath", "theta_th", (0.025, 0.1)),
                                  ("delta", "delta", (0.3, 0.7, 1.0)))
        for value in values
    ]
    # the contact of broken faces switched off, against the reference rate with contact
    def no_contact(a):
        return Case(f"a{_adh(a)}_rate1e-05_contact0", base(a, rate=REFERENCE_RATE, contact_modulus=0.0), ref(a).name)

    out["contact"] = [c for a in adhesions for c in (ref(a), no_contact(a))]
    # the contact measured on the other outlines (Params.contact_outlines: the rest polygons, or
    # those of the shrunk material, scaled by 1 - eps_s), against the reference rate with these
    def other_outlines(a):
        return Case(f"a{_adh(a)}_rate1e-05_{other}", base(a, rate=REFERENCE_RATE, contact_outlines=other),
                    ref(a).name)

    out["outlines"] = [c for a in adhesions for c in (ref(a), other_outlines(a))]
    # the limit of vanishing rate (shrinkwarp.quasistatic, CPU), against constant rate 1e-5: with
    # the contact of broken faces (the model's), and without it against the dynamic run without it.
    # The quasi-static contact has rest outlines only: with shrunk ones its reference is the
    # outlines study's rest case
    def rest_ref(a):
        return ref(a).name if own == "rest" else other_outlines(a).name

    out["quasistatic"] = [Case(f"a{_adh(a)}_quasistatic", base(a, quasistatic=True, contact_outlines="rest"),
                               rest_ref(a)) for a in adhesions]
    out["quasistatic-contact0"] = [
        Case(f"a{_adh(a)}_quasistatic_contact0", base(a, quasistatic=True, contact_modulus=0.0), no_contact(a).name)
        for a in adhesions]
    return out


def _read_summary(out: Path) -> dict[str, dict]:
    path = out / "summary.jsonl"
    if not path.is_file():
        return {}
    rows = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            rows[row["case"]] = row
        except (json.JSONDecodeError, TypeError, KeyError):
            # a line cut short by a killed writer: its case counts as not done, and runs again
            print(f"warning: {path} line {number} is not a case's record (a writer killed while "
                  f"writing it?); ignored", file=sys.stderr)
    return rows


def case_params(case: Case, args):
    from shrinkwarp.params import Params

    overrides = {k: v for k, v in case.overrides.items() if k != "quasistatic"}
    return Params(**dict(radius=args.radius, samples=args.samples, seed=args.seed, device=args.device,
                         snapshot_damages=()), **overrides)


def stale_reason(case: Case, args, summary: dict, out: Path | None = None) -> str | None:
    """For a case done in OUT (its statistics file and its line of ``summary``): the parameters
    (other than the device and the chunk length) in which its line, or the statistics file
    itself (``out`` given), differs from what this invocation would run; None if none."""
    from shrinkwarp.params import describe_differences

    row = summary.get(case.name)
    if row is None:
        return "no line in summary.jsonl"
    params = case_params(case, args)
    quasistatic = case.overrides.get("quasistatic")
    # a dynamic case's line records the dynamic solver's version (lines written before it was: 1)
    differ = params.differences(row["params"], **({} if quasistatic else {"solver_version": row.get("solver_version")}))
    if quasistatic:  # what the quasi-static solver takes (no time step, rate or damping)
        from shrinkwarp.quasistatic import QUASISTATIC_PARAMS

        differ = {k: v for k, v in differ.items() if k in QUASISTATIC_PARAMS}
    if out is not None and not differ:
        import h5py

        try:
            with h5py.File(out / f"{case.name}_stats.h5", "r") as f:
                made = json.loads(f.attrs["params_json"])
        except (OSError, KeyError, ValueError):
            return "its statistics file is unreadable"
        differ = params.differences(made)
        if quasistatic:  # a quasi-static run file records only the parameters that solver takes
            from shrinkwarp.quasistatic import QUASISTATIC_PARAMS

            differ = {k: v for k, v in differ.items() if k in QUASISTATIC_PARAMS}
    if quasistatic:
        from shrinkwarp.quasistatic import SOLVER_VERSION

        if row.get("solver_version") != SOLVER_VERSION:
            differ["solver_version"] = (row.get("solver_version"), SOLVER_VERSION)
    return describe_differences(differ) or None


def folder_mismatch(summary: dict, outlines: str, damping: float, eps_max: float, c_dt: float) -> list[str]:
    """What the cases of a results folder (its ``summary``) ran with, where it is not this
    invocation's contact outlines, damping, shrinkage limit or time-step factor: the settings that
    every case of a folder shares (names do not encode them), apart from the cases that vary them
    (``*_rest``, ``*_shrunk`` and the quasi-static ones, of rest outlines; ``*_damp*``; ``*_cdt*``
    and the quasi-static ones, which take no time step; no case varies eps_max).
    A new case added to a folder of other settings would be compared with references it does not
    share them with."""
    from shrinkwarp.params import saved_params

    out = []
    for name, row in summary.items():
        params = saved_params(row.get("params", {}))
        if not (name.endswith(("_rest", "_shrunk")) or "_quasistatic" in name):
            if params.get("contact_outlines") != outlines:
                out.append(f"{name}: contact_outlines {params.get('contact_outlines')!r}")
        if "_damp" not in name and params.get("damping") != damping:
            out.append(f"{name}: damping {params.get('damping')!r}")
        if params.get("eps_max") != eps_max:
            out.append(f"{name}: eps_max {params.get('eps_max')!r}")
        if not ("_cdt" in name or "_quasistatic" in name) and params.get("c_dt") != c_dt:
            out.append(f"{name}: c_dt {params.get('c_dt')!r}")
    return out


def _finished_raw(raw: Path, params) -> bool:
    """Whether ``raw`` is a finished run file of ``params`` and of this dynamic solver."""
    from shrinkwarp.io import RunFileError, open_run

    try:
        with open_run(raw) as f:
            return not params.differences(json.loads(f.attrs["params_json"]),
                                          solver_version=f.attrs.get("solver_version"))
    except (RunFileError, KeyError, ValueError):
        return False


def _old_default_hint(args, reasons: list[str], there: str) -> str:
    """The flags that go on with a folder made under an earlier default (``reasons``: what
    folder_mismatch or stale_reason found; ``there``: the suffix stale_reason writes)."""
    hints = []
    if args.outlines is None and any(f"contact_outlines 'rest'{there}" in why for why in reasons):
        hints.append("--outlines rest (a folder from before shrunk outlines were the default)")
    if args.c_dt is None and any(re.search(rf"\bc_dt 0\.1{re.escape(there)}(?![\d.])", why) for why in reasons):
        hints.append("--c-dt 0.1 (a folder from before c_dt 0.2 was the default)")
    return "".join(f" or {h}" for h in hints)


def run_case(case: Case, args, out: Path, work: Path) -> dict:
    import numpy as np

    from shrinkwarp.io import append_line, open_run
    from shrinkwarp.params import DYNAMIC_SOLVER_VERSION
    from shrinkwarp.run import run_ensemble

    params = case_params(case, args)
    work.mkdir(parents=True, exist_ok=True)
    raw = work / f"{case.name}.h5"
    if case.overrides.get("quasistatic"):
        return _run_quasistatic_case(case, params, args, out, raw)
    resumed = (work / f"{case.name}.h5.ckpt").is_file()
    reused = not resumed and _finished_raw(raw, params)
    if not reused:  # a finished raw file of these parameters (its analysis failed, or was killed) is kept
        run_ensemble(params, raw, progress=not args.quiet, resume=resumed,
                     checkpoint_every=args.checkpoint_every or 0,
                     checkpoint_seconds=args.checkpoint_seconds if args.checkpoint_every is None else 0.0)
    with open_run(raw) as f:
        group = f["realisations"]
        # steps integrated: a preloaded realisation starts at the preload's loading step
        steps = np.array([group[k].attrs["final_step"] - group[k].attrs.get("start_step", 0) for k in group])
        final_damage = np.array([group[k].attrs["final_damage"] for k in group])
        final_strain = np.array([group[k].attrs["final_strain"] for k in group])
        device_name = str(f.attrs["device_name"])
        times = {k: float(f.attrs[k]) for k in ("solve_time", "wall_time", "cell_steps_per_second")}
    stats = _write_case_stats(raw, out, case, args)
    crit = _critical(stats)
    row = {
        "case": case.name, "reference": case.reference, "overrides": case.overrides,
        "params": params.to_dict(), "device_name": device_name,
        "steps_mean": float(steps.mean()), "steps_max": int(steps.max()),
        "final_damage_mean": float(final_damage.mean()),
        "final_strain_mean": float(final_strain.mean()),
        # solve_time: the stepping of the process that finished the run; wall_time: every process
        # of the case (resumes too); reused: the raw file of an earlier invocation was analysed
        "solve_time": times["solve_time"], "wall_time": times["wall_time"], "resumed": resumed, "reused": reused,
        "cell_steps_per_second": times["cell_steps_per_second"],
        "solver_version": DYNAMIC_SOLVER_VERSION,
        **crit,
    }
    append_line(out / "summary.jsonl", json.dumps(row))
    if not args.keep_raw:
        raw.unlink()
    return row


def _run_quasistatic_case(case: Case, params, args, out: Path, raw: Path) -> dict:
    """A case of the event-driven quasi-static solver: its "steps" are its events (one break each)."""
    import numpy as np

    from shrinkwarp.io import append_line, open_run
    from shrinkwarp.quasistatic import SOLVER_VERSION, parts_path, run_quasistatic

    resumed = any(parts_path(raw).glob("*.npz"))  # finished realisations of an earlier process
    start = time.perf_counter()
    run_quasistatic(params, raw, workers=args.workers, progress=not args.quiet)
    wall = time.perf_counter() - start
    with open_run(raw) as f:
        group = f["realisations"]
        events = np.array([group[k].attrs["final_step"] for k in group])
        strain = np.array([group[k].attrs["final_strain"] for k in group])
        damage = np.array([group[k].attrs["final_damage"] for k in group])
        cpu = float(sum(group[k].attrs["wall_time"] for k in group))
    stats = _write_case_stats(raw, out, case, args)
    row = {
        "case": case.name, "reference": case.reference, "overrides": case.overrides,
        "params": params.to_dict(), "device_name": "quasi-static (CPU)",
        "steps_mean": float(events.mean()), "steps_max": int(events.max()), "steps_are": "events",
        "solver_version": SOLVER_VERSION,
        "final_damage_mean": float(damage.mean()), "final_strain_mean": float(strain.mean()),
        # solve_time: this process's wall time; cpu_time: the realisations' own, summed over every
        # process and worker that ran them (resumed parts too)
        "solve_time": wall, "cpu_time": cpu, "resumed": resumed, "cell_steps_per_second": float("nan"),
        **_critical(stats),
    }
    append_line(out / "summary.jsonl", json.dumps(row))
    if not args.keep_raw:
        raw.unlink()
    return row


def _write_case_stats(raw: Path, out: Path, case: Case, args) -> Path:
    """Analyse a case's raw file into ``out/<case>_stats.h5``. The raw file is named relative to the
    statistics folder: the work folder is this machine's (and the raw file is usually deleted after
    this), and a committed file should not carry its path."""
    from shrinkwarp.analysis.stats import analyze_run, write_stats

    stats = out / f"{case.name}_stats.h5"
    write_stats(analyze_run(raw, step=0.002, n_boot=args.bootstrap), stats, relative_sources=True)
    return stats


def _critical(stats: Path) -> dict:
    from shrinkwarp.analysis.stats import read_stats

    c = read_stats(stats)["critical"]
    # boot_on_edge: the share of bootstrap resamples whose <M_av> peaks at the grid's end (their
    # spread understates the error); statistics files made before it was recorded lack it
    return {"d_c": float(c["d_c"]), "d_c_err": float(c["d_c_err"]),
            "boot_on_edge": float(c.get("boot_on_edge", float("nan")))}


def _d_c_text(row) -> str:
    """d_c +- error, with the share of resamples at the grid's end where there are any."""
    text = f"{row['d_c']:.4f} +- {row['d_c_err']:.4f}"
    edge = row.get("boot_on_edge", 0.0)
    return text + (f" ({100 * edge:.0f} % of resamples at the grid's end)" if edge > 0 else "")


def report(out: Path) -> str:
    """A markdown table: each case against its reference (``shrinkwarp.analysis.compare``).

    p: permutation test of the whole curve, paired when both cases ran the same realisations;
    the d_c z is over the paired bootstrap error there, over the combined errors otherwise.
    """
    from shrinkwarp.analysis.compare import compare_stats

    rows = _read_summary(out)
    lines = [("| case | reference | device | steps to stop (mean) | speed-up | d_c | d_c z | <M_av> p | <M_max> p "
              "| <M_av> z<=2 (median z) | <M_max> z<=2 (median z) |"),
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, row in rows.items():
        d_c = _d_c_text(row)
        ref = rows.get(row["reference"]) if row["reference"] else None
        if ref is None:
            lines.append(f"| {name} | | {row['device_name']} | {row['steps_mean']:,.0f} | | {d_c} | | | | | |")
            continue
        try:
            cmp = compare_stats(out / f"{ref['case']}_stats.h5", out / f"{name}_stats.h5")
        except ValueError as exc:  # e.g. a single realisation: the row says why, the others stand
            lines.append(f"| {name} | {ref['case']} | {row['device_name']} | {row['steps_mean']:,.0f} | | {d_c} "
                         f"| not compared: {exc} | | | | |")
            continue
        # a quasi-static case counts events, not steps: no speed-up
        speed = "" if row.get("steps_are") == "events" else f"{ref['steps_mean'] / row['steps_mean']:.2f}"
        z = cmp["d_c"].get("paired_z", cmp["d_c"]["z"])
        p = [(f"{cmp[c]['p_value']:.3g}" if cmp[c]["p_value"] >= 1e-3 else "< 0.001") + ("" if cmp["paired"] else " (pooled)")
             for c in ("m_av", "m_max")]
        cells = [f"{100 * cmp[c]['within_2']:.0f} % ({cmp[c]['median_z']:.2f})" for c in ("m_av", "m_max")]
        lines.append(f"| {name} | {ref['case']} | {row['device_name']} | {row['steps_mean']:,.0f} | {speed} | "
                     f"{d_c} | {z:.2f} | {p[0]} | {p[1]} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("studies", nargs="*", help="one or more of: " + ", ".join(studies()))
    parser.add_argument("--radius", type=float, default=60.0)
    parser.add_argument("--samples", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cuda:0")
    parser.add_argument("--d-max", type=float, default=None,
                        help="stop every case at this damage (default: 0.4, 0.3 for adhesion <= 2e-3, 0.8 for >= 1)")
    parser.add_argument("--adhesions", default="0.001,0.08,5", help="comma-separated D_s/<D_b> of the rate, adhesion, dt, protocol, contact and quasistatic studies")
    parser.add_argument("--damping", type=float, default=None,
                        help="damping gamma of every case (default: the package default); the damping study "
                             "varies it by a factor 2")
    parser.add_argument("--outlines", choices=("rest", "shrunk"), default=None,
                        help="contact outlines of every case (default: the package default, shrunk); the "
                             "outlines study runs the other beside them. The results folders made before "
                             "shrunk became the default hold rest cases: add --outlines rest to go on with them")
    parser.add_argument("--eps-max", type=float, default=None,
                        help="shrinkage limit of every case (default: the package default, 0.3; at most 0.5 "
                             "for the quasi-static studies): a case stops there if it has not reached its d_max. "
                             "Up to there a run is the same as a longer one (only its divergence guard, a cell "
                             "displaced by more than 2 eps_max R + 1, is tighter), so its d_c, not its bootstrap "
                             "error nor p(m) past the stop, is the longer run's if the ensemble's <M_av> peak "
                             "lies below the smallest final damage")
    parser.add_argument("--c-dt", type=float, default=None,
                        help="time-step factor of every case, dt = c_dt / omega_max (default: the package "
                             "default, 0.2); the dt study runs the others of 0.05, 0.1, 0.2, 0.3 beside it. The "
                             "results folders made before 0.2 became the default (2026-12-24) hold c_dt 0.1 "
                             "cases: add --c-dt 0.1 to go on with them")
    parser.add_argument("--out", type=Path, default=Path("docs/results/validation"))
    parser.add_argument("--work", type=Path, default=Path("validation_work"))
    parser.add_argument("--budget", type=float, default=None, help="start no case after this many seconds")
    parser.add_argument("--bootstrap", type=int, default=200)
    parser.add_argument("--checkpoint-every", type=int, default=None, metavar="N",
                        help="checkpoint a running case every N chunks (instead of --checkpoint-seconds)")
    parser.add_argument("--checkpoint-seconds", type=float, default=60.0, metavar="S",
                        help="checkpoint a running case at the first chunk end S seconds after the last "
                             "(default 60: a case cut off resumes from WORK losing at most that much)")
    parser.add_argument("--keep-raw", action="store_true")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes of a quasi-static case (default: all cores)")
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--report", action="store_true", help="write OUT/report.md and print it")
    parser.add_argument("--cases", default=None,
                        help="only the cases whose names match this shell pattern (e.g. '*damp0p2'): to share a "
                             "study between processes or machines")
    args = parser.parse_args(argv)
    from shrinkwarp.params import Params

    if args.damping is not None and not args.damping > 0:
        parser.error(f"--damping must be positive, got {args.damping}")
    if args.checkpoint_every is not None and args.checkpoint_every < 0:
        parser.error(f"--checkpoint-every must be an integer >= 0, got {args.checkpoint_every}")
    if not 0 <= args.checkpoint_seconds < float("inf"):
        parser.error(f"--checkpoint-seconds must be a number >= 0, got {args.checkpoint_seconds}")
    if args.c_dt is not None:
        try:
            Params(c_dt=args.c_dt)
        except ValueError as err:
            parser.error(f"--c-dt: {err}")
    catalogue = studies(tuple(float(a) for a in args.adhesions.split(",")), args.d_max, args.damping, args.outlines,
                        args.eps_max, args.c_dt)
    unknown = [s for s in args.studies if s not in catalogue]
    if unknown:
        parser.error(f"unknown study {', '.join(unknown)}; choose from {', '.join(catalogue)}")
    cases: list[Case] = []
    for s in args.studies:
        cases += [c for c in catalogue[s] if c not in cases]
    if args.cases is not None:
        cases = [c for c in cases if fnmatch.fnmatchcase(c.name, args.cases)]
        if not cases:
            parser.error(f"no case of {', '.join(args.studies) or 'the studies named'} matches --cases {args.cases!r}")
    if args.eps_max is not None:  # the bounds of Params and, for its cases, of the quasi-static solver
        from shrinkwarp.quasistatic import check_eps_max

        try:
            Params(eps_max=args.eps_max)
            if any(c.overrides.get("quasistatic") for c in cases):
                check_eps_max(args.eps_max)
        except ValueError as err:
            parser.error(f"--eps-max: {err}")
    summary = _read_summary(args.out)
    defaults = Params()
    own = (defaults.contact_outlines if args.outlines is None else args.outlines,
           defaults.damping if args.damping is None else args.damping,
           defaults.eps_max if args.eps_max is None else args.eps_max,
           defaults.c_dt if args.c_dt is None else args.c_dt)
    if cases and (other := folder_mismatch(summary, *own)):  # (a report alone adds no case)
        hint = _old_default_hint(args, other, "")
        parser.error(f"{args.out} holds cases of other settings than contact_outlines {own[0]!r}, damping "
                     f"{own[1]!r}, eps_max {own[2]!r}, c_dt {own[3]!r}: " + "; ".join(other[:4])
                     + (f" (and {len(other) - 4} more)" if len(other) > 4 else "")
                     + f"; new cases would be compared with them (use another --out{hint}, or --damping, --eps-max, --c-dt)")
    # done: the statistics file and the summary line written after it (a process killed between
    # the two left a file without a line: that case runs again, not "results of other parameters")
    done = [c for c in cases if (args.out / f"{c.name}_stats.h5").is_file() and c.name in summary]
    stale = [(c, why) for c in done if (why := stale_reason(c, args, summary, args.out))]
    if stale:  # reusing them would pass other parameters off as these
        hint = _old_default_hint(args, [why for _, why in stale], " there")
        parser.error(f"{args.out} holds results of other parameters: "
                     + "; ".join(f"{c.name}: {why}" for c, why in stale) + f" (use another --out{hint})")
    args.out.mkdir(parents=True, exist_ok=True)
    args.work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    failed: list[str] = []
    for case in cases:
        if case in done:
            continue
        if args.budget is not None and time.perf_counter() - start > args.budget:
            print(f"budget of {args.budget:.0f} s spent: {case.name} and later cases not started", file=sys.stderr)
            break
        try:
            row = run_case(case, args, args.out, args.work)
        except Exception as exc:  # noqa: BLE001 - one failed case must not cost the others their turn
            failed.append(case.name)
            kept = [p.name for p in sorted(args.work.glob(f"{case.name}.h5*"))]
            print(f"{case.name}: failed: {type(exc).__name__}: {exc}"
                  + (f" (kept in {args.work}: {', '.join(kept)})" if kept else ""), file=sys.stderr, flush=True)
            continue
        print(f"{case.name}: d_c = {_d_c_text(row)}, "
              f"{row['steps_mean']:,.0f} {row.get('steps_are', 'steps')}, "
              f"{row['solve_time']:.1f} s, " + (f"{row['cpu_time']:.0f} s of solver time"
                                                 if "cpu_time" in row else
                                                 f"{row['cell_steps_per_second']:.3g} cell-steps/s"), flush=True)
    if args.report:
        text = report(args.out)
        (args.out / "report.md").write_text(text)
        print(text)
    # WORK stays, even empty: other processes started in the same directory share it (the
    # default is relative), and removing it under one of them cost it its case at the final write
    if failed:
        print(f"{len(failed)} case(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
