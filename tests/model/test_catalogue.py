"""The catalogue (``sipctl.model.catalogue``): one place, read from the manifest, for the
model's names and the controllers' facts, and the one rule of default gains."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest

import sipctl
from sipctl.cli.parser import build_parser
from sipctl.errors import ParameterError
from sipctl.model import generated
from sipctl.model.catalogue import catalogue, controller, model
from sipctl.params import PhysicalParams
from sipctl.simulation.integrators import FIXED_STEP, INTEGRATORS


@pytest.mark.xdist_group("python-control")
def test_the_default_gains_of_python_control_and_of_simulate_are_the_same_for_k_2():
    """The bug of issue 18: ``sipctl.control.closed_loop(params=PhysicalParams(k=2))`` ran IDA-PBC
    with Table I's ``k = 1`` gains while ``sipctl.simulate(k=2)`` used the ``k = 2`` row."""
    ctl = pytest.importorskip("sipctl.control")
    x0 = np.array([math.pi / 4, -math.pi / 4, 0.3, -0.2])
    run = sipctl.simulate(k=2, q0=x0[:2], dq0=x0[2:], t_final=0.01)
    assert run.parameters()["gains"] == {"K_B": 10.0, "K_P": 1.0, "K_V": 0.1}  # Table I, k = 2
    system = ctl.closed_loop(params=PhysicalParams(k=2))
    tau = system.output(0.0, x0, np.zeros(2))[4]
    assert tau == pytest.approx(run.tau[0], rel=1e-14, abs=1e-12)
    k1 = ctl.closed_loop(params=PhysicalParams(k=1)).output(0.0, x0, np.zeros(2))[4]
    assert abs(k1 - tau) > 1.0  # the k = 1 row would give another torque here


def test_one_rule_of_default_gains_per_k():
    info = catalogue().controller("ida-pbc")
    assert info.default_gains(1.0) == (10.0, 25.0, 1.0) and info.default_gains(1.99) == (10.0, 25.0, 1.0)
    assert info.default_gains(2.0) == (10.0, 1.0, 0.1) and info.default_gains(5.0) == (10.0, 1.0, 0.1)
    assert info.default_gains(0.5) == (10.0, 25.0, 1.0)  # below the first row: the first row
    assert controller("ida-pbc", params=PhysicalParams(k=3)).gains.values == (10.0, 1.0, 0.1)
    assert controller("pd", params=PhysicalParams(k=2)).gains.to_dict() == {"K_P": 3.0, "K_D": 0.01}


def test_the_manifest_names_the_gains_as_the_paper_does():
    cat = generated.manifest()["controllers"]
    assert cat["ida_pbc"]["gains"] == ["K_B", "K_P", "K_V"]
    assert cat["pd"]["gains"] == ["K_P", "K_D"]  # were kp, kd in the manifest, K_P, K_D in the runtime
    assert cat["fl"]["gains"] == ["phi_P", "phi_D"]
    builtin = [c.label for c in catalogue().controllers.values() if c.builtin]  # not the laws of other tests
    assert builtin == ["ida-pbc", "pd", "fl", "none", "state-feedback"]


def test_physical_params_are_the_models_parameters_in_order_and_value():
    info = model()
    assert tuple(f.name for f in fields(PhysicalParams)) == info.parameter_names
    # tau_max: none (no actuator limit), inf in the params vector
    assert PhysicalParams().vector().tolist() == [math.inf if p.default is None else p.default
                                                  for p in info.parameters]
    assert info.state == ("theta0", "theta1", "dtheta0", "dtheta1") and info.n_q == 2
    np.testing.assert_allclose(info.A, [1.0, 0.5])
    np.testing.assert_allclose(info.H, [[1.0, 0.5], [0.5, 1 / 3]])


def test_the_cli_reads_its_gain_flags_controllers_and_integrators_from_the_catalogue():
    parser = build_parser()
    simulate = next(a for a in parser._actions if hasattr(a, "choices") and a.choices).choices["simulate"]
    options = {o for a in simulate._actions for o in a.option_strings}
    for info in catalogue().controllers.values():
        for g in info.gains:
            if g.flag:
                assert f"--{g.flag.replace('_', '-')}" in options, g
        for group in info.groups:
            assert f"--{group}" in options
    helps = {a.dest: a.help for a in simulate._actions}
    assert all(c.label in helps["controller"] for c in catalogue().controllers.values() if c.builtin)
    assert all(name in helps["integrator"] for name in INTEGRATORS)
    assert FIXED_STEP == ("radau-fixed", "rk4")


def test_a_gain_that_must_be_positive_is_refused_by_the_catalogue():
    with pytest.raises(ParameterError, match="K_B must be > 0") as err:
        controller("ida-pbc", {"K_B": 0.0})
    assert err.value.parameters == ("K_B",)


def test_mapped_calls_are_per_thread():
    """A BufferedCall's arrays are its own: two threads never share one (they would overwrite
    each other's inputs between setting and triggering)."""
    import threading

    from sipctl.model.calls import mapped
    from sipctl.model.catalogue import model

    name = model().function_name("static")
    here = mapped(name, 4)
    assert mapped(name, 4) is here
    other = []
    t = threading.Thread(target=lambda: other.append(mapped(name, 4)))
    t.start()
    t.join()
    assert other[0] is not here and other[0].args[0] is not here.args[0]


def test_the_hold_controller_is_the_manifests_and_holds_its_torque():
    """The zero-order hold of a sampled law runs the controller the manifest says holds a
    constant torque (state feedback, tau = tau_ff with K = 0), whatever the state."""
    import numpy as np

    from sipctl.model.catalogue import catalogue

    info, gain = catalogue().hold()
    assert (info.name, gain) == ("state_feedback", "tau_ff")
    gains = np.zeros(len(info.gain_names))
    gains[info.gain_names.index(gain)] = 3.5
    for x in ([0.3, -1.2, 2.0, -0.5], [1.0, 1.0, 0.0, 0.0]):
        tau = float(info.function("ctrl")(x, [0.1, 0.2], sipctl.PhysicalParams().vector(), gains))
        assert tau == 3.5
