"""The generated code agrees with the derivation, across backends, and is up to date."""

from __future__ import annotations

import difflib
import os
from functools import cache

import mpmath
import numpy as np
import pytest
import sympy as sp

from derive import baselines, codegen, idapbc, kinematics, lagrangian
from derive.hamiltonian import hamiltonian
from derive.symbols import K_B, K_P, K_V, PHYSICAL, fl_kd, fl_kp, p, pd_kd, pd_kp, q, q_d, qd, tau
from sipctl.model import generated
from tests.helpers import ROOT, python

# the derivation's tests on one xdist worker (test_codegen, test_derive_model, test_derive_proofs,
# test_quadrature): SymPy's cache and derive's own (gain_boundary, the Gauss-Legendre rules)
# are filled once, by the regeneration of test_codegen, which comes first (the four files' user CPU:
# 61 s in four processes, 44 s in one, process start-up included; measured on a loaded machine)
pytestmark = pytest.mark.xdist_group("derive")

PI = np.pi
SPECIAL = [(0.0, 0.0), (1.1, 0.0), (0.0, -2.3), (2 * PI, -6 * PI), (4 * PI, 8 * PI), (-4 * PI, -8 * PI)]
V0, V1 = generated.verified_domain()["theta0"], generated.verified_domain()["theta1"]
# the verified domain's corner and edges, where the 72-node rule works hardest
FAR = [(V0, V1), (-V0, 0.9 * V1), (0.6 * V0, -V1), (V0, 0.0)]


def sample_states(n: int = 14, seed: int = 7, far: bool = True) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    qs = SPECIAL + [(rng.uniform(-4 * PI, 4 * PI), rng.uniform(-8 * PI, 8 * PI)) for _ in range(n)]
    qs += FAR if far else []
    return [np.array([a, b, *rng.uniform(-3, 3, 2)]) for a, b in qs]


@cache
def _moments(th0: float, th1: float) -> dict:
    atoms = [kinematics.moment(t, n) for t in ("cos", "sin") for n in range(7)]
    return kinematics.evaluate_moments(atoms, th0, th1, dps=20)


PARAMS = np.array([1.3, 0.9, 0.12, 9.81, 0.2, 1.7, np.inf])  # no actuator limit
Q_D = np.array([0.3, -0.2])
GAINS = {"ida_pbc": np.array([10.0, 25.0, 1.0]), "pd": np.array([3.0, 0.01]),
         "fl": np.array([1.0, 1.0])}


@cache  # once per worker: the module is in one xdist group
def references() -> dict:
    """Each generated output as a SymPy expression, evaluated by mpmath at 30 digits."""
    B = lagrangian.inertia_matrix()
    num, det = lagrangian.forward_dynamics(tau)
    G = lagrangian.gravity_vector()
    exprs = {
        ("sip_inertia", "B"): B,
        ("sip_gravity", "G"): G,
        ("sip_coriolis", "Cqd"): lagrangian.coriolis_matrix(B) * qd,
        ("sip_forward_dynamics", "qdd"): num / det,
        ("sip_tip", "tip"): kinematics.tip_position(),
        ("sip_hamiltonian", "H"): sp.Matrix([hamiltonian(B, kinematics.tip_height())]),
        ("ctrl_ida_pbc", "tau"): sp.Matrix([idapbc.energy_shaping_control()]),
        ("ctrl_pd", "tau"): sp.Matrix([baselines.pd_control(G)]),
        ("ctrl_fl", "tau"): sp.Matrix([baselines.feedback_linearization_control(
            baselines.sip_collocated_form())]),
        ("ida_pbc_energy", "V_d"): sp.Matrix([idapbc.desired_potential(kinematics.tip_height())]),
    }
    args = [*q, *qd, *PHYSICAL, *q_d, tau, *p, K_B, K_P, K_V, pd_kp, pd_kd, fl_kp, fl_kd]
    out = {}
    for key, e in exprs.items():
        e = kinematics.to_moments(e)
        atoms = kinematics.moments_in(e)
        out[key] = (sp.lambdify([*args, *atoms], e, modules="mpmath"), atoms)
    return out


