"""robustness_map over payloads and poses, and the stability gates of the designs."""

from __future__ import annotations

import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import flexctl as fc
from flexctl.design.lqr import DESIGN_OUTPUTS

POSE = (0.768, 0.384)


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=2))


def test_robustness_map_rows_match_single_analyses(arm):
    pd = fc.PD.from_rigid_spec(arm, 2 * np.pi * 2.0, 0.7, joint2="motor")
    masses = [0.002, 0.05]
    poses = [POSE, (0.0, 1.5)]
    with ThreadPoolExecutor(2) as pool:
        rm = fc.robustness_map(arm, pd, payload_mass=masses, poses=poses, executor=pool,
                               structural_damping=[0.0, 1e-4])
    t = rm.table
    assert len(t) == len(masses) * len(poses) * 2
    assert {"payload_mass_kg", "structural_damping", "phi_rad", "beta_rad", "stable",
            "least_damping", "disk_margin", "sensitivity_peak"} <= set(t.columns)
    row = t[(t.payload_mass_kg == 0.05) & (t.structural_damping == 1e-4) & (t.beta_rad == 1.5)]
    one = fc.analyze(fc.FlexibleArm(arm.params.replace(payload_mass=0.05,
                                                       structural_damping=1e-4)), pd, (0.0, 1.5))
    assert bool(row.stable.iloc[0]) == one.stable
    assert row.least_damping.iloc[0] == pytest.approx(one.least_damped[1], rel=1e-9)
    assert row.sensitivity_peak.iloc[0] == pytest.approx(one.sensitivity_peak().value, rel=1e-9)
    assert t.stable.all()  # the collocated PD cannot destabilise the arm
    assert rm.verdict.startswith("the design is stable at every pose of the grid over the whole")
    import matplotlib

    matplotlib.use("Agg")
    fig = rm.figure("disk_margin")
    assert fig.axes[0].get_xlabel() == "payload mass (kg)"


def test_robustness_verdict_names_the_stable_payload_range():
    # the textbook LQG (hub encoders, 2 ms) on the Table I arm is stable only near the payload
    # it was designed for: the lightly damped estimator poles of the high modes move away
    arm = fc.FlexibleArm()
    sys = fc.linearize(arm, *POSE, outputs=DESIGN_OUTPUTS + ("gamma",))
    K = fc.design_lqr(sys, sample_time=2e-3).K
    from flexctl.demo import DEMO_SENSORS  # what `flexctl design lqg` and the demo use

    lqg = fc.design_lqg(sys, K, sensors=DEMO_SENSORS, sample_time=2e-3, Qn=1e-3)
    with ThreadPoolExecutor(1) as pool:
        rm = fc.robustness_map(arm, lqg, payload_mass=[0.0, 0.002, 0.01],
                               poses=[POSE, (0.0, 1.5)], executor=pool)
    assert list(rm.table.stable) == [False, False, True, True, False, False]
    assert rm.verdict == ("the design is stable at every pose of the grid for payload masses "
                          "0.002 kg; it is not at 0, 0.01 kg")  # quoted in the README


def test_robustness_map_refuses_unknown_fields(arm):
    with pytest.raises(fc.ParameterError, match="unknown ArmParameters field"):
        fc.robustness_map(arm, fc.PD(), payload_masses=[0.1])


def test_lqr_design_carries_its_verdict(arm):
    sys = fc.linearize(arm, *POSE, outputs=DESIGN_OUTPUTS)
    d = fc.design_lqr(sys, integral=True, sample_time=1e-3)
    an = d.analysis
    assert an.stable and an.pose == POSE and "is stable" in an.verdict
    np.testing.assert_allclose(np.sort_complex(an.poles), np.sort_complex(d.poles), atol=1e-10)


def test_lqg_with_a_gain_for_another_sample_time_is_flagged(arm):
    sys = fc.linearize(arm, *POSE, outputs=DESIGN_OUTPUTS + ("gamma",))
    K_cont = fc.design_lqr(sys).K  # a continuous gain used at a long sample time
    with warnings.catch_warnings():
        warnings.simplefilter("error", fc.StabilityWarning)
        fc.design_lqg(sys, fc.design_lqr(sys, sample_time=2e-3).K,
                      sensors=fc.Sensors(noise_std=1e-4), sample_time=2e-3, Qn=1e-3)
    with pytest.warns(fc.StabilityWarning, match="regulator poles"):
        fc.design_lqg(sys, 50 * K_cont, sensors=fc.Sensors(noise_std=1e-4), sample_time=2e-2,
                      Qn=1e-3)
