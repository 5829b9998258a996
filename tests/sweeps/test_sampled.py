"""``sweep delay`` and ``sweep noise`` (issue 19): studies of the sampled controller behind a
sensor, each run the one ``sipctl.simulate`` gives with the same settings."""

import numpy as np
import pytest

import sipctl
from sipctl.errors import ParameterError
from sipctl.params import PhysicalParams
from sipctl.simulation.sensors import Sensor
from sipctl.sweeps import sampled, store
from tests.helpers import assert_one_line_error, json_of
from tests.helpers import sipctl as cli

P = PhysicalParams()
START = (0.785, -0.785)
QUICK = dict(control_rate=200.0, t_final=4.0, tol=0.5)  # PD settles within 0.5 rad by ~3.5 s


def run(delay: float, **sensor) -> sipctl.Trajectory:
    return sipctl.simulate(controller="pd", q0=START, control_rate=200, t_final=4.0, settle_tol=0.5,
                           delay=delay, **sensor)


def test_the_delay_margin_brackets_the_boundary_to_the_resolution():
    res = sampled.delay_margin(["pd"], P, starts=[(START, "a")], d_max=0.2, resolution=0.02, **QUICK)
    margin, failing = res.margin[0, 0], res.failing[0, 0]
    assert 0 < margin < failing <= 0.2 and failing - margin <= 0.02
    assert run(margin).reached and not run(failing).reached  # what sipctl.simulate says at each
    tried = res.tried[0, 0][np.isfinite(res.tried[0, 0])]
    assert tried[0] == 0 and tried[1] == 0.2 and len(tried) <= sampled.max_tries(0.2, 0.02)
    for d, ok in zip(tried, res.settled[0, 0], strict=False):  # every delay tried, with its outcome
        assert (d <= margin) == ok


def test_the_delay_study_under_a_noisy_sensor_and_its_ends():
    """The rest of the sensor stays as given; a margin of d_max is 'at least', none is NaN."""
    res = sampled.delay_margin(["pd"], P, starts=[(START, "a")], d_max=0.01, resolution=0.005,
                               sensor=Sensor(noise_std=(0.002, 0.002), seed=3), **QUICK)
    assert res.margin[0, 0] == 0.01 and res.failing[0, 0] == np.inf
    assert res.meta["sensor"]["noise_std"] == [0.002, 0.002]
    never = sampled.delay_margin(["fl"], P, starts=[(START, "a")], d_max=0.01, resolution=0.005, **QUICK)
    assert np.isnan(never.margin[0, 0]) and never.failing[0, 0] == 0  # FL does not settle here at all
    assert never.to_dict()["by_controller"]["fl"]["a"] == {"margin_ms": None, "failing_ms": 0.0}


def test_noise_draws_are_the_seeded_runs_and_resume(tmp_path):
    out = tmp_path / "noise.npz"
    kwargs = dict(q0=START, sensor=Sensor(noise_std=(0.01, 0.01)), n=2, seed=5, out=out, **QUICK)
    res = sampled.noise(["pd"], P, **kwargs)
    for i, seed in enumerate((5, 6)):
        tr = run(0.0, noise_std=(0.01, 0.01), seed=seed)
        assert res.final_error[0, i] == np.max(np.abs(tr.q[-1]))  # bit for bit
        assert res.reached[0, i] == tr.reached and res.peak_torque[0, i] == tr.peak_torque
    assert res.final_error[0, 0] != res.final_error[0, 1]  # two draws, two runs
    meta, arrays = store.load(out)
    arrays["status"][0, 1] = 0
    store.save(out, meta, arrays)
    seen = []
    again = sampled.noise(["pd"], P, resume=True, progress=lambda d, t: seen.append((d, t)), **kwargs)
    assert seen == [(1, 2), (2, 2)]
    np.testing.assert_array_equal(again.final_error, res.final_error)
    with pytest.raises(ParameterError, match="different settings"):
        sampled.noise(["pd"], P, resume=True, **{**kwargs, "seed": 6})


def test_processes_give_the_runs_of_this_process():
    kwargs = dict(q0=START, n=2, **QUICK)
    here = sampled.noise(["pd"], P, workers=1, **kwargs)
    there = sampled.noise(["pd"], P, workers=2, **kwargs)
    np.testing.assert_array_equal(there.final_error, here.final_error)


@pytest.mark.parametrize("args, words", [
    (["delay", "--d-max", "-1"], "--d-max"),
    (["delay", "--d-max", "0.01", "--resolution", "0.02"], "--resolution"),
    (["delay", "--delay", "0.01"], "unrecognized"), (["noise", "--noise-std", "-0.1", "0.1"], "--noise-std"),
    (["noise", "--n", "0"], "--n"), (["noise", "--control-rate", "0"], "--control-rate"),
    (["noise", "--controllers", "pd", "pd"], "twice"), (["noise", "--workers", "0"], "--workers"),
    (["noise", "--delay", "-1"], "--delay")])
def test_sampled_studies_refuse_bad_settings_in_one_line(args, words):
    assert_one_line_error(cli("sweep", *args), words)


