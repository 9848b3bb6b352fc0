"""The compiled kernels and closed loop equal the NumPy reference model."""

import warnings

import numpy as np
import pytest

import flexctl
from flexctl.sim import fast, loop
from flexctl.sim.controllers import Controller

SHAPES = [(1, 1), (1, 3), (3, 1), (4, 4), (6, 5)]


def _arm(nm, damped):
    extra = dict(structural_damping=(2e-3, 1e-3), joint_damping=(0.01, 0.02)) if damped else {}
    return flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=nm, **extra))


def _state(arm, rng):
    q = 0.02 * rng.normal(size=arm.n_q)
    q[-2:] = rng.uniform(-3, 3, size=2)
    return q, rng.normal(size=arm.n_q)


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("damped", [False, True])
@pytest.mark.parametrize("nm", SHAPES)
def test_kernels_equal_model(nm, damped):
    rng = np.random.default_rng(sum(nm) + damped)
    arm = _arm(nm, damped)
    for _ in range(5):
        q, dq = _state(arm, rng)
        tau, rhs = rng.normal(size=2), rng.normal(size=arm.n_q)
        assert _rel(fast.velocity_terms(arm, q, dq), arm.velocity_terms(q, dq)) < 1e-12
        assert _rel(fast.solve_mass(arm, q, rhs), arm.solve_mass(q, rhs)) < 1e-12
        assert _rel(fast.accelerations(arm, q, dq, tau), arm.accelerations(q, dq, tau)) < 1e-12
        # and the reference solve really inverts the dense mass matrix
        M = arm.mass_matrix(q)
        assert _rel(M @ fast.solve_mass(arm, q, rhs), rhs) < 1e-10


class _Feedback(Controller):
    """Static state feedback with gains on every state, as an LQR would have."""

    def __init__(self, K, F, sample_time=None):
        self.K, self.F, self.sample_time = K, F, sample_time

    def output(self, arm, t, xc, x, ref):
        return self.F @ np.concatenate((ref[0], ref[1])) - self.K @ x

    def state_feedback(self, arm):
        return self.K, self.F


def _pd_like(arm, rng):
    K, F = flexctl.PD().state_feedback(arm)
    K = K.copy()
    K[:, : arm.n + arm.m] = 0.5 * rng.normal(size=(2, arm.n + arm.m))  # deflection feedback
    return _Feedback(K, F)


def _compare(arm, ctrl, man, t_final, **kw):
    ref = flexctl.simulate(arm, ctrl, man, t_final, 2e-3, backend="scipy", **kw)
    assert ref.info["backend"] == "scipy"
    out = fast.simulate_fast(arm, ctrl, man, t_final, 2e-3, **kw)
    assert out.x.shape == ref.x.shape and out.tau.shape == ref.tau.shape
    np.testing.assert_allclose(out.t, ref.t)
    scale = np.abs(ref.x).max(axis=0) + 1e-9
    assert np.max(np.abs(out.x - ref.x) / scale) < 1e-6
    assert np.abs(out.tau - ref.tau).max() < 1e-6 * np.abs(ref.tau).max()
    np.testing.assert_allclose(out.theta_ref, ref.theta_ref)
    assert abs(out.nfev - ref.nfev) <= 0.01 * ref.nfev  # same step-size control as RK45
    assert out.info["backend"] == "compiled"
    assert out.info.keys() == ref.info.keys()  # one record of the run, whichever backend
    assert out.info["method"] == ref.info["method"] and out.info["modes"] is ref.info["modes"]
    return ref, out


def test_step_pd_matches_simulate():
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 3)))
    _compare(arm, flexctl.PD(), flexctl.Maneuver(profile="step"), 0.15)


def test_quintic_damped_feedback_with_limit_matches_simulate():
    rng = np.random.default_rng(3)
    arm = _arm((3, 2), True)
    man = flexctl.Maneuver(profile="quintic", duration=0.1, t_start=0.02, start=(0.1, -0.2))
    ref, _ = _compare(arm, _pd_like(arm, rng), man, 0.2, torque_limit=(0.3, 0.05))
    assert np.abs(ref.tau[:, 1]).max() == pytest.approx(0.05)  # the limit was active


def test_cubic_from_deformed_state_matches_simulate():
    arm = _arm((2, 2), False)
    x0 = arm.pose_state(0.2, 0.5, 0.1, -0.3)
    x0[: arm.n + arm.m] = [1e-3, 2e-3, -1e-3, 3e-3]
    man = flexctl.Maneuver(profile="cubic", duration=0.1, start=(0.2, 0.5))
    _compare(arm, flexctl.PD(kp=(1.0, 0.2), kd=(0.1, 0.02)), man, 0.15, x0=x0, max_step=1e-3)


