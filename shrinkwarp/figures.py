"""The paper's figures (Szatmari et al., Figs. 1-11), one function each, from loaded data.

Every ``figN_*`` function takes the data it draws, already loaded, and an empty matplotlib
``Figure`` in which it lays out its own axes, and returns that figure; none of them looks for
files. The data are:

- statistics dicts of ``shrinkwarp.analysis.stats.read_stats`` (curves versus damage with errors,
  ``d_c``, p(m) histograms with their fits); their ``attrs`` give R and the adhesion;
- :class:`Pattern`, one realisation of a run file (lattice, break log, snapshots), read by
  :func:`read_pattern` (also from a lean run file, its lattice rebuilt from its seed); the intact
  beams at any damage follow from the break log;
- collapse results of ``shrinkwarp.analysis.collapse.collapse_analysis``, or the JSON that
  ``shrinkwarp collapse`` writes (decoded), both read through :func:`collapse_parameters`;
- the crack-field JSON of ``shrinkwarp crack-field`` (decoded) for Fig. 2.

A ``Figure`` needs no pyplot: ``matplotlib.figure.Figure(figsize=...)`` and ``fig.savefig``
work on any backend, which is how ``scripts/make_figures.py`` draws.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "PAPER",
    "Pattern",
    "read_pattern",
    "draw_fragments",
    "collapse_parameters",
    "crack_field_entries",
    "fig1_lattice",
    "fig2_crack_field",
    "fig3_time_evolution",
    "fig4_adhesion_patterns",
    "fig5_average_mass",
    "fig6_largest_fragments",
    "fig7_order_parameter_collapse",
    "fig8_susceptibility_collapse",
    "fig9_critical_shift",
    "fig10_mass_distributions",
    "fig11_exponents",
]

# What the paper reports (MODEL.md section 7): at D_s/<D_b> = 0.08 unless keyed by adhesion.
PAPER = {
    "adhesion": 0.08,
    "d_c_120": 0.171,
    "d_c_inf": 0.15,
    "inv_nu": 0.75,
    "beta_nu": 0.112,
    "gamma_nu": 1.80,
    "nu": 1.33,
    "beta": 0.149,
    "gamma": 2.4,
    "tau": 2.0,
    "kappa": 0.30,
    "kappa_err": 0.04,
    "A": {5.0: 0.25, 0.001: 3.1},
}


_LABEL = {
    "inv_nu": r"$1/\nu$",
    "beta_nu": r"$\beta/\nu$",
    "gamma_nu": r"$\gamma/\nu$",
    "nu": r"$\nu$",
    "beta": r"$\beta$",
    "gamma": r"$\gamma$",
}
_ADHESION = r"$D_s/\langle D_b\rangle$"


# ----------------------------------------------------------------------------------- helpers


def _field(obj, name):
    """A lattice field from a Lattice, a Pattern, a dict or an HDF5 group."""
    if hasattr(obj, "keys"):
        return np.asarray(obj[name])
    return np.asarray(getattr(obj, name))


def _attr(stats: dict, name: str, default=math.nan) -> float:
    value = stats.get("attrs", {}).get(name, default)
    try:
        return float(value)
    except (TypeError, ValueError):
        return default


def _is_percolation(stats: dict) -> bool:
    return str(stats.get("attrs", {}).get("source_mode", "simulation")) == "percolation"


def _adhesion_colour(adhesion: float):
    """One colour per adhesion, the same in every figure (log scale over the paper's range)."""
    from matplotlib import colormaps

    if not np.isfinite(adhesion) or adhesion <= 0:
        return "k"
    t = (math.log10(adhesion) + 3.0) / (math.log10(5.0) + 3.0)
    return colormaps["viridis"](min(max(t, 0.0), 1.0) * 0.9)


def _panel_label(ax, k: int, *, inside=True):
    text = f"({'abcdefgh'[k]})"
    if inside:
        ax.text(0.03, 0.97, text, transform=ax.transAxes, va="top", ha="left", fontsize=10, fontweight="bold")
    else:
        ax.set_title(text, loc="left", fontsize=10, fontweight="bold")


def _check_stats(stats, what: str) -> dict:
    if not isinstance(stats, dict) or "curves" not in stats or "damage" not in stats["curves"]:
        raise ValueError(f"{what}: expected a statistics dict of read_stats (with 'curves')")
    return stats


def _curve(stats: dict, name: str):
    c = stats["curves"]
    if name not in c:
        raise ValueError(f"the statistics hold no curve {name!r} (have {sorted(c)})")
    y = np.asarray(c[name], dtype=float)
    err = np.asarray(c.get(name + "_err", np.zeros_like(y)), dtype=float)
    return np.asarray(c["damage"], dtype=float), y, err


def _band(ax, x, y, err, *, colour, label, log=False, **kw):
    """A line with its error band. ``log``: for a log axis, where mean - error <= 0 the band runs
    to below the axis (its lower edge at 1e-300 until ``_log_bottom`` raises it to three decades
    below the axis), as the band 0 .. mean + error does on a linear axis. The band's lower edge
    does not enter the data limits (a lower edge near zero, mean - error cancelling to round-off,
    would stretch a log axis over decades): ``_log_bottom`` sets the bottom."""
    from matplotlib.collections import PolyCollection

    (line,) = ax.plot(x, y, color=colour, label=label, **kw)
    lo, hi = y - err, y + err
    if not log:
        ax.fill_between(x, lo, hi, color=colour, alpha=0.25, lw=0)
        return line
    lo = np.where(lo > 0, lo, 1e-300)
    ok = np.isfinite(x) & np.isfinite(lo) & np.isfinite(hi) & (hi > 0)
    # one polygon per run of drawable points, as fill_between splits at NaN
    cuts = np.flatnonzero(np.diff(ok.astype(int))) + 1
    polygons = [np.concatenate([np.column_stack([x[run], lo[run]]), np.column_stack([x[run], hi[run]])[::-1]])
                for run in np.split(np.arange(len(x)), cuts) if len(run) > 1 and ok[run[0]]]
    band = PolyCollection(polygons, facecolors=colour, alpha=0.25, linewidths=0)
    band.log_band = True  # for _log_bottom
    ax.add_collection(band, autolim=False)
    ax.update_datalim(np.column_stack([x[ok], hi[ok]]))
    ax.autoscale_view()
    return line


def _log_bottom(ax, curves):
    """Bottom of a log axis a third below the smallest positive value of ``curves``: an error
    band whose lower edge is near zero (one realisation of K holds a fragment: mean - error
    cancels to round-off) runs off the axis instead of stretching it to 1e-20. The lower edges of
    the log bands of ``ax`` and of the axes sharing its y axis are then raised to at least three
    decades below the bottom: still off the axis, but not hundreds of decades off the page (a PDF
    viewer may refuse coordinates beyond 32767 points)."""
    positive = np.concatenate([np.asarray(c, dtype=float).ravel() for c in curves])
    positive = positive[np.isfinite(positive) & (positive > 0)]
    if len(positive):
        ax.set_ylim(bottom=positive.min() / 3)
    floor = ax.get_ylim()[0] * 1e-3
    for sibling in ax.get_shared_y_axes().get_siblings(ax):
        for band in sibling.collections:
            if getattr(band, "log_band", False):
                for path in band.get_paths():
                    np.maximum(path.vertices[:, 1], floor, out=path.vertices[:, 1])
                band.stale = True


# four corners of an axes (axes fractions: x0, y0, width, height), the first preferred on a tie
_CORNERS = {"upper left": (0.13, 0.55, 0.4, 0.4), "lower left": (0.13, 0.12, 0.4, 0.4),
            "upper right": (0.55, 0.55, 0.4, 0.4), "lower right": (0.55, 0.12, 0.4, 0.4)}


def _emptiest_corners(ax, curves, preferred: str, bands=()):
    """The corners of ``ax`` ordered by how much of ``curves`` ((x, y) pairs in data coordinates,
    with the axes' limits and scales already set) and of ``bands`` (collections of filled
    polygons in data coordinates, such as ``_band``'s) they cover, fewest first, ``preferred``
    first among equals: where an inset hides the least of the figure. What a corner covers of the
    curves is the length of line inside it (in axes coordinates, each segment sampled every 0.005,
    at most 2,000 times, so a segment reaching far outside the axes is sampled more coarsely),
    plus a token 1e-6 per point (so that points without segments still count), so a long jump of
    a step-like curve counts as much as many short steps and a finely sampled stretch no more than
    a coarse one; a point that a log axis cannot show (or a NaN) breaks the line instead of being
    bridged. Of the bands it covers the fraction of its area under any band (sampled on a 40 x 40
    grid), times its width: a band over the whole corner (as one running off the bottom of a log
    axis below a curve) counts as much as a line across it."""
    from matplotlib.path import Path

    ax.get_xlim(), ax.get_ylim()  # settle a pending autoscale, which transData does not do
    to_axes = ax.transData + ax.transAxes.inverted()
    spacing = 0.005
    samples, weights = [np.zeros((0, 2))], [np.zeros(0)]
    for x, y in curves:
        xy = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
        ok = np.all(np.isfinite(xy), axis=1)
        for k, scale in enumerate((ax.get_xscale(), ax.get_yscale())):
            if scale == "log":
                ok &= xy[:, k] > 0
        xy[~ok] = 1.0  # any value the transform takes; these points and their segments are dropped
        xy = to_axes.transform(xy)
        samples.append(xy[ok])
        weights.append(np.full(int(ok.sum()), 1e-6))
        both = ok[:-1] & ok[1:]
        a, b = xy[:-1][both], xy[1:][both]
        length = np.hypot(*(b - a).T)
        n = np.clip(np.ceil(length / spacing), 1, 2000).astype(int)
        seg = np.repeat(np.arange(len(a)), n)
        t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + 0.5) / n[seg]
        samples.append(a[seg] + t[:, None] * (b - a)[seg])
        weights.append((length / n)[seg])
    points, weights = np.concatenate(samples), np.concatenate(weights)
    polygons = [Path(to_axes.transform(path.vertices)) for band in bands for path in band.get_paths()
                if len(path.vertices) > 2]
    grid = (np.arange(40) + 0.5) / 40

    def covered(name):
        x0, y0, w, h = _CORNERS[name]
        inside = ((points[:, 0] >= x0) & (points[:, 0] <= x0 + w)
                  & (points[:, 1] >= y0) & (points[:, 1] <= y0 + h))
        length = float(weights[inside].sum())
        if polygons:
            cells = np.column_stack([x0 + w * np.repeat(grid, 40), y0 + h * np.tile(grid, 40)])
            under = np.zeros(len(cells), bool)
            for polygon in polygons:
                under |= polygon.contains_points(cells)
            length += w * under.mean()
        return round(length, 9)

    order = [preferred] + [c for c in _CORNERS if c != preferred]
    return sorted(order, key=covered)  # stable: the preferred corner wins a tie


