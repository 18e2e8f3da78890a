"""Redraw the paper's figures (Szatmari et al., Figs. 1-11) from a campaign's results.

Reproduces every figure of "Scaling laws of shrinkage induced fragmentation phenomena" that the
given data allow, as PNGs in one folder, and prints our numbers next to the paper's (markdown).

    python scripts/make_figures.py ../campaign/paper -o figures            # a sweep's output folder
    python scripts/make_figures.py scripts/paper_campaign.toml -o figures  # the same, via the campaign
    python scripts/make_figures.py r60_stats.h5 r120.h5 crack_field.json -o figures

Sources are folders (their ``*.h5`` and ``*.json``, not recursive), campaign TOML files (their
output folder) and files, told apart by content: run files (``shrinkwarp run``/``percolate``,
``sweep``), statistics files (``shrinkwarp analyze``) and the crack-field JSON (``shrinkwarp
crack-field``, Fig. 2). Run files are grouped into grid points (same parameters but the
realisation batch, as the jobs of a sweep); a grid point's statistics are the statistics file
that covers all of its run files, else its run files are analysed together into
``OUT/stats/POINT_stats.h5`` (kept, and reused while it covers the same files). The collapses
(Figs. 7-9, 11) are recomputed for every adhesion with two radii or more and written to
``OUT/collapse_*.{json,txt}``. A figure without its data is skipped, and the reason printed.

Exit status: 0 when every figure with data was drawn, 1 when one failed to draw, 2 for bad input
(a missing or foreign file, two parameter sets at one R and adhesion, no data at all).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REFERENCE_ADHESION = 0.08
PATTERN_ADHESIONS = (1.0, 0.08, 0.008, 0.0016)  # the paper's Fig. 4
FIG6_ADHESIONS = (0.0016, 0.08)  # the paper's Fig. 6
FIGURES = {
    1: "fig01_lattice", 2: "fig02_crack_field", 3: "fig03_time_evolution", 4: "fig04_adhesion_patterns",
    5: "fig05_average_mass", 6: "fig06_largest_fragments", 7: "fig07_order_collapse",
    8: "fig08_susceptibility_collapse", 9: "fig09_critical_shift", 10: "fig10_mass_distributions",
    11: "fig11_exponents",
}


class InputError(ValueError):
    """Bad input: the message says which file and why."""


class Skip(Exception):
    """A figure has no data: the message says what is missing."""


# ------------------------------------------------------------------------------------ inventory


@dataclass
class FileInfo:
    path: Path
    kind: str  # "run" or "stats"
    mode: str  # "simulation" or "percolation"
    params: dict
    samples: int
    sources: frozenset = frozenset()  # stats: the run files it was made from
    lean: bool = False  # a lean run file (shrinkwarp.lean: no states, lattices rebuilt from seeds)

    @property
    def system(self) -> str:
        """What was simulated: mode and every parameter but the realisation batch."""
        from shrinkwarp.analysis.load import JOB_PARAMS

        return json.dumps([self.mode, {k: v for k, v in self.params.items() if k not in JOB_PARAMS}], sort_keys=True)

    @property
    def point(self) -> tuple:
        adhesion = None if self.mode == "percolation" else float(self.params.get("adhesion", math.nan))
        return self.mode, float(self.params.get("radius", math.nan)), adhesion


@dataclass
class Inventory:
    runs: list = field(default_factory=list)
    stats: list = field(default_factory=list)
    crack_field: list = field(default_factory=list)
    notes: list = field(default_factory=list)


def classify_h5(path: Path, *, explicit: bool) -> FileInfo | None:
    """A run or statistics file's description; None (with explicit=False) for what is not ours."""
    import h5py

    from shrinkwarp.io import attr_text

    try:
        with h5py.File(path, "r") as f:
            fmt = attr_text(f.attrs.get("format", ""))
            complete = bool(f.attrs.get("complete", False))
            params_json = attr_text(f.attrs.get("params_json", "{}"))
            mode = attr_text(f.attrs.get("mode" if fmt == "shrinkwarp.run" else "source_mode", "simulation"))
            lean = bool(f.attrs.get("lean", False))
            if fmt == "shrinkwarp.run":
                samples = len(f["realisations"]) if "realisations" in f else 0
                sources = frozenset()
            else:
                samples = int(f.attrs.get("samples", 0))
                src = f.attrs.get("sources_json")
                # sources_json lists every pooled run file; older files name their one source
                src = json.loads(attr_text(src)) if src is not None else [attr_text(f.attrs.get("source", ""))]
                sources = frozenset(src)
    except OSError:
        if explicit:
            raise InputError(f"{path}: not an HDF5 file (or truncated)") from None
        return None
    if fmt not in ("shrinkwarp.run", "shrinkwarp.stats"):
        if explicit:
            raise InputError(f"{path}: neither a shrinkwarp run file nor a statistics file (format {fmt or 'none'!r})")
        return None
    if not complete:
        if explicit:
            raise InputError(f"{path}: not complete (still being written, or its run was interrupted)")
        return None
    try:
        params = json.loads(params_json)
    except json.JSONDecodeError:
        raise InputError(f"{path}: params_json is not valid JSON") from None
    if mode == "simulation":
        from shrinkwarp.params import saved_params

        params = saved_params(params)  # fields the file predates, as its run had them
    kind = "run" if fmt == "shrinkwarp.run" else "stats"
    return FileInfo(path=path.resolve(), kind=kind, mode=mode, params=params, samples=samples, sources=sources,
                    lean=lean)


