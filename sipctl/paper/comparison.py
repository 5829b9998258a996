"""The Sec. IV-C comparison: IDA-PBC, PD and FL from ``q_sv`` at ``k = 1``, against the paper.

Sec. IV-C of the paper compares the three controllers of Fig. 5 by the RMSE of ``theta0`` and
``theta1`` against ``q_d = 0`` and by the cost "modulus of the integral of the input torque
over time", ``|int tau dt|``, and prints nine numbers (:data:`PAPER`). It states neither the
horizon, nor the sampling of the RMSE, nor the solver (MODEL.md). This module

- computes the same figures from any run (:func:`figures`) and their dependence on the
  horizon (:func:`horizon_study`: prefixes of one run to 60 s, whose samples are those of a
  run to ``T`` up to the integration tolerance);
- emulates MATLAB's ``ode45`` (:func:`ode45`: the Dormand-Prince 5(4) pair with MATLAB's
  error norm, step-size rules, default ``MaxStep`` of a tenth of the span and ``Refine`` = 4
  output points per step) on the generated closed-loop right-hand side ``closed_loop_<c>``,
  and runs fixed steps (:func:`fixed_step`: explicit Euler, the generated RK4 and Radau IIA);
- tests, on the same runs, the explanations of why the paper's numbers differ from ours
  (:func:`study`): the horizon, the sampling, the solver, a fixed step, the reading of
  "cost", the start, the reading of the baselines' laws, and the plant; each with a verdict
  computed from its numbers (:func:`verdict`), and the conclusion (:func:`conclusion_markdown`).

Nothing here changes the model or the laws: the alternative readings of the PD and FL laws
(:func:`pd_left_inverse_loop`, :func:`fl_coordinate_loop`) are built from generated functions
for the hypothesis tests only, and the project's own laws are the generated ``ctrl_<c>``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from sipctl import metrics
from sipctl.model import generated
from sipctl.model.calls import BufferedCall
from sipctl.settings import RunSpec, execute, resolve
from sipctl.simulation.trajectory import Trajectory

COMPARED = ("fig5-ida", "fig5-pd", "fig5-fl")
LABELS = {"fig5-ida": "IDA-PBC", "fig5-pd": "PD", "fig5-fl": "FL"}
HORIZONS = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0)  # s, the horizon study of issue 8
STUDY_HORIZON_S = metrics.PAPER_HORIZON_S  # one run per controller to here; prefixes below
ODE45_DEFAULTS = {"rtol": 1e-3, "atol": 1e-6, "refine": 4}  # MATLAB's odeset defaults
MATCH_TOL = 0.05  # a figure "matches" the paper's when within 5 % of it
FINE_DT = 1e-3  # s, the sampling of the reference runs of the sampling hypothesis


@dataclass(frozen=True)
class Figures:
    """Sec. IV-C's figures of one run: RMSE of ``theta0`` and ``theta1`` against ``q_d`` [rad]
    and a cost [N m s] (``|int tau dt|`` unless a hypothesis says otherwise)."""

    rmse0: float
    rmse1: float
    cost: float

    def values(self) -> tuple[float, float, float]:
        return (self.rmse0, self.rmse1, self.cost)

    def deviation(self, ref: Figures) -> tuple[float, float, float]:
        """``(ours - ref) / ref`` for each figure."""
        return tuple((a - b) / b for a, b in zip(self.values(), ref.values(), strict=True))


# Sec. IV-C: rmse_theta0, rmse_theta1 and |int tau dt|, k = 1, start q_sv, q_d = 0.
PAPER = {"fig5-ida": Figures(1.0989, 2.1263, 4.2764),
         "fig5-pd": Figures(4.6836, 7.4893, 2.3465),
         "fig5-fl": Figures(3.3527, 5.1856, 6.7094)}
FIGURE_NAMES = ("RMSE theta0", "RMSE theta1", "cost")


def figures(t: np.ndarray, x: np.ndarray, tau: np.ndarray, q_d=(0.0, 0.0),
            horizon: float | None = None) -> Figures:
    """Sec. IV-C's figures over the samples ``t <= horizon`` (all when ``None``): RMSE of each
    angle (:func:`sipctl.metrics.rmse`) and ``|int tau dt|`` by the trapezoidal rule on the
    same samples (:func:`sipctl.metrics.control_cost`). Samples need not be uniform."""
    t = np.asarray(t, dtype=float)
    keep = slice(None) if horizon is None else t <= horizon * (1 + 1e-12)
    r = metrics.rmse(np.asarray(x)[keep, :2], q_d)
    return Figures(float(r[0]), float(r[1]), metrics.control_cost(t[keep], np.asarray(tau)[keep]))


def trajectory_figures(traj: Trajectory, horizon: float | None = None) -> Figures:
    """:func:`figures` of a :class:`~sipctl.trajectory.Trajectory` (a prefix if ``horizon``)."""
    return figures(traj.t, traj.x, traj.tau, traj.q_d, horizon)


def ordering(values: Mapping[str, float]) -> str:
    """``"IDA-PBC < PD < FL"``: the controllers from the lowest value to the highest."""
    return " < ".join(LABELS[n] for n in sorted(values, key=lambda n: values[n]))


# --- the horizon study ------------------------------------------------------------------------

@dataclass
class HorizonStudy:
    """Sec. IV-C's figures at each horizon (prefixes of one run per controller) and the horizons
    that bring ours closest to the paper's: per figure, among :data:`HORIZONS` (``closest``)
    and over every output sample in ``(0, t_max]`` (``best``: ``(T, value)`` per figure); and
    the one ``T`` in ``(0, t_max]`` that brings both RMSEs closest at once (``joint``:
    ``(T, figures at T)``, the smallest largest relative deviation)."""

    horizons: tuple[float, ...]
    rows: dict[str, dict[float, Figures]]
    closest: dict[str, tuple[float, float, float]]
    best: dict[str, tuple[tuple[float, float], ...]]
    joint: dict[str, tuple[float, Figures]]
    t_max: float
    prefixes: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)

    def common(self, names: Sequence[str], which: Sequence[int] = (0, 1)) -> tuple[float, float]:
        """The one horizon in ``(0, t_max]`` that brings the figures ``which`` of all the
        controllers ``names`` closest to the paper's at once, and the largest relative
        deviation there: ``(T, deviation)``."""
        t = self.prefixes[names[0]][0]
        dev = np.zeros(len(t))
        for n in names:
            tn, pre = self.prefixes[n]
            if len(tn) != len(t) or not np.allclose(tn, t):
                raise ValueError("the runs must share their output times")
            paper = np.array(PAPER[n].values())[list(which)]
            dev = np.maximum(dev, np.max(np.abs(pre[:, list(which)] - paper) / paper, axis=1))
        idx = np.flatnonzero((t > 0) & (t <= self.t_max * (1 + 1e-12)))
        j = idx[int(np.argmin(dev[idx]))]
        return float(t[j]), float(dev[j])


def prefix_figures(t: np.ndarray, x: np.ndarray, tau: np.ndarray, q_d=(0.0, 0.0)) -> np.ndarray:
    """Sec. IV-C's figures of every prefix ``[0, t_j]`` of one run at once: ``(n, 3)`` rows of
    RMSE theta0, RMSE theta1 and ``|int_0^t_j tau dt|`` (trapezoidal, as :func:`figures`)."""
    t = np.asarray(t, dtype=float)
    e2 = (np.asarray(x)[:, :2] - np.asarray(q_d, dtype=float)) ** 2
    n = np.arange(1, len(t) + 1)[:, None]
    rmse = np.sqrt(np.cumsum(e2, axis=0) / n)
    tau = np.asarray(tau, dtype=float)
    integral = np.r_[0.0, np.cumsum(0.5 * (tau[1:] + tau[:-1]) * np.diff(t))]
    return np.column_stack([rmse, np.abs(integral)])


def horizon_study(runs: Mapping[str, Trajectory], horizons: Sequence[float] = HORIZONS) -> HorizonStudy:
    """The figures of each run of ``runs`` (keyed as :data:`PAPER`) at each horizon, as prefixes
    of the one run, and the horizons closest to the paper's values. Each run must reach the
    longest horizon."""
    rows, closest, best, joint, prefixes = {}, {}, {}, {}, {}
    t_max = min(traj.t_end for traj in runs.values())
    for name, traj in runs.items():
        if max(horizons) > traj.t_end * (1 + 1e-12):
            raise ValueError(f"{name} ends at {traj.t_end:g} s, before the horizon {max(horizons):g} s")
        rows[name] = {float(T): trajectory_figures(traj, T) for T in horizons}
        paper = np.array(PAPER[name].values())
        closest[name] = tuple(min(horizons, key=lambda T, i=i: abs(rows[name][T].values()[i] - paper[i]))
                              for i in range(3))
        pre = prefix_figures(traj.t, traj.x, traj.tau, traj.q_d)
        prefixes[name] = (np.asarray(traj.t), pre)
        idx = np.flatnonzero((traj.t > 0) & (traj.t <= t_max * (1 + 1e-12)))
        at = [idx[int(np.argmin(np.abs(pre[idx, i] - paper[i])))] for i in range(3)]
        best[name] = tuple((float(traj.t[j]), float(pre[j, i])) for i, j in enumerate(at))
        dev = np.max(np.abs(pre[idx, :2] - paper[:2]) / paper[:2], axis=1)
        j = idx[int(np.argmin(dev))]
        joint[name] = (float(traj.t[j]), Figures(*(float(v) for v in pre[j])))
    return HorizonStudy(tuple(float(T) for T in horizons), rows, closest, best, joint, t_max, prefixes)


# --- closed loops on the generated functions ----------------------------------------------------

@dataclass(frozen=True)
class Loop:
    """A closed loop ``x -> (xdot, tau)`` with plant, gains and target bound (a CasADi function
    calling the generated ones), and its start state."""

    label: str
    f: ca.Function
    x0: np.ndarray
    q_d: np.ndarray


def _bind(name: str, fn: Callable[[ca.MX], tuple[ca.MX, ca.MX]]) -> ca.Function:
    x = ca.MX.sym("x", 4)
    xdot, tau = fn(x)
    return ca.Function(name, [x], [xdot, tau], ["x"], ["xdot", "tau"])


def scenario_loop(scenario: str, **settings) -> Loop:
    """The closed loop of a preset (``fig5-pd``, ...) on the generated ``closed_loop_<c>``, as
    :mod:`sipctl.simulation` integrates it; ``settings`` override the preset (``q0``, ``beta``, ...)."""
    spec = resolve({"scenario": scenario, **settings})
    ctrl = spec.make_controller()
    g = generated.function(f"closed_loop_{ctrl.name}")
    q_d = np.array(spec.q_d, dtype=float)
    args = (ca.DM(q_d), ca.DM(spec.params.vector()), ca.DM(ctrl.gains.vector()))

    def fn(x):
        out = g(x, *args)
        return out[0], out[1]

    return Loop(LABELS.get(scenario, scenario), _bind(f"loop_{ctrl.name}", fn),
                np.array([*spec.q0, *spec.dq0], dtype=float), q_d)


def _static(spec: RunSpec):
    """``q -> k H q + G(q)`` (eq. (2) at ``tau = 0``) and the constants ``H``, ``A`` read off
    the generated ``sip_static`` (``G + k H q - A tau``): no model written by hand."""
    static = generated.function("sip_static")
    p = spec.params.vector()
    flat = dataclasses.replace(spec.params, g=0.0, k=1.0).vector()  # residual = H q - A tau
    H = np.column_stack([np.asarray(static(e, 0.0, flat)[0]).ravel() for e in np.eye(2)])
    A = -np.asarray(static(np.zeros(2), 1.0, flat)[0]).ravel()
    return (lambda q: static(q, 0.0, ca.DM(p))[0]), H, A


def pd_left_inverse_loop(left_inverse: Sequence[float], label: str = "") -> Loop:
    """Fig. 5's PD run with another left inverse ``A^L`` of ``A`` in the compensation term of
    Sec. IV-B-1, ``tau = A^L (k H q + G) + K_P A^T (q_d - q) - K_D A^T qd`` (the project's law
    uses Moore-Penrose, ``(A^T A)^-1 A^T``): the generated ``ctrl_pd`` plus
    ``(A^L - A^L_MP) (k H q + G)``. A hypothesis test, not the project's law."""
    spec = resolve({"scenario": "fig5-pd"})
    comp, _H, A = _static(spec)
    mp = A / (A @ A)
    AL = np.asarray(left_inverse, dtype=float)
    if abs(AL @ A - 1.0) > 1e-12:
        raise ValueError(f"{AL} is not a left inverse of A = {A}")
    base = scenario_loop("fig5-pd")
    dyn = generated.function("sip_forward_dynamics")
    p = ca.DM(spec.params.vector())

    def fn(x):
        tau = base.f(x)[1] + ca.dot(ca.DM(AL - mp), comp(x[:2]))
        return dyn(x, tau, p)[1], tau

    return Loop(label or f"PD, A^L = [{AL[0]:g}, {AL[1]:g}]", _bind("loop_pd_left_inverse", fn),
                base.x0, base.q_d)


