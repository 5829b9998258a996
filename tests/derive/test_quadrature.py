"""The quadrature orders of the generated code are backed by a convergence study against
high-precision (mpmath) quadrature, and the manifest records the domain they are verified on."""

import pytest

from derive import quadrature_study
from derive.lowering import INNER_BOX, INNER_NODES, QUADRATURE_NODES, VERIFIED_BOX, VERIFIED_MAX_ERROR
from sipctl.model import generated

# the derivation's tests on one xdist worker (test_codegen, test_derive_model, test_derive_proofs,
# test_quadrature): SymPy's cache and derive's own (gain_boundary, the Gauss-Legendre rules)
# are filled once, by the regeneration of test_codegen, which comes first (the four files' user CPU:
# 61 s in four processes, 44 s in one, process start-up included; measured on a loaded machine)
pytestmark = pytest.mark.xdist_group("derive")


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


def test_gauss_legendre_rules_are_correctly_rounded_and_need_no_lapack(monkeypatch):
    """The generated constants must be the same on every machine: NumPy's ``leggauss`` solves an
    eigenvalue problem in LAPACK, whose last digits depend on the CPU (the checked-in C came out
    different on an AVX2 machine than on the AVX-512 one that generated it). The rules are
    mpmath's, each node and weight the double nearest its 40-digit value."""
    import mpmath
    import numpy as np

    from derive import lowering

    def no_lapack(*_args, **_kwargs):
        raise AssertionError("the quadrature rule must not depend on LAPACK")

    monkeypatch.setattr(np.linalg, "eigvalsh", no_lapack)
    monkeypatch.setattr(np.linalg, "eigh", no_lapack)
    lowering._leggauss.cache_clear()
    try:
        for n in (INNER_NODES, QUADRATURE_NODES):
            x, w = lowering._leggauss(n)
            assert np.all(np.diff(x) > 0) and np.array_equal(x, -x[::-1]) and np.array_equal(w, w[::-1])
            with mpmath.workdps(40):
                exact = sorted(zip(*mpmath.mp.gauss_quadrature(n, "legendre"), strict=True))
                for (xe, we), xi, wi in zip(exact, x, w, strict=True):
                    assert abs(mpmath.mpf(xi) - xe) <= mpmath.mpf(np.spacing(abs(xi))) / 2
                    assert abs(mpmath.mpf(wi) - we) <= mpmath.mpf(np.spacing(wi)) / 2
    finally:
        lowering._leggauss.cache_clear()
