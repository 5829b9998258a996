"""The open-loop optimal swing-up of eq. (1) by direct collocation (issue 20).

From ``x0 = (q0, dq0)`` to ``q_d`` at rest in a fixed time ``T``: ``N`` intervals of length
``h = T / N``, the torque constant on each (zero-order hold, as a sampled controller applies
it: ``control_interpolation = "zoh"``), the state collocated by the 3-stage Radau IIA method
(order 5, L-stable, so the plant's fast mode, about ``-474`` 1/s, cannot make it unstable; it
is not resolved either: see the shooting stage below) on the
generated forward dynamics (``sip_forward_dynamics_28_nodes``: the inner quadrature rule of the
generated integrators, so the state is kept inside that rule's box, ``|theta0| <= 5 pi``,
``|theta1| <= 10 pi``). The NLP goes to IPOPT (shipped with CasADi), with the exact Hessian of
CasADi's AD. Objectives: ``effort`` ``int tau^2 dt`` (exactly ``h sum tau_k^2`` under the
hold), ``l1`` ``int |tau| dt`` (by slack variables), or ``time`` (the shortest ``T`` for the
actuator's limit, which it needs).

Collocation alone is not exact to the plant: its degree-3 polynomials miss the fast mode's
transient at each torque step, and the open-loop plant's unstable pole (``+2.85`` 1/s at the
upright) amplifies any such error by about ``exp(2.85 T)``, so the collocation's optimum is
polished by direct multiple shooting on the same intervals, each integrated by CVODES (BDF,
``rtol = atol = 1e-10``) with its sensitivities, IPOPT with a limited-memory Hessian.

Every optimum is *verified*: its held torques are applied open loop to the plant, one interval
at a time, by the generated adaptive Radau IIA integrator (``rtol = atol = 1e-10``), and the
distance of the end state from ``(q_d, 0)`` is reported (``verify.end_error``), with each
interval re-simulated from its own node (``verify.max_interval_defect``: the transcription's
error, which the instability does not amplify); the *mesh check*
solves again on ``2 N`` intervals (warm-started from the first) and reports the change of the
objective (``mesh``).
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from sipctl import checks
from sipctl.errors import ParameterError
from sipctl.metrics import finite_or_none
from sipctl.model.catalogue import catalogue, controller, model
from sipctl.ocp.radau_iia import RADAU_A, RADAU_C, dynamics
from sipctl.params import PhysicalParams
from sipctl.simulation.divergence import DIVERGENCE_BOUND
from sipctl.sweeps import STUDY_CONTROLLERS

OBJECTIVES = ("effort", "l1", "time")
WARM_STARTS = ("line", *STUDY_CONTROLLERS)
SHOOTING_TOL = 1e-10  # CVODES's rtol = atol on each interval of the multiple shooting
INTERVALS = 50  # intervals of held torque, by default (CLI and API)
VERIFY_TOL = 1e-3  # max |x(T) - x_d| of the re-simulated optimum that counts as reaching q_d
CONTROL_INTERPOLATION = "zoh"


@dataclass
class OptimalResult:
    """An optimum: the grid, the states at its nodes, the held torques, and how it was had."""

    t: np.ndarray  # (N + 1,) the interval ends [s]
    x: np.ndarray  # (N + 1, n_x) the state there
    u: np.ndarray  # (N,) the torque held on [t_k, t_k+1) [N m]
    objective: float  # the value minimised (int tau^2 dt [N^2 m^2 s], int |tau| dt [N m s], or T [s])
    effort: float  # int tau^2 dt of the optimum, whatever was minimised
    status: str  # IPOPT's return status
    success: bool
    iterations: int
    kkt: dict  # IPOPT's last primal and dual infeasibility
    wall_time_s: float
    settings: dict
    verify: dict = field(default_factory=dict)
    mesh: dict = field(default_factory=dict)
    stages: dict = field(default_factory=dict)
    message: str = ""
    dense_t: np.ndarray | None = None  # the verification's re-simulated run, 10 samples per interval
    dense_x: np.ndarray | None = None

    @property
    def columns(self) -> tuple[str, ...]:
        return ("t", *model().state, *model().input_names)

    def table(self) -> np.ndarray:
        """simulate's columns at the interval ends: the torque of ``[t_k, t_k+1)`` at ``t_k``, the
        last one repeated at ``T`` (``control_interpolation = "zoh"``)."""
        return np.column_stack([self.t, self.x, np.r_[self.u, self.u[-1:]]])

    def plot(self, compare: Sequence[str] = STUDY_CONTROLLERS):
        """The figure of ``sipctl optimal --plot``: the optimum beside ``compare``'s runs from
        its start over its horizon (:func:`sipctl.plots.optimal_figure`)."""
        from sipctl import plots

        return plots.optimal_figure(self, compare_runs(self, compare))

    def to_dict(self) -> dict:
        return {"status": self.status, "success": self.success, "objective": self.objective,
                "objective_kind": self.settings["objective"], "effort": self.effort,
                "control_interpolation": CONTROL_INTERPOLATION, "iterations": self.iterations,
                "kkt": self.kkt, "solve_time_s": self.wall_time_s, "t_final": float(self.t[-1]),
                "peak_torque": float(np.max(np.abs(self.u))), "verify": self.verify, "mesh": self.mesh,
                "stages": self.stages,
                "settings": self.settings, "message": self.message}


def _interp(t_new: np.ndarray, t: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The states ``X`` (one row per time of ``t``) linearly interpolated at ``t_new``."""
    return np.column_stack([np.interp(t_new, t, X[:, i]) for i in range(X.shape[1])])


