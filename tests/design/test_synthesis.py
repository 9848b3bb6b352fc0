"""Synthesis routes on named signals: H-infinity, the collocated PD, and design_robust."""

from __future__ import annotations

import sys

import control as ct
import numpy as np
import pytest

import flexctl as fc
from flexctl.design.robust import default_candidates
from flexctl.design.synthesis import require_slycot

POSE = (0.768, 0.384)
T = 2e-3


@pytest.fixture(scope="module")
def small():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=2, structural_damping=(1e-3, 1e-3)))


def test_collocated_pd_is_the_rigid_pd_at_dc_and_refuses_a_filter_above_nyquist(small):
    law = fc.collocated_pd(small, POSE, sample_time=T, bandwidth=1.0, damping=0.7)
    pd = fc.PD.from_rigid_spec(small, 2 * np.pi, 0.7, pose=POSE, joint2="motor")
    sys = law.system
    g = ct.dcgain(sys)  # constant errors: the derivative dies out, the torque is -kp e
    assert g[0, 0] == pytest.approx(-pd.kp[0], rel=1e-9)
    assert g[1, 1] == pytest.approx(-pd.kp[1], rel=1e-9)
    assert g[0, 2] == pytest.approx(pd.kp[0], rel=1e-9) and abs(g[0, 1]) < 1e-12
    with pytest.raises(fc.ParameterError, match="derivative_filter"):
        fc.collocated_pd(small, POSE, sample_time=T, derivative_filter=300.0)


def test_collocated_pd_tracks_the_quintic_on_a_finer_arm(small):
    law = fc.collocated_pd(small, POSE, sample_time=T)
    fine = fc.FlexibleArm(small.params.replace(n_elements=(3, 3)))
    res = fc.simulate(fine, law.on_arm(fine), fc.Maneuver(end=POSE), 3.0)
    assert np.all(np.isfinite(res.phi))
    assert abs(res.phi[-1] - POSE[0]) < 5e-3 and abs(res.beta[-1] - POSE[1]) < 5e-3


def test_missing_slycot_is_a_one_line_error_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "slycot", None)
    with pytest.raises(fc.DesignError, match=r"flexctl\[robust\]"):
        require_slycot("design_hinf")


@pytest.fixture(scope="module")
def hinf(small):
    pytest.importorskip("slycot", reason="H-infinity synthesis needs pip install 'flexctl[robust]'")
    return fc.design_hinf(small, POSE, sample_time=T, feedforward="rigid")


def test_hinf_meets_its_weights_and_closes_a_stable_loop(small, hinf):
    assert hinf.gamma < 1.0  # the default weights are achievable on this arm
    assert hinf.nominal_stable
    assert hinf.controller.measured == ("phi", "gamma")
    an = fc.analyze(small, hinf.controller, POSE)
    assert an.stable and np.max(np.abs(an.poles)) < 1.0
    # the same loop closed by python-control: the sampled plant and the law in feedback
    G = ct.c2d(fc.model.linearization.linearize(small, *POSE, outputs=("phi", "gamma")), T)
    K = hinf.controller.system[:, :2]  # u = K_y y (+ reference terms)
    cl = ct.feedback(G, -K, sign=-1)
    assert np.max(np.abs(cl.poles())) == pytest.approx(np.max(np.abs(an.poles)), abs=1e-6)


def test_hinf_law_runs_compiled_to_the_target(small, hinf):
    res = fc.simulate(small, hinf.controller, fc.Maneuver(end=POSE), 3.0)
    assert abs(res.phi[-1] - POSE[0]) < 5e-3 and abs(res.beta[-1] - POSE[1]) < 5e-3


