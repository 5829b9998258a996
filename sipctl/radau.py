"""The integrator of every closed loop: Radau IIA steps and whole-trajectory drivers as CasADi graphs.

One definition serves the generated library and the runtime. ``derive/codegen.py`` calls
:func:`build_drivers` for each controller's closed loop and emits the result as C and as
serialised functions; the runtime can call the same function on a closed loop of its own (a
user's control law as a CasADi expression) and compile or serialise the result. This module
needs CasADi and NumPy only (no SymPy, nothing from ``derive/``).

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
ATTEMPTS = 250  # adaptive step attempts per `integrate_radau_<name>` call
BATCH_SIZE = 64  # trajectories per `integrate_batch_<name>` call
BATCH_THREADS = 2
XDOT_INPUTS = ("x", "q_d", "params", "gains", "model")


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
    - ``adaptive_name``: ``(x, h, *args) -> (x_next, error, newton_update, stages)`` with the
      embedded error estimate of Hairer & Wanner's RADAU5 (also SciPy's ``Radau``):
      ``(MU/h I - J)^-1 (f(x) + sum_i E_i Z_i / h)``, the local error of a third-order
      companion, filtered for stiffness; ``stages`` are the increments ``Z_i`` at ``c_i h``,
      which define the collocation polynomial (dense output, ``sipctl.simulate``).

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
    adaptive = ca.Function(adaptive_name, [x, h, *args], [x_next, error, update, Z], names_in,
                           ["x_next", "error", "newton_update", "stages"])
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



def adaptive_attempt(step: ca.Function, order: int, name: str) -> ca.Function:
    """One attempt of an error-controlled step, as a pure function for ``mapaccum``.

    ``(s, t_end, tol, *args) -> (s_next, record)`` with ``s = [t, h, x]``. The step is
    clipped to ``t_end``, accepted when the scaled error
    ``max |err| / (atol + rtol max(|x|, |x_next|)) <= 1``, the result is finite and the last
    Newton update is below ``1e-8 (1 + |x|)``; the next ``h`` is
    ``h (0.9 / err)^(1/(order+1))`` within ``[0.2 h, 4 h]`` (``0.25 h`` after a failed Newton
    solve). ``record = [accepted, t, h, stages]`` lets the caller evaluate the collocation
    polynomial at any output time inside accepted steps (dense output), so steps are never
    shortened for the output grid.
    """
    sym = ca.MX.sym if step.is_a("MXFunction") else ca.SX.sym
    n = step.size1_in(0)
    arg_names, args = _args_like(step, sym, first=2)
    s = sym("s", 2 + n)
    t_end, tol = sym("t_end"), sym("tol", 2)
    t, h, x = s[0], s[1], s[2:]
    remaining = t_end - t
    lands = h >= remaining * (1 - 1e-12)  # the last step ends exactly at t_end
    h_try = ca.if_else(lands, remaining, h)
    outs = step(x, h_try, *args)
    packed = ca.vertcat(*outs)
    if sym is ca.MX:  # finished runs (h_try = 0) skip the step: a short-circuit branch
        packed = ca.if_else(h_try > 0, packed, ca.vertcat(x, ca.MX.zeros(packed.numel() - n)), True)
    x_new, err, newton, stages = packed[:n], packed[n:2 * n], packed[2 * n], packed[2 * n + 1:]
    scale = tol[1] + tol[0] * ca.fmax(ca.fabs(x), ca.fabs(x_new))
    e = ca.mmax(ca.fabs(err) / scale)
    converged = ca.logic_and(ca.mmax(ca.fabs(x_new)) < 1e12,  # false for NaN as well
                             newton <= 1e-8 * (1 + ca.mmax(ca.fabs(x_new))))
    ok = ca.logic_and(ca.logic_and(e <= 1, converged), h_try > 0)
    grow = ca.fmin(4.0, ca.fmax(0.2, 0.9 * e ** (-1.0 / (order + 1))))
    factor = ca.if_else(converged, grow, 0.25)
    h_next = ca.if_else(ok, ca.if_else(h_try < h, h, h_try * factor), h_try * factor)
    h_next = ca.if_else(h_try > 0, h_next, h)  # finished: keep h
    t_next = ca.if_else(ok, ca.if_else(lands, t_end, t + h_try), t)
    s_next = ca.vertcat(t_next, h_next, ca.if_else(ok, x_new, x))
    record = ca.vertcat(ok, t, h_try, stages)
    return ca.Function(name, [s, t_end, tol, *args], [s_next, record],
                       ["s", "t_end", "tol", *arg_names], ["s_next", "record"])


def _integrate(attempt: ca.Function, name: str) -> ca.Function:
    """``ATTEMPTS`` adaptive attempts in one C call: ``s = [t, h, x]`` after each, and each
    attempt's record ``[accepted, t, h, stages]`` for dense output."""
    s0 = ca.MX.sym("s0", attempt.size1_in(0))
    fixed = [ca.MX.sym(attempt.name_in(i), attempt.sparsity_in(i)) for i in range(1, attempt.n_in())]
    acc = attempt.mapaccum(f"{name}_attempts", ATTEMPTS, [0], [0])
    S, records = acc(s0, *[ca.repmat(v, 1, ATTEMPTS) for v in fixed])
    return ca.Function(name, [s0, *fixed], [S, records],
                       ["s0", *[attempt.name_in(i) for i in range(1, attempt.n_in())]],
                       ["S", "records"])


