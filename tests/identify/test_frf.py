"""Measured frequency responses: the model's FRF, and fits of FRFs from the paper's defaults."""

import control as ct
import numpy as np
import pytest

import flexctl as fc
from flexctl.errors import ParameterError
from flexctl.identify.calibration import Experiment, calibrate
from flexctl.identify.frf import FrequencyExperiment, model_frequency_response
from flexctl.identify.identification import frequency_experiment, model_peak_frequencies

TS = 1e-3
COUNT = 2 * np.pi / 2**14  # one count of a 14-bit encoder, rad
BASE = fc.ArmParameters(n_elements=(3, 3))  # the paper's defaults on a small mesh
TRUE = BASE.replace(hub_inertia=3e-4,
                    flexural_rigidity=tuple(0.8 * e for e in BASE.flexural_rigidity),
                    structural_damping=(2e-4, 2e-4))
FIT = ("hub_inertia", "flexural_rigidity", "structural_damping")
TRUTH = {"hub_inertia": 3e-4, "flexural_rigidity": 0.8 * 0.39, "structural_damping": 2e-4}
PD = fc.PD(sample_time=TS, joint2="motor")
POSE = (0.3, 0.5)


def _channels(f, keys, **kw):
    return FrequencyExperiment(f, {k: np.ones(f.size) for k in keys}, POSE, **kw)


def test_model_response_agrees_with_python_control():
    arm = fc.FlexibleArm(BASE)
    f = np.linspace(2.0, 150.0, 40)
    sys = fc.linearize(arm, *POSE, outputs=("phi", "tip_acceleration"))
    keys = [("phi", "tau1"), ("tip_acceleration", "tau2")]
    G = model_frequency_response(BASE, _channels(f, keys))
    exact = sys(2j * np.pi * f)
    np.testing.assert_allclose(G[:, 0], exact[0, 0], rtol=1e-7)
    np.testing.assert_allclose(G[:, 1], exact[1, 1], rtol=1e-7)
    sd = ct.c2d(sys, TS, "zoh")
    z = np.exp(2j * np.pi * f * TS)
    G = model_frequency_response(BASE, _channels(f, keys, sample_time=TS))
    np.testing.assert_allclose(G[:, 1], sd(z)[1, 1], rtol=1e-7)
    # the digital PD's loop: tau = F r - K x + d, from python-control's state space
    K, F = PD.state_feedback(arm)
    A, B, C, D = sd.A, sd.B, sd.C, sd.D
    loop = ct.ss(A - B @ K, np.hstack((B, B @ F)), np.vstack((C - D @ K, -K)),
                 np.block([[D, D @ F], [np.eye(2), F]]), TS)
    keys = [("phi", "d1"), ("tip_acceleration", "phi_ref"), ("tau2", "beta_ref")]
    G = model_frequency_response(BASE, _channels(f, keys, controller=PD))
    exact = loop(z)
    for j, (row, col) in enumerate([(0, 0), (1, 2), (3, 3)]):
        np.testing.assert_allclose(G[:, j], exact[row, col], rtol=1e-6)


@pytest.fixture(scope="module")
def swept_sine():
    """A swept-sine analyser's plant FRFs of the true arm: 2 % complex noise, log spacing."""
    f = np.geomspace(2.0, 150.0, 100)
    keys = [("phi", "tau1"), ("tip_acceleration", "tau1"), ("gamma", "tau2")]
    G = model_frequency_response(TRUE, _channels(f, keys))
    rng = np.random.default_rng(4)
    G = G * (1 + 0.02 * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape)))
    return FrequencyExperiment(f, {k: G[:, j] for j, k in enumerate(keys)}, POSE,
                               source="swept sine")


def _check(res, factor=4):
    for name, value in TRUTH.items():
        p = res[name]
        assert p.identifiable and p.value == pytest.approx(value, rel=0.02), name
        assert p.ci95[0] < p.value < p.ci95[1]
    for before, after in zip(res.rms_before, res.rms_after):
        assert np.all(after < before / factor)