FL_COORDINATES = {"z0": "z0 = theta0 + theta1/2 (the paper's z_0; the project's law)",
                  "z1": "z1 = theta0/2 + theta1/3", "theta0": "theta0"}


def fl_coordinate_loop(coordinate: str) -> Loop:
    """Fig. 5's FL run with the outer PD ``u = -phi_P c - phi_D c'`` of Sec. IV-B-2 acting on
    another coordinate ``c`` (:data:`FL_COORDINATES`) than ``z0``: the generated ``ctrl_fl``
    with zero gains (``h_1 - B~_21/B~_22 h_2``) plus ``(B~_11 - B~_21^2/B~_22) u``, ``B~ = H^-1 B
    H^-1`` from the generated ``sip_inertia``. A hypothesis test, not the project's law."""
    if coordinate not in FL_COORDINATES:
        raise ValueError(f"unknown coordinate {coordinate!r}; choose from {', '.join(FL_COORDINATES)}")
    spec = resolve({"scenario": "fig5-fl"})
    _comp, H, _A = _static(spec)
    Hi = ca.DM(np.linalg.inv(H))
    ctrl = generated.function("ctrl_fl")
    inertia = generated.function("sip_inertia")
    dyn = generated.function("sip_forward_dynamics")
    p, q_d = ca.DM(spec.params.vector()), ca.DM(np.array(spec.q_d, dtype=float))
    kp, kd = spec.gains
    row = {"z0": H[0], "z1": H[1], "theta0": np.array([1.0, 0.0])}[coordinate]
    c_of = ca.DM(row).T

    def fn(x):
        Bt = Hi @ inertia(x[:2], p) @ Hi
        gain = Bt[0, 0] - Bt[1, 0] ** 2 / Bt[1, 1]
        u = -kp * (c_of @ (x[:2] - q_d)) - kd * (c_of @ x[2:])
        tau = ctrl(x, q_d, p, ca.DM([0.0, 0.0])) + gain * u
        return dyn(x, tau, p)[1], tau

    base = scenario_loop("fig5-fl")
    return Loop(f"FL, u on {coordinate}", _bind(f"loop_fl_{coordinate}", fn), base.x0, base.q_d)


