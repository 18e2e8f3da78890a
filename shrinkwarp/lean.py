"""Lean run files: a run's break logs without its lattices and states.

A run file holds every realisation's lattice, break log, snapshots and final state: about 0.9 MB
per realisation at R = 30 and 11 MB at R = 120, so the run files of a GPU machine's jobs stay
there and are lost with it. What the analysis needs of a realisation is its lattice, a
deterministic function of the run's radius, delta and the realisation's lattice seed, and its
break order (and the shrinkage of each break, for the strain records). A lean file keeps the
root attributes, each realisation's attributes and its breaks (beam as int32, strain as float32,
the precision the statistics keep), and a fingerprint of its lattice: the number of cells and
beams, a SHA-256 of ``beam_cells`` and the sum of ``cell_area``. ``load_lattice_arrays`` rebuilds
the lattice from the seed when the file is read and checks it against the fingerprint: the same
topology bit for bit, the same total area to 1e-12 (a lattice built by another NumPy or SciPy
may differ in the last bits of its areas; then the masses do too, and the statistics agree to
that precision instead of bit for bit).

The pictures that need snapshots or final states (the patterns of ``analyze`` and of Figs. 3 and
4) are not drawn from a lean file.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from .io import FORMAT, FORMAT_VERSION, RunFileError, atomic_h5, attr_text, open_run

__all__ = ["LEAN_ATTR", "write_lean", "is_lean", "lattice_fingerprint", "load_lattice_arrays"]

LEAN_ATTR = "lean"  # root attribute of a lean file (True)
AREA_RTOL = 1e-12


def lattice_fingerprint(beam_cells, cell_area) -> dict:
    """Attributes that identify a realisation's lattice: sizes, topology hash, total area."""
    cells = np.ascontiguousarray(np.asarray(beam_cells, dtype=np.int64))
    return {"lattice_num_cells": int(len(cell_area)), "lattice_num_beams": int(len(cells)),
            "lattice_topology_sha256": hashlib.sha256(cells.tobytes()).hexdigest(),
            "lattice_area_sum": float(np.sum(np.asarray(cell_area, dtype=np.float64)))}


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
                for key, value in lattice_fingerprint(g["lattice"]["beam_cells"][()], g["lattice"]["cell_area"][()]).items():
                    h.attrs[key] = value
                b, c = g["breaks"], h.create_group("breaks")
                kinds = {"beam": np.int32, "step": np.int64, "strain": np.float32, "mode": np.int8}
                for key, dtype in kinds.items():
                    if key in b:
                        values = b[key][()].astype(dtype)
                        c.create_dataset(key, data=values, compression="gzip" if values.size > 64 else None,
                                         shuffle=values.size > 64)
    return dst


def load_lattice_arrays(path, root_attrs: dict, group) -> tuple[np.ndarray, np.ndarray]:
    """``beam_cells`` and ``cell_area`` of a lean file's realisation ``group``: its lattice rebuilt
    from the run's radius and delta and its lattice seed, checked against its fingerprint."""
    from .lattice import build_lattice

    params = json.loads(attr_text(root_attrs.get("params_json", "{}")))
    a = group.attrs
    if "lattice_seed" not in a or "lattice_topology_sha256" not in a:
        raise RunFileError(f"{path}: {group.name} records no lattice seed or fingerprint (not a lean file?)")
    lattice = build_lattice(float(params["radius"]), delta=float(params.get("delta", 1.0)), seed=int(a["lattice_seed"]))
    beam_cells, cell_area = np.asarray(lattice.beam_cells), np.asarray(lattice.cell_area)
    found = lattice_fingerprint(beam_cells, cell_area)
    same = (found["lattice_num_cells"] == int(a["lattice_num_cells"])
            and found["lattice_num_beams"] == int(a["lattice_num_beams"])
            and found["lattice_topology_sha256"] == attr_text(a["lattice_topology_sha256"])
            and abs(found["lattice_area_sum"] - float(a["lattice_area_sum"])) <= AREA_RTOL * abs(float(a["lattice_area_sum"])))
    if not same:
        raise RunFileError(f"{path}: {group.name}: the lattice rebuilt here from seed {int(a['lattice_seed'])} is not the "
                           "one the run had (another shrinkwarp, NumPy or SciPy?); analyse the full run file")
    return beam_cells, cell_area
