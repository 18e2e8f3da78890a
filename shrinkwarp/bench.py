"""Benchmark of the batched solver: throughput, a byte model, and the device's own copy bandwidth.

A step must read every cell's Gear state and every beam's data at least once, so it is memory
bound; the benchmark states how many bytes each kernel moves per step (``byte_model``), converts
the measured step time into an effective bandwidth and compares it with the bandwidth of a plain
Warp copy kernel measured in the same process. Two phases are timed: from rest (all beams intact,
no contacts) and after driving the ensemble to a given damage (broken beams evaluate contacts).
Speed is measured here and reported, never asserted in tests.
"""

from __future__ import annotations

import json
import re
import time

import numpy as np

__all__ = ["BENCH_C_DT", "byte_model", "copy_bandwidth", "run_benchmark"]

BENCH_C_DT = 0.1  # the time-step factor of every benchmark (see run_benchmark)


def byte_model(model) -> dict:
    """Bytes each step kernel must move per step in the intact state: every array element it
    reads or writes, counted once.

    ``beam_pass`` reads each beam's cells, break step and rest vector, and the corrected position
    (Gear values 0) and sample index of every cell. ``step_cells`` reads a cell's sample index, CSR offset,
    mass, inertia, predicted position and Gear values 1-5, and per incident beam end the link
    (neighbour index and intact flag) and the end's geometry (rest vector and width S0); it writes
    the six Gear values and the next predicted position. The neighbours' positions are gathered, but a
    cell's neighbours sit a few rows away in memory and are loaded by their own threads of the
    same pass, so they are counted once, as those threads' reads (``gathers_per_access`` gives
    the extra bytes if every gather went to memory). ``reset_count`` zeroes the NSLOTS counters of
    the contact candidate list and of the list ``contact_screen`` leaves. Contact evaluation of
    broken beams (polygon vertices, the candidate lists' counters and entries, results) is not in
    the model, and a broken end reads its contact result instead of its geometry, so once beams
    have broken the model is only a rough guide.
    Per-sample kernels and the launch latency of the seven kernels of a step (a few microseconds
    each, which matters at small sizes) move no modelled bytes.
    """
    from .kernels.step import NSLOTS

    s = np.dtype(np.float64 if model.params.precision == "float64" else np.float32).itemsize
    i4 = 4
    n, nb = model.num_cells, model.num_beams
    ends = 2 * nb
    vec3 = 3 * s  # (u_x, u_y, phi)
    kernels = {
        "reset_count": 2 * NSLOTS * i4,
        "beam_pass": nb * (2 * i4 + i4 + 2 * s) + n * (i4 + vec3),
        "contact_screen": 0,
        "contact_forces": 0,
        "sample_pass": 0,
        "step_cells": n * (2 * i4 + 2 * s + vec3 + 5 * vec3 + 6 * vec3 + vec3) + ends * (i4 + vec3),
        "advance_samples": 0,
    }
    gathers = ends * vec3 + nb * 2 * vec3  # neighbours' predicted positions; both ends' corrected ones
    return {
        "per_kernel": kernels,
        "total": int(sum(kernels.values())),
        "per_cell_step": sum(kernels.values()) / n,
        "gathers_per_access": int(gathers),
    }


def copy_bandwidth(device, *, nbytes: int | None = None, repeats: int = 20) -> float:
    """Bytes per second (read + write) of a plain Warp copy kernel on ``device``."""
    import warp as wp

    from .kernels.copy import copy_vec4

    device = wp.get_device(device)
    if nbytes is None:
        nbytes = 2 << 30 if device.is_cuda else 256 << 20
    n = nbytes // 16
    src = wp.ones(n, dtype=wp.vec4, device=device)
    dst = wp.zeros(n, dtype=wp.vec4, device=device)
    wp.launch(copy_vec4, dim=n, inputs=[src, dst], device=device)
    wp.synchronize_device(device)
    start = time.perf_counter()
    for _ in range(repeats):
        wp.launch(copy_vec4, dim=n, inputs=[src, dst], device=device)
    wp.synchronize_device(device)
    elapsed = time.perf_counter() - start
    return 2.0 * n * 16 * repeats / elapsed


def _time_steps(solver, steps, chunk):
    import warp as wp

    done = 0
    wp.synchronize_device(solver.model.device)
    start = time.perf_counter()
    while done < steps:
        solver.simulate(min(chunk, steps - done))
        done += min(chunk, steps - done)
    wp.synchronize_device(solver.model.device)
    return time.perf_counter() - start