def _by_radius(stats_list):
    return sorted(stats_list, key=lambda s: _attr(s, "radius"))


# ----------------------------------------------------------------------------------- patterns


@dataclass
class Pattern:
    """One realisation of a run file: what the pattern figures (3 and 4) need.

    Attributes:
        cell_centroid: (N, 2) centroids (lattice spacings).
        cell_vertex_start: (N + 1,) CSR offsets into vertex_position.
        vertex_position: (V, 2) polygon vertices, counter-clockwise per cell.
        cell_generator: (N, 2) Voronoi base points.
        cell_area: (N,) cell areas (= masses).
        beam_cells: (N_B, 2) cells of each beam.
        beam_width: (N_B,) beam widths S0.
        beam_edge: (N_B, 2, 2) endpoints of the Voronoi edge each beam crosses (crack segments).
        break_order: broken beams in break order (the run file's ``breaks/beam``).
        break_strain: shrinkage strain at each break.
        snapshot_damage, snapshot_displacement, snapshot_rotation: saved states ((S,), (S, N, 2),
            (S, N)); empty when the run saved none.
        radius, adhesion, index, mode: R, D_s/<D_b> (NaN for percolation), realisation index,
            "simulation" or "percolation".
        path: the run file.
    """

    cell_centroid: np.ndarray
    cell_vertex_start: np.ndarray
    vertex_position: np.ndarray
    cell_generator: np.ndarray
    cell_area: np.ndarray
    beam_cells: np.ndarray
    beam_width: np.ndarray
    beam_edge: np.ndarray
    break_order: np.ndarray
    break_strain: np.ndarray
    snapshot_damage: np.ndarray
    snapshot_displacement: np.ndarray
    snapshot_rotation: np.ndarray
    radius: float
    adhesion: float
    index: int
    mode: str
    path: str

    @property
    def num_beams(self) -> int:
        return len(self.beam_cells)

    @property
    def final_damage(self) -> float:
        return len(self.break_order) / self.num_beams

    def breaks_at(self, damage: float) -> int:
        """Number of breaks at damage d (the run file's convention: floor(d N_B))."""
        n = int(np.floor(damage * self.num_beams + 1e-9))
        if n < 0 or n > len(self.break_order):
            raise ValueError(f"damage {damage:.4f} was not reached by realisation {self.index} of {self.path} "
                             f"(final damage {self.final_damage:.4f})")
        return n

    def intact_at(self, damage: float) -> np.ndarray:
        """(N_B,) bool: the beams still intact at damage d, from the break log."""
        intact = np.ones(self.num_beams, dtype=bool)
        intact[self.break_order[: self.breaks_at(damage)]] = False
        return intact

    def strain_at(self, damage: float) -> float:
        """Shrinkage strain at which damage d was reached (NaN for percolation or d = 0)."""
        from .analysis.stats import strain_at_damage

        self.breaks_at(damage)  # the range check
        return strain_at_damage(self.break_strain, self.num_beams, damage)


