"""Closed-loop runs of eq. (1): one run (:func:`simulate` -> :class:`Trajectory`), many at once
(:func:`rollout_pool`), and the Radau IIA integrator they share (:mod:`sipctl.simulation.radau`,
the builder that ``derive/`` uses too)."""

from sipctl._lazy import attach

__getattr__, __dir__ = attach(__name__, {
    "simulate": "sipctl.simulation.runner:simulate",
    "Trajectory": "sipctl.simulation.trajectory:Trajectory",
    "INTEGRATORS": "sipctl.simulation.integrators:INTEGRATORS",
    "rollout_pool": "sipctl.simulation.pool:rollout_pool",
    "radau": "sipctl.simulation.radau", "pool": "sipctl.simulation.pool",
    "trajectory": "sipctl.simulation.trajectory",
})
