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
dynamic run. Contact between the faces of broken beams is left out (under shrinkage the cracks
open). Each re-solve uses the Woodbury identity on a sparse LU factorisation of a recent
stiffness matrix (a broken beam removes a block of rank 3), refactorised every
``refactor_every`` breaks, so an event costs one triangular solve with three right-hand sides.

The run file has the layout of a simulation run (mode "quasistatic"): every analysis reads it
unchanged. A break's ``step`` is its event number, ``strain`` the shrinkage at which it broke,
``value`` its criterion value and ``time`` NaN.
"""

from __future__ import annotations

import math
import time

import numpy as np

from . import __version__
from .io import RealisationResult, write_run
from .params import Params
from .preload import shrinkage_load
from .run import build_lattices
from .timestep import _beam_stiffness_blocks, stiffness_matrix

__all__ = ["QUASISTATIC_PARAMS", "quasistatic_breaks", "run_quasistatic"]

# break modes, as in the dynamic solver's log (shrinkwarp.kernels.step)
BREAK_STRETCH = 1
BREAK_BEND = 2

# the parameters that mean something for the quasi-static limit (no rate, time step or damping)
QUASISTATIC_PARAMS = ("radius", "samples", "seed", "first_sample", "delta", "adhesion", "eps_th", "theta_th",
                      "d_max", "eps_max")


class _Equilibrium:
    """u_1 of the lattice with some beams removed: sparse LU of a reference mask plus Woodbury.

    With K_ref = LU and the changes since written as K = K_ref - W C W^T (a removed beam's block
    B = V V^T is rank 3, V of shape 6 x 3: three columns of W with C = +1), Z = K_ref^-1 W and
    S = C^-1 - W^T Z, the response to the load g = g_ref - W a (a beam's load lies in the span of
    its V) is u_1 = y_0 + Z S^-1 (W^T y_0 + a). A cell left without intact beams has no rotational
    stiffness (the substrate holds translations only): it gets a unit spring on its rotation (a
    column with C = -1), which changes nothing else, since no load acts on it.
    """

    SPRING = 1.0  # the rotational spring of a cell without intact beams (any positive value)

    def __init__(self, lattice, substrate_stiffness: float, refactor_every: int):
        self.lattice = lattice
        self.d_s = substrate_stiffness
        self.refactor_every = refactor_every
        self.capacity = 3 * refactor_every + 12  # columns of W between refactorisations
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

    def reset(self, mask: np.ndarray):
        from scipy import sparse
        from scipy.sparse.linalg import splu

        lat = self.lattice
        self.degree = np.bincount(lat.beam_cells[mask].ravel(), minlength=lat.num_cells)
        spin = np.zeros(3 * lat.num_cells)
        spin[2::3] = np.where(self.degree == 0, self.SPRING, 0.0)
        k = (stiffness_matrix(lat, self.d_s, beam_mask=mask) + sparse.diags(spin)).tocsc()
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
        vals = list(self.factors[beam].T) + [np.array([np.sqrt(self.SPRING), 0, 0, 0, 0, 0])] * len(isolated)
        load = list(self.load_coeff[beam]) + [0.0] * len(isolated)
        sign = [1.0] * 3 + [-1.0] * len(isolated)
        self._append(np.array(dofs), np.array(vals), np.array(load), np.array(sign))
        self.removed += 1

    def response(self) -> tuple[np.ndarray, np.ndarray]:
        """(u_1 (N, 2), phi_1 (N,)) of the current mask."""
        u = self.y0
        m = self.m
        if m:
            wy = np.einsum("ck,ck->c", self.col_vals[:m], self.y0[self.col_dofs[:m]])
            c = np.linalg.solve(self.s[:m, :m], wy + self.col_load[:m])
            u = self.y0 + self.z[:, :m] @ c
        u = u.reshape(-1, 3)
        return u[:, :2], u[:, 2]


def _beam_geometry(lattice):
    cells = lattice.beam_cells
    r0 = lattice.cell_centroid[cells[:, 1]] - lattice.cell_centroid[cells[:, 0]]
    l0 = lattice.beam_rest_length
    return cells, r0 / l0[:, None], r0 / l0[:, None] ** 2, 1.0 / l0


def _beam_terms(geometry, u1, phi1):
    """Per beam: stretch factor s (eps_beam = s eps / (1 - eps)) and bending angle per unit strain."""
    cells, n, r0_l2, inv_l0 = geometry
    du = u1[cells[:, 1]] - u1[cells[:, 0]]
    stretch = np.maximum(1.0 + (n[:, 0] * du[:, 0] + n[:, 1] * du[:, 1]) * inv_l0, 0.0)
    psi = r0_l2[:, 0] * du[:, 1] - r0_l2[:, 1] * du[:, 0]
    bend = np.maximum(np.abs(phi1[cells[:, 0]] - psi), np.abs(phi1[cells[:, 1]] - psi))
    return stretch, bend


def _criterion(stretch, bend, eps, eps_th, theta_th):
    return (stretch * eps / ((1.0 - eps) * eps_th)) ** 2 + bend * eps / theta_th


def _break_strains(stretch, bend, eps_th, theta_th):
    """Per beam, the strain e at which it meets the rule: (s e / ((1 - e) eps_th))^2 + b e / Theta_th = 1.

    inf for a beam that no shrinkage below 1/2 breaks (compressed and unbent).
    """
    a0 = (stretch / eps_th) ** 2
    b = bend / theta_th
    eps = np.zeros_like(a0)
    with np.errstate(divide="ignore"):
        for _ in range(60):  # fixed point on the 1 / (1 - e)^2 of the stretch term; contracts by ~2e
            # 2 / (b + sqrt(b^2 + 4a)): the positive root of a e^2 + b e = 1, stable for a -> 0
            new = np.minimum(2.0 / (b + np.sqrt(b * b + 4.0 * a0 / (1.0 - eps) ** 2)), 0.5)
            done = np.max(np.abs(new - eps)) <= 1e-15
            eps = new
            if done:
                break
    return np.where(eps < 0.5, eps, np.inf)


def quasistatic_breaks(lattice, substrate_stiffness: float, *, eps_th: float, theta_th: float, d_max: float,
                       eps_max: float = 0.3, refactor_every: int = 64, progress=None) -> dict:
    """The quasi-static break sequence of one lattice (module docstring), up to ``d_max``.

    Args:
        lattice: The :class:`~shrinkwarp.lattice.Lattice`.
        substrate_stiffness: D_s (> 0: without the substrate a detached fragment is a zero mode).
        eps_th, theta_th: The breaking thresholds (MODEL.md section 4).
        d_max: Stop once this fraction of the beams is broken.
        eps_max: Stop if the shrinkage would have to exceed this to break another beam.
        refactor_every: Breaks between sparse refactorisations (a speed knob; results agree to
            round-off for any value).
        progress: Optional callable, called with the number of beams broken at each event.

    Returns:
        dict with ``beam``, ``strain``, ``value``, ``mode`` (one row per break in order),
        ``stop_reason`` ("d_max" or "eps_max"), ``final_strain``, ``displacement`` (N, 2) and
        ``rotation`` (N,) of the final equilibrium, ``intact`` (N_B,), ``refactorisations``.
    """
    if not substrate_stiffness > 0:
        raise ValueError(f"substrate_stiffness must be > 0 for the quasi-static solver, got {substrate_stiffness}")
    if not (eps_th > 0 and theta_th > 0):
        raise ValueError(f"eps_th and theta_th must be > 0, got {eps_th}, {theta_th}")
    if not 0 < d_max <= 1:
        raise ValueError(f"d_max must be in (0, 1], got {d_max}")
    if refactor_every < 0:
        raise ValueError(f"refactor_every must be >= 0, got {refactor_every}")
    nb = lattice.num_beams
    target = int(math.ceil(d_max * nb - 1e-9))
    intact = np.ones(nb, dtype=bool)
    eq = _Equilibrium(lattice, substrate_stiffness, refactor_every)
    eq.reset(intact)
    beams, strains, values, modes = [], [], [], []
    eps = 0.0
    stop = "d_max"
    geometry = _beam_geometry(lattice)
    u1, phi1 = eq.response()
    while len(beams) < target:
        stretch, bend = _beam_terms(geometry, u1, phi1)
        live = np.flatnonzero(intact)
        crit = _criterion(stretch[live], bend[live], eps, eps_th, theta_th) if eps > 0 else np.zeros(len(live))
        top = int(np.argmax(crit))  # argmax takes the first, i.e. the lowest beam index, among ties
        if crit[top] < 1.0:
            roots = _break_strains(stretch[live], bend[live], eps_th, theta_th)
            top = int(np.argmin(roots))
            if not roots[top] <= eps_max:
                stop = "eps_max"
                break
            eps = float(roots[top])
            crit[top] = _criterion(stretch[live[top]], bend[live[top]], eps, eps_th, theta_th)
        b = int(live[top])
        beams.append(b)
        strains.append(eps)
        values.append(float(crit[top]))
        stretch_part = (stretch[b] * eps / ((1.0 - eps) * eps_th)) ** 2
        modes.append(BREAK_STRETCH if stretch_part >= bend[b] * eps / theta_th else BREAK_BEND)
        intact[b] = False
        eq.remove(b, intact)
        u1, phi1 = eq.response()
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
    }


_BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _one(lattice, d_s, eps_th, theta_th, d_max, eps_max, refactor_every):
    start = time.perf_counter()
    out = quasistatic_breaks(lattice, d_s, eps_th=eps_th, theta_th=theta_th, d_max=d_max, eps_max=eps_max,
                             refactor_every=refactor_every)
    out["wall_time"] = time.perf_counter() - start
    return out


def run_quasistatic(params: Params, output, *, workers: int | None = None, refactor_every: int = 64,
                    progress: bool = True):
    """Quasi-static ensemble on the lattices of ``params`` (the realisations of a dynamic run); writes ``output``.

    ``workers`` processes share the realisations (default: all cores). Uses radius, samples,
    seed, first_sample, delta, adhesion, eps_th, theta_th, d_max and eps_max of ``params``.
    """
    import os

    from tqdm.auto import tqdm

    start = time.perf_counter()
    lattices, seeds, _ = build_lattices(params, with_omega=False)
    args = [(lat, params.adhesion * float(lat.mean_beam_stiffness), params.eps_th, params.theta_th, params.d_max,
             params.eps_max, refactor_every) for lat in lattices]
    workers = min(os.cpu_count() or 1, len(args)) if workers is None else max(1, workers)
    bar = tqdm(total=len(args), disable=not progress, leave=False, unit="sample")
    if workers > 1 and len(args) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # one BLAS thread per worker (its dense algebra is small), set before the workers import numpy
        saved = {k: os.environ.get(k) for k in _BLAS_THREADS}
        os.environ.update({k: "1" for k in _BLAS_THREADS})
        try:
            with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
                futures = [pool.submit(_one, *a) for a in args]
                outs = []
                for fut in futures:
                    outs.append(fut.result())
                    bar.update()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    else:
        outs = []
        for a in args:
            outs.append(_one(*a))
            bar.update()
    bar.close()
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
                snapshots={
                    "damage": np.zeros(0),
                    "step": np.zeros(0, dtype=np.int64),
                    "displacement": np.zeros((0, lat.num_cells, 2)),
                    "rotation": np.zeros((0, lat.num_cells)),
                    "intact": np.zeros((0, nb), dtype=bool),
                },
                final={"displacement": out["displacement"], "rotation": out["rotation"], "intact": out["intact"]},
            )
        )
    attrs = {
        "mode": "quasistatic",
        "shrinkwarp_version": __version__,
        "device": "cpu (numpy/scipy)",
        "wall_time": time.perf_counter() - start,
        "refactor_every": refactor_every,
        "lattice_seed_rule": "numpy SeedSequence([seed, index]).generate_state(1, uint32)[0]",
    }
    params_dict = {k: v for k, v in params.to_dict().items() if k in QUASISTATIC_PARAMS}
    return write_run(output, params=params_dict, attrs=attrs, realisations=results)