def _rename(f: ca.Function, name: str) -> ca.Function:
    args = f.mx_in()
    return ca.Function(name, args, f.call(args), f.name_in(), f.name_out())


def build_drivers(xdot: ca.Function, name: str) -> dict[str, ca.Function]:
    """Every integrator function of one closed loop, as the generated library has them.

    ``xdot`` is the closed loop ``(x, q_d, params, gains, model) -> xdot`` (an SX or MX
    function; ``x`` has 4 entries ``[theta0, theta1, dtheta0, dtheta1]``, ``q_d`` 2,
    ``params`` and ``model`` 6, ``gains`` any number). Returns, keyed by function name:

    - ``radau_<name>``: ``(x, h, q_d, params, gains, model) -> (x_next, newton_update)``;
    - ``radau_adaptive_<name>``: the same step with ``error`` and ``stages`` as well;
    - ``rk4_<name>``: ``(x, h, ...) -> (x_next, 0)``;
    - ``integrate_radau_<name>``: ``(s0, t_end, tol, q_d, params, gains, model) -> (S, records)``,
      ``ATTEMPTS`` error-controlled attempts from ``s0 = [t, h, x]`` (``tol = [rtol, atol]``);
      ``S`` holds ``s`` after each attempt, ``records`` each attempt's
      ``[accepted, t, h, stages]`` for dense output (``sipctl.simulate.dense_output``);
    - ``integrate_batch_<name>``: ``integrate_radau_<name>`` mapped over ``BATCH_SIZE``
      columns on ``BATCH_THREADS`` threads.

    ``sipctl.simulate`` and ``sipctl.pool`` drive exactly these signatures.
    """
    names = tuple(xdot.name_in(i) for i in range(xdot.n_in()))
    if names != XDOT_INPUTS or xdot.size1_in(0) != 4 or xdot.n_out() != 1:
        raise ValueError(f"xdot must be (x[4], q_d, params, gains, model) -> xdot, got {names}")
    radau, adaptive = radau_steps(xdot, f"radau_{name}", f"radau_adaptive_{name}")
    rk4 = rk4_step(xdot, f"rk4_{name}")
    driver = _integrate(adaptive_attempt(adaptive, 3, f"radau_attempt_{name}"), f"integrate_radau_{name}")
    batch = _rename(driver.map(BATCH_SIZE, "thread", BATCH_THREADS), f"integrate_batch_{name}")
    return {f.name(): f for f in (radau, adaptive, rk4, driver, batch)}
