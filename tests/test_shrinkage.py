"""Uniform shrinkage with breaking disabled: the two limits of the adhesion strength."""

import numpy as np
import pytest
from scipy.optimize import curve_fit
from scipy.special import i1

from helpers import beam_vectors, make_solver


def _run_elastic(radius, adhesion, strain, time_span, **params):
    rate = strain / time_span
    solver = make_solver(radius, adhesion=adhesion, rate=rate, breaking=False, **params)
    steps = int(round(strain / (rate * solver.model.samples[0].dt)))
    solver.simulate(steps)
    eps_s = rate * solver.model.samples[0].dt * solver.counters()["load_step"][0]
    return solver, eps_s


def _strain_deviation(adhesion):
    solver, eps_s = _run_elastic(6.0, adhesion, 0.01, 10.0, precision="float64")
    cells, centroid, r0, l0, _ = beam_vectors(solver)
    u = solver.state.gear_u.numpy()[0]
    length = np.linalg.norm(r0 + u[cells[:, 1]] - u[cells[:, 0]], axis=1)
    beam_strain = (length - l0 * (1 - eps_s)) / (l0 * (1 - eps_s))
    return np.abs(beam_strain / (eps_s / (1 - eps_s)) - 1).max()


def test_strong_adhesion_gives_uniform_strain():
    """Every beam carries eps_s / (1 - eps_s): cells barely move.

    The residual is physical, not numerical: a cell whose beams do not balance (the free edge,
    irregular polygons) moves by about D_b eps / D_s, so the deviation falls as 1 / adhesion.
    At D_s/<D_b> = 1000 it is a few 1e-3 at the free edge; at 10^4 it is below 1e-3 everywhere.
    """
    strong, stronger = _strain_deviation(1e3), _strain_deviation(1e4)
    assert strong < 4e-3
    assert stronger < 1e-3
    assert 5 < strong / stronger < 20


def _decay_length(solver):
    """Fit the radial displacement u_r(r) with the continuum profile A I1(r / ell)."""
    _, centroid, *_ = beam_vectors(solver)
    u = solver.state.gear_u.numpy()[0].astype(np.float64)
    r = np.linalg.norm(centroid, axis=1)
    u_r = -np.sum(u * centroid, axis=1) / np.maximum(r, 1e-12)  # inward is positive
    edges = np.linspace(0, solver.model.params.radius - 1, 30)
    which = np.digitize(r, edges)
    rb = np.array([r[which == k].mean() for k in range(1, len(edges))])
    ub = np.array([u_r[which == k].mean() for k in range(1, len(edges))])
    (a, ell), _ = curve_fit(lambda x, a, ell: a * i1(x / ell), rb, ub, p0=(ub[-1] / i1(rb[-1] / 5), 5.0))
    return ell, rb, ub


def test_weak_adhesion_decay_length_scales_as_inverse_sqrt():
    lengths = []
    for adhesion in (0.01, 0.04):
        solver, _ = _run_elastic(30.0, adhesion, 1e-3, 150.0, damping=0.3)
        ell, rb, ub = _decay_length(solver)
        assert ub[-1] > 5 * abs(ub[0]), "displacement must decay from the edge inward"
        lengths.append(ell)
    assert 2.5 < lengths[1] < lengths[0] < 15
    assert lengths[0] / lengths[1] == pytest.approx(2.0, rel=0.2)
