"""Event-driven quasi-static fracture (shrinkwarp.quasistatic): the limit of vanishing loading rate."""

import json

import h5py
import numpy as np
import pytest
from helpers import make_solver, quasistatic_one_failing_once, set_state

from shrinkwarp.analysis.compare import common_realisations
from shrinkwarp.analysis.stats import analyze_run
from shrinkwarp.cli import main
from shrinkwarp.lattice import build_lattice
from shrinkwarp.params import Params
from shrinkwarp.preload import (
    first_break_strain,
    shrinkage_load,
    unit_shrinkage_response,
)
from shrinkwarp.quasistatic import quasistatic_breaks, run_quasistatic
from shrinkwarp.timestep import stiffness_matrix

EPS_TH, THETA_TH = 0.01, 0.05


@pytest.fixture(scope="module")
def lattice():
    return build_lattice(7.0, delta=1.0, seed=3)


def _d_s(lat, adhesion=0.08):
    return adhesion * float(lat.mean_beam_stiffness)


def _rule_terms(lat, u, phi):
    """Per beam, written directly from MODEL.md: stretch factor s and bending angle of a unit response."""
    cells = lat.beam_cells
    r0 = lat.cell_centroid[cells[:, 1]] - lat.cell_centroid[cells[:, 0]]
    l0 = lat.beam_rest_length
    du = u[cells[:, 1]] - u[cells[:, 0]]
    s = np.maximum(1 + np.sum(r0 / l0[:, None] * du, axis=1) / l0, 0)
    psi = (r0[:, 0] * du[:, 1] - r0[:, 1] * du[:, 0]) / l0**2
    return s, np.maximum(np.abs(phi[cells[:, 0]] - psi), np.abs(phi[cells[:, 1]] - psi))


def _dense_reference(lat, d_s, n_breaks):
    """The same event rule, written directly: a dense solve of K(mask) u = -g(mask) after every break."""
    cells = lat.beam_cells
    intact = np.ones(lat.num_beams, dtype=bool)
    eps, beams, strains, values, modes = 0.0, [], [], [], []
    for _ in range(n_breaks):
        k = stiffness_matrix(lat, d_s, beam_mask=intact).toarray()
        # a cell without intact beams has no rotational stiffness: pin its rotation (no load acts on it)
        free = np.bincount(cells[intact].ravel(), minlength=lat.num_cells) == 0
        k[3 * np.flatnonzero(free) + 2, 3 * np.flatnonzero(free) + 2] = 1.0
        u = np.linalg.solve(k, -shrinkage_load(lat, beam_mask=intact).ravel()).reshape(-1, 3)
        s, bend = _rule_terms(lat, u[:, :2], u[:, 2])

        def crit(e, s=s, bend=bend):
            return (s * e / ((1 - e) * EPS_TH)) ** 2 + bend * e / THETA_TH

        c = np.where(intact, crit(eps), -np.inf)
        if c.max() < 1:
            # bisection per beam for its break strain
            lo, hi = np.zeros(len(s)), np.full(len(s), 0.5)
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                up = crit(mid) >= 1
                hi = np.where(up, mid, hi)
                lo = np.where(up, lo, mid)
            roots = np.where(intact, hi, np.inf)
            b = int(np.argmin(roots))
            eps = float(roots[b])
        else:
            b = int(np.argmax(c))
        beams.append(b)
        strains.append(eps)
        values.append(crit(eps)[b])
        modes.append(1 if (s[b] * eps / ((1 - eps) * EPS_TH)) ** 2 >= bend[b] * eps / THETA_TH else 2)
        intact[b] = False
    return np.array(beams), np.array(strains), np.array(values), np.array(modes)


