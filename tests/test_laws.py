"""Controllers of one's own (issue 10): a CasADi law compiled at run time (sipctl.laws.Law)
and a Python callable tau(t, x) on SciPy (the slow, general path)."""

import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

import sipctl
from sipctl.laws import Law, compile_law
from sipctl.model import generated

needs_cc = pytest.mark.skipif(generated.find_compiler() is None, reason="no C compiler")


def ida_pbc_by_hand(q, dq, q_d, g, model):
    """Proposition 2, eq. (21), written from the paper."""
    e = (q[0] - q_d[0]) + (q[1] - q_d[1]) / 2
    return (-g["K_B"] * g["K_P"] * e + model.k * (q[0] / 2 + q[1] / 4)
            - g["K_V"] / g["K_B"] * (dq[0] + dq[1] / 2))


@pytest.fixture(scope="module")
def hand_law():
    """Law (21) by hand, its functions on CasADi's virtual machine (a C compile of the law's
    integrators takes ~20-50 s here: the compiled path is timed in ``benchmarks/laws.py``,
    and :func:`test_runtime_library_compiles_caches_and_heals` holds its machinery)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("SIPCTL_BACKEND", "serialized")
    try:
        law = compile_law(Law("ida_by_hand", ("K_B", "K_P", "K_V"), ida_pbc_by_hand, defaults=(10, 25, 1)))
    finally:
        mp.undo()
    return law


def test_a_hand_written_law_21_matches_the_built_in_ida_pbc_on_table_i_test_2(hand_law):
    built_in = sipctl.simulate("table1-2")
    own = sipctl.simulate("table1-2", controller=hand_law)
    assert own.controller.label == "ida_by_hand" and own.status == "ok"
    assert own.settings["gains"] == {"K_B": 10.0, "K_P": 25.0, "K_V": 1.0}
    assert np.max(np.abs(own.x - built_in.x)) < 1e-9
    assert np.max(np.abs(own.tau - built_in.tau)) < 1e-9 * np.max(np.abs(built_in.tau))
    # gains by name reach the law's gain input, as for the built-in controllers
    a = sipctl.simulate("table1-2", controller=hand_law, gains={"K_P": 40}, t_final=2)
    b = sipctl.simulate("table1-2", gains={"K_P": 40}, t_final=2)
    assert np.max(np.abs(a.x - b.x)) < 1e-9


def test_a_registered_law_is_a_controller_by_name_and_in_sweeps(hand_law):
    by_name = sipctl.simulate("table1-2", controller="ida_by_hand", t_final=1)
    assert by_name.controller.label == "ida_by_hand"
    own = sipctl.sweep_basin(controller=hand_law, grid=(2, 2), t_final=2)
    built_in = sipctl.sweep_basin(grid=(2, 2), t_final=2)
    assert np.array_equal(own.status, built_in.status)
    # the same law and driver, compiled apart (round-off apart, grown over 2 s from the far
    # corners of the default box, which leave the verified domain): within the run's rtol 1e-6
    assert np.max(np.abs(np.asarray(own.final_error) - np.asarray(built_in.final_error))) < 1e-6


def test_bad_laws_get_one_clear_error(hand_law):
    with pytest.raises(sipctl.ParameterError, match="built-in controller"):
        Law("pd", ("K_P",), ida_pbc_by_hand)
    with pytest.raises(sipctl.ParameterError, match="lower case"):
        Law("My Law", (), ida_pbc_by_hand)
    with pytest.raises(sipctl.ParameterError, match="already in use"):
        compile_law(Law("ida_by_hand", ("K_B", "K_P", "K_V"), lambda *a: 0.0, defaults=(1, 1, 1)))
    with pytest.raises(sipctl.ParameterError, match="one torque"):
        compile_law(Law("two_torques", (), lambda q, dq, q_d, g, model: ca.vertcat(q[0], q[1])))
    with pytest.raises(sipctl.ParameterError, match="has no gain 'K_D'"):
        sipctl.simulate(controller=hand_law, gains={"K_D": 1})


def pd_by_hand(q, dq, q_d, g, model):
    """The PD law of Sec. IV-B-1, ``A^L (k H q + G(q)) + K_P A^T (q_d - q) - K_D A^T dq``,
    from the model's generated ``G`` and ``H``."""
    A = model.A
    A_left = ca.solve(A.T @ A, A.T)
    return (A_left @ (model.k * model.H @ q + model.G(q)) + g["K_P"] * A.T @ (q_d - q)
            - g["K_D"] * A.T @ dq)


def test_a_law_without_defaults_needs_its_gains(monkeypatch):
    monkeypatch.setenv("SIPCTL_BACKEND", "serialized")
    law = compile_law(Law("pd_by_hand", ("K_P", "K_D"), pd_by_hand))
    with pytest.raises(sipctl.ParameterError, match="no default for K_P, K_D"):
        sipctl.simulate(controller=law, t_final=1)
    run = sipctl.simulate(controller=law, gains={"K_P": 3, "K_D": 0.01}, t_final=1)
    pd = sipctl.simulate(controller="pd", gains={"K_P": 3, "K_D": 0.01}, t_final=1)
    assert np.max(np.abs(run.x - pd.x)) < 1e-9  # the model's G and H reach the law


