"""The Sec. IV-C comparison machinery (``sipctl.comparison``): figures on prefixes, the horizon
study, the MATLAB ``ode45`` emulation, fixed steps, the rebuilt laws, the verdicts, and the
whole study end to end on short horizons (the 60 s study is what ``sipctl reproduce`` runs)."""

import math
import re

import casadi as ca
import numpy as np
import pytest

from sipctl.model.catalogue import controller
from sipctl.paper import comparison as C
from sipctl.paper import emulation as E
from sipctl.paper.report import study_sections
from sipctl.params import PhysicalParams
from sipctl.settings import resolve
from sipctl.simulation.runner import simulate
from sipctl.simulation.trajectory import Trajectory


def hand_trajectory(t, q, tau):
    t = np.asarray(t, dtype=float)
    x = np.column_stack([np.asarray(q, dtype=float), np.zeros((len(t), 2))])
    return Trajectory(t=t, x=x, tau=np.asarray(tau, dtype=float), controller=controller("pd"),
                      params=PhysicalParams(), q_d=np.zeros(2), integrator="hand")


def linear_loop(rate: float = -1.0, x0=(1.0, 1.0, 1.0, 1.0)) -> E.Loop:
    """``x' = rate * x`` with ``tau = x_0``: a loop whose solution is known."""
    x = ca.MX.sym("x", 4)
    return E.Loop("linear", ca.Function("lin", [x], [rate * x, x[0]]), np.array(x0), np.zeros(2))


def clock_loop() -> E.Loop:
    """``x0' = 1, x1' = 2 x0``: ``x1 = t^2``, which Dormand-Prince integrates with zero error."""
    x = ca.MX.sym("x", 4)
    return E.Loop("clock", ca.Function("clk", [x], [ca.vertcat(1, 2 * x[0], 0, 0), x[1]]), np.zeros(4),
                  np.zeros(2))


# --- figures and the horizon study ------------------------------------------------------------

def test_figures_are_rmse_and_trapezoid_cost_over_the_prefix():
    t = [0.0, 1.0, 2.0, 3.0]
    q = [[3.0, 4.0], [0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]
    tau = [1.0, -1.0, 2.0, 0.0]
    x = np.column_stack([q, np.zeros((4, 2))])
    f = C.figures(t, x, tau)
    assert (f.rmse0, f.rmse1) == pytest.approx((math.sqrt(10 / 4), math.sqrt(17 / 4)))
    assert f.cost == pytest.approx(abs(0.0 + 0.5 + 1.0))
    g = C.figures(t, x, tau, horizon=1.0)  # the first two samples only
    assert (g.rmse0, g.rmse1, g.cost) == pytest.approx((math.sqrt(9 / 2), math.sqrt(16 / 2), 0.0))
    assert f.deviation(C.Figures(1.0, 1.0, 1.0))[2] == pytest.approx(0.5)


def test_prefix_figures_equal_figures_of_each_prefix():
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.01, 0.1, 50)) - 0.01
    x, tau = rng.normal(size=(50, 4)), rng.normal(size=50)
    pre = C.prefix_figures(t, x, tau)
    for j in (0, 1, 7, 49):
        assert pre[j] == pytest.approx(C.figures(t, x, tau, horizon=t[j]).values(), abs=1e-12)


def test_horizon_study_finds_the_horizon_at_which_a_run_has_the_papers_rmse():
    # q = c until t = 5 s, then 0: RMSE(T) = c sqrt(n(5) / n(T)); c chosen so that T = 20 s gives
    # the paper's IDA-PBC figures exactly.
    t = np.round(np.arange(0, 60.001, 0.01), 10)
    n5, n20 = np.count_nonzero(t <= 5), np.count_nonzero(t <= 20)
    c = np.array(C.PAPER["fig5-ida"].values()[:2]) * math.sqrt(n20 / n5)
    q = np.where((t <= 5)[:, None], c, 0.0)
    runs = {n: hand_trajectory(t, q, np.zeros_like(t)) for n in C.COMPARED}
    hs = C.horizon_study(runs, horizons=(10, 20, 30))
    assert hs.closest["fig5-ida"][:2] == (20, 20)
    assert hs.rows["fig5-ida"][20].rmse0 == pytest.approx(C.PAPER["fig5-ida"].rmse0)
    assert hs.best["fig5-ida"][0][0] == pytest.approx(20.0)
    assert hs.joint["fig5-ida"][0] == pytest.approx(20.0)
    T, dev = hs.common(["fig5-ida"])
    assert T == pytest.approx(20.0) and dev < 1e-9
    with pytest.raises(ValueError, match="before the horizon"):
        C.horizon_study(runs, horizons=(10, 70))


