"""Fragment history from the break order (reverse union-find) against direct connected components."""

import numpy as np
import pytest

from shrinkwarp.analysis.fragments import fragment_history, fragment_labels, fragment_masses, labels_at_damage
from shrinkwarp.lattice import build_lattice


def _direct(beam_cells, cell_mass, order, n):
    intact = np.ones(len(beam_cells), dtype=bool)
    intact[order[:n]] = False
    masses = np.sort(fragment_masses(fragment_labels(len(cell_mass), beam_cells, intact), cell_mass))[::-1]
    m_max = masses[0]
    second = masses[1] if len(masses) > 1 else 0.0
    rest = masses[1:]
    m_av = (rest**2).sum() / rest.sum() if len(rest) else 0.0
    return m_max, second, len(masses), m_av


@pytest.mark.parametrize("seed", [0, 1])
def test_history_equals_connected_components(seed):
    lat = build_lattice(12.0, seed=seed, delta=0.7)
    rng = np.random.default_rng(seed)
    order = rng.permutation(lat.num_beams)[: int(0.8 * lat.num_beams)]
    hist = fragment_history(lat.beam_cells, lat.cell_area, order)
    assert len(hist.m_max) == len(order) + 1
    for n in np.unique(np.r_[0, len(order), rng.integers(0, len(order) + 1, 60)]):
        m_max, second, count, m_av = _direct(lat.beam_cells, lat.cell_area, order, n)
        assert hist.m_max[n] == pytest.approx(m_max, rel=1e-12)
        assert hist.m_second[n] == pytest.approx(second, rel=1e-12, abs=1e-12)
        assert hist.n_fragments[n] == count
        assert hist.m_av[n] == pytest.approx(m_av, rel=1e-9, abs=1e-12)
    assert hist.m_max[0] == pytest.approx(lat.total_mass)
    assert np.all(np.diff(hist.m_max) <= 1e-12) and np.all(np.diff(hist.n_fragments) >= 0)


def test_chain():
    # 0-1-2-3-4, unit masses; break the middle, then the first link
    cells = np.array([[0, 1], [1, 2], [2, 3], [3, 4]])
    hist = fragment_history(cells, np.ones(5), [2, 0])
    np.testing.assert_array_equal(hist.n_fragments, [1, 2, 3])
    np.testing.assert_array_equal(hist.m_max, [5, 3, 2])
    np.testing.assert_array_equal(hist.m_second, [0, 2, 2])
    # after both breaks: fragments {0}, {1,2}, {3,4}; without the largest (one of the 2s): M2/M1 = 5/3
    np.testing.assert_allclose(hist.m_av, [0, 2, 5 / 3])
    np.testing.assert_allclose(hist.damage, [0, 0.25, 0.5])


def test_ring_needs_two_cuts():
    cells = np.array([[0, 1], [1, 2], [2, 3], [0, 3]])
    hist = fragment_history(cells, np.array([1.0, 2.0, 3.0, 4.0]), [1, 3, 0])
    np.testing.assert_array_equal(hist.n_fragments, [1, 1, 2, 3])
    np.testing.assert_array_equal(hist.m_max, [10, 10, 7, 7])  # {2,3} = 7 after cutting 1-2 and 0-3
    np.testing.assert_array_equal(hist.m_second, [0, 0, 3, 2])


def test_two_disjoint_pieces():
    cells = np.array([[0, 1], [2, 3]])
    hist = fragment_history(cells, np.array([1.0, 1.0, 2.0, 2.0]), [0])
    np.testing.assert_array_equal(hist.n_fragments, [2, 3])
    np.testing.assert_array_equal(hist.m_max, [4, 4])
    np.testing.assert_array_equal(hist.m_second, [2, 1])
    np.testing.assert_allclose(hist.m_av, [2, 1])


def test_at_and_labels_at_damage():
    lat = build_lattice(6.0, seed=3)
    order = np.random.default_rng(0).permutation(lat.num_beams)[:100]
    hist = fragment_history(lat.beam_cells, lat.cell_area, order)
    d = np.array([0.0, 50 / lat.num_beams, 100 / lat.num_beams, 0.9])
    out = hist.at(d)
    assert out["m_max"][0] == pytest.approx(lat.total_mass) and np.isnan(out["m_max"][3])
    labels = labels_at_damage(lat.beam_cells, order, lat.num_cells, d[2])
    assert labels.max() + 1 == hist.n_fragments[100]
    with pytest.raises(ValueError, match="not reached"):
        labels_at_damage(lat.beam_cells, order, lat.num_cells, 0.9)


def test_bad_break_order():
    with pytest.raises(ValueError, match="distinct"):
        fragment_history(np.array([[0, 1]]), np.ones(2), [0, 0])


def test_m_av_does_not_depend_on_the_cell_numbering():
    """The same layer with its cells numbered otherwise gives M_av in the same bits: its sums are
    correctly rounded (math.fsum), as they must be for a lean file analysed on another machine to
    give the statistics of the run (np.dot's BLAS kernel, used before, rounds by processor and by
    order: 5e-16 apart here)."""
    rng = np.random.default_rng(7)
    n = 2000
    beam_cells = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)  # a chain
    mass = rng.uniform(0.5, 1.5, n)
    order = rng.permutation(n - 1)
    perm = rng.permutation(n)  # new cell k is old cell perm[k]
    new_of_old = np.argsort(perm)
    a = fragment_history(beam_cells, mass, order)
    b = fragment_history(np.sort(new_of_old[beam_cells], axis=1), mass[perm], order)
    assert np.array_equal(a.m_max, b.m_max) and np.array_equal(a.n_fragments, b.n_fragments)
    assert np.array_equal(a.m_av, b.m_av)
