"""LTIController: any control.StateSpace on named signals, through every view of the law."""

import ctypes
import dataclasses
import json

import control as ct
import numpy as np
import pytest

import flexctl as fc
from flexctl.design.lti import measurement_matrices
from flexctl.design.state_feedback import reference_feedforward, rigid_feedforward
from flexctl.errors import ParameterError
from flexctl.io.sil import compile_c, find_c_compiler
from flexctl.paper import paper_maneuver
from flexctl.sim import fast

TS = 2e-3
INPUTS = ["phi", "gamma", "phi_ref", "beta_ref"]
MANEUVER = paper_maneuver("quintic", 0.25)


def random_controller(seed=0, order=6, dt=TS, scale=1.0, inputs=INPUTS):
    """A seeded random stable discrete law plus a joint PD-like static part."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(order, order))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))  # spectral radius 0.9
    B = 0.1 * rng.normal(size=(order, len(inputs)))
    C = 0.05 * rng.normal(size=(2, order))
    D = np.zeros((2, len(inputs)))
    D[:, :4] = [[-0.5, 0.0, 0.5, 0.0], [0.0, -0.05, -0.05, 0.05]]  # phi and gamma springs
    D += 0.01 * rng.normal(size=D.shape)
    return ct.ss(A, scale * B, scale * C, D, dt=dt, inputs=inputs, outputs=["tau1", "tau2"])


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), structural_damping=(1e-3, 1e-3)))


@pytest.fixture(scope="module")
def ctrl():
    return fc.LTIController(random_controller(), torque_limit=(0.5, 0.1), pose=(0.0, 0.0))


@pytest.fixture(scope="module")
def ctrl_ff():
    """The same law with the rigid arm's computed torque along the reference added."""
    return fc.LTIController(random_controller(), torque_limit=(0.5, 0.1), pose=(0.0, 0.0),
                            feedforward="rigid")


def _ref(r):
    return (r[:2], r[2:4], r[4:])


def _compare(arm, c, t_final=0.25, tol=1e-9):
    assert fast.supports(c, arm)
    ref = fc.simulate(arm, c, MANEUVER, t_final, backend="scipy")
    res = fc.simulate(arm, c, MANEUVER, t_final)
    assert res.info["backend"] == "compiled"
    err = np.abs(res.x - ref.x).max() / np.abs(ref.x).max()
    assert err <= tol, err
    assert np.allclose(res.tau, ref.tau, rtol=0, atol=tol * np.abs(ref.tau).max())
    assert np.abs(ref.tau).max() > 1e-3  # the law acts
    return ref


def test_compiled_path_agrees_with_the_scipy_path(arm, ctrl):
    _compare(arm, ctrl)


def test_continuous_law_with_gamma_feedthrough_agrees_and_solves_the_algebraic_loop(arm):
    rng = np.random.default_rng(5)
    A = -np.diag(rng.uniform(50, 200, 4))
    sys = ct.ss(A, 0.1 * rng.normal(size=(4, 4)), 0.1 * rng.normal(size=(2, 4)),
                [[-0.5, 0.0, 0.5, 0.0], [0.0, -0.05, -0.05, 0.05]], inputs=INPUTS,
                outputs=["tau1", "tau2"])
    c = fc.LTIController(sys)
    assert c.sample_time is None
    # the output solves tau = u0 + C xi + D y(x, tau): check the fixed point directly
    x = arm.pose_state(0.1, 0.2) + 1e-3 * rng.normal(size=arm.n_x)
    ref = (np.array([0.3, 0.1]), np.zeros(2), np.zeros(2))
    xi = rng.normal(size=4)
    tau = c.output(arm, 0.0, xi, x, ref)
    y = fc.design.sensors.measurement_function(arm, ("phi", "gamma"))(x, tau)
    v = np.concatenate((y, ref[0]))
    assert np.allclose(tau, sys.C @ xi + sys.D @ v, rtol=1e-12, atol=1e-14)
    _compare(arm, c)