def reference_value(key, x: np.ndarray, tau_value: float = 0.7, p_value=(0.4, -1.1)) -> np.ndarray:
    return _reference_value(key, tuple(float(v) for v in x), tau_value, tuple(p_value)).copy()


@cache  # both backends are checked against the same 30-digit values: computed once
def _reference_value(key, x: tuple, tau_value: float, p_value: tuple) -> np.ndarray:
    f, atoms = references()[key]
    with mpmath.workdps(30):
        mom = _moments(float(x[0]), float(x[1]))
        vals = [*x, *PARAMS[:len(PHYSICAL)], *Q_D, tau_value, *p_value, *GAINS["ida_pbc"], *GAINS["pd"],
                *GAINS["fl"]]
        res = f(*[mpmath.mpf(float(v)) for v in vals], *[mom[a] for a in atoms])
        return np.array(res.tolist() if hasattr(res, "tolist") else [[res]], dtype=float).ravel()


def call(fn, key, x: np.ndarray) -> np.ndarray:
    name = key[0]
    if name in ("sip_inertia", "sip_gravity", "sip_tip"):
        args = (x[:2], PARAMS)
    elif name == "sip_coriolis":
        args = (x, PARAMS)
    elif name == "sip_forward_dynamics":
        args = (x, 0.7, PARAMS)
    elif name == "sip_hamiltonian":
        args = (x[:2], [0.4, -1.1], PARAMS)
    else:
        ctrl = name.removeprefix("ctrl_").replace("ida_pbc_energy", "ida_pbc")
        args = (x, Q_D, PARAMS, GAINS[ctrl])
    out = fn.call(list(args))
    return np.array(out[fn.index_out(key[1])]).ravel(order="F")


KEYS = [("sip_inertia", "B"), ("sip_gravity", "G"), ("sip_coriolis", "Cqd"),
        ("sip_forward_dynamics", "qdd"), ("sip_tip", "tip"), ("sip_hamiltonian", "H"),
        ("ctrl_ida_pbc", "tau"), ("ctrl_pd", "tau"), ("ctrl_fl", "tau"), ("ida_pbc_energy", "V_d")]


HAS_CC = generated.find_compiler() is not None
BACKENDS = [pytest.param("c", marks=pytest.mark.skipif(not HAS_CC, reason="no C compiler")),
            "serialized"]


def _key_id(key) -> str:
    return f"{key[0]}.{key[1]}"


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("key", KEYS, ids=_key_id)
def test_generated_code_matches_high_precision_derivation(key, backend):
    """Over |th0| <= 4 pi, |th1| <= 8 pi, the special points and the corner and edges of the
    verified domain (|th0| <= 24 pi, |th1| <= 48 pi): within 1e-12 (1e-10 at the verified
    domain's corner and edges) x max(max entry, 0.01)."""
    fn = generated.load(key[0], backend)
    for i, x in enumerate(sample_states()):
        far = i >= len(sample_states()) - len(FAR)
        ref = reference_value(key, x)
        got = call(fn, key, x)
        scale = max(np.max(np.abs(ref)), 1e-2)  # outputs that cancel to ~1e-4 far out: absolute
        # far out the laws (FL divides by the inertia) amplify the moments' 5e-15 to ~1e-11;
        # a rule with too few nodes is off by 1e-7 or more there
        assert np.max(np.abs(got - ref)) <= (1e-10 if far else 1e-12) * scale, (key, x, got, ref)


@pytest.mark.parametrize("name", sorted(n for n in generated.manifest()["functions"]
                                        if not n.startswith(("rollout", "sip_backbone"))))
