"""Calibration on synthetic truth: closed-loop records of a known arm, fitted from the defaults."""

import dataclasses

import numpy as np
import pytest

import flexctl as fc
from flexctl.errors import DesignError, ParameterError
from flexctl.identify.calibration import (
    Experiment,
    _Param,
    _uncertainty,
    calibrate,
    fit_names,
    predict,
)

TS = 1e-3
COUNT = 2 * np.pi / 2**14  # one count of a 14-bit encoder, rad
BASE = fc.ArmParameters(n_elements=(3, 3))  # the paper's defaults on a small mesh
TRUE = BASE.replace(hub_inertia=3e-4,
                    flexural_rigidity=tuple(0.8 * e for e in BASE.flexural_rigidity),
                    structural_damping=(2e-4, 2e-4))
PD = fc.PD(sample_time=TS, joint2="motor")  # the paper's gains, digital, motor encoder


def record(maneuver, seed, t_final=0.6, *, tabulated=True):
    """A closed-loop record of the true arm: 14-bit encoders with noise, a strain-gauge tip
    deflection, a noisy torque log."""
    res = fc.simulate(fc.FlexibleArm(TRUE), PD, maneuver, t_final, TS)
    rng = np.random.default_rng(seed)
    enc = np.column_stack((res.phi, res.gamma))
    enc = np.round((enc + 1e-4 * rng.standard_normal(enc.shape)) / COUNT) * COUNT
    tau = res.tau + 1e-4 * rng.standard_normal(res.tau.shape)
    tip = res.tip_deflection + 5e-6 * rng.standard_normal(res.t.size)
    theta, dtheta, _ = maneuver(res.t)
    ref = np.hstack((theta, dtheta)) if tabulated else maneuver
    return Experiment(res.t, tau, {"phi": enc[:, 0], "gamma": enc[:, 1], "tip_deflection": tip},
                      controller=PD,
                      reference=ref, source=f"run{seed}")


@pytest.fixture(scope="module")
def runs():
    # set-point steps at two poses, logged as tables: re-simulated as steps on the nonlinear arm
    steps = [fc.Maneuver(start=(0.3, 0.5), end=(0.6, 0.35), profile="step", t_start=0.02),
             fc.Maneuver(start=(0.0, 1.2), end=(0.2, 1.5), profile="step", t_start=0.02)]
    return [record(m, seed) for seed, m in enumerate(steps, start=1)]


@pytest.fixture(scope="module")
def fitted(runs):
    return calibrate(BASE, runs, fit=("hub_inertia", "flexural_rigidity", "structural_damping"))


def test_fit_from_the_defaults_recovers_the_true_arm_within_2_percent(fitted):
    assert fitted.success and fitted.models == ("nonlinear", "nonlinear")
    truth = {"hub_inertia": 3e-4, "flexural_rigidity": 0.8 * 0.39, "structural_damping": 2e-4}
    for name, value in truth.items():
        p = fitted[name]
        assert p.identifiable
        assert p.value == pytest.approx(value, rel=0.02), name
        assert p.ci95[0] < p.value < p.ci95[1]
    # the fit improves every channel by a large factor, down to the noise and quantisation
    for before, after in zip(fitted.rms_before, fitted.rms_after):
        assert np.all(after < before / 4)
    assert fitted.params.flexural_rigidity == pytest.approx((0.312, 0.312), rel=0.02)
    assert fitted.params.n_elements == BASE.n_elements  # unfitted fields kept


