"""Code generation for a member of the family (issue 21): ``generated/<model>/``.

This slice generates each member's *model* functions, with the signatures of the default's
(derive/codegen.py) so that a runtime can later take them by role: ``sip_inertia``,
``sip_coriolis``, ``sip_gravity``, ``sip_forward_dynamics``, ``sip_hamiltonian``, ``sip_energy``,
``sip_static`` (eq. (2)'s residual), ``sip_tip``, ``sip_backbone``, ``sip_actuator`` and
``stability_boundary`` (the open-loop threshold). The state is ``x = [q, qd]`` with ``n`` angles;
``params = [m, l, D, g, beta, k, tau_max]`` as for the default. The paper's controllers are not
generated for the members yet (their construction for ``n != 2`` is issue 21's point 1, a later
slice); the manifest says so.

The paper's member stays the default: ``generated/`` itself (derive/codegen.py) is unchanged;
``generated/affine-tip/`` holds the same model functions built by this family pipeline, which
the tests compare with the default's.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import casadi as ca
import sympy as sp

from derive import family
from derive.codegen import C_NAME, SHAPE_POINTS, write_library
from derive.family_lowering import FamilyLowering
from derive.symbols import ACTUATOR, INPUTS, PARAMETERS, PARAMS, k, l, tau

ROOT = Path(__file__).resolve().parents[1]
# The sources a member's files are generated from: their digest is recorded in the manifest, and
# tests/derive/test_family.py says a member folder is stale when it no longer matches.
SOURCES = ("derive/family.py", "derive/family_lowering.py", "derive/family_codegen.py",
           "derive/family_quadrature.py", "derive/family_proofs.py", "derive/lowering.py",
           "derive/symbols.py")


def source_digest() -> str:
    """SHA-256 of :data:`SOURCES` and the SymPy and CasADi versions."""
    h = hashlib.sha256()
    for rel in SOURCES:
        h.update(rel.encode())
        h.update((ROOT / rel).read_bytes())
    h.update(f"sympy {sp.__version__} casadi {ca.__version__}".encode())
    return h.hexdigest()


def _fn(name: str, inputs: dict, outputs: dict) -> ca.Function:
    outs = [ca.cse(ca.densify(v)) for v in outputs.values()]
    return ca.Function(name, list(inputs.values()), outs, list(inputs), list(outputs))


def _applied(u: ca.SX, params: ca.SX) -> ca.SX:
    """``clip(u, -tau_max, tau_max)``, as derive/codegen.py's ``Builder.applied``."""
    T = params[PARAMS.index(next(iter(ACTUATOR)))]
    return ca.if_else(u > T, T, ca.if_else(u < -T, -T, u))


def model_functions(mb: family.Member) -> list[ca.Function]:
    """The member's model of eq. (1) and (4), lowered with its rule."""
    n = mb.order
    q, qd, p = family.configuration(n), family.velocity(n), family.momentum(n)
    x, params, tau_sx, p_sx = ca.SX.sym("x", 2 * n), ca.SX.sym("params", len(PARAMS)), ca.SX.sym("tau"), \
        ca.SX.sym("p", n)
    env = {**{q[i]: x[i] for i in range(n)}, **{qd[i]: x[n + i] for i in range(n)},
           **{p[i]: p_sx[i] for i in range(n)}, tau: tau_sx}
    env |= {sym: params[i] for i, sym in enumerate(PARAMS)}
    L = FamilyLowering(env, mb)
    q_sx, v_sx = x[:n], x[n:]

    B_int = family.inertia_matrix(mb)
    B = family.to_moments(B_int, n)
    C = family.to_moments(family.coriolis_matrix(B_int, q, qd), n)
    G = family.to_moments(family.gravity_vector(mb), n)
    adj, det = B.adjugate(), family.inertia_determinant(mb, B)
    rhs = family.forcing(mb, C * qd, G)
    B_sx, C_sx, det_sx = L(B), L(C), L(det)
    qdd = ca.substitute(L(adj * rhs) / det_sx, tau_sx, _applied(tau_sx, params))  # the actuator's torque
    xdot = ca.vertcat(v_sx, qdd)
    U = L(family.gravity_potential(mb)) + L(family.elastic_potential(n))
    energy = 0.5 * ca.dot(v_sx, ca.mtimes(B_sx, v_sx)) + U
    Hqp = 0.5 * ca.dot(p_sx, ca.mtimes(L(adj), p_sx)) / det_sx + U  # eq. (4)
    static = L(G) + L(k * family.hankel(n) * q) - L(family.input_vector(n) * tau)
    tip = L(family.tip_position(n))
    l_sx = params[PARAMS.index(l)]
    shape = ca.horzcat(*[l_sx * L.backbone_point(j / (SHAPE_POINTS - 1)) for j in range(SHAPE_POINTS)])
    threshold = float(family.open_loop_threshold(mb.name))
    return [
        _fn("sip_inertia", {"q": q_sx, "params": params}, {"B": B_sx}),
        _fn("sip_coriolis", {"x": x, "params": params}, {"C": C_sx, "Cqd": ca.mtimes(C_sx, v_sx)}),
        _fn("sip_gravity", {"q": q_sx, "params": params}, {"G": L(G)}),
        _fn("sip_forward_dynamics", {"x": x, "tau": tau_sx, "params": params},
            {"qdd": qdd, "xdot": xdot, "dxdot_dx": ca.densify(ca.jacobian(xdot, x))}),
        _fn("sip_hamiltonian", {"q": q_sx, "p": p_sx, "params": params},
            {"H": Hqp, "dH_dq": ca.gradient(Hqp, q_sx), "dH_dp": ca.gradient(Hqp, p_sx)}),
        _fn("sip_energy", {"x": x, "params": params}, {"H": energy}),
        _fn("sip_static", {"q": q_sx, "tau": tau_sx, "params": params},
            {"residual": static, "jacobian": ca.densify(ca.jacobian(static, q_sx))}),
        _fn("sip_tip", {"q": q_sx, "params": params},
            {"tip": tip, "jacobian": ca.densify(ca.jacobian(tip, q_sx))}),
        _fn("sip_backbone", {"q": q_sx, "params": params}, {"xy": shape}),
        _fn("sip_actuator", {"tau": tau_sx, "params": params}, {"tau_applied": _applied(tau_sx, params)}),
        _fn("stability_boundary", {"params": params}, {"open_loop_threshold": ca.SX(threshold)}),
    ]


