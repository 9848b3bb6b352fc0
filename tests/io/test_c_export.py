"""C export: generated C99 code, compiled and run in the loop, computes the Python torques."""

import re

import numpy as np
import pytest

import flexctl as fc
from flexctl.design.lqr import DESIGN_OUTPUTS
from flexctl.errors import ParameterError
from flexctl.io.c_export import export_c
from flexctl.io.sil import CFLAGS, check_in_loop, compile_c, find_c_compiler
from flexctl.paper import paper_maneuver

TS = 1e-2
CC = find_c_compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler found (cc, gcc or clang): "
                                                 "the software-in-the-loop tests need one")
KINDS = ("pd", "pd_motor", "lqr", "lqr_integral", "lqr_rigid", "lqg_current", "lqg_predictor",
         "lqr_delay", "lqg_delay", "lqg_reduced")
# binding limits: the saturation is exercised
LIMITS = {"lqr_integral": (0.25, 0.06), "lqr_delay": (0.25, 0.06)}
#: The paper's maneuver (phi 0 -> 0.768 rad, beta 0 -> 0.384 rad), quintic in 0.5 s.
MANEUVER = paper_maneuver("quintic", 0.5)


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), structural_damping=(1e-3, 1e-3)))


@pytest.fixture(scope="module")
def controllers(arm):
    lqr = fc.design_lqr(arm, sample_time=TS)
    lqri = fc.design_lqr(arm, sample_time=TS, integral=True)
    late = fc.design_lqr(arm, sample_time=TS, integral=True, delay=1)
    late_lqg = fc.design_lqr(arm, sample_time=TS, delay=1)
    sys = fc.linearize(arm, 0.0, 0.0, outputs=DESIGN_OUTPUTS + ("gamma",))
    sensors = fc.Sensors(noise_std=1e-4, seed=3)
    # at 100 Hz a sampled PD cannot damp the 1e-4 kg m^2 motor inertias (kd T / J > 2
    # destabilises), so the PDs are nearly pure P laws: slow, bounded growth over the run
    gains = dict(kp=(0.2, 0.02), kd=(1e-5, 1e-5), sample_time=TS)
    return {
        "pd": fc.PD(**gains),
        "pd_motor": fc.PD(**gains, joint2="motor"),
        "lqr": lqr.controller(),
        "lqr_integral": lqri.controller(),
        "lqr_rigid": lqr.controller(feedforward="rigid"),
        "lqg_current": fc.design_lqg(sys, lqr, sensors=sensors, sample_time=TS, Qn=1e-3),
        "lqg_predictor": fc.design_lqg(sys, lqr, sensors=sensors, sample_time=TS, Qn=1e-3,
                                       form="predictor"),
        "lqr_delay": late.controller(feedforward="rigid"),
        "lqg_delay": fc.design_lqg(sys, late_lqg, sensors=sensors, sample_time=TS, Qn=1e-3),
        "lqg_reduced": fc.reduce_lqg(fc.design_lqg(sys, lqr, sensors=sensors, sample_time=TS,
                                                   Qn=1e-3), 8).controller,
    }


@pytest.fixture(scope="module")
def exports(arm, controllers, tmp_path_factory):
    """Every kind exported in double and float, once per session."""
    out = tmp_path_factory.mktemp("c")
    return {(k, real): export_c(controllers[k], out, name=f"c_{k}_{real}", real=real, arm=arm,
                                torque_limit=LIMITS.get(k))
            for k in KINDS for real in ("double", "float")}


@pytest.fixture(scope="module")
def compiled(exports, tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler found (cc, gcc or clang): the software-in-the-loop tests "
                    "need one")
    lib = tmp_path_factory.mktemp("lib")
    return {key: compile_c(ex, workdir=lib) for key, ex in exports.items()}


