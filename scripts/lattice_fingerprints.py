"""Fingerprints of lattices built here, to tell whether another machine builds the same ones.

A lean run file (``shrinkwarp lean``) is analysed where its lattices are rebuilt from their seeds;
that needs the machine that made the run and the one that reads it to build the same lattices.
This writes, for the lattices of realisations 0 .. K-1 of a run's seed at each radius, SHA-256
hashes of ``beam_cells``, ``cell_area`` and ``vertex_position`` with the Python, NumPy and SciPy
versions; ``--compare`` tells two such files apart lattice by lattice.

    python scripts/lattice_fingerprints.py -o here.json                  # R = 30 (K = 20), 120 (K = 4)
    python scripts/lattice_fingerprints.py --compare here.json there.json

Measured 2026-12-24: Python 3.11.7, NumPy 2.4.6, SciPy 1.17.1 against Python 3.12.1, NumPy 2.5.2,
SciPy 1.18.1 (the GPU machine has Python 3.12.3 and NumPy 2.5.2): all 24 lattices the same in all
three arrays, bit for bit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np


def _sha(values, dtype) -> str:
    return hashlib.sha256(np.ascontiguousarray(np.asarray(values, dtype=dtype)).tobytes()).hexdigest()


def fingerprints(radii, samples, *, seed: int = 0, delta: float = 1.0) -> dict:
    import scipy

    from shrinkwarp.lattice import build_lattice
    from shrinkwarp.run import lattice_seed

    out = {"python": sys.version.split()[0], "numpy": np.__version__, "scipy": scipy.__version__, "seed": seed,
           "delta": delta, "lattices": {}}
    for radius, count in zip(radii, samples):
        for k in range(count):
            lat = build_lattice(float(radius), delta=delta, seed=lattice_seed(seed, k))
            out["lattices"][f"R{radius:g}_k{k}"] = {"beam_cells": _sha(lat.beam_cells, np.int64),
                                                    "cell_area": _sha(lat.cell_area, np.float64),
                                                    "vertex_position": _sha(lat.vertex_position, np.float64)}
    return out


def compare(a: dict, b: dict) -> list[str]:
    """Lines saying, per array, how many of the common lattices agree; the last is "all the same"
    only when there are common lattices and none of them differs."""
    common = sorted(set(a["lattices"]) & set(b["lattices"]))
    lines = [f"{a['python']} / NumPy {a['numpy']} / SciPy {a['scipy']} against "
             f"{b['python']} / NumPy {b['numpy']} / SciPy {b['scipy']}: {len(common)} lattices in both"]
    if not common:  # nothing compared is not agreement (e.g. fingerprints of other radii)
        return lines + ["no lattice in common: nothing compared"]
    differ = 0
    for name in ("beam_cells", "cell_area", "vertex_position"):
        bad = [k for k in common if a["lattices"][k][name] != b["lattices"][k][name]]
        differ += len(bad)
        lines.append(f"{name}: {len(common) - len(bad)} the same" + (f", differ: {', '.join(bad)}" if bad else ""))
    return lines if differ else lines + ["all the same"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=None, help="JSON file of the fingerprints")
    parser.add_argument("--radii", default="30,120")
    parser.add_argument("--samples", default="20,4", help="lattices per radius")
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"), help="compare two fingerprint files")
    args = parser.parse_args(argv)
    if args.compare:
        a, b = (json.loads(p.read_text()) for p in args.compare)
        lines = compare(a, b)
        print("\n".join(lines))
        return 0 if lines[-1] == "all the same" else 1
    radii = [float(x) for x in args.radii.split(",")]
    samples = [int(x) for x in args.samples.split(",")]
    if len(radii) != len(samples):
        parser.error("--radii and --samples need as many entries")
    out = fingerprints(radii, samples)
    text = json.dumps(out, indent=1)
    if args.output:
        args.output.write_text(text)
        print(f"wrote {args.output}: {len(out['lattices'])} lattices, Python {out['python']}, "
              f"NumPy {out['numpy']}, SciPy {out['scipy']}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