def read_pattern(path, realisation: int = 0) -> Pattern:
    """Read realisation number ``realisation`` (position in the file, 0 = first) of a run file.

    A lean run file (``shrinkwarp.lean``) holds no cell geometry: its lattice is rebuilt from the
    run's radius, delta and the realisation's lattice seed, and used if its cell graph is the
    recorded one (``load_lattice_arrays``); the areas are the file's. It has no snapshots, so the
    pattern draws undeformed only, which is how Figs. 3 and 4 draw."""
    from .io import RunFileError, attr_text, open_run

    with open_run(path) as f:
        names = sorted(f.get("realisations", {}))
        if not 0 <= realisation < len(names):
            raise RunFileError(f"{path}: has {len(names)} realisations, not realisation {realisation}")
        g = f["realisations"][names[realisation]]
        for sub in ("lattice", "breaks"):
            if sub not in g:
                raise RunFileError(f"{path}: {g.name}/{sub} is missing (truncated or foreign file)")
        lat, brk = g["lattice"], g["breaks"]
        snap = g.get("snapshots", {})

        def read(group, name, default=None):
            if name in group:
                return group[name][()]
            if default is None:
                raise RunFileError(f"{path}: {g.name}/{name} is missing")
            return default

        shapes = ("cell_centroid", "cell_vertex_start", "vertex_position", "cell_generator", "beam_cells",
                  "beam_width", "beam_edge")
        if f.attrs.get("lean", False):
            from .lean import rebuilt_lattice

            rebuilt = rebuilt_lattice(path, dict(f.attrs), g)
            geometry = {name: getattr(rebuilt, name) for name in shapes}
        else:
            geometry = {name: read(lat, name) for name in shapes}
        geometry["cell_area"] = read(lat, "cell_area")  # a lean file's too: the areas the statistics take
        n = len(geometry["cell_area"])
        mode = attr_text(f.attrs.get("mode", "simulation"))
        return Pattern(
            **geometry,
            break_order=read(brk, "beam"),
            break_strain=read(brk, "strain", np.zeros(0)),
            snapshot_damage=read(snap, "damage", np.zeros(0)),
            snapshot_displacement=read(snap, "displacement", np.zeros((0, n, 2))),
            snapshot_rotation=read(snap, "rotation", np.zeros((0, n))),
            radius=float(f.attrs.get("radius", np.nan)),
            adhesion=float(f.attrs.get("adhesion", np.nan)) if mode == "simulation" else math.nan,
            index=int(g.attrs.get("index", realisation)),
            mode=mode,
            path=str(path),
        )


def draw_fragments(ax, pattern: Pattern, damage: float, *, cracks: bool = True, seed: int = 0,
                   displaced: bool = False, crack_width: float | None = None) -> np.ndarray:
    """Draw one realisation at damage d: cells coloured by fragment, broken beams' edges as cracks.

    Cells are drawn undeformed (the break log fixes the fragments at any damage, the
    displacements exist only at snapshots); ``displaced=True`` uses the snapshot saved at this
    damage when there is one (within one break). Returns the fragment label of every cell.
    """
    from matplotlib.collections import LineCollection, PolyCollection

    from .analysis.fragments import fragment_labels
    from .plotting import deformed_polygons

    intact = pattern.intact_at(damage)
    labels = fragment_labels(len(pattern.cell_area), pattern.beam_cells, intact)
    u = phi = None
    if displaced and len(pattern.snapshot_damage):
        k = int(np.argmin(np.abs(pattern.snapshot_damage - damage)))
        if abs(pattern.snapshot_damage[k] - damage) <= 1.0 / pattern.num_beams:
            u, phi = pattern.snapshot_displacement[k], pattern.snapshot_rotation[k]
    polys = deformed_polygons(pattern.cell_centroid, pattern.cell_vertex_start, pattern.vertex_position, u, phi)
    # pastel colours, the largest fragment pale grey so that the pieces stand out against it
    colours = np.random.default_rng(seed).random((labels.max() + 1, 3)) * 0.6 + 0.35
    masses = np.bincount(labels, weights=pattern.cell_area)
    colours[np.argmax(masses)] = 0.88
    # edges in the face colour hide the hairline seams that antialiasing leaves between cells
    ax.add_collection(PolyCollection(polys, facecolors=colours[labels], edgecolors="face", linewidths=0.3))
    if cracks and u is None and (~intact).any():
        width = crack_width if crack_width is not None else float(np.clip(40.0 / max(pattern.radius, 1.0), 0.2, 1.5))
        ax.add_collection(LineCollection(pattern.beam_edge[~intact], colors="k", linewidths=width))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_axis_off()
    return labels


# ----------------------------------------------------------------------------------- Fig. 1


def fig1_lattice(lattice, fig, *, zoom_centre=(0.0, 0.0), zoom_half_width: float = 3.0):
    """Fig. 1: construction of the model on a lattice (a Lattice, a Pattern or an HDF5 lattice group).

    (a) the Voronoi cells of the whole sample, the zoomed square marked; (b) the zoom: the unit
    plaquettes (dotted), the base points drawn in them with controlled disorder, the polygons and
    the beams joining neighbouring centroids (line width ~ beam width S0); (c) a side view along
    a row of cells through the zoom: cells, beams between them and the substrate springs D_s.
    """
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.patches import Rectangle

    centroid = _field(lattice, "cell_centroid")
    start = _field(lattice, "cell_vertex_start")
    verts = _field(lattice, "vertex_position")
    gen = _field(lattice, "cell_generator")
    beams = _field(lattice, "beam_cells")
    width = _field(lattice, "beam_width")
    polys = np.split(verts, start[1:-1])
    cx, cy = map(float, zoom_centre)
    h = float(zoom_half_width)

    grid = fig.add_gridspec(2, 2, height_ratios=(3, 1.3))
    ax_a, ax_b = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])
    ax_c = fig.add_subplot(grid[1, :])

    ax_a.add_collection(PolyCollection(polys, facecolors="0.93", edgecolors="0.25", linewidths=0.3))
    ax_a.add_patch(Rectangle((cx - h, cy - h), 2 * h, 2 * h, fill=False, color="C3", lw=1.2))
    ax_a.set_aspect("equal")
    ax_a.autoscale_view()
    ax_a.set_axis_off()
    ax_a.set_title(f"Voronoi cells, N = {len(centroid)}", fontsize=9)
    _panel_label(ax_a, 0, inside=False)

    near = np.all(np.abs(centroid - (cx, cy)) < h + 1.5, axis=1)
    ax_b.add_collection(PolyCollection([p for p, k in zip(polys, near) if k], facecolors="0.96", edgecolors="0.1",
                                       linewidths=1.0))
    for t in range(math.floor(cx - h - 1), math.ceil(cx + h + 1) + 1):
        ax_b.axvline(t, color="C3", ls=(0, (1, 3)), lw=0.5, alpha=0.6)
    for t in range(math.floor(cy - h - 1), math.ceil(cy + h + 1) + 1):
        ax_b.axhline(t, color="C3", ls=(0, (1, 3)), lw=0.5, alpha=0.6)
    both = near[beams[:, 0]] & near[beams[:, 1]]
    segs = centroid[beams[both]]
    lw = 0.3 + 2.2 * width[both] / max(float(width.max()), 1e-12)
    ax_b.add_collection(LineCollection(segs, colors="C0", linewidths=lw, alpha=0.8))
    ax_b.plot(*gen[near].T, "x", color="C3", ms=3.5, label="base points (one per plaquette)")
    ax_b.plot(*centroid[near].T, "o", color="C0", ms=3, label="centroids; beams (width ~ $S_0$)")
    ax_b.set_xlim(cx - h, cx + h)
    ax_b.set_ylim(cy - h, cy + h)
    ax_b.set_aspect("equal")
    ax_b.set_xticks([])
    ax_b.set_yticks([])
    ax_b.legend(fontsize=7, loc="lower right", framealpha=0.9)
    ax_b.set_title("zoom: plaquettes, base points, polygons, beams", fontsize=9)
    _panel_label(ax_b, 1, inside=False)

    # side view: the cells whose centroid lies near the line y = cy, in x order
    row = np.flatnonzero((np.abs(centroid[:, 1] - cy) < 0.5) & (np.abs(centroid[:, 0] - cx) < h))
    row = row[np.argsort(centroid[row, 0])]
    keep = []
    for k in row:  # one cell per step along the row: skip a neighbour above or below the last
        if not keep or centroid[k, 0] - centroid[keep[-1], 0] > 0.6:
            keep.append(k)
    xs = centroid[keep, 0]
    if len(xs) >= 2:
        mids = np.concatenate([[xs[0] - (xs[1] - xs[0]) / 2], (xs[1:] + xs[:-1]) / 2,
                               [xs[-1] + (xs[-1] - xs[-2]) / 2]])
        base, top = 1.0, 1.8
        for k, x in enumerate(xs):
            left, right = mids[k] + 0.06, mids[k + 1] - 0.06
            ax_c.add_patch(Rectangle((left, base), right - left, top - base, facecolor="0.9", edgecolor="0.3"))
            zig = np.linspace(0, 1, 11)
            ax_c.plot(x + 0.12 * np.where(np.arange(11) % 2, 1, -1) * (zig > 0.1) * (zig < 0.9),
                      zig * base, color="C2", lw=1)
        ax_c.plot(xs, np.full(len(xs), (base + top) / 2), "-o", color="C0", ms=3, lw=2)
        ax_c.axhline(0, color="0.2", lw=2)
        ax_c.text(xs[0], (base + top) / 2 + 0.12, r"beams $D_b$", color="C0", fontsize=8)
        ax_c.text(xs[0] + 0.2, 0.35, r"substrate springs $D_s$", color="C2", fontsize=8)
        ax_c.set_xlim(mids[0] - 0.3, mids[-1] + 0.3)
        ax_c.set_ylim(-0.3, top + 0.5)
    ax_c.set_axis_off()
    ax_c.set_title("side view of a row of cells: adhesion to the substrate", fontsize=9)
    _panel_label(ax_c, 2, inside=False)
    return fig


