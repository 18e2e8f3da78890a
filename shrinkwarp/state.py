"""State: everything of a batch that changes during a run."""

from __future__ import annotations

import numpy as np
import warp as wp

__all__ = ["State"]


class State:
    """Time-varying arrays of a Model's realisations.

    Attributes:
        gear_u: (6, N) vec2, Gear scaled derivatives of the displacement u = x - c,
            r_k = dt^k / k! d^k u / dt^k (k = 0 is the displacement itself).
        gear_phi: (6, N) scalars, the same for the rotation phi (radians).
        beam_break_step: (N_B,) int32, step at which the beam broke, -1 while intact.
        beam_break_value: (N_B,) value of the breaking criterion when it broke.
        beam_break_strain: (N_B,) shrinkage strain eps_s when it broke.
        beam_break_mode: (N_B,) int8, 1 if the stretch term dominated, 2 if bending did, 0 intact.
        sample_step: (K,) int32 steps taken; time = step * dt.
        sample_start_step: (K,) int32 step the realisation started from: 0, or the loading step of
            a static preload (counted in ``sample_step`` as if loaded from t = 0, never integrated).
        sample_load_step: (K,) int32 loading steps taken; eps_s = rate * dt * load_step.
        sample_broken: (K,) int32 broken beams.
        sample_active: (K,) int32, 1 while the realisation runs, 0 once it reached d_max or eps_max
            or diverged.
        sample_diverged: (K,) int32, step at which the state became non-finite or absurd, -1 if never.
        sample_last_break: (K,) int32, last step in which a beam broke, -1 before the first break.
        sample_snapshot_step: (K, S) int32, step at which snapshot s was taken, -1 before.
        snapshot_u: (S, N) vec2 displacements at the snapshots; snapshot_phi: (S, N) rotations.
    """

    def __init__(self, model):
        device = model.device
        n, nb, k, s = model.num_cells, model.num_beams, model.num_samples, model.num_snapshots
        scalar, vec2 = model.scalar, model.vec2
        self.gear_u = wp.zeros((6, n), dtype=vec2, device=device)
        self.gear_phi = wp.zeros((6, n), dtype=scalar, device=device)
        self.beam_break_step = wp.full(nb, -1, dtype=wp.int32, device=device)
        self.beam_break_value = wp.zeros(nb, dtype=scalar, device=device)
        self.beam_break_strain = wp.zeros(nb, dtype=scalar, device=device)
        self.beam_break_mode = wp.zeros(nb, dtype=wp.int8, device=device)
        self.sample_step = wp.zeros(k, dtype=wp.int32, device=device)
        self.sample_load_step = wp.zeros(k, dtype=wp.int32, device=device)
        self.sample_start_step = wp.zeros(k, dtype=wp.int32, device=device)
        self.sample_broken = wp.zeros(k, dtype=wp.int32, device=device)
        self.sample_active = wp.ones(k, dtype=wp.int32, device=device)
        self.sample_diverged = wp.full(k, -1, dtype=wp.int32, device=device)
        self.sample_last_break = wp.full(k, -1, dtype=wp.int32, device=device)
        self.sample_snapshot_step = wp.full((k, max(s, 1)), -1, dtype=wp.int32, device=device)
        self.snapshot_u = wp.zeros((max(s, 1), n), dtype=vec2, device=device)
        self.snapshot_phi = wp.zeros((max(s, 1), n), dtype=scalar, device=device)

    def set_configuration(self, u, phi, velocity=None, omega=None, dt=None):
        """Set displacements and rotations (and optionally velocities; needs the per-cell dt)."""
        gear_u = np.zeros((6,) + np.shape(u), dtype=self.gear_u.numpy().dtype)
        gear_phi = np.zeros((6,) + np.shape(phi), dtype=self.gear_phi.numpy().dtype)
        gear_u[0] = u
        gear_phi[0] = phi
        if velocity is not None:
            gear_u[1] = np.asarray(velocity) * np.asarray(dt)[:, None]
        if omega is not None:
            gear_phi[1] = np.asarray(omega) * np.asarray(dt)
        self.gear_u.assign(gear_u)
        self.gear_phi.assign(gear_phi)
