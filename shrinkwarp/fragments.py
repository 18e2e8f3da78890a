"""Fragments: connected components of cells through intact beams (MODEL.md section 6)."""

from __future__ import annotations

import numpy as np

__all__ = ["fragment_labels", "fragment_masses"]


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
