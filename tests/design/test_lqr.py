"""LQR design: Riccati solution, stability at several poses, sampled design, closed loops."""

import control as ct
import numpy as np
import pytest
import scipy.linalg

from flexctl import ArmParameters, DesignError, FlexibleArm, Maneuver, ParameterError, simulate
from flexctl.design.lqr import DESIGN_OUTPUTS, LQRController, LQRWeights, design_lqr
from flexctl.model.linearization import linearize


@pytest.fixture(scope="module")
def arm():
    return FlexibleArm(ArmParameters(n_elements=(3, 3)))


def test_gain_solves_the_riccati_equation(arm):
    d = design_lqr(arm, pose=(0.3, -0.2))
    sys = linearize(arm, 0.3, -0.2, outputs=DESIGN_OUTPUTS)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    S = scipy.linalg.solve_continuous_are(A, B, d.Q, d.R)
    np.testing.assert_allclose(d.S, S, rtol=1e-6, atol=1e-9 * np.abs(S).max())
    # CARE residual: A'S + SA - S B R^-1 B' S + Q = 0, K = R^-1 B' S
    quad = d.S @ B @ np.linalg.solve(d.R, B.T @ d.S)
    res = A.T @ d.S + d.S @ A - quad + d.Q
    # relative to the size of the terms that cancel (|A'S| ~ 1e7 here, 1e3 |Q|), not to |Q|:
    # solvers leave 5e-7 (scipy) to 6e-2 (SLICOT) of absolute residual on this arm
    size = 2 * np.abs(A.T @ d.S).max() + np.abs(quad).max() + np.abs(d.Q).max()
    assert np.abs(res).max() < 1e-8 * size
    np.testing.assert_allclose(d.K, np.linalg.solve(d.R, B.T @ d.S), rtol=1e-8,
                               atol=1e-10 * np.abs(d.K).max())
    assert d.K.shape == (2, arm.n_x) and d.state_labels == arm.state_names


@pytest.mark.parametrize("pose", [(0.0, 0.0), (0.768, 0.384), (0.0, 1.5), (-1.0, 2.5)])
def test_closed_loop_stable_at_several_poses(arm, pose):
    d = design_lqr(arm, pose=pose)
    poles = d.closed_loop().poles()
    assert np.all(poles.real < 0)
    gap = np.abs(poles[:, None] - d.poles[None, :]).min(axis=1)
    assert np.all(gap <= 1e-6 * np.abs(poles))
    assert d.operating_point.pose == pytest.approx(pose)


def test_sampled_design_uses_dlqr_on_zoh_model(arm):
    Ts = 0.005
    d = design_lqr(arm, sample_time=Ts)
    sysd = ct.c2d(linearize(arm, outputs=DESIGN_OUTPUTS), Ts, method="zoh")
    A, B = np.asarray(sysd.A), np.asarray(sysd.B)
    S = scipy.linalg.solve_discrete_are(A, B, d.Q, d.R)
    K = np.linalg.solve(d.R + B.T @ S @ B, B.T @ S @ A)
    np.testing.assert_allclose(d.K, K, rtol=1e-5, atol=1e-8 * np.abs(K).max())
    assert np.all(np.abs(d.poles) < 1.0)
    assert d.controller().sample_time == Ts


def test_integral_action_augments_two_states(arm):
    d = design_lqr(arm, integral=True)
    assert d.Ki.shape == (2, 2) and d.model.nstates == arm.n_x + 2
    assert np.all(d.closed_loop().poles().real < 0)
    c = d.controller()
    assert c.initial_state(arm, arm.pose_state()).shape == (2,)
    assert c.state_feedback(arm) is None


@pytest.mark.parametrize("sample_time", [None, 1e-3])
def test_unweighted_joint_angles_are_refused(arm, sample_time):
    # the tip position alone leaves a combination of the joint angles free at the straight
    # pose (0, 0): refused by the PBH test, not left to the Riccati solver (which fails on one
    # machine and returns a pole at Re s = -6e-6 on another)
    w = LQRWeights(joint_angle=None, deflection=None, joint_rate=None)
    with pytest.raises(DesignError, match=r"mode undetectable: the mode at 0 Hz \(mostly "
                       r"(phi [+-]0\.71, beta [+-]0\.71|beta [+-]0\.71, phi [+-]0\.71)\)"):
        design_lqr(arm, w, sample_time=sample_time)
    # bent, the tip position sees both joint angles: the same weights pass the test (sampled
    # at 1 ms both Riccati solvers then fail on the conditioning, an error of its own)
    d = design_lqr(arm, w, pose=(0.768, 0.384))
    assert np.all(d.poles.real < 0)