def test_break_sequence_matches_a_dense_reference(lattice):
    d_s = _d_s(lattice)
    out = quasistatic_breaks(lattice, d_s, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.25, refactor_every=16,
                             contact_modulus=0.0)
    n = len(out["beam"])
    assert n == int(np.ceil(0.25 * lattice.num_beams)) and out["stop_reason"] == "d_max"
    beams, strains, values, modes = _dense_reference(lattice, d_s, n)
    np.testing.assert_array_equal(out["beam"], beams)
    np.testing.assert_allclose(out["strain"], strains, rtol=1e-9)
    np.testing.assert_allclose(out["value"], values, rtol=1e-8)
    np.testing.assert_array_equal(out["mode"], modes)
    # the rule has avalanches: several breaks at one strain, and the strain never goes down
    assert np.all(np.diff(out["strain"]) >= 0)
    assert len(np.unique(out["strain"])) < n


@pytest.mark.parametrize("contact", [0.0, 1.0])
def test_woodbury_updates_agree_with_refactorising_every_break(lattice, contact):
    """Strong adhesion to d = 0.8: many cells lose their last beam between refactorisations."""
    d_s = _d_s(lattice, 5.0)
    a = quasistatic_breaks(lattice, d_s, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.8, refactor_every=0,
                           contact_modulus=contact)
    b = quasistatic_breaks(lattice, d_s, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.8, refactor_every=50,
                           contact_modulus=contact)
    assert a["refactorisations"] >= len(a["beam"]) + 1 and b["refactorisations"] < a["refactorisations"] / 5
    assert (b["contact_faces"] > 0) == (contact > 0)
    isolated = np.bincount(lattice.beam_cells[b["intact"]].ravel(), minlength=lattice.num_cells) == 0
    assert isolated.sum() > 10
    if not contact:  # nothing acts on a cell without beams (with contact its faces may turn it)
        assert np.abs(b["rotation"][isolated]).max() < 1e-8 * np.abs(b["rotation"]).max()
    np.testing.assert_array_equal(a["beam"], b["beam"])
    np.testing.assert_allclose(a["strain"], b["strain"], rtol=1e-10)
    np.testing.assert_allclose(a["value"], b["value"], rtol=1e-8)
    np.testing.assert_allclose(b["displacement"], a["displacement"], atol=1e-10 * np.abs(a["displacement"]).max())


def test_line_search_newton_finds_the_same_contact_equilibria(lattice, monkeypatch):
    """Newton shortened by the exact line search from its first step: the same breaks and states."""
    from shrinkwarp.quasistatic import _Equilibrium

    d_s = _d_s(lattice, 5.0)
    kw = {"eps_th": EPS_TH, "theta_th": THETA_TH, "d_max": 0.4, "contact_modulus": 1.0}
    plain = quasistatic_breaks(lattice, d_s, **kw)
    monkeypatch.setattr(_Equilibrium, "PLAIN_NEWTON_STEPS", 0)
    damped = quasistatic_breaks(lattice, d_s, **kw)
    assert plain["contact_damped_steps"] == 0 and damped["contact_damped_steps"] > 0
    assert damped["contact_faces"] > 0
    np.testing.assert_array_equal(damped["beam"], plain["beam"])
    np.testing.assert_allclose(damped["strain"], plain["strain"], rtol=1e-10)
    np.testing.assert_allclose(damped["displacement"], plain["displacement"],
                               atol=1e-10 * np.abs(plain["displacement"]).max())


