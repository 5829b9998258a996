"""Issue 22, point 2: one's own law from the command line, ``--controller FILE.py:NAME`` or
``module:NAME`` (a ``sipctl.Law``, or a function returning one). Before: "unknown controller"."""

import json
import sys
import textwrap

import numpy as np
import pytest

import sipctl
from tests.helpers import assert_one_line_error, json_of
from tests.helpers import sipctl as cli

LAW_FILE = textwrap.dedent('''
    import sipctl


    def _pd(q, dq, q_d, g, model):
        return -g["K"] * ((q[0] - q_d[0]) + (q[1] - q_d[1]) / 2) - g["D"] * (dq[0] + dq[1] / 2)


    LAW = sipctl.Law("file_pd", ("K", "D"), _pd, defaults=(3.0, 0.5))


    def make():
        return LAW


    NOT_A_LAW = 3
''')


@pytest.fixture(scope="module")
def law_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("laws") / "my_laws.py"
    path.write_text(LAW_FILE)
    return path


def test_a_law_from_a_file_runs_from_the_command_line_as_from_python(law_file):
    r = json_of(cli("simulate", "--controller", f"{law_file}:LAW", "--q0", "0.2", "-0.1", "--t-final", "2",
                    "--json"))
    assert r["status"] == "ok" and r["params"]["controller"] == "file_pd"
    again = json_of(cli("simulate", "--controller", f"{law_file}:make", "--q0", "0.2", "-0.1", "--t-final",
                        "2", "--json"))
    assert again["final_state"] == r["final_state"]
    ref = sipctl.simulate(controller=f"{law_file}:LAW", q0=(0.2, -0.1), t_final=2)
    assert list(ref.x[-1]) == pytest.approx(r["final_state"], abs=1e-12)


def test_the_same_law_loaded_from_a_second_copy_of_its_file_is_the_law_that_runs(law_file, tmp_path):
    """Two loads of one definition are one law (its digest): a copy of the file elsewhere (or the
    fixture made again, as pytest-xdist does between a module's tests) was refused as "a different
    law named 'file_pd'"; a law that differs under that name still is."""
    first = sipctl.simulate(controller=f"{law_file}:LAW", q0=(0.2, -0.1), t_final=0.5)
    copy = tmp_path / "copy_of_my_laws.py"
    copy.write_text(law_file.read_text())
    again = sipctl.simulate(controller=f"{copy}:LAW", q0=(0.2, -0.1), t_final=0.5)
    assert np.array_equal(first.x, again.x)
    other = tmp_path / "other_laws.py"
    other.write_text(law_file.read_text().replace("defaults=(3.0, 0.5)", "defaults=(4.0, 0.5)"))
    with pytest.raises(sipctl.ParameterError, match="a different law named 'file_pd'"):
        sipctl.simulate(controller=f"{other}:LAW", q0=(0.2, -0.1), t_final=0.5)


def test_a_law_from_a_module(tmp_path, monkeypatch):
    (tmp_path / "module_laws.py").write_text(LAW_FILE.replace('"file_pd"', '"module_pd"'))
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("module_laws", None)
    tr = sipctl.simulate(controller="module_laws:make", q0=(0.2, -0.1), t_final=1)
    assert tr.status == "ok" and tr.controller.label == "module_pd"


def test_bad_references_are_one_line_errors(law_file, tmp_path):
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('oops')\n")
    for ref, words in ((f"{law_file}:NOPE", "has no NOPE"), (f"{law_file}:NOT_A_LAW", "not a sipctl.Law"),
                       (f"{tmp_path}/missing.py:LAW", "no file"), (f"{broken}:LAW", "RuntimeError: oops"),
                       ("no_such_module_here:LAW", "ModuleNotFoundError")):
        assert_one_line_error(cli("simulate", "--controller", ref, "--t-final", "0.1"), words)
    assert_one_line_error(cli("export", "--controller", f"{law_file}:NOT_A_LAW", "--out",
                              str(tmp_path / "x")), "not a sipctl.Law")


@pytest.mark.xdist_group("dask")  # the Dask tests on one xdist worker, one at a time
def test_dask_workers_load_a_law_from_its_file_and_run_it_as_here(law_file, dask_cluster, tmp_path):
    """Before: "dask workers have only the built-in controllers" (exit 2)."""
    basin = ("sweep", "basin", "--controller", f"{law_file}:LAW", "--grid", "3", "2", "--t-final", "2")
    cli(*basin, "--out", tmp_path / "here.npz")
    there = cli(*basin, "--out", tmp_path / "there.npz", "--dask", dask_cluster)
    assert there.returncode == 0, there.stderr
    here, remote = (np.load(tmp_path / f"{name}.npz") for name in ("here", "there"))
    assert np.all(remote["status"] == 1)
    np.testing.assert_allclose(remote["final_error"], here["final_error"], rtol=0, atol=1e-12)
    delay = ("sweep", "delay", "--controllers", f"{law_file}:LAW", "pd", "--q0", "0.785 -0.785", "--d-max",
             "0.01", "--resolution", "0.005", "--t-final", "2", "--json")  # one start: two jobs
    remote_delay = json_of(cli(*delay, "--dask", dask_cluster))
    assert remote_delay["by_controller"] == json_of(cli(*delay))["by_controller"]


