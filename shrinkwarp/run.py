"""Run an ensemble: lattices -> Model -> Solver -> break logs and snapshots -> one HDF5 file."""

from __future__ import annotations

import math
import signal
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .io import RealisationResult, write_run
from .params import DYNAMIC_SOLVER_VERSION, Params, describe_differences

__all__ = ["lattice_seed", "build_lattices", "collect_results", "divergence_cause", "diverged_realisation",
           "divergence_message", "run_ensemble", "RunSummary", "RunStopped", "StopRequest", "stop_on_signals"]


def lattice_seed(seed: int, index: int) -> int:
    """Seed of realisation ``index`` of a run with base seed ``seed`` (independent streams)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1, dtype=np.uint32)[0])


def _prepare(radius, delta, seed, adhesion):
    from .lattice import build_lattice
    from .timestep import omega_max_bound

    lattice = build_lattice(radius, delta=delta, seed=seed)
    if adhesion is None:
        return lattice, None
    return lattice, omega_max_bound(lattice, adhesion * lattice.mean_beam_stiffness)


def can_spawn_processes() -> bool:
    """False inside a daemonic process (a dask worker, for one), which may not start children."""
    import multiprocessing

    return not multiprocessing.current_process().daemon


def build_lattices(params: Params, *, workers: int | None = None, with_omega: bool = True):
    """Lattices, lattice seeds and omega_max of realisations first_sample .. first_sample + samples - 1.

    Building a lattice and bounding its fastest mode take about a second each at R = 120, so
    large ensembles use a process pool (``workers`` processes, default: all cores; not inside a
    daemonic process such as a dask worker); the results do not depend on it. ``with_omega=False`` skips the bound (percolation needs no time step).
    """
    seeds = [lattice_seed(params.seed, params.first_sample + k) for k in range(params.samples)]
    prepared = prepare_lattices(params.radius, params.delta, seeds, params.adhesion if with_omega else None,
                                workers=workers)
    lattices = [lat for lat, _ in prepared]
    return lattices, seeds, [omega for _, omega in prepared]


def prepare_lattices(radius, delta, seeds, adhesion=None, *, workers: int | None = None) -> list:
    """(lattice, omega_max or None) of each lattice seed, in a process pool where that pays (see
    ``build_lattices``); ``adhesion`` None skips the bound of the fastest mode."""
    import os

    args = [(radius, delta, s, adhesion) for s in seeds]
    workers = min(os.cpu_count() or 1, len(seeds)) if workers is None else workers
    per_sample = 1.1 if adhesion is None else 1.8  # seconds at R = 120 on one core, measured
    serial_seconds = per_sample * (radius / 120.0) ** 2 * len(seeds)
    if workers > 1 and serial_seconds > 8.0 and can_spawn_processes():
        from concurrent.futures import ProcessPoolExecutor
        import multiprocessing

        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            return list(pool.map(_prepare, *zip(*args)))
    return [_prepare(*a) for a in args]


def break_order(step: np.ndarray, value: np.ndarray) -> np.ndarray:
    """Indices of the broken beams in break order: step, then criterion value descending, then index."""
    broken = np.flatnonzero(step >= 0)
    order = np.lexsort((broken, -value[broken], step[broken]))
    return broken[order]


# the tests of the divergence guard that point at the time step (an instability), not at a cell
# that the loading or a contact moved far
_STEP_TESTS = ("not finite", "move in one step", "turn in one step")


def divergence_cause(u, phi, u_step, phi_step, u_limit: float) -> tuple[int, list[str], str]:
    """Which tests of the divergence guard (``kernels/step.py``, ``step_cells``) a diverged
    realisation's state fails, from its cells' displacements ``u`` (n, 2), rotations ``phi`` (n,)
    and their moves in the step that diverged (``u_step``, ``phi_step``: the Gear first-order
    terms, dt times the velocities), compared in the state's own precision: a value not finite, a
    move beyond ``STEP_LIMIT`` or a turn beyond ``STEP_LIMIT`` rad in one step, a displacement
    beyond ``u_limit`` (a rotation is not bounded: see ``kernels/step.py``).

    Returns the cell (its index in the arrays) that fails the first of these tests (in this order)
    most, the names of every test that some cell fails, and a sentence naming the cell and each
    test it fails with its value and limit; (-1, [], ...) if no cell fails any (a state read before
    the step that diverged)."""
    from .kernels.step import STEP_LIMIT

    u, phi, u_step, phi_step = (np.asarray(a) for a in (u, phi, u_step, phi_step))
    real = u.dtype.type if u.dtype.kind == "f" else np.float64
    bad = ~(np.isfinite(u).all(axis=1) & np.isfinite(phi) & np.isfinite(u_step).all(axis=1) & np.isfinite(phi_step))
    with np.errstate(invalid="ignore", over="ignore"):
        values = {
            "move in one step": (np.linalg.norm(u_step, axis=1), STEP_LIMIT, ""),
            "turn in one step": (np.abs(phi_step), STEP_LIMIT, " rad"),
            "displacement": (np.linalg.norm(u, axis=1), u_limit, ""),
        }
        beyond = {name: value > real(limit) for name, (value, limit, _) in values.items()}
    failed = (["not finite"] if bad.any() else []) + [name for name, b in beyond.items() if b.any()]
    if not failed:
        return -1, [], "no cell beyond the guard in this state"
    first = failed[0]
    if first == "not finite":
        cell = int(np.flatnonzero(bad)[0])
    else:
        cell = int(np.argmax(np.where(beyond[first], values[first][0], -np.inf)))
    parts = ["a value not finite"] if bad[cell] else []
    for name, (value, limit, unit) in values.items():
        if beyond[name][cell]:
            parts.append(f"{name} {value[cell]:.4g}{unit}, beyond the guard's {limit:.4g}{unit}")
    return cell, failed, f"cell {cell}: " + "; ".join(parts)


def _host_state(solver) -> dict:
    s = solver.state
    return {"gear_u": s.gear_u.numpy(), "gear_phi": s.gear_phi.numpy(), "break_step": s.beam_break_step.numpy()}


def diverged_realisation(model, solver, k: int, host: dict | None = None) -> tuple[int, list[str], str]:
    """:func:`divergence_cause` for realisation ``k`` of a solver in which it has diverged (its
    state stays as the step that diverged left it), the cell's index within the realisation,
    with how many of the cell's beams are intact (a cell with none is held by its substrate spring
    alone, and nothing holds its rotation: MODEL.md has no rotational substrate spring). ``host``:
    the state's arrays already copied to the host (``_host_state``), to copy them once for many."""
    host = _host_state(solver) if host is None else host
    cells, beams = model.cell_slice(k), model.beam_slice(k)
    gear_u, gear_phi = host["gear_u"], host["gear_phi"]
    cell, failed, cause = divergence_cause(gear_u[0, cells], gear_phi[0, cells], gear_u[1, cells],
                                           gear_phi[1, cells], float(model.sample_u_limit.numpy()[k]))
    if cell >= 0:
        intact = host["break_step"][beams] < 0
        own = (model.lattices[k].beam_cells == cell).any(axis=1)
        cause += f" ({int((own & intact).sum())} of its {int(own.sum())} beams intact)"
    return cell, failed, cause