# ----------------------------------------------------------------------------------- Fig. 2


def _first(d: dict, *names):
    for n in names:
        if n in d and d[n] is not None:
            return d[n]
    return None


def _number(value):
    if isinstance(value, dict):
        value = _first(value, "value", "kappa", "A", "mean")
    try:
        out = float(value)
    except (TypeError, ValueError):
        return math.nan
    return out


def crack_field_entries(data: dict) -> tuple[list[dict], dict]:
    """Normalise a crack-field JSON: ([{adhesion, x, mean, err, A, A_err}], {kappa, kappa_err, prefactor}).

    Tolerant of layout: entries under ``adhesions``, ``profiles``, ``per_adhesion`` or
    ``results``, as a list of dicts with an ``adhesion`` key or a dict keyed by adhesion; the
    profile as ``x``/``mean``/``err`` (or nested under ``profile``), the fit as ``A``/``A_err``
    (or nested under ``fit``); any of them may be missing (then NaN or None).
    """
    if not isinstance(data, dict):
        raise ValueError("the crack-field data must be a JSON object")
    container = _first(data, "adhesions", "profiles", "per_adhesion", "results")
    if container is None:  # adhesions as top-level keys
        container = {k: v for k, v in data.items() if isinstance(v, dict) and np.isfinite(_number(k))}
    items = []
    if isinstance(container, dict):
        for key, value in container.items():
            if isinstance(value, dict):
                items.append({"adhesion": key, **value})
    elif isinstance(container, list):
        items = [v for v in container if isinstance(v, dict)]
    entries = []
    for item in items:
        profile = item.get("profile") if isinstance(item.get("profile"), dict) else item
        fit = item.get("fit") if isinstance(item.get("fit"), dict) else item

        def arr(*names, src=profile):
            v = _first(src, *names)
            return None if v is None else np.asarray(v, dtype=float)

        entries.append({
            "adhesion": _number(_first(item, "adhesion", "D_s/D_b", "ratio")),
            "x": arr("x", "distance", "x_over_l0", "bin_centres"),
            "mean": arr("mean", "force", "F_mean", "mean_force", "values"),
            "err": arr("err", "error", "sem", "mean_err", "std_err"),
            "A": _number(_first(fit, "A", "fit_A", "amplitude")),
            "A_err": _number(_first(fit, "A_err", "fit_A_err", "amplitude_err")),
        })
    entries = [e for e in entries if np.isfinite(e["adhesion"])]
    entries.sort(key=lambda e: e["adhesion"])
    kappa_src = data.get("kappa")
    summary = {
        "kappa": _number(kappa_src),
        "kappa_err": _number(_first(data, "kappa_err") if not isinstance(kappa_src, dict)
                             else _first(kappa_src, "err", "error", "kappa_err")),
        "prefactor": _number(_first(data, "kappa_prefactor", "prefactor", "A0")
                             if not isinstance(kappa_src, dict) else _first(kappa_src, "prefactor", "A0", "c")),
    }
    return entries, summary


