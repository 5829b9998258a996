"""The quadrature of the family, verified as the default's is (derive/quadrature_study.py).

Reference: :func:`reference_atoms`, 30-digit mpmath arithmetic with the composite 24-node
Gauss-Legendre rule of :func:`derive.kinematics.evaluate_moments`, generalised to order ``n``:
``[0, 1]`` is cut into at least 8 pieces, and so many that ``phi`` turns by at most 4 rad over
one (``|phi'| <= sum_i |theta_i|``). A double moment ``int_0^1 s^e X_i(s) Y_j(s) ds`` takes the
same outer rule, and each inner integral ``X_i(sigma) = int_0^sigma`` is the sum of the whole
pieces below ``sigma`` and the 24-node rule on the rest of its piece (shorter than a piece, so
at least as accurate). ``tests/derive/test_family.py`` checks the reference against mpmath's
adaptive ``quad`` (nested for the double moments).

Study: the error of each member's rule (its ``nodes``, and ``outer_nodes`` for the uniform mass)
against the reference at the corners and axis ends of its box and fixed interior points, over
every atom the member's functions use. ``python -m derive.family_quadrature`` prints it.
"""

from __future__ import annotations

import itertools
from functools import cache

import mpmath
import numpy as np

from derive import family
from derive.kinematics import _gauss_legendre_nodes
from derive.lowering import gauss_legendre


def atoms(mb: family.Member) -> list[tuple]:
    """Every atom a member's functions use: moments up to ``2n + 1``; for the uniform mass the
    double moments ``e = 0`` of all pairs of inner integrals up to ``2n``."""
    out = [(t, j) for t in ("cos", "sin") for j in range(2 * mb.order + 2)]
    if mb.mass == "uniform":
        inner = [(t, i) for t in ("cos", "sin") for i in range(1, 2 * mb.order + 1)]
        out += [("W", 0, x, y) for x, y in itertools.combinations_with_replacement(inner, 2)]
    return out


def _pieces(thetas) -> int:
    return max(8, int(mpmath.ceil(sum(abs(mpmath.mpf(t)) for t in thetas) / 4)))


def _phase(thetas, at):
    return sum(t * at ** (i + 1) / (i + 1) for i, t in enumerate(thetas))


def reference_atoms(wanted: list[tuple], thetas: tuple[float, ...], dps: int = 30) -> dict:
    """High-precision values of ``wanted`` atoms at ``q = thetas`` (``dps`` digits)."""
    with mpmath.workdps(dps + 10):
        th = [mpmath.mpf(t) for t in thetas]
        P = _pieces(th)
        half = mpmath.mpf(1) / (2 * P)
        rule = _gauss_legendre_nodes(mpmath.mp.prec)
        top = max([a[1] for a in wanted if a[0] != "W"] + [x[1] for a in wanted if a[0] == "W"
                                                           for x in a[2:]] + [0])

        def trig_sums(lo, hi):  # [cos, sin] moment sums 0..top over [lo, hi]
            mid, h = (lo + hi) / 2, (hi - lo) / 2
            c_s = [[mpmath.mpf(0)] * (top + 1) for _ in range(2)]
            for x, w in rule:
                at = mid + h * x
                ph = _phase(th, at)
                c, sn = mpmath.cos(ph) * w * h, mpmath.sin(ph) * w * h
                pw = mpmath.mpf(1)
                for j in range(top + 1):
                    c_s[0][j] += pw * c
                    c_s[1][j] += pw * sn
                    pw *= at
            return c_s

        single = [[mpmath.mpf(0)] * (top + 1) for _ in range(2)]
        pieces = [trig_sums(2 * kk * half, 2 * (kk + 1) * half) for kk in range(P)]
        for pc in pieces:
            for t in range(2):
                for j in range(top + 1):
                    single[t][j] += pc[t][j]
        out = {}
        doubles = [a for a in wanted if a[0] == "W"]
        if doubles:
            acc = {a: mpmath.mpf(0) for a in doubles}
            below = [[mpmath.mpf(0)] * (top + 1) for _ in range(2)]  # the whole pieces below
            for kk in range(P):
                lo = 2 * kk * half
                for x, w in rule:
                    sigma = lo + half * (1 + x)
                    part = trig_sums(lo, sigma)
                    X = {(tn, j): below[t][j] + part[t][j] for t, tn in enumerate(("cos", "sin"))
                         for j in range(top + 1)}
                    for a in doubles:
                        acc[a] += w * half * sigma ** a[1] * X[a[2]] * X[a[3]]
                for t in range(2):
                    for j in range(top + 1):
                        below[t][j] += pieces[kk][t][j]
            out |= acc
        for a in wanted:
            if a[0] != "W":
                out[a] = single[0 if a[0] == "cos" else 1][a[1]]
    with mpmath.workdps(dps):
        return {a: +v for a, v in out.items()}


