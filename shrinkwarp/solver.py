"""Solver: launches the step kernels over a Model and its State.

One step is predict -> reset_count -> beam_forces -> contact_forces -> correct ->
check_breaking -> advance_samples -> capture_snapshots (see ``shrinkwarp.kernels.step``).
Launch commands are recorded once; on CUDA a chunk of ``chunk_steps`` steps is captured as one
graph and replayed, and the host looks at the per-sample counters only between chunks.
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from .kernels.step import STEP_KERNELS
from .state import State

__all__ = ["Solver"]


class Solver:
    """Time integration of a batch of realisations.

    Args:
        model: The static arrays (``build_model``).
        state: Initial state; a fresh (unstrained, resting) one by default.
    """

    def __init__(self, model, state: State | None = None):
        self.model = model
        self.state = state if state is not None else State(model)
        self.kernels = STEP_KERNELS[model.scalar]
        p = model.params
        scalar = model.scalar
        device = model.device
        self.beam_force = wp.zeros(model.num_beams, dtype=model.vec2, device=device)
        self.beam_torque = wp.zeros(model.num_beams, dtype=model.vec2, device=device)
        # broken beams whose cells may touch, compacted each step for the contact kernel
        self.contact_count = wp.zeros(1, dtype=wp.int32, device=device)
        self.contact_beams = wp.zeros(max(model.num_beams, 1), dtype=wp.int32, device=device)
        self._damping = scalar(p.damping)
        self._commands = self._record_commands(
            contact_modulus=scalar(p.contact_modulus),
            eps_th=scalar(p.eps_th),
            theta_th=scalar(p.theta_th),
            compression_breaks=int(p.compression_breaks),
            breaking=int(p.breaking),
        )
        self._graph = None
        self._graph_steps = 0

    def _record_commands(self, *, contact_modulus, eps_th, theta_th, compression_breaks, breaking):
        m, s, k = self.model, self.state, self.kernels
        launch = lambda kernel, dim, inputs: wp.launch(  # noqa: E731
            kernel, dim=dim, inputs=inputs, device=m.device, record_cmd=True
        )
        return {
            "predict": launch(k.predict, m.num_cells, [m.cell_sample, s.sample_active, s.gear_u, s.gear_phi]),
            "reset_count": launch(k.reset_count, 1, [self.contact_count]),
            "beam_forces": launch(
                k.beam_forces,
                m.num_beams,
                [
                    m.beam_cells, m.beam_sample, m.beam_rest_vector, m.beam_rest_length,
                    m.beam_stiffness, m.beam_bending, s.beam_break_step, m.beam_edge_normal, m.cell_radius,
                    s.sample_active, m.sample_rate_dt, s.sample_load_step, s.gear_u, s.gear_phi,
                    self.beam_force, self.beam_torque, self.contact_count, self.contact_beams,
                ],
            ),
            "contact_forces": launch(
                k.contact_forces,
                m.num_beams,
                [
                    self.contact_count, self.contact_beams, m.beam_cells, m.beam_rest_vector,
                    m.beam_rest_length, m.beam_edge_normal, m.beam_edge_midpoint, m.cell_vertex_start,
                    m.vertex_local, s.gear_u, s.gear_phi, contact_modulus, self.beam_force, self.beam_torque,
                ],
            ),
            "correct": launch(
                k.correct,
                m.num_cells,
                [
                    m.cell_sample, m.cell_mass, m.cell_inertia, m.cell_beam_start, m.cell_beam_entry,
                    s.sample_active, m.sample_dt, m.sample_substrate, self.beam_force,
                    self.beam_torque, self._damping, m.sample_u_limit, s.sample_step, s.gear_u, s.gear_phi,
                    s.sample_diverged,
                ],
            ),
            "check_breaking": launch(
                k.check_breaking,
                m.num_beams,
                [
                    m.beam_cells, m.beam_sample, m.beam_rest_vector, m.beam_rest_length,
                    s.sample_active, m.sample_rate_dt, s.sample_step, s.sample_load_step,
                    s.gear_u, s.gear_phi, eps_th, theta_th, compression_breaks, breaking, s.sample_diverged,
                    s.sample_last_break, s.beam_break_step, s.beam_break_value, s.beam_break_strain, s.beam_break_mode,
                    s.sample_broken,
                ],
            ),
            "advance_samples": launch(
                k.advance_samples,
                m.num_samples,
                [
                    m.sample_max_broken, m.sample_max_load_step, s.sample_broken, s.sample_active,
                    s.sample_step, s.sample_load_step, m.sample_snapshot_damage, s.sample_snapshot_step,
                    s.sample_diverged, s.sample_last_break, int(m.params.hold_steps),
                ],
            ),
            "capture_snapshots": launch(
                k.capture_snapshots,
                m.num_cells,
                [
                    m.cell_sample, s.sample_step, s.sample_snapshot_step, s.gear_u, s.gear_phi,
                    s.snapshot_u, s.snapshot_phi,
                ],
            ),
        }

    # -- stepping ---------------------------------------------------------------------------

    def step(self):
        """One time step of every active realisation (eager launches)."""
        for command in self._commands.values():
            if command is not None:  # Warp records nothing for an empty launch (no beams)
                command.launch()

    def launch(self, name: str):
        """Launch one kernel of the step by name (``predict``, ``reset_count``, ``beam_forces``,
        ``contact_forces``, ``correct``, ``check_breaking``, ``advance_samples``,
        ``capture_snapshots``); for tests and diagnostics."""
        if self._commands[name] is not None:
            self._commands[name].launch()

    def simulate(self, steps: int, *, use_graph: bool | None = None):
        """Advance ``steps`` steps; on CUDA replay a captured graph of that many steps."""
        if use_graph is None:
            use_graph = self.model.device.is_cuda
        if not use_graph:
            for _ in range(steps):
                self.step()
            return
        if self._graph is None or self._graph_steps != steps:
            with wp.ScopedCapture(device=self.model.device) as capture:
                for _ in range(steps):
                    self.step()
            self._graph = capture.graph
            self._graph_steps = steps
        wp.capture_launch(self._graph)

    def counters(self) -> dict:
        """Per-sample step, loading step, broken count and active flag (host copies; synchronises)."""
        s = self.state
        return {
            "step": s.sample_step.numpy(),
            "load_step": s.sample_load_step.numpy(),
            "broken": s.sample_broken.numpy(),
            "active": s.sample_active.numpy().astype(bool),
            "diverged": s.sample_diverged.numpy(),
        }

    def run(self, *, progress: bool = True, max_chunks: int | None = None, on_chunk=None) -> dict:
        """Step until every realisation has stopped (d_max, eps_max or divergence).

        A tqdm bar shows the shrinkage strain of the slowest running realisation, the mean damage
        and the steps per second. ``on_chunk(counters)`` is called after every chunk with the
        per-sample counters (for checkpoints and messages); if it returns True the run stops.
        Returns wall time, steps taken and useful cell-steps per second of this call.
        """
        from tqdm.auto import tqdm

        m = self.model
        chunk = m.params.chunk_steps
        cells = np.array([s.num_cells for s in m.samples])
        num_beams = np.array([s.num_beams for s in m.samples])
        rate_dt = np.array([m.params.rate * s.dt for s in m.samples])
        counters = self.counters()
        first_steps = counters["step"].copy()
        total_steps = int(max(s.max_load_step for s in m.samples))
        bar = tqdm(total=total_steps, initial=int(counters["step"].max()), unit="step", disable=not progress,
                   dynamic_ncols=True, leave=False)
        start = time.perf_counter()
        chunks = 0
        try:
            while counters["active"].any():
                self.simulate(chunk)
                chunks += 1
                counters = self.counters()
                running = counters["active"]
                strain = float(np.min((rate_dt * counters["load_step"])[running])) if running.any() else float(
                    np.max(rate_dt * counters["load_step"]))
                damage = float(np.mean(counters["broken"] / num_beams))
                bar.set_postfix(strain=f"{strain:.4f}", damage=f"{damage:.3f}", active=int(running.sum()))
                bar.update(max(0, min(int(counters["step"].max()), total_steps) - bar.n))
                if on_chunk is not None and on_chunk(counters):
                    break
                if max_chunks is not None and chunks >= max_chunks:
                    break
        finally:
            bar.close()
        wall = time.perf_counter() - start
        useful = float(np.sum((counters["step"] - first_steps) * cells))
        return {
            "wall_time": wall,
            "chunks": chunks,
            "cell_steps_per_second": useful / wall if wall > 0 else float("nan"),
        }

    # -- state as host arrays (checkpoints) -------------------------------------------------

    def state_arrays(self) -> dict:
        """Every array of the State as a host copy, by attribute name."""
        return {name: a.numpy() for name, a in vars(self.state).items() if isinstance(a, wp.array)}

    def load_state(self, arrays: dict):
        """Restore the State from ``state_arrays()`` output (shapes and names must match)."""
        for name, a in vars(self.state).items():
            if isinstance(a, wp.array):
                if name not in arrays or tuple(arrays[name].shape[: a.ndim]) != tuple(a.shape):
                    raise ValueError(f"checkpoint array {name} is missing or has the wrong shape")
                a.assign(arrays[name])

    # -- diagnostics ------------------------------------------------------------------------

    def beam_loads(self):
        """Per-beam results (``beam_force``, ``beam_torque``) at the current state, contacts included."""
        for name in ("reset_count", "beam_forces", "contact_forces"):
            self.launch(name)

    def cell_loads(self):
        """Force (N, 2) and torque (N,) on every cell at the current state, as ``correct`` sees them.

        The state is taken as the predicted one; beams use l at load step ``sample_load_step + 1``.
        """
        m, s, k = self.model, self.state, self.kernels
        self.beam_loads()
        force = wp.zeros(m.num_cells, dtype=m.vec2, device=m.device)
        torque = wp.zeros(m.num_cells, dtype=m.scalar, device=m.device)
        wp.launch(
            k.cell_loads,
            dim=m.num_cells,
            inputs=[
                m.cell_sample, m.cell_mass, m.cell_inertia, m.cell_beam_start, m.cell_beam_entry,
                m.sample_dt, m.sample_substrate, self.beam_force, self.beam_torque, self._damping,
                s.gear_u, s.gear_phi, force, torque,
            ],
            device=m.device,
        )
        return force.numpy().astype(np.float64), torque.numpy().astype(np.float64)

    def beam_energies(self) -> np.ndarray:
        """Elastic energy of every intact beam at the current state (float64 host array)."""
        m, s = self.model, self.state
        energy = wp.zeros(m.num_beams, dtype=m.scalar, device=m.device)
        wp.launch(
            self.kernels.beam_energy,
            dim=m.num_beams,
            inputs=[
                m.beam_cells, m.beam_sample, m.beam_rest_vector, m.beam_rest_length, m.beam_stiffness,
                m.beam_bending, s.beam_break_step, m.sample_rate_dt, s.sample_load_step, s.gear_u,
                s.gear_phi, energy,
            ],
            device=m.device,
        )
        return energy.numpy().astype(np.float64)
