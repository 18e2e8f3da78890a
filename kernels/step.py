"""The kernels of one time step (MODEL.md sections 2-5), built once per floating-point type.

Many realisations (samples) share one set of flat arrays: beam endpoint indices are global, and
``cell_sample`` / ``beam_sample`` map an element to its sample's scalars (time step, substrate
stiffness, step counters, active flag). A step is

    predict -> reset_count -> beam_forces -> contact_forces -> correct -> check_breaking
    -> advance_samples -> capture_snapshots

Forces are deterministic: ``beam_forces`` and ``contact_forces`` write one result per beam, and
``correct`` gathers the results of a cell's beams in the fixed order of its CSR row (no float
atomics; the only atomics count integers).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

from .beam import make_beam_funcs
from .contact import make_contact_funcs

# Scaled-derivative Gear corrector for second-order equations with velocity-dependent forces
# (Allen & Tildesley, 6 values; c0 = 3/16 rather than 3/20 because the force depends on velocity).
GEAR_C0 = 3.0 / 16.0
GEAR_C1 = 251.0 / 360.0
GEAR_C3 = 11.0 / 18.0
GEAR_C4 = 1.0 / 6.0
GEAR_C5 = 1.0 / 60.0

# beam_break_mode values
BREAK_STRETCH = 1
BREAK_BEND = 2


class StepKernels:
    """The kernels of one precision; attributes are Warp kernels (see ``make_step_kernels``)."""

    def __init__(self, **kernels):
        self.__dict__.update(kernels)


def make_step_kernels(scalar):
    """Build the step kernels for ``scalar`` (wp.float32 or wp.float64)."""
    vec2 = wp.types.vector(2, scalar)
    beam_geometry, elastic_load, breaking_terms = make_beam_funcs(scalar)
    contact_force = make_contact_funcs(scalar)

    @wp.func
    def sample_strain(rate_dt: scalar, load_step: int):
        return rate_dt * scalar(load_step)

    @wp.kernel
    def predict(
        cell_sample: wp.array(dtype=int),
        sample_active: wp.array(dtype=int),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
    ):
        """Gear predictor: Taylor expansion of the 6 scaled derivatives (Pascal triangle), MODEL.md 5."""
        i = wp.tid()
        if sample_active[cell_sample[i]] == 0:
            return
        u0 = gear_u[0, i]
        u1 = gear_u[1, i]
        u2 = gear_u[2, i]
        u3 = gear_u[3, i]
        u4 = gear_u[4, i]
        u5 = gear_u[5, i]
        two = scalar(2.0)
        three = scalar(3.0)
        gear_u[0, i] = u0 + u1 + u2 + u3 + u4 + u5
        gear_u[1, i] = u1 + two * u2 + three * u3 + scalar(4.0) * u4 + scalar(5.0) * u5
        gear_u[2, i] = u2 + three * u3 + scalar(6.0) * u4 + scalar(10.0) * u5
        gear_u[3, i] = u3 + scalar(4.0) * u4 + scalar(10.0) * u5
        gear_u[4, i] = u4 + scalar(5.0) * u5
        p0 = gear_phi[0, i]
        p1 = gear_phi[1, i]
        p2 = gear_phi[2, i]
        p3 = gear_phi[3, i]
        p4 = gear_phi[4, i]
        p5 = gear_phi[5, i]
        gear_phi[0, i] = p0 + p1 + p2 + p3 + p4 + p5
        gear_phi[1, i] = p1 + two * p2 + three * p3 + scalar(4.0) * p4 + scalar(5.0) * p5
        gear_phi[2, i] = p2 + three * p3 + scalar(6.0) * p4 + scalar(10.0) * p5
        gear_phi[3, i] = p3 + scalar(4.0) * p4 + scalar(10.0) * p5
        gear_phi[4, i] = p4 + scalar(5.0) * p5

    @wp.kernel
    def beam_forces(
        beam_cells: wp.array2d(dtype=int),
        beam_sample: wp.array(dtype=int),
        beam_rest_vector: wp.array(dtype=vec2),
        beam_rest_length: wp.array(dtype=scalar),
        beam_stiffness: wp.array(dtype=scalar),
        beam_bending: wp.array(dtype=scalar),
        beam_break_step: wp.array(dtype=int),
        beam_edge_normal: wp.array(dtype=vec2),
        cell_radius: wp.array(dtype=scalar),
        sample_active: wp.array(dtype=int),
        sample_rate_dt: wp.array(dtype=scalar),
        sample_load_step: wp.array(dtype=int),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        beam_force: wp.array(dtype=vec2),
        beam_torque: wp.array(dtype=vec2),
        contact_count: wp.array(dtype=int),
        contact_beams: wp.array(dtype=int),
    ):
        """Per beam: elastic force and torques if intact (MODEL.md 3); broken beams that may touch
        are listed for ``contact_forces``.

        Evaluated at the predicted state and at l(t + dt). ``beam_force[b]`` is the force on
        cell j (cell i gets minus it); ``beam_torque[b]`` holds the torques on (i, j).
        """
        b = wp.tid()
        zero = scalar(0.0)
        k = beam_sample[b]
        if sample_active[k] == 0:
            return
        i = beam_cells[b, 0]
        j = beam_cells[b, 1]
        du = gear_u[0, j] - gear_u[0, i]
        if beam_break_step[b] < 0:
            strain = sample_strain(sample_rate_dt[k], sample_load_step[k] + 1)
            f, ti, tj = elastic_load(
                beam_rest_vector[b],
                beam_rest_length[b],
                beam_stiffness[b],
                beam_bending[b],
                du,
                gear_phi[0, i],
                gear_phi[0, j],
                strain,
            )
            beam_force[b] = f
            beam_torque[b] = vec2(ti, tj)
            return
        beam_force[b] = vec2(zero, zero)
        beam_torque[b] = vec2(zero, zero)
        # At rest the shared edge separates the two polygons along its normal n. Translations move
        # each polygon's extent along n by u.n, a rotation by phi moves no vertex farther than
        # |phi| r: so once the crack has opened by more than that, they cannot overlap. This O(1)
        # test ends most broken beams; the others go to a compact list, so that the expensive
        # polygon clipping runs in full warps of candidates instead of stalling warps of beams.
        opening = wp.dot(du, beam_edge_normal[b])
        if opening > wp.abs(gear_phi[0, i]) * cell_radius[i] + wp.abs(gear_phi[0, j]) * cell_radius[j]:
            return
        slot = wp.atomic_add(contact_count, 0, 1)  # integer: the list order may vary, results do not
        if slot < contact_beams.shape[0]:  # always true after reset_count; a guard, not a limit
            contact_beams[slot] = b

    @wp.kernel
    def contact_forces(
        contact_count: wp.array(dtype=int),
        contact_beams: wp.array(dtype=int),
        beam_cells: wp.array2d(dtype=int),
        beam_rest_vector: wp.array(dtype=vec2),
        beam_rest_length: wp.array(dtype=scalar),
        beam_edge_normal: wp.array(dtype=vec2),
        beam_edge_midpoint: wp.array(dtype=vec2),
        cell_vertex_start: wp.array(dtype=int),
        vertex_local: wp.array(dtype=vec2),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        contact_modulus: scalar,
        beam_force: wp.array(dtype=vec2),
        beam_torque: wp.array(dtype=vec2),
    ):
        """Contact of the listed broken beams: repulsion E_c A_ov / l0 (MODEL.md 3, "Contact").

        Launched over all beams; threads past ``contact_count`` return at once. Each result goes
        to its own beam's slot, so the outcome does not depend on the order of the list.
        """
        t = wp.tid()
        if t >= wp.min(contact_count[0], contact_beams.shape[0]):
            return
        b = contact_beams[t]
        i = beam_cells[b, 0]
        j = beam_cells[b, 1]
        # A frame centred on the midpoint of the former shared edge: the overlap is a thin sliver
        # along it, so the Green's-theorem terms cross(s0, s1) stay small and float32 rounding of
        # the crossing points (large along nearly parallel faces) multiplies no lever arm.
        midpoint = beam_edge_midpoint[b]
        x_i = gear_u[0, i] - midpoint
        x_j = beam_rest_vector[b] + gear_u[0, j] - midpoint
        start_i = cell_vertex_start[i]
        start_j = cell_vertex_start[j]
        f, ti, tj = contact_force(
            vertex_local,
            start_i,
            cell_vertex_start[i + 1] - start_i,
            x_i,
            gear_phi[0, i],
            start_j,
            cell_vertex_start[j + 1] - start_j,
            x_j,
            gear_phi[0, j],
            beam_rest_length[b],
            contact_modulus,
            beam_edge_normal[b],
        )
        beam_force[b] = f
        beam_torque[b] = vec2(ti, tj)

    @wp.kernel
    def reset_count(count: wp.array(dtype=int)):
        count[0] = 0

    @wp.func
    def cell_load(
        i: int,
        k: int,
        cell_mass: wp.array(dtype=scalar),
        cell_inertia: wp.array(dtype=scalar),
        cell_beam_start: wp.array(dtype=int),
        cell_beam_entry: wp.array(dtype=int),
        sample_dt: wp.array(dtype=scalar),
        sample_substrate: wp.array(dtype=scalar),
        beam_force: wp.array(dtype=vec2),
        beam_torque: wp.array(dtype=vec2),
        damping: scalar,
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
    ):
        """Total force and torque on cell i of sample k at the predicted state (MODEL.md 3).

        Beams (``cell_beam_entry`` holds ``2 b + end`` for each beam b of the cell, end 0: the
        cell is the beam's i, 1: its j) are summed in the fixed order of the cell's CSR row, so
        the result is deterministic; then substrate F = -D_s u and damping f = -gamma m v,
        tau = -gamma J omega with the predicted velocities.
        """
        dt = sample_dt[k]
        force = -sample_substrate[k] * gear_u[0, i] - (damping * cell_mass[i] / dt) * gear_u[1, i]
        torque = -(damping * cell_inertia[i] / dt) * gear_phi[1, i]
        for e in range(cell_beam_start[i], cell_beam_start[i + 1]):
            entry = cell_beam_entry[e]
            b = entry >> 1
            if (entry & 1) == 1:
                force += beam_force[b]
                torque += beam_torque[b][1]
            else:
                force -= beam_force[b]
                torque += beam_torque[b][0]
        return force, torque

    @wp.kernel
    def cell_loads(
        cell_sample: wp.array(dtype=int),
        cell_mass: wp.array(dtype=scalar),
        cell_inertia: wp.array(dtype=scalar),
        cell_beam_start: wp.array(dtype=int),
        cell_beam_entry: wp.array(dtype=int),
        sample_dt: wp.array(dtype=scalar),
        sample_substrate: wp.array(dtype=scalar),
        beam_force: wp.array(dtype=vec2),
        beam_torque: wp.array(dtype=vec2),
        damping: scalar,
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        force: wp.array(dtype=vec2),
        torque: wp.array(dtype=scalar),
    ):
        """Diagnostics: the force and torque that ``correct`` would apply to every cell."""
        i = wp.tid()
        f, t = cell_load(
            i, cell_sample[i], cell_mass, cell_inertia, cell_beam_start, cell_beam_entry, sample_dt,
            sample_substrate, beam_force, beam_torque, damping, gear_u, gear_phi,
        )
        force[i] = f
        torque[i] = t

    @wp.kernel
    def correct(
        cell_sample: wp.array(dtype=int),
        cell_mass: wp.array(dtype=scalar),
        cell_inertia: wp.array(dtype=scalar),
        cell_beam_start: wp.array(dtype=int),
        cell_beam_entry: wp.array(dtype=int),
        sample_active: wp.array(dtype=int),
        sample_dt: wp.array(dtype=scalar),
        sample_substrate: wp.array(dtype=scalar),
        beam_force: wp.array(dtype=vec2),
        beam_torque: wp.array(dtype=vec2),
        damping: scalar,
        sample_u_limit: wp.array(dtype=scalar),
        sample_step: wp.array(dtype=int),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        sample_diverged: wp.array(dtype=int),
    ):
        """Gear corrector r_k += c_k (dt^2/2 a - r_2^p) with the cell's total load (MODEL.md 5).

        A displacement that is not finite or exceeds the sample's limit, or a rotation beyond
        1 rad, marks the sample as diverged at this step (``sample_diverged``), which stops it.
        """
        i = wp.tid()
        k = cell_sample[i]
        if sample_active[k] == 0:
            return
        force, torque = cell_load(
            i, k, cell_mass, cell_inertia, cell_beam_start, cell_beam_entry, sample_dt,
            sample_substrate, beam_force, beam_torque, damping, gear_u, gear_phi,
        )
        dt = sample_dt[k]
        mass = cell_mass[i]
        inertia = cell_inertia[i]
        u = gear_u[0, i]
        half_dt2 = scalar(0.5) * dt * dt
        delta_u = (half_dt2 / mass) * force - gear_u[2, i]
        delta_phi = (half_dt2 / inertia) * torque - gear_phi[2, i]
        gear_u[0, i] = u + scalar(GEAR_C0) * delta_u
        gear_u[1, i] = gear_u[1, i] + scalar(GEAR_C1) * delta_u
        gear_u[2, i] = gear_u[2, i] + delta_u
        gear_u[3, i] = gear_u[3, i] + scalar(GEAR_C3) * delta_u
        gear_u[4, i] = gear_u[4, i] + scalar(GEAR_C4) * delta_u
        gear_u[5, i] = gear_u[5, i] + scalar(GEAR_C5) * delta_u
        gear_phi[0, i] = gear_phi[0, i] + scalar(GEAR_C0) * delta_phi
        gear_phi[1, i] = gear_phi[1, i] + scalar(GEAR_C1) * delta_phi
        gear_phi[2, i] = gear_phi[2, i] + delta_phi
        gear_phi[3, i] = gear_phi[3, i] + scalar(GEAR_C3) * delta_phi
        gear_phi[4, i] = gear_phi[4, i] + scalar(GEAR_C4) * delta_phi
        gear_phi[5, i] = gear_phi[5, i] + scalar(GEAR_C5) * delta_phi
        # written as "not within" so that NaN, which fails every comparison, is caught too
        u_new = gear_u[0, i]
        phi_new = gear_phi[0, i]
        if not (wp.length(u_new) <= sample_u_limit[k] and wp.abs(phi_new) <= scalar(1.0)):
            wp.atomic_max(sample_diverged, k, sample_step[k] + 1)

    @wp.kernel
    def check_breaking(
        beam_cells: wp.array2d(dtype=int),
        beam_sample: wp.array(dtype=int),
        beam_rest_vector: wp.array(dtype=vec2),
        beam_rest_length: wp.array(dtype=scalar),
        sample_active: wp.array(dtype=int),
        sample_rate_dt: wp.array(dtype=scalar),
        sample_step: wp.array(dtype=int),
        sample_load_step: wp.array(dtype=int),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        eps_th: scalar,
        theta_th: scalar,
        compression_breaks: int,
        enabled: int,
        sample_diverged: wp.array(dtype=int),
        sample_last_break: wp.array(dtype=int),
        beam_break_step: wp.array(dtype=int),
        beam_break_value: wp.array(dtype=scalar),
        beam_break_strain: wp.array(dtype=scalar),
        beam_break_mode: wp.array(dtype=int),
        sample_broken: wp.array(dtype=int),
    ):
        """Breaking rule on the corrected state at t + dt (MODEL.md 4); records step, value, strain, mode.

        All beams over threshold in one step break together; their order inside the step is
        fixed later by (value descending, beam index), so no ordering is needed here. The
        per-sample count uses an integer atomic, which is exact.
        """
        b = wp.tid()
        k = beam_sample[b]
        if enabled == 0 or sample_active[k] == 0 or beam_break_step[b] >= 0 or sample_diverged[k] >= 0:
            return  # a diverged state (flagged by correct in this step) breaks nothing
        i = beam_cells[b, 0]
        j = beam_cells[b, 1]
        strain = sample_strain(sample_rate_dt[k], sample_load_step[k] + 1)
        stretch, bend = breaking_terms(
            beam_rest_vector[b],
            beam_rest_length[b],
            gear_u[0, j] - gear_u[0, i],
            gear_phi[0, i],
            gear_phi[0, j],
            strain,
            eps_th,
            theta_th,
            compression_breaks,
        )
        value = stretch + bend
        if value >= scalar(1.0):
            beam_break_step[b] = sample_step[k] + 1
            beam_break_value[b] = value
            beam_break_strain[b] = strain
            if stretch >= bend:
                beam_break_mode[b] = BREAK_STRETCH
            else:
                beam_break_mode[b] = BREAK_BEND
            wp.atomic_add(sample_broken, k, 1)
            wp.atomic_max(sample_last_break, k, sample_step[k] + 1)

    @wp.kernel
    def advance_samples(
        sample_max_broken: wp.array(dtype=int),
        sample_max_load_step: wp.array(dtype=int),
        sample_broken: wp.array(dtype=int),
        sample_active: wp.array(dtype=int),
        sample_step: wp.array(dtype=int),
        sample_load_step: wp.array(dtype=int),
        sample_snapshot_damage: wp.array2d(dtype=int),
        sample_snapshot_step: wp.array2d(dtype=int),
        sample_diverged: wp.array(dtype=int),
        sample_last_break: wp.array(dtype=int),
        hold_steps: int,
    ):
        """Per sample: count the step, mark snapshots whose damage was reached, stop at d_max / eps_max
        or on divergence.

        A snapshot s is due when the broken count first reaches ``sample_snapshot_damage[k, s]``
        (a beam count); the step is recorded and ``capture_snapshots`` copies the state. With
        ``hold_steps > 0`` the shrinkage is held (no loading step) while a beam broke within the
        last ``hold_steps`` steps, so that an avalanche runs at fixed l (MODEL.md 5).
        """
        k = wp.tid()
        if sample_active[k] == 0:
            return
        step = sample_step[k] + 1
        sample_step[k] = step
        last = sample_last_break[k]
        if hold_steps == 0 or last < 0 or step - last >= hold_steps:
            sample_load_step[k] = sample_load_step[k] + 1
        broken = sample_broken[k]
        for s in range(sample_snapshot_damage.shape[1]):
            if sample_snapshot_step[k, s] < 0 and broken >= sample_snapshot_damage[k, s]:
                sample_snapshot_step[k, s] = step
        if broken >= sample_max_broken[k] or sample_load_step[k] >= sample_max_load_step[k]:
            sample_active[k] = 0
        if sample_diverged[k] >= 0:
            sample_active[k] = 0

    @wp.kernel
    def capture_snapshots(
        cell_sample: wp.array(dtype=int),
        sample_step: wp.array(dtype=int),
        sample_snapshot_step: wp.array2d(dtype=int),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        snapshot_u: wp.array2d(dtype=vec2),
        snapshot_phi: wp.array2d(dtype=scalar),
    ):
        """Copy a cell's corrected state into every snapshot that became due at its sample's current step."""
        i = wp.tid()
        k = cell_sample[i]
        step = sample_step[k]
        for s in range(sample_snapshot_step.shape[1]):
            if sample_snapshot_step[k, s] == step:
                snapshot_u[s, i] = gear_u[0, i]
                snapshot_phi[s, i] = gear_phi[0, i]

    @wp.kernel
    def beam_energy(
        beam_cells: wp.array2d(dtype=int),
        beam_sample: wp.array(dtype=int),
        beam_rest_vector: wp.array(dtype=vec2),
        beam_rest_length: wp.array(dtype=scalar),
        beam_stiffness: wp.array(dtype=scalar),
        beam_bending: wp.array(dtype=scalar),
        beam_break_step: wp.array(dtype=int),
        sample_rate_dt: wp.array(dtype=scalar),
        sample_load_step: wp.array(dtype=int),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        energy: wp.array(dtype=scalar),
    ):
        """Elastic energy U_b of every intact beam at the current (corrected) state (diagnostics)."""
        b = wp.tid()
        energy[b] = scalar(0.0)
        if beam_break_step[b] >= 0:
            return
        k = beam_sample[b]
        i = beam_cells[b, 0]
        j = beam_cells[b, 1]
        l0 = beam_rest_length[b]
        strain = sample_strain(sample_rate_dt[k], sample_load_step[k])
        r, length, extension, theta_i, theta_j = beam_geometry(
            beam_rest_vector[b], l0, gear_u[0, j] - gear_u[0, i], gear_phi[0, i], gear_phi[0, j]
        )
        stretch = extension + l0 * strain
        energy[b] = scalar(0.5) * beam_stiffness[b] * stretch * stretch + beam_bending[b] * (
            theta_i * theta_i + theta_i * theta_j + theta_j * theta_j
        )

    return StepKernels(
        predict=predict,
        beam_forces=beam_forces,
        contact_forces=contact_forces,
        reset_count=reset_count,
        correct=correct,
        cell_loads=cell_loads,
        check_breaking=check_breaking,
        advance_samples=advance_samples,
        capture_snapshots=capture_snapshots,
        beam_energy=beam_energy,
    )


STEP_KERNELS = {wp.float32: make_step_kernels(wp.float32), wp.float64: make_step_kernels(wp.float64)}
