"""PD tuning against the flexible arm: analysis, margins, tuner, root locus."""

import numpy as np
import pytest

import flexctl as fc
from flexctl import PD, ArmParameters, FlexibleArm, Maneuver, ParameterError, simulate
from flexctl.design.pd import (
    analyze_pd,
    closed_loop,
    loop_transfer,
    root_locus,
    stability_margins,
    tune_pd,
)
from flexctl.model.linearization import linearize
from flexctl.plots import plot_root_locus


@pytest.fixture(scope="module")
def arm():
    return FlexibleArm(ArmParameters(n_elements=(3, 3)))


@pytest.fixture(scope="module")
def pd(arm):
    return PD.from_rigid_spec(arm, 2 * np.pi * 2.0, 0.7)


def _match(a, b, rtol=1e-8):
    gap = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :]).min(axis=1)
    return np.all(gap <= rtol * np.maximum(np.abs(a), 1.0))


def test_rigid_spec_gives_the_reference_gains():
    pd = PD.from_rigid_spec(FlexibleArm(), 2 * np.pi * 2.0, 0.7)
    np.testing.assert_allclose(pd.kp, (1.754, 0.1908), rtol=2e-3)
    np.testing.assert_allclose(pd.kd, (0.1954, 0.02125), rtol=2e-3)


def test_closed_loop_poles_and_damping(arm, pd):
    sys = linearize(arm, outputs=("phi",))
    K, _ = pd.state_feedback(arm)
    eig = np.linalg.eigvals(np.asarray(sys.A) - np.asarray(sys.B) @ K)
    a = analyze_pd(arm, pd)
    assert _match(a.poles, eig) and a.stable
    np.testing.assert_allclose(a.damping, -a.poles.real / np.abs(a.poles), atol=1e-12)
    np.testing.assert_allclose(a.frequency_hz, np.abs(a.poles) / (2 * np.pi), rtol=1e-12)
    band = a.frequency_hz <= a.f_max
    assert a.min_damping == pytest.approx(a.damping[band].min())
    assert 0.0 < a.min_damping < 0.7  # flexibility pulls damping below the rigid spec
    assert closed_loop(arm, pd).nstates == arm.n_x


def test_margins_of_each_joint_loop(arm, pd):
    m1, m2 = stability_margins(arm, pd)
    assert (m1.joint, m2.joint) == (1, 2)
    for m in (m1, m2):
        assert 20.0 < m.phase_margin_deg < 180.0
        assert m.stability_margin > 0.5
    # the loop at joint 1 crosses over near the rigid spec's bandwidth
    assert 2 * np.pi * 0.5 < m1.gain_crossover < 2 * np.pi * 10
    assert loop_transfer(arm, pd, 2).ninputs == 1


def test_sampled_pd_at_5_ms_is_unstable_on_the_undamped_arm(arm, pd):
    # high FEM modes alias; physics, not a bug
    a = analyze_pd(arm, PD(kp=pd.kp, kd=pd.kd, sample_time=0.005))
    assert not a.stable and np.abs(a.poles).max() > 1.0
    assert analyze_pd(arm, PD(kp=pd.kp, kd=pd.kd, sample_time=1e-4)).stable


def test_tuner_raises_the_smallest_damping(arm, pd):
    ref = analyze_pd(arm, pd).min_damping
    tuned = tune_pd(arm, omega_min=2 * np.pi * 2.0)
    assert tuned.analysis.stable
    assert tuned.omega_n >= 2 * np.pi * 2.0 * (1 - 1e-9)  # bandwidth floor kept
    assert tuned.min_damping > ref + 0.1
    assert tuned.min_damping == pytest.approx(tuned.analysis.min_damping, rel=1e-9)
    # no better point nearby on a small grid
    for f in (0.9, 1.1):
        for dz in (-0.05, 0.05):
            w = max(tuned.omega_n * f, 2 * np.pi * 2.0)
            other = analyze_pd(arm, PD.from_rigid_spec(arm, w, tuned.zeta + dz)).min_damping
            assert other <= tuned.min_damping + 1e-3


def test_tuned_pd_leaves_less_residual_vibration(arm, pd):
    tuned = tune_pd(arm, omega_min=2 * np.pi * 2.0).pd
    man = Maneuver(duration=1.0)
    res = [simulate(arm, c, man, 1.8, 5e-3) for c in (pd, tuned)]
    resid = [np.sqrt(np.mean(r.tip_deflection[r.t >= 1.0] ** 2)) for r in res]
    assert resid[1] < 0.9 * resid[0]


