"""Self-checks of the float64 reference implementation (tests/reference.py)."""

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reference as ref  # noqa: E402


def _random_beams(rng, B=20):
    ang = rng.uniform(0, 2 * np.pi, B)
    l0 = rng.uniform(0.6, 1.4, B)
    r0 = l0[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    S0 = rng.uniform(0.05, 1.0, B)
    u_i = rng.normal(scale=1e-2, size=(B, 2))
    u_j = rng.normal(scale=1e-2, size=(B, 2))
    phi_i = rng.normal(scale=1e-2, size=B)
    phi_j = rng.normal(scale=1e-2, size=B)
    return u_i, u_j, phi_i, phi_j, r0, l0, S0


def _square(x0, y0, s=1.0):
    return np.array([[x0, y0], [x0 + s, y0], [x0 + s, y0 + s], [x0, y0 + s]], dtype=float)


# ---------------------------------------------------------------- beams
@pytest.mark.parametrize("strain", [0.0, 0.02])
def test_beam_forces_are_minus_gradient(strain):
    rng = np.random.default_rng(1)
    u_i, u_j, phi_i, phi_j, r0, l0, S0 = _random_beams(rng)
    fj, ti, tj = ref.beam_forces(u_i, u_j, phi_i, phi_j, r0, l0, S0, strain)
    h = 1e-6

    def U(ui, uj, pi, pj):
        return ref.beam_energy(ui, uj, pi, pj, r0, l0, S0, strain)

    # bending must be present for the test to mean something
    assert np.all(np.abs(ti) > 1e-8) and np.all(np.abs(tj) > 1e-8)

    for k in range(2):
        e = np.zeros_like(u_i)
        e[:, k] = h
        g_i = (U(u_i + e, u_j, phi_i, phi_j) - U(u_i - e, u_j, phi_i, phi_j)) / (2 * h)
        g_j = (U(u_i, u_j + e, phi_i, phi_j) - U(u_i, u_j - e, phi_i, phi_j)) / (2 * h)
        np.testing.assert_allclose(-fj[:, k], -g_i, rtol=1e-6, atol=1e-10)  # force on i = -fj
        np.testing.assert_allclose(fj[:, k], -g_j, rtol=1e-6, atol=1e-10)
    g_pi = (U(u_i, u_j, phi_i + h, phi_j) - U(u_i, u_j, phi_i - h, phi_j)) / (2 * h)
    g_pj = (U(u_i, u_j, phi_i, phi_j + h) - U(u_i, u_j, phi_i, phi_j - h)) / (2 * h)
    np.testing.assert_allclose(ti, -g_pi, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(tj, -g_pj, rtol=1e-6, atol=1e-10)


def test_beam_momentum_conservation():
    rng = np.random.default_rng(2)
    u_i, u_j, phi_i, phi_j, r0, l0, S0 = _random_beams(rng)
    # place cell i somewhere away from the origin so the x-cross-F terms matter
    c_i = rng.uniform(-5, 5, size=(len(l0), 2))
    c_j = c_i + r0
    fj, ti, tj = ref.beam_forces(u_i, u_j, phi_i, phi_j, r0, l0, S0, 0.01)
    fi = -fj
    np.testing.assert_allclose(fi + fj, 0.0, atol=1e-15)
    x_i, x_j = c_i + u_i, c_j + u_j
    Lz = ref._cross(x_i, fi) + ref._cross(x_j, fj) + ti + tj
    scale = np.abs(ref._cross(x_j, fj)) + np.abs(ti) + np.abs(tj)
    np.testing.assert_allclose(Lz, 0.0, atol=1e-12 * max(1.0, scale.max()))


def test_beam_rest_state_and_rigid_motion():
    rng = np.random.default_rng(3)
    _, _, _, _, r0, l0, S0 = _random_beams(rng)
    B = len(l0)
    z = np.zeros((B, 2))
    zp = np.zeros(B)
    assert np.allclose(ref.beam_energy(z, z, zp, zp, r0, l0, S0, 0.0), 0.0)
    # rigid rotation of the pair about cell i by angle a: no energy
    a = 0.3
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    u_j = r0 @ R.T - r0
    E = ref.beam_energy(z, u_j, zp + a, zp + a, r0, l0, S0, 0.0)
    np.testing.assert_allclose(E, 0.0, atol=1e-24)
    # pure axial stretch
    u_j = 0.01 * r0
    E = ref.beam_energy(z, u_j, zp, zp, r0, l0, S0, 0.0)
    np.testing.assert_allclose(E, 0.5 * S0 / l0 * (0.01 * l0) ** 2, rtol=1e-10)
    # shrinkage at rest: tension F_n = D_b l0 eps_s pulls j towards i
    fj, _, _ = ref.beam_forces(z, z, zp, zp, r0, l0, S0, 0.05)
    np.testing.assert_allclose(fj, -(S0 / l0 * 0.05 * l0)[:, None] * r0 / l0[:, None], rtol=1e-12)


def test_breaking_value():
    r0 = np.array([[1.0, 0.0], [1.0, 0.0]])
    l0 = np.array([1.0, 1.0])
    z = np.zeros((2, 2))
    u_j = np.array([[0.0, 0.0], [-0.01, 0.0]])
    phi_i = np.array([0.02, 0.0])
    phi_j = np.array([-0.03, 0.0])
    val, st, bd = ref.beam_breaking_value(z, u_j, phi_i, phi_j, r0, l0, 0.01, 0.02, 0.1)
    # beam 0: L = 1, l = 0.99, eps = 0.01/0.99
    np.testing.assert_allclose(st[0], (0.01 / 0.99 / 0.02) ** 2)
    np.testing.assert_allclose(bd[0], 0.03 / 0.1)
    # beam 1: L = 0.99 = l -> eps = 0, no bending
    np.testing.assert_allclose(st[1], 0.0, atol=1e-20)
    np.testing.assert_allclose(bd[1], 0.0, atol=1e-20)
    np.testing.assert_allclose(val, st + bd)
    # compression does not count
    val, st, _ = ref.beam_breaking_value(z[:1], np.array([[-0.1, 0.0]]), phi_i[:1] * 0, phi_j[:1] * 0,
                                         r0[:1], l0[:1], 0.0, 0.02, 0.1)
    assert st[0] == 0.0 and val[0] == 0.0


# ---------------------------------------------------------------- polygons
def test_overlap_offset_squares():
    a = _square(0.0, 0.0)
    b = _square(0.5, 0.25)
    area, c, cr = ref.polygon_overlap(a, b)
    assert area == pytest.approx(0.375, abs=1e-14)
    np.testing.assert_allclose(c, [0.75, 0.625], atol=1e-14)
    assert len(cr) == 2
    got = sorted(map(tuple, np.round(cr, 12)))
    assert got == sorted([(1.0, 0.25), (0.5, 1.0)])
    # symmetric, and orientation-independent
    area2, c2, _ = ref.polygon_overlap(b, a[::-1])
    assert area2 == pytest.approx(0.375, abs=1e-14)
    np.testing.assert_allclose(c2, c, atol=1e-14)


def test_overlap_disjoint_and_contained():
    area, _, cr = ref.polygon_overlap(_square(0, 0), _square(2.0, 0.3))
    assert area == 0.0 and len(cr) == 0
    area, _, _ = ref.polygon_overlap(_square(0, 0), _square(1.5, 1.5))
    assert area == 0.0
    area, c, cr = ref.polygon_overlap(_square(0, 0, 3.0), _square(1.0, 1.0))
    assert area == pytest.approx(1.0)
    np.testing.assert_allclose(c, [1.5, 1.5])
    assert len(cr) == 0


def test_overlap_random_convex_vs_grid():
    rng = np.random.default_rng(4)
    from scipy.spatial import ConvexHull
    for _ in range(3):
        pa = rng.uniform(0, 1, (8, 2))
        pb = rng.uniform(0.3, 1.3, (8, 2))
        pa = pa[ConvexHull(pa).vertices]
        pb = pb[ConvexHull(pb).vertices]
        area, c, _ = ref.polygon_overlap(pa, pb)
        n = 600
        g = (np.arange(n) + 0.5) / n * 1.6 - 0.1
        X, Y = np.meshgrid(g, g)
        P = np.stack([X.ravel(), Y.ravel()], axis=1)

        def inside(poly, P):
            q = np.roll(poly, -1, axis=0)
            s = (q[:, 0] - poly[:, 0])[None] * (P[:, 1:2] - poly[:, 1][None]) - \
                (q[:, 1] - poly[:, 1])[None] * (P[:, 0:1] - poly[:, 0][None])
            return np.all(s >= 0, axis=1)
        m = inside(pa, P) & inside(pb, P)
        da = (1.6 / n) ** 2
        assert area == pytest.approx(m.sum() * da, abs=5e-3)
        if m.sum() > 100:
            np.testing.assert_allclose(c, P[m].mean(axis=0), atol=5e-3)


def test_polygon_helpers():
    a, c = ref.polygon_area_centroid(_square(0, 0, 2.0))
    assert a == pytest.approx(4.0)
    np.testing.assert_allclose(c, [1.0, 1.0])
    # polar inertia of a square of side s: s^4 / 6
    assert ref.polygon_polar_inertia(_square(3, -1, 2.0)) == pytest.approx(16 / 6)
    loc = _square(-0.5, -0.5)
    p = ref.cell_polygon(loc, [2.0, 1.0], np.pi / 2)
    np.testing.assert_allclose(p[0], [2.5, 0.5], atol=1e-14)


# ---------------------------------------------------------------- contact
def _check_contact(pi, pj, x_i, x_j, l0, E_c=1.0):
    F, ti, tj = ref.contact_force(pi, pj, x_i, x_j, l0, E_c)
    area, p, cr = ref.polygon_overlap(pi, pj)
    assert area > 0
    assert np.linalg.norm(F) == pytest.approx(E_c * area / l0, rel=1e-12)
    assert np.dot(F, np.asarray(x_j) - np.asarray(x_i)) > 0
    if len(cr) == 2:
        chord = cr[1] - cr[0]
        assert abs(np.dot(F, chord)) < 1e-12 * np.linalg.norm(F) * np.linalg.norm(chord)
    # equal and opposite forces (force on i = -F), zero total angular momentum about the origin
    Lz = ref._cross(x_i, -F) + ref._cross(x_j, F) + ti + tj
    assert abs(Lz) < 1e-13
    # torques are about each cell's own centroid, force applied at the overlap centroid
    assert ti == pytest.approx(float(ref._cross(p - x_i, -F)), abs=1e-15)
    assert tj == pytest.approx(float(ref._cross(p - x_j, F)), abs=1e-15)
    return F, ti, tj, area, cr


def test_contact_offset_squares():
    pi = _square(0.0, 0.0)
    pj = _square(0.5, 0.25)
    x_i, x_j = np.array([0.5, 0.5]), np.array([1.0, 0.75])
    F, ti, tj, area, cr = _check_contact(pi, pj, x_i, x_j, l0=0.9, E_c=2.0)
    nrm = np.array([0.75, 0.5]) / np.hypot(0.75, 0.5)   # normal to the chord (1,0.25)-(0.5,1)
    np.testing.assert_allclose(F, 2.0 * 0.375 / 0.9 * nrm, rtol=1e-12)
    assert abs(ti) > 1e-6 or abs(tj) > 1e-6


def test_contact_rotated_squares():
    loc = _square(-0.5, -0.5)
    x_i, x_j = np.array([0.3, -0.2]), np.array([1.15, 0.1])
    pi = ref.cell_polygon(loc, x_i, 0.1)
    pj = ref.cell_polygon(loc, x_j, -0.25)
    F, ti, tj, area, cr = _check_contact(pi, pj, x_i, x_j, l0=1.0)
    assert len(cr) == 2
    assert abs(ti) > 1e-6 and abs(tj) > 1e-6


def test_contact_fallback_and_none():
    # one square inside another: no crossings -> centroid line
    pi = _square(0.0, 0.0, 3.0)
    pj = _square(1.2, 1.0)
    x_i, x_j = np.array([1.5, 1.5]), np.array([1.7, 1.5])
    F, ti, tj, area, cr = _check_contact(pi, pj, x_i, x_j, l0=1.0)
    assert len(cr) == 0
    np.testing.assert_allclose(F / np.linalg.norm(F), [1.0, 0.0], atol=1e-14)
    F, ti, tj = ref.contact_force(_square(0, 0), _square(1.5, 0), [0.5, 0.5], [2.0, 0.5], 1.0)
    assert np.all(F == 0) and ti == 0 and tj == 0


# ---------------------------------------------------------------- force field
def _two_cells():
    loc = _square(-0.5, -0.5)
    centroid = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    area = np.ones(3)
    inertia = np.full(3, 1.0 / 6.0)
    vertex_start = np.array([0, 4, 8, 12])
    vertex_local = np.concatenate([loc, loc, loc])
    beam_cells = np.array([[0, 1], [0, 2], [1, 2]])
    beam_width = np.array([1.0, 1.0, 0.2])
    return dict(centroid=centroid, area=area, inertia=inertia, vertex_start=vertex_start,
                vertex_local=vertex_local, beam_cells=beam_cells, beam_width=beam_width)


def test_force_field_gradient_and_momentum():
    rng = np.random.default_rng(5)
    sys_ = _two_cells()
    u = rng.normal(scale=1e-2, size=(3, 2))
    phi = rng.normal(scale=1e-2, size=3)
    Ds = np.array([0.1, 0.2, 0.3])
    strain = 0.01
    intact = np.array([True, True, True])
    F, T = ref.force_field(**sys_, beam_intact=intact, u=u, phi=phi, v=np.zeros((3, 2)),
                           omega=np.zeros(3), strain=strain, substrate_stiffness=Ds, damping=0.0)
    c = sys_["centroid"]
    bc = sys_["beam_cells"]
    r0 = c[bc[:, 1]] - c[bc[:, 0]]
    l0 = np.hypot(r0[:, 0], r0[:, 1])

    def Utot(u, phi):
        Ub = ref.beam_energy(u[bc[:, 0]], u[bc[:, 1]], phi[bc[:, 0]], phi[bc[:, 1]], r0, l0,
                             sys_["beam_width"], strain).sum()
        return Ub + 0.5 * (Ds * (u ** 2).sum(axis=1)).sum()
    h = 1e-6
    for n in range(3):
        for k in range(2):
            e = np.zeros_like(u)
            e[n, k] = h
            g = (Utot(u + e, phi) - Utot(u - e, phi)) / (2 * h)
            assert F[n, k] == pytest.approx(-g, rel=1e-6, abs=1e-10)
        e = np.zeros(3)
        e[n] = h
        g = (Utot(u, phi + e) - Utot(u, phi - e)) / (2 * h)
        assert T[n] == pytest.approx(-g, rel=1e-6, abs=1e-10)

    # without substrate: zero net force and torque, one beam broken and in contact
    u2 = u.copy()
    u2[1] = [-0.1, 0.05]          # cell 1 pushed into cell 0 -> contact on broken beam 0
    intact = np.array([False, True, True])
    F, T = ref.force_field(**sys_, beam_intact=intact, u=u2, phi=phi, v=np.zeros((3, 2)),
                           omega=np.zeros(3), strain=strain, substrate_stiffness=0.0, damping=0.0)
    x = c + u2
    np.testing.assert_allclose(F.sum(axis=0), 0.0, atol=1e-14)
    assert abs((ref._cross(x, F)).sum() + T.sum()) < 1e-13
    Fc, _, _ = ref.contact_force(ref.cell_polygon(sys_["vertex_local"][0:4], x[0], phi[0]),
                                 ref.cell_polygon(sys_["vertex_local"][4:8], x[1], phi[1]),
                                 x[0], x[1], 1.0)
    assert np.linalg.norm(Fc) > 0.05


def test_force_field_substrate_and_damping():
    sys_ = _two_cells()
    u = np.array([[0.1, 0.0], [0.0, 0.0], [0.0, 0.0]])
    v = np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    omega = np.array([2.0, 0.0, 0.0])
    intact = np.zeros(3, bool)
    F, T = ref.force_field(**sys_, beam_intact=intact, u=u, phi=np.zeros(3), v=v, omega=omega,
                           strain=0.0, substrate_stiffness=0.5, damping=0.3)
    # u[0] = (0.1, 0) pushes cell 0 into cell 1: overlap of [-0.4,0.6]x[-0.5,0.5] with
    # [0.5,1.5]x[-0.5,0.5] is 0.1 (4 crossings -> centroid line), contact force -0.1 x on cell 0
    np.testing.assert_allclose(F[0], [-0.05 - 0.1, -0.3], atol=1e-12)
    np.testing.assert_allclose(F[1], [0.1, 0.0], atol=1e-12)
    assert T[0] == pytest.approx(-0.3 * 2.0 / 6.0, abs=1e-12)


# ---------------------------------------------------------------- Gear integrator
def test_gear_harmonic_oscillator():
    w = 1.0
    dt = 0.05 / w
    q = np.zeros((6,))
    # exact scaled derivatives of x = cos(w t) at t = 0
    q[0] = 1.0
    q[2] = dt ** 2 / 2 * (-w ** 2)
    q[4] = dt ** 4 / 24 * w ** 4
    period = 2 * np.pi / w
    nsteps = int(math.ceil(100 * period / dt)) + 2
    accel = lambda x, v: -w ** 2 * x  # noqa: E731
    xs = np.empty(nsteps + 1)
    vs = np.empty(nsteps + 1)
    xs[0], vs[0] = q[0], q[1] / dt
    for n in range(nsteps):
        q = ref.gear_step(q, dt, accel)
        xs[n + 1], vs[n + 1] = q[0], q[1] / dt
    t = np.arange(nsteps + 1) * dt
    # upward zero crossings of x, linear interpolation plus cubic refinement not needed at this dt:
    idx = np.nonzero((xs[:-1] < 0) & (xs[1:] >= 0))[0]
    # refine each crossing with the velocity (x ~ x_n + v_n tau)
    tc = []
    for k in idx:
        # cubic Hermite root in [t_k, t_k+1]
        from scipy.interpolate import CubicHermiteSpline
        from scipy.optimize import brentq
        s = CubicHermiteSpline(t[k:k + 2], xs[k:k + 2], vs[k:k + 2])
        tc.append(brentq(s, t[k], t[k + 1]))
    tc = np.array(tc)
    assert len(tc) >= 100
    measured = (tc[-1] - tc[0]) / (len(tc) - 1)
    assert abs(measured - period) / period < 1e-5
    amp = np.sqrt(xs ** 2 + (vs / w) ** 2)
    assert np.max(np.abs(amp - 1.0)) < 1e-5


def test_gear_predictor_exact_for_polynomials():
    # a quintic trajectory is reproduced exactly when the acceleration is exact
    dt = 0.1
    coef = np.array([0.3, -1.0, 0.5, 0.2, -0.1, 0.05])   # x(t) = sum coef_k t^k
    x = lambda t: sum(c * t ** k for k, c in enumerate(coef))  # noqa: E731

    def d(t, order):
        tot = 0.0
        for k, c in enumerate(coef):
            if k >= order:
                tot += c * math.factorial(k) / math.factorial(k - order) * t ** (k - order)
        return tot
    q = np.array([dt ** k / math.factorial(k) * d(0.0, k) for k in range(6)])
    tcur = [0.0]

    def acc(xx, vv):
        return d(tcur[0] + dt, 2)
    q = ref.gear_step(q, dt, acc)
    assert q[0] == pytest.approx(x(dt), abs=1e-14)
    assert q[1] / dt == pytest.approx(d(dt, 1), abs=1e-13)
