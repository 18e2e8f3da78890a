"""Voronoi lattice of a circular sample: the quenched disorder of one realisation.

Implements MODEL.md section 1 ("Lattice"). A square lattice of spacing 1 covers the disk of
radius ``R`` centred on a lattice vertex (the origin) plus a margin of at least 3 plaquettes. Each
plaquette receives one Voronoi base point, drawn uniformly in a square of side ``delta`` centred
in the plaquette (Moukarzel & Herrmann 1992). The Voronoi tessellation of all base points
(``scipy.spatial.Voronoi``) is computed and the cells whose base point lies within distance ``R``
of the origin are kept, unclipped: they are the circular sample.

Per kept cell the module computes the polygon (vertices in counter-clockwise order), its area
``A_i`` (= mass ``m_i``, since ``rho = h = 1``), its centroid ``c_i`` and its polar moment of
inertia about the centroid ``J_i = integral |r - c_i|^2 dA``. A beam joins every pair of kept
cells that share a Voronoi edge, with rest length ``l0 = |c_j - c_i|`` (centroid distance, not
base-point distance), width ``S0`` = length of the shared edge and rest angle ``alpha0`` = angle
of ``c_j - c_i``. With ``E = h = 1`` the axial stiffness is ``D_b = S0 / l0`` and the bending
second moment is ``I = S0**3 / 12``. Very short edges are kept, as the model requires.

Units: lengths in lattice spacings, areas and masses in (lattice spacing)^2, moments of inertia
in (lattice spacing)^4 (all with ``rho = h = E = 1``).

Choices the model leaves open, written down here:

* Plaquettes are the unit squares ``[kx, kx + 1] x [ky, ky + 1]`` with
  ``-n <= kx, ky < n`` and ``n = ceil(R) + margin``; they are visited in row-major order
  (``ky`` outer, ``kx`` inner). Base points are drawn for every plaquette in that order with
  ``np.random.default_rng(seed)``, so a lattice is a pure function of ``(radius, delta, seed,
  margin)``, and cells are numbered in the same order.
* "Within distance R" is ``|p| <= R``.
* The margin of 3 plaquettes makes every kept cell bounded: each plaquette holds a base point,
  so no empty circle of the Delaunay triangulation has a radius above ``sqrt(2)`` and the cells
  of the sample depend only on base points within ``R + 2 sqrt(2) < R + 3`` of the origin. This
  is checked, not assumed.
* Each beam's edge is stored with its endpoints ordered counter-clockwise around the
  lower-numbered cell ``i``.
"""

from __future__ import annotations

import math
import numbers
import operator
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Voronoi

__all__ = ["Lattice", "build_lattice"]