def _warm(kind: str, params: PhysicalParams, x0: np.ndarray, q_d,
          t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Initial states at the nodes and torques: a straight line at rest, or a controller's run."""
    n = len(t) - 1
    xT = np.r_[q_d, np.zeros(len(q_d))]
    if kind == "line":
        s = (t / t[-1])[:, None]
        return (1 - s) * x0 + s * xT, np.zeros(n)
    from sipctl.simulation.runner import simulate
    from sipctl.sweeps.common import study_controllers

    (_, ctrl), = study_controllers([kind], params)
    h = t[1] - t[0]
    tr = simulate(ctrl, params, x0[:len(q_d)], x0[len(q_d):], q_d=q_d, t_final=float(t[-1]), dt_out=h)
    return _interp(t, tr.t, tr.x), np.interp(t[:-1], tr.t, tr.tau)


_LOCAL = threading.local()  # the NLPs of each thread: a CasADi solver is not safe to share
# The NLPs each thread keeps, the most recently used: at most this many steps (intervals times
# substeps) in all, the one in use always. A step holds about 2.4 MB (measured: 50 intervals of
# 4 substeps, 530 MB; 100 of 4, 950 MB), so a thread keeps about as much as its largest solve needs.
PROBLEM_STEPS_PER_THREAD = 400


@dataclass
class _Problem:
    """One NLP of :func:`_solve`, built once per size and thread: its Opti, variables and
    parameters (the start, the target and the torque limit, set for each solve)."""

    opti: ca.Opti
    X: ca.MX
    U: ca.MX
    x0: ca.MX
    xT: ca.MX
    tau_max: ca.MX | None
    T_var: ca.MX | None
    XS: ca.MX | None
    XC: ca.MX | None
    S: ca.MX | None
    steps: int  # its Radau steps (collocation) or shooting intervals: what it holds in memory


def _problem(pv: tuple[float, ...], nx: int, T: float, n: int, limited: bool, objective: str,
             bounds: tuple[float, ...], max_iter: int, tol: float, transcription: str,
             substeps: int) -> _Problem:
    """The NLP of :func:`_solve` for this size and these settings, built at its first use in
    this thread (CasADi's solvers shared between threads crash; ``stats()`` is per solver) and
    kept for the next solves of the same size (:data:`PROBLEM_STEPS_PER_THREAD`); the start,
    target and limit are its parameters."""
    key = (pv, nx, T, n, limited, objective, bounds, max_iter, tol, transcription, substeps)
    problems = getattr(_LOCAL, "problems", None)
    if problems is None:
        problems = _LOCAL.problems = OrderedDict()
    if key in problems:
        problems.move_to_end(key)
        return problems[key]
    steps = n * substeps if transcription == "collocation" else n
    while problems and sum(pb.steps for pb in problems.values()) + steps > PROBLEM_STEPS_PER_THREAD:
        problems.popitem(last=False)  # freed before the new one is built
    fwd, _ = dynamics()
    pv_dm = ca.DM(pv)
    opti = ca.Opti()
    X, U = opti.variable(nx, n + 1), opti.variable(1, n)
    x0, xT = opti.parameter(nx), opti.parameter(nx)
    T_var = XS = XC = S = tau_max = None
    if objective == "time":
        T_var = opti.variable()
        opti.subject_to(opti.bounded(1e-3, T_var, 10 * T))
        duration = T_var
    else:
        duration = T
    h = duration / n
    x, p = ca.SX.sym("x", nx), ca.SX.sym("p", 2)  # p = [tau, T]: the dynamics in time t / T
    scaled = p[1] * fwd(x, p[0], pv_dm)[1]
    P = ca.vertcat(U, ca.repmat(duration, 1, n))
    if transcription == "collocation":
        m = substeps
        ns = n * m  # Radau IIA steps: ``substeps`` per interval of held torque
        XS = X if m == 1 else opti.variable(nx, ns + 1)
        if m > 1:
            opti.subject_to(ca.vec(XS[:, ::m] - X) == 0)
        XC = opti.variable(nx, 3 * ns)
        f = ca.Function("f", [x, p], [scaled]).map(3 * ns, "serial")
        PS = P @ ca.DM(np.kron(np.eye(n), np.ones((1, m))))  # each torque over its substeps
        F = f(XC, ca.repmat(PS, 3, 1).reshape((2, 3 * ns)))
        blocks = ca.DM(np.kron(np.eye(ns), RADAU_A.T))
        spread = ca.DM(np.kron(np.eye(ns), np.ones((1, 3))))
        opti.subject_to(ca.vec(XC - XS[:, :ns] @ spread - F @ blocks / ns) == 0)
        opti.subject_to(ca.vec(XS[:, 1:] - XC[:, 2::3]) == 0)
        for i, b in enumerate(bounds):
            if math.isfinite(b):
                opti.subject_to(opti.bounded(-b, XC[i, :], b))
        options = {"expand": True}
    else:
        step = ca.integrator("step", "cvodes", {"x": x, "p": p, "ode": scaled}, 0.0, 1.0 / n,
                             {"abstol": SHOOTING_TOL, "reltol": SHOOTING_TOL,
                              # the sensitivities' Newton matrix without the second-order term: the same
                              # sensitivities to the tolerance, about a third of the time
                              "second_order_correction": False})
        ends = step.map(n, "thread", 2)(x0=X[:, :n], p=P)["xf"]
        opti.subject_to(ca.vec(X[:, 1:] - ends) == 0)
        options = {"ipopt.hessian_approximation": "limited-memory"}
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(X[:, n] == xT)
    if limited:
        tau_max = opti.parameter()
        opti.subject_to(opti.bounded(-tau_max, U, tau_max))
    for i, b in enumerate(bounds):
        if math.isfinite(b):
            opti.subject_to(opti.bounded(-b, X[i, :], b))
    effort = h * ca.sumsqr(U)
    if objective == "effort":
        opti.minimize(effort)
    elif objective == "l1":
        S = opti.variable(1, n)
        opti.subject_to(S >= U)
        opti.subject_to(S >= -U)
        opti.minimize(h * ca.sum2(S))
    else:
        opti.minimize(T_var)
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                          "ipopt.max_iter": max_iter, "ipopt.tol": tol, **options})
    problems[key] = _Problem(opti, X, U, x0, xT, tau_max, T_var, XS, XC, S, steps)
    return problems[key]


