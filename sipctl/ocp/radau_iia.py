"""What the problems of :mod:`sipctl.ocp` share: the 3-stage Radau IIA method (order 5,
L-stable) they collocate with, and the generated forward dynamics of eq. (1) they collocate."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

SQ6 = math.sqrt(6.0)
RADAU_C = np.array([(4 - SQ6) / 10, (4 + SQ6) / 10, 1.0])  # the nodes of Radau IIA, 3 stages
RADAU_A = np.array([[(88 - 7 * SQ6) / 360, (296 - 169 * SQ6) / 1800, (-2 + 3 * SQ6) / 225],
                    [(296 + 169 * SQ6) / 1800, (88 + 7 * SQ6) / 360, (-2 - 3 * SQ6) / 225],
                    [(16 - SQ6) / 36, (16 + SQ6) / 36, 1 / 9]])


def dynamics() -> tuple[ca.Function, tuple[float, float]]:
    """The generated forward dynamics ``(x, tau, params) -> (qdd, xdot, dxdot_dx)`` on the inner
    quadrature rule of the generated integrators, and that rule's box (``|theta0|, |theta1|``)."""
    from sipctl.laws import _quadrature_rules

    rules, box = _quadrature_rules()
    return rules[0][1], box
