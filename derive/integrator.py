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


def _args_like(fn: ca.Function, sym=ca.SX.sym, first: int = 1) -> tuple[list[str], list]:
    """Names and fresh symbols for the inputs of ``fn`` from index ``first`` on (the
    arguments a step passes through unchanged)."""
    idx = range(first, fn.n_in())
    return [fn.name_in(i) for i in idx], [sym(fn.name_in(i), fn.sparsity_in(i)) for i in idx]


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
    arg_names, args_s = _args_like(f)
    xs, hs = ca.SX.sym("x", n), ca.SX.sym("h")
    f0_s = f(xs, *args_s)
    J = ca.jacobian(f0_s, xs)
    M_inv_s = ca.inv(ca.DM.eye(3 * n) - hs * ca.kron(ca.DM(RADAU_A), J))
    newton = ca.Function(f"{name}_newton_matrix", [xs, hs, *args_s],
                         [ca.cse(M_inv_s), f0_s, ca.densify(J)])
    Js = ca.SX.sym("J", n, n)
    filter_ = ca.Function(f"{name}_error_filter", [Js, hs],
                          [ca.cse(ca.inv(RADAU_MU / hs * ca.DM.eye(n) - Js))])

    x, h = ca.MX.sym("x", n), ca.MX.sym("h")
    _, args = _args_like(f, ca.MX.sym)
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
    arg_names, args = _args_like(f, ca.MX.sym)
    x, h = ca.MX.sym("x", n), ca.MX.sym("h")
    k1 = f(x, *args)
    k2 = f(x + h / 2 * k1, *args)
    k3 = f(x + h / 2 * k2, *args)
    k4 = f(x + h * k3, *args)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(name, [x, h, *args], [x_next, ca.MX(0)], ["x", "h", *arg_names],
                       ["x_next", "newton_update"])



# ROS34PW2 (Rang & Angermann 2005): 4 stages, order 3, embedded order 2, L-stable,
# stiffly accurate; a Rosenbrock-W method, i.e. linearly implicit: one 4x4 matrix inverse
# per step and no Newton iteration, which suits the violent start transients of the SIP.
ROS_GAMMA = 0.435866521508459
ROS_ALPHA = np.array([[0, 0, 0, 0],
                      [0.87173304301691801, 0, 0, 0],
                      [0.84457060015369423, -0.11299064236484185, 0, 0],
                      [0, 0, 1.0, 0]])
ROS_GAMMAS = np.array([[0, 0, 0, 0],
                       [-0.87173304301691801, 0, 0, 0],
                       [-0.90338057013044082, 0.054180672388095326, 0, 0],
                       [0.24212380706095346, -1.2232505839045147, 0.54526025533510214, 0]])
ROS_B = np.array([0.24212380706095346, -1.2232505839045147, 1.5452602553351020, ROS_GAMMA])
ROS_B_HAT = np.array([0.37810903145819369, -0.096042292212423178, 0.5, 0.2179332607542295])
ROS_ORDER = 3


def rosenbrock_step(f: ca.Function, name: str) -> ca.Function:
    """``(x, h, *args) -> (x_next, error)``: one ROS34PW2 step, all SX.

    Stages ``(I - h gamma J) k_i = h f(x + sum_j alpha_ij k_j) + h J sum_j gamma_ij k_j``,
    ``x_next = x + sum_i b_i k_i``, ``error = sum_i (b_i - b_hat_i) k_i``, with the exact
    Jacobian ``J`` from CasADi's automatic differentiation.
    """
    n = f.size1_in(0)
    arg_names, args = _args_like(f)
    x, h = ca.SX.sym("x", n), ca.SX.sym("h")
    f0 = f(x, *args)
    J = ca.jacobian(f0, x)
    W_inv = ca.inv(ca.SX.eye(n) - h * ROS_GAMMA * J)
    k: list[ca.SX] = []
    for i in range(4):
        x_i = x + sum((ROS_ALPHA[i, j] * k[j] for j in range(i) if ROS_ALPHA[i, j]), ca.SX.zeros(n))
        f_i = f0 if i == 0 else f(x_i, *args)
        coupling = sum((ROS_GAMMAS[i, j] * k[j] for j in range(i)), ca.SX.zeros(n))
        k.append(ca.mtimes(W_inv, h * f_i + h * ca.mtimes(J, coupling)))
    x_next = x + sum(ROS_B[i] * k[i] for i in range(4))
    error = sum((ROS_B[i] - ROS_B_HAT[i]) * k[i] for i in range(4))
    return ca.Function(name, [x, h, *args], [ca.cse(x_next), ca.cse(error)],
                       ["x", "h", *arg_names], ["x_next", "error"])