def test_hinf_law_on_a_perturbed_fine_arm_runs_on_the_default_path():
    # the default path on a stiff 6+6 arm is Radau; with this sampled 28-state law its step
    # size once collapsed at t = 2.73 s: whichever run "auto" ends with, it is accurate
    design = fc.FlexibleArm(fc.ArmParameters(structural_damping=(1e-4, 1e-4)))
    law = fc.design_hinf(design, POSE, sample_time=2e-3,
                         weights=dict(bandwidth=0.5, rolloff=5.0, delay=3e-3)).controller
    base = fc.ArmParameters(n_elements=(6, 6))
    arm = fc.FlexibleArm(base.replace(payload_mass=0.01, structural_damping=(1e-3, 1e-3),
                                      flexural_rigidity=tuple(0.9 * x for x in
                                                              base.flexural_rigidity)))
    law = law.on_arm(arm)
    man = fc.Maneuver(end=POSE)
    res = fc.simulate(arm, law, man, 3.0)
    tight = fc.simulate(arm, law, man, 3.0, method="Radau", atol=1e-12)
    err = np.max(np.abs(res.tip_deflection - tight.tip_deflection))
    assert err < 1e-6 * np.max(np.abs(tight.tip_deflection))


def test_hinf_computed_torque_feedforward_is_the_same_feedback_plus_the_lqrs_term(small, hinf):
    law = fc.design_hinf(small, POSE, sample_time=T, feedforward="computed").controller
    old = hinf.controller  # "rigid": the inertia at POSE on ddphi_ref, ddbeta_ref
    assert law.feedforward == "rigid" and old.feedforward == "none"
    assert law.inputs == old.inputs[:4] and old.inputs[4:] == ("ddphi_ref", "ddbeta_ref")
    for a, b in zip(law.matrices, old.matrices):
        assert np.array_equal(a, b[:, :a.shape[1]])  # the synthesis is the same
    assert np.array_equal(law.y0, old.y0) and np.array_equal(law.r0, old.r0[:2])
    an, ao = fc.analyze(small, law, POSE), fc.analyze(small, old, POSE)
    assert np.array_equal(np.sort_complex(an.poles), np.sort_complex(ao.poles))
    assert an.disk_margin().alpha == ao.disk_margin().alpha > 0
    # at the design pose at rest, the inertia term is the computed torque's linear part
    r = (np.array(POSE), np.zeros(2), np.array([1.5, -0.7]))
    ff = fc.design.state_feedback.reference_feedforward(small, r)
    assert np.allclose(ff, fc.design.synthesis.rigid_inertia(small, POSE) @ r[2], rtol=1e-12)
    with pytest.raises(fc.ParameterError, match="feedforward"):
        fc.design_hinf(small, POSE, sample_time=T, feedforward="lqr")


def test_hinf_reduction_keeps_the_order_asked_and_refuses_bad_weights(small, hinf):
    red = fc.design_hinf(small, POSE, sample_time=T, order=hinf.full_order - 2)
    assert red.order == hinf.full_order - 2 < hinf.full_order
    with pytest.raises(fc.ParameterError, match="peak"):
        fc.HinfWeights(peak=0.5)
    with pytest.raises(fc.ParameterError, match="measured"):
        fc.design_hinf(small, POSE, sample_time=T, measured=("phi",))


SET = fc.Uncertainty(payload_mass=(0.0, 0.01), flexural_rigidity_scale=(0.9, 1.1),
                     poses=[POSE, (0.0, 1.0)])


def test_design_robust_returns_a_design_whose_certificate_holds(small):
    cands = [("collocated_pd", {"bandwidth": 1.0, "derivative_filter": 20.0}),
             ("collocated_pd", {"bandwidth": 0.5, "derivative_filter": 10.0})]
    req = fc.Requirements(disk_margin=0.2)
    d = fc.design_robust(small, SET, req, sample_time=T, candidates=cands, n_per_range=2)
    assert d.certified, str(d)
    assert d.certificate.verdict == "robust"
    assert d.certificate.table.disk_margin.min() >= 0.2
    # it is the better performer of the candidates that passed, and it says so
    passed = [c for c in d.candidates if c.passed]
    assert d.knobs == min(passed, key=lambda c: c.residual_tip_rms_m).knobs
    assert "Certified robust" in str(d)
    # checked independently: certify says the same of the returned controller
    again = fc.certify(small, d.controller, SET, req, n_per_range=2)
    assert again.verdict == "robust"
    frame = d.to_frame()
    assert list(frame.route) == ["collocated_pd"] * 2 and frame.verdict.notna().all()


