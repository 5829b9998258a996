"""What every integrator of a closed-loop run is given and gives back (SciPy's ``OdeSolver`` way).

An integrator is an :class:`Integrator`: a name, a line of description, what it supports
(fixed steps of ``h``, Python callables as laws, a controller whose model differs from the
plant, sampled control), and one method, :meth:`Integrator.integrate`, that takes a
:class:`Problem` and returns a :class:`Solution`. The registry of them is
:data:`sipctl.simulation.integrators.INTEGRATORS`; the command line's choices and help are read
from it. Every integrator keeps the same rules (:mod:`sipctl.simulation.divergence`): the run
stops as ``diverged`` where a state crosses :data:`~sipctl.simulation.divergence.DIVERGENCE_BOUND`
(located inside the step), as ``failed`` where the integrator gives up or passes
:data:`~sipctl.simulation.divergence.MAX_ATTEMPTS` step attempts, with the samples before kept;
and ``stop`` (``t_final="auto"``) ends it at the sample it names.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


def output_grid(t_final: float, dt_out: float) -> np.ndarray:
    """``0, dt_out, 2 dt_out, ...`` up to ``t_final``, and ``t_final`` itself when it is not a
    multiple of ``dt_out``: the samples every run (and every sweep) reports; for ``dt_out = 1 /
    rate`` (0.01, 0.001, ...) as ``k / rate``, so a settling time reads ``33.41``, not
    ``33.410000000000004``."""
    n = int(math.floor(t_final / dt_out + 1e-9))
    rate = round(1.0 / dt_out)
    if rate >= 1 and abs(rate * dt_out - 1.0) < 1e-12:  # dt = 1 / rate: k / rate is the nearest double
        grid = np.arange(n + 1) / rate  # to the decimal time (3341 / 100 = 33.41; 3341 * 0.01 is not)
    else:
        grid = np.arange(n + 1) * dt_out
    if grid[-1] < t_final * (1 - 1e-12):
        grid = np.r_[grid, t_final]
    grid[-1] = min(grid[-1], t_final)
    return grid


TRANSIENT_S = 0.2  # the start transient of Figs. 4 and 5: the first 0.2 s of a run ...
TRANSIENT_DT = 5e-4  # ... sampled this finely for figures: 80 samples a period of its 25 Hz ringing


def transient_grid(t_final: float, dt_out: float, step: float | None = None) -> np.ndarray:
    """The times in ``(0, min(TRANSIENT_S, t_final)]`` every :data:`TRANSIENT_DT` that the output
    grid of ``dt_out`` lacks: where a run is sampled for the transient panels of Figs. 4 and 5
    (Table I test 2 rings at 25 Hz, which 0.01 s samples draw with four points a period). Empty
    when ``dt_out`` is that fine already. The adaptive integrators read these samples off the
    steps they take anyway (dense output); a fixed-step one (``step``: its step ``h``) gets only
    times it lands on, every ``d`` of its steps in an output interval, ``d`` a divisor of their
    number, so that its steps stay the ones it takes without them."""
    span = min(TRANSIENT_S, t_final)
    if dt_out <= TRANSIENT_DT * (1 + 1e-9) or span <= 0:
        return np.zeros(0)
    fine = TRANSIENT_DT
    if step is not None:
        n_sub = max(1, int(math.ceil(dt_out / step - 1e-9)))  # as sipctl.simulation.fixed_step steps
        h_i = dt_out / n_sub
        d = max([v for v in range(1, n_sub + 1) if n_sub % v == 0 and v * h_i <= TRANSIENT_DT * (1 + 1e-9)],
                default=1)
        if d == n_sub:
            return np.zeros(0)
        fine = d * h_i
    count = np.arange(1, int(math.floor(span / fine + 1e-9)) + 1)
    times = count / round(1.0 / fine) if step is None else count * fine  # 1 / 2000 s: k / 2000 exactly
    coarse = output_grid(t_final, dt_out)
    near = np.abs(times[:, None] - coarse[None, :min(len(coarse), int(span / dt_out) + 2)]).min(axis=1)
    return times[near > 1e-9 * fine]


@dataclass(frozen=True)
class Problem:
    """A closed-loop run to integrate: eq. (1) under ``controller``'s law from ``x0``, sampled at
    every time of ``grid`` (``grid[0]`` is the start).

    ``plant`` is the plant's parameter vector, ``model`` what the controller believes (the
    same for a nominal run), ``gains`` the controller's. ``h`` is the step of the fixed-step
    integrators and the first trial step of the adaptive ones. ``control_rate`` (Hz) makes the
    controller discrete (zero-order hold); ``None``: continuous; ``sensor`` is what the sampled
    law sees (:mod:`sipctl.simulation.sensors`; ``None``: the true state). ``stop(t, X)`` returns the
    index of the sample at which the run may end (``t_final="auto"``), or ``None``;
    ``progress(t)`` is told how far the run has come. ``model_info`` is a member of the family of
    models (issue 21) whose open loop (``tau = 0``; or a Python callable's torque) is integrated on its
    generated forward dynamics; ``None``: the default model, through the controller's functions."""

    controller: object  # sipctl.model.catalogue.Controller, or sipctl.laws.PythonLaw
    x0: np.ndarray
    grid: np.ndarray
    q_d: np.ndarray
    plant: np.ndarray
    model: np.ndarray
    gains: np.ndarray
    rtol: float = 1e-6
    atol: float = 1e-6
    h: float = 1e-4
    control_rate: float | None = None
    sensor: object | None = None  # a sipctl.simulation.sensors.Sensor (with control_rate); None: ideal
    stop: Callable[[np.ndarray, np.ndarray], int | None] | None = None
    progress: Callable[[float], None] | None = None
    model_info: object | None = None  # a member of the family (catalogue.ModelInfo); None: the default

    @property
    def open_loop(self) -> bool:
        """Is this a member's open loop with no generated closed loop, ``tau = 0`` on its generated
        forward dynamics (issue 21)? (A member's own controllers have their ``closed_loop``.)"""
        functions = getattr(getattr(self.controller, "info", None), "functions", {})
        member = getattr(self.model_info, "member", False)
        return member and not self.python_law and "closed_loop" not in functions

    @property
    def args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q_d, plant, gains, model)``: the arguments every generated step and driver takes
        after the state (``radau.XDOT_INPUTS``)."""
        return self.q_d, self.plant, self.gains, self.model

    @property
    def python_law(self) -> bool:
        """Is the law a Python callable ``tau(t, x)`` (:class:`sipctl.laws.PythonLaw`)?"""
        return getattr(self.controller, "fn", None) is not None

    def held(self, states: list) -> int | None:
        """Where :attr:`stop` ends the samples ``states`` so far, or ``None``."""
        return None if self.stop is None else self.stop(self.grid[:len(states)], np.asarray(states))


@dataclass
class Solution:
    """What an integrator returns: the states at ``grid[:len(states)]``, whether the integration
    completed (``"ok"``, ``"diverged"``, ``"failed"``) and why not, its statistics, and, when the
    integrator applied it itself (sampled control), the torque at each sample."""

    states: list | np.ndarray
    status: str = "ok"
    message: str = ""
    stats: dict = field(default_factory=dict)
    tau: np.ndarray | None = None


class Integrator:
    """The contract of an integrator (the registry: :mod:`sipctl.simulation.integrators`).

    A subclass sets the class attributes and implements :meth:`integrate`, which must keep the
    rules of the module docstring. The attributes say what the simulator may ask of it; it
    refuses the rest before a run starts."""

    name: str = ""
    description: str = ""
    fixed_step: bool = False  # takes steps of ``h`` (landing on every sample); else adaptive (rtol, atol)
    python_laws: bool = False  # can integrate a Python callable tau(t, x) (no generated Jacobian)
    separate_model: bool = True  # the controller may believe other parameters than the plant's
    control_rate: bool = False  # can run a sampled controller (zero-order hold)
    members: bool = False  # can run a member of the family: its forward dynamics, no generated driver

    def integrate(self, problem: Problem) -> Solution:  # pragma: no cover - the contract
        raise NotImplementedError
