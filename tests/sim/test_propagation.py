"""The compiled one-sample flow of the filters equals the NumPy reference."""

import numpy as np
import pytest

import flexctl
from flexctl.errors import ParameterError
from flexctl.model.linearization import linearize_numeric
from flexctl.sim.propagation import ArmFlow

# Every branch of the kernels: damping, friction, gravity and both dynamic tip slopes
RICH = dict(structural_damping=(2e-3, 1e-3), joint_damping=(0.01, 0.02),
            coulomb_friction=(0.01, 0.005), gravity=9.81, joint2_inertia=2e-5,
            payload_inertia=1e-5)


def _rk4(arm, x, tau, dt, steps):
    """Classical RK4 on arm.dynamics, written out independently of flexctl's filters."""
    h = dt / steps
    for _ in range(steps):
        k1 = arm.dynamics(0.0, x, tau)
        k2 = arm.dynamics(0.0, x + 0.5 * h * k1, tau)
        k3 = arm.dynamics(0.0, x + 0.5 * h * k2, tau)
        k4 = arm.dynamics(0.0, x + h * k3, tau)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@pytest.mark.parametrize(("n", "extra", "dt", "steps"), [
    ((2, 2), {}, 5e-4, 3),
    ((3, 1), RICH, 2e-3, 7),
])
def test_batch_of_states_equals_rk4_on_the_model(n, extra, dt, steps):
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=n, **extra))
    rng = np.random.default_rng(sum(n))
    X = arm.pose_state(0.3, -0.2) + 1e-2 * rng.standard_normal((2 * arm.n_x + 1, arm.n_x))
    tau = np.array([0.3, -0.1])
    flow = ArmFlow(arm, dt, steps)
    Y = flow.propagate(X, tau)
    ref = np.array([_rk4(arm, x, tau, dt, steps) for x in X])
    assert np.abs(Y - ref).max() <= 1e-12 * np.abs(ref).max()
    np.testing.assert_array_equal(flow.propagate(X[3], tau), Y[3])  # one state = one row
    # another interval with the same number of steps
    np.testing.assert_allclose(flow.propagate(X[:2], tau, dt=dt / 2),
                               [_rk4(arm, x, tau, dt / 2, steps) for x in X[:2]],
                               rtol=0, atol=1e-12 * np.abs(ref).max())


def test_jacobian_is_the_central_difference_of_linearize_numeric():
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 3), **RICH))
    x = arm.pose_state(0.4, 0.1, 0.5, -0.3)
    x[: arm.n_q - 2] = 3e-3
    tau = np.array([0.05, 0.02])
    A = ArmFlow(arm, 1e-3, 1).jacobian(x, tau)
    ref = np.asarray(linearize_numeric(arm, x, tau, outputs=("phi",)).A)
    nq = arm.n_q
    # the position rows are the same differences of the same numbers: equal to the bit
    np.testing.assert_array_equal(A[:nq], ref[:nq])
    # the acceleration rows differ by the rounding of f (two implementations) over 2 h
    assert np.abs(A - ref).max() <= 1e-8 * np.abs(ref).max()


def test_flow_validates_its_inputs():
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(1, 1)))
    with pytest.raises(ParameterError, match="substeps"):
        ArmFlow(arm, 1e-3, 0)
    with pytest.raises(ParameterError, match="sample_time"):
        ArmFlow(arm, -1e-3, 2)
    flow = ArmFlow(arm, 1e-3, 2)
    with pytest.raises(ParameterError, match="X must have shape"):
        flow.propagate(np.zeros((3, arm.n_x + 1)), np.zeros(2))
    with pytest.raises(ParameterError, match="tau"):
        flow.propagate(np.zeros(arm.n_x), np.zeros(3))
    with pytest.raises(ParameterError, match="out must be"):
        flow.propagate(np.zeros((2, arm.n_x)), np.zeros(2), out=np.zeros((3, arm.n_x)))
    with pytest.raises(ParameterError, match="eps"):
        flow.jacobian(np.zeros(arm.n_x), np.zeros(2), eps=0.0)
