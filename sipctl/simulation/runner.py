"""One closed-loop run of eq. (1) with the generated functions only: :func:`simulate`.

One path serves every controller: the closed loop ``xdot = f(x, q_d, params, gains)`` of
eq. (1) with ``tau`` from the controller's generated law (or a law of one's own,
:mod:`sipctl.laws`), integrated by one of the registry's integrators
(:mod:`sipctl.simulation.integrators`: the generated Radau IIA driver by default), sampled on
one output grid, and returned as a :class:`~sipctl.simulation.trajectory.Trajectory` with the
torque the controller applied at every sample.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from sipctl import checks, limits
from sipctl.errors import ParameterError, setting
from sipctl.metrics import AUTO_CAP_S, HOLD_S, SETTLE_TOL, hold_index, sample_error
from sipctl.model import generated
from sipctl.model.calls import mapped
from sipctl.model.catalogue import Controller, ModelInfo
from sipctl.model.catalogue import model as generated_model
from sipctl.params import PhysicalParams
from sipctl.simulation import certificate, divergence
from sipctl.simulation.contract import TRANSIENT_S, Problem, output_grid, transient_grid
from sipctl.simulation.divergence import DIVERGENCE_BOUND
from sipctl.simulation.integrators import integrator as get_integrator
from sipctl.simulation.sensors import Sensor, check_sampled
from sipctl.simulation.trajectory import Trajectory

SAMPLED_BYTES_PER_INSTANT = 64  # a sampled run's arrays per control instant (edges, delays, torques)


def simulate(ctrl: Controller, params: PhysicalParams, q0, dq0=(0.0, 0.0), q_d=(0.0, 0.0),
             t_final: float | str = 10.0, dt_out: float = 0.01, integrator: str = "radau",
             rtol: float = 1e-6, atol: float = 1e-6, h: float = 1e-4,
             progress: Callable[[float], None] | None = None,
             model: PhysicalParams | None = None, settle_tol: float = SETTLE_TOL,
             hold: float = HOLD_S, t_cap: float = AUTO_CAP_S,
             control_rate: float | None = None, sensor: Sensor | None = None,
             early_stop: bool = True, model_info: ModelInfo | None = None) -> Trajectory:
    """Simulate the closed loop from ``(q0, dq0)`` to ``t_final``, sampled every ``dt_out``.

    ``integrator`` is a name of :data:`sipctl.simulation.integrators.INTEGRATORS`.
    ``control_rate`` (Hz) makes the controller discrete: its law is evaluated every
    ``1 / control_rate`` seconds and the torque held in between (zero-order hold, as a
    controller on a real-time computer would act); default: continuous. ``sensor`` (with
    ``control_rate``) is what the sampled law sees: noise, quantisation, delay, estimated rates
    (:class:`sipctl.simulation.sensors.Sensor`); default: the true state.

    ``t_final="auto"`` integrates until the run has settled within ``settle_tol`` and stayed
    there for ``hold`` seconds (:func:`sipctl.metrics.hold_index`), or until ``t_cap``; the
    run ends at that sample, nothing is integrated twice. With ``early_stop`` (default) it ends
    earlier where the run is certified never to leave ``settle_tol`` again
    (:mod:`sipctl.simulation.certificate`: IDA-PBC's ``{H_d < c}``, continuous control, no torque
    limit, the model the plant, an adaptive integrator): ``reached``, the settling time and
    ``status`` are those of the run without it, the samples end at the certified one
    (``stats["early_stop"]``); ``early_stop=False`` waits for the hold. A run with a number for
    ``t_final`` always goes to it.

    ``h`` is the step of the fixed-step integrators (``radau-fixed``, ``rk4``: steps of at
    most ``h`` landing on every sample; a run that needs more than
    :data:`~sipctl.simulation.divergence.MAX_ATTEMPTS` steps is refused) and the first trial
    step of the adaptive generated driver. For ``radau-fixed``, ``rtol`` and ``atol`` are the
    tolerance its Newton iteration must reach in every step.

    ``params`` is the plant; ``model`` (default: the same) is what the controller believes
    the plant to be, for robustness studies. A run that diverges or whose integrator fails
    stops there with ``status`` and ``message`` saying when and why; what was computed until
    then is kept. ``settle_tol`` is the band of the settling figures (:mod:`sipctl.metrics`).
    The largest ``|theta0|``, ``|theta1|`` the run visited are in ``stats["max_abs_theta"]``;
    a run that leaves the quadrature's verified domain says so in ``warnings``.

    ``model_info`` (:func:`sipctl.model.catalogue.model`) is the model run, by default the
    catalogue's (the paper's, with its controllers). A member of the family of models (issue 21,
    ``generated/<member>/``) runs eq. (1) with ``n`` angles under one of its own controllers
    (``ctrl = sipctl.model.catalogue.controller(name, model=info)``: IDA-PBC for ``n`` angles, PD, FL,
    none) or a Python callable's torque, on an integrator of the registry that takes members
    (SciPy's: the generated Radau IIA driver is the default model's); ``q0``, ``dq0``, ``q_d``
    then have ``n`` angles.
    """
    method = get_integrator(integrator)
    info = generated_model() if model_info is None else model_info
    _check_member(info, ctrl, method)
    t_final = checks.horizon(t_final, t_cap)
    auto = t_final == checks.AUTO
    horizon = checks.positive("t_cap", t_cap) if auto else t_final
    dt_out = checks.positive("dt_out", dt_out)  # beyond the horizon, the samples are its ends
    for name, v in (("rtol", rtol), ("atol", atol), ("h", h), ("settle_tol", settle_tol), ("hold", hold)):
        checks.positive(name, v)
    sampled_only = getattr(ctrl, "start", None) is not None  # a law sampled by nature (NMPC)
    if sampled_only and control_rate is None:
        control_rate = ctrl.rate
    if control_rate is not None:
        checks.positive("control_rate", control_rate, "Hz")
        if not method.control_rate:
            raise ParameterError("control_rate runs on the generated adaptive Radau IIA driver "
                                 f"(integrator radau), not {integrator}", "control_rate", "integrator")
    check_sampled(sensor, control_rate)
    nq = info.n_q
    x0 = np.r_[checks.vector("q0", q0, nq, DIVERGENCE_BOUND), checks.vector("dq0", dq0, nq, DIVERGENCE_BOUND)]
    q_d = checks.vector("q_d", q_d, nq, DIVERGENCE_BOUND)
    limits.check_run(horizon, dt_out)
    if control_rate is not None:  # the control instants are held in arrays of their own
        limits.check_points(horizon * control_rate, SAMPLED_BYTES_PER_INSTANT,
                            f"a sampled run of {horizon:g} s at {control_rate:g} Hz")
    if method.fixed_step:
        limits.check_fixed_steps(horizon, dt_out, h, divergence.MAX_ATTEMPTS)
    stop = None
    model = params if model is None else model
    level, why = None, "off (early_stop=False)"
    if auto and early_stop:
        level, why = ((None, "a fixed-step integrator") if method.fixed_step else certificate.level_for(
            ctrl, params.vector(), q_d, settle_tol, model=model.vector(), control_rate=control_rate,
            sensor=sensor))
    certified_at: list[int] = []  # the first certified sample, once found
    checked = [0]  # samples the certificate has looked at
    if auto:
        def stop(t: np.ndarray, X: np.ndarray) -> int | None:
            j = hold_index(t, sample_error(X[:, :nq], q_d), settle_tol, hold)
            if level is not None and not certified_at and len(X) > checked[0]:
                first, checked[0] = checked[0], len(X)
                new = np.flatnonzero(level.certified(X[first:]))
                if new.size:  # from here on every sample is inside: the outcome is known
                    certified_at.append(first + int(new[0]))
            if certified_at and (j is None or certified_at[0] < j):
                return certified_at[0]
            return j
    python_law = getattr(ctrl, "fn", None) is not None  # sipctl.laws.PythonLaw: tau = fn(t, x)
    if python_law and not method.python_laws:
        raise ParameterError("a controller given as a Python callable runs on SciPy's integrators, "
                             f"not {integrator}", "controller", "integrator")
    if python_law and (model != params or control_rate is not None):
        raise ParameterError("a Python callable is its own model and runs continuously: "
                             "no model, no control_rate", "model", "control_rate")
    if model != params and not method.separate_model:
        raise ParameterError("a controller model different from the plant needs a generated integrator",
                             "model", "integrator")
    grid = output_grid(horizon, dt_out)
    # The start transient is sampled finely too, for the figures (Figs. 4, 5), in the same integration.
    fine = transient_grid(horizon, dt_out, h if method.fixed_step else None)
    times = np.union1d(grid, fine) if fine.size else grid
    on_grid = np.isin(times, grid)
    problem = Problem(ctrl, x0, times, q_d, params.vector(), model.vector(), ctrl.gains.vector(), rtol, atol,
                      h, control_rate, sensor, _on_grid(stop, on_grid), progress,
                      info if info.member else None)
    start = time.perf_counter()
    sol = method.integrate(problem)
    every = np.asarray(sol.states).reshape(-1, len(x0))
    times = times[:len(every)]
    states = every[on_grid[:len(every)]]
    status, message, stats = sol.status, sol.message, sol.stats
    if auto:
        held = status == "ok" and stop(grid[:len(states)], states) == len(states) - 1
        stats["t_final"] = "auto"
        stats["stopped"] = ("certified" if certified_at and certified_at[0] == len(states) - 1 else "held") \
            if held else "cap"
        stats["early_stop"] = {"enabled": bool(early_stop),
                               "certificate": level.to_dict() if level is not None else f"none: {why}",
                               "t_stop": float(grid[len(states) - 1])
                               if stats["stopped"] == "certified" else None}
        if status == "ok" and not held:
            message = (f"did not settle within {settle_tol:g} rad and hold {hold:g} s "
                       f"by the cap, t = {t_cap:g} s")
    n = len(every)
    if sol.tau is not None:
        tau = sol.tau
    elif python_law:
        tau = np.array([ctrl.torque(t, x) for t, x in zip(times, every, strict=False)])
    else:
        tau = mapped(ctrl.info.functions["ctrl"], n)(
            every.ravel(), np.tile(q_d, n), np.tile(model.vector(), n),  # the controller sees its model
            np.tile(ctrl.gains.vector(), n))[0].copy() if n else np.zeros(0)
    tau_law = None
    if params.tau_max is not None:  # the actuator applied the clipped command (generated/ clips too)
        tau_law, tau = tau, np.clip(tau, -params.tau_max, params.tau_max)
    transient = None
    if fine.size and n:
        early = times <= TRANSIENT_S * (1 + 1e-12)
        transient = Trajectory(t=times[early], x=every[early], tau=tau[early], controller=ctrl, params=params,
                               q_d=q_d, integrator=integrator, settle_tol=settle_tol,
                               model=None if model == params else model,
                               tau_law=None if tau_law is None else tau_law[early],
                               model_info=info if info.member else None)
    kept = on_grid[:n]
    tau, tau_law = tau[kept], None if tau_law is None else tau_law[kept]
    visited = np.maximum(stats.pop("max_abs_theta", np.zeros(nq)), np.max(np.abs(states[:, :nq]), axis=0)
                         if n else np.zeros(nq))
    stats["max_abs_theta"] = [float(v) for v in visited]
    return Trajectory(t=grid[:len(states)], x=states, tau=tau, controller=ctrl, params=params,
                      q_d=q_d, integrator=integrator, status=status, message=message,
                      wall_time_s=time.perf_counter() - start, stats=stats, settle_tol=settle_tol,
                      warnings=domain_warnings(visited, info) + _solver_warnings(stats),
                      model=None if model == params else model,
                      tau_law=tau_law, transient=transient, model_info=info if info.member else None)


def _check_member(info: ModelInfo, ctrl, method) -> None:
    """A member of the family runs one of its own controllers (``info.controllers``) or a Python
    callable's torque, on an integrator that takes members: the generated Radau IIA driver (and
    the fixed-step ones built on it) is the default model's."""
    own = getattr(ctrl, "info", None)
    if not info.member:
        if own is not None and any(generated.MEMBER_SEP in f for f in own.functions.values()):
            raise ParameterError(f"controller {own.label} is a member's of the family (its functions "
                                 f"{next(iter(own.functions.values()))}, ...): run it with that member as "
                                 "model_info", "controller", "model_info")
        return
    if getattr(ctrl, "fn", None) is None and not any(own is c for c in info.controllers.values()):
        label = getattr(ctrl, "label", None)
        raise ParameterError(f"controller {label or ctrl!r} is not model {info.name}'s: give one of its own "
                             f"({', '.join(c.label for c in info.controllers.values())}: "
                             "sipctl.model.catalogue.controller(name, model=...)) or a Python callable "
                             "tau(t, x)",
                             "controller")
    if not method.members:
        from sipctl.simulation.integrators import MEMBERS

        raise ParameterError(f"{setting('integrator')} {method.name} is the generated driver of the default "
                             f"model ({generated_model().name}) only; {setting('model_info')} {info.name} "
                             f"runs on {', '.join(MEMBERS)}")


