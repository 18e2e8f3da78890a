"""Model: the static description of K realisations, flat in one set of device arrays.

Realisation k owns cells ``sample_cell_start[k]:sample_cell_start[k+1]`` and beams
``sample_beam_start[k]:sample_beam_start[k+1]``. Beam endpoint indices are global, so kernels
never need to know that samples exist; per-sample scalars are reached through ``cell_sample``. Nothing in a Model changes during a run: broken beams are flags in State.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .device import init_warp
from .params import Params
from .timestep import omega_max_bound

__all__ = ["Model", "build_model", "SampleInfo"]


@dataclass(frozen=True)
class SampleInfo:
    """Per-realisation scalars fixed when the model is built (host side, float64)."""

    index: int
    lattice_seed: int
    num_cells: int
    num_beams: int
    mean_beam_stiffness: float
    substrate_stiffness: float
    omega_max: float
    dt: float
    max_broken: int
    max_load_step: int
    snapshot_broken: tuple[int, ...]


class Model:
    """Static arrays of a batch of realisations on one Warp device.

    Cell arrays (length N, all samples): ``cell_sample`` (int32), ``cell_mass`` (rho h A),
    ``cell_inertia`` (polar moment J about the centroid), ``cell_radius`` (largest vertex distance
    from the centroid, for the contact bounding test), ``cell_beam_start`` (N+1, CSR offsets of
    the cell's beam ends), ``cell_vertex_start`` (N+1) and ``vertex_local`` (vertices relative to
    the rest centroid, counter-clockwise).

    End arrays (length 2 N_B, in CSR order): ``cell_beam_entry`` (``2 b + end``; end 0: the cell is
    the beam's i, 1: its j) and ``end_geometry`` (vec3: the beam's rest vector c_j - c_i and its
    width S0), so that a cell reads its beams' constants contiguously; l0 is the length of the rest
    vector, D_b = E S0 h / l0 and 2 E I / l0 with I = h S0^3 / 12 follow from S0 and l0.

    Beam arrays (length N_B): ``beam_cells`` (N_B, 2), ``beam_rest_vector`` (c_j - c_i, whose
    length is l0), ``beam_edge_normal`` (unit normal of the shared edge at rest, from
    i to j: the separating axis tried first by the contact test), ``beam_edge_midpoint`` (midpoint
    of that edge relative to c_i: the origin of the contact computation).

    Sample arrays (length K): ``sample_cell_offset`` (K+1, first cell of each sample), ``sample_dt``, ``sample_substrate`` (D_s), ``sample_rate_dt``
    (s dt, the strain per loading step), ``sample_max_broken`` (beams broken at d_max),
    ``sample_max_load_step`` (loading steps to eps_max), ``sample_snapshot_damage`` (K, S)
    (beam counts at the snapshot damages).
    """

    def __init__(self, lattices, params: Params, samples: list[SampleInfo], arrays: dict, device):
        self.lattices = list(lattices)
        self.params = params
        self.samples = samples
        self.device = device
        self.scalar = wp.float64 if params.precision == "float64" else wp.float32
        self.vec2 = wp.types.vector(2, self.scalar)
        self.num_samples = len(samples)
        self.sample_cell_start = np.concatenate([[0], np.cumsum([s.num_cells for s in samples])])
        self.sample_beam_start = np.concatenate([[0], np.cumsum([s.num_beams for s in samples])])
        self.num_cells = int(self.sample_cell_start[-1])
        self.num_beams = int(self.sample_beam_start[-1])
        self.num_snapshots = len(params.snapshot_damages)
        self.host = arrays
        for name, (values, dtype) in arrays.items():
            setattr(self, name, wp.array(values, dtype=dtype, device=device))

    def cell_slice(self, k: int) -> slice:
        return slice(int(self.sample_cell_start[k]), int(self.sample_cell_start[k + 1]))

    def beam_slice(self, k: int) -> slice:
        return slice(int(self.sample_beam_start[k]), int(self.sample_beam_start[k + 1]))


def _incident_beams(num_cells: int, beam_cells: np.ndarray):
    """CSR of the beams of each cell, entries 2 b + end, sorted by (cell, beam index)."""
    nb = len(beam_cells)
    cells = beam_cells.T.ravel()  # all i-ends, then all j-ends
    entry = np.concatenate([2 * np.arange(nb), 2 * np.arange(nb) + 1])
    order = np.lexsort((entry >> 1, cells))
    start = np.zeros(num_cells + 1, dtype=np.int64)
    np.add.at(start, cells + 1, 1)
    return np.cumsum(start), entry[order]


def build_model(lattices, params: Params, *, lattice_seeds=None, omega_max=None, device=None) -> Model:
    """Move a list of lattices (one per realisation) to the device as one flat Model.

    The substrate stiffness of realisation k is ``params.adhesion`` times its own <D_b>, and its
    time step is ``params.dt`` or ``params.c_dt / omega_max`` of its own lattice, so a
    realisation behaves the same whatever else is in the batch. ``omega_max`` may be given when
    it was computed already (``shrinkwarp.run.build_lattices`` does it in parallel).
    """
    init_warp()
    device = wp.get_device(device if device is not None else params.device)
    np_scalar = np.float64 if params.precision == "float64" else np.float32
    scalar = wp.float64 if params.precision == "float64" else wp.float32
    vec2 = wp.types.vector(2, scalar)
    if lattice_seeds is None:
        lattice_seeds = [lat.seed for lat in lattices]

    samples = []
    parts = {name: [] for name in _ARRAY_NAMES}
    cell_offset = 0
    beam_offset = 0
    vertex_offset = 0
    for k, lat in enumerate(lattices):
        mean_db = float(lat.mean_beam_stiffness)
        d_s = params.adhesion * mean_db
        omega = omega_max[k] if omega_max is not None else omega_max_bound(lat, d_s)
        dt = params.dt if params.dt is not None else params.c_dt / omega
        nb = lat.num_beams
        samples.append(
            SampleInfo(
                index=params.first_sample + k,
                lattice_seed=int(lattice_seeds[k]),
                num_cells=lat.num_cells,
                num_beams=nb,
                mean_beam_stiffness=mean_db,
                substrate_stiffness=d_s,
                omega_max=omega,
                dt=float(dt),
                # a lattice without beams (a test oscillator) never stops on damage
                max_broken=int(math.ceil(params.d_max * nb - 1e-9)) if nb else np.iinfo(np.int32).max,
                max_load_step=int(math.ceil(params.eps_max / (params.rate * dt) - 1e-9)),
                snapshot_broken=tuple(int(math.ceil(d * nb - 1e-9)) for d in params.snapshot_damages),
            )
        )
        n = lat.num_cells
        start, entry = _incident_beams(n, lat.beam_cells)
        centroid = lat.cell_centroid
        vstart = lat.cell_vertex_start
        owner = np.repeat(np.arange(n), np.diff(vstart))
        local = lat.vertex_position - centroid[owner]
        radius = np.zeros(n)
        np.maximum.at(radius, owner, np.hypot(local[:, 0], local[:, 1]))
        parts["cell_sample"].append(np.full(n, k))
        parts["cell_mass"].append(lat.cell_area)
        parts["cell_inertia"].append(lat.cell_inertia)
        parts["cell_radius"].append(radius * (1.0 + 1e-6))
        parts["cell_beam_start"].append(start[:-1] + 2 * beam_offset)
        parts["cell_beam_entry"].append(entry + 2 * beam_offset)
        parts["cell_vertex_start"].append(vstart[:-1] + vertex_offset)
        parts["vertex_local"].append(local)
        parts["beam_cells"].append(lat.beam_cells + cell_offset)
        parts["beam_rest_vector"].append(centroid[lat.beam_cells[:, 1]] - centroid[lat.beam_cells[:, 0]])
        # per end, in CSR order: the beam's rest vector (i -> j) and width S0 (D_b and 2EI/l0 follow)
        b_of_entry = entry >> 1
        rest = centroid[lat.beam_cells[:, 1]] - centroid[lat.beam_cells[:, 0]]
        parts["end_geometry"].append(np.column_stack([rest[b_of_entry], lat.beam_width[b_of_entry]]))
        parts["beam_edge_normal"].append(_edge_normals(lat))
        parts["beam_edge_midpoint"].append(lat.beam_edge.mean(axis=1) - centroid[lat.beam_cells[:, 0]])
        cell_offset += n
        beam_offset += nb
        vertex_offset += len(local)

    arrays = {}
    for name, (np_type, wp_type) in _ARRAY_NAMES.items():
        values = np.concatenate(parts[name])
        if name in ("cell_beam_start", "cell_vertex_start"):
            total = 2 * beam_offset if name == "cell_beam_start" else vertex_offset
            values = np.concatenate([values, [total]])
        np_type = np_scalar if np_type is None else np_type
        wp_type = {"scalar": scalar, "vec2": vec2, "vec3": wp.types.vector(3, scalar)}.get(wp_type, wp_type)
        arrays[name] = (np.ascontiguousarray(values, dtype=np_type), wp_type)

    arrays["sample_cell_offset"] = (np.concatenate([[0], np.cumsum([s.num_cells for s in samples])]).astype(np.int32), wp.int32)
    arrays["sample_dt"] = (np.array([s.dt for s in samples], dtype=np_scalar), scalar)
    arrays["sample_substrate"] = (np.array([s.substrate_stiffness for s in samples], dtype=np_scalar), scalar)
    arrays["sample_rate_dt"] = (np.array([params.rate * s.dt for s in samples], dtype=np_scalar), scalar)
    # a cell that moved farther than twice the free shrinkage of the whole sample has diverged
    limits = [2.0 * params.eps_max * float(np.max(np.linalg.norm(lat.cell_centroid, axis=1))) + 1.0 for lat in lattices]
    arrays["sample_u_limit"] = (np.array(limits, dtype=np_scalar), scalar)
    arrays["sample_max_broken"] = (np.array([s.max_broken for s in samples], dtype=np.int32), wp.int32)
    arrays["sample_max_load_step"] = (np.array([s.max_load_step for s in samples], dtype=np.int32), wp.int32)
    snap = np.array([s.snapshot_broken for s in samples], dtype=np.int32).reshape(len(samples), -1)
    if snap.shape[1] == 0:
        snap = np.full((len(samples), 1), np.iinfo(np.int32).max, dtype=np.int32)  # never reached
    arrays["sample_snapshot_damage"] = (snap, wp.int32)
    return Model(lattices, params, samples, arrays, device)


# name -> (numpy dtype or None for the run's float type, warp dtype or "scalar"/"vec2")
_ARRAY_NAMES = {
    "cell_sample": (np.int32, wp.int32),
    "cell_mass": (None, "scalar"),
    "cell_inertia": (None, "scalar"),
    "cell_radius": (None, "scalar"),
    "cell_beam_start": (np.int32, wp.int32),
    "cell_beam_entry": (np.int32, wp.int32),
    "cell_vertex_start": (np.int32, wp.int32),
    "vertex_local": (None, "vec2"),
    "beam_cells": (np.int32, wp.int32),
    "beam_rest_vector": (None, "vec2"),
    "end_geometry": (None, "vec3"),
    "beam_edge_normal": (None, "vec2"),
    "beam_edge_midpoint": (None, "vec2"),
}


def _edge_normals(lat) -> np.ndarray:
    """Unit normal of each beam's shared Voronoi edge at rest, oriented from cell i to cell j."""
    edge = lat.beam_edge[:, 1] - lat.beam_edge[:, 0]
    normal = np.stack([-edge[:, 1], edge[:, 0]], axis=1)
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    r0 = lat.cell_centroid[lat.beam_cells[:, 1]] - lat.cell_centroid[lat.beam_cells[:, 0]]
    return normal * np.sign(np.sum(normal * r0, axis=1))[:, None]