@needs_cc
@pytest.mark.parametrize("real, tol", [("double", 1e-12), ("float", 1e-5)])
@pytest.mark.parametrize("kind", KINDS)
def test_compiled_controller_in_the_loop_gives_the_python_torques(arm, compiled, kind, real,
                                                                  tol):
    report = check_in_loop(arm, compiled[kind, real], MANEUVER, 0.6, rtol=1e-5)
    assert report["samples"] == 60 and report["peak"] > 0.05
    if kind == "lqg_reduced" and real == "float":
        # the balanced realisation of the reduced law has states of very different size, and
        # float32 rounding in its recursion grows to about 2e-5 of the peak over 60 samples
        tol = 1e-4
    assert report["max_rel"] <= tol, report
    if kind in LIMITS:
        assert report["saturated_samples"] >= 3


def test_generated_code_is_self_contained_c99(exports, arm):
    for (kind, real), ex in exports.items():
        h, c = ex.header.read_text(), ex.source.read_text()
        includes = set(re.findall(r"#include\s+(\S+)", h + c))
        assert includes <= {"<math.h>", "<string.h>", f'"{ex.name}.h"'}
        assert not re.search(r"\b(malloc|calloc|realloc|free|printf)\b", h + c)
        assert f"typedef {real} {ex.name}_real;" in h
        for sig in (f"void {ex.name}_init({ex.name}_state *s);",
                    f"void {ex.name}_step({ex.name}_state *s, const {ex.name}_real *y, "
                    f"const {ex.name}_real *ref, {ex.name}_real *tau);"):
            assert sig in h
        assert f"flexctl {fc.__version__}" in h and f"T = {TS!r} s" in h
        for k, s in enumerate(ex.measured):  # every input named with its unit
            assert re.search(rf"y\[{k}\] {s} \[(rad|m|rad/s|m/s)\]", h), (kind, s)
        assert "ref[5] ddbeta_ref [rad/s^2]" in h
        assert ("Torque limits: none" in h) == (ex.torque_limit is None)
        assert ex.operations["flops"] > 0 and f"{ex.operations['flops']} floating-point" in h
    lqg = exports["lqg_current", "double"]
    # tau_prev, xp, fault
    assert lqg.measured == ("phi", "gamma") and lqg.state_size == 2 + arm.n_x + 2
    assert "U1_1" in exports["lqr", "double"].header.read_text()


def test_operation_count_follows_the_matrices(exports, controllers, arm):
    # each product of the state-space form costs its entries, or its nonzero ones when at
    # most half are nonzero (written out term by term)
    from flexctl.design.lti import law_of

    def muls(M):
        nz = np.count_nonzero(M)
        return nz if nz <= M.size // 2 else M.size

    for kind in ("lqg_current", "lqr", "pd"):
        A, B, C, D = law_of(controllers[kind], arm).matrices
        want = sum(muls(M) for M in (C, D, A, B) if M.size)
        assert exports[kind, "double"].operations["mul"] == want, kind
    assert exports["pd", "float"].operations["mul"] == 8  # each gain on a signal and its reference


@pytest.mark.parametrize("inertias", [{}, {"joint2_inertia": 2e-3, "payload_inertia": 1e-3}])
def test_rigid_feedforward_in_c_matches_the_closed_form(arm, inertias):
    # the constants a firmware implements (gains files, C) are those of the model's own
    # equations, tip inertias included (the housing turns with phi, the payload with beta)
    from flexctl.design.lqr import rigid_feedforward, rigid_feedforward_constants

    arm = fc.FlexibleArm(arm.params.replace(**inertias))
    k = rigid_feedforward_constants(arm)
    rng = np.random.default_rng(7)
    for phi, beta, dphi, dbeta, ddphi, ddbeta in rng.normal(size=(5, 6)):
        d = beta - phi
        tau2 = k["I2"] * ddbeta + k["a"] * np.cos(d) * ddphi + k["a"] * np.sin(d) * dphi**2
        tau1 = tau2 + k["I1"] * ddphi + k["a"] * np.cos(d) * ddbeta \
            - k["a"] * np.sin(d) * dbeta**2
        exact = rigid_feedforward(arm, arm.pose_state(phi, beta, dphi, dbeta),
                                  np.array([ddphi, ddbeta]))
        assert np.allclose([tau1, tau2], exact, rtol=1e-12, atol=1e-15)


