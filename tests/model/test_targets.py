"""A target the SIP can be held at (issue 22, point 3): ``k H q_d + G(q_d)`` along ``A``."""

import re

import numpy as np

import sipctl
from sipctl.model.catalogue import model
from sipctl.model.equilibrium import admissible_target, holding, side_equilibrium
from sipctl.params import PhysicalParams
from tests.helpers import assert_one_line_error
from tests.helpers import sipctl as cli


def test_a_target_that_cannot_be_held_is_refused_with_one_that_can():
    """`simulate --qd 0.5 0.5 --q0 0 0 --t-final 60` ended 9.5 rad away with exit 0; `--qd 0.5 -1`
    gave tau = 0 throughout, silently."""
    for qd in (["0.5", "0.5"], ["0.5", "-1"]):
        r = cli("simulate", "--qd", *qd, "--q0", "0", "0", "--t-final", "60")
        assert_one_line_error(r, "cannot be held at rest")
        assert "--force" in r.stderr and "a nearby target that can" in r.stderr
        near = [float(v) for v in re.search(r"can: \[([-\d.e]+), ([-\d.e]+)\]", r.stderr).groups()]
        tau, off, _ = holding(PhysicalParams(), near)
        x = np.r_[near, 0.0, 0.0]
        xdot = np.array(model().function("forward_dynamics")(x, tau, PhysicalParams().vector())[1]).ravel()
        assert abs(off) < 1e-6 and np.max(np.abs(xdot)) < 1e-5  # held at rest (printed to 10 digits)
    forced = cli("simulate", "--qd", "0.5", "0.5", "--t-final", "0.5", "--force")
    assert forced.returncode == 0, forced.stderr


def test_the_paper_targets_and_the_equilibria_are_admissible():
    P = PhysicalParams()
    assert abs(holding(P, (0.0, 0.0))[1]) < 1e-12
    assert abs(holding(P, side_equilibrium(P))[1]) < 1e-9  # an equilibrium at tau = 0
    sipctl.simulate(qd=side_equilibrium(P), t_final=0.1)  # not refused
    q = admissible_target(P, (0.3, 0.9))
    assert q is not None and abs(holding(P, q)[1]) < 1e-9