@dataclass(frozen=True, eq=False)
class Lattice:
    """The cells and beams of one realisation (MODEL.md section 1).

    All arrays are read-only when built by :func:`build_lattice`. ``N`` is the number of cells,
    ``V`` the total number of polygon vertices over all cells (a Voronoi vertex shared by three
    cells is stored three times), ``NB`` the number of beams.

    Attributes:
        radius: Sample radius ``R`` in lattice spacings.
        delta: Disorder parameter, side of the square in which each base point is drawn
            (0 < delta <= 1, lattice spacings).
        seed: Seed of ``np.random.default_rng`` that drew the base points.
        cell_generator: ``(N, 2)`` float64, Voronoi base point of each cell (lattice spacings).
        cell_centroid: ``(N, 2)`` float64, centroid ``c_i`` of each polygon (lattice spacings).
        cell_area: ``(N,)`` float64, polygon area ``A_i`` (lattice spacings^2); also the mass
            ``m_i`` since ``rho = h = 1``.
        cell_inertia: ``(N,)`` float64, polar moment ``J_i = integral |r - c_i|^2 dA`` about the
            centroid (lattice spacings^4); also the rotational inertia since ``rho = h = 1``.
        cell_vertex_start: ``(N + 1,)`` int64 CSR offsets: the vertices of cell ``i`` are
            ``vertex_position[cell_vertex_start[i]:cell_vertex_start[i + 1]]``.
        vertex_position: ``(V, 2)`` float64 absolute vertex positions (lattice spacings), each
            cell's vertices in counter-clockwise order.
        beam_cells: ``(NB, 2)`` int64 cell indices ``(i, j)`` with ``i < j``, rows sorted
            lexicographically.
        beam_rest_length: ``(NB,)`` float64, ``l0 = |c_j - c_i|`` (lattice spacings).
        beam_width: ``(NB,)`` float64, ``S0`` = length of the shared Voronoi edge (lattice
            spacings).
        beam_angle: ``(NB,)`` float64, ``alpha0 = atan2`` of ``c_j - c_i``, in ``(-pi, pi]``
            (radians).
        beam_edge: ``(NB, 2, 2)`` float64, the two endpoints of the shared edge (lattice
            spacings), ``beam_edge[b, k]`` being endpoint ``k``; ordered counter-clockwise around
            cell ``i``.
    """

    radius: float
    delta: float
    seed: int
    cell_generator: np.ndarray
    cell_centroid: np.ndarray
    cell_area: np.ndarray
    cell_inertia: np.ndarray
    cell_vertex_start: np.ndarray
    vertex_position: np.ndarray
    beam_cells: np.ndarray
    beam_rest_length: np.ndarray
    beam_width: np.ndarray
    beam_angle: np.ndarray
    beam_edge: np.ndarray

    def __post_init__(self) -> None:
        # A Lattice may also be rebuilt from a file; catch inconsistent arrays at once.
        n = self.cell_generator.shape[0]
        nb = self.beam_cells.shape[0]
        expected = {
            "cell_generator": (n, 2),
            "cell_centroid": (n, 2),
            "cell_area": (n,),
            "cell_inertia": (n,),
            "cell_vertex_start": (n + 1,),
            "vertex_position": (int(self.cell_vertex_start[-1]), 2),
            "beam_cells": (nb, 2),
            "beam_rest_length": (nb,),
            "beam_width": (nb,),
            "beam_angle": (nb,),
            "beam_edge": (nb, 2, 2),
        }
        for name, shape in expected.items():
            actual = getattr(self, name).shape
            if actual != shape:
                raise ValueError(f"Lattice.{name} has shape {actual}, expected {shape}")

    @property
    def num_cells(self) -> int:
        """Number of cells ``N``."""
        return int(self.cell_area.shape[0])

    @property
    def num_beams(self) -> int:
        """Number of beams ``N_B``."""
        return int(self.beam_cells.shape[0])

    @property
    def num_vertices(self) -> int:
        """Total number ``V`` of stored polygon vertices (shared vertices counted per cell)."""
        return int(self.vertex_position.shape[0])

    @property
    def total_mass(self) -> float:
        """Total mass ``M0 = sum_i A_i`` (lattice spacings^2, ``rho = h = 1``)."""
        return float(self.cell_area.sum())

    @property
    def beam_stiffness(self) -> np.ndarray:
        """``(NB,)`` axial stiffness ``D_b = E S0 h / l0 = S0 / l0`` (units of E h)."""
        return self.beam_width / self.beam_rest_length

    @property
    def beam_inertia(self) -> np.ndarray:
        """``(NB,)`` bending second moment ``I = h S0^3 / 12 = S0^3 / 12`` (lattice spacings^4)."""
        return self.beam_width**3 / 12.0

    @property
    def mean_beam_stiffness(self) -> float:
        """Mean axial stiffness ``<D_b>`` over the beams of this realisation."""
        return float(self.beam_stiffness.mean())

    def cell_vertices(self, i: int) -> np.ndarray:
        """Vertices of cell ``i``.

        Args:
            i: Cell index, ``0 <= i < num_cells``.

        Returns:
            ``(n_i, 2)`` float64 view of the absolute vertex positions (lattice spacings), in
            counter-clockwise order.

        Raises:
            IndexError: If ``i`` is out of range.
        """
        i = operator.index(i)
        if not 0 <= i < self.num_cells:
            raise IndexError(f"cell index {i} out of range [0, {self.num_cells})")
        return self.vertex_position[self.cell_vertex_start[i] : self.cell_vertex_start[i + 1]]