def test_analysis_poles_are_the_python_control_interconnection(arm, ctrl):
    an = fc.analyze(arm, ctrl, pose=(0.0, 0.0))
    # the plant as the law sees it: x[k+1] = A x[k] + B tau[k] (zero-order hold), and
    # y[k] = C x[k] + D tau[k-1] (the encoders are read while tau[k-1] is still applied)
    P = ct.c2d(fc.linearize(arm, 0.0, 0.0, outputs=("phi", "gamma")), TS, method="zoh")
    n = P.nstates
    Pa = ct.ss(np.block([[P.A, np.zeros((n, 2))], [np.zeros((2, n + 2))]]),
               np.vstack((P.B, np.eye(2))), np.hstack((P.C, P.D)), np.zeros((2, 2)), dt=TS)
    sys = ctrl.system
    K = ct.ss(sys.A, sys.B[:, :2], sys.C, sys.D[:, :2], dt=TS)
    loop = ct.feedback(Pa, K, sign=+1)  # tau = K y
    want = np.sort_complex(np.linalg.eigvals(loop.A))
    got = np.sort_complex(np.asarray(an.poles))
    assert got.shape == want.shape
    assert np.allclose(got, want, atol=1e-9)


def test_gains_file_round_trip_is_exact(arm, ctrl, tmp_path):
    path = fc.save_gains(tmp_path / "lti.json", ctrl, arm=arm)
    g = fc.load_gains(path)
    assert g.kind == "lti" and g.controller == ctrl
    for a, b in zip(g.controller.matrices, ctrl.matrices):
        assert np.array_equal(a, b)
    assert g.sample_time == TS and g.design_pose == (0.0, 0.0)
    assert g.stability["verdict"] in ("stable", "unstable", "marginal")
    text = path.read_text()
    assert "tau = u0 + C xi + D v" in text  # the plain-text law


needs_cc = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler found (cc, gcc "
                                                                 "or clang)")


@needs_cc
@pytest.mark.parametrize("which", ["ctrl", "ctrl_ff"])
def test_generated_c_is_the_python_law_over_10000_samples(arm, which, request, tmp_path):
    ctrl = request.getfixturevalue(which)
    ex = fc.export_c(ctrl, tmp_path, name="lti6", arm=arm)  # the law's own limit, (0.5, 0.1)
    cc = compile_c(ex, workdir=tmp_path)
    rng = np.random.default_rng(11)
    N = 10_000
    ys = rng.normal(0, 0.5, size=(N, 2))
    refs = rng.normal(0, 0.5, size=(N, 6))
    s = np.zeros(ex.state_size)
    p = ctypes.POINTER(ctypes.c_double)
    cc._init(s.ctypes.data_as(p))
    A, B, C, D = ctrl.matrices
    xi = np.zeros(ctrl.order)
    worst, saturated = 0.0, 0
    for k in range(N):
        y, r = np.ascontiguousarray(ys[k]), np.ascontiguousarray(refs[k])
        tau_c = np.zeros(2)
        cc._step(s.ctypes.data_as(p), y.ctypes.data_as(p), r.ctypes.data_as(p),
                 tau_c.ctypes.data_as(p))
        v = np.concatenate((y, r[:2]))
        u = C @ xi + D @ v
        if ctrl.feedforward == "rigid":  # the LQR's computed torque, by its own function
            u = u + rigid_feedforward(arm, arm.pose_state(*r[:4]), r[4:])
        tau = np.clip(u, -ctrl.limit, ctrl.limit)
        saturated += int(np.any(tau != u))
        xi = A @ xi + B @ v
        worst = max(worst, np.abs(tau_c - tau).max() / max(1.0, np.abs(tau).max()))
    assert worst <= 1e-12, worst
    assert saturated > 100  # the limit is exercised
    assert ("ff1" in ex.source.read_text()) == (ctrl.feedforward == "rigid")
    assert np.allclose(s[2:-2], xi, rtol=1e-12, atol=1e-12)  # tau_prev, xi, fault


