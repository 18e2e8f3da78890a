"""Contact of cells whose beam broke: repulsion proportional to the overlap area, normal to the chord."""

import numpy as np
import pytest

import reference
from helpers import beam_vectors, make_solver, set_state, strain_at


def _contact_setup(device, precision, push):
    # the rest polygons of the reference (shrunk ones: test_shrunk_outlines_match_reference)
    solver = make_solver(3.0, device=device, precision=precision, contact_outlines="rest")
    m = solver.model
    cells, centroid, r0, l0, _ = beam_vectors(solver)
    n, nb = m.num_cells, len(cells)
    solver.state.beam_break_step.assign(np.zeros(nb, dtype=np.int32))  # every beam broken
    u = np.zeros((n, 2))
    phi = np.zeros(n)
    b = int(np.argmax(m.lattices[0].beam_stiffness))  # a beam with a long shared edge
    i, j = cells[b]
    u[j] = -push * r0[b] / l0[b] + np.array([0.013, -0.007]) * push / 0.05
    phi[j] = 0.02 * push / 0.05
    set_state(solver, u, phi)
    force, torque = solver.beam_loads()
    return solver, b, i, j, u, phi, centroid, l0, force, torque


def _polygon(solver, k, centroid, u, phi):
    start = solver.model.host["cell_vertex_start"][0]
    local = solver.model.host["vertex_local"][0][start[k] : start[k + 1]].astype(np.float64)
    return reference.cell_polygon(local, centroid[k] + u[k], phi[k])


