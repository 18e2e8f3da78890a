"""Energy of an unbroken shrinking layer against its quasi-static value (issue 6, item 1).

With breaking off, a layer shrunk at rate s should follow the static linear response to the
current shrinkage: the elastic energy (beams plus substrate springs) is U_static(eps) = eps^2 U_1,
the energy of the unit-shrinkage response (``shrinkwarp.preload.unit_shrinkage_response``) scaled
by eps^2, and the kinetic energy stays a small fraction of it. With damping the layer tracks the
static state ever more closely as eps grows (the start-up transient decays) and moves with it,
u = eps(t) u_1, whose kinetic energy is s^2 (sum m u_1^2 + J phi_1^2) / 2; without damping the
transient of starting at rest stays as an oscillation about that motion: each mode's velocity is
s u_1 (1 - cos w t), so the kinetic energy averages 3/2 of the quasi-static value, and the elastic
energy deviates from U_static by an amount fixed by s, not by eps, so its relative size falls as
the layer is loaded.

    python scripts/validate_energy.py --radius 15 --strain 0.006 -o docs/results/energy_R15.json
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def energies(solver, model) -> dict:
    """Elastic (beams + substrate) and kinetic energy of sample 0 at the current state."""
    s = solver.state
    u = s.gear_u.numpy().astype(np.float64)
    phi = s.gear_phi.numpy().astype(np.float64)
    info = model.samples[0]
    lat = model.lattices[0]
    dt = info.dt
    beams = solver.beam_energies().sum()
    substrate = 0.5 * info.substrate_stiffness * np.sum(u[0] ** 2)
    kinetic = 0.5 * np.sum(lat.cell_area[:, None] * (u[1] / dt) ** 2) + 0.5 * np.sum(lat.cell_inertia * (phi[1] / dt) ** 2)
    return {"elastic": float(beams + substrate), "kinetic": float(kinetic)}


class StaticReference:
    """U_static at any loading step: the unit-shrinkage static response, scaled and set into a
    second solver of the same lattice, whose energy functions are those of the run."""

    def __init__(self, lattice, params):
        from shrinkwarp.model import build_model
        from shrinkwarp.preload import unit_shrinkage_response
        from shrinkwarp.solver import Solver

        self.model = build_model([lattice], params)
        self.info = self.model.samples[0]
        self.u1, self.phi1 = unit_shrinkage_response(lattice, self.info.substrate_stiffness)
        self.solver = Solver(self.model)
        self.rate = params.rate
        # kinetic energy of the quasi-static motion u = eps(t) u_1 at d eps / dt = s
        self.kinetic = 0.5 * params.rate**2 * (np.sum(lattice.cell_area[:, None] * self.u1**2)
                                               + np.sum(lattice.cell_inertia * self.phi1**2))

    def energy(self, load_step: int) -> float:
        eps = self.rate * self.info.dt * load_step
        self.solver.state.set_configuration(eps * self.u1, eps * self.phi1)
        self.solver.state.sample_load_step.assign(np.array([load_step], dtype=np.int32))
        return energies(self.solver, self.model)["elastic"]


def run(radius: float, strain: float, rate: float, damping: float, every: int, seed: int) -> dict:
    from shrinkwarp.lattice import build_lattice
    from shrinkwarp.model import build_model
    from shrinkwarp.params import Params
    from shrinkwarp.solver import Solver

    params = Params(radius=radius, samples=1, seed=seed, rate=rate, damping=damping, breaking=False,
                    precision="float64", device="cpu", snapshot_damages=(), eps_max=0.9)
    lattice = build_lattice(radius, delta=params.delta, seed=seed)
    model = build_model([lattice], params)
    solver = Solver(model)
    static = StaticReference(lattice, params)
    info = model.samples[0]
    total = int(round(strain / (rate * info.dt)))
    rows = []
    done = 0
    while done < total:
        solver.simulate(every, use_graph=False)
        done += every
        load = int(solver.state.sample_load_step.numpy()[0])
        rows.append({"strain": rate * info.dt * load, "load_step": load, **energies(solver, model),
                     "static": static.energy(load)})
    eps = np.array([r["strain"] for r in rows])
    ratio = np.array([r["elastic"] for r in rows]) / np.array([r["static"] for r in rows])
    kinetic = np.array([r["kinetic"] for r in rows])
    late = eps >= 0.5 * eps[-1]
    return {
        "damping": damping, "rate": rate, "dt": info.dt, "steps": done, "cells": info.num_cells,
        "sample_every_steps": every,
        "rows": rows,
        "static_loglog_slope": float(np.polyfit(np.log(eps[1:]), np.log([r["static"] for r in rows[1:]]), 1)[0]),
        "kinetic_quasistatic": static.kinetic,
        "elastic_over_static_last": float(ratio[-1]),
        "elastic_over_static_late_range": [float(ratio[late].min()), float(ratio[late].max())],
        "kinetic_late_mean_over_quasistatic": float(kinetic[late].mean() / static.kinetic),
    }


def plot(results, png):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    for res in results:
        eps = np.array([r["strain"] for r in res["rows"]])
        ratio = np.array([r["elastic"] / r["static"] for r in res["rows"]])
        kin = np.array([r["kinetic"] for r in res["rows"]]) / res["kinetic_quasistatic"]
        label = f"gamma = {res['damping']:g}"
        axes[0].semilogy(eps, np.abs(ratio - 1.0), label=label, lw=0.8)
        axes[1].plot(eps, kin, label=label, lw=0.6)
    axes[0].set(xlabel="shrinkage strain", ylabel="|U_elastic / U_static - 1|")
    axes[1].set(xlabel="shrinkage strain", ylabel="kinetic energy / that of u = eps(t) u_1")
    axes[0].legend()
    fig.savefig(png, dpi=130)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--radius", type=float, default=15.0)
    parser.add_argument("--strain", type=float, default=0.006, help="shrink to this strain")
    parser.add_argument("--rate", type=float, default=1e-5)
    parser.add_argument("--dampings", default="0.1,0", help="comma-separated damping values")
    parser.add_argument("--every", type=int, default=37, help="steps between energy samples")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("-o", "--output", default="energy.json")
    args = parser.parse_args(argv)
    results = [run(args.radius, args.strain, args.rate, float(g), args.every, args.seed)
               for g in args.dampings.split(",")]
    out = {"radius": args.radius, "strain": args.strain, "rate": args.rate, "seed": args.seed, "runs": results}
    with open(args.output, "w") as fh:
        json.dump(out, fh, indent=1)
    plot(results, args.output.rsplit(".", 1)[0] + ".png")
    for res in results:
        print(f"damping {res['damping']:g}: {res['steps']} steps, U/U_static at the end {res['elastic_over_static_last']:.5f}, "
              f"in the second half {res['elastic_over_static_late_range'][0]:.5f}-{res['elastic_over_static_late_range'][1]:.5f}, "
              f"mean kinetic energy in the second half / that of quasi-static motion {res['kinetic_late_mean_over_quasistatic']:.3f}, "
              f"d log U_static / d log eps = {res['static_loglog_slope']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
