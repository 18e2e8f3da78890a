"""The contact candidate list of ``beam_pass``: its opening test never drops a touching pair, and
its NSLOTS segments list exactly the broken beams that the test does not clear.

The reference for the contacts is ``contact_forces`` run over a list of every broken beam (no
opening test at all); the reference for the list is a NumPy evaluation of the test.
"""

import numpy as np
import pytest
import warp as wp

from helpers import make_solver, set_state
from shrinkwarp.kernels.step import COUNTER_STRIDE, NSLOTS, contact_list_capacity


def _all_broken(solver):
    """Every beam broken: each pair of former neighbours interacts by contact alone."""
    nb = solver.model.num_beams
    solver.state.beam_break_step.assign(np.zeros(nb, dtype=np.int32))


def _random_state(solver, seed, u_scale, phi_scale, rigid_turn=0.0):
    """Random displacements and rotations; with ``rigid_turn`` on top of a rigid rotation of the
    whole lattice by that angle about the origin (every pair then nearly touches along a turned
    edge, where the old test, blind to the common turn, lists every beam)."""
    m = solver.model
    rng = np.random.default_rng(seed)
    centroid = np.concatenate([lat.cell_centroid for lat in m.lattices])
    c, s = np.cos(rigid_turn), np.sin(rigid_turn)
    turned = centroid @ np.array([[c, s], [-s, c]])  # R(turn) applied to each row
    u = turned - centroid + rng.normal(scale=u_scale, size=centroid.shape)
    phi = rigid_turn + rng.normal(scale=phi_scale, size=len(centroid))
    set_state(solver, u, phi)


STATES = {
    "random": dict(seed=3, u_scale=3e-2, phi_scale=3e-2),
    "large_turns": dict(seed=4, u_scale=5e-2, phi_scale=1e-1),
    "rigid_turn": dict(seed=5, u_scale=2e-3, phi_scale=2e-3, rigid_turn=0.15),
    "large_rigid_turn": dict(seed=6, u_scale=1e-2, phi_scale=1e-2, rigid_turn=0.3),
}


def _broken_list(solver, reverse=False):
    """A candidate list (counters, entries) of every broken beam, in the layout of ``beam_pass``;
    with ``reverse`` each segment in the opposite order."""
    broken = np.flatnonzero(solver.state.beam_break_step.numpy() >= 0)
    cap = contact_list_capacity(solver.model.num_beams)
    beams = np.zeros(NSLOTS * cap, dtype=np.int32)
    count = np.zeros(NSLOTS * COUNTER_STRIDE, dtype=np.int32)
    for slot in range(NSLOTS):
        own = broken[broken % NSLOTS == slot]
        if reverse:
            own = own[::-1]
        assert len(own) <= cap
        beams[slot * cap : slot * cap + len(own)] = own
        count[slot * COUNTER_STRIDE] = len(own)
    return count, beams


def _full_list(solver, threads, reverse=False):
    """``contact_forces`` over a list of every broken beam, at the positions of ``pos_pred[0]``."""
    m = solver.model
    count, beams = _broken_list(solver, reverse)
    result = wp.zeros_like(solver.contact_result)
    wp.launch(
        solver.kernels.contact_forces,
        dim=threads,
        inputs=solver.contact_forces_inputs(
            wp.array(count, dtype=wp.int32, device=m.device), wp.array(beams, dtype=wp.int32, device=m.device),
            solver.pos_pred[0], threads, result,
        ),
        device=m.device,
    )
    return result.numpy()


