"""Study-only emulations of how the paper may have computed its numbers: not integrators of the
toolkit (those are :mod:`sipctl.simulation.integrators`), but the solvers and readings that the
Sec. IV-C study (:mod:`sipctl.paper.comparison`) tests as explanations of the gap between our
figures and the paper's.

- :func:`ode45`: MATLAB's ``ode45`` (the Dormand-Prince 5(4) pair with MATLAB's error norm,
  step-size rules, default ``MaxStep`` of a tenth of the span and ``Refine`` = 4 output points
  per step) on the generated closed-loop right-hand side ``closed_loop_<c>``;
- :func:`fixed_step`: a one-step map iterated at a fixed step (explicit Euler
  (:func:`euler_step`), the generated RK4 and Radau IIA steps (:func:`generated_step`));
- :func:`pd_left_inverse_loop`, :func:`fl_coordinate_loop`: other readings of the PD and FL
  laws of Sec. IV-B, built from generated functions for the hypothesis tests only (the
  project's laws are the generated ``ctrl_<c>``).

They keep the toolkit's divergence bound and message (:mod:`sipctl.simulation.divergence`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from sipctl.model.calls import BufferedCall
from sipctl.model.catalogue import catalogue, model
from sipctl.settings import RunSpec, resolve
from sipctl.simulation import divergence

ODE45_DEFAULTS = {"rtol": 1e-3, "atol": 1e-6, "refine": 4}  # MATLAB's odeset defaults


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
    g = ctrl.function("closed_loop")
    q_d = np.array(spec.q_d, dtype=float)
    args = (ca.DM(q_d), ca.DM(spec.params.vector()), ca.DM(ctrl.gains.vector()))

    def fn(x):
        out = g(x, *args)
        return out[0], out[1]

    return Loop(ctrl.title, _bind(f"loop_{ctrl.name}", fn),
                np.array([*spec.q0, *spec.dq0], dtype=float), q_d)


def _static(spec: RunSpec):
    """``q -> k H q + G(q)`` (eq. (2) at ``tau = 0``) and the constants ``H``, ``A`` read off
    the generated ``sip_static`` (``G + k H q - A tau``): no model written by hand."""
    static = model().function("static")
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
    dyn = model().function("forward_dynamics")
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
    ctrl = catalogue().controller("fl").function("ctrl")
    inertia = model().function("inertia")
    dyn = model().function("forward_dynamics")
    p, q_d = ca.DM(spec.params.vector()), ca.DM(np.array(spec.q_d, dtype=float))
    kp, kd = spec.gains.values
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
        if not float(size[0]) <= divergence.DIVERGENCE_BOUND:  # also NaN
            status, message = "diverged", divergence.message(t_new)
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
        first = divergence.first_diverged(block)
        if first is not None:
            states.append(block[:first])
            status, message = "diverged", divergence.message((done + first + 1) * h)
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
    fn = ctrl.function(kind)
    x = ca.MX.sym("x", 4)
    p = ca.DM(spec.params.vector())
    return ca.Function(f"{kind}_step", [x], [fn(x, h, ca.DM(np.array(spec.q_d, dtype=float)), p,
                                                 ca.DM(ctrl.gains.vector()), p)[0]])
