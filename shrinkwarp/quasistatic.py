"""Event-driven quasi-static fracture: the limit of vanishing loading rate, without dynamics.

The dynamic solver approaches quasi-static loading by shrinking slowly (MODEL.md section 5); this
module computes the limit itself, on the same lattices and with the same breaking rule, as a
reference for how slow is slow enough. The layer is linear elastic (the stiffness of
:func:`~shrinkwarp.timestep.stiffness_matrix`, the load of
:func:`~shrinkwarp.preload.shrinkage_load`), so at shrinkage strain eps its equilibrium is
``eps u_1(mask)`` with u_1 the response of the intact beams to a unit shrinkage. Each event breaks
one beam:

- if an intact beam meets the breaking rule at the current strain (load shed by the last break),
  the one with the largest criterion value breaks and the strain stays (an avalanche goes on);
- otherwise the strain rises to the smallest strain at which some intact beam meets the rule,
  and that beam breaks.

Then the equilibrium is solved again. There is no inertia, no damping and no time: a break
sheds its load by static redistribution only, which is the limit s -> 0 of an overdamped
dynamic run. The faces of broken beams repel where they press on each other, as in the dynamic
model (for small motions its overlap force is a compression-only layer along the shared edge;
``contact_modulus`` 0 switches it off); the problem stays homogeneous in eps, so each event solves
one contact problem at unit strain by Newton steps on the parts of the faces in contact (from
the 21st step on shortened by a line search on the energy, which cannot cycle). Each
re-solve uses the Woodbury identity on a sparse LU factorisation of a recent stiffness matrix (a
broken beam removes a block of rank 3, a face's contact adds one of rank 2), refactorised every
``refactor_every`` breaks or when the columns run out: a break costs one triangular solve with
three right-hand sides, each Newton step of the contact one more.

The run file has the layout of a simulation run (mode "quasistatic"): every analysis reads it
unchanged. A break's ``step`` is its event number, ``strain`` the shrinkage at which it broke,
``value`` its criterion value and ``time`` NaN.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np

from . import __version__
from .io import RealisationResult, atomic_file, no_snapshots, write_run
from .params import Params
from .preload import beam_geometry, beam_terms, shrinkage_load
from .run import build_lattices, can_spawn_processes
from .timestep import _beam_stiffness_blocks, stiffness_matrix

__all__ = ["QUASISTATIC_PARAMS", "SOLVER_VERSION", "check_eps_max", "parts_path", "quasistatic_breaks", "run_quasistatic"]

# break modes, as in the dynamic solver's log (shrinkwarp.kernels.step)
BREAK_STRETCH = 1
BREAK_BEND = 2

# Bumped whenever a change can change a result: resumed parts and validate.py's summary carry it.
SOLVER_VERSION = 3  # 1: no contact (commit 968d53b); 2: contact (45d8141); 3: root polish, gap floor
# (the contact Newton's line search and step test came later without a bump: an event that
# converged in 20 Newton steps takes the same path; one that took more lands on the same
# equilibrium to the contact tolerance, 1e-9 of a face, instead of to round-off)

# the parameters that mean something for the quasi-static limit (no rate, time step or damping)
QUASISTATIC_PARAMS = ("radius", "samples", "seed", "first_sample", "delta", "adhesion", "eps_th", "theta_th",
                      "contact_modulus", "d_max", "eps_max")


class _Equilibrium:
    """u_1 of the lattice with some beams removed: sparse LU of a reference mask plus Woodbury.

    With K_ref = LU and the changes since written as K = K_ref - W C W^T (a removed beam's block
    B = V V^T is rank 3, V of shape 6 x 3: three columns of W with C = +1), Z = K_ref^-1 W and
    S = C^-1 - W^T Z, the response to the load g = g_ref - W a (a beam's load lies in the span of
    its V) is u_1 = y_0 + Z S^-1 (W^T y_0 + a). A cell left without intact beams has no rotational
    stiffness (the substrate holds translations only): it gets a unit spring on its rotation (a
    column with C = -1), which changes nothing else, since no load acts on it.
    """

    SPRING = 1e-6  # the rotational pin of a cell without intact beams, in units of <D_b>
    # Newton on the contact stops when no face's contact part moves by more than this fraction of
    # the face (its moments relative to w, w^2, w^3): far below what decides the break order
    CONTACT_TOL = 1e-9
    # full Newton steps on the contact before each step is shortened to the energy's minimum along it
    PLAIN_NEWTON_STEPS = 20
    # ... and it stops once a step moves no dof by more than this fraction of the largest (the
    # contact part of a face whose gap is near zero along its whole length can flip at round-off)
    STEP_TOL = 1e-10

    def __init__(self, lattice, substrate_stiffness: float, refactor_every: int, contact_modulus: float = 0.0):
        self.lattice = lattice
        self.d_s = substrate_stiffness
        self.refactor_every = refactor_every
        self.capacity = 3 * refactor_every + 64  # columns of W between refactorisations
        self.spring = self.SPRING * float(lattice.mean_beam_stiffness)
        self.contact = contact_modulus
        self._faces(lattice)
        cells = lattice.beam_cells
        self.dofs = np.stack([3 * cells[:, 0], 3 * cells[:, 0] + 1, 3 * cells[:, 0] + 2,
                              3 * cells[:, 1], 3 * cells[:, 1] + 1, 3 * cells[:, 1] + 2], axis=1)
        vals, vecs = np.linalg.eigh(_beam_stiffness_blocks(lattice))
        # stretch + two bending modes: rank 3; the three zero modes are rigid motions of the pair
        self.factors = vecs[:, :, 3:] * np.sqrt(np.maximum(vals[:, None, 3:], 0.0))
        r0 = lattice.cell_centroid[cells[:, 1]] - lattice.cell_centroid[cells[:, 0]]
        n = r0 / lattice.beam_rest_length[:, None]
        zeros = np.zeros(len(n))
        stretch = np.stack([-n[:, 0], -n[:, 1], zeros, n[:, 0], n[:, 1], zeros], axis=1)
        load = (lattice.beam_stiffness * lattice.beam_rest_length)[:, None] * stretch  # each beam's share of g
        # coefficients of that share in the beam's factor: V a = share (exact, the share lies in its range)
        self.load_coeff = np.einsum("blk,bk->bl", np.linalg.pinv(self.factors), load)
        self.refactorisations = 0
        self.contact_iterations = 0
        self.damped_steps = 0  # Newton steps that the line search shortened
        self.round_off_stops = 0  # events whose Newton iteration ended on the step test

    def _faces(self, lat):
        """The shared edge of every beam as a contact face once the beam is broken.

        Along the edge p(s) = P0 + s tau, s in [0, w], the normal gap between the two cells' material
        points is g(s) = (a0 + s a1) . q over the beam's six unknowns q (positive: opening). The
        dynamic model's repulsion E_c A_ov / l0 at the overlap's centroid is, for small motions, a
        compression-only layer of stiffness k = E_c / l0 per unit length along the edge: energy
        k/2 * integral of min(g, 0)^2 ds, stiffness k A G A^T with A = [a0 a1] and G the moments
        (1, s, s^2) of the part of the edge in contact.
        """
        cells = lat.beam_cells
        ci, cj = lat.cell_centroid[cells[:, 0]], lat.cell_centroid[cells[:, 1]]
        p0, p1 = lat.beam_edge[:, 0], lat.beam_edge[:, 1]
        width = np.linalg.norm(p1 - p0, axis=1)
        tau = (p1 - p0) / width[:, None]
        nu = np.stack([tau[:, 1], -tau[:, 0]], axis=1)
        nu *= np.sign(np.sum(nu * (cj - ci), axis=1))[:, None]  # from i towards j

        def cross(a, b):
            return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]

        zeros = np.zeros(len(width))
        self.face_a0 = np.stack([-nu[:, 0], -nu[:, 1], cross(nu, p0 - ci), nu[:, 0], nu[:, 1], -cross(nu, p0 - cj)], axis=1)
        self.face_a1 = np.stack([zeros, zeros, cross(nu, tau), zeros, zeros, -cross(nu, tau)], axis=1)
        self.face_width = width
        self.face_k = self.contact / lat.beam_rest_length
        self.face_g = np.zeros((len(width), 3))  # the moments of the contact each face has in the operator

    def _face_blocks(self, faces, moments):
        """(F, 6, 6) contact stiffness k A G A^T of ``faces`` with ``moments`` (F, 3): (L, M1, M2)."""
        g = np.empty((len(faces), 2, 2))
        g[:, 0, 0], g[:, 0, 1], g[:, 1, 0], g[:, 1, 1] = moments[:, 0], moments[:, 1], moments[:, 1], moments[:, 2]
        a = np.stack([self.face_a0[faces], self.face_a1[faces]], axis=2)  # (F, 6, 2)
        return self.face_k[faces, None, None] * np.einsum("fkm,fmn,fln->fkl", a, g, a)

    @staticmethod
    def contact_moments(alpha, beta, width):
        """Moments (L, M1, M2) of the part of [0, w] where alpha + beta s < 0."""
        end = alpha + beta * width
        with np.errstate(divide="ignore", invalid="ignore"):
            root = np.clip(-alpha / beta, 0.0, width)
        lo = np.where(alpha < 0, 0.0, np.where(end < 0, root, width))
        hi = np.where(alpha < 0, np.where(end < 0, width, root), width)
        return np.stack([hi - lo, (hi**2 - lo**2) / 2, (hi**3 - lo**3) / 3], axis=1)

    def set_contacts(self, faces, moments, mask):
        """Give ``faces`` the contact ``moments`` (as Woodbury columns, or by refactorising)."""
        blocks = self._face_blocks(faces, moments - self.face_g[faces])
        vals, vecs = np.linalg.eigh(blocks)  # rank <= 2: the two largest |eigenvalues|
        order = np.argsort(np.abs(vals), axis=1)[:, -2:]
        lam = np.take_along_axis(vals, order, axis=1)
        vec = np.take_along_axis(vecs, order[:, None, :], axis=2)
        keep = np.abs(lam) > 1e-14 * np.abs(lam).max(axis=1, keepdims=True)
        self.face_g[faces] = moments
        n = int(keep.sum())
        if self.m + n > self.capacity:
            self.reset(mask)
            return
        f_idx, e_idx = np.nonzero(keep)
        dofs = self.dofs[faces[f_idx]]
        cols = vec[f_idx, :, e_idx] * np.sqrt(np.abs(lam[f_idx, e_idx]))[:, None]
        # added stiffness (lam > 0) is a column with C = -1 in K = K_ref - W C W^T
        self._append(dofs, cols, np.zeros(n), -np.sign(lam[f_idx, e_idx]))

    def _stiffness(self, mask):
        """Sparse stiffness of the beams of ``mask`` and the substrate, with the rotational pin of
        every cell left without beams (``self.degree`` must be that of ``mask``); no contact."""
        from scipy import sparse

        spin = np.zeros(3 * self.lattice.num_cells)
        spin[2::3] = np.where(self.degree == 0, self.spring, 0.0)
        return stiffness_matrix(self.lattice, self.d_s, beam_mask=mask) + sparse.diags(spin)

    def reset(self, mask: np.ndarray):
        from scipy import sparse
        from scipy.sparse.linalg import splu

        lat = self.lattice
        self.degree = np.bincount(lat.beam_cells[mask].ravel(), minlength=lat.num_cells)
        k = self._stiffness(mask)
        faces = np.flatnonzero(self.face_g[:, 0] > 0)
        if len(faces):
            blocks = self._face_blocks(faces, self.face_g[faces])
            dofs = self.dofs[faces]
            rows, cols = np.repeat(dofs, 6, axis=1).ravel(), np.tile(dofs, (1, 6)).ravel()
            k = k + sparse.coo_matrix((blocks.ravel(), (rows, cols)), shape=k.shape).tocsr()
        k = k.tocsc()
        self.lu = splu(k, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        self.y0 = self.lu.solve(-shrinkage_load(lat, beam_mask=mask).ravel())
        self.removed = 0
        self.m = 0  # columns of W in use
        cap = self.capacity
        self.col_dofs = np.zeros((cap, 6), dtype=np.int64)
        self.col_vals = np.zeros((cap, 6))
        self.col_load = np.zeros(cap)
        self.z = np.zeros((len(self.y0), cap))
        self.s = np.zeros((cap, cap))
        self.refactorisations += 1

    def _append(self, dofs, vals, load, sign):
        m, c = self.m, len(vals)
        w = np.zeros((len(self.y0), c))
        for i in range(c):
            np.add.at(w[:, i], dofs[i], vals[i])
        z_new = self.lu.solve(w)
        self.col_dofs[m:m + c], self.col_vals[m:m + c], self.col_load[m:m + c] = dofs, vals, load
        # W^T z_new for every column in use, the new ones included: (m + c, c)
        wz = np.einsum("ck,ckr->cr", self.col_vals[:m + c], z_new[self.col_dofs[:m + c]])
        self.s[:m + c, m:m + c] = -wz
        self.s[m:m + c, :m + c] = -wz.T
        self.s[m:m + c, m:m + c] += np.diag(sign)
        self.z[:, m:m + c] = z_new
        self.m += c

    def remove(self, beam: int, mask: np.ndarray):
        """Remove ``beam`` (``mask`` already has it broken)."""
        ends = self.lattice.beam_cells[beam]
        isolated = [int(c) for c in ends if self.degree[c] == 1]
        if self.removed >= self.refactor_every or self.m + 3 + len(isolated) > self.capacity:
            self.reset(mask)
            return
        self.degree[ends] -= 1
        dofs = [self.dofs[beam]] * 3 + [np.full(6, 3 * c + 2) for c in isolated]
        vals = list(self.factors[beam].T) + [np.array([np.sqrt(self.spring), 0, 0, 0, 0, 0])] * len(isolated)
        load = list(self.load_coeff[beam]) + [0.0] * len(isolated)
        sign = [1.0] * 3 + [-1.0] * len(isolated)
        self._append(np.array(dofs), np.array(vals), np.array(load), np.array(sign))
        self.removed += 1

    def equilibrium(self, mask, max_iterations: int = 200) -> tuple[np.ndarray, np.ndarray]:
        """(u_1, phi_1) with the contact of the broken beams' faces (Newton on the contact parts).

        The energy is piecewise quadratic, convex and its gradient continuous (the contact
        stiffness vanishes where a face's part in contact ends), so solving with the contact parts
        of the last iterate is a Newton step; it stops when the solution's contact parts are those
        it was solved with. After ``PLAIN_NEWTON_STEPS`` full steps (a plain Newton iteration can
        cycle between contact sets) each step goes only as far as the energy falls along it (an
        exact line search), which converges from any start.
        """
        u1, phi1 = self.response()
        if self.contact == 0:
            return u1, phi1
        broken = np.flatnonzero(~mask)
        x = self._dofs_vector(u1, phi1)
        last = None  # the iterate whose contact parts the operator holds (None: the last event's)
        energy = None
        for step in range(max_iterations):
            moments, changed = self._contact_parts(broken, x)
            if not len(changed):
                return u1, phi1
            if step >= self.PLAIN_NEWTON_STEPS and last is not None:
                if np.abs(x - last).max() <= self.STEP_TOL * np.abs(x).max():
                    self.round_off_stops += 1
                    return u1, phi1  # the contact parts flip at round-off level
                if energy is None:
                    energy = self._energy_terms(mask)
                t = self._line_search(energy, broken, last, x - last)
                if t == 0.0:
                    # no descent from last towards its Newton point x: the gradient at last is
                    # (near) zero, so last and x are the equilibrium to the tolerance of last's parts
                    self.round_off_stops += 1
                    return u1, phi1
                if t < 1.0:
                    self.damped_steps += 1
                    x = last + t * (x - last)
                    # the operator takes the shortened point's parts exactly, so that its Newton
                    # step descends from there (this may refactorise more often: a rare path)
                    moments, changed = self._contact_parts(broken, x, tol=0.0)
            self.contact_iterations += 1
            last = x
            if len(changed):
                self.set_contacts(broken[changed], moments[changed], mask)
            u1, phi1 = self.response()
            x = self._dofs_vector(u1, phi1)
        raise RuntimeError(f"contact of the broken faces did not converge in {max_iterations} Newton steps")

    @staticmethod
    def _dofs_vector(u1, phi1):
        return np.concatenate([u1, phi1[:, None]], axis=1).ravel()

    def _contact_parts(self, broken, x, tol: float | None = None):
        """Moments of the parts of the broken faces in contact at ``x``, and the faces whose parts
        differ from the operator's by more than ``tol`` of the face (default ``CONTACT_TOL``)."""
        q = x[self.dofs[broken]]
        width = self.face_width[broken]
        alpha = np.sum(self.face_a0[broken] * q, axis=1)
        beta = np.sum(self.face_a1[broken] * q, axis=1)
        # a gap at round-off level (two cells that nothing moves) is no contact
        floor = 1e-12 * max(np.abs(alpha).max(initial=0.0), np.abs(alpha + beta * width).max(initial=0.0))
        moments = self.contact_moments(alpha + floor, beta, width)
        scale = np.stack([width, width**2, width**3], axis=1)
        tol = self.CONTACT_TOL if tol is None else tol
        changed = np.flatnonzero(np.any(np.abs(moments - self.face_g[broken]) > tol * scale, axis=1))
        return moments, changed

    def _energy_terms(self, mask):
        """(K, g): the energy without contact is x.K.x / 2 + g.x (beams of ``mask``, substrate, pins)."""
        return self._stiffness(mask).tocsr(), shrinkage_load(self.lattice, beam_mask=mask).ravel()

    def _line_search(self, energy, broken, x, d, iterations: int = 60) -> float:
        """The t in (0, 1] that minimises the energy on x + t d (its slope is increasing in t)."""
        k, g = energy
        kx_g, kd = k @ x + g, k @ d
        base, curve = float(d @ kx_g), float(d @ kd)
        a0, a1, width, fk = self.face_a0[broken], self.face_a1[broken], self.face_width[broken], self.face_k[broken]
        qx, qd = x[self.dofs[broken]], d[self.dofs[broken]]
        ax, bx = np.sum(a0 * qx, axis=1), np.sum(a1 * qx, axis=1)
        ad, bd = np.sum(a0 * qd, axis=1), np.sum(a1 * qd, axis=1)

        def slope(t):
            alpha, beta = ax + t * ad, bx + t * bd
            m = self.contact_moments(alpha, beta, width)
            contact = fk * (alpha * ad * m[:, 0] + (alpha * bd + beta * ad) * m[:, 1] + beta * bd * m[:, 2])
            return base + t * curve + float(contact.sum())

        if slope(1.0) <= 0.0:
            return 1.0
        if slope(0.0) >= 0.0:
            return 0.0
        lo, hi = 0.0, 1.0
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            if slope(mid) > 0.0:
                hi = mid
            else:
                lo = mid
        return hi

    def response(self) -> tuple[np.ndarray, np.ndarray]:
        """(u_1 (N, 2), phi_1 (N,)) of the current operator (beams, pins and contact parts as set)."""
        u = self.y0
        m = self.m
        if m:
            wy = np.einsum("ck,ck->c", self.col_vals[:m], self.y0[self.col_dofs[:m]])
            c = np.linalg.solve(self.s[:m, :m], wy + self.col_load[:m])
            u = self.y0 + self.z[:, :m] @ c
        u = u.reshape(-1, 3)
        return u[:, :2], u[:, 2]


def check_eps_max(eps_max):
    """Raise ValueError unless this solver can take ``eps_max``: its break strains are roots below
    1/2 (the 1 / (1 - eps) of the stretch term)."""
    if not 0 < eps_max <= 0.5:
        raise ValueError(f"eps_max must be above 0 and at most 0.5 for the quasi-static solver, got {eps_max}")


def _criterion(stretch, bend, eps, eps_th, theta_th):
    return (stretch * eps / ((1.0 - eps) * eps_th)) ** 2 + bend * eps / theta_th


def _break_strains(stretch, bend, eps_th, theta_th):
    """Per beam, the strain e at which it meets the rule: (s e / ((1 - e) eps_th))^2 + b e / Theta_th = 1.

    inf for a beam that no shrinkage below 1/2 breaks (compressed and unbent). A fixed point on
    the 1 / (1 - e)^2 factor (it contracts by about e / (1 - e) per step, fast at the strains of
    interest), then Newton steps on the left-hand side, which is increasing in e.
    """
    a0 = (stretch / eps_th) ** 2
    b = bend / theta_th
    eps = np.zeros_like(a0)
    with np.errstate(divide="ignore"):
        for _ in range(60):
            # 2 / (b + sqrt(b^2 + 4a)): the positive root of a e^2 + b e = 1, stable for a -> 0
            new = np.minimum(2.0 / (b + np.sqrt(b * b + 4.0 * a0 / (1.0 - eps) ** 2)), 0.5)
            done = np.max(np.abs(new - eps), initial=0.0) <= 1e-15
            eps = new
            if done:
                break
    for _ in range(4):
        f = a0 * eps**2 / (1.0 - eps) ** 2 + b * eps - 1.0
        slope = 2.0 * a0 * eps / (1.0 - eps) ** 3 + b
        with np.errstate(divide="ignore", invalid="ignore"):
            eps = np.where(slope > 0, np.clip(eps - f / slope, 0.0, 0.5), eps)
    return np.where(eps < 0.5, eps, np.inf)


def quasistatic_breaks(lattice, substrate_stiffness: float, *, eps_th: float, theta_th: float, d_max: float,
                       eps_max: float = 0.3, contact_modulus: float = 1.0, refactor_every: int = 64,
                       progress=None) -> dict:
    """The quasi-static break sequence of one lattice (module docstring), up to ``d_max``.

    Args:
        lattice: The :class:`~shrinkwarp.lattice.Lattice`.
        substrate_stiffness: D_s (> 0: without the substrate a detached fragment is a zero mode).
        eps_th, theta_th: The breaking thresholds (MODEL.md section 4).
        d_max: Stop once this fraction of the beams is broken.
        eps_max: Stop if the shrinkage would have to exceed this to break another beam.
        contact_modulus: E_c of the faces of broken beams (0: no contact), as in the dynamic model
            for small motions (see ``_Equilibrium._faces``).
        refactor_every: Breaks between sparse refactorisations (a speed knob; results agree to
            round-off for any value).
        progress: Optional callable, called with the number of beams broken at each event.

    Returns:
        dict with ``beam``, ``strain``, ``value``, ``mode`` (one row per break in order),
        ``stop_reason`` ("d_max" or "eps_max"), ``final_strain`` (the strain of the last break,
        also when the run stops on eps_max), ``displacement`` (N, 2) and ``rotation`` (N,) of the
        final equilibrium, ``intact`` (N_B,), ``refactorisations``, ``contact_iterations`` (Newton
        steps), ``contact_damped_steps`` (of those, the steps the line search shortened),
        ``contact_round_off_stops`` (events that ended on the step test, STEP_TOL) and
        ``contact_faces`` (faces in contact at the end).
    """
    if not substrate_stiffness > 0:
        raise ValueError(f"substrate_stiffness must be > 0 for the quasi-static solver, got {substrate_stiffness}")
    if not (eps_th > 0 and theta_th > 0):
        raise ValueError(f"eps_th and theta_th must be > 0, got {eps_th}, {theta_th}")
    if not 0 < d_max <= 1:
        raise ValueError(f"d_max must be in (0, 1], got {d_max}")
    check_eps_max(eps_max)
    if isinstance(refactor_every, bool) or not isinstance(refactor_every, (int, np.integer)) or refactor_every < 0:
        raise ValueError(f"refactor_every must be an integer >= 0, got {refactor_every!r}")
    if not contact_modulus >= 0:
        raise ValueError(f"contact_modulus must be >= 0, got {contact_modulus}")
    nb = lattice.num_beams
    target = int(math.ceil(d_max * nb - 1e-9))
    intact = np.ones(nb, dtype=bool)
    eq = _Equilibrium(lattice, substrate_stiffness, refactor_every, contact_modulus)
    eq.reset(intact)
    beams, strains, values, modes = [], [], [], []
    eps = 0.0
    stop = "d_max"
    geometry = beam_geometry(lattice)
    u1, phi1 = eq.response()
    while len(beams) < target:
        stretch, bend = beam_terms(geometry, u1, phi1)
        live = np.flatnonzero(intact)
        crit = _criterion(stretch[live], bend[live], eps, eps_th, theta_th) if eps > 0 else np.zeros(len(live))
        top = int(np.argmax(crit))  # argmax takes the first, i.e. the lowest beam index, among ties
        if crit[top] < 1.0:
            roots = _break_strains(stretch[live], bend[live], eps_th, theta_th)
            top = int(np.argmin(roots))
            if not roots[top] <= eps_max:
                stop = "eps_max"
                break
            eps = max(eps, float(roots[top]))  # never below the current strain, whatever the round-off
            crit[top] = _criterion(stretch[live[top]], bend[live[top]], eps, eps_th, theta_th)
        b = int(live[top])
        beams.append(b)
        strains.append(eps)
        values.append(float(crit[top]))
        stretch_part = (stretch[b] * eps / ((1.0 - eps) * eps_th)) ** 2
        modes.append(BREAK_STRETCH if stretch_part >= bend[b] * eps / theta_th else BREAK_BEND)
        intact[b] = False
        eq.remove(b, intact)
        u1, phi1 = eq.equilibrium(intact)
        if progress is not None:
            progress(len(beams))
    return {
        "beam": np.asarray(beams, dtype=np.int64),
        "strain": np.asarray(strains, dtype=float),
        "value": np.asarray(values, dtype=float),
        "mode": np.asarray(modes, dtype=np.int8),
        "stop_reason": stop,
        "final_strain": eps,
        "displacement": eps * u1,
        "rotation": eps * phi1,
        "intact": intact,
        "refactorisations": eq.refactorisations,
        "contact_iterations": eq.contact_iterations,
        "contact_damped_steps": eq.damped_steps,
        "contact_round_off_stops": eq.round_off_stops,
        "contact_faces": int(np.count_nonzero(eq.face_g[:, 0] > 0)),
    }


_BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _one(lattice, d_s, eps_th, theta_th, d_max, eps_max, contact_modulus, refactor_every):
    start = time.perf_counter()
    out = quasistatic_breaks(lattice, d_s, eps_th=eps_th, theta_th=theta_th, d_max=d_max, eps_max=eps_max,
                             contact_modulus=contact_modulus, refactor_every=refactor_every)
    out["wall_time"] = time.perf_counter() - start
    return out


def parts_path(output) -> Path:
    """Where a quasi-static run writing ``output`` keeps its finished realisations: ``OUTPUT.parts/``."""
    output = Path(output)
    return output.with_name(output.name + ".parts")


_PART_KEYS = ("beam", "strain", "value", "mode", "displacement", "rotation", "intact")


def _save_part(folder: Path, index: int, tag: str, out: dict):
    """One finished realisation, written under this process's temporary name and renamed when on
    disk (``io.atomic_file``: a crash leaves no half file, and two processes finishing the same
    realisation, overlapping runs of one output, never write into each other's)."""
    meta = {k: out[k] for k in ("stop_reason", "final_strain", "refactorisations", "contact_iterations",
                                "contact_damped_steps", "contact_round_off_stops", "contact_faces", "wall_time")}
    with atomic_file(folder / f"{index:05d}.npz") as tmp:
        with open(tmp, "wb") as f:  # a file object: np.savez would add ".npz" to a name
            np.savez(f, tag=tag, meta=json.dumps(meta), **{k: out[k] for k in _PART_KEYS})


def _load_part(path: Path, tag: str) -> dict:
    with np.load(path) as f:
        if str(f["tag"]) != tag:
            raise ValueError(f"{path} was computed with other parameters; remove {path.parent} to start afresh")
        out = {k: f[k] for k in _PART_KEYS}
        out.update(json.loads(str(f["meta"])))
    return out


def run_quasistatic(params: Params, output, *, workers: int | None = None, refactor_every: int = 64,
                    progress: bool = True):
    """Quasi-static ensemble on the lattices of ``params`` (the realisations of a dynamic run); writes ``output``.

    ``workers`` processes share the realisations (default: all cores). Uses radius, samples,
    seed, first_sample, delta, adhesion, eps_th, theta_th, contact_modulus, d_max and eps_max of
    ``params``. Each finished realisation is kept in ``OUTPUT.parts/`` until the run file is
    written, so a run that is stopped and started again with the same parameters only computes
    the realisations it lacks.
    """
    from tqdm.auto import tqdm

    if params.compression_breaks or not params.breaking:
        raise ValueError("the quasi-static solver breaks beams by stretching and bending only: "
                         "compression_breaks and breaking=False are not supported")
    if params.contact_outlines != "rest" and params.contact_modulus > 0:
        # without contact the outlines play no part; with it, refusing beats silently ignoring them
        raise ValueError("the quasi-static solver's contact uses the rest outlines only (its linear face "
                         "model has no offset for shrunk ones yet): pass contact_outlines='rest' "
                         "(--contact-outlines rest), or contact_modulus=0 for no contact")
    check_eps_max(params.eps_max)  # before any lattice is built or worker started
    start = time.perf_counter()
    lattices, seeds, _ = build_lattices(params, with_omega=False)
    params_dict = {k: v for k, v in params.to_dict().items() if k in QUASISTATIC_PARAMS}
    folder = parts_path(output)
    folder.mkdir(parents=True, exist_ok=True)
    outs: dict[int, dict] = {}
    todo = []
    for k, (lat, lat_seed) in enumerate(zip(lattices, seeds)):
        index = params.first_sample + k
        tag = json.dumps({**{k: v for k, v in params_dict.items() if k not in ("samples", "first_sample")},
                          "index": index, "lattice_seed": lat_seed, "refactor_every": refactor_every,
                          "solver_version": SOLVER_VERSION}, sort_keys=True)
        part = folder / f"{index:05d}.npz"
        if part.is_file():
            outs[k] = _load_part(part, tag)
        else:
            todo.append((k, index, tag, (lat, params.adhesion * float(lat.mean_beam_stiffness), params.eps_th,
                                         params.theta_th, params.d_max, params.eps_max, params.contact_modulus,
                                         refactor_every)))
    workers = min(os.cpu_count() or 1, max(len(todo), 1)) if workers is None else max(1, workers)
    bar = tqdm(total=len(lattices), initial=len(outs), disable=not progress, leave=False, unit="sample")

    def finished(k, index, tag, out):
        _save_part(folder, index, tag, out)
        outs[k] = out
        bar.update()

    if workers > 1 and len(todo) > 1 and can_spawn_processes():
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # one BLAS thread per worker (its dense algebra is small), set before the workers import numpy
        saved = {k: os.environ.get(k) for k in _BLAS_THREADS}
        os.environ.update({k: "1" for k in _BLAS_THREADS})
        try:
            with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
                futures = {pool.submit(_one, *a): (k, index, tag) for k, index, tag, a in todo}
                error = None
                for fut in as_completed(futures):
                    if fut.cancelled():
                        continue
                    try:
                        finished(*futures[fut], fut.result())
                    except BaseException as exc:  # noqa: BLE001 - re-raised below; keep what the others finish
                        if error is None:
                            error = exc
                            for other in futures:
                                other.cancel()
                if error is not None:
                    raise error
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    else:
        for k, index, tag, a in todo:
            finished(k, index, tag, _one(*a))
    bar.close()
    outs = [outs[k] for k in range(len(lattices))]
    results = []
    for k, (lat, lat_seed, out) in enumerate(zip(lattices, seeds, outs)):
        n, nb = len(out["beam"]), lat.num_beams
        results.append(
            RealisationResult(
                attrs={
                    "index": params.first_sample + k,
                    "lattice_seed": lat_seed,
                    "num_cells": lat.num_cells,
                    "num_beams": nb,
                    "total_mass": float(lat.total_mass),
                    "mean_beam_stiffness": float(lat.mean_beam_stiffness),
                    "substrate_stiffness": params.adhesion * float(lat.mean_beam_stiffness),
                    "final_step": n,
                    "start_step": 0,
                    "final_strain": out["final_strain"],
                    "final_damage": n / nb,
                    "stop_reason": out["stop_reason"],
                    "refactorisations": out["refactorisations"],
                    "contact_iterations": out["contact_iterations"],
                    # -1: a part finished before these were counted
                    "contact_damped_steps": out.get("contact_damped_steps", -1),
                    "contact_round_off_stops": out.get("contact_round_off_stops", -1),
                    "contact_faces": out["contact_faces"],
                    "wall_time": out["wall_time"],
                },
                lattice=lat,
                breaks={
                    "beam": out["beam"],
                    "step": np.arange(1, n + 1, dtype=np.int64),
                    "time": np.full(n, np.nan),
                    "strain": out["strain"],
                    "value": out["value"],
                    "mode": out["mode"],
                },
                snapshots=no_snapshots(lat.num_cells, nb),
                final={"displacement": out["displacement"], "rotation": out["rotation"], "intact": out["intact"]},
            )
        )
    attrs = {
        "mode": "quasistatic",
        "shrinkwarp_version": __version__,
        "device": "cpu (numpy/scipy)",
        "wall_time": time.perf_counter() - start,
        "refactor_every": refactor_every,
        "solver_version": SOLVER_VERSION,
        "lattice_seed_rule": "numpy SeedSequence([seed, index]).generate_state(1, uint32)[0]",
    }
    path = write_run(output, params=params_dict, attrs=attrs, realisations=results)
    shutil.rmtree(folder, ignore_errors=True)
    return path