def loop_torques(loop: Loop, x: np.ndarray) -> np.ndarray:
    """``tau`` of ``loop`` at each state row of ``x`` (one mapped call)."""
    x = np.asarray(x, dtype=float).reshape(-1, 4)
    if not len(x):
        return np.zeros(0)
    return np.asarray(loop.f.map(len(x))(x.T)[1]).ravel()


# --- MATLAB's ode45 and explicit Euler ----------------------------------------------------------

# Dormand-Prince 5(4) (Dormand & Prince 1980), as MATLAB's ode45 uses it (Shampine & Reichelt,
# "The MATLAB ODE Suite", 1997): nodes, stages, the 5th-order weights it propagates, the
# error weights (5th minus 4th order, FSAL stage 7), and the continuous extension of ntrp45.
_DP_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_DP_A = [[], [1 / 5], [3 / 40, 9 / 40], [44 / 45, -56 / 15, 32 / 9],
         [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
         [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656]]
_DP_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_DP_E = np.array([71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])
_DP_BI = np.array([[1.0, -183 / 64, 37 / 12, -145 / 128], [0.0, 0.0, 0.0, 0.0],
                   [0.0, 1500 / 371, -1000 / 159, 1000 / 371], [0.0, -125 / 32, 125 / 12, -375 / 64],
                   [0.0, 9477 / 3392, -729 / 106, 25515 / 6784], [0.0, -11 / 7, 11 / 3, -55 / 28],
                   [0.0, 3 / 2, -4.0, 5 / 2]])


def _dopri_attempt(f: ca.Function) -> BufferedCall:
    """One Dormand-Prince attempt as one CasADi call: from ``(x, f(x), h, h_new, threshold)``
    the new state ``x + h_new sum b_i k_i`` (stages at ``h``; ``h_new`` is MATLAB's "purified"
    step), the seven stage derivatives (rows of the flat output), MATLAB's weighted error
    ``max_i |sum_j E_j k_j,i| / max(|x_i|, |x_new,i|, threshold)`` (to be multiplied by
    ``|h|``), the torques at stages 2..7 (in order of evaluation) and ``max |x_new|``."""
    x, k1 = ca.MX.sym("x", 4), ca.MX.sym("k1", 4)
    h, h_new, thr = ca.MX.sym("h"), ca.MX.sym("h_new"), ca.MX.sym("thr")
    K, taus = [k1], []
    for i in range(1, 6):
        xdot, tau = f(x + h * sum(a * K[j] for j, a in enumerate(_DP_A[i])))
        K.append(xdot)
        taus.append(tau)
    x_new = x + h_new * sum(b * K[j] for j, b in enumerate(_DP_B) if b)
    k7, tau7 = f(x_new)
    K.append(k7)
    taus.append(tau7)
    err = sum(e * K[j] for j, e in enumerate(_DP_E) if e)
    scale = ca.fmax(ca.fmax(ca.fabs(x), ca.fabs(x_new)), thr)
    fn = ca.Function("dopri5_attempt", [x, k1, h, h_new, thr],
                     [x_new, ca.horzcat(*K), ca.mmax(ca.fabs(err) / scale), ca.vertcat(*taus),
                      ca.mmax(ca.fabs(x_new))])
    return BufferedCall(fn)


@dataclass
class Ode45Result:
    """What MATLAB's ``[t, y] = ode45(f, tspan, y0)`` returns, and its statistics.

    ``t``, ``x``: the solver's own output points (``tspan = [0 T]``: ``refine`` points per step,
    ``refine - 1`` interpolated and the step's end) or the requested times (``t_eval``);
    ``steps``: the accepted step ends (``t[0]`` first); ``log``: ``(t, tau)`` at every
    right-hand-side evaluation in order, rejected attempts included (what a torque logged
    inside the ODE function would hold)."""

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    steps: np.ndarray
    n_failed: int
    n_fevals: int
    log: np.ndarray
    status: str = "ok"
    message: str = ""
    wall_time_s: float = 0.0

    @property
    def n_steps(self) -> int:
        return len(self.steps) - 1


def ode45(loop: Loop, t_final: float, rtol: float = ODE45_DEFAULTS["rtol"],
          atol: float = ODE45_DEFAULTS["atol"], refine: int = ODE45_DEFAULTS["refine"],
          max_step: float | None = None, t_eval: np.ndarray | None = None) -> Ode45Result:
    """Integrate ``loop`` from ``loop.x0`` over ``[0, t_final]`` as MATLAB's ``ode45`` does with
    default options (``NormControl`` off, no events):

    - Dormand-Prince 5(4), FSAL, local extrapolation; error
      ``err = |h| max_i |sum_j E_j k_j,i| / max(|y_i|, |y_new,i|, AbsTol/RelTol)``, a step is
      accepted when ``err <= RelTol``;
    - initial step ``min(MaxStep, htspan)``, cut to ``0.8 RelTol^(1/5) / max_i |f_i(y0)| /
      max(|y0_i|, AbsTol/RelTol)``, with ``htspan`` the first interval of ``tspan``;
    - after an accepted step ``h / max(0.2, 1.25 (err/RelTol)^(1/5))`` (no growth right after
      a rejection); after a rejection ``h max(0.1, 0.8 (RelTol/err)^(1/5))`` the first time,
      ``h/2`` after that; a step within 10 % of the end is stretched to it;
    - ``MaxStep`` defaults to ``t_final / 10``;
    - output: with ``t_eval`` ``None`` (``tspan = [0 T]``), the step ends and ``refine - 1``
      points inside each step from the continuous extension (``Refine`` = 4); otherwise the
      times ``t_eval`` (interpolated, ``Refine`` ignored).

    A run that leaves ``|x| <= 1e6`` or whose step underflows stops with ``status``
    ``"diverged"`` or ``"failed"``; what was computed is kept."""
    start = time.perf_counter()
    attempt = _dopri_attempt(loop.f)
    hmax = 0.1 * t_final if max_step is None else float(max_step)
    threshold, power = atol / rtol, 1.0 / 5.0
    if t_eval is not None:
        t_eval = np.asarray(t_eval, dtype=float)
    htspan = float(t_eval[1] - t_eval[0]) if t_eval is not None else float(t_final)
    t, y = 0.0, loop.x0.copy()
    f1 = np.asarray(loop.f(y)[0], dtype=float).ravel()
    absh = min(hmax, htspan)
    rh = float(np.max(np.abs(f1) / np.maximum(np.abs(y), threshold))) / (0.8 * rtol ** power)
    if absh * rh > 1:
        absh = 1.0 / rh
    absh = max(absh, 16 * np.spacing(t))
    # per accepted step: start time, step, start state, stages; per attempt: start, h, torques
    t0s, hs, ys, Ks, ends = [], [], [], [], []
    att_t, att_h, att_tau = [], [], []
    n_failed = 0
    status, message = "ok", ""
    done = False
    while not done:
        hmin = 16 * np.spacing(t)
        absh = min(hmax, max(hmin, absh))
        h = absh
        if 1.1 * absh >= abs(t_final - t):
            h = absh = t_final - t
            done = True
        no_failed = True
        while True:
            t_new = t_final if done else t + h
            x_new, K, err_w, taus, size = attempt(y, f1, h, t_new - t, threshold)  # "purified" h
            att_t.append(t)
            att_h.append(h)
            att_tau.append(taus.copy())
            h = t_new - t
            err = absh * float(err_w[0])
            if err <= rtol:
                break
            n_failed += 1
            if absh <= hmin:
                status, message = "failed", f"step size underflow at t = {t:.6g} s (h = {absh:.3g})"
                break
            if no_failed:
                no_failed = False
                ratio = (rtol / err) ** power if np.isfinite(err) else 0.0
                absh = max(hmin, absh * max(0.1, 0.8 * ratio))
            else:
                absh = max(hmin, 0.5 * absh)
            h = absh
            done = False
        if status != "ok":
            break
        x_new = x_new.copy()
        t0s.append(t)
        hs.append(h)
        ys.append(y)
        Ks.append(K.copy())
        ends.append(x_new)
        if not float(size[0]) <= 1e6:  # also NaN
            status, message = "diverged", f"diverged at t = {t_new:.6g} s: |state| > 1e6"
            break
        if done:
            break
        if no_failed:
            temp = 1.25 * (err / rtol) ** power
            absh = absh / temp if temp > 0.2 else 5.0 * absh
        t, y, f1 = t_new, x_new, K[-4:].copy()
    t_steps = np.r_[0.0, np.add(t0s, hs)] if t0s else np.zeros(1)
    if t_steps.size > 1:
        t_steps[-1] = t0s[-1] + hs[-1]
    T0, Hs, Y0 = np.array(t0s), np.array(hs), np.array(ys).reshape(-1, 4)
    KK = np.array(Ks).reshape(-1, 7, 4)  # stages k_1..k_7 of each accepted step
    if t_eval is None:
        s = np.arange(1, refine) / refine
        t_in = (T0[:, None] + Hs[:, None] * s[None, :])
        x_in = _ntrp45(Y0, KK, Hs, s)  # (steps, refine - 1, 4)
        t_out = np.column_stack([t_in, t_steps[1:]]).ravel()
        x_out = np.concatenate([x_in, np.array(ends).reshape(-1, 1, 4)], axis=1).reshape(-1, 4)
    else:
        wanted = t_eval[1:][t_eval[1:] <= t_steps[-1] * (1 + 1e-15)]
        k = np.minimum(np.searchsorted(t_steps[1:], wanted), len(T0) - 1)
        x_out = _ntrp45(Y0[k], KK[k], Hs[k], None, (wanted - T0[k]) / Hs[k])[:, 0]
        exact = wanted == t_steps[1:][k]
        x_out[exact] = np.array(ends).reshape(-1, 4)[k[exact]]
        t_out = wanted
    t_out = np.r_[0.0, t_out]
    x_out = np.vstack([loop.x0, x_out])
    taus = np.array(att_tau).reshape(-1, 6)
    c = np.r_[_DP_C[1:], 1.0]
    log = np.column_stack([(np.array(att_t)[:, None] + np.array(att_h)[:, None] * c).ravel(), taus.ravel()])
    log = np.vstack([[0.0, float(loop_torques(loop, loop.x0)[0])], log])
    return Ode45Result(t_out, x_out, loop_torques(loop, x_out), t_steps, n_failed, 1 + 6 * len(att_t), log,
                       status, message, time.perf_counter() - start)


def _ntrp45(y: np.ndarray, K: np.ndarray, h: np.ndarray, s: np.ndarray | None,
            s_each: np.ndarray | None = None) -> np.ndarray:
    """MATLAB's ``ntrp45``: ``y + h sum_j k_j (BI s^[1..4])_j`` for steps ``y`` (n, 4), stages
    ``K`` (n, 7, 4), steps ``h`` (n,), at the fractions ``s`` (shared, (m,)) or ``s_each``
    (one per step). Returns (n, m, 4)."""
    S = (np.tile(s, (len(y), 1)) if s is not None else np.asarray(s_each)[:, None])  # (n, m)
    P = np.stack([S, S ** 2, S ** 3, S ** 4], axis=-1)  # (n, m, 4)
    W = np.einsum("jp,nmp->nmj", _DP_BI, P)  # weights of the 7 stages
    return y[:, None, :] + h[:, None, None] * np.einsum("nmj,nji->nmi", W, K)


def fixed_step(loop: Loop, step: ca.Function, t_final: float, h: float, dt_out: float = 0.01,
               chunk: int = 10_000):
    """Iterate the one-step map ``step`` (``x -> x_next`` at the fixed step ``h``) from
    ``loop.x0`` to ``t_final``, many steps per CasADi call (``mapaccum``), sampled every
    ``dt_out`` (a multiple of ``h``). Returns ``(t, x, tau, status, message)``; a run that
    leaves ``|x| <= 1e6`` stops there with ``"diverged"``."""
    per = int(round(dt_out / h))
    if per < 1 or abs(per * h - dt_out) > 1e-9 * dt_out:
        raise ValueError(f"dt_out ({dt_out:g}) must be a multiple of h ({h:g})")
    n = int(round(t_final / h))
    many = step.mapaccum(min(chunk, n))
    states, x0, done = [loop.x0[None, :]], loop.x0.copy(), 0
    status, message = "ok", ""
    while done < n:
        block = np.asarray(many(x0)).T[: n - done]  # states after each step of the chunk
        bad = ~np.all(np.abs(block) <= 1e6, axis=1)  # also NaN
        if bad.any():
            first = int(np.argmax(bad))
            states.append(block[:first])
            status, message = "diverged", f"diverged at t = {(done + first + 1) * h:.6g} s: |state| > 1e6"
            break
        states.append(block)
        done += len(block)
        x0 = block[-1]
    X = np.vstack(states)
    keep = np.arange(0, len(X), per)
    return keep * h, X[keep], loop_torques(loop, X[keep]), status, message


def euler_step(loop: Loop, h: float) -> ca.Function:
    """Explicit Euler ``x + h f(x)`` on ``loop``: what a quick script might use."""
    x = ca.MX.sym("x", 4)
    return ca.Function("euler_step", [x], [x + h * loop.f(x)[0]])


def generated_step(scenario: str, kind: str, h: float) -> ca.Function:
    """The generated fixed step ``rk4_<c>`` (``kind="rk4"``) or 3-stage Radau IIA ``radau_<c>``
    (``"radau"``) at ``h`` for a preset, as ``--integrator rk4|radau-fixed`` uses them."""
    spec = resolve({"scenario": scenario})
    ctrl = spec.make_controller()
    fn = generated.function(f"{kind}_{ctrl.name}")
    x = ca.MX.sym("x", 4)
    p = ca.DM(spec.params.vector())
    return ca.Function(f"{kind}_step", [x], [fn(x, h, ca.DM(np.array(spec.q_d, dtype=float)), p,
                                                 ca.DM(ctrl.gains.vector()), p)[0]])


# --- the hypotheses --------------------------------------------------------------------------

@dataclass
class Variant:
    """One way of computing Sec. IV-C's figures: a label and, per controller, the figures (or
    ``None`` when the run did not complete) and a note (steps, divergence, ...)."""

    label: str
    figures: dict[str, Figures | None]
    notes: dict[str, str] = field(default_factory=dict)
    per_controller: bool = False  # True: each controller with a setting of its own (a best T)
    check: bool = False  # True: a check of the emulation, not an explanation (left out of "best")


@dataclass
class Hypothesis:
    """One explanation of the gap to the paper, the variants that test it, and the verdict
    computed from their numbers (:func:`verdict`). ``which`` are the figures it can move
    (0, 1: the RMSEs, 2: the cost)."""

    key: str
    title: str
    question: str
    variants: list[Variant]
    which: tuple[int, ...] = (0, 1, 2)
    verdict: str = ""


def within(fig: Figures | None, name: str, which: Sequence[int], tol: float = MATCH_TOL) -> bool:
    """Are the figures ``which`` of ``fig`` all within ``tol`` (relative) of the paper's?"""
    if fig is None:
        return False
    dev = fig.deviation(PAPER[name])
    return all(abs(dev[i]) <= tol for i in which)


def worst(fig: Figures | None, name: str, which: Sequence[int]) -> float:
    """The largest relative deviation from the paper over the figures ``which`` (inf if none)."""
    if fig is None:
        return math.inf
    dev = fig.deviation(PAPER[name])
    return max(abs(dev[i]) for i in which)


def verdict(h: Hypothesis, baseline: Variant) -> str:
    """What the numbers of ``h`` say, per controller and per kind of figure (both RMSEs; the
    cost): the variants that bring them within :data:`MATCH_TOL` of the paper's, or the one
    that comes closest and by how much; and whether ours already is within it."""
    parts = []
    kinds = (("RMSE", tuple(i for i in h.which if i < 2)), ("cost", tuple(i for i in h.which if i == 2)))
    for what, which in kinds:
        if not which:
            continue
        for name in COMPARED:
            tested = [v for v in h.variants if name in v.figures and not v.check]
            if not tested:
                continue
            hits = [v for v in tested if within(v.figures[name], name, which)]
            best = min(tested, key=lambda v, n=name: worst(v.figures[n], n, which))
            dev = worst(best.figures[name], name, which)
            base = worst(baseline.figures[name], name, which)
            ours = f"ours {_pct(base)}; " if base <= MATCH_TOL else ""
            if hits:
                text = f"{ours}within 5 % with {len(hits)} variant(s), best '{best.label}' ({_pct(dev)})"
            else:
                text = f"{ours}none within 5 %, closest '{best.label}' ({_pct(dev)})"
            parts.append(f"{LABELS[name]} {what}: {text}")
    return "; ".join(parts) + "."


def _pct(x: float) -> str:
    if not np.isfinite(x):
        return "n/a"
    return f"{100 * x:.0f} %" if abs(x) >= 0.095 else f"{100 * x:.1f} %"


@dataclass
class Study:
    """The Sec. IV-C study: the runs, the horizon study, the hypotheses with their verdicts,
    and ``ode45``'s runs at each horizon (own points)."""

    runs: dict[str, Trajectory]
    horizon: HorizonStudy
    hypotheses: list[Hypothesis]
    baseline: Variant
    level: str
    ode45_by_horizon: dict[float, dict[str, Ode45Result]] = field(default_factory=dict)
    wall_time_s: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)

    def best(self, name: str, which: Sequence[int]) -> tuple[Hypothesis, Variant]:
        """The hypothesis and variant that bring controller ``name``'s figures ``which``
        closest to the paper's (smallest largest relative deviation)."""
        pairs = [(h, v) for h in self.hypotheses if set(which) <= set(h.which)
                 for v in h.variants if name in v.figures and not v.check]
        return min(pairs, key=lambda hv: worst(hv[1].figures[name], name, which))