def _opening_tests(solver, slack=0.0):
    """NumPy (float64) evaluation of the opening tests at ``pos_pred[0]``: (old, new) masks of the
    beams they clear. old: the crack opening du . n against |phi_i| r_i + |phi_j| r_j; new: the
    gap in the turned frame of i or of j, plus ``slack`` (per beam: the withdrawal of shrunk
    outlines), against |phi_j - phi_i| r_j (resp. r_i)."""
    m = solver.model
    cells = m.beam_cells.numpy()
    r0 = m.beam_rest_vector.numpy().astype(np.float64)
    n = m.beam_edge_normal.numpy().astype(np.float64)
    radius = m.cell_radius.numpy().astype(np.float64)
    pos = solver.pos_pred[0].numpy().astype(np.float64)
    i, j = cells[:, 0], cells[:, 1]
    du = pos[j, :2] - pos[i, :2]
    phi_i, phi_j = pos[i, 2], pos[j, 2]

    def gap(phi):
        cm1 = -2.0 * np.sin(0.5 * phi) ** 2
        s = np.sin(phi)
        rn_n = np.stack([cm1 * n[:, 0] - s * n[:, 1], s * n[:, 0] + cm1 * n[:, 1]], axis=1)
        return (r0 * rn_n).sum(axis=1) + (du * (n + rn_n)).sum(axis=1)

    old = (du * n).sum(axis=1) > np.abs(phi_i) * radius[i] + np.abs(phi_j) * radius[j]
    turn = np.abs(phi_j - phi_i)
    new = (gap(phi_i) + slack > turn * radius[j]) | (gap(phi_j) + slack > turn * radius[i])
    return old, new


def _step_contacts(device, precision, state):
    # rest outlines: _full_list runs after the step, whose counters moved the outlines' shrinkage
    # on. The shrunk outlines lie inside the rest ones (a convex polygon scaled about its centroid
    # by 1 - eps_s < 1), so a pair that the test clears for rest outlines cannot touch with them.
    solver = make_solver(6.0, device=device, precision=precision, contact_outlines="rest")
    _all_broken(solver)
    _random_state(solver, **STATES[state])
    solver.step()  # the step's lists: beam_pass -> contact_screen -> contact_forces at the predicted state pos_pred[0]
    return solver, solver.contact_result.numpy()


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("state", list(STATES))
def test_listed_contacts_equal_contacts_of_every_broken_beam(device, precision, state):
    """No pair that touches is dropped: the step's contacts equal those of a list without any test."""
    solver, listed = _step_contacts(device, precision, state)
    full = _full_list(solver, solver._contact_threads)
    touching = np.any(full != 0, axis=1)
    old, new = _opening_tests(solver)
    assert touching.sum() > 50  # many pairs overlap ...
    assert (new & ~old).sum() > 15  # ... and the turns are large enough for the new test to matter
    assert not (new & touching).any()  # (the float64 NumPy test clears no touching pair either)
    np.testing.assert_array_equal(listed, full)


@pytest.mark.parametrize("state", list(STATES))
def test_list_holds_the_beams_the_test_does_not_clear(device, state):
    solver, _ = _step_contacts(device, "float64", state)
    m = solver.model
    old, new = _opening_tests(solver)
    assert new.sum() > old.sum() and not (old & ~new).any()  # sharper, and never weaker here
    counters = solver.contact_count.numpy()
    assert counters.shape == (NSLOTS * COUNTER_STRIDE,)
    assert not np.delete(counters, np.arange(NSLOTS) * COUNTER_STRIDE).any()  # padding untouched
    count = counters[::COUNTER_STRIDE]
    beams = solver.contact_beams.numpy()
    cap = contact_list_capacity(m.num_beams)
    assert beams.shape == (NSLOTS * cap,)
    candidates = np.flatnonzero(~new)  # every beam is broken
    assert count.sum() == len(candidates)
    for slot in range(NSLOTS):
        listed = beams[slot * cap : slot * cap + count[slot]]
        np.testing.assert_array_equal(np.sort(listed), candidates[candidates % NSLOTS == slot])


@pytest.mark.parametrize("threads", [1, 7, NSLOTS, 100, 2 * NSLOTS, 3 * NSLOTS, 1000])
def test_contact_forces_covers_every_segment_with_any_thread_count(threads):
    """The slot and lane mapping of ``contact_forces`` (a GPU's thread count is a multiple of
    NSLOTS, the CPU's is one): every entry of every segment is evaluated, in any order."""
    solver, _ = _step_contacts("cpu", "float64", "random")
    reference = _full_list(solver, 1)
    assert np.any(reference != 0, axis=1).sum() > 50
    np.testing.assert_array_equal(_full_list(solver, threads, reverse=True), reference)


