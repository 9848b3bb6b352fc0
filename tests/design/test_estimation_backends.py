"""The compiled EKF and UKF equal the NumPy reference (``backend="python"``)."""

import numpy as np
import pytest
from filterpy.kalman import UnscentedKalmanFilter

from flexctl import PD, ArmParameters, FlexibleArm, Maneuver, simulate
from flexctl.design.estimation import FILTER_BACKENDS, estimate, nonlinear_filter
from flexctl.design.sensors import Sensors
from flexctl.errors import ParameterError

SENSORS = Sensors(noise_std=1e-4, seed=3)
QN = 1e-3  # white acceleration noise on every coordinate, (SI/s^2)^2 s
# A damped arm with friction under gravity at 2 ms, and the paper's 4 + 4 arm at 0.5 ms
# (the real-time target's case)
CASES = {
    "2+2 damped, 2 ms": (dict(n_elements=(2, 2), structural_damping=(2e-3, 1e-3),
                              joint_damping=(0.01, 0.02), coulomb_friction=(0.01, 0.005),
                              gravity=9.81), 2e-3, 15),
    "4+4, 0.5 ms": (dict(n_elements=(4, 4)), 5e-4, 10),
}


def _p0(arm):
    return np.diag([1e-5] * arm.n_q + [1e-2] * arm.n_q)


def _wrong(arm):
    """A wrong start: angles off by 30 and -20 mrad, link 1 bent by 2 mm."""
    x = arm.pose_state(0.03, -0.02)
    x[: arm.n] = 2e-3
    return x


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    params, ts, samples = CASES[request.param]
    arm = FlexibleArm(ArmParameters(**params))
    man = Maneuver(end=(0.2, 0.1), duration=0.3)
    run = simulate(arm, PD.from_rigid_spec(arm, 8.0, 0.5, sample_time=ts), man,
                   (samples - 0.5) * ts, ts)
    return arm, ts, run


def _filter(arm, ts, kind, backend, x_hat0=None):
    x_hat0 = _wrong(arm) if x_hat0 is None else x_hat0
    return nonlinear_filter(arm, SENSORS, ts, Qn=QN, x_hat0=x_hat0, P0=_p0(arm), kind=kind,
                            backend=backend)


def _gap(a, b):
    """Largest estimate difference over each state's peak estimate."""
    return (np.abs(a.x_hat - b.x_hat).max(axis=0) / np.abs(b.x_hat).max(axis=0)).max()


def test_compiled_ukf_equals_the_reference(case):
    arm, ts, run = case
    ref = estimate(run, _filter(arm, ts, "ukf", "python"), SENSORS)
    fast = estimate(run, _filter(arm, ts, "ukf", "compiled"), SENSORS)
    assert np.abs(ref.tip_error).max() > 0  # a real estimation run, from a wrong start
    assert _gap(fast, ref) < 1e-9


def test_compiled_ekf_equals_the_reference_to_its_jacobians_rounding(case):
    """The state integration agrees to rounding; the Jacobian does not quite.

    Both backends take ``A`` by central differences with steps of 1e-6, which turn the
    rounding of f (two implementations of the same dynamics) into noise in ``A`` of
    ~1e-10 of its largest entry, hence in ``F`` and the gain; the estimates then differ
    by ~1e-7 of their peaks, which is how far the reference itself is defined.
    """
    arm, ts, run = case
    ref = estimate(run, _filter(arm, ts, "ekf", "python"), SENSORS)
    fast = estimate(run, _filter(arm, ts, "ekf", "compiled"), SENSORS)
    assert _gap(fast, ref) < 2e-6
    # one prediction from the same estimate: the integrated state agrees to rounding
    a, b = (_filter(arm, ts, "ekf", backend, run.x[3]) for backend in ("python", "compiled"))
    for f in (a, b):
        f.predict(tau=run.tau[3])
    assert np.abs(b.x - a.x).max() < 1e-9 * np.abs(a.x).max()
    assert np.abs(b.F - a.F).max() < 1e-7 * np.abs(a.F).max()
    assert np.abs(b.Q - a.Q).max() < 1e-7 * np.abs(a.Q).max()


