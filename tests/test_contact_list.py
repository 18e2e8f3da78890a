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


def _full_list(solver, threads, reverse=False):
    """``contact_forces`` over a list of every broken beam, at the positions of ``pos_pred[0]``."""
    m = solver.model
    broken = np.flatnonzero(solver.state.beam_break_step.numpy() >= 0)
    cap = contact_list_capacity(m.num_beams)
    beams = np.zeros(NSLOTS * cap, dtype=np.int32)
    count = np.zeros(NSLOTS * COUNTER_STRIDE, dtype=np.int32)
    for slot in range(NSLOTS):
        own = broken[broken % NSLOTS == slot]
        if reverse:
            own = own[::-1]
        assert len(own) <= cap
        beams[slot * cap : slot * cap + len(own)] = own
        count[slot * COUNTER_STRIDE] = len(own)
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


def _opening_tests(solver):
    """NumPy (float64) evaluation of the opening tests at ``pos_pred[0]``: (old, new) masks of the
    beams they clear. old: the crack opening du . n against |phi_i| r_i + |phi_j| r_j; new: the
    gap in the turned frame of i or of j against |phi_j - phi_i| r_j (resp. r_i)."""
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
    new = (gap(phi_i) > turn * radius[j]) | (gap(phi_j) > turn * radius[i])
    return old, new


def _step_contacts(device, precision, state):
    # rest outlines: _full_list runs after the step, whose counters moved the outlines' shrinkage
    # on. The shrunk outlines lie inside the rest ones (a convex polygon scaled about its centroid
    # by 1 - eps_s < 1), so a pair that the test clears for rest outlines cannot touch with them.
    solver = make_solver(6.0, device=device, precision=precision, contact_outlines="rest")
    _all_broken(solver)
    _random_state(solver, **STATES[state])
    solver.step()  # the step's list: beam_pass -> contact_forces at the predicted state pos_pred[0]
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
