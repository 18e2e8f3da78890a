"""Breaking rule (MODEL.md 4): (eps+/eps_th)^2 + max|Theta|/Theta_th >= 1, evaluated by the kernel."""

import numpy as np
import pytest

from helpers import beam_vectors, make_solver, set_state, strain_at

EPS_TH, THETA_TH = 0.01, 0.05


LOAD_STEP = 10  # the state is checked at its own shrinkage, that of this load step


def _broken_after(solver, u, phi, load_step=LOAD_STEP):
    set_state(solver, u, phi, load_step=load_step)
    solver.state.beam_break_step.fill_(-1)
    solver.state.sample_broken.zero_()
    solver.check_breaking()
    return solver.state.beam_break_step.numpy() >= 0, solver.state.beam_break_mode.numpy()


def _uniform(solver, beam_strain, theta):
    """Uniform dilation giving every beam the strain ``beam_strain`` at load step LOAD_STEP,
    plus a uniform rotation theta of every cell (so Theta_i = Theta_j = theta, no chord rotation)."""
    m = solver.model
    _, centroid, *_ = beam_vectors(solver)
    eps_s = strain_at(solver, LOAD_STEP)
    alpha = (1 + beam_strain) * (1 - eps_s) - 1  # L = l0 (1 + alpha) = l (1 + strain)
    return alpha * centroid, np.full(m.num_cells, theta)


@pytest.fixture
def solver(device):
    return make_solver(4.0, device=device, precision="float64", eps_th=EPS_TH, theta_th=THETA_TH)


@pytest.mark.parametrize("factor, breaks", [(1.001, True), (0.999, False)])
def test_pure_stretch_breaks_at_eps_th(solver, factor, breaks):
    broken, mode = _broken_after(solver, *_uniform(solver, factor * EPS_TH, 0.0))
    assert np.all(broken == breaks)
    if breaks:
        assert np.all(mode == 1)  # stretch dominated


@pytest.mark.parametrize("factor, breaks", [(1.001, True), (0.999, False)])
def test_pure_bending_breaks_at_theta_th(solver, factor, breaks):
    broken, mode = _broken_after(solver, *_uniform(solver, 0.0, factor * THETA_TH))
    assert np.all(broken == breaks)
    if breaks:
        assert np.all(mode == 2)  # bending dominated


@pytest.mark.parametrize("x", [0.3, 0.6, 0.9])
@pytest.mark.parametrize("factor, breaks", [(1.002, True), (0.998, False)])
def test_combined_load_breaks_on_the_curve(solver, x, factor, breaks):
    # (eps/eps_th)^2 + theta/theta_th = 1 with eps = x eps_th
    eps = factor * x * EPS_TH
    theta = factor * (1 - x**2) * THETA_TH
    broken, _ = _broken_after(solver, *_uniform(solver, eps, theta))
    assert np.all(broken == breaks)


def test_compression_never_breaks(device):
    solver = make_solver(4.0, device=device, precision="float64", eps_th=EPS_TH, theta_th=THETA_TH)
    broken, _ = _broken_after(solver, *_uniform(solver, -5 * EPS_TH, 0.0))
    assert not broken.any()
    allowed = make_solver(4.0, device=device, precision="float64", eps_th=EPS_TH, compression_breaks=True)
    broken, _ = _broken_after(allowed, *_uniform(allowed, -5 * EPS_TH, 0.0))
    assert broken.all()


def test_broken_beams_are_counted_and_never_heal(solver):
    u, phi = _uniform(solver, 1.5 * EPS_TH, 0.0)
    set_state(solver, u, phi, load_step=LOAD_STEP)
    solver.check_breaking()
    nb = solver.model.num_beams
    assert solver.state.sample_broken.numpy()[0] == nb
    set_state(solver, 0 * u, phi, load_step=LOAD_STEP)  # relaxed again
    solver.check_breaking()
    assert np.all(solver.state.beam_break_step.numpy() >= 0)
    assert solver.state.sample_broken.numpy()[0] == nb
