"""IDA-PBC for the SIP, eqs. (6)-(21).

Desired closed loop (6): ``[qdot; pdot] = (J_d - R_d) grad H_d`` with
``H_d = 1/2 p^T B_d^-1 p + V_d`` (7), ``J_d`` of (9), ``R_d`` of (10). The control is
``u = u_es + u_di`` with (13)-(14); it exists when the matching PDE (15) holds.
Proposition 1 solves (15) with ``B_d = K_B B``, ``J_2 = 0`` (16) and ``V_d`` of (17).
Proposition 2's control (21) is what (13)-(14) become then.
"""

from __future__ import annotations

import sympy as sp

from derive import kinematics, lagrangian
from derive.hamiltonian import Z2, grad, hamiltonian, inverse
from derive.symbols import K_B, K_P, K_V, ONE_HALF, A, A_perp, H, beta, g, gamma, k, l, m, p, q, q_d, qd, s

A_left_inverse = (A.T * A).inv() * A.T  # A* = (A^T A)^-1 A^T, below eq. (14)


def desired_inertia_matrix(B: sp.Matrix) -> sp.Matrix:
    """``B_d = K_B B``, eq. (16)."""
    return K_B * B


def desired_interconnection_matrix(B: sp.Matrix, B_d: sp.Matrix, J_2: sp.Matrix = Z2) -> sp.Matrix:
    """``J_d = [[0, B^-1 B_d], [-B_d B^-1, J_2]]``, eq. (9)."""
    Binv = inverse(B)
    return sp.BlockMatrix([[Z2, Binv * B_d], [-B_d * Binv, J_2]]).as_explicit()


def desired_damping_matrix(B: sp.Matrix, B_d: sp.Matrix) -> sp.Matrix:
    """``R_d = [[0, 0], [0, beta H B^-1 B_d + A K_V A^T]]``, eq. (10)."""
    return sp.BlockMatrix([[Z2, Z2], [Z2, beta * H * inverse(B) * B_d + A * K_V * A.T]]).as_explicit()


def shaping_function(gam: sp.Expr = gamma) -> sp.Expr:
    """``Phi(q_0 + gamma q_1)`` of eq. (20)."""
    e = (q[0] - q_d[0]) + gam * (q[1] - q_d[1])
    return K_P / 2 * e**2 + k / (4 * K_B) * (q[0] + gam * q[1]) ** 2


def desired_potential(h: sp.Expr, gam: sp.Expr = ONE_HALF) -> sp.Expr:
    """``V_d`` of eq. (19) with ``Phi`` of (20); at ``gamma = 1/2`` this is eq. (17)."""
    return (k / (2 * K_B) * (q.T * H * q)[0] + m * g * h / K_B
            - k / (2 * K_B) * (q[0] + gam * q[1]) ** 2 + shaping_function(gam))


def desired_hamiltonian(B_d: sp.Matrix, V_d: sp.Expr) -> sp.Expr:
    """``H_d = 1/2 p^T B_d^-1 p + V_d``, eq. (7)."""
    return (p.T * inverse(B_d) * p)[0] / 2 + V_d


def kinetic_matching_residual(B: sp.Matrix, B_d: sp.Matrix, J_2: sp.Matrix = Z2) -> sp.Matrix:
    """Kinetic part of (15): ``A^perp (grad_q(p^T B^-1 p) - B_d B^-1 grad_q(p^T B_d^-1 p)
    + 2 J_2 B_d^-1 p)``."""
    T = (p.T * inverse(B) * p)[0]
    T_d = (p.T * inverse(B_d) * p)[0]
    return A_perp * (grad(T, q) - B_d * inverse(B) * grad(T_d, q) + 2 * J_2 * inverse(B_d) * p)


def potential_matching_residual(B: sp.Matrix, B_d: sp.Matrix, h: sp.Expr, V_d: sp.Expr) -> sp.Matrix:
    """Potential part of (15), eq. (18): ``A^perp (grad_q V - B_d B^-1 grad_q V_d)``."""
    V = lagrangian.elastic_potential() + m * g * h
    return A_perp * (grad(V, q) - B_d * inverse(B) * grad(V_d, q))


def matching_residual(B: sp.Matrix, h: sp.Expr, B_d: sp.Matrix, V_d: sp.Expr,
                      J_2: sp.Matrix = Z2) -> sp.Matrix:
    """The whole matching PDE (15): ``A^perp (grad_q H - B_d B^-1 grad_q H_d + J_2 B_d^-1 p)``."""
    Hq = hamiltonian(B, h)
    H_d = desired_hamiltonian(B_d, V_d)
    return A_perp * (grad(Hq, q) - B_d * inverse(B) * grad(H_d, q) + J_2 * inverse(B_d) * p)


def damping_injection(B_d: sp.Matrix, V_d: sp.Expr) -> sp.Expr:
    """``u_di = -K_V A^T grad_p H_d``, eq. (13)."""
    return (-K_V * A.T * grad(desired_hamiltonian(B_d, V_d), p))[0]