@pytest.mark.xdist_group("dask")
def test_a_law_the_workers_cannot_load_is_one_line_and_one_made_in_python_is_refused(dask_cluster, tmp_path,
                                                                                       monkeypatch):
    (tmp_path / "here_only_laws.py").write_text(LAW_FILE.replace('"file_pd"', '"here_only_pd"'))
    monkeypatch.syspath_prepend(str(tmp_path))  # here, not on the workers (started before)
    sys.modules.pop("here_only_laws", None)
    # -q: no line of the first compile of this law here (a fresh cache)
    proc = cli("-q", "sweep", "basin", "--controller", "here_only_laws:LAW", "--grid", "2", "1", "--t-final",
               "1", "--dask", dask_cluster)
    assert_one_line_error(proc, "on Dask worker tcp://")
    assert "ModuleNotFoundError: No module named 'here_only_laws'" in proc.stderr
    law = sipctl.Law("python_pd", ("K", "D"), lambda q, dq, q_d, g, m: -g["K"] * q[0] - g["D"] * dq[0],
                     defaults=(3.0, 0.5))
    with pytest.raises(sipctl.errors.ParameterError, match="FILE.py:NAME or module:NAME, not as a Python "):
        sipctl.sweep_basin(controller=law, grid=(2, 1), t_final=1, dask=dask_cluster)


def test_optimal_warm_starts_from_a_law_s_run(law_file):
    """``sipctl optimal --warm FILE.py:NAME``: the collocation starts from that law's run
    (before: argparse refused the choice)."""
    proc = cli("optimal", "--q0", "0.3", "-0.2", "--t-final", "2", "--intervals", "8", "--warm", "line",
               f"{law_file}:LAW", "--no-refine", "--no-shooting", "--json")
    # 8 intervals without the shooting stage may miss the verification's 1e-3 (exit 3, as the
    # command says): either way the JSON names both warm starts
    assert proc.returncode in (0, 3) and proc.stdout.strip(), (proc.returncode, proc.stderr)
    r = json.loads(proc.stdout)
    assert set(r["stages"]["collocation"]["warm_starts"]) == {"line", f"{law_file}:LAW"}
    assert r["stages"]["collocation"]["warm_starts"][f"{law_file}:LAW"]["status"] == "Solve_Succeeded"
    assert_one_line_error(cli("optimal", "--warm", f"{law_file}:NOPE", "--intervals", "8"), "has no NOPE")


def test_assess_puts_a_law_beside_the_paper_s_controllers(law_file, tmp_path):
    """``sipctl assess --controllers pd FILE.py:NAME`` (before: no --controllers; the API had it)."""
    r = json_of(cli("-q", "assess", "--controllers", "pd", f"{law_file}:LAW", "--no-studies", "--t-final",
                    "1", "--workers", "1", "--out", tmp_path / "a", "--json"))
    mine = [row for row in r["runs"] if row["controller"] == f"{law_file}:LAW"]
    assert len(mine) == 6 and all(row["status"] == "ok" for row in mine)  # 3 starts x ideal, realistic
    assert f"--controller {law_file}:LAW" in mine[0]["command"]
    again = sipctl.simulate(controller=f"{law_file}:LAW", k=1, q0=mine[0]["command"].split("'")[1], t_final=1)
    assert again.peak_torque == pytest.approx(mine[0]["peak_torque"], rel=1e-9)


def test_yardstick_runs_a_law_beside_the_optimum(law_file, tmp_path, monkeypatch):
    """``sipctl yardstick --controllers FILE.py:NAME`` (before: "unknown controller"); the optima
    are stubbed here (a minute and a half of IPOPT), the law's runs are real."""
    from sipctl.ocp import yardstick

    monkeypatch.setattr(yardstick, "solve_cell", lambda *a: {"status": "refused", "success": False,
                                                              "message": "stub", "wall_time_s": 0.0})
    r = json_of(cli("-q", "yardstick", "--controllers", f"{law_file}:LAW", "--tau-grid", "none",
                    "--no-pareto", "--t-final", "3", "--workers", "1", "--out", tmp_path / "y", "--json"))
    runs = [row["runs"][f"{law_file}:LAW"] for row in r["rows"]]
    assert len(runs) == 3 and all(run["status"] == "ok" for run in runs)
    assert_one_line_error(cli("yardstick", "--controllers", f"{law_file}:NOPE", "--out", tmp_path / "z"),
                          "has no NOPE")
