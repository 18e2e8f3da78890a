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
