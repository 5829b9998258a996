"""The generated Radau IIA driver at run time: the default integrator, and the reading of its steps.

``integrate_radau_<c>`` (built by :func:`sipctl.simulation.radau.build_drivers`, one per
controller) takes hundreds of error-controlled attempts of the 3-stage Radau IIA method (order
5, L-stable, RADAU5's strategy) in one C call and returns each attempt's record ``[accepted,
t, h, stages, ...]``. This module calls it (:class:`Driver`), reads the output samples off each
accepted step's collocation polynomial (:func:`dense_output`; the steps are as long as the
error control allows), and checks every accepted step's end and every sample for divergence
(:func:`step_divergence`). The batch pool of the sweeps reads its records the same way.

:class:`GeneratedRadau` is the integrator ``radau`` of the registry: continuous control, or
sampled control with zero-order hold (``control_rate``): the law is evaluated every period and
its torque held while the plant is integrated by the same driver.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import NamedTuple

import numpy as np

from sipctl.errors import IntegrationFailure
from sipctl.model import generated
from sipctl.model.calls import BufferedCall
from sipctl.model.catalogue import catalogue
from sipctl.simulation import divergence, radau
from sipctl.simulation.contract import Integrator, Problem, Solution

X = radau.STATE_LAYOUT["x"]  # where the state sits in a driver state s = [t, h, x, memory]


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
    """States at ``times`` from one run's attempts: ``x_before`` (n, n_x) the state before each
    attempt, ``records`` (n, >= 3 + 3 n_x) as ``integrate_radau_*`` returns them
    (``[accepted, t, h, Z, ...]``, :data:`sipctl.simulation.radau.RECORD`). Every time must lie
    in an accepted step ``(t, t + h]``. Returns ``(len(times), n_x)``."""
    acc = records[:, 0] > 0.5
    t0, h = records[acc, 1], records[acc, 2]
    n = x_before.shape[1]
    Z = records[acc, 3:3 + 3 * n].reshape(-1, 3, n)
    k = np.searchsorted(t0 + h, times - 1e-12 * np.maximum(1.0, np.abs(times)))
    k = np.minimum(k, len(t0) - 1)
    w = dense_weights((times - t0[k]) / h[k])
    return x_before[acc][k] + np.einsum("gi,gin->gn", w, Z[k])


class Divergence(NamedTuple):
    """Where a run of the generated driver diverged within one call (:func:`step_divergence`)."""

    t: float  # when |state| crosses the bound
    keep: int  # the call's samples before t
    attempt: int  # the attempt whose step holds t


def step_divergence(x_before: np.ndarray, records: np.ndarray, x_after: np.ndarray, times: np.ndarray,
                    X: np.ndarray) -> Divergence | None:
    """The divergence check of the generated Radau IIA driver, as a terminal event (what the
    SciPy integrators do): of one call's attempts (``x_before``, ``x_after`` (n, n_x) the state
    before and after each, ``records`` as for :func:`dense_output`) and its output samples ``X``
    at ``times``, the first accepted step whose end state, or the first sample, is non-finite or
    beyond :data:`~sipctl.simulation.divergence.DIVERGENCE_BOUND`; the crossing is located inside
    that step on its collocation polynomial (:func:`~sipctl.simulation.divergence.crossing`).
    ``None`` when there is none."""
    acc = records[:, 0] > 0.5
    bad_end = acc & ~np.all(np.abs(x_after) <= divergence.DIVERGENCE_BOUND, axis=1)  # also catches NaN
    first = divergence.first_diverged(X) if len(times) else None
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

    t_hit = divergence.crossing(dense, float(records[k, 1]), t_bad)
    return Divergence(t=t_hit, keep=int(np.searchsorted(times, t_hit, side="left")), attempt=k)


class Driver:
    """The generated whole-trajectory driver ``integrate_radau_<c>`` of one controller, called
    zero-copy, with the counts of its records (attempts, accepted steps, Newton iterations,
    right-hand sides, Jacobians) and the largest ``|q_i|`` at accepted step ends."""

    def __init__(self, controller, rtol: float, atol: float, x0: np.ndarray):
        fn = controller.function("integrate_radau")
        self.call = BufferedCall(fn)
        self.n_att, self.n_rec, self.n_s = fn.size2_out(0), fn.size1_out(1), fn.size1_in(0)
        self.tol = [rtol, atol]
        self.counts = np.zeros(5, dtype=np.int64)  # tried, accepted, Newton its, f evaluations, Jacobians
        self.calls = 0
        self.n_q = catalogue().model.n_q
        self.visited = np.abs(np.asarray(x0, dtype=float)[:self.n_q])

    @property
    def stats(self) -> dict:
        c = self.counts
        return {"accepted": int(c[1]), "rejected": int(c[0] - c[1]), "attempts": int(c[0]),
                "newton_iterations": int(c[2]), "rhs_evaluations": int(c[3]), "jacobians": int(c[4]),
                "calls": self.calls, "max_abs_theta": self.visited}

    def segment(self, s: np.ndarray, t_end: float, times: np.ndarray,
                args) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, float | None]]:
        """Advance the driver state ``s`` to ``t_end`` (the last step lands on it), one C call
        at a time; after each call yield ``(s, sample_times, samples, diverged)`` for the
        ``times`` (all in ``(t, t_end]``) that the call passed, read off its steps' collocation
        polynomials. ``diverged`` is ``None``, or the time at which the run crossed the
        divergence bound (:func:`step_divergence`: at a sample or at any accepted step's end),
        and then the samples are those before it and the segment ends there.
        Raises :class:`~sipctl.errors.IntegrationFailure` when the step size underflows or the
        attempts run out."""
        done = 0
        while True:
            S, R = self.call(s, t_end, self.tol, *args)
            self.calls += 1
            S = S.reshape(self.n_s, self.n_att, order="F")
            R = R.reshape(self.n_rec, self.n_att, order="F").T
            x_before = np.vstack([s[X], S[X, :-1].T])
            acc = R[:, 0] > 0.5
            self.counts += [np.count_nonzero(R[:, 2] > 0), np.count_nonzero(acc),
                            *R[:, -3:].sum(axis=0).astype(np.int64)]
            s = S[:, -1].copy()
            finished = s[0] >= t_end
            pending = times[done:]
            passed = pending if finished else pending[pending <= s[0] * (1 + 1e-12)]
            samples = dense_output(x_before, R, passed) if len(passed) else np.zeros((0, x_before.shape[1]))
            if finished and len(passed) and passed[-1] >= t_end * (1 - 1e-12):
                samples[-1] = s[X]  # the last step ends exactly at t_end
            bad = step_divergence(x_before, R, S[X].T, passed, samples)
            good = acc if bad is None else acc & (np.arange(len(acc)) < bad.attempt)
            ends = np.abs(S[X][:self.n_q, good])
            if ends.size:
                self.visited = np.maximum(self.visited, ends.max(axis=1))
            if bad is not None:
                yield s, passed[:bad.keep], samples[:bad.keep], bad.t
                return
            done += len(passed)
            yield s, passed, samples, None
            if finished:
                return
            if not s[1] > 1e-14 * max(1.0, s[0]):
                raise IntegrationFailure(f"integrator failed at t = {s[0]:.6g} s: step size underflow "
                                         f"(h = {s[1]:.3g})")
            if self.counts[0] > divergence.MAX_ATTEMPTS:
                raise IntegrationFailure(f"integrator failed at t = {s[0]:.6g} s: more than "
                                         f"{divergence.MAX_ATTEMPTS} step attempts")


class GeneratedRadau(Integrator):
    name = "radau"
    description = ("the generated Radau IIA driver (3 stages, order 5, L-stable; RADAU5's step control; "
                   "samples from each step's collocation polynomial), in C: the default")
    control_rate = True

    def integrate(self, problem: Problem) -> Solution:
        if problem.control_rate is not None:
            return self._sampled(problem)
        drv = Driver(problem.controller, problem.rtol, problem.atol, problem.x0)
        out = [problem.x0.copy()]
        start = radau.initial_state(0.0, problem.h, problem.x0)
        try:
            for s, times, samples, diverged in drv.segment(start, problem.grid[-1], problem.grid[1:],
                                                           problem.args):
                if len(times):
                    out.extend(samples)
                    held = problem.held(out)
                    if held is not None:
                        return Solution(out[:held + 1], stats=drv.stats)
                if diverged is not None:
                    return Solution(out, "diverged", divergence.message(diverged), drv.stats)
                if problem.progress:
                    problem.progress(s[0])
        except IntegrationFailure as err:
            return Solution(out, "failed", str(err), drv.stats)
        return Solution(out, stats=drv.stats)

    def _sampled(self, problem: Problem) -> Solution:
        """Sampled control with zero-order hold: at ``t_k = k / rate`` the controller's generated
        law ``ctrl_<c>`` reads the state ``x(t_k)`` (through its model parameters), or what the
        run's sensor makes of ``x(t_k - delay)`` (:mod:`sipctl.simulation.sensors`; the delayed
        states read off the driver's collocation polynomials like the output samples), and its
        torque ``tau_k`` is held on ``[t_k, t_k+1)``, while the plant is integrated by the
        generated Radau IIA driver of the catalogue's hold controller (state feedback, ``K = 0``,
        ``tau_ff = tau_k``: :meth:`~sipctl.model.catalogue.Catalogue.hold`), each period's last
        step landing on ``t_k+1``. The torque commanded at each sample is returned too (at a
        period boundary the new one; at the last sample the one the law gives there)."""
        q_d, plant, gains, model = problem.args
        rate, grid = problem.control_rate, problem.grid
        own = getattr(problem.controller, "start", None)  # a sampled law of its own (NMPC)
        run = None if own is None else own(q_d, model, rate)
        if run is not None:
            def control(x) -> float:
                return run(x)
        else:
            law = BufferedCall(problem.controller.function("ctrl"))

            def control(x) -> float:
                return float(law(x, q_d, model, gains)[0][0])

        hold, held = catalogue().hold()  # its gains hold the torque: ``held`` = tau_k, the others 0
        drv = Driver(hold, problem.rtol, problem.atol, problem.x0)
        hold_gains, held_at = np.zeros(len(hold.gain_names)), hold.gain_names.index(held)
        T = grid[-1]
        edges = np.arange(int(math.floor(T * rate + 1e-9)) + 1) / rate
        edges = np.r_[edges, T] if edges[-1] < T * (1 - 1e-12) else edges
        edges[-1] = T
        sensor = problem.sensor if problem.sensor is not None and not problem.sensor.ideal else None
        reader = None if sensor is None else sensor.reader(rate, problem.x0)
        delay = 0.0 if sensor is None else sensor.delay
        # the true state each control instant k is measured at: x(t_k - delay), x0 before t = 0
        when = edges - delay
        late = (delay > 0) & (when > 0) & (when < edges)  # else: x0 (before t = 0), or now (a delay
        seen: dict[int, np.ndarray] = {k: problem.x0.copy()  # below the times' resolution)
                                       for k in np.flatnonzero((delay > 0) & (when <= 0))}
        period_of = np.searchsorted(edges, when, side="left") - 1  # edges[p] < when <= edges[p + 1]

        def measured(k: int, x_now: np.ndarray) -> np.ndarray:
            """What the law is given at edge ``k`` (each edge read once, in order)."""
            x = seen.pop(k, None) if delay > 0 else x_now
            x = x_now if x is None else x
            if reader is None:
                return x
            dt = edges[k] - edges[k - 1] if k else None
            short = dt is not None and abs(dt * rate - 1) > 1e-9  # the last instant of a run's end
            return reader.read(x, dt if short else None)

        out, held_tau = [problem.x0.copy()], []
        status, message = "ok", ""
        s = radau.initial_state(0.0, problem.h, problem.x0)
        j = 1  # the next grid sample
        last = None  # the law at the instant the run ended on, read once (a sensor reads each once)
        for k in range(len(edges) - 1):
            tau_k = control(measured(k, s[X]))
            if not math.isfinite(tau_k):
                status, message = "diverged", divergence.torque_message(edges[k], tau_k)
                last = tau_k  # reported at that instant's sample
                break
            held_tau.append(tau_k)
            s = radau.restart(s)  # the right-hand side jumps with the new torque
            n_in = int(np.searchsorted(grid, edges[k + 1] * (1 + 1e-12), side="right")) - j
            wanted = np.flatnonzero(late & (period_of == k))  # instants measured in this period
            times = np.r_[grid[j:j + n_in], when[wanted]]
            order = np.argsort(times, kind="stable")
            got: list[np.ndarray] = []
            hold_gains[held_at] = tau_k
            hold_args = (q_d, plant, hold_gains, model)
            try:
                for state, _, samples, diverged in drv.segment(s, edges[k + 1], times[order], hold_args):
                    s = state  # noqa: B020 - the driver state moves on with each call
                    got.extend(samples)
                    if diverged is not None:
                        status, message = "diverged", divergence.message(diverged)
                        break
            except IntegrationFailure as err:
                status, message = "failed", str(err)
            for rank, x in zip(order, got, strict=False):  # got: the first of ``times[order]``
                if rank >= n_in:
                    seen[int(wanted[rank - n_in])] = x
            out.extend(x for rank, x in sorted(zip(order, got, strict=False)) if rank < n_in)
            if status != "ok":
                break
            j += n_in
            held = problem.held(out)
            if held is not None:
                out = out[:held + 1]
                break
            if problem.progress:
                problem.progress(edges[k + 1])
        period = np.searchsorted(edges, grid[:len(out)] * (1 + 1e-12), side="right") - 1
        taus = []
        for i, p in enumerate(period):
            if p < len(held_tau):
                taus.append(held_tau[p])
            else:
                last = control(measured(int(p), out[i])) if last is None else last
                taus.append(last)
        stats = {**drv.stats, "control_rate_hz": rate, "control_updates": len(held_tau),
                 **({} if run is None else {"nmpc": run.stats()})}
        return Solution(out, status, message, stats, tau=np.array(taus))
