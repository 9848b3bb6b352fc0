"""Closed-loop runs of arms with tip inertias, friction and gravity."""

import numpy as np
import pytest

from flexctl import PD, ArmParameters, FlexibleArm, Maneuver, ParameterError, design_lqr, simulate
from flexctl.model.linearization import linearize
from flexctl.model.statics import equilibrium

REAL = dict(n_elements=(2, 2), joint2_inertia=2e-3, payload_inertia=3e-4,
            coulomb_friction=(0.02, 0.01), joint_damping=(3e-3, 1e-3))
SHORT = Maneuver(start=(0.0, 0.0), end=(0.3, 0.2), duration=0.2)


def test_compiled_path_agrees_with_scipy_for_inertias_and_friction():
    arm = FlexibleArm(ArmParameters(**REAL))
    pd = PD(kp=(2.0, 0.5), kd=(0.3, 0.05), joint2="motor")
    runs = [simulate(arm, pd, SHORT, 0.15, 5e-3, backend=b, rtol=1e-8, atol=1e-10)
            for b in ("compiled", "scipy")]
    assert runs[0].info["backend"] == "compiled"
    np.testing.assert_allclose(runs[0].x, runs[1].x, atol=1e-7)
    red = simulate(arm, pd, SHORT, 0.15, 5e-3, modes=(3, 3))  # every mode kept: same physics
    np.testing.assert_allclose(red.x, runs[1].x, atol=1e-5)


def test_motor_pd_needs_no_algebraic_solve_with_a_housing_inertia():
    arm = FlexibleArm(ArmParameters(**REAL))
    K, F = PD(kp=(2.0, 0.5), kd=(0.3, 0.05), joint2="motor").state_feedback(arm)
    np.testing.assert_array_equal(K[1, : arm.n_q], 0.5 * arm.input_matrix[:, 1])
    np.testing.assert_array_equal(F[1], [-0.5, 0.5, -0.05, 0.05])


@pytest.fixture(scope="module")
def vertical():
    return FlexibleArm(ArmParameters(n_elements=(2, 2), gravity=9.81, joint2_inertia=1e-3,
                                     structural_damping=2e-3))


def test_gravity_arm_starts_and_stays_in_equilibrium(vertical):
    pose = (0.5, -0.2)
    hold = Maneuver(start=pose, end=pose, duration=0.1)
    eq = equilibrium(vertical, pose)
    lqr = design_lqr(linearize(vertical, *pose)).controller()
    for ctrl in (PD(), PD(joint2="motor"), lqr):
        res = simulate(vertical, ctrl, hold, 0.1, 0.05)
        np.testing.assert_array_equal(res.x[0], eq.x0)
        np.testing.assert_allclose(res.x, np.broadcast_to(eq.x0, res.x.shape), atol=1e-7)
        np.testing.assert_allclose(res.tau[0], eq.u0, rtol=1e-9)
        assert res.info.get("backend") == "compiled"


def test_gravity_maneuver_converges_to_the_target_equilibrium(vertical):
    """An LQR moves the arm to the target and holds it there in the deflected equilibrium."""
    man = Maneuver(start=(0.0, 0.0), end=(0.4, 0.6), duration=0.3)
    lqr = design_lqr(linearize(vertical, *man.end)).controller()
    res = simulate(vertical, lqr, man, 1.0, 0.25)
    eq = equilibrium(vertical, man.end)
    err = np.abs(res.x - eq.x0).max(axis=1)
    assert np.all(np.diff(err[1:]) < 0) and err[-1] < 0.05 * err[1]
    np.testing.assert_allclose(res.tau[-1], eq.u0, rtol=2e-2)
    nf = vertical.n_flex  # the deflection is the target's static sag, not zero
    assert np.abs(res.x[-1, :nf] - eq.x0[:nf]).max() < 0.1 * np.abs(eq.x0[:nf]).max()


def test_modes_refuse_gravity(vertical):
    with pytest.raises(ParameterError, match="gravity"):
        simulate(vertical, PD(), SHORT, 0.1, modes=1)
