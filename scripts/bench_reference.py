"""Throughput of the tests' float64 NumPy reference force field (tests/reference.py), for the README's
ratio table of issue 5: cell-steps per second if a step cost one reference force evaluation plus
a Gear update, on the same lattices the solver benchmark uses.

    python scripts/bench_reference.py --radius 30 --repeats 3
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import reference  # noqa: E402  (the independent NumPy implementation of the tests)

from shrinkwarp.params import Params  # noqa: E402
from shrinkwarp.run import build_lattices  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--radius", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--broken", type=float, default=0.0, help="fraction of beams broken (contacts)")
    args = parser.parse_args(argv)
    params = Params(radius=args.radius, samples=1)
    (lattice,), _, _ = build_lattices(params, with_omega=False)
    n = lattice.num_cells
    rng = np.random.default_rng(0)
    owner = np.repeat(np.arange(n), np.diff(lattice.cell_vertex_start))
    kwargs = dict(
        centroid=lattice.cell_centroid, area=lattice.cell_area, inertia=lattice.cell_inertia,
        vertex_start=lattice.cell_vertex_start, vertex_local=lattice.vertex_position - lattice.cell_centroid[owner],
        beam_cells=lattice.beam_cells, beam_intact=rng.random(lattice.num_beams) >= args.broken,
        beam_width=lattice.beam_width, u=rng.normal(scale=1e-3, size=(n, 2)), phi=rng.normal(scale=1e-3, size=n),
        v=np.zeros((n, 2)), omega=np.zeros(n), strain=0.005,
        substrate_stiffness=params.adhesion * lattice.mean_beam_stiffness, damping=params.damping,
    )
    times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        reference.force_field(**kwargs)
        times.append(time.perf_counter() - start)
    best = min(times)
    result = {"radius": args.radius, "cells": n, "beams": lattice.num_beams, "broken_fraction": args.broken,
              "seconds_per_force_field": best, "cell_steps_per_second": n / best}
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