def _solve(params: PhysicalParams, x0: np.ndarray, xT: np.ndarray, T: float, n: int, tau_max: float,
           objective: str, guess: tuple[np.ndarray, np.ndarray], bounds: np.ndarray,
           max_iter: int, tol: float, transcription: str = "collocation", substeps: int = 1) -> dict:
    """One NLP on ``n`` intervals of held torque (module docstring): ``collocation`` (Radau
    IIA, exact Hessian) or ``shooting`` (CVODES, limited-memory Hessian); the problem of this
    size is built once per thread (:func:`_problem`) and solved again from each start."""
    nx = len(x0)
    pv = tuple(float(v) for v in params.without_limit().vector())  # the bound is the NLP's
    pb = _problem(pv, nx, float(T), n, math.isfinite(tau_max), objective,
                  tuple(float(b) for b in bounds), max_iter, tol, transcription, substeps)
    opti, X, U = pb.opti, pb.X, pb.U
    opti.set_value(pb.x0, x0)
    opti.set_value(pb.xT, xT)
    if pb.tau_max is not None:
        opti.set_value(pb.tau_max, tau_max)
    # every variable's initial value, each solve: none is left from the previous solve
    Xg, Ug = guess
    if pb.T_var is not None:
        opti.set_initial(pb.T_var, T)
    if transcription == "collocation":
        m = substeps
        ns = n * m
        tg = np.linspace(0, 1, n + 1)
        tc = ((np.arange(ns)[:, None] + RADAU_C[None, :]) / ns).ravel()
        opti.set_initial(pb.XC, _interp(tc, tg, Xg).T)
        if m > 1:
            opti.set_initial(pb.XS, _interp(np.linspace(0, 1, ns + 1), tg, Xg).T)
    if pb.S is not None:
        opti.set_initial(pb.S, np.abs(Ug)[None, :])
    opti.set_initial(X, Xg.T)
    opti.set_initial(U, Ug[None, :])
    start = time.perf_counter()
    try:
        sol = opti.solve()
        value = sol.value
    except RuntimeError:  # not converged: the last iterate, with its status
        value = opti.debug.value
    wall = time.perf_counter() - start
    stats = opti.stats()
    its = stats.get("iterations", {})
    T_opt = float(value(pb.T_var)) if objective == "time" else T
    u_opt = np.atleast_1d(np.array(value(U), dtype=float).ravel())
    u_opt = np.clip(u_opt, -tau_max, tau_max)  # IPOPT may relax a bound by ~1e-8
    return {"X": np.array(value(X), dtype=float).T.reshape(n + 1, nx), "U": u_opt, "T": T_opt,
            "objective": float(value(opti.f)), "effort": float(T_opt / n * np.sum(u_opt**2)),
            "status": str(stats.get("return_status", "unknown")),
            "success": bool(stats.get("success", False)), "iterations": max(0, len(its.get("obj", [])) - 1),
            "kkt": {"inf_pr": float(its["inf_pr"][-1]) if its.get("inf_pr") else None,
                    "inf_du": float(its["inf_du"][-1]) if its.get("inf_du") else None},
            "wall": wall, "transcription": transcription}