def divergence_message(info, step: int, cell: int, failed: list[str], cause: str) -> str:
    """The line logged when realisation ``info`` (a ``model.samples`` entry) diverges at ``step``
    (``cell``, ``failed``, ``cause``: from :func:`diverged_realisation`)."""
    if cell < 0:
        hint = "no cell is beyond the guard in the state read back (a value at a limit, rounded?)"
    elif any(name in _STEP_TESTS for name in failed):
        hint = (f"the likely cause is a time step too large for the stiffness (dt = {info.dt:.4g}, "
                f"omega_max dt = {info.omega_max * info.dt:.3f}; try a smaller --c-dt or --dt)")
    else:
        hint = ("a cell far from where the loading takes it, moving slowly; if it has no intact beam, only "
                "its substrate spring holds it")
    return f"realisation {info.index} diverged at step {step} (t = {step * info.dt:.4g}): {cause}; {hint}"


def collect_results(model, solver) -> list[RealisationResult]:
    """Copy the break logs, snapshots and final states of every realisation to the host."""
    s = solver.state
    host = _host_state(solver)  # the Gear state and break steps, also what a divergence is told from
    break_step = host["break_step"]
    break_value = s.beam_break_value.numpy().astype(np.float64)
    break_strain = s.beam_break_strain.numpy().astype(np.float64)
    break_mode = s.beam_break_mode.numpy()
    u = host["gear_u"][0].astype(np.float64)
    phi = host["gear_phi"][0].astype(np.float64)
    snap_step = s.sample_snapshot_step.numpy()
    snap_u = s.snapshot_u.numpy().astype(np.float64)
    snap_phi = s.snapshot_phi.numpy().astype(np.float64)
    counters = solver.counters()
    start_step = s.sample_start_step.numpy()
    params = model.params
    results = []
    for k, info in enumerate(model.samples):
        cells, beams = model.cell_slice(k), model.beam_slice(k)
        steps = break_step[beams]
        order = break_order(steps, break_value[beams])
        num_snap = model.num_snapshots
        taken = snap_step[k, :num_snap]
        intact_at = np.array([(steps < 0) | (steps > t) if t >= 0 else np.zeros(len(steps), bool) for t in taken])
        broken = int(counters["broken"][k])
        diverged = int(counters["diverged"][k])
        attrs = {
            "index": info.index,
            "lattice_seed": info.lattice_seed,
            "num_cells": info.num_cells,
            "num_beams": info.num_beams,
            "total_mass": float(model.lattices[k].total_mass),
            "mean_beam_stiffness": info.mean_beam_stiffness,
            "substrate_stiffness": info.substrate_stiffness,
            "omega_max": info.omega_max,
            "dt": info.dt,
            "final_step": int(counters["step"][k]),
            "start_step": int(start_step[k]),  # 0, or where a static preload started it
            "final_strain": params.rate * info.dt * int(counters["load_step"][k]),
            "final_damage": broken / info.num_beams,
            "stop_reason": "diverged" if diverged >= 0 else (
                "d_max" if broken >= info.max_broken else (
                    "eps_max" if counters["load_step"][k] >= info.max_load_step else "run stopped")),
            "diverged_step": diverged,
        }
        if diverged >= 0:
            attrs["diverged_cell"], _, attrs["diverged_cause"] = diverged_realisation(model, solver, k, host)
        results.append(
            RealisationResult(
                attrs=attrs,
                lattice=model.lattices[k],
                breaks={
                    "beam": order.astype(np.int64),
                    "step": steps[order].astype(np.int64),
                    "time": steps[order] * info.dt,
                    "strain": break_strain[beams][order],
                    "value": break_value[beams][order],
                    "mode": break_mode[beams][order].astype(np.int8),
                },
                snapshots={
                    "damage": np.asarray(params.snapshot_damages, dtype=float),
                    "step": taken.astype(np.int64),
                    "displacement": snap_u[:num_snap, cells],
                    "rotation": snap_phi[:num_snap, cells],
                    "intact": intact_at.reshape(num_snap, len(steps)),
                },
                final={"displacement": u[cells], "rotation": phi[cells], "intact": break_step[beams] < 0},
            )
        )
    return results


