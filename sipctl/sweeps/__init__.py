"""Studies over thousands of closed-loop runs: the basin of attraction
(:mod:`~sipctl.sweeps.basin_of_attraction`), the Fig. 3 gain map (:mod:`~sipctl.sweeps.gain_map`)
and robustness to plant error (:mod:`~sipctl.sweeps.plant_mismatch`); their files
(:mod:`~sipctl.sweeps.store`) and where they run (:mod:`~sipctl.sweeps.cluster`)."""

from sipctl._lazy import attach

__getattr__, __dir__ = attach(__name__, {
    "basin": "sipctl.sweeps.basin_of_attraction:basin",
    "BasinResult": "sipctl.sweeps.basin_of_attraction:BasinResult",
    "gains": "sipctl.sweeps.gain_map:gains", "GainMap": "sipctl.sweeps.gain_map:GainMap",
    "robustness": "sipctl.sweeps.plant_mismatch:robustness",
    "RobustnessResult": "sipctl.sweeps.plant_mismatch:RobustnessResult",
    "perturbed_plants": "sipctl.sweeps.plant_mismatch:perturbed_plants",
    "SWEEP_T_FINAL": "sipctl.sweeps.common:SWEEP_T_FINAL", "STATUS": "sipctl.simulation.pool:STATUS",
    "store": "sipctl.sweeps.store", "cluster": "sipctl.sweeps.cluster", "common": "sipctl.sweeps.common",
})