def test_detectability_check_tolerance_and_cross_weight():
    from flexctl.design.riccati import check_detectable, undetectable_mode

    # double integrator: position unweighted and the cross weight N cancelling a rate weight
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    assert undetectable_mode(A, np.diag([1.0, 0.0])) is None
    s, v = undetectable_mode(A, np.diag([0.0, 1.0]))
    assert s == 0 and abs(v[0]) == pytest.approx(1.0)
    with pytest.raises(DesignError, match=r"0 Hz \(mostly p \+1\)"):
        check_detectable(A, B, np.diag([0.0, 1.0]), np.eye(1), state_labels=("p", "v"))
    # (p + u)^2: Q - N R^-1 N' = 0 and A - B R^-1 N' an undamped oscillator at 1 rad/s
    with pytest.raises(DesignError, match="the mode at 0.159 Hz"):
        check_detectable(A, B, np.diag([1.0, 0.0]), np.eye(1), np.array([[1.0], [0.0]]))
    # a stable unweighted mode is detectable; an unstable one is not, sampled too
    assert undetectable_mode(np.diag([-1.0, 2.0]), np.diag([0.0, 1.0])) is None
    assert undetectable_mode(np.diag([0.5, 1.01]), np.diag([0.0, 1.0]), sample_time=0.1) is None
    s, _ = undetectable_mode(np.diag([0.5, 1.01]), np.diag([1.0, 0.0]), sample_time=0.1)
    assert s.real == pytest.approx(np.log(1.01) / 0.1)
    # a weak weight (gain 1e-6 of the largest) passes, one below the tolerance does not
    assert undetectable_mode(A, np.diag([1e-12, 1.0])) is None
    assert undetectable_mode(A, np.diag([1e-18, 1.0])) is not None


def test_full_matrix_override_and_shape_check(arm):
    Q = np.eye(arm.n_x)
    d = design_lqr(arm, LQRWeights(Q=Q, R=np.eye(2)))
    np.testing.assert_array_equal(d.Q, Q)
    with pytest.raises(ParameterError, match=r"Q must be \(16, 16\)"):
        design_lqr(arm, LQRWeights(Q=np.eye(4)))
    with pytest.raises(ParameterError, match="R must be"):
        LQRWeights(R=np.eye(3))


def test_state_feedback_matches_output(arm):
    c = design_lqr(arm).controller()
    K, F = c.state_feedback(arm)
    rng = np.random.default_rng(1)
    x = rng.normal(size=arm.n_x) * 0.01
    ref = (np.array([0.2, 0.1]), np.array([0.3, -0.1]), np.zeros(2))
    r = np.concatenate(ref[:2])
    np.testing.assert_allclose(c.output(arm, 0.0, np.zeros(0), x, ref), F @ r - K @ x,
                               rtol=1e-12, atol=1e-14)


def test_regulates_nonlinear_arm_to_target_pose(arm):
    target = (0.4, 0.2)
    for c in (design_lqr(arm).controller(target=target),
              design_lqr(arm, integral=True, sample_time=0.002).controller(target=target)):
        r = simulate(arm, c, Maneuver(profile="step", end=target), 2.5, 5e-3)
        assert r.phi[-1] == pytest.approx(target[0], abs=3e-3)
        assert r.beta[-1] == pytest.approx(target[1], abs=3e-3)
        assert abs(r.tip_deflection[-1]) < 1e-3


def test_tracks_maneuver_with_feedforward(arm):
    c = design_lqr(arm).controller(feedforward="rigid")
    man = Maneuver(duration=1.0)
    r = simulate(arm, c, man, 1.6, 5e-3)
    err = np.abs(np.column_stack((r.phi, r.beta)) - r.theta_ref).max()
    assert err < 0.03
    assert r.phi[-1] == pytest.approx(0.768, abs=2e-3)


