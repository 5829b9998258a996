"""The integrator of every closed loop: Radau IIA steps and whole-trajectory drivers as CasADi graphs.

One definition serves the generated library and the runtime. ``derive/codegen.py`` calls
:func:`build_drivers` for each controller's closed loop and emits the result as C and as
serialised functions; the runtime can call the same function on a closed loop of its own (a
user's control law as a CasADi expression) and compile or serialise the result. This module
needs CasADi and NumPy only (no SymPy, nothing from ``derive/``).

The closed loop is stiff (docs/model.md: eigenvalues of several hundred 1/s next to 0.1 1/s):
the default step is the 3-stage Radau IIA collocation method (order 5, L-stable, stiffly
accurate), solved by simplified Newton iterations with the exact Jacobian at the start of
the step, a fixed number of times. The step also returns the size of the last Newton
update, so the runtime can tell a converged step from a failed one. An explicit RK4 step is
emitted too, as the naive comparison.
"""

from __future__ import annotations

from functools import cache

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
# The functions every controller ``c`` has, by role, each named ``<role>_<c>``: its law and closed
# loop (derive/codegen.py; sipctl.laws for a law of one's own) and what build_drivers makes.
ROLES = ("ctrl", "closed_loop", "xdot", "closed_loop_jacobian", "radau", "radau_adaptive", "rk4",
         "integrate_radau", "integrate_batch")


def function_names(name: str) -> dict[str, str]:
    """``{role: "<role>_<name>"}`` for every role of :data:`ROLES`: the functions of controller
    ``name``, as ``generated/`` names them and as a law of one's own is built."""
    return {role: f"{role}_{name}" for role in ROLES}


def _args_like(fn: ca.Function, sym=ca.SX.sym, first: int = 1) -> tuple[list[str], list]:
    """Names and fresh symbols for the inputs of ``fn`` from index ``first`` on (the
    arguments a step passes through unchanged)."""
    idx = range(first, fn.n_in())
    return [fn.name_in(i) for i in idx], [sym(fn.name_in(i), fn.sparsity_in(i)) for i in idx]


RADAU_E = np.array([-13 - 7 * SQ6, -13 + 7 * SQ6, -1]) / 3  # embedded error weights
RADAU_MU = 3 + 3 ** (2 / 3) - 3 ** (1 / 3)  # the real eigenvalue of RADAU_A^-1


def radau_steps(f: ca.Function, name: str, adaptive_name: str, newton_iterations: int = NEWTON_ITERATIONS,
                fj: ca.Function | None = None) -> tuple[ca.Function, ca.Function]:
    """Two views of one Radau IIA step of fixed size for autonomous ``xdot = f(x, *args)``:

    - ``name``: ``(x, h, *args) -> (x_next, newton_update)``, for fixed steps;
    - ``adaptive_name``: ``(x, h, *args) -> (x_next, error, newton_update, stages)`` with the
      embedded error estimate of Hairer & Wanner's RADAU5 (also SciPy's ``Radau``):
      ``(MU/h I - J)^-1 (f(x) + sum_i E_i Z_i / h)``, the local error of a third-order
      companion, filtered for stiffness; ``stages`` are the increments ``Z_i`` at ``c_i h``,
      which define the collocation polynomial (dense output, ``sipctl.simulation``).

    ``newton_iterations`` simplified-Newton iterations from the explicit predictor
    ``Z_i = c_i h f(x)``, with the exact Jacobian at ``x`` and the same eigenbasis solves as
    the driver (:func:`radau5_attempt`); ``newton_update`` is the last update's max norm.
    ``f`` may be an SX or an MX function (it is called, never expanded).
    """
    n = f.size1_in(0)
    k = _kernels()
    fj = fj or _jacobian_function(f, f"{name}_jacobian")
    arg_names, args = _args_like(f, ca.MX.sym)
    x, h = ca.MX.sym("x", n), ca.MX.sym("h")
    f0, jac = fj(x, *args)
    W = k["eigen"](ca.vertcat(*[RADAU_C[i] * h * f0 for i in range(3)]))  # explicit predictor
    update = ca.MX(0)
    for _ in range(newton_iterations):
        Z = k["stages"](W)
        F = ca.vertcat(*[f(x + Z[i * n:(i + 1) * n], *args) for i in range(3)])
        dW, _ = k["newton"](h, jac, W, F, ca.DM.ones(n))
        W = W + dW
        update = ca.norm_inf(k["stages"](dW))
    Z = k["stages"](W)
    x_next = x + Z[2 * n:]
    error = k["error"](h, jac, f0, Z)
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