@needs_cc
def test_runtime_library_compiles_caches_and_heals(tmp_path, monkeypatch, capfd):
    """Compiled once into the cache, keyed by the C's hash; a damaged library is rebuilt;
    no compiler: the functions as they are, with one warning line."""
    monkeypatch.setenv("SIPCTL_CACHE", str(tmp_path / "cache"))
    x = ca.SX.sym("x", 2)
    fn = ca.Function("law_probe_f", [x], [ca.sin(x[0]) * x[1]])
    compiled = generated.runtime_library("law_probe", [fn])["law_probe_f"]
    assert compiled.class_name() == "External"
    assert float(compiled([0.5, 2.0])) == pytest.approx(2 * np.sin(0.5), abs=1e-15)
    assert "compiling" in capfd.readouterr().err
    (entry,) = (tmp_path / "cache").iterdir()
    assert entry.name.startswith("law_probe-")
    generated.runtime_library("law_probe", [fn])
    assert "compiling" not in capfd.readouterr().err  # the cache answered
    library = entry / generated.LIBRARY
    library.unlink()  # a new file, not the loaded one truncated under this process (SIGBUS)
    library.write_bytes(b"not a library")
    again = generated.runtime_library("law_probe", [fn])["law_probe_f"]
    assert "rebuilding" in capfd.readouterr().err
    assert float(again([0.5, 2.0])) == pytest.approx(2 * np.sin(0.5), abs=1e-15)
    other = ca.Function("law_probe_f", [x], [ca.cos(x[0]) * x[1]])  # other C: another entry
    generated.runtime_library("law_probe", [other])
    assert len(list((tmp_path / "cache").iterdir())) == 2
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    vm = generated.runtime_library("law_probe", [fn])["law_probe_f"]
    assert vm.class_name() == "SXFunction" and "virtual machine" in capfd.readouterr().err


def tau_21(t, x):
    """Law (21) as a plain Python function of (t, x), with Table I test 2's gains."""
    q0, q1, d0, d1 = x
    return -10.0 * 25.0 * (q0 + q1 / 2) + (q0 / 2 + q1 / 4) - 1.0 / 10.0 * (d0 + d1 / 2)


def test_a_python_callable_runs_on_scipy_and_agrees_with_the_generated_law():
    # the start transient (tau near 690 N m, in the first 0.05 s) is the hard part of the run:
    # 0.2 s hold it (the largest gap to the generated law is the same over 0.5 s)
    ref = sipctl.simulate("table1-2", t_final=0.2, rtol=1e-11, atol=1e-11)
    run = sipctl.simulate("table1-2", controller=tau_21, t_final=0.2, rtol=1e-9, atol=1e-9)
    assert run.controller.label == "python" and run.integrator == "scipy-radau"
    assert run.status == "ok" and run.settings["gains"] == {}
    assert np.max(np.abs(run.x - ref.x)) < 1e-6
    assert np.max(np.abs(run.tau - ref.tau)) < 1e-6 * np.max(np.abs(ref.tau))
    lsoda = sipctl.simulate("table1-2", controller=tau_21, integrator="scipy-lsoda", t_final=0.2)
    assert lsoda.integrator == "scipy-lsoda" and lsoda.status == "ok"


def test_a_python_callable_that_depends_on_time():
    run = sipctl.simulate(controller=lambda t, x: 2.0 if t < 0.5 else 0.0, q0=(0, 0), t_final=1)
    assert run.tau[0] == 2.0 and run.tau[-1] == 0.0
    assert run.q[50, 0] > 0  # pushed by +2 N m for half a second


def test_python_callables_are_refused_where_they_cannot_run():
    with pytest.raises(sipctl.ParameterError, match="takes no gains"):
        sipctl.simulate(controller=tau_21, gains={"K_P": 1})
    with pytest.raises(sipctl.ParameterError, match="runs on scipy-radau"):
        sipctl.simulate(controller=tau_21, integrator="radau")
    with pytest.raises(sipctl.ParameterError, match="control_rate"):
        sipctl.simulate(controller=tau_21, control_rate=100)
    with pytest.raises(sipctl.ParameterError, match="one number"):
        sipctl.simulate(controller=lambda t, x: "high", t_final=0.1)


