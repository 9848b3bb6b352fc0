"""Gain-scheduled LQR: grid designs, interpolation, python-control, stability, the large move."""

import numpy as np
import pytest

from flexctl import (
    ArmParameters,
    DesignError,
    FlexibleArm,
    Maneuver,
    ParameterError,
    analyze,
    load_gains,
    save_gains,
    simulate,
)
from flexctl.design.lqr import design_lqr
from flexctl.design.scheduling import ScheduledLQRController, ScheduledLQRDesign
from flexctl.sim.comparison import metrics

GRID = np.linspace(0.0, 2.5, 4)


@pytest.fixture(scope="module")
def arm():
    return FlexibleArm(ArmParameters(n_elements=(2, 2)))


@pytest.fixture(scope="module")
def sched(arm):
    return design_lqr(arm, schedule=GRID)


def _state(arm, rng, theta2):
    x = 1e-3 * rng.standard_normal(arm.n_x)
    x[arm.i_phi] = 0.3
    x[arm.i_beta] = 0.3 + theta2
    return x


def test_grid_gains_are_the_fixed_designs_and_phi_does_not_matter(arm, sched):
    assert isinstance(sched, ScheduledLQRDesign) and sched.gains.shape == (4, 2, arm.n_x)
    for th, K in zip(GRID, sched.gains):
        np.testing.assert_allclose(K, design_lqr(arm, pose=(0.0, th)).K, rtol=1e-12)
        # invariance: the same joint-2 angle at another hub angle gives the same gain
        K_rot = design_lqr(arm, pose=(0.9, 0.9 + th)).K
        np.testing.assert_allclose(K_rot, K, rtol=1e-6, atol=1e-8 * np.abs(K).max())
    # the gains do change across the workspace, which is why one schedules them
    assert np.abs(sched.gains[-1] - sched.gains[0]).max() > 0.1 * np.abs(sched.gains[0]).max()


def test_interpolation_is_linear_in_the_measured_angle_and_clamped(arm, sched):
    G = sched.gains
    mid = 0.5 * (GRID[1] + GRID[2])
    np.testing.assert_allclose(sched.gain(mid), 0.5 * (G[1] + G[2]), rtol=1e-14)
    q = GRID[0] + 0.25 * (GRID[1] - GRID[0])
    np.testing.assert_allclose(sched.gain(q), 0.75 * G[0] + 0.25 * G[1], rtol=1e-14)
    np.testing.assert_array_equal(sched.gain(-1.0), G[0])
    np.testing.assert_array_equal(sched.gain(4.0), G[-1])
    c = sched.controller()
    rng = np.random.default_rng(3)
    ref = (np.array([0.3, 1.2]), np.array([0.1, -0.2]), np.zeros(2))
    xr = arm.pose_state(0.3, 1.2, 0.1, -0.2)
    for th in (0.1, mid, 3.0):
        x = _state(arm, rng, th)
        np.testing.assert_allclose(c.output(arm, 0.0, np.zeros(0), x, ref),
                                   -sched.gain(th) @ (x - xr), rtol=1e-12)
    assert c.state_feedback(arm) is None  # not static: its compiled form carries the grid


def test_same_controller_as_python_control_gain_scheduling(arm, sched):
    ctrl, clsys = sched.statefbk_iosystem(arm)
    c = sched.controller()
    rng = np.random.default_rng(7)
    n = arm.n_x
    assert ctrl.ninputs == 2 * n + 3 and list(ctrl.output_labels) == ["tau1", "tau2"]
    for th in (-0.4, 0.3, 1.0, 2.2, 2.9):  # inside the grid and beyond both ends
        x = _state(arm, rng, th)
        xd = arm.pose_state(0.3, 0.25 + th, 0.2, -0.1)
        u = np.concatenate((xd, np.zeros(2), [x[arm.i_beta] - x[arm.i_phi]], x))
        ref = ((xd[arm.i_phi], xd[arm.i_beta]), (xd[arm.n_q + arm.i_phi],
                                                xd[arm.n_q + arm.i_beta]), np.zeros(2))
        ref = tuple(np.asarray(r, dtype=float) for r in ref)
        np.testing.assert_allclose(ctrl.output(0.0, [], u),
                                   c.output(arm, 0.0, np.zeros(0), x, ref), rtol=1e-10)


