"""Angles that look like degrees (issue 22, point 6): `--q0 45 -45` ran with a quadrature
warning only; `sweep basin --th0-range -360 360` ran, 6 of 9 diverging."""

import pytest

from sipctl.angles import pi_text
from tests.helpers import sipctl as cli


@pytest.mark.parametrize("args, says", [
    (["simulate", "--q0", "45", "-45", "--t-final", "0.05"], "q0 = [45, -45] looks like degrees"),
    (["sweep", "basin", "--th0-range", "-360", "360", "--grid", "1 1", "--t-final", "0.05"],
     "those degrees are -2*pi 2*pi")])
def test_degrees_are_named(args, says):
    r = cli(*args)
    lines = [line for line in r.stderr.splitlines() if "degrees" in line]
    assert len(lines) == 1 and says in lines[0] and lines[0].startswith("sipctl: warning:"), r.stderr


@pytest.mark.parametrize("q0", [["pi/4", "-pi/4"], ["0", "0"], ["2*pi", "-6*pi"], ["6", "-1"],
                                ["0.5", "7.5"]])
def test_radians_are_not(q0):
    assert "degrees" not in cli("simulate", "--q0", *q0, "--t-final", "0.05").stderr


def test_pi_text():
    assert [pi_text(d) for d in (45, -45, 360, -1080, 90, 0, 30, 135)] == \
        ["pi/4", "-pi/4", "2*pi", "-6*pi", "pi/2", "0", "pi/6", "3*pi/4"]