def fig2_crack_field(data: dict, fig):
    """Fig. 2: force of the beams ahead of a crack tip, and the range parameter A versus adhesion.

    (a) <F_n>/F_n^0 versus x/l0 per adhesion with the fits A/x + 1; (b) A versus D_s/<D_b>
    with the power law (D_s/<D_b>)^-kappa (kappa from the data, else fitted here and labelled
    so). Draws what the JSON holds; raises ValueError if it holds neither profiles nor A values.
    """
    entries, summary = crack_field_entries(data)
    have_profile = [e for e in entries if e["x"] is not None and e["mean"] is not None]
    have_a = [e for e in entries if np.isfinite(e["A"])]
    if not have_profile and not have_a:
        raise ValueError("the crack-field data hold no force profile and no fitted A")
    ax_a, ax_b = fig.subplots(1, 2)
    for e in have_profile:
        colour = _adhesion_colour(e["adhesion"])
        x, y = e["x"], e["mean"]
        if e["err"] is not None and len(e["err"]) == len(y):
            ax_a.errorbar(x, y, e["err"], fmt="o", ms=3, color=colour, label=f"{e['adhesion']:g}")
        else:
            ax_a.plot(x, y, "o", ms=3, color=colour, label=f"{e['adhesion']:g}")
        if np.isfinite(e["A"]):
            xx = np.geomspace(max(np.nanmin(x[x > 0]), 1e-3), np.nanmax(x), 100) if (x > 0).any() else x
            ax_a.plot(xx, e["A"] / xx + 1.0, color=colour, lw=1)
    if have_profile:
        ax_a.set_xscale("log")
        ax_a.set_yscale("log")
        ax_a.legend(title=_ADHESION, fontsize=7, title_fontsize=7)
    ax_a.set_xlabel(r"$x/l_0$")
    ax_a.set_ylabel(r"$\langle F_n\rangle / F_n^0$")
    _panel_label(ax_a, 0, inside=False)
    if have_a:
        a = np.array([e["adhesion"] for e in have_a])
        A = np.array([e["A"] for e in have_a])
        A_err = np.array([e["A_err"] if np.isfinite(e["A_err"]) else 0.0 for e in have_a])
        ax_b.errorbar(a, A, A_err, fmt="o", color="C0", label="this work")
        kappa, c = summary["kappa"], summary["prefactor"]
        label = None
        if np.isfinite(kappa):
            label = rf"$\kappa$ = {kappa:.3g}"
            if np.isfinite(summary["kappa_err"]):
                label += f" ± {summary['kappa_err']:.2g}"
        elif len(a) >= 2 and np.all(A > 0):
            kappa = -np.polyfit(np.log(a), np.log(A), 1)[0]
            label = rf"$\kappa$ = {kappa:.3g} (fitted here)"
        if np.isfinite(kappa):
            good = A > 0
            if not np.isfinite(c) and good.any():
                c = float(np.exp(np.mean(np.log(A[good]) + kappa * np.log(a[good]))))
            aa = np.geomspace(a.min(), a.max(), 50)
            ax_b.plot(aa, c * aa ** (-kappa), "k-", lw=1, label=label)
        ax_b.plot(list(PAPER["A"]), list(PAPER["A"].values()), "s", mfc="none", color="C3",
                  label=rf"paper ($\kappa$ = {PAPER['kappa']})")
        ax_b.set_xscale("log")
        ax_b.set_yscale("log")
        ax_b.legend(fontsize=7)
    ax_b.set_xlabel(_ADHESION)
    ax_b.set_ylabel("A")
    _panel_label(ax_b, 1, inside=False)
    return fig


# ----------------------------------------------------------------------------------- Figs. 3, 4


def _system(pattern: Pattern) -> str:
    return "bond percolation" if pattern.mode == "percolation" else f"{_ADHESION} = {pattern.adhesion:g}"


def _fragments(labels) -> str:
    n = int(labels.max()) + 1
    return f"{n} fragment" + ("" if n == 1 else "s")


def _pattern_title(pattern: Pattern, damage: float, labels, d_c=None) -> str:
    text = f"d = {damage:.3f}"
    if d_c is not None and np.isfinite(d_c) and d_c > 0:
        text += f" ({damage / d_c:.2f} $d_c$)"
    eps = pattern.strain_at(damage) if damage > 0 else math.nan
    if np.isfinite(eps):
        text += rf", $\varepsilon_s$ = {eps:.4f}"
    return text + f"\n{_fragments(labels)}"


def fig3_time_evolution(pattern: Pattern, damages, fig, *, d_c: float | None = None):
    """Fig. 3: one realisation at four (or any number of) damages, cells coloured by fragment."""
    damages = [float(d) for d in damages]
    if not damages:
        raise ValueError("fig3 needs at least one damage value")
    for d in damages:
        pattern.breaks_at(d)  # a clear error for a damage never reached, before drawing anything
    cols = min(len(damages), 2)
    rows = math.ceil(len(damages) / cols)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for k, (ax, d) in enumerate(zip(axes, damages)):
        labels = draw_fragments(ax, pattern, d)
        ax.set_title(_pattern_title(pattern, d, labels, d_c), fontsize=8)
        _panel_label(ax, k)
    for ax in axes[len(damages):]:
        ax.set_axis_off()
    fig.suptitle(f"R = {pattern.radius:g}, {_system(pattern)}, realisation {pattern.index}", fontsize=9)
    return fig


def fig4_adhesion_patterns(patterns, damages, fig):
    """Fig. 4: patterns right after the crack network connects (d = d_c) at several adhesions.

    ``patterns`` and ``damages`` pair up (the damage of each, normally its ensemble's d_c);
    panels are ordered by decreasing adhesion, as in the paper.
    """
    pairs = sorted(zip(patterns, [float(d) for d in damages]), key=lambda p: -np.nan_to_num(p[0].adhesion))
    if not pairs:
        raise ValueError("fig4 needs at least one pattern")
    for p, d in pairs:
        p.breaks_at(d)
    cols = min(len(pairs), 2)
    rows = math.ceil(len(pairs) / cols)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for k, (ax, (p, d)) in enumerate(zip(axes, pairs)):
        labels = draw_fragments(ax, p, d)
        ax.set_title(f"{_system(p)}, R = {p.radius:g}\n$d_c$ = {d:.3f}: {_fragments(labels)}",
                     fontsize=8)
        _panel_label(ax, k)
    for ax in axes[len(pairs):]:
        ax.set_axis_off()
    return fig


# ----------------------------------------------------------------------------------- Figs. 5, 6


def fig5_average_mass(stats_list, fig, *, radius: float | None = None, percolation=None):
    """Fig. 5: (a) <M_av>/M0 versus d at one R for every adhesion; (b) d_c versus adhesion per R
    (each radius's line broken at the adhesions that other radii have and it lacks).

    ``stats_list``: statistics dicts of simulations (any R and adhesion); (a) uses those at
    ``radius`` (default the largest). ``percolation``: optional statistics dicts of percolation
    runs; the d_c of the largest is drawn in (b) as the bond-percolation limit.
    """
    stats_list = [_check_stats(s, "fig5") for s in stats_list if not _is_percolation(s)]
    if not stats_list:
        raise ValueError("fig5 needs statistics of at least one simulation")
    radii = sorted({_attr(s, "radius") for s in stats_list})
    radius = radii[-1] if radius is None else float(radius)
    ax_a, ax_b = fig.subplots(1, 2)
    at_r = sorted((s for s in stats_list if _attr(s, "radius") == radius), key=lambda s: _attr(s, "adhesion"))
    if not at_r:
        raise ValueError(f"fig5: no statistics at R = {radius:g} (have R = {radii})")
    drawn = []
    for s in at_r:
        d, y, e = _curve(s, "m_av_m0")
        _band(ax_a, d, y, e, colour=_adhesion_colour(_attr(s, "adhesion")), label=f"{_attr(s, 'adhesion'):g}", log=True)
        drawn.append(y)
    ax_a.set_yscale("log")
    _log_bottom(ax_a, drawn)
    ax_a.set_xlabel("damage d")
    ax_a.set_ylabel(r"$\langle M_{av}\rangle / M_0$")
    ax_a.set_title(f"R = {radius:g}", fontsize=9)
    ax_a.legend(title=_ADHESION, fontsize=7, title_fontsize=7)
    _panel_label(ax_a, 0, inside=False)
    # every adhesion of any radius: a radius without one of them gets a gap in its line there, so
    # that no line runs across an adhesion it has not measured (adhesions equal to 12 digits are one)
    def adhesion_key(s):
        return float(f"{_attr(s, 'adhesion'):.12g}")

    if not all(np.isfinite(adhesion_key(s)) for s in stats_list):
        raise ValueError("fig5: every statistics dict needs its adhesion (attrs['adhesion'])")
    adhesions = sorted({adhesion_key(s) for s in stats_list})
    for k, r in enumerate(radii):
        at = {adhesion_key(s): s["critical"] for s in stats_list if _attr(s, "radius") == r}
        dc = [float(at[a]["d_c"]) if a in at else np.nan for a in adhesions]
        err = [float(at[a].get("d_c_err", 0.0)) if a in at else np.nan for a in adhesions]
        ax_b.errorbar(adhesions, dc, err, fmt="o-", ms=4, color=f"C{k}", label=f"R = {r:g}", capsize=2)
    if percolation:
        big = max(percolation, key=lambda s: _attr(s, "radius"))
        d_perc = float(big["critical"]["d_c"])
        text = f"bond percolation (R = {_attr(big, 'radius'):g}): $d_c$ = {d_perc:.3f}"
        # a point without a d_c (NaN: no peak inside its grid) does not decide
        tops = [float(s["critical"]["d_c"]) + np.nan_to_num(float(s["critical"].get("d_c_err", 0.0))) for s in stats_list]
        top = max((t for t in tops if np.isfinite(t)), default=np.nan)
        if d_perc <= 1.5 * top:
            ax_b.axhline(d_perc, color="k", ls="--", lw=1, label=text)
        else:  # far above the data: a line would squash them, say it in words
            ax_b.text(0.02, 0.98, text + " (off scale)", transform=ax_b.transAxes, va="top", fontsize=7)
    ax_b.set_xscale("log")
    ax_b.set_xlabel(_ADHESION)
    ax_b.set_ylabel(r"$d_c$")
    ax_b.legend(fontsize=7)
    _panel_label(ax_b, 1, inside=False)
    return fig


