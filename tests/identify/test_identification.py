"""First look at data: Welch/CSD frequency response, ERA and peak modes, excitation design."""

import numpy as np
import pytest

import flexctl as fc
from flexctl.errors import ParameterError
from flexctl.identify.calibration import Experiment
from flexctl.identify.experiment import dlsim, f64, zoh
from flexctl.identify.identification import (
    design_excitation,
    frequency_response,
    measured_modes,
    mode_table,
)

TS = 1e-3
PARAMS = fc.ArmParameters(n_elements=(3, 3), hub_inertia=3e-4, structural_damping=(2e-4, 2e-4))


@pytest.fixture(scope="module")
def random_torque():
    """8 s of white torque on joint 1 through the linear arm: a long, exactly known record."""
    arm = fc.FlexibleArm(PARAMS)
    sys = fc.linearize(arm, 0.3, 0.5, outputs=("phi", "tip_deflection"))
    U = np.zeros((8000, 2))
    U[:, 0] = 1e-3 * np.random.default_rng(3).standard_normal(8000)
    Ad, Bd = zoh(np.asarray(sys.A), np.asarray(sys.B), TS)
    Y = dlsim(f64(Ad), f64(Bd), f64(sys.C), f64(sys.D), f64(U)) + sys.operating_point.y0
    exp = Experiment(np.arange(8000) * TS, U, {"phi": Y[:, 0], "tip_deflection": Y[:, 1]},
                     pose=(0.3, 0.5), source="white")
    return exp, sys


def test_frequency_response_matches_the_model(random_torque):
    exp, sys = random_torque
    frf = frequency_response(exp, "tip_deflection", band=(5.0, 100.0), segments=8)
    d = fc.linearize(fc.FlexibleArm(PARAMS), 0.3, 0.5, outputs=("tip_deflection",))
    import control as ct

    dz = ct.c2d(d, TS, "zoh")
    exact = np.asarray(dz(np.exp(2j * np.pi * frf.frequency * TS)))[0, 0]
    good = frf.coherence > 0.95
    assert good.mean() > 0.5
    err = np.abs(frf.response[good] - exact[good]) / np.abs(exact[good])
    assert np.median(err) < 0.05


def test_peaks_and_era_find_the_modes_the_model_has(random_torque):
    exp, _ = random_torque
    peaks = measured_modes(exp, method="peaks", outputs=("tip_deflection",), band=(5.0, 100.0))
    table = mode_table(peaks, PARAMS)
    assert len(table) >= 2
    first = table.iloc[0]
    resolution = 100 * (4 + 1) / (2 * 8.0) / first.model_hz  # of the 4-segment estimate, %
    assert abs(first.error_percent) < resolution
    assert first.measured_damping < 5 * first.model_damping


def test_era_of_a_closed_loop_step_gives_the_loop_s_dominant_mode():
    pd = fc.PD(sample_time=TS, joint2="motor")
    man = fc.Maneuver(start=(0.3, 0.5), end=(0.35, 0.47), profile="step", t_start=0.01)
    res = fc.simulate(fc.FlexibleArm(PARAMS), pd, man, 0.4, TS)
    theta, dtheta, _ = man(res.t)
    exp = Experiment(res.t, res.tau, {"tip_deflection": res.tip_deflection}, controller=pd,
                     reference=np.hstack((theta, dtheta)), pose=(0.3, 0.5))
    est = measured_modes(exp, band=(10.0, 100.0), order=10)
    assert est.info["loop"] == "closed" and len(est) >= 1
    table = mode_table(est, PARAMS)
    assert abs(table.error_percent.iloc[0]) < 1.0
    assert table.measured_damping.iloc[0] == pytest.approx(table.model_damping.iloc[0], rel=0.1)
    wrong = mode_table(est, PARAMS.replace(flexural_rigidity=(0.312, 0.312)))
    assert abs(wrong.error_percent.iloc[0]) > 5.0


def test_excitation_keeps_the_nonlinear_arm_within_the_deflection_bound():
    arm = fc.FlexibleArm(PARAMS)
    exc = design_excitation(arm, (10.0, 80.0), duration=0.25, sample_time=TS, pose=(0.3, 0.5),
                            max_deflection=2e-3)
    assert exc.tau[:, 1].max() == 0.0 and np.max(np.abs(exc.tau[:, 0])) == pytest.approx(
        exc.amplitude)
    res = fc.simulate(arm, exc.controller, exc.maneuver, exc.duration - TS, TS)
    assert isinstance(exc.controller, fc.OpenLoop)
    np.testing.assert_allclose(res.tau[:-1], exc.tau[:-1])  # played as it is
    peak = max(np.abs(res.tip_deflection).max(), np.abs(res.joint2_deflection).max())
    assert 0.9 * 2e-3 < peak < 1.1 * 2e-3
    assert exc.peak_rotation[0] > 0
    multi = design_excitation(arm, (10.0, 80.0), duration=0.25, kind="multisine")
    assert multi.peak_deflection == pytest.approx(fc.identify.identification.SMALL_DEFLECTION * 0.3)


def test_bands_the_record_cannot_resolve_are_refused(random_torque):
    exp, _ = random_torque
    with pytest.raises(ParameterError, match=r"white: 8000 samples \(8 s\) are too few for the "
                                             r"band 0\.5-100 Hz"):
        frequency_response(exp, "phi", band=(0.5, 100.0))
    with pytest.raises(ParameterError, match="above the Nyquist frequency 500 Hz of column 't'"):
        frequency_response(exp, "phi", band=(5.0, 600.0))
    with pytest.raises(ParameterError, match="too short for the band"):
        design_excitation(fc.FlexibleArm(PARAMS), (1.0, 50.0), duration=0.5)
    with pytest.raises(ParameterError, match="must stay below 400 Hz"):
        design_excitation(fc.FlexibleArm(PARAMS), (10.0, 450.0), duration=0.5)


def test_a_stabilisation_diagram_keeps_the_modes_that_persist_across_orders(random_torque):
    # 8 s of white torque, open loop: ERA at orders 12, 16, 20 on 200 Markov parameters. Order
    # 20 alone also returns noise modes that the lower orders do not have.
    exp, _ = random_torque
    est = measured_modes(exp, band=(5.0, 200.0), order=(12, 16, 20), markov=200)
    orders, single, _ = zip(*est.info["stabilisation"])
    assert orders == (12, 16, 20) and 4 <= len(est) < len(single[-1])
    model = np.sort(fc.identify.identification.model_peak_frequencies(
        PARAMS, fc.FrequencyExperiment(np.array([1.0, 2.0, 3.0]), {("phi", "tau1"): np.ones(3)},
                                       (0.3, 0.5))))

    def nearest(freqs):
        return np.min(np.abs(np.asarray(freqs)[:, None] / model[None] - 1), axis=1)

    assert np.all(nearest(est.frequencies) < 0.02)   # every kept mode is one of the model's
    assert np.any(nearest(single[-1]) > 0.1)         # a dropped one was nobody's
