"""Static preload: the linear elastic response, the first-break strain, and a start in equilibrium."""

import numpy as np
import pytest

from helpers import make_solver
from shrinkwarp.preload import first_break_strain, unit_shrinkage_response
from shrinkwarp.run import apply_preload


def test_preloaded_state_is_in_equilibrium_and_breaks_soon_after():
    solver = make_solver(6.0, rate=1e-4, damping=0.0, preload=0.95, precision="float64")
    pre = apply_preload(solver)
    force, torque = solver.cell_loads()  # at l(t + dt): the load of one more loading step
    info = solver.model.samples[0]
    scale = np.abs(solver.beam_loads()[0]).max()
    assert scale > 1e-4
    # one loading step adds force ~ D_b l0 s dt; everything else balances
    assert np.abs(force).max() < 0.02 * scale
    c = solver.counters()
    assert c["broken"][0] == 0 and c["load_step"][0] == pre["load_step"][0] > 0
    eps1 = pre["strain"][0] / 0.95
    for _ in range(200):
        solver.simulate(50)
        if solver.counters()["broken"][0] > 0:
            break
    strain = info.dt * 1e-4 * solver.counters()["load_step"][0]
    assert solver.counters()["broken"][0] > 0
    assert 0.95 * eps1 <= strain < 1.03 * eps1  # the first break comes where the linear theory says


def test_linear_response_matches_slow_dynamic_loading():
    """Quasi-static loading walks through eps u_1 (the elastic phase is linear)."""
    solver = make_solver(6.0, rate=2e-5, damping=0.5, breaking=False, precision="float64")
    info, lattice = solver.model.samples[0], solver.model.lattices[0]
    u1, phi1 = unit_shrinkage_response(lattice, info.substrate_stiffness)
    steps = int(0.004 / (2e-5 * info.dt))
    solver.simulate(steps)
    eps = 2e-5 * info.dt * solver.counters()["load_step"][0]
    u = solver.state.gear_u.numpy()[0]
    # the lag of slow loading is about s / gamma per unit response: a few percent here
    assert np.abs(u - eps * u1).max() < 0.05 * np.abs(eps * u1).max()


def test_first_break_strain_of_pure_stretch():
    solver = make_solver(5.0, adhesion=1e6, precision="float64")
    lattice, info = solver.model.lattices[0], solver.model.samples[0]
    u1, phi1 = unit_shrinkage_response(lattice, info.substrate_stiffness)
    assert np.abs(u1).max() < 1e-5  # pinned: every beam strain is eps / (1 - eps)
    eps1 = first_break_strain(lattice, u1, phi1, eps_th=0.01, theta_th=0.05)
    assert eps1 == pytest.approx(0.01 / 1.01, rel=1e-4)
