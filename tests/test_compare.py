"""The comparison of two ensembles (shrinkwarp.analysis.compare): a calibrated test, paired where it can be."""

import json

import numpy as np
import pytest

from shrinkwarp.analysis.compare import curve_test, paired_d_c, same_realisations


def _ensembles(rng, k=20, g=60, shift=0.0, lattice=5.0, noise=1.0, shared=True):
    """Curves of k realisations on g points: a part set by the lattice (the same in both runs where
    ``shared``, as when two runs use the same seeds) and run-to-run noise that is smooth along the
    grid, as the curves of a real ensemble are."""
    x = np.linspace(0, 1, g)

    def lattices():
        return lattice * rng.normal(size=(k, 1)) * np.sin(np.pi * x) + 10 * np.sin(np.pi * x)

    def run(base):
        phase = rng.normal(size=(k, 1))
        return base + noise * (rng.normal(size=(k, 1)) * np.sin(2 * np.pi * x + phase) + 0.3 * rng.normal(size=(k, g)))

    base = lattices()
    return run(base), run(base if shared else lattices()) + shift * np.sin(np.pi * x)


def test_curve_test_is_calibrated_under_the_null():
    """Two runs of the same distribution: p is roughly uniform, so p < 0.1 about one time in ten."""
    rng = np.random.default_rng(7)
    p_paired, p_pooled = [], []
    for _ in range(40):
        a, b = _ensembles(rng)
        p_paired.append(curve_test(a, b, paired=True, n_resamples=499)["p_value"])
        a, b = _ensembles(rng, shared=False)
        p_pooled.append(curve_test(a, b, paired=False, n_resamples=499)["p_value"])
    for p in (np.array(p_paired), np.array(p_pooled)):
        assert np.mean(p < 0.1) <= 0.25
        assert 0.3 < np.median(p) < 0.7


def test_pairing_finds_a_shift_that_the_lattice_spread_hides():
    rng = np.random.default_rng(3)
    a, b = _ensembles(rng, shift=1.0)
    paired = curve_test(a, b, paired=True)
    pooled = curve_test(a, b, paired=False)
    assert paired["p_value"] < 0.01
    assert pooled["p_value"] > 0.05  # the same shift is lost in the spread between lattices
    assert paired["paired"] and not pooled["paired"]


def test_curve_test_edge_cases():
    a = np.tile(np.linspace(0, 1, 10), (5, 1))
    same = curve_test(a, a.copy(), paired=True)
    assert same["p_value"] == 1.0 and same["points"] == 0
    with pytest.raises(ValueError, match="same realisations"):
        curve_test(a, a[:4], paired=True)
    with pytest.raises(ValueError, match="at least 2"):
        curve_test(a[:1], a[:1], paired=False)
    # grids of different length: the common part is compared
    assert curve_test(a, a[:, :7], paired=True)["points"] == 0
    with pytest.raises(ValueError, match="non-finite"):
        curve_test(np.where(a > 0.5, np.nan, a), a, paired=True)


def test_curve_test_matches_an_exact_enumeration():
    """K = 6 paired: all 64 sign flips enumerated by hand give the p that scipy returns."""
    rng = np.random.default_rng(11)
    a, b = _ensembles(rng, k=6, g=12, shift=0.5)
    d = a - b
    scale = np.sqrt((d * d).mean(axis=0) / 6)
    flips = np.array([[1 - 2 * ((m >> i) & 1) for i in range(6)] for m in range(64)])[:, :, None]
    stats = (((flips * d).mean(axis=1) / scale) ** 2).mean(axis=1)
    observed = ((d.mean(axis=0) / scale) ** 2).mean()
    exact = np.mean(stats >= observed * (1 - 1e-12))
    assert curve_test(a, b, paired=True)["p_value"] == pytest.approx(exact, abs=1e-12)


def test_paired_d_c_measures_a_peak_shift():
    rng = np.random.default_rng(1)
    grid = np.linspace(0, 0.4, 201)
    centre = 0.2 + 0.03 * rng.normal(size=(20, 1))  # each lattice's own d_c
    a = np.exp(-((grid - centre) / 0.05) ** 2)
    b = np.exp(-((grid - centre - 0.01) / 0.05) ** 2)
    out = paired_d_c(grid, a, grid, b, n_boot=200)
    assert out["difference"] == pytest.approx(0.01, abs=0.002)
    assert out["err"] < 0.003 and out["z"] > 3
    with pytest.raises(ValueError, match="same realisations"):
        paired_d_c(grid, a, grid, b[:10])
    # each peak on its own grid: a file whose grid ends earlier keeps its own d_c
    short = paired_d_c(grid, a, grid[:150], b[:, :150], n_boot=20)
    assert short["difference"] == pytest.approx(out["difference"], abs=1e-12)
    # a grid that ends before b's peak: no d_c for b, so no difference (not one to the grid's end)
    cut = paired_d_c(grid, a, grid[:90], b[:, :90], n_boot=20)
    assert np.isnan(cut["difference"]) and np.isnan(cut["z"])


def test_same_realisations_reads_the_run_parameters():
    params = {"radius": 15.0, "delta": 1.0, "seed": 0, "first_sample": 0, "samples": 8, "damping": 0.1}
    a = {"params_json": json.dumps(params), "samples": 8}
    assert same_realisations(a, {"params_json": json.dumps({**params, "damping": 1.6}), "samples": 8})
    assert not same_realisations(a, {"params_json": json.dumps({**params, "seed": 1}), "samples": 8})
    assert not same_realisations(a, {"params_json": json.dumps(params), "samples": 7})  # one left out
    assert not same_realisations(a, {"samples": 8})
    pooled = {"params_json": json.dumps(params), "samples": 8, "sources_json": json.dumps(["job0.h5", "job1.h5"])}
    assert not same_realisations(a, pooled)  # rows of pooled jobs cannot be matched
    assert same_realisations({**a, "sources_json": json.dumps(["run.h5"])}, a)