def _kernel_times(solver, steps) -> dict:
    """Mean milliseconds per step of each kernel, from eager launches (CUDA event timing on a GPU)."""
    import warp as wp

    names = [name for name, command in solver._commands[0].items() if command is not None]  # (none: not launched)
    if not solver.model.device.is_cuda:  # CPU launches are synchronous: time each in step order
        out = dict.fromkeys(names, 0.0)
        solver.prime()
        for n in range(steps):
            for name, command in solver._commands[n % 2].items():
                if command is None:
                    continue
                start = time.perf_counter()
                command.launch()
                out[name] += (time.perf_counter() - start) / steps * 1e3
        return out
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    solver.simulate(steps, use_graph=False)
    results = wp.timing_end()
    out = {}
    for r in results:
        key = next((k for k in names if k in r.name), None)
        if key is None:  # a kernel outside the step (prime_cells, ...): its name without Warp's decorations
            found = re.search(r"__locals__(\w+?)_[0-9a-f]{8}", r.name)
            key = found.group(1) if found else r.name
        out[key] = out.get(key, 0.0) + r.elapsed / steps
    return out


def _set_rate(solver, rate):
    """Change the shrinking rate of every sample, keeping the current strain (load steps rescaled)."""
    m, st = solver.model, solver.state
    old = m.sample_rate_dt.numpy().astype(np.float64)
    new = np.array([rate * s.dt for s in m.samples])
    strain = old * st.sample_load_step.numpy()
    st.sample_load_step.assign(np.round(strain / new).astype(np.int32))
    m.sample_rate_dt.assign(new.astype(m.sample_rate_dt.numpy().dtype))


def run_benchmark(*, radius=30.0, samples=100, device="cuda:0", steps=2000, precision="float32",
                  damage=0.2, rate=1e-5, drive_rate=1e-3, chunk=500, seed=0, progress=True,
                  max_registers=None, contact_max_registers=None, compare_screen=False) -> dict:
    """Time the real solver at rest and after driving to ``damage``; returns a JSON-able dict.

    Both timed phases run at the shrinking rate ``rate``; between them the ensemble is driven to
    ``damage`` at the faster ``drive_rate`` (the kernels do the same work at any rate).
    ``max_registers`` and ``contact_max_registers`` cap the registers per thread of ``step_cells``
    and ``contact_forces`` on CUDA (tuning experiments; checked on any device, applied on CUDA only,
    which the JSON's ``register_caps_applied`` says). With ``compare_screen`` the cracked phase is
    timed once more by a second solver without ``contact_screen`` (``contact_forces`` takes every
    candidate), from the same state: ``cracked_without_screen``, and ``screen_states_equal``
    whether the two phases ended in the same bits (they should).
    """
    import warp as wp

    from .device import init_warp
    from .kernels.step import check_register_cap
    from .model import build_model
    from .params import Params
    from .run import build_lattices
    from .solver import Solver

    max_registers = check_register_cap("max_registers", max_registers)  # before the lattices are built
    contact_max_registers = check_register_cap("contact_max_registers", contact_max_registers)

    init_warp()
    dev = wp.get_device(device)
    # c_dt pinned at 0.1 (the default until 2026-12-24): a step costs the same at any time step,
    # but the cracked state the drive reaches and the damage the timed steps add depend on it, and
    # every bench file so far was made at 0.1
    params = Params(radius=radius, samples=samples, device=device, precision=precision, rate=rate,
                    d_max=0.95, eps_max=0.9, snapshot_damages=(), chunk_steps=chunk, seed=seed, c_dt=BENCH_C_DT)
    # the graph keeps pointers to the arrays, so changing the rate between phases is safe
    t0 = time.perf_counter()
    lattices, seeds, omegas = build_lattices(params)
    lattice_time = time.perf_counter() - t0
    free_before = dev.free_memory if dev.is_cuda else None
    model = build_model(lattices, params, lattice_seeds=seeds, omega_max=omegas)
    caps = (max_registers, contact_max_registers) if dev.is_cuda else (None, None)  # CUDA options
    solver = Solver(model, step_cells_max_registers=caps[0], contact_forces_max_registers=caps[1])
    memory = (free_before - dev.free_memory) if dev.is_cuda else None
    bytes_model = byte_model(model)
    copy_bw = copy_bandwidth(dev)

    solver.simulate(chunk)  # warm-up: compile, capture the graph
    phases = {}
    elapsed = _time_steps(solver, steps, chunk)
    phases["intact"] = {"steps": steps, "seconds": elapsed, "damage": float(_damage(solver))}
    kernel_ms_intact = _kernel_times(solver, min(steps, 200))
    # drive to the requested damage, then time again (contacts of broken beams now run)
    _set_rate(solver, drive_rate)
    while _damage(solver) < damage:
        solver.simulate(100)
        if not solver.counters()["active"].any():
            break
    _set_rate(solver, rate)
    start, start_damage = _host_state(solver), float(_damage(solver))  # the cracked state
    elapsed = _time_steps(solver, steps, chunk)
    phases["cracked"] = {"steps": steps, "seconds": elapsed, "start_damage": start_damage,
                         "damage": float(_damage(solver))}
    end = _host_state(solver) if compare_screen else None
    candidates = int(solver.contact_count.numpy().sum())  # of the last step: broken beams not cleared
    kept = int(solver.touch_count.numpy().sum())  # ... and of those, the ones the screen kept
    broken = int(solver.counters()["broken"].sum())
    kernel_ms = _kernel_times(solver, min(steps, 200))
    extra = {}
    if compare_screen:
        plain = Solver(model, solver.state, step_cells_max_registers=caps[0], contact_forces_max_registers=caps[1],
                       screen_contacts=False)
        plain.simulate(chunk)  # compile, capture (this moves the shared state on: reset next)
        plain.load_state(start)
        elapsed = _time_steps(plain, steps, chunk)
        phases["cracked_without_screen"] = {"steps": steps, "seconds": elapsed, "start_damage": start_damage,
                                            "damage": float(_damage(plain))}
        extra = {
            "screen_states_equal": all(np.array_equal(end[k], v) for k, v in _host_state(plain).items()),
            "contact_candidates_cracked_without_screen": int(plain.contact_count.numpy().sum()),
            "kernel_ms_per_step_cracked_without_screen": _kernel_times(plain, min(steps, 200)),
        }
    for phase in phases.values():
        per_step = phase["seconds"] / phase["steps"]
        phase["cell_steps_per_second"] = model.num_cells / per_step
        phase["beam_steps_per_second"] = model.num_beams / per_step
        phase["effective_bandwidth"] = bytes_model["total"] / per_step
        phase["bandwidth_ratio"] = phase["effective_bandwidth"] / copy_bw
    return {
        "device": str(dev),
        "device_name": dev.name,
        "warp_version": wp.config.version,
        "radius": radius,
        "samples": samples,
        "precision": precision,
        # the cracked phase's contact work depends on them (files without the key: rest outlines)
        "contact_outlines": params.contact_outlines,
        "c_dt": params.c_dt,  # (files without the key: 0.1)
        "cells": model.num_cells,
        "beams": model.num_beams,
        "lattice_seconds": lattice_time,
        "chunk_steps": chunk,
        "step_cells_max_registers": max_registers,
        "contact_forces_max_registers": contact_max_registers,
        "register_caps_applied": caps != (None, None),  # caps stays (None, None) off CUDA
        "copy_bandwidth": copy_bw,
        "bytes_per_step_model": bytes_model,
        "device_memory_bytes": memory,
        "device_memory_per_cell": None if memory is None else memory / model.num_cells,
        "phases": phases,
        "kernel_ms_per_step_intact": kernel_ms_intact,
        "kernel_ms_per_step_cracked": kernel_ms,
        "broken_beams_cracked": broken,
        "contact_candidates_cracked": candidates,
        "contact_kept_cracked": kept,
        "compare_screen": bool(compare_screen),
        **extra,
    }


