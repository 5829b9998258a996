"""Fixed-step integrators: the generated Radau IIA step (``radau-fixed``) and explicit RK4
(``rk4``, the naive method a stiff closed loop punishes: docs/model.md).

Steps of at most ``h`` land on every output sample. Every step is checked: its end state
against the divergence bound (:mod:`sipctl.simulation.divergence`, at the step's end); and, for
``radau-fixed``, its last Newton update (max norm of the stages' update) against ``atol + rtol
max(|x|, |x_next|)``: a step whose iteration has not converged there (the closed loop too stiff
for ``h``) ends the run as ``failed``, with the samples before it, instead of returning a wrong
trajectory. The number of steps is checked against the attempt limit before the run
(:func:`sipctl.limits.check_fixed_steps`).
"""

from __future__ import annotations

import math

import numpy as np

from sipctl.model.calls import BufferedCall
from sipctl.simulation import divergence
from sipctl.simulation.contract import Integrator, Problem, Solution


def _not_converged(t: float, h: float, update: float, tol: float) -> str:
    return (f"integrator failed at t = {t:.6g} s: the Newton iteration of the fixed Radau IIA step did not "
            f"converge at h = {h:g} s (last update {update:.3g} > atol + rtol |x| = {tol:.3g}); use a "
            "smaller h or the adaptive integrator (integrator radau)")


class FixedStep(Integrator):
    """Fixed steps of the generated step function of role ``step`` (``radau``: the 3-stage Radau
    IIA step by simplified Newton, a fixed number of iterations from an explicit predictor,
    :func:`sipctl.simulation.radau.radau_steps`; ``rk4``: classical explicit RK4)."""

    fixed_step = True

    def __init__(self, name: str, step: str, newton: bool, description: str):
        self.name, self.step, self.newton, self.description = name, step, newton, description

    def integrate(self, problem: Problem) -> Solution:
        step = BufferedCall(problem.controller.function(self.step))
        grid, h, args = problem.grid, problem.h, problem.args
        x = problem.x0.copy()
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
                if self.newton:
                    size_new = float(np.max(np.abs(x_new)))  # NaN when x_new has one
                    tol, last = problem.atol + problem.rtol * max(size, size_new), float(update[0])
                    if not last <= tol:  # NaN too
                        return Solution(out, "failed", _not_converged(grid[i - 1] + j * h_i, h_i, last, tol),
                                        stats())
                    size, beyond = size_new, not size_new <= divergence.DIVERGENCE_BOUND
                else:  # |x|_2 <= bound implies |x|_inf <= bound: the exact test only when it does not hold
                    beyond = not float(x_new @ x_new) <= divergence.DIVERGENCE_BOUND**2 \
                        and divergence.beyond(x_new)
                if beyond:
                    t = grid[i - 1] + (j + 1) * h_i
                    return Solution(out, "diverged", divergence.message(t, f"fixed steps of h = {h_i:g} s"),
                                    stats())
                x[...] = x_new
            out.append(x.copy())
            if i % 100 == 0 or i == len(grid) - 1:
                held = problem.held(out)
                if held is not None:
                    return Solution(out[:held + 1], stats=stats())
            if problem.progress:
                problem.progress(grid[i])
        return Solution(out, stats=stats())