def switched(name: str, rules: list[ca.Function], box: tuple[float, float]) -> ca.Function:
    """``rules[0]`` (the inner quadrature rule) where ``|theta0| <= box[0]`` and
    ``|theta1| <= box[1]`` (the first input's first two entries), ``rules[1]`` elsewhere: one
    CasADi Switch, so only one of the two runs. Both rules take the same inputs and give the
    same outputs (names from ``rules[0]``). ``derive/codegen.py`` builds the generated
    functions with it, :mod:`sipctl.laws` a user's law."""
    f = rules[0]
    args = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    inside = ca.logic_and(ca.fabs(args[0][0]) <= box[0], ca.fabs(args[0][1]) <= box[1])
    switch = ca.Function.if_else(f"{name}_switch", rules[0], rules[1])
    return ca.Function(name, args, switch.call([inside, *args]), f.name_in(), f.name_out())


def build_drivers(xdot: ca.Function, name: str,
                  jacobian: ca.Function | None = None) -> dict[str, ca.Function]:
    """Every integrator function of one closed loop, as the generated library has them.

    ``xdot`` is the closed loop ``(x, q_d, params, gains, model) -> xdot`` (an SX or MX
    function with inputs of these names; ``x = [theta0, theta1, dtheta0, dtheta1]``, ``q_d`` 2
    entries, ``params`` and ``model`` the model's parameters (plant and controller's model,
    ``[m, l, D, g, beta, k, tau_max]``), ``gains`` any number), in mechanical second-order
    form: ``xdot[:2] == x[2:]``.
    Returns, keyed by function name:

    - ``xdot_<name>``: ``xdot`` itself, and ``closed_loop_jacobian_<name>``:
      ``(x, q_d, params, gains, model) -> (f, jac)`` with ``f = xdot`` and ``jac = d qdd / dx``
      (2 x 4): ``jacobian`` if given (named so), else CasADi's AD of ``xdot``;
    - ``radau_<name>``: ``(x, h, q_d, params, gains, model) -> (x_next, newton_update)``, one
      fixed step; ``radau_adaptive_<name>``: the same step with ``error`` and ``stages``;
    - ``rk4_<name>``: ``(x, h, ...) -> (x_next, 0)``;
    - ``integrate_radau_<name>``: ``(s0, t_end, tol, q_d, params, gains, model) -> (S, records)``,
      ``ATTEMPTS`` error-controlled attempts (:func:`radau5_attempt`) from
      ``s0 = initial_state(t, h, x)`` with ``tol = [rtol, atol]``: ``S`` (``STATE_SIZE`` x
      ``ATTEMPTS``) holds the state after each attempt, ``records`` each attempt's
      :data:`RECORD` (dense output: ``sipctl.simulation.generated_radau.dense_output``);
    - ``integrate_batch_<name>``: ``integrate_radau_<name>`` mapped over ``BATCH_SIZE``
      columns on ``BATCH_THREADS`` threads.

    ``sipctl.simulation`` and ``sipctl.simulation.pool`` drive exactly these signatures. To run a closed
    loop built at run time, pass the returned functions to ``casadi.CodeGenerator`` and load
    the compiled library with ``casadi.external`` (or call them as they are: CasADi's virtual
    machine, slower).
    """
    names = tuple(xdot.name_in(i) for i in range(xdot.n_in()))
    if names != XDOT_INPUTS or xdot.size1_in(0) != 4 or xdot.n_out() != 1:
        raise ValueError(f"xdot must be (x[4], q_d, params, gains, model) -> xdot, got {names}")
    probe = np.array([0.3, -0.7, 1.1, -1.9])
    sample = [probe, *[np.full(xdot.size1_in(i), 0.5) for i in range(1, xdot.n_in())]]
    if not np.allclose(np.array(xdot.call(sample)[0]).ravel()[:2], probe[2:]):
        raise ValueError("xdot must be in second-order form: xdot[:2] == x[2:]")
    if xdot.name() != f"xdot_{name}":
        xdot = _rename(xdot, f"xdot_{name}")
    fj = jacobian if jacobian is not None else _jacobian_function(xdot, f"closed_loop_jacobian_{name}")
    if fj.name() != f"closed_loop_jacobian_{name}":
        fj = _rename(fj, f"closed_loop_jacobian_{name}")
    radau, adaptive = radau_steps(xdot, f"radau_{name}", f"radau_adaptive_{name}", fj=fj)
    rk4 = rk4_step(xdot, f"rk4_{name}")
    driver = _integrate(radau5_attempt(xdot, f"radau_attempt_{name}", fj), f"integrate_radau_{name}")
    batch = _rename(driver.map(BATCH_SIZE, "thread", BATCH_THREADS), f"integrate_batch_{name}")
    return {f.name(): f for f in (xdot, fj, radau, adaptive, rk4, driver, batch)}


