"""Tests of shrinkwarp.lattice against MODEL.md section 1 and independent polygon formulas."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from shrinkwarp.lattice import Lattice, _fan_moments, build_lattice

ARRAY_FIELDS = (
    "cell_generator", "cell_centroid", "cell_area", "cell_inertia", "cell_vertex_start",
    "vertex_position", "beam_cells", "beam_rest_length", "beam_width", "beam_angle", "beam_edge",
)


@pytest.fixture(scope="module")
def lat() -> Lattice:
    return build_lattice(12.0, delta=1.0, seed=3)


def _next_vertex(start: np.ndarray) -> np.ndarray:
    """Index of the following vertex of the same cell (cyclic) for every stored vertex."""
    idx = np.arange(start[-1])
    nxt = idx + 1
    nxt[start[1:] - 1] = start[:-1]
    return nxt


def _shoelace(start: np.ndarray, pos: np.ndarray):
    """Signed area, centroid and polar moment about the centroid of each CSR polygon.

    Standard shoelace sums over the edges, taken relative to each polygon's first vertex.
    """
    n = start.size - 1
    cell = np.repeat(np.arange(n), np.diff(start))
    ref = pos[start[:-1]][cell]
    p = pos - ref
    q = pos[_next_vertex(start)] - ref
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    area = 0.5 * np.bincount(cell, cross, n)
    cx = np.bincount(cell, (p[:, 0] + q[:, 0]) * cross, n) / (6 * area)
    cy = np.bincount(cell, (p[:, 1] + q[:, 1]) * cross, n) / (6 * area)
    polar = np.bincount(
        cell,
        cross * (p[:, 0] ** 2 + p[:, 0] * q[:, 0] + q[:, 0] ** 2
                 + p[:, 1] ** 2 + p[:, 1] * q[:, 1] + q[:, 1] ** 2),
        n,
    ) / 12.0
    centroid = np.column_stack([cx, cy])
    inertia = polar - area * (cx**2 + cy**2)
    return area, centroid + pos[start[:-1]], inertia


# --------------------------------------------------------------------------- inputs, determinism


def test_deterministic():
    a = build_lattice(7.5, delta=0.7, seed=11)
    b = build_lattice(7.5, delta=0.7, seed=11)
    for name in ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    c = build_lattice(7.5, delta=0.7, seed=12)
    assert not np.array_equal(a.cell_generator[:10], c.cell_generator[:10])
    assert (a.radius, a.delta, a.seed) == (7.5, 0.7, 11)


def test_arrays_read_only_and_typed(lat):
    for name in ARRAY_FIELDS:
        arr = getattr(lat, name)
        assert not arr.flags.writeable, name
        assert arr.dtype == (np.int64 if name in ("cell_vertex_start", "beam_cells") else np.float64)
    with pytest.raises(ValueError):
        lat.cell_area[0] = 2.0


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(radius=0.0), "radius"),
        (dict(radius=-1.0), "radius"),
        (dict(radius=math.inf), "radius"),
        (dict(radius=math.nan), "radius"),
        (dict(radius="5"), "radius"),
        (dict(radius=5, delta=0.0), "delta"),
        (dict(radius=5, delta=1.5), "delta"),
        (dict(radius=5, delta=math.nan), "delta"),
        (dict(radius=5, seed=-1), "seed"),
        (dict(radius=5, seed=1.5), "seed"),
        (dict(radius=5, margin=2), "margin"),
        (dict(radius=5, margin=3.0), "margin"),
    ],
)
def test_validation(kwargs, word):
    radius = kwargs.pop("radius")
    with pytest.raises(ValueError, match=word):
        build_lattice(radius, **kwargs)


def test_larger_margin():
    lt = build_lattice(6.0, seed=1, margin=5)
    assert np.hypot(*lt.cell_generator.T).max() <= 6.0
    assert abs(lt.num_cells / (math.pi * 36.0) - 1) < 0.1


# --------------------------------------------------------------------------- cells


def test_generators_within_radius_and_count(lat):
    r = np.hypot(*lat.cell_generator.T)
    assert r.max() <= lat.radius
    assert abs(lat.num_cells / (math.pi * lat.radius**2) - 1) < 0.05
    # Cells are in row-major plaquette order: y of the plaquette, then x.
    plaquette = np.floor(lat.cell_generator).astype(np.int64)
    order = np.lexsort((plaquette[:, 0], plaquette[:, 1]))
    np.testing.assert_array_equal(order, np.arange(lat.num_cells))


def test_every_generator_is_in_its_plaquette_square():
    delta = 0.4
    lt = build_lattice(8.0, delta=delta, seed=5)
    offset = lt.cell_generator - np.floor(lt.cell_generator) - 0.5
    assert np.abs(offset).max() <= delta / 2


def test_polygons_convex_ccw(lat):
    start, pos = lat.cell_vertex_start, lat.vertex_position
    assert start[0] == 0 and start[-1] == lat.num_vertices
    assert np.diff(start).min() >= 3
    nxt = _next_vertex(start)
    e1 = pos[nxt] - pos
    e2 = pos[nxt[nxt]] - pos[nxt]
    turn = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    assert turn.min() >= -1e-12
    area, _, _ = _shoelace(start, pos)
    assert area.min() > 0


def test_moments_match_shoelace(lat):
    area, centroid, inertia = _shoelace(lat.cell_vertex_start, lat.vertex_position)
    np.testing.assert_allclose(lat.cell_area, area, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lat.cell_centroid, centroid, rtol=0, atol=1e-11)
    np.testing.assert_allclose(lat.cell_inertia, inertia, rtol=1e-10, atol=1e-12)
    assert lat.total_mass == pytest.approx(area.sum(), rel=1e-13)


def test_unit_square_by_hand():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) + [3.0, -7.0]
    area, centroid, inertia = _shoelace(np.array([0, 4]), square)
    assert area[0] == pytest.approx(1.0)
    np.testing.assert_allclose(centroid[0], [3.5, -6.5])
    assert inertia[0] == pytest.approx(1.0 / 6.0)

    # The fan used by build_lattice, with an off-centre apex and edges in mixed directions.
    va = square[[0, 2, 2, 0]]
    vb = square[[1, 1, 3, 3]]
    area, centroid, inertia = _fan_moments(np.zeros(4, int), np.array([[3.3, -6.4]]), va, vb)
    assert area[0] == pytest.approx(1.0)
    np.testing.assert_allclose(centroid[0], [3.5, -6.5])
    assert inertia[0] == pytest.approx(1.0 / 6.0)


def test_cells_tile_without_gaps_or_overlaps(lat):
    # Every point well inside the sample lies in exactly one polygon: its nearest generator's.
    rng = np.random.default_rng(0)
    n_pts = 4000
    rad = (lat.radius - 2.0) * np.sqrt(rng.random(n_pts))
    ang = 2 * np.pi * rng.random(n_pts)
    pts = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
    _, cand = cKDTree(lat.cell_generator).query(pts, k=6)

    start, pos = lat.cell_vertex_start, lat.vertex_position
    nmax = np.diff(start).max()
    # Padded (N, nmax) vertex table; padding repeats the last vertex (a zero-length edge).
    col = np.minimum(start[:-1, None] + np.arange(nmax), start[1:, None] - 1)
    poly = pos[col]
    valid = np.arange(nmax) < np.diff(start)[:, None]
    nxt_col = np.where(np.arange(nmax) + 1 < np.diff(start)[:, None],
                       np.arange(nmax) + 1, 0)

    v0 = poly[cand]                                         # (P, k, nmax, 2)
    v1 = np.take_along_axis(poly[cand], nxt_col[cand][..., None], axis=2)
    d = pts[:, None, None, :] - v0
    e = v1 - v0
    side = e[..., 0] * d[..., 1] - e[..., 1] * d[..., 0]
    inside = np.all((side > -1e-12) | ~valid[cand], axis=2)  # (P, k), edges included
    strictly = np.all((side > 1e-9) | ~valid[cand], axis=2)
    assert inside[:, 0].all(), "a point is outside its nearest generator's cell"
    assert strictly.sum(axis=1).max() <= 1, "overlapping polygons"

    # And the union of the polygons has the area of the sum of the cells.
    area, _, _ = _shoelace(start, pos)
    assert lat.cell_area.sum() == pytest.approx(area.sum(), rel=1e-12)


def test_nearly_square_cells():
    lt = build_lattice(8.0, delta=1e-3, seed=2)
    np.testing.assert_allclose(lt.cell_area, 1.0, atol=5e-3)
    np.testing.assert_allclose(lt.cell_inertia, 1.0 / 6.0, atol=2e-3)
    np.testing.assert_allclose(lt.cell_centroid, lt.cell_generator, atol=2e-3)
    # Axis neighbours: wide edges, unit length; diagonal ones: vanishing edges (kept), l0 ~ sqrt 2.
    wide = lt.beam_width > 0.5
    np.testing.assert_allclose(lt.beam_rest_length[wide], 1.0, atol=5e-3)
    np.testing.assert_allclose(lt.beam_width[wide], 1.0, atol=5e-3)
    np.testing.assert_allclose(lt.beam_rest_length[~wide], math.sqrt(2.0), atol=5e-3)
    assert lt.beam_width[~wide].max() < 1e-2
    np.testing.assert_allclose(np.abs(np.cos(2 * lt.beam_angle[wide])), 1.0, atol=1e-4)


def test_cell_vertices_accessor(lat):
    i = lat.num_cells // 2
    v = lat.cell_vertices(i)
    np.testing.assert_array_equal(
        v, lat.vertex_position[lat.cell_vertex_start[i] : lat.cell_vertex_start[i + 1]]
    )
    with pytest.raises(IndexError):
        lat.cell_vertices(lat.num_cells)


# --------------------------------------------------------------------------- beams


def test_beam_ordering_and_uniqueness(lat):
    i, j = lat.beam_cells.T
    assert np.all(i < j)
    assert np.all((np.diff(i) > 0) | ((np.diff(i) == 0) & (np.diff(j) > 0)))
    assert i.min() >= 0 and j.max() < lat.num_cells


def test_beam_geometry(lat):
    i, j = lat.beam_cells.T
    chord = lat.cell_centroid[j] - lat.cell_centroid[i]
    np.testing.assert_allclose(lat.beam_rest_length, np.hypot(*chord.T), rtol=1e-14)
    edge = lat.beam_edge
    np.testing.assert_allclose(lat.beam_width, np.hypot(*(edge[:, 1] - edge[:, 0]).T), rtol=1e-14)
    np.testing.assert_allclose(lat.beam_angle, np.arctan2(chord[:, 1], chord[:, 0]), atol=1e-15)
    assert np.all((lat.beam_angle > -np.pi) & (lat.beam_angle <= np.pi))
    np.testing.assert_allclose(lat.beam_stiffness, lat.beam_width / lat.beam_rest_length)
    np.testing.assert_allclose(lat.beam_inertia, lat.beam_width**3 / 12)
    assert lat.mean_beam_stiffness == pytest.approx(lat.beam_stiffness.mean())


def test_beam_edges_are_polygon_edges(lat):
    # Edge (e0, e1) of beam (i, j) is a CCW edge of cell i and, reversed, of cell j.
    start, pos = lat.cell_vertex_start, lat.vertex_position
    nxt = _next_vertex(start)
    cell = np.repeat(np.arange(lat.num_cells), np.diff(start))
    directed = {(c, *a, *b) for c, a, b in zip(cell.tolist(), pos.tolist(), pos[nxt].tolist())}
    for (i, j), (e0, e1) in zip(lat.beam_cells.tolist(), lat.beam_edge.tolist()):
        assert (i, *e0, *e1) in directed
        assert (j, *e1, *e0) in directed


def test_interior_cells_share_all_edges(lat):
    # A cell whose neighbours are all kept has one beam per polygon edge.
    degree = np.bincount(lat.beam_cells.ravel(), minlength=lat.num_cells)
    interior = np.hypot(*lat.cell_generator.T) < lat.radius - 3.0
    np.testing.assert_array_equal(degree[interior], np.diff(lat.cell_vertex_start)[interior])
    assert degree[interior].mean() == pytest.approx(6.0, abs=0.2)
    assert 2.7 < lat.num_beams / lat.num_cells < 3.0


def test_large_sample_counts():
    radius = 120.0
    lt = build_lattice(radius, seed=0)
    assert lt.num_cells == pytest.approx(math.pi * radius**2, rel=0.02)
    assert lt.total_mass == pytest.approx(math.pi * radius**2, rel=0.02)
    assert lt.num_beams == pytest.approx(3 * lt.num_cells, rel=0.02)
