"""How many contact candidates a cracked layer has, how many the screen keeps, how many overlap.

The contact work of a step depends on these counts (`docs/performance.md`): ``beam_pass`` lists
the broken beams whose cells may touch, ``contact_screen`` keeps those that its separating-axis
test does not prove apart, and ``contact_forces`` clips those. The layer is driven at
``--drive-rate`` to each damage of ``--damages``, relaxed for ``--relax`` steps at the default
rate, and counted after that step:

    python scripts/contact_census.py --radius 30 --adhesion 0.08 --outlines shrunk --device cpu

prints one line per damage (and writes them as JSON with ``-o``).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def census(*, radius, samples, adhesion, outlines, device, drive_rate, relax, damages, seed=0, c_dt=0.1) -> list[dict]:
    import warp as wp

    from shrinkwarp.bench import _damage, _set_rate
    from shrinkwarp.device import init_warp
    from shrinkwarp.model import build_model
    from shrinkwarp.params import Params
    from shrinkwarp.run import build_lattices
    from shrinkwarp.solver import Solver

    init_warp()
    params = Params(radius=radius, samples=samples, device=device, adhesion=adhesion, contact_outlines=outlines,
                    d_max=0.95, eps_max=0.9, snapshot_damages=(), seed=seed, c_dt=c_dt)
    lattices, seeds, omegas = build_lattices(params)
    solver = Solver(build_model(lattices, params, lattice_seeds=seeds, omega_max=omegas))
    m = solver.model
    rows = []
    for target in damages:
        _set_rate(solver, drive_rate)
        while _damage(solver) < target:
            solver.simulate(100)
            if not solver.counters()["active"].any():
                raise SystemExit(f"every realisation stopped before damage {target}")
        _set_rate(solver, params.rate)
        solver.simulate(relax)
        # the lists of a step at the current state (the diagnostic pass: beam_pass without
        # breaking, contact_screen, contact_forces), then, independently of the screen, the
        # contacts of every candidate: which of them overlap
        solver._beam_pass(0)
        beams = _entries(solver.contact_count, solver.contact_beams)
        kept = _entries(solver.touch_count, solver.touch_beams)
        every = wp.zeros_like(solver.contact_result)
        threads = solver._contact_threads
        wp.launch(solver.kernels.contact_forces, dim=threads, device=m.device, inputs=solver.contact_forces_inputs(
            solver.contact_count, solver.contact_beams, solver.pos_pred[0], threads, every))
        overlapping = np.flatnonzero(np.any(every.numpy() != 0, axis=1))
        if not np.isin(overlapping, kept).all():
            raise SystemExit("contact_screen dropped an overlapping pair")  # (a bug: the tests check it too)
        rows.append({
            "damage": _damage(solver),
            "beams": m.num_beams,
            "broken": int((solver.state.beam_break_step.numpy() >= 0).sum()),
            "candidates": len(beams),
            "kept": len(kept),
            "overlapping": len(overlapping),
        })
    return rows


def _entries(count, beams) -> np.ndarray:
    """The entries of a list of NSLOTS segments (``beam_pass`` / ``contact_screen`` layout)."""
    from shrinkwarp.kernels.step import COUNTER_STRIDE, NSLOTS

    cap = beams.shape[0] // NSLOTS
    listed = beams.numpy()
    return np.concatenate([listed[s * cap : s * cap + n] for s, n in enumerate(count.numpy()[::COUNTER_STRIDE])])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--radius", type=float, default=30.0)
    parser.add_argument("--samples", type=int, default=1)
    parser.add_argument("--adhesion", type=float, default=0.08)
    parser.add_argument("--outlines", choices=("shrunk", "rest"), default="shrunk")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--drive-rate", type=float, default=2e-4, help="shrinking rate between the counts")
    parser.add_argument("--relax", type=int, default=1000, help="steps at the default rate before each count")
    parser.add_argument("--damages", default="0.1,0.2,0.3,0.4", help="comma-separated damages to count at")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--c-dt", type=float, default=0.1,
                        help="time-step factor (default 0.1, not the package's 0.2: the states of the census "
                             "files made before 2026-12-24)")
    parser.add_argument("-o", "--output", default=None, help="JSON file")
    args = parser.parse_args(argv)
    try:
        damages = [float(d) for d in args.damages.split(",")]
    except ValueError:
        parser.error(f"--damages must be comma-separated numbers, got {args.damages!r}")
    if not all(0 < d < 0.95 for d in damages):
        parser.error("--damages must lie in (0, 0.95)")
    from shrinkwarp.params import Params

    try:
        Params(c_dt=args.c_dt)
    except ValueError as err:
        parser.error(f"--c-dt: {err}")
    rows = census(radius=args.radius, samples=args.samples, adhesion=args.adhesion, outlines=args.outlines,
                  device=args.device, drive_rate=args.drive_rate, relax=args.relax, damages=damages, seed=args.seed,
                  c_dt=args.c_dt)
    for r in rows:
        print(f"d {r['damage']:.3f}: {r['broken']} of {r['beams']} beams broken, {r['candidates']} candidates, "
              f"{r['kept']} kept by the screen, {r['overlapping']} overlapping")
    if args.output:
        with open(args.output, "w") as fh:
            json.dump({"arguments": vars(args), "rows": rows}, fh, indent=1)
            fh.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