# --- The whole-trajectory driver: RADAU5's strategy in generated code ------------------------
#
# Hairer & Wanner (Solving ODEs II, Sec. IV.8, and their RADAU5 code; SciPy's ``Radau`` follows
# the same design): the collocation system is solved by simplified Newton iterations in the
# eigenbasis of A^-1 (one real and one complex linear system of the size of the state instead
# of one of three times its size), started from the previous step's collocation polynomial,
# stopped as soon as the contraction estimate says the iterate is within ``fnewt`` of the
# solution, and given up early when it says it will not get there. The Jacobian is kept across
# steps while Newton converges fast (theta <= THET) and recomputed at the new point otherwise,
# or after a failed solve or a rejected step with an old Jacobian. Every closed loop here is in
# mechanical second-order form, ``xdot = [dq, qdd(x)]``, so ``J = [[0, I], [A21, A22]]`` and
# ``(g I - J) y = r`` reduces to the 2 x 2 system ``(g^2 I - g A22 - A21) y_q = r_dq + (g I - A22) r_q``
# (``y_dq = g y_q - r_q``), solved in closed form, real or complex ``g``.

def _solve3(M: list[list[complex]], b: list[complex]) -> list[complex]:
    """Cramer's rule for 3 x 3 (plain Python floats: the same digits on every machine)."""
    def det(m):
        return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
    d = det(M)
    return [det([[b[r] if c == j else M[r][c] for c in range(3)] for r in range(3)]) / d for j in range(3)]


def _eigenbasis() -> tuple[np.ndarray, np.ndarray, float, complex]:
    """``T`` with ``T^-1 A^-1 T = [[mu, 0, 0], [0, a, b], [0, -b, a]]``, ``T^-1``, the real
    eigenvalue ``mu`` and the complex one ``a + i b`` (b > 0) of ``A^-1`` (closed forms)."""
    mu = 3 + 3 ** (2 / 3) - 3 ** (1 / 3)
    lam = complex(3 + 0.5 * (3 ** (1 / 3) - 3 ** (2 / 3)), 0.5 * (3 ** (5 / 6) + 3 ** (7 / 6)))
    A = [[complex(v) for v in row] for row in RADAU_A.tolist()]

    def eigvec(ev: complex) -> list[complex]:  # A v = v / ev with v[2] = 1
        M = [[A[r][c] - (1 / ev if r == c else 0) for c in range(2)] for r in range(2)]
        b = [-A[0][2], -A[1][2]]
        d = M[0][0] * M[1][1] - M[0][1] * M[1][0]
        return [(b[0] * M[1][1] - M[0][1] * b[1]) / d, (M[0][0] * b[1] - b[0] * M[1][0]) / d, 1.0]

    vr, vc = eigvec(complex(mu)), eigvec(lam)
    T = [[vr[r].real, vc[r].real, vc[r].imag] for r in range(3)]
    TI = [_solve3([[complex(v) for v in row] for row in T], [1.0 if r == j else 0.0 for r in range(3)])
          for j in range(3)]  # columns of T^-1
    return (np.array(T), np.array([[TI[j][r].real for j in range(3)] for r in range(3)]), mu, lam)


RADAU_T, RADAU_TI, _MU_REAL, _MU_COMPLEX = _eigenbasis()
NEWTON_MAX_ITERATIONS = 7  # RADAU5's NIT
NEWTON_TOL = 1.0  # fnewt = max(10 eps / rtol, min(0.03, NEWTON_TOL rtol^0.5)), RADAU5's and SciPy's
THET = 0.001  # keep the Jacobian while the contraction factor theta stays below this (RADAU5)
SAFE, FAC_MIN, FAC_MAX = 0.9, 0.2, 8.0  # step-size factor limits (RADAU5's FACL = 5, FACR = 1/8)
N_STATE = 4
# s = [t, h, x, memory]: what one attempt hands the next (all zeros = nothing known yet)
MEMORY = {"ready": 1, "jac_current": 1, "f0": N_STATE, "jac": 2 * N_STATE, "have_poly": 1,
          "poly": 3 * N_STATE, "h_poly": 1, "faccon": 1, "accepted": 1, "h_acc": 1, "err_acc": 1,
          "rejected": 1}
