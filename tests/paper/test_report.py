"""The reproduction's report (issue 22, point 12): its summary and the paper's statements about
Figs. 2-5 measured on ours, each measure checked on runs whose answer is known."""

import re
from types import SimpleNamespace

import numpy as np
import pytest

from sipctl.model.equilibrium import Equilibrium
from sipctl.paper import claims
from sipctl.params import PhysicalParams


def _run(t, theta0, reached=True, settle=None):
    x = np.column_stack([theta0, np.zeros_like(t), np.gradient(theta0, t), np.zeros_like(t)])
    return SimpleNamespace(t=t, x=x, q_d=np.zeros(2), reached=reached, settle_time=settle)


def test_the_oscillation_and_smoothness_measures_count_what_they_say():
    t = np.linspace(0.0, 10.0, 10_001)
    # an extremum (a reversal) 5 ms before every half period: 20 in 10 s, 4 in 2 s, 10 in 5 s
    ringing = np.exp(-0.2 * t) * np.cos(2 * np.pi * t)
    assert claims.velocity_reversals(_run(t, ringing)) == 20
    assert claims.velocity_reversals(_run(t, ringing), until=2.0) == 4
    assert claims.velocity_reversals(_run(t, ringing, settle=5.0)) == 10  # to the settling time
    assert claims.wiggle(_run(t, 1.0 - t / 10), 0) == 1.0  # monotone
    assert claims.wiggle(_run(t, ringing), 0) > 5


def test_the_fig2_statement_is_refuted_where_the_vertical_does_not_switch_at_eq_3():
    """Eq. (3)'s threshold k/(m g l) = 0.4023 with m = l = 1, g = 9.81: the vertical's stability
    must change at k = 3.946; an equilibrium set that says otherwise is caught."""
    p = PhysicalParams()

    def vertical(k, stable):
        return (k, [Equilibrium((0.0, 0.0), 0.0, stable, (1.0, 1.0)),
                    Equilibrium((-6.2, 6.9), 0.0, True, (1.0, 1.0))])

    right = [vertical(k, k > 3.9462) for k in (1.0, 3.9, 4.0, 5.0)]
    c = claims.figure_claims({}, p, by_k=right)[0]
    assert c.holds and "4 of 4" in c.evidence and "k = 3.9462" in c.evidence
    wrong = [vertical(k, k > 3.0) for k in (1.0, 3.5, 4.0)]
    c = claims.figure_claims({}, p, by_k=wrong)[0]
    assert c.holds is False and "k = 3.5: stable" in c.evidence
    missing = [(2.0, [])]
    assert claims.figure_claims({}, p, by_k=missing)[0].holds is False


def test_the_fig3_statement_reads_the_exact_boundary():
    from sipctl.model.stability import kp_min_curve

    p = PhysicalParams()
    ks = np.linspace(1.0, 4.0, 7)
    c = claims.figure_claims({}, p, fig3=(10.0, 1.0, [(1.0, 25.0, "Table I, k = 1")], ks))[0]
    kp = kp_min_curve(p, 10.0, 1.0, ks)
    assert c.holds and f"{kp[0]:.4g}" in c.evidence and "K_P = 25 against" in c.evidence
    assert "stable" in c.evidence


@pytest.mark.xdist_group("reproduce")  # its run (tests/conftest.py) is test_reproduce's too
def test_the_wall_time_of_a_run_leaves_out_the_one_time_compile(reproduced):
    """A compile of 1.5 s (made to take that long) is said apart, in the total and in no run's
    wall time, from the command line as from Python (before: the report did not say it; then,
    from the CLI, whose check of q_d compiles first, it said 0.00 s)."""
    done, out = reproduced  # `main` of the CLI in a fresh interpreter, its compile slowed to 1.5 s
    assert done.returncode == 0 and done.stdout.strip().endswith("report.md"), done.stderr[-3000:]
    text = (out / "report.md").read_text()
    setup = float(re.search(r"of which the one-time set-up \(the generated code checked, its C compiled or "
                            r"loaded from the cache\) ([0-9.]+) s", text).group(1))
    walls = [float(row.split("|")[-3]) for row in text.splitlines() if re.match(r"\| [1-6] \(Fig", row)]
    assert setup >= 1.5 and len(walls) == 6 and max(walls) < 1.0, (setup, walls)