@needs_cc
@pytest.mark.parametrize("which", ["ctrl", "ctrl_ff"])
def test_software_in_the_loop_on_the_arm(arm, which, request, tmp_path):
    from flexctl.io.sil import check_in_loop

    ctrl = request.getfixturevalue(which)
    # the law's own limit is exported with it (the feedforward drives the torque into it)
    ex = fc.export_c(ctrl, tmp_path, name="lti_sil", arm=arm)
    assert tuple(ex.torque_limit) == tuple(ctrl.torque_limit)
    report = check_in_loop(arm, compile_c(ex, workdir=tmp_path), MANEUVER, 0.2, rtol=1e-9)
    assert report["samples"] == 100 and report["max_rel"] <= 1e-12, report


def test_output_feedback_runs_on_another_mesh(ctrl):
    fine = fc.FlexibleArm(fc.ArmParameters(n_elements=(3, 4), structural_damping=(1e-3, 1e-3)))
    res = _compare(fine, ctrl)
    assert res.x.shape[1] == fine.n_x


def test_a_law_reading_states_refuses_an_arm_without_them(arm):
    sys = ct.ss([], [], [], np.ones((2, 1)), dt=TS, inputs=["U1_2"], outputs=["tau1", "tau2"])
    c = fc.LTIController(sys)
    c.initial_state(arm, arm.pose_state())  # 2 + 2 elements: U1_2 exists
    coarse = fc.FlexibleArm(fc.ArmParameters(n_elements=(1, 1)))
    with pytest.raises(ParameterError, match="U1_2"):
        fc.simulate(coarse, c, MANEUVER, 0.01)


def test_measurement_matrices_are_the_catalogue(arm):
    Cy, Dt = measurement_matrices(arm, ("phi", "gamma", "dphi"))
    x = np.random.default_rng(1).normal(size=arm.n_x)
    tau = np.array([0.3, -0.2])
    y = fc.design.sensors.measurement_function(arm, ("phi", "gamma", "dphi"))(x, tau)
    assert np.allclose(Cy @ x + Dt @ tau, y, rtol=1e-12, atol=1e-14)
    assert Dt[1, 1] != 0.0 and not np.any(Dt[0])  # gamma feels tau2 through the tip slope
    assert measurement_matrices(arm, ("tip_x",)) == (None, None)  # not linear


@pytest.mark.parametrize("bad, match", [
    (dict(outputs=["u1", "u2"]), "outputs must be named"),
    (dict(inputs=["phi", "gamma", "phi_ref", "torque"]), "torque"),
    (dict(dt=True), "unspecified"),
])
def test_bad_systems_are_refused_with_the_reason(bad, match):
    kw = dict(inputs=INPUTS, outputs=["tau1", "tau2"], dt=TS) | bad
    sys = ct.ss(np.eye(1) * 0.5, np.ones((1, 4)), np.ones((2, 1)), np.zeros((2, 4)), **kw)
    with pytest.raises(ParameterError, match=match):
        fc.LTIController(sys)


def test_transfer_functions_and_other_objects_are_refused():
    with pytest.raises(ParameterError, match="StateSpace"):
        fc.LTIController(ct.tf([1], [1, 1]))
    with pytest.raises(ParameterError, match="StateSpace"):
        fc.LTIController(np.eye(2))


@pytest.fixture(scope="module")
def posed():
    """An arm, a design model away from the origin and a maneuver about it."""
    arm = fc.FlexibleArm(fc.ArmParameters(n_elements=(3, 2), structural_damping=(1e-3, 1e-3)))
    sys = fc.linearize(arm, 0.5, 0.3, outputs=fc.design.lqr.DESIGN_OUTPUTS + ("gamma",))
    m = fc.Maneuver(start=(0.4, 0.2), end=(0.6, 0.5), duration=0.5, profile="quintic")
    return arm, sys, m