RECORD = ("accepted", "t", "h", *[f"Z{i}_{j}" for i in range(3) for j in range(N_STATE)],
          "newton_iterations", "rhs_evaluations", "jacobians")


def _layout() -> dict[str, slice]:
    out, i = {"t": slice(0, 1), "h": slice(1, 2), "x": slice(2, 2 + N_STATE)}, 2 + N_STATE
    for key, size in MEMORY.items():
        out[key] = slice(i, i + size)
        i += size
    return out


STATE_LAYOUT = _layout()
STATE_SIZE = 2 + N_STATE + sum(MEMORY.values())


def initial_state(t: float, h: float, x) -> np.ndarray:
    """``s0`` for ``integrate_radau_<name>``: ``[t, h, x]`` and an empty memory."""
    s = np.zeros(STATE_SIZE)
    s[0], s[1], s[2:2 + N_STATE] = t, h, x
    return s


def restart(s: np.ndarray) -> np.ndarray:
    """``s`` for a right-hand side that changed discontinuously at ``t`` (a newly held torque,
    ``--control-rate``): ``f`` and the Jacobian are evaluated afresh and the predictor from
    the last collocation polynomial is dropped; ``t``, ``h``, ``x`` and the step-size
    controller's history are kept."""
    s = np.array(s, dtype=float)
    s[STATE_LAYOUT["ready"]] = 0.0
    s[STATE_LAYOUT["have_poly"]] = 0.0
    return s


class _Cx:
    """A complex number of SX expressions (CasADi has no complex type)."""

    def __init__(self, re, im=0.0):
        self.re, self.im = re, im

    def __add__(self, o):
        o = o if isinstance(o, _Cx) else _Cx(o)
        return _Cx(self.re + o.re, self.im + o.im)

    def __sub__(self, o):
        o = o if isinstance(o, _Cx) else _Cx(o)
        return _Cx(self.re - o.re, self.im - o.im)

    def __mul__(self, o):
        o = o if isinstance(o, _Cx) else _Cx(o)
        return _Cx(self.re * o.re - self.im * o.im, self.re * o.im + self.im * o.re)

    def __truediv__(self, o):
        o = o if isinstance(o, _Cx) else _Cx(o)
        d = o.re * o.re + o.im * o.im
        return _Cx((self.re * o.re + self.im * o.im) / d, (self.im * o.re - self.re * o.im) / d)


def _shifted_solve(g: _Cx, jac: ca.SX, r: list[_Cx]) -> list[_Cx]:
    """``y = (g I - J)^-1 r`` for ``J = [[0, I], [A21, A22]]`` (``jac = [A21, A22]``, 2 x 4)."""
    a21 = [[_Cx(jac[i, j]) for j in range(2)] for i in range(2)]
    a22 = [[_Cx(jac[i, 2 + j]) for j in range(2)] for i in range(2)]
    g2 = g * g
    S = [[(g2 if i == j else _Cx(0.0)) - g * a22[i][j] - a21[i][j] for j in range(2)] for i in range(2)]
    rhs = [r[2 + i] + g * r[i] - a22[i][0] * r[0] - a22[i][1] * r[1] for i in range(2)]
    det = S[0][0] * S[1][1] - S[0][1] * S[1][0]
    yq = [(S[1][1] * rhs[0] - S[0][1] * rhs[1]) / det, (S[0][0] * rhs[1] - S[1][0] * rhs[0]) / det]
    return [*yq, g * yq[0] - r[0], g * yq[1] - r[1]]