@pytest.mark.parametrize("push", [0.02, 0.05, 0.1])
def test_contact_matches_reference(device, push):
    solver, b, i, j, u, phi, centroid, l0, forces, torques = _contact_setup(device, "float64", push)
    force, torque = forces[b], torques[b]
    pi, pj = _polygon(solver, i, centroid, u, phi), _polygon(solver, j, centroid, u, phi)
    ref_f, ref_ti, ref_tj = reference.contact_force(pi, pj, centroid[i] + u[i], centroid[j] + u[j], l0[b])
    area, _, crossings = reference.polygon_overlap(pi, pj)
    assert area > 0 and len(crossings) == 2
    np.testing.assert_allclose(force, ref_f, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(torque, [ref_ti, ref_tj], rtol=1e-9, atol=1e-12)
    # magnitude E_c A_ov / l0, direction normal to the chord, pushing j away from i
    assert np.linalg.norm(force) == pytest.approx(area / l0[b], rel=1e-9)
    chord = crossings[1] - crossings[0]
    assert abs(np.dot(force, chord)) < 1e-9 * np.linalg.norm(force) * np.linalg.norm(chord)
    assert np.dot(force, centroid[j] - centroid[i]) > 0


def test_contact_float32_close_to_float64():
    s64, b, *_, f64, _ = _contact_setup("cpu", "float64", 0.05)
    *_, f32, _ = _contact_setup("cpu", "float32", 0.05)
    f64, f32 = f64[b], f32[b]
    np.testing.assert_allclose(f32, f64, rtol=2e-4)


def test_no_contact_without_overlap(device):
    solver, b, *_, force, torque = _contact_setup(device, "float64", -0.05)  # pulled apart
    assert np.all(force[b] == 0)
    assert np.all(torque[b] == 0)
    # cells at rest only touch along their shared edges: no force anywhere
    set_state(solver, np.zeros((solver.model.num_cells, 2)), np.zeros(solver.model.num_cells))
    assert np.abs(solver.beam_loads()[0]).max() < 1e-12


def test_float32_thin_overlaps():
    """Random small displacements of cells whose beams all broke: thin slivers of overlap.

    Nearly parallel crack faces make float32 crossing points uncertain along the edge; computed
    about the shared edge's midpoint the contact stays within 0.5 % of float64 for every contact
    force above 1e-5 (it was off by several percent with the cell centroid as origin).
    """
    forces = {}
    for precision in ("float32", "float64"):
        solver = make_solver(6.0, precision=precision)
        m = solver.model
        solver.state.beam_break_step.assign(np.zeros(m.num_beams, dtype=np.int32))
        rng = np.random.default_rng(5)
        set_state(solver, rng.normal(scale=3e-3, size=(m.num_cells, 2)), rng.normal(scale=1e-3, size=m.num_cells))
        forces[precision] = solver.beam_loads()[0]
    magnitude = np.linalg.norm(forces["float64"], axis=1)
    error = np.linalg.norm(forces["float32"] - forces["float64"], axis=1)
    touching = magnitude > 1e-5
    assert touching.sum() > 50
    assert np.all(error[touching] < 5e-3 * magnitude[touching])
    assert error.max() < 1e-3 * magnitude.max()


def test_non_neighbour_overlap_diagnostic():
    from shrinkwarp.analysis.overlaps import non_neighbour_overlaps, polygon_overlap_area
    from shrinkwarp.lattice import build_lattice

    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert polygon_overlap_area(square, square + [0.5, 0.25]) == pytest.approx(0.375)
    assert polygon_overlap_area(square, square + [2, 0]) == 0
    lat = build_lattice(5.0, seed=1)
    u, phi = np.zeros((lat.num_cells, 2)), np.zeros(lat.num_cells)
    assert non_neighbour_overlaps(lat, u, phi)["pairs"] == []  # a tessellation at rest
    # push a cell onto a second neighbour (one it shares no beam with)
    i = int(np.argmin(np.linalg.norm(lat.cell_centroid, axis=1)))
    ring = set(lat.beam_cells[(lat.beam_cells == i).any(axis=1)].ravel())
    far = [k for k in np.argsort(np.linalg.norm(lat.cell_centroid - lat.cell_centroid[i], axis=1)) if k not in ring][0]
    u[i] = 0.8 * (lat.cell_centroid[far] - lat.cell_centroid[i])
    found = non_neighbour_overlaps(lat, u, phi)
    assert any(far in pair and i in pair for pair in found["pairs"]) and found["areas"].max() > 0.01


def _shrunk_layer(device, precision, outlines, strain=0.02):
    """Every beam broken, the cells at the uniform free shrinkage u = -eps_s c of strain eps_s
    (the load step of the next forces), with the contact outlines ``outlines``."""
    solver = make_solver(4.0, device=device, precision=precision, contact_outlines=outlines, rate=1e-3)
    m = solver.model
    dt = m.samples[0].dt
    load_step = round(strain / (1e-3 * dt)) - 1  # the forces act at the next loading step
    eps = strain_at(solver, load_step + 1)
    solver.state.beam_break_step.assign(np.zeros(m.num_beams, dtype=np.int32))
    cells, centroid, r0, l0, width = beam_vectors(solver)
    set_state(solver, -eps * centroid, np.zeros(m.num_cells), load_step=load_step)
    return solver, eps, load_step, cells, centroid, l0, width


def test_shrunk_outlines_leave_a_freely_shrunk_layer_untouched(device):
    """At the free shrinkage of its material the cells of a broken layer are the shrunk pieces
    side by side: with shrunk outlines no broken beam's faces press on each other, while the
    rest outlines push every pair apart with about the tension its beam carried, D_b l0 eps_s
    (docs/validation.md, "Contact outlines")."""
    solver, eps, _, _, _, l0, width = _shrunk_layer(device, "float64", "shrunk")
    force, torque = solver.beam_loads()
    assert np.abs(force).max() < 1e-12 and np.abs(torque).max() < 1e-12
    rest, *_ = _shrunk_layer(device, "float64", "rest")
    push = np.linalg.norm(rest.beam_loads()[0], axis=1)
    tension = (width / l0) * l0 * eps  # D_b l0 eps_s of the intact beam at this strain
    inner = push > 0
    assert inner.mean() > 0.9
    assert np.median(push[inner] / tension[inner]) == pytest.approx(1.0, abs=0.1)


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_shrunk_outlines_match_reference(device, precision):
    """Pushed into each other beyond the shrinkage, the shrunk outlines give the reference's
    contact of the polygons scaled by 1 - eps_s about their centroids."""
    solver, eps, load_step, cells, centroid, l0, _ = _shrunk_layer(device, precision, "shrunk")
    m = solver.model
    b = int(np.argmax(m.lattices[0].beam_stiffness))
    i, j = cells[b]
    u = -eps * centroid
    u[j] += -0.06 * (centroid[j] - centroid[i]) / l0[b]
    phi = np.zeros(m.num_cells)
    phi[j] = 0.01
    set_state(solver, u, phi, load_step=load_step)
    force, torque = solver.beam_loads()
    start = m.host["cell_vertex_start"][0]
    local = m.host["vertex_local"][0].astype(np.float64)
    poly = {k: reference.cell_polygon((1 - eps) * local[start[k]: start[k + 1]], centroid[k] + u[k], phi[k])
            for k in (i, j)}
    ref_f, ref_ti, ref_tj = reference.contact_force(poly[i], poly[j], centroid[i] + u[i], centroid[j] + u[j], l0[b])
    assert np.linalg.norm(ref_f) > 1e-3
    tol = dict(rtol=1e-9, atol=1e-12) if precision == "float64" else dict(rtol=2e-3, atol=1e-6)
    np.testing.assert_allclose(force[b], ref_f, **tol)
    np.testing.assert_allclose(torque[b], [ref_ti, ref_tj], **tol)
    others = np.ones(len(cells), bool)
    others[b] = False
    touched = (cells == i).any(axis=1) | (cells == j).any(axis=1)  # pairs that share a moved cell
    assert np.abs(force[others & ~touched]).max() < (1e-12 if precision == "float64" else 1e-6)


def test_non_neighbour_overlaps_of_a_uniformly_shrunk_tessellation():
    """A tessellation contracted uniformly by eps_s: its rest outlines overlap across the short
    edges of second neighbours (which no contact force acts on), the outlines of the shrunk
    material are the shrunk tessellation again and touch nowhere."""
    from shrinkwarp.analysis.overlaps import non_neighbour_overlaps
    from shrinkwarp.lattice import build_lattice

    lat = build_lattice(8.0, seed=0)
    eps = 0.03
    u, phi = -eps * lat.cell_centroid, np.zeros(lat.num_cells)
    assert len(non_neighbour_overlaps(lat, u, phi)["pairs"]) > 0
    assert non_neighbour_overlaps(lat, u, phi, size=1 - eps)["pairs"] == []
