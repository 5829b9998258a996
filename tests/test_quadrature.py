"""The quadrature orders of the generated code are backed by a convergence study against
high-precision (mpmath) quadrature, and the manifest records the domain they are verified on."""

from derive import quadrature_study
from derive.lowering import INNER_BOX, INNER_NODES, QUADRATURE_NODES, VERIFIED_BOX, VERIFIED_MAX_ERROR
from sipctl import generated


def test_inner_order_reaches_round_off_and_fewer_nodes_do_not():
    errors = dict(quadrature_study.table("inner", extra=0))
    assert errors[INNER_NODES] < 1e-14
    assert errors[16] > 1e-9  # the study is not vacuous: too few nodes are visibly wrong
    converging = [errors[n] for n in (8, 12, 16, 20)]
    assert converging == sorted(converging, reverse=True)  # exponential convergence


def test_verified_domain_order_reaches_round_off_where_the_integrands_oscillate_most():
    b0, b1 = VERIFIED_BOX
    pts = [(b0, b1), (b0, 0.0), (0.0, b1)]  # (-b0, -b1) is the mirror image of (b0, b1)
    assert quadrature_study.max_error(QUADRATURE_NODES, pts, dps=20) <= VERIFIED_MAX_ERROR
    assert quadrature_study.max_error(56, pts[:1], dps=20) > 1e-9  # fewer nodes are visibly wrong


def test_manifest_records_the_verified_domain():
    box = generated.manifest()["quadrature"]["verified_domain"]
    assert (box["theta0"], box["theta1"]) == VERIFIED_BOX and box["max_abs_error"] == VERIFIED_MAX_ERROR
    assert generated.verified_domain() == box
    inner = generated.manifest()["quadrature"]["integrators_inner_rule"]
    assert (inner["theta0"], inner["theta1"], inner["nodes"]) == (*INNER_BOX, INNER_NODES)