def test_sampled_pd_matches_simulate():
    arm = _arm((2, 2), True)
    ctrl = flexctl.PD(sample_time=5e-3)
    ref, out = _compare(arm, ctrl, flexctl.Maneuver(profile="step"), 0.0625)
    # zero-order hold: the torque is constant within a sample
    assert np.all(out.tau[1:3] == out.tau[0])


def test_rejects_dynamic_controller_and_bad_arguments():
    class Dynamic(Controller):
        def output(self, arm, t, xc, x, ref):
            return np.zeros(2)

    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=2))
    man = flexctl.Maneuver()
    assert not fast.supports(Dynamic())
    assert fast.supports(flexctl.PD(), arm)
    with pytest.raises(flexctl.ParameterError, match="state-feedback"):
        fast.simulate_fast(arm, Dynamic(), man, 0.1)
    with pytest.raises(flexctl.ParameterError, match="t_final"):
        fast.simulate_fast(arm, flexctl.PD(), man, -1.0)
    with pytest.raises(flexctl.ParameterError, match="torque_limit"):
        fast.simulate_fast(arm, flexctl.PD(), man, 0.1, torque_limit=0.0)
    with pytest.raises(flexctl.ParameterError, match="x0"):
        fast.simulate_fast(arm, flexctl.PD(), man, 0.1, x0=np.zeros(3))
    with pytest.raises(flexctl.ParameterError, match="modes"):
        fast.simulate_fast(arm, flexctl.PD(), man, 0.1, modes=0)


def test_failure_is_reported():
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=2))
    huge = flexctl.PD(kp=(1e12, 1e12), kd=(0.0, 0.0))  # ill-posed: absurd stiffness
    with pytest.raises(flexctl.SimulationError, match="failed"):
        fast.simulate_fast(arm, huge, flexctl.Maneuver(profile="step"), 0.05, atol=1e-300,
                           rtol=1e-16)


def test_benchmark_baseline_is_the_same_model():
    """The benchmarks' yardstick (node Jacobians, dense solve) equals the model."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    from baseline import BaselineArm

    rng = np.random.default_rng(11)
    arm = _arm((3, 2), True)
    base = BaselineArm(arm)
    q, dq = _state(arm, rng)
    tau = rng.normal(size=2)
    M, h = base.mass_and_velocity_terms(q, dq)
    assert _rel(M, arm.mass_matrix(q)) < 1e-12
    assert _rel(h, arm.velocity_terms(q, dq)) < 1e-12
    x = np.concatenate((q, dq))
    assert _rel(base.dynamics(0.0, x, tau), arm.dynamics(0.0, x, tau)) < 1e-10


def test_the_right_hand_side_scratch_starts_at_zero():
    """A continuous law forms its torque before it measures, so its readings' slots of the
    work vector meet zero columns of Dw; a NaN left there in fresh memory would still turn
    the torque into NaN (0 * NaN), so the integrators' scratch must start at zero."""
    from flexctl.design.lqg import design_lqg
    from flexctl.design.lqr import design_lqr

    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    with warnings.catch_warnings():  # whether this loop is stable does not matter here
        warnings.simplefilter("ignore", flexctl.StabilityWarning)
        c = design_lqg(flexctl.linearize(arm), design_lqr(arm).K, method="luenberger")
    law, why = fast.checked_law(c, arm, 1.0)
    assert law is not None, why
    lim = np.full(2, np.inf)
    LW, LS = fast.law_arrays(law, arm, 1.0)
    man = fast._maneuver_array(flexctl.Maneuver(duration=1.0))
    x, xc = arm.pose_state(0.1, 0.05), np.zeros(arm.n_x)
    nw = arm.n_x + LW.Cm.shape[0] + 12
    torques = []
    for fill in (0.0, np.nan):
        w, tau = np.full(nw, fill), np.zeros(2)
        loop.continuous_law(0.1, x, xc, man, LW, LS, lim, w, np.zeros(2), tau,
                             np.zeros(arm.n_x))
        torques.append(tau)
    assert np.all(np.isfinite(torques[0])) and np.all(np.isnan(torques[1]))
    S, W = loop.rhs_scratch(arm.n_x, 2 * arm.n_x, LW)
    assert S.size >= nw + 2 and not S.any() and not W.any()


# ------------------------------------------------------- pieces between breakpoints
@pytest.mark.parametrize("method", ["RK45", "Radau"])
def test_a_piece_ends_before_the_step_it_leads_to(method):
    # the arm rests until the step at t_start: the piece before it must not read the
    # stepped reference at its last stage, so the state there is exactly the rest state
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    man = flexctl.Maneuver(end=(0.2, 0.1), profile="step", t_start=0.01)
    runs = [flexctl.simulate(arm, flexctl.PD(), man, 0.03, method=method, backend=b)
            for b in ("compiled", "scipy")]
    for res in runs:
        at = np.searchsorted(res.t, 0.01)
        assert res.t[at] == pytest.approx(0.01)
        assert np.all(res.x[: at + 1] == res.x[0])
    peak = np.abs(runs[1].x).max()
    # RK45 takes scipy's steps; the compiled Radau's Jacobian is its own (to the tolerance)
    assert np.abs(runs[0].x - runs[1].x).max() <= (1e-12 if method == "RK45" else 1e-6) * peak