def test_prefix_of_a_long_run_equals_a_run_to_that_horizon():
    """What lets the horizon study take prefixes of one 60 s run: the generated Radau run to
    12 s, cut at 6 s, has the figures of a run to 6 s within the integration tolerance."""
    spec = resolve({"scenario": "fig5-pd"})
    ctrl = spec.make_controller()
    long = simulate(ctrl, spec.params, spec.q0, t_final=12.0)
    short = simulate(ctrl, spec.params, spec.q0, t_final=6.0)
    assert C.trajectory_figures(long, 6.0).values() == pytest.approx(C.trajectory_figures(short).values(),
                                                                      rel=1e-5)


def test_ordering_names_controllers_from_lowest():
    assert C.ordering({"fig5-ida": 2.0, "fig5-pd": 1.0, "fig5-fl": 3.0}) == "PD < IDA-PBC < FL"


# --- MATLAB's ode45 ----------------------------------------------------------------------------

def test_ode45_first_step_follows_matlabs_rule_and_is_accurate():
    loop = linear_loop(-1.0)
    r = E.ode45(loop, 10.0)
    # h0 = 1 / (max |f0| / max(|y0|, AbsTol/RelTol) / (0.8 RelTol^(1/5))), below MaxStep = 1 s
    assert r.steps[1] == pytest.approx(0.8 * 1e-3 ** 0.2)
    assert r.t[-1] == 10.0 and r.status == "ok"
    exact = np.exp(-r.t)
    assert np.max(np.abs(r.x[:, 0] - exact)) < 1e-3  # RelTol 1e-3 (error per step, a few steps)
    assert r.tau == pytest.approx(r.x[:, 0])


def test_ode45_returns_refine_4_points_per_step_and_respects_max_step():
    r = E.ode45(clock_loop(), 5.0)  # zero error estimate: every step grows 5x until MaxStep = 0.5
    h = np.diff(r.steps)
    assert h.max() == pytest.approx(0.5) and np.all(h <= 0.5 + 1e-12) and r.steps[-1] == 5.0
    assert h[1] == pytest.approx(5 * h[0])
    assert len(r.t) == 4 * r.n_steps + 1
    inner = r.t[1:].reshape(-1, 4)
    starts = np.r_[0.0, r.steps[1:-1]]
    assert inner[:, :3] == pytest.approx(starts[:, None] + h[:, None] * np.array([0.25, 0.5, 0.75]))
    assert r.x[:, 1] == pytest.approx(r.t ** 2, abs=1e-12)  # the interpolant is exact too
    assert r.n_failed == 0 and r.n_fevals == 1 + 6 * r.n_steps


def test_ode45_with_a_time_vector_interpolates_the_same_steps():
    loop = linear_loop(-2.0)
    grid = np.linspace(0, 3, 31)
    tv = E.ode45(loop, 3.0, t_eval=grid)
    assert tv.t == pytest.approx(grid)
    assert np.max(np.abs(tv.x[:, 0] - np.exp(-2 * grid))) < 2e-3
    own = E.ode45(loop, 3.0, max_step=0.1)  # htspan differs, so compare accuracy, not steps
    assert np.max(np.abs(own.x[:, 0] - np.exp(-2 * own.t))) < 2e-3


def test_ode45_log_holds_every_evaluation_and_stops_on_divergence():
    r = E.ode45(linear_loop(-1.0), 1.0)
    assert len(r.log) == r.n_fevals
    boom = E.ode45(linear_loop(+40.0), 1.0)
    assert boom.status == "diverged" and "diverged" in boom.message


def test_fixed_steps_are_exact_maps():
    loop = linear_loop(-1.0)
    t, X, tau, status, _ = E.fixed_step(loop, E.euler_step(loop, 0.01), 1.0, 0.01, dt_out=0.1, chunk=7)
    assert status == "ok" and t == pytest.approx(np.arange(11) * 0.1)
    assert X[:, 0] == pytest.approx(0.99 ** np.arange(0, 101, 10))
    t, X, _, status, message = E.fixed_step(linear_loop(-300.0), E.euler_step(linear_loop(-300.0), 0.01), 1.0,
                                            0.01)
    assert status == "diverged" and "diverged at" in message
    with pytest.raises(ValueError, match="multiple"):
        E.fixed_step(loop, E.euler_step(loop, 0.003), 1.0, 0.003, dt_out=0.01)


def test_generated_rk4_step_is_the_integrators_rk4():
    spec = resolve({"scenario": "fig5-fl"})
    loop = E.scenario_loop("fig5-fl")
    t, X, tau, status, _ = E.fixed_step(loop, E.generated_step("fig5-fl", "rk4", 1e-3), 0.5, 1e-3)
    ref = simulate(spec.make_controller(), spec.params, spec.q0, t_final=0.5, integrator="rk4", h=1e-3)
    assert X == pytest.approx(ref.x, abs=1e-12) and tau == pytest.approx(ref.tau, abs=1e-10)


