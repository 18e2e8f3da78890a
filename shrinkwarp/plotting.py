"""Pictures of crack patterns: cells drawn at their displaced positions, coloured by fragment."""

from __future__ import annotations

import numpy as np

from .analysis.fragments import fragment_labels

__all__ = ["deformed_polygons", "draw_pattern", "plot_run_patterns"]


def deformed_polygons(centroid, vertex_start, vertex_position, displacement=None, rotation=None, scale=1.0):
    """List of (n_i, 2) polygons x = c + s u + R(s phi) (v - c), with s an exaggeration factor."""
    n = len(centroid)
    u = np.zeros((n, 2)) if displacement is None else np.asarray(displacement, dtype=float)
    phi = np.zeros(n) if rotation is None else np.asarray(rotation, dtype=float)
    owner = np.repeat(np.arange(n), np.diff(vertex_start))
    local = vertex_position - centroid[owner]
    c, s = np.cos(scale * phi[owner]), np.sin(scale * phi[owner])
    rotated = np.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]], axis=1)
    points = centroid[owner] + scale * u[owner] + rotated
    return np.split(points, vertex_start[1:-1])


def draw_pattern(ax, lattice, displacement, rotation, intact, *, scale=1.0, seed=0):
    """Draw one realisation on a matplotlib axis; cells of a fragment share a colour.

    ``lattice`` is anything with the Lattice fields (a Lattice or an HDF5 group).
    """
    from matplotlib.collections import PolyCollection

    centroid = np.asarray(lattice["cell_centroid"] if hasattr(lattice, "keys") else lattice.cell_centroid)
    get = (lambda k: np.asarray(lattice[k])) if hasattr(lattice, "keys") else (lambda k: getattr(lattice, k))
    labels = fragment_labels(len(centroid), get("beam_cells"), intact)
    polys = deformed_polygons(centroid, get("cell_vertex_start"), get("vertex_position"), displacement, rotation, scale)
    colours = np.random.default_rng(seed).random((labels.max() + 1, 3)) * 0.75 + 0.2
    ax.add_collection(PolyCollection(polys, facecolors=colours[labels], edgecolors="none"))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_axis_off()
    return labels