LEVELS = ("standard", "full")  # "full" adds the costliest variants (see hypotheses)


def _figs(t, x, tau, status) -> Figures | None:
    return figures(t, x, tau) if status == "ok" else None


def _uniform(T: float, dt: float) -> np.ndarray:
    return np.linspace(0.0, T, int(round(T / dt)) + 1)


@dataclass
class _Context:
    runs: dict[str, Trajectory]
    loops: dict[str, Loop]
    T: float
    dt: float  # the output sampling of the runs [s]
    baseline: Variant
    horizon: HorizonStudy
    full: bool
    ode_own: dict[float, dict[str, Ode45Result]] = field(default_factory=dict)
    fine: dict[str, Trajectory] = field(default_factory=dict)

    def ode45_own(self, T: float) -> dict[str, Ode45Result]:
        """``[t, y] = ode45(f, [0 T], x0)`` for each controller (cached)."""
        if T not in self.ode_own:
            self.ode_own[T] = {n: ode45(self.loops[n], T) for n in COMPARED}
        return self.ode_own[T]


def _horizon(c: _Context) -> Hypothesis:
    hs = c.horizon
    variants = [Variant(f"uniform {c.dt:g} s, T = {T:g} s", {n: hs.rows[n][T] for n in COMPARED})
                for T in hs.horizons]
    variants.append(Variant(f"each controller at its own best T in (0, {hs.t_max:g}] s for both RMSEs",
                            {n: hs.joint[n][1] for n in COMPARED},
                            {n: f"T = {hs.joint[n][0]:.2f} s" for n in COMPARED}, per_controller=True))
    return Hypothesis("a", "the horizon",
                      f"Is there a horizon T at which our runs (uniform samples every {c.dt:g} s) give "
                      "the paper's figures?", variants)


