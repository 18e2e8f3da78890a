"""Ensemble averages on a damage grid, d_c on curves with a known maximum, and the percolation reference."""

import numpy as np
import pytest

from shrinkwarp.analysis.ensemble import critical_damage, damage_grid, ensemble_curves, peak_position
from shrinkwarp.analysis.fragments import FragmentHistory
from shrinkwarp.analysis.load import load_run
from shrinkwarp.params import Params
from shrinkwarp.percolation import run_percolation


def _synthetic_history(num_beams, m_av, total_mass=100.0, num_cells=100):
    n = len(m_av)
    return FragmentHistory(
        num_beams=num_beams,
        num_cells=num_cells,
        total_mass=total_mass,
        m_max=np.linspace(total_mass, 1.0, n),
        m_second=np.zeros(n),
        n_fragments=np.arange(1, n + 1),
        m_av=np.asarray(m_av, dtype=float),
    )


def test_grid_average_and_errors():
    nb = 1000
    a = _synthetic_history(nb, np.arange(501) * 1.0)  # reaches d = 0.5
    b = _synthetic_history(nb, np.arange(601) * 3.0)  # reaches d = 0.6
    curves = ensemble_curves([a, b], step=0.01)
    np.testing.assert_allclose(curves.damage, np.arange(51) * 0.01)  # up to the smaller final damage
    # M_av in units of the mean cell mass (1.0 here): mean of n and 3n at n = 1000 d
    n = np.round(curves.damage * nb)
    np.testing.assert_allclose(curves.m_av, 2 * n)
    np.testing.assert_allclose(curves.errors["m_av"], np.std([n, 3 * n], axis=0, ddof=1) / np.sqrt(2))
    np.testing.assert_allclose(curves.m_av_m0, 2 * n / 100.0)
    assert curves.samples == 2
    with pytest.raises(ValueError):
        damage_grid([a], 0.0)


@pytest.mark.parametrize("true_peak", [0.1234, 0.3071, 0.5])
def test_peak_position_on_known_maximum(true_peak):
    x = np.arange(0, 0.8, 0.01)
    y = 5 - 40 * (x - true_peak) ** 2
    assert peak_position(x, y) == pytest.approx(true_peak, abs=1e-9)
    g = np.exp(-((x - true_peak) ** 2) / (2 * 0.05**2))  # not a parabola: refined to a fraction of the step
    assert peak_position(x, g) == pytest.approx(true_peak, abs=0.002)


def test_critical_damage_of_synthetic_ensemble():
    nb, rng = 2000, np.random.default_rng(0)
    histories = []
    for _ in range(30):
        d = np.arange(1601) / nb
        peak = 0.3 + rng.normal(scale=0.01)
        histories.append(_synthetic_history(nb, 50 * np.exp(-((d - peak) ** 2) / (2 * 0.04**2))))
    cd = critical_damage(histories, step=0.005, n_boot=100)
    assert cd.d_c == pytest.approx(0.3, abs=0.006)
    assert 0.0005 < cd.d_c_err < 0.01


def test_percolation_giant_fragment_disappears_near_two_thirds(tmp_path):
    path = run_percolation(Params(radius=30.0, samples=20, d_max=0.9), tmp_path / "perc.h5", progress=False)
    run = load_run(path)
    assert run.attrs["mode"] == "percolation"
    curves = ensemble_curves(run.histories, step=0.005)
    m_max = dict(zip(np.round(curves.damage, 3), curves.m_max))
    assert m_max[0.55] > 0.8 and m_max[0.8] < 0.05
    cd = critical_damage(run.histories, step=0.005, n_boot=50)
    # the Delaunay-like cell graph percolates at about 1/3 of the bonds intact: d_c -> 2/3
    assert 0.64 < cd.d_c < 0.70
    assert abs(cd.d_second - cd.d_c) < 0.02
