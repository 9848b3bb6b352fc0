"""Estimation from the hub encoders: observability, observers, Kalman filters."""

import control as ct
import numpy as np
import pytest
import scipy.linalg

from flexctl import PD, ArmParameters, FlexibleArm, Maneuver, simulate
from flexctl.design.estimation import (
    ArmExtendedKalmanFilter,
    estimate,
    linear_kalman_filter,
    nonlinear_filter,
)
from flexctl.design.lqg import design_observer
from flexctl.design.observers import (
    CUTOFF_FACTOR,
    check_observability,
    kalman_gain,
    luenberger_gain,
    select_outputs,
    van_loan,
)
from flexctl.design.sensors import ENCODERS, Sensors
from flexctl.errors import DesignError, ParameterError
from flexctl.model.linearization import linearize

TS = 2e-3  # sample time of the sampled estimators (and of the PD that moves the arm), s
QN = 1e-3  # Kalman process noise: white acceleration on every coordinate, (SI/s^2)^2 s
ALL_OUTPUTS = ("phi", "gamma", "dphi", "dgamma", "beta", "U1_2", "tip_deflection")


@pytest.fixture(scope="module")
def arm():
    return FlexibleArm(ArmParameters(n_elements=(2, 2)))


@pytest.fixture(scope="module")
def sys(arm):
    """Linear model in the middle of the maneuver below."""
    return linearize(arm, 0.1, 0.05, outputs=ALL_OUTPUTS)


@pytest.fixture(scope="module")
def run(arm):
    """The nonlinear arm under a digital joint PD through a small maneuver: the true trajectory.

    The PD is sampled at TS so that the torque is held between the estimator's
    samples, as the ZOH models assume.
    """
    man = Maneuver(start=(0.0, 0.0), end=(0.2, 0.1), duration=0.3)
    res = simulate(arm, PD.from_rigid_spec(arm, 8.0, 0.5, sample_time=TS), man, 0.4, 1e-3)
    assert np.abs(res.tip_deflection).max() > 5e-3  # the arm really bends
    return res


@pytest.fixture(scope="module")
def wrong(arm):
    """A wrong initial estimate: angles off by 30 and 20 mrad, link 1 bent by 2 mm."""
    x = arm.pose_state(0.03, -0.02)
    x[: arm.n] = 2e-3
    return x


SENSORS = Sensors(noise_std=1e-4, seed=3)


# ------------------------------------------------------------------ sensors
def test_sensors_noise_is_reproducible_and_quantised(arm):
    s = Sensors(noise_std=1e-3, quantization=1e-3, rates=True, rate_noise_std=0.01, seed=7)
    assert s.outputs == ("phi", "gamma", "dphi", "dgamma")
    x = arm.pose_state(0.3, 0.1, 0.5, -0.2)
    y1 = s.measure(arm, x, np.zeros(2), 0.01, interval=TS)
    y2 = s.measure(arm, x, np.zeros(2), 0.01 + 0.5 * TS, interval=TS)  # same sample
    y3 = s.measure(arm, x, np.zeros(2), 0.01 + TS, interval=TS)
    np.testing.assert_array_equal(y1, y2)
    assert not np.array_equal(y1, y3)
    np.testing.assert_allclose(y1[:2] / 1e-3, np.round(y1[:2] / 1e-3), atol=1e-9)
    np.testing.assert_allclose(y1, [0.3, -0.2, 0.5, -0.7], atol=0.05)
    np.testing.assert_allclose(np.diag(s.covariance), [1e-6 + 1e-6 / 12] * 2 + [1e-4] * 2)


def test_gamma_reads_the_tip_slope_and_tau2(arm):
    s = Sensors()
    q = np.zeros(arm.n_q)
    q[: arm.n] = [1e-3, 3e-3]
    x = np.concatenate((q, np.zeros(arm.n_q)))
    y = s.measure(arm, x, np.array([0.0, 0.01]))
    assert y[1] == pytest.approx(float(arm.gamma(q, 0.01)))
    assert y[1] != pytest.approx(float(arm.gamma(q, 0.0)))


