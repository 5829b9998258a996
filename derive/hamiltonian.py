"""The Hamiltonian form of the SIP, eqs. (4)-(5).

``p = B(q) qd``; ``H(q, p) = 1/2 p^T B^-1 p + k/2 q^T H q + m g h`` (4), and

``[qdot; pdot] = (J - R) [grad_q H; grad_p H] + [0; A] u`` with ``J = [[0, I], [-I, 0]]``,
``R = diag(0, beta H)`` (5).

Every function takes ``B`` and ``h`` as arguments, so the same code serves the SIP's own
model and the generic ``B(q)``, ``h(q)`` (undefined functions) of the generic proofs.
"""

from __future__ import annotations

import sympy as sp

from derive import lagrangian
from derive.symbols import I2, A, H, beta, g, m, p, q, u

Z2 = sp.zeros(2, 2)


def generic_inertia_matrix() -> sp.Matrix:
    """A symmetric ``B(q)`` whose entries are undefined functions of ``q``."""
    b00, b01, b11 = (sp.Function(n, real=True)(*q) for n in ("b00", "b01", "b11"))
    return sp.Matrix([[b00, b01], [b01, b11]])


def generic_height() -> sp.Expr:
    """An undefined gravity function ``h(q)``."""
    return sp.Function("h", real=True)(*q)


def inverse(B: sp.Matrix) -> sp.Matrix:
    """``B^-1 = adj(B) / det(B)`` (2x2, no pivoting on symbolic entries)."""
    return B.adjugate() / B.det()


def hamiltonian(B: sp.Matrix, h: sp.Expr) -> sp.Expr:
    """The total energy ``H(q, p)`` of eq. (4)."""
    return (p.T * inverse(B) * p)[0] / 2 + lagrangian.elastic_potential() + m * g * h


def grad(f: sp.Expr, x: sp.Matrix) -> sp.Matrix:
    """Column gradient ``df/dx``."""
    return sp.Matrix([f]).jacobian(x).T


def interconnection_matrix() -> sp.Matrix:
    """``J(q, p) = [[0, I], [-I, 0]]`` of eq. (5)."""
    return sp.BlockMatrix([[Z2, I2], [-I2, Z2]]).as_explicit()


def damping_matrix() -> sp.Matrix:
    """``R(q, p) = [[0, 0], [0, beta H]]`` of eq. (5)."""
    return sp.BlockMatrix([[Z2, Z2], [Z2, beta * H]]).as_explicit()


def port_hamiltonian_dynamics(B: sp.Matrix, h: sp.Expr, control: sp.Expr = u) -> sp.Matrix:
    """Right-hand side ``[qdot; pdot]`` of eq. (5)."""
    Hq = hamiltonian(B, h)
    gradient = grad(Hq, q).col_join(grad(Hq, p))
    port = sp.zeros(2, 1).col_join(A) * control
    return (interconnection_matrix() - damping_matrix()) * gradient + port