def test_scheduled_lqr_is_stable_along_the_whole_maneuver(arm, sched):
    # frozen linear closed loop at every grid pose and between them (interpolated gain)
    assert np.all(sched.check_stability(arm) < 0)
    fine = np.linspace(GRID[0], GRID[-1], 26)
    worst = sched.check_stability(arm, fine)
    assert np.all(worst < 0)
    # at the grid poses these are the fixed designs' own closed loops
    for d, w in zip(sched.designs, sched.check_stability(arm, GRID)):
        assert w == pytest.approx(np.max(d.poles.real), rel=1e-6)
    sampled = design_lqr(arm, schedule=GRID[:2], sample_time=2e-3)
    assert np.all(sampled.check_stability(arm) < 1)
    # the same verdict from flexctl.analyze, on the law frozen at each pose
    c = sched.controller()
    for th in np.concatenate((GRID, 0.5 * (GRID[1:] + GRID[:-1]))):
        an = analyze(arm, c.frozen(th), pose=(0.0, th))
        assert an.stable, th
        np.testing.assert_allclose(np.max(an.poles.real), sched.check_stability(arm, [th])[0],
                                   rtol=1e-6)


def test_scheduled_lqr_no_worse_than_fixed_on_the_large_maneuver(arm, sched):
    man = Maneuver(start=(0.0, 0.0), end=(0.0, 2.5), duration=0.8)
    fixed = design_lqr(arm, pose=man.start).controller()
    r_fix = simulate(arm, fixed, man, 1.5, 5e-3)
    r_sch = simulate(arm, sched.controller(), man, 1.5, 5e-3)
    m_fix, m_sch = (metrics(r, residual_window=0.7) for r in (r_fix, r_sch))
    assert m_sch["residual_tip_rms_m"] <= 1.02 * m_fix["residual_tip_rms_m"]
    assert m_sch["settling_time_s"] <= m_fix["settling_time_s"]
    np.testing.assert_allclose(r_sch.x[-1, [arm.i_phi, arm.i_beta]], man.end, atol=2e-3)


def test_gains_file_stores_the_schedule(arm, sched, tmp_path):
    c = sched.controller(feedforward="rigid")
    path = save_gains(tmp_path / "sched.json", c, arm=arm, weights=sched.weights)
    gf = load_gains(path)
    assert gf.kind == "lqr_scheduled" and gf.controller == c
    np.testing.assert_array_equal(gf.controller.points, GRID)
    assert set(gf.gains) == {f"K_{j}" for j in range(GRID.size)}
    assert ScheduledLQRController.from_dict(c.to_dict()) == c


def test_bad_schedules_are_refused(arm):
    with pytest.raises(ParameterError, match="increasing"):
        design_lqr(arm, schedule=[0.0, 1.0, 0.5])
    with pytest.raises(ParameterError, match="at least two"):
        design_lqr(arm, schedule=[1.0])
    with pytest.raises(ParameterError, match="integral"):
        design_lqr(arm, schedule=GRID, integral=True)
    with pytest.raises(ParameterError, match="FlexibleArm"):
        design_lqr(arm.linearize(), schedule=GRID)
    assert issubclass(DesignError, ValueError)


@pytest.fixture(scope="module")
def sched_lqg(arm):
    from flexctl.demo import DEMO_SENSORS
    from flexctl.design.scheduling import design_scheduled_lqg

    return design_scheduled_lqg(arm, schedule=GRID, sensors=DEMO_SENSORS, sample_time=2e-3,
                                Qn=1e-3)