@pytest.mark.parametrize("kw", [dict(encoders=("phi", "beta")), dict(encoders=()),
                                dict(noise_std=-1.0), dict(seed=-2), dict(quantization=np.nan)])
def test_sensors_validation(kw):
    with pytest.raises(ParameterError):
        Sensors(**kw)


def test_sensors_dict_round_trip():
    s = Sensors(encoders=("gamma",), rates=True, noise_std=1e-4, quantization=2 * np.pi / 4096)
    assert Sensors.from_dict(s.to_dict()) == s


# ------------------------------------------------------------ observability
def test_hub_encoders_observe_every_state(sys):
    info = check_observability(sys, ("phi", "gamma"))
    assert info.observable and info.rank == sys.nstates


@pytest.mark.parametrize("outputs, deficit, names", [
    (("gamma",), 2, {"phi", "beta"}),        # turning the whole arm is invisible to gamma
    (("gamma", "dgamma"), 2, {"phi", "beta"}),
    (("phi",), 2, {"beta", "dbeta"}),        # link 2 may rest at any angle
    (("dphi", "dgamma"), 2, {"phi", "beta"}),  # rates cannot see absolute angles
    (("U1_2",), 4, {"phi", "beta"}),         # a strain gauge alone sees no rigid motion
])
def test_unobservable_choices_are_refused(sys, outputs, deficit, names):
    info = check_observability(sys, outputs, raise_error=False)
    assert info.rank == sys.nstates - deficit
    assert all(n in info.unobservable[0] for n in names)
    with pytest.raises(DesignError, match="not enough") as err:
        check_observability(sys, outputs)
    assert repr(outputs) in str(err.value) and "beta" in str(err.value)
    with pytest.raises(DesignError):
        design_observer(sys, outputs=outputs, method="luenberger")


@pytest.mark.parametrize("outputs", [("phi", "gamma"), ("phi",), ("gamma",), ("beta",),
                                     ("dphi", "dgamma"), ("phi", "dgamma")])
def test_rank_matches_obsv_on_a_well_scaled_small_model(outputs):
    """One element per link: with time and rates scaled, control.obsv's rank is reliable."""
    arm1 = FlexibleArm(ArmParameters(n_elements=(1, 1)))
    s1 = linearize(arm1, 0.2, 0.5, outputs=ALL_OUTPUTS[:5])
    w = 200.0  # both flexible modes are near 200 rad/s
    T = np.diag([1.0] * arm1.n_q + [1.0 / w] * arm1.n_q)  # scaled rates
    rows = [s1.output_labels.index(o) for o in outputs]
    As = T @ s1.A @ np.linalg.inv(T) / w
    Cs = s1.C[rows] @ np.linalg.inv(T)
    expected = np.linalg.matrix_rank(ct.obsv(As, Cs), tol=1e-8)
    assert check_observability(s1, outputs, raise_error=False).rank == expected


# ------------------------------------------------------------------- gains
def test_van_loan_matches_quadrature(sys):
    A, G = sys.A, sys.B
    Qc = np.array([[2.0, 0.3], [0.3, 1.0]])
    Phi, Qd = van_loan(A, G, Qc, TS)
    s = np.linspace(0.0, TS, 1001)
    step, E, vals = scipy.linalg.expm(A * s[1]), np.eye(A.shape[0]), []
    for _ in s:  # integrand e^{As} G Qc G' e^{A's} on a fine grid
        vals.append(E @ G @ Qc @ G.T @ E.T)
        E = step @ E
    ref = scipy.integrate.simpson(np.array(vals), x=s, axis=0)
    np.testing.assert_allclose(Phi, scipy.linalg.expm(A * TS), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Qd, ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())