# --- the closed loops ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(7)
    return np.column_stack([rng.uniform(-6, 6, (8, 2)), rng.uniform(-3, 3, (8, 2))])


def test_rebuilt_laws_equal_the_generated_closed_loops(states):
    pairs = ((E.pd_left_inverse_loop((0.8, 0.4)), "fig5-pd"), (E.fl_coordinate_loop("z0"), "fig5-fl"))
    for rebuilt, ours in pairs:
        ref = E.scenario_loop(ours)
        for x in states:
            a, b = rebuilt.f(x), ref.f(x)
            assert np.asarray(a[0]).ravel() == pytest.approx(np.asarray(b[0]).ravel(), rel=1e-9, abs=1e-9)
            assert float(a[1]) == pytest.approx(float(b[1]), rel=1e-9, abs=1e-9)


def test_other_readings_of_the_laws_change_the_torque(states):
    pd_mp, pd_alt = E.pd_left_inverse_loop((0.8, 0.4)), E.pd_left_inverse_loop((1.0, 0.0))
    fl_z0, fl_th = E.fl_coordinate_loop("z0"), E.fl_coordinate_loop("theta0")
    x = states[0]
    assert abs(float(pd_mp.f(x)[1]) - float(pd_alt.f(x)[1])) > 1e-3
    assert abs(float(fl_z0.f(x)[1]) - float(fl_th.f(x)[1])) > 1e-3
    with pytest.raises(ValueError, match="not a left inverse"):
        E.pd_left_inverse_loop((1.0, 1.0))
    with pytest.raises(ValueError, match="unknown coordinate"):
        E.fl_coordinate_loop("z2")


# --- verdicts and the whole study --------------------------------------------------------------

def test_verdict_names_the_variants_within_five_percent_and_the_closest_otherwise():
    paper = C.PAPER
    near = {n: C.Figures(*(v * 1.01 for v in paper[n].values())) for n in C.COMPARED}
    far = {n: C.Figures(*(v * 2.0 for v in paper[n].values())) for n in C.COMPARED}
    h = C.Hypothesis("x", "test", "?", [C.Variant("near", near), C.Variant("far", far)])
    text = C.verdict(h, C.Variant("ours", far))
    assert "IDA-PBC RMSE: within 5 % with 1 variant(s), best 'near' (1.0 %)" in text
    h = C.Hypothesis("x", "test", "?", [C.Variant("far", far)])
    assert "none within 5 %, closest 'far' (100 %)" in C.verdict(h, C.Variant("ours", far))


@pytest.fixture(scope="module")
def short_study():
    runs = {n: simulate(resolve({"scenario": n}).make_controller(), resolve({"scenario": n}).params,
                        resolve({"scenario": n}).q0, t_final=2.0) for n in C.COMPARED}
    return C.study(runs, horizons=(1.0, 2.0))


def test_study_runs_every_hypothesis_on_the_same_runs(short_study):
    s = short_study
    assert [h.key for h in s.hypotheses] == list("abcdefgh")
    assert all(h.verdict.endswith(".") for h in s.hypotheses)
    assert set(s.ode45_by_horizon) == {1.0, 2.0}
    assert s.baseline.figures["fig5-pd"] == C.trajectory_figures(s.runs["fig5-pd"], 2.0)
    solver = next(h for h in s.hypotheses if h.key == "c")
    # ode45 at its defaults on FL (not stiff) follows our trajectory closely
    assert solver.variants[0].figures["fig5-fl"].rmse0 == pytest.approx(s.baseline.figures["fig5-fl"].rmse0,
                                                                         rel=1e-3)
    laws = next(h for h in s.hypotheses if h.key == "g")
    rebuilt = [v for v in laws.variants if "rebuilt" in v.label]
    for v in rebuilt:
        (name, fig), = v.figures.items()
        assert fig.values() == pytest.approx(s.baseline.figures[name].values(), rel=1e-4)


def test_study_sections_render_the_tables(short_study):
    text = "\n".join(study_sections(short_study))
    for heading in ("What the evidence says", "Horizon study", "(a) the horizon", "(h) a plant"):
        assert heading in text
    assert "**paper** | **1.0989** | **2.1263** | **4.2764**" in text
    assert "Orderings" in text and "Verdict" in text
    # every table row has as many cells as its header (pipes inside cells are escaped)
    blocks, block = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            block.append(len(re.findall(r"(?<!\\)\|", line)))
        elif block:
            blocks.append(block)
            block = []
    assert len(blocks) >= 10 and all(len(set(b)) == 1 for b in blocks), blocks
