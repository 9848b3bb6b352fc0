import numpy as np
import pytest

import flexctl
from flexctl import (
    PD,
    ArmParameters,
    Controller,
    FlexibleArm,
    Maneuver,
    ParameterError,
    SimulationError,
    simulate,
)


@pytest.fixture(scope="module")
def small_arm():
    return FlexibleArm(ArmParameters(n_elements=(2, 2)))


@pytest.mark.parametrize("profile", ["cubic", "quintic"])
def test_smooth_profiles_rest_to_rest_and_consistent(profile):
    ref = Maneuver(start=(0.1, -0.2), end=(0.768, 0.384), duration=0.8, profile=profile,
                   t_start=0.1)
    th, dth, ddth = ref(np.array([0.0, 0.1, 0.9, 2.0]))
    np.testing.assert_allclose(th[0], (0.1, -0.2))
    np.testing.assert_allclose(th[1], (0.1, -0.2))
    np.testing.assert_allclose(th[2:], [(0.768, 0.384)] * 2)
    np.testing.assert_allclose(dth[[0, 1, 2, 3]], 0.0, atol=1e-12)
    t = np.linspace(0.15, 0.85, 50)
    eps = 1e-6
    np.testing.assert_allclose(ref(t)[1], (ref(t + eps)[0] - ref(t - eps)[0]) / (2 * eps),
                               rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(ref(t)[2], (ref(t + eps)[1] - ref(t - eps)[1]) / (2 * eps),
                               rtol=1e-5, atol=1e-6)
    if profile == "quintic":
        np.testing.assert_allclose(ref(np.array([0.1, 0.9]))[2], 0.0, atol=1e-12)


def test_step_profile():
    ref = Maneuver(end=(1.0, 2.0), profile="step", duration=0.0, t_start=0.5)
    th, dth, ddth = ref(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(th, [(0, 0), (1, 2), (1, 2)])
    assert not np.any(dth) and not np.any(ddth)
    assert ref.t_end == 0.5


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"profile": "sine"}, "profile must be one of"),
        ({"duration": 0.0}, "duration must be > 0 for a quintic"),
        ({"duration": -1.0}, "duration must be >= 0"),
        ({"end": (1.0,)}, "end must be a pair"),
        ({"start": (np.nan, 0.0)}, "start must be finite"),
        ({"t_start": -1.0}, "t_start must be >= 0"),
    ],
)
def test_maneuver_validation(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Maneuver(**kwargs)


def test_issue_api_runs_as_written(small_arm):
    ref = flexctl.Maneuver(start=(0.0, 0.0), end=(0.768, 0.384), duration=1.0, profile="quintic")
    pd = flexctl.PD(kp=(1.754, 0.1908), kd=(0.1954, 0.02125))
    res = flexctl.simulate(small_arm, pd, ref, t_final=1.5, dt_out=1e-3)
    N = 1501
    assert res.t.shape == res.phi.shape == res.beta.shape == (N,)
    assert res.tip.shape == (N, 2) and res.tau.shape == (N, 2)
    assert res.success and res.nfev > 0
    # the PD brings the arm to the target pose
    assert res.phi[-1] == pytest.approx(0.768, abs=0.01)
    assert res.beta[-1] == pytest.approx(0.384, abs=0.01)
    np.testing.assert_allclose(res.tip[-1], small_arm.rigid_tip_position(0.768, 0.384), atol=5e-3)
    # recorded torques are the PD law applied to the recorded states
    k = 700
    th, dth, _ = ref(res.t[k])
    tau = np.asarray(pd.kp) * (th - (res.phi[k], res.beta[k])) + np.asarray(pd.kd) * (
        dth - res.dq[k, [small_arm.i_phi, small_arm.i_beta]])
    np.testing.assert_allclose(res.tau[k], tau, rtol=1e-12)
    df = res.to_pandas()
    assert {"phi", "beta", "tau1", "tau2", "tip_x", "tip_y", "tip_deflection",
            "U2_2", "dphi"} <= set(df.columns)
    assert df.index.name == "t" and len(df) == N


def test_sampled_pd_approaches_continuous(small_arm):
    ref = Maneuver(end=(0.5, 0.2), duration=0.5, profile="quintic")
    cont = simulate(small_arm, PD(), ref, 0.6, dt_out=0.01)
    fast = simulate(small_arm, PD(sample_time=1e-4), ref, 0.6, dt_out=0.01)
    slow = simulate(small_arm, PD(sample_time=2e-3), ref, 0.6, dt_out=0.01)
    err_fast = np.abs(fast.phi - cont.phi).max()
    err_slow = np.abs(slow.phi - cont.phi).max()
    assert err_fast < 1e-3 * np.ptp(cont.phi)
    assert err_fast < err_slow
    # zero-order hold: torque constant between samples of 2 ms (output every 10 ms is on samples)
    assert fast.t.shape == cont.t.shape and slow.x.shape == cont.x.shape


def test_zero_order_hold_holds_the_torque(small_arm):
    ref = Maneuver(end=(0.5, 0.2), duration=0.3, profile="cubic")
    res = simulate(small_arm, PD(sample_time=0.01), ref, 0.1, dt_out=1e-3)
    tau = res.tau[:100].reshape(10, 10, 2)  # ten samples of ten outputs each
    np.testing.assert_array_equal(tau, np.repeat(tau[:, :1], 10, axis=1))
    assert np.any(np.diff(tau[:, 0, 0]))


def test_torque_limit_is_respected(small_arm):
    ref = Maneuver(end=(0.768, 0.384), profile="step", duration=0.0)
    res = simulate(small_arm, PD(), ref, 0.3, dt_out=1e-3, torque_limit=(0.5, 0.04))
    assert np.abs(res.tau[:, 0]).max() <= 0.5 + 1e-12
    assert np.abs(res.tau[:, 1]).max() <= 0.04 + 1e-12
    assert np.isclose(np.abs(res.tau[:, 0]).max(), 0.5)


class NaNTorque(Controller):
    def output(self, arm, t, xc, x, ref):
        return np.array([np.nan if t > 0.01 else 0.0, 0.0])


def test_solver_failure_is_an_error(small_arm):
    with pytest.raises(SimulationError, match="failed at t ="):
        simulate(small_arm, NaNTorque(), Maneuver(), 0.1)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"t_final": -1.0}, "t_final must be > 0"),
        ({"dt_out": 0.0}, "dt_out must be > 0"),
        ({"method": "Euler"}, "method must be one of"),
        ({"x0": np.zeros(3)}, "x0 must be a finite array of shape"),
        ({"torque_limit": (1.0, -1.0)}, r"torque_limit\[joint 2\] must be >= 0"),
        ({"rtol": np.nan}, "rtol must be finite"),
    ],
)
def test_simulate_validation(small_arm, kwargs, match):
    args = {"t_final": 0.1, **kwargs}
    with pytest.raises(ParameterError, match=match):
        simulate(small_arm, PD(), Maneuver(), **args)