def _sampling(c: _Context) -> Hypothesis:
    c.fine = {n: execute(dataclasses.replace(resolve({"scenario": n}), t_final=c.T, dt=FINE_DT))
              for n in COMPARED}
    variants = []
    for dt in (0.001, 0.01, 0.05, 0.1, 0.5):
        k = int(round(dt / FINE_DT))
        variants.append(Variant(f"uniform {dt:g} s, T = {c.T:g} s", {
            n: figures(c.fine[n].t[::k], c.fine[n].x[::k], c.fine[n].tau[::k]) for n in COMPARED}))
    own = c.ode45_own(c.T)
    ends = {n: np.isin(r.t, r.steps) for n, r in own.items()}
    variants.append(Variant(f"ode45's step ends only (Refine 1), T = {c.T:g} s", {
        n: _figs(r.t[ends[n]], r.x[ends[n]], r.tau[ends[n]], r.status) for n, r in own.items()}))
    for T in c.horizon.horizons:
        runs = c.ode45_own(T)
        variants.append(Variant(f"ode45's own points (Refine 4), T = {T:g} s", {
            n: _figs(r.t, r.x, r.tau, r.status) for n, r in runs.items()},
            {n: f"{r.n_steps} steps" for n, r in runs.items()}))
    # how much of that is the emulation's own sensitivity: the best of those horizons again, from
    # a start moved at rounding level (the stiff runs' step sequences are chaotic at that level)
    own_T = [v for v in variants if v.label.startswith("ode45's own points")]
    best = min(own_T, key=lambda v: max(worst(v.figures.get(n), n, (0, 1)) for n in ("fig5-ida", "fig5-fl")))
    T_best = float(best.label.rsplit("T = ", 1)[1].split(" s")[0])
    moved = {n: ode45(dataclasses.replace(c.loops[n], x0=c.loops[n].x0 * (1 + 1e-12)), T_best)
             for n in COMPARED}
    variants.append(Variant(f"ode45's own points (Refine 4), T = {T_best:g} s, start x (1 + 1e-12)", {
        n: _figs(r.t, r.x, r.tau, r.status) for n, r in moved.items()},
        {n: f"{r.n_steps} steps" for n, r in moved.items()}, check=True))
    return Hypothesis("b", "the sampling of the RMSE",
                      "Does the spacing of uniform samples, or taking the samples at the solver's own "
                      "points instead of uniformly in time (MATLAB's `[t, y] = ode45(f, [0 T], y0)` "
                      "returns each step's end and 3 points interpolated inside it, Refine = 4), give "
                      "the paper's figures? ode45 is emulated on the generated closed loop (RelTol "
                      "1e-3, AbsTol 1e-6, MaxStep T/10); its steps depend on T, so each T is its own run.",
                      variants)