def replay(params: PhysicalParams, x0: np.ndarray, t: np.ndarray, u: np.ndarray, q_d,
           rtol: float = 1e-10, atol: float = 1e-10, per_interval: int = 10) -> tuple[np.ndarray, ...]:
    """The plant under the held torques ``u``, one interval at a time on the generated adaptive
    Radau IIA driver (the hold controller of sampled control: state feedback with ``K = 0``,
    ``tau = tau_ff``): ``(states at t, dense times, dense states)``, ``per_interval`` samples
    per interval (NaN from an interval whose run did not complete)."""
    from sipctl.simulation.runner import simulate

    info, gain = catalogue().hold()
    nq = len(q_d)
    x0 = np.asarray(x0, dtype=float)
    nodes, times, states = [x0], [np.array([t[0]])], [x0[None]]
    for k, tau in enumerate(u):
        x, h = nodes[-1], float(t[k + 1] - t[k])
        hold = controller(info, {gain: float(tau)})
        tr = simulate(hold, params, x[:nq], x[nq:], q_d=q_d, t_final=h, dt_out=h / per_interval,
                      rtol=rtol, atol=atol)
        if tr.status != "ok":
            nodes.append(np.full(len(x), np.nan))
            break
        nodes.append(tr.x[-1])
        times.append(t[k] + tr.t[1:])
        states.append(tr.x[1:])
    return np.array(nodes), np.concatenate(times), np.vstack(states)


