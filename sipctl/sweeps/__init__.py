"""Studies over thousands of closed-loop runs: basins of attraction, the Fig. 3 gain map and
robustness to plant error; their files (:mod:`sipctl.sweeps.store`) and where they run
(:mod:`sipctl.sweeps.cluster`)."""

from sipctl._lazy import attach

__getattr__, __dir__ = attach(__name__, {
    "basin": "sipctl.sweeps.studies:basin", "gains": "sipctl.sweeps.studies:gains",
    "robustness": "sipctl.sweeps.studies:robustness", "BasinResult": "sipctl.sweeps.studies:BasinResult",
    "GainMap": "sipctl.sweeps.studies:GainMap", "RobustnessResult": "sipctl.sweeps.studies:RobustnessResult",
    "store": "sipctl.sweeps.store", "cluster": "sipctl.sweeps.cluster",
})
