"""Issue 22, point 5: a robustness sweep says why each run failed, plots success against the
sampled parameters with the exact boundary, and names its sampling distribution.

Before: ``sweep robustness --spread 0.2`` printed a success rate and drew three histograms;
every failure lay below the toolkit's own bound ``k > m g l / 10`` and nothing said so."""

from __future__ import annotations

import numpy as np
import pytest

from sipctl.model.catalogue import controller
from sipctl.model.equilibrium import TARGET_TOL, holding
from sipctl.model.stability import stability_report
from sipctl.params import PhysicalParams
from sipctl.sweeps import store
from tests.helpers import json_of, sipctl

P = PhysicalParams()


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """``sipctl sweep robustness --spread 0.2 --n 40`` as a user types it, with a file and a plot."""
    folder = tmp_path_factory.mktemp("rob")
    out, png = folder / "rob.npz", folder / "rob.png"
    summary = json_of(sipctl("sweep", "robustness", "--spread", "0.2", "--n", "40", "--t-final", "30",
                             "--out", out, "--plot", png, "--json"))
    return summary, out, png


def test_every_failure_of_the_sweep_has_a_cause_and_those_below_k_min_are_not_stabilised(swept):
    from sipctl.sweeps import CAUSES

    summary, out, _ = swept
    meta, arrays = store.load(out)
    codes = list(np.load(out)["cause_codes"])
    assert codes == list(CAUSES)
    cause = np.array(codes)[arrays["cause"]]
    failed = ~arrays["success"]
    assert failed.any() and (~failed).any()
    assert np.all((cause == "settled") == ~failed)
    assert sum(summary["failures"].values()) == int(failed.sum())
    p = arrays["plants"]
    ratio = p[:, 5] / (p[:, 0] * p[:, 3] * p[:, 1])  # k / (m g l)
    below = ratio <= 0.1
    assert below.any() and np.all(cause[below] == "q_d not stabilised")  # no K_P stabilises there
    assert summary["failures"]["q_d not stabilised"] >= int(below.sum())
    assert next(iter(summary["separation"])) == "k/(m g l)"  # the parameter that matters first


def test_the_text_output_names_the_causes_and_the_distribution():
    proc = sipctl("sweep", "robustness", "--spread", "0.2", "--n", "12", "--t-final", "5")
    assert proc.returncode == 0, proc.stderr
    assert "failures" in proc.stdout and "q_d not stabilised" in proc.stdout
    assert "U(-1, 1) independent per parameter and plant" in proc.stdout
    help_text = " ".join(sipctl("sweep", "robustness", "--help").stdout.split())
    assert "uniform on [-1, 1], drawn independently per parameter and plant" in help_text


def test_a_target_no_perturbed_plant_can_be_held_at_fails_as_no_equilibrium():
    q_d = (0.3, 0.2)
    summary = json_of(sipctl("sweep", "robustness", "--spread", "0.2", "--n", "4", "--t-final", "2",
                             "--qd", "0.3 0.2", "--force", "--json"))
    assert summary["failures"] == {"no equilibrium at q_d": 4}
    assert abs(holding(P, q_d)[1]) > TARGET_TOL  # the check of --qd says the same


def test_plant_verdicts_agree_with_the_generated_boundary_when_plant_and_model_agree():
    """The verdict (generated linearisation, plant and model apart) with plant == model is the
    exact boundary of ``sipctl stability`` at the vertical: ``k > m g l / 10``, ``K_P > kp_min``."""
    from sipctl.model.stability import plant_verdicts

    ctrl = controller("ida-pbc", {"K_B": 10.0, "K_P": 25.0, "K_V": 1.0})
    for k in (0.5, 0.97, 0.982, 0.99, 1.0, 1.5, 3.0):
        plant = PhysicalParams(k=k)
        v = plant_verdicts(ctrl, plant.vector()[None, :], plant.vector(), (0.0, 0.0))
        assert v.held[0]
        assert v.stable[0] == stability_report(plant, 10.0, 25.0, 1.0)["closed_loop_stable"], k


def test_the_figure_plots_success_over_k_over_mgl_with_the_boundary(swept):
    from sipctl.sweeps import CAUSES
    from sipctl.sweeps.plant_mismatch import RobustnessResult

    _, out, png = swept
    assert png.stat().st_size > 0
    meta, arrays = store.load(out)
    fig = RobustnessResult(meta=meta, **arrays).plot()
    scatter = fig.axes[0]
    assert "k / (m g l)" in scatter.get_xlabel()
    vertical = [line for line in scatter.get_lines()
                if len(line.get_xdata()) and np.ptp(line.get_xdata()) == 0]
    assert any(np.isclose(line.get_xdata()[0], 0.1) for line in vertical)  # k = m g l / 10
    assert scatter.collections  # the exact boundary's contour
    labels = [t.get_text() for t in fig.axes[1].get_yticklabels()]
    assert labels == list(CAUSES[1:])
