"""Every symbol of the derivation, spelled as in the paper, defined once.

Configuration ``q = theta = [theta0, theta1]`` (eq. (1)), velocity ``qd``, momentum
``p = B(q) qd`` (eq. (4)), backbone coordinate ``s`` in [0, 1], physical parameters
(mass ``m`` at the tip, length ``l``, diameter ``D``, gravity ``g``, damping ``beta``,
stiffness ``k``), IDA-PBC gains ``K_B``, ``K_P``, ``K_V`` (eqs. (10), (16), (17)),
baseline gains and the target configuration ``q_d``.
"""

from __future__ import annotations

import sympy as sp

# Backbone coordinate, eq. (1): kappa(s) = theta0 + theta1 * s, s in [0, 1].
s = sp.Symbol("s", real=True)

# Configuration, velocity, acceleration, momentum (eqs. (1), (4)).
theta0, theta1 = sp.symbols("theta0 theta1", real=True)
dtheta0, dtheta1 = sp.symbols("dtheta0 dtheta1", real=True)
ddtheta0, ddtheta1 = sp.symbols("ddtheta0 ddtheta1", real=True)
p0, p1 = sp.symbols("p0 p1", real=True)
q = sp.Matrix([theta0, theta1])
qd = sp.Matrix([dtheta0, dtheta1])
STATE = (theta0, theta1, dtheta0, dtheta1)  # x = [q, qd], the state of every generated function
qdd = sp.Matrix([ddtheta0, ddtheta1])
p = sp.Matrix([p0, p1])

# Inputs: the tip torque tau of (1) and the port input u of (5) (the same scalar).
tau = sp.Symbol("tau", real=True)
INPUTS = {tau: ("N m", "torque at the tip")}
u = sp.Symbol("u", real=True)

# Physical parameters (docs/model.md): all positive except beta >= 0.
m, l, D, g, k = sp.symbols("m l D g k", positive=True)
beta = sp.Symbol("beta", nonnegative=True)
PHYSICAL = (m, l, D, g, beta, k)
# Each parameter's unit, meaning and the value of the paper's simulations (docs/model.md; k = 1
# is Table I's tests 1-3, which also uses 2): what the manifest's catalogue says of them.
PARAMETERS = {
    m: ("kg", "tip mass", 1.0, ""), l: ("m", "length", 1.0, ""), D: ("m", "diameter", 0.1, ""),
    g: ("m/s^2", "gravity", 9.81, ""), beta: ("N m s/rad", "damping, the beta H qdot of eq. (1)", 0.1, ""),
    k: ("N m/rad", "stiffness, the k H q of eq. (1)", 1.0, "Table I also uses 2"),
}
assert tuple(PARAMETERS) == PHYSICAL, "PARAMETERS lists PHYSICAL in its order"

# The actuator (issue 19): the torque applied at the tip is the commanded one clipped to
# [-tau_max, tau_max]; no limit (the paper's ideal actuator) is tau_max = inf in the params
# vector, where the clip is exactly the identity. Not a symbol of the derivation (eqs. (1)-(23)
# take the applied torque): the generated code applies it (derive/codegen.py).
tau_max = sp.Symbol("tau_max", positive=True)
ACTUATOR = {tau_max: ("N m", "actuator limit: the applied torque is clip(tau, -tau_max, tau_max)", None,
                      "no limit, the paper's ideal actuator")}
PARAMS = (*PHYSICAL, *ACTUATOR)  # the params vector of every generated function, in order

# IDA-PBC gains, eqs. (10), (16), (17); target configuration q_d of eq. (8).
K_B, K_P, K_V = sp.symbols("K_B K_P K_V", positive=True)
q_d0, q_d1 = sp.symbols("q_d0 q_d1", real=True)
q_d = sp.Matrix([q_d0, q_d1])
IDA_PBC_GAINS = (K_B, K_P, K_V)

# Proposition 1's free parameter gamma of eqs. (19)-(20).
gamma = sp.Symbol("gamma", real=True)
ONE_HALF = sp.Rational(1, 2)  # the gamma of Proposition 1

# Baselines, Sec. IV-B: PD gains (K_P = 3, K_D = 0.01 in the paper) and FL gains
# (varphi_P = varphi_D = 1).
pd_kp, pd_kd = sp.symbols("K_P^PD K_D^PD", real=True)
fl_kp, fl_kd = sp.symbols("varphi_P varphi_D", real=True)

# Linear state feedback tau = tau_ff - K (x - x_d), x_d = [q_d, 0, 0] (issue 10): the gain row
# K = [K0, K1, K2, K3] and the constant (feed-forward) torque tau_ff.
sf_K = sp.symbols("K0:4", real=True)
tau_ff = sp.Symbol("tau_ff", real=True)

# The Hankel matrix H_ij = 1/(i+j-1) of eq. (1), the input vector A of eq. (5) (which is
# also H [1, 0]^T and dphi(1)/dq), and a full-rank left annihilator of A for eq. (15).
H = sp.Matrix(2, 2, lambda i, j: sp.Rational(1, i + j + 1))
A = sp.Matrix([1, sp.Rational(1, 2)])
A_perp = sp.Matrix([[1, -2]])
I2 = sp.eye(2)