def test_design_robust_says_plainly_when_nothing_meets_the_requirement(small):
    cands = [("collocated_pd", {"bandwidth": 1.0})]
    d = fc.design_robust(small, SET, fc.Requirements(disk_margin=0.95), sample_time=T,
                         candidates=cands, n_per_range=2)
    assert not d.certified
    assert d.controller is not None and d.certificate.verdict != "robust"
    assert str(d).startswith("NO candidate meets the requirements")
    assert "disk margin" in d.candidates[0].why()


def test_design_robust_adds_the_computed_torque_by_default_and_tracks_beta_better(small):
    # the H-infinity route with each feedforward: the same feedback, so the same certificate
    # and margins; the computed torque along the reference tracks the quintic better
    from pandas.testing import assert_frame_equal

    pytest.importorskip("slycot", reason="H-infinity synthesis needs pip install 'flexctl[robust]'")
    cands = [("hinf", {"bandwidth": 0.5, "rolloff": 5.0, "delay": 1.5 * T})]
    req = fc.Requirements(disk_margin=0.3)
    new = fc.design_robust(small, SET, req, sample_time=T, candidates=cands, n_per_range=2)
    old = fc.design_robust(small, SET, req, sample_time=T, candidates=cands, n_per_range=2,
                           feedforward="rigid")
    assert new.certified and old.certified, (str(new), str(old))
    assert new.knobs["feedforward"] == "computed" and "feedforward=computed" in str(new)
    assert old.knobs["feedforward"] == "rigid"
    assert new.controller.feedforward == "rigid" and "ddbeta_ref" not in new.controller.inputs
    assert old.controller.feedforward == "none" and "ddbeta_ref" in old.controller.inputs
    assert new.certificate.verdict == old.certificate.verdict == "robust"
    assert_frame_equal(new.certificate.to_frame(), old.certificate.to_frame())
    an, ao = fc.analyze(small, new.controller, POSE), fc.analyze(small, old.controller, POSE)
    assert an.disk_margin().alpha == ao.disk_margin().alpha > 0.3
    cmp = fc.compare(small, {"computed": new.controller, "inertia": old.controller},
                     fc.paper.paper_maneuver("quintic", duration=1.0), 2.0)
    beta = cmp.table.beta_overshoot_pct
    assert beta["computed"] < 0.7 * beta["inertia"]  # measured 8.5 % against 14.1 %
    tip = cmp.table.residual_tip_rms_m
    assert tip["computed"] < tip["inertia"]
    # a candidate's own knob overrides design_robust's feedforward
    knob = [("hinf", {**cands[0][1], "feedforward": "rigid"})]
    mixed = fc.design_robust(small, SET, req, sample_time=T, candidates=knob, n_per_range=2)
    assert mixed.controller.inputs == old.controller.inputs


def test_design_robust_refuses_unknown_routes_and_bad_arguments(small):
    with pytest.raises(fc.ParameterError, match="unknown route"):
        fc.design_robust(small, SET, sample_time=T, routes=["magic"])
    with pytest.raises(fc.ParameterError, match="sample_time"):
        fc.design_robust(small, SET, sample_time=-1.0)
    with pytest.raises(fc.ParameterError, match="uncertainty"):
        fc.design_robust(small, {"payload_mass": (0, 1)}, sample_time=T)
    with pytest.raises(fc.ParameterError, match="feedforward"):
        fc.design_robust(small, SET, sample_time=T, feedforward="lqr")


def test_default_candidates_stay_below_the_nyquist_frequency():
    for T_ in (2e-3, 1e-2):
        for _route, knobs in default_candidates(T_):
            for key in ("derivative_filter", "rolloff"):
                if key in knobs:
                    assert knobs[key] < 0.2 * 0.5 / T_


def test_the_w_plane_model_is_the_inverse_of_tustin(small):
    from flexctl.design.synthesis import from_tustin, sampled_plant

    G = fc.model.linearization.linearize(small, *POSE, outputs=("phi", "gamma"))
    Gd = sampled_plant(G, T, delay=1)
    # gamma reads the held torque (feedthrough D) one sample late; the delay adds two more
    assert Gd.nstates == G.nstates + 4 and not np.any(Gd.D)
    back = ct.c2d(from_tustin(Gd), T, method="tustin")
    for w in (5.0, 200.0, 1500.0):
        z = np.exp(1j * w * T)
        assert np.abs(back(z) - Gd(z)).max() <= 1e-8 * np.abs(Gd(z)).max()