@cache
def _kernels() -> dict[str, ca.Function]:
    """The SX pieces of a step, shared by every closed loop (one copy in the generated code):
    the Newton update, the stage transforms, the error estimate, the predictor."""
    name = "radau5"
    n = N_STATE
    h, jac = ca.SX.sym("h"), ca.SX.sym("jac", 2, n)
    W, F, scale = ca.SX.sym("W", 3 * n), ca.SX.sym("F", 3 * n), ca.SX.sym("scale", n)
    # Newton update in the eigenbasis: dW = (h^-1 Lambda - J)^-1 (T^-1 F - h^-1 Lambda W)
    TF = [sum(RADAU_TI[i, k] * F[k * n:(k + 1) * n] for k in range(3)) for i in range(3)]
    Wi = [W[i * n:(i + 1) * n] for i in range(3)]
    g_real = _Cx(_MU_REAL / h)
    g_cx = _Cx(_MU_COMPLEX.real / h, -_MU_COMPLEX.imag / h)  # conj(lambda) / h
    r_real = [_Cx(TF[0][j] - g_real.re * Wi[0][j]) for j in range(n)]
    r_cx = [_Cx(TF[1][j], TF[2][j]) - g_cx * _Cx(Wi[1][j], Wi[2][j]) for j in range(n)]
    d0 = _shifted_solve(g_real, jac, r_real)
    dc = _shifted_solve(g_cx, jac, r_cx)
    dW = ca.vertcat(*[v.re for v in d0], *[v.re for v in dc], *[v.im for v in dc])
    dyno = ca.sqrt(ca.sumsqr(dW / ca.repmat(scale, 3, 1)) / (3 * n))
    newton = ca.Function(f"{name}_newton_update", [h, jac, W, F, scale], [ca.cse(dW), ca.cse(dyno)],
                         ["h", "jac", "W", "F", "scale"], ["dW", "norm"])
    Wz = ca.SX.sym("W", 3 * n)
    Z = ca.vertcat(*[sum(RADAU_T[i, k] * Wz[k * n:(k + 1) * n] for k in range(3)) for i in range(3)])
    stages = ca.Function(f"{name}_stages", [Wz], [Z], ["W"], ["Z"])
    Zs = ca.SX.sym("Z", 3 * n)
    W_of = ca.vertcat(*[sum(RADAU_TI[i, k] * Zs[k * n:(k + 1) * n] for k in range(3)) for i in range(3)])
    eigen = ca.Function(f"{name}_eigen", [Zs], [W_of], ["Z"], ["W"])
    # RADAU5's embedded error estimate: (MU/h I - J)^-1 (f + sum_i E_i Z_i / h)
    f = ca.SX.sym("f", n)
    v = f + sum(RADAU_E[i] * Zs[i * n:(i + 1) * n] for i in range(3)) / h
    y = _shifted_solve(g_real, jac, [_Cx(v[j]) for j in range(n)])
    error = ca.Function(f"{name}_error", [h, jac, f, Zs], [ca.cse(ca.vertcat(*[c.re for c in y]))],
                        ["h", "jac", "f", "Z"], ["error"])
    # predictor: the last accepted step's collocation polynomial at t + c_i h (r = h / h_poly)
    rr = ca.SX.sym("r")
    Zp = ca.SX.sym("poly", 3 * n)
    rows = []
    for i in range(3):
        tau = 1 + RADAU_C[i] * rr
        w = [tau / RADAU_C[j] * np.prod([(tau - RADAU_C[m]) / (RADAU_C[j] - RADAU_C[m])
                                         for m in range(3) if m != j]) for j in range(3)]
        rows.append(sum(w[j] * Zp[j * n:(j + 1) * n] for j in range(3)) - Zp[2 * n:])
    predictor = ca.Function(f"{name}_predictor", [Zp, rr], [ca.cse(ca.vertcat(*rows))], ["poly", "r"], ["Z0"])
    return {"newton": newton, "stages": stages, "eigen": eigen, "error": error, "predictor": predictor}


def _jacobian_function(xdot: ca.Function, name: str) -> ca.Function:
    """``(x, *args) -> (f, [A21, A22])``: the closed loop and the lower half of its Jacobian
    (``name`` is the function's own name)."""
    sym = ca.MX.sym if xdot.is_a("MXFunction") else ca.SX.sym
    arg_names, args = _args_like(xdot, sym)
    x = sym("x", N_STATE)
    f = xdot(x, *args)
    jac = ca.jacobian(f[2:], x)
    outs = [f, ca.densify(jac)]
    if sym is ca.SX.sym:
        outs = [ca.cse(o) for o in outs]
    return ca.Function(name, [x, *args], outs, ["x", *arg_names], ["f", "jac"])


