"""Nonlinear model predictive control of eq. (1) as a sampled controller (issue 20).

At every control instant ``t_k`` (``control_rate``, default :data:`RATE` Hz, zero-order hold
as every sampled law of :mod:`sipctl.simulation`), from the measured state ``x_k``, the NMPC
solves

    min  sum_j h ((x_j - x_d)^T Q (x_j - x_d) + R (tau_j - tau_d)^2) + (x_N - x_d)^T P (x_N - x_d)
    s.t. x_0 = x_k,  x_j+1 = Radau IIA step of eq. (1) over h under tau_j,  |tau_j| <= tau_max

on ``intervals`` intervals of ``h = horizon / intervals`` (the torque held on each), with the
model the controller believes (its ``model`` parameters), the generated forward dynamics
(inner quadrature rule, as :mod:`sipctl.ocp.collocation`) collocated by 3-stage Radau IIA (order
5, L-stable: the plant's fast mode, about -474 1/s, is damped, not resolved, at ``h`` of tens of
milliseconds), ``x_d = (q_d, 0)``, ``tau_d`` the torque that holds ``q_d``
(:func:`sipctl.model.equilibrium.holding`), and ``P`` the terminal cost: the cost to go of the
LQR design with the same ``Q, R`` on the linearisation at ``q_d``
(:func:`sipctl.model.linear.riccati`), so the last stage's value is the infinite-horizon one
near the target. It applies ``tau_0``.

Solver: CasADi's ``sqpmethod`` with the exact Hessian (CasADi's AD on the expanded SX graph)
and the ``qrqp`` QP solver (CasADi's own sparse active-set solver), in *real-time iteration*
(``iterations = 1``, the default: one SQP step per sample from the previous solution shifted
by one period, Diehl's RTI), or up to ``iterations`` SQP steps; ``solver = "ipopt"`` solves
each sample to convergence by IPOPT instead (a reference). Why these: measured on the default
problem from Table I test 1 (``benchmarks/nmpc.py``), the RTI step's median and p99 are about a
fifth of warm-started IPOPT's; FATROP and HPIPM need the stage structure
of a multiple-shooting NLP, which their structure detection does not find in the collocation
NLP (each interval's stage states are neither states nor controls to it); OSQP failed on the
first QPs. The first sample is solved to convergence (up to :data:`FIRST_ITERATIONS` SQP
steps), the warm start of the rest.

A solve that fails (the QP solver's failure, a non-finite torque) is not a crash: the sample
applies the *fallback*, the LQR law of the same design, ``tau = tau_d - K (x - x_d)``, clipped to
``tau_max``; the run's ``stats["nmpc"]`` counts the failures and gives the first one's time and
status, and the run's warnings say so. The time of every solve (wall clock, the CasADi call
alone) is kept; ``stats["nmpc"]["solve_time_s"]`` gives its median, p99 and max against the
sampling period, and ``real_time``: whether every solve after the first (solved to convergence
from nothing, before the robot moves) took at most a period, on the machine that ran it.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from sipctl.angles import parse_integer
from sipctl.errors import ParameterError
from sipctl.params import MAX_GAIN, Gains, PhysicalParams

NAME = "nmpc"
RATE = 100.0  # Hz: the control rate of an NMPC run that names none
FIRST_ITERATIONS = 100  # SQP steps of the first sample's solve (then: ``iterations`` per sample)
QP_ITERATIONS = 100  # active-set iterations of one QP (qrqp): a QP that needs more is a failed solve
SOLVERS = {"sqp": "sqpmethod (exact Hessian) + qrqp", "ipopt": "IPOPT (exact Hessian), warm-started"}
FALLBACK = "the LQR law of the terminal cost's design, clipped to tau_max"
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level",  # what the first sample's solve must reach
             "Search_Direction_Becomes_Too_Small")
OK_STATUSES = ("Solve_Succeeded", "Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small",
               "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class NMPCSettings:
    """The receding-horizon problem (module docstring): ``horizon`` [s] on ``intervals``
    intervals, state weights ``Q`` (the diagonal, ``theta0 theta1 dtheta0 dtheta1``), input
    weight ``R``, SQP ``iterations`` per sample (1: real-time iteration), the ``solver``, and
    ``tau_bound``, the largest torque it plans, besides the actuator's limit: without one, from
    ``q_sv`` its first solves asked for torques of 1e5 N m and the run diverged (measured)."""

    horizon: float = 1.0
    intervals: int = 10
    Q: tuple[float, ...] = (10.0, 10.0, 1.0, 1.0)
    R: float = 1.0
    iterations: int = 1
    solver: str = "sqp"  # or "ipopt": to convergence each sample, a baseline (benchmarks/nmpc.py)
    tau_bound: float | None = 5.0  # N m: the torques it plans (and the actuator's limit, if lower)

    def __post_init__(self) -> None:
        from sipctl import checks

        horizon = checks.positive("nmpc_horizon", self.horizon, "s")
        if horizon > 60:
            raise ParameterError(f"nmpc_horizon must be at most 60 s, got {horizon:g}", "nmpc_horizon")
        object.__setattr__(self, "horizon", horizon)
        object.__setattr__(self, "intervals", parse_integer(self.intervals, "nmpc_intervals", minimum=1,
                                                            maximum=500))
        try:
            Q = tuple(float(v) for v in np.ravel(np.asarray(self.Q, dtype=float)))
        except (TypeError, ValueError):
            raise ParameterError(f"nmpc_q must be 4 numbers, got {self.Q!r}", "nmpc_q") from None
        if len(Q) != 4 or not all(math.isfinite(v) and 0 <= v <= MAX_GAIN for v in Q) or not any(Q[:2]):
            raise ParameterError(f"nmpc_q must be 4 finite weights >= 0 (theta0 theta1 dtheta0 dtheta1), "
                                 f"the angles' not both 0, got {list(Q)}", "nmpc_q")
        object.__setattr__(self, "Q", Q)
        R = checks.positive("nmpc_r", self.R)
        if R > MAX_GAIN:
            raise ParameterError(f"nmpc_r must be at most {MAX_GAIN:g}, got {R:g}", "nmpc_r")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "iterations", parse_integer(self.iterations, "nmpc_iterations", minimum=1,
                                                             maximum=1000))
        if self.tau_bound is not None:
            bound = checks.positive("nmpc_tau_bound", self.tau_bound, "N m")
            if bound > MAX_GAIN:
                raise ParameterError(f"nmpc_tau_bound must be at most {MAX_GAIN:g} N m, got {bound:g}",
                                     "nmpc_tau_bound")
            object.__setattr__(self, "tau_bound", bound)
        if not isinstance(self.solver, str) or self.solver not in SOLVERS:
            raise ParameterError(f"nmpc_solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}",
                                 "nmpc_solver")
        if self.solver == "ipopt" and self.iterations != 1:
            raise ParameterError("nmpc_iterations counts the SQP steps of nmpc_solver sqp; ipopt solves to "
                                 "convergence", "nmpc_iterations", "nmpc_solver")

    @property
    def step(self) -> float:
        return self.horizon / self.intervals

    def to_dict(self) -> dict:
        mode = ("IPOPT to convergence" if self.solver == "ipopt" else
                "real-time iteration" if self.iterations == 1 else f"up to {self.iterations} SQP steps")
        return {**asdict(self), "Q": list(self.Q), "solver": SOLVERS[self.solver], "mode": mode,
                "fallback": FALLBACK, "collocation": "Radau IIA, 3 stages (order 5)"}


class NMPC:
    """The NMPC as a controller of :func:`sipctl.simulate` (sampled only: a run without
    ``control_rate`` runs at :data:`RATE`). Its "gains" are its settings, for the run's files
    (``ipopt``: 1 for ``solver = "ipopt"``; ``tau_bound``: 0 for none)."""

    name = label = NAME
    title = "NMPC"
    rate = RATE

    def __init__(self, settings: NMPCSettings | None = None) -> None:
        self.settings = NMPCSettings() if settings is None else settings

    @property
    def gains(self) -> Gains:
        s = self.settings
        return Gains(NAME, (s.horizon, float(s.intervals), *s.Q, s.R, float(s.iterations),
                            float(s.solver == "ipopt"), 0.0 if s.tau_bound is None else s.tau_bound),
                     ("horizon", "intervals", "Q0", "Q1", "Q2", "Q3", "R", "iterations", "ipopt",
                      "tau_bound"))

    @classmethod
    def from_gains(cls, gains: dict) -> NMPC:
        """The NMPC of a run's saved ``gains`` (:attr:`gains`' names)."""
        try:
            return cls(NMPCSettings(horizon=gains["horizon"], intervals=int(gains["intervals"]),
                                    Q=tuple(gains[f"Q{i}"] for i in range(4)), R=gains["R"],
                                    iterations=int(gains["iterations"]),
                                    solver=list(SOLVERS)[int(gains.get("ipopt", 0))],
                                    tau_bound=gains.get("tau_bound") or None))
        except KeyError as err:
            raise ParameterError(f"an NMPC's gains need {err.args[0]}", "gains") from None

    def start(self, q_d: np.ndarray, model: np.ndarray, rate: float) -> NMPCRun:
        """A fresh run of this NMPC toward ``q_d`` on the model parameter vector ``model`` at
        ``rate`` Hz (its own warm start and records)."""
        return NMPCRun(self.settings, np.asarray(q_d, dtype=float), PhysicalParams.from_vector(model), rate)


_LOCAL = threading.local()  # the solvers of each thread: a CasADi solver is not safe to share


def _layout(s: NMPCSettings, nx: int = 4) -> dict[str, tuple[int, int]]:
    """Where the NLP's variables sit in its vector: the nodes' states ``X``, the held torques
    ``U``, the Radau stages ``Z`` (each a ``(start, stop)`` slice)."""
    n = s.intervals
    return {"X": (0, nx * (n + 1)), "U": (nx * (n + 1), nx * (n + 1) + n),
            "Z": (nx * (n + 1) + n, nx * (n + 1) + n + 3 * nx * n)}


def _problem(s: NMPCSettings) -> tuple[ca.Function, ca.Function]:
    """The NLP solvers (first sample, then per sample), built once per settings and thread, on
    the variables of :func:`_layout` (a CasADi NLP; its parameters ``x_k, x_d, tau_d, model,
    P``; solvers shared between threads crashed the process, and ``stats()`` is per solver)."""
    key = (s.horizon, s.intervals, s.Q, s.R, s.iterations, s.solver)
    problems = getattr(_LOCAL, "problems", None)
    if problems is None:
        problems = _LOCAL.problems = {}
    if key in problems:
        return problems[key]
    from sipctl.ocp.radau_iia import RADAU_A, dynamics

    fwd, _ = dynamics()
    n, h, nx = s.intervals, s.step, 4
    n_p = len(PhysicalParams().vector())
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u"), ca.SX.sym("p", n_p)
    f = ca.Function("f", [x, u, p], [fwd(x, u, p)[1]])
    X, U, Z = ca.SX.sym("X", nx, n + 1), ca.SX.sym("U", 1, n), ca.SX.sym("Z", nx, 3 * n)
    xk, xd, ud, P = ca.SX.sym("xk", nx), ca.SX.sym("xd", nx), ca.SX.sym("ud"), ca.SX.sym("P", nx, nx)
    Q = ca.diag(ca.DM(s.Q))
    g, cost = [X[:, 0] - xk], 0
    for j in range(n):
        stages = Z[:, 3 * j:3 * j + 3]
        F = [f(stages[:, i], U[j], p) for i in range(3)]
        for i in range(3):
            g.append(stages[:, i] - X[:, j] - h * sum(RADAU_A[i, m] * F[m] for m in range(3)))
        g.append(X[:, j + 1] - stages[:, 2])
        e = X[:, j] - xd
        cost += h * (ca.bilin(Q, e, e) + s.R * (U[j] - ud) ** 2)
    e = X[:, n] - xd
    cost += ca.bilin(P, e, e)
    nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(Z)), "f": cost, "g": ca.vertcat(*g),
           "p": ca.vertcat(xk, xd, ud, p, ca.vec(P))}
    quiet = {"print_time": False, "print_header": False, "print_iteration": False, "print_status": False,
             "show_eval_warnings": False,  # a NaN in a trial point is a failed solve, counted, not printed
             "qpsol": "qrqp", "error_on_fail": False, "hessian_approximation": "exact",
             "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                               "error_on_fail": False, "max_iter": QP_ITERATIONS}}
    if s.solver == "sqp":
        first = ca.nlpsol("nmpc_first", "sqpmethod", nlp, {**quiet, "max_iter": FIRST_ITERATIONS})
        each = ca.nlpsol("nmpc", "sqpmethod", nlp, {**quiet, "max_iter": s.iterations})
    else:
        first = each = ca.nlpsol("nmpc", "ipopt", nlp, {
            "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "show_eval_warnings": False,
            "ipopt.warm_start_init_point": "yes"})
    problems[key] = (first, each)
    return problems[key]


class NMPCRun:
    """One run's NMPC: called with the state the law is given at each control instant, in order,
    it returns the torque to hold (module docstring), and keeps the time and status of each
    solve."""

    def __init__(self, settings: NMPCSettings, q_d: np.ndarray, model: PhysicalParams, rate: float) -> None:
        from sipctl.model.equilibrium import holding
        from sipctl.model.linear import riccati
        from sipctl.ocp.radau_iia import RADAU_C, dynamics

        self.s, self.rate = settings, rate
        self.layout = _layout(settings)
        # the solvers, built (or found in this thread's cache) at the first call: a run that is
        # only set up, or whose layout a test reads, does not pay for the NLP
        self.first: ca.Function | None = None
        self.each: ca.Function | None = None
        limit = math.inf if model.tau_max is None else float(model.tau_max)
        self.tau_max = min(limit, math.inf if settings.tau_bound is None else settings.tau_bound)
        unclipped = model.without_limit()  # the bound is the NLP's
        self.tau_d = holding(unclipped, q_d)[0]
        if abs(self.tau_d) >= self.tau_max:
            raise ParameterError(f"nmpc: holding q_d takes {self.tau_d:.4g} N m, beyond its torque bound "
                                 f"{self.tau_max:g} N m (nmpc_tau_bound, tau_max)", "nmpc_tau_bound",
                                 "tau_max", "qd")
        self.K, P = riccati(unclipped, np.diag(settings.Q), settings.R, q_d, self.tau_d)
        self.x_d = np.r_[q_d, np.zeros(len(q_d))]
        self.params = np.r_[self.x_d, self.tau_d, unclipped.vector(), P.ravel(order="F")]
        n, nx = settings.intervals, len(self.x_d)
        lo, hi = self.layout["U"]
        self.lbx = np.full(self.layout["Z"][1], -np.inf)
        self.ubx = np.full(self.layout["Z"][1], np.inf)
        self.lbx[lo:hi], self.ubx[lo:hi] = -self.tau_max, self.tau_max
        _, box = dynamics()  # the predictions stay where the model's quadrature rule holds
        for name in ("X", "Z"):
            a, b = self.layout[name]
            for i, bound in enumerate(box):
                self.lbx[a + i:b:nx], self.ubx[a + i:b:nx] = -bound, bound
        self.w: np.ndarray | None = None
        self.age = 0  # control periods since the solution in ``w``
        self.lam_g: np.ndarray | None = None  # the last good solution's multipliers
        self.lam_x: np.ndarray | None = None
        self.times: list[float] = []
        self.failures: list[tuple[int, str]] = []

        h = settings.step
        self._t_nodes = np.arange(n + 1) * h  # the variables' times, for the shift
        self._t_stages = ((np.arange(n)[:, None] + RADAU_C[None, :]) * h).ravel()
        self._nx = nx

    def _shifted(self) -> np.ndarray:
        """The previous solution one control period on: every variable read off it at its time
        plus the period (states linearly between nodes and stages, the torque held; past the
        horizon the last values)."""
        w, (a, b), (c, d), (e, f) = self.w, self.layout["X"], self.layout["U"], self.layout["Z"]
        nx, dt = self._nx, self.age / self.rate  # on from the last good solution, however old
        X = w[a:b].reshape(-1, nx)
        Z = w[e:f].reshape(-1, nx)
        t_all = np.r_[self._t_nodes, self._t_stages]
        order = np.argsort(t_all, kind="stable")
        t_sorted, S = t_all[order], np.vstack([X, Z])[order]

        def at(times: np.ndarray) -> np.ndarray:
            return np.column_stack([np.interp(times + dt, t_sorted, S[:, i]) for i in range(nx)])

        U = w[c:d]
        j = np.minimum(np.floor((self._t_nodes[:-1] + dt) / self.s.step + 1e-9).astype(int), len(U) - 1)
        return np.r_[at(self._t_nodes).ravel(), U[j], at(self._t_stages).ravel()]

    def __call__(self, x: np.ndarray) -> float:
        x = np.asarray(x, dtype=float)
        k = len(self.times)
        if self.first is None:
            self.first, self.each = _problem(self.s)
        if self.w is None:
            X = np.tile(x, self.s.intervals + 1)
            guess = np.r_[X, np.full(self.s.intervals, self.tau_d), np.tile(x, 3 * self.s.intervals)]
            solver, lam = self.first, {}
        else:
            self.age += 1
            guess, solver = self._shifted(), self.each
            lam = {"lam_g0": self.lam_g, "lam_x0": self.lam_x}  # not shifted: the duals move slowly
        start = time.perf_counter()
        try:
            r = solver(x0=guess, p=np.r_[x, self.params], lbx=self.lbx, ubx=self.ubx, lbg=0, ubg=0, **lam)
            status = str(solver.stats().get("return_status", "unknown"))
            w = np.array(r["x"], dtype=float).ravel()
        except RuntimeError as err:  # CasADi's evaluation errors: a failed solve, not a crash
            status, w = f"error: {str(err).splitlines()[-1][:120]}", None
        self.times.append(time.perf_counter() - start)
        lo = self.layout["U"][0]
        accepted = CONVERGED if solver is self.first else OK_STATUSES
        if w is not None and status in accepted and np.all(np.isfinite(w)):
            self.w, self.age = w, 0
            self.lam_g = np.array(r["lam_g"], dtype=float).ravel()
            self.lam_x = np.array(r["lam_x"], dtype=float).ravel()
            return float(np.clip(w[lo], -self.tau_max, self.tau_max))
        self.failures.append((k, status))  # the next sample starts from the last good solution, shifted
        tau = self.tau_d - float(self.K.ravel() @ (x - self.x_d))
        return float(np.clip(tau, -self.tau_max, self.tau_max)) if math.isfinite(tau) else 0.0

    def stats(self) -> dict:
        """What the run's ``stats["nmpc"]`` holds (module docstring)."""
        t = np.array(self.times)
        period = 1.0 / self.rate
        times = {"median": float(np.median(t)), "p99": float(np.percentile(t, 99)), "max": float(t.max()),
                 "first": float(t[0]), "mean": float(t.mean()), "solves": len(t), "period": period,
                 "real_time": bool(np.max(t[1:]) <= period) if len(t) > 1 else bool(t[0] <= period),
                 "over_period": int(np.count_nonzero(t[1:] > period))} if len(t) else {}
        first_fail = self.failures[0] if self.failures else None
        return {"solve_time_s": times, "failures": len(self.failures),
                "first_failure": None if first_fail is None else
                {"t": first_fail[0] / self.rate, "status": first_fail[1]},
                "fallback": FALLBACK, "settings": self.s.to_dict()}
