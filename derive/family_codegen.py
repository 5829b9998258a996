"""Code generation for a member of the family (issue 21): ``generated/<model>/``.

Each member's *model* functions, with the signatures of the default's (derive/codegen.py) so
that the runtime takes them by role: ``sip_inertia``, ``sip_coriolis``, ``sip_gravity``,
``sip_forward_dynamics`` (here with a fourth output ``dxdot_dtau``), ``sip_hamiltonian``,
``sip_energy``, ``sip_static`` (eq. (2)'s residual), ``sip_tip``, ``sip_backbone``,
``sip_actuator`` and ``stability_boundary`` (the open-loop threshold); then its controllers
(derive/family_controllers.py: IDA-PBC, PD, collocated FL, none), each as ``ctrl_<c>`` (the law
and its gradient) and ``closed_loop_<c>`` (a function that calls the forward dynamics and the
law, so the large model is written once), and ``ida_pbc_energy`` (``H_d``). The state is
``x = [q, qd]`` with ``n`` angles; ``params = [m, l, D, g, beta, k, tau_max]`` as for the
default. No state feedback and no generated Radau IIA driver for a member: SciPy's integrators
run its closed loops with the generated Jacobian.

The paper's member stays the default: ``generated/`` itself (derive/codegen.py) is unchanged;
``generated/affine-tip/`` holds the same model functions built by this family pipeline, which
the tests compare with the default's.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp

from derive import family
from derive import family_controllers as fc
from derive.codegen import C_NAME, SHAPE_POINTS, write_library
from derive.family_lowering import FamilyLowering
from derive.symbols import ACTUATOR, INPUTS, K_B, K_P, K_V, PARAMETERS, PARAMS, beta, g, k, l, m, tau

ROOT = Path(__file__).resolve().parents[1]
# The sources a member's files are generated from: their digest is recorded in the manifest, and
# tests/derive/test_family.py says a member folder is stale when it no longer matches.
SOURCES = ("derive/family.py", "derive/family_lowering.py", "derive/family_codegen.py",
           "derive/family_controllers.py", "derive/controllers.py", "derive/family_quadrature.py",
           "derive/family_proofs.py", "derive/lowering.py", "derive/symbols.py")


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


def model_functions(mb: family.Member, controllers: bool = False) -> list[ca.Function]:
    """The member's model of eq. (1) and (4), lowered with its rule; with ``controllers``, then
    each controller's law and closed loop (:func:`controller_functions`)."""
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
    dynamics = _fn("sip_forward_dynamics", {"x": x, "tau": tau_sx, "params": params},
                   {"qdd": qdd, "xdot": xdot, "dxdot_dx": ca.densify(ca.jacobian(xdot, x)),
                    "dxdot_dtau": ca.densify(ca.jacobian(xdot, tau_sx))})
    plant = _Plant(dynamics=dynamics, x=x, params=params, B=B_sx, Cqd=ca.mtimes(C_sx, v_sx), G=L(G), L=L)
    return ([
        _fn("sip_inertia", {"q": q_sx, "params": params}, {"B": B_sx}),
        _fn("sip_coriolis", {"x": x, "params": params}, {"C": C_sx, "Cqd": ca.mtimes(C_sx, v_sx)}),
        _fn("sip_gravity", {"q": q_sx, "params": params}, {"G": L(G)}),
        dynamics,
        _fn("sip_hamiltonian", {"q": q_sx, "p": p_sx, "params": params},
            {"H": Hqp, "dH_dq": ca.gradient(Hqp, q_sx), "dH_dp": ca.gradient(Hqp, p_sx)}),
        _fn("sip_energy", {"x": x, "params": params}, {"H": energy}),
        _fn("sip_static", {"q": q_sx, "tau": tau_sx, "params": params},
            {"residual": static, "jacobian": ca.densify(ca.jacobian(static, q_sx))}),
        _fn("sip_tip", {"q": q_sx, "params": params},
            {"tip": tip, "jacobian": ca.densify(ca.jacobian(tip, q_sx))}),
        _fn("sip_backbone", {"q": q_sx, "params": params}, {"xy": shape}),
        _fn("sip_actuator", {"tau": tau_sx, "params": params}, {"tau_applied": _applied(tau_sx, params)}),
        stability_function(mb, L, params),
    ] + (controller_functions(mb, plant) if controllers else []))