def fig6_largest_fragments(stats_list, fig, *, log: bool = False):
    """Fig. 6: <M_max>/M0 and <M_max^2nd>/M0 versus d, one panel per statistics dict.

    Dashed: the maximum of <M_max^2nd>; dotted: d_c (the maximum of <M_av>); the paper's point
    is that they coincide.
    """
    stats_list = [_check_stats(s, "fig6") for s in stats_list]
    if not stats_list:
        raise ValueError("fig6 needs at least one statistics dict")
    axes = np.atleast_1d(fig.subplots(1, len(stats_list), sharey=True)).ravel()
    drawn = []
    for k, (ax, s) in enumerate(zip(axes, stats_list)):
        for name, label, colour in (("m_max", r"$\langle M_{max}\rangle/M_0$", "C0"),
                                    ("m_second", r"$\langle M_{max}^{2nd}\rangle/M_0$", "C1")):
            d, y, e = _curve(s, name)
            _band(ax, d, y, e, colour=colour, label=label, log=log)
            drawn.append(y)
        crit = s["critical"]
        ax.axvline(float(crit["d_second"]), color="C1", ls="--", lw=1, label=r"max of $M_{max}^{2nd}$")
        ax.axvline(float(crit["d_c"]), color="k", ls=":", lw=1, label=r"$d_c$ (max of $M_{av}$)")
        if log:
            ax.set_yscale("log")
        ax.set_xlabel("damage d")
        title = f"R = {_attr(s, 'radius'):g}"
        title += ", percolation" if _is_percolation(s) else f", {_ADHESION} = {_attr(s, 'adhesion'):g}"
        ax.set_title(title, fontsize=9)
        _panel_label(ax, k, inside=False)
    if log:
        _log_bottom(axes[0], drawn)  # the panels share their y axis
    axes[0].set_ylabel("mass / $M_0$")
    axes[0].legend(fontsize=7, loc="center right")
    return fig


# ----------------------------------------------------------------------------------- collapses


def collapse_parameters(result: dict, *, fit: str = "joint") -> dict:
    """The numbers of one collapse fit, from a collapse_analysis result or its JSON (decoded).

    Returns {fit, d_c, inv_nu, beta_nu, gamma_nu, nu, beta, gamma (NaN where the fit has no such
    exponent), errors: {name: (minus, plus)} (1% rule), bootstrap: {name: {low, median, high,
    std}}, quality, on_edge, window, sizes, d_c_of_R, d_c_err_of_R, shift_fixed: {A, A_err,
    inv_nu, inv_nu_err} (d_c(R) - d_c(inf) with d_c(inf) of the joint collapse), shift_free:
    {d_c_inf, A, inv_nu and their _err} or None}.
    """
    if not isinstance(result, dict) or "fits" not in result:
        raise ValueError("expected a collapse result (collapse_analysis) or its JSON, with 'fits'")
    fits = result["fits"]
    if fits and not isinstance(next(iter(fits.values())), dict):  # in-memory CollapseFit objects
        from .analysis.collapse import result_to_json

        result = json.loads(result_to_json(result))
        fits = result["fits"]
    if fit not in fits:
        raise ValueError(f"the collapse result has no {fit!r} fit (it has {sorted(fits)})")
    f = fits[fit]
    out = {"fit": fit, **{k: math.nan for k in ("d_c", "inv_nu", "beta_nu", "gamma_nu", "nu", "beta", "gamma")}}
    out.update({k: float(v) for k, v in f.get("params", {}).items()})
    errors = {k: tuple(float(x) for x in v) for k, v in f.get("errors_1pct", {}).items()}
    for name, entry in f.get("derived", {}).items():
        out[name] = float(entry.get("value", math.nan))
        errors[name] = tuple(float(x) for x in entry.get("errors_1pct", (math.nan, math.nan)))
    if not np.isfinite(out["nu"]) and out["inv_nu"] > 0:
        out["nu"] = 1.0 / out["inv_nu"]
    out["errors"] = errors
    out["bootstrap"] = result.get("bootstrap", {}).get(fit, {})
    out["quality"] = float(f.get("quality", math.nan))
    out["on_edge"] = list(f.get("on_edge", []))
    out["window"] = tuple(result.get("window", (math.nan, math.nan)))
    for key in ("sizes", "d_c_of_R", "d_c_err_of_R"):
        out[key] = np.asarray(result.get(key, []), dtype=float)
    fixed = result.get("dc_shift_fixed_limit")
    if fixed is None and "dc_shift_fixed" in result:
        fixed = dict(zip(("A", "A_err", "inv_nu", "inv_nu_err"), result["dc_shift_fixed"]))
    out["shift_fixed"] = {k: float(v) for k, v in (fixed or {}).items()}
    out["shift_free"] = result.get("dc_shift")
    return out