@pytest.mark.parametrize("method", ["RK45", "Radau"])
def test_a_first_step_below_the_floor_is_not_a_divergence(method):
    # a state near zero with a large derivative: scipy's initial step is some 1e-12 s,
    # under the floor that stops diverging runs; the run must go on as scipy's does
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    man = flexctl.Maneuver(end=(0.2, 0.1), profile="step")
    x0 = arm.pose_state(0.0, 0.0)
    x0[arm.n_q + arm.i_phi] = 3.3e-9
    runs = [flexctl.simulate(arm, flexctl.PD(), man, 0.02, x0=x0, method=method, backend=b)
            for b in ("compiled", "scipy")]
    assert runs[0].success
    tol = 1e-12 if method == "RK45" else 1e-6
    assert np.abs(runs[0].x - runs[1].x).max() <= tol * np.abs(runs[1].x).max()


def test_radau_starts_each_piece_afresh_as_scipy_does():
    # a cubic's kinks at its start and end: each piece a new solve on both paths
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    man = flexctl.Maneuver(end=(0.2, 0.1), profile="cubic", duration=0.02, t_start=0.01)
    a, b = (flexctl.simulate(arm, flexctl.PD(), man, 0.03, method="Radau", backend=be)
            for be in ("compiled", "scipy"))
    assert np.abs(a.x - b.x).max() <= 1e-12 * np.abs(b.x).max()


@pytest.mark.parametrize("method", ["RK45", "Radau"])
def test_geometric_stiffening_runs_on_the_compiled_path(method):
    """A fast hub maneuver with stiffening: compiled and scipy paths agree, and the
    stiffening changes the run (the links are spun at several rad/s)."""
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2), geometric_stiffening=True,
                                                    structural_damping=1e-4))
    man = flexctl.Maneuver(end=(2.0, 1.0), duration=0.3)
    run = {b: flexctl.simulate(arm, flexctl.PD(), man, 0.4, backend=b, method=method,
                               rtol=1e-9, atol=1e-12) for b in ("compiled", "scipy")}
    assert run["compiled"].info["backend"] == "compiled"
    scale = np.abs(run["scipy"].x).max(axis=0) + 1e-12
    assert (np.abs(run["compiled"].x - run["scipy"].x) / scale).max() < 1e-5
    plain = flexctl.FlexibleArm(arm.params.replace(geometric_stiffening=False))
    other = flexctl.simulate(plain, flexctl.PD(), man, 0.4, method=method, rtol=1e-9, atol=1e-12)
    u1, u1_plain = run["compiled"].x[:, : arm.n], other.x[:, : arm.n]
    assert np.abs(u1 - u1_plain).max() > 1e-4 * np.abs(u1_plain).max()
    modal = flexctl.simulate(arm, flexctl.PD(), man, 0.4, modes=2, method=method, rtol=1e-9,
                             atol=1e-12)  # every mode of a 2 + 2 arm: the full model again
    assert (np.abs(modal.x - run["compiled"].x) / scale).max() < 1e-5


@pytest.mark.parametrize("stiff", [False, True])
def test_the_packed_arm_names_where_each_part_is(stiff):
    """The kernels read P through the offsets pack_arm stores in dims, by part name."""
    p = flexctl.ArmParameters(n_elements=(3, 2), joint2_inertia=1e-4, payload_inertia=2e-5,
                              geometric_stiffening=stiff)
    arm = flexctl.FlexibleArm(p)
    P, dims = fast.pack_arm(arm)
    n, m = arm.n, arm.m
    assert dims.size == 6 + len(loop.ARM_PARTS) and tuple(dims[1:6]) == (n, m, 1, 1, int(stiff))

    def part(k, size):
        return P[dims[k] : dims[k] + size]

    np.testing.assert_array_equal(part(loop.O_M1, n), arm.M1)
    np.testing.assert_array_equal(part(loop.O_X2, m), arm.X2)
    k1, k2 = arm.link_stiffness
    np.testing.assert_array_equal(part(loop.O_K2, m * m), k2[:m, :m].ravel())
    np.testing.assert_array_equal(part(loop.O_KS1, n), k1[:n, n])
    assert tuple(part(loop.O_TAIL, 2)) == (arm.Jh2, arm.Jp)
    # the stiffening's parts fill P to its end, or are empty
    assert (dims[loop.O_G2] + 16 if stiff else dims[loop.O_R1]) == P.size