@dataclass(frozen=True)
class _Plant:
    """The member's lowered model, as :func:`controller_functions` closes the loop on it."""

    dynamics: ca.Function  # sip_forward_dynamics(x, tau, params): the actuator's clip inside
    x: ca.SX
    params: ca.SX
    B: ca.SX
    Cqd: ca.SX
    G: ca.SX
    L: FamilyLowering


def stability_function(mb: family.Member, L: FamilyLowering, params: ca.SX) -> ca.Function:
    """``stability_boundary(params, gains) -> (open_loop_threshold, kp_min, k_min)``, the
    default's signature: the open-loop threshold on ``k/(m g l)``, and IDA-PBC's closed-loop
    boundary at ``q_d = 0`` (:func:`derive.family_controllers.gain_boundary`): ``K_P > kp_min``
    (``kbkp_min / K_B``) with ``k > k_min`` (``kappa_u m g l``; 0 for ``n = 1``)."""
    gains = ca.SX.sym("gains", 3)
    gb = fc.gain_boundary(mb.name)
    env = {K_B: gains[0], K_P: gains[1], K_V: gains[2]}
    L.env |= env
    kbkp = L(gb.kbkp_min)
    k_min = ca.SX(0) if gb.kappa_u is None else float(gb.kappa_u) * L(m * g * l)
    return _fn("stability_boundary", {"params": params, "gains": gains},
               {"open_loop_threshold": ca.SX(float(family.open_loop_threshold(mb.name))),
                "kp_min": kbkp / gains[0], "k_min": k_min})


def closed_loop(name: str, ctrl: ca.Function, dynamics: ca.Function, n: int, n_gains: int) -> ca.Function:
    """``closed_loop_<name>(x, q_d, params, gains) -> (xdot, tau, dxdot_dx)``: the member's
    ``sip_forward_dynamics`` driven by ``ctrl_<name>``, a function that *calls* both (their C is
    written once), with the chain rule ``dxdot/dx = df/dx + df/dtau dtau/dx``."""
    x, q_d, params, gains = (ca.MX.sym(a, d) for a, d in (("x", 2 * n), ("q_d", n), ("params", len(PARAMS)),
                                                           ("gains", n_gains)))
    tau, dtau_dx = ctrl(x, q_d, params, gains)
    _, xdot, df_dx, df_dtau = dynamics(x, tau, params)
    jac = df_dx + ca.mtimes(df_dtau, dtau_dx)
    return ca.Function(f"closed_loop_{name}", [x, q_d, params, gains], [xdot, tau, jac],
                       ["x", "q_d", "params", "gains"], ["xdot", "tau", "dxdot_dx"])


def _small_solve(M: ca.SX, b: ca.SX) -> ca.SX:
    """``M^-1 b`` for the ``(n-1) x (n-1)`` ``B~_uu`` of the collocated FL (n <= 3): Cramer's rule,
    no pivoting (``B~_uu`` is positive definite)."""
    if M.shape[0] == 1:
        return b / M[0, 0]
    if M.shape[0] == 2:
        det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
        return ca.vertcat(M[1, 1] * b[0] - M[0, 1] * b[1], M[0, 0] * b[1] - M[1, 0] * b[0]) / det
    return ca.solve(M, b)


