"""The files sipctl writes describe themselves (issue 12, point 16): a basin's results are
shaped like its grid in a documented order, every integer code comes with its table, every
array with named columns with its column names, the trajectory NPZ with its parameters; and
files written before format version 2 (flat arrays, no tables) still resume."""

import json

import numpy as np
import pytest

from sipctl import sweeps
from sipctl.cli import commands as cli
from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.simulation.pool import STATUS
from sipctl.simulation.runner import simulate
from sipctl.sweeps import store
from tests.helpers import ROOT

P = PhysicalParams()
BASIN = dict(grid=(3, 2), th0_range=(-1.0, 0.5), th1_range=(-2.0, 1.0), t_final=0.5)


@pytest.fixture(scope="module")
def basin_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("files") / "basin.npz"
    res = sweeps.basin(controller("pd"), P, out=out, **BASIN)
    return out, res


def entries(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def test_a_basin_file_is_shaped_like_its_grid_in_the_documented_order(basin_file):
    out, res = basin_file
    z = entries(out)
    assert list(z["axes"]) == ["th0", "th1"] and int(z["format_version"]) == store.FORMAT_VERSION
    for name in ("reached", "time_to_reach", "peak_torque", "final_error", "status"):
        assert z[name].shape == (3, 2), name
        np.testing.assert_array_equal(z[name], getattr(res, name))  # the API's arrays, same order
    for i, j in ((2, 0), (0, 1)):  # element [i, j] is the start (th0[i], th1[j])
        single = simulate(controller("pd"), P, (z["th0"][i], z["th1"][j]), t_final=0.5)
        assert z["final_error"][i, j] == pytest.approx(single.final_error, rel=1e-4)
    flat = z["final_error"].ravel()
    assert flat[1] == z["final_error"][0, 1]  # flat index i * N1 + j: meshgrid(indexing="ij")


def test_every_integer_code_and_gain_list_comes_with_its_table(basin_file):
    z = entries(basin_file[0])
    assert tuple(z["status_codes"]) == STATUS
    assert set(z["status_codes"][z["status"]].ravel()) == {"ok"}  # codes read by indexing the table
    meta = json.loads(str(z["meta"]))
    assert dict(zip(z["gain_names"], meta["gains"], strict=True)) == {"K_P": 3.0, "K_D": 0.01}


def test_a_robustness_file_names_the_columns_of_plants_and_rmse(tmp_path):
    out = tmp_path / "rob.npz"
    sweeps.robustness(controller("pd"), P, spread=0.2, n=2, t_final=0.3, out=out)
    z = entries(out)
    assert list(z["plants_columns"]) == ["m", "l", "D", "g", "beta", "k", "tau_max"] == list(P.to_dict())
    assert list(z["rmse_columns"]) == ["theta0", "theta1"]
    assert z["plants"].shape == (2, 7) and tuple(z["status_codes"]) == STATUS
    assert np.all(z["plants"][:, -1] == np.inf)  # no actuator limit
    np.testing.assert_array_equal(z["plants"][:, list(z["plants_columns"]).index("l")], 1.0)  # not perturbed


def test_a_gain_map_file_has_its_settings_axes_and_shaped_maps(tmp_path):
    out = tmp_path / "gains.npz"
    assert cli.main(["-q", "sweep", "gains", "--grid", "4", "3", "--out", str(out)]) == 0
    meta, arrays = store.load(out)
    z = entries(out)
    assert meta["sweep"] == "gains" and meta["K_B"] == 10.0 and list(z["axes"]) == ["k", "K_P"]
    for name in ("max_real_eig", "stable_linearisation", "stable_boundary"):
        assert arrays[name].shape == (4, 3), name
    assert arrays["kp_min"].shape == (4,) and float(arrays["k_min"]) == pytest.approx(0.981)


def test_a_file_written_before_format_version_2_still_resumes(basin_file, tmp_path):
    out, res = basin_file
    meta, shaped = store.load(out)
    flat = store.from_file(meta, shaped)  # what the previous version wrote: flat, no tables
    assert flat["status"].shape == (6,)
    flat["status"][3:] = 0
    old = tmp_path / "old.npz"
    with open(old, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta, sort_keys=True)), **flat)
    resumed = sweeps.basin(controller("pd"), P, out=old, resume=True, **BASIN)
    np.testing.assert_array_equal(resumed.status, res.status)
    np.testing.assert_allclose(resumed.final_error, res.final_error)
    assert entries(old)["status"].shape == (3, 2)  # and it is written in the new format


def test_files_written_before_the_actuator_limit_resume(basin_file, tmp_path):
    """A basin file whose meta has no tau_max and a robustness file with six plant columns (as
    sipctl wrote them before issue 19) are runs without a limit: they resume."""
    out, res = basin_file
    z = entries(out)
    meta = json.loads(str(z["meta"]))
    del meta["params"]["tau_max"]
    z["meta"] = np.array(json.dumps(meta, sort_keys=True))
    z["status"] = z["status"].copy()
    z["status"][1:] = 0  # pending: these run again
    old = tmp_path / "old_basin.npz"
    with open(old, "wb") as fh:
        np.savez(fh, **z)
    resumed = sweeps.basin(controller("pd"), P, out=old, resume=True, **BASIN)
    np.testing.assert_array_equal(resumed.status, res.status)
    np.testing.assert_allclose(resumed.final_error, res.final_error)

    rob = tmp_path / "rob.npz"
    kwargs = dict(spread=0.2, n=3, t_final=0.3)
    full = sweeps.robustness(controller("pd"), P, out=rob, **kwargs)
    z = entries(rob)
    meta = json.loads(str(z["meta"]))
    del meta["nominal"]["tau_max"]
    z["meta"] = np.array(json.dumps(meta, sort_keys=True))
    z["plants"], z["plants_columns"] = z["plants"][:, :6], z["plants_columns"][:6]
    z["status"] = z["status"].copy()
    z["status"][2] = 0
    with open(rob, "wb") as fh:
        np.savez(fh, **z)
    again = sweeps.robustness(controller("pd"), P, out=rob, resume=True, **kwargs)
    np.testing.assert_array_equal(again.success, full.success)
    assert entries(rob)["plants"].shape == (3, 7)


def test_the_trajectory_npz_carries_its_parameters(tmp_path):
    out = tmp_path / "t.npz"
    assert cli.main(["-q", "simulate", "--controller", "pd", "--k", "2", "--t-final", "0.2", "--out",
                     str(out)]) == 0
    z = entries(out)
    params = json.loads(str(z["params"]))
    assert params["controller"] == "pd" and params["physical"]["k"] == 2.0
    assert params["gains"] == {"K_P": 3.0, "K_D": 0.01} and params["status"] == "ok"
    assert [k for k in z if k != "params"] == ["t", "theta0", "theta1", "dtheta0", "dtheta1", "tau"]


def test_the_readme_files_example_runs(tmp_path, monkeypatch):
    import re

    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Files sipctl writes"):]
    section = section[:section.index("\n## ")]
    (block,) = re.findall(r"```python\n(.*?)```", section, re.S)
    monkeypatch.chdir(tmp_path)
    sweeps.basin(controller("pd"), P, out="basin.npz", tol=10.0, **BASIN)  # every start settles
    exec(compile(block, "README.md", "exec"), {})
