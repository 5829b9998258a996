"""Code generation: CasADi emits the model, the controllers and the integrators.

``generate(out_dir)`` lowers the derived SymPy expressions (:mod:`derive.lowering`), builds
CasADi functions and writes into ``out_dir``:

- ``sipctl_generated.c`` / ``.h``: every function, one C library (compiled by the runtime);
- ``sipctl_generated.casadi``: CasADi's text serialisation of every function, one stream in
  which shared kernels are stored once (the path that needs no C compiler);
- ``manifest.json``: the functions, their inputs and outputs, the versions, the quadrature
  order, the integrator settings and a content hash.

Every function takes the parameters ``params = [m, l, D, g, beta, k, tau_max]`` (the physical
ones and the actuator's limit: :data:`derive.symbols.PARAMS`) and the gains as inputs, so one
library serves every configuration. The plant applies ``clip(tau, -tau_max, tau_max)``
(:meth:`Builder.applied`) wherever a torque drives it: the forward dynamics and every closed
loop; the control laws ``ctrl_<c>`` give the commanded torque.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import casadi as ca
import sympy as sp

from derive import idapbc, kinematics, lagrangian, stability
from derive.controllers import ControllerSpec, catalogue_entry, controller_specs
from derive.hamiltonian import hamiltonian
from derive.lowering import (
    ERROR_OUTSIDE,
    INNER_BOX,
    INNER_NODES,
    QUADRATURE_NODES,
    VERIFIED_BOX,
    VERIFIED_MAX_ERROR,
    Lowering,
)
from derive.symbols import ACTUATOR, INPUTS, PARAMETERS, PARAMS, STATE, A, H, k, p, q, q_d, qd, tau
from sipctl.simulation import radau

C_NAME = "sipctl_generated"
SHAPE_POINTS = 21  # backbone points for drawing, s = 0, 0.05, ..., 1


class Builder:
    """Holds the SX symbols shared by every generated function."""

    def __init__(self) -> None:
        self.x = ca.SX.sym("x", 4)  # [theta0, theta1, dtheta0, dtheta1]
        self.q_d = ca.SX.sym("q_d", 2)
        self.params = ca.SX.sym("params", len(PARAMS))
        self.tau = ca.SX.sym("tau")
        self.p = ca.SX.sym("p", 2)
        env = {q[0]: self.x[0], q[1]: self.x[1], qd[0]: self.x[2], qd[1]: self.x[3],
               q_d[0]: self.q_d[0], q_d[1]: self.q_d[1], tau: self.tau,
               p[0]: self.p[0], p[1]: self.p[1]}
        env |= {sym: self.params[i] for i, sym in enumerate(PARAMS)}
        self.env = env
        self.lower = Lowering(env)

    def applied(self, u: ca.SX) -> ca.SX:
        """The torque the actuator applies for the commanded ``u``: ``clip(u, -tau_max,
        tau_max)`` with the plant's ``tau_max`` (``params``), written so that ``tau_max = inf``
        (no limit) gives ``u``'s value exactly (``-0.0`` reads ``+0.0``) and a NaN command stays
        NaN (a diverged law is seen)."""
        T = self.params[PARAMS.index(next(iter(ACTUATOR)))]
        return ca.if_else(u > T, T, ca.if_else(u < -T, -T, u))

    def with_gains(self, spec: ControllerSpec, nodes: int = QUADRATURE_NODES) -> tuple[ca.SX, Lowering]:
        gains = ca.SX.sym("gains", len(spec.gains))
        env = self.env | {sym: gains[i] for i, sym in enumerate(spec.gain_symbols)}
        return gains, Lowering(env, nodes)


def _fn(name: str, inputs: dict, outputs: dict) -> ca.Function:
    outs = [ca.cse(ca.densify(v)) for v in outputs.values()]
    return ca.Function(name, list(inputs.values()), outs, list(inputs), list(outputs))


def model_functions(b: Builder) -> list[ca.Function]:
    """The SIP model of eq. (1) and (4). The functions a run calls often (forward dynamics,
    eq. (2)'s residual for the equilibria) switch to the inner quadrature rule inside its box
    (:func:`_switched`); the others use ``QUADRATURE_NODES`` throughout."""
    L = b.lower
    q_sx, x_q = b.x[:2], {"x": b.x, "params": b.params}
    B = L(lagrangian.inertia_matrix())
    Cm = L(lagrangian.coriolis_matrix(lagrangian.inertia_matrix()))
    G = L(lagrangian.gravity_vector())
    num, det = lagrangian.forward_dynamics()
    dynamics, statics = [], []
    for rule in (Lowering(b.env, INNER_NODES), L):
        qdd = ca.substitute(rule(num) / rule(det), b.tau, b.applied(b.tau))  # the actuator's torque
        xdot = ca.vertcat(b.x[2:], qdd)
        dynamics.append({"qdd": qdd, "xdot": xdot, "dxdot_dx": ca.densify(ca.jacobian(xdot, b.x))})
        static = rule(lagrangian.gravity_vector()) + rule(k * H * q) - rule(A * tau)
        statics.append({"residual": static, "jacobian": ca.densify(ca.jacobian(static, q_sx))})
    kin = L(kinematics.tip_position())
    Hqp = L(hamiltonian(lagrangian.inertia_matrix(), kinematics.tip_height()))
    energy = 0.5 * ca.dot(b.x[2:], ca.mtimes(B, b.x[2:])) + L(
        lagrangian.elastic_potential() + lagrangian.gravity_potential())
    shape = ca.horzcat(*[L(kinematics.backbone_point(sp.Rational(j, SHAPE_POINTS - 1)))
                         for j in range(SHAPE_POINTS)])
    return [
        _fn("sip_inertia", {"q": q_sx, "params": b.params}, {"B": B}),
        _fn("sip_coriolis", x_q, {"C": Cm, "Cqd": ca.mtimes(Cm, b.x[2:])}),
        _fn("sip_gravity", {"q": q_sx, "params": b.params}, {"G": G}),
        _switched("sip_forward_dynamics", {"x": b.x, "tau": b.tau, "params": b.params}, dynamics),
        _fn("sip_hamiltonian", {"q": q_sx, "p": b.p, "params": b.params},
            {"H": Hqp, "dH_dq": ca.gradient(Hqp, q_sx), "dH_dp": ca.gradient(Hqp, b.p)}),
        _fn("sip_energy", x_q, {"H": energy}),
        _switched("sip_static", {"q": q_sx, "tau": b.tau, "params": b.params}, statics),
        _fn("sip_tip", {"q": q_sx, "params": b.params},
            {"tip": kin, "jacobian": ca.densify(ca.jacobian(kin, q_sx))}),
        _fn("sip_backbone", {"q": q_sx, "params": b.params}, {"xy": shape}),
        _fn("sip_actuator", {"tau": b.tau, "params": b.params}, {"tau_applied": b.applied(b.tau)}),
    ]


def controller_functions(b: Builder, spec: ControllerSpec) -> list[ca.Function]:
    """Per controller ``c``: the law ``ctrl_<c>``; ``closed_loop_<c>`` (with its Jacobian);
    the steps ``radau_<c>``, ``radau_adaptive_<c>`` (with error estimate and stages),
    ``rk4_<c>``; the whole-trajectory driver ``integrate_radau_<c>`` (hundreds of
    error-controlled attempts per C call, with dense output) and ``integrate_batch_<c>`` (64
    of them, 2 threads); and ``ida_pbc_energy``. The steps and drivers take the plant's
    ``params`` and the controller's ``model`` parameters apart."""
    gains, L = b.with_gains(spec)
    ins = {"x": b.x, "q_d": b.q_d, "params": b.params, "gains": gains}
    num, det = lagrangian.forward_dynamics(tau)
    name = spec.name
    laws, loops = [], []
    for rule in (Lowering(L.env, INNER_NODES), L):  # the law and the closed loop, per rule
        u = rule(spec.law)  # commanded
        xdot = ca.vertcat(b.x[2:], ca.substitute(rule(num) / rule(det), b.tau, b.applied(u)))
        laws.append({"tau": u})
        loops.append({"xdot": xdot, "tau": b.applied(u), "dxdot_dx": ca.densify(ca.jacobian(xdot, b.x))})
    out = [_switched(f"ctrl_{name}", ins, laws), _switched(f"closed_loop_{name}", ins, loops)]
    # The integrators take the controller's model parameters separately from the plant's:
    # equal for nominal runs, different for robustness studies.
    model = ca.SX.sym("model", len(PARAMS))
    f, fj = _integrated_closed_loop(b, spec, model)
    out += list(radau.build_drivers(f, name, fj).values())  # one definition, shared with sipctl
    if name == "ida_pbc":
        B = L(lagrangian.inertia_matrix())
        V_d = L(idapbc.desired_potential(kinematics.tip_height()))
        H_d = 0.5 * ca.dot(b.x[2:], ca.mtimes(B, b.x[2:])) / gains[0] + V_d  # p = B qd, eq. (7)
        out.append(_fn("ida_pbc_energy", ins, {"H_d": H_d, "V_d": V_d}))
    return out


def _switched(name: str, inputs: dict, outputs: list[dict]) -> ca.Function:
    """``name`` with ``outputs[0]`` (built with ``INNER_NODES``) where the angles (the first two
    entries of the first input) are inside ``INNER_BOX``, ``outputs[1]`` (``QUADRATURE_NODES``)
    elsewhere: one Switch over two SX functions, only one of which runs (see
    :func:`_integrated_closed_loop`)."""
    rules = [_fn(f"{name}_{n}_nodes", inputs, o) for n, o in zip((INNER_NODES, QUADRATURE_NODES), outputs,
                                                                  strict=True)]
    return radau.switched(name, rules, INNER_BOX)


def _integrated_closed_loop(b: Builder, spec: ControllerSpec,
                            model: ca.SX) -> tuple[ca.Function, ca.Function]:
    """``xdot_<c>(x, q_d, params, gains, model)``, the closed loop the integrators step, and its
    Jacobian function ``(x, ...) -> (xdot, d qdd / dx)``: inside ``|theta0| <= INNER_BOX[0]``,
    ``|theta1| <= INNER_BOX[1]`` with ``INNER_NODES`` quadrature nodes, elsewhere with
    ``QUADRATURE_NODES`` (a Switch: only one of the two runs; each rule an SX function with its
    own CSE and AD). Both rules are at round-off on their boxes (derive/quadrature_study.py), so
    the switch changes nothing but the cost, which the inner rule halves where runs spend their
    time."""
    num, det = lagrangian.forward_dynamics(tau)
    names = ["x", "q_d", "params", "gains", "model"]
    rules, jacobians = [], []
    for nodes in (INNER_NODES, QUADRATURE_NODES):
        gains, L = b.with_gains(spec, nodes)
        u_model = ca.substitute(L(spec.law), b.params, model)  # the controller sees its model
        xdot = ca.vertcat(b.x[2:], ca.substitute(L(num) / L(det), b.tau, b.applied(u_model)))
        ins = [b.x, b.q_d, b.params, gains, model]
        rules.append(ca.Function(f"xdot_{spec.name}_{nodes}_nodes", ins, [ca.cse(xdot)], names, ["xdot"]))
        jac = ca.densify(ca.jacobian(xdot[2:], b.x))
        jacobians.append(ca.Function(f"closed_loop_jacobian_{spec.name}_{nodes}_nodes", ins,
                                     [ca.cse(xdot), ca.cse(jac)], names, ["f", "jac"]))
    return (radau.switched(f"xdot_{spec.name}", rules, INNER_BOX),
            radau.switched(f"closed_loop_jacobian_{spec.name}", jacobians, INNER_BOX))


def stability_functions(b: Builder) -> list[ca.Function]:
    """Eq. (3) and the exact closed-loop gain boundary (derive/stability.py)."""
    gains, L = b.with_gains(controller_specs()[0])
    gb = stability.gain_boundary()
    return [_fn("stability_boundary", {"params": b.params, "gains": gains}, {
        "open_loop_threshold": L(stability.open_loop_threshold()),
        "kp_min": L(gb.kp_min), "k_min": L(gb.k_min)})]


def certificate_functions(b: Builder) -> list[ca.Function]:
    """``ida_pbc_certificate(q_d, params, gains)``: what the runtime needs to verify that a
    sublevel set ``{H_d < c}`` of eq. (7) is invariant (issue 23, :mod:`sipctl.simulation.certificate`):
    ``d2V_d_bound``, bounds on ``|d^2 V_d / dq_i^2|`` valid for every ``q``
    (:func:`derive.idapbc.potential_curvature_terms`), and ``applies``, 1 where Proposition 2's
    ``dH_d/dt <= 0`` and ``H_d >= V_d`` hold for these gains and parameters
    (:func:`derive.idapbc.dissipation_conditions`), else 0. Generated after every other function,
    so that theirs stay as they were."""
    spec = controller_specs()[0]
    gains, L = b.with_gains(spec)
    bound = ca.vertcat(*[ca.fabs(L(poly)) + ca.fabs(L(gravity)) for poly, gravity in
                         idapbc.potential_curvature_terms()])
    applies = ca.SX(1)
    for sym, strict in idapbc.dissipation_conditions():
        v = L(sym)
        applies = applies * ca.if_else(v > 0 if strict else v >= 0, 1, 0)
    return [_fn("ida_pbc_certificate", {"q_d": b.q_d, "params": b.params, "gains": gains},
                {"d2V_d_bound": bound, "applies": applies})]


def all_functions() -> list[ca.Function]:
    b = Builder()
    fns = model_functions(b) + stability_functions(b)
    for spec in controller_specs():
        fns += controller_functions(b, spec)
    return fns + certificate_functions(b)


MODEL_NAME = "affine-tip"  # the paper's: affine curvature, the mass at the tip


def model_entry(functions: dict) -> dict:
    """What the manifest's catalogue says of the model (``models.<name>``): its configuration,
    state and input names, its parameters in the order of every ``params`` input (unit, meaning,
    the paper's value), ``A`` and ``H`` of
    eqs. (1), (5), and its generated functions by role (``inertia`` -> ``sip_inertia``)."""
    return {
        "description": "the soft inverted pendulum with affine curvature kappa(s) = theta0 + theta1 s, "
                       "its mass m at the tip over the diameter D (the paper's, docs/model.md)",
        "configuration": [str(v) for v in q], "state": [str(v) for v in STATE],
        "inputs": [{"name": str(sym), "unit": unit, "description": text}
                   for sym, (unit, text) in INPUTS.items()],
        "parameters": [{"name": str(sym), "unit": unit, "description": text, "default": value, "note": note}
                       for sym, (unit, text, value, note) in (PARAMETERS | ACTUATOR).items()],
        "A": [float(v) for v in A], "H": [[float(v) for v in H.row(i)] for i in range(H.rows)],
        "functions": {name.removeprefix("sip_"): name for name in functions
                      if name.startswith("sip_") or name == "stability_boundary"},
    }


def _controller_roles(name: str, functions: dict) -> dict[str, str]:
    """Controller ``name``'s generated functions by role (:data:`sipctl.simulation.radau.ROLES`;
    ``ctrl`` -> ``ctrl_<name>``), and ``energy`` and ``certificate`` where there are
    (``ida_pbc_energy``, ``ida_pbc_certificate``)."""
    roles = radau.function_names(name)
    missing = sorted(f for f in roles.values() if f not in functions)
    if missing:
        raise RuntimeError(f"controller {name}: no generated {', '.join(missing)}")
    extra = {role: f"{name}_{role}" for role in ("energy", "certificate") if f"{name}_{role}" in functions}
    return roles | extra


def _signature(f: ca.Function) -> dict:
    return {
        "inputs": [[f.name_in(i), f.size1_in(i), f.size2_in(i)] for i in range(f.n_in())],
        "outputs": [[f.name_out(i), f.size1_out(i), f.size2_out(i)] for i in range(f.n_out())],
    }


def write_library(fns: list[ca.Function], out_dir: Path):
    """Write ``fns`` into ``out_dir`` as the C library with its header and CasADi's text
    serialisation, one stream (shared kernels are stored once); returns the SHA-256 of the three
    (to be completed with the manifest's own text) and each function's signature."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cg = ca.CodeGenerator(f"{C_NAME}.c", {"with_header": True, "indent": 1})
    for f in fns:
        cg.add(f)
    cg.generate(str(out_dir) + "/")
    digest = hashlib.sha256()
    digest.update((out_dir / f"{C_NAME}.c").read_bytes())
    digest.update((out_dir / f"{C_NAME}.h").read_bytes())
    serializer = ca.StringSerializer()
    serializer.pack(fns)
    text = serializer.encode()
    (out_dir / f"{C_NAME}.casadi").write_text(text)
    digest.update(text.encode())
    return digest, {f.name(): _signature(f) for f in fns}


def generate(out_dir: Path | str, log=print) -> dict:
    """Write the C library, the serialised functions and the manifest into ``out_dir``."""
    out_dir = Path(out_dir)
    fns = all_functions()
    digest, functions = write_library(fns, out_dir)
    specs = controller_specs()
    manifest = {
        "generator": "python -m derive (derive/codegen.py)",
        "derivation": "derive/ (kinematics, lagrangian, hamiltonian, idapbc, baselines)",
        "versions": {"sympy": sp.__version__, "casadi": ca.__version__},
        "c_library": f"{C_NAME}.c",
        "serialized": f"{C_NAME}.casadi",
        "order": [f.name() for f in fns],
        "quadrature": {
            "rule": "Gauss-Legendre", "nodes": QUADRATURE_NODES,
            "integrators_inner_rule": {"nodes": INNER_NODES, "theta0": INNER_BOX[0], "theta1": INNER_BOX[1]},
            "verified_domain": {"theta0": VERIFIED_BOX[0], "theta1": VERIFIED_BOX[1],
                                "max_abs_error": VERIFIED_MAX_ERROR, "error_outside": ERROR_OUTSIDE}},
        "model": MODEL_NAME,
        "models": {MODEL_NAME: model_entry(functions)},
        "controllers": {s.name: {**catalogue_entry(s), "functions": _controller_roles(s.name, functions)}
                        for s in specs},
        "controller_order": [s.name for s in specs],  # the JSON is written with sorted keys
        "integrators": {"radau": {"method": "Radau IIA, 3 stages, order 5",
                                  "newton_iterations": radau.NEWTON_ITERATIONS,
                                  "step_control": "RADAU5 embedded error estimate",
                                  "dense_output": "collocation polynomial of the stages",
                                  "c": list(radau.RADAU_C)},
                        "integrate_radau": {
                            "method": "Radau IIA (RADAU5's strategy): simplified Newton in the eigenbasis "
                                      "of A^-1, at most " + str(radau.NEWTON_MAX_ITERATIONS)
                                      + " iterations with early exit, predictor from the last "
                                      "collocation polynomial, Jacobian kept while theta <= "
                                      + f"{radau.THET:g}, Gustafsson step control",
                            "state": [f"{k}[{sl.stop - sl.start}]" for k, sl in radau.STATE_LAYOUT.items()],
                            "record": list(radau.RECORD)},
                        "rk4": {"method": "classical explicit RK4"}},
        "integrate_attempts": radau.ATTEMPTS,
        "batch": {"size": radau.BATCH_SIZE, "threads": radau.BATCH_THREADS},
        "shape_points": SHAPE_POINTS,
        "stability": {"open_loop_threshold": sp.sstr(stability.open_loop_threshold()),
                      "open_loop_condition": "k/(l*g*m) > open_loop_threshold, eq. (3)",
                      "closed_loop": stability.gain_boundary().text()},
        "functions": functions,
    }
    manifest["content_hash"] = digest.hexdigest()
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    log(f"generated {len(fns)} functions into {out_dir} (hash {digest.hexdigest()[:12]})")
    return manifest
