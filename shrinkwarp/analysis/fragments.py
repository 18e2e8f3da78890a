"""Fragments: connected components of cells through intact beams (MODEL.md section 6).

The history of a realisation follows from its lattice and its break order alone. Rather than a
connected-components pass after every break, it is built backwards (Newman-Ziff style): start
from the fragments of the final state and add the broken beams back in reverse break order; a
beam that joins two different fragments undoes one split. Only such beams change anything, and
they are the edges of a minimum spanning tree of the cell graph whose weights rise in reverse
break order, so SciPy's spanning-tree routine picks them (in C) and the Python loop runs over at
most N - 1 merges, not over all N_B beams.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["fragment_labels", "fragment_masses", "FragmentHistory", "fragment_history", "labels_at_damage"]


def fragment_labels(num_cells: int, beam_cells: np.ndarray, intact: np.ndarray) -> np.ndarray:
    """Fragment label of every cell (0 .. n_fragments - 1, ordered by lowest cell index).

    Args:
        num_cells: Number of cells N.
        beam_cells: (N_B, 2) cell indices of every beam.
        intact: (N_B,) bool, True for beams that still hold.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    beam_cells = np.asarray(beam_cells)
    intact = np.asarray(intact, dtype=bool)
    if beam_cells.shape != (len(intact), 2):
        raise ValueError(f"beam_cells must have shape ({len(intact)}, 2), got {beam_cells.shape}")
    i, j = beam_cells[intact, 0], beam_cells[intact, 1]
    graph = coo_matrix((np.ones(len(i), dtype=np.int8), (i, j)), shape=(num_cells, num_cells))
    return connected_components(graph, directed=False)[1]


def fragment_masses(labels: np.ndarray, cell_mass: np.ndarray) -> np.ndarray:
    """Mass of every fragment, indexed by label."""
    return np.bincount(labels, weights=cell_mass)


def labels_at_damage(beam_cells, break_order, num_cells, damage) -> np.ndarray:
    """Fragment labels when the first ``round(damage * N_B)`` beams of ``break_order`` have broken."""
    nb = len(beam_cells)
    n = int(np.floor(damage * nb + 1e-9))
    if n > len(break_order):
        raise ValueError(f"damage {damage} was not reached: only {len(break_order) / nb:.4f} of the beams broke")
    intact = np.ones(nb, dtype=bool)
    intact[np.asarray(break_order)[:n]] = False
    return fragment_labels(num_cells, beam_cells, intact)


@dataclass(frozen=True)
class FragmentHistory:
    """Fragment statistics of one realisation after every break.

    Entry ``n`` of each array describes the layer after the first ``n`` breaks (n = 0 .. number of
    broken beams), at damage ``n / num_beams``. Masses are in units of the model (rho h area).

    Attributes:
        num_beams: N_B of the realisation.
        num_cells: N.
        total_mass: M0.
        m_max: largest fragment.
        m_second: second largest fragment (0 while there is one fragment).
        n_fragments: number of fragments.
        m_av: M_2 / M_1 over all fragments but the largest (0 while there is one fragment).
    """

    num_beams: int
    num_cells: int
    total_mass: float
    m_max: np.ndarray
    m_second: np.ndarray
    n_fragments: np.ndarray
    m_av: np.ndarray

    @property
    def damage(self) -> np.ndarray:
        return np.arange(len(self.m_max)) / self.num_beams

    @property
    def mean_cell_mass(self) -> float:
        return self.total_mass / self.num_cells

    @property
    def final_damage(self) -> float:
        return (len(self.m_max) - 1) / self.num_beams

    def at(self, damage) -> dict:
        """The statistics at damage values (array-like); NaN beyond the final damage."""
        d = np.atleast_1d(np.asarray(damage, dtype=float))
        n = np.floor(d * self.num_beams + 1e-9).astype(np.int64)
        ok = (n >= 0) & (n < len(self.m_max))
        nc = np.clip(n, 0, len(self.m_max) - 1)
        out = {}
        for name in ("m_max", "m_second", "n_fragments", "m_av"):
            values = getattr(self, name)[nc].astype(float)
            values[~ok] = np.nan
            out[name] = values
        return out