def test_bad_requests_are_refused_and_nothing_is_written(tmp_path, arm, controllers):
    lqr = controllers["lqr"]
    with pytest.raises(ParameterError, match="continuous.*sample time"):
        export_c(fc.design_lqr(arm).controller(), tmp_path)
    for bad in ("2fast", "my-ctrl", "int", "", "a" * 40):
        with pytest.raises(ParameterError, match="C identifier"):
            export_c(lqr, tmp_path, name=bad)
    with pytest.raises(ParameterError, match="real must be"):
        export_c(lqr, tmp_path, real="half")
    with pytest.raises(ParameterError, match="rigid feedforward needs the arm"):
        export_c(controllers["lqr_rigid"], tmp_path)
    assert list(tmp_path.iterdir()) == []
    ex = export_c(lqr, tmp_path, name="ctl")
    before = ex.source.read_text()
    with pytest.raises(ParameterError, match="exist.*force"):
        export_c(controllers["lqr_integral"], tmp_path, name="ctl")
    assert ex.source.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ctl.c", "ctl.h"]
    export_c(controllers["lqr_integral"], tmp_path, name="ctl", force=True)
    assert ex.source.read_text() != before


@needs_cc
def test_compile_flags_are_strict(exports, compiled):
    assert CFLAGS == ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")
    assert len(compiled) == len(exports)


@needs_cc
def test_motor_pd_of_an_arm_with_a_housing_inertia_runs_in_c_without_feedthrough(tmp_path):
    """With joint2_inertia > 0 gamma has no tau2 feedthrough: the C law is a plain PD."""
    arm = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), joint2_inertia=1e-3,
                                          structural_damping=(1e-3, 1e-3)))
    pd = fc.PD(kp=(0.2, 0.02), kd=(1e-5, 1e-5), sample_time=TS, joint2="motor")
    ex = export_c(pd, tmp_path, name="pd_housing", arm=arm)
    assert "g0" not in ex.source.read_text()
    report = check_in_loop(arm, compile_c(ex, workdir=tmp_path), MANEUVER, 0.3, rtol=1e-5)
    assert report["max_rel"] <= 1e-12, report


def test_c_export_refuses_an_arm_under_gravity(tmp_path):
    arm = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), gravity=9.81))
    with pytest.raises(ParameterError, match="gravity"):
        export_c(fc.PD(sample_time=TS), tmp_path, name="pd_g", arm=arm)
    assert not any(tmp_path.iterdir())

def test_delayed_wrapper_exports_as_the_same_law(arm, controllers, tmp_path):
    # Delayed(c, 1) of an LQR runs the law of c one sample late: the Kw = 0 form of c
    late = fc.Delayed(controllers["lqr_integral"], 1)
    ex = export_c(late, tmp_path, name="late", arm=arm)
    # tau_prev, xi = (int_phi, int_beta, tau1_pending, tau2_pending); the fault counts apart
    assert ex.state_size == 8 and "xi[4]" in ex.header.read_text()
    man = MANEUVER
    a = fc.simulate(arm, late, man, 0.2, TS)
    b = fc.simulate(arm, ex.controller, man, 0.2, TS)
    assert np.array_equal(a.tau, b.tau)
    with pytest.raises(ParameterError, match="no C export for a 2-sample delay"):
        export_c(fc.Delayed(controllers["lqr"], 2), tmp_path, name="late2")


# ------------------------------------------------ faults: NaN, inf and 1e308 bursts
LIMIT_ALL = (0.3, 0.08)
BURSTS = (np.nan, np.inf, -np.inf, 1e308)


@pytest.fixture(scope="module")
def limited(arm, controllers, tmp_path_factory):
    """Every kind with torque limits, in double and float, compiled."""
    if CC is None:
        pytest.skip("no C compiler found (cc, gcc or clang): the fault tests need one")
    out = tmp_path_factory.mktemp("limited")
    return {(k, real): compile_c(export_c(controllers[k], out, name=f"l_{k}_{real}",
                                          real=real, arm=arm, torque_limit=LIMIT_ALL),
                                 workdir=out)
            for k in KINDS for real in ("double", "float")}


