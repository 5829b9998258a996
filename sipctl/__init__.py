"""sipctl: the soft inverted pendulum with affine curvature, IDA-PBC and its baselines.

The public API is this short list; each function takes the settings of its ``sipctl``
command as keywords and shares its defaults (:mod:`sipctl.api`):

- :func:`simulate` -> :class:`Trajectory` (``sipctl simulate``), :func:`scenarios`;
- :func:`equilibria` (``sipctl equilibria``), :func:`stability` (``sipctl stability``);
- :func:`sweep_basin`, :func:`sweep_gains`, :func:`sweep_robustness` (``sipctl sweep ...``);
- :class:`ParameterError`: what bad settings raise, with the CLI's message.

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

__all__ = ["ParameterError", "PhysicalParams", "Trajectory", "equilibria", "scenarios", "simulate",
           "stability", "sweep_basin", "sweep_gains", "sweep_robustness", "__version__"]