def plot_run_patterns(run_file, png_path, *, max_panels=4, scale=1.0):
    """PNG of the final crack pattern of the first realisations of a run file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io import open_run

    with open_run(run_file) as f:
        groups = [f["realisations"][k] for k in sorted(f["realisations"])][:max_panels]
        cols = min(len(groups), 2)
        rows = int(np.ceil(len(groups) / cols))
        fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 4.5 * rows), squeeze=False)
        for ax, g in zip(axes.ravel(), groups):
            fin = g["final"]
            labels = draw_pattern(
                ax, g["lattice"], fin["displacement"][()], fin["rotation"][()], fin["intact"][()], scale=scale
            )
            ax.set_title(
                f"realisation {g.attrs['index']}: d = {g.attrs['final_damage']:.3f}, "
                f"eps_s = {g.attrs['final_strain']:.4f}\n{labels.max() + 1} fragments",
                fontsize=9,
            )
        for ax in axes.ravel()[len(groups):]:
            ax.set_axis_off()
        fig.suptitle(
            f"R = {f.attrs['radius']:g}, D_s/<D_b> = {f.attrs['adhesion']:g}: final crack pattern, cells coloured by fragment",
            fontsize=10,
        )
        fig.tight_layout()
        fig.savefig(png_path, dpi=130)
        plt.close(fig)
    return png_path


def plot_analysis(analysis, prefix) -> list:
    """Quick-look PNGs of an analysis: ``PREFIX_curves.png``, ``PREFIX_pm.png``, ``PREFIX_pattern.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .analysis.fragments import labels_at_damage
    from .io import open_run
    from .lean import is_lean, rebuilt_lattice

    prefix = str(prefix)
    c, crit, run = analysis.curves, analysis.critical, analysis.run
    title = f"{run.attrs.get('mode', 'simulation')}, R = {run.params.get('radius', '?')}, K = {c.samples}"
    if run.attrs.get("mode") == "simulation":
        title += f", D_s/<D_b> = {run.params.get('adhesion')}"
    written = []

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, label in (("m_max", "<M_max>/M0"), ("m_second", "<M_max^2nd>/M0"), ("m_av_m0", "<M_av>/M0")):
        y, e = getattr(c, name), c.errors[name]
        ax1.plot(c.damage, y, label=label)
        ax1.fill_between(c.damage, y - e, y + e, alpha=0.3)
    ax1.set_yscale("log")
    ax1.set_ylim(bottom=max(1e-5, 0.3 / max(1, np.mean([h.num_cells for h in run.histories]))))
    ax1.set_xlabel("damage d")
    ax1.legend(fontsize=8)
    ax2.plot(c.damage, c.m_av, color="C2")
    ax2.fill_between(c.damage, c.m_av - c.errors["m_av"], c.m_av + c.errors["m_av"], color="C2", alpha=0.3)
    ax2.set_xlabel("damage d")
    ax2.set_ylabel("<M_av> (mean cell masses)")
    for ax in (ax1, ax2):
        ax.axvline(crit.d_c, color="k", ls="--", lw=0.8)
        ax.axvline(crit.d_second, color="C1", ls=":", lw=0.8)
    ax2.set_title(f"d_c = {crit.d_c:.4f} +- {crit.d_c_err:.4f}; max of M_2nd at {crit.d_second:.4f}", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    written.append(f"{prefix}_curves.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)

    if analysis.distributions:
        from .analysis.distributions import pdf_power_law
        from .analysis.stats import ks_power_law_accepted

        fig, ax = plt.subplots(figsize=(6, 4.5))
        for k, entry in enumerate(analysis.distributions):
            h = entry["histogram"]
            ok = h.counts > 0
            colour = f"C{k}"
            ax.errorbar(h.centres[ok], h.density[ok], h.density_err[ok], fmt="o", ms=3, color=colour,
                        label=f"d = {entry['damage']:.3f}")
            comp = entry.get("comparison")
            if comp is not None:
                lo = comp.m_min
                hi = comp.m_max if comp.m_max is not None else h.edges[-1]
                m = np.geomspace(lo, hi, 100)
                # fits are normalised on their range: scale to the fraction of all masses inside it
                frac = comp.n / h.n_total
                ks = {f"ks_{key}": value for key, value in entry.get("ks", {}).items()}
                if ks_power_law_accepted(ks):  # the power law on the range the KS distance chose
                    lo_ks, tau = ks["ks_m_min"], ks["ks_power_law_tau"]
                    pl_m = np.geomspace(lo_ks, hi, 100)
                    ax.plot(pl_m, ks["ks_n"] / h.n_total * pdf_power_law(pl_m, tau, lo_ks, hi),
                            color=colour, ls="--", lw=1, label=f"tau = {tau:.2f} (m >= {lo_ks:.3g}, KS)")
                ax.plot(m, frac * comp.lognormal.pdf(m), color=colour, ls="-", lw=1,
                        label=f"log-normal, m >= {lo:g} (AIC: {comp.preferred})")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("fragment mass m (mean cell masses)")
        ax.set_ylabel("p(m)")
        ax.legend(fontsize=7)
        ax.set_title(title, fontsize=9)
        fig.tight_layout()
        written.append(f"{prefix}_pm.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 6))
    real = run.realisations[0]
    # at d_c, or (no peak inside the grid: d_c is NaN) at the end of the grid
    at, where = (crit.d_c, "d_c") if np.isfinite(crit.d_c) else (float(c.damage[-1]), "d (no d_c)")
    labels = labels_at_damage(real["beam_cells"], real["break_order"], len(real["cell_area"]), at)
    with open_run(real["path"]) as f:
        g = f["realisations"][real["name"]]
        if is_lean(f.attrs):  # no geometry in the file: the lattice rebuilt from its seed and checked
            lattice = rebuilt_lattice(real["path"], dict(f.attrs), g)
            centroid, start, vertices = lattice.cell_centroid, lattice.cell_vertex_start, lattice.vertex_position
        else:
            lat = g["lattice"]
            centroid, start, vertices = lat["cell_centroid"][()], lat["cell_vertex_start"][()], lat["vertex_position"][()]
        polys = deformed_polygons(np.asarray(centroid), np.asarray(start), np.asarray(vertices))
    from matplotlib.collections import PolyCollection

    colours = np.random.default_rng(0).random((labels.max() + 1, 3)) * 0.75 + 0.2
    ax.add_collection(PolyCollection(polys, facecolors=colours[labels], edgecolors="none"))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_axis_off()
    ax.set_title(f"{title}\nrealisation {real['attrs'].get('index', 0)} at {where} = {at:.3f}: "
                 f"{labels.max() + 1} fragments (undeformed cells)", fontsize=9)
    fig.tight_layout()
    written.append(f"{prefix}_pattern.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)
    return written