def _collapse_figure(stats_list, result, fig, *, quantity: str, fit: str):
    stats_list = _by_radius([_check_stats(s, "collapse figure") for s in stats_list])
    if len(stats_list) < 2:
        raise ValueError("a collapse figure needs the statistics of at least two radii")
    p = collapse_parameters(result, fit=fit)
    if quantity == "m_max":
        exp_name, power, ylabel = "beta_nu", +1, r"$\langle M_{max}\rangle / M_0$"
        ylabel_scaled = r"$\langle M_{max}\rangle R^{\beta/\nu} / M_0$"
    else:
        exp_name, power, ylabel = "gamma_nu", -1, r"$\langle M_{av}\rangle$ (mean cell masses)"
        ylabel_scaled = r"$\langle M_{av}\rangle R^{-\gamma/\nu}$"
    exponent = p[exp_name]
    if not np.isfinite(exponent):
        raise ValueError(f"the {fit!r} fit has no {exp_name}; use fit='joint' or the matching single fit")
    ax = fig.add_subplot(1, 1, 1)
    window = p["window"]
    drawn, scaled = [], []
    for k, s in enumerate(stats_list):
        r = _attr(s, "radius")
        d, y, e = _curve(s, quantity)
        _band(ax, d, y, e, colour=f"C{k}", label=f"R = {r:g}", log=True)
        drawn.append((d, y))
        inside = (d >= window[0]) & (d <= window[1]) if np.all(np.isfinite(window)) else np.ones(len(d), bool)
        scaled.append(((d[inside] - p["d_c"]) * r ** p["inv_nu"], y[inside] * r ** (power * exponent)))
    ax.axvline(p["d_c"], color="k", ls=":", lw=1)
    if np.all(np.isfinite(window)):
        ax.axvspan(*window, color="0.93", zorder=0)
    ax.set_yscale("log")
    _log_bottom(ax, [y for _, y in drawn])
    ax.set_xlabel("damage d")
    ax.set_ylabel(ylabel)
    # the inset in the corner the curves and their bands leave emptiest (lower left below the plateau of M_max,
    # upper left before the peak of M_av, unless a wide window moves the curves there), the
    # legend in the next emptiest
    corners = _emptiest_corners(ax, drawn, "lower left" if quantity == "m_max" else "upper left",
                                bands=[c for c in ax.collections if getattr(c, "log_band", False)])
    inset = ax.inset_axes(_CORNERS[corners[0]])
    for k, (x, y) in enumerate(scaled):
        inset.plot(x, y, color=f"C{k}", lw=1)
    ax.legend(fontsize=7, loc=corners[1], bbox_to_anchor=_CORNERS[corners[1]])
    inset.set_yscale("log")
    inset.set_xlabel(r"$(d - d_c)\, R^{1/\nu}$", fontsize=7)
    inset.set_ylabel(ylabel_scaled, fontsize=7)
    inset.tick_params(which="both", labelsize=6)
    adhesion = _attr(stats_list[0], "adhesion")
    system = "percolation" if _is_percolation(stats_list[0]) else f"{_ADHESION} = {adhesion:g}"
    ax.set_title(rf"{system}: $d_c(\infty)$ = {p['d_c']:.4f}, $1/\nu$ = {p['inv_nu']:.3f}, "
                 rf"{_LABEL[exp_name]} = {exponent:.3f} ({fit} collapse)", fontsize=8)
    return fig


def fig7_order_parameter_collapse(stats_list, result, fig, *, fit: str = "joint"):
    """Fig. 7: <M_max>/M0 versus d for several R; inset: <M_max> R^(beta/nu) versus (d - d_c) R^(1/nu).

    ``stats_list``: the statistics of one adhesion at several R; ``result``: their collapse
    (collapse_analysis or its JSON); ``fit``: "joint" (shared d_c, 1/nu, as the paper quotes)
    or "order".
    """
    return _collapse_figure(stats_list, result, fig, quantity="m_max", fit=fit)


def fig8_susceptibility_collapse(stats_list, result, fig, *, fit: str = "joint"):
    """Fig. 8: <M_av> versus d for several R; inset: <M_av> R^(-gamma/nu) versus (d - d_c) R^(1/nu).

    As :func:`fig7_order_parameter_collapse`; ``fit`` "joint" or "susceptibility".
    """
    return _collapse_figure(stats_list, result, fig, quantity="m_av", fit=fit)