def model_entry(mb: family.Member, functions: dict) -> dict:
    """The catalogue entry ``models.<name>`` (the default's fields, derive/codegen.py)."""
    n = mb.order
    return {
        "description": mb.description,
        "order": n, "mass": mb.mass,
        "configuration": [str(v) for v in family.configuration(n)],
        "state": [str(v) for v in family.state(n)],
        "inputs": [{"name": str(sym), "unit": unit, "description": text}
                   for sym, (unit, text) in INPUTS.items()],
        "parameters": [{"name": str(sym), "unit": unit, "description": text, "default": value, "note": note}
                       for sym, (unit, text, value, note) in (PARAMETERS | ACTUATOR).items()],
        "A": [float(v) for v in family.input_vector(n)],
        "H": [[float(v) for v in family.hankel(n).row(i)] for i in range(n)],
        "functions": {name.removeprefix("sip_"): name for name in functions},
    }


def generate(mb: family.Member, out_dir: Path | str, claims: dict[str, str], quadrature: dict,
             log=print) -> dict:
    """Write ``<out_dir>/`` for the member: C library, serialised functions, manifest."""
    out_dir = Path(out_dir)
    fns = model_functions(mb)
    digest, functions = write_library(fns, out_dir)
    thr = family.open_loop_threshold(mb.name)
    manifest = {
        "generator": f"python -m derive --model {mb.name} (derive/family_codegen.py)",
        "derivation": "derive/family.py (kinematics, B, C, G, U of the member), derive/family_proofs.py",
        "versions": {"sympy": sp.__version__, "casadi": ca.__version__},
        "c_library": f"{C_NAME}.c", "serialized": f"{C_NAME}.casadi",
        "order": [f.name() for f in fns],
        "quadrature": quadrature,
        "model": mb.name,
        "models": {mb.name: model_entry(mb, functions)},
        "controllers": {},
        "controller_order": [],
        "controllers_note": ("not generated for this member yet: the paper's IDA-PBC, PD and FL for "
                             "a member of the family are issue 21's point 1, a later slice"
                             + (" (the default's, in generated/, are the paper's own)"
                                if mb.name == family.DEFAULT else "")),
        "shape_points": SHAPE_POINTS,
        "stability": {"open_loop_threshold": sp.sstr(thr), "open_loop_threshold_value": float(thr),
                      "open_loop_condition": "k/(l*g*m) > open_loop_threshold (the analogue of eq. (3))",
                      "closed_loop": "not yet derived for this member (the controllers are a later slice)"},
        "claims": claims,
        "functions": functions,
        "source_hash": source_digest(),
    }
    manifest["content_hash"] = digest.hexdigest()
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    log(f"generated {len(fns)} functions into {out_dir} (hash {digest.hexdigest()[:12]})")
    return manifest


SEARCH_STARTS = {1: 241, 2: 25, 3: 9}  # starts per axis of the equilibrium search, by order n


def equilibria(mb: family.Member, fns: list[ca.Function], k_value: float = 1.0) -> list[dict]:
    """Equilibria at ``tau = 0`` with the paper's ``m, l, D, g`` and ``k = k_value``: damped Newton
    on ``sip_static`` from a grid of starts (:data:`SEARCH_STARTS` per axis) over the member's box;
    kept when the residual is below 1e-10, rounded to 1e-6 to merge repeats, sorted; ``stable`` when the
    static Jacobian (the potential's Hessian) is positive definite."""
    import itertools

    import numpy as np

    static = next(f for f in fns if f.name() == "sip_static")
    params = np.array([1.0, 1.0, 0.1, 9.81, 0.1, k_value, np.inf])
    found: dict[tuple, bool] = {}
    axes = [np.linspace(-b, b, SEARCH_STARTS[mb.order]) for b in mb.box]
    for start in itertools.product(*axes):
        qv = np.array(start, dtype=float)
        for _ in range(60):
            res, jac = (np.array(v) for v in static(qv, 0.0, params))
            res = res.ravel()
            if np.max(np.abs(res)) < 1e-12:
                break
            try:
                step = np.linalg.solve(jac, res)
            except np.linalg.LinAlgError:
                break
            t = 1.0
            worst = np.max(np.abs(res))
            while t > 1e-4 and np.max(np.abs(np.array(static(qv - t * step, 0.0, params)[0]))) >= worst:
                t /= 2
            qv = qv - t * step
        res, jac = (np.array(v) for v in static(qv, 0.0, params))
        inside = all(abs(v) <= b for v, b in zip(qv, mb.box, strict=True))
        if np.max(np.abs(res)) < 1e-10 and inside:
            key = tuple(float(v) for v in np.round(qv, 6) + 0.0)
            found[key] = bool(np.min(np.linalg.eigvalsh((jac + jac.T) / 2)) > 0)
    return [{"q": list(key), "stable": st} for key, st in sorted(found.items())]
