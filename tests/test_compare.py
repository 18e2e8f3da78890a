"""The comparison of two ensembles (shrinkwarp.analysis.compare): a calibrated test, paired where it can be."""

import json

import numpy as np
import pytest

from shrinkwarp.analysis.compare import common_realisations, compare_stats, curve_test, paired_d_c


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


def _stats(params, samples=None, sources=("run.h5",), seeds=None, excluded=()):
    """A stand-in for read_stats: the attributes and per-realisation rows the pairing reads."""
    k = params["samples"] if samples is None else samples
    per = {"m_av": np.zeros((k, 3))}
    if seeds is not None:
        per["lattice_seed"] = np.asarray(seeds)
    return {"attrs": {"params_json": json.dumps(params), "samples": k, "sources_json": json.dumps(list(sources)),
                      "excluded_json": json.dumps(list(excluded))}, "per_realisation": per}


def test_common_realisations_by_lattice_seed():
    from shrinkwarp.run import lattice_seed

    params = {"radius": 15.0, "delta": 1.0, "seed": 0, "first_sample": 0, "samples": 8, "damping": 0.1}
    a = _stats(params)
    same = common_realisations(a, _stats({**params, "damping": 1.6}))
    assert same is not None and list(same[0]) == list(same[1]) == list(range(8))
    assert common_realisations(a, _stats({**params, "seed": 1})) is None
    assert common_realisations(a, _stats({**params, "radius": 20.0})) is None  # other lattices, same seeds
    assert common_realisations(a, _stats(params, samples=7)) is None  # one left out: rows unknown
    assert common_realisations(a, _stats(params, excluded=["r00003"], samples=7)) is None
    assert common_realisations(a, {"attrs": {"samples": 8}, "per_realisation": {"m_av": np.zeros((8, 3))}}) is None
    pooled = _stats(params, sources=("job0.h5", "job1.h5"))
    assert common_realisations(a, pooled) is None  # an older pooled file: which rows it holds is unknown
    # recorded seeds: a pooled file pairs, and a subset pairs on its rows, in the first file's order
    seeds = [lattice_seed(0, k) for k in range(8)]
    pooled = _stats(params, sources=("job4.h5", "job0.h5"), seeds=seeds[4:] + seeds[:4])
    rows_a, rows_b = common_realisations(a, pooled)
    assert list(rows_a) == list(range(8)) and list(rows_b) == [4, 5, 6, 7, 0, 1, 2, 3]
    big = _stats({**params, "samples": 20})
    rows_a, rows_b = common_realisations(_stats({**params, "samples": 3}, seeds=seeds[5:8]), big)
    assert list(rows_a) == [0, 1, 2] and list(rows_b) == [5, 6, 7]
    later = _stats({**params, "first_sample": 4, "samples": 4})  # realisations 4..7 of a run split in jobs
    assert list(common_realisations(big, later)[0]) == [4, 5, 6, 7]
    # fewer than 2 shared, or neither file's realisations all in the other: nothing to pair
    assert common_realisations(a, _stats({**params, "first_sample": 7, "samples": 4})) is None
    assert common_realisations(_stats(params, seeds=seeds[:1] + [1, 2]), a) is None


def test_compare_on_the_common_realisations(tmp_path):
    """8 realisations against the 20 of a reference that holds them: paired, on those 8 rows."""
    import h5py

    from shrinkwarp.analysis.ensemble import peak_bootstrap

    rng = np.random.default_rng(3)
    grid = np.arange(0, 0.4001, 0.002)
    base = np.exp(-((grid - 0.2) / 0.05) ** 2)
    # what a lattice does to its curve: an offset along the whole grid, and a little noise
    ref = base + 0.1 * rng.normal(size=(20, 1)) + 0.01 * rng.normal(size=(20, len(grid)))
    params = {"radius": 15.0, "delta": 1.0, "seed": 0, "first_sample": 0, "samples": 20}

    def write(path, rows, p, second=None):
        with h5py.File(path, "w") as f:
            f.attrs.update({"format": "shrinkwarp.stats", "format_version": 1, "complete": True, "params_json": json.dumps(p),
                            "samples": len(rows), "sources_json": '["run.h5"]', "excluded_json": "[]"})
            g = f.create_group("curves")
            g["damage"] = grid
            for name in ("m_max", "m_second", "m_av"):
                g[name], g[name + "_err"] = rows.mean(axis=0), rows.std(axis=0, ddof=1) / np.sqrt(len(rows))
            per = f.create_group("per_realisation")
            per["m_av"], per["m_max"] = rows, rows
            if second is not None:  # files since 3843f67 hold <M_max^2nd> per realisation too
                per["m_second"] = second
            c = f.create_group("critical")
            peak = peak_bootstrap(grid, rows)
            c.attrs.update({"d_c": peak["position"], "d_c_err": peak["err"]})
            c["boot_d_c"] = peak["boot"]
            f.create_group("distributions")

    write(tmp_path / "ref.h5", ref, params)
    shifted = ref[:8] + 0.02  # the same 8 realisations, each curve moved up a little
    write(tmp_path / "sub.h5", shifted, {**params, "samples": 8, "contact_outlines": "shrunk"})
    out = compare_stats(tmp_path / "ref.h5", tmp_path / "sub.h5", n_resamples=199)
    assert out["paired"] and out["realisations"] == (8, 8) and "m_second" not in out
    assert out["m_av"]["p_value"] < 0.05  # a shift the pairing sees through the lattice noise
    assert out["d_c"]["a"] == pytest.approx(peak_bootstrap(grid, ref[:8])["position"])
    assert abs(out["d_c"]["difference"]) < 1e-9 and np.isfinite(out["d_c"]["paired_err"])  # a shift keeps the peak
    # without the pairing (an older pooled file) the same shift is lost in the noise of 20 against 8
    with h5py.File(tmp_path / "sub.h5", "a") as f:
        f.attrs["sources_json"] = '["job0.h5", "job1.h5"]'
    pooled = compare_stats(tmp_path / "ref.h5", tmp_path / "sub.h5", n_resamples=199)
    assert not pooled["paired"] and pooled["realisations"] == (20, 8) and pooled["m_av"]["p_value"] > 0.2
    # newer files: <M_max^2nd> is recomputed on the common rows and tested like the others
    second = 0.5 * ref
    write(tmp_path / "ref2.h5", ref, params, second=second)
    write(tmp_path / "sub2.h5", shifted, {**params, "samples": 8}, second=second[:8])
    newer = compare_stats(tmp_path / "ref2.h5", tmp_path / "sub2.h5", n_resamples=199)
    assert newer["paired"] and newer["m_second"]["max_z"] == 0 and newer["m_second"]["p_value"] == 1
    assert newer["m_av"] == out["m_av"]
    write(tmp_path / "sub3.h5", shifted, {**params, "samples": 8}, second=second[:8] + 0.02)
    assert compare_stats(tmp_path / "ref2.h5", tmp_path / "sub3.h5", n_resamples=199)["m_second"]["p_value"] < 0.05
