"""Contact between two cells whose beam broke (MODEL.md section 3, "Contact"), per floating-point type.

The overlap of two convex polygons is found without building the clipped polygon: by Green's
theorem its area and first moment are line integrals over its boundary, and that boundary is
made of the pieces of each outline that lie inside the other polygon. For a convex polygon each
such piece is one parametric interval of an edge (Cyrus-Beck clipping), so no scratch arrays are
needed and the cost is n_i * n_j edge tests. The points where an edge of cell i enters or leaves
cell j are the crossings of the two outlines; when there are exactly two, the contact normal is
perpendicular to the chord through them.

With the outlines of the shrunk material most broken beams whose cells may touch do not (8-31 % of
the candidates of ``beam_pass`` overlap in R = 30 layers at d = 0.2-0.4, 1-10 % before it gave
shrunk outlines their withdrawal; with rest outlines 50-72 %): ``apart`` is
the cheap separating-axis test that ``contact_force`` starts with, on its own, so that a kernel can
sort out the pairs that need the edge clipping before any thread does it (a warp runs as long as
its slowest thread).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


def make_contact_funcs(scalar):
    """Return ``contact_force`` and ``apart`` for the floating-point type ``scalar``."""
    vec2 = wp.types.vector(2, scalar)
    mat22 = wp.types.matrix((2, 2), scalar)
    # Relative tolerance (per unit edge length and lattice spacing) below which a point counts as
    # lying on an edge's line. Former neighbours share an edge: at rest an outline segment runs
    # along the other polygon's boundary, and rounding alone must not decide whether it is in.
    on_line = 1e-5 if scalar == wp.float32 else 1e-12

    @wp.func
    def rotation(phi: scalar):
        c = wp.cos(phi)
        s = wp.sin(phi)
        return mat22(c, -s, s, c)

    @wp.func
    def clip_edge(
        p: vec2,
        q: vec2,
        vertex_local: wp.array(dtype=vec2),
        start: int,
        count: int,
        centre: vec2,
        rot: mat22,
    ):
        """Parameter interval [t0, t1] of segment p->q inside the convex CCW polygon; t0 >= t1 if none.

        A segment that lies along one of the polygon's edges counts as outside.
        """
        t0 = scalar(0.0)
        t1 = scalar(1.0)
        a = centre + rot * vertex_local[start + count - 1]
        for k in range(count):
            b = centre + rot * vertex_local[start + k]
            e = b - a
            fp = e[0] * (p[1] - a[1]) - e[1] * (p[0] - a[0])
            fq = e[0] * (q[1] - a[1]) - e[1] * (q[0] - a[0])
            tol = scalar(on_line) * wp.length(e)
            if (fp < scalar(0.0) and fq < scalar(0.0)) or (wp.abs(fp) <= tol and wp.abs(fq) <= tol):
                # outside, or running along this edge: a boundary segment shared by both outlines
                # is left out of both, so for coincident faces (former neighbours at rest) the two
                # contributions cancel. Faces within the tolerance but not coincident (a parallel
                # push by less than on_line lattice spacings: 1e-5 in float32) lose one side of
                # their sliver: the force comes out about half, at a size of 1e-5 D_b.
                t1 = scalar(-1.0)
            elif fp < scalar(0.0):
                t0 = wp.max(t0, fp / (fp - fq))
            elif fq < scalar(0.0):
                t1 = wp.min(t1, fp / (fp - fq))
            a = b
        return t0, t1

    @wp.func
    def outline_in_other(
        vertex_local: wp.array(dtype=vec2),
        start_a: int,
        count_a: int,
        centre_a: vec2,
        rot_a: mat22,
        start_b: int,
        count_b: int,
        centre_b: vec2,
        rot_b: mat22,
    ):
        """Green's-theorem integrals over the part of outline a inside polygon b.

        Returns (2 * area contribution, 6 * first-moment contribution, number of outline
        crossings, first crossing, second crossing).
        """
        area2 = scalar(0.0)
        moment6 = vec2(scalar(0.0), scalar(0.0))
        crossings = int(0)
        c0 = vec2(scalar(0.0), scalar(0.0))
        c1 = vec2(scalar(0.0), scalar(0.0))
        p = centre_a + rot_a * vertex_local[start_a + count_a - 1]
        for k in range(count_a):
            q = centre_a + rot_a * vertex_local[start_a + k]
            t0, t1 = clip_edge(p, q, vertex_local, start_b, count_b, centre_b, rot_b)
            if t0 < t1:
                s0 = p + t0 * (q - p)
                s1 = p + t1 * (q - p)
                w = s0[0] * s1[1] - s0[1] * s1[0]
                area2 += w
                moment6 += w * (s0 + s1)
                if t0 > scalar(0.0):
                    if crossings == 0:
                        c0 = s0
                    elif crossings == 1:
                        c1 = s0
                    crossings += 1
                if t1 < scalar(1.0):
                    if crossings == 0:
                        c0 = s1
                    elif crossings == 1:
                        c1 = s1
                    crossings += 1
            p = q
        return area2, moment6, crossings, c0, c1

    @wp.func
    def extent(
        vertex_local: wp.array(dtype=vec2), start: int, count: int, centre: vec2, rot: mat22, axis: vec2
    ):
        """Smallest and largest projection of a polygon's vertices on ``axis``."""
        lo = wp.dot(centre + rot * vertex_local[start], axis)
        hi = lo
        for k in range(1, count):
            p = wp.dot(centre + rot * vertex_local[start + k], axis)
            lo = wp.min(lo, p)
            hi = wp.max(hi, p)
        return lo, hi

    @wp.func
    def separated(
        vertex_local: wp.array(dtype=vec2),
        start_i: int,
        count_i: int,
        x_i: vec2,
        turn_i: mat22,
        rot_i: mat22,
        start_j: int,
        count_j: int,
        x_j: vec2,
        rot_j: mat22,
        edge_normal: vec2,
        margin: scalar,
    ):
        """Separating-axis test along the normal of the former shared edge, turned with cell i:
        former neighbours that a crack has pulled apart are separated along it (by more than
        ``margin``)."""
        axis = turn_i * edge_normal
        lo_i, hi_i = extent(vertex_local, start_i, count_i, x_i, rot_i, axis)
        lo_j, hi_j = extent(vertex_local, start_j, count_j, x_j, rot_j, axis)
        return hi_i <= lo_j - margin

    @wp.func
    def apart(
        vertex_local: wp.array(dtype=vec2),
        start_i: int,
        count_i: int,
        x_i: vec2,
        phi_i: scalar,
        start_j: int,
        count_j: int,
        x_j: vec2,
        phi_j: scalar,
        edge_normal: vec2,
        size: scalar,
    ):
        """True if ``contact_force`` with these arguments returns zero by its first test, with a
        margin: the same arithmetic, but a pair separated by less than ``on_line`` lattice
        spacings counts as not apart. Compiled in another kernel, the same expressions may round
        differently (fused multiply-adds); the margin leaves every such pair to ``contact_force``
        itself, so that a screened step equals an unscreened one bit for bit."""
        turn_i = rotation(phi_i)
        return separated(vertex_local, start_i, count_i, x_i, turn_i, size * turn_i,
                         start_j, count_j, x_j, size * rotation(phi_j), edge_normal, scalar(on_line))

    @wp.func
    def contact_force(
        vertex_local: wp.array(dtype=vec2),
        start_i: int,
        count_i: int,
        x_i: vec2,
        phi_i: scalar,
        start_j: int,
        count_j: int,
        x_j: vec2,
        phi_j: scalar,
        l0: scalar,
        modulus: scalar,
        edge_normal: vec2,
        size: scalar,
    ):
        """Repulsion E_c A_ov / l0 between cells i and j (force on j, torques on i and j).

        ``x_i``, ``x_j`` are the current centroids in any common frame (the caller uses cell i's rest
        centroid as origin, so that float32 keeps the overlap accurate); ``edge_normal`` is the unit
        normal of the cells' shared edge at rest, pointing from i to j. ``size`` scales both
        outlines about their centroids (1: the rest polygons; 1 - shrinkage: the polygons of the
        shrunk material). The force acts at the centroid of the overlap along the chord normal (or
        the centroid line when the outlines do not cross in exactly two points), oriented from i
        towards j.
        """
        turn_i = rotation(phi_i)
        rot_i = size * turn_i  # maps a rest vertex (relative to its centroid) to the current outline
        rot_j = size * rotation(phi_j)
        zero2 = vec2(scalar(0.0), scalar(0.0))
        # Cheap rejection first (``apart``): most broken beams end here, without the n_i * n_j
        # edge clipping.
        if separated(vertex_local, start_i, count_i, x_i, turn_i, rot_i, start_j, count_j, x_j, rot_j, edge_normal,
                     scalar(0.0)):
            return zero2, scalar(0.0), scalar(0.0)
        a2_i, m6_i, crossings, c0, c1 = outline_in_other(
            vertex_local, start_i, count_i, x_i, rot_i, start_j, count_j, x_j, rot_j
        )
        a2_j, m6_j, unused, d0, d1 = outline_in_other(
            vertex_local, start_j, count_j, x_j, rot_j, start_i, count_i, x_i, rot_i
        )
        area2 = a2_i + a2_j
        if area2 <= scalar(0.0):
            return zero2, scalar(0.0), scalar(0.0)
        centroid = (m6_i + m6_j) / (scalar(3.0) * area2)
        axis = x_j - x_i
        normal = axis / wp.length(axis)
        chord = c1 - c0
        chord_length = wp.length(chord)
        if crossings == 2 and chord_length > scalar(0.0):
            normal = vec2(-chord[1], chord[0]) / chord_length
            if wp.dot(normal, axis) < scalar(0.0):
                normal = -normal
        force_j = (modulus * scalar(0.5) * area2 / l0) * normal
        arm_i = centroid - x_i
        arm_j = centroid - x_j
        torque_i = -(arm_i[0] * force_j[1] - arm_i[1] * force_j[0])
        torque_j = arm_j[0] * force_j[1] - arm_j[1] * force_j[0]
        return force_j, torque_i, torque_j

    return contact_force, apart
