"""Optimal control problems on the generated model (issue 20): the open-loop optimal swing-up by direct
collocation (:mod:`~sipctl.ocp.collocation`), the yardstick the controllers are measured
against, and NMPC, the receding-horizon controller (:mod:`~sipctl.ocp.nmpc`)."""

from sipctl._lazy import attach

__getattr__, __dir__ = attach(__name__, {
    "optimal": "sipctl.ocp.collocation:optimal",
    "OptimalResult": "sipctl.ocp.collocation:OptimalResult",
    "collocation": "sipctl.ocp.collocation",
    "NMPC": "sipctl.ocp.nmpc:NMPC",
    "NMPCSettings": "sipctl.ocp.nmpc:NMPCSettings",
    "nmpc": "sipctl.ocp.nmpc",
})