def test_line_search_finds_the_energy_minimum_along_a_line(lattice):
    """_line_search's t minimises the energy (summed here by quadrature along the faces) on x + t d."""
    from scipy import sparse

    from shrinkwarp.quasistatic import _Equilibrium

    d_s = _d_s(lattice, 1.0)
    out = quasistatic_breaks(lattice, d_s, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.4, contact_modulus=1.0)
    mask = out["intact"]
    eq = _Equilibrium(lattice, d_s, 64, 1.0)
    eq.reset(mask)
    u1, phi1 = eq.equilibrium(mask)
    solution = np.concatenate([u1, phi1[:, None]], axis=1).ravel()
    broken = np.flatnonzero(~mask)
    degree = np.bincount(lattice.beam_cells[mask].ravel(), minlength=lattice.num_cells)
    pins = np.zeros(3 * lattice.num_cells)
    pins[2::3] = np.where(degree == 0, eq.spring, 0.0)
    k = stiffness_matrix(lattice, d_s, beam_mask=mask) + sparse.diags(pins)
    g = shrinkage_load(lattice, beam_mask=mask).ravel()
    s = np.linspace(0.0, 1.0, 4001)

    def energy(x):
        q = x[eq.dofs[broken]]
        gap = (np.sum(eq.face_a0[broken] * q, axis=1)[:, None]
               + np.sum(eq.face_a1[broken] * q, axis=1)[:, None] * (s * eq.face_width[broken][:, None]))
        overlap = np.trapezoid(np.minimum(gap, 0.0) ** 2, s, axis=1) * eq.face_width[broken]
        return 0.5 * x @ (k @ x) + g @ x + 0.5 * np.sum(eq.face_k[broken] * overlap)

    rng = np.random.default_rng(1)
    scale = np.abs(solution).max()
    energy_terms = eq._energy_terms(mask)
    found = []
    for _ in range(4):
        x = solution + 0.3 * scale * rng.standard_normal(len(solution))
        for reach in (0.5, 4.0):  # the minimum inside (0, 1), and beyond 1 (then t = 1)
            d = reach * (solution - x) + 0.05 * scale * rng.standard_normal(len(solution))
            t = eq._line_search(energy_terms, broken, x, d)
            assert 0 < t <= 1 and energy(x + t * d) < energy(x)
            for other in (0.9 * t, min(1.0, 1.1 * t)):
                assert energy(x + t * d) <= energy(x + other * d) + 1e-9 * abs(energy(x))
            found.append(t)
    assert min(found) < 0.9 and max(found) == 1.0  # both kinds of line were seen


def test_each_event_obeys_the_rule(lattice):
    d_s = _d_s(lattice)
    out = quasistatic_breaks(lattice, d_s, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.3, contact_modulus=0.0)
    u1, phi1 = unit_shrinkage_response(lattice, d_s)
    assert out["strain"][0] == pytest.approx(first_break_strain(lattice, u1, phi1, eps_th=EPS_TH, theta_th=THETA_TH),
                                             rel=1e-9)
    assert np.all(out["value"] >= 1 - 1e-9)  # every beam broke at or above the threshold
    # the final state is the equilibrium of the surviving beams
    assert out["intact"].sum() == lattice.num_beams - len(out["beam"])
    u1, phi1 = unit_shrinkage_response(lattice, d_s, beam_mask=out["intact"])
    eps = out["final_strain"]
    np.testing.assert_allclose(out["displacement"], eps * u1, atol=1e-9 * np.abs(eps * u1).max())
    # run on with the strain capped just above the final one: the avalanche cut by d_max goes on,
    # then the run stops where the strain would have to rise ...
    out2 = quasistatic_breaks(lattice, d_s, eps_th=EPS_TH, theta_th=THETA_TH, d_max=1.0, eps_max=eps * (1 + 1e-12),
                              contact_modulus=0.0)
    assert out2["stop_reason"] == "eps_max" and len(out2["beam"]) >= len(out["beam"])
    np.testing.assert_array_equal(out2["beam"][: len(out["beam"])], out["beam"])
    # ... where no surviving beam meets the rule, and every broken one did at its own break
    s, bend = _rule_terms(lattice, *unit_shrinkage_response(lattice, d_s, beam_mask=out2["intact"]))
    e = out2["final_strain"]
    crit = (s * e / ((1 - e) * EPS_TH)) ** 2 + bend * e / THETA_TH
    assert crit[out2["intact"]].max() < 1