@pytest.mark.parametrize("form", ["current", "predictor"])
def test_sampled_lqg_in_state_space_form_is_the_lqg(posed, form):
    arm, sys, m = posed
    lqr = fc.design_lqr(sys, sample_time=1e-3)
    lqg = fc.design_lqg(sys, lqr.K, sensors=fc.Sensors(noise_std=1e-4, seed=1),
                        sample_time=1e-3, Qn=1e-3, form=form)
    lti = lqg.lti()
    assert lti.order == arm.n_x and lti.measured == ("phi", "gamma")
    assert lti.holds_previous_torque  # the state ends with the torque applied while it reads
    x0 = arm.pose_state(0.4, 0.2)
    assert np.array_equal(lti.initial_state(arm, x0), lqg.initial_state(arm, x0))
    a = fc.simulate(arm, lqg, m, 0.6, backend="scipy", torque_limit=0.05)
    b = fc.simulate(arm, lti, m, 0.6, backend="scipy", torque_limit=0.05)
    assert np.abs(a.x - b.x).max() <= 1e-10 * np.abs(a.x).max()
    assert np.any(np.abs(a.tau) >= 0.05 - 1e-12)  # the limit acted: the law sees the applied torque
    an1, an2 = fc.analyze(arm, lqg), fc.analyze(arm, lti)
    assert np.allclose(np.sort_complex(an1.poles), np.sort_complex(an2.poles), atol=1e-9)
    assert an1.summary()["disk_margin"] == pytest.approx(an2.summary()["disk_margin"], rel=1e-6)


def test_continuous_lqg_in_state_space_form_is_the_lqg(posed):
    arm, sys, m = posed
    lqg = fc.design_lqg(sys, fc.design_lqr(sys).K, sensors=fc.Sensors(), Qn=1e-3,
                        Rn=1e-8 * np.eye(2))
    lti = lqg.lti()
    a = fc.simulate(arm, lqg, m, 0.6, backend="scipy", rtol=1e-10, atol=1e-12)
    b = fc.simulate(arm, lti, m, 0.6, backend="scipy", rtol=1e-10, atol=1e-12)
    assert np.abs(a.x - b.x).max() <= 1e-9 * np.abs(a.x).max()


def test_the_lqg_refuses_another_mesh_and_its_state_space_form_runs_there(posed):
    arm, sys, m = posed
    lqg = fc.design_lqg(sys, fc.design_lqr(sys, sample_time=1e-3).K,
                        sensors=fc.Sensors(noise_std=1e-4, seed=1), sample_time=1e-3, Qn=1e-3)
    fine = fc.FlexibleArm(arm.params.replace(n_elements=(4, 4)))
    with pytest.raises(ParameterError, match="designed for states"):
        fc.simulate(fine, lqg, m, 0.1)
    res = fc.simulate(fine, lqg.lti(), m, 1.5)
    assert res.info["backend"] == "compiled"
    # it reaches the target on the finer mesh
    assert abs(res.x[-1, fine.i_phi] - 0.6) < 5e-3 and abs(res.x[-1, fine.i_beta] - 0.5) < 5e-3


def test_lqg_state_space_form_under_gravity_is_the_compiled_lqg():
    arm = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), gravity=9.81,
                                          structural_damping=(1e-3, 1e-3)))
    sys = fc.linearize(arm, 0.3, 0.2, outputs=fc.design.lqr.DESIGN_OUTPUTS + ("gamma",))
    lqg = fc.design_lqg(sys, fc.design_lqr(sys, sample_time=1e-3).K,
                        sensors=fc.Sensors(), sample_time=1e-3, Qn=1e-3, Rn=1e-8 * np.eye(2))
    lti = lqg.lti(arm)
    assert lti.uses_gravity  # the holding torque and the sag of the reference, as features
    m = fc.Maneuver(start=(0.3, 0.2), end=(0.5, 0.4), duration=0.2, profile="quintic")
    a = fc.simulate(arm, lqg, m, 0.3, backend="scipy")
    b = fc.simulate(arm, lqg, m, 0.3)  # the compiled form is lti's, checked against lqg's own
    assert b.info["backend"] == "compiled"
    assert np.abs(a.x - b.x).max() <= 1e-8 * np.abs(a.x).max()
    fine = fc.FlexibleArm(arm.params.replace(n_elements=(3, 3)))
    with pytest.raises(ParameterError, match="under gravity"):
        lqg.on_arm(fine)