def test_kalman_gains_solve_their_riccati_equations(sys):
    sub = select_outputs(sys, ENCODERS)
    C, R = np.asarray(sub.C), SENSORS.covariance
    kc = kalman_gain(sub, QN, R * TS)
    np.testing.assert_allclose(kc.L, kc.P @ C.T @ np.linalg.inv(R * TS), rtol=1e-8)
    assert np.all(kc.poles.real < 0)
    kd = kalman_gain(sub, QN, R, sample_time=TS)
    Ad, P = kd.Ad, kd.P
    # a-priori DARE: P = Ad (P - P C' (C P C' + R)^-1 C P) Ad' + Qd
    rhs = Ad @ (P - P @ C.T @ np.linalg.solve(C @ P @ C.T + R, C @ P)) @ Ad.T + kd.Qd
    np.testing.assert_allclose(rhs, P, rtol=1e-6, atol=1e-9 * np.abs(P).max())
    np.testing.assert_allclose(kd.L, Ad @ kd.M, rtol=1e-8, atol=1e-10 * np.abs(kd.L).max())
    assert not np.allclose(kd.L, kd.M)  # predictor and filter gains differ
    assert np.all(np.abs(kd.poles) < 1)


def test_luenberger_places_the_poles(sys):
    sub = select_outputs(sys, ENCODERS)
    poles = -np.linspace(50.0, 600.0, sub.nstates)
    L = luenberger_gain(sub, poles)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(sub.A - L @ sub.C).real), poles[::-1],
                               rtol=1e-6)
    sysd = ct.c2d(sub, TS)
    z_open = np.linalg.eigvals(sysd.A)
    s_open = np.abs(np.log(z_open.astype(complex))) / TS
    high = s_open > CUTOFF_FACTOR * s_open[s_open > 1.0].min()  # above the default band
    assert 0 < high.sum() < sub.nstates
    Ld = luenberger_gain(sysd)  # default poles for the band, mapped to the z-plane
    z = np.linalg.eigvals(sysd.A - Ld @ sub.C)
    kept = [np.min(np.abs(z - zk)) < 1e-8 for zk in z_open[high]]
    assert all(kept)  # the modes above the band keep their open-loop eigenvalues
    assert np.sum(np.abs(z) < 0.95) == sub.nstates - high.sum()  # the band is damped
    Lall = luenberger_gain(sysd, cutoff_frequency=np.inf)  # every mode
    assert np.all(np.abs(np.linalg.eigvals(sysd.A - Lall @ sub.C)) < 0.95)
    with pytest.raises(ParameterError, match="poles must have"):
        luenberger_gain(sub, poles[:3])
    with pytest.raises(ParameterError, match="poles must have 8 entries"):
        luenberger_gain(sub, poles, cutoff_frequency=300.0)  # rigid + first two modes
    with pytest.raises(ParameterError, match="cutoff_frequency"):
        luenberger_gain(sub, cutoff_frequency=-1.0)


@pytest.fixture(scope="module")
def arm44():
    """The default mesh, four elements per link (20 states), undamped."""
    return FlexibleArm(ArmParameters(n_elements=(4, 4)))


@pytest.mark.parametrize("sample_time", [None, 5e-4, TS])
@pytest.mark.parametrize("speed, damping", [(1.0, 0.5), (2.0, 0.7), (0.5, 0.5), (1.5, 0.3)])
def test_default_luenberger_is_well_conditioned_at_four_elements(arm44, sample_time, speed,
                                                                  damping):
    sub = linearize(arm44, 0.1, 0.05, outputs=ENCODERS)
    model = sub if sample_time is None else ct.c2d(sub, sample_time)
    L = luenberger_gain(model, speed=speed, damping=damping)
    # placing all 20 poles needs gains of 1e8 (continuous); the band needs a few 1e4 to 1e5
    assert np.abs(L).max() < 4e5 * (sample_time or 1.0)
    eig = np.linalg.eigvals(np.asarray(model.A) - L @ np.asarray(model.C))
    if sample_time is None:
        assert np.all(eig.real < 1e-6)
    else:
        assert np.all(np.abs(eig) < 1 + 1e-9)