def build_lattice(radius: float, *, delta: float = 1.0, seed: int = 0, margin: int = 3) -> Lattice:
    """Build the Voronoi lattice of a circular sample (MODEL.md section 1).

    Args:
        radius: Sample radius ``R`` in lattice spacings, finite and > 0.
        delta: Disorder parameter, 0 < delta <= 1: side of the square, centred in each
            plaquette, in which its base point is drawn uniformly.
        seed: Non-negative integer seed of ``np.random.default_rng``.
        margin: Number of extra plaquettes beyond ``ceil(R)`` on each side, an integer >= 3.

    Returns:
        The :class:`Lattice`; a deterministic function of the arguments.

    Raises:
        ValueError: If an argument is outside its accepted range.
        RuntimeError: If a kept Voronoi cell is unbounded or missing (cannot happen with
            margin >= 3; checked anyway).
    """
    radius, delta, seed, margin = _validate(radius, delta, seed, margin)

    # Base points for every plaquette, row-major (y outer, x inner).
    half = math.ceil(radius) + margin
    corner = np.arange(-half, half, dtype=np.float64)
    corner_y, corner_x = np.meshgrid(corner, corner, indexing="ij")
    rng = np.random.default_rng(seed)
    jitter = delta * (rng.random((corner_x.size, 2)) - 0.5)
    points = np.column_stack([corner_x.ravel(), corner_y.ravel()]) + 0.5 + jitter

    kept = np.flatnonzero(np.hypot(points[:, 0], points[:, 1]) <= radius)
    num_cells = kept.size
    generators = points[kept]
    local = np.full(points.shape[0], -1, dtype=np.int64)
    local[kept] = np.arange(num_cells, dtype=np.int64)

    vor = Voronoi(points)
    vertices = vor.vertices
    ridge_cells = local[vor.ridge_points.astype(np.int64)]  # (M, 2), -1 where not kept
    ridge_vertices = np.asarray(vor.ridge_vertices, dtype=np.int64)  # (M, 2), -1 at infinity

    touches_kept = (ridge_cells >= 0).any(axis=1)
    if np.any(ridge_vertices[touches_kept] < 0):
        raise RuntimeError("a kept Voronoi cell is unbounded; the lattice margin is too small")

    # One fan triangle (generator, v_a, v_b) per (ridge, kept side): each Voronoi region is
    # convex and contains its generator, so these triangles tile it without overlap.
    side_ridge, side = np.nonzero(ridge_cells >= 0)
    owner = ridge_cells[side_ridge, side]
    va = ridge_vertices[side_ridge, 0]
    vb = ridge_vertices[side_ridge, 1]
    if np.any(np.bincount(owner, minlength=num_cells) < 3):
        raise RuntimeError("a kept Voronoi cell has fewer than 3 edges")
    area, centroid, inertia = _fan_moments(owner, generators, vertices[va], vertices[vb])

    vertex_start, vertex_position = _ordered_polygons(owner, va, vb, generators, vertices)
    beams = _beams(ridge_cells, ridge_vertices, generators, centroid, vertices)

    return Lattice(
        radius=radius,
        delta=delta,
        seed=seed,
        cell_generator=_frozen(generators),
        cell_centroid=_frozen(centroid),
        cell_area=_frozen(area),
        cell_inertia=_frozen(inertia),
        cell_vertex_start=_frozen(vertex_start),
        vertex_position=_frozen(vertex_position),
        **{name: _frozen(value) for name, value in beams.items()},
    )


def _validate(radius, delta, seed, margin) -> tuple[float, float, int, int]:
    """Check the arguments of :func:`build_lattice` and return them normalised."""
    if isinstance(radius, bool) or not isinstance(radius, numbers.Real):
        raise ValueError(f"radius must be a finite real number > 0, got {radius!r}")
    radius = float(radius)
    if not (math.isfinite(radius) and radius > 0.0):
        raise ValueError(f"radius must be a finite real number > 0, got {radius!r}")

    if isinstance(delta, bool) or not isinstance(delta, numbers.Real):
        raise ValueError(f"delta must be a real number with 0 < delta <= 1, got {delta!r}")
    delta = float(delta)
    if not 0.0 < delta <= 1.0:  # also rejects NaN
        raise ValueError(f"delta must be a real number with 0 < delta <= 1, got {delta!r}")

    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")

    if isinstance(margin, bool) or not isinstance(margin, numbers.Integral) or margin < 3:
        raise ValueError(f"margin must be an integer >= 3 (plaquettes), got {margin!r}")

    return radius, delta, int(seed), int(margin)