@pytest.mark.parametrize("contact", [0.0, 1.0])
def test_equilibrium_balances_the_forces_of_the_dynamic_solver(contact):
    """eps u_1(mask) with the same beams broken is at rest under the Warp force kernels.

    With contact the Warp kernels clip the cells' polygons; the quasi-static solver's contact is
    their small-motion limit (a compression-only layer along each broken face). Both residuals
    are the linearisation's, which grows like eps relative to the beam loads (measured: 0.06,
    0.015, 0.003 of eps at 0.4, 0.1, 0.02 of the final strain), so the check is made at 0.02.
    """
    solver = make_solver(6.0, rate=1e-4, damping=0.0, precision="float64", delta=1.0, contact_modulus=contact,
                         contact_outlines="rest")  # the quasi-static contact's outlines
    lat, info = solver.model.lattices[0], solver.model.samples[0]

    def state(contact_modulus):
        out = quasistatic_breaks(lat, info.substrate_stiffness, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.3,
                                 contact_modulus=contact_modulus)
        return out, out["displacement"] / out["final_strain"], out["rotation"] / out["final_strain"]

    out, u1, phi1 = state(contact)
    broken = ~out["intact"]
    steps = round(0.02 * out["final_strain"] / (1e-4 * info.dt))
    eps = 1e-4 * info.dt * steps

    def max_force(u, phi):
        set_state(solver, u, phi, load_step=steps - 1)  # cell_loads sees the next loading step's l
        solver.state.beam_break_step.assign(np.where(broken, 0, -1).astype(np.int32))
        force, torque = solver.cell_loads()
        return max(np.abs(force).max(), np.abs(torque).max())

    scale = float(lat.mean_beam_stiffness) * eps  # the load of a beam at the strain eps
    assert max_force(eps * u1, eps * phi1) < 0.01 * scale
    # the response of the intact lattice is far from equilibrium with those beams broken
    v1, w1 = unit_shrinkage_response(lat, info.substrate_stiffness)
    assert max_force(eps * v1, eps * w1) > 0.2 * scale
    if contact:
        # in this state faces press on each other: without their contact the solver is off
        assert out["contact_faces"] > 0
        _, v1, w1 = state(0.0)
        assert max_force(eps * v1, eps * w1) > 0.1 * scale


def test_contact_moments_of_a_face():
    from shrinkwarp.quasistatic import _Equilibrium

    w = np.array([2.0, 2.0, 2.0, 2.0, 2.0])
    alpha = np.array([-1.0, 1.0, -1.0, 1.0, 0.0])  # gap at s = 0
    beta = np.array([0.0, 0.0, 1.0, -1.0, 0.0])  # slope: in contact where alpha + beta s < 0
    m = _Equilibrium.contact_moments(alpha, beta, w)
    # all of [0, 2]; none; [0, 1]; [1, 2]; none (touching, no overlap)
    expected = [(2, 2, 8 / 3), (0, 0, 0), (1, 0.5, 1 / 3), (1, 1.5, 7 / 3), (0, 0, 0)]
    np.testing.assert_allclose(m, expected, atol=1e-15)


def test_bad_input_is_refused(lattice):
    with pytest.raises(ValueError, match="substrate_stiffness"):
        quasistatic_breaks(lattice, 0.0, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.4)
    with pytest.raises(ValueError, match="d_max"):
        quasistatic_breaks(lattice, 0.1, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.0)
    with pytest.raises(ValueError, match="eps_th"):
        quasistatic_breaks(lattice, 0.1, eps_th=-1.0, theta_th=THETA_TH, d_max=0.4)
    with pytest.raises(ValueError, match="contact_modulus"):
        quasistatic_breaks(lattice, 0.1, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.4, contact_modulus=-1.0)
    with pytest.raises(ValueError, match="eps_max"):
        quasistatic_breaks(lattice, 0.1, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.4, eps_max=0.7)
    with pytest.raises(ValueError, match="eps_max"):
        quasistatic_breaks(lattice, 0.1, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.4, eps_max=float("nan"))
    with pytest.raises(ValueError, match="refactor_every"):
        quasistatic_breaks(lattice, 0.1, eps_th=EPS_TH, theta_th=THETA_TH, d_max=0.4, refactor_every=2.5)
    for bad in (Params(radius=5.0, compression_breaks=True), Params(radius=5.0, breaking=False),
                Params(radius=5.0, eps_max=0.7, contact_outlines="rest")):  # refused for eps_max alone
        with pytest.raises(ValueError, match="quasi-static solver"):
            run_quasistatic(bad, "unused.h5", progress=False)


