"""Closed-loop simulation with the generated functions only.

One path serves every controller: the closed loop ``xdot = f(x, q_d, params, gains)`` of
eq. (1) with ``tau`` from the controller's generated law, integrated by

- ``radau`` (default): the generated 3-stage Radau IIA step (order 5, L-stable) with the
  embedded error estimate of RADAU5; the step-size loop runs in C too (``integrate_radau_*``:
  hundreds of attempts per call); the output grid is read off each step's collocation
  polynomial (dense output), so steps are as long as the error control allows;
- ``radau-fixed``: the generated fixed-step Radau IIA (``--h``);
- ``rk4``: generated explicit RK4 at fixed ``--h`` (the naive method MODEL.md warns about);
- ``scipy-radau``, ``scipy-bdf``, ``scipy-lsoda``: ``scipy.integrate.solve_ivp`` on the
  generated right-hand side and its generated Jacobian (references).

Every path shares one divergence check, a terminal event: a state that is non-finite or beyond
:data:`DIVERGENCE_BOUND` at an output sample or at the end of any accepted step ends the run
as ``diverged`` at the time the bound is crossed (located inside the step on its dense output,
or the step's end for the fixed-step integrators), with the samples before it kept. Every
path has the same limit of :data:`MAX_ATTEMPTS` step attempts (a fixed-step run that needs
more is refused before it starts).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from sipctl import limits
from sipctl.metrics import AUTO_CAP_S, HOLD_S, SETTLE_TOL, hold_index, sample_error
from sipctl.model import generated
from sipctl.model.calls import BufferedCall, mapped
from sipctl.model.controllers import Controller
from sipctl.params import ParameterError, PhysicalParams
from sipctl.simulation import radau
from sipctl.simulation.radau import N_STATE
from sipctl.simulation.trajectory import Trajectory

INTEGRATORS = ("radau", "radau-fixed", "rk4", "scipy-radau", "scipy-bdf", "scipy-lsoda")
FIXED_STEP = ("radau-fixed", "rk4")  # the integrators that take steps of --h
DIVERGENCE_BOUND = 1e6  # |state| beyond this is called divergence


def simulate(ctrl: Controller, params: PhysicalParams, q0, dq0=(0.0, 0.0), q_d=(0.0, 0.0),
             t_final: float | str = 10.0, dt_out: float = 0.01, integrator: str = "radau",
             rtol: float = 1e-6, atol: float = 1e-6, h: float = 1e-4,
             progress: Callable[[float], None] | None = None,
             model: PhysicalParams | None = None, settle_tol: float = SETTLE_TOL,
             hold: float = HOLD_S, t_cap: float = AUTO_CAP_S,
             control_rate: float | None = None) -> Trajectory:
    """Simulate the closed loop from ``(q0, dq0)`` to ``t_final``, sampled every ``dt_out``.

    ``control_rate`` (Hz) makes the controller discrete: its law is evaluated every
    ``1 / control_rate`` seconds and the torque held in between (zero-order hold, as a
    controller on a real-time computer would act; :func:`_sampled_loop`); default: continuous.

    ``t_final="auto"`` integrates until the run has settled within ``settle_tol`` and stayed
    there for ``hold`` seconds (:func:`sipctl.metrics.hold_index`), or until ``t_cap``; the
    run ends at that sample, nothing is integrated twice.

    ``h`` is the step of the fixed-step integrators (``radau-fixed``, ``rk4``: steps of at
    most ``h`` landing on every sample; a run that needs more than :data:`MAX_ATTEMPTS` steps
    is refused) and the first trial step of the adaptive generated driver. For ``radau-fixed``,
    ``rtol`` and ``atol`` are the tolerance its Newton iteration must reach in every step
    (:func:`_fixed`).

    ``params`` is the plant; ``model`` (default: the same) is what the controller believes
    the plant to be, for robustness studies. A run that diverges (:func:`step_divergence`) or
    whose integrator fails stops there with ``status`` and ``message`` saying when and why;
    what was computed until then is kept. ``settle_tol`` is the band of the settling figures
    (:mod:`sipctl.metrics`).
    The largest ``|theta0|``, ``|theta1|`` the run visited are in ``stats["max_abs_theta"]``;
    a run that leaves the quadrature's verified domain says so in ``warnings``.
    """
    if integrator not in INTEGRATORS:
        raise ParameterError(f"unknown integrator {integrator!r}; choose from {', '.join(INTEGRATORS)}")
    auto = isinstance(t_final, str)
    if auto and t_final != "auto":
        raise ParameterError(f"t-final must be a positive number or 'auto', got {t_final!r}")
    horizon = t_cap if auto else t_final
    for name, v in (("t-final" if not auto else "t-cap", horizon), ("dt-out", dt_out), ("rtol", rtol),
                    ("atol", atol), ("h", h), ("settle-tol", settle_tol), ("hold", hold)):
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be a positive number, got {v}")
    if control_rate is not None:
        if not (math.isfinite(control_rate) and control_rate > 0):
            raise ParameterError(f"control-rate must be a positive number of Hz, got {control_rate}")
        if integrator != "radau":
            raise ParameterError("--control-rate runs on the generated adaptive Radau IIA driver "
                                 f"(integrator radau), not {integrator}")
    x0 = np.array([*q0, *dq0], dtype=float)
    if x0.shape != (4,) or not np.all(np.isfinite(x0)):
        raise ParameterError(f"initial state must be 4 finite numbers, got {x0}")
    q_d = np.asarray(q_d, dtype=float)
    if q_d.shape != (2,) or not np.all(np.isfinite(q_d)):
        raise ParameterError(f"q_d must be 2 finite numbers, got {q_d}")
    for name, v in (("q0", x0[:2]), ("dq0", x0[2:]), ("q_d", q_d)):
        if np.any(np.abs(v) > DIVERGENCE_BOUND):  # a run there has diverged before it starts
            raise ParameterError(f"{name} must be within +-{DIVERGENCE_BOUND:g} (the divergence bound), "
                                 f"got [{v[0]:g}, {v[1]:g}]")
    limits.check_run(horizon, dt_out)
    if integrator in FIXED_STEP:
        limits.check_fixed_steps(horizon, dt_out, h, MAX_ATTEMPTS)
    grid = output_grid(horizon, dt_out)
    stop = None
    if auto:
        def stop(t: np.ndarray, X: np.ndarray) -> int | None:
            return hold_index(t, sample_error(X[:, :2], q_d), settle_tol, hold)
    model = params if model is None else model
    python_law = getattr(ctrl, "fn", None) is not None  # sipctl.laws.PythonLaw: tau = fn(t, x)
    if python_law and not integrator.startswith("scipy"):
        raise ParameterError("a controller given as a Python callable runs on SciPy's integrators, "
                             f"not {integrator}")
    if python_law and (model != params or control_rate is not None):
        raise ParameterError("a Python callable is its own model and runs continuously: "
                             "no model, no control_rate")
    if model != params and integrator.startswith("scipy"):
        raise ParameterError("a controller model different from the plant needs a generated integrator")
    args = (q_d, params.vector(), ctrl.gains.vector(), model.vector())
    start = time.perf_counter()
    held_tau = None
    if control_rate is not None:
        states, held_tau, status, message, stats = _sampled_loop(ctrl, x0, grid, args, rtol, atol, h,
                                                                 progress, stop, control_rate)
    else:
        runner = {"radau": _generated_loop, "radau-fixed": _fixed,
                  "rk4": _fixed}.get(integrator, _scipy)
        states, status, message, stats = runner(ctrl, integrator, x0, grid, args, rtol, atol, h, progress,
                                                stop)
    states = np.asarray(states).reshape(-1, 4)
    if auto:
        held = status == "ok" and stop(grid[:len(states)], states) == len(states) - 1
        stats["t_final"] = "auto"
        stats["stopped"] = "held" if held else "cap"
        if status == "ok" and not held:
            message = (f"did not settle within {settle_tol:g} rad and hold {hold:g} s "
                       f"by the cap, t = {t_cap:g} s")

    n = len(states)
    if held_tau is not None:
        tau = held_tau
    elif python_law:
        tau = np.array([ctrl.torque(t, x) for t, x in zip(grid, states, strict=False)])
    else:
        tau = mapped(f"ctrl_{ctrl.name}", n)(
            states.ravel(), np.tile(q_d, n), np.tile(model.vector(), n),  # the controller sees its model
            np.tile(ctrl.gains.vector(), n))[0].copy() if n else np.zeros(0)
    visited = np.maximum(stats.pop("max_abs_theta", np.zeros(2)), np.max(np.abs(states[:, :2]), axis=0)
                         if n else np.zeros(2))
    stats["max_abs_theta"] = [float(v) for v in visited]
    return Trajectory(t=grid[:len(states)], x=states, tau=tau, controller=ctrl, params=params,
                      q_d=q_d, integrator=integrator, status=status, message=message,
                      wall_time_s=time.perf_counter() - start, stats=stats, settle_tol=settle_tol,
                      warnings=domain_warnings(visited), model=None if model == params else model)


def domain_warnings(max_abs_theta) -> list[str]:
    """A warning when ``|theta0|`` or ``|theta1|`` went beyond the domain on which the generated
    quadrature is verified to round-off (``generated.verified_domain``); empty otherwise."""
    box = generated.verified_domain()
    over = [f"|{name}| reached {v:.4g} rad (verified to {b:.4g})"
            for name, v, b in zip(("theta0", "theta1"), max_abs_theta, (box["theta0"], box["theta1"]),
                                  strict=True) if v > b]
    if not over:
        return []
    return ["the run left the quadrature's verified domain: " + ", ".join(over)
            + f"; model error there up to about {box.get('error_outside', 'unknown')}"]


def output_grid(t_final: float, dt_out: float) -> np.ndarray:
    """``0, dt_out, 2 dt_out, ...`` up to ``t_final``, and ``t_final`` itself when it is not a
    multiple of ``dt_out``: the samples every run (and every sweep) reports."""
    n = int(math.floor(t_final / dt_out + 1e-9))
    grid = np.arange(n + 1) * dt_out
    if grid[-1] < t_final * (1 - 1e-12):
        grid = np.r_[grid, t_final]
    grid[-1] = min(grid[-1], t_final)
    return grid


def first_diverged(X: np.ndarray) -> int | None:
    """Index of the first row of states ``X`` (n, 4) that is non-finite or beyond
    ``DIVERGENCE_BOUND``, or ``None``."""
    bad = ~np.all(np.abs(X) <= DIVERGENCE_BOUND, axis=1)  # also catches NaN
    return int(np.argmax(bad)) if bad.any() else None


def divergence_message(t: float) -> str:
    """What every integrator says of a run that diverged at ``t``."""
    return f"diverged at t = {t:.6g} s: |state| > {DIVERGENCE_BOUND:g}"


class Divergence(NamedTuple):
    """Where a run of the generated driver diverged within one call (:func:`step_divergence`)."""

    t: float  # when |state| crosses the bound
    keep: int  # the call's samples before t
    attempt: int  # the attempt whose step holds t


def step_divergence(x_before: np.ndarray, records: np.ndarray, x_after: np.ndarray, times: np.ndarray,
                    X: np.ndarray) -> Divergence | None:
    """The divergence check of the generated Radau IIA driver, as a terminal event (what the
    SciPy paths do, :func:`_scipy`): of one call's attempts (``x_before``, ``x_after`` (n, 4) the
    state before and after each, ``records`` as for :func:`dense_output`) and its output
    samples ``X`` at ``times``, the first accepted step whose end state, or the first sample,
    is non-finite or beyond :data:`DIVERGENCE_BOUND`; the crossing is located inside that step
    on its collocation polynomial (:func:`_crossing`). ``None`` when there is none."""
    acc = records[:, 0] > 0.5
    bad_end = acc & ~np.all(np.abs(x_after) <= DIVERGENCE_BOUND, axis=1)  # also catches NaN
    first = first_diverged(X) if len(times) else None
    if first is None and not bad_end.any():
        return None
    events = []
    if bad_end.any():
        k = int(np.argmax(bad_end))
        events.append((float(records[k, 1] + records[k, 2]), k))
    if first is not None:  # the accepted step that holds the sample (as dense_output finds it)
        steps = np.flatnonzero(acc)
        t_sample = float(times[first])
        j = np.searchsorted(records[steps, 1] + records[steps, 2], t_sample - 1e-12 * max(1.0, abs(t_sample)))
        events.append((t_sample, int(steps[min(j, len(steps) - 1)])))
    t_bad, k = min(events)

    def dense(t: float) -> np.ndarray:
        return dense_output(x_before[k:k + 1], records[k:k + 1], np.array([t]))[0]

    t_hit = _crossing(dense, float(records[k, 1]), t_bad)
    return Divergence(t=t_hit, keep=int(np.searchsorted(times, t_hit, side="left")), attempt=k)


def dense_weights(tau: np.ndarray) -> np.ndarray:
    """Weights ``l_i(tau)`` of the generated Radau IIA collocation polynomial (nodes ``c`` from
    the manifest): inside a step from ``x`` with stage increments ``Z_i``,
    ``x(t + tau h) = x + sum_i l_i(tau) Z_i``, exact at ``tau = c_i`` (``tau = 1`` is the
    step's end). Shape ``(len(tau), 3)``."""
    c = np.asarray(generated.manifest()["integrators"]["radau"]["c"])
    tau = np.asarray(tau, dtype=float)
    out = np.empty((tau.size, len(c)))
    for i in range(len(c)):
        others = [j for j in range(len(c)) if j != i]
        out[:, i] = tau / c[i] * np.prod([(tau - c[j]) / (c[i] - c[j]) for j in others], axis=0)
    return out


def dense_output(x_before: np.ndarray, records: np.ndarray, times: np.ndarray) -> np.ndarray:
    """States at ``times`` from one run's attempts: ``x_before`` (n, 4) the state before each
    attempt, ``records`` (n, >= 3 + 12) as ``integrate_radau_*`` returns them
    (``[accepted, t, h, Z, ...]``, :data:`sipctl.radau.RECORD`). Every time must lie in an
    accepted step ``(t, t + h]``. Returns ``(len(times), 4)``."""
    acc = records[:, 0] > 0.5
    t0, h = records[acc, 1], records[acc, 2]
    n = x_before.shape[1]
    Z = records[acc, 3:3 + 3 * n].reshape(-1, 3, n)
    k = np.searchsorted(t0 + h, times - 1e-12 * np.maximum(1.0, np.abs(times)))
    k = np.minimum(k, len(t0) - 1)
    w = dense_weights((times - t0[k]) / h[k])
    return x_before[acc][k] + np.einsum("gi,gin->gn", w, Z[k])


MAX_ATTEMPTS = limits.MAX_STEP_ATTEMPTS  # step attempts of one run, every integrator


def _held(out: list, grid: np.ndarray, stop) -> int | None:
    """Where ``stop`` (``--t-final auto``) ends the samples ``out`` so far, or ``None``."""
    return None if stop is None else stop(grid[:len(out)], np.asarray(out))


class IntegrationFailure(Exception):
    """The generated driver gave up (step size underflow, or too many attempts)."""


class _Driver:
    """The generated whole-trajectory driver ``integrate_radau_<name>``, called zero-copy, with
    the counts of its records (attempts, accepted steps, Newton iterations, right-hand sides,
    Jacobians) and the largest ``|theta|`` at accepted step ends."""

    def __init__(self, name: str, rtol: float, atol: float, x0: np.ndarray):
        fn = generated.function(f"integrate_radau_{name}")
        self.call = BufferedCall(fn)
        self.n_att, self.n_rec, self.n_s = fn.size2_out(0), fn.size1_out(1), fn.size1_in(0)
        self.tol = [rtol, atol]
        self.counts = np.zeros(5, dtype=np.int64)  # tried, accepted, Newton its, f evaluations, Jacobians
        self.calls = 0
        self.visited = np.abs(np.asarray(x0, dtype=float)[:2])

    @property
    def stats(self) -> dict:
        c = self.counts
        return {"accepted": int(c[1]), "rejected": int(c[0] - c[1]), "attempts": int(c[0]),
                "newton_iterations": int(c[2]), "rhs_evaluations": int(c[3]), "jacobians": int(c[4]),
                "calls": self.calls, "max_abs_theta": self.visited}

    def segment(self, s: np.ndarray, t_end: float, times: np.ndarray, args):
        """Advance the driver state ``s`` to ``t_end`` (the last step lands on it), one C call
        at a time; after each call yield ``(s, sample_times, samples, diverged)`` for the
        ``times`` (all in ``(t, t_end]``) that the call passed, read off its steps' collocation
        polynomials. ``diverged`` is ``None``, or the time at which the run crossed the
        divergence bound (:func:`step_divergence`: at a sample or at any accepted step's end),
        and then the samples are those before it and the segment ends there.
        Raises :class:`IntegrationFailure` when the step size underflows or the attempts run
        out."""
        nx = N_STATE
        done = 0
        while True:
            S, R = self.call(s, t_end, self.tol, *args)
            self.calls += 1
            S = S.reshape(self.n_s, self.n_att, order="F")
            R = R.reshape(self.n_rec, self.n_att, order="F").T
            x_before = np.vstack([s[2:2 + nx], S[2:2 + nx, :-1].T])
            acc = R[:, 0] > 0.5
            self.counts += [np.count_nonzero(R[:, 2] > 0), np.count_nonzero(acc),
                            *R[:, -3:].sum(axis=0).astype(np.int64)]
            s = S[:, -1].copy()
            finished = s[0] >= t_end
            pending = times[done:]
            passed = pending if finished else pending[pending <= s[0] * (1 + 1e-12)]
            X = dense_output(x_before, R, passed) if len(passed) else np.zeros((0, nx))
            if finished and len(passed) and passed[-1] >= t_end * (1 - 1e-12):
                X[-1] = s[2:2 + nx]  # the last step ends exactly at t_end
            bad = step_divergence(x_before, R, S[2:2 + nx].T, passed, X)
            good = acc if bad is None else acc & (np.arange(len(acc)) < bad.attempt)
            ends = np.abs(S[2:4, good])
            if ends.size:
                self.visited = np.maximum(self.visited, ends.max(axis=1))
            if bad is not None:
                yield s, passed[:bad.keep], X[:bad.keep], bad.t
                return
            done += len(passed)
            yield s, passed, X, None
            if finished:
                return
            if not s[1] > 1e-14 * max(1.0, s[0]):
                raise IntegrationFailure(f"integrator failed at t = {s[0]:.6g} s: step size underflow "
                                         f"(h = {s[1]:.3g})")
            if self.counts[0] > MAX_ATTEMPTS:
                raise IntegrationFailure(f"integrator failed at t = {s[0]:.6g} s: more than "
                                         f"{MAX_ATTEMPTS} step attempts")


def _generated_loop(ctrl, integrator, x0, grid, args, rtol, atol, h0, progress, stop):
    """Call ``integrate_radau_<c>`` (hundreds of adaptive attempts per C call) until
    ``t_final`` (or until ``stop`` says the run has settled and held); the output grid comes
    from the collocation polynomial of each step."""
    drv = _Driver(ctrl.name, rtol, atol, x0)
    out = [x0.copy()]
    try:
        for s, times, X, diverged in drv.segment(radau.initial_state(0.0, h0, x0), grid[-1], grid[1:], args):
            if len(times):
                out.extend(X)
                held = _held(out, grid, stop)
                if held is not None:
                    return out[:held + 1], "ok", "", drv.stats
            if diverged is not None:
                return out, "diverged", divergence_message(diverged), drv.stats
            if progress:
                progress(s[0])
    except IntegrationFailure as err:
        return out, "failed", str(err), drv.stats
    return out, "ok", "", drv.stats


HOLD_CONTROLLER = "state_feedback"  # with K = 0 it holds tau_ff: the zero-order hold


def _sampled_loop(ctrl, x0, grid, args, rtol, atol, h0, progress, stop, rate: float):
    """Sampled control with zero-order hold (``--control-rate``): at ``t_k = k / rate`` the
    controller's generated law ``ctrl_<c>`` reads the state ``x(t_k)`` (through its model
    parameters) and its torque ``tau_k`` is held on ``[t_k, t_k+1)``, while the plant is
    integrated by the generated Radau IIA driver of ``state_feedback`` with ``K = 0`` and
    ``tau_ff = tau_k``, each period's last step landing on ``t_k+1``. Returns the states on
    ``grid``, the torque applied at each sample (at a period boundary the new one; at the
    last sample the one the law gives there), the status, the message and the statistics."""
    q_d, plant, gains, model = args
    law = BufferedCall(generated.function(f"ctrl_{ctrl.name}"))

    def control(x) -> float:
        return float(law(x, q_d, model, gains)[0][0])

    drv = _Driver(HOLD_CONTROLLER, rtol, atol, x0)
    T = grid[-1]
    edges = np.arange(int(math.floor(T * rate + 1e-9)) + 1) / rate
    edges = np.r_[edges, T] if edges[-1] < T * (1 - 1e-12) else edges
    edges[-1] = T
    out, held_tau = [x0.copy()], []
    status, message = "ok", ""
    s = radau.initial_state(0.0, h0, x0)
    j = 1  # the next grid sample
    for k in range(len(edges) - 1):
        tau_k = control(s[2:2 + N_STATE])
        if not math.isfinite(tau_k):
            status, message = "diverged", f"diverged at t = {edges[k]:.6g} s: the law gave tau = {tau_k}"
            break
        held_tau.append(tau_k)
        s = radau.restart(s)  # the right-hand side jumps with the new torque
        n_in = int(np.searchsorted(grid, edges[k + 1] * (1 + 1e-12), side="right")) - j
        hold_args = (q_d, plant, np.array([0.0, 0.0, 0.0, 0.0, tau_k]), model)
        try:
            for state, _, X, diverged in drv.segment(s, edges[k + 1], grid[j:j + n_in], hold_args):
                s = state  # noqa: B020 - the driver state moves on with each call
                out.extend(X)
                if diverged is not None:
                    status, message = "diverged", divergence_message(diverged)
                    break
        except IntegrationFailure as err:
            status, message = "failed", str(err)
        if status != "ok":
            break
        j += n_in
        held = _held(out, grid, stop)
        if held is not None:
            out = out[:held + 1]
            break
        if progress:
            progress(edges[k + 1])
    period = np.searchsorted(edges, grid[:len(out)] * (1 + 1e-12), side="right") - 1
    taus = [held_tau[p] if p < len(held_tau) else control(out[i]) for i, p in enumerate(period)]
    stats = {**drv.stats, "control_rate_hz": rate, "control_updates": len(held_tau)}
    return out, np.array(taus), status, message, stats


def _not_converged(t: float, h: float, update: float, tol: float) -> str:
    return (f"integrator failed at t = {t:.6g} s: the Newton iteration of the fixed Radau IIA step did not "
            f"converge at h = {h:g} s (last update {update:.3g} > atol + rtol |x| = {tol:.3g}); use a "
            "smaller --h or the adaptive integrator (--integrator radau)")


def _fixed(ctrl, integrator, x0, grid, args, rtol, atol, h, progress, stop):
    """Fixed steps of at most ``h``, landing on every sample: the generated Radau IIA step
    ``radau_<c>`` (``radau-fixed``: simplified Newton, a fixed number of iterations from an
    explicit predictor, :func:`sipctl.radau.radau_steps`) or the explicit RK4 step ``rk4_<c>``.
    Every step is checked. Its end state against :data:`DIVERGENCE_BOUND` (the terminal event
    of the other integrators, at the step's end); and, for ``radau-fixed``, its last Newton
    update (max norm of the stages' update) against ``atol + rtol max(|x|, |x_next|)``: a step
    whose iteration has not converged there (the closed loop too stiff for ``h``) ends the run
    as ``failed``, with the samples before it, instead of returning a wrong trajectory. The
    number of steps was checked against :data:`MAX_ATTEMPTS` before the run
    (:func:`sipctl.limits.check_fixed_steps`)."""
    name = f"radau_{ctrl.name}" if integrator == "radau-fixed" else f"rk4_{ctrl.name}"
    newton = integrator == "radau-fixed"
    step = BufferedCall(generated.function(name))
    x = x0.copy()
    size = float(np.max(np.abs(x)))
    out = [x.copy()]
    steps = 0

    def stats() -> dict:
        return {"steps": steps, "h": h}

    for i in range(1, len(grid)):
        interval = grid[i] - grid[i - 1]
        sub = max(1, int(math.ceil(interval / h - 1e-9)))  # steps of at most h, landing on grid[i]
        h_i = interval / sub
        for j in range(sub):
            x_new, update = step(x, h_i, *args)
            steps += 1
            if newton:
                size_new = float(np.max(np.abs(x_new)))  # NaN when x_new has one
                tol, last = atol + rtol * max(size, size_new), float(update[0])
                if not last <= tol:  # NaN too
                    return out, "failed", _not_converged(grid[i - 1] + j * h_i, h_i, last, tol), stats()
                size, beyond = size_new, not size_new <= DIVERGENCE_BOUND
            else:  # |x|_2 <= bound implies |x|_inf <= bound: the exact test only when it does not hold
                beyond = not float(x_new @ x_new) <= DIVERGENCE_BOUND**2 \
                    and not float(np.max(np.abs(x_new))) <= DIVERGENCE_BOUND
            if beyond:
                t = grid[i - 1] + (j + 1) * h_i
                return out, "diverged", f"{divergence_message(t)} (fixed steps of h = {h_i:g} s)", stats()
            x[...] = x_new
        out.append(x.copy())
        if i % 100 == 0 or i == len(grid) - 1:
            held = _held(out, grid, stop)
            if held is not None:
                return out[:held + 1], "ok", "", stats()
        if progress:
            progress(grid[i])
    return out, "ok", "", stats()


SCIPY_METHODS = {"scipy-radau": "Radau", "scipy-bdf": "BDF", "scipy-lsoda": "LSODA"}
STOP_CHECK_SAMPLES = 100  # --t-final auto: how often (in new samples) the stop predicate is asked


def _crossing(dense, t0: float, t1: float) -> float:
    """The time in ``[t0, t1]`` where the dense output ``dense`` of one step reaches
    :data:`DIVERGENCE_BOUND` (within at ``t0``, beyond or non-finite at ``t1``): what a
    terminal event of ``solve_ivp`` locates."""
    from scipy.optimize import brentq

    def margin(t: float) -> float:
        x = np.asarray(dense(t), dtype=float)
        return DIVERGENCE_BOUND - float(np.max(np.abs(x))) if np.all(np.isfinite(x)) else -1.0

    if t1 <= t0 or margin(t0) <= 0:
        return float(t1)
    return float(brentq(margin, t0, t1, xtol=1e-12 * max(1.0, abs(t1))))


def _scipy_rhs(ctrl, args) -> tuple[Callable, Callable | None]:
    """The closed loop's right-hand side and Jacobian for SciPy: the generated
    ``closed_loop_<c>``; for a Python callable ``tau(t, x)`` the generated plant
    ``sip_forward_dynamics`` with that torque, and no Jacobian (SciPy's finite differences)."""
    if getattr(ctrl, "fn", None) is not None:
        plant = BufferedCall(generated.function("sip_forward_dynamics"))
        params = args[1]

        def rhs_python(t, x):
            return plant(x, ctrl.torque(t, x), params)[1].copy()

        return rhs_python, None
    f = BufferedCall(generated.function(f"closed_loop_{ctrl.name}"))

    def rhs(_t, x):
        return f(x, *args[:3])[0].copy()

    def jac(_t, x):
        return f(x, *args[:3])[2].reshape(4, 4, order="F").copy()

    return rhs, jac


def _scipy(ctrl, integrator, x0, grid, args, rtol, atol, h, progress, stop):
    """SciPy's Radau, BDF or LSODA (``scipy.integrate``'s solver classes, as ``solve_ivp``
    drives them) on the generated right-hand side and Jacobian, stepped here so that they
    share the generated integrators' rules: the samples are read off each step's dense
    output; the divergence check is :func:`first_diverged` (``|state| >``
    :data:`DIVERGENCE_BOUND`) as a terminal event, on the samples and at every step's end,
    located inside the step on its dense output (:func:`_crossing`); at most
    :data:`MAX_ATTEMPTS` step attempts; and the ``stop`` predicate of ``--t-final auto``
    (asked every :data:`STOP_CHECK_SAMPLES` samples)."""
    import scipy.integrate

    rhs, jac = _scipy_rhs(ctrl, args)
    solver = getattr(scipy.integrate, SCIPY_METHODS[integrator])(rhs, grid[0], x0, grid[-1], rtol=rtol,
                                                                 atol=atol, jac=jac)
    out = [x0.copy()]
    steps, checked = 0, 1

    def stats() -> dict:
        return {"steps": steps, "nfev": int(solver.nfev), "njev": int(solver.njev), "nlu": int(solver.nlu)}

    while solver.status == "running":
        message = solver.step()
        steps += 1
        if solver.status == "failed":
            return out, "failed", f"integrator failed at t = {solver.t:.6g} s: {message}", stats()
        pending = grid[len(out):]
        times = pending[pending <= solver.t * (1 + 1e-12)]
        X = np.zeros((0, 4))
        if len(times):
            X = solver.dense_output()(times).T.reshape(-1, 4)
            if solver.status == "finished":
                X[-1] = solver.y  # the last step ends exactly at t_final
        first = first_diverged(X)
        if first is not None or first_diverged(solver.y[None, :]) is not None:
            # The terminal event: where in this step |state| first reaches the bound.
            t_bad = times[first] if first is not None else solver.t
            t_hit = _crossing(solver.dense_output(), solver.t_old, t_bad)
            keep = X[:first] if first is not None else X
            out.extend(keep[times[:len(keep)] < t_hit])
            return out, "diverged", divergence_message(t_hit), stats()
        out.extend(X)
        if stop is not None and (len(out) - checked >= STOP_CHECK_SAMPLES or solver.status == "finished"):
            checked = len(out)
            held = _held(out, grid, stop)
            if held is not None:
                return out[:held + 1], "ok", "", stats()
        if steps >= MAX_ATTEMPTS and solver.status == "running":
            return out, "failed", f"integrator failed at t = {solver.t:.6g} s: more than {MAX_ATTEMPTS} " \
                "step attempts", stats()
        if progress:
            progress(solver.t)
    return out, "ok", "", stats()
