"""Bond percolation on the simulation's own lattices: the reference system (MODEL.md section 6).

Beams break in a uniformly random order, one per step, until d_max. The file has the layout of a
simulation run (mode "percolation"), so every analysis runs on it unchanged; there is no
mechanics, so times, strains and criterion values are NaN and there are no snapshots.
"""

from __future__ import annotations

import math
import time

import numpy as np

from . import __version__
from .io import RealisationResult, no_snapshots, write_run
from .params import Params
from .run import build_lattices

__all__ = ["percolation_order", "run_percolation"]


def percolation_order(num_beams: int, seed: int, index: int, d_max: float) -> np.ndarray:
    """The first ceil(d_max N_B) beams of a uniformly random permutation (own stream per realisation)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, 0x9E3779B9]))
    return rng.permutation(num_beams)[: int(math.ceil(d_max * num_beams - 1e-9))]


def run_percolation(params: Params, output, *, progress: bool = True):
    """Percolation ensemble on the lattices of ``params`` (radius, samples, seed, delta); writes ``output``."""
    from tqdm.auto import tqdm

    start = time.perf_counter()
    lattices, seeds, _ = build_lattices(params, with_omega=False)
    results = []
    for k, (lat, lat_seed) in enumerate(tqdm(list(zip(lattices, seeds)), disable=not progress, leave=False, unit="sample")):
        index = params.first_sample + k
        order = percolation_order(lat.num_beams, params.seed, index, params.d_max)
        n, nb = len(order), lat.num_beams
        nan = np.full(n, np.nan)
        intact = np.ones(nb, dtype=bool)
        intact[order] = False
        results.append(
            RealisationResult(
                attrs={
                    "index": index,
                    "lattice_seed": lat_seed,
                    "num_cells": lat.num_cells,
                    "num_beams": nb,
                    "total_mass": float(lat.total_mass),
                    "mean_beam_stiffness": float(lat.mean_beam_stiffness),
                    "final_step": n,
                    "final_damage": n / nb,
                    "stop_reason": "d_max",
                },
                lattice=lat,
                breaks={
                    "beam": order.astype(np.int64),
                    "step": np.arange(1, n + 1, dtype=np.int64),
                    "time": nan,
                    "strain": nan,
                    "value": nan,
                    "mode": np.zeros(n, dtype=np.int8),
                },
                snapshots=no_snapshots(lat.num_cells, nb),
                final={"displacement": np.zeros((lat.num_cells, 2)), "rotation": np.zeros(lat.num_cells), "intact": intact},
            )
        )
    attrs = {
        "mode": "percolation",
        "shrinkwarp_version": __version__,
        "device": "none",
        "wall_time": time.perf_counter() - start,
        "lattice_seed_rule": "numpy SeedSequence([seed, index]).generate_state(1, uint32)[0]",
        "order_rule": "numpy default_rng(SeedSequence([seed, index, 0x9E3779B9])).permutation(N_B)",
    }
    params_dict = {k: v for k, v in params.to_dict().items() if k in _LATTICE_PARAMS}
    return write_run(output, params=params_dict, attrs=attrs, realisations=results)


# the parameters that mean something for percolation
_LATTICE_PARAMS = ("radius", "samples", "seed", "first_sample", "delta", "d_max")
