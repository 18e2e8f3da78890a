"""Lean run files: a run's break logs and cell areas without its lattices' geometry and states.

A run file holds every realisation's lattice, break log, snapshots and final state: about 0.9 MB
per realisation at R = 30 and 11 MB at R = 120, so the run files of a GPU machine's jobs stay
there and are lost with it. What the analysis needs of a realisation is the cell graph of its
lattice (``beam_cells``), its cell areas (the masses), its break order and the shrinkage of each
break (for the strain records). A lean file keeps the root attributes, each realisation's
attributes, its breaks (beam as int32, step, strain as float32, the precision the statistics
keep, and mode; not time and value), its ``cell_area`` (float64, as in the run file) and a
fingerprint of its cell graph: the numbers of cells and beams and a SHA-256 of ``beam_cells``.
``load_lattice_arrays`` rebuilds the lattice from the run's radius and delta and the
realisation's lattice seed, takes its ``beam_cells`` if their hash is the recorded one, and the
file's areas: so the statistics of a lean file are those of its run file, bit for bit, wherever
the rebuilt cell graph is the run's (a NumPy or SciPy whose Voronoi construction rounds
differently may shift vertices, which the stored areas make harmless, or change the graph,
which the hash refuses).

The pattern pictures (``analyze``'s, Figs. 3 and 4 through ``figures.read_pattern``) are drawn
on the rebuilt lattice's polygons, undeformed: a lean file has no snapshots or final states. A
lean file put at a job's path counts as the finished job for ``shrinkwarp sweep`` (its results
are there).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from .io import FORMAT, FORMAT_VERSION, RunFileError, atomic_h5, attr_text, open_run

__all__ = ["LEAN_ATTR", "write_lean", "is_lean", "lattice_fingerprint", "rebuild_lattices", "load_lattice_arrays",
           "rebuilt_lattice"]

LEAN_ATTR = "lean"  # root attribute of a lean file (True)


def lattice_fingerprint(beam_cells, num_cells: int) -> dict:
    """Attributes that identify a realisation's cell graph: its sizes and a hash of beam_cells."""
    cells = np.ascontiguousarray(np.asarray(beam_cells, dtype=np.int64))
    return {"lattice_num_cells": int(num_cells), "lattice_num_beams": len(cells),
            "lattice_topology_sha256": hashlib.sha256(cells.tobytes()).hexdigest()}


def is_lean(attrs) -> bool:
    return bool(attrs.get(LEAN_ATTR, False))


def write_lean(src, dst) -> Path:
    """Write the lean file of the run file ``src`` at ``dst`` (atomically); returns ``dst``."""
    dst = Path(dst)
    with open_run(src) as f:
        if is_lean(f.attrs):
            raise RunFileError(f"{src}: already a lean run file")
        with atomic_h5(dst, FORMAT, FORMAT_VERSION) as out:
            for key, value in f.attrs.items():
                if key not in ("format", "format_version", "complete", "created"):
                    out.attrs[key] = value
            out.attrs[LEAN_ATTR] = True
            out.attrs["lean_source"] = Path(src).name
            group = out.create_group("realisations")
            for name in sorted(f["realisations"]):
                g, h = f["realisations"][name], group.create_group(name)
                for key, value in g.attrs.items():
                    h.attrs[key] = value
                if "lattice" not in g or "breaks" not in g:
                    raise RunFileError(f"{src}: {g.name} has no lattice or breaks (truncated or foreign file)")
                area = g["lattice"]["cell_area"][()]
                for key, value in lattice_fingerprint(g["lattice"]["beam_cells"][()], len(area)).items():
                    h.attrs[key] = value
                h.create_group("lattice").create_dataset("cell_area", data=area, compression="gzip")
                b, c = g["breaks"], h.create_group("breaks")
                if "beam" in b and b["beam"].size and int(b["beam"][()].max()) > np.iinfo(np.int32).max:
                    raise RunFileError(f"{src}: {g.name} has beam indices beyond int32")
                kinds = {"beam": np.int32, "step": np.int64, "strain": np.float32, "mode": np.int8}
                for key, dtype in kinds.items():
                    if key in b:
                        values = b[key][()].astype(dtype)
                        c.create_dataset(key, data=values, compression="gzip" if values.size > 64 else None,
                                         shuffle=values.size > 64)
    return dst


def rebuild_lattices(path, root_attrs: dict, groups) -> dict:
    """The lattices of a lean file's realisation ``groups``, rebuilt from the run's radius and
    delta and each one's lattice seed (several processes where that pays, as for a run): name ->
    lattice."""
    from .run import prepare_lattices

    params = json.loads(attr_text(root_attrs.get("params_json", "{}")))
    for g in groups:
        if "lattice_seed" not in g.attrs:
            raise RunFileError(f"{path}: {g.name} records no lattice seed (not a lean file?)")
    seeds = [int(g.attrs["lattice_seed"]) for g in groups]
    built = prepare_lattices(float(params["radius"]), float(params.get("delta", 1.0)), seeds)
    return {g.name: lattice for g, (lattice, _) in zip(groups, built)}


def load_lattice_arrays(path, group, lattice) -> tuple[np.ndarray, np.ndarray]:
    """``beam_cells`` and ``cell_area`` of a lean file's realisation ``group``: the cell graph of
    ``lattice``, its lattice rebuilt from its seed (``rebuild_lattices``), checked against the
    fingerprint, and the file's cell areas."""
    a = group.attrs
    if "lattice_topology_sha256" not in a or "lattice" not in group:
        raise RunFileError(f"{path}: {group.name} records no lattice fingerprint or cell areas (not a lean file?)")
    cell_area = group["lattice"]["cell_area"][()]
    beam_cells = np.asarray(lattice.beam_cells)
    found = lattice_fingerprint(beam_cells, len(lattice.cell_area))
    same = (found["lattice_num_cells"] == int(a["lattice_num_cells"]) == len(cell_area)
            and found["lattice_num_beams"] == int(a["lattice_num_beams"])
            and found["lattice_topology_sha256"] == attr_text(a["lattice_topology_sha256"]))
    if not same:
        raise RunFileError(f"{path}: {group.name}: the lattice rebuilt here from seed {int(a['lattice_seed'])} has "
                           "not the cell graph the run had (another NumPy or SciPy?); analyse the full run file")
    return beam_cells, cell_area


def rebuilt_lattice(path, root_attrs: dict, group):
    """The lattice of one realisation ``group`` of a lean file, rebuilt from its seed and refused
    unless its cell graph is the run's (``load_lattice_arrays``): the polygons of its pictures."""
    lattice = rebuild_lattices(path, root_attrs, [group])[group.name]
    load_lattice_arrays(path, group, lattice)
    return lattice
