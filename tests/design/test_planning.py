"""plan_maneuver: minimum time against the bang-bang closed form, the plan at rest at its end,
the limit kept, and the tracked plan on the nonlinear arm."""

import numpy as np
import pytest
import scipy.signal

import flexctl
from flexctl.design.planning import minimum_time

END = (0.768, 0.384)


@pytest.mark.parametrize("d, a", [(0.768, 2.0), (0.3, 0.5)])
def test_minimum_time_of_a_double_integrator(d, a):
    """Rest to rest over d with |acceleration| <= a: bang-bang, T = 2 sqrt(d / a)."""
    h = 1e-3
    Ac = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0.0]])
    Bc = np.vstack((np.zeros((2, 2)), np.eye(2)))
    A, B, *_ = scipy.signal.cont2discrete((Ac, Bc, np.eye(4), np.zeros((4, 2))), h)
    e0 = np.array([-d, 0.0, 0.0, 0.0])
    n = minimum_time(A, B, e0, np.array([a, a]), h)
    T = 2 * np.sqrt(d / a)
    assert T - h <= n * h <= T + 2 * h  # the held torque switches on the sample grid


@pytest.fixture(scope="module")
def planned():
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=2))
    return arm, *flexctl.plan_maneuver(arm, (0.0, 0.0), END, torque_limit=0.03)


def test_plan_is_at_rest_and_within_the_limit(planned):
    arm, plan, tracker, report = planned
    assert isinstance(plan, flexctl.Maneuver) and not plan.compiled
    np.testing.assert_allclose(plan.states[-1], arm.pose_state(*END), atol=1e-9)
    np.testing.assert_allclose(plan.states[0], arm.pose_state(0.0, 0.0), atol=1e-12)
    assert np.all(np.abs(plan.torque) <= 0.9 * 0.03 + 1e-15)
    assert report["rigid_minimum_time_s"] == plan.rigid_minimum_time
    # with 90 % of the limit the flexible arm cannot beat the rigid one at the full limit
    assert plan.duration >= plan.rigid_minimum_time / np.sqrt(0.9) - 2 * plan.sample_time
    assert plan.duration <= 1.2 * plan.rigid_minimum_time
    th, dth, _ = plan(np.arange(plan.n_intervals + 1) * plan.sample_time)
    np.testing.assert_allclose(th, plan.states[:, [arm.i_phi, arm.i_beta]], atol=1e-12)
    assert np.all(plan(plan.t_end + 0.5)[1] == 0) and tuple(plan(plan.t_end + 0.5)[0]) == END


def test_tracked_plan_settles_on_the_nonlinear_arm(planned):
    arm, plan, tracker, report = planned
    res = flexctl.simulate(arm, tracker, plan, plan.t_end + 0.3, dt_out=2e-3, torque_limit=0.03)
    err = np.linalg.norm(res.tip - arm.rigid_tip_position(*END), axis=1)
    assert err[res.t >= plan.t_end - 1e-9].max() <= 1e-3
    with pytest.raises(flexctl.ParameterError, match="compiled"):
        flexctl.simulate(arm, flexctl.PD(), plan, 0.1, backend="compiled")


def test_validation():
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=2))
    with pytest.raises(flexctl.ParameterError, match="margin"):
        flexctl.plan_maneuver(arm, (0, 0), END, torque_limit=0.03, margin=1.5)
    with pytest.raises(flexctl.ParameterError, match="torque_limit"):
        flexctl.plan_maneuver(arm, (0, 0), END, torque_limit=-0.03)


def test_minimum_time_ignores_a_wrong_lower_bound():
    h = 1e-3
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([[0.5 * h * h, 0.0], [h, 0.0]])
    e0 = np.array([-0.3, 0.0])
    lim = np.array([0.5, 0.5])
    n = minimum_time(A, B, e0, lim, h)
    assert minimum_time(A, B, e0, lim, h, lower=n + 50) == n
    assert minimum_time(A, B, e0, lim, h, lower=n) == n