# ------------------------------------------------- convergence on the plant
def _errors(arm, x_hat, x):
    """Largest errors of the angles (rad) and of the deflections (m), per sample."""
    e = np.atleast_2d(x_hat - x)
    return (np.abs(e[:, [arm.i_phi, arm.i_beta]]).max(axis=1),
            np.abs(e[:, : arm.n + arm.m]).max(axis=1))


def _assert_converged(arm, est, x_hat0, x0):
    """Errors after 0.2 s are a small fraction of the initial ones and of the deflection."""
    angle0, deflection0 = _errors(arm, x_hat0, x0)
    tip0 = abs(arm.tip_deflection(x_hat0[: arm.n_q]) - arm.tip_deflection(x0[: arm.n_q]))
    angle, deflection = _errors(arm, est.x_hat, est.x)
    late = est.t >= 0.2
    assert est.rms_tip_error(0.2) < 0.05 * tip0
    assert est.rms_tip_error(0.2) < 0.02 * np.abs(est.tip_deflection).max()
    assert angle[late].max() < 0.1 * angle0[0]
    assert deflection[late].max() < 0.1 * deflection0[0]


@pytest.mark.parametrize("method, sample_time", [
    ("luenberger", None), ("luenberger", TS), ("kalman", None), ("kalman", TS)])
def test_observers_converge_from_a_wrong_state(arm, sys, run, wrong, method, sample_time):
    # two elements per link: every mode can be placed with moderate gains (the default
    # band, below 2.5 times the first flexible mode, would leave the two upper modes undamped)
    kw = dict(cutoff_frequency=np.inf) if method == "luenberger" else dict(
        Qn=QN, Rn=SENSORS.covariance * (1.0 if sample_time else TS))
    obs = design_observer(sys, outputs=SENSORS.outputs, method=method,
                          sample_time=sample_time, **kw)
    # a continuous observer runs on every output sample (1 ms), a sampled one at TS
    est = estimate(run, obs, SENSORS, x_hat0=wrong)
    _assert_converged(arm, est, wrong, run.x[0])


@pytest.mark.parametrize("sample_time", [None, 5e-4])
def test_default_luenberger_converges_at_four_elements(arm44, sample_time):
    """Four elements per link, undamped: hub encoders only, a wrong initial state.

    The arm moves under a joint PD sampled at 0.5 ms through a small maneuver;
    0.3 s of it. Placing every pole instead (``cutoff_frequency=inf``) gives a
    continuous gain of 1.5e8 and a tip error of 9 mm.
    """
    ts = 5e-4
    man = Maneuver(start=(0.0, 0.0), end=(0.1, 0.05), duration=0.2)
    res = simulate(arm44, PD.from_rigid_spec(arm44, 8.0, 0.5, sample_time=ts), man, 0.3, ts)
    sys44 = linearize(arm44, 0.05, 0.025, outputs=ENCODERS)
    obs = design_observer(sys44, method="luenberger", sample_time=sample_time)
    assert np.abs(obs.L).max() < 1e5 * (sample_time or 1.0)  # moderate gain
    wrong44 = arm44.pose_state(0.03, -0.02)
    est = estimate(res, obs, Sensors(), x_hat0=wrong44)
    angle0 = _errors(arm44, wrong44, res.x[0])[0][0]  # 30 mrad
    angle, deflection = _errors(arm44, est.x_hat, est.x)
    late = est.t >= 0.2
    assert angle[late].max() < 0.01 * angle0
    assert deflection[late].max() < 2e-3 * np.abs(est.tip_deflection).max()  # m
    assert est.rms_tip_error(0.2) < 1e-3 * np.abs(est.tip_deflection).max()


