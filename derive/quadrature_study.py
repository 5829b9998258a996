"""Convergence study for the Gauss-Legendre orders of the backbone integrals.

The moments ``C_n, S_n = int_0^1 s^n cos/sin(theta0 s + theta1 s^2/2) ds`` (n <= 6, all the
model uses) are computed with ``N`` nodes and compared with 30-digit mpmath quadrature
(:func:`derive.kinematics.evaluate_moments`) over two boxes ``|theta0| <= b0``,
``|theta1| <= b1``: ``VERIFIED_BOX``, the domain every generated function is verified on
(``QUADRATURE_NODES``), and ``INNER_BOX``, where the integrators switch to ``INNER_NODES``
(derive/codegen.py). The points are the corners and the axes, where the integrands oscillate
most, and a few fixed interior and edge points. ``python -m derive.quadrature_study`` prints
the tables and the error just outside the verified domain.
"""

from __future__ import annotations

import itertools
from functools import cache

import numpy as np

from derive import kinematics
from derive.lowering import INNER_BOX, INNER_NODES, QUADRATURE_NODES, VERIFIED_BOX, gauss_legendre

NODES = {"inner": (8, 12, 16, 20, 24, 28, 32, 40), "verified": (48, 56, 60, 64, 68, 72, 80)}
BOXES = {"inner": INNER_BOX, "verified": VERIFIED_BOX}
ATOMS = [kinematics.moment(t, n) for t in ("cos", "sin") for n in range(7)]


def points(box: tuple[float, float], extra: int = 8) -> list[tuple[float, float]]:
    """Corners and axis ends of ``box``, then ``extra`` fixed interior and edge points."""
    b0, b1 = box
    out = [(a * b0, c * b1) for a, c in itertools.product((-1, 1), repeat=2)] + [(b0, 0.0), (0.0, b1)]
    rng = np.random.default_rng(0)
    for i in range(extra):
        a, c = rng.uniform(-1, 1, 2)
        out.append((a * b0, c * b1) if i % 2 == 0 else (b0, c * b1) if i % 4 == 1 else (a * b0, b1))
    return out


@cache
def _reference(th0: float, th1: float, dps: int = 30) -> dict:
    return kinematics.evaluate_moments(ATOMS, th0, th1, dps=dps)


def max_error(nodes: int, pts: list[tuple[float, float]], dps: int = 30) -> float:
    """Largest absolute moment error with ``nodes`` Gauss-Legendre nodes over ``pts``."""
    s, w = gauss_legendre(nodes)
    worst = 0.0
    for th0, th1 in pts:
        ref = _reference(float(th0), float(th1), dps)
        phi = th0 * s + th1 * s**2 / 2
        for atom in ATOMS:
            trig, n = kinematics.moment_index(atom)
            f = np.cos(phi) if trig == "cos" else np.sin(phi)
            worst = max(worst, abs(float(np.dot(w, s**n * f)) - float(ref[atom])))
    return worst


def table(box: str = "inner", extra: int = 8) -> list[tuple[int, float]]:
    pts = points(BOXES[box], extra)
    return [(n, max_error(n, pts)) for n in NODES[box]]


if __name__ == "__main__":
    for key, chosen in (("inner", INNER_NODES), ("verified", QUADRATURE_NODES)):
        b0, b1 = BOXES[key]
        print(f"\n{key} box |theta0| <= {b0:.4g}, |theta1| <= {b1:.4g} (chosen: {chosen} nodes)")
        print("| nodes | max abs moment error |\n|---|---|")
        for n, e in table(key):
            print(f"| {n} | {e:.1e} |")
    b0, b1 = VERIFIED_BOX
    for f in (1.1, 1.25, 1.5):
        print(f"{QUADRATURE_NODES} nodes at {f} x the verified box corner ({f * b0:.4g}, {f * b1:.4g}): "
              f"{max_error(QUADRATURE_NODES, [(f * b0, f * b1)]):.1e}")
