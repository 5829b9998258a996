"""The Lagrangian model of the SIP, eq. (1).

``B(q) qdd + C(q, qd) qd + G(q) + k H q + beta H qd = H [1, 0]^T tau``

with the whole mass ``m`` at the tip, spread over the diameter (docs/model.md):
``T = 1/2 qd^T B qd``, ``B = m (J^T J + D^2/12 a a^T)``, ``U = m g h(q)``.
"""

from __future__ import annotations

import sympy as sp

from derive import kinematics
from derive.symbols import A, D, H, beta, g, k, m, q, qd, qdd, tau

d_section = sp.Symbol("d", real=True)  # coordinate across the diameter, d in [-1/2, 1/2]


def kinetic_energy_of_tip_section() -> sp.Expr:
    """``T`` from first principles: the tip section's velocity, averaged over ``d``.

    Each point ``(x_1d, y_1d)`` of the tip section moves with ``J_d(q) qd``; the mass
    ``m`` is spread uniformly over ``d in [-1/2, 1/2]``.
    """
    point = kinematics.section_point(1, d_section)
    velocity = point.jacobian(kinematics.q) * qd
    density = m  # per unit of d on an interval of length 1
    half = sp.Rational(1, 2)
    return sp.integrate(sp.expand(density * (velocity.T * velocity)[0] / 2), (d_section, -half, half))


def inertia_matrix() -> sp.Matrix:
    """``B(q) = m (J^T J + D^2/12 a a^T)``, the inertia matrix of eq. (1)."""
    J = kinematics.tip_jacobian()
    a = kinematics.tip_angle_gradient()
    return m * (J.T * J + D**2 / 12 * a * a.T)


def inertia_determinant() -> sp.Expr:
    """``det B = m^2 (det(J)^2 + D^2/12 |adj(J)^T a|^2)``: a sum of squares.

    The same number as ``B.det()``, but written without cancellation, so that ``B^-1``
    stays accurate although ``B`` has a condition number of about 1e4 at ``q = 0``.
    """
    J = kinematics.tip_jacobian()
    w = J.adjugate().T * A
    return m**2 * (J.det() ** 2 + D**2 / 12 * (w.T * w)[0])


def coriolis_matrix(B: sp.Matrix, q: sp.Matrix = q, qd: sp.Matrix = qd) -> sp.Matrix:
    """``C(q, qd)`` from the Christoffel symbols of the first kind of ``B``.

    ``C_ij = sum_k Gamma_ijk qd_k``, ``Gamma_ijk = 1/2 (dB_ij/dq_k + dB_ik/dq_j - dB_jk/dq_i)``.
    Works for any symmetric ``B(q)``, including undefined functions.
    """
    n = B.shape[0]
    dB = [B.diff(q[kk]) for kk in range(n)]
    return sp.Matrix(n, n, lambda i, j: sum(
        (dB[kk][i, j] + dB[j][i, kk] - dB[i][j, kk]) * qd[kk] for kk in range(n)) / 2)


def gravity_potential(h: sp.Expr | None = None) -> sp.Expr:
    """``U = m g h(q)``, ``h`` the tip height (the ``m g h`` of eq. (4))."""
    return m * g * (kinematics.tip_height() if h is None else h)


def elastic_potential(q: sp.Matrix = q) -> sp.Expr:
    """``k/2 q^T H q``, the elastic potential of eq. (4)."""
    return k * (q.T * H * q)[0] / 2


def gravity_vector(h: sp.Expr | None = None) -> sp.Matrix:
    """``G(q) = dU/dq = m g grad h``, eq. (1)."""
    return sp.Matrix([gravity_potential(h)]).jacobian(q).T


def lagrangian(B: sp.Matrix | None = None, h: sp.Expr | None = None) -> sp.Expr:
    """``L = T - U - k/2 q^T H q``."""
    B = inertia_matrix() if B is None else B
    return (qd.T * B * qd)[0] / 2 - gravity_potential(h) - elastic_potential()


def equations_of_motion_residual(B: sp.Matrix | None = None, h: sp.Expr | None = None,
                                 torque: sp.Expr = tau) -> sp.Matrix:
    """Left minus right side of eq. (1), as a function of ``q, qd, qdd, tau``."""
    B = inertia_matrix() if B is None else B
    C = coriolis_matrix(B)
    G = gravity_vector(h)
    return B * qdd + C * qd + G + k * H * q + beta * H * qd - H * sp.Matrix([1, 0]) * torque


def euler_lagrange_residual(B: sp.Matrix | None = None, h: sp.Expr | None = None,
                            torque: sp.Expr = tau) -> sp.Matrix:
    """``d/dt dL/dqd - dL/dq + beta H qd - A tau``, straight from the Lagrangian."""
    L = lagrangian(B, h)
    t = sp.Symbol("t")
    path = {qi: sp.Function(f"{qi.name}_of_t")(t) for qi in q}
    vel = {qdi: path[qi].diff(t) for qi, qdi in zip(q, qd, strict=True)}
    dL_dqd = sp.Matrix([L]).jacobian(qd).T
    back = {path[qi].diff(t, 2): qddi for qi, qddi in zip(q, qdd, strict=True)}
    back |= {path[qi].diff(t): qdi for qi, qdi in zip(q, qd, strict=True)}
    back |= {path[qi]: qi for qi in q}
    ddt = dL_dqd.xreplace(vel).xreplace(path).diff(t).xreplace(back)
    return ddt - sp.Matrix([L]).jacobian(q).T + beta * H * qd - A * torque


def forward_dynamics(torque: sp.Expr = tau) -> tuple[sp.Matrix, sp.Expr]:
    """``qdd = adj(B) (A tau - C qd - G - k H q - beta H qd) / det B``, from eq. (1).

    Returned as ``(numerator, det B)`` so that code generation divides once, by the
    cancellation-free determinant :func:`inertia_determinant`.
    """
    B = inertia_matrix()
    rhs = A * torque - coriolis_matrix(B) * qd - gravity_vector() - k * H * q - beta * H * qd
    return B.adjugate() * rhs, inertia_determinant()
