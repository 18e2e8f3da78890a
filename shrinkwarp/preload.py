"""Static preload: start a realisation from the elastic equilibrium just below its first break.

Before the first beam breaks the layer is linear and reversible (MODEL.md 5), so slow loading
only walks through the equilibria u(eps) = eps u_1 of the linearised problem K u = -eps g, where
g is the load of a unit shrinkage (each beam pulls its ends together with D_b l0). Solving that
once per realisation gives the strain of the first break; the run then starts at a chosen
fraction of it, moving at the steady loading velocity s u_1, instead of integrating the whole
elastic phase.
"""

from __future__ import annotations

import numpy as np

from .timestep import stiffness_matrix

__all__ = ["shrinkage_load", "unit_shrinkage_response", "beam_geometry", "beam_terms", "first_break_strain", "preload_state"]


def _beam_vectors(lattice):
    cells = lattice.beam_cells
    r0 = lattice.cell_centroid[cells[:, 1]] - lattice.cell_centroid[cells[:, 0]]
    l0 = lattice.beam_rest_length
    return cells, r0, l0, r0 / l0[:, None]


def shrinkage_load(lattice, *, beam_mask=None) -> np.ndarray:
    """(N, 3) load g of a unit shrinkage: the static response to strain eps solves K u = -eps g.

    ``beam_mask`` (optional ``(NB,)`` bool) keeps only the intact beams' share, as in
    :func:`~shrinkwarp.timestep.stiffness_matrix`.
    """
    cells, _, l0, n = _beam_vectors(lattice)
    # U_b = 1/2 D_b (n.du + l0 eps)^2 + bending: the eps-linear gradient on u_j is D_b l0 n
    push = (lattice.beam_stiffness * l0)[:, None] * n
    if beam_mask is not None:
        push = push * np.asarray(beam_mask, dtype=bool)[:, None]
    load = np.zeros((lattice.num_cells, 3))
    np.add.at(load[:, :2], cells[:, 1], push)
    np.add.at(load[:, :2], cells[:, 0], -push)
    return load


def unit_shrinkage_response(lattice, substrate_stiffness: float, *, beam_mask=None):
    """(u_1 (N, 2), phi_1 (N,)): the linear static response to a shrinkage strain of 1.

    ``beam_mask`` (optional ``(NB,)`` bool): only these beams are intact (default: all).
    """
    from scipy.sparse.linalg import splu, spsolve

    k = stiffness_matrix(lattice, substrate_stiffness, beam_mask=beam_mask).tocsc()
    load = shrinkage_load(lattice, beam_mask=beam_mask)
    if substrate_stiffness > 0:
        # K is symmetric positive definite: a symmetric ordering without pivoting has half the
        # fill of spsolve's default and is about twice as fast at R = 120 (3.4 s vs 5.8 s).
        lu = splu(k, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        solution = lu.solve(-load.ravel())
    else:
        solution = spsolve(k, -load.ravel())
    solution = solution.reshape(-1, 3)
    return solution[:, :2], solution[:, 2]


def beam_geometry(lattice):
    """Per-beam constants of :func:`beam_terms`: cells, unit vector, r0 / l0^2, 1 / l0."""
    cells, r0, l0, n = _beam_vectors(lattice)
    return cells, n, r0 / l0[:, None] ** 2, 1.0 / l0


def beam_terms(geometry, u1, phi1):
    """Per beam: stretch factor s (eps_beam = s eps / (1 - eps)) and bending angle per unit strain."""
    cells, n, r0_l2, inv_l0 = geometry
    du = u1[cells[:, 1]] - u1[cells[:, 0]]
    stretch = np.maximum(1.0 + (n[:, 0] * du[:, 0] + n[:, 1] * du[:, 1]) * inv_l0, 0.0)
    psi = r0_l2[:, 0] * du[:, 1] - r0_l2[:, 1] * du[:, 0]
    bend = np.maximum(np.abs(phi1[cells[:, 0]] - psi), np.abs(phi1[cells[:, 1]] - psi))
    return stretch, bend


def first_break_strain(lattice, u1, phi1, *, eps_th: float, theta_th: float) -> float:
    """Smallest shrinkage strain at which a beam of the linear response meets the breaking rule.

    Per beam the stretch term is (s eps / (1 - eps) / eps_th)^2 with s = 1 + n.du_1 / l0 and the
    bending term |Theta_1| eps / theta_th; the root is refined for the 1 / (1 - eps) factor.
    """
    stretch, bend = beam_terms(beam_geometry(lattice), u1, phi1)
    eps = 0.0
    for _ in range(20):  # fixed point on the 1/(1 - eps) of the stretch term
        a = (stretch / ((1.0 - eps) * eps_th)) ** 2
        b = bend / theta_th
        with np.errstate(divide="ignore", invalid="ignore"):
            roots = np.where(a > 0, (-b + np.sqrt(b * b + 4 * a)) / (2 * a), 1.0 / np.maximum(b, 1e-300))
        new = float(np.min(roots))
        if abs(new - eps) < 1e-12:
            break
        eps = new
    return eps


def preload_state(model, fraction: float) -> dict:
    """Per-sample preload: static states at ``fraction`` of each realisation's first-break strain.

    Returns {"load_step": (K,), "gear_u": (6, N, 2), "gear_phi": (6, N)} with positions, the
    steady loading velocity s u_1 in the first-derivative slot and nothing above it.
    """
    p = model.params
    n = model.num_cells
    gear_u = np.zeros((6, n, 2))
    gear_phi = np.zeros((6, n))
    load_steps = np.zeros(model.num_samples, dtype=np.int64)
    strains = np.zeros(model.num_samples)
    for k, (lattice, info) in enumerate(zip(model.lattices, model.samples)):
        u1, phi1 = unit_shrinkage_response(lattice, info.substrate_stiffness)
        eps1 = first_break_strain(lattice, u1, phi1, eps_th=p.eps_th, theta_th=p.theta_th)
        steps = int(np.floor(fraction * eps1 / (p.rate * info.dt)))
        eps = p.rate * info.dt * steps
        cells = model.cell_slice(k)
        gear_u[0, cells] = eps * u1
        gear_phi[0, cells] = eps * phi1
        gear_u[1, cells] = p.rate * info.dt * u1  # r_1 = dt du/dt
        gear_phi[1, cells] = p.rate * info.dt * phi1
        load_steps[k] = steps
        strains[k] = eps
    return {"load_step": load_steps, "gear_u": gear_u, "gear_phi": gear_phi, "strain": strains}
