"""Pool the statistics files of disjoint realisations of one system into the statistics of all.

The jobs of one sweep grid point can run on different machines, or on one GPU machine lent for
less time than the whole grid point needs, whose run files are lost with it: each job is then
analysed where it ran (``shrinkwarp analyze RUN``) and only its statistics file travels. Pooled
here, the files give what ``analyze`` gives for all the run files together in /curves,
/per_realisation and /critical: the curves, their standard errors, the per-realisation rows and
d_c with its bootstrap, bit for bit (the same resamples: the rows are concatenated in the order
given, which must be the order of the run files, i.e. of the jobs, and drawn by the generator of
seed 0, analyze's). The root attributes differ where they describe the files (sources, the pooled
statistics files). What pooling needs: every file holds each curve of ``CURVES`` per realisation
(files written since commit 3843f67 of 2026-12-24), the same damage step and bootstrap size, the
same system (parameters but the job's batch, ``JOB_PARAMS``; the dynamic solver's version where
the files record it, since 2026-12-24) and no realisation twice (by lattice seed). The pooled
damage grid is the shortest of the files' grids, which is the one of all realisations together
(it runs to the smallest final damage of the ensemble).

p(m) does not pool: it is taken at 0.5, 1 and 1.5 d_c of the pooled ensemble, and only the run
files hold the fragments there. A pooled file has no distributions; its attribute
``distributions_note`` says so, and ``pooled_from_json`` names the statistics files it came from.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from .. import __version__
from ..io import RunFileError, atomic_h5, attr_text
from .ensemble import CURVES, critical_from_rows, curve_statistics
from .load import JOB_PARAMS
from .stats import STATS_FORMAT, STATS_VERSION, read_stats, resolve_source, write_body

__all__ = ["pool_stats", "write_pooled_stats", "NO_DISTRIBUTIONS"]

NO_DISTRIBUTIONS = ("pooled from statistics files: p(m) needs the fragments at 0.5, 1 and 1.5 d_c of the pooled "
                    "ensemble, which only the run files hold (analyze them together for p(m))")
RECORDS = ("lattice_seed", "final_step", "final_damage", "final_strain", "stop_reason")


def _system(stats) -> tuple:
    from ..params import saved_params

    mode = attr_text(stats["attrs"].get("source_mode", "simulation"))
    params = json.loads(attr_text(stats["attrs"].get("params_json", "{}")))
    if mode == "simulation":
        params = saved_params(params)  # fields a file predates, as its run had them (as load_runs does)
    return mode, {k: v for k, v in params.items() if k not in JOB_PARAMS}


def pool_stats(paths) -> dict:
    """The pooled statistics of ``paths`` (statistics files, in the order their rows are to go):
    {damage, curves (an EnsembleCurves), critical (a CriticalDamage), records, attrs}. Raises
    RunFileError naming the file and what keeps it out."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise RunFileError("no statistics files to pool")
    files = [read_stats(p) for p in paths]
    first, first_path = files[0], paths[0]
    mode, system = _system(first)
    step = float(first["attrs"]["step"])
    n_boot = int(first["critical"]["n_boot"])
    seen = {}
    for path, stats in zip(paths, files):
        other_mode, other = _system(stats)
        if other_mode != mode:
            raise RunFileError(f"{path}: statistics of a {other_mode} run cannot be pooled with those of the "
                               f"{mode} run of {first_path}")
        for key in sorted(set(system) | set(other)):
            if system.get(key) != other.get(key):
                raise RunFileError(f"{path}: {key} = {other.get(key)!r} differs from {system.get(key)!r} in "
                                   f"{first_path}; only the statistics of one system can be pooled")
        if not math.isclose(float(stats["attrs"]["step"]), step):
            raise RunFileError(f"{path}: damage step {float(stats['attrs']['step']):g} differs from {step:g} in "
                               f"{first_path}; analyze the runs again with one --step")
        if int(stats["critical"]["n_boot"]) != n_boot:
            raise RunFileError(f"{path}: {int(stats['critical']['n_boot'])} bootstrap resamples against {n_boot} in "
                               f"{first_path}; analyze the runs again with one --bootstrap")
        missing = [n for n in (*CURVES, "lattice_seed") if n not in stats["per_realisation"]]
        if missing:
            raise RunFileError(f"{path}: holds no per-realisation {', '.join(missing)} (written before commit 3843f67 "
                               "of 2026-12-24?); analyze its run files again to pool it")
        for seed in stats["per_realisation"]["lattice_seed"]:
            if int(seed) in seen:
                raise RunFileError(f"{path}: the realisation of lattice seed {int(seed)} is also in {seen[int(seed)]}; "
                                   "a realisation would count twice")
            seen[int(seed)] = path
    # the dynamic solver's version, where the files record it (statistics since 2026-12-24)
    versions = {int(s["attrs"]["solver_version"]) for s in files if "solver_version" in s["attrs"]}
    if len(versions) > 1:
        raise RunFileError(f"{', '.join(map(str, paths))}: runs of dynamic solver versions {sorted(versions)}; "
                           "only the statistics of one solver can be pooled")
    g = min(len(s["curves"]["damage"]) for s in files)
    grid = first["curves"]["damage"][:g]
    for path, stats in zip(paths, files):
        if not np.array_equal(stats["curves"]["damage"][:g], grid):
            raise RunFileError(f"{path}: its damage grid is not that of {first_path}")
    per = {name: np.concatenate([s["per_realisation"][name][:, :g] for s in files]) for name in CURVES}
    curves = curve_statistics(grid, per)
    critical = critical_from_rows(grid, per["m_av"], per["m_second"], n_boot=n_boot, seed=0)
    records = {}
    for name in RECORDS:
        if all(name in s["per_realisation"] for s in files):
            values = [s["per_realisation"][name] for s in files]
            records[name] = [str(v) for x in values for v in x] if name == "stop_reason" else np.concatenate(values)
    if all("strain" in s["per_realisation"] for s in files):
        records["strain"] = np.concatenate([s["per_realisation"]["strain"][:, :g] for s in files])
    return {"damage": grid, "curves": curves, "critical": critical, "records": records, "files": files,
            "paths": paths, "step": step, "solver_version": versions.pop() if versions else None}