def _fan_moments(
    owner: np.ndarray, origin: np.ndarray, va: np.ndarray, vb: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area, centroid and polar moment of polygons given as fans of triangles.

    Polygon ``k`` is the union of the triangles ``(origin[k], va[t], vb[t])`` over the ``t``
    with ``owner[t] == k``; ``origin[k]`` must lie in the (convex) polygon so that the triangles
    do not overlap, and each edge may be given in either direction. Moments are accumulated
    relative to ``origin`` to avoid cancellation far from the coordinate origin.

    Args:
        owner: ``(T,)`` int, polygon index of each triangle.
        origin: ``(K, 2)`` float64, fan apex of each polygon.
        va: ``(T, 2)`` float64, first edge endpoint of each triangle.
        vb: ``(T, 2)`` float64, second edge endpoint of each triangle.

    Returns:
        ``area`` ``(K,)``, ``centroid`` ``(K, 2)`` (absolute) and ``inertia`` ``(K,)``, the
        polar moment ``integral |r - centroid|^2 dA``.
    """
    k = origin.shape[0]
    a = va - origin[owner]
    b = vb - origin[owner]
    tri_area = 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    # Triangle (0, a, b): first moment A (a + b) / 3, polar moment A (|a|^2 + |b|^2 + a.b) / 6.
    tri_first = tri_area[:, None] * (a + b) / 3.0
    tri_second = tri_area * (np.einsum("ij,ij->i", a, a) + np.einsum("ij,ij->i", b, b)
                             + np.einsum("ij,ij->i", a, b)) / 6.0

    area = np.bincount(owner, weights=tri_area, minlength=k)
    first = np.column_stack([np.bincount(owner, weights=tri_first[:, d], minlength=k)
                             for d in range(2)])
    second = np.bincount(owner, weights=tri_second, minlength=k)

    offset = first / area[:, None]
    centroid = origin + offset
    inertia = second - area * np.einsum("ij,ij->i", offset, offset)  # parallel-axis theorem
    return area, centroid, inertia


def _ordered_polygons(
    owner: np.ndarray, va: np.ndarray, vb: np.ndarray, generators: np.ndarray,
    vertices: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """CSR vertex lists of the kept cells, counter-clockwise.

    Each cell's Voronoi vertices are collected from its ridges (every vertex appears in two of
    them), de-duplicated, and sorted by angle around the generator, which is CCW order because
    the cell is convex and contains its generator.

    Returns:
        ``start`` ``(N + 1,)`` int64 offsets and ``position`` ``(V, 2)`` float64 vertices.
    """
    num_cells = generators.shape[0]
    num_vor_vertices = vertices.shape[0]
    key = np.unique(np.concatenate([owner * num_vor_vertices + va,
                                    owner * num_vor_vertices + vb]))
    cell, vertex = np.divmod(key, num_vor_vertices)
    rel = vertices[vertex] - generators[cell]
    order = np.lexsort((np.arctan2(rel[:, 1], rel[:, 0]), cell))

    start = np.zeros(num_cells + 1, dtype=np.int64)
    np.cumsum(np.bincount(cell, minlength=num_cells), out=start[1:])
    return start, vertices[vertex[order]]


def _beams(
    ridge_cells: np.ndarray, ridge_vertices: np.ndarray, generators: np.ndarray,
    centroid: np.ndarray, vertices: np.ndarray,
) -> dict[str, np.ndarray]:
    """Beams between kept cells that share a ridge, sorted by ``(i, j)``, as Lattice fields."""
    inner = (ridge_cells >= 0).all(axis=1)
    pair = np.sort(ridge_cells[inner], axis=1)
    order = np.lexsort((pair[:, 1], pair[:, 0]))
    pair = pair[order]
    p = vertices[ridge_vertices[inner, 0][order]]
    q = vertices[ridge_vertices[inner, 1][order]]

    # Orient each edge counter-clockwise around cell i, i.e. like cell i's polygon.
    gi = generators[pair[:, 0]]
    cross = (p[:, 0] - gi[:, 0]) * (q[:, 1] - gi[:, 1]) - (p[:, 1] - gi[:, 1]) * (q[:, 0] - gi[:, 0])
    flip = (cross < 0.0)[:, None]
    edge = np.stack([np.where(flip, q, p), np.where(flip, p, q)], axis=1)

    chord = centroid[pair[:, 1]] - centroid[pair[:, 0]]
    angle = np.arctan2(chord[:, 1], chord[:, 0])
    angle[angle == -np.pi] = np.pi  # atan2 gives -pi for dy = -0.0; the range is (-pi, pi]
    return {
        "beam_cells": pair.astype(np.int64),
        "beam_rest_length": np.hypot(chord[:, 0], chord[:, 1]),
        "beam_width": np.hypot(q[:, 0] - p[:, 0], q[:, 1] - p[:, 1]),
        "beam_angle": angle,
        "beam_edge": edge,
    }


def _frozen(array: np.ndarray) -> np.ndarray:
    """Return the array C-contiguous and read-only, so a built Lattice cannot be altered in place."""
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array