def test_a_parameter_without_effect_is_reported_unidentifiable(fitted, runs):
    report = fitted.report()
    assert "run1" in report and "run2" in report and "identified by the data" in report
    # joint 1's mass sits on the fixed axis: no record can determine it (from a start whose
    # other fields are right, so that the fit explains its data and may claim identifiability)
    start = BASE.replace(flexural_rigidity=TRUE.flexural_rigidity,
                         structural_damping=TRUE.structural_damping)
    res = calibrate(start, runs[0].with_outputs(["phi"]), fit=("hub_inertia", "joint1_mass"),
                    model="linear", max_nfev=5)
    assert res.success and res.check.passed
    p = res["joint1_mass"]
    assert not p.identifiable and p.value == start.joint1_mass and not np.isfinite(p.std_error)
    assert res["hub_inertia"].identifiable
    assert any("joint1_mass is not identifiable" in s for s in res.statements)
    assert "NO" in res.report()
    # its repr is one short line, not every prediction array
    text = repr(res)
    assert "\n" not in text and len(text) < 200, text
    assert "joint1_mass=" in text and "(+-inf)" in text and "hub_inertia=" in text


def test_a_design_on_the_calibrated_arm_matches_the_design_on_the_true_one(fitted):
    pose = (0.3, 0.5)
    designs = {}
    for name, params in (("true", TRUE), ("calibrated", fitted.params), ("start", BASE)):
        designs[name] = fc.design_lqr(fc.FlexibleArm(params), pose=pose, sample_time=TS)
    K_true = designs["true"].K

    def gain_error(name):
        return np.linalg.norm(designs[name].K - K_true) / np.linalg.norm(K_true)

    assert gain_error("calibrated") < 0.02
    assert gain_error("start") > 10 * gain_error("calibrated")
    p_true = np.sort_complex(designs["true"].poles)
    p_cal = np.sort_complex(designs["calibrated"].poles)
    assert np.max(np.abs(p_cal - p_true)) < 2e-3  # discrete poles, |z| ~ 1


def test_correlated_estimates_are_reported_not_separately_identifiable():
    # Two parameters that move the data the same way: the Jacobian has two equal columns.
    rng = np.random.default_rng(0)
    col = rng.standard_normal(200)
    J = np.column_stack((col, col * (1 + 1e-9), rng.standard_normal(200)))
    spec = [_Param("hub_inertia", "hub_inertia", None, 1e-4),
            _Param("rotor_inertia", "rotor_inertia", None, 1e-4),
            _Param("payload_mass", "payload_mass", None, 2e-3)]
    params, z = fc.ArmParameters(), np.zeros(3)
    out, corr, statements = _uncertainty(spec, params, params, J, z, z - 5, z + 5)
    assert [p.identifiable for p in out] == [False, False, True]
    assert "hub_inertia and rotor_inertia are not separately identifiable" in statements[0]
    assert abs(corr[2, 0]) < 0.5


def test_nonlinear_resimulation_reproduces_a_large_maneuver(runs):
    # A rest-to-rest move of 0.2 rad: the linear model at the start pose is biased, the
    # re-simulated nonlinear loop is exact up to the sensor noise and quantisation.
    man = fc.Maneuver(start=(0.3, 0.5), end=(0.5, 0.5), profile="quintic", duration=0.4)
    exp = record(man, 7, t_final=0.5, tabulated=False)
    exact = predict(TRUE, exp, model="nonlinear")
    linear = predict(TRUE, dataclasses.replace(exp, reference=exp.reference_samples()))
    data = np.hstack((exp.y, exp.tau))
    err_nl = np.sqrt(np.mean((exact - data) ** 2, axis=0))
    err_lin = np.sqrt(np.mean((linear - data) ** 2, axis=0))
    assert np.all(err_nl[:2] < 1.5 * np.hypot(1e-4, COUNT / np.sqrt(12)))  # encoders
    assert err_nl[2] < 1.5 * 5e-6  # the strain gauge's noise
    assert err_lin[2] > 5 * err_nl[2]


