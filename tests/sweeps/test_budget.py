"""``sweep budget`` (issue 19): the basin of attraction per controller and actuator limit."""

import math

import numpy as np
import pytest

from sipctl import sweeps
from sipctl.errors import ParameterError
from sipctl.laws import Law, compile_law
from sipctl.model import linear
from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.sweeps import store
from sipctl.sweeps.torque_budget import budget
from tests.helpers import assert_one_line_error, json_of, sipctl

P = PhysicalParams()
SMALL = dict(grid=(3, 2), th0_range=(-1.0, 1.0), th1_range=(-6.0, 6.0), t_final=3.0, tol=0.5)


def test_each_row_of_a_budget_is_the_basin_at_that_limit():
    res = budget(["pd", "lqr"], P, tau_max=[0.3, math.inf], **SMALL)
    assert res.reached.shape == (2, 2, 3, 2) and np.all(res.status == 1)
    for i, ctrl in enumerate((controller("pd", None, P), linear.lqr_controller(P))):
        for j, limit in enumerate((0.3, None)):
            ref = sweeps.basin(ctrl, PhysicalParams(tau_max=limit), **SMALL)
            np.testing.assert_array_equal(res.reached[i, j], ref.reached)
            np.testing.assert_allclose(res.final_error[i, j], ref.final_error, rtol=0, atol=1e-12)
            np.testing.assert_allclose(res.peak_torque[i, j], ref.peak_torque, rtol=0, atol=1e-12)
    assert np.max(res.peak_torque[:, 0]) == 0.3 < np.max(res.peak_torque[:, 1])  # the limit is applied
    rate = res.success_rate()
    np.testing.assert_allclose(rate, res.reached.reshape(2, 2, -1).mean(axis=2))
    np.testing.assert_allclose(res.basin_area(), rate * 2.0 * 12.0)
    assert res.meta["tau_max"] == [0.3, None] and res.meta["params"]["tau_max"] is None


def test_a_law_of_ones_own_is_a_controller_of_the_budget(monkeypatch):
    """A Law written as the built-in PD (Sec. IV-B) gives the PD row."""
    monkeypatch.setenv("SIPCTL_BACKEND", "serialized")  # no C compile of the law in the test suite

    def pd_by_hand(q, dq, q_d, g, model):  # tau = A^L (k H q + G(q)) + K_P A^T (q_d - q) - K_D A^T dq
        import casadi as ca

        A = model.A
        AL = ca.solve(A.T @ A, A.T)
        return (AL @ (model.k * model.H @ q + model.G(q)) + g["K_P"] * A.T @ (q_d - q)
                - g["K_D"] * A.T @ dq)

    law = compile_law(Law("budget_pd_by_hand", ("K_P", "K_D"), pd_by_hand, defaults=(3.0, 0.01)))
    res = budget(["pd", law], P, tau_max=[0.3], **SMALL)
    assert list(res.controllers) == ["pd", "budget_pd_by_hand"]
    np.testing.assert_allclose(res.final_error[1], res.final_error[0], rtol=0, atol=1e-8)


def test_budget_resumes_and_refuses_other_settings(tmp_path):
    out = tmp_path / "budget.npz"
    kwargs = dict(tau_max=[0.3, 2.0], **SMALL)
    full = budget(["pd", "fl"], P, out=out, **kwargs)
    meta, arrays = store.load(out)
    assert arrays["status"].shape == (2, 2, 3, 2) and list(arrays["controllers"]) == ["pd", "fl"]
    arrays["status"].reshape(-1)[1::3] = 0  # pretend a third of the runs were interrupted
    arrays["reached"].reshape(-1)[1::3] = False
    store.save(out, meta, arrays)
    seen = []
    resumed = budget(["pd", "fl"], P, out=out, resume=True, progress=lambda d, t: seen.append((d, t)),
                     **kwargs)
    assert seen[0] == (16, 24) and seen[-1] == (24, 24)
    np.testing.assert_array_equal(resumed.reached, full.reached)
    with pytest.raises(ParameterError, match="different settings"):
        budget(["pd", "fl"], P, out=out, resume=True, **{**kwargs, "tau_max": [0.3, 3.0]})


@pytest.mark.parametrize("bad, match", [
    ([-1], "positive"), ([2, 1], "increase"), ([1, 1], "increase"), ([], "at least one"), (["x"], "number")])
def test_budget_limits_are_checked(bad, match):
    with pytest.raises(ParameterError, match=match):
        budget(["pd"], P, tau_max=bad, **SMALL)


def test_budget_controllers_are_checked():
    with pytest.raises(ParameterError, match="unknown controller 'foo'.*lqr"):
        budget(["foo"], P, **SMALL)
    with pytest.raises(ParameterError, match="given twice"):
        budget(["pd", "pd"], P, **SMALL)


def test_sweep_budget_on_the_command_line(tmp_path):
    out, png = tmp_path / "b.npz", tmp_path / "b.png"
    r = sipctl("sweep", "budget", "--controllers", "pd", "lqr", "--tau-max", "0.3", "inf", "--grid", "2 2",
               "--th0-range", "-1 1", "--th1-range", "-6 6", "--t-final", "3", "--settle-tol", "0.5",
               "--out", str(out), "--plot", str(png), "--json")
    assert r.returncode == 0, r.stderr
    summary = json_of(r)
    assert summary["tau_max"] == [0.3, None] and summary["controllers"] == ["pd", "lqr"]
    assert set(summary["by_controller"]["lqr"]) == {"0.3", "none"}
    assert png.stat().st_size > 10_000 and store.load(out)[0]["tau_max"] == [0.3, None]
    for args, words in ((["--tau-max", "-1"], "--tau-max"), (["--controllers", "foo"], "lqr"),
                        (["--K-P", "3"], "unrecognized")):
        assert_one_line_error(sipctl("sweep", "budget", *args), words)
    text = sipctl("sweep", "budget", "--help").stdout
    assert "--tau-max" in text and "lqr" in text and "--controllers" in text


def test_one_limit_may_be_given_as_a_number_and_never_reads_never():
    from sipctl.sweeps.torque_budget import parse_budgets

    assert parse_budgets(20).tolist() == [20.0] and parse_budgets(math.inf).tolist() == [math.inf]
    r = sipctl("sweep", "budget", "--controllers", "pd", "--tau-max", "0.01", "inf", "--grid", "1 1",
               "--th0-range", "1 1", "--th1-range", "-1 -1", "--t-final", "0.5", "--settle-tol", "0.01")
    assert r.returncode == 0, r.stderr
    assert "all_starts_reached_from_tau_max  pd = never" in r.stdout