@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
def test_c_and_serialised_backends_agree(name):
    c_fn, s_fn = generated.load(name, "c"), generated.load(name, "serialized")
    rng = np.random.default_rng(3)
    # three random draws; one for a batch driver, whose columns are random draws already (and
    # which the serialised VM evaluates slowly)
    for _ in range(1 if name.startswith("integrate_batch") else 3):
        args = []
        for i in range(c_fn.n_in()):
            shape = c_fn.size_in(i)
            a = rng.uniform(-2, 2, shape)
            if c_fn.name_in(i) in ("params", "model"):
                a = np.tile(PARAMS[:, None], (1, shape[1]))
            if c_fn.name_in(i) in ("h", "t_end", "tol"):
                a = np.full(shape, 1e-3)
            if c_fn.name_in(i) in ("s", "s0"):
                a[1, :] = 1e-3  # the step size
                a[6:, :] = 0.0  # an empty integrator memory (sipctl.radau.initial_state)
            if c_fn.name_in(i) == "gains" and shape[0] >= 1:
                a[0, :] = 10.0  # K_B > 0
            args.append(a)
        for a, b in zip(c_fn.call(args), s_fn.call(args), strict=True):
            a, b = np.array(a), np.array(b)
            assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, np.max(np.abs(b)))), name


def test_batch_driver_equals_single_driver():
    single, batch = generated.function("integrate_radau_pd"), generated.function("integrate_batch_pd")
    n = generated.manifest()["batch"]["size"]
    rng = np.random.default_rng(5)
    s0 = np.vstack([np.zeros((1, n)), np.full((1, n), 1e-3), rng.uniform(-1, 1, (2, n)),
                    np.zeros((single.size1_in(0) - 4, n))])
    ones = np.ones((1, n))
    fixed = [2.0 * ones, np.tile([[1e-8], [1e-8]], (1, n)), np.zeros((2, n)),
             PARAMS[:, None] * ones, GAINS["pd"][:, None] * ones, PARAMS[:, None] * ones]
    S, records = batch(s0, *fixed)
    attempts = generated.manifest()["integrate_attempts"]
    for j in (0, n - 1):
        Sj, Rj = single(s0[:, j], *[f[:, j] for f in fixed])
        assert np.allclose(np.array(records)[:, j * attempts:(j + 1) * attempts], np.array(Rj),
                           rtol=1e-13, atol=1e-13)
        assert np.allclose(np.array(S)[:, j * attempts:(j + 1) * attempts], np.array(Sj),
                           rtol=1e-13, atol=1e-13)


def test_inertia_is_symmetric_positive_definite_and_bdot_minus_2c_is_skew():
    B_fn = generated.load("sip_inertia", "serialized")
    C_fn = generated.function("sip_coriolis")
    import casadi as ca

    qs = ca.MX.sym("q", 2)
    dB = ca.Function("dB", [qs], [ca.jacobian(B_fn(qs, PARAMS), qs)])  # AD on the serialised B
    for x in sample_states(40, far=False):
        B = np.array(B_fn(x[:2], PARAMS))
        assert np.allclose(B, B.T, rtol=0, atol=1e-14 * np.max(np.abs(B)))
        assert np.min(np.linalg.eigvalsh(B)) > 0
        J = np.array(dB(x[:2]))  # d vec(B) / dq, column-major vec
        Bdot = (J @ x[2:]).reshape(2, 2, order="F")
        N = Bdot - 2 * np.array(C_fn(x, PARAMS)[0])
        assert np.max(np.abs(N + N.T)) <= 1e-12 * max(1.0, np.max(np.abs(Bdot)))


def test_energy_is_conserved_along_the_generated_integrator():
    from sipctl.model.catalogue import controller
    from sipctl.params import PhysicalParams
    from sipctl.simulation.runner import simulate

    params = PhysicalParams(beta=0.0, k=1.0)
    tr = simulate(controller("none"), params, (0.8, -1.1), (0.0, 0.5), t_final=3.0, rtol=1e-11, atol=1e-11)
    assert tr.ok
    energy = generated.function("sip_energy").map(len(tr.t))
    E = np.array(energy(tr.x.T, np.tile(params.vector()[:, None], (1, len(tr.t))))).ravel()
    assert np.max(np.abs(E - E[0])) < 1e-8 * max(1.0, abs(E[0]))
    assert np.ptp(tr.x[:, 0]) > 0.1