def test_run_file_is_read_by_the_analysis_and_pairs_with_a_dynamic_run(tmp_path):
    params = Params(radius=6.0, samples=3, adhesion=0.5, d_max=0.5, contact_outlines="rest")
    path = run_quasistatic(params, tmp_path / "qs.h5", workers=1, progress=False)
    with h5py.File(path) as f:
        assert f.attrs["mode"] == "quasistatic" and bool(f.attrs["complete"])
        recorded = json.loads(f.attrs["params_json"])
        assert recorded["adhesion"] == 0.5 and recorded["eps_th"] == params.eps_th and "rate" not in recorded
        assert recorded["contact_modulus"] == params.contact_modulus
        strains = [f["realisations"][k]["breaks"]["strain"][()] for k in f["realisations"]]
    assert all(np.all(np.diff(s) >= 0) and s[0] > 0 for s in strains)
    analysis = analyze_run(path, n_boot=20)
    assert 0 < analysis.critical.d_c < 0.5
    # the dynamic run of the same parameters holds the same lattices, so comparisons pair them
    rows = np.zeros((3, 2))
    dyn = {"attrs": {"params_json": json.dumps(params.to_dict()), "samples": 3, "sources_json": '["x"]'},
           "per_realisation": {"m_av": rows}}
    qs = {"attrs": {"params_json": json.dumps(recorded), "samples": 3, "sources_json": '["y"]'},
          "per_realisation": {"m_av": rows}}
    assert common_realisations(qs, dyn) is not None
    # two workers give the same file contents
    path2 = run_quasistatic(params, tmp_path / "qs2.h5", workers=2, progress=False)
    with h5py.File(path) as a, h5py.File(path2) as b:
        for k in a["realisations"]:
            np.testing.assert_array_equal(a["realisations"][k]["breaks"]["beam"][()],
                                          b["realisations"][k]["breaks"]["beam"][()])


def test_cli(tmp_path, capsys):
    out = tmp_path / "q.h5"
    assert main(["quasistatic", "--radius", "5", "--samples", "2", "--d-max", "0.3", "--quiet", "-o", str(out)]) == 0
    assert out.is_file() and "quasi-static realisations" in capsys.readouterr().out
    assert main(["quasistatic", "--radius", "5", "--adhesion", "0", "-o", str(tmp_path / "bad.h5")]) == 2
    assert "adhesion" in capsys.readouterr().err
    assert main(["quasistatic", "--radius", "5", "--workers", "0", "-o", str(tmp_path / "bad.h5")]) == 2


def test_an_interrupted_run_resumes_from_its_finished_realisations(tmp_path, monkeypatch):
    import shrinkwarp.quasistatic as qs

    params = Params(radius=5.0, samples=3, adhesion=0.5, d_max=0.3, contact_outlines="rest")
    output = tmp_path / "qs.h5"
    real_one, calls = qs._one, []

    def failing(*args):
        calls.append(args)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_one(*args)

    monkeypatch.setattr(qs, "_one", failing)
    with pytest.raises(KeyboardInterrupt):
        run_quasistatic(params, output, workers=1, progress=False)
    assert not output.exists() and sorted(p.name for p in qs.parts_path(output).iterdir()) == ["00000.npz"]
    # other parameters do not reuse it
    with pytest.raises(ValueError, match="other parameters"):
        run_quasistatic(Params(radius=5.0, samples=3, adhesion=0.6, d_max=0.3, contact_outlines="rest"), output, workers=1, progress=False)
    calls.clear()
    monkeypatch.setattr(qs, "_one", lambda *args: calls.append(args) or real_one(*args))
    run_quasistatic(params, output, workers=1, progress=False)
    assert len(calls) == 2 and not qs.parts_path(output).exists()
    fresh = run_quasistatic(params, tmp_path / "fresh.h5", workers=1, progress=False)
    with h5py.File(output) as a, h5py.File(fresh) as b:
        for k in b["realisations"]:
            np.testing.assert_array_equal(a["realisations"][k]["breaks"]["beam"][()],
                                          b["realisations"][k]["breaks"]["beam"][()])
            np.testing.assert_array_equal(a["realisations"][k]["breaks"]["strain"][()],
                                          b["realisations"][k]["breaks"]["strain"][()])