def fig9_critical_shift(result, fig):
    """Fig. 9: |d_c(R) - d_c(inf)| versus R (log-log) with d_c(inf) of the joint collapse.

    The paper's d_c(R) falls towards d_c(inf); where it rises (d_c(R) below d_c(inf)) the size of
    the shift is drawn all the same, with open markers, and the legend says so. Line: |A|
    R^(-1/nu) fitted with that d_c(inf) (the paper's procedure; A < 0 for an approach from below);
    dashed, where there are three sizes or more: the fit with d_c(inf) free. Sizes with d_c(R) =
    d_c(inf) or without a d_c cannot be drawn on log axes and are listed in the title.
    """
    p = collapse_parameters(result, fit="joint")
    sizes, dc, err = p["sizes"], p["d_c_of_R"], p["d_c_err_of_R"]
    if len(sizes) < 2:
        raise ValueError("fig9 needs the d_c of at least two radii")
    err = err if len(err) == len(sizes) else np.full(len(sizes), np.nan)
    diff = dc - p["d_c"]
    drawn = np.isfinite(diff) & (diff != 0)
    if not drawn.any():
        raise ValueError("fig9: no radius with a d_c(R) other than d_c(inf)")
    ax = fig.add_subplot(1, 1, 1)
    above, below = diff > 0, diff < 0
    inf_label = rf"$d_c(\infty)$ = {p['d_c']:.4f} (joint collapse)"
    if above.any():
        ax.errorbar(sizes[above], diff[above], err[above], fmt="o", color="C0", capsize=2, label=inf_label)
    if below.any():
        note = r"open: $d_c(R) < d_c(\infty)$"
        ax.errorbar(sizes[below], -diff[below], err[below], fmt="o", color="C0", mfc="none", capsize=2,
                    label=note if above.any() else f"{inf_label}; {note}")
    rr = np.geomspace(sizes.min(), sizes.max(), 50)
    fixed = p["shift_fixed"]
    if np.isfinite(fixed.get("A", math.nan)) and np.isfinite(fixed.get("inv_nu", math.nan)):
        ax.plot(rr, abs(fixed["A"]) * rr ** (-fixed["inv_nu"]), "k-", lw=1,
                label=rf"$|A| R^{{-1/\nu}}$, A = {fixed['A']:.3g}, $1/\nu$ = {fixed['inv_nu']:.3f} "
                      rf"± {fixed.get('inv_nu_err', math.nan):.2g}")
    free = p["shift_free"]
    # a degenerate free fit (1/nu at a bound: no resolvable shift) is not drawn
    if (isinstance(free, dict) and not free.get("degenerate", False) and np.isfinite(free.get("inv_nu", math.nan))
            and 0 <= free.get("d_c_inf", -1) <= 1):
        dfree = dc - free["d_c_inf"]
        good = np.isfinite(dfree) & (dfree != 0)
        ax.plot(sizes[good], np.abs(dfree[good]), "s", mfc="none", color="C1",
                label=rf"free fit: $d_c(\infty)$ = {free['d_c_inf']:.4f}, $1/\nu$ = {free['inv_nu']:.3f}")
        ax.plot(rr, abs(free["A"]) * rr ** (-free["inv_nu"]), "--", color="C1", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xticks(sizes)
    ax.set_xlabel("R")
    ax.set_ylabel(r"$|d_c(R) - d_c(\infty)|$")
    title = []
    if above.any() and below.any():  # the law has one sign of A: say that the shifts have both
        title.append("shifts of both signs")
    if (~drawn).any():
        title.append("not drawn (no d_c, or d_c(R) = d_c(inf)): R = " + ", ".join(f"{r:g}" for r in sizes[~drawn]))
    if title:
        ax.set_title("; ".join(title), fontsize=8)
    ax.legend(fontsize=7)
    return fig


# ----------------------------------------------------------------------------------- Fig. 10


def fig10_mass_distributions(stats: dict, fig):
    """Fig. 10: p(m) at the damages the statistics hold, with the log-normal and power-law fits.

    Fits are drawn on their range [m_min, m_max], scaled by the fraction of all fragments inside
    it (each fit is normalised on its range); solid: log-normal, dashed: power law m^-tau, on the
    range whose lower end the Kolmogorov-Smirnov distance chose where the statistics hold that fit
    (``ks_power_law``; not drawn where ``ks_power_law_accepted`` says no), else on the log-normal's.
    """
    from .analysis import distributions as dist
    from .analysis.stats import ks_power_law_accepted

    _check_stats(stats, "fig10")
    entries = stats.get("distributions", [])
    if not entries:
        raise ValueError("the statistics hold no p(m) histogram (analyze with --pm-damages)")
    d_c = float(stats.get("critical", {}).get("d_c", math.nan))
    ax = fig.add_subplot(1, 1, 1)
    for k, h in enumerate(sorted(entries, key=lambda e: float(e["damage"]))):
        colour = f"C{k}"
        counts = np.asarray(h["counts"])
        ok = counts > 0
        d = float(h["damage"])
        label = f"d = {d:.3f}" + (f" ({d / d_c:.2f} $d_c$)" if np.isfinite(d_c) and d_c > 0 else "")
        ax.errorbar(np.asarray(h["centres"])[ok], np.asarray(h["density"])[ok], np.asarray(h["density_err"])[ok],
                    fmt="o", ms=3, color=colour, label=label)
        if "power_law_tau" not in h:
            continue
        lo, hi = float(h["m_min"]), float(h["m_max"])
        hi = hi if np.isfinite(hi) else float(np.asarray(h["edges"])[-1])
        m = np.geomspace(lo, hi, 100)
        frac = float(h["n"]) / max(int(counts.sum()), 1)
        # the power law on the range the KS distance chose where the file has it (a fixed lower
        # end takes in the hump of fragments of a typical size below d_c), not drawn where the
        # data reject it there or its range is the limits' (``ks_power_law_accepted``); files
        # without it: the power law on the log-normal's range
        ks = "ks_power_law_tau" in h or "ks_error" in h
        if not ks:
            tau, pl_lo, pl_frac, why = float(h["power_law_tau"]), lo, frac, ""
        elif ks_power_law_accepted(h):
            tau, pl_lo = float(h["ks_power_law_tau"]), float(h["ks_m_min"])
            pl_frac, why = float(h["ks_n"]) / max(int(counts.sum()), 1), rf" (m $\geq$ {pl_lo:.3g}, KS)"
        else:
            tau = None
        if tau is not None:
            pl_m = np.geomspace(pl_lo, hi, 100)
            try:
                ax.plot(pl_m, pl_frac * dist.pdf_power_law(pl_m, tau, pl_lo, hi), color=colour, ls="--", lw=1,
                        label=rf"$\tau$ = {tau:.2f}" + why)
            except ValueError:
                pass
        try:
            ax.plot(m, frac * dist.pdf_lognormal(m, float(h["lognormal_mu"]), float(h["lognormal_sigma"]),
                                                 m_min=lo, m_max=hi),
                    color=colour, ls="-", lw=1,
                    label=f"log-normal, m $\\geq$ {lo:g} (AIC: {h.get('preferred', '?')})")
        except ValueError:
            pass
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("fragment mass m (mean cell masses)")
    ax.set_ylabel("p(m)")
    system = "percolation" if _is_percolation(stats) else f"{_ADHESION} = {_attr(stats, 'adhesion'):g}"
    ax.set_title(f"R = {_attr(stats, 'radius'):g}, {system}, $d_c$ = {d_c:.3f}", fontsize=9)
    ax.legend(fontsize=7)
    return fig


# ----------------------------------------------------------------------------------- Fig. 11


def fig11_exponents(results: dict, fig, *, fit: str = "joint", derived: bool = True, reference: dict | None = None):
    """Fig. 11: the exponents versus adhesion, exact 2D percolation as dashed lines.

    ``results``: {adhesion: collapse result or its JSON}. Top row: 1/nu, beta/nu, gamma/nu as
    fitted (1%-rule errors, asymmetric); with ``derived`` a second row: nu, beta, gamma (the
    paper's panels). A collapse of only two radii (two curves always collapse somewhere) is drawn
    apart, in grey diamonds. ``reference``: an optional collapse of percolation on the same
    lattices, drawn as dotted lines (what the pipeline gives where the exact answer is known).
    """
    from .analysis.collapse import PERCOLATION_2D  # exact 2D values: the dashed lines

    if not results:
        raise ValueError("fig11 needs the collapse of at least one adhesion")
    rows = [("inv_nu", "beta_nu", "gamma_nu")] + ([("nu", "beta", "gamma")] if derived else [])
    axes = np.atleast_2d(fig.subplots(len(rows), 3, sharex=True))
    params = sorted(((float(a), collapse_parameters(r, fit=fit)) for a, r in results.items()), key=lambda t: t[0])
    adh = np.array([a for a, _ in params])
    # a collapse of two radii (a result without "sizes", none written so, is drawn as a full one)
    few = np.array([0 < p["sizes"].size < 3 for _, p in params], dtype=bool)
    edge = np.array([bool(p["on_edge"]) for _, p in params])  # a parameter on the edge of the search box
    ref = collapse_parameters(reference, fit=fit) if reference is not None else None
    for i, names in enumerate(rows):
        for j, name in enumerate(names):
            ax = axes[i, j]
            y = np.array([p[name] for _, p in params])
            e = np.array([p["errors"].get(name, (math.nan, math.nan)) for _, p in params]).T
            e = np.where(np.isfinite(e), e, 0.0)
            if (~few).any():
                ax.errorbar(adh[~few], y[~few], e[:, ~few], fmt="o", color="C0", capsize=2, label="this work")
            if few.any():
                ax.errorbar(adh[few], y[few], e[:, few], fmt="D", color="0.55", ms=4, capsize=2,
                            label="two radii only")
            for mask, marker, colour in ((edge & ~few, "o", "C0"), (edge & few, "D", "0.55")):
                if mask.any():  # a parameter on the edge of the search box: the fit is a bound, not a minimum
                    ax.plot(adh[mask], y[mask], marker, mfc="w", color=colour, label="fit on its search-box edge")
            ax.axhline(PERCOLATION_2D[name], color="k", ls="--", lw=1, label="2D percolation")
            if ref is not None and np.isfinite(ref[name]):
                ax.axhline(ref[name], color="C2", ls=":", lw=1.2, label="percolation, this lattice")
            if name in PAPER:
                ax.plot([PAPER["adhesion"]], [PAPER[name]], "s", mfc="none", color="C3", label="paper (0.08)")
            ax.set_xscale("log")
            ax.set_ylabel(_LABEL[name])
            if i == len(rows) - 1:
                ax.set_xlabel(_ADHESION)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(f"exponents of the {fit} collapse; dashed: exact 2D percolation", fontsize=9)
    return fig