def classify_json(path: Path, *, explicit: bool):
    """'crack_field', 'collapse', 'bench' or None."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        if explicit:
            raise InputError(f"{path}: not a JSON file ({exc})") from None
        return None
    if isinstance(data, dict) and "fits" in data and "sizes" in data:
        return "collapse"
    if isinstance(data, dict) and "phases" in data:
        return "bench"
    if isinstance(data, dict):
        from shrinkwarp.figures import crack_field_entries

        try:
            entries, summary = crack_field_entries(data)
        except ValueError:
            entries, summary = [], {"kappa": math.nan}
        if entries or np.isfinite(summary["kappa"]):
            return "crack_field"
    if explicit:
        raise InputError(f"{path}: not a crack-field JSON (no per-adhesion profiles, no kappa)")
    return None


def scan(sources) -> Inventory:
    inv = Inventory()
    skipped_incomplete = []

    def add_file(path: Path, explicit: bool):
        if path.suffix == ".h5":
            info = classify_h5(path, explicit=explicit)
            if info is None:
                skipped_incomplete.append(path.name)
                return
            (inv.runs if info.kind == "run" else inv.stats).append(info)
        elif path.suffix == ".json":
            kind = classify_json(path, explicit=explicit)
            if kind == "crack_field":
                inv.crack_field.append(path)
            elif kind == "collapse":
                inv.notes.append(f"{path.name}: a collapse JSON, not used (the collapses are recomputed "
                                 "from the statistics)")
        elif explicit:
            raise InputError(f"{path}: expected a run or statistics file (.h5), a JSON or a campaign file (.toml)")

    for source in sources:
        source = Path(source)
        if source.suffix == ".toml" and source.is_file():
            from shrinkwarp.sweep import expand_jobs, load_campaign

            jobs = expand_jobs(load_campaign(source), root=source.resolve().parent)
            folder = jobs[0].path.parent if jobs else None
            if folder is None or not folder.is_dir():
                raise InputError(f"{source}: its output folder {folder} does not exist (has the sweep run?)")
            source = folder
        if source.is_dir():
            found = sorted(source.glob("*.h5")) + sorted(source.glob("*.json"))
            for path in found:
                add_file(path, explicit=False)
        elif source.is_file():
            add_file(source, explicit=True)
        else:
            raise InputError(f"{source}: no such file or folder")
    if skipped_incomplete:
        inv.notes.append(f"left out {len(skipped_incomplete)} incomplete or foreign .h5 file(s): "
                         + ", ".join(skipped_incomplete[:5]) + (" ..." if len(skipped_incomplete) > 5 else ""))
    if not inv.runs and not inv.stats and not inv.crack_field:
        raise InputError("no run, statistics or crack-field files in " + ", ".join(map(str, sources)))
    return inv


# ------------------------------------------------------------------------------------ grid points


@dataclass
class Point:
    """One (mode, R, adhesion): its statistics (file and dict) and run files."""

    mode: str
    radius: float
    adhesion: float | None
    stats_path: Path
    stats: dict
    runs: list

    @property
    def label(self) -> str:
        return f"R = {self.radius:g}, " + ("percolation" if self.adhesion is None else f"D_s/<D_b> = {self.adhesion:g}")


def _stem(runs) -> str:
    names = [r.path.stem for r in runs]
    bases = {re.sub(r"_s\d{5}$", "", n) for n in names}
    return bases.pop() if len(bases) == 1 else names[0] + f"_and_{len(names) - 1}_more"


# parameters that every simulated grid point of one set of figures must share
SHARED_PHYSICS = ("delta", "eps_th", "theta_th", "rate", "hold_steps", "preload", "dt", "c_dt", "damping",
                  "contact_modulus", "contact_outlines", "compression_breaks", "breaking", "precision")


def resolve_points(inv: Inventory, out: Path, *, step: float, n_boot: int, pm_damages, log=print) -> dict:
    """{(mode, R, adhesion): Point}, analysing the grid points whose statistics are missing."""
    from shrinkwarp.analysis.stats import analyze_run, read_stats, write_stats

    systems = {}
    for info in inv.runs + inv.stats:
        systems.setdefault(info.system, {"run": [], "stats": []})[info.kind].append(info)
    owner = {}  # two parameter sets at one (mode, R, adhesion) make every figure ambiguous: refuse first
    for system, group in systems.items():
        point = (group["run"] or group["stats"])[0].point
        if point in owner:
            a, b = json.loads(owner[point])[1], json.loads(system)[1]
            differ = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            raise InputError(f"two parameter sets at {_point_text(point)}: they differ in {', '.join(differ)}; "
                             "pass the files of one")
        owner[point] = system
    # the figures set points of other sizes and adhesions side by side: the rest of the physics must
    # be one (the campaign's overrides vary only the stopping damage and strain)
    shared = {}
    for system in owner.values():
        mode, params = json.loads(system)
        if mode != "simulation":
            continue
        physics = {k: params.get(k) for k in SHARED_PHYSICS}
        if shared and physics != shared["physics"]:
            first, other = shared["physics"], shared["params"]
            differ = ", ".join(f"{k} ({first[k]!r} and {physics[k]!r})" for k in SHARED_PHYSICS if physics[k] != first[k])
            raise InputError(f"the grid points differ in {differ} (R = {other.get('radius')}, adhesion "
                             f"{other.get('adhesion')} and R = {params.get('radius')}, adhesion {params.get('adhesion')}); "
                             "the figures compare sizes and adhesions of one model: pass the files of one")
        shared.setdefault("physics", physics)
        shared.setdefault("params", params)
    points = {}
    for system, group in systems.items():
        # a job's lean file beside its full run file (``shrinkwarp lean RUN`` writes RUN_lean.h5
        # there): the full one counts, once
        full_jobs = {(int(r.params.get("first_sample", 0)), r.samples) for r in group["run"] if not r.lean}
        twins = [r for r in group["run"] if r.lean and (int(r.params.get("first_sample", 0)), r.samples) in full_jobs]
        if twins:
            inv.notes.append("left out the lean run file(s) " + ", ".join(r.path.name for r in twins)
                             + ": the full run files of the same jobs are here")
            group["run"] = [r for r in group["run"] if r not in twins]
        runs = sorted(group["run"], key=lambda r: int(r.params.get("first_sample", 0)))
        # matched by file name, so that a campaign folder copied elsewhere keeps its statistics
        run_names = {r.path.name for r in runs}
        point = (runs or group["stats"])[0].point
        chosen = None
        if runs:
            covering = [s for s in group["stats"] if run_names <= {Path(x).name for x in s.sources}]
            if covering:
                chosen = max(covering, key=lambda s: s.samples)
            else:
                cache = out / "stats" / f"{_stem(runs)}_stats.h5"
                cached = classify_h5(cache, explicit=False) if cache.is_file() else None
                fresh = cached is not None and {Path(x).name for x in cached.sources} == run_names \
                    and cache.stat().st_mtime >= max(r.path.stat().st_mtime for r in runs) \
                    and math.isclose(float(read_stats(cache)["attrs"]["step"]), step)
                if fresh:
                    chosen = cached
                    log(f"{cache}: reused ({len(runs)} run file(s))")
                else:
                    cache.parent.mkdir(parents=True, exist_ok=True)
                    total = sum(r.samples for r in runs)
                    log(f"analysing {len(runs)} run file(s) of {_point_text(point)} ({total} realisations) ...")
                    analysis = analyze_run([str(r.path) for r in runs], step=step, n_boot=n_boot, pm_damages=pm_damages)
                    write_stats(analysis, cache, relative_sources=True)
                    chosen = classify_h5(cache, explicit=True)
                    log(f"wrote {cache}")
        else:
            chosen = _pool_statistics(group["stats"], out, point, inv, log, step=step)
        if runs:
            # statistics files of the same point that hold other realisations (the jobs of earlier
            # leases, analysed where they ran): pooled with the analysis of the runs here
            others = [s for s in group["stats"] if s is not chosen and not {Path(x).name for x in s.sources} <= run_names]
            if others:
                chosen = _pool_statistics([chosen, *others], out, point, inv, log, step=step, prefer=chosen)
        points[point] = Point(mode=point[0], radius=point[1], adhesion=point[2], stats_path=chosen.path,
                              stats=read_stats(chosen.path), runs=[r.path for r in runs])
    return points


def _point_text(point) -> str:
    """(mode, R, adhesion) as the messages name it."""
    return f"{point[0]} R = {point[1]:g}" + ("" if point[2] is None else f", adhesion {point[2]:g}")


def _pool_statistics(members, out: Path, point, inv: Inventory, log, *, step: float, prefer=None) -> FileInfo:
    """The statistics of a grid point from its statistics files ``members``: the largest (or
    ``prefer``, the analysis of the point's run files here), pooled with every other whose
    realisations it lacks (``shrinkwarp pool``: jobs analysed where they ran, in other leases)
    into ``OUT/stats/``; otherwise that one, and a note says why the others were left out. A
    pooled point has no p(m)."""
    from shrinkwarp.analysis.pool import write_pooled_stats
    from shrinkwarp.analysis.stats import read_stats
    from shrinkwarp.io import RunFileError

    ranked = sorted(members, key=lambda s: (s is not prefer, -s.samples, s.path.name))
    if len(ranked) == 1:
        return ranked[0]
    first = ranked[0]
    taken, covered, left = [first], None, []
    for s in ranked:
        try:
            stats = read_stats(s.path)
        except RunFileError as exc:
            if s is first:
                raise InputError(str(exc)) from None
            left.append(f"{s.path.name} (unreadable: {exc})")
            continue
        seeds = {int(x) for x in stats["per_realisation"].get("lattice_seed", [])}
        if s is first:
            covered, first_step = seeds, float(stats["attrs"]["step"])
        elif not seeds:
            left.append(f"{s.path.name} (no lattice seeds: written by an older shrinkwarp)")
        elif seeds & covered:
            left.append(f"{s.path.name} (realisations also in another)")
        elif not math.isclose(float(stats["attrs"]["step"]), first_step):
            left.append(f"{s.path.name} (damage step {float(stats['attrs']['step']):g})")
        else:
            taken.append(s)
            covered |= seeds
    left_text = f"; left out: {', '.join(left)}" if left else ""
    if len(taken) == 1:
        if left:
            inv.notes.append(f"{first.path.name}: used (K = {first.samples}) for {_point_text(point)}{left_text}")
        return first
    taken.sort(key=lambda s: int(s.params.get("first_sample", 0)))  # the jobs' order, as their run files pool
    # the name the jobs share (NAME_sNNNNN_stats.h5 from a sweep), the commonest where they differ
    stems = [re.sub(r"(_pooled)?(_s\d{5})?$", "", re.sub(r"_stats$", "", s.path.stem)) for s in taken]
    stem = max(stems, key=stems.count)
    target = out / "stats" / f"{stem}_pooled_stats.h5"
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        write_pooled_stats([s.path for s in taken], target)
    except RunFileError as exc:
        inv.notes.append(f"{first.path.name}: used (K = {first.samples}); the statistics files of its grid point "
                         f"do not pool: {exc}")
        return first
    pooled = classify_h5(target, explicit=True)
    log(f"pooled {len(taken)} statistics files of {_point_text(point)} ({pooled.samples} realisations, no p(m)) "
        f"into {target}{left_text}")
    if not math.isclose(first_step, step):  # the pooled file's: every member has it
        inv.notes.append(f"{target.name}: damage step {first_step:g}, not --step {step:g}")
    return pooled


def nearest(values, target):
    """The value nearest to target on a log scale (None if values is empty)."""
    values = [v for v in values if v is not None and v > 0]
    if not values:
        return None
    return min(values, key=lambda v: abs(math.log(v / target)))


# ------------------------------------------------------------------------------------ collapses


def usable_half_window(members, requested: float) -> float:
    """The requested collapse half-window, narrowed so that <M_av> > 0 on it for every size.

    The collapse compares log <M_av>, which is 0 before the first fragment breaks off: on small
    systems (or far below d_c) the window d_c(R) +- 0.1 reaches back there.
    """
    d_c = min(float(m.stats["critical"]["d_c"]) for m in members)
    first = []
    for m in members:
        c = m.stats["curves"]
        positive = np.flatnonzero(np.asarray(c["m_av"]) > 0)
        if not len(positive):
            raise ValueError(f"{m.label}: <M_av> is 0 everywhere (no fragment ever broke off)")
        step = float(c["damage"][1] - c["damage"][0]) if len(c["damage"]) > 1 else 0.0
        first.append(float(c["damage"][positive[0]]) + step)
    limit = d_c - max(first)
    if limit <= 0:
        raise ValueError(f"<M_av> of some size is still 0 at the smallest d_c = {d_c:.4f}: no window to collapse in")
    return min(requested, limit)


def run_collapses(points: dict, out: Path, *, half_window: float, n_boot: int, log=print) -> dict:
    """{adhesion or 'percolation': collapse_analysis result} for every family with >= 2 radii."""
    import warnings

    from shrinkwarp.analysis.collapse import (
        PERCOLATION_2D,
        collapse_analysis,
        format_table,
        load_scaling_data,
        result_to_json,
    )

    families = {}
    for (mode, radius, adhesion), p in points.items():
        families.setdefault("percolation" if mode == "percolation" else adhesion, []).append(p)
    results, failed = {}, {}
    def order(item):  # adhesions ascending, percolation last
        return (item[0] == "percolation", 0.0 if item[0] == "percolation" else item[0])

    for key, members in sorted(families.items(), key=order):
        if len(members) < 2:
            continue
        name = "percolation" if key == "percolation" else f"adhesion{key:g}"
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                window = usable_half_window(members, half_window)
                if window < half_window:
                    log(f"collapse of {name}: half-window narrowed to {window:.4f} "
                        f"(<M_av> = 0 below d_c - {window:.4f})")
                data = load_scaling_data([m.stats_path for m in members])
                result = collapse_analysis(data, half_window=window, n_boot=n_boot)
        except ValueError as exc:
            failed[key] = str(exc)
            log(f"collapse of {name} failed: {exc}")
            continue
        for w in caught:
            log(f"collapse of {name}: warning: {w.message}")
        results[key] = result
        (out / f"collapse_{name}.json").write_text(result_to_json(result) + "\n")
        (out / f"collapse_{name}.txt").write_text(format_table(result, reference=PERCOLATION_2D) + "\n")
        log(f"wrote {out / f'collapse_{name}.json'} (radii {', '.join(f'{r:g}' for r in data.sizes)})")
    return results, failed


# ------------------------------------------------------------------------------------ figures


@dataclass
class Context:
    points: dict
    collapses: dict
    collapse_failures: dict
    crack_field: list
    args: argparse.Namespace

    def simulations(self):
        return {k: p for k, p in self.points.items() if k[0] == "simulation"}

    def percolation(self):
        return [p for k, p in sorted(self.points.items(), key=lambda kv: kv[0][1]) if k[0] == "percolation"]

    def reference_radius(self):
        radii = sorted({k[1] for k in self.simulations()})
        if not radii:
            return None
        if self.args.radius is not None:
            if self.args.radius not in radii:
                raise Skip(f"no simulation at R = {self.args.radius:g} (have R = {', '.join(f'{r:g}' for r in radii)})")
            return self.args.radius
        return radii[-1]

    def at(self, radius, adhesion_target, *, need_runs=False):
        """The simulation point at R nearest in adhesion to the target."""
        pool = {k[2]: p for k, p in self.simulations().items() if k[1] == radius and (p.runs or not need_runs
                                                                                      or _source_run(p))}
        a = nearest(pool, adhesion_target)
        return None if a is None else pool[a]

    def collapse_for(self, adhesion_target):
        keys = [k for k in self.collapses if k != "percolation"]
        a = nearest(keys, adhesion_target)
        if a is None:
            reasons = "; ".join(f"{k}: {v}" for k, v in self.collapse_failures.items())
            why = "no adhesion with statistics of two radii or more"
            raise Skip(why + (f" (failed: {reasons})" if reasons else ""))
        return a, self.collapses[a]


def _source_run(point: Point):
    """A run file of the point: its own (a full one where it has one, else a lean one), or the
    statistics' source if that still exists."""
    if point.runs:
        import h5py

        from shrinkwarp.lean import is_lean

        for run in point.runs:
            with h5py.File(run, "r") as f:
                if not is_lean(f.attrs):
                    return run
        return point.runs[0]
    from shrinkwarp.analysis.stats import resolve_source
    from shrinkwarp.io import attr_text

    text = attr_text(point.stats["attrs"].get("source", ""))
    src = resolve_source(point.stats_path, text, point.stats["attrs"]) if text else None
    return src if src is not None and src.is_file() else None


def _read_pattern(point: Point):
    from shrinkwarp.figures import read_pattern

    path = _source_run(point)
    if path is None:
        raise Skip(f"{point.label}: no run file (patterns need the lattice and break log)")
    return read_pattern(path, 0)  # a lean file's lattice rebuilt from its seed, as for its statistics


def draw_fig1(ctx, fig):
    from shrinkwarp.figures import fig1_lattice
    from shrinkwarp.lattice import build_lattice

    deltas = [p.stats["attrs"].get("delta") for p in ctx.points.values()]
    delta = next((float(d) for d in deltas if d is not None and np.isfinite(d)), 0.5)
    lattice = build_lattice(ctx.args.fig1_radius, delta=delta, seed=0)
    fig = fig1_lattice(lattice, fig, zoom_half_width=min(3.0, ctx.args.fig1_radius / 2))
    return fig, f"R = {ctx.args.fig1_radius:g}, delta = {delta:g}"


def draw_fig2(ctx, fig):
    from shrinkwarp.figures import fig2_crack_field

    if not ctx.crack_field:
        raise Skip("no crack-field JSON (`shrinkwarp crack-field` writes it)")
    path = ctx.crack_field[0]
    return fig2_crack_field(json.loads(path.read_text()), fig), path.name


def draw_fig3(ctx, fig):
    from shrinkwarp.figures import fig3_time_evolution

    radius = ctx.reference_radius()
    if radius is None:
        raise Skip("no simulation statistics")
    point = ctx.at(radius, ctx.args.adhesion, need_runs=True)
    if point is None:
        raise Skip(f"no run file at R = {radius:g}")
    pattern = _read_pattern(point)
    d_c = float(point.stats["critical"]["d_c"])
    top = pattern.final_damage
    damages = [f * d_c for f in (0.6, 1.0, 1.4, 1.8)]
    if damages[-1] > top:
        damages = [0.6 * d_c, d_c] + list(np.linspace(d_c, top, 3)[1:])
    damages = [min(d, top) for d in damages]
    return fig3_time_evolution(pattern, damages, fig, d_c=d_c), point.label


def draw_fig4(ctx, fig):
    from shrinkwarp.figures import fig4_adhesion_patterns

    radius = ctx.reference_radius()
    if radius is None:
        raise Skip("no simulation statistics")
    chosen = {}
    for target in ctx.args.pattern_adhesions:
        p = ctx.at(radius, target, need_runs=True)
        if p is not None:
            chosen[p.adhesion] = p
    if not chosen:
        raise Skip(f"no run file at R = {radius:g}")
    points = sorted(chosen.values(), key=lambda p: -p.adhesion)
    patterns = [_read_pattern(p) for p in points]
    damages = [min(float(p.stats["critical"]["d_c"]), pat.final_damage) for p, pat in zip(points, patterns)]
    what = f"R = {radius:g}, adhesions " + ", ".join(f"{p.adhesion:g}" for p in points)
    return fig4_adhesion_patterns(patterns, damages, fig), what


def draw_fig5(ctx, fig):
    from shrinkwarp.figures import fig5_average_mass

    sims = ctx.simulations()
    if not sims:
        raise Skip("no simulation statistics")
    radius = ctx.reference_radius()
    perc = [p.stats for p in ctx.percolation()]
    return fig5_average_mass([p.stats for p in sims.values()], fig, radius=radius, percolation=perc or None), \
        f"{len(sims)} grid points"


def draw_fig6(ctx, fig):
    from shrinkwarp.figures import fig6_largest_fragments

    radius = ctx.reference_radius()
    if radius is None:
        raise Skip("no simulation statistics")
    chosen = {}
    for target in FIG6_ADHESIONS:
        p = ctx.at(radius, target)
        if p is not None:
            chosen[p.adhesion] = p
    points = sorted(chosen.values(), key=lambda p: p.adhesion)
    what = f"R = {radius:g}, adhesions " + ", ".join(f"{p.adhesion:g}" for p in points)
    return fig6_largest_fragments([p.stats for p in points], fig), what


def _collapse_members(ctx, adhesion):
    return [p.stats for k, p in sorted(ctx.simulations().items(), key=lambda kv: kv[0][1]) if k[2] == adhesion]


def draw_fig7(ctx, fig):
    from shrinkwarp.figures import fig7_order_parameter_collapse

    a, result = ctx.collapse_for(ctx.args.adhesion)
    return fig7_order_parameter_collapse(_collapse_members(ctx, a), result, fig), f"adhesion {a:g}"


def draw_fig8(ctx, fig):
    from shrinkwarp.figures import fig8_susceptibility_collapse

    a, result = ctx.collapse_for(ctx.args.adhesion)
    return fig8_susceptibility_collapse(_collapse_members(ctx, a), result, fig), f"adhesion {a:g}"


def draw_fig9(ctx, fig):
    from shrinkwarp.figures import fig9_critical_shift

    a, result = ctx.collapse_for(ctx.args.adhesion)
    return fig9_critical_shift(result, fig), f"adhesion {a:g}, {len(result['sizes'])} radii"


def draw_fig10(ctx, fig):
    from shrinkwarp.figures import fig10_mass_distributions

    radius = ctx.reference_radius()
    if radius is None:
        raise Skip("no simulation statistics")
    p = ctx.at(radius, ctx.args.adhesion)
    if not p.stats.get("distributions"):
        why = p.stats["attrs"].get("distributions_note")
        raise Skip(f"{p.label}: its statistics hold no p(m) ("
                   + (f"{why})" if why is not None else "analyze with --pm-damages)"))
    return fig10_mass_distributions(p.stats, fig), p.label


def draw_fig11(ctx, fig):
    from shrinkwarp.figures import fig11_exponents

    results = {k: v for k, v in ctx.collapses.items() if k != "percolation"}
    if not results:
        ctx.collapse_for(ctx.args.adhesion)  # raises Skip with the reason
    return fig11_exponents(results, fig, reference=ctx.collapses.get("percolation")), \
        f"{len(results)} adhesion(s)" + (", percolation reference" if "percolation" in ctx.collapses else "")


DRAW = {1: (draw_fig1, (10, 7.5)), 2: (draw_fig2, (10, 4.2)), 3: (draw_fig3, (8, 8.4)), 4: (draw_fig4, (8, 8.4)),
        5: (draw_fig5, (11, 4.2)), 6: (draw_fig6, (10, 4.2)), 7: (draw_fig7, (6.5, 5)), 8: (draw_fig8, (6.5, 5)),
        9: (draw_fig9, (5.5, 4.5)), 10: (draw_fig10, (6.5, 5)), 11: (draw_fig11, (11, 6.5))}


# ------------------------------------------------------------------------------------ table


def _pm(value, err):
    if err is None or not np.isfinite(value):
        return f"{value:.4g}"
    if np.ndim(err) == 0:
        return f"{value:.4g} ± {float(err):.2g}"
    return f"{value:.4g} (-{err[0]:.2g} +{err[1]:.2g})"


_NAME = {"inv_nu": "1/nu", "beta_nu": "beta/nu", "gamma_nu": "gamma/nu"}


def comparison_table(ctx) -> str:
    """Markdown: our d_c(R_max), d_c(inf), exponents per adhesion and tau next to the paper's."""
    from shrinkwarp.figures import PAPER, collapse_parameters

    lines = ["| quantity | D_s/<D_b> | this work | paper |", "| --- | --- | --- | --- |"]
    sims = ctx.simulations()
    adhesions = sorted({k[2] for k in sims})
    ref_a = nearest(adhesions, PAPER["adhesion"])
    if ref_a is not None:
        radius = max(k[1] for k in sims if k[2] == ref_a)
        crit = sims[("simulation", radius, ref_a)].stats["critical"]
        name = "d_c(R = 120)" if radius == 120 else f"d_c(R = {radius:g}) (paper: R = 120)"
        lines.append(f"| {name} | {ref_a:g} | {_pm(float(crit['d_c']), float(crit['d_c_err']))} | {PAPER['d_c_120']} |")
    for a in adhesions:
        if a not in ctx.collapses:
            continue
        p = collapse_parameters(ctx.collapses[a])
        paper = a == PAPER["adhesion"]
        # two curves always collapse somewhere: say of which radii (a result without them: none said)
        radii = f" of R = {', '.join(f'{r:g}' for r in p['sizes'])}" if len(p["sizes"]) else ""
        lines.append(f"| d_c(inf), joint collapse{radii} | {a:g} | {_pm(p['d_c'], p['errors'].get('d_c'))} | "
                     f"{PAPER['d_c_inf'] if paper else '-'} |")
        for key, exact in (("inv_nu", "0.75"), ("beta_nu", "0.104"), ("gamma_nu", "1.79")):
            ref = f"{PAPER[key]}" if paper else f"- (Fig. 11 only; 2D percolation {exact})"
            lines.append(f"| {_NAME[key]} | {a:g} | {_pm(p[key], p['errors'].get(key))} | {ref} |")
        if p["on_edge"]:
            lines.append(f"| (on the search box edge) | {a:g} | {', '.join(p['on_edge'])} | |")
    if "percolation" in ctx.collapses:
        p = collapse_parameters(ctx.collapses["percolation"])
        for key, exact in (("inv_nu", 3 / 4), ("beta_nu", 5 / 48), ("gamma_nu", 43 / 24)):
            lines.append(f"| {_NAME[key]} | bond percolation (this lattice) | "
                         f"{_pm(p[key], p['errors'].get(key))} | exact {exact:.4g} |")
    tau = "no simulation statistics"
    if ref_a is not None:
        stats = sims[("simulation", radius, ref_a)].stats
        d_c = float(stats["critical"]["d_c"])
        below = [h for h in stats.get("distributions", []) if float(h["damage"]) < d_c and "power_law_tau" in h]
        if below:
            h = max(below, key=lambda h: float(h["damage"]))
            # the fit on the range the KS distance chose where the file has it (from 2.5 cell
            # masses the range takes in the hump of fragments of a typical size below d_c); the
            # error over resampled realisations where the file has it (the likelihood's own
            # error takes the fragments as independent)
            from shrinkwarp.analysis.stats import KS_MIN_P, ks_power_law_accepted

            pre = "ks_" if "ks_power_law_tau" in h or "ks_error" in h else ""
            at = f"at d = {float(h['damage']):.3f}, R = {radius:g}"
            if pre and not ks_power_law_accepted(h):
                why = (h["ks_error"] if "ks_error" in h else "its lower end on the last candidate"
                       if int(h.get("ks_on_edge", 0)) else f"KS p = {float(h['ks_p_value']):.2g} < {KS_MIN_P:g}")
                tau = f"no power-law range {at} ({why})"
            else:
                boot = f"{pre}bootstrap_power_law_tau_err" in h
                err = float(h[f"{pre}bootstrap_power_law_tau_err"] if boot else h.get(f"{pre}power_law_tau_err", math.nan))
                where = (f"on [{float(h['ks_m_min']):.3g}, {float(h['m_max']):.3g}] (KS), " if pre else "")
                tau = (f"{_pm(float(h[f'{pre}power_law_tau']), err)} {where}{at}"
                       + ("" if boot else " (error of independent fragments)"))
        elif "distributions_note" in stats["attrs"]:
            tau = f"no p(m) at R = {radius:g}: its statistics were pooled from statistics files"
        else:
            tau = f"no power-law fit below d_c at R = {radius:g}"
    lines.append(f"| tau (p(m) below d_c) | {ref_a if ref_a is None else f'{ref_a:g}'} | {tau} | ~{PAPER['tau']:g} |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------ main


def _numbers(text, name):
    try:
        return [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: expected comma-separated numbers, got {text!r}") from None


def build_parser():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sources", nargs="+", type=Path,
                   help="campaign folders, campaign TOML files, run/statistics/JSON files")
    p.add_argument("-o", "--output-dir", type=Path, default=Path("figures"),
                   help="folder of the PNGs (default ./figures)")
    p.add_argument("--only", type=lambda t: [int(x) for x in _numbers(t, "--only")], default=None,
                   help="comma-separated figure numbers to draw (default all)")
    p.add_argument("--radius", type=float, default=None,
                   help="R of the single-size figures 3, 4, 5a, 6, 10 (default the largest simulated)")
    p.add_argument("--adhesion", type=float, default=REFERENCE_ADHESION,
                   help=f"adhesion of figures 3, 7-10 and the table (nearest available; default {REFERENCE_ADHESION})")
    p.add_argument("--pattern-adhesions", type=lambda t: _numbers(t, "--pattern-adhesions"),
                   default=list(PATTERN_ADHESIONS),
                   help="adhesions of Fig. 4 (nearest available; default 1,0.08,0.008,0.0016)")
    p.add_argument("--fig1-radius", type=float, default=10.0, help="R of the lattice drawn in Fig. 1 (default 10)")
    p.add_argument("--step", type=float, default=0.002, help="damage grid of analyses made here (default 0.002)")
    p.add_argument("--bootstrap", type=int, default=200,
                   help="bootstrap resamples of d_c in analyses made here (default 200)")
    p.add_argument("--pm-damages", type=lambda t: _numbers(t, "--pm-damages"), default=None,
                   help="damages of p(m) in analyses made here (default 0.5, 1, 1.5 d_c)")
    p.add_argument("--half-window", type=float, default=0.1, help="collapse window d_c(R) +- this (default 0.1)")
    p.add_argument("--collapse-bootstrap", type=int, default=0,
                   help="bootstrap resamples of the collapses (0: the 1%%-rule errors only; default 0)")
    p.add_argument("--dpi", type=int, default=150)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.only is not None and not set(args.only) <= set(FIGURES):
            raise InputError(f"--only: figure numbers are 1 to 11, got {args.only}")
        if not 0 < args.half_window < 0.5 or args.step <= 0 or args.bootstrap < 2 or args.collapse_bootstrap == 1 \
                or args.collapse_bootstrap < 0:
            raise InputError("--half-window must be in (0, 0.5), --step > 0, --bootstrap >= 2, "
                             "--collapse-bootstrap 0 or >= 2")
        if args.output_dir.exists() and not args.output_dir.is_dir():
            raise InputError(f"{args.output_dir}: exists and is not a folder")
        args.output_dir.mkdir(parents=True, exist_ok=True)
        inv = scan(args.sources)
        points = resolve_points(inv, args.output_dir, step=args.step, n_boot=args.bootstrap, pm_damages=args.pm_damages)
    except (InputError, ValueError) as exc:  # RunFileError and ParameterError are ValueErrors
        print(f"make_figures: error: {exc}", file=sys.stderr)
        return 2
    for note in inv.notes:
        print(f"note: {note}")
    collapses, failures = run_collapses(points, args.output_dir, half_window=args.half_window,
                                        n_boot=args.collapse_bootstrap)
    ctx = Context(points=points, collapses=collapses, collapse_failures=failures, crack_field=inv.crack_field,
                  args=args)

    from matplotlib.figure import Figure

    drawn, skipped, failed = [], [], []
    for number in args.only or sorted(FIGURES):
        draw, size = DRAW[number]
        fig = Figure(figsize=size, layout="constrained")
        path = args.output_dir / f"{FIGURES[number]}.png"
        try:
            fig, what = draw(ctx, fig)
            fig.savefig(path, dpi=args.dpi)  # matplotlib lays out (and may fail) only here
        except Skip as exc:
            skipped.append((number, str(exc)))
            continue
        except Exception as exc:  # noqa: BLE001 - report it, draw the others, exit 1
            failed.append((number, f"{type(exc).__name__}: {exc}"))
            continue
        drawn.append((number, path, what))
    for number, path, what in drawn:
        print(f"Fig. {number}: wrote {path} ({what})")
    for number, why in skipped:
        print(f"Fig. {number}: skipped: {why}")
    for number, why in failed:
        print(f"Fig. {number}: FAILED: {why}", file=sys.stderr)
    table = comparison_table(ctx)
    (args.output_dir / "comparison.md").write_text(table + "\n")
    print("\n" + table)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