def test_filterpy_kalman_filter_reaches_the_dlqe_gain(arm, sys, run, wrong):
    sub = select_outputs(sys, ENCODERS)
    R = SENSORS.covariance
    kd = kalman_gain(sub, QN, R, sample_time=TS)
    P0 = np.diag([1e-5] * arm.n_q + [1e-2] * arm.n_q)
    kf = linear_kalman_filter(sub, QN, R, TS, x_hat0=wrong, P0=P0)
    kf.update(np.zeros(2))
    assert not np.allclose(kf.K, kd.M, rtol=1e-2)  # far from steady state at first
    kf = linear_kalman_filter(sub, QN, R, TS, x_hat0=wrong, P0=P0)
    est = estimate(run, kf, SENSORS, sample_time=TS, model=sub)
    for _ in range(2000):  # the gain does not depend on the data: keep cycling
        kf.predict(u=np.zeros(2))
        kf.update(np.zeros(2))
    # after many predict/update cycles the gain is the steady-state filter gain
    np.testing.assert_allclose(kf.K, kd.M, rtol=1e-7, atol=1e-9 * np.abs(kd.M).max())
    np.testing.assert_allclose(kf.F @ kf.K, kd.L, rtol=1e-7, atol=1e-9 * np.abs(kd.L).max())
    np.testing.assert_allclose(kf.P_prior, kd.P, rtol=1e-6, atol=1e-9 * np.abs(kd.P).max())
    # and its estimates agree with the steady-state observer's once the gains have converged
    obs = design_observer(sys, outputs=SENSORS.outputs, sample_time=TS, Qn=QN, Rn=R)
    est_ss = estimate(run, obs, SENSORS, x_hat0=wrong)
    late = est.t >= 0.3
    gap = np.abs(est.tip_deflection_hat - est_ss.tip_deflection_hat)[late].max()
    assert gap < 1e-3 * np.abs(est.tip_deflection).max()
    _assert_converged(arm, est, wrong, run.x[0])


def _p0(arm):
    """Initial covariance: (3 mrad or mm)^2 per coordinate, (0.1 /s)^2 per rate."""
    return np.diag([1e-5] * arm.n_q + [1e-2] * arm.n_q)


@pytest.fixture(scope="module")
def ukf_estimate(arm, sys, run, wrong):
    _, Qd = van_loan(sys.A, np.vstack((np.zeros((arm.n_q, arm.n_q)), np.eye(arm.n_q))),
                     QN * np.eye(arm.n_q), TS)
    ukf = nonlinear_filter(arm, SENSORS, TS, Q=Qd + 1e-12 * np.eye(arm.n_x), x_hat0=wrong,
                           P0=_p0(arm))
    return estimate(run, ukf, SENSORS)


def test_unscented_filter_tracks_tip_deflection(arm, run, wrong, ukf_estimate):
    assert ukf_estimate.t[1] == pytest.approx(TS)
    _assert_converged(arm, ukf_estimate, wrong, run.x[0])


