"""Contact of cells whose beam broke: repulsion proportional to the overlap area, normal to the chord."""

import numpy as np
import pytest

import reference
from helpers import beam_vectors, make_solver, set_state


def _contact_setup(device, precision, push):
    solver = make_solver(3.0, device=device, precision=precision)
    m = solver.model
    cells, centroid, r0, l0, _ = beam_vectors(solver)
    n, nb = m.num_cells, len(cells)
    solver.state.beam_break_step.assign(np.zeros(nb, dtype=np.int32))  # every beam broken
    u = np.zeros((n, 2))
    phi = np.zeros(n)
    b = int(np.argmax(m.host["beam_stiffness"][0]))  # a beam with a long shared edge
    i, j = cells[b]
    u[j] = -push * r0[b] / l0[b] + np.array([0.013, -0.007]) * push / 0.05
    phi[j] = 0.02 * push / 0.05
    set_state(solver, u, phi)
    solver.launch("beam_forces")
    return solver, b, i, j, u, phi, centroid, l0


def _polygon(solver, k, centroid, u, phi):
    start = solver.model.host["cell_vertex_start"][0]
    local = solver.model.host["vertex_local"][0][start[k] : start[k + 1]].astype(np.float64)
    return reference.cell_polygon(local, centroid[k] + u[k], phi[k])


@pytest.mark.parametrize("push", [0.02, 0.05, 0.1])
def test_contact_matches_reference(device, push):
    solver, b, i, j, u, phi, centroid, l0 = _contact_setup(device, "float64", push)
    force = solver.beam_force.numpy()[b]
    torque = solver.beam_torque.numpy()[b]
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
    s64, b, *_ = _contact_setup("cpu", "float64", 0.05)
    s32, *_ = _contact_setup("cpu", "float32", 0.05)
    f64, f32 = s64.beam_force.numpy()[b], s32.beam_force.numpy()[b].astype(np.float64)
    np.testing.assert_allclose(f32, f64, rtol=2e-4)


def test_no_contact_without_overlap(device):
    solver, b, *_ = _contact_setup(device, "float64", -0.05)  # pulled apart
    assert np.all(solver.beam_force.numpy()[b] == 0)
    assert np.all(solver.beam_torque.numpy()[b] == 0)
    # cells at rest only touch along their shared edges: no force anywhere
    set_state(solver, np.zeros((solver.model.num_cells, 2)), np.zeros(solver.model.num_cells))
    solver.launch("beam_forces")
    assert np.abs(solver.beam_force.numpy()).max() < 1e-12
