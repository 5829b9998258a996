"""sipctl: the soft inverted pendulum with affine curvature, IDA-PBC and its baselines.

The public API is this short list; each function takes the settings of its ``sipctl``
command as keywords and shares its defaults (:mod:`sipctl.api`):

- :func:`simulate` -> :class:`Trajectory` (``sipctl simulate``), :func:`scenarios`;
- :func:`equilibria` (``sipctl equilibria``), :func:`stability` (``sipctl stability``);
- :func:`sweep_basin`, :func:`sweep_gains`, :func:`sweep_robustness` (``sipctl sweep ...``);
- :class:`ParameterError`: what bad settings raise, with the CLI's message;
- :class:`Law` (:mod:`sipctl.laws`): a control law of one's own as CasADi expressions,
  compiled at run time and run like the built-in ones (``simulate(controller=law)``); any
  Python callable ``tau(t, x)`` works too, on SciPy (the slow, general path).

The runtime loads only the functions that ``make derive`` generated into ``generated/``
(never SymPy). Deeper modules: :mod:`sipctl.simulation` (closed-loop runs),
:mod:`sipctl.sweeps` (basins, gain maps, robustness), :mod:`sipctl.equilibrium`,
:mod:`sipctl.analysis`, :mod:`sipctl.metrics` (settling, RMSE, cost), and the CLI
:mod:`sipctl.cli`.
"""

from sipctl.api import (
    equilibria,
    scenarios,
    simulate,
    stability,
    sweep_basin,
    sweep_gains,
    sweep_robustness,
)
from sipctl.params import ParameterError, PhysicalParams
from sipctl.trajectory import Trajectory

__version__ = "0.1.0"

__all__ = ["Law", "ParameterError", "PhysicalParams", "Trajectory", "equilibria", "scenarios", "simulate",
           "stability", "sweep_basin", "sweep_gains", "sweep_robustness", "__version__"]


def __getattr__(name: str):
    if name == "Law":  # CasADi and the generated functions load only when a law is written
        from sipctl.laws import Law

        return Law
    raise AttributeError(f"module 'sipctl' has no attribute {name!r}")