def optimal(params: PhysicalParams | None = None, q0: Sequence[float] = (0.0, 0.0),
            dq0: Sequence[float] = (0.0, 0.0), q_d: Sequence[float] = (0.0, 0.0), t_final: float = 10.0,
            intervals: int = INTERVALS, objective: str = "effort", warm: str | Sequence[str] = "line",
            q_max: Sequence[float] | None = None, max_iter: int = 3000, tol: float = 1e-8,
            refine: bool = True, shooting: bool = True, substeps: int = 1,
            progress: Callable[[str], None] | None = None) -> OptimalResult:
    """The optimal swing-up (module docstring) on the plant ``params`` (its ``tau_max`` bounds
    the torque), from ``(q0, dq0)`` to ``(q_d, 0)`` at ``t_final`` on ``intervals`` intervals,
    minimising ``objective`` from the ``warm`` start (``line``, or a controller's run:
    ``ida-pbc``, ``pd``, ``fl``, ``lqr``; several: the collocation from each, the best kept,
    since the NLP is not convex); ``q_max`` bounds ``|theta0|, |theta1|`` (default and
    at most: the inner quadrature rule's box)."""
    from sipctl.angles import parse_integer

    say = progress or (lambda _text: None)
    params = PhysicalParams() if params is None else params
    nq = model().n_q
    q0, dq0 = checks.vector("q0", q0, nq, DIVERGENCE_BOUND), checks.vector("dq0", dq0, nq, DIVERGENCE_BOUND)
    q_d = checks.vector("q_d", q_d, nq, DIVERGENCE_BOUND)
    T = checks.positive("t_final", t_final, "s")
    # n torques for 2 n_q end conditions: fewer cannot be solved
    n = parse_integer(intervals, "intervals", minimum=2 * nq, maximum=100_000)
    m = parse_integer(substeps, "substeps", minimum=1, maximum=64)
    if objective not in OBJECTIVES:
        raise ParameterError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}",
                             "objective")
    from sipctl.laws import is_reference, load_law

    warms = (warm,) if isinstance(warm, str) else tuple(warm)
    known = [isinstance(w, str) and (w in WARM_STARTS or is_reference(w)) for w in warms]
    if not warms or not all(known) or len(set(warms)) < len(warms):
        raise ParameterError(f"warm must be one or more of {', '.join(WARM_STARTS)} or a law of one's own, "
                             f"FILE.py:NAME or module:NAME (no repeats), got {warm!r}", "warm")
    for w in warms:
        if is_reference(w):
            load_law(w).validate()  # a bad reference is said now, before any solve
    tau_max = math.inf if params.tau_max is None else params.tau_max
    if objective == "time" and not math.isfinite(tau_max):
        raise ParameterError("the minimum time needs the actuator's limit: give tau_max", "tau_max",
                             "objective")
    _, box = dynamics()
    qb = np.array(box if q_max is None else checks.vector("q_max", q_max, nq, DIVERGENCE_BOUND),
                  dtype=float)
    if np.any(qb <= 0) or np.any(qb > np.array(box)):
        raise ParameterError(f"q_max must be positive and within the inner quadrature rule's box "
                             f"{[round(b, 4) for b in box]} rad, got {qb.tolist()}", "q_max")
    x0, xT = np.r_[q0, dq0], np.r_[q_d, np.zeros(nq)]
    for name, x in (("q0", q0), ("q_d", q_d)):
        if np.any(np.abs(x) > qb):
            raise ParameterError(f"{name} = {x.tolist()} is outside |q| <= {qb.tolist()} (q_max, or the "
                                 "inner quadrature rule's box)", name, "q_max")
    bounds = np.r_[qb, np.full(nq, math.inf)]
    settings = {"params": params.to_dict(), "q0": q0.tolist(), "dq0": dq0.tolist(), "q_d": q_d.tolist(),
                "t_final": T, "intervals": n, "objective": objective, "warm": list(warms),
                "q_max": qb.tolist(),
                "collocation": "Radau IIA, 3 stages (order 5)", "substeps": m, "solver": "ipopt", "tol": tol,
                "max_iter": max_iter}
    t = np.linspace(0.0, T, n + 1)
    rc, guess, candidates = None, None, {}
    for w in warms:  # the NLP is not convex: each warm start may end in its own local optimum
        say(f"warm start: {w}; collocation (Radau IIA) on {n} intervals"
            + (f", {m} steps each" if m > 1 else ""))
        g = _warm(w, params, x0, q_d, t)
        rw = _solve(params, x0, xT, T, n, tau_max, objective, g, bounds, max_iter, tol, substeps=m)
        candidates[w] = {"status": rw["status"], "objective": rw["objective"] if rw["success"] else None,
                         "wall": rw["wall"]}
        better = rw["success"] and (rc is None or not rc["success"] or rw["objective"] < rc["objective"])
        if rc is None or better:
            rc, guess, settings["warm_used"] = rw, g, w
    r = rc
    if shooting:
        say(f"multiple shooting (CVODES, tolerance {SHOOTING_TOL:g}) from the collocation's optimum")
        start = (rc["X"], rc["U"]) if rc["success"] else guess
        rs = _solve(params, x0, xT, rc["T"] if rc["success"] else T, n, tau_max,
                    "effort" if objective == "time" and rc["success"] else objective, start, bounds,
                    max_iter, tol, transcription="shooting")
        if rs["success"] or not rc["success"]:
            r = {**rs, "wall": rc["wall"] + rs["wall"], "iterations": rc["iterations"] + rs["iterations"]}
            if objective == "time" and rc["success"]:  # the time is the collocation's; the torques polished
                r["objective"] = rc["objective"]
    t = np.linspace(0.0, r["T"], n + 1)
    settings["transcription"] = r["transcription"]
    res = OptimalResult(t=t, x=r["X"], u=r["U"], objective=r["objective"], effort=r["effort"],
                        status=r["status"], success=r["success"], iterations=r["iterations"], kkt=r["kkt"],
                        wall_time_s=r["wall"], settings=settings)
    res.stages = {"collocation": {**{k: rc[k] for k in ("status", "objective", "iterations", "wall")},
                                  "warm_starts": candidates},
                  **({"shooting": {**{k: rs[k] for k in ("status", "objective", "iterations", "wall")},
                                   "minimised": "effort at the collocation's T" if objective == "time"
                                   else objective}} if shooting else {})}
    say("verifying: the held torques on the generated adaptive integrator")
    Xr, res.dense_t, res.dense_x = replay(params, x0, t, res.u, q_d)
    err = float(np.max(np.abs(Xr[-1] - xT))) if np.all(np.isfinite(Xr[-1])) else math.inf
    defects = []
    for k in range(n):
        if not np.all(np.isfinite(res.x[k])) or np.any(np.abs(res.x[k]) > DIVERGENCE_BOUND):
            defects.append(math.inf)  # a node a failed solve left anywhere
            continue
        end = replay(params, res.x[k], t[k:k + 2], res.u[k:k + 1], q_d, per_interval=1)[0][-1]
        defects.append(float(np.max(np.abs(end - res.x[k + 1]))) if np.all(np.isfinite(end)) else math.inf)
    defect = max(defects)
    complete = len(Xr) == n + 1 and np.all(np.isfinite(Xr))
    res.verify = {"method": "held torques, open loop, generated adaptive Radau IIA, rtol = atol = 1e-10",
                  "end_error": finite_or_none(err), "tolerance": VERIFY_TOL, "reaches": err <= VERIFY_TOL,
                  "max_node_error": finite_or_none(float(np.max(np.abs(Xr - res.x)))) if complete else None,
                  "max_interval_defect": finite_or_none(defect),
                  "intervals_not_completed": [k for k, d in enumerate(defects) if not math.isfinite(d)]}
    if refine and rc["success"]:
        say(f"mesh check: collocation on {2 * n} intervals")
        t2 = np.linspace(0.0, rc["T"], 2 * n + 1)
        X2 = _interp(t2, t, rc["X"])
        r2 = _solve(params, x0, xT, rc["T"], 2 * n, tau_max, objective, (X2, np.repeat(rc["U"], 2)), bounds,
                    max_iter, tol, substeps=m)
        change = abs(r2["objective"] - rc["objective"]) / max(abs(rc["objective"]), 1e-300)
        res.mesh = {"transcription": "collocation", "intervals": [n, 2 * n],
                    "objective": [rc["objective"], r2["objective"]], "relative_change": change,
                    "status_2n": r2["status"]}
    if not res.success:
        res.message = f"IPOPT did not converge ({res.status}): the result is its last iterate"
    elif not res.verify["reaches"] and defect < VERIFY_TOL * 1e-3:
        res.message = (f"the held torques re-simulated open loop end {err:.3g} from q_d although each "
                       f"interval matches the plant to {defect:.2g}: the open-loop plant is unstable "
                       "(+2.85 1/s at the upright), so over this horizon no open-loop replay can end near "
                       "q_d; the optimum is consistent, its open-loop torques are not usable alone")
    elif not res.verify["reaches"]:
        res.message = (f"the held torques re-simulated end {err:.3g} from q_d (more than {VERIFY_TOL:g}), "
                       f"intervals off by up to {defect:.2g}: more intervals, or the shooting stage")
    return res


def compare_runs(res: OptimalResult, controllers: Sequence[str] = STUDY_CONTROLLERS) -> dict:
    """The controllers' runs from the optimum's start over its horizon, on the same plant (its
    actuator limit too): what :func:`sipctl.plots.optimal.optimal_figure` draws beside it."""
    from sipctl.simulation.runner import simulate
    from sipctl.sweeps.common import study_controllers

    s = res.settings
    params = PhysicalParams(**s["params"])
    out = {}
    for name, ctrl in study_controllers(list(controllers), params, sampled=True):
        out[name] = simulate(ctrl, params, s["q0"], s["dq0"], q_d=s["q_d"], t_final=float(res.t[-1]),
                             dt_out=min(0.01, float(res.t[-1]) / 100))
    return out