def rule_atoms(mb: family.Member, wanted: list[tuple], thetas, nodes: int | None = None,
               outer_nodes: int | None = None) -> dict:
    """The same atoms by the member's Gauss-Legendre rule (double precision, NumPy)."""
    nodes, outer = nodes or mb.nodes, outer_nodes or mb.outer_nodes
    s, w = gauss_legendre(nodes)
    ph = _phase([float(t) for t in thetas], s)
    trig = {"cos": np.cos(ph), "sin": np.sin(ph)}
    out = {a: float(np.dot(w * s ** a[1], trig[a[0]])) for a in wanted if a[0] != "W"}
    doubles = [a for a in wanted if a[0] == "W"]
    if doubles:
        sig, om = gauss_legendre(outer)
        inner = {}
        for a in doubles:
            for t, i in a[2:]:
                if (t, i) not in inner:
                    vals = []
                    for sk in sig:
                        at, wk = sk * s, sk * w
                        phk = _phase([float(v) for v in thetas], at)
                        vals.append(np.dot(wk * at**i, np.cos(phk) if t == "cos" else np.sin(phk)))
                    inner[(t, i)] = np.array(vals)
        for a in doubles:
            out[a] = float(np.dot(om * sig ** a[1], inner[a[2]] * inner[a[3]]))
    return out


def points(box: tuple[float, ...], extra: int = 4) -> list[tuple[float, ...]]:
    """The corners of ``box`` with the sign pattern of the default's study, its axis ends, and
    ``extra`` fixed interior points."""
    n = len(box)
    out = [tuple(sg * b for sg, b in zip(signs, box, strict=True))
           for signs in itertools.product((1, -1), repeat=n) if signs[0] == 1]  # -q mirrors q
    out += [tuple(b if i == j else 0.0 for j, b in enumerate(box)) for i in range(n)]
    rng = np.random.default_rng(0)
    out += [tuple(rng.uniform(-1, 1) * b for b in box) for _ in range(extra)]
    return out


@cache
def _reference(name: str, pt: tuple, dps: int) -> dict:
    return reference_atoms(atoms(family.member(name)), pt, dps)


def max_error(mb: family.Member, pts, nodes: int | None = None, outer_nodes: int | None = None,
              dps: int = 30) -> float:
    """Largest absolute atom error of the rule over ``pts``."""
    worst = 0.0
    wanted = atoms(mb)
    for pt in pts:
        ref = _reference(mb.name, tuple(float(v) for v in pt), dps)
        got = rule_atoms(mb, wanted, pt, nodes, outer_nodes)
        worst = max(worst, max(abs(got[a] - float(ref[a])) for a in wanted))
    return worst


def study(mb: family.Member, extra: int = 4) -> dict:
    """The manifest's ``quadrature`` section: the rule, its box and the measured error."""
    err = max_error(mb, points(mb.box, extra))
    out = {"rule": "Gauss-Legendre", "nodes": mb.nodes,
           "verified_domain": {**{f"theta{i}": b for i, b in enumerate(mb.box)},
                               "max_abs_error": float(f"{err:.1e}"),
                               "points": f"corners, axis ends and {extra} interior points of the box",
                               "reference": "30-digit mpmath, composite 24-node Gauss-Legendre "
                                            "(derive/family_quadrature.py)"}}
    if mb.outer_nodes:
        out["outer_nodes"] = mb.outer_nodes
        out["nested"] = ("int_0^1 J(s)^T J(s) ds: outer_nodes in s, at each the rule of nodes on [0, s]")
    return out


if __name__ == "__main__":
    for mb in family.MEMBERS.values():
        pts = points(mb.box)
        print(f"{mb.name}: box {tuple(round(b / np.pi, 2) for b in mb.box)} pi")
        for nd in sorted({mb.nodes - 8, mb.nodes - 4, mb.nodes, mb.nodes + 8}):
            print(f"  nodes {nd}{'/' + str(nd) if mb.outer_nodes else ''}: "
                  f"{max_error(mb, pts, nd, nd if mb.outer_nodes else None):.1e}")
