"""Whole time steps of the solver against the float64 NumPy reference (``tests/reference.py``).

The reference integrates the same realisation with its own force field (beams, contacts of broken
beams, substrate, damping) and Gear step, and applies the breaking rule to every state before the
forces on its successor are evaluated, the initial state included: the MODEL.md order of
operations, written without looking at the kernels.
"""

import numpy as np
import pytest

import reference
from helpers import beam_vectors, make_solver, set_state, strain_at

EPS_TH, THETA_TH = 0.01, 0.05
STEPS = 40


def _reference_run(solver, u, phi, v, omega, broken_step, steps, check_last):
    m = solver.model
    cells, centroid, r0, l0, width = beam_vectors(solver)
    info = m.samples[0]
    dt = info.dt
    vertex_start = m.host["cell_vertex_start"][0].astype(np.int64)
    area = m.host["cell_mass"][0].astype(np.float64)
    inertia = m.host["cell_inertia"][0].astype(np.float64)
    q = reference.gear_init(np.column_stack([u, phi]), np.column_stack([v, omega]), np.zeros((len(u), 3)), dt)
    broken_step = broken_step.copy()

    def check(x, strain, step):
        value, _, _ = reference.beam_breaking_value(
            x[cells[:, 0], :2], x[cells[:, 1], :2], x[cells[:, 0], 2], x[cells[:, 1], 2], r0, l0, strain,
            EPS_TH, THETA_TH,
        )
        broken_step[(broken_step < 0) & (value >= 1.0)] = step

    check(q[0], strain_at(solver, 0), 0)
    for n in range(steps):
        strain = strain_at(solver, n + 1)
        intact = broken_step < 0

        def accel(x, vel, intact=intact, strain=strain):
            f, t = reference.force_field(
                centroid=centroid, area=area, inertia=inertia, vertex_start=vertex_start,
                vertex_local=m.host["vertex_local"][0].astype(np.float64), beam_cells=cells, beam_intact=intact,
                u=x[:, :2], phi=x[:, 2], v=vel[:, :2], omega=vel[:, 2], strain=strain,
                substrate_stiffness=info.substrate_stiffness, damping=m.params.damping, beam_width=width,
                outline_size=1 - strain if m.params.contact_outlines == "shrunk" else 1.0,
            )
            return np.column_stack([f / area[:, None], t / inertia])

        q = reference.gear_step(q, dt, accel)
        if n + 1 < steps or check_last:
            check(q[0], strain, n + 1)
    return q, broken_step


@pytest.mark.parametrize("outlines", ["rest", "shrunk"])
def test_steps_match_reference_with_breaking_and_contacts(device, outlines):
    # c_dt pinned: this realisation, rate and STEPS were chosen so that the last state breaks a
    # beam (checked below) at c_dt 0.1, the default when the test was written
    solver = make_solver(4.0, device=device, precision="float64", damping=0.3, adhesion=0.1, rate=2e-2,
                         eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.95, contact_outlines=outlines, c_dt=0.1)
    m = solver.model
    cells, _, r0, l0, _ = beam_vectors(solver)
    rng = np.random.default_rng(11)
    n = m.num_cells
    u = rng.normal(scale=2e-3, size=(n, 2))
    phi = rng.normal(scale=2e-3, size=n)
    v, omega = rng.normal(scale=1e-2, size=(n, 2)), rng.normal(scale=1e-2, size=n)
    broken = rng.random(len(cells)) < 0.2
    for b in np.flatnonzero(broken)[::2]:  # some broken beams pushed into contact
        u[cells[b, 1]] -= 0.02 * r0[b] / l0[b]
    broken_step = np.where(broken, 0, -1).astype(np.int32)  # broken "at step 0", before the run
    solver.state.beam_break_step.assign(broken_step)
    solver.state.sample_broken.assign(np.array([broken.sum()], dtype=np.int32))
    set_state(solver, u, phi, velocity=v, omega=omega)
    solver.simulate(STEPS, use_graph=False)

    # a state is checked by the pass that computes its successor: the last one not yet
    q, ref_step = _reference_run(solver, u, phi, v, omega, broken_step, STEPS, check_last=False)
    new = (ref_step > 0).sum()  # broken during the run
    assert 5 < new < (~broken).sum()  # the test exercises breaking, and not of every beam at once
    np.testing.assert_array_equal(solver.state.beam_break_step.numpy(), ref_step)
    gear_u, gear_phi = solver.state.gear_u.numpy(), solver.state.gear_phi.numpy()
    for k in range(6):
        scale_u = np.abs(q[k][:, :2]).max()
        scale_phi = np.abs(q[k][:, 2]).max()
        np.testing.assert_allclose(gear_u[k], q[k][:, :2], rtol=0, atol=1e-9 * scale_u)
        np.testing.assert_allclose(gear_phi[k], q[k][:, 2], rtol=0, atol=1e-9 * scale_phi)
    # ... until check_breaking (or the next step) applies the rule to it
    _, ref_checked = _reference_run(solver, u, phi, v, omega, broken_step, STEPS, check_last=True)
    assert (ref_checked != ref_step).any()
    solver.check_breaking()
    np.testing.assert_array_equal(solver.state.beam_break_step.numpy(), ref_checked)