def _solver(c: _Context) -> Hypothesis:
    grid = _uniform(c.T, 0.01)
    tv = {n: ode45(c.loops[n], c.T, t_eval=grid) for n in COMPARED}
    variants = [Variant(f"ode45, tspan = 0:0.01:{c.T:g}",
                        {n: _figs(r.t, r.x, r.tau, r.status) for n, r in tv.items()},
                        {n: f"{r.n_steps} steps, {r.n_failed} failed" for n, r in tv.items()})]
    if c.full:
        from scipy.integrate import solve_ivp

        for label, kw in (("t_eval every 0.01 s", {"t_eval": grid}), ("its own steps", {})):
            figs, notes = {}, {}
            for n in COMPARED:
                f = BufferedCall(c.loops[n].f)
                sol = solve_ivp(lambda _t, x, f=f: f(x)[0].copy(), (0.0, c.T), c.loops[n].x0, method="RK45",
                                rtol=ODE45_DEFAULTS["rtol"], atol=ODE45_DEFAULTS["atol"], **kw)
                X = sol.y.T
                figs[n] = _figs(sol.t, X, loop_torques(c.loops[n], X), "ok" if sol.success else "failed")
                notes[n] = (f"{len(sol.t) - 1} steps, " if not kw else "") + f"{sol.nfev} f-evals"
            variants.append(Variant(f"SciPy RK45 (rtol 1e-3, atol 1e-6), {label}", figs, notes))
    return Hypothesis("c", "an explicit solver at ode45's default tolerances",
                      "Does Dormand-Prince 5(4) at RelTol 1e-3, AbsTol 1e-6 on this stiff closed loop "
                      "(eigenvalues of several hundred 1/s) follow another trajectory than ours? "
                      f"Output every 0.01 s, T = {c.T:g} s.", variants)


def _fixed(c: _Context) -> Hypothesis:
    steps = (1e-2, 5e-3, 1e-3)
    runs = [*(("rk4", h) for h in steps), ("radau", 1e-2), *(("euler", h) for h in steps)]
    if c.full:
        runs += [("radau", 1e-3), ("euler", 1e-4)]
    names = {"rk4": "RK4 (generated rk4_<c>)", "radau": "Radau IIA (generated radau_<c>)",
             "euler": "explicit Euler"}
    variants = []
    for kind, h in runs:
        figs, notes = {}, {}
        for n in COMPARED:
            step = euler_step(c.loops[n], h) if kind == "euler" else generated_step(n, kind, h)
            t, X, tau, status, message = fixed_step(c.loops[n], step, c.T, h)
            figs[n] = _figs(t, X, tau, status)
            notes[n] = message
        variants.append(Variant(f"{names[kind]}, h = {h:g} s", figs, notes))
    return Hypothesis("d", "a fixed-step solver",
                      f"Does a fixed-step solver (output every 0.01 s, T = {c.T:g} s) give the paper's "
                      "figures?", variants)


def _costs(c: _Context) -> Hypothesis:
    own = c.ode45_own(c.T)
    sources = {"uniform 1 ms": {n: (c.fine[n].t, c.fine[n].tau) for n in COMPARED},
               "ode45's own points": {n: (r.t, r.tau) for n, r in own.items()},
               "ode45's step ends": {n: (r.t[np.isin(r.t, r.steps)], r.tau[np.isin(r.t, r.steps)])
                                     for n, r in own.items()},
               "every ode45 evaluation, in order": {n: (r.log[:, 0], r.log[:, 1]) for n, r in own.items()}}
    readings = [("|int tau dt|", "uniform 1 ms", lambda t, u: abs(np.trapezoid(u, t))),
                ("int |tau| dt", "uniform 1 ms", lambda t, u: np.trapezoid(np.abs(u), t)),
                ("int tau^2 dt", "uniform 1 ms", lambda t, u: np.trapezoid(u ** 2, t)),
                ("sqrt(int tau^2 dt)", "uniform 1 ms", lambda t, u: math.sqrt(np.trapezoid(u ** 2, t))),
                ("max |tau|", "uniform 1 ms", lambda t, u: float(np.max(np.abs(u)))),
                ("|sum tau| 0.01 s (rectangles)", "uniform 1 ms",
                 lambda t, u: abs(float(np.sum(u[:-1:10]))) * 0.01),
                ("|int tau dt|", "ode45's own points", lambda t, u: abs(np.trapezoid(u, t))),
                ("|int tau dt|", "ode45's step ends", lambda t, u: abs(np.trapezoid(u, t))),
                ("|trapz(t, tau)|", "every ode45 evaluation, in order", lambda t, u: abs(np.trapezoid(u, t)))]
    variants = []
    for label, src, fn in readings:
        figs = {}
        for n in COMPARED:
            b = c.baseline.figures[n]
            figs[n] = Figures(b.rmse0, b.rmse1, float(fn(*sources[src][n])))
        variants.append(Variant(f"{label}, {src}", figs))
    return Hypothesis("e", "other readings of \"cost\"",
                      f"Does another reading of the cost (T = {c.T:g} s), or computing it on ode45's points "
                      "or on a torque logged inside the ODE function (every stage, rejected attempts "
                      "included), give the paper's three costs?", variants, which=(2,))