def test_fit_of_a_swept_sine_from_the_defaults_is_within_2_percent(swept_sine):
    res = calibrate(BASE, swept_sine, fit=FIT)  # init="auto": the modal start first
    assert res.success and res.models == ("frequency",)
    _check(res)
    measured = res.info["modes"]["measured"][0]
    truth = model_peak_frequencies(TRUE, swept_sine)
    assert measured.size >= 3
    assert np.all(np.min(np.abs(measured[:, None] / truth[None] - 1), axis=1) < 0.01)
    # the residual is at the noise: 2 % per real part is a log-ratio of 0.02 rms
    assert np.all(np.abs(res.rms_after[0] - 0.02) < 0.005)
    assert "swept sine: RMS log-ratio residual" in res.report()
    assert res.channels == (("phi/tau1", "tip_acceleration/tau1", "gamma/tau2"),)


def test_from_the_defaults_without_the_modal_start_the_fit_stops_in_a_wrong_minimum(
        swept_sine):
    # The first model resonance (25 Hz) locks onto the wrong measured one (the truth's second,
    # 27 Hz): a local minimum with residuals ten times the noise. Matching the peaks first
    # (init="modes", the default "auto" for frequency data) leads out of it.
    stuck = calibrate(BASE, swept_sine, fit=FIT, init="start", max_nfev=30, reweight=False)
    assert np.all(stuck.rms_after[0] > 5 * 0.02)
    assert abs(stuck["hub_inertia"].value / TRUTH["hub_inertia"] - 1) > 0.3
    res = calibrate(BASE, swept_sine, fit=FIT, init="modes")
    assert res["hub_inertia"].value == pytest.approx(TRUTH["hub_inertia"], rel=0.02)
    assert np.all(res.rms_after[0] < stuck.rms_after[0] / 4)