def test_the_runtime_imports_no_sympy_when_a_law_is_compiled(tmp_path):
    code = ("import os, sys; os.environ['SIPCTL_BACKEND'] = 'serialized'\n"
            "from sipctl.laws import Law, compile_law\n"
            "compile_law(Law('zero_law', (), lambda q, dq, q_d, g, m: 0 * q[0]))\n"
            "print('sympy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"



def test_a_bad_law_is_refused_when_resolved_before_anything_compiles(monkeypatch):
    """The resolver builds the law's torque once, symbolically: a law that gives two torques, or
    whose name another law holds, is refused by ``resolve``, and nothing is compiled for it."""
    from sipctl import laws, settings

    def never(law):
        raise AssertionError(f"{law.name} was compiled")

    monkeypatch.setattr(laws, "_compiled", never)
    two = Law("two_torques_early", (), lambda q, dq, q_d, g, model: ca.vertcat(q[0], q[1]))
    with pytest.raises(sipctl.ParameterError, match="one torque"):
        settings.resolve({"controller": two})
    monkeypatch.setitem(laws._REGISTRY, "taken_early", Law("taken_early", (), lambda *a: 0.0))
    with pytest.raises(sipctl.ParameterError, match="already in use"):
        settings.resolve({"controller": Law("taken_early", ("K",), lambda *a: 1.0, defaults=[1])})
    spec = settings.resolve({"controller": Law("fine_early", ("K",), lambda q, *a: q[0], defaults=[2])})
    assert spec.gains.values == (2.0,)  # defaults given as a list: the law stays hashable


def test_laws_compiled_from_several_threads_at_once_are_compiled_once(monkeypatch):
    """compile_law from four threads: one builds, the others wait; the catalogue is replaced,
    never changed under a reader (a snapshot taken before stays as it was)."""
    import threading

    from sipctl import laws
    from sipctl.model.catalogue import catalogue

    monkeypatch.setenv("SIPCTL_BACKEND", "serialized")
    built = []
    real = laws._compiled

    def counting(law):
        built.append(law.name)
        return real(law)

    monkeypatch.setattr(laws, "_compiled", counting)
    # the registrations of this test end with it: the catalogue, the registry, the functions
    monkeypatch.setattr(catalogue(), "_controllers", catalogue()._controllers)
    monkeypatch.setattr(laws, "_REGISTRY", dict(laws._REGISTRY))
    monkeypatch.setattr(generated, "_RUNTIME", dict(generated._RUNTIME))
    law = Law("threaded_zero", (), lambda q, dq, q_d, g, m: 0 * q[0])
    before = catalogue().controllers
    errors = []

    def compile_it():
        try:
            compile_law(law)
        except Exception as err:  # noqa: BLE001 - the test reports any
            errors.append(err)

    threads = [threading.Thread(target=compile_it) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and built == ["threaded_zero"]
    assert "threaded_zero" in catalogue().controllers and "threaded_zero" not in before


@pytest.fixture
def own_registry(monkeypatch):
    """The laws a test compiles (on CasADi's virtual machine) end with it: the catalogue, the
    registry of laws and the run-time functions are as they were afterwards."""
    from sipctl import laws
    from sipctl.model.catalogue import catalogue

    monkeypatch.setenv("SIPCTL_BACKEND", "serialized")
    monkeypatch.setattr(catalogue(), "_controllers", catalogue()._controllers)
    monkeypatch.setattr(laws, "_REGISTRY", dict(laws._REGISTRY))
    monkeypatch.setattr(generated, "_RUNTIME", dict(generated._RUNTIME))

@pytest.mark.parametrize("prefix, integrator", [("adaptive", "radau-fixed"), ("jacobian", "scipy-radau")])
def test_a_law_named_like_a_prefix_of_another_keeps_its_own_functions(own_registry, prefix, integrator):
    """Issue 24, point 3: a law's functions live in a namespace of its own. ``<prefix>_ns_...``
    compiled before ``ns_...`` keeps its steps although ``radau_`` + ``adaptive_ns`` and
    ``radau_adaptive_`` + ``ns`` (``closed_loop_`` + ``jacobian_ns``, ``closed_loop_jacobian_``
    + ``ns``) spell one name; its run is the same before and after."""
    short = f"ns_{prefix[:3]}"
    first = compile_law(Law(f"{prefix}_{short}", ("K_B", "K_P", "K_V"), ida_pbc_by_hand,
                            defaults=(10, 25, 1)))
    settings = {"integrator": integrator, "t_final": 0.2, "q0": (0.2, -0.1)}
    before = sipctl.simulate(controller=first, **settings)
    compile_law(Law(short, ("K",), lambda q, dq, q_d, g, m: g["K"] * q[1], defaults=(1.0,)))
    after = sipctl.simulate(controller=first, **settings)
    assert after.status == before.status == "ok"
    assert np.array_equal(after.x, before.x)


def test_a_law_whose_function_names_spell_generated_ones_runs(own_registry):
    """Issue 24, point 3: ``radau_`` + ``adaptive_ida_pbc`` is ``generated/``'s
    ``radau_adaptive_ida_pbc``; in its namespace the law's step is its own, and the built-in
    controller keeps the generated one."""
    law = compile_law(Law("adaptive_ida_pbc", ("K_B", "K_P", "K_V"), ida_pbc_by_hand, defaults=(10, 25, 1)))
    own = sipctl.simulate("table1-2", controller=law, integrator="radau-fixed", t_final=0.2)
    built_in = sipctl.simulate("table1-2", integrator="radau-fixed", t_final=0.2)
    assert own.status == built_in.status == "ok"
    assert np.max(np.abs(own.x - built_in.x)) < 1e-9