def fragment_history(beam_cells, cell_mass, break_order) -> FragmentHistory:
    """Exact fragment history of one realisation from its lattice and break order.

    Args:
        beam_cells: (N_B, 2) cells of each beam.
        cell_mass: (N,) mass of each cell.
        break_order: indices of the broken beams in the order they broke (ties inside one step
            already resolved, as in the run file's ``breaks/beam``).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import minimum_spanning_tree

    beam_cells = np.asarray(beam_cells, dtype=np.int64)
    cell_mass = np.asarray(cell_mass, dtype=float)
    order = np.asarray(break_order, dtype=np.int64)
    nb, n_cells = len(beam_cells), len(cell_mass)
    if beam_cells.ndim != 2 or beam_cells.shape[1] != 2:
        raise ValueError(f"beam_cells must have shape (N_B, 2), got {beam_cells.shape}")
    if len(np.unique(order)) != len(order) or (len(order) and (order.min() < 0 or order.max() >= nb)):
        raise ValueError("break_order must hold distinct beam indices in [0, N_B)")
    n_broken = len(order)

    intact = np.ones(nb, dtype=bool)
    intact[order] = False
    labels = fragment_labels(n_cells, beam_cells, intact)
    masses = fragment_masses(labels, cell_mass)

    # Spanning tree over fragments: weight 1 + (position counted from the last break), so Kruskal
    # adds broken beams back in reverse break order; a beam inside one fragment is a self-loop and
    # drops out, a beam joining two fragments twice keeps only its first (latest-broken) copy.
    a, b = labels[beam_cells[order, 0]], labels[beam_cells[order, 1]]
    rank = np.arange(n_broken)  # position in break order
    cross = a != b
    weights = (n_broken - rank[cross]).astype(float)  # the last break gets the smallest weight
    lo, hi = np.minimum(a[cross], b[cross]), np.maximum(a[cross], b[cross])
    # keep, for each fragment pair, the smallest weight (the latest break); coo would sum duplicates
    pair = lo * len(masses) + hi
    keep = np.lexsort((weights, pair))
    first = np.ones(len(keep), dtype=bool)
    first[1:] = pair[keep][1:] != pair[keep][:-1]
    keep = keep[first]
    k = len(masses)
    tree = minimum_spanning_tree(coo_matrix((weights[keep], (lo[keep], hi[keep])), shape=(k, k))).tocoo()
    merge_weight = tree.data
    merge_rank = (n_broken - merge_weight).astype(np.int64)  # break index of each merging beam
    by_time = np.argsort(-merge_rank, kind="stable")  # reverse break order
    merge_rank, ma, mb = merge_rank[by_time], tree.row[by_time], tree.col[by_time]

    # Replay the merges backwards, from the state after all breaks. The heap holds (-mass, id,
    # version); an entry is stale once its fragment merged into another or grew (version bump).
    parent = np.arange(k)
    mass = masses.copy()
    version = np.zeros(k, dtype=np.int64)
    alive = np.ones(k, dtype=bool)
    heap = [(-m, f, 0) for f, m in enumerate(mass)]
    heapq.heapify(heap)
    # correctly rounded sums, the same bits on every machine (np.dot's BLAS kernel depends on the
    # processor: a job analysed on the GPU machine and its lean file analysed here differed in the
    # last bits of M_av)
    sum_m = math.fsum(mass)
    sum_m2 = math.fsum(mass * mass)
    n_frag = k

    def find(x):
        root = x
        while parent[root] != root:
            root = parent[root]
        while parent[x] != root:
            parent[x], x = root, parent[x]
        return root

    def stale(entry):
        return not alive[entry[1]] or version[entry[1]] != entry[2]

    def top_two():
        while stale(heap[0]):
            heapq.heappop(heap)
        largest = heapq.heappop(heap)
        while heap and stale(heap[0]):
            heapq.heappop(heap)
        second = -heap[0][0] if heap else 0.0
        heapq.heappush(heap, largest)
        return -largest[0], second

    m1, m2 = top_two()
    # event e = the state after undoing e merges
    ev_max, ev_second, ev_n, ev_m2 = [m1], [m2], [n_frag], [sum_m2]
    for fa, fb in zip(ma, mb):
        ra, rb = find(fa), find(fb)
        new = mass[ra] + mass[rb]
        sum_m2 += 2.0 * mass[ra] * mass[rb]  # (a + b)^2 - a^2 - b^2, without the cancellation
        parent[rb] = ra
        alive[rb] = False
        mass[ra] = new
        version[ra] += 1
        heapq.heappush(heap, (-new, ra, version[ra]))
        n_frag -= 1
        m1, m2 = top_two()
        ev_max.append(m1)
        ev_second.append(m2)
        ev_n.append(n_frag)
        ev_m2.append(sum_m2)

    # Expand to every break count n = 0 .. n_broken. Undoing merge e (of break index r_e) gives the
    # state for n <= r_e; so state(n) = event number (#merges with rank >= n).
    # merge_rank is descending, so the number of merges with rank >= n is a searchsorted count.
    count = np.searchsorted(-merge_rank, -np.arange(n_broken + 1), side="right")
    ev_max, ev_second, ev_n, ev_m2 = map(np.asarray, (ev_max, ev_second, ev_n, ev_m2))
    m_max = ev_max[count]
    rest1 = sum_m - m_max
    rest2 = ev_m2[count] - m_max**2
    with np.errstate(invalid="ignore", divide="ignore"):
        m_av = np.where(rest1 > 1e-12 * sum_m, rest2 / rest1, 0.0)
    return FragmentHistory(
        num_beams=nb,
        num_cells=n_cells,
        total_mass=float(cell_mass.sum()),
        m_max=m_max,
        m_second=ev_second[count],
        n_fragments=ev_n[count],
        m_av=m_av,
    )