def _newton_iteration(xdot: ca.Function, k: dict, name: str) -> ca.Function:
    """One simplified-Newton iteration with RADAU5's convergence logic, as a pure function of
    the carry ``c = [W (12), dyn_old, thq_old, theta, faccon, iterations, status, h_factor]``;
    status 0 running, 1 converged, 2 failed (halve h; new Jacobian if it is old), 3 too slow
    (shrink h by ``h_factor``, keep the Jacobian)."""
    n = N_STATE
    _, args = _args_like(xdot, ca.MX.sym)
    x, h, jac = ca.MX.sym("x", n), ca.MX.sym("h"), ca.MX.sym("jac", 2, n)
    scale, fnewt, c = ca.MX.sym("scale", n), ca.MX.sym("fnewt"), ca.MX.sym("c", 3 * n + 7)
    W, dyn_old, thq_old, theta, faccon, iters = c[:3 * n], c[3 * n], c[3 * n + 1], c[3 * n + 2], \
        c[3 * n + 3], c[3 * n + 4]
    Z = k["stages"](W)
    F = ca.vertcat(*[xdot(x + Z[i * n:(i + 1) * n], *args) for i in range(3)])
    dW, dyno = k["newton"](h, jac, W, F, scale)
    finite = dyno < 1e300  # false for NaN and inf
    later = iters >= 1
    thq = dyno / dyn_old
    theta_new = ca.if_else(later, ca.if_else(iters < 1.5, thq, ca.sqrt(thq * thq_old)), theta)
    diverging = ca.logic_and(later, theta_new >= 0.99)
    faccon_new = ca.if_else(ca.logic_and(later, theta_new < 0.99), theta_new / (1 - theta_new), faccon)
    remaining = NEWTON_MAX_ITERATIONS - 1 - iters
    dyth = faccon_new * dyno * theta_new ** remaining / fnewt
    slow = ca.logic_and(ca.logic_and(later, theta_new < 0.99), dyth >= 1)
    q_newt = ca.fmax(1e-4, ca.fmin(20.0, dyth))
    slow_factor = 0.8 * q_newt ** (-1.0 / (4.0 + remaining))
    done = iters + 1
    converged = faccon_new * dyno <= fnewt
    failed = ca.logic_or(ca.logic_not(finite), diverging)
    status = ca.if_else(failed, 2, ca.if_else(slow, 3, ca.if_else(converged, 1, ca.if_else(
        done >= NEWTON_MAX_ITERATIONS, 2, 0))))
    h_factor = ca.if_else(status == 3, slow_factor, 0.5)
    W_new = ca.if_else(ca.logic_or(failed, slow), W, W + dW)
    c_new = ca.vertcat(W_new, ca.fmax(dyno, 1e-16), ca.if_else(later, thq, thq_old), theta_new,
                       faccon_new, done, status, h_factor)
    return ca.Function(f"{name}_newton_iteration", [c, x, h, jac, scale, fnewt, *args], [c_new])