def adaptive_attempt(step: ca.Function, order: int, name: str) -> ca.Function:
    """One attempt of an error-controlled step, as a pure function for ``mapaccum``.

    ``(s, t_end, dt_out, tol, *args) -> (s_next, on_grid)`` with ``s = [t, h, x]``. The step
    is clipped to the next output time ``k dt_out`` (and ``t_end``), accepted when the
    scaled error ``max |err| / (atol + rtol max(|x|, |x_next|)) <= 1``, the result is finite
    and (for steps that report one) the last Newton update is below ``1e-8 (1 + |x|)``; the
    next ``h`` is ``h (0.9 / err)^(1/(order+1))`` within ``[0.2 h, 4 h]``. ``on_grid`` is 1
    when the attempt was accepted and landed on an output time.
    """
    sym = ca.MX.sym if step.is_a("MXFunction") else ca.SX.sym
    n = step.size1_in(0)
    arg_names, args = _args_like(step, sym, first=2)
    s = sym("s", 2 + n)
    t_end, dt_out, tol = sym("t_end"), sym("dt_out"), sym("tol", 2)
    t, h, x = s[0], s[1], s[2:]
    t_grid = (ca.floor(t / dt_out + 1e-7) + 1) * dt_out
    t_stop = ca.fmin(t_grid, t_end)
    remaining = t_stop - t
    lands = h >= remaining - 1e-9 * dt_out  # snap: never leave a sliver before an output time
    h_try = ca.if_else(lands, remaining, h)
    outs = step(x, h_try, *args)
    packed = ca.vertcat(*outs)
    if sym is ca.MX:  # finished runs (h_try = 0) skip the step: a short-circuit branch
        packed = ca.if_else(h_try > 0, packed, ca.vertcat(x, ca.MX.zeros(packed.numel() - n)), True)
    x_new, err = packed[:n], packed[n:2 * n]
    newton = [packed[2 * n]] if len(outs) > 2 else []
    scale = tol[1] + tol[0] * ca.fmax(ca.fabs(x), ca.fabs(x_new))
    e = ca.mmax(ca.fabs(err) / scale)
    converged = ca.mmax(ca.fabs(x_new)) < 1e12  # false for NaN as well
    if newton:
        converged = ca.logic_and(converged, newton[0] <= 1e-8 * (1 + ca.mmax(ca.fabs(x_new))))
    ok = ca.logic_and(ca.logic_and(e <= 1, converged), h_try > 0)
    grow = ca.fmin(4.0, ca.fmax(0.2, 0.9 * e ** (-1.0 / (order + 1))))
    factor = ca.if_else(converged, grow, 0.25)
    h_next = ca.if_else(ok, ca.if_else(h_try < h, h, h_try * factor), h_try * factor)
    h_next = ca.if_else(h_try > 0, h_next, h)  # finished: keep h
    t_next = ca.if_else(ok, ca.if_else(lands, t_stop, t + h_try), t)
    s_next = ca.vertcat(t_next, h_next, ca.if_else(ok, x_new, x))
    on_grid = ca.logic_and(ok, lands)
    return ca.Function(name, [s, t_end, dt_out, tol, *args], [s_next, on_grid],
                       ["s", "t_end", "dt_out", "tol", *arg_names], ["s_next", "on_grid"])