def _host_state(solver) -> dict:
    """Host copies of the State's arrays (on the CPU ``numpy()`` gives views)."""
    return {name: np.array(a, copy=True) for name, a in solver.state_arrays().items()}


def _damage(solver):
    c = solver.counters()
    nb = np.array([s.num_beams for s in solver.model.samples])
    return float(np.mean(c["broken"] / nb))


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="shrinkwarp bench", description=__doc__.splitlines()[0])
    parser.add_argument("--radius", type=float, default=30.0)
    parser.add_argument("--samples", type=int, default=100)
    parser.add_argument("--device", default="cuda:0")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--precision", default="float32")
    parser.add_argument("--damage", type=float, default=0.2, help="damage of the second timed phase")
    parser.add_argument("--max-registers", type=int, default=None,
                        help="cap the registers per thread of step_cells on CUDA (tuning experiment)")
    parser.add_argument("--contact-max-registers", type=int, default=None,
                        help="cap the registers per thread of contact_forces on CUDA (tuning experiment)")
    parser.add_argument("--compare-screen", action="store_true",
                        help="time the cracked phase once more without contact_screen (tuning experiment)")
    parser.add_argument("-o", "--output", default=None, help="JSON file (default: print)")
    args = parser.parse_args(argv)
    from .kernels.step import check_register_cap

    for flag, cap in (("--max-registers", args.max_registers), ("--contact-max-registers", args.contact_max_registers)):
        try:
            check_register_cap(flag, cap)
        except ValueError as exc:
            parser.error(str(exc))
    result = run_benchmark(radius=args.radius, samples=args.samples, device=args.device, steps=args.steps,
                           precision=args.precision, damage=args.damage, max_registers=args.max_registers,
                           contact_max_registers=args.contact_max_registers, compare_screen=args.compare_screen)
    text = json.dumps(result, indent=1)
    if args.output:
        with open(args.output, "w") as fh:
            fh.write(text + "\n")
    print(text)
    return 0