def test_residualizing_fast_modes_keeps_the_static_gain():
    from flexctl.design.synthesis import residualize_fast

    slow = ct.ss(np.diag([-1.0, -3.0]), [[1.0], [2.0]], [[1.0, 1.0]], [[0.5]])
    fast = ct.ss([[-1e6]], [[1e6]], [[2.0]], [[0.0]])
    K = ct.parallel(slow, fast)
    Q = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]  # mixed coordinates
    K = ct.ss(Q @ K.A @ Q.T, Q @ K.B, K.C @ Q.T, K.D)
    R = residualize_fast(K, 1e3)
    assert R.nstates == 2
    assert ct.dcgain(R) == pytest.approx(ct.dcgain(K), rel=1e-10)
    assert np.sort(R.poles().real) == pytest.approx([-3.0, -1.0], rel=1e-9)


def test_a_sampled_hinf_law_has_no_ringing_pole_at_half_the_sample_rate(small, hinf):
    an = fc.analyze(small, hinf.controller, POSE)
    assert np.min(np.abs(an.poles + 1.0)) > 1e-3  # the optimal controller's pole at infinity
    assert hinf.weights.delay == 0.0
    tolerant = fc.design_hinf(small, POSE, sample_time=T, weights={"delay": 1.5 * T})
    late = fc.analyze(small, fc.Delayed(tolerant.controller), POSE)
    assert late.stable


def test_a_second_round_is_designed_where_the_closest_candidate_fails_worst():
    from types import SimpleNamespace

    import pandas as pd

    from flexctl.design.robust import Candidate, _redesign_at_worst_pose

    def screened(verdict, margin, where):
        row = {"phi_rad": where[0], "beta_rad": where[1], "disk_margin": margin}
        return SimpleNamespace(verdict=verdict, worst={"disk_margin": row},
                               table=pd.DataFrame({"stable": [True], "disk_margin": [margin]}))

    hinf = Candidate("hinf", {"bandwidth": 0.5}, None, screened("fragile", 0.2, (1.2, -1.0)))
    worse = Candidate("hinf", {"bandwidth": 1.0}, None, screened("fragile", 0.1, (0.0, 1.5)))
    pd_ = Candidate("collocated_pd", {"bandwidth": 0.5}, None, screened("fragile", 0.05,
                                                                       (0.0, 0.0)))
    again = _redesign_at_worst_pose([hinf, worse, pd_], (0.768, 0.384))
    # the model-based routes again, at the closest candidate's worst pose
    assert again == [("hinf", {"bandwidth": 0.5, "pose": (1.2, -1.0)}),
                     ("hinf", {"bandwidth": 1.0, "pose": (1.2, -1.0)})]
    # nothing again when a candidate passed, or when the worst point is the design pose
    ok = Candidate("hinf", {}, None, screened("robust", 0.5, (1.2, -1.0)))
    assert _redesign_at_worst_pose([hinf, ok], (0.768, 0.384)) == []
    assert _redesign_at_worst_pose([hinf], (1.2, -1.0)) == []


def test_design_robusts_feedforward_reaches_the_lqg_candidates(small):
    # the LQG route adds the computed torque unless design_robust's feedforward is "none" or
    # the candidate's own knob says otherwise (the certificate does not depend on it)
    knobs = {"Qn": 3e-5, "torque": 0.02, "tip_error": 0.05, "design_damping": 1e-4}
    req = fc.Requirements(disk_margin=0.2)
    found = {}
    for ff in ("computed", "none"):
        d = fc.design_robust(small, SET, req, sample_time=T, candidates=[("lqg", knobs)],
                             n_per_range=2, feedforward=ff)
        found[ff] = d.candidates[0]
    assert found["computed"].knobs["feedforward"] == "rigid"
    assert "tau1_ff" in found["computed"].controller.inputs
    assert found["none"].knobs["feedforward"] == "none"
    assert "tau1_ff" not in found["none"].controller.inputs
    a, b = (found[k].screening.table.disk_margin.to_numpy() for k in ("computed", "none"))
    np.testing.assert_allclose(a, b, rtol=1e-9)