def test_open_loop_prediction_matches_the_nonlinear_arm_for_small_torques():
    arm = fc.FlexibleArm(TRUE)
    t = np.arange(150) * TS
    tau = np.column_stack((2e-3 * np.sin(2 * np.pi * 12 * t), -1e-3 * np.sin(2 * np.pi * 20 * t)))
    x, X = arm.pose_state(0.2, 0.6), []
    from scipy.integrate import solve_ivp

    for k in range(t.size):  # zero-order hold, sample by sample
        X.append(x)
        x = solve_ivp(lambda _t, y, u=tau[k]: arm.dynamics(_t, y, u), (0, TS), x,
                      rtol=1e-8, atol=1e-11).y[:, -1]
    X = np.array(X)
    acc = fc.output_function(arm, ("tip_acceleration",))(X, tau)[:, 0]  # an accelerometer
    exp = Experiment(t, tau, {"phi": X[:, arm.i_phi], "tip_deflection": arm.tip_deflection(
        X[:, : arm.n_q]), "tip_acceleration": acc}, pose=(0.2, 0.6))
    y = predict(TRUE, exp)
    for k in range(3):
        assert np.max(np.abs(y[:, k] - exp.y[:, k])) < 3e-3 * np.ptp(exp.y[:, k])


def test_experiment_checks_its_data():
    t = np.arange(10) * 1e-3
    tau = np.zeros((10, 2))
    bad = np.zeros(10)
    bad[4] = np.nan
    with pytest.raises(ParameterError, match=r"lab\.csv: column 'gamma' has 1 NaN .*row 4"):
        Experiment(t, tau, {"phi": np.zeros(10), "gamma": bad}, source="lab.csv")
    with pytest.raises(ParameterError, match=r"sample time 0\.002 s disagrees with column 't'"):
        Experiment(t, tau, {"phi": np.zeros(10)}, sample_time=2e-3, pose=(0, 0))
    t2 = t.copy()
    t2[5] += 3e-4
    with pytest.raises(ParameterError, match="not uniformly spaced"):
        Experiment(t2, tau, {"phi": np.zeros(10)}, pose=(0, 0))
    with pytest.raises(ParameterError, match="give pose"):
        Experiment(t, tau, {"tip_y": np.zeros(10)})
    with pytest.raises(ParameterError, match="needs its reference"):
        Experiment(t, tau, {"phi": np.zeros(10)}, pose=(0, 0), controller=PD)
    exp = Experiment(t, tau, {"phi": np.full(10, 0.1), "gamma": np.full(10, 0.2)})
    assert exp.pose == (0.1, pytest.approx(0.3)) and exp.sample_time == pytest.approx(1e-3)
    with pytest.raises(ParameterError, match="column 'phi_hub' is not an output"):
        predict(BASE, Experiment(t, tau, {"phi_hub": np.zeros(10)}, pose=(0, 0)))


def test_calibrate_refuses_what_it_cannot_fit(runs):
    assert "flexural_rigidity[2]" in fit_names() and "n_elements" not in fit_names()
    with pytest.raises(ParameterError, match="cannot fit 'n_elements'"):
        calibrate(BASE, runs[0], fit=["n_elements"])
    with pytest.raises(ParameterError, match="twice"):
        calibrate(BASE, runs[0], fit="flexural_rigidity,flexural_rigidity[1]")
    with pytest.raises(ParameterError, match="no controller"):
        calibrate(BASE, dataclasses.replace(runs[0], controller=None), fit=["hub_inertia"])
    with pytest.raises(ParameterError, match="outside its bounds"):
        calibrate(BASE, runs[0], fit=["hub_inertia"], bounds={"hub_inertia": (2e-4, 1e-3)})


def test_figure_shows_measured_start_and_fitted_for_every_channel(fitted):
    import matplotlib.pyplot as plt

    from flexctl.plots import plot_calibration

    fig = plot_calibration(fitted)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == sum(len(c) for c in fitted.channels)
    for ax in axes:
        assert len(ax.get_lines()) == 3 and "(" in ax.get_ylabel() and "[" not in ax.get_ylabel()
    assert {t.get_text() for t in fig.legends[0].get_texts()} == {
        "measured", "model, start", "model, fitted"}
    assert axes[0].get_ylabel() == "phi (rad)" and "tau1 (N m)" in [a.get_ylabel() for a in axes]
    plt.close(fig)