@pytest.mark.parametrize("radius", [1.0, 2.0])
def test_small_lattices(device, radius):
    """Fewer beams than NSLOTS (segments of one entry, most of them empty)."""
    solver = make_solver(radius, device=device, precision="float64", contact_outlines="rest")  # as above
    m = solver.model
    assert 0 < m.num_beams < 2 * NSLOTS
    assert solver.contact_beams.shape[0] == NSLOTS * contact_list_capacity(m.num_beams)
    _all_broken(solver)
    _random_state(solver, **STATES["random"])
    solver.step()
    np.testing.assert_array_equal(solver.contact_result.numpy(), _full_list(solver, 1))
    assert solver.contact_count.numpy().sum() == (~_opening_tests(solver)[1]).sum()  # padding stays 0


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("state", ["random", "large_turns"])
def test_shrunk_outlines_clear_more_and_drop_no_touching_pair(device, precision, state):
    """Shrunk outlines (the default) have drawn back from the former edge by (1 - size) r0 . n:
    ``beam_pass`` clears the pairs whose gap plus that withdrawal beats the turn's bound, many more
    than the rest-outline test, and none that ``contact_forces`` finds touching at that size."""
    solver = make_solver(6.0, device=device, precision=precision)
    assert solver.model.params.contact_outlines == "shrunk"
    _all_broken(solver)
    _random_state(solver, **STATES[state])
    m = solver.model
    rate_dt = float(m.sample_rate_dt.numpy()[0])
    load = int(0.03 / rate_dt)  # a shrinkage of 3 %, where d = 0.4 lies at the default rate
    solver.state.sample_load_step.assign(np.full(m.num_samples, load, dtype=np.int32))
    solver._beam_pass(0)  # the lists and contacts of the state as it is: beam_pass, screen, forces
    listed = solver.contact_result.numpy()
    full = _full_list(solver, solver._contact_threads)  # every broken beam, the same outline size
    touching = np.any(full != 0, axis=1)
    np.testing.assert_array_equal(listed, full)
    r0 = m.beam_rest_vector.numpy().astype(np.float64)
    n = m.beam_edge_normal.numpy().astype(np.float64)
    slack = np.maximum(rate_dt * load * (r0 * n).sum(axis=1) - 1e-5, 0.0)
    _, rest = _opening_tests(solver)
    _, shrunk = _opening_tests(solver, slack)
    assert touching.sum() > 10 and not (shrunk & touching).any()
    assert (shrunk & ~rest).sum() > 0.1 * (~rest).sum() and not (rest & ~shrunk).any()  # (36 of 240 at large turns)
    counters = solver.contact_count.numpy()[::COUNTER_STRIDE]
    if precision == "float64":  # (float32 may round a tie the other way)
        cap = contact_list_capacity(m.num_beams)
        beams = solver.contact_beams.numpy()
        listed_beams = np.concatenate([beams[k * cap : k * cap + c] for k, c in enumerate(counters)])
        np.testing.assert_array_equal(np.sort(listed_beams), np.flatnonzero(~shrunk))
    else:
        assert abs(int(counters.sum()) - int((~shrunk).sum())) <= 2


def _matching(cells):
    """Beams no two of which share a cell (greedy), so that each pair can be placed on its own."""
    used, chosen = set(), []
    for b, (i, j) in enumerate(cells):
        if i not in used and j not in used:
            used.update((int(i), int(j)))
            chosen.append(b)
    return np.array(chosen)