@dataclass
class RunSummary:
    """What a run did: its file, wall times and throughput. ``wall_time`` and ``cell_steps`` are
    the whole run's (a resumed run's earlier attempts included; cell-steps counted from each
    realisation's start step), ``solve_time`` and ``cell_steps_per_second`` this call's."""

    path: Path
    wall_time: float
    lattice_time: float
    solve_time: float
    cell_steps_per_second: float
    final_damage: np.ndarray
    final_strain: np.ndarray
    cell_steps: float


def checkpoint_path(output) -> Path:
    """Where the checkpoint of a run writing ``output`` lives: beside it, ``OUTPUT.ckpt``."""
    output = Path(output)
    return output.with_name(output.name + ".ckpt")


def save_checkpoint(path, params: Params, solver, *, wall_time: float):
    """Write the whole solver state atomically (temporary file, then rename).

    A crash while writing leaves the previous checkpoint as it was.
    """
    import json

    from .io import atomic_h5

    with atomic_h5(Path(path), "shrinkwarp.checkpoint", 1) as f:
        f.attrs["shrinkwarp_version"] = __version__
        f.attrs["solver_version"] = DYNAMIC_SOLVER_VERSION
        f.attrs["params_json"] = json.dumps(params.to_dict(), sort_keys=True)
        f.attrs["wall_time"] = wall_time
        for name, values in solver.state_arrays().items():
            f.create_dataset(name, data=values)