def test_extended_filter_tracks_tip_deflection_like_the_others(arm, sys, run, wrong,
                                                               ukf_estimate):
    """The EKF (Jacobian about the estimate, Van Loan Q at every step) vs the UKF and the KF."""
    ekf = nonlinear_filter(arm, SENSORS, TS, Qn=QN, x_hat0=wrong, P0=_p0(arm), kind="ekf")
    assert isinstance(ekf, ArmExtendedKalmanFilter)
    est = estimate(run, ekf, SENSORS)
    assert est.t[1] == pytest.approx(TS)
    _assert_converged(arm, est, wrong, run.x[0])
    sub = select_outputs(sys, ENCODERS)
    kf = linear_kalman_filter(sub, QN, SENSORS.covariance, TS, x_hat0=wrong, P0=_p0(arm))
    est_kf = estimate(run, kf, SENSORS, sample_time=TS, model=sub)
    e_ekf, e_ukf, e_kf = (r.rms_tip_error(0.2) for r in (est, ukf_estimate, est_kf))
    assert e_ekf < 2.0 * min(e_ukf, e_kf)  # comparable to both
    # F is the Jacobian of one sample's flow about the estimate: check it against the flow
    x, tau = run.x[50], run.tau[50]
    ekf.x = x.copy()
    ekf.predict(tau=tau)
    dx = 1e-7 * np.eye(arm.n_x)[arm.n_q]  # a small rate of U1_1
    flow = (nonlinear_filter(arm, SENSORS, TS, Qn=QN, x_hat0=x + dx, P0=_p0(arm), kind="ekf"),
            nonlinear_filter(arm, SENSORS, TS, Qn=QN, x_hat0=x - dx, P0=_p0(arm), kind="ekf"))
    for f in flow:
        f.predict(tau=tau)
    column = (flow[0].x - flow[1].x) / 2e-7
    np.testing.assert_allclose(ekf.F[:, arm.n_q], column, rtol=1e-3,
                               atol=1e-4 * np.abs(column).max())


def test_nonlinear_filter_validates_its_inputs(arm, wrong):
    with pytest.raises(ParameterError, match="kind"):
        nonlinear_filter(arm, SENSORS, TS, Qn=QN, x_hat0=wrong, P0=_p0(arm), kind="pf")
    with pytest.raises(ParameterError, match="exactly one of Q"):
        nonlinear_filter(arm, SENSORS, TS, x_hat0=wrong, P0=_p0(arm), kind="ekf")
    with pytest.raises(ParameterError, match="x_hat0"):
        nonlinear_filter(arm, SENSORS, TS, Qn=QN, x_hat0=wrong[:3], P0=_p0(arm), kind="ekf")


def test_estimate_validates_its_inputs(sys, run):
    obs = design_observer(sys, outputs=("phi", "gamma"), method="luenberger", sample_time=TS)
    continuous = design_observer(sys, outputs=("phi", "gamma"), method="luenberger")
    with pytest.raises(ParameterError, match="multiple"):
        estimate(run, continuous, SENSORS, sample_time=1.5e-3)
    with pytest.raises(ParameterError, match="sensors measure"):
        estimate(run, obs, Sensors(rates=True))
    with pytest.raises(ParameterError, match="needs Qn and Rn"):
        design_observer(sys, outputs=("phi", "gamma"))


def test_noise_covariances_must_be_covariances():
    import flexctl
    from flexctl.design.observers import kalman_gain

    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(1, 1)))
    sys = flexctl.linearize(arm, outputs=("phi", "gamma"))
    with pytest.raises(flexctl.ParameterError, match="Qn must be positive semidefinite"):
        kalman_gain(sys, -1.0, np.eye(2) * 1e-8)


@pytest.mark.parametrize("n", [20, 50, 100, 200])
def test_default_sigma_point_weights_are_sane_at_every_size(n):
    from filterpy.kalman import MerweScaledSigmaPoints

    from flexctl.design.estimation import UKF_ALPHA, UKF_BETA, UKF_KAPPA

    pts = MerweScaledSigmaPoints(n, alpha=UKF_ALPHA, beta=UKF_BETA, kappa=UKF_KAPPA)
    assert 0.0 <= pts.Wm[0] < 1.0 and 0.0 <= pts.Wc[0] <= 2.0  # the central weights
    assert np.all(pts.Wm >= 0) and np.all(pts.Wc >= 0) and pts.Wm.sum() == pytest.approx(1.0)
    # the sigma points reproduce mean and covariance: sum Wc (X - x)(X - x)' = P, P > 0
    rng = np.random.default_rng(n)
    A = rng.standard_normal((n, n))
    P, x = A @ A.T / n + 1e-3 * np.eye(n), rng.standard_normal(n)
    X = pts.sigma_points(x, P)
    np.testing.assert_allclose(pts.Wm @ X, x, atol=1e-10)
    D = X - x
    np.testing.assert_allclose((pts.Wc[:, None] * D).T @ D, P, atol=1e-10)
    old = MerweScaledSigmaPoints(n, alpha=0.1, beta=2.0, kappa=0.0)  # the former defaults
    assert old.Wm[0] == pytest.approx(-99.0)


