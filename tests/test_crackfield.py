"""The crack-tip stress experiment (MODEL.md 6, paper Fig. 2): geometry, static state, fits, CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import reference as ref

from shrinkwarp import cli
from shrinkwarp.crackfield import (
    beams_ahead_of_tips,
    binned_profile,
    crack_crossing_beams,
    crack_field_experiment,
    crack_segment,
    fit_adhesion_exponent,
    fit_profile,
    static_beam_forces,
)
from shrinkwarp.lattice import build_lattice
from shrinkwarp.params import ParameterError
from shrinkwarp.preload import shrinkage_load, unit_shrinkage_response
from shrinkwarp.timestep import stiffness_matrix


@pytest.fixture(scope="module")
def lattice():
    return build_lattice(24.0, delta=0.5, seed=7)


@pytest.fixture(scope="module")
def segment():
    return crack_segment(8.0)


def brute_force_crossings(lattice, segment):
    """Beam b crosses when c_i + t (c_j - c_i) = p + s (q - p) has a solution with t, s in [0, 1]."""
    p, q = segment
    out = np.zeros(lattice.num_beams, dtype=bool)
    for b, (i, j) in enumerate(lattice.beam_cells):
        a, c = lattice.cell_centroid[i], lattice.cell_centroid[j]
        m = np.column_stack([c - a, p - q])
        if abs(np.linalg.det(m)) < 1e-14:
            continue
        t, s = np.linalg.solve(m, p - a)
        out[b] = 0.0 <= t <= 1.0 and 0.0 <= s <= 1.0
    return out


def test_crack_removes_exactly_the_crossing_beams(lattice, segment):
    crack = crack_crossing_beams(lattice, segment)
    np.testing.assert_array_equal(crack, brute_force_crossings(lattice, segment))
    # a crack of length 16 along the diagonal cuts a couple of beams per unit length
    assert 16 < crack.sum() < 80
    # another direction and length: still the same beams as the brute force
    other = crack_segment(5.5, angle=0.3)
    np.testing.assert_array_equal(crack_crossing_beams(lattice, other), brute_force_crossings(lattice, other))


def test_beams_ahead_lie_on_the_line_beyond_the_cut(lattice, segment):
    crack = crack_crossing_beams(lattice, segment)
    beams, x, tip = beams_ahead_of_tips(lattice, segment)
    assert not np.any(crack[beams])  # intact
    assert np.all(x > 0) and set(np.unique(tip)) == {-1, 1}
    d = (segment[1] - segment[0]) / np.linalg.norm(segment[1] - segment[0])
    a = lattice.cell_centroid[lattice.beam_cells[beams, 0]]
    b = lattice.cell_centroid[lattice.beam_cells[beams, 1]]
    side = lambda p: d[0] * p[:, 1] - d[1] * p[:, 0]
    assert np.all(side(a) * side(b) <= 0)  # they cross the crack's line
    # the nearest one on each side is within about one cell of the end of the cut
    for t in (-1, 1):
        assert 0 < x[tip == t].min() < 1.5


def test_mask_of_all_beams_changes_nothing(lattice):
    d_s = 0.08 * lattice.mean_beam_stiffness
    full = np.ones(lattice.num_beams, dtype=bool)
    k0 = stiffness_matrix(lattice, d_s)
    assert abs(stiffness_matrix(lattice, d_s, beam_mask=full) - k0).max() == 0
    np.testing.assert_array_equal(shrinkage_load(lattice, beam_mask=full), shrinkage_load(lattice))
    # the symmetric factorisation gives spsolve's answer
    from scipy.sparse.linalg import spsolve

    u1, phi1 = unit_shrinkage_response(lattice, d_s)
    direct = spsolve(k0.tocsc(), -shrinkage_load(lattice).ravel()).reshape(-1, 3)
    np.testing.assert_allclose(u1, direct[:, :2], rtol=0, atol=1e-10 * np.abs(direct).max())
    np.testing.assert_allclose(phi1, direct[:, 2], rtol=0, atol=1e-10 * np.abs(direct).max())
    with pytest.raises(ValueError, match="beam_mask"):
        stiffness_matrix(lattice, d_s, beam_mask=full[:-1])


def test_static_state_with_crack_is_in_equilibrium(lattice, segment):
    intact = ~crack_crossing_beams(lattice, segment)
    d_s = 0.01 * lattice.mean_beam_stiffness
    strain = 1e-4
    force, u, phi = static_beam_forces(lattice, d_s, strain, beam_mask=intact)
    assert np.all(np.isnan(force[~intact])) and np.all(np.isfinite(force[intact]))
    # the linear system: K u + eps g = 0 with the crack's beams out of both K and g
    k = stiffness_matrix(lattice, d_s, beam_mask=intact)
    g = shrinkage_load(lattice, beam_mask=intact)
    q = np.column_stack([u, phi]).ravel()
    scale = np.abs(strain * g).max()
    assert np.abs(k @ q + strain * g.ravel()).max() < 1e-10 * scale
    # the model's own (nonlinear) forces of MODEL.md 3, from the independent NumPy reference,
    # balance to O(eps) of the beam forces; the crack opens, so no contact acts on its faces
    owner = np.repeat(np.arange(lattice.num_cells), np.diff(lattice.cell_vertex_start))
    f, tau = ref.force_field(
        centroid=lattice.cell_centroid, area=lattice.cell_area, inertia=lattice.cell_inertia,
        vertex_start=lattice.cell_vertex_start, vertex_local=lattice.vertex_position - lattice.cell_centroid[owner],
        beam_cells=lattice.beam_cells, beam_intact=intact, u=u, phi=phi, v=np.zeros_like(u),
        omega=np.zeros_like(phi), strain=strain, substrate_stiffness=d_s, damping=0.0,
        beam_width=lattice.beam_width)
    typical = np.nanmax(np.abs(force))
    assert np.abs(f).max() < 1e-3 * typical and np.abs(tau).max() < 1e-3 * typical
    # and the same without the crack's beams removed would not balance
    f_wrong, _ = ref.force_field(
        centroid=lattice.cell_centroid, area=lattice.cell_area, inertia=lattice.cell_inertia,
        vertex_start=lattice.cell_vertex_start, vertex_local=lattice.vertex_position - lattice.cell_centroid[owner],
        beam_cells=lattice.beam_cells, beam_intact=np.ones_like(intact), u=u, phi=phi, v=np.zeros_like(u),
        omega=np.zeros_like(phi), strain=strain, substrate_stiffness=d_s, damping=0.0,
        beam_width=lattice.beam_width)
    assert np.abs(f_wrong).max() > 0.1 * typical


def _distance_to_segment(points, segment):
    p, q = segment
    d = q - p
    t = np.clip(((points - p) @ d) / (d @ d), 0.0, 1.0)
    return np.linalg.norm(points - (p + t[:, None] * d), axis=1)


def test_far_from_the_crack_the_force_is_the_uncracked_one(lattice, segment):
    intact = ~crack_crossing_beams(lattice, segment)
    d_s = 1.0 * lattice.mean_beam_stiffness  # screening length below one cell
    cracked, _, _ = static_beam_forces(lattice, d_s, 0.007, beam_mask=intact)
    uncracked, _, _ = static_beam_forces(lattice, d_s, 0.007)
    mid = 0.5 * (lattice.cell_centroid[lattice.beam_cells[:, 0]] + lattice.cell_centroid[lattice.beam_cells[:, 1]])
    dist = _distance_to_segment(mid, segment)
    far = dist > 10
    assert far.sum() > 1000
    scale = np.abs(uncracked).max()
    assert np.abs(cracked[far] - uncracked[far]).max() < 1e-3 * scale  # screened: ~exp(-10 / 1.25)
    # ... while close to it the crack matters
    near = intact & (dist < 1.5)
    assert np.abs(cracked[near] - uncracked[near]).max() > 0.05 * scale


def test_force_concentrates_ahead_of_the_tips(lattice, segment):
    intact = ~crack_crossing_beams(lattice, segment)
    beams, x, tip = beams_ahead_of_tips(lattice, segment)
    d_s = 0.01 * lattice.mean_beam_stiffness
    cracked, _, _ = static_beam_forces(lattice, d_s, 0.007, beam_mask=intact)
    uncracked, _, _ = static_beam_forces(lattice, d_s, 0.007)
    profile = binned_profile(x, cracked[beams], uncracked[beams], tip, bin_width=1.0, x_max=8.0)
    assert profile.mean[0] > 1.5  # the first cell ahead of each tip carries much more than the background
    assert profile.mean[0] > profile.mean[2] > profile.mean[6]
    assert np.all(profile.units[:8] >= 1) and profile.count.sum() == np.sum(x < 8.0)


def test_concentration_decreases_with_adhesion():
    result = crack_field_experiment(radius=24.0, half_length=8.0, adhesions=(1e-3, 0.08, 5.0), samples=1,
                                    seed=3, x_max=8.0)
    amplitudes = [r.fit.A for r in result.results]
    first_bin = [r.profile.mean[0] for r in result.results]
    assert amplitudes[0] > amplitudes[1] > amplitudes[2] > 0
    assert amplitudes[0] > 5 * amplitudes[2]
    assert first_bin[0] > first_bin[1] > first_bin[2] > 1.0
    assert result.exponent.kappa > 0
    # every far bin is back to the background at strong adhesion
    assert abs(result.results[2].profile.mean[-1] - 1.0) < 0.01


def test_binned_profile_takes_ratios_of_sums_per_unit():
    # unit 0: beams in bin 0 with force (2, 4), reference (1, 1) -> 3; unit 1: (1) / (1) -> 1
    p = binned_profile(x=[0.2, 0.7, 0.5, 1.5], force=[2.0, 4.0, 1.0, 5.0], reference=[1.0, 1.0, 1.0, 5.0],
                       unit=[0, 0, 1, 1], bin_width=1.0, x_max=2.0)
    np.testing.assert_allclose(p.mean, [2.0, 1.0])
    np.testing.assert_allclose(p.error[0], np.std([3.0, 1.0], ddof=1) / np.sqrt(2))
    assert np.isnan(p.error[1])  # one unit only
    np.testing.assert_array_equal(p.count, [3, 1])
    np.testing.assert_array_equal(p.units, [2, 1])
    np.testing.assert_allclose(p.x, [(0.2 + 0.7 + 0.5) / 3, 1.5])
    with pytest.raises(ValueError):
        binned_profile([0.1], [1.0, 2.0], [1.0], [0], x_max=2.0)


@pytest.mark.parametrize("weighted", [False, True])
def test_fit_recovers_the_amplitude_of_synthetic_profiles(weighted):
    rng = np.random.default_rng(1)
    x = np.arange(35) + 0.6
    for true_a in (0.05, 0.8, 3.1):
        sigma = 0.01 * (1 + 1 / x)
        y = 1 + true_a / x + rng.normal(0, sigma)
        fit = fit_profile(x, y, sigma, weighted=weighted)
        assert abs(fit.A - true_a) < 4 * fit.A_err + 1e-3
        assert fit.A_err < 0.02
        assert fit.free_eta == pytest.approx(1.0, abs=0.2 if true_a > 0.5 else 1.0)
    # a profile of another shape: the free fit sees its exponent, the fixed form a large residual
    wrong = fit_profile(x, 1 + 2.0 / np.sqrt(x))
    assert wrong.free_eta == pytest.approx(0.5, abs=1e-3) and wrong.free_B == pytest.approx(1.0, abs=1e-3)
    assert wrong.rms_residual > 0.1


def test_fit_recovers_kappa_of_synthetic_amplitudes():
    rng = np.random.default_rng(2)
    a = np.array([1e-3, 8e-3, 0.08, 1.0, 5.0])
    for kappa in (0.3, 0.8):
        amp = 0.6 * a ** (-kappa) * np.exp(rng.normal(0, 0.02, a.size))
        fit = fit_adhesion_exponent(a, amp, 0.02 * amp)
        assert fit.kappa == pytest.approx(kappa, abs=max(4 * fit.kappa_err, 0.01))
        assert fit.prefactor == pytest.approx(0.6, rel=0.1)
        assert 0 < fit.kappa_err < 0.05
    # a non-positive amplitude is left out, not logged
    fit = fit_adhesion_exponent(a, np.array([1.0, 0.5, 0.25, 0.125, -0.01]))
    assert fit.points == 4
    with pytest.raises(ValueError):
        fit_adhesion_exponent([1.0], [1.0])


@pytest.mark.parametrize("kwargs, name", [
    (dict(half_length=30.0), "half_length"),
    (dict(x_max=20.0), "x_max"),
    (dict(adhesions=(0.1, -1.0)), "adhesions"),
    (dict(samples=0), "samples"),
    (dict(strain=0.5), "strain"),
])
def test_experiment_rejects_bad_parameters(kwargs, name):
    params = dict(radius=24.0, half_length=8.0, samples=1, x_max=8.0)
    params.update(kwargs)
    with pytest.raises(ParameterError) as info:
        crack_field_experiment(**params)
    assert info.value.name == name


def test_cli_writes_the_json_and_the_plot(tmp_path, capsys):
    out, png = tmp_path / "cf.json", tmp_path / "cf.png"
    rc = cli.main(["crack-field", "--radius", "20", "--half-length", "6", "--adhesions", "0.001,0.1,5",
                   "--samples", "2", "--seed", "4", "--x-max", "7", "--quiet", "-o", str(out), "--plot", str(png)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["parameters"]["radius"] == 20 and data["parameters"]["samples"] == 2
    assert data["parameters"]["adhesions"] == [0.001, 0.1, 5.0] and data["parameters"]["x_max"] == 7
    assert len(data["lattice"]["lattice_seeds"]) == 2
    assert [entry["adhesion"] for entry in data["adhesions"]] == [0.001, 0.1, 5.0]
    for entry in data["adhesions"]:
        prof = entry["profile"]
        assert len(prof["x"]) == len(prof["mean"]) == len(prof["error"]) == len(prof["count"]) == 7
        assert math.isfinite(entry["A"]) and math.isfinite(entry["A_err"])
    assert data["kappa"]["kappa"] > 0 and data["kappa"]["kappa_err"] >= 0
    assert png.stat().st_size > 10_000
    assert "kappa" in capsys.readouterr().out


@pytest.mark.parametrize("argv, fragment", [
    (["--radius", "-3"], "--radius"),
    (["--half-length", "40"], "--half-length"),
    (["--strain", "abc"], "--strain"),
    (["--adhesions", "0.1,x"], "--adhesions"),
    (["--samples", "1.5"], "--samples"),
    (["--x-max", "0.5"], "--x-max"),
    (["--disorder", "0"], "--disorder"),
    (["-o", "no/such/dir/out.json"], "output"),
])
def test_cli_rejects_bad_input_with_one_line(tmp_path, capsys, argv, fragment):
    rc = cli.main(["crack-field", "--radius", "20", "--half-length", "6", "--quiet", "-o",
                   str(tmp_path / "cf.json"), *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert fragment in err and "must be" in err
    assert not (tmp_path / "cf.json").exists()
