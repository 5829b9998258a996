"""SciPy's stiff solvers (``Radau``, ``BDF``, ``LSODA``) on the generated closed loop: the
references, and the path of a law given as a Python callable.

The solver classes of ``scipy.integrate`` are stepped here, as ``solve_ivp`` drives them, so
that they keep the generated integrators' rules (:mod:`sipctl.simulation.contract`): the samples
are read off each step's dense output; divergence is a terminal event, on the samples and at
every step's end, located inside the step on its dense output; at most
:data:`~sipctl.simulation.divergence.MAX_ATTEMPTS` steps; and ``stop`` (``t_final="auto"``) is
asked every :data:`STOP_CHECK_SAMPLES` samples.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sipctl.model.calls import BufferedCall
from sipctl.model.catalogue import model
from sipctl.simulation import divergence
from sipctl.simulation.contract import Integrator, Problem, Solution

STOP_CHECK_SAMPLES = 100  # t_final="auto": how often (in new samples) the stop predicate is asked


def closed_loop_rhs(problem: Problem) -> tuple[Callable, Callable | None]:
    """The closed loop's right-hand side and Jacobian for SciPy: the generated
    ``closed_loop_<c>``; for a Python callable ``tau(t, x)`` the generated plant (forward
    dynamics) with that torque, and no Jacobian (SciPy's finite differences); for a member's open
    loop (:attr:`Problem.open_loop`) its generated forward dynamics at ``tau = 0`` (eq. (1) with
    ``n`` angles) and their generated Jacobian ``dxdot/dx``."""
    ctrl = problem.controller
    info = problem.model_info or model()
    n = len(problem.x0)
    if problem.open_loop:
        dynamics = BufferedCall(info.function("forward_dynamics"))

        def rhs_open(_t, x):
            return dynamics(x, 0.0, problem.plant)[1].copy()

        def jac_open(_t, x):
            return dynamics(x, 0.0, problem.plant)[2].reshape(n, n, order="F").copy()

        return rhs_open, jac_open
    if problem.python_law:
        plant = BufferedCall(info.function("forward_dynamics"))

        def rhs_python(t, x):
            tau = ctrl.torque(t, x)
            if not np.isfinite(tau):  # at t = 0 too, where SciPy would refuse its first evaluation
                raise divergence.NonFiniteTorque(t, tau)
            return plant(x, tau, problem.plant)[1].copy()

        return rhs_python, None
    f = BufferedCall(ctrl.function("closed_loop"))
    args = (problem.q_d, problem.plant, problem.gains)

    def rhs(_t, x):
        return f(x, *args)[0].copy()

    def jac(_t, x):
        return f(x, *args)[2].reshape(n, n, order="F").copy()

    return rhs, jac


class Scipy(Integrator):
    """``scipy.integrate.<method>`` on the generated right-hand side and its generated Jacobian."""

    python_laws = True
    members = True  # the forward dynamics of any member, with their generated Jacobian
    separate_model = False  # the generated closed loop evaluates law and plant with one parameter set

    def __init__(self, name: str, method: str, description: str):
        self.name, self.method, self.description = name, method, description

    def integrate(self, problem: Problem) -> Solution:
        """The run; a law that gives a torque that is not finite, wherever the solver evaluates it
        (its first evaluation at ``t = 0`` included), ends it there as diverged, the samples
        before kept."""
        out = [problem.x0.copy()]
        counts: dict = {"steps": 0}
        try:
            return self._integrate(problem, out, counts)
        except divergence.NonFiniteTorque as bad:
            return Solution(list(out), "diverged", str(bad), counts)

    def _integrate(self, problem: Problem, out: list, counts: dict) -> Solution:
        import scipy.integrate

        rhs, jac = closed_loop_rhs(problem)
        grid = problem.grid
        solver = getattr(scipy.integrate, self.method)(rhs, grid[0], problem.x0, grid[-1], rtol=problem.rtol,
                                                       atol=problem.atol, jac=jac)
        steps, checked = 0, 1
        n = len(problem.x0)

        def stats() -> dict:
            counts.update({"steps": steps, "nfev": int(solver.nfev), "njev": int(solver.njev),
                           "nlu": int(solver.nlu)})
            return counts

        while solver.status == "running":
            stats()  # what a non-finite torque inside the step reports
            message = solver.step()
            steps += 1
            if solver.status == "failed":
                return Solution(out, "failed", f"integrator failed at t = {solver.t:.6g} s: {message}",
                                stats())
            pending = grid[len(out):]
            times = pending[pending <= solver.t * (1 + 1e-12)]
            X = np.zeros((0, n))
            if len(times):
                X = solver.dense_output()(times).T.reshape(-1, n)
                if solver.status == "finished":
                    X[-1] = solver.y  # the last step ends exactly at t_final
            first = divergence.first_diverged(X)
            if first is not None or divergence.beyond(solver.y):
                # The terminal event: where in this step |state| first reaches the bound.
                t_bad = times[first] if first is not None else solver.t
                t_hit = divergence.crossing(solver.dense_output(), solver.t_old, t_bad)
                keep = X[:first] if first is not None else X
                out.extend(keep[times[:len(keep)] < t_hit])
                return Solution(out, "diverged", divergence.message(t_hit), stats())
            out.extend(X)
            if problem.stop is not None and (len(out) - checked >= STOP_CHECK_SAMPLES
                                             or solver.status == "finished"):
                checked = len(out)
                held = problem.held(out)
                if held is not None:
                    return Solution(out[:held + 1], stats=stats())
            if steps >= divergence.MAX_ATTEMPTS and solver.status == "running":
                return Solution(out, "failed", f"integrator failed at t = {solver.t:.6g} s: more than "
                                f"{divergence.MAX_ATTEMPTS} step attempts", stats())
            if problem.progress:
                problem.progress(solver.t)
        return Solution(out, stats=stats())
