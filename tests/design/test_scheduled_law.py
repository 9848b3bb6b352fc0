"""A gain schedule as one state-space law: every view (compiled run, analysis, gains file,
C code, software in the loop) of LTIController.scheduled, and the scheduled LQR and LQG as
constructors of it."""

import ctypes
import dataclasses
import json

import control as ct
import numpy as np
import pytest

import flexctl as fc
from flexctl.design.lti import LawSchedule
from flexctl.errors import ParameterError
from flexctl.io.sil import check_in_loop, compile_c, find_c_compiler
from flexctl.sim import fast

TS = 2e-3
INPUTS = ["phi", "gamma", "phi_ref", "beta_ref", "tau2_prev"]
POINTS = (-0.2, 0.15, 0.5)
MOVE = fc.Maneuver(start=(0.0, -0.2), end=(0.4, 0.6), duration=0.25)

needs_cc = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler found (cc, gcc "
                                                                 "or clang)")


def _law(seed, order=4, dt=TS, offset=0.0):
    """A seeded random stable law with a PD-like static part and its own constants."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(order, order))
    A *= 0.85 / np.max(np.abs(np.linalg.eigvals(A)))
    B = 0.1 * rng.normal(size=(order, len(INPUTS)))
    C = 0.05 * rng.normal(size=(2, order))
    D = np.zeros((2, len(INPUTS)))
    D[:, :4] = [[-0.5, 0.0, 0.5, 0.0], [0.0, -0.05, -0.05, 0.05]]
    D += 0.02 * rng.normal(size=D.shape)
    sys = ct.ss(A, B, C, D, dt=dt, inputs=INPUTS, outputs=["tau1", "tau2"],
                states=[f"q{i}" for i in range(order)])
    return fc.LTIController(sys, y0=[offset, 0.0], r0=[offset, 0.1], u0=[0.01, -0.02],
                            torque_limit=(0.5, 0.1), state_offset=0.01 * rng.normal(size=order))


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), structural_damping=(1e-3, 1e-3)))


@pytest.fixture(scope="module", params=["inputs", "state"])
def sched(request):
    laws = [_law(s, offset=0.1 * s) for s in (1, 2, 3)]
    if request.param == "inputs":  # on the measured hub angle and the reference
        return fc.LTIController.scheduled(laws, POINTS, {"phi": 1.0, "beta_ref": 0.5})
    return fc.LTIController.scheduled(laws, POINTS, {"q0": 2.0, "q1": -1.0}, reads="state")


def _probe(arm, rng):
    x = arm.pose_state(*rng.normal(0, 0.3, 4)) + 1e-3 * rng.normal(size=arm.n_x)
    ref = tuple(rng.normal(0, 0.3, 2) for _ in range(3))
    return x, ref


def test_at_every_sigma_the_law_is_its_frozen_law_and_at_a_point_the_points_law(arm, sched):
    rng = np.random.default_rng(4)
    for _ in range(20):
        x, ref = _probe(arm, rng)
        xc = sched.initial_state(arm, x) + rng.normal(0, 0.3, sched.order + 2)
        y = sched._read(arm, 0.0, x, xc[-2:])
        sigma = sched._sigma(sched._v(arm, y, ref, prev=xc[-2:], absolute=True), xc)
        frozen = sched.frozen(sigma)
        tau = np.array([0.05, -0.01])
        np.testing.assert_allclose(sched.output(arm, 0.0, xc, x, ref),
                                   frozen.output(arm, 0.0, xc, x, ref), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(sched.update(arm, 0.0, xc, x, ref, tau),
                                   frozen.update(arm, 0.0, xc, x, ref, tau), rtol=1e-12,
                                   atol=1e-15)
    # frozen at a point it is that point's law (its matrices and constants on the inputs)
    for j, p in enumerate(POINTS):
        f, law = sched.frozen(p), sched.schedule.laws[j]
        for a, b in zip(f.matrices, law.matrices):
            np.testing.assert_array_equal(a, b)
        for a, b in zip(f.offsets(), law.offsets()):
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-16)
    # clamped outside the grid, linear inside
    assert np.array_equal(sched.frozen(-5.0).matrices[0], sched.schedule.laws[0].matrices[0])
    mid = sched.frozen(0.5 * (POINTS[1] + POINTS[2])).matrices[1]
    np.testing.assert_allclose(mid, 0.5 * (sched.schedule.laws[1].matrices[1]
                                           + sched.schedule.laws[2].matrices[1]), rtol=1e-14)


def test_compiled_run_is_the_scipy_run_and_the_schedule_moves(arm, sched):
    assert fast.supports(sched, arm)
    ref = fc.simulate(arm, sched, MOVE, 0.3, backend="scipy")
    res = fc.simulate(arm, sched, MOVE, 0.3)
    assert res.info["backend"] == "compiled"
    err = np.abs(res.x - ref.x).max() / np.abs(ref.x).max()
    assert err <= 1e-9, err
    assert np.abs(res.tau - ref.tau).max() <= 1e-9 * np.abs(ref.tau).max()
    # the run crosses grid points: the frozen law of the first point alone runs otherwise
    one = fc.simulate(arm, sched.schedule.laws[0], MOVE, 0.3)
    assert np.abs(one.tau - res.tau).max() > 1e-3 * np.abs(res.tau).max()


def test_a_modal_run_carries_the_schedule_to_the_reduced_coordinates(arm):
    laws = [_law(s, offset=0.1 * s) for s in (1, 2, 3)]
    c = fc.LTIController.scheduled(laws, POINTS, {"phi": 1.0})
    full = fc.simulate(arm, c, MOVE, 0.3)
    modal = fc.simulate(arm, c, MOVE, 0.3, modes=(2, 2))  # every mode of the 2 + 2 arm
    assert modal.info["modes"] is not None
    assert np.abs(modal.tau - full.tau).max() <= 1e-6 * np.abs(full.tau).max()


def test_analyze_freezes_the_schedule_at_the_pose(arm, sched):
    for pose in ((0.0, 0.1), (0.1, 0.4)):  # sigma inside the grid (-0.2, 0.5)
        an = fc.analyze(arm, sched, pose=pose)
        if sched.schedule.reads == "inputs":  # sigma = phi + 0.5 beta_ref at rest there
            sigma = pose[0] + 0.5 * pose[1]
        else:  # q0, q1 estimate no signal of the plant: zero at rest
            sigma = 0.0
        assert sched.schedule.value_at_rest(pose) == pytest.approx(sigma, abs=1e-15)
        want = fc.analyze(arm, sched.frozen(sigma), pose=pose)
        np.testing.assert_allclose(np.sort_complex(an.poles), np.sort_complex(want.poles),
                                   atol=1e-10)
        assert not np.allclose(np.sort_complex(an.poles),  # and the freeze matters
                               np.sort_complex(fc.analyze(arm, sched.frozen(sigma - 0.2),
                                                          pose=pose).poles), atol=1e-6)
    with pytest.raises(ParameterError, match="frozen"):
        sched.linear_law(arm)


def test_gains_file_round_trip_is_exact(arm, sched, tmp_path):
    path = fc.save_gains(tmp_path / "sched.json", sched, arm=arm)
    back = fc.load_gains(path).controller
    assert back == sched and back.schedule is not None
    for a, b in zip(back.schedule.laws, sched.schedule.laws):
        for ma, mb in zip(a.matrices, b.matrices):
            assert np.array_equal(ma, mb)
    x, ref = _probe(arm, np.random.default_rng(1))
    xc = sched.initial_state(arm, x) + 0.1
    assert np.array_equal(back.output(arm, 0.0, xc, x, ref), sched.output(arm, 0.0, xc, x, ref))
    law = json.loads(path.read_text())["law"]
    assert any("(1 - s) M_j + s M_{j+1}" in step for step in law["steps"])


def _c_against_python(arm, sched, tmp_path, name, N):
    """The generated C step against the Python law on random readings: worst relative
    torque error, samples at the limit and the intervals of the grid visited."""
    ex = fc.export_c(sched, tmp_path, name=name, arm=arm)
    cc = compile_c(ex, workdir=tmp_path)
    rng = np.random.default_rng(12)
    ys = rng.normal(0, 0.4, size=(N, 2))
    refs = rng.normal(0, 0.4, size=(N, 6))
    s = np.zeros(ex.state_size)
    p = ctypes.POINTER(ctypes.c_double)
    cc._init(s.ctypes.data_as(p))
    xc = sched.initial_state(arm, arm.pose_state())
    worst, saturated, points = 0.0, 0, set()
    for k in range(N):
        y, r = np.ascontiguousarray(ys[k]), np.ascontiguousarray(refs[k])
        tau_c = np.zeros(2)
        cc._step(s.ctypes.data_as(p), y.ctypes.data_as(p), r.ctypes.data_as(p),
                 tau_c.ctypes.data_as(p))
        # the Python law on the same readings: v from y, the reference and tau_prev
        v = np.concatenate((y, r[:2], xc[-1:]))
        v_abs = v.copy()
        m = sched.schedule.matrices_at(sched._sigma(v_abs, xc))
        points.add(sched.schedule.weights(sched._sigma(v_abs, xc))[0])
        u = m["d0"] + m["C"] @ xc[:4] + m["D"] @ v_abs
        tau = np.clip(u, -sched.limit, sched.limit)
        saturated += int(np.any(tau != u))
        xi = m["A"] @ xc[:4] + m["B"] @ v_abs + m["b0"] + m["W"] @ (u - tau)
        xc = np.concatenate((xi, tau))
        worst = max(worst, np.abs(tau_c - tau).max() / max(1.0, np.abs(tau).max()))
    return worst, saturated, points


@needs_cc
def test_generated_c_is_the_python_law_over_10000_samples(arm, sched, tmp_path):
    worst, saturated, points = _c_against_python(arm, sched, tmp_path, "sched", 10_000)
    assert worst <= 1e-12, worst
    assert saturated > 100 and points == {0, 1, 2}  # the limit and every interval exercised


@needs_cc
def test_generated_c_winds_back_as_any_law_of_the_schedule_does(arm, tmp_path):
    # one law without anti-windup and one winding back with a negative gain only: the C
    # code must keep the term (an entry counts if any law's is nonzero, whatever its sign)
    laws = [_law(s, offset=0.1 * s) for s in (1, 2, 3)]
    W = np.zeros((4, 2))
    W[0, 0], W[2, 1] = -0.5, -0.2
    laws[1] = dataclasses.replace(laws[1], antiwindup=W)
    sched = fc.LTIController.scheduled(laws, POINTS, {"phi": 1.0, "beta_ref": 0.5})
    worst, saturated, points = _c_against_python(arm, sched, tmp_path, "sched_aw", 4_000)
    assert worst <= 1e-12, worst
    assert saturated > 100 and 1 in points
    frozen = sched.frozen(POINTS[1])  # the frozen law winds back too and exports
    assert np.array_equal(frozen.split()["W"], W)
    ex = fc.export_c(frozen, tmp_path, name="frozen_aw", arm=arm)
    assert "u[0] -= tau[0]" in ex.source.read_text()  # the excess it winds back from


@needs_cc
def test_software_in_the_loop_on_the_arm(arm, sched, tmp_path):
    ex = fc.export_c(sched, tmp_path, name="sched_sil", arm=arm)
    report = check_in_loop(arm, compile_c(ex, workdir=tmp_path), MOVE, 0.3, rtol=1e-9)
    assert report["samples"] == 150 and report["max_rel"] <= 1e-12, report


def test_scheduled_lqr_is_its_state_space_form_and_exports(arm, tmp_path):
    plain = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2)))
    c = fc.design_lqr(plain, schedule=(0.0, 0.4, 0.8), sample_time=TS).controller()
    law = c.lti(plain)
    assert law.schedule.name == "theta2" and law.schedule.points.tolist() == [0.0, 0.4, 0.8]
    rng = np.random.default_rng(2)
    for _ in range(10):
        x, ref = _probe(plain, rng)
        np.testing.assert_allclose(law.output(plain, 0.0, np.zeros(0), x, ref),
                                   c.output(plain, 0.0, np.zeros(0), x, ref), rtol=1e-12,
                                   atol=1e-14)
    if find_c_compiler() is not None:
        ex = fc.export_c(c, tmp_path, name="lqr_sched", arm=plain)
        report = check_in_loop(plain, compile_c(ex, workdir=tmp_path),
                               fc.Maneuver(end=(0.5, 1.0), duration=0.3), 0.4, rtol=1e-9)
        assert report["max_rel"] <= 1e-12, report


@pytest.mark.parametrize("bad, match", [
    (dict(points=(0.0,)), "at least two"),
    (dict(points=(0.0, 0.0, 1.0)), "increasing"),
    (dict(variable={"gamma": 1.0}), "do not depend on the torque"),
    (dict(variable={"nope": 1.0}), "not among"),
    (dict(variable={}), "coefficients"),
    (dict(reads="both"), "reads"),
])
def test_bad_schedules_are_refused_with_the_reason(bad, match):
    laws = [_law(s) for s in (1, 2, 3)]
    args = dict(points=POINTS, variable={"phi": 1.0}, laws=laws)
    args.update(bad)
    if len(args["points"]) != 3:
        args["laws"] = laws[:len(args["points"])] or laws[:1]
    with pytest.raises(ParameterError, match=match):
        LawSchedule(**args)


def test_laws_of_different_signals_are_refused():
    a = _law(1)
    b = fc.LTIController(ct.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)),
                               np.zeros((2, 2)), dt=TS, inputs=["phi", "phi_ref"],
                               outputs=["tau1", "tau2"]))
    with pytest.raises(ParameterError, match="share inputs"):
        fc.LTIController.scheduled([a, b], (0.0, 1.0), {"phi": 1.0})


def test_the_frozen_law_starts_as_the_schedule_does(arm):
    rng = np.random.default_rng(5)
    # (u0 = 0: the frozen law is on absolute inputs, so it reads gamma at zero torque)
    laws = [dataclasses.replace(_law(s, offset=0.1 * s), initial_map=rng.normal(size=(4, 2)),
                                initial_offset=rng.normal(size=4), u0=None) for s in (1, 2, 3)]
    sched = fc.LTIController.scheduled(laws, POINTS, {"phi": 1.0})
    x = arm.pose_state(0.2, -0.1)
    want = sched.initial_state(arm, x)[:4]
    assert np.any(want)
    for sigma in (POINTS[0], 0.3, 2.0):
        np.testing.assert_allclose(sched.frozen(sigma).initial_state(arm, x)[:4], want,
                                   rtol=1e-14, atol=1e-15)


def test_a_continuous_schedule_compiles_only_where_its_laws_solve_the_same_loop():
    # the motor PD solves its loop through gamma's dependence on tau2; laws with another
    # kp2 solve another loop, whose blend is not the blended law's solution: scipy path
    from flexctl.design.lti import pd_lti

    arm = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2)))
    pds = [fc.PD(kp=(1.5, kp2), kd=(0.3, 0.03), joint2="motor") for kp2 in (0.15, 0.25)]
    other = fc.LTIController.scheduled([pd_lti(c) for c in pds], (0.1, 0.3), {"phi_ref": 1.0})
    assert other.compiled_law(arm) is None and not fast.supports(other, arm)
    same = [fc.PD(kp=(kp1, 0.2), kd=(0.3, 0.03), joint2="motor") for kp1 in (1.2, 1.8)]
    sched = fc.LTIController.scheduled([pd_lti(c) for c in same], (0.1, 0.3), {"phi_ref": 1.0})
    assert fast.supports(sched, arm)
    move = fc.Maneuver(end=(0.4, 0.2), duration=0.2)
    a = fc.simulate(arm, sched, move, 0.25)
    b = fc.simulate(arm, sched, move, 0.25, backend="scipy")
    assert a.info["backend"] == "compiled"
    assert np.abs(a.tau - b.tau).max() <= 1e-6 * np.abs(b.tau).max()


def test_a_replaced_limit_or_sensors_reaches_every_law(arm, sched):
    lower = dataclasses.replace(sched, torque_limit=(0.3, 0.05))
    assert all(np.array_equal(w.limit, [0.3, 0.05]) for w in lower.schedule.laws)
    assert fast.supports(lower, arm)
    np.testing.assert_array_equal(lower.compiled_law(arm).limit, [0.3, 0.05])


def test_schedules_refuse_delay_tip_position_and_a_bad_variable():
    from flexctl.design.lti import delayed_lti
    from flexctl.sim.linear import interval_weights

    laws = [_law(s) for s in (1, 2, 3)]
    sched = fc.LTIController.scheduled(laws, POINTS, {"phi": 1.0})
    with pytest.raises(ParameterError, match="delayed gain schedule"):
        delayed_lti(sched, 1)
    with pytest.raises(ParameterError, match="coefficients"):
        fc.LTIController.scheduled(laws, POINTS, "theta2")
    tip = [fc.LTIController(ct.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)),
                                  [[-k, k], [0.0, 0.0]], dt=TS, inputs=["tip_x", "phi_ref"],
                                  outputs=["tau1", "tau2"])) for k in (1.0, 2.0)]
    with pytest.raises(ParameterError, match="tip_x.*depends on the arm"):
        fc.LTIController.scheduled(tip, (0.0, 1.0), {"tip_x": 1.0})
    assert interval_weights(np.array(POINTS), float("nan")) == (0, 0, 0.0)
