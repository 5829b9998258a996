"""The rules every integrator keeps: where a run has diverged, what it then says, how many step
attempts it may take.

A run *diverges* where its state leaves ``|x_i| <= DIVERGENCE_BOUND`` or stops being finite: a
terminal event, located inside the step on the step's dense output (:func:`crossing`), after
which the run ends with the samples before it kept. Every path integrating a closed loop uses
this module: the integrators of the registry, the batch pool of the sweeps, the study-only
emulations of :mod:`sipctl.paper.emulation`, and the exported C closed loop (its bound).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sipctl import limits

DIVERGENCE_BOUND = 1e6  # |state| beyond this is called divergence
MAX_ATTEMPTS = limits.MAX_STEP_ATTEMPTS  # step attempts of one run, every integrator


def first_diverged(X: np.ndarray) -> int | None:
    """Index of the first row of states ``X`` (n, n_x) that is non-finite or beyond
    :data:`DIVERGENCE_BOUND`, or ``None``."""
    bad = ~np.all(np.abs(X) <= DIVERGENCE_BOUND, axis=1)  # also catches NaN
    return int(np.argmax(bad)) if bad.any() else None


def beyond(x: np.ndarray) -> bool:
    """Is the state ``x`` non-finite or beyond :data:`DIVERGENCE_BOUND`?"""
    return not bool(np.all(np.abs(x) <= DIVERGENCE_BOUND))


def message(t: float, detail: str = "") -> str:
    """What every integrator says of a run that diverged at ``t`` (``detail``: how it stepped)."""
    return f"diverged at t = {t:.6g} s: |state| > {DIVERGENCE_BOUND:g}" + (f" ({detail})" if detail else "")


def torque_message(t: float, tau: float) -> str:
    """What every integrator says of a sampled law that gave a non-finite torque at ``t``."""
    return f"diverged at t = {t:.6g} s: the law gave tau = {tau}"


class NonFiniteTorque(ArithmeticError):
    """A law evaluated inside an integrator gave a torque that is not finite, at time ``t``: the
    run has diverged there (:func:`torque_message`), whichever step it was in."""

    def __init__(self, t: float, tau: float) -> None:
        super().__init__(torque_message(t, tau))
        self.t, self.tau = float(t), tau


def crossing(dense: Callable[[float], np.ndarray], t0: float, t1: float) -> float:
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
