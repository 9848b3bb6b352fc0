"""design_mpc: the program against an independent one, the LQR when no limit is active, the
limits in closed loop, the fallback, the solver record, gains files and the missing extra."""

import sys

import numpy as np
import pytest
import scipy.optimize

import flexctl
from flexctl.design import mpc as mpc_mod

pytest.importorskip("daqp")

TS = 2e-3
END = (0.768, 0.384)


@pytest.fixture(scope="module")
def arm():
    return flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=2))


@pytest.fixture(scope="module")
def weights():
    return flexctl.LQRWeights()


def _state(arm, rng, scale=1.0):
    x = arm.pose_state(*END)
    return x + scale * 1e-3 * rng.standard_normal(arm.n_x)


def _no_ref(arm, pose=END):
    return (np.asarray(pose), np.zeros(2), np.zeros(2))


def test_unconstrained_is_the_lqr(arm, weights):
    """Limits far away and the LQR terminal cost: the first move is the discrete LQR's,
    whatever the horizon (the finite-horizon problem with the Riccati terminal weight)."""
    lqr = flexctl.design_lqr(arm, weights, pose=END, sample_time=TS)
    rng = np.random.default_rng(0)
    for horizon in (1, 5, 20):
        c = flexctl.design_mpc(arm, END, sample_time=TS, horizon=horizon, weights=weights,
                               torque_limit=1e3)
        np.testing.assert_allclose(c.K, lqr.K, rtol=1e-12, atol=0)
        law = lqr.controller()
        for _ in range(3):
            x = _state(arm, rng)
            xc = c.initial_state(arm, x)
            tau = c.output(arm, 0.0, xc, x, _no_ref(arm))
            ref = law.output(arm, 0.0, np.zeros(0), x, _no_ref(arm))
            np.testing.assert_allclose(tau, ref, rtol=1e-6, atol=1e-9 * np.abs(ref).max())


def _independent_first_move(c, e0, u_prev):
    """The program by explicit prediction and scipy's bounded minimiser (no condensing)."""
    A, B, Q, R, N, P = c.A, c.B, c.Q, c.R, c.N, c.P
    hold = c.hold

    def cost(U):
        e, J = e0.copy(), 0.0
        for j, length in enumerate(hold):
            du = U[2 * j:2 * j + 2]
            for _ in range(length):
                J += e @ Q @ e + du @ R @ du + 2 * e @ N @ du
                e = A @ e + B @ du
        return J + e @ P @ e

    lim = np.tile(c.torque_limit, c.horizon)
    cons = []
    if c.rate_limit is not None:
        step = np.tile(c.rate_limit * c.sample_time, c.horizon)
        D = np.eye(2 * c.horizon) - np.eye(2 * c.horizon, k=-2)
        off = np.zeros(2 * c.horizon)
        off[:2] = u_prev
        cons = [scipy.optimize.LinearConstraint(D, off - step, off + step)]
    sol = scipy.optimize.minimize(cost, np.zeros(2 * c.horizon), method="trust-constr",
                                  bounds=scipy.optimize.Bounds(-lim, lim), constraints=cons,
                                  options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000})
    return sol.x[:2]


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
@pytest.mark.parametrize("hold, rate", [(None, None), (3, None), ((1, 1, 2, 4), 2.0)])
def test_program_against_an_independent_solution(arm, weights, solver, hold, rate):
    pytest.importorskip(solver)
    c = flexctl.design_mpc(arm, END, sample_time=TS, horizon=4, weights=weights,
                           torque_limit=0.03, rate_limit=rate, hold=hold, solver=solver)
    x = arm.pose_state(0.5, 0.2)  # far from the target: the limits are active
    xc = c.initial_state(arm, x)
    tau, iters, solved, _ = c.step(arm, 0.0, xc, x, _no_ref(arm))
    assert solved and iters >= 1
    e0 = c.T @ (x - arm.pose_state(*END))
    want = _independent_first_move(c, e0, xc[:2])
    np.testing.assert_allclose(tau, want, atol=1e-5 * 0.03)
    assert np.all(np.abs(tau) <= c.torque_limit)
    if rate is not None:
        assert np.all(np.abs(tau - xc[:2]) <= rate * TS * (1 + 1e-9))