@pytest.mark.parametrize("hold", [0, 5])
def test_outline_slack_is_the_faces_withdrawal(device, hold):
    """Pin the slack by physics, not by a copy of its formula: cell j of each beam of a matching is
    moved towards i along the former edge normal by t (no turns). The shrunk faces are then
    eps_cf r0.n - t apart (eps_cf: the outlines' shrinkage where contact_forces evaluates them,
    the next load step, or this one while the shrinkage is held). beam_pass must clear the pair for
    t just below eps r0.n - 1e-5 (eps at this load step) and list it, with a contact, once the faces
    overlap by 1e-4; rest outlines get no slack. Beams whose |r0| exceeds r0.n by more than 0.4 %
    (here by up to 11 %) would then be cleared touching under a withdrawal of eps |r0| (an easy
    slip), or of anything else 1e-4 larger than eps r0.n."""
    solver = make_solver(10.0, device=device, precision="float32", delta=1.0, hold_steps=hold)
    m = solver.model
    _all_broken(solver)
    cells = m.beam_cells.numpy()
    n = m.beam_edge_normal.numpy().astype(np.float64)
    r0 = m.beam_rest_vector.numpy().astype(np.float64)
    r0n = (r0 * n).sum(axis=1)
    chosen = _matching(cells)
    assert (np.linalg.norm(r0[chosen], axis=1) / r0n[chosen]).max() > 1.05
    rate_dt = float(m.sample_rate_dt.numpy()[0])
    load = int(0.03 / rate_dt)
    eps_cf = rate_dt * (load if hold else load + 1)
    cap = contact_list_capacity(m.num_beams)

    def place(t):  # the beams of the matching closed by t, with the outlines of ``solver``
        u = np.zeros((m.num_cells, 2))
        u[cells[chosen, 1]] -= t[chosen, None] * n[chosen]
        set_state(solver, u, np.zeros(m.num_cells), load_step=load)
        solver.state.sample_last_break.assign(np.zeros(m.num_samples, dtype=np.int32))  # held if hold > 0
        solver._beam_pass(0)
        counts = solver.contact_count.numpy()[::COUNTER_STRIDE]
        beams = solver.contact_beams.numpy()
        listed = np.concatenate([beams[k * cap : k * cap + c] for k, c in enumerate(counts)])
        return np.isin(chosen, listed), np.any(solver.contact_result.numpy()[chosen] != 0, axis=1)

    threshold = rate_dt * load * r0n - 1e-5
    listed, _ = place(threshold - 1e-6)
    assert not listed.any()  # apart by the slack
    listed, touching = place(threshold + 2e-6)
    assert listed.all()  # no longer provably apart
    listed, touching = place(eps_cf * r0n + 1e-4)
    assert listed.all() and touching.all()  # the faces overlap: listed, with a contact
    rest = make_solver(10.0, device=device, precision="float32", delta=1.0, hold_steps=hold, contact_outlines="rest")
    _all_broken(rest)
    solver = rest
    listed, _ = place(threshold - 1e-6)
    assert listed.all()  # rest outlines: the slack is zero at any load step


def _screen(solver, threads, reverse=False):
    """``contact_screen`` over a list of every broken beam at ``pos_pred[0]``: (the beams it keeps,
    the beams it gave a zero contact)."""
    m = solver.model
    cap = contact_list_capacity(m.num_beams)
    count, beams = _broken_list(solver, reverse)
    solver.contact_count.assign(count)
    solver.contact_beams.assign(beams)
    solver.touch_count.zero_()
    solver.contact_result.fill_(1.0)  # every entry the screen clears is set to zero
    wp.launch(solver.kernels.contact_screen, dim=threads,
              inputs=solver.contact_screen_inputs(solver.pos_pred[0], threads),
              device=m.device)
    touch = solver.touch_count.numpy()
    assert not np.delete(touch, np.arange(NSLOTS) * COUNTER_STRIDE).any()  # padding untouched
    listed = solver.touch_beams.numpy()
    kept = []
    for slot in range(NSLOTS):
        own = listed[slot * cap : slot * cap + touch[slot * COUNTER_STRIDE]]
        assert np.all(own % NSLOTS == slot)
        kept.append(own)
    kept = np.sort(np.concatenate(kept))
    zero = np.flatnonzero(np.all(solver.contact_result.numpy() == 0, axis=1))
    return kept, zero