def test_simulate_type_errors(small_arm):
    with pytest.raises(ParameterError, match="controller must be"):
        simulate(small_arm, lambda t: 0, Maneuver(), 0.1)
    with pytest.raises(ParameterError, match="arm must be"):
        simulate(ArmParameters(), PD(), Maneuver(), 0.1)


def test_pd_validation():
    with pytest.raises(ParameterError, match=r"kp\[joint 2\] must be >= 0"):
        PD(kp=(1.0, -1.0))
    with pytest.raises(ParameterError, match="sample_time must be > 0"):
        PD(sample_time=0.0)
    with pytest.raises(ParameterError, match="kd must be a number or a pair"):
        PD(kd=(1.0, 2.0, 3.0))


def test_backends_agree_and_compiled_is_chosen_for_static_laws(small_arm):
    ref = Maneuver(end=(0.5, 0.2), duration=0.3, profile="quintic")
    auto = simulate(small_arm, PD(), ref, 0.4, dt_out=0.01)
    plain = simulate(small_arm, PD(), ref, 0.4, dt_out=0.01, backend="scipy")
    assert auto.info["backend"] == "compiled" and plain.info["backend"] == "scipy"
    np.testing.assert_allclose(auto.x, plain.x, rtol=0, atol=1e-7 * np.abs(plain.x).max())
    # the same steps, give or take one where the error norm rounds the other way at the threshold
    assert abs(auto.nfev - plain.nfev) <= max(12, 0.01 * plain.nfev)
    with pytest.raises(ParameterError, match="backend must be"):
        simulate(small_arm, PD(), ref, 0.1, backend="gpu")
    with pytest.raises(ParameterError, match="RK45 or Radau only"):
        simulate(small_arm, PD(), ref, 0.1, backend="compiled", method="BDF")


def test_issue_api_at_sixteen_elements():
    """The public API exactly as the core issue writes it (16 elements per link)."""
    p = flexctl.ArmParameters(n_elements=(16, 16))
    arm = flexctl.FlexibleArm(p)
    free = arm.natural_frequencies(phi=0.0, beta=0.0, joints="free")
    locked = arm.natural_frequencies(phi=0.0, beta=0.0, joints="locked")
    assert free.shape == locked.shape == (32,) and np.all(np.diff(free) >= 0)
    assert locked[0] == pytest.approx(3.01, abs=0.02)
    ref = flexctl.Maneuver(start=(0.0, 0.0), end=(0.768, 0.384), duration=1.0,
                           profile="quintic")
    pd = flexctl.PD(kp=(1.754, 0.1908), kd=(0.1954, 0.02125))
    res = flexctl.simulate(arm, pd, ref, t_final=1.5, dt_out=1e-3)
    assert res.t.shape == res.phi.shape == res.beta.shape == (1501,)
    assert res.tip.shape == (1501, 2)
    np.testing.assert_allclose(res.tip[-1], arm.rigid_tip_position(0.768, 0.384), atol=5e-3)


@pytest.mark.parametrize("backend", ["scipy", "compiled"])
def test_output_grid_ends_at_t_final(small_arm, backend):
    res = simulate(small_arm, PD(), Maneuver(), 0.25, dt_out=0.1, backend=backend)
    np.testing.assert_allclose(res.t, [0.0, 0.1, 0.2, 0.25])
    with pytest.raises(ParameterError, match=r"dt_out must be <= t_final"):
        simulate(small_arm, PD(), Maneuver(), 0.5, dt_out=1.0, backend=backend)