def _start(c: _Context) -> Hypothesis:
    variants = []
    for label, q0 in (("[-6.18, 6.87] (Fig. 5's caption)", (-6.18, 6.87)),
                      ("[-6.1875, 6.8720] (MODEL.md)", (-6.1875, 6.8720))):
        figs = {}
        for n in COMPARED:
            tr = execute(resolve({"scenario": n, "t_final": c.T, "q0": q0}))
            figs[n] = trajectory_figures(tr) if tr.ok else None
        variants.append(Variant(f"start {label}, T = {c.T:g} s", figs))
    return Hypothesis("f", "the start", "Does the start the paper prints (rounded) change the figures?",
                      variants)


def _laws(c: _Context) -> Hypothesis:
    from scipy.integrate import solve_ivp

    grid = _uniform(c.T, 0.01)
    variants = []
    inverses = (((0.8, 0.4), " (Moore-Penrose: ours, rebuilt)"), ((1.0, 0.0), ""), ((0.0, 2.0), ""))
    loops = [("fig5-pd", pd_left_inverse_loop(AL), f"PD with A^L = [{AL[0]:g}, {AL[1]:g}]{tag}")
             for AL, tag in inverses]
    loops += [("fig5-fl", fl_coordinate_loop(k), f"FL with u on {k}{' (ours, rebuilt)' if k == 'z0' else ''}")
              for k in FL_COORDINATES]
    for name, loop, label in loops:
        f = BufferedCall(loop.f)
        sol = solve_ivp(lambda _t, x, f=f: f(x)[0].copy(), (0.0, c.T), loop.x0, method="LSODA",
                        rtol=1e-8, atol=1e-10, t_eval=grid)
        X = sol.y.T
        ok = sol.success and len(sol.t) == len(grid)
        ts = metrics.settling_time(sol.t, X[:, :2], loop.q_d) if ok else None
        fig = _figs(sol.t, X, loop_torques(loop, X), "ok" if ok else "failed")
        variants.append(Variant(label, {name: fig},
                                {name: sol.message if not ok else
                                 ("does not settle" if ts is None else f"settles at {ts:.1f} s")}))
    return Hypothesis("g", "other readings of the PD and FL laws",
                      "Does another left inverse A^L of A in the PD law, or the FL law's outer PD acting "
                      "on another coordinate than z0, give the paper's figures? (LSODA at rtol 1e-8 on "
                      "loops rebuilt from generated functions; the rows marked 'rebuilt' are the "
                      "project's laws built the same way and must equal ours.)", variants)


def _plant(c: _Context) -> Hypothesis:
    variants = []
    for key, factor in (("beta", 0.8), ("beta", 1.2), ("D", 0.8), ("D", 1.2)):
        figs = {}
        for n in COMPARED:
            spec = resolve({"scenario": n, "t_final": c.T})
            params = dataclasses.replace(spec.params, **{key: getattr(spec.params, key) * factor})
            tr = execute(dataclasses.replace(spec, params=params))
            figs[n] = trajectory_figures(tr) if tr.ok else None
        variants.append(Variant(f"{key} x {factor:g}", figs))
    return Hypothesis("h", "a plant that differs from ours",
                      "How far do the figures move if the paper's plant (and the controllers' model of "
                      "it) differs from ours by 20 % in the damping beta or the diameter D? (q_sv does "
                      "not change: neither enters eq. (2).)", variants)


STEPS = (("a", _horizon), ("b", _sampling), ("c", _solver), ("d", _fixed), ("e", _costs), ("f", _start),
         ("g", _laws), ("h", _plant))


def study(runs: Mapping[str, Trajectory], level: str = "standard",
          progress: Callable[[str], None] | None = None, horizons: Sequence[float] = HORIZONS) -> Study:
    """Sec. IV-C's horizon study and the test of each explanation of the gap to the paper, on
    the same three runs: ``runs`` holds ``fig5-ida``, ``fig5-pd``, ``fig5-fl`` to
    ``max(horizons)`` (:data:`STUDY_HORIZON_S`) with the project's solver (what ``sipctl
    reproduce`` ran); every other run of the study goes to that horizon too.

    (a) the horizon; (b) the sampling of the RMSE (uniform spacing; ``ode45``'s own points at
    each horizon); (c) an explicit solver at ``ode45``'s default tolerances; (d) fixed-step
    solvers; (e) other readings of "cost"; (f) the start; (g) other readings of the PD and FL
    laws; (h) a plant that differs from ours. ``level="full"`` adds SciPy's RK45 to (c) and
    Radau IIA at ``h = 1e-3`` and Euler at ``h = 1e-4`` to (d)."""
    if level not in LEVELS:
        raise ValueError(f"unknown study level {level!r}; choose from {', '.join(LEVELS)}")
    say = progress or (lambda _text: None)
    start = time.perf_counter()
    T = float(max(horizons))
    runs = {n: runs[n] for n in COMPARED}
    hs = horizon_study(runs, horizons)
    dt = float(runs["fig5-ida"].t[1] - runs["fig5-ida"].t[0])
    baseline = Variant(f"ours: T = {T:g} s, uniform {dt:g} s, {runs['fig5-ida'].integrator}",
                       {n: trajectory_figures(runs[n], T) for n in COMPARED})
    c = _Context(runs, {n: scenario_loop(n) for n in COMPARED}, T, dt, baseline, hs, level == "full")
    out, timings = [], {}
    for key, fn in STEPS:
        t0 = time.perf_counter()
        h = fn(c)
        h.verdict = verdict(h, baseline)
        out.append(h)
        timings[key] = time.perf_counter() - t0
        say(f"Sec. IV-C ({key}) {h.title}: {timings[key]:.1f} s")
    return Study(runs, hs, out, baseline, level, c.ode_own, time.perf_counter() - start, timings)


# --- the report's sections ---------------------------------------------------------------------

def _md(text: str) -> str:
    """Text for a Markdown table cell (``|`` escaped)."""
    return str(text).replace("|", "\\|")


def _cell(fig: Figures | None, name: str, i: int) -> str:
    if fig is None:
        return "did not complete"
    v, p = fig.values()[i], PAPER[name].values()[i]
    return f"{v:.4g} ({'+' if v >= p else ''}{_pct((v - p) / p)})"


def _table(first: str, names: Sequence[str], which: Sequence[int], rows: Sequence[tuple[str, list[str]]],
           notes: bool = False) -> list[str]:
    """A Markdown table: a column per (controller, figure), the paper's row first."""
    extra = ["notes"] if notes else []
    cols = [first, *(f"{LABELS[n]} {FIGURE_NAMES[i]}" for n in names for i in which), *extra]
    paper = ["**paper**", *(f"**{PAPER[n].values()[i]:.4f}**" for n in names for i in which),
             *([""] * len(extra))]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols), "| " + " | ".join(paper) + " |"]
    return out + ["| " + " | ".join([_md(label), *cells]) + " |" for label, cells in rows]