def _apart_reference(solver):
    """NumPy (float64) separating-axis test of every beam at ``pos_pred[0]`` with rest outlines:
    the projections of both polygons on the former edge normal turned with cell i, and the margin
    hi_i - lo_j (apart: margin <= 0)."""
    m = solver.model
    cells = m.beam_cells.numpy()
    start = m.cell_vertex_start.numpy()
    local = m.vertex_local.numpy().astype(np.float64)
    n = m.beam_edge_normal.numpy().astype(np.float64)
    r0 = m.beam_rest_vector.numpy().astype(np.float64)
    pos = solver.pos_pred[0].numpy().astype(np.float64)
    margin = np.empty(len(cells))

    def turned(phi, v):
        c, s = np.cos(phi), np.sin(phi)
        return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)

    for b, (i, j) in enumerate(cells):
        axis = turned(pos[i, 2], n[b])
        x_i, x_j = pos[i, :2], r0[b] + pos[j, :2]  # any common frame: cell i's rest centroid at 0
        poly_i = x_i + turned(pos[i, 2], local[start[i] : start[i + 1]])
        poly_j = x_j + turned(pos[j, 2], local[start[j] : start[j + 1]])
        margin[b] = (poly_i @ axis).max() - (poly_j @ axis).min()
    return margin


@pytest.mark.parametrize("state", list(STATES))
def test_screen_keeps_the_pairs_not_proven_apart(device, state):
    """``contact_screen`` zeroes exactly the broken beams that the separating-axis test proves
    apart (float64 against NumPy, ties aside) and lists the others; no touching pair is dropped."""
    solver, _ = _step_contacts(device, "float64", state)
    margin = _apart_reference(solver)
    kept, zero = _screen(solver, solver._contact_threads)
    assert len(kept) + len(zero) == solver.model.num_beams and not np.intersect1d(kept, zero).size
    clear = np.abs(margin) > 1e-9
    np.testing.assert_array_equal(np.isin(np.arange(len(margin)), kept)[clear], (margin > 0)[clear])
    assert (margin <= 0).sum() > 0.2 * len(margin) and (margin > 0).sum() > 50  # both outcomes are common
    touching = np.flatnonzero(np.any(_full_list(solver, solver._contact_threads) != 0, axis=1))
    assert np.isin(touching, kept).all()


@pytest.mark.parametrize("threads", [1, 7, NSLOTS, 100, 3 * NSLOTS, 1000])
def test_contact_screen_covers_every_segment_with_any_thread_count(threads):
    solver, _ = _step_contacts("cpu", "float64", "random")
    kept, zero = _screen(solver, 1)
    assert len(kept) > 50 and len(zero) > 50
    kept_t, zero_t = _screen(solver, threads, reverse=True)
    np.testing.assert_array_equal(kept_t, kept)
    np.testing.assert_array_equal(zero_t, zero)


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_screened_run_equals_unscreened(device, precision):
    """A cracked layer stepped with and without ``contact_screen`` ends in the same bits."""
    solver = make_solver(8.0, samples=2, device=device, precision=precision, rate=2e-3, d_max=0.9, eps_max=0.5)
    while solver.counters()["broken"].sum() < 0.3 * solver.model.num_beams:
        solver.simulate(100)
    start = {k: v.copy() for k, v in solver.state_arrays().items()}  # (CPU arrays: views otherwise)
    plain = make_solver(8.0, samples=2, device=device, precision=precision, rate=2e-3, d_max=0.9, eps_max=0.5,
                        screen_contacts=False)
    plain.load_state(start)
    touching = cleared = 0
    for _ in range(30):  # in chunks, to see that contacts act and the screen clears candidates
        solver.simulate(10)
        plain.simulate(10)
        touching = max(touching, int(np.any(solver.contact_result.numpy() != 0, axis=1).sum()))
        cleared = max(cleared, int(solver.contact_count.numpy().sum() - solver.touch_count.numpy().sum()))
    assert touching >= 5 and cleared > 20  # (18 and 43 on the CPU; 211 before beam_pass gave shrunk outlines their slack)
    a, b = solver.state_arrays(), plain.state_arrays()
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["gear_u"], start["gear_u"])