def _run_with_burst(cc, value, where, n=60, start=20, length=5):
    """Step the compiled law on small seeded measurements; ``value`` in y (or ref) meanwhile.

    Returns the torques (n, 2), the fault flags (n,) and the states after each step.
    """
    ex = cc.exported
    dt = np.float64 if ex.real == "double" else np.float32
    rng = np.random.default_rng(5)
    s = np.zeros(ex.state_size, dtype=dt)
    cc._init(cc._p(s))
    taus, faults, states = [], [], []
    for k in range(n):
        y = np.ascontiguousarray(rng.normal(0.0, 1e-2, len(ex.measured)), dtype=dt)
        ref = np.ascontiguousarray(np.r_[0.05, 0.02, np.zeros(4)], dtype=dt)
        if start <= k < start + length:
            with np.errstate(over="ignore"):  # 1e308 is inf in float
                (y if where == "y" else ref)[k % (y.size if where == "y" else 6)] = value
        tau = np.zeros(2, dtype=dt)
        cc._step(cc._p(s), cc._p(y), cc._p(ref), cc._p(tau))
        taus.append(tau.astype(float))
        faults.append(float(s[-2]))
        states.append(s.astype(float))
    return np.array(taus), np.array(faults), np.array(states)


@needs_cc
@pytest.mark.parametrize("where", ["y", "ref"])
@pytest.mark.parametrize("value", BURSTS, ids=["nan", "inf", "-inf", "1e308"])
@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("kind", KINDS)
def test_torques_stay_finite_and_within_the_limits_through_a_burst(limited, kind, real, value,
                                                                  where):
    cc = limited[kind, real]
    taus, faults, states = _run_with_burst(cc, value, where)
    lim = np.asarray(LIMIT_ALL, dtype=np.float32 if real == "float" else float).astype(float)
    assert np.all(np.isfinite(taus)) and np.all(np.abs(taus) <= lim), (kind, real, value)
    assert np.all(np.isfinite(states))
    assert np.all(faults[:20] == 0) and np.all(faults[26:] == 0)
    with np.errstate(over="ignore"):
        finite = np.isfinite(np.asarray(value, dtype=np.float32 if real == "float" else float))
    if not finite:
        # a non-finite entry: every burst sample faults and holds the last good torque
        assert np.all(faults[20:25] == 1) and states[-1][-1] == 5
        assert np.array_equal(taus[20:25], np.repeat(taus[19:20], 5, axis=0))


@needs_cc
@pytest.mark.parametrize("kind", ["lqr_integral", "lqg_current", "lqg_delay", "lqg_reduced"])
def test_a_fault_resets_the_state_as_init_does(limited, kind):
    cc = limited[kind, "double"]
    ex = cc.exported
    fresh = np.zeros(ex.state_size)
    cc._init(cc._p(fresh))
    _, faults, states = _run_with_burst(cc, np.nan, "y", n=21)
    assert faults[-1] == 1
    start = 0
    names = tuple(ex.controller.lti().system.state_labels)
    held = [i for i, s in enumerate(names) if s in ("tau1_pending", "tau2_pending")]
    for field_name, size in ex.state_fields:  # tau_prev: the held torque; fault: counted
        if field_name == "xi":  # as init, but for the pending torque: the held torque
            got, want = states[-1][start:start + size], fresh[start:start + size].copy()
            want[held] = states[-1][:2][:len(held)]
            assert np.array_equal(got, want)
        elif field_name not in ("tau_prev", "fault"):
            assert np.array_equal(states[-1][start:start + size], fresh[start:start + size])
        start += size
    assert np.array_equal(states[-1][:2], states[-2][:2])  # tau_prev: the held torque


@needs_cc
def test_without_limits_the_torque_is_still_finite(compiled):
    for kind in ("lqr", "lqg_current", "pd_motor"):
        for value in BURSTS:
            taus, faults, states = _run_with_burst(compiled[kind, "float"], value, "y")
            assert np.all(np.isfinite(taus)) and np.all(np.isfinite(states)), (kind, value)
