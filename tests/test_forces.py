"""Forces of the Warp kernels: exact gradients, conservation, and the independent NumPy reference."""

import numpy as np
import pytest

import reference
from helpers import beam_vectors, make_solver, set_state, strain_at


def _random_state(n, rng, scale_u=2e-2, scale_phi=2e-2):
    return rng.normal(scale=scale_u, size=(n, 2)), rng.normal(scale=scale_phi, size=n)


def _loads_without_substrate(solver, u):
    force, torque = solver.cell_loads()
    return force + solver.model.samples[0].substrate_stiffness * u, torque


def test_forces_are_minus_energy_gradient():
    solver = make_solver(3.0, precision="float64", damping=0.0, rate=1e-3, dt=0.01)
    n = solver.model.num_cells
    rng = np.random.default_rng(1)
    u, phi = _random_state(n, rng)
    load_step = 700  # eps_s = 7e-3, so stretch and bending both matter
    set_state(solver, u, phi, load_step=load_step)
    force, torque = _loads_without_substrate(solver, u)

    def energy(u_, phi_):
        # beam_energies uses l at the current load step, cell_loads at the next one
        set_state(solver, u_, phi_, load_step=load_step + 1)
        return solver.beam_energies().sum()

    h = 1e-6
    for i in rng.choice(n, size=6, replace=False):
        for c in range(2):
            up, um = u.copy(), u.copy()
            up[i, c] += h
            um[i, c] -= h
            grad = (energy(up, phi) - energy(um, phi)) / (2 * h)
            assert force[i, c] == pytest.approx(-grad, rel=1e-6, abs=1e-9)
        pp, pm = phi.copy(), phi.copy()
        pp[i] += h
        pm[i] -= h
        grad = (energy(u, pp) - energy(u, pm)) / (2 * h)
        assert torque[i] == pytest.approx(-grad, rel=1e-6, abs=1e-9)
    assert np.abs(torque).max() > 1e-3, "bending must be exercised"


def test_beam_forces_conserve_momentum():
    solver = make_solver(4.0, precision="float64", damping=0.0)
    cells, centroid, *_ = beam_vectors(solver)
    rng = np.random.default_rng(2)
    u, phi = _random_state(solver.model.num_cells, rng)
    set_state(solver, u, phi, load_step=300)
    force, torque = _loads_without_substrate(solver, u)
    x = centroid + u
    assert np.abs(force.sum(axis=0)).max() < 1e-12
    angular = np.sum(x[:, 0] * force[:, 1] - x[:, 1] * force[:, 0]) + torque.sum()
    assert abs(angular) < 1e-11


@pytest.mark.parametrize("precision, tol", [("float32", 2e-4), ("float64", 1e-10)])
@pytest.mark.parametrize("outlines", ["shrunk", "rest"])
def test_force_field_matches_numpy_reference(device, precision, tol, outlines):
    """Whole force field, with bending, substrate, damping and contacts of broken beams."""
    solver = make_solver(4.0, device=device, precision=precision, damping=0.3, adhesion=0.1, rate=1e-3,
                         contact_outlines=outlines)
    m = solver.model
    cells, centroid, r0, l0, width = beam_vectors(solver)
    rng = np.random.default_rng(3)
    n = m.num_cells
    u, phi = _random_state(n, rng, 3e-2, 3e-2)
    v, omega = rng.normal(scale=1e-2, size=(n, 2)), rng.normal(scale=1e-2, size=n)
    broken = rng.random(len(cells)) < 0.3
    # push the two cells of some broken beams into each other so that contacts are exercised
    for b in np.flatnonzero(broken)[::2]:
        i, j = cells[b]
        u[j] -= 0.04 * r0[b] / l0[b]
    step = np.where(broken, 5, -1).astype(np.int32)
    solver.state.beam_break_step.assign(step)
    load_step = 400
    set_state(solver, u, phi, load_step=load_step, velocity=v, omega=omega)
    force, torque = solver.cell_loads()

    lat_vertex_start = m.host["cell_vertex_start"][0].astype(np.int64)
    ref_force, ref_torque = reference.force_field(
        centroid=centroid,
        area=m.host["cell_mass"][0].astype(np.float64),
        inertia=m.host["cell_inertia"][0].astype(np.float64),
        vertex_start=lat_vertex_start,
        vertex_local=m.host["vertex_local"][0].astype(np.float64),
        beam_cells=cells,
        beam_intact=~broken,
        beam_width=width,
        u=u,
        phi=phi,
        v=v,
        omega=omega,
        strain=strain_at(solver, load_step + 1),
        substrate_stiffness=m.samples[0].substrate_stiffness,
        damping=0.3,
        # the contact's outlines shrink with the strain of the same forces
        outline_size=1 - strain_at(solver, load_step + 1) if outlines == "shrunk" else 1.0,
    )
    contact_cells = np.unique(cells[broken][::2])
    assert np.abs(ref_force[contact_cells]).max() > 1e-3
    scale = np.abs(ref_force).max()
    np.testing.assert_allclose(force, ref_force, rtol=0, atol=tol * scale)
    np.testing.assert_allclose(torque, ref_torque, rtol=0, atol=tol * np.abs(ref_torque).max())