def _on_grid(stop: Callable[[np.ndarray, np.ndarray], int | None] | None,
             on_grid: np.ndarray) -> Callable[[np.ndarray, np.ndarray], int | None] | None:
    """``stop`` (``t_final="auto"``), which reads the output samples, for an integration that
    also samples the transient finely: it is given the output samples only, and the index it
    names is turned into the integration's."""
    if stop is None or on_grid.all():
        return stop

    def on_samples(t: np.ndarray, X: np.ndarray) -> int | None:
        mine = on_grid[:len(t)]
        i = stop(t[mine], X[mine])
        return None if i is None else int(np.flatnonzero(mine)[i])

    return on_samples


def _solver_warnings(stats: dict) -> list[str]:
    """A warning when a controller that solves a problem per sample (NMPC) failed at some."""
    nmpc = stats.get("nmpc")
    if not nmpc or not nmpc["failures"]:
        return []
    first = nmpc["first_failure"]
    return [f"the NMPC's solver failed at {nmpc['failures']} of {nmpc['solve_time_s']['solves']} samples "
            f"(first at t = {first['t']:.6g} s: {first['status']}); those samples applied "
            f"{nmpc['fallback']}"]


def domain_warnings(max_abs_q, info: ModelInfo | None = None) -> list[str]:
    """A warning when a configuration coordinate (``|theta0|``, ``|theta1|``) went beyond the
    domain on which the generated quadrature is verified to round-off
    (:func:`sipctl.model.generated.verified_domain`; a member's: its manifest's); empty otherwise."""
    info = generated_model() if info is None else info
    box = dict(info.domain) if info.member else generated.verified_domain()
    names = info.configuration
    over = [f"|{name}| reached {v:.4g} rad (verified to {box[name]:.4g})"
            for name, v in zip(names, max_abs_q, strict=True) if name in box and v > box[name]]
    if not over:
        return []
    return ["the run left the quadrature's verified domain: " + ", ".join(over)
            + f"; model error there up to about {box.get('error_outside', 'unknown')}"]
