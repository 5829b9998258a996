"""The soft inverted pendulum as a careful user writes it without sipctl: NumPy + SciPy.

The same model as the generated code (docs/model.md, eq. (1) of the paper):

    B(q) qdd + C(q, qd) qd + G(q) + k H q + beta H qd = [1, 1/2]^T tau

with ``phi(s) = th0 s + th1 s^2/2``, tip ``x = l int sin(phi)``, ``y = l int cos(phi)``
(Gauss-Legendre quadrature on [0, 1]), ``B = m (J^T J + D^2/12 a a^T)``, ``a = [1, 1/2]``,
``G = m g grad(y_tip)`` and ``C`` from the Christoffel symbols of ``B`` (analytic
derivatives of ``J`` under the integral). Controllers: IDA-PBC eq. (21), PD and partial
collocated feedback linearisation of Sec. IV-B. Integrated by ``scipy.integrate.solve_ivp``
with a finite-difference Jacobian, as a user would.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

H = np.array([[1.0, 0.5], [0.5, 1.0 / 3.0]])  # Hankel matrix, H_ij = 1/(i+j-1)
A = np.array([1.0, 0.5])  # input vector H [1, 0]^T = dphi(1)/dq
A_L = A / (A @ A)  # left inverse (A^T A)^-1 A^T
NODES, WEIGHTS = np.polynomial.legendre.leggauss(32)
S = (NODES + 1) / 2  # nodes on [0, 1]
W = WEIGHTS / 2
DPHI = np.stack([S, S**2 / 2])  # dphi(s)/dq, (2, nodes)

# The paper's settings (Table I test 2, Fig. 5) and the left equilibrium for k = 1.
PARAMS = {"m": 1.0, "l": 1.0, "D": 0.1, "g": 9.81, "beta": 0.1, "k": 1.0}
Q_LEFT = np.array([-6.18754099, 6.87201864])
METHOD, RTOL, ATOL = "Radau", 1e-10, 1e-10  # measured: reaches <= 1e-6 end-state error


def model(q, qd, m, l, D, g, beta, k):
    """``B, C qd, G`` of eq. (1) at ``(q, qd)``."""
    phi = q[0] * S + q[1] * S**2 / 2
    c, s = np.cos(phi), np.sin(phi)
    # tip Jacobian J = d(x, y)/dq and its derivatives dJ/dq_k (differentiated under the integral)
    J = l * np.array([(W * DPHI * c).sum(axis=1), -(W * DPHI * s).sum(axis=1)])
    aa = DPHI[:, None, :] * DPHI[None, :, :]  # a_j a_k (s)
    dJ = l * np.array([-(W * aa * s).sum(axis=2), -(W * aa * c).sum(axis=2)])  # (2, j, k)
    B = m * (J.T @ J + D**2 / 12 * np.outer(A, A))
    dB = m * (np.einsum("rik,rj->ijk", dJ, J) + np.einsum("ri,rjk->ijk", J, dJ))  # dB_ij/dq_k
    # Gamma_ijk = 1/2 (dB_ij/dq_k + dB_ik/dq_j - dB_jk/dq_i), C_ij = Gamma_ijk qd_k
    Gamma = 0.5 * (dB + np.swapaxes(dB, 1, 2) - np.einsum("jki->ijk", dB))
    C = np.einsum("ijk,k->ij", Gamma, qd)
    G = m * g * l * -(W * DPHI * s).sum(axis=1)  # m g grad(y_tip)
    return B, C @ qd, G, C


def ida_pbc(q, qd, q_d, p, K_B=10.0, K_P=25.0, K_V=1.0):
    """Eq. (21)."""
    return (-K_B * K_P * (q[0] - q_d[0] + (q[1] - q_d[1]) / 2) + p["k"] * (q[0] / 2 + q[1] / 4)
            - K_V / K_B * (qd[0] + qd[1] / 2))


def pd(q, qd, q_d, p, kp=3.0, kd=0.01):
    """PD with gravity and elasticity compensation, Sec. IV-B-1."""
    _, _, G, _ = model(q, qd, **p)
    return A_L @ (p["k"] * H @ q + G) + kp * A @ (q_d - q) - kd * A @ qd


def fl(q, qd, q_d, p, kp=1.0, kd=1.0):
    """Partial collocated feedback linearisation in ``z = H q``, Sec. IV-B-2."""
    B, _, G, C = model(q, qd, **p)
    Hi = np.linalg.inv(H)
    Bt, Ct, Gt = Hi @ B @ Hi, Hi @ C @ Hi, Hi @ G
    z, zd, z_d = H @ q, H @ qd, H @ q_d
    h = Ct @ zd + Gt + p["k"] * Hi @ z + p["beta"] * Hi @ zd
    v = -kp * (z[0] - z_d[0]) - kd * zd[0]
    return (h[0] - Bt[1, 0] / Bt[1, 1] * h[1]) + (Bt[0, 0] - Bt[1, 0] ** 2 / Bt[1, 1]) * v


CONTROLLERS = {"ida-pbc": ida_pbc, "pd": pd, "fl": fl}


def closed_loop(x, law, q_d, p, gains=()):
    """``xdot`` of eq. (1) with ``tau = law(...)``."""
    q, qd = x[:2], x[2:]
    tau = law(q, qd, q_d, p, *gains)
    B, Cqd, G, _ = model(q, qd, **p)
    qdd = np.linalg.solve(B, A * tau - Cqd - G - p["k"] * H @ q - p["beta"] * H @ qd)
    return np.concatenate([qd, qdd])


def simulate(controller="ida-pbc", q0=Q_LEFT, q_d=(0.0, 0.0), t_final=10.0, params=None, gains=(),
             method=METHOD, rtol=RTOL, atol=ATOL, dt_out=0.01):
    """Integrate the closed loop with ``solve_ivp``; returns the ``OdeResult``."""
    p = dict(PARAMS if params is None else params)
    law = CONTROLLERS[controller]
    q_d = np.asarray(q_d, dtype=float)
    x0 = np.array([*q0, 0.0, 0.0])
    grid = np.linspace(0.0, t_final, int(round(t_final / dt_out)) + 1)
    return solve_ivp(lambda t, x: closed_loop(x, law, q_d, p, gains), (0.0, t_final), x0,
                     method=method, rtol=rtol, atol=atol, t_eval=grid)
