"""A fit that does not explain its data says so: the residual against the data's own noise."""

import math

import numpy as np
import pytest

import flexctl as fc
from flexctl.errors import ParameterError
from flexctl.identify.calibration import Experiment, calibrate
from flexctl.identify.fit_check import (
    NOISE_FACTOR,
    check_fit,
    noise_level,
    quantization_step,
)

TS = 1e-3
COUNT = 2 * np.pi / 2**14  # one count of a 14-bit encoder, rad
START = fc.ArmParameters(n_elements=(3, 3))
TRUE = START.replace(hub_inertia=3e-4,
                     flexural_rigidity=tuple(0.8 * e for e in START.flexural_rigidity),
                     structural_damping=(1e-4, 1e-4))


def test_quantisation_step_and_noise_level_are_read_from_the_record():
    rng = np.random.default_rng(3)
    t = np.arange(2000) * TS
    smooth = 0.4 * np.sin(2 * np.pi * 1.3 * t)
    counts = np.round(smooth / COUNT) * COUNT
    assert quantization_step(counts) == pytest.approx(COUNT, rel=1e-9)
    assert quantization_step(smooth) == 0.0  # not on a grid
    assert quantization_step(np.zeros(10)) == 0.0  # flat: no step to find
    noisy = smooth + 2e-4 * rng.standard_normal(t.size)
    assert noise_level(noisy) == pytest.approx(2e-4, rel=0.1)
    assert noise_level(smooth) < 2e-5  # a smooth signal's curvature is far below it


def test_the_rule_is_ten_times_the_noise_per_channel():
    rng = np.random.default_rng(4)
    slow = 0.01 * np.sin(2 * np.pi * np.arange(500) * TS)  # an encoder that barely moves
    d = np.column_stack((np.round(slow / COUNT) * COUNT, 1e-3 * rng.standard_normal(500)))
    sigma_q = COUNT / math.sqrt(12)
    ok = check_fit([("rec", ("phi", "tau1"), d, np.array([9 * sigma_q, 5e-3]))])
    phi, tau1 = ok.channels
    assert phi.basis == "quantisation" and phi.noise == pytest.approx(sigma_q, rel=1e-9)
    assert phi.quantization == pytest.approx(COUNT, rel=1e-9)
    assert tau1.basis == "estimated" and tau1.noise == pytest.approx(1e-3, rel=0.2)
    assert NOISE_FACTOR == 10.0 and phi.passed and tau1.passed and ok.passed
    bad = check_fit([("rec", ("phi", "tau1"), d, np.array([0.2, 5e-3]))])
    assert not bad.passed and bad.worst.channel == "phi" and bad.worst.ratio > 1e3
    assert bad.sentence().startswith("rec: RMS residual of phi 0.2 is ")
    stated = check_fit([("rec", ("phi", "tau1"), d, np.array([0.2, 5e-3]))], {"phi": 0.05})
    assert stated.passed and stated.channels[0].basis == "stated"
    with pytest.raises(ParameterError, match=r"noise\['phi'\] must be a positive"):
        check_fit([("rec", ("phi",), d[:, :1], np.array([0.1]))], {"phi": -1.0})


@pytest.fixture(scope="module")
def torque_record():
    """A closed-loop run of the true arm (1 kHz PD on beta, torques held between samples),
    logged as the torques and 14-bit encoder readings only: no reference, no controller."""
    pd = fc.PD(sample_time=TS)
    man = fc.Maneuver(end=(0.768, 0.384), duration=1.0)
    res = fc.simulate(fc.FlexibleArm(TRUE), pd, man, 1.5, TS)
    enc = np.round(np.column_stack((res.phi, res.beta)) / COUNT) * COUNT
    return Experiment(res.t, res.tau, {"phi": enc[:, 0], "beta": enc[:, 1]}, source="torques")


def test_a_torque_record_replayed_open_loop_is_a_failed_fit_that_says_why(torque_record):
    fit = calibrate(START, torque_record, fit=("flexural_rigidity", "hub_inertia"),
                    max_nfev=20)
    assert fit.models == ("linear",) and not fit.success
    assert not fit.check.passed and fit.check.worst.ratio > 100
    assert fit.check.worst.noise < COUNT  # held to the encoder's resolution
    assert all(c.quantization == pytest.approx(COUNT, rel=1e-9) for c in fit.check.channels)
    assert fit.failure.startswith("torques: RMS residual of ")
    assert "replayed its measured torques open loop, which drifts through the rigid modes" \
        in fit.failure and "give the reference (columns phi_ref, beta_ref)" in fit.failure
    # no standard error, interval or identifiability is claimed for it
    for p in fit.parameters:
        assert math.isnan(p.std_error) and not p.identifiable and math.isnan(p.ci95[0])
    assert not any(fit.identifiable.values()) and np.isnan(fit.correlation).all()
    report = fit.report()
    assert "FAILED FIT: torques: RMS residual" in report and "std err" not in report
    assert "identified by the data" not in report
    assert repr(fit).startswith("CalibrationResult(FAILED FIT: flexural_rigidity=")
    assert "+-" not in repr(fit)
    doc = fit.to_dict()
    assert doc["success"] is False and doc["check"]["passed"] is False
    assert doc["check"]["rule"] == "rms <= 10 * noise per channel"


def test_a_stated_noise_replaces_the_estimate(torque_record):
    # told that the encoders are as noisy as the residual, the same fit passes the check: the
    # verdict follows the noise the caller states
    fit = calibrate(START, torque_record, fit=("hub_inertia",), max_nfev=5,
                    noise={"phi": 1.0, "beta": 1.0})
    assert fit.success and all(c.basis == "stated" for c in fit.check.channels)
    with pytest.raises(ParameterError, match="noise must map channel names"):
        calibrate(START, torque_record, fit=("hub_inertia",), noise=0.1)