def horizon_markdown(hs: HorizonStudy, dt: float) -> list[str]:
    """The horizon study as Markdown: the figures at each horizon beside the paper's, the
    horizon among them closest to each, and the time at which ours comes closest."""
    lines = [f"Prefixes of one run per controller to {hs.t_max:g} s (uniform samples every {dt:g} s; a "
             "prefix equals a run to that horizon up to the integration tolerance). Each cell: ours "
             "(deviation from the paper).", ""]
    rows = [(f"{T:g}", [_cell(hs.rows[n][T], n, i) for n in COMPARED for i in range(3)]) for T in hs.horizons]
    rows.append(("closest of these", [f"{hs.closest[n][i]:g} s" for n in COMPARED for i in range(3)]))
    rows.append((f"T in (0, {hs.t_max:g}] where ours comes closest",
                 [f"{hs.best[n][i][0]:.2f} s ({hs.best[n][i][1]:.4g})" for n in COMPARED for i in range(3)]))
    return lines + _table("T [s]", COMPARED, (0, 1, 2), rows)


def hypothesis_markdown(h: Hypothesis, baseline: Variant) -> list[str]:
    """One hypothesis: the question, a table of its variants beside ours and the paper's, and the
    verdict."""
    names = [n for n in COMPARED if any(n in v.figures for v in h.variants)]
    rows = []
    for v in [baseline, *h.variants]:
        cells = [_cell(v.figures.get(n), n, i) if n in v.figures else "" for n in names for i in h.which]
        notes = "; ".join(f"{LABELS[n]}: {s}" for n, s in v.notes.items() if s)
        rows.append((f"*{v.label}*" if v is baseline else v.label, [*cells, _md(notes)]))
    table = _table("variant", names, h.which, rows, notes=True)
    return [f"#### ({h.key}) {h.title}", "", h.question, "", *table, "", f"**Verdict:** {h.verdict}", ""]


def _joint_best(s: Study, names: Sequence[str], which: Sequence[int]) -> tuple[Hypothesis, Variant, float]:
    pairs = [(h, v) for h in s.hypotheses if set(which) <= set(h.which) for v in h.variants
             if all(n in v.figures for n in names) and not (v.per_controller or v.check)]
    h, v = min(pairs, key=lambda hv: max(worst(hv[1].figures[n], n, which) for n in names))
    return h, v, max(worst(v.figures[n], n, which) for n in names)


def conclusion_markdown(s: Study) -> list[str]:
    """What the evidence supports, computed from the study's numbers: per controller the
    closest explanation of the RMSE and of the cost, whether one horizon can give the paper's
    figures, how well-conditioned the cost is, and the orderings."""
    hs = s.horizon
    base = s.baseline
    lines = []
    unexplained = []
    for name in COMPARED:
        h, v = s.best(name, (0, 1))
        hc, vc = s.best(name, (2,))
        r, c = worst(v.figures[name], name, (0, 1)), worst(vc.figures[name], name, (2,))
        T_all, dev_all = hs.common([name], (0, 1, 2))
        for what, dev in (("RMSE", r), ("cost", c)):
            if dev > MATCH_TOL:
                unexplained.append(f"{LABELS[name]}'s {what} (closest {_pct(dev)})")
        ours_r, ours_c = worst(base.figures[name], name, (0, 1)), worst(base.figures[name], name, (2,))
        lines.append(
            f"- **{LABELS[name]}**: ours is off by up to {_pct(ours_r)} on the "
            f"RMSE and {_pct(ours_c)} on the cost. Closest RMSE: ({h.key}) "
            f"'{v.label}', off by up to {_pct(r)}; closest cost: ({hc.key}) '{vc.label}', off by {_pct(c)}. "
            f"On our uniform samples the best single horizon for all three figures, T = {T_all:.2f} s, "
            f"leaves them up to {_pct(dev_all)} off.")
    pair = ("fig5-ida", "fig5-fl")
    h, v, dev = _joint_best(s, pair, (0, 1))
    T_c, dev_c = hs.common(pair)
    own = max(worst(hs.joint[n][1], n, (0, 1)) for n in pair)
    fl_T, fl_ts = hs.joint["fig5-fl"][0], s.runs["fig5-fl"].settle_time
    late = (f", but FL's horizon would end before FL settles ({fl_ts:.1f} s)"
            if fl_ts is not None and fl_T < fl_ts else "")
    each = ", ".join(f"{LABELS[n]} {hs.joint[n][0]:.1f} s" for n in pair)
    sampling = next((x for x in s.hypotheses if x.key == "b"), None)
    moved = next((x for x in (sampling.variants if sampling else []) if x.label.endswith("(1 + 1e-12)")),
                 None)
    if moved is not None and moved.label.startswith(v.label + ","):
        spread = max(abs(moved.figures[n].deviation(v.figures[n])[i]) for n in pair for i in (0, 1)
                     if moved.figures.get(n) and v.figures.get(n))
        late += (f"; a rounding-level change of the start moves these figures by up to {_pct(spread)}, "
                 "the emulation's own uncertainty")
    lines += ["", (f"- **Supported**: ({h.key}) '{v.label}' gives IDA-PBC's and FL's RMSE (all four numbers) "
                   f"within {_pct(dev)} of the paper's, one setting for both. Uniform sampling at one "
                   f"horizon for both comes no closer than {_pct(dev_c)} (T = {T_c:.1f} s); with a horizon "
                   f"of its own for each ({each}) within {_pct(own)}{late}.")
              if dev <= MATCH_TOL else
              f"- No single setting gives IDA-PBC's and FL's RMSE together within 5 % (closest: ({h.key}) "
              f"'{v.label}', {_pct(dev)})."]
    lines.append("- **Not explained** by any variant tested (within 5 %): "
                 + ("; ".join(unexplained) if unexplained else "nothing") + ".")
    ratio = {n: float(np.trapezoid(np.abs(s.runs[n].tau), s.runs[n].t)) / max(s.runs[n].control_cost, 1e-300)
             for n in COMPARED}
    plant = next((h for h in s.hypotheses if h.key == "h"), None)
    text = ("- **The cost is ill-conditioned**: |int tau dt| is a small difference of large torques "
            "(int |tau| dt is " + ", ".join(f"{ratio[n]:.1f}x" for n in COMPARED) + " of it for "
            + ", ".join(LABELS[n] for n in COMPARED) + ")")
    if plant is not None:
        move = {i: max(abs(v.figures[n].deviation(base.figures[n])[i]) for v in plant.variants
                       for n in COMPARED if v.figures.get(n) is not None) for i in range(3)}
        text += (f"; a 20 % change of beta or D moves the costs by up to {_pct(move[2])} but the RMSEs by at "
                 f"most {_pct(max(move[0], move[1]))}")
    lines += [text + ".", "", "Orderings (lowest first):", "",
              "| | RMSE theta0 | RMSE theta1 | cost |", "|---|---|---|---|"]
    rows = [("paper", PAPER), (base.label, base.figures)]
    if dev <= MATCH_TOL:
        rows.append((v.label, v.figures))
    for label, figs in rows:
        lines.append(f"| {_md(label)} | " + " | ".join(ordering({n: figs[n].values()[i] for n in COMPARED})
                                                       for i in range(3)) + " |")
    agree = [FIGURE_NAMES[i] for i in range(3) if ordering({n: base.figures[n].values()[i] for n in COMPARED})
             == ordering({n: PAPER[n].values()[i] for n in COMPARED})]
    differ = [f for f in FIGURE_NAMES if f not in agree]
    lines += ["", "Ours agrees with the paper's ordering on "
              + (", ".join(agree) if agree else "none of the three")
              + (f" and not on {', '.join(differ)}" if differ else "") + "."]
    return lines
