"""The quadrature order of the generated code is backed by a convergence study."""

from derive import quadrature_study
from derive.lowering import QUADRATURE_NODES


def test_chosen_order_reaches_round_off_and_fewer_nodes_do_not():
    errors = dict(quadrature_study.table())
    assert QUADRATURE_NODES in errors
    assert errors[QUADRATURE_NODES] < 1e-14
    assert errors[16] > 1e-9  # the study is not vacuous: too few nodes are visibly wrong
    converging = [errors[n] for n in (8, 12, 16, 20)]
    assert converging == sorted(converging, reverse=True)  # exponential convergence
