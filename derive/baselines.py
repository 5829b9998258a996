"""The paper's two baselines, Sec. IV-B, as symbolic control laws.

1. PD (Sec. IV-B-1): ``tau = A^L (k H q + G(q)) + K_P A^T (q_d - q) - K_D A^T qd``.
2. Partial collocated feedback linearization (Sec. IV-B-2) in ``z = H q``:
   ``B~ zdd + C~ zd + G~ + K~ z + D~ zd = [tau, 0]^T`` with ``B~ = H^-1 B H^-1``,
   ``C~ = H^-1 C H^-1``, ``G~ = H^-1 G``, ``K~ = k H^-1``, ``D~ = beta H^-1``, and
   ``tau = (h_1 - B~_21/B~_22 h_2) + (B~_11 - B~_21^2/B~_22) v``,
   ``v = -varphi_P (z_0 - z_d0) - varphi_D zd_0``, where ``h = C~ zd + G~ + K~ z + D~ zd``.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from derive import lagrangian
from derive.symbols import A, H, beta, fl_kd, fl_kp, k, pd_kd, pd_kp, q, q_d, qd, sf_K, tau_ff

A_left_inverse = (A.T * A).inv() * A.T  # A^L of Sec. IV-B-1


def pd_control(G: sp.Matrix) -> sp.Expr:
    """The PD law of Sec. IV-B-1 (gravity and elasticity compensation through ``A^L``)."""
    return (A_left_inverse * (k * H * q + G) + pd_kp * A.T * (q_d - q) - pd_kd * A.T * qd)[0]


@dataclass(frozen=True)
class CollocatedForm:
    """The dynamics (1) written in ``z = H q``, Sec. IV-B-2 (all as functions of ``q``)."""

    B: sp.Matrix  # B~
    C: sp.Matrix  # C~
    G: sp.Matrix  # G~
    K: sp.Matrix  # K~
    D: sp.Matrix  # D~
    z: sp.Matrix
    zd: sp.Matrix

    def bias(self) -> sp.Matrix:
        """``h = C~ zd + G~ + K~ z + D~ zd``: everything but ``B~ zdd``."""
        return self.C * self.zd + self.G + self.K * self.z + self.D * self.zd


def collocated_form(B: sp.Matrix, C: sp.Matrix, G: sp.Matrix) -> CollocatedForm:
    """``B~, C~, G~, K~, D~`` of Sec. IV-B-2 from the model of eq. (1)."""
    Hi = H.inv()
    return CollocatedForm(B=Hi * B * Hi, C=Hi * C * Hi, G=Hi * G, K=k * Hi, D=beta * Hi,
                          z=H * q, zd=H * qd)


def feedback_linearization_control(form: CollocatedForm) -> sp.Expr:
    """The partial collocated feedback-linearizing law of Sec. IV-B-2."""
    Bt, h = form.B, form.bias()
    z_d = H * q_d
    v = -fl_kp * (form.z[0] - z_d[0]) - fl_kd * form.zd[0]
    return (h[0] - Bt[1, 0] / Bt[1, 1] * h[1]) + (Bt[0, 0] - Bt[1, 0] ** 2 / Bt[1, 1]) * v


def sip_collocated_form() -> CollocatedForm:
    """The collocated form of the SIP's own model."""
    B = lagrangian.inertia_matrix()
    return collocated_form(B, lagrangian.coriolis_matrix(B), lagrangian.gravity_vector())


def state_feedback_control() -> sp.Expr:
    """Linear state feedback ``tau = tau_ff - K (x - x_d)`` with ``x = [q, qd]`` and
    ``x_d = [q_d, 0, 0]`` (issue 10): LQR designs on the linearisation, and, with ``K = 0``, a
    torque held constant (zero-order hold)."""
    err = [q[0] - q_d[0], q[1] - q_d[1], qd[0], qd[1]]
    return tau_ff - sum(k_i * e for k_i, e in zip(sf_K, err, strict=True))