# ------------------------------------------------------------------ filters in series
def _response(sys, hz, dt):
    """The sampled system's frequency response at hz: C (zI - A)^-1 B + D."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    z = np.exp(2j * np.pi * hz * dt)
    return C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D


def test_lowpass_and_notch_have_their_specified_gains():
    T = 1e-3
    lp = fc.lowpass(50.0, 2, sample_time=T)
    nt = fc.notch(120.0, depth=30.0, width=20.0, sample_time=T)
    for f in (lp, nt):
        assert f.input_labels == ["phi", "gamma"] and f.output_labels == ["phi", "gamma"]

    def g(sys, hz):
        return abs(_response(sys, hz, T)[0, 0])

    assert g(lp, 0.01) == pytest.approx(1.0, abs=1e-6)
    assert g(lp, 50.0) == pytest.approx(2 ** -0.5, rel=1e-6)  # -3 dB at the cut-off (prewarped)
    assert g(nt, 120.0) == pytest.approx(10 ** (-30 / 20), rel=1e-6)  # the depth, at f
    assert g(nt, 5.0) == pytest.approx(1.0, abs=1e-2) and g(nt, 400.0) > 0.95
    assert np.all(np.abs(np.linalg.eigvals(nt.A)) < 1)
    with pytest.raises(ParameterError, match="Nyquist"):
        fc.notch(600.0, sample_time=T)


def test_a_filtered_law_is_the_product_and_runs_everywhere(arm, ctrl):
    filt = fc.lowpass(80.0, 2, sample_time=TS)
    law = fc.in_series(filt, ctrl)
    assert law.order == ctrl.order + filt.nstates and law.inputs == ctrl.inputs
    # frequency response of the series law = law(filtered y), per measured channel
    for hz in (1.0, 30.0, 120.0):
        K, F, KF = (_response(s, hz, TS) for s in (ctrl.system, filt, law.system))
        assert np.allclose(KF[:, :2], K[:, :2] @ F, rtol=1e-9, atol=1e-12)
        assert np.allclose(KF[:, 2:], K[:, 2:], rtol=1e-9, atol=1e-12)
    _compare(arm, law)
    fc.analyze(arm, law)  # analysed like any law


def test_a_filter_on_a_signal_the_law_does_not_read_is_refused(ctrl):
    with pytest.raises(ParameterError, match="dphi"):
        fc.in_series(fc.lowpass(50.0, signals=("dphi",), sample_time=TS), ctrl)
    with pytest.raises(ParameterError, match="sample time"):
        fc.in_series(fc.lowpass(50.0, sample_time=1e-3), ctrl)


# ------------------------------------------------ the rigid computed-torque feedforward
def test_feedforward_adds_the_lqrs_computed_torque_to_the_output(arm, ctrl, ctrl_ff):
    rng = np.random.default_rng(4)
    xc = ctrl.initial_state(arm, arm.pose_state()) + 1e-2 * rng.normal(size=ctrl.order + 2)
    x = arm.pose_state(0.2, -0.3) + 1e-3 * rng.normal(size=arm.n_x)
    free = [dataclasses.replace(c, torque_limit=None) for c in (ctrl, ctrl_ff)]
    for r in rng.normal(0, 0.7, size=(5, 6)):
        ff = rigid_feedforward(arm, arm.pose_state(*r[:4]), r[4:])
        assert np.abs(ff).max() > 1e-5
        assert np.allclose(free[1].output(arm, 0.0, xc, x, _ref(r)),
                           free[0].output(arm, 0.0, xc, x, _ref(r)) + ff,
                           rtol=1e-13, atol=1e-15)
        # the state map reads the applied torque, not the feedforward
        tau = np.array([0.1, -0.02])
        assert np.array_equal(free[1].update(arm, 0.0, xc, x, _ref(r), tau),
                              free[0].update(arm, 0.0, xc, x, _ref(r), tau))
    lqr = fc.design_lqr(arm).controller(feedforward="rigid")
    r = rng.normal(0, 0.7, size=6)
    assert np.allclose(reference_feedforward(arm, _ref(r)),
                       lqr.output(arm, 0.0, np.zeros(0), arm.pose_state(*r[:4]), _ref(r))
                       - lqr.u0, rtol=1e-12, atol=1e-15)  # at x = x_ref: the ff alone


def test_feedforward_runs_compiled_as_on_the_scipy_path(arm, ctrl, ctrl_ff):
    law = ctrl_ff.compiled_law(arm)
    assert law.uses_feedforward and not ctrl.compiled_law(arm).uses_feedforward
    with_ff, without = _compare(arm, ctrl_ff), fc.simulate(arm, ctrl, MANEUVER, 0.25)
    assert np.abs(with_ff.tau - without.tau).max() > 1e-3  # the feedforward acts


def test_feedforward_under_gravity_is_at_the_sagging_reference(ctrl_ff):
    heavy = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), gravity=9.81,
                                            structural_damping=(1e-3, 1e-3)))
    r = np.array([0.3, -0.4, 0.5, -0.2, 1.0, 2.0])
    xr = fc.sim.controllers.reference_state(heavy, r[:2], r[2:4])[0]
    sag = rigid_feedforward(heavy, xr, r[4:])
    assert np.abs(sag - rigid_feedforward(heavy, heavy.pose_state(*r[:4]), r[4:])).max() > 0
    assert np.allclose(reference_feedforward(heavy, _ref(r)), sag, rtol=1e-13, atol=0)
    assert fast.supports(ctrl_ff, heavy)  # the compiled kernel's sagging form agrees


def test_feedforward_does_not_change_the_loop(arm, ctrl, ctrl_ff):
    a, b = fc.analyze(arm, ctrl, pose=(0.3, 0.2)), fc.analyze(arm, ctrl_ff, pose=(0.3, 0.2))
    assert np.array_equal(np.sort_complex(a.poles), np.sort_complex(b.poles))
    assert a.disk_margin().alpha == b.disk_margin().alpha and a.verdict == b.verdict


def test_feedforward_gains_file_round_trip_is_exact_and_says_so(arm, ctrl_ff, tmp_path):
    path = fc.save_gains(tmp_path / "lti_ff.json", ctrl_ff, arm=arm)
    g = fc.load_gains(path)
    assert g.controller == ctrl_ff and g.controller.feedforward == "rigid"
    doc = json.loads(path.read_text())
    assert doc["feedforward"]["type"] == "rigid"
    assert "adds it to its torque" in doc["feedforward"]["meaning"]
    assert doc["feedforward"]["constants"] == fc.design.lqr.rigid_feedforward_constants(arm)
    assert "tau_ff" in doc["law"]["summary"]
    # a description written before the option existed loads as the law without it
    d = ctrl_ff.to_dict()
    del d["feedforward"]
    assert fc.LTIController.from_dict(d).feedforward == "none"
    with pytest.raises(ParameterError, match="feedforward"):
        fc.LTIController(ctrl_ff.system, feedforward="computed")


def test_continuous_feedforward_through_gamma_feedthrough_runs_compiled(arm):
    sys = ct.ss(-np.eye(2) * 50, 0.1 * np.ones((2, 4)), 0.1 * np.ones((2, 2)),
                [[-0.5, 0.0, 0.5, 0.0], [0.0, -0.05, -0.05, 0.05]], inputs=INPUTS,
                outputs=["tau1", "tau2"])
    c = fc.LTIController(sys, feedforward="rigid")
    # the loop through gamma scales the feedforward: the compiled form carries it as E Df
    assert not np.allclose(c.compiled_law(arm).Df, np.eye(2))
    _compare(arm, c)
    x = arm.pose_state(0.1, 0.2)
    r = np.array([0.3, 0.1, 0.2, -0.1, 1.0, -2.0])
    tau = c.output(arm, 0.0, np.zeros(2), x, _ref(r))
    y = fc.design.sensors.measurement_function(arm, ("phi", "gamma"))(x, tau)
    v = np.concatenate((y, r[:2]))
    ff = rigid_feedforward(arm, arm.pose_state(*r[:4]), r[4:])
    assert np.allclose(tau, sys.D @ v + ff, rtol=1e-12, atol=1e-14)
    no_gamma = fc.LTIController(ct.ss(sys.A, sys.B[:, [0, 2]], sys.C, sys.D[:, [0, 2]],
                                      inputs=["phi", "phi_ref"], outputs=["tau1", "tau2"]),
                                feedforward="rigid")
    _compare(arm, no_gamma)