@contextmanager
def _checkpoint_file(path):
    """A checkpoint opened for reading: its format checked and its parameters parsed, yielded as
    (file, parameters as saved)."""
    import json

    import h5py

    from .io import RunFileError

    try:
        f = h5py.File(path, "r")
    except OSError:
        raise RunFileError(f"{path}: not a readable checkpoint") from None
    with f:
        if f.attrs.get("format") != "shrinkwarp.checkpoint":
            raise RunFileError(f"{path}: not a shrinkwarp checkpoint")
        missing = [k for k in ("params_json", "wall_time") if k not in f.attrs]
        if missing:
            raise RunFileError(f"{path}: an incomplete checkpoint (no {' or '.join(missing)})")
        try:
            saved = json.loads(f.attrs["params_json"])
        except (TypeError, ValueError):
            raise RunFileError(f"{path}: an incomplete checkpoint (its params_json is not JSON)") from None
        yield f, saved


def load_checkpoint(path, params: Params) -> tuple[dict, float]:
    """State arrays and elapsed wall time of a checkpoint; its parameters must equal ``params``
    (except the device and the chunk length, which do not change the physics), and its solver
    version ``DYNAMIC_SOLVER_VERSION``."""
    from .io import RunFileError

    with _checkpoint_file(path) as (f, saved):
        diff = _differences(f, saved, params)
        if diff:
            raise RunFileError(f"{path}: the checkpoint was made with other parameters ({describe_differences(diff)})")
        return {name: f[name][()] for name in f}, float(f.attrs["wall_time"])


def _differences(f, saved: dict, params: Params) -> dict:
    # a job retried on another worker may run on another GPU, with other chunks: same physics
    return params.differences(saved, solver_version=f.attrs.get("solver_version"))


def checkpoint_differences(path, params: Params) -> dict:
    """What keeps the checkpoint at ``path`` from resuming a run with ``params``: the parameters
    (and solver version) in which it differs, {name: (checkpoint's, these)}; empty if it resumes.
    A file that is no complete checkpoint raises ``RunFileError``, as resuming from it would."""
    with _checkpoint_file(path) as (f, saved):
        return _differences(f, saved, params)


def checkpoint_params(path) -> dict:
    """The parameters a checkpoint was made with (``Params.to_dict()``), to resume it as it was
    (fields it predates as its run had them, ``params.saved_params``)."""
    from .params import saved_params

    with _checkpoint_file(path) as (_, saved):
        return saved_params(saved)


