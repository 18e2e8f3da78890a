"""Solver: launches the step kernels over a Model and its State.

One step is reset_count -> beam_pass -> contact_screen -> contact_forces -> sample_pass ->
step_cells -> advance_samples
(see ``shrinkwarp.kernels.step``). Each ``simulate`` call first derives the solver's scratch
(predicted positions of every cell, per-end intact flags, next loading step) from the State, then
alternates between two buffers of predicted positions. Launch commands are recorded once; on CUDA a chunk
of ``chunk_steps`` steps is captured as one graph and replayed, and the host looks at the
per-sample counters only between chunks.
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from .kernels.step import COUNTER_STRIDE, NSLOTS, contact_list_capacity, step_kernels
from .state import State

__all__ = ["Solver", "stop_progress"]


def stop_progress(counters: dict, max_broken, max_load_step) -> float:
    """How far an ensemble is towards its stop, in [0, 1]: per realisation the larger of broken
    beams / beams at d_max and loading steps / steps to eps_max (1 once it stopped, for whatever
    reason), averaged over the realisations. Its growth in time is not uniform (damage rises
    fastest just after the first cracks), so a bar's time to go from it is an estimate."""
    broken = np.asarray(counters["broken"], float) / np.maximum(1, max_broken)
    loaded = np.asarray(counters["load_step"], float) / np.maximum(1, max_load_step)
    each = np.where(counters["active"], np.clip(np.maximum(broken, loaded), 0.0, 1.0), 1.0)
    return float(each.mean()) if each.size else 1.0


