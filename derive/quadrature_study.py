"""Convergence study for the Gauss-Legendre order of the backbone integrals.

The moments ``C_n, S_n = int_0^1 s^n cos/sin(theta0 s + theta1 s^2/2) ds`` (n <= 6, all the
model uses) are computed with ``N`` nodes and compared with 30-digit mpmath quadrature at
the corners of the working range ``|theta0| <= 4 pi``, ``|theta1| <= 8 pi``, where the
integrands oscillate most. ``python -m derive.quadrature_study`` prints the table.
"""

from __future__ import annotations

import itertools
from functools import cache

import numpy as np

from derive import kinematics
from derive.lowering import gauss_legendre

NODES = (8, 12, 16, 20, 24, 28, 32, 40)
PI = np.pi
CORNERS = [(a * 4 * PI, b * 8 * PI) for a, b in itertools.product((-1, 1), repeat=2)]
CORNERS += [(0.0, 8 * PI), (4 * PI, 0.0), (2 * PI, -6 * PI)]
ATOMS = [kinematics.moment(t, n) for t in ("cos", "sin") for n in range(7)]


@cache
def _reference(th0: float, th1: float) -> dict:
    return kinematics.evaluate_moments(ATOMS, th0, th1)


def max_error(nodes: int) -> float:
    """Largest absolute moment error with ``nodes`` Gauss-Legendre nodes over ``CORNERS``."""
    s, w = gauss_legendre(nodes)
    worst = 0.0
    for th0, th1 in CORNERS:
        ref = _reference(th0, th1)
        phi = th0 * s + th1 * s**2 / 2
        for atom in ATOMS:
            trig, n = kinematics.moment_index(atom)
            f = np.cos(phi) if trig == "cos" else np.sin(phi)
            worst = max(worst, abs(float(np.dot(w, s**n * f)) - float(ref[atom])))
    return worst


def table() -> list[tuple[int, float]]:
    return [(n, max_error(n)) for n in NODES]


if __name__ == "__main__":
    print("| nodes | max abs moment error |\n|---|---|")
    for n, e in table():
        print(f"| {n} | {e:.1e} |")