def write_pooled_stats(paths, output) -> dict:
    """Pool ``paths`` (``pool_stats``) and write the result atomically as a statistics file at
    ``output``; returns what ``pool_stats`` returned. The run files it records are the inputs', in
    order, relative to ``output``'s folder: where a run file is here (``resolve_source``), the path
    to it, otherwise its name (the runs stayed where the jobs ran; copied beside the pooled file,
    they are found)."""
    pooled = pool_stats(paths)
    files, output = pooled["files"], Path(output)
    first = files[0]["attrs"]
    params = json.loads(attr_text(first["params_json"]))
    params["samples"] = int(pooled["curves"].samples)
    base = os.path.dirname(os.path.realpath(output))

    def recorded(stats_path, attrs, source):
        run = resolve_source(stats_path, source, attrs)
        if run.is_file():
            try:
                return os.path.relpath(os.path.realpath(run), base)
            except ValueError:  # no relative path between them (Windows drives)
                pass
        return os.path.basename(source)

    sources, excluded = [], []
    for path, stats in zip(pooled["paths"], files):
        attrs = stats["attrs"]
        own = [recorded(path, attrs, x) for x in json.loads(attr_text(attrs.get("sources_json", "[]")))]
        sources += own
        # "RUNFILE:REALISATION" where the file pooled several runs, the realisation alone where one
        for entry in json.loads(attr_text(attrs.get("excluded_json", "[]"))):
            run, sep, name = entry.rpartition(":")
            excluded.append(f"{os.path.basename(run)}:{name}" if sep
                            else f"{os.path.basename((own or ['?'])[0])}:{entry}")
    with atomic_h5(output, STATS_FORMAT, STATS_VERSION) as f:
        f.attrs["source"] = sources[0] if sources else ""
        f.attrs["sources_json"] = json.dumps(sources)
        f.attrs["sources_relative_to"] = "statistics folder"
        f.attrs["pooled_from_json"] = json.dumps([p.name for p in pooled["paths"]])
        f.attrs["source_mode"] = attr_text(first.get("source_mode", "simulation"))
        if pooled["solver_version"] is not None:
            f.attrs["solver_version"] = pooled["solver_version"]
        f.attrs["params_json"] = json.dumps(params, sort_keys=True)
        for key in ("radius", "adhesion", "delta"):
            f.attrs[key] = params.get(key, np.nan)
        f.attrs["samples"] = params["samples"]
        f.attrs["excluded_json"] = json.dumps(excluded)
        f.attrs["step"] = pooled["step"]
        f.attrs["shrinkwarp_version"] = __version__
        f.attrs["distributions_note"] = NO_DISTRIBUTIONS
        write_body(f, pooled["curves"], pooled["records"], pooled["critical"], [])
    return pooled