def test_closed_loop_respects_limits_and_reports(arm, weights):
    c = flexctl.design_mpc(arm, END, sample_time=TS, horizon=6, weights=weights,
                           torque_limit=0.03, rate_limit=1.0)
    man = flexctl.Maneuver(profile="step")
    res = flexctl.simulate(arm, c, man, 0.2, dt_out=TS)
    assert np.all(np.abs(res.tau) <= 0.03 + 1e-12)  # no plant limit given: the command itself
    assert np.all(np.abs(np.diff(res.tau, axis=0)) <= 1.0 * TS * (1 + 1e-9))
    info = res.info["mpc"]
    assert info["solves"] == 100 and info["fallbacks"] == 0
    assert info["iterations"] >= info["max_iterations"] >= 1
    assert info["fallback_law"] == mpc_mod.FALLBACK
    assert np.any(np.abs(res.tau) > 0.03 - 1e-9)  # the limit acted


def test_fallback_is_named_and_counted(arm, weights, monkeypatch):
    c = flexctl.design_mpc(arm, END, sample_time=TS, horizon=3, weights=weights,
                           torque_limit=0.03)
    monkeypatch.setattr(mpc_mod.CondensedQP, "solve", lambda self, f, lo, hi: (None, 7))
    x = arm.pose_state(0.5, 0.2)
    xc = c.initial_state(arm, x)
    tau, iters, solved, _ = c.step(arm, 0.0, xc, x, _no_ref(arm))
    e0 = c.T @ (x - arm.pose_state(*END))
    assert not solved and iters == 7
    np.testing.assert_array_equal(tau, np.clip(-c.K @ e0, -0.03, 0.03))
    res = flexctl.simulate(arm, c, flexctl.Maneuver(profile="step"), 0.01, dt_out=TS)
    assert res.info["mpc"]["fallbacks"] == res.info["mpc"]["solves"] == 5


def test_analyze_is_the_unconstrained_law(arm, weights):
    c = flexctl.design_mpc(arm, END, sample_time=TS, horizon=5, weights=weights,
                           torque_limit=0.03)
    lqr = flexctl.design_lqr(arm, weights, pose=END, sample_time=TS).controller()
    a, b = flexctl.analyze(arm, c, END), flexctl.analyze(arm, lqr, END)
    np.testing.assert_allclose(np.sort_complex(a.poles), np.sort_complex(b.poles), atol=1e-9)


def test_reduced_design_model(arm, weights):
    c = flexctl.design_mpc(arm, END, sample_time=TS, horizon=5, weights=weights,
                           torque_limit=0.03, design_modes=1)
    assert len(c.design_states) == 8 and c.T.shape == (8, arm.n_x)  # 4 rigid + 2 modes
    assert np.max(np.abs(np.linalg.eigvals(c.A - c.B @ c.K))) < 1.0  # the design loop
    # on the undamped arm the truncated modes are left as they are: on the unit circle
    poles = flexctl.analyze(arm, c, END).poles
    assert np.max(np.abs(poles)) < 1.0 + 1e-9


def test_estimator_unconstrained_is_the_lqg(arm, weights):
    c = flexctl.design_mpc(arm, END, sample_time=TS, horizon=5, weights=weights,
                           torque_limit=1e3, measured=("phi", "gamma"))
    lqg = c.unconstrained()
    assert isinstance(lqg, flexctl.LQGController)
    rng = np.random.default_rng(1)
    x = _state(arm, rng)
    xc = c.initial_state(arm, x)
    xl = lqg.initial_state(arm, x)
    np.testing.assert_array_equal(xc[:xl.size], xl)
    for k in range(3):
        t = k * TS
        tau = c.output(arm, t, xc, x, _no_ref(arm))
        want = lqg.output(arm, t, xl, x, _no_ref(arm))
        np.testing.assert_allclose(tau, want, rtol=1e-6, atol=1e-9)
        xc = c.update(arm, t, xc, x, _no_ref(arm), tau)
        xl = lqg.update(arm, t, xl, x, _no_ref(arm), want)


