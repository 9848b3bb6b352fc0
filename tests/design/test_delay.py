"""A one-sample computation delay, designed for (augmented plant) and simulated."""

import dataclasses

import numpy as np
import pytest

import flexctl as fc
from flexctl.design.closed_loop import closed_loop_poles
from flexctl.design.lqr import DESIGN_OUTPUTS
from flexctl.errors import ParameterError
from flexctl.paper import PAPER_END, paper_maneuver

TS = 1e-2


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), structural_damping=(1e-3, 1e-3)))


@pytest.mark.parametrize("integral", [False, True])
def test_delay_design_closes_the_delayed_loop_at_its_poles(arm, integral):
    d = fc.design_lqr(arm, sample_time=TS, delay=1, integral=integral, pose=(0.3, 0.1))
    assert d.delay == 1 and d.Kw.shape == (2, 2)
    assert d.model.state_labels[-2:] == ["tau1_pending", "tau2_pending"]
    # the controller as simulated (torque applied one sample late), closed on the plant
    poles = closed_loop_poles(arm, d.controller(), (0.3, 0.1))
    assert np.allclose(np.sort(np.abs(poles)), np.sort(np.abs(d.poles)), atol=1e-7)
    assert np.max(np.abs(poles)) < 1
    an = fc.analyze(arm, d.controller(), (0.3, 0.1))  # analyze sees the designed-for delay
    assert an.delay == 1 and an.stable
    assert np.isclose(np.max(np.abs(an.poles)), np.max(np.abs(d.poles)), rtol=1e-9)
    # the same sample time designed without the delay but run with it: unstable
    plain = fc.design_lqr(arm, sample_time=TS, integral=integral, pose=(0.3, 0.1))
    late = dataclasses.replace(plain.controller(), Kw=np.zeros((2, 2)))
    assert np.max(np.abs(closed_loop_poles(arm, late, (0.3, 0.1)))) > 1.005


def test_delayed_lqg_is_the_delay_lqr_and_its_estimator(arm):
    sys = fc.linearize(arm, 0.0, 0.0, outputs=DESIGN_OUTPUTS + ("gamma",))
    d = fc.design_lqr(sys, sample_time=TS, delay=1)
    c = fc.design_lqg(sys, d, sensors=fc.Sensors(noise_std=1e-4), sample_time=TS, Qn=1e-3)
    assert c.delay == 1 and np.array_equal(c.Kw, d.Kw)
    obs = c.observer
    estimator = np.linalg.eigvals(obs.A - obs.A @ obs.M @ obs.C)  # current form
    expected = np.concatenate((d.poles, estimator))
    poles = closed_loop_poles(arm, c)
    big = np.sort(np.abs(poles))[-expected.size:]  # the held torque adds poles at 0
    assert np.allclose(big, np.sort(np.abs(expected)), atol=1e-7)
    assert fc.LQGController.from_dict(c.to_dict()) == c


def test_delayed_lqr_reaches_the_paper_target_on_the_nonlinear_arm(arm, tmp_path):
    d = fc.design_lqr(arm, sample_time=0.02, delay=1, integral=True, pose=PAPER_END)
    c = d.controller(feedforward="rigid")
    res = fc.simulate(arm, c, paper_maneuver("quintic", 0.5), 1.5, 0.02)
    assert np.allclose(res.x[-1][[arm.i_phi, arm.i_beta]], PAPER_END, atol=5e-3)
    # what is applied at each sample was computed at the one before
    xc = c.initial_state(arm, res.x[0])
    for k in range(10):
        ref = paper_maneuver("quintic", 0.5)(res.t[k])
        np.testing.assert_allclose(res.tau[k], xc[-2:], rtol=1e-9, atol=1e-12)
        xc = c.update(arm, res.t[k], xc, res.x[k], ref, res.tau[k])
    assert np.any(res.tau[:10] != 0.0)
    g = fc.load_gains(fc.save_gains(tmp_path / "d.json", c, arm=arm))
    assert g.controller == c and g.gains["Kw"].shape == (2, 2)
    law = g.sections["law"]  # the output is the pending torque w, computed a sample before
    assert law["matrices"]["gains"]["C"]["cols"][-2:] == ["tau1_pending", "tau2_pending"]
    assert "tau1" in law["matrices"]["inputs"]  # w+ = ... - Kw (tau - u0)
    assert g.stability["verdict"] == "stable"


def test_delay_needs_a_sample_time(arm):
    with pytest.raises(ParameterError, match="sampled design"):
        fc.design_lqr(arm, delay=1)
    with pytest.raises(ParameterError, match="delay must be 0 or 1"):
        fc.design_lqr(arm, sample_time=TS, delay=2)
