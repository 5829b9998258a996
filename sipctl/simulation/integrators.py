"""The registry of integrators (SciPy's ``METHODS = {'RK23': RK23, ...}``): one table, read by
the simulator, the settings resolver and the command line's choices and help.

Each entry keeps the contract of :mod:`sipctl.simulation.contract`. A new integrator is a
subclass of :class:`~sipctl.simulation.contract.Integrator` in a module of its own and one
entry here. Study-only emulations (MATLAB's ``ode45``, explicit Euler) are not integrators of
the toolkit: :mod:`sipctl.paper.emulation`.
"""

from __future__ import annotations

from sipctl.errors import ParameterError
from sipctl.simulation.contract import Integrator
from sipctl.simulation.fixed_step import FixedStep
from sipctl.simulation.generated_radau import GeneratedRadau
from sipctl.simulation.scipy_solvers import Scipy

INTEGRATORS: dict[str, Integrator] = {i.name: i for i in (
    GeneratedRadau(),
    FixedStep("radau-fixed", "radau", newton=True,
              description="the generated Radau IIA step at a fixed step h (its Newton iteration checked)"),
    FixedStep("rk4", "rk4", newton=False,
              description="classical explicit RK4 at a fixed step h (no error control)"),
    Scipy("scipy-radau", "Radau",
          "SciPy's Radau on the generated right-hand side and Jacobian (a reference)"),
    Scipy("scipy-bdf", "BDF", "SciPy's BDF on the generated right-hand side and Jacobian"),
    Scipy("scipy-lsoda", "LSODA", "SciPy's LSODA (switches between Adams and BDF)"),
)}
DEFAULT = "radau"
FIXED_STEP = tuple(name for name, i in INTEGRATORS.items() if i.fixed_step)  # take steps of h
PYTHON_LAWS = tuple(name for name, i in INTEGRATORS.items() if i.python_laws)  # run a Python callable
MEMBERS = tuple(name for name, i in INTEGRATORS.items() if i.members)  # run a member of the family


def integrator(name: str) -> Integrator:
    """The integrator ``name``; :class:`ParameterError` naming the choices otherwise."""
    try:
        return INTEGRATORS[name]
    except (KeyError, TypeError):
        raise ParameterError(f"unknown integrator {name!r}; choose from {', '.join(INTEGRATORS)}") from None