@pytest.fixture(scope="module")
def prbs_loop():
    """2 s of the nonlinear true arm under the digital PD, its hub reference a random
    staircase (+-0.01 rad, 3-sample clock): quantised encoders, a noisy accelerometer."""
    n, rng = 2000, np.random.default_rng(1)
    level = np.repeat(rng.choice([-1.0, 1.0], size=n // 3 + 1), 3)[:n]
    level[-1] = 1.0
    jump = np.diff(np.r_[0.0, level])
    k = np.flatnonzero(jump)
    times, amps = np.r_[0.0, k[k > 0] * TS], np.r_[jump[0], jump[k[k > 0]]]
    man = fc.ShapedManeuver(start=POSE, end=(POSE[0] + 0.01, POSE[1]), duration=0.0,
                            profile="step", t_start=0.5 * TS, impulse_times=tuple(times),
                            impulse_amplitudes=tuple(amps / amps.sum()))
    arm = fc.FlexibleArm(TRUE)
    res = fc.simulate(arm, PD, man, (n - 1) * TS, TS)
    acc = fc.output_function(arm, ("tip_acceleration",))(res.x, res.tau)[:, 0]
    enc = np.column_stack((res.phi, res.gamma)) + 1e-4 * rng.standard_normal((n, 2))
    enc = np.round(enc / COUNT) * COUNT
    theta, dtheta, _ = man(res.t)
    return Experiment(res.t, res.tau + 1e-4 * rng.standard_normal((n, 2)),
                      {"phi": enc[:, 0], "gamma": enc[:, 1],
                       "tip_acceleration": acc + 0.02 * acc.std() * rng.standard_normal(n)},
                      controller=PD, reference=np.hstack((theta, dtheta)), pose=POSE,
                      source="prbs")


def test_fit_of_a_welch_estimate_of_nonlinear_closed_loop_data_is_within_2_percent(prbs_loop):
    frf = frequency_experiment(prbs_loop, ("phi", "tip_acceleration"), band=(5.0, 150.0))
    assert frf.channels == (("phi", "phi_ref"), ("tip_acceleration", "phi_ref"),
                            ("tau1", "phi_ref"), ("tau2", "phi_ref"))
    assert frf.sample_time == TS and frf.controller is PD and not frf.reference_rates
    assert np.median(frf.coherence[("tip_acceleration", "phi_ref")]) > 0.9
    res = calibrate(BASE, frf, fit=FIT, init="start")  # the loop's peaks are few and damped
    _check(res, factor=2)  # phi follows its reference closely already with the defaults


def test_a_frequency_response_mixes_with_time_series(swept_sine):
    # a short open-loop torque record at another pose, predicted by the linear model
    arm = fc.FlexibleArm(TRUE)
    t = np.arange(300) * TS
    tau = np.column_stack((2e-3 * np.sin(2 * np.pi * 12 * t), np.zeros(t.size)))
    sys = fc.linearize(arm, 0.0, 1.2, outputs=("phi", "tip_deflection"))
    y = ct.forced_response(ct.c2d(sys, TS, "zoh"), t, tau.T).outputs.T
    rng = np.random.default_rng(2)
    y = y + sys.operating_point.y0 + 1e-6 * rng.standard_normal(y.shape)
    record = Experiment(t, tau, {"phi": y[:, 0], "tip_deflection": y[:, 1]}, pose=(0.0, 1.2),
                        source="chirp")
    res = calibrate(BASE, [swept_sine, record], fit=FIT)
    assert res.models == ("frequency", "linear")
    _check(res)


def test_bad_frequency_records_are_refused(prbs_loop):
    f = np.array([1.0, 2.0, 3.0])
    with pytest.raises(ParameterError, match="closed-loop response; give the controller"):
        FrequencyExperiment(f, {("phi", "d1"): np.ones(3)}, POSE)
    with pytest.raises(ParameterError, match=r"'tau1/tau2': a torque is an output only"):
        FrequencyExperiment(f, {("tau1", "tau2"): np.ones(3)}, POSE, controller=PD)
    with pytest.raises(ParameterError, match="Nyquist"):
        FrequencyExperiment(np.array([1.0, 2.0, 600.0]), {("phi", "tau1"): np.ones(3)}, POSE,
                            sample_time=TS)
    with pytest.raises(ParameterError, match=r"lab: channel 'phi/tau1' has 1 NaN"):
        FrequencyExperiment(f, {("phi", "tau1"): [1, np.nan, 1]}, POSE, source="lab")
    with pytest.raises(ParameterError, match="positive and increasing"):
        FrequencyExperiment(f[::-1], {("phi", "tau1"): np.ones(3)}, POSE)
    with pytest.raises(ParameterError, match="'phi_hub' is not an output"):
        calibrate(BASE, FrequencyExperiment(f, {("phi_hub", "tau1"): np.ones(3)}, POSE),
                  fit=["hub_inertia"])
    with pytest.raises(ParameterError, match="prbs: a closed-loop record gives the loop's"):
        frequency_experiment(prbs_loop, "phi", input="tau1", band=(5.0, 150.0))
    with pytest.raises(ParameterError, match=r"prbs: 2000 samples \(2 s\) are too few"):
        frequency_experiment(prbs_loop, "phi", band=(2.0, 150.0))
    delayed = fc.Delayed(PD, 1)  # a law with its own state: no static feedback
    frf = FrequencyExperiment(f, {("phi", "phi_ref"): np.ones(3)}, POSE, controller=delayed)
    with pytest.raises(ParameterError, match="static state-feedback law"):
        calibrate(BASE, frf, fit=["hub_inertia"])


def test_figure_draws_magnitude_and_phase_of_every_channel(swept_sine):
    import matplotlib.pyplot as plt

    from flexctl.plots import plot_calibration

    res = calibrate(BASE, swept_sine, fit=["hub_inertia"], max_nfev=3, reweight=False)
    fig = plot_calibration(res)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 6 and all(len(ax.get_lines()) == 3 for ax in axes)
    assert axes[0].get_ylabel() == "magnitude (dB re 1 rad / N m)"
    assert axes[0].get_title().endswith("|phi/tau1|")
    assert axes[1].get_title().endswith("phase of phi/tau1")  # beside its magnitude
    assert axes[1].get_ylabel() == "phase (deg)"
    assert axes[-1].get_xlabel() == "frequency (Hz)" and axes[0].get_xscale() == "log"
    assert fig.get_size_inches()[1] <= 10.0  # one row per channel, within a screen
    plt.close(fig)
