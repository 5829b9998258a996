"""Stability of the upright configuration, beyond the paper's numerical Fig. 3.

(a) Open loop, eq. (3): ``q = 0`` is a strict minimum of ``V = k/2 q^T H q + m g h`` iff
    ``k/(l g m) > (13 + 2 sqrt(31))/60``.
(b) Closed loop with eq. (21), linearised at ``q = q_d = 0`` (eqs. (22)-(23)):
    ``B(0) qdd + D_cl qd + S q = 0`` with ``D_cl = beta H + K_V/K_B A A^T`` and
    ``S = k H + m g hess h(0) + (K_B K_P - k/2) A A^T``. With ``B(0) > 0`` and ``D_cl > 0``
    (``beta > 0``), the linear system is asymptotically stable iff ``S > 0``
    (Thomson-Tait-Chetaev; ``E = 1/2 qd^T B qd + 1/2 q^T S q`` is a Lyapunov function when
    ``S > 0``, and a negative eigenvalue of ``S`` gives as many unstable modes). ``S > 0`` is
    solved here in closed form for ``K_P``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

from derive import idapbc, kinematics, lagrangian
from derive.hamiltonian import grad
from derive.symbols import K_B, K_P, A, H, beta, g, k, l, m, q, q_d, qd

w = sp.Symbol("w", positive=True)  # m g l, the gravity scale
ratio = sp.Symbol("kappa", positive=True)  # k / (l g m)
ORIGIN = {q[0]: 0, q[1]: 0, qd[0]: 0, qd[1]: 0, q_d[0]: 0, q_d[1]: 0}


def at_origin(expr):
    """Evaluate at ``q = qd = q_d = 0``; backbone integrals there are polynomial."""
    return expr.xreplace(ORIGIN).doit()


def gravity_hessian_at_origin() -> sp.Matrix:
    """``m g hess h(0) = -m g l [[1/3, 1/8], [1/8, 1/20]]``."""
    h = kinematics.tip_height()
    return sp.simplify(at_origin(m * g * grad(h, q).jacobian(q)))


def open_loop_stiffness() -> sp.Matrix:
    """Hessian of ``V = k/2 q^T H q + m g h`` at ``q = 0``."""
    return k * H + gravity_hessian_at_origin()


def open_loop_threshold() -> sp.Expr:
    """Eq. (3): the exact ``k/(l g m)`` above which ``q = 0`` is stable with ``tau = 0``.

    ``hess V(0)`` is positive definite iff its determinant and first entry are positive;
    its determinant, a quadratic in ``k``, has two positive roots and the threshold is the
    larger one (at which the first entry ``k - m g l/3`` is already positive).
    """
    S = open_loop_stiffness().subs(k, ratio * m * g * l)
    det = sp.factor(sp.expand(S.det() / (m * g * l) ** 2))
    roots = sp.solve(det, ratio)
    threshold = max(roots, key=lambda r: float(r))
    assert sp.simplify(S[0, 0] / (m * g * l)).subs(ratio, threshold) > 0
    return sp.radsimp(threshold)


@dataclass(frozen=True)
class Linearization:
    """``B0 qdd + damping qd + stiffness q = 0``, the closed loop (22) linearised (23)."""

    inertia: sp.Matrix
    damping: sp.Matrix
    stiffness: sp.Matrix

    def state_matrix(self) -> sp.Matrix:
        """The 4x4 matrix of eq. (23)."""
        Bi = self.inertia.inv()
        top = sp.zeros(2, 2).row_join(sp.eye(2))
        return top.col_join((-Bi * self.stiffness).row_join(-Bi * self.damping))


def closed_loop_linearization() -> Linearization:
    """Linearise ``B qdd = A u - C qd - G - k H q - beta H qd`` with ``u`` of (21) at 0.

    The right-hand side vanishes at the origin, so the Jacobians of ``qdd`` are
    ``B(0)^-1`` times those of the right-hand side, and ``C qd`` (quadratic) drops out.
    """
    B = lagrangian.inertia_matrix()
    rhs = (A * idapbc.energy_shaping_control() - lagrangian.coriolis_matrix(B) * qd
           - lagrangian.gravity_vector() - k * H * q - beta * H * qd)
    assert sp.simplify(at_origin(rhs)) == sp.zeros(2, 1)
    stiffness = sp.simplify(-at_origin(rhs.jacobian(q)))
    damping = sp.simplify(-at_origin(rhs.jacobian(qd)))
    return Linearization(sp.simplify(at_origin(B)), damping, stiffness)


@dataclass(frozen=True)
class GainBoundary:
    """The exact set of gains for which the linearised closed loop is asymptotically stable."""

    kp_min: sp.Expr  # K_P > kp_min, valid when k > m g l / 10
    k_min: sp.Expr  # below (and at) this stiffness no K_P stabilises
    stiffness_det_slope: sp.Expr  # d det(S) / d(K_B K_P)
    first_entry_at_boundary: sp.Expr  # S_11 where det S = 0: positive when k > k_min
    infeasibility_gap: sp.Expr  # c* - (m g l/3 - k): negative when k < k_min

    def text(self) -> str:
        """The boundary as one line of text."""
        return (f"asymptotically stable iff k > {sp.sstr(self.k_min)} and "
                f"K_P > {sp.sstr(self.kp_min)}  (with beta > 0, K_B > 0, K_V >= 0)")


@cache  # pure and exact: solved once per process (code generation and the proofs both ask)
def gain_boundary() -> GainBoundary:
    """Solve ``S(K_P) > 0`` exactly.

    ``S = S_0 + c A A^T`` with ``c = K_B K_P - k/2``; ``det S = det S_0 + c A^T adj(S_0) A``
    is affine in ``c`` with slope ``(10 k - m g l)/120``. For ``k > m g l/10`` the set is
    ``c > c*`` (the root), where ``S_11 = 5 (m g l)^2 / (24 (10 k - m g l)) > 0``. For
    ``k < m g l/10`` it needs ``c < c*`` and ``S_11 > 0``, i.e. ``c > m g l/3 - k``, and
    ``c* - (m g l/3 - k) = 5 (m g l)^2 / (24 (10 k - m g l)) < 0``: empty. At
    ``k = m g l/10``, ``det S = det S_0 < 0``.
    """
    c = sp.Symbol("c", real=True)
    S = closed_loop_linearization().stiffness
    S_c = S.subs(K_P, (c + k / 2) / K_B).applyfunc(sp.expand).subs(m * g * l, w)
    S_c = S_c.applyfunc(lambda e: sp.expand(e.subs(l, w / (m * g))))
    det = sp.expand(S_c.det())
    slope = sp.factor(det.coeff(c, 1))
    assert det.coeff(c, 2) == 0
    c_star = sp.solve(det, c)[0]
    s11_at_root = sp.factor(sp.simplify(S_c[0, 0].subs(c, c_star)))
    gap = sp.factor(sp.simplify(c_star - (w / 3 - k)))
    kp_min = sp.factor(sp.simplify((c_star + k / 2) / K_B)).subs(w, m * g * l)
    k_min = sp.solve(slope, k)[0].subs(w, m * g * l)
    return GainBoundary(kp_min=kp_min, k_min=k_min,
                        stiffness_det_slope=slope.subs(w, m * g * l),
                        first_entry_at_boundary=s11_at_root.subs(w, m * g * l),
                        infeasibility_gap=gap.subs(w, m * g * l))