def apply_preload(solver):
    """Start every realisation at ``params.preload`` of its first-break strain (shrinkwarp.preload)."""
    from .preload import preload_state

    pre = preload_state(solver.model, solver.model.params.preload)
    solver.state.gear_u.assign(pre["gear_u"])
    solver.state.gear_phi.assign(pre["gear_phi"])
    steps = pre["load_step"].astype(np.int32)
    solver.state.sample_load_step.assign(steps)
    solver.state.sample_step.assign(steps)  # as if loaded at the constant rate from t = 0
    solver.state.sample_start_step.assign(steps)  # ... but never integrated: not counted as work
    return pre


class RunStopped(Exception):
    """A run stopped on request at the end of a chunk (:func:`stop_on_signals`), its state saved
    to ``checkpoint`` (``OUTPUT.ckpt``), from which ``resume`` continues it; no run file written.
    ``checkpoint`` None: stopped between two runs (a sweep's jobs), nothing to save."""

    def __init__(self, checkpoint, reason: str):
        where = f"its state is in {checkpoint}" if checkpoint is not None else "between two jobs"
        super().__init__(f"stopped by {reason}: {where}")
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.reason = reason


class StopRequest:
    """Whether a stop was asked for (call it: True once asked); ``reason`` names the signal."""

    def __init__(self):
        self.reason = None

    def __call__(self) -> bool:
        return self.reason is not None


REPEAT_GRACE_S = 2.0  # a SIGTERM this soon after the first is its echo (GNU timeout sends two), not a second


@contextmanager
def stop_on_signals(signals=(signal.SIGTERM, signal.SIGINT)):
    """Turn the first of ``signals`` into a request to stop at the end of the current chunk.

    Yields a :class:`StopRequest` to pass as ``run_ensemble(stop=...)``: a run that sees it set
    saves a checkpoint at the end of its chunk and raises :class:`RunStopped`, so that a job cut
    off by ``timeout`` (SIGTERM) or Ctrl-C (SIGINT) loses at most one chunk, not the time since its
    last periodic checkpoint. A second signal acts as soon as Python runs again (a second SIGINT:
    KeyboardInterrupt; a SIGTERM more than ``REPEAT_GRACE_S`` after the first: termination; GNU
    ``timeout`` sends SIGTERM to the process and then to its group, so a repeat within that time
    is the same request). The previous handlers come back on exit. Outside the main thread (where
    Python cannot install handlers) the request never fires.
    """
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    first = {}

    def handler(signum, frame):
        if request.reason is None:
            request.reason = signal.Signals(signum).name
            first[signum] = time.monotonic()
        elif signum == signal.SIGINT:  # a second Ctrl-C: no more waiting for the chunk
            signal.signal(signum, signal.default_int_handler)
            raise KeyboardInterrupt
        elif time.monotonic() - first.get(signum, -math.inf) > REPEAT_GRACE_S:
            signal.signal(signum, signal.SIG_DFL)
            signal.raise_signal(signum)

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield request
    finally:
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)  # None: a handler set from C