def radau5_attempt(xdot: ca.Function, name: str, fj: ca.Function | None = None) -> ca.Function:
    """One attempt of RADAU5's error-controlled step, as a pure function for ``mapaccum``.

    ``(s, t_end, tol, *args) -> (s_next, record)`` with ``s = [t, h, x, memory]``
    (:data:`STATE_LAYOUT`; an all-zero memory means "nothing known": the first attempt
    evaluates ``f`` and the Jacobian). The step ``h`` is clipped to land on ``t_end``. The
    Newton iteration starts from the last accepted step's collocation polynomial and runs at
    most :data:`NEWTON_MAX_ITERATIONS` times, stopping when
    ``faccon |dW| <= fnewt = max(10 eps / rtol, min(0.03, rtol^0.5))`` (scaled RMS norm). The
    step is accepted when RADAU5's error estimate, in the RMS norm scaled by
    ``atol + rtol max(|x|, |x_next|)``, is at most 1 (after the first and every rejected step,
    the estimate is refined once with one more evaluation of ``f``, as RADAU5 does); the next
    ``h`` follows RADAU5's rule, ``h / max(1/8, min(5, err^(1/4) / fac))`` with Gustafsson's
    predictive controller, never larger right after a rejection. ``record`` (:data:`RECORD`) is
    ``[accepted, t, h, stages Z, newton iterations, f evaluations, Jacobians]``: the stages
    give the collocation polynomial (dense output), the counts the cost.
    """
    n, L = N_STATE, STATE_LAYOUT
    k = _kernels()
    fj = fj or _jacobian_function(xdot, f"{name}_jacobian")
    iteration = _newton_iteration(xdot, k, name)
    arg_names, args = _args_like(xdot, ca.MX.sym)

    # the body of an attempt, as a function (skipped entirely once the run is finished)
    sb, hb, lb = ca.MX.sym("s", STATE_SIZE), ca.MX.sym("h_try"), ca.MX.sym("lands")
    tb, tolb = ca.MX.sym("t_end"), ca.MX.sym("tol", 2)
    g = {key: sb[sl] for key, sl in L.items()}
    xb = g["x"]
    rt, at = tolb[0], tolb[1]
    ready = g["ready"] > 0.5
    # f and the Jacobian at x: from the memory, or evaluated (first attempt, or an old Jacobian failed)
    xs, f_old, jac_old = ca.MX.sym("x", n), ca.MX.sym("f", n), ca.MX.sym("jac", 2 * n)
    fresh = _choose(f"{name}_start", [xs, f_old, jac_old, *args], [f_old, jac_old],
                    [ca.vec(o) for o in fj(xs, *args)]).call([ready, xb, g["f0"], g["jac"], *args])
    f0, jac_vec = fresh
    jac = ca.reshape(jac_vec, 2, n)
    jac_current = ca.if_else(ready, g["jac_current"], 1)
    n_jac = ca.if_else(ready, 0, 1)
    n_rhs = ca.if_else(ready, 0, 1)
    scale = at + rt * ca.fabs(xb)
    fnewt = ca.fmax(10 * 2.22e-16 / rt, ca.fmin(0.03, NEWTON_TOL * ca.sqrt(rt)))
    have_poly = g["have_poly"] > 0.5
    r_poly = hb / ca.fmax(g["h_poly"], 1e-300)
    Z0 = ca.if_else(have_poly, k["predictor"](g["poly"], r_poly), ca.MX.zeros(3 * n))
    faccon0 = ca.if_else(have_poly, ca.fmax(g["faccon"], 2.22e-16) ** 0.8, 1.0)
    c = ca.vertcat(k["eigen"](Z0), 1.0, 1.0, THET, faccon0, 0, 0, 0.5)
    fixed = [xb, hb, jac, scale, fnewt, *args]
    c = iteration(c, *fixed)
    cs = ca.MX.sym("c", c.sparsity())
    fixed_s = [ca.MX.sym(f"a{i}", v.sparsity()) for i, v in enumerate(fixed)]
    again = _choose(f"{name}_newton_next", [cs, *fixed_s], [iteration(cs, *fixed_s)], [cs])
    for _ in range(NEWTON_MAX_ITERATIONS - 1):  # early exit: later iterations run only while needed
        c = again.call([c[3 * n + 5] == 0, c, *fixed])[0]
    W, theta, faccon, iters, status, h_factor = c[:3 * n], c[3 * n + 2], c[3 * n + 3], c[3 * n + 4], \
        c[3 * n + 5], c[3 * n + 6]
    n_rhs = n_rhs + 3 * iters
    converged = status == 1
    Z = k["stages"](W)
    x_new = xb + Z[2 * n:]
    err_scale = at + rt * ca.fmax(ca.fabs(xb), ca.fabs(x_new))
    e_vec = k["error"](hb, jac, f0, Z)
    err = ca.sqrt(ca.sumsqr(e_vec / err_scale) / n)
    first_or_rejected = ca.logic_or(g["accepted"] < 0.5, g["rejected"] > 0.5)
    refine = ca.logic_and(ca.logic_and(converged, err >= 1), first_or_rejected)
    # RADAU5's second estimate after the first or a rejected step: one more f, at x + error
    named = (("x", xb), ("e", e_vec), ("Z", Z), ("h", hb), ("jac", jac), ("scale", err_scale),
             ("err", err))
    ins = [ca.MX.sym(v, e.sparsity()) for v, e in named]
    e_refined = k["error"](ins[3], ins[4], xdot(ins[0] + ins[1], *args), ins[2])
    refined = ca.sqrt(ca.sumsqr(e_refined / ins[5]) / n)
    err = _choose(f"{name}_refine", [*ins, *args], [refined], [ins[6]]).call(
        [refine, xb, e_vec, Z, hb, jac, err_scale, err, *args])[0]
    n_rhs = n_rhs + ca.if_else(refine, 1, 0)
    finite = ca.mmax(ca.fabs(x_new)) < 1e12  # false for NaN as well
    ok = ca.logic_and(ca.logic_and(converged, err <= 1), finite)

    # step size (RADAU5): fac from the Newton effort, Gustafsson's predictive controller
    err_c = ca.fmax(err, 1e-10)
    fac = ca.fmin(SAFE, SAFE * (1 + 2 * NEWTON_MAX_ITERATIONS) / (iters + 2 * NEWTON_MAX_ITERATIONS))
    quot = ca.fmax(1 / FAC_MAX, ca.fmin(1 / FAC_MIN, err_c ** 0.25 / fac))
    gus = g["h_acc"] / hb * (err_c ** 2 / ca.fmax(g["err_acc"], 1e-2)) ** 0.25 / SAFE
    gus = ca.fmax(1 / FAC_MAX, ca.fmin(1 / FAC_MIN, gus))
    quot_ok = ca.if_else(g["accepted"] > 0.5, ca.fmax(quot, gus), quot)
    h_ok = hb / quot_ok
    h_ok = ca.if_else(g["rejected"] > 0.5, ca.fmin(h_ok, hb), h_ok)
    h_ok = ca.if_else(lb, ca.fmax(h_ok, g["h"]), h_ok)  # a step clipped to t_end keeps h
    h_err = ca.if_else(g["accepted"] < 0.5, 0.1 * hb, hb / quot)
    h_next = ca.if_else(ok, h_ok, ca.if_else(converged, h_err, hb * h_factor))

    # after an accepted step: f at the new point, and a new Jacobian there unless Newton was fast
    new_jac = ca.logic_and(ok, theta > THET)
    which = ca.if_else(new_jac, 2, ca.if_else(ok, 1, 0))
    after = ca.Function.conditional(f"{name}_after", [
        ca.Function(f"{name}_keep", [xs, f_old, jac_old, *args], [f_old, jac_old]),
        ca.Function(f"{name}_rhs", [xs, f_old, jac_old, *args], [xdot(xs, *args), jac_old])],
        ca.Function(f"{name}_new_jacobian", [xs, f_old, jac_old, *args], [ca.vec(o) for o in fj(xs, *args)]))
    f_next, jac_next = after.call([which, x_new, f0, jac_vec, *args])
    n_rhs = n_rhs + ca.if_else(ok, 1, 0)
    n_jac = n_jac + ca.if_else(new_jac, 1, 0)
    # a failed solve or a rejected step with an old Jacobian: a new one at x next time
    stale = ca.logic_and(ca.logic_not(ok), ca.logic_and(status != 3, jac_current < 0.5))
    mem = {
        "ready": ca.if_else(stale, 0, 1),
        "jac_current": ca.if_else(ok, ca.if_else(new_jac, 1, 0), jac_current),
        "f0": f_next, "jac": jac_next,
        "have_poly": ca.if_else(ok, 1, g["have_poly"]),
        "poly": ca.if_else(ok, Z, g["poly"]), "h_poly": ca.if_else(ok, hb, g["h_poly"]),
        "faccon": faccon,
        "accepted": ca.if_else(ok, 1, g["accepted"]),
        "h_acc": ca.if_else(ok, hb, g["h_acc"]),
        "err_acc": ca.if_else(ok, ca.fmax(1e-2, err_c), g["err_acc"]),
        "rejected": ca.if_else(ok, 0, 1),
    }
    s_new = ca.vertcat(ca.if_else(ok, ca.if_else(lb, tb, g["t"] + hb), g["t"]), h_next,
                       ca.if_else(ok, x_new, xb), *[mem[key] for key in MEMORY])
    record = ca.vertcat(ok, g["t"], hb, Z, iters, n_rhs, n_jac)
    body_ins = [sb, hb, lb, tb, tolb, *args]
    run = _choose(f"{name}_step", body_ins, [s_new, record],
                  [sb, ca.MX.zeros(len(RECORD))])

    s, t_end, tol = ca.MX.sym("s", STATE_SIZE), ca.MX.sym("t_end"), ca.MX.sym("tol", 2)
    t, h = s[L["t"]], s[L["h"]]
    remaining = t_end - t
    lands = h >= remaining * (1 - 1e-12)  # the last step ends exactly at t_end
    h_try = ca.if_else(lands, remaining, h)
    s_next, rec = run.call([h_try > 0, s, h_try, lands, t_end, tol, *args])
    return ca.Function(name, [s, t_end, tol, *args], [s_next, rec],
                       ["s", "t_end", "tol", *arg_names], ["s_next", "record"])


def _choose(name: str, inputs: list, if_true: list, if_false: list) -> ca.Function:
    """``(cond, *inputs) -> if_true if cond else if_false`` as one Switch node: only the chosen
    branch is evaluated, and its inputs are passed in (not rebuilt from the graph's leaves, as
    ``if_else(..., short_circuit=True)`` would do with everything upstream)."""
    return ca.Function.if_else(name, ca.Function(f"{name}_yes", inputs, if_true),
                               ca.Function(f"{name}_no", inputs, if_false))