def test_a_failed_worker_keeps_what_the_others_finished(tmp_path, monkeypatch):
    import shrinkwarp.quasistatic as qs

    params = Params(radius=5.0, samples=4, adhesion=0.5, d_max=0.3, contact_outlines="rest")
    output = tmp_path / "qs.h5"
    monkeypatch.setenv("SW_TEST_FAIL_FLAG", str(tmp_path / "failed"))
    calls = tmp_path / "calls.txt"
    monkeypatch.setenv("SW_TEST_CALL_LOG", str(calls))
    monkeypatch.setattr(qs, "_one", quasistatic_one_failing_once)
    with pytest.raises(RuntimeError, match="injected failure"):
        run_quasistatic(params, output, workers=2, progress=False)
    # the other worker's realisation (and any it began before the failure was seen) is kept
    kept = sorted(p.name for p in qs.parts_path(output).iterdir())
    assert not output.exists() and 1 <= len(kept) <= 3 and not any(".tmp" in name for name in kept)
    # the flag stays, so the rerun (two workers again) succeeds and computes only what is missing
    calls.unlink(missing_ok=True)
    run_quasistatic(params, output, workers=2, progress=False)
    assert len(calls.read_text().split()) == params.samples - len(kept)
    monkeypatch.undo()
    fresh = run_quasistatic(params, tmp_path / "fresh.h5", workers=1, progress=False)
    with h5py.File(output) as a, h5py.File(fresh) as b:
        assert sorted(a["realisations"]) == sorted(b["realisations"])
        for k in b["realisations"]:
            np.testing.assert_array_equal(a["realisations"][k]["breaks"]["beam"][()],
                                          b["realisations"][k]["breaks"]["beam"][()])


def test_a_part_is_written_under_its_writers_temporary_name(tmp_path, monkeypatch):
    """A realisation's part goes to this process's temporary file (io.atomic_file) and takes its
    name only when whole: a failed write leaves nothing, a finished one only NNNNN.npz."""
    import shrinkwarp.quasistatic as qs

    out = {k: np.zeros(2) for k in qs._PART_KEYS}
    out.update(stop_reason="d_max", final_strain=0.01, refactorisations=0, contact_iterations=0,
               contact_damped_steps=0, contact_round_off_stops=0, contact_faces=0, wall_time=0.1)
    seen = []
    real = np.savez

    def failing(f, **arrays):
        seen.append(f.name)
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", failing)
    with pytest.raises(OSError, match="disk full"):
        qs._save_part(tmp_path, 7, "tag", out)
    from shrinkwarp.io import temporary_path

    assert seen == [str(temporary_path(tmp_path / "00007.npz"))]
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(np, "savez", real)
    qs._save_part(tmp_path, 7, "tag", out)
    assert [p.name for p in tmp_path.iterdir()] == ["00007.npz"]
    assert qs._load_part(tmp_path / "00007.npz", "tag")["stop_reason"] == "d_max"


def test_shrunk_contact_outlines_are_refused(tmp_path):
    """The quasi-static contact has rest outlines only: a request for shrunk ones (the package
    default) is an error, not a run that silently ignores it; without contact they play no part."""
    assert Params().contact_outlines == "shrunk"
    with pytest.raises(ValueError, match="rest outlines only"):
        run_quasistatic(Params(radius=5.0, samples=1), tmp_path / "q.h5", progress=False)
    run_quasistatic(Params(radius=5.0, samples=1, contact_modulus=0.0, d_max=0.05), tmp_path / "q0.h5",
                    progress=False)
    assert (tmp_path / "q0.h5").is_file()