def energy_shaping(B: sp.Matrix, h: sp.Expr, B_d: sp.Matrix, V_d: sp.Expr,
                   J_2: sp.Matrix = Z2) -> sp.Expr:
    """``u_es = A* (grad_q H - B_d B^-1 grad_q H_d + J_2 B_d^-1 p)``, eq. (14)."""
    Hq = hamiltonian(B, h)
    H_d = desired_hamiltonian(B_d, V_d)
    return (A_left_inverse * (grad(Hq, q) - B_d * inverse(B) * grad(H_d, q)
                              + J_2 * inverse(B_d) * p))[0]


def energy_shaping_control() -> sp.Expr:
    """Proposition 2's closed form, eq. (21), in ``q`` and ``qd``:

    ``u = -K_B K_P (q_0 - q_d0 + (q_1 - q_d1)/2) + k (q_0/2 + q_1/4) - K_V/K_B (qd_0 + qd_1/2)``.
    """
    return (-K_B * K_P * (q[0] - q_d[0] + (q[1] - q_d[1]) / 2)
            + k * (q[0] / 2 + q[1] / 4) - K_V / K_B * (qd[0] + qd[1] / 2))


def closed_loop_dynamics(B: sp.Matrix, h: sp.Expr, B_d: sp.Matrix, V_d: sp.Expr,
                         J_2: sp.Matrix = Z2) -> sp.Matrix:
    """Right-hand side of the target closed loop (11), ``(J_d - R_d) grad H_d``."""
    H_d = desired_hamiltonian(B_d, V_d)
    gradient = grad(H_d, q).col_join(grad(H_d, p))
    Jd = desired_interconnection_matrix(B, B_d, J_2)
    Rd = desired_damping_matrix(B, B_d)
    return (Jd - Rd) * gradient


def desired_energy_rate(B: sp.Matrix, h: sp.Expr, B_d: sp.Matrix, V_d: sp.Expr) -> sp.Expr:
    """``dH_d/dt`` along the closed loop (11)."""
    H_d = desired_hamiltonian(B_d, V_d)
    gradient = grad(H_d, q).col_join(grad(H_d, p))
    return (gradient.T * closed_loop_dynamics(B, h, B_d, V_d))[0]


def claimed_energy_rate(B: sp.Matrix, B_d: sp.Matrix, V_d: sp.Expr) -> sp.Expr:
    """Proposition 2's proof: ``-grad_p H_d^T (A K_V A^T + beta H K_B) grad_p H_d``."""
    gp = grad(desired_hamiltonian(B_d, V_d), p)
    return -(gp.T * (A * K_V * A.T + beta * H * K_B) * gp)[0]


# --- the invariant sublevel sets of H_d (issue 23: exact early stops) ------------------------


def potential_curvature_terms() -> list[tuple[sp.Expr, sp.Expr]]:
    """Per configuration coordinate ``q_i``, the two terms of a bound on ``|d^2 V_d / dq_i^2|``
    that holds for every ``q``: ``|P_ii| + G_i`` with ``P_ii = d^2/dq_i^2`` of eq. (17)'s
    polynomial part (``V_d`` with ``h = 0``, a constant) and ``G_i = m g l / K_B int_0^1
    (dphi/dq_i)^2 ds`` (returned as ``(P_ii, G_i)``).

    Why: ``V_d = P(q) + m g h(q) / K_B`` (17) with ``h = l int_0^1 cos(phi(s)) ds`` and ``phi``
    linear in ``q``, so ``d^2 h / dq_i^2 = -l int_0^1 (dphi/dq_i)^2 cos(phi) ds`` and
    ``|cos| <= 1``. The same bound holds for the generated Gauss-Legendre ``h``: its weights are
    positive and it integrates ``(dphi/dq_i)^2`` (``s^2``, ``s^4 / 4``) exactly.
    """
    phi = kinematics.curvature_angle(s)
    P = desired_potential(sp.Integer(0))
    out = []
    for qi in q:
        poly = sp.simplify(sp.diff(P, qi, 2))
        gravity = m * g * l / K_B * sp.integrate(sp.diff(phi, qi) ** 2, (s, 0, 1))
        out.append((poly, sp.simplify(gravity)))
    return out


def dissipation_conditions() -> tuple[tuple[sp.Symbol, bool], ...]:
    """When Proposition 2's ``dH_d/dt = -grad_p H_d^T (A K_V A^T + beta H K_B) grad_p H_d``
    is ``<= 0`` and ``H_d >= V_d`` (eq. (7) with ``B_d = K_B B``, ``B`` positive definite):
    ``(symbol, strict)`` pairs, each ``symbol > 0`` (strict) or ``>= 0``: ``K_B > 0``,
    ``K_V >= 0``, ``beta >= 0`` (``H`` is positive definite)."""
    return ((K_B, True), (K_V, False), (beta, False))