def controller_functions(mb: family.Member, plant: _Plant) -> list[ca.Function]:
    """Per controller of derive/family_controllers.py: ``ctrl_<c>(x, q_d, params, gains) -> tau``
    and ``closed_loop_<c>(x, q_d, params, gains) -> (xdot, tau, dxdot_dx)`` (the default's
    signatures; the actuator's clip inside ``xdot``); and ``ida_pbc_energy(x, q_d, params, gains)
    -> H_d`` of eq. (7) with ``B_d = K_B B`` and the family's ``V_d``."""
    n, L = mb.order, plant.L
    dynamics = plant.dynamics
    q_d = ca.SX.sym("q_d", n)
    target = {sym: q_d[i] for i, sym in enumerate(fc.target(n))}
    x, params = plant.x, plant.params
    out = []
    for spec in fc.controller_specs(mb):
        gains = ca.SX.sym("gains", len(spec.gains))
        bound = target | {g_.symbol: gains[i] for i, g_ in enumerate(spec.gains)}
        L.env |= bound  # what was lowered with another controller's gains or q_d is not reused:
        L._memo = {e: v for e, v in L._memo.items() if not e.free_symbols & bound.keys()}
        if spec.name == "fl":
            Hi = ca.DM(np.array(family.hankel(n).inv().tolist(), dtype=float))
            Bt = ca.mtimes([Hi, plant.B, Hi])
            h = ca.mtimes(Hi, plant.Cqd + plant.G) + L(k * family.configuration(n)) \
                + L(beta * family.velocity(n))
            u = fc.fl_torque(n, Bt, h, L(fc.fl_outer_loop(n)), solve=_small_solve)
        else:
            u = L(spec.law)
        ins = {"x": x, "q_d": q_d, "params": params, "gains": gains}
        ctrl = _fn(f"ctrl_{spec.name}", ins, {"tau": u, "dtau_dx": ca.densify(ca.jacobian(u, x))})
        out += [ctrl, closed_loop(spec.name, ctrl, dynamics, n, len(spec.gains))]
        if spec.name == "ida_pbc":
            V = family.elastic_potential(n) + family.gravity_potential(mb)
            v = x[n:]
            H_d = 0.5 * ca.dot(v, ca.mtimes(plant.B, v)) / gains[0] + L(fc.desired_potential(n, V))
            out.append(_fn("ida_pbc_energy", ins, {"H_d": H_d}))
    return out


def controller_entry(spec, functions: dict) -> dict:
    """The catalogue entry ``controllers.<name>`` (derive/controllers.py's, with this member's
    functions by role); ``quadrature``: does the law evaluate backbone moments?"""
    from derive.controllers import catalogue_entry

    roles = {"ctrl": f"ctrl_{spec.name}", "closed_loop": f"closed_loop_{spec.name}"}
    if f"{spec.name}_energy" in functions:
        roles["energy"] = f"{spec.name}_energy"
    missing = sorted(f for f in roles.values() if f not in functions)
    if missing:
        raise RuntimeError(f"controller {spec.name}: no generated {', '.join(missing)}")
    return {**catalogue_entry(spec), "quadrature": bool(family.atoms_in(spec.law)), "functions": roles}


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
             log=print, fns: list[ca.Function] | None = None) -> dict:
    """Write ``<out_dir>/`` for the member: C library, serialised functions, manifest; ``fns``:
    ``model_functions(mb, controllers=True)`` if the caller has built them already."""
    out_dir = Path(out_dir)
    fns = model_functions(mb, controllers=True) if fns is None else fns
    digest, functions = write_library(fns, out_dir)
    specs = fc.controller_specs(mb)
    thr = family.open_loop_threshold(mb.name)
    gb = fc.gain_boundary(mb.name)
    singular = fc.singular_at_vertical(mb.name)
    manifest = {
        "generator": f"python -m derive --model {mb.name} (derive/family_codegen.py)",
        "derivation": "derive/family.py (kinematics, B, C, G, U of the member), derive/family_proofs.py",
        "versions": {"sympy": sp.__version__, "casadi": ca.__version__},
        "c_library": f"{C_NAME}.c", "serialized": f"{C_NAME}.casadi",
        "order": [f.name() for f in fns],
        "quadrature": quadrature,
        "model": mb.name,
        "models": {mb.name: model_entry(mb, functions)},
        "controllers": {spec.name: controller_entry(spec, functions) for spec in specs},
        "controller_order": [spec.name for spec in specs],
        "controllers_note": ("IDA-PBC (21) for n angles, PD and the collocated FL of "
                             "derive/family_controllers.py, and no control; no linear state feedback and "
                             "no generated Radau IIA driver for a member (SciPy's integrators run it)"),
        "shape_points": SHAPE_POINTS,
        "stability": {"open_loop_threshold": sp.sstr(thr), "open_loop_threshold_value": float(thr),
                      "open_loop_condition": "k/(l*g*m) > open_loop_threshold (the analogue of eq. (3))",
                      "closed_loop": fc.boundary_text(mb.name),
                      "inertia_singular_at_vertical": bool(singular),
                      "closed_loop_kbkp_min": sp.sstr(gb.kbkp_min),
                      "closed_loop_kappa_u": None if gb.kappa_u is None else sp.sstr(gb.kappa_u),
                      "closed_loop_kappa_u_value": None if gb.kappa_u is None else float(gb.kappa_u)},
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