def test_an_experiment_that_starts_in_motion_says_so_with_initial_state():
    # A tap test: the PD holds the pose, the record starts just after a tap gave the tip and
    # the hub a velocity. Fitted on the linear loop from that state, the truth comes back.
    arm, pose = fc.FlexibleArm(TRUE), (0.3, 0.5)
    tap = {"dU2_3": 0.3, "dphi": 0.2}
    x0 = arm.pose_state(*pose)
    names = arm.coordinate_names + arm.rate_names
    for name, v in tap.items():
        x0[names.index(name)] = v
    res = fc.simulate(arm, PD, fc.Maneuver(start=pose, end=pose, profile="step"), 0.3, TS, x0=x0)
    rng = np.random.default_rng(3)
    enc = np.column_stack((res.phi, res.gamma)) + 1e-4 * rng.standard_normal((res.t.size, 2))
    enc = np.round(enc / COUNT) * COUNT
    meas = {"phi": enc[:, 0], "gamma": enc[:, 1],
            "tip_deflection": res.tip_deflection + 5e-6 * rng.standard_normal(res.t.size)}
    ref = np.tile([*pose, 0.0, 0.0], (res.t.size, 1))
    exp = Experiment(res.t, res.tau, meas, controller=PD, reference=ref, source="tap", pose=pose,
                     initial_state=tap)
    np.testing.assert_array_equal(exp.start_state(arm), x0)
    at_rest = dataclasses.replace(exp, initial_state=None)
    err = [np.sqrt(np.mean((predict(TRUE, e, model="linear")[:, 2] - meas["tip_deflection"]) ** 2))
           for e in (exp, at_rest)]
    assert err[0] < 2e-5 < 0.1 * err[1]  # from rest the model misses the ring-down
    res = calibrate(BASE, exp, fit=("hub_inertia", "flexural_rigidity", "structural_damping"),
                    model="linear")
    for name, value in {"hub_inertia": 3e-4, "flexural_rigidity": 0.312,
                        "structural_damping": 2e-4}.items():
        assert res[name].value == pytest.approx(value, rel=0.02), name
    with pytest.raises(ParameterError, match="tap: initial_state names 'U2_9', not a state"):
        predict(BASE, dataclasses.replace(exp, initial_state={"U2_9": 1.0}))
    with pytest.raises(ParameterError, match="the start angles are the pose"):
        dataclasses.replace(exp, initial_state={"phi": 0.1})


def test_an_lqg_record_is_re_simulated_on_the_model_s_exact_readings():
    # The lab's LQG (designed on an earlier guess of the arm) read 14-bit encoders with noise.
    # The re-simulation runs the same law on the model's exact readings: the noise it fed
    # back stays in the residual, and the fit of the stiffnesses and the hub is unbiased.
    from flexctl.design.lqg import design_lqg
    from flexctl.design.sensors import Sensors

    guess = fc.FlexibleArm(BASE.replace(hub_inertia=2e-4, flexural_rigidity=(0.35, 0.35)))
    pose = (0.3, 0.5)
    K = fc.design_lqr(guess, pose=pose, sample_time=TS).K
    lqg = design_lqg(fc.linearize(guess, *pose), K, sample_time=TS, Qn=1e-3,
                     sensors=Sensors(noise_std=1e-4, quantization=COUNT, seed=5))
    man = fc.Maneuver(start=pose, end=(0.35, 0.45), profile="step", t_start=0.02)
    res = fc.simulate(fc.FlexibleArm(TRUE), lqg, man, 0.4, TS)
    theta, dtheta, _ = man(res.t)
    rng = np.random.default_rng(0)
    enc = np.column_stack((res.phi, res.gamma)) + 1e-4 * rng.standard_normal((res.t.size, 2))
    enc = np.round(enc / COUNT) * COUNT
    exp = Experiment(res.t, res.tau, {
        "phi": enc[:, 0], "gamma": enc[:, 1],
        "tip_deflection": res.tip_deflection + 5e-6 * rng.standard_normal(res.t.size)},
        controller=lqg, reference=np.hstack((theta, dtheta)), pose=pose, source="lqg")
    known = BASE.replace(structural_damping=TRUE.structural_damping)
    fit = calibrate(known, exp, fit=("hub_inertia", "flexural_rigidity"), reweight=False)
    assert fit.models == ("nonlinear",)
    assert fit["hub_inertia"].value == pytest.approx(3e-4, rel=0.02)
    assert fit["flexural_rigidity"].value == pytest.approx(0.312, rel=0.02)
    with pytest.raises(ParameterError, match="'lqg' has its own state.*model='nonlinear'"):
        predict(known, exp, model="linear")


