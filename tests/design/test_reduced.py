"""Reduced-order LQG: the controller as a state-space system, balanced truncation, its loop."""

import json

import numpy as np
import pytest

import flexctl as fc
from flexctl.design.lqr import DESIGN_OUTPUTS
from flexctl.design.reduced import ReducedLQG, lqg_state_space
from flexctl.paper import paper_maneuver

TS = 1e-2


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), structural_damping=(1e-3, 1e-3)))


@pytest.fixture(scope="module")
def lqgs(arm):
    sys = fc.linearize(arm, 0.0, 0.0, outputs=DESIGN_OUTPUTS + ("gamma",))
    d = fc.design_lqr(sys, sample_time=TS)
    sensors = fc.Sensors(noise_std=1e-4)
    # start at the design pose, as the reduced controller does (not from a noisy reading)
    return {form: fc.design_lqg(sys, d, sensors=sensors, sample_time=TS, Qn=1e-3, form=form,
                                x_hat0=arm.pose_state())
            for form in ("current", "predictor")}


@pytest.mark.parametrize("form", ["current", "predictor"])
def test_state_space_form_is_the_lqg(arm, lqgs, form):
    g = lqgs[form]
    Ac, Bc, Cc, Dc, r0 = lqg_state_space(g)
    full = ReducedLQG(Ac=Ac, Bc=Bc, Cc=Cc, Dc=Dc, sensors=g.sensors, y0=g.observer.y0, r0=r0,
                      u0=g.observer.u0, sample_time=TS)
    rng = np.random.default_rng(5)
    man = paper_maneuver("quintic", 0.5)
    x = arm.pose_state()
    xa, xb = g.initial_state(arm, x), full.initial_state(arm, x)
    for k in range(6):
        x = 1e-2 * rng.standard_normal(arm.n_x)
        ref = man(0.05 * k)
        ta, tb = g.output(arm, k * TS, xa, x, ref), full.output(arm, k * TS, xb, x, ref)
        assert np.allclose(ta, tb, rtol=1e-10, atol=1e-13)
        xa, xb = g.update(arm, k * TS, xa, x, ref, ta), full.update(arm, k * TS, xb, x, ref, ta)


def test_reduced_lqg_keeps_the_unstable_part_and_the_loop(arm, lqgs):
    g = lqgs["current"]
    red = fc.reduce_lqg(g, 8, arm=arm)
    assert red.full_order == arm.n_x + 2 and red.order == 8
    c = red.controller
    # the controller's own unstable poles are kept exactly
    Ac = lqg_state_space(g)[0]
    lam = np.linalg.eigvals(Ac)
    unstable = np.sort_complex(lam[np.abs(lam) >= 1 - 1e-9])
    assert unstable.size == red.unstable_states >= 1
    kept = np.linalg.eigvals(c.Ac)
    assert all(np.min(np.abs(kept - u)) < 1e-9 for u in unstable)
    hsv = red.hankel_singular_values
    assert np.all(np.diff(hsv) <= 1e-12 * hsv[0])
    # the verdicts: stable, sensitivity peak close to the full loop's
    assert red.stability["verdict"] == red.full_stability["verdict"] == "stable"
    assert red.sensitivity_peak["value"] == pytest.approx(
        red.full_sensitivity_peak["value"], rel=0.05)
    an = fc.analyze(arm, c)
    assert an.stable and np.isclose(np.max(np.abs(an.poles)), red.stability["value"])
    # too few states for the unstable part
    with pytest.raises(fc.DesignError, match="order must be >="):
        fc.reduce_lqg(g, red.unstable_states - 1 or 0, arm=arm)


def test_reduced_lqg_runs_the_maneuver_like_the_full_one(arm, lqgs, tmp_path):
    g = lqgs["current"]
    red = fc.reduce_lqg(g, 10).controller
    man = paper_maneuver("quintic", 0.5)
    full = fc.simulate(arm, g, man, 0.6, TS)
    small = fc.simulate(arm, red, man, 0.6, TS)
    assert np.abs(full.tau - small.tau).max() < 1e-2 * np.abs(full.tau).max()
    gf = fc.load_gains(fc.save_gains(tmp_path / "r.json", red, arm=arm))
    assert gf.controller == red and gf.kind == "reduced_lqg"
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["design"]["pose"] == [0.0, 0.0] and doc["design"]["pose_source"] == "controller"
    assert doc["stability"]["verdict"] == "stable" and "sensitivity_peak" in doc["stability"]
    assert doc["law"]["steps"][1] == "tau = u0 + C xi + D v"