class Solver:
    """Time integration of a batch of realisations.

    Args:
        model: The static arrays (``build_model``).
        state: Initial state; a fresh (unstrained, resting) one by default.
        step_cells_max_registers: Register cap of the per-cell kernel on CUDA, for tuning
            (``shrinkwarp bench --max-registers``); None: the compiler's choice.
        contact_forces_max_registers: The same for the contact kernel
            (``shrinkwarp bench --contact-max-registers``).
        screen_contacts: Sort out the contact candidates that the separating-axis test proves
            apart (``contact_screen``) before ``contact_forces`` clips the rest; False lets
            ``contact_forces`` take every candidate (the same results; for benchmarks and tests,
            ``shrinkwarp bench --compare-screen``). Fixed when the solver is built.
    """

    def __init__(self, model, state: State | None = None, *, step_cells_max_registers: int | None = None,
                 contact_forces_max_registers: int | None = None, screen_contacts: bool = True):
        self.model = model
        self.state = state if state is not None else State(model)
        self.kernels = step_kernels(model.scalar, step_cells_max_registers, contact_forces_max_registers)
        p = model.params
        scalar = model.scalar
        device = model.device
        m = model
        vec3 = wp.types.vector(3, scalar)
        vec4 = wp.types.vector(4, scalar)
        # scratch, derived from the State at the start of every simulate() (prime)
        self.pos_pred = [wp.zeros(m.num_cells, dtype=vec3, device=device) for _ in range(2)]
        self.end_link = wp.zeros(max(2 * m.num_beams, 1), dtype=wp.int32, device=device)
        self.sample_next_load = wp.zeros(m.num_samples, dtype=wp.int32, device=device)
        # contact of broken beams: one (force on j, torque on i, torque on j) per beam
        self.contact_result = wp.zeros(max(m.num_beams, 1), dtype=vec4, device=device)
        # the candidate list of beam_pass: NSLOTS counters, and NSLOTS segments of
        # contact_list_capacity entries (beam b goes to segment b % NSLOTS, which has room for all
        # of that slot's beams: N_B entries, padded to a multiple of NSLOTS); slot s's counter is
        # contact_count[s * COUNTER_STRIDE], on a cache line of its own
        self.contact_count = wp.zeros(NSLOTS * COUNTER_STRIDE, dtype=wp.int32, device=device)
        self.contact_beams = wp.zeros(NSLOTS * contact_list_capacity(m.num_beams), dtype=wp.int32, device=device)
        # the candidates that contact_screen does not clear, in the same layout (a stub without it)
        self._screen_contacts = bool(screen_contacts)
        self.touch_count = wp.zeros_like(self.contact_count)
        self.touch_beams = wp.zeros_like(self.contact_beams) if self._screen_contacts else wp.zeros(
            NSLOTS, dtype=wp.int32, device=device)
        # contact_forces covers the list with a fixed number of threads: on a GPU enough to fill
        # it, a multiple of NSLOTS (an equal group per segment); one on the CPU (where every
        # launched thread costs a call), which takes the segments in turn
        self._contact_threads = (
            NSLOTS * max(min(m.num_beams, 1 << 18) // NSLOTS, 1) if device.is_cuda else 1
        )
        self._no_beam_load = wp.zeros(1, dtype=vec4, device=device)  # step_cells writes no per-beam loads
        self._all_active = wp.ones(m.num_samples, dtype=wp.int32, device=device)  # diagnostics
        self._scalars = {
            "damping": scalar(p.damping),
            "contact_modulus": scalar(p.contact_modulus),
            "eps_th": scalar(p.eps_th),
            "theta_th": scalar(p.theta_th),
            "compression_breaks": int(p.compression_breaks),
            "breaking": int(p.breaking),
            "hold_steps": int(p.hold_steps),
            "outline_shrinkage": scalar(1.0 if p.contact_outlines == "shrunk" else 0.0),
        }
        self._prime = self._record_prime()
        self._prime_as_is = self._record_prime(predict=0)
        self._commands = [self._record_step(parity) for parity in (0, 1)]
        self._graphs = {}  # steps -> captured CUDA graph

    @property
    def screen_contacts(self) -> bool:
        """Whether ``contact_screen`` runs (chosen at construction; the recorded steps keep it)."""
        return self._screen_contacts

    def _launch(self, kernel, dim, inputs):
        m = self.model
        return wp.launch(kernel, dim=dim, inputs=inputs, device=m.device, record_cmd=True)

    def _record_prime(self, predict: int = 1):
        m, s, k = self.model, self.state, self.kernels
        return [
            self._launch(k.prime_cells, m.num_cells, [
                m.cell_beam_start, m.cell_beam_entry, m.beam_cells, s.beam_break_step, s.gear_u, s.gear_phi,
                predict, self.pos_pred[0], self.end_link,
            ]),
            self._launch(k.prime_samples, m.num_samples, [
                self._scalars["hold_steps"], s.sample_step, s.sample_load_step, s.sample_last_break,
                self.sample_next_load,
            ]),
        ]

    def _beam_pass_inputs(self, active, breaking: int, pred) -> list:
        """Arguments of ``beam_pass``: which samples it treats, whether it breaks beams, and the
        buffer of predicted positions it tests contacts at."""
        m, s, c = self.model, self.state, self._scalars
        return [
            m.beam_cells, m.beam_rest_vector, m.beam_edge_normal, m.cell_sample, m.cell_radius,
            m.cell_beam_start, m.cell_beam_entry, active, m.sample_rate_dt, s.sample_step, s.sample_load_step,
            c["eps_th"], c["theta_th"], c["compression_breaks"], breaking, c["outline_shrinkage"], s.gear_u,
            s.gear_phi, pred,
            self.end_link, s.beam_break_step, s.beam_break_value, s.beam_break_strain, s.beam_break_mode,
            s.sample_broken, s.sample_last_break, self.contact_result, self.contact_count, self.contact_beams,
        ]

    def contact_forces_inputs(self, count, beams, pred, threads: int, result) -> list:
        """Arguments of ``contact_forces``: the contacts of the candidate list (``count``,
        ``beams``) at the predicted positions ``pred``, computed by ``threads`` threads into
        ``result``; the rest (geometry, contact modulus and outlines, the samples' shrinkage) is
        this solver's."""
        m, s, c = self.model, self.state, self._scalars
        return [
            count, beams, m.beam_cells, m.beam_rest_vector, m.beam_edge_normal, m.beam_edge_midpoint,
            m.cell_vertex_start, m.vertex_local, pred, c["contact_modulus"], m.cell_sample, m.sample_rate_dt,
            s.sample_step, s.sample_load_step, s.sample_last_break, c["hold_steps"], c["outline_shrinkage"],
            threads, result,
        ]

    def contact_screen_inputs(self, pred, threads: int) -> list:
        """Arguments of ``contact_screen``: this solver's candidate list at the predicted positions
        ``pred``, by ``threads`` threads, into ``contact_result`` (zeros) and the touch list."""
        m, s, c = self.model, self.state, self._scalars
        return [
            self.contact_count, self.contact_beams, m.beam_cells, m.beam_rest_vector, m.beam_edge_normal,
            m.beam_edge_midpoint, m.cell_vertex_start, m.vertex_local, pred, m.cell_sample, m.sample_rate_dt,
            s.sample_step, s.sample_load_step, s.sample_last_break, c["hold_steps"], c["outline_shrinkage"],
            threads, self.contact_result, self.touch_count, self.touch_beams,
        ]

    def _record_step(self, parity: int) -> dict:
        m, s, k, c = self.model, self.state, self.kernels, self._scalars
        pred_in, pred_out = self.pos_pred[parity], self.pos_pred[1 - parity]
        threads = self._contact_threads if m.num_beams else 0
        # contact_forces takes the screened list, or every candidate without the screen
        listed = ((self.touch_count, self.touch_beams) if self.screen_contacts
                  else (self.contact_count, self.contact_beams))
        return {
            "reset_count": self._launch(k.reset_count, NSLOTS, [self.contact_count, self.touch_count]),
            "beam_pass": self._launch(
                k.beam_pass, m.num_beams, self._beam_pass_inputs(s.sample_active, c["breaking"], pred_in)
            ),
            "contact_screen": self._launch(
                k.contact_screen, threads if self.screen_contacts else 0,
                self.contact_screen_inputs(pred_in, self._contact_threads),
            ),
            "contact_forces": self._launch(
                k.contact_forces, threads,
                self.contact_forces_inputs(*listed, pred_in, self._contact_threads, self.contact_result),
            ),
            "sample_pass": self._launch(k.sample_pass, m.num_samples, [
                m.sample_cell_offset, m.sample_max_broken, m.sample_max_load_step, s.sample_active, s.sample_step,
                s.sample_load_step, s.sample_broken, s.sample_last_break, m.sample_snapshot_damage,
                s.sample_snapshot_step, c["hold_steps"], s.gear_u, s.gear_phi, self.sample_next_load,
                s.snapshot_u, s.snapshot_phi,
            ]),
            "step_cells": self._launch(k.step_cells, m.num_cells, [
                m.cell_sample, m.cell_mass, m.cell_inertia, m.cell_beam_start, m.cell_beam_entry, m.end_geometry,
                s.sample_active, m.sample_dt, m.sample_substrate, m.sample_rate_dt, m.sample_u_limit,
                s.sample_step, self.sample_next_load, c["damping"], pred_in, self.contact_result, self.end_link,
                self._no_beam_load, s.gear_u, s.gear_phi, pred_out, s.sample_diverged,
            ]),
            "advance_samples": self._launch(k.advance_samples, m.num_samples, [
                s.sample_active, s.sample_step, s.sample_load_step, self.sample_next_load, s.sample_diverged,
            ]),
        }

    def _run(self, commands):
        for command in commands:
            if command is not None:  # Warp records nothing for an empty launch (no beams)
                command.launch()

    def prime(self, *, predict: bool = True):
        """Derive the scratch (positions, intact flags, next loading step) from the State; with
        ``predict=False`` the current state stands for the predicted one (diagnostics)."""
        self._run(self._prime if predict else self._prime_as_is)

    # -- stepping ---------------------------------------------------------------------------

    def _steps(self, steps: int):
        self.prime()
        for n in range(steps):
            self._run(self._commands[n % 2].values())

    def step(self):
        """One time step of every active realisation (eager launches)."""
        self._steps(1)

    def simulate(self, steps: int, *, use_graph: bool | None = None):
        """Advance ``steps`` steps; on CUDA replay a captured graph of that many steps (one graph is
        kept per step count, so alternating chunk lengths do not recapture)."""
        if use_graph is None:
            use_graph = self.model.device.is_cuda
        if not use_graph:
            self._steps(steps)
            return
        if steps not in self._graphs:
            with wp.ScopedCapture(device=self.model.device) as capture:
                self._steps(steps)
            self._graphs[steps] = capture.graph
        wp.capture_launch(self._graphs[steps])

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

        A tqdm bar shows how far the ensemble is towards its stop (:func:`stop_progress`: each
        realisation the nearer of d_max and eps_max, a stopped one done, averaged), so its
        remaining time is an estimate of the run's; beside it the step, the shrinkage strain of the
        slowest running realisation and the mean damage. ``on_chunk(counters)`` is called after
        every chunk with the per-sample counters (for checkpoints and messages); if it returns
        True the run stops.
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
        max_broken = np.array([s.max_broken for s in m.samples])
        max_load_step = np.array([s.max_load_step for s in m.samples])
        bar = tqdm(total=1.0, initial=stop_progress(counters, max_broken, max_load_step), disable=not progress,
                   dynamic_ncols=True, leave=False,
                   bar_format="{l_bar}{bar}| [{elapsed}<{remaining}{postfix}]")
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
                bar.set_postfix(step=int(counters["step"].max()), strain=f"{strain:.4f}", damage=f"{damage:.3f}",
                                active=int(running.sum()), refresh=False)
                bar.update(stop_progress(counters, max_broken, max_load_step) - bar.n)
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
        """Restore the State from ``state_arrays()`` output (shapes and names must match).

        A checkpoint written before ``sample_start_step`` existed leaves it at 0."""
        for name, a in vars(self.state).items():
            if isinstance(a, wp.array):
                if name == "sample_start_step" and name not in arrays:
                    a.zero_()
                    continue
                if name not in arrays or tuple(arrays[name].shape[: a.ndim]) != tuple(a.shape):
                    raise ValueError(f"checkpoint array {name} is missing or has the wrong shape")
                a.assign(arrays[name])

    # -- diagnostics ------------------------------------------------------------------------

    def _beam_pass(self, breaking: int):
        """Prime (the state as is), then ``beam_pass`` (the breaking rule only if ``breaking``)
        and the contacts of the broken beams, into ``contact_result``."""
        m = self.model
        self.prime(predict=False)
        self.contact_result.zero_()
        self.contact_count.zero_()
        self.touch_count.zero_()
        if m.num_beams == 0:
            return
        wp.launch(self.kernels.beam_pass, dim=m.num_beams, device=m.device,
                  inputs=self._beam_pass_inputs(self._all_active, breaking, self.pos_pred[0]))
        self._run([self._commands[0]["contact_screen"], self._commands[0]["contact_forces"]])

    def check_breaking(self):
        """Apply the breaking rule of a step to the current state alone (at its own strain, load
        step ``sample_load_step``), recording breaks at step ``sample_step``, in every sample, also
        stopped ones; for tests. Like a step's, the breaks count for the hold protocol."""
        self._beam_pass(1)

    def loads(self):
        """The loads ``step_cells`` would apply if the current state were the predicted one.

        Beams act at l of load step ``sample_load_step + 1`` (the next step's, unless the
        shrinkage is held); no breaking. Returns float64 host arrays: per cell the force (N, 2)
        and torque (N,) of beams, contacts, substrate and damping, and per beam (N_B, 4) the force
        on its cell j (on i: minus it) and the torques on i and j.
        """
        m, s, k, c = self.model, self.state, self.kernels, self._scalars
        self._beam_pass(0)
        force = wp.zeros(m.num_cells, dtype=m.vec2, device=m.device)
        torque = wp.zeros(m.num_cells, dtype=m.scalar, device=m.device)
        beam = wp.zeros_like(self.contact_result)
        wp.launch(
            k.cell_loads,
            dim=m.num_cells,
            inputs=[
                m.cell_sample, m.cell_mass, m.cell_inertia, m.cell_beam_start, m.cell_beam_entry, m.end_geometry,
                m.sample_dt, m.sample_substrate, m.sample_rate_dt, self.sample_next_load, c["damping"],
                self.pos_pred[0], self.contact_result, self.end_link, s.gear_u, s.gear_phi, beam, force, torque,
            ],
            device=m.device,
        )
        as64 = lambda a: a.numpy().astype(np.float64)  # noqa: E731
        return as64(force), as64(torque), as64(beam)[: m.num_beams]

    def beam_loads(self):
        """Per-beam loads at the current state, with l of the next loading step (see ``loads``):
        (force on cell j (N_B, 2), torques on (i, j) (N_B, 2)), contacts included in every sample."""
        beam = self.loads()[2]
        return beam[:, :2], beam[:, 2:]

    def cell_loads(self):
        """Force (N, 2) and torque (N,) on every cell at the current state, with l of the next
        loading step, as ``step_cells`` would see them (see ``loads``)."""
        force, torque, _ = self.loads()
        return force, torque

    def beam_energies(self) -> np.ndarray:
        """Elastic energy of every intact beam at the current state (float64 host array)."""
        m, s = self.model, self.state
        self.prime(predict=False)
        energy = wp.zeros(m.num_beams, dtype=m.scalar, device=m.device)
        wp.launch(
            self.kernels.beam_energy,
            dim=m.num_cells,
            inputs=[
                m.cell_sample, m.cell_beam_start, m.cell_beam_entry, m.end_geometry, self.end_link,
                m.sample_rate_dt, s.sample_load_step, s.gear_u, s.gear_phi, energy,
            ],
            device=m.device,
        )
        return energy.numpy().astype(np.float64)