def test_a_start_whose_re_simulation_diverges_is_refused():
    # The paper's digital PD (1 ms, motor encoder) does not stabilise the paper's arm on a
    # 4 + 4 mesh: its highest modes alias, |z| = 1.05 per sample. Over a 1 s step record
    # the re-simulation grows by 1e21: a fit from there has nothing to follow.
    n = 1000
    t = np.arange(n) * TS
    ref = np.tile([0.3, 0.5, 0.0, 0.0], (n, 1))
    ref[20:, 0] = 0.35
    exp = Experiment(t, np.zeros((n, 2)), {"phi": ref[:, 0]}, controller=PD, reference=ref,
                     pose=(0.3, 0.5), source="run")
    # (the nonlinear arm's loop ends in a limit cycle of tens of N m, far from the record)
    with pytest.raises(DesignError, match=r"run: the re-simulation of the record with the start "
                                          r"model diverges \(largest sampled loop pole of the "
                                          r"linear model \|z\| = 1\.05\d*\): its tau\d strays "
                                          r".*at the pose \(0\.3, 0\.5\)"):
        calibrate(fc.ArmParameters(n_elements=(4, 4)), exp, fit=["hub_inertia"])


def test_a_marginal_linear_loop_whose_record_re_simulates_finite_is_fitted_with_a_warning():
    """The paper's PD on beta (1 ms) leaves the undamped Table I arm's highest mode marginally
    unstable in the linear loop; the record of a set-point step is finite and so is its
    nonlinear re-simulation: the fit is decided on that, and recovers the arm."""
    start = fc.ArmParameters()  # Table I, 4 + 4 elements
    true = start.replace(hub_inertia=3e-4,
                         flexural_rigidity=tuple(0.8 * e for e in start.flexural_rigidity))
    pd = fc.PD(sample_time=TS)  # on beta
    man = fc.Maneuver(start=(0.0, 0.0), end=(0.3, 0.15), profile="step", t_start=0.01)
    res = fc.simulate(fc.FlexibleArm(true), pd, man, 0.4, TS)
    enc = np.round(np.column_stack((res.phi, res.beta)) / COUNT) * COUNT
    theta, dtheta, _ = man(res.t)
    exp = Experiment(res.t, res.tau, {"phi": enc[:, 0], "beta": enc[:, 1]}, controller=pd,
                     reference=np.hstack((theta, dtheta)), source="undamped")
    from flexctl.identify.experiment import closed_loop_matrix

    radius = np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(fc.FlexibleArm(start), exp))))
    assert radius > 1.0  # the linear loop of the start is not stable
    fit = calibrate(start, exp, fit=("flexural_rigidity", "hub_inertia"))
    assert fit.models == ("nonlinear",) and fit.success
    (warning,) = fit.warnings
    assert warning.startswith("undamped: the linear loop of the start model at the pose (0, 0) "
                              f"is not stable (largest sampled loop pole |z| = {radius:.4f}")
    assert "nonlinear re-simulation of the record stays finite and near it: the fit goes on" \
        in warning
    assert fit["flexural_rigidity"].value == pytest.approx(0.312, rel=0.01)
    assert fit["hub_inertia"].value == pytest.approx(3e-4, rel=0.01)
