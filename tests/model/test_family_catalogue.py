"""The catalogue of the family of models in the runtime (issue 21 point 4): ``model(name)`` reads
``generated/<member>/manifest.json``; the equilibria and the open-loop threshold of a member.

The default stays the paper's model with its controllers; a member's functions are its own, by the
qualified name ``<member>/<function>``. Equilibria are checked against the member's own static
equation (eq. (2) with ``n`` angles); thresholds against the manifest.
"""

from __future__ import annotations

import numpy as np
import pytest

import sipctl
from sipctl.errors import ParameterError
from sipctl.model.catalogue import catalogue, model
from tests.helpers import member_manifest


def test_the_default_model_is_unchanged_and_the_members_are_listed():
    assert model() is catalogue().model and model().name == "affine-tip" and not model().member
    assert model("affine-tip") is model()  # the default, with its controllers and driver
    assert catalogue().model_names == ("affine-tip", "affine-uniform", "pcc-tip", "quadratic-tip",
                                       "quadratic-uniform")


@pytest.mark.parametrize(("name", "n"), [("pcc-tip", 1), ("quadratic-tip", 3), ("quadratic-uniform", 3)])
def test_a_member_has_its_manifest_s_dimensions_parameters_and_functions(name, n):
    info = model(name)
    assert info.member and info.n_q == n and info.n_x == 2 * n
    assert info.configuration == tuple(f"theta{i}" for i in range(n))
    assert info.parameter_names == model().parameter_names  # m l D g beta k tau_max
    assert info.functions["forward_dynamics"] == f"{name}/sip_forward_dynamics"
    assert info.stability["open_loop_threshold_value"] == member_manifest(name)["stability"][
        "open_loop_threshold_value"]


def test_a_member_s_function_is_its_own():
    """pcc-tip's forward dynamics takes one angle and its rate: not the default's."""
    fd = model("pcc-tip").function("forward_dynamics")
    assert fd.size1_in(0) == 2 and model().function("forward_dynamics").size1_in(0) == 4


def test_an_unknown_model_is_one_parameter_error_naming_the_choices():
    with pytest.raises(ParameterError, match=r"unknown model 'nope'; choose from affine-tip \(default\), "
                                             "affine-uniform, pcc-tip"):
        model("nope")


@pytest.mark.parametrize(("name", "box"), [("pcc-tip", None),
                                           ("quadratic-tip", (3 * np.pi, 6 * np.pi, 3 * np.pi))])
def test_equilibria_of_a_member_satisfy_its_static_equation(name, box):
    """Each equilibrium found solves the member's eq. (2), G(q) + k H q = A tau, by its generated
    sip_static (residual below 1e-9), and the side ones match its derivation report's (README table)."""
    info, k = model(name), 1.0
    eqs = sipctl.equilibria(model=name, box=box, k=k)
    static = info.function("static")
    p = sipctl.PhysicalParams(k=k).vector()
    for e in eqs:
        assert len(e.theta) == info.n_q
        assert np.max(np.abs(np.array(static(e.theta, 0.0, p)[0]))) < 1e-9
    assert [e.stable for e in eqs] == [True, False, True]  # k/(m g l) below the threshold
    side = {"pcc-tip": (3.1352,), "quadratic-tip": (6.8364, -10.4661, 3.5367)}[name]
    assert np.allclose(eqs[-1].theta, side, atol=1e-4)
    assert np.allclose(eqs[0].theta, -np.array(side), atol=1e-4)


@pytest.mark.parametrize("name", ["pcc-tip", "quadratic-tip", "affine-uniform", "quadratic-uniform"])
def test_stability_of_a_member_is_its_manifest_threshold(name):
    thr = member_manifest(name)["stability"]["open_loop_threshold_value"]
    for k, stable in ((1.02 * thr * 9.81, True), (0.98 * thr * 9.81, False)):
        report = sipctl.stability(model=name, k=k)
        assert report["open_loop_threshold"] == thr and report["open_loop_stable"] is stable
        assert report["model"] == name
        assert report["formula"] == member_manifest(name)["stability"]["closed_loop"]