def test_gains_file_round_trip(arm, weights, tmp_path):
    for kw in ({}, {"measured": ("phi", "gamma"), "rate_limit": 2.0, "hold": 2}):
        c = flexctl.design_mpc(arm, END, sample_time=TS, horizon=4, weights=weights,
                               torque_limit=(0.03, 0.02), **kw)
        path = flexctl.save_gains(tmp_path / "mpc.json", c, arm=arm)
        back = flexctl.load_gains(path).controller
        assert back == c and back.hold == c.hold
        x = arm.pose_state(0.5, 0.2)
        np.testing.assert_allclose(  # the same program: equal to the solver's rounding
            back.output(arm, 0.0, back.initial_state(arm, x), x, _no_ref(arm)),
            c.output(arm, 0.0, c.initial_state(arm, x), x, _no_ref(arm)), rtol=1e-12)


def test_validation(arm, weights):
    kw = dict(sample_time=TS, horizon=4, weights=weights, torque_limit=0.03)
    with pytest.raises(flexctl.ParameterError, match="horizon"):
        flexctl.design_mpc(arm, END, **{**kw, "horizon": 0})
    with pytest.raises(flexctl.ParameterError, match="torque_limit"):
        flexctl.design_mpc(arm, END, **{**kw, "torque_limit": -1.0})
    with pytest.raises(flexctl.ParameterError, match="hold"):
        flexctl.design_mpc(arm, END, **kw, hold=(1, 2))
    with pytest.raises(flexctl.ParameterError, match="solver"):
        flexctl.design_mpc(arm, END, **kw, solver="cvxopt")
    with pytest.raises(flexctl.ParameterError, match="terminal"):
        flexctl.design_mpc(arm, END, **kw, terminal="long")


def test_missing_solver_names_the_extra(arm, weights, monkeypatch):
    for name in mpc_mod.SOLVERS:  # a None entry makes ``import name`` raise ImportError
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(flexctl.MissingExtraError, match=r"flexctl\[mpc\]") as info:
        flexctl.design_mpc(arm, END, sample_time=TS, horizon=4, weights=weights,
                           torque_limit=0.03)
    assert "\n" not in str(info.value)
    with pytest.raises(flexctl.MissingExtraError, match=r"flexctl\[mpc\].*osqp"):
        mpc_mod.import_solver("osqp")


def test_compare_and_robustness_map(arm, weights):
    c = flexctl.design_mpc(arm, END, sample_time=TS, horizon=4, weights=weights,
                           torque_limit=0.03)
    lqr = flexctl.design_lqr(arm, weights, pose=END, sample_time=TS).controller()
    cmp = flexctl.compare(arm, {"mpc": c, "lqr": lqr}, flexctl.Maneuver(profile="step"), 0.3,
                          torque_limit=0.03, residual_window=0.3)
    assert list(cmp.table.index) == ["mpc", "lqr"]
    rm = flexctl.robustness_map(arm, c, payload_mass=[0.0, 0.005], poses=[END], max_workers=1)
    ref = flexctl.robustness_map(arm, lqr, payload_mass=[0.0, 0.005], poses=[END],
                                 max_workers=1)
    np.testing.assert_allclose(rm.table["sensitivity_peak_hz"], ref.table["sensitivity_peak_hz"])


def test_pickles_without_its_solver_workspace(arm, weights):
    import pickle

    c = flexctl.design_mpc(arm, END, sample_time=TS, horizon=4, weights=weights,
                           torque_limit=0.03)
    a = flexctl.simulate(arm, c, flexctl.Maneuver(profile="step"), 0.02, dt_out=TS)
    back = pickle.loads(pickle.dumps(c))
    assert back == c and "_qp_cache" not in back.__dict__
    b = flexctl.simulate(arm, back, flexctl.Maneuver(profile="step"), 0.02, dt_out=TS)
    np.testing.assert_allclose(b.tau, a.tau, rtol=1e-9, atol=1e-15)