def test_desired_energy_never_increases_under_ida_pbc():
    """Prop. 2: dH_d/dt <= 0 along the closed loop (Table I, test 1)."""
    from sipctl.model.catalogue import controller
    from sipctl.params import PhysicalParams
    from sipctl.simulation.runner import simulate

    params = PhysicalParams(k=1.0)
    ctrl = controller("ida-pbc", (10.0, 25.0, 1.0))
    tr = simulate(ctrl, params, (PI / 4, -PI / 4), t_final=5.0, rtol=1e-11, atol=1e-11)
    assert tr.ok
    n = len(tr.t)
    Hd_fn = generated.function("ida_pbc_energy").map(n)
    tile = lambda v: np.tile(np.asarray(v, float)[:, None], (1, n))  # noqa: E731
    Hd = np.array(Hd_fn(tr.x.T, tile([0, 0]), tile(params.vector()), tile(ctrl.gains.vector()))[0]).ravel()
    assert np.all(np.diff(Hd) <= 1e-9 * np.max(np.abs(Hd)))
    assert Hd[-1] < 0.5 * Hd[0]


def _v_d_second_derivatives(q: np.ndarray, params: np.ndarray, gains: np.ndarray,
                            h: float = 1e-3) -> np.ndarray:
    """``d^2 V_d / dq_i^2`` of the generated ``ida_pbc_energy`` by central differences (error
    about ``h^2 / 12`` of the fourth derivative plus round-off ``1e-16 |V_d| / h^2``), (n, 2)."""
    f = generated.function("ida_pbc_energy")
    out = np.zeros((len(q), 2))
    for i in range(2):
        e = np.eye(2)[i] * h
        pts = np.vstack([q + e, q, q - e])
        X = np.column_stack([pts, np.zeros_like(pts)])
        n = len(X)
        v = np.array(f.map(n)(X.T, np.tile(Q_D[:, None], (1, n)), np.tile(params[:, None], (1, n)),
                              np.tile(gains[:, None], (1, n)))[1]).ravel().reshape(3, -1)
        out[:, i] = (v[0] - 2 * v[1] + v[2]) / h**2
    return out


@pytest.mark.parametrize("gravity_scale", [1.0, 0.5])
def test_v_d_curvature_bound_holds_everywhere_and_is_not_loose(gravity_scale):
    """ida_pbc_certificate's bound on |d^2 V_d / dq_i^2| (derive/idapbc.py: |P_ii| + m g l / K_B
    int (dphi/dq_i)^2 ds, from |cos| <= 1) holds at random and special q; with its gravity term
    halved it fails somewhere (the test can fail)."""
    gains = GAINS["ida_pbc"]
    bound = np.asarray(generated.function("ida_pbc_certificate")(Q_D, PARAMS, gains)[0]).ravel()
    assert float(generated.function("ida_pbc_certificate")(Q_D, PARAMS, gains)[1]) == 1.0
    rng = np.random.default_rng(5)
    q = np.vstack([SPECIAL, [(PI, 0.0), (0.0, 2 * PI), (-PI, PI)], rng.uniform(-4 * PI, 4 * PI, (300, 2))])
    d2 = np.abs(_v_d_second_derivatives(q, PARAMS, gains))
    m, length, g, K_B = PARAMS[0], PARAMS[1], PARAMS[3], gains[0]
    poly = np.array([gains[1] + PARAMS[5] / (2 * K_B), gains[1] / 4 + 5 * PARAMS[5] / (24 * K_B)])
    scaled = np.abs(poly) + gravity_scale * (bound - np.abs(poly))
    assert np.allclose(bound - np.abs(poly), m * g * length / K_B * np.array([1 / 3, 1 / 20]))
    held = np.all(d2 <= scaled + 1e-5)  # the differences' error is below 1e-6 here
    assert held if gravity_scale == 1.0 else not held


def test_checked_in_generated_code_is_up_to_date(tmp_path):
    """Regenerating gives byte-identical files (and so `make derive` twice changes nothing)."""
    codegen.generate(tmp_path, log=lambda *_: None)
    for name in ("manifest.json", f"{codegen.C_NAME}.h", f"{codegen.C_NAME}.c", f"{codegen.C_NAME}.casadi"):
        fresh, checked_in = (tmp_path / name).read_bytes(), (ROOT / "generated" / name).read_bytes()
        if fresh != checked_in:
            diff = difflib.unified_diff(checked_in.decode()[:200000].splitlines(),
                                        fresh.decode()[:200000].splitlines(),
                                        f"generated/{name}", "regenerated", lineterm="", n=1)
            pytest.fail(f"generated/{name} is stale: run `make derive`\n" + "\n".join(list(diff)[:40]))


