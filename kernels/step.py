"""The kernels of one time step (MODEL.md sections 2-5), built once per floating-point type.

Many realisations (samples) share one set of flat arrays: cell and beam indices are global, and
``cell_sample`` maps a cell to its sample's scalars (time step, substrate stiffness, counters,
active flag). The Gear state in ``gear_u`` / ``gear_phi`` is the corrected state c_S of step S.

One step S -> S + 1 is a pass over the beams, the contacts of broken beams, a pass over the samples
and a pass over the cells:

    reset_count -> beam_pass -> contact_screen -> contact_forces -> sample_pass -> step_cells
    -> advance_samples

``beam_pass`` applies the breaking rule to the corrected state c_S of every intact beam (MODEL.md
4) and lists the broken beams whose cells may touch at the predicted state p_{S+1}, in a candidate
list of NSLOTS segments with one counter each (``reset_count`` empties it and the next list);
``contact_screen`` clears the candidates that a separating-axis test proves apart and lists the
rest, whose contacts ``contact_forces`` computes; ``sample_pass`` takes snapshots of c_S, stops the
samples whose c_S reached d_max or eps_max and chooses the next loading step (hold protocol).
``step_cells`` does, for its cell c, everything else: it walks c's incident beams (a per-cell CSR
of beam "ends", each holding the beam's rest vector and width and a link to the neighbour), evaluates the beam loads at p_{S+1}, adds substrate
and damping, applies the Gear corrector and computes the next predicted position. The predicted
positions of every cell are double buffered: a pass reads the buffer written by the previous one
and writes the other, so it never reads what it writes; the corrected state that ``beam_pass``
checks is the Gear values themselves, which ``step_cells`` reads only for its own cell.

Both ends of an intact beam evaluate its elastic load, in the beam's own orientation (i -> j) and
from the same bits, so they add exactly opposite forces; each end adds its result to its own cell
in the fixed order of the cell's CSR row. No float atomics: the only atomics count integers, and a
GPU run repeats bit for bit.
"""

import operator
from typing import Any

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

# A displacement (lattice spacings) or rotation (radians) per step above this marks divergence:
# quasi-static loading moves cells by about s dt R (1e-5 at R = 120) and elastic waves by about
# dt times the strain (1e-4) per step, so 0.1 is far above anything physical.
STEP_LIMIT = 0.1
# No bound on a cell's rotation itself: a cell with an intact beam breaks it long before 1 rad
# (theta_th), and one with none has no rotational substrate spring (MODEL.md), so nothing holds its
# orientation; a loose cell turning slowly past 1 rad stopped a realisation as diverged (R = 60).

# beam_break_mode values
BREAK_STRETCH = 1
BREAK_BEND = 2

# The contact candidate list is counted by NSLOTS counters rather than one: beam b goes to slot
# b % NSLOTS, and slot s owns the segment [s cap, (s + 1) cap) of the list, cap = ceil(N_B / NSLOTS)
# (``contact_list_capacity``), which holds every beam of that slot. One counter took every
# candidate's atomic add of a step (a million and more on a large ensemble) and serialised them.
NSLOTS = 64
# Slot s's counter is element s * COUNTER_STRIDE of the counter array: one 128-byte line each, so
# that atomics on different slots do not queue on a shared cache line.
COUNTER_STRIDE = 32
# Lattice spacings taken off the withdrawal of shrunk outlines in beam_pass's opening test: the
# float32 tolerance of ``apart`` (kernels/contact.py), so that rounding never clears a pair that
# ``contact_forces`` would find touching. It is absolute, and contact_forces rounds at the size of
# the cells' displacements (it works in a frame that moves with neither cell): about 1e-6 lattice
# spacings at |u| ~ 8-16, 4e-6 at 32-64. The edge of a layer moves by about R eps (R = 120 at the
# weak rows' eps_max 0.1: 12, a factor of 10 below the margin). A review placed pairs at the
# threshold under common shifts up to 75 and found no cleared pair touching.
OUTLINE_SLACK_MARGIN = 1e-5