def run_ensemble(params: Params, output, *, progress: bool = True, checkpoint_every: int = 0,
                 checkpoint_seconds: float = 0.0, resume: bool = False, log=print, stop=None) -> RunSummary:
    """Simulate ``params.samples`` realisations batched on ``params.device`` and write ``output``.

    Args:
        checkpoint_every: write the full state to ``OUTPUT.ckpt`` every this many chunks (0: never).
        checkpoint_seconds: or (> 0; not with ``checkpoint_every``) at the end of the first chunk
            that ends at least this many seconds after the last checkpoint (or, for the first,
            after the lattices were built and the state loaded): a crash costs at most that much
            work plus a chunk, whatever the card, and a long run on a fast card does not spend its
            time writing checkpoints (each writes the whole state: about 135 B per cell).
        resume: continue from ``OUTPUT.ckpt`` (made with the same parameters).
        log: where messages about diverging realisations go.
        stop: optional callable, asked at the end of every chunk (e.g. the :class:`StopRequest` of
            :func:`stop_on_signals`): when it returns True while a realisation is still active, the
            state is saved to ``OUTPUT.ckpt`` and :class:`RunStopped` raised (whatever the
            checkpoint options); ``resume`` continues from there.
    """
    import warp as wp

    from .model import build_model
    from .solver import Solver

    if checkpoint_every and checkpoint_seconds:
        raise ValueError("give checkpoint_every or checkpoint_seconds, not both")
    if not (checkpoint_seconds >= 0 and math.isfinite(checkpoint_seconds)):
        raise ValueError(f"checkpoint_seconds must be a finite number >= 0, got {checkpoint_seconds!r}")

    start = time.perf_counter()
    ckpt = checkpoint_path(output)
    lattices, seeds, omegas = build_lattices(params)
    model = build_model(lattices, params, lattice_seeds=seeds, omega_max=omegas)
    lattice_time = time.perf_counter() - start
    solver = Solver(model)
    earlier = 0.0
    if resume:
        if not ckpt.is_file():
            from .io import RunFileError

            raise RunFileError(f"{ckpt}: no checkpoint to resume from")
        arrays, earlier = load_checkpoint(ckpt, params)
        solver.load_state(arrays)
    elif params.preload > 0:
        apply_preload(solver)
    reported = set(np.flatnonzero(solver.counters()["diverged"] >= 0))
    stop_requested = stop
    chunks = 0
    last_checkpoint = time.perf_counter()

    def on_chunk(counters):
        nonlocal chunks, last_checkpoint
        chunks += 1
        stop = False
        new = [k for k in np.flatnonzero(counters["diverged"] >= 0) if k not in reported]
        host = _host_state(solver) if new else None
        for k in new:
            reported.add(k)
            cell, failed, cause = diverged_realisation(model, solver, k, host)
            log(divergence_message(model.samples[k], int(counters["diverged"][k]), cell, failed, cause))
            stop = stop or params.on_divergence == "stop-run"
        due = (checkpoint_every and chunks % checkpoint_every == 0) or (
            checkpoint_seconds and time.perf_counter() - last_checkpoint >= checkpoint_seconds)
        if stop:  # the run ends here and writes its file (on_divergence "stop-run")
            return True
        if stop_requested is not None and stop_requested() and counters["active"].any():
            save_checkpoint(ckpt, params, solver, wall_time=earlier + time.perf_counter() - start)
            raise RunStopped(ckpt, getattr(stop_requested, "reason", None) or "request")
        if due and counters["active"].any():
            save_checkpoint(ckpt, params, solver, wall_time=earlier + time.perf_counter() - start)
            last_checkpoint = time.perf_counter()
        return stop

    stats = solver.run(progress=progress, on_chunk=on_chunk)
    results = collect_results(model, solver)
    wall = earlier + time.perf_counter() - start
    attrs = {
        "mode": "simulation",
        "shrinkwarp_version": __version__,
        "solver_version": DYNAMIC_SOLVER_VERSION,
        "warp_version": wp.config.version,
        "device": str(model.device),
        "device_name": model.device.name,
        "wall_time": wall,
        "solve_time": stats["wall_time"],
        "cell_steps_per_second": stats["cell_steps_per_second"],
        "lattice_seed_rule": "numpy SeedSequence([seed, index]).generate_state(1, uint32)[0]",
    }
    path = write_run(output, params=params.to_dict(), attrs=attrs, realisations=results)
    ckpt.unlink(missing_ok=True)
    return RunSummary(
        path=path,
        wall_time=earlier + time.perf_counter() - start,
        lattice_time=lattice_time,
        solve_time=stats["wall_time"],
        cell_steps_per_second=stats["cell_steps_per_second"],
        final_damage=np.array([r.attrs["final_damage"] for r in results]),
        final_strain=np.array([r.attrs["final_strain"] for r in results]),
        cell_steps=float(sum((r.attrs["final_step"] - r.attrs["start_step"]) * r.attrs["num_cells"] for r in results)),
    )