def test_scheduled_lqg_is_the_grid_design_on_the_grid(arm, sched_lqg):
    rng = np.random.default_rng(11)
    ref = (np.array([0.3, 1.2]), np.array([0.1, -0.2]), np.zeros(2))
    for j in (0, 2):
        grid_lqg = sched_lqg.controllers[j]
        x = _state(arm, rng, GRID[j])
        xc = grid_lqg.initial_state(arm, x)
        xc[: arm.n_x] = x + 1e-4 * rng.standard_normal(arm.n_x)
        xc[arm.i_beta] = xc[arm.i_phi] + GRID[j]  # the estimate sits on the grid angle
        tau_s, tau_g = (c.output(arm, 0.01, xc, x, ref) for c in (sched_lqg, grid_lqg))
        np.testing.assert_allclose(tau_s, tau_g, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(sched_lqg.update(arm, 0.01, xc, x, ref, tau_g),
                                   grid_lqg.update(arm, 0.01, xc, x, ref, tau_g),
                                   rtol=1e-12, atol=1e-15)
    # between grid points every matrix of the law is the same blend of its neighbours
    law = sched_lqg.lti()
    mid = law.frozen(0.5 * (GRID[0] + GRID[1]))
    a, b = (w.matrices for w in law.schedule.laws[:2])
    for got, ma, mb in zip(mid.matrices, a, b):
        np.testing.assert_allclose(got, 0.5 * (ma + mb), rtol=1e-12, atol=1e-15)
    d0 = [w.offsets()[0] for w in law.schedule.laws[:2]]
    np.testing.assert_allclose(mid.offsets()[0], 0.5 * (d0[0] + d0[1]), rtol=1e-12, atol=1e-15)
    # and its estimator's poles at a grid angle are the grid design's
    np.testing.assert_allclose(np.sort_complex(sched_lqg.estimator_poles(GRID[1])),
                               np.sort_complex(sched_lqg.controllers[1].observer.poles),
                               rtol=1e-9, atol=1e-12)


def test_scheduled_lqg_estimator_stable_along_the_maneuver(sched_lqg):
    for th in np.linspace(GRID[0], GRID[-1], 11):
        assert np.max(np.abs(sched_lqg.estimator_poles(th))) < 1.0


def test_scheduled_lqg_gains_file(arm, sched_lqg, tmp_path):
    from flexctl.design.scheduling import ScheduledLQGController

    assert ScheduledLQGController.from_dict(sched_lqg.to_dict()) == sched_lqg
    gf = load_gains(save_gains(tmp_path / "lqg_sched.json", sched_lqg, arm=arm))
    assert gf.kind == "lqg_scheduled" and gf.controller == sched_lqg
    np.testing.assert_array_equal(gf.controller.points, GRID)


def test_scheduled_designs_refuse_an_arm_under_gravity():
    from flexctl import ArmParameters, FlexibleArm, ParameterError
    from flexctl.design.scheduling import design_scheduled_lqg, design_scheduled_lqr

    vertical = FlexibleArm(ArmParameters(n_elements=(2, 2), gravity=9.81))
    for design in (design_scheduled_lqr, design_scheduled_lqg):
        with pytest.raises(ParameterError, match="gravity"):
            design(vertical, schedule=(0.0, 0.5))


def test_unstable_ranges_between_the_points_of_a_coarse_schedule_are_found():
    # five points over a full turn on the 4+4 arm: the grid and its midpoints are stable,
    # yet whole ranges of the angle between them are not (a 324 Hz mode grows)
    arm44 = FlexibleArm(ArmParameters())
    coarse = design_lqr(arm44, schedule=np.linspace(-np.pi, np.pi, 5))
    assert np.all(coarse.check_stability(arm44) < 0)
    r = coarse.stability_over(arm44, (0.0, np.pi), margin=0.0, resolution=1e-5)
    assert not r.stable
    (lo, hi), = r.unstable
    # a dense scan agrees: unstable inside, stable outside, the ends where it changes
    th = np.linspace(0.7, 1.3, 601)
    w = coarse.check_stability(arm44, th)
    inside = (th > lo + 1e-4) & (th < hi - 1e-4)
    outside = (th < lo - 1e-4) | (th > hi + 1e-4)
    assert np.all(w[inside] > 0) and np.all(w[outside] < 0)
    assert 0.80 < lo < 0.83 and 1.15 < hi < 1.18
    assert np.max(w) == pytest.approx(r.worst[1], rel=0.05)
    # with the default damping margin the ranges only grow
    strict = coarse.stability_over(arm44, (0.0, np.pi))
    (slo, shi), = strict.unstable
    assert slo < lo and shi > hi


def test_analyze_freezes_the_scheduled_lqg_at_the_poses_joint_angle(arm, sched_lqg):
    law = sched_lqg.lti()
    for th in (GRID[0], 0.5 * (GRID[0] + GRID[1])):
        pose = (0.2, 0.2 + th)
        assert law.schedule.value_at_rest(pose) == pytest.approx(th, abs=1e-15)
        an = analyze(arm, sched_lqg, pose=pose)
        want = analyze(arm, law.frozen(th), pose=pose)
        np.testing.assert_allclose(np.sort_complex(an.poles), np.sort_complex(want.poles),
                                   atol=1e-10)
    # at a grid angle the frozen law is that grid design's
    grid = analyze(arm, sched_lqg.controllers[0], pose=(0.0, GRID[0]))
    np.testing.assert_allclose(np.sort_complex(analyze(arm, sched_lqg, pose=(0.0, GRID[0])).poles),
                               np.sort_complex(grid.poles), atol=1e-8)