def contact_list_capacity(num_beams: int) -> int:
    """Entries of one slot's segment of the candidate list: the most beams with b % NSLOTS == s."""
    return max(-(-num_beams // NSLOTS), 1)


@wp.func
def predict_value(r0: Any, r1: Any, r2: Any, r3: Any, r4: Any, r5: Any):
    """Row 0 of the Gear predictor (Taylor expansion of the scaled derivatives)."""
    return r0 + r1 + r2 + r3 + r4 + r5


@wp.func
def link_of(other: int, end: int, broken: int):
    """The per-end link: ``2 other + end`` (end 0: the cell is the beam's i, 1: its j), bitwise
    complemented (negative) once the beam is broken."""
    link = 2 * other + end
    if broken != 0:
        link = -link - 1
    return link


class StepKernels:
    """The kernels of one precision; attributes are Warp kernels (see ``make_step_kernels``)."""

    def __init__(self, **kernels):
        self.__dict__.update(kernels)


def _kernel_with_cap(max_registers):
    """``wp.kernel``, or with a register cap a kernel in a module of its own, so that building it
    leaves the shared module (and its compiled binaries) as it was."""
    if max_registers is None:
        return wp.kernel
    return wp.kernel(cuda_max_registers=max_registers, module="unique")


def make_step_kernels(scalar, step_cells_max_registers=None, contact_forces_max_registers=None):
    """Build the step kernels for ``scalar`` (wp.float32 or wp.float64).

    ``step_cells_max_registers`` and ``contact_forces_max_registers`` cap the registers per thread
    of those kernels on CUDA (Warp's ``cuda_max_registers``; ignored on the CPU): tuning
    experiments of issue 5, where both kernels' occupancy is limited by their registers. None
    leaves the choice to the compiler (the default).
    """
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)
    vec4 = wp.types.vector(4, scalar)
    beam_geometry, elastic_load, breaking_terms = make_beam_funcs(scalar)
    contact_force, apart = make_contact_funcs(scalar)

    @wp.func
    def next_load(hold_steps: int, step: int, load_step: int, last_break: int):
        """Loading step of the forces that take state ``step`` to ``step + 1``: one more than the
        state's own, unless the shrinkage is held because a beam broke in one of the last
        ``hold_steps`` states (then the ``hold_steps`` states after a break keep its shrinkage)."""
        if hold_steps > 0 and last_break >= 0 and step - last_break < hold_steps:
            return load_step
        return load_step + 1

    @wp.func
    def beam_outlines(
        b: int,
        beam_cells: wp.array2d(dtype=int),
        beam_rest_vector: wp.array(dtype=vec2),
        beam_edge_midpoint: wp.array(dtype=vec2),
        cell_vertex_start: wp.array(dtype=int),
        pos: wp.array(dtype=vec3),
    ):
        """The outlines of beam b's cells i and j at positions ``pos``: for each its first vertex
        and vertex count, and its centroid and rotation in a frame centred on the midpoint of the
        former shared edge: the overlap is a thin sliver along it, so the Green's-theorem terms
        stay small and float32 rounding of the crossing points (large along nearly parallel faces)
        multiplies no lever arm."""
        i = beam_cells[b, 0]
        j = beam_cells[b, 1]
        pi = pos[i]
        pj = pos[j]
        midpoint = beam_edge_midpoint[b]
        x_i = vec2(pi[0], pi[1]) - midpoint
        x_j = beam_rest_vector[b] + vec2(pj[0], pj[1]) - midpoint
        start_i = cell_vertex_start[i]
        start_j = cell_vertex_start[j]
        return (start_i, cell_vertex_start[i + 1] - start_i, x_i, pi[2],
                start_j, cell_vertex_start[j + 1] - start_j, x_j, pj[2])

    @wp.func
    def beam_contact(
        b: int,
        beam_cells: wp.array2d(dtype=int),
        beam_rest_vector: wp.array(dtype=vec2),
        beam_edge_normal: wp.array(dtype=vec2),
        beam_edge_midpoint: wp.array(dtype=vec2),
        cell_vertex_start: wp.array(dtype=int),
        vertex_local: wp.array(dtype=vec2),
        pos: wp.array(dtype=vec3),
        contact_modulus: scalar,
        size: scalar,
    ):
        """Contact of broken beam b at positions ``pos``: repulsion E_c A_ov / l0 (MODEL.md 3),
        the outlines scaled by ``size`` about their centroids (in the frame of ``beam_outlines``)."""
        start_i, count_i, x_i, phi_i, start_j, count_j, x_j, phi_j = beam_outlines(
            b, beam_cells, beam_rest_vector, beam_edge_midpoint, cell_vertex_start, pos)
        f, ti, tj = contact_force(
            vertex_local, start_i, count_i, x_i, phi_i, start_j, count_j, x_j, phi_j,
            wp.length(beam_rest_vector[b]), contact_modulus, beam_edge_normal[b], size,
        )
        return vec4(f[0], f[1], ti, tj)

    @wp.func
    def beam_apart(
        b: int,
        beam_cells: wp.array2d(dtype=int),
        beam_rest_vector: wp.array(dtype=vec2),
        beam_edge_normal: wp.array(dtype=vec2),
        beam_edge_midpoint: wp.array(dtype=vec2),
        cell_vertex_start: wp.array(dtype=int),
        vertex_local: wp.array(dtype=vec2),
        pos: wp.array(dtype=vec3),
        size: scalar,
    ):
        """True if ``beam_contact`` of beam b is zero by its first, separating-axis test (with the
        margin of ``apart``)."""
        start_i, count_i, x_i, phi_i, start_j, count_j, x_j, phi_j = beam_outlines(
            b, beam_cells, beam_rest_vector, beam_edge_midpoint, cell_vertex_start, pos)
        return apart(vertex_local, start_i, count_i, x_i, phi_i, start_j, count_j, x_j, phi_j,
                     beam_edge_normal[b], size)

    @wp.func
    def outline_size(
        b: int,
        beam_cells: wp.array2d(dtype=int),
        cell_sample: wp.array(dtype=int),
        sample_rate_dt: wp.array(dtype=scalar),
        sample_step: wp.array(dtype=int),
        sample_load_step: wp.array(dtype=int),
        sample_last_break: wp.array(dtype=int),
        hold_steps: int,
        outline_shrinkage: scalar,
    ):
        """Scale of the contact outlines of beam b's cells at the predicted state: 1 -
        ``outline_shrinkage`` * eps_s, with eps_s the shrinkage of the forces at that state (the
        loading step ``sample_pass`` will set, found here the same way)."""
        size = scalar(1.0)
        if outline_shrinkage != scalar(0.0):
            k = cell_sample[beam_cells[b, 0]]
            load = next_load(hold_steps, sample_step[k], sample_load_step[k], sample_last_break[k])
            size = scalar(1.0) - outline_shrinkage * sample_rate_dt[k] * scalar(load)
        return size

    @wp.func
    def slot_lanes(t: int, threads: int):
        """Thread t of ``threads`` covering the NSLOTS segments of a list: its first slot, the
        stride between its slots, its lane in its group and the group's size (see
        ``contact_forces``)."""
        per_slot = wp.max(threads // NSLOTS, 1)
        return t // per_slot, threads // per_slot, t % per_slot, per_slot

    @wp.func
    def beam_constants(width: scalar, l0: scalar):
        """D_b = E S0 h / l0 and 2 E I / l0 with I = h S0^3 / 12 (E = h = 1, MODEL.md units)."""
        return width / l0, width * width * width / (scalar(6.0) * l0)

    @wp.func
    def oriented(own: vec3, other: vec3, end: int):
        """(u_j - u_i, phi_i, phi_j) of a beam seen from one of its ends; the same bits from both."""
        if end == 1:
            return vec2(own[0] - other[0], own[1] - other[1]), other[2], own[2]
        return vec2(other[0] - own[0], other[1] - own[1]), own[2], other[2]

    @wp.func
    def cell_beam_load(
        c: int,
        strain: scalar,
        cell_beam_start: wp.array(dtype=int),
        cell_beam_entry: wp.array(dtype=int),
        end_geometry: wp.array(dtype=vec3),
        end_link: wp.array(dtype=int),
        pos_pred: wp.array(dtype=vec3),
        contact_result: wp.array(dtype=vec4),
        write_beams: int,
        beam_load: wp.array(dtype=vec4),
    ):
        """Sum of the beam loads on cell c at the predicted state, in the order of its CSR row.

        Intact beams act elastically at shrinkage ``strain`` (MODEL.md 3), broken ones by the
        contact that ``contact_forces`` left in ``contact_result``. With ``write_beams`` the i end
        stores the beam's (force on j, torque on i, torque on j) in ``beam_load``.
        """
        force = vec2(scalar(0.0), scalar(0.0))
        torque = scalar(0.0)
        own = pos_pred[c]
        for e in range(cell_beam_start[c], cell_beam_start[c + 1]):
            link = end_link[e]
            load = vec4(scalar(0.0), scalar(0.0), scalar(0.0), scalar(0.0))
            if link < 0:
                link = -link - 1
                load = contact_result[cell_beam_entry[e] >> 1]
            else:
                geo = end_geometry[e]
                r0 = vec2(geo[0], geo[1])
                l0 = wp.length(r0)
                stiffness, bending = beam_constants(geo[2], l0)
                du, phi_i, phi_j = oriented(own, pos_pred[link >> 1], link & 1)
                f, ti, tj = elastic_load(r0, l0, stiffness, bending, du, phi_i, phi_j, strain)
                load = vec4(f[0], f[1], ti, tj)
            if (link & 1) == 1:
                force += vec2(load[0], load[1])
                torque += load[3]
            else:
                force -= vec2(load[0], load[1])
                torque += load[2]
                if write_beams != 0:
                    beam_load[cell_beam_entry[e] >> 1] = load
        return force, torque

    @wp.func
    def substrate_and_damping(
        force: vec2,
        torque: scalar,
        u: vec2,
        r1_u: vec2,
        r1_phi: scalar,
        substrate: scalar,
        damping: scalar,
        mass: scalar,
        inertia: scalar,
        dt: scalar,
    ):
        """Add the substrate spring F = -D_s u and damping f = -gamma m v, tau = -gamma J omega
        (v = r_1 / dt) to a cell's beam loads (MODEL.md 3)."""
        return (force + (-substrate * u - (damping * mass / dt) * r1_u),
                torque + (-(damping * inertia / dt) * r1_phi))

    @wp.func
    def unlink(c: int, b: int, cell_beam_start: wp.array(dtype=int), cell_beam_entry: wp.array(dtype=int),
               end_link: wp.array(dtype=int)):
        """Mark beam b broken in cell c's row of ends (a short search; once per beam and end)."""
        for e in range(cell_beam_start[c], cell_beam_start[c + 1]):
            if cell_beam_entry[e] >> 1 == b:
                end_link[e] = -end_link[e] - 1

    @wp.kernel
    def prime_cells(
        cell_beam_start: wp.array(dtype=int),
        cell_beam_entry: wp.array(dtype=int),
        beam_cells: wp.array2d(dtype=int),
        beam_break_step: wp.array(dtype=int),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        predict: int,
        pos_pred: wp.array(dtype=vec3),
        end_link: wp.array(dtype=int),
    ):
        """Derive the solver's scratch from the State: predicted positions and per-end links.

        With ``predict`` 0 the state itself stands for the predicted one (diagnostics).
        """
        c = wp.tid()
        u = gear_u[0, c]
        phi = gear_phi[0, c]
        if predict != 0:
            u = predict_value(gear_u[0, c], gear_u[1, c], gear_u[2, c], gear_u[3, c], gear_u[4, c], gear_u[5, c])
            phi = predict_value(gear_phi[0, c], gear_phi[1, c], gear_phi[2, c], gear_phi[3, c], gear_phi[4, c], gear_phi[5, c])
        pos_pred[c] = vec3(u[0], u[1], phi)
        for e in range(cell_beam_start[c], cell_beam_start[c + 1]):
            entry = cell_beam_entry[e]
            b = entry >> 1
            end = entry & 1
            end_link[e] = link_of(beam_cells[b, 1 - end], end, wp.where(beam_break_step[b] >= 0, 1, 0))

    @wp.kernel
    def prime_samples(
        hold_steps: int,
        sample_step: wp.array(dtype=int),
        sample_load_step: wp.array(dtype=int),
        sample_last_break: wp.array(dtype=int),
        sample_next_load: wp.array(dtype=int),
    ):
        """The loading step of the next step's forces: one more, unless the shrinkage is held."""
        k = wp.tid()
        sample_next_load[k] = next_load(hold_steps, sample_step[k], sample_load_step[k], sample_last_break[k])

    @wp.kernel
    def reset_count(count: wp.array(dtype=int), touch_count: wp.array(dtype=int)):
        """Empty the candidate list and the list of pairs that may touch: zero their NSLOTS
        counters each (launched with one thread per slot)."""
        t = wp.tid() * COUNTER_STRIDE
        count[t] = 0
        touch_count[t] = 0

    @wp.func
    def rotation_gap(r0: vec2, du: vec2, n: vec2, phi: scalar):
        """(r0 + du) . R(phi) n - r0 . n, from r0 . (R n - n) + du . R n: the two large terms do not
        cancel in rounding, and cos(phi) - 1 is -2 sin^2(phi / 2)."""
        h = wp.sin(scalar(0.5) * phi)
        cm1 = scalar(-2.0) * h * h
        s = wp.sin(phi)
        rn_n = vec2(cm1 * n[0] - s * n[1], s * n[0] + cm1 * n[1])  # R(phi) n - n
        return wp.dot(r0, rn_n) + wp.dot(du, n + rn_n)

    @wp.kernel
    def beam_pass(
        beam_cells: wp.array2d(dtype=int),
        beam_rest_vector: wp.array(dtype=vec2),
        beam_edge_normal: wp.array(dtype=vec2),
        cell_sample: wp.array(dtype=int),
        cell_radius: wp.array(dtype=scalar),
        cell_beam_start: wp.array(dtype=int),
        cell_beam_entry: wp.array(dtype=int),
        sample_active: wp.array(dtype=int),
        sample_rate_dt: wp.array(dtype=scalar),
        sample_step: wp.array(dtype=int),
        sample_load_step: wp.array(dtype=int),
        eps_th: scalar,
        theta_th: scalar,
        compression_breaks: int,
        breaking: int,
        outline_shrinkage: scalar,
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        pos_pred: wp.array(dtype=vec3),
        end_link: wp.array(dtype=int),
        beam_break_step: wp.array(dtype=int),
        beam_break_value: wp.array(dtype=scalar),
        beam_break_strain: wp.array(dtype=scalar),
        beam_break_mode: wp.array(dtype=wp.int8),
        sample_broken: wp.array(dtype=int),
        sample_last_break: wp.array(dtype=int),
        contact_result: wp.array(dtype=vec4),
        contact_count: wp.array(dtype=int),
        contact_beams: wp.array(dtype=int),
    ):
        """Per beam: the breaking rule at the corrected state c_S, then, if broken, the contact test.

        An intact beam is checked at the corrected state (Gear values 0, which ``step_cells`` of
        this step will overwrite but neither reads for other cells) and the shrinkage of step S (MODEL.md
        4); if it breaks, its step, value, strain and dominant term are recorded and both of its
        ends are marked broken, so that ``step_cells`` gives it contact instead of elasticity from
        this step on. A broken beam is then tested at the predicted state: at rest the shared edge
        separates the two polygons along its normal n. Turn the resting pair rigidly with cell i
        (by phi_i about its centroid) and move it by u_i: cell i is then in place, and the edge
        still separates the pair along R(phi_i) n. Cell j differs from its place in that rigid
        pair by a translation whose component along R(phi_i) n is the gap
        (r0 + u_j - u_i) . R(phi_i) n - r0 . n, and by a turn of phi_j - phi_i about its centroid,
        which moves no vertex farther than |phi_j - phi_i| r_j (r: the cell's largest vertex
        distance from its centroid). A gap larger than that proves the polygons apart, and the
        contact is zero; the same test in the frame of j (gap at phi_j, bound |phi_j - phi_i| r_i)
        proves it as well. Shrunk contact outlines (``outline_shrinkage`` 1) are the polygons
        scaled about their centroids by size = 1 - eps_s: each has drawn back from the former edge,
        and the pair is apart once gap + (1 - size) r0 . n exceeds the turn's bound (with the
        rotation bound of the rest polygons, which is larger). eps_s is taken at this state's load
        step, no more than the predicted state's (the outlines' size there is no larger), less
        OUTLINE_SLACK_MARGIN; rest outlines (0) get no slack, the test as it was bit for bit. In
        cracked R = 30 layers (d 0.22-0.41) this clears 68-86 % of the candidates that the same test
        without the slack lists, all of them pairs the screen proves apart, and the run stays the
        same bits (scripts/contact_census.py, docs/results/contact_census_R30_a0p08_shrunk*.json). The
        broken beams that neither test clears are the candidates: beam b
        goes into slot b % NSLOTS of the candidate list (one integer counter per slot, so the
        candidates of a step do not queue on one atomic); ``contact_screen`` then runs in full
        warps of candidates, and ``contact_forces`` over the pairs it keeps.
        """
        b = wp.tid()
        i = beam_cells[b, 0]
        j = beam_cells[b, 1]
        k = cell_sample[i]
        if sample_active[k] == 0:
            return
        if beam_break_step[b] < 0:
            if breaking == 0:
                return
            r0 = beam_rest_vector[b]
            strain = sample_rate_dt[k] * scalar(sample_load_step[k])
            stretch, bend = breaking_terms(
                r0, wp.length(r0), gear_u[0, j] - gear_u[0, i], gear_phi[0, i], gear_phi[0, j], strain,
                eps_th, theta_th, compression_breaks,
            )
            value = stretch + bend
            if value < scalar(1.0):
                return
            step = sample_step[k]
            beam_break_step[b] = step
            beam_break_value[b] = value
            beam_break_strain[b] = strain
            beam_break_mode[b] = wp.int8(wp.where(stretch >= bend, BREAK_STRETCH, BREAK_BEND))
            wp.atomic_add(sample_broken, k, 1)
            wp.atomic_max(sample_last_break, k, step)
            unlink(i, b, cell_beam_start, cell_beam_entry, end_link)
            unlink(j, b, cell_beam_start, cell_beam_entry, end_link)
        pi = pos_pred[i]
        pj = pos_pred[j]
        r0 = beam_rest_vector[b]
        n = beam_edge_normal[b]
        du = vec2(pj[0] - pi[0], pj[1] - pi[1])
        turn = wp.abs(pj[2] - pi[2])
        withdrawn = outline_shrinkage * sample_rate_dt[k] * scalar(sample_load_step[k]) * wp.dot(r0, n)
        slack = wp.max(withdrawn - scalar(OUTLINE_SLACK_MARGIN), scalar(0.0))
        if (rotation_gap(r0, du, n, pi[2]) + slack > turn * cell_radius[j]
                or rotation_gap(r0, du, n, pj[2]) + slack > turn * cell_radius[i]):
            contact_result[b] = vec4(scalar(0.0), scalar(0.0), scalar(0.0), scalar(0.0))
            return
        slot = b % NSLOTS
        cap = contact_beams.shape[0] // NSLOTS
        entry = wp.atomic_add(contact_count, slot * COUNTER_STRIDE, 1)  # integer: the list order may vary, results do not
        if entry < cap:  # always true after reset_count (cap is the slot's beam count at most); a guard
            contact_beams[slot * cap + entry] = b

    @_kernel_with_cap(contact_forces_max_registers)
    def contact_forces(
        contact_count: wp.array(dtype=int),
        contact_beams: wp.array(dtype=int),
        beam_cells: wp.array2d(dtype=int),
        beam_rest_vector: wp.array(dtype=vec2),
        beam_edge_normal: wp.array(dtype=vec2),
        beam_edge_midpoint: wp.array(dtype=vec2),
        cell_vertex_start: wp.array(dtype=int),
        vertex_local: wp.array(dtype=vec2),
        pos_pred: wp.array(dtype=vec3),
        contact_modulus: scalar,
        cell_sample: wp.array(dtype=int),
        sample_rate_dt: wp.array(dtype=scalar),
        sample_step: wp.array(dtype=int),
        sample_load_step: wp.array(dtype=int),
        sample_last_break: wp.array(dtype=int),
        hold_steps: int,
        outline_shrinkage: scalar,
        threads: int,
        contact_result: wp.array(dtype=vec4),
    ):
        """Contact of the listed broken beams at the predicted state, one result per beam.

        The outlines are scaled by 1 - ``outline_shrinkage`` * eps_s about their centroids, with
        eps_s the shrinkage of the forces at that state (the loading step ``sample_pass`` will
        set, found here the same way): ``outline_shrinkage`` 1 gives the polygons of the shrunk
        material, whose faces touch when their broken beam is at its natural length l(t), 0 the
        rest polygons (``Params.contact_outlines``).

        A fixed number of threads (the launch size is frozen in a CUDA graph, the lengths of the
        list's segments are not) covers the NSLOTS segments of the candidate list: the threads
        form groups of ``threads // NSLOTS`` consecutive ones (one thread if there are fewer than
        NSLOTS), group g takes slots g, g + groups, ... (one slot each when ``threads`` is a
        multiple of NSLOTS; every slot in turn with one thread, as on the CPU), and its threads
        stride through each slot's entries, reading consecutive ones. Each result goes to its own
        beam's place in ``contact_result``, so the outcome does not depend on the order of the list.
        """
        cap = contact_beams.shape[0] // NSLOTS
        first, groups, lane, per_slot = slot_lanes(wp.tid(), threads)
        for slot in range(first, NSLOTS, groups):
            start = slot * cap
            for e in range(start + lane, start + wp.min(contact_count[slot * COUNTER_STRIDE], cap), per_slot):
                b = contact_beams[e]
                size = outline_size(b, beam_cells, cell_sample, sample_rate_dt, sample_step, sample_load_step,
                                    sample_last_break, hold_steps, outline_shrinkage)
                contact_result[b] = beam_contact(
                    b, beam_cells, beam_rest_vector, beam_edge_normal, beam_edge_midpoint,
                    cell_vertex_start, vertex_local, pos_pred, contact_modulus, size,
                )

    @wp.kernel
    def contact_screen(
        contact_count: wp.array(dtype=int),
        contact_beams: wp.array(dtype=int),
        beam_cells: wp.array2d(dtype=int),
        beam_rest_vector: wp.array(dtype=vec2),
        beam_edge_normal: wp.array(dtype=vec2),
        beam_edge_midpoint: wp.array(dtype=vec2),
        cell_vertex_start: wp.array(dtype=int),
        vertex_local: wp.array(dtype=vec2),
        pos_pred: wp.array(dtype=vec3),
        cell_sample: wp.array(dtype=int),
        sample_rate_dt: wp.array(dtype=scalar),
        sample_step: wp.array(dtype=int),
        sample_load_step: wp.array(dtype=int),
        sample_last_break: wp.array(dtype=int),
        hold_steps: int,
        outline_shrinkage: scalar,
        threads: int,
        contact_result: wp.array(dtype=vec4),
        touch_count: wp.array(dtype=int),
        touch_beams: wp.array(dtype=int),
    ):
        """The first test of ``contact_forces`` over the candidate list, on its own: a candidate
        whose polygons the separating-axis test proves apart gets a zero contact, the others go
        to the list of pairs that may touch (``touch_count`` / ``touch_beams``, the layout of the
        candidate list: beam b in slot b % NSLOTS), which ``contact_forces`` then evaluates.

        With the default shrunk outlines few candidates touch (8-31 % of them in an R = 30 layer
        between d = 0.2 and 0.4, 1-10 % before ``beam_pass`` gave shrunk outlines their withdrawal;
        50-72 % with rest outlines), and a warp that evaluates the contact
        of one of its candidates waits for its n_i * n_j edge clipping whatever the others do:
        sorting them out first lets the clipping run in warps of kept pairs, full where a slot
        keeps 32 or more (a large ensemble; a single layer keeps a few per slot). The same thread
        layout as ``contact_forces``; each result or entry depends on its beam alone, so the
        outcome does not depend on the order of either list.
        """
        cap = contact_beams.shape[0] // NSLOTS
        first, groups, lane, per_slot = slot_lanes(wp.tid(), threads)
        for slot in range(first, NSLOTS, groups):
            start = slot * cap
            for e in range(start + lane, start + wp.min(contact_count[slot * COUNTER_STRIDE], cap), per_slot):
                b = contact_beams[e]
                size = outline_size(b, beam_cells, cell_sample, sample_rate_dt, sample_step, sample_load_step,
                                    sample_last_break, hold_steps, outline_shrinkage)
                if beam_apart(b, beam_cells, beam_rest_vector, beam_edge_normal, beam_edge_midpoint,
                              cell_vertex_start, vertex_local, pos_pred, size):
                    contact_result[b] = vec4(scalar(0.0), scalar(0.0), scalar(0.0), scalar(0.0))
                else:
                    entry = wp.atomic_add(touch_count, slot * COUNTER_STRIDE, 1)  # integer, as in beam_pass
                    if entry < cap:  # always true: the slot's candidates are fewer than cap
                        touch_beams[start + entry] = b

    @_kernel_with_cap(step_cells_max_registers)
    def step_cells(
        cell_sample: wp.array(dtype=int),
        cell_mass: wp.array(dtype=scalar),
        cell_inertia: wp.array(dtype=scalar),
        cell_beam_start: wp.array(dtype=int),
        cell_beam_entry: wp.array(dtype=int),
        end_geometry: wp.array(dtype=vec3),
        sample_active: wp.array(dtype=int),
        sample_dt: wp.array(dtype=scalar),
        sample_substrate: wp.array(dtype=scalar),
        sample_rate_dt: wp.array(dtype=scalar),
        sample_u_limit: wp.array(dtype=scalar),
        sample_step: wp.array(dtype=int),
        sample_next_load: wp.array(dtype=int),
        damping: scalar,
        pos_pred_in: wp.array(dtype=vec3),
        contact_result: wp.array(dtype=vec4),
        end_link: wp.array(dtype=int),
        no_beam_load: wp.array(dtype=vec4),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        pos_pred_out: wp.array(dtype=vec3),
        sample_diverged: wp.array(dtype=int),
    ):
        """One step of cell c: loads at p_{S+1}, Gear corrector, next predictor.

        The corrector is r_k = p_k + c_k (dt^2/2 a - p_2) with the cell's total load: beams,
        substrate F = -D_s u and damping f = -gamma m v, tau = -gamma J omega at the predicted
        velocities (MODEL.md 3, 5). A displacement that is not finite or exceeds the sample's
        limit, a rotation that is not finite, or a move of more than STEP_LIMIT in one step marks the
        sample as diverged at this step.
        """
        c = wp.tid()
        k = cell_sample[c]
        if sample_active[k] == 0:
            return
        force, torque = cell_beam_load(
            c, sample_rate_dt[k] * scalar(sample_next_load[k]), cell_beam_start, cell_beam_entry, end_geometry,
            end_link, pos_pred_in, contact_result, 0, no_beam_load,
        )
        two = scalar(2.0)
        three = scalar(3.0)
        four = scalar(4.0)
        five = scalar(5.0)
        six = scalar(6.0)
        ten = scalar(10.0)
        # predicted state p = Pascal(c_S); its position is the one the neighbours saw
        own = pos_pred_in[c]
        u1 = gear_u[1, c]
        u2 = gear_u[2, c]
        u3 = gear_u[3, c]
        u4 = gear_u[4, c]
        u5 = gear_u[5, c]
        f1 = gear_phi[1, c]
        f2 = gear_phi[2, c]
        f3 = gear_phi[3, c]
        f4 = gear_phi[4, c]
        f5 = gear_phi[5, c]
        pu0 = vec2(own[0], own[1])
        pu1 = u1 + two * u2 + three * u3 + four * u4 + five * u5
        pu2 = u2 + three * u3 + six * u4 + ten * u5
        pu3 = u3 + four * u4 + ten * u5
        pu4 = u4 + five * u5
        pf0 = own[2]
        pf1 = f1 + two * f2 + three * f3 + four * f4 + five * f5
        pf2 = f2 + three * f3 + six * f4 + ten * f5
        pf3 = f3 + four * f4 + ten * f5
        pf4 = f4 + five * f5
        dt = sample_dt[k]
        mass = cell_mass[c]
        inertia = cell_inertia[c]
        force, torque = substrate_and_damping(force, torque, pu0, pu1, pf1, sample_substrate[k], damping, mass, inertia, dt)
        half_dt2 = scalar(0.5) * dt * dt
        delta_u = (half_dt2 / mass) * force - pu2
        delta_phi = (half_dt2 / inertia) * torque - pf2
        n0 = pu0 + scalar(GEAR_C0) * delta_u
        n1 = pu1 + scalar(GEAR_C1) * delta_u
        n2 = pu2 + delta_u
        n3 = pu3 + scalar(GEAR_C3) * delta_u
        n4 = pu4 + scalar(GEAR_C4) * delta_u
        n5 = u5 + scalar(GEAR_C5) * delta_u
        m0 = pf0 + scalar(GEAR_C0) * delta_phi
        m1 = pf1 + scalar(GEAR_C1) * delta_phi
        m2 = pf2 + delta_phi
        m3 = pf3 + scalar(GEAR_C3) * delta_phi
        m4 = pf4 + scalar(GEAR_C4) * delta_phi
        m5 = f5 + scalar(GEAR_C5) * delta_phi
        gear_u[0, c] = n0
        gear_u[1, c] = n1
        gear_u[2, c] = n2
        gear_u[3, c] = n3
        gear_u[4, c] = n4
        gear_u[5, c] = n5
        gear_phi[0, c] = m0
        gear_phi[1, c] = m1
        gear_phi[2, c] = m2
        gear_phi[3, c] = m3
        gear_phi[4, c] = m4
        gear_phi[5, c] = m5
        next_u = predict_value(n0, n1, n2, n3, n4, n5)
        pos_pred_out[c] = vec3(next_u[0], next_u[1], predict_value(m0, m1, m2, m3, m4, m5))
        # written as "not within" so that NaN, which fails every comparison, is caught too; a cell
        # moving more than STEP_LIMIT lattice spacings (or radians) in one step is an instability,
        # caught before its oscillations break the layer and stop it at d_max instead
        step_limit = scalar(STEP_LIMIT)
        if not (wp.length(n0) <= sample_u_limit[k] and wp.isfinite(m0)
                and wp.length(n1) <= step_limit and wp.abs(m1) <= step_limit):
            wp.atomic_max(sample_diverged, k, sample_step[k] + 1)

    @wp.kernel
    def sample_pass(
        sample_cell_offset: wp.array(dtype=int),
        sample_max_broken: wp.array(dtype=int),
        sample_max_load_step: wp.array(dtype=int),
        sample_active: wp.array(dtype=int),
        sample_step: wp.array(dtype=int),
        sample_load_step: wp.array(dtype=int),
        sample_broken: wp.array(dtype=int),
        sample_last_break: wp.array(dtype=int),
        sample_snapshot_damage: wp.array2d(dtype=int),
        sample_snapshot_step: wp.array2d(dtype=int),
        hold_steps: int,
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        sample_next_load: wp.array(dtype=int),
        snapshot_u: wp.array2d(dtype=vec2),
        snapshot_phi: wp.array2d(dtype=scalar),
    ):
        """Per sample, between ``beam_pass`` (which found the breaks of c_S) and ``step_cells``
        (which overwrites c_S): snapshots, the stop, and the loading step of the next forces.

        A snapshot whose beam count the breaks of c_S reached is copied from c_S, so that the
        saved displacements and the intact mask belong to the same state (a loop over the
        sample's cells, twice a run). A sample whose checked state reached d_max or eps_max stops
        here, with c_S as its final state. With ``hold_steps > 0`` the shrinkage is held while a
        beam broke within the last ``hold_steps`` states, so that an avalanche runs at fixed l
        (MODEL.md 5).
        """
        k = wp.tid()
        if sample_active[k] == 0:
            return
        step = sample_step[k]
        broken = sample_broken[k]
        for s in range(sample_snapshot_damage.shape[1]):
            if sample_snapshot_step[k, s] < 0 and broken >= sample_snapshot_damage[k, s]:
                sample_snapshot_step[k, s] = step
                for c in range(sample_cell_offset[k], sample_cell_offset[k + 1]):
                    snapshot_u[s, c] = gear_u[0, c]
                    snapshot_phi[s, c] = gear_phi[0, c]
        load = sample_load_step[k]
        if broken >= sample_max_broken[k] or load >= sample_max_load_step[k]:
            sample_active[k] = 0
            return
        sample_next_load[k] = next_load(hold_steps, step, load, sample_last_break[k])

    @wp.kernel
    def advance_samples(
        sample_active: wp.array(dtype=int),
        sample_step: wp.array(dtype=int),
        sample_load_step: wp.array(dtype=int),
        sample_next_load: wp.array(dtype=int),
        sample_diverged: wp.array(dtype=int),
    ):
        """Per sample, after ``step_cells``: count the step and its loading step; a sample whose
        new state diverged (flagged by ``step_cells``) stops with it."""
        k = wp.tid()
        if sample_active[k] == 0:
            return
        sample_step[k] = sample_step[k] + 1
        sample_load_step[k] = sample_next_load[k]
        if sample_diverged[k] >= 0:
            sample_active[k] = 0

    @wp.kernel
    def cell_loads(
        cell_sample: wp.array(dtype=int),
        cell_mass: wp.array(dtype=scalar),
        cell_inertia: wp.array(dtype=scalar),
        cell_beam_start: wp.array(dtype=int),
        cell_beam_entry: wp.array(dtype=int),
        end_geometry: wp.array(dtype=vec3),
        sample_dt: wp.array(dtype=scalar),
        sample_substrate: wp.array(dtype=scalar),
        sample_rate_dt: wp.array(dtype=scalar),
        sample_next_load: wp.array(dtype=int),
        damping: scalar,
        pos_pred: wp.array(dtype=vec3),
        contact_result: wp.array(dtype=vec4),
        end_link: wp.array(dtype=int),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        beam_load: wp.array(dtype=vec4),
        force: wp.array(dtype=vec2),
        torque: wp.array(dtype=scalar),
    ):
        """Diagnostics: the loads ``step_cells`` would apply if the current state were the predicted
        one, per cell (beams, substrate, damping at the velocity of ``gear_*[1]``) and per beam
        (``beam_load``, written by the i end)."""
        c = wp.tid()
        k = cell_sample[c]
        f, t = cell_beam_load(
            c, sample_rate_dt[k] * scalar(sample_next_load[k]), cell_beam_start, cell_beam_entry, end_geometry,
            end_link, pos_pred, contact_result, 1, beam_load,
        )
        p = pos_pred[c]
        f, t = substrate_and_damping(f, t, vec2(p[0], p[1]), gear_u[1, c], gear_phi[1, c], sample_substrate[k], damping,
                                     cell_mass[c], cell_inertia[c], sample_dt[k])
        force[c] = f
        torque[c] = t

    @wp.kernel
    def beam_energy(
        cell_sample: wp.array(dtype=int),
        cell_beam_start: wp.array(dtype=int),
        cell_beam_entry: wp.array(dtype=int),
        end_geometry: wp.array(dtype=vec3),
        end_link: wp.array(dtype=int),
        sample_rate_dt: wp.array(dtype=scalar),
        sample_load_step: wp.array(dtype=int),
        gear_u: wp.array2d(dtype=vec2),
        gear_phi: wp.array2d(dtype=scalar),
        energy: wp.array(dtype=scalar),
    ):
        """Elastic energy U_b of every intact beam at the corrected state (diagnostics; the i end
        writes it; broken beams keep the zero they were given)."""
        c = wp.tid()
        strain = sample_rate_dt[cell_sample[c]] * scalar(sample_load_step[cell_sample[c]])
        for e in range(cell_beam_start[c], cell_beam_start[c + 1]):
            link = end_link[e]
            if link >= 0 and (link & 1) == 0:
                geo = end_geometry[e]
                r0 = vec2(geo[0], geo[1])
                l0 = wp.length(r0)
                stiffness, bending = beam_constants(geo[2], l0)
                other = link >> 1
                du = gear_u[0, other] - gear_u[0, c]
                phi_i = gear_phi[0, c]
                phi_j = gear_phi[0, other]
                r, length, extension, theta_i, theta_j = beam_geometry(r0, l0, du, phi_i, phi_j)
                stretch = extension + l0 * strain
                energy[cell_beam_entry[e] >> 1] = scalar(0.5) * stiffness * stretch * stretch + bending * (
                    theta_i * theta_i + theta_i * theta_j + theta_j * theta_j
                )

    return StepKernels(
        prime_cells=prime_cells,
        prime_samples=prime_samples,
        reset_count=reset_count,
        beam_pass=beam_pass,
        sample_pass=sample_pass,
        contact_screen=contact_screen,
        contact_forces=contact_forces,
        step_cells=step_cells,
        advance_samples=advance_samples,
        cell_loads=cell_loads,
        beam_energy=beam_energy,
    )


STEP_KERNELS = {wp.float32: make_step_kernels(wp.float32), wp.float64: make_step_kernels(wp.float64)}
_TUNED_KERNELS = {}
MAX_REGISTERS_RANGE = (16, 255)  # accepted register caps (CUDA allows 255 at most)


def check_register_cap(name, cap):
    """``cap`` as an int in MAX_REGISTERS_RANGE, or None; ValueError/TypeError naming ``name`` otherwise."""
    if cap is None:
        return None
    low, high = MAX_REGISTERS_RANGE
    value = operator.index(cap)  # an int, not a float passed by mistake
    if isinstance(cap, bool) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {cap!r}")
    return value


def step_kernels(scalar, step_cells_max_registers=None, contact_forces_max_registers=None):
    """The step kernels of ``scalar``; with register caps, a variant built once per pair of caps."""
    key = (scalar, check_register_cap("step_cells_max_registers", step_cells_max_registers),
           check_register_cap("contact_forces_max_registers", contact_forces_max_registers))
    if key[1:] == (None, None):
        return STEP_KERNELS[scalar]
    if key not in _TUNED_KERNELS:
        _TUNED_KERNELS[key] = make_step_kernels(*key)
    return _TUNED_KERNELS[key]