def test_dict_round_trip_and_validation(arm):
    c = design_lqr(arm, integral=True).controller(feedforward="rigid", target=(0.1, 0.2))
    assert LQRController.from_dict(c.to_dict()) == c
    bad = c.to_dict()
    bad["gains"]["K"]["data"] = bad["gains"]["K"]["data"][:1]
    with pytest.raises(ParameterError, match="gains.K must be"):
        LQRController.from_dict(bad)
    with pytest.raises(ParameterError, match="feedforward"):
        LQRController(K=c.K, state_labels=c.state_labels, feedforward="model")
    w = LQRWeights(tip_error=0.02, Q=np.eye(3))
    w2 = LQRWeights.from_dict(w.to_dict())
    assert w2.tip_error == 0.02 and np.array_equal(w2.Q, w.Q)


def test_controller_refuses_other_arm(arm):
    c = design_lqr(arm).controller()
    with pytest.raises(ParameterError, match="states"):
        simulate(FlexibleArm(ArmParameters(n_elements=(2, 2))), c, Maneuver(), 0.1)


def _rel(a, b):
    return np.linalg.norm(a - b, 2) / np.linalg.norm(b, 2)


def test_sampled_cost_is_the_continuous_cost_over_one_held_sample(arm):
    """Van Loan's weights against a fine-grid integral, with a held integrator state."""
    from scipy.integrate import simpson

    from flexctl.design.lqr import sampled_weights

    sys = linearize(arm, 0.768, 0.384, outputs=DESIGN_OUTPUTS)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    n, T = arm.n_x, 2e-3
    rng = np.random.default_rng(7)
    M = rng.standard_normal((n + 4, n + 4))
    W = M @ M.T  # any symmetric weight on (x, z, u), cross terms included
    Q, N, R = W[: n + 2, : n + 2], W[: n + 2, n + 2 :], W[n + 2 :, n + 2 :]
    Qd, Rd, Nd = sampled_weights(A, B, Q, R, N, T, held_states=2)
    x0, z, u = rng.standard_normal(n), rng.standard_normal(2), rng.standard_normal(2)
    F = np.zeros((n + 2, n + 2))
    F[:n, :n], F[:n, n:] = A, B
    s = np.linspace(0.0, T, 4001)
    step, xu = scipy.linalg.expm(F * (s[1] - s[0])), [np.concatenate((x0, u))]
    for _ in s[1:]:
        xu.append(step @ xu[-1])  # exact ZOH flow on the fine grid
    xs = np.array(xu)[:, :n]
    v = np.column_stack((xs, np.tile(z, (s.size, 1)), np.tile(u, (s.size, 1))))
    fine = simpson(np.einsum("ti,ij,tj->t", v, W, v), x=s)
    w0 = np.concatenate((x0, z))
    exact = w0 @ Qd @ w0 + 2 * w0 @ Nd @ u + u @ Rd @ u
    assert exact == pytest.approx(fine, rel=1e-7)
    # the held part is weighted exactly T times: R_d = T R when nothing moves
    _, Rd0, _ = sampled_weights(np.zeros((n, n)), B, Q, R, N, T, held_states=2)
    np.testing.assert_allclose(Rd0, T * R + (T**2 / 2) * (B.T @ N[:n] + N[:n].T @ B)
                               + (T**3 / 3) * B.T @ Q[:n, :n] @ B, rtol=1e-9)


def test_both_sampled_costs_converge_to_the_continuous_gain():
    """Table I arm: both costs within 0.2 % of the continuous gain at 1 us, the ~10 % gap at
    0.1 ms is the same for both (the hold, not the weights), and they part from 1 ms on."""
    arm4 = FlexibleArm()
    pose = (0.768, 0.384)
    kc = design_lqr(arm4, pose=pose).K
    K = {(T, c): design_lqr(arm4, pose=pose, sample_time=T, cost=c).K
         for T in (1e-6, 1e-4, 2e-3) for c in ("per-sample", "sampled")}
    for c in ("per-sample", "sampled"):
        assert _rel(K[1e-6, c], kc) < 2e-3
        assert 0.08 < _rel(K[1e-4, c], kc) < 0.12
    assert _rel(K[1e-4, "per-sample"], K[1e-4, "sampled"]) < 1e-2
    assert _rel(K[2e-3, "per-sample"], K[2e-3, "sampled"]) > 0.3
    d = design_lqr(arm4, pose=pose, sample_time=2e-3, cost="sampled", integral=True)
    assert d.cost == "sampled" and d.discrete_weights[0].shape == (arm4.n_x + 2,) * 2
    assert np.all(np.abs(d.poles) < 1)
    with pytest.raises(ParameterError, match="cost"):
        design_lqr(arm4, pose=pose, sample_time=1e-3, cost="integrated")
