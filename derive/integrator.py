"""Implicit integrator steps emitted as CasADi SX, so they run entirely in generated C.

The closed loop is stiff (MODEL.md: eigenvalues of several hundred 1/s next to 0.1 1/s):
the default step is the 3-stage Radau IIA collocation method (order 5, L-stable, stiffly
accurate), solved by simplified Newton iterations with the exact Jacobian at the start of
the step, a fixed number of times. The step also returns the size of the last Newton
update, so the runtime can tell a converged step from a failed one. An explicit RK4 step is
emitted too, as the naive comparison.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

SQ6 = np.sqrt(6.0)
RADAU_A = np.array([
    [(88 - 7 * SQ6) / 360, (296 - 169 * SQ6) / 1800, (-2 + 3 * SQ6) / 225],
    [(296 + 169 * SQ6) / 1800, (88 + 7 * SQ6) / 360, (-2 - 3 * SQ6) / 225],
    [(16 - SQ6) / 36, (16 + SQ6) / 36, 1 / 9],
])
RADAU_C = np.array([(4 - SQ6) / 10, (4 + SQ6) / 10, 1.0])
NEWTON_ITERATIONS = 5


RADAU_E = np.array([-13 - 7 * SQ6, -13 + 7 * SQ6, -1]) / 3  # embedded error weights
RADAU_MU = 3 + 3 ** (2 / 3) - 3 ** (1 / 3)  # the real eigenvalue of RADAU_A^-1


def radau_steps(f: ca.Function, name: str, adaptive_name: str,
                newton_iterations: int = NEWTON_ITERATIONS) -> tuple[ca.Function, ca.Function]:
    """Two views of one Radau IIA step for autonomous ``xdot = f(x, *args)``:

    - ``name``: ``(x, h, *args) -> (x_next, newton_update)``, for fixed steps;
    - ``adaptive_name``: ``(x, h, *args) -> (x_next, error, newton_update)`` with the
      embedded error estimate of Hairer & Wanner's RADAU5 (also SciPy's ``Radau``):
      ``(MU/h I - J)^-1 (f(x) + sum_i E_i Z_i / h)``, the local error of a third-order
      companion, filtered for stiffness.

    ``f`` is an SX function; the step is an MX graph that calls it, so the C and the
    serialisation hold ``f`` once. One SX kernel gives the Newton matrix
    ``(I - h A (x) J(x))^-1`` with ``J`` from CasADi's automatic differentiation.
    """
    n = f.size1_in(0)
    arg_names = [f.name_in(i) for i in range(1, f.n_in())]
    xs, hs = ca.SX.sym("x", n), ca.SX.sym("h")
    args_s = [ca.SX.sym(nm, f.sparsity_in(i + 1)) for i, nm in enumerate(arg_names)]
    f0_s = f(xs, *args_s)
    J = ca.jacobian(f0_s, xs)
    M_inv_s = ca.inv(ca.DM.eye(3 * n) - hs * ca.kron(ca.DM(RADAU_A), J))
    newton = ca.Function(f"{name}_newton_matrix", [xs, hs, *args_s],
                         [ca.cse(M_inv_s), f0_s, ca.densify(J)])
    Js = ca.SX.sym("J", n, n)
    filter_ = ca.Function(f"{name}_error_filter", [Js, hs],
                          [ca.cse(ca.inv(RADAU_MU / hs * ca.DM.eye(n) - Js))])

    x, h = ca.MX.sym("x", n), ca.MX.sym("h")
    args = [ca.MX.sym(nm, f.sparsity_in(i + 1)) for i, nm in enumerate(arg_names)]
    M_inv, f0, J_x = newton(x, h, *args)
    A_I = ca.DM(np.kron(RADAU_A, np.eye(n)))
    Z = ca.vertcat(*[RADAU_C[i] * h * f0 for i in range(3)])  # explicit predictor
    update = ca.MX(0)
    for _ in range(newton_iterations):
        F = ca.vertcat(*[f(x + Z[i * n:(i + 1) * n], *args) for i in range(3)])
        delta = ca.mtimes(M_inv, Z - h * ca.mtimes(A_I, F))
        Z = Z - delta
        update = ca.norm_inf(delta)
    x_next = x + Z[2 * n:]
    ZE = sum(RADAU_E[i] * Z[i * n:(i + 1) * n] for i in range(3)) / h
    error = ca.mtimes(filter_(J_x, h), f0 + ZE)
    names_in = ["x", "h", *arg_names]
    fixed = ca.Function(name, [x, h, *args], [x_next, update], names_in, ["x_next", "newton_update"])
    adaptive = ca.Function(adaptive_name, [x, h, *args], [x_next, error, update], names_in,
                           ["x_next", "error", "newton_update"])
    return fixed, adaptive


def rk4_step(f: ca.Function, name: str) -> ca.Function:
    """Classical explicit RK4 ``(x, h, *args) -> x_next`` (for comparison only)."""
    n = f.size1_in(0)
    x, h = ca.MX.sym("x", n), ca.MX.sym("h")
    args = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(1, f.n_in())]
    k1 = f(x, *args)
    k2 = f(x + h / 2 * k1, *args)
    k3 = f(x + h / 2 * k2, *args)
    k4 = f(x + h * k3, *args)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(name, [x, h, *args], [x_next, ca.MX(0)],
                       ["x", "h", *[f.name_in(i) for i in range(1, f.n_in())]],
                       ["x_next", "newton_update"])