def test_unscented_covariance_stays_positive_definite_at_20_states():
    """The Table I arm (4 + 4 elements, 20 states) under a PD; the UKF's P after every
    update and every prediction has a Cholesky factor and its eigenvalues stay positive."""
    arm4 = FlexibleArm(ArmParameters(n_elements=(4, 4)))
    assert arm4.n_x == 20
    man = Maneuver(end=(0.2, 0.1), duration=0.3)
    run4 = simulate(arm4, PD.from_rigid_spec(arm4, 8.0, 0.5, sample_time=TS), man, 0.04, 1e-3)
    lin = linearize(arm4, 0.0, 0.0, outputs=("phi",))
    G = np.vstack((np.zeros((arm4.n_q, arm4.n_q)), np.eye(arm4.n_q)))
    _, Qd = van_loan(lin.A, G, QN * np.eye(arm4.n_q), TS)
    ukf = nonlinear_filter(arm4, SENSORS, TS, Q=Qd + 1e-12 * np.eye(arm4.n_x),
                           x_hat0=arm4.pose_state(0.03, -0.02), P0=_p0(arm4))
    assert ukf.points_fn.Wm[0] == 0.0 and ukf.points_fn.Wc[0] == 2.0
    smallest = []
    for k in range(0, run4.t.size - 1, int(round(TS / 1e-3))):
        y = SENSORS.measure(arm4, run4.x[k], run4.tau[k], run4.t[k], interval=TS)
        for stage in ("update", "predict"):
            if stage == "update":
                ukf.update(y, tau=run4.tau[k])
            else:
                ukf.predict(tau=run4.tau[k])
            np.linalg.cholesky(ukf.P)  # raises if P is not positive definite
            smallest.append(np.linalg.eigvalsh(0.5 * (ukf.P + ukf.P.T)).min())
    assert len(smallest) == 40 and min(smallest) > 0
    assert abs(ukf.x[arm4.i_phi] - run4.x[-1, arm4.i_phi]) < 0.03  # and it moves towards phi


def test_a_mesh_too_fine_for_the_observability_check_gets_a_clear_error():
    # 32 + 32 elements with structural damping: a cluster of some 90 overdamped poles near
    # -1/beta whose Krylov powers do not survive an SVD; the error says what to do instead
    arm = FlexibleArm(ArmParameters(n_elements=(32, 32), structural_damping=(1e-4, 1e-4)))
    sys = linearize(arm, 0.768, 0.384, outputs=("phi", "gamma"))
    try:
        info = check_observability(sys, ("phi", "gamma"), raise_error=False)
    except DesignError as exc:
        assert "design_lqg_reduced" in str(exc) and "132-state" in str(exc)
    else:  # where the SVD converges the result is a rank, not garbage
        assert 0 < info.rank <= sys.nstates


def test_the_observable_dimension_never_exceeds_the_state_count_on_fine_meshes():
    # clusters of close eigenvalues overlap on fine meshes; each state is counted in one
    # (before, 12 + 12 undamped gave rank 57 for 52 states)
    for n, damping in ((12, 0.0), (12, 1e-4), (16, 0.0)):
        arm = FlexibleArm(ArmParameters(n_elements=(n, n), structural_damping=(damping,
                                                                                damping)))
        sys = linearize(arm, 0.768, 0.384, outputs=("phi", "gamma"))
        info = check_observability(sys, ("phi", "gamma"), raise_error=False)
        assert 0 < info.rank <= sys.nstates
        assert info.observable == (info.rank == sys.nstates) and (
            info.observable == (not info.unobservable))