def test_sweep_delay_and_noise_on_the_command_line(tmp_path):
    common = ["--controllers", "pd", "--control-rate", "200", "--t-final", "4", "--settle-tol", "0.5",
              "--workers", "1", "--json"]
    d = json_of(cli("sweep", "delay", *common, "--q0", "0.785 -0.785", "--d-max", "0.01", "--resolution",
                    "0.005", "--quantize", "0.001", "--plot", tmp_path / "d.png", "--out",
                    tmp_path / "d.npz"))
    assert d["by_controller"]["pd"]["[0.785, -0.785]"]["margin_ms"] == 10.0
    assert d["sensor"]["quantize"] == 0.001
    n = json_of(cli("sweep", "noise", *common, "--q0", "0.785 -0.785", "--n", "2", "--delay", "0.002",
                    "--plot", tmp_path / "n.png"))
    assert n["delay"] == 0.002 and n["by_controller"]["pd"]["runs"] == 2
    assert n["sensor"]["noise_std"] == [0.01, 0.01]  # the default noise of the study
    for f in ("d.png", "n.png"):
        assert (tmp_path / f).stat().st_size > 10_000
    for kind in ("delay", "noise"):
        text = cli("sweep", kind, "--help").stdout
        assert "--control-rate" in text and "--workers" in text and "lqr" in text


def test_a_delay_study_resumes_its_file(tmp_path):
    out = tmp_path / "delay.npz"
    kwargs = dict(starts=[(START, "a"), ((0.5, -0.5), "b")], d_max=0.01, resolution=0.005, out=out, **QUICK)
    full = sampled.delay_margin(["pd"], P, **kwargs)
    meta, arrays = store.load(out)
    assert arrays["margin"].shape == (1, 2)
    assert arrays["tried"].shape == (1, 2, sampled.max_tries(0.01, 0.005))
    arrays["status"][0, 1] = 0
    store.save(out, meta, arrays)
    seen = []
    again = sampled.delay_margin(["pd"], P, resume=True, progress=lambda d, t: seen.append((d, t)), **kwargs)
    assert seen == [(1, 2), (2, 2)]
    np.testing.assert_array_equal(again.margin, full.margin)
    np.testing.assert_array_equal(again.tried, full.tried)


@pytest.mark.xdist_group("dask")  # the Dask tests on one xdist worker, one at a time
def test_the_sampled_studies_on_a_local_dask_cluster(dask_cluster):
    kwargs = dict(starts=[(START, "a")], d_max=0.01, resolution=0.005, **QUICK)
    here = sampled.delay_margin(["pd", "lqr"], P, **kwargs)
    there = sampled.delay_margin(["pd", "lqr"], P, dask=dask_cluster, **kwargs)
    np.testing.assert_array_equal(there.tried, here.tried)
    np.testing.assert_array_equal(there.final_error, here.final_error)


@pytest.mark.parametrize("d_max, resolution", [(0.09, 0.0225), (0.05, 0.0125), (0.2, 1e-3), (0.1, 0.03),
                                               (0.3, 0.1)])
@pytest.mark.parametrize("boundary", [0.001, 0.0371, 0.0899, 0.15])
def test_bisection_brackets_a_known_boundary_within_its_runs(monkeypatch, d_max, resolution, boundary):
    """The bisection alone, on a fake run that settles below ``boundary``: the bracket, and never
    more runs than the file has room for (a float bracket a hair wider than the resolution
    once made it try one more: a crash when storing it)."""
    monkeypatch.setattr(sampled, "_run", lambda ctrl, params, q0, sensor, options: sensor.delay)
    monkeypatch.setattr(sampled, "_summary", lambda d: {"settled": d < boundary, "final_error": d})
    r = sampled.bisect_delay(None, P, START, Sensor(), d_max, resolution, {})
    assert len(r["tried"]) <= sampled.max_tries(d_max, resolution)
    if boundary > d_max:
        assert r["margin"] == d_max and r["failing"] == np.inf
    else:
        assert r["margin"] < boundary <= r["failing"]
        assert r["failing"] - r["margin"] <= resolution * (1 + 1e-12)


def test_a_delay_study_with_another_noise_seed_does_not_resume(tmp_path):
    out = tmp_path / "delay.npz"
    kwargs = dict(starts=[(START, "a")], d_max=0.01, resolution=0.005, out=out, **QUICK)
    sampled.delay_margin(["pd"], P, sensor=Sensor(noise_std=(0.05, 0.05), seed=1), **kwargs)
    with pytest.raises(ParameterError, match="different settings.*sensor"):
        sampled.delay_margin(["pd"], P, sensor=Sensor(noise_std=(0.05, 0.05), seed=2), resume=True, **kwargs)


def test_starts_that_repeat_are_refused_and_labels_stay_apart():
    with pytest.raises(ParameterError, match="starts repeat"):
        sampled.delay_margin(["pd"], P, starts=[(START, "a"), (START, "b")], **QUICK)
    with pytest.raises(ParameterError, match="starts repeat"):
        sipctl.sweep_delay(controllers=["pd"], q0=["0.1 0", "0.1 0"])
    summary = sipctl.sweep_delay(controllers=["pd"], q0=["0.123451 0", "0.123452 0", "q_sv"], t_final=0.1,
                                 d_max=0.01, resolution=0.005).to_dict()
    assert list(summary["by_controller"]["pd"]) == ["[0.123451, 0]", "[0.123452, 0]", "q_sv"]


def test_a_diverged_noisy_run_is_stored_as_diverged():
    class Run:
        reached, settle_time, rmse, peak_torque, final_error = False, None, np.ones(2), 1.0, 1.0

    for status, code in (("ok", 1), ("diverged", 2), ("failed", 3)):
        Run.status = status
        assert sampled._summary(Run())["status"] == code == sipctl.sweeps.STATUS.index(status)
