"""Beam mechanics (MODEL.md sections 3 and 4) as Warp functions, built per floating-point type.

All geometry is in the displacement formulation: a beam knows its rest vector ``r0 = c_j - c_i``
and the displacements ``u_i, u_j`` of its end cells, so that the small quantities (stretch,
chord rotation) are computed from small numbers and stay accurate in float32.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


def make_beam_funcs(scalar):
    """Return the beam functions for the floating-point type ``scalar`` (wp.float32 or wp.float64)."""
    vec2 = wp.types.vector(2, scalar)

    @wp.func
    def beam_geometry(r0: vec2, l0: scalar, du: vec2, phi_i: scalar, phi_j: scalar):
        """Current chord r, its length L, the stretch L - l0 and the end bending angles.

        ``L - l0`` is formed as ``(2 r0.du + du.du) / (L + l0)`` rather than as a difference of two
        numbers close to l0, which would lose the strain to float32 rounding.
        """
        r = r0 + du
        length = wp.length(r)
        extension = (scalar(2.0) * wp.dot(r0, du) + wp.dot(du, du)) / (length + l0)
        # psi = atan2(cross(r0, r), dot(r0, r)); cross(r0, r0) = 0, so only du enters the sine.
        psi = wp.atan2(r0[0] * du[1] - r0[1] * du[0], l0 * l0 + wp.dot(r0, du))
        return r, length, extension, phi_i - psi, phi_j - psi

    @wp.func
    def elastic_load(
        r0: vec2,
        l0: scalar,
        stiffness: scalar,
        bending: scalar,
        du: vec2,
        phi_i: scalar,
        phi_j: scalar,
        strain: scalar,
    ):
        """Force on cell j and the torques on cells i and j of one intact beam (MODEL.md 3).

        U_b = 1/2 D_b (L - l)^2 + (2EI/l0) (Th_i^2 + Th_i Th_j + Th_j^2), l = l0 (1 - strain);
        ``bending`` is 2EI/l0. The force on cell i is minus the returned force.
        """
        r, length, extension, theta_i, theta_j = beam_geometry(r0, l0, du, phi_i, phi_j)
        f_n = stiffness * (extension + l0 * strain)
        m_i = bending * (scalar(2.0) * theta_i + theta_j)
        m_j = bending * (theta_i + scalar(2.0) * theta_j)
        n = r / length
        t = vec2(-n[1], n[0])
        force_j = -f_n * n + ((m_i + m_j) / length) * t
        return force_j, -m_i, -m_j

    @wp.func
    def breaking_terms(
        r0: vec2,
        l0: scalar,
        du: vec2,
        phi_i: scalar,
        phi_j: scalar,
        strain: scalar,
        eps_th: scalar,
        theta_th: scalar,
        compression_breaks: int,
    ):
        """Stretch and bending terms of the breaking rule (MODEL.md 4).

        Returns ``((eps+/eps_th)^2, max(|Th_i|, |Th_j|)/Theta_th)`` with eps = (L - l)/l; the
        beam breaks when their sum reaches 1. Compressive strain counts only when
        ``compression_breaks`` is nonzero.
        """
        r, length, extension, theta_i, theta_j = beam_geometry(r0, l0, du, phi_i, phi_j)
        rest = l0 * (scalar(1.0) - strain)
        eps = (extension + l0 * strain) / rest
        if compression_breaks == 0:
            eps = wp.max(eps, scalar(0.0))
        stretch = eps / eps_th
        bend = wp.max(wp.abs(theta_i), wp.abs(theta_j)) / theta_th
        return stretch * stretch, bend

    return beam_geometry, elastic_load, breaking_terms
