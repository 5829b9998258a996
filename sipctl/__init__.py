"""sipctl: the soft inverted pendulum with affine curvature, IDA-PBC and its baselines.

The public API is this short list; each function takes the settings of its ``sipctl``
command as keywords and shares its defaults (:mod:`sipctl.api`):

- :func:`simulate` -> :class:`Trajectory` (``sipctl simulate``), :func:`scenarios`;
  :func:`compare` (``sipctl compare``): several runs side by side, as Fig. 5;
- :func:`equilibria` (``sipctl equilibria``), :func:`stability` (``sipctl stability``);
- :func:`optimal` (``sipctl optimal``): the open-loop optimal swing-up; :func:`yardstick`
  (``sipctl yardstick``): the optimum beside every controller, and the Pareto front;
- :func:`sweep_basin`, :func:`sweep_gains`, :func:`sweep_robustness`, and under limits
  :func:`sweep_budget`, :func:`sweep_delay`, :func:`sweep_noise` (``sipctl sweep ...``);
- :class:`PhysicalParams`: the model's parameters;
- :class:`ParameterError`: what bad settings raise (the errors are in :mod:`sipctl.errors`);
- :class:`Law` (:mod:`sipctl.laws`): a control law of one's own as CasADi expressions,
  compiled at run time and run like the built-in ones (``simulate(controller=law)``); any
  Python callable ``tau(t, x)`` works too, on SciPy (the slow, general path);
- :class:`NMPC`, :class:`NMPCSettings` (:mod:`sipctl.ocp.nmpc`): nonlinear model predictive
  control, a sampled controller (``simulate(controller="nmpc")`` or ``controller=NMPC(...)``).

The runtime loads only the functions that ``make derive`` generated into ``generated/``
(never SymPy). Behind the API, one subpackage per part of the work (README, Architecture):
:mod:`sipctl.model` (the generated functions, the catalogue of models and controllers,
equilibria, stability), :mod:`sipctl.simulation` (closed-loop runs and their integrators),
:mod:`sipctl.sweeps`, :mod:`sipctl.plots`, :mod:`sipctl.paper` (the paper's experiments),
:mod:`sipctl.export` (standalone C), :mod:`sipctl.control` (python-control) and the CLI
:mod:`sipctl.cli`. Every name here and every subpackage is imported on first use.
"""

from sipctl._lazy import attach

__version__ = "0.1.0"

_API = {name: f"sipctl.api:{name}" for name in ("assess", "compare", "equilibria", "optimal", "reproduce",
                                                 "scenarios", "simulate", "stability", "sweep_basin",
                                                 "sweep_budget", "sweep_delay", "sweep_gains", "sweep_noise",
                                                 "sweep_robustness", "yardstick")}
_SUBPACKAGES = {name: f"sipctl.{name}" for name in
                ("api", "angles", "cli", "comparison", "control", "errors", "export", "io", "laws", "limits",
                 "metrics", "model", "ocp", "outputs", "paper", "params", "plots", "presets", "settings",
                 "simulation", "sweeps")}
__all__ = ["Law", "NMPC", "NMPCSettings", "ParameterError", "PhysicalParams", "Trajectory", *sorted(_API),
           "__version__"]
__getattr__, __dir__ = attach(__name__, {
    **_API, **_SUBPACKAGES, "Law": "sipctl.laws:Law", "ParameterError": "sipctl.errors:ParameterError",
    "NMPC": "sipctl.ocp.nmpc:NMPC", "NMPCSettings": "sipctl.ocp.nmpc:NMPCSettings",
    "PhysicalParams": "sipctl.params:PhysicalParams", "Trajectory": "sipctl.simulation.trajectory:Trajectory",
})
