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
NEWTON_ITERATIONS = 7


def radau_step(f: ca.Function, name: str, newton_iterations: int = NEWTON_ITERATIONS) -> ca.Function:
    """``(x, h, *args) -> (x_next, newton_update)`` for autonomous ``xdot = f(x, *args)``.

    ``f`` is an SX function; the step is an MX graph that calls it (so the C and the
    serialisation hold ``f`` once), plus one SX kernel for the Newton matrix
    ``(I - h A (x) J(x))^-1`` with ``J`` from CasADi's automatic differentiation.
    """
    n = f.size1_in(0)
    arg_names = [f.name_in(i) for i in range(1, f.n_in())]
    xs, hs = ca.SX.sym("x", n), ca.SX.sym("h")
    args_s = [ca.SX.sym(nm, f.sparsity_in(i + 1)) for i, nm in enumerate(arg_names)]
    f0_s = f(xs, *args_s)
    J = ca.jacobian(f0_s, xs)
    M_inv_s = ca.inv(ca.DM.eye(3 * n) - hs * ca.kron(ca.DM(RADAU_A), J))
    newton = ca.Function(f"{name}_newton_matrix", [xs, hs, *args_s], [ca.cse(M_inv_s), f0_s])

    x, h = ca.MX.sym("x", n), ca.MX.sym("h")
    args = [ca.MX.sym(nm, f.sparsity_in(i + 1)) for i, nm in enumerate(arg_names)]
    M_inv, f0 = newton(x, h, *args)
    A_I = ca.DM(np.kron(RADAU_A, np.eye(n)))
    Z = ca.vertcat(*[RADAU_C[i] * h * f0 for i in range(3)])  # explicit predictor
    update = ca.MX(0)
    for _ in range(newton_iterations):
        F = ca.vertcat(*[f(x + Z[i * n:(i + 1) * n], *args) for i in range(3)])
        delta = ca.mtimes(M_inv, Z - h * ca.mtimes(A_I, F))
        Z = Z - delta
        update = ca.norm_inf(delta)
    return ca.Function(name, [x, h, *args], [x + Z[2 * n:], update],
                       ["x", "h", *arg_names], ["x_next", "newton_update"])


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


def step_doubling(step: ca.Function, name: str) -> ca.Function:
    """``(x, h, *args) -> (x_next, error, newton_update)`` for adaptive step control.

    ``x_next`` is two steps of ``h/2``; ``error = x_next - (one step of h)`` estimates the
    local error of the single step, ``(2^5 - 1)`` times that of ``x_next`` for an order-5
    method (Richardson). ``newton_update`` is the largest last Newton update of the three.
    """
    n = step.size1_in(0)
    arg_names = [step.name_in(i) for i in range(2, step.n_in())]
    x, h = ca.MX.sym("x", n), ca.MX.sym("h")
    args = [ca.MX.sym(nm, step.sparsity_in(i + 2)) for i, nm in enumerate(arg_names)]
    full, u0 = step(x, h, *args)
    half, u1 = step(x, h / 2, *args)
    two, u2 = step(half, h / 2, *args)
    return ca.Function(name, [x, h, *args], [two, two - full, ca.fmax(u0, ca.fmax(u1, u2))],
                       ["x", "h", *arg_names], ["x_next", "error", "newton_update"])
