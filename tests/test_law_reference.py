"""Issue 22, point 2: one's own law from the command line, ``--controller FILE.py:NAME`` or
``module:NAME`` (a ``sipctl.Law``, or a function returning one). Before: "unknown controller"."""

import sys
import textwrap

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
    assert_one_line_error(cli("export", "--controller", f"{law_file}:LAW", "--out", str(tmp_path / "x")),
                          "not yet")
