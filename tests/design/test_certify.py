"""certify over uncertain arms, delays and poses: verdicts, worst points, the mesh hook."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import flexctl as fc
from flexctl.design.lqr import DESIGN_OUTPUTS

POSE = (0.768, 0.384)


@pytest.fixture(scope="module")
def small():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=2))


def test_uncertainty_grid_has_corners_and_interior():
    u = fc.Uncertainty(payload_mass=(0.0, 0.01), flexural_rigidity_scale=[0.9, 1.1],
                       delay_samples=(0, 1), poses=[POSE, (0.0, 1.5)])
    pts = u.points(n_per_range=3)
    assert len(pts) == 3 * 2 * 2 * 2
    assert sorted({p["payload_mass"] for p in pts}) == [0.0, 0.005, 0.01]
    base = fc.ArmParameters()
    par = u.arm_parameters(base, {"payload_mass": 0.01, "flexural_rigidity_scale": 1.1})
    assert par.payload_mass == 0.01
    assert par.flexural_rigidity == pytest.approx(tuple(1.1 * x for x in base.flexural_rigidity))
    assert u.payload_mass == (0.0, 0.01)
    with pytest.raises(fc.ParameterError, match="unknown uncertainty"):
        fc.Uncertainty(payload=(0, 1))
    with pytest.raises(fc.ParameterError, match="lo <= hi"):
        fc.Uncertainty(payload_mass=(0.01, 0.0))
    with pytest.raises(fc.ParameterError, match="finite number"):
        fc.Requirements(disk_margin="big")


def test_demo_lqg_is_unstable_on_the_issues_set_naming_delay_and_damping():
    # project issue 23: the textbook LQG (2 ms, hub encoders; the demo's before it became the
    # certified one) on the Table I arm
    from flexctl.demo import reference_designs

    arm = fc.FlexibleArm()
    lqg = reference_designs(arm, lqg="textbook")["LQG"]
    u = fc.Uncertainty(payload_mass=(0, 0.01), structural_damping=(0, 1e-3),
                       flexural_rigidity_scale=(0.9, 1.1), delay_samples=(0, 1),
                       poses=[(0.768, 0.384), (0, 1.5), (0.3, 0.3)])
    cert = fc.certify(arm, lqg, u, fc.Requirements(disk_margin=0.1))
    assert cert.verdict == "unstable"
    text = str(cert)
    # it fails at every grid point; the only stable point is a midpoint the refinement added
    assert "at every point of the grid" in text and "delay 1" in text
    t = cert.to_frame()
    # every point with a one-sample delay, and every one with structural damping, is unstable
    assert not t[t.delay_samples == 1].stable.any()
    assert not t[t.structural_damping > 0].stable.any()
    assert t.refined.any()  # the grid was refined where stability flips
    worst = cert.worst["stability"]
    assert worst["min_damping"] < 0 and worst["delay_samples"] == 1
    json.dumps(cert.to_dict())  # JSON-ready
    # a stable point agrees with a direct analysis
    ok = t[t.stable].iloc[0]
    an = fc.analyze(fc.FlexibleArm(arm.params.replace(payload_mass=ok.payload_mass)), lqg,
                    (ok.phi_rad, ok.beta_rad))
    assert an.stable and min(an.modes.damping) == pytest.approx(ok.min_damping, rel=1e-6)


def test_continuous_lqr_certifies_robust_on_a_small_set(small):
    sys = fc.linearize(small, *POSE, outputs=DESIGN_OUTPUTS)
    lqr = fc.design_lqr(sys).controller()
    u = fc.Uncertainty(payload_mass=(0.0, 0.005), structural_damping=[1e-4],
                       poses=[POSE, (0.0, 1.0)])
    with ThreadPoolExecutor(2) as pool:
        cert = fc.certify(small, lqr, u, fc.Requirements(disk_margin=0.5), n_per_range=2,
                          executor=pool)
    assert cert.verdict == "robust", str(cert)
    assert cert.table.stable.all() and (cert.table.disk_margin >= 0.5).all()
    assert cert.worst["disk_margin"]["disk_margin"] == cert.table.disk_margin.min()
    assert str(cert).startswith("The controller is robust over 4 points")
    import matplotlib

    matplotlib.use("Agg")
    fig = cert.figure()
    assert fig.axes[-1].get_xlabel() == "point of the uncertainty grid"
    assert fig.axes[0].get_ylabel() == "least damping ratio"


def test_a_failing_requirement_is_named(small):
    pd = fc.PD.from_rigid_spec(small, 2 * np.pi * 2.0, 0.7, joint2="motor")
    u = fc.Uncertainty(payload_mass=[0.002, 0.02], structural_damping=[2e-4], poses=[POSE])
    cert = fc.certify(small, pd, u, fc.Requirements(min_damping=0.5))
    assert cert.verdict == "fragile"
    assert any(f.startswith("The min damping requirement (>= 0.5) fails") for f in
               cert.failures)
    assert "min_damping" in cert.table.failed.iloc[0]


def test_mesh_refuses_state_feedback_and_calls_on_arm(small):
    sys = fc.linearize(small, *POSE, outputs=DESIGN_OUTPUTS)
    lqr = fc.design_lqr(sys).controller()
    u = fc.Uncertainty(payload_mass=[0.002], poses=[POSE])
    with pytest.raises(fc.ParameterError, match="state-feedback"):
        fc.certify(small, lqr, u, mesh=(3, 3))
    lqg = fc.design_lqg(fc.linearize(small, *POSE, outputs=DESIGN_OUTPUTS + ("gamma",)),
                        fc.design_lqr(sys).K, sensors=fc.Sensors(noise_std=1e-4), Qn=1e-3)
    # an LQG reads only its sensors: on another mesh it runs as its state-space form
    assert fc.certify(small, lqg, u, mesh=(3, 3)).verdict in ("robust", "unstable")
    import dataclasses

    class Tied(type(lqg)):  # a law with no on_arm(arm) is refused
        on_arm = None

    tied = Tied(**{f.name: getattr(lqg, f.name) for f in dataclasses.fields(lqg)})
    with pytest.raises(fc.ParameterError, match="on_arm"):
        fc.certify(small, tied, u, mesh=(3, 3))
    with pytest.raises(fc.ParameterError, match="sampled controller"):
        fc.certify(small, lqr, fc.Uncertainty(delay_samples=(0, 1)))
    # the hook: a controller with on_arm(arm) is rebuilt on each arm (same mesh here)
    calls = []

    class Meshed(type(lqg)):
        def on_arm(self, arm):
            calls.append(arm.params.n_elements)
            return lqg

    meshed = Meshed(**{f.name: getattr(lqg, f.name) for f in dataclasses.fields(lqg)})
    cert = fc.certify(small, meshed, u, mesh=(2, 2))
    assert calls == [(2, 2)] and cert.verdict in ("robust", "unstable")
