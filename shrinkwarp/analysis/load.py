"""Reading run files for analysis: the fragment history of every realisation."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ..io import RunFileError, open_run
from ..lean import is_lean, load_lattice_arrays, rebuild_lattices
from ..params import saved_params
from .fragments import FragmentHistory, fragment_history

__all__ = ["JOB_PARAMS", "RunData", "load_run", "load_runs"]

# Parameters that differ between the jobs of one grid point of a sweep (shrinkwarp.sweep) without
# changing what is simulated: the realisation batch, and the GPU and graph size it ran with.
JOB_PARAMS = ("samples", "first_sample", "device", "chunk_steps")


@dataclass
class RunData:
    """What the analysis needs from a run file.

    Attributes:
        path: the file.
        attrs: root attributes (parameters, mode, versions), params_json decoded into ``params``.
        params: the run's parameters as a dict.
        histories: one FragmentHistory per realisation, in file order.
        realisations: per realisation, its attributes and the arrays the pictures need
            (beam_cells, cell_area, break order, the shrinkage of each break where the file
            records it, and the lattice group name).
        excluded: names of realisations left out because they diverged (their states after the
            divergence mean nothing).
        paths: every file the realisations come from (one, or the jobs pooled by ``load_runs``);
            each realisation's dict names its own file under ``"path"``.
    """

    path: str
    attrs: dict
    params: dict
    histories: list[FragmentHistory]
    realisations: list[dict]
    excluded: list[str]
    paths: list[str] | None = None

    def __post_init__(self):
        if self.paths is None:
            self.paths = [self.path]


def _read(group, name, path):
    if name not in group:
        raise RunFileError(f"{path}: {group.name}/{name} is missing (truncated or foreign file)")
    return group[name][()]


def load_run(path) -> RunData:
    """Open a complete run file and build the fragment history of every realisation.

    Raises RunFileError with a one-line reason for a missing, foreign, unfinished or malformed file.
    """
    with open_run(path) as f:
        attrs = {k: (v.item() if hasattr(v, "item") and np.ndim(v) == 0 else v) for k, v in f.attrs.items()}
        try:
            params = json.loads(attrs.get("params_json", "{}"))
        except json.JSONDecodeError:
            raise RunFileError(f"{path}: params_json is not valid JSON") from None
        if attrs.get("mode", "simulation") == "simulation":
            params = saved_params(params)  # fields the file predates, as its run had them
        if "realisations" not in f or len(f["realisations"]) == 0:
            raise RunFileError(f"{path}: the file holds no realisations")
        lean = is_lean(attrs)  # a lean run file (shrinkwarp.lean): break logs, lattices by seed
        kept = [f["realisations"][n] for n in sorted(f["realisations"])
                if f["realisations"][n].attrs.get("stop_reason") != "diverged"]
        rebuilt = rebuild_lattices(path, attrs, kept) if lean else {}
        histories, realisations, excluded = [], [], []
        for name in sorted(f["realisations"]):
            g = f["realisations"][name]
            if g.attrs.get("stop_reason") == "diverged":
                excluded.append(name)
                continue
            for sub in ("breaks",) if lean else ("lattice", "breaks"):
                if sub not in g:
                    raise RunFileError(f"{path}: {g.name}/{sub} is missing (truncated or foreign file)")
            if lean:  # the lattice rebuilt from its seed, checked against the file's fingerprint
                beam_cells, cell_area = load_lattice_arrays(path, g, rebuilt[g.name])
            else:
                beam_cells = _read(g["lattice"], "beam_cells", path)
                cell_area = _read(g["lattice"], "cell_area", path)
            order = _read(g["breaks"], "beam", path)
            # the shrinkage of each break (NaN in percolation files; older files may lack it)
            strain = g["breaks"]["strain"][()] if "strain" in g["breaks"] else None
            try:
                history = fragment_history(beam_cells, cell_area, order)
            except (ValueError, IndexError) as exc:
                raise RunFileError(f"{path}: {g.name}: inconsistent break log ({exc})") from None
            histories.append(history)
            realisations.append(
                {
                    "name": name,
                    "attrs": dict(g.attrs),
                    "beam_cells": beam_cells,
                    "cell_area": cell_area,
                    "break_order": order,
                    "break_strain": strain,
                    "path": str(path),
                }
            )
    if not histories:
        raise RunFileError(f"{path}: every realisation diverged; nothing to analyse")
    return RunData(path=str(path), attrs=attrs, params=params, histories=histories, realisations=realisations,
                   excluded=excluded)


def load_runs(paths) -> RunData:
    """Pool the run files of one grid point (the jobs of a sweep) into one ensemble.

    The files must hold the same system: equal mode and parameters apart from ``JOB_PARAMS``,
    and no realisation twice (checked by lattice seed). The pooled ``params`` are the first file's
    with ``samples`` the total; ``path`` is the first file, ``paths`` all of them, in the order
    given. Raises RunFileError naming the files and the first parameter that differs.
    """
    paths = [paths] if isinstance(paths, (str, bytes)) or not hasattr(paths, "__iter__") else list(paths)
    if not paths:
        raise RunFileError("no run files to pool")
    runs = [load_run(p) for p in paths]
    first = runs[0]
    if len(runs) == 1:
        return first

    def system(run):
        return {k: v for k, v in run.params.items() if k not in JOB_PARAMS}, run.attrs.get("mode", "simulation")

    ref_params, ref_mode = system(first)
    seen = {}
    for run in runs:
        params, mode = system(run)
        if mode != ref_mode:
            raise RunFileError(f"{run.path}: a {mode} run cannot be pooled with the {ref_mode} run {first.path}")
        for key in sorted(set(params) | set(ref_params)):
            if params.get(key) != ref_params.get(key):
                raise RunFileError(f"{run.path}: {key} = {params.get(key)!r} differs from {ref_params.get(key)!r} "
                                   f"in {first.path}; only the jobs of one grid point can be pooled")
        for real in run.realisations:
            seed = real["attrs"].get("lattice_seed")
            if seed is not None and int(seed) in seen:
                raise RunFileError(f"{run.path}: realisation {real['name']} (lattice seed {int(seed)}) is also in "
                                   f"{seen[int(seed)]}; a realisation would count twice")
            if seed is not None:
                seen[int(seed)] = run.path
    params = dict(first.params, samples=sum(len(r.histories) for r in runs))
    return RunData(
        path=first.path,
        attrs=first.attrs,
        params=params,
        histories=[h for r in runs for h in r.histories],
        realisations=[x for r in runs for x in r.realisations],
        excluded=[f"{r.path}:{name}" for r in runs for name in r.excluded],
        paths=[p for r in runs for p in r.paths],
    )
