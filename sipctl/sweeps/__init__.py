"""Studies over thousands of closed-loop runs: the basin of attraction
(:mod:`~sipctl.sweeps.basin_of_attraction`), the Fig. 3 gain map (:mod:`~sipctl.sweeps.gain_map`)
and robustness to plant error (:mod:`~sipctl.sweeps.plant_mismatch`); under limits, the torque
budget (:mod:`~sipctl.sweeps.torque_budget`), the delay margin and noise
(:mod:`~sipctl.sweeps.sampled`); their files (:mod:`~sipctl.sweeps.store`) and where they run
(:mod:`~sipctl.sweeps.cluster`).

The defaults of the studies under limits live here, where the CLI reads them without loading
the sweeps."""

from sipctl._lazy import attach

STUDY_CONTROLLERS = ("ida-pbc", "pd", "fl", "lqr")  # the paper's three laws and the LQR design
TORQUE_BUDGETS = (1.0, 2.0, 3.0, 4.0, 5.0, 10.0, 20.0, 50.0)  # N m: sweep budget's limits
# Why a run of a robustness sweep ended as it did (its ``cause``; the first that applies, in this
# order after "pending" and "settled"; sipctl.sweeps.plant_mismatch.failure_causes):
CAUSES = ("pending", "settled", "no equilibrium at q_d", "q_d not stabilised", "diverged or failed",
          "not settled by t_final")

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
