"""LQG on a reduced design model: the projection, and a law that runs on any mesh."""

import numpy as np
import pytest

import flexctl as fc
from flexctl.design.modal_lqg import design_lqg_reduced
from flexctl.model.linearization import linearize
from flexctl.model.reduction import ReducedArm

POSE = (0.768, 0.384)


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(structural_damping=(1e-4, 1e-4)))


def test_the_projection_keeps_the_low_modes_and_is_exact_with_every_mode(arm):
    full = linearize(arm, *POSE, outputs=("phi", "gamma", "tip_deflection"))
    freqs = np.sort(np.abs(np.linalg.eigvals(full.A)))[::2] / (2 * np.pi)
    errors = []
    for k in (1, 2, 4):
        red = ReducedArm(arm, k).project_linear(full)
        assert red.nstates == 2 * (2 + 2 * k)
        assert red.state_labels[: 2 + 2 * k][-2:] == ["beta", "phi"]
        x0 = red.operating_point.x0
        np.testing.assert_allclose(x0[2 * k: 2 * k + 2], [0.384, 0.768], rtol=1e-12)
        assert not np.any(x0[: 2 * k]) and not np.any(x0[2 + 2 * k:])  # at rest, undeformed
        fr = np.sort(np.abs(np.linalg.eigvals(red.A)))[::2] / (2 * np.pi)
        # a Galerkin projection: each kept frequency at or above the full model's
        assert np.all(fr[2:] >= freqs[2:fr.size] * (1 - 1e-9))
        w = 2j * np.pi * 5.0
        errors.append(np.abs(np.asarray(full(w)) - np.asarray(red(w))).max())
    assert errors[0] > errors[1] > 1e3 * errors[2]  # converges, exact with all four modes
    assert errors[2] < 1e-7


def test_reduced_lqg_reads_only_the_encoders_and_runs_on_a_finer_mesh(arm):
    law = design_lqg_reduced(arm, POSE, sample_time=2e-3, design_modes=2, Qn=0.1)
    assert isinstance(law, fc.LTIController)
    assert law.system.nstates == 2 * (2 + 4)  # the estimate; then the held torque:
    assert law.holds_previous_torque
    assert [s for s in law.system.input_labels if s not in (
        "tau1", "tau2", "tau1_prev", "tau2_prev")] == [
        "phi", "gamma", "phi_ref", "beta_ref", "dphi_ref", "dbeta_ref"]
    assert fc.analyze(arm, law, POSE).stable  # on its own design arm
    fine = fc.FlexibleArm(arm.params.replace(n_elements=(6, 6)))
    loop = fc.analyze(fine, law, POSE)  # the same law on another mesh: a verdict, not a refusal
    assert loop.poles.size > fc.analyze(arm, law, POSE).poles.size
    # loop-transfer recovery changes the estimator, not the regulator's model
    ltr = design_lqg_reduced(arm, POSE, sample_time=2e-3, design_modes=2, Qn=0.1, ltr=1.0)
    assert ltr.system.nstates == law.system.nstates
    assert not np.allclose(ltr.system.A, law.system.A)


@pytest.mark.parametrize("kw, match", [
    (dict(sample_time=None), "sample_time"),
    (dict(Qn=-1.0), "Qn"),
    (dict(ltr=0.0), "ltr"),
    (dict(design_modes=0), "mode"),
])
def test_bad_arguments_are_refused(arm, kw, match):
    args = dict(sample_time=2e-3) | kw
    with pytest.raises(fc.ParameterError, match=match):
        design_lqg_reduced(arm, POSE, **args)