def test_the_reference_ekf_itself_moves_more_than_1e_9_for_one_ulp(case):
    # why the EKF's agreement is stated to its Jacobian's rounding: the reference's own
    # estimate moves by more than 1e-9 of its peak when its start moves by one ulp
    arm, ts, run = case
    x0 = _wrong(arm)
    ref = estimate(run, _filter(arm, ts, "ekf", "python", x0), SENSORS)
    nudged = estimate(run, _filter(arm, ts, "ekf", "python", np.nextafter(x0, np.inf)),
                      SENSORS)
    assert 1e-9 < _gap(nudged, ref) < 2e-6


@pytest.mark.parametrize("kind", ["ukf", "ekf"])
def test_compiled_covariance_stays_symmetric_positive_definite(kind):
    arm = FlexibleArm(ArmParameters(n_elements=(4, 4)))
    ts = 5e-4
    man = Maneuver(end=(0.2, 0.1), duration=0.3)
    run = simulate(arm, PD.from_rigid_spec(arm, 8.0, 0.5, sample_time=ts), man, 0.02, ts)
    filt = _filter(arm, ts, kind, "compiled")
    for t, x, tau in zip(run.t, run.x, run.tau):
        filt.update(SENSORS.measure(arm, x, tau, t, interval=ts), tau=tau)
        for P in (filt.P, filt.P_post):
            assert np.abs(P - P.T).max() <= 1e-12 * np.abs(P).max()
            assert np.linalg.eigvalsh(0.5 * (P + P.T)).min() > 0
        filt.predict(tau=tau)
        np.linalg.cholesky(filt.P)  # raises unless positive definite
    assert abs(filt.x[arm.i_phi] - run.x[-1, arm.i_phi]) < 0.02  # and it moved towards phi


def test_backend_is_compiled_by_default_and_checked():
    arm = FlexibleArm(ArmParameters(n_elements=(1, 1)))
    ukf = nonlinear_filter(arm, SENSORS, 1e-3, Qn=QN, x_hat0=_wrong(arm), P0=_p0(arm))
    assert isinstance(ukf, UnscentedKalmanFilter) and ukf.backend == FILTER_BACKENDS[0]
    with pytest.raises(ParameterError, match="backend must be one of"):
        nonlinear_filter(arm, SENSORS, 1e-3, Qn=QN, x_hat0=_wrong(arm), P0=_p0(arm),
                         backend="gpu")


def test_compiled_ukf_steps_are_filterpys_to_1e_12(case):
    """Update and prediction, one at a time from the same x and P: filterpy's own
    predict/update (the reference backend) and the compiled kernels agree to 1e-12."""
    arm, ts, run = case
    a, b = (_filter(arm, ts, "ukf", backend) for backend in ("python", "compiled"))
    for k in range(3):
        y = SENSORS.measure(arm, run.x[k], run.tau[k], run.t[k], interval=ts)
        for stage in ("update", "predict"):
            for f in (a, b):
                f.update(y, tau=run.tau[k]) if stage == "update" else f.predict(tau=run.tau[k])
            names = ("x", "P", "K", "S", "SI", "y") if stage == "update" else (
                "x", "P", "x_prior", "P_prior", "sigmas_f")
            for name in names:
                ref, got = getattr(a, name), getattr(b, name)
                # the sigma points go through a Cholesky factor of P, whose condition
                # number reaches 1e12 here: it magnifies rounding
                tol = 1e-10 if name == "sigmas_f" else 1e-12
                assert np.abs(got - ref).max() <= tol * np.abs(ref).max(), (k, stage, name)
            b.x, b.P = a.x.copy(), a.P.copy()  # each step from the same point


def test_measurements_of_a_whole_run_are_those_of_each_sample(case):
    arm, ts, run = case
    s = Sensors(rates=True, noise_std=1e-4, rate_noise_std=1e-2, quantization=1e-4, seed=5)
    Y = s.measure_many(arm, run.x, run.tau, run.t, interval=ts)
    rows = [s.measure(arm, x, u, t, interval=ts) for t, x, u in zip(run.t, run.x, run.tau)]
    np.testing.assert_allclose(Y, rows, rtol=0, atol=1e-15)