def test_runtime_imports_without_sympy():
    code = ("import sys; sys.modules['sympy'] = None; sys.modules['derive'] = None\n"
            "import sipctl.simulation.runner, sipctl.model.generated\n"
            "p = [1, 1, .1, 9.81, .1, 1, float('inf')]\n"
            "print(float(sipctl.model.generated.function('sip_gravity')([0.3, 0.1], p)[0]))")
    out = python(code)
    assert out.returncode == 0, out.stderr


def test_falls_back_to_serialised_functions_without_a_compiler(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "SIPCTL_BACKEND")}
    env["PATH"] = str(tmp_path)  # no cc, gcc or clang here
    env["SIPCTL_CACHE"] = str(tmp_path / "cache")
    code = ("from sipctl.model import generated\n"
            "tip = generated.function('sip_tip')([0.4, -0.2], [1, 1, .1, 9.81, .1, 1, float('inf')])[0]\n"
            "print(generated.backend(), float(tip[1]))")
    out = python(code, env=env)
    assert out.returncode == 0, out.stderr
    backend, value = out.stdout.split()
    assert backend == "serialized"
    assert out.stderr.count("warning") == 1 and "no C compiler" in out.stderr
    ref = generated.function("sip_tip")([0.4, -0.2], [1, 1, .1, 9.81, .1, 1, float('inf')])[0][1]
    assert abs(float(value) - float(ref)) < 1e-14
    assert not (tmp_path / "cache").exists()  # nothing was compiled


@pytest.mark.parametrize("backend", BACKENDS)
def test_state_feedback_law_is_tau_ff_minus_K_times_the_state_error(backend):
    """Issue 10: tau = tau_ff - K (x - x_d) with x_d = [q_d, 0, 0]; with K = 0 the closed loop is
    the plant under the constant torque tau_ff."""
    ctrl = generated.load("ctrl_state_feedback", backend)
    loop = generated.load("closed_loop_state_feedback", backend)
    fd = generated.load("sip_forward_dynamics", backend)
    gains = generated.manifest()["controllers"]["state_feedback"]["gains"]
    assert gains == ["K0", "K1", "K2", "K3", "tau_ff"]
    rng = np.random.default_rng(11)
    for x in sample_states(6, far=False):
        K, tau_ff = rng.uniform(-20, 20, 4), rng.uniform(-5, 5)
        expected = tau_ff - K @ (x - np.r_[Q_D, 0.0, 0.0])
        got = float(ctrl(x, Q_D, PARAMS, np.r_[K, tau_ff]))
        assert got == pytest.approx(expected, rel=1e-14, abs=1e-12)
        held = np.array(loop(x, Q_D, PARAMS, np.r_[np.zeros(4), tau_ff])[0]).ravel()
        np.testing.assert_allclose(held, np.array(fd(x, tau_ff, PARAMS)[1]).ravel(), rtol=1e-13, atol=1e-13)


def test_runtime_builder_reproduces_the_generated_driver():
    """sipctl.radau.build_drivers is the one definition: built at run time on the generated
    closed loop, its driver gives the generated driver's steps (issue 10, STYLE.md)."""
    from sipctl.simulation import radau

    xdot = generated.load("xdot_pd", "serialized")
    fns = radau.build_drivers(xdot, "user", generated.load("closed_loop_jacobian_pd", "serialized"))
    assert sorted(fns) == sorted(["xdot_user", "closed_loop_jacobian_user", "radau_user",
                                  "radau_adaptive_user", "rk4_user", "integrate_radau_user",
                                  "integrate_batch_user"])
    args = [radau.initial_state(0.0, 1e-3, [-1.0, 2.0, 0.0, 0.0]), 2.0, [1e-6, 1e-6], [0.0, 0.0], PARAMS,
            GAINS["pd"], PARAMS]
    built = fns["integrate_radau_user"].call(args)
    shipped = generated.function("integrate_radau_pd").call(args)
    for a, b in zip(built, shipped, strict=True):
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)
    assert np.array(built[1])[0].sum() > 10  # it did take steps