def test_root_locus_passes_through_the_closed_loop(arm, pd):
    rl = root_locus(arm, pd, joint=1, gains=np.array([0.5, 1.0, 2.0]))
    assert rl.loci.shape == (3, arm.n_x)
    assert _match(rl.nominal, analyze_pd(arm, pd).poles, rtol=1e-5)
    assert _match(rl.loci[1], rl.nominal, rtol=1e-9)
    half = analyze_pd(arm, PD(kp=(pd.kp[0] / 2, pd.kp[1]), kd=(pd.kd[0] / 2, pd.kd[1]))).poles
    assert _match(rl.loci[0], half, rtol=1e-5)
    fig = plot_root_locus(root_locus(arm, pd, joint=2), f_max=50.0)
    ax = fig.axes[0]
    assert "rad/s" in ax.get_xlabel() and "rad/s" in ax.get_ylabel()


def test_bad_arguments(arm, pd):
    with pytest.raises(ParameterError, match="joint"):
        root_locus(arm, pd, joint=3)
    with pytest.raises(ParameterError, match="pd"):
        analyze_pd(arm, "pd")
    with pytest.raises(ParameterError, match="search box"):
        tune_pd(arm, omega_min=10.0, omega_max=5.0)


def test_undamped_four_element_arm_has_a_marginal_mode_above_the_band():
    # joint 2 is not collocated: a high FEM mode is very slightly unstable without damping
    for damping, stable in ((0.0, False), (1e-5, True)):
        arm = FlexibleArm(ArmParameters(structural_damping=(damping, damping)))
        a = analyze_pd(arm, PD.from_rigid_spec(arm, 2 * np.pi * 2.0, 0.7))
        assert a.stable is stable
        assert a.min_damping > 0.3
        assert np.all(a.damping[a.frequency_hz <= a.f_max] > 0)
    arm = FlexibleArm()
    with pytest.warns(fc.StabilityWarning, match="NOT stable"):  # the gate says so
        tuned = tune_pd(arm, omega_min=2 * np.pi * 2.0)
    assert tuned.min_damping > 0.4 and not tuned.analysis.stable


@pytest.mark.parametrize("n", [8, 16])
def test_pd_margins_at_many_elements_match_the_loop_transfer(n):
    # np.roots inside control.stability_margins failed from 6 elements per link; the margins
    # are now read from the frequency response, and each crossover checks out on the
    # loop transfer evaluated independently by python-control
    import control as ct

    arm = FlexibleArm(ArmParameters(n_elements=n))
    pd = PD.from_rigid_spec(arm, 2 * np.pi * 2.0, 0.7, joint2="motor")
    a = analyze_pd(arm, pd, pose=(0.768, 0.384))
    for m in a.margins:
        assert m.crossovers and m.classical  # collocated: no unstable loop transfer
        L = loop_transfer(arm, pd, m.joint, pose=(0.768, 0.384))
        for c in m.crossovers[:6]:
            # the crossovers come from eigenvalues now, so those on a narrow resonance
            # (1250.70 and 1250.91 rad/s at 8 elements, which the grid missed) are found
            # too; there |l| is steep and the two models differ by 2e-5 in |l| at one
            # frequency, so check the crossing itself: within 1e-6 of the frequency
            lo, lc, hi = (complex(ct.evalfr(L, 1j * c.frequency * f))
                          for f in (1 - 1e-6, 1.0, 1 + 1e-6))
            if c.kind == "gain":
                assert (abs(lo) - 1.0) * (abs(hi) - 1.0) < 0 or abs(lc) == pytest.approx(
                    1.0, rel=1e-6)
            else:
                assert lo.imag * hi.imag < 0 or abs(lc.imag) < 1e-6 * abs(lc)
                assert lc.real < 0
        # the bandwidth crossover is the lowest one, near the 2 Hz rigid spec
        assert 2 * np.pi * 0.5 < m.bandwidth_crossover < 2 * np.pi * 10
        assert m.bandwidth_crossover <= m.gain_crossover
    if n == 8:
        tuned = tune_pd(arm, pose=(0.768, 0.384), omega_min=2 * np.pi * 2.0, joint2="motor")
        assert tuned.analysis.stable and tuned.min_damping > a.min_damping
        assert tuned.analysis.loop.stable


def test_beta_pd_loop_transfer_is_unstable_with_the_other_loop_closed(arm):
    # Table I 4 + 4 arm at the paper's target: with joint 2 (on beta) closed, joint 1's loop
    # transfer has unstable poles, so its classical margins do not apply, and it is said
    big = FlexibleArm()
    a = analyze_pd(big, PD.from_rigid_spec(big, 2 * np.pi * 2.0, 0.7), pose=(0.768, 0.384))
    m1 = a.margins[0]
    assert m1.unstable_poles > 0 and not m1.classical
    assert any("tau1 has" in w and "classical" in w for w in a.loop.warnings)
    with pytest.warns(fc.StabilityWarning, match="NOT stable"):
        tune_pd(big, pose=(0.768, 0.384), omega_min=2 * np.pi * 2.0)
