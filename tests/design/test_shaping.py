"""Input shapers: closed forms, zero residual vibration, insensitivity, shaped maneuvers."""

import numpy as np
import pytest
import scipy.linalg

import flexctl
from flexctl import ArmParameters, FlexibleArm, Maneuver, ParameterError, simulate
from flexctl.design.shaping import Shaper, design_shaper, robust_shaper, shaper, shaper_tradeoff
from flexctl.paper import paper_maneuver, paper_pd
from flexctl.sim.maneuver import ShapedManeuver


def _K(z):
    return np.exp(-z * np.pi / np.sqrt(1 - z**2))


@pytest.mark.parametrize("z", [0.0, 0.05, 0.3])
def test_zv_zvd_zvdd_equal_the_closed_forms(z):
    f = 2.5
    K, Td = _K(z), 1 / (f * np.sqrt(1 - z**2))
    zv, zvd, zvdd = (shaper(k, f, z) for k in ("zv", "zvd", "zvdd"))
    np.testing.assert_allclose(zv.amplitudes, np.array([1, K]) / (1 + K), rtol=1e-14)
    np.testing.assert_allclose(zv.times, [0, Td / 2], rtol=1e-14)
    np.testing.assert_allclose(zvd.amplitudes, np.array([1, 2 * K, K**2]) / (1 + K) ** 2,
                               rtol=1e-14)
    np.testing.assert_allclose(zvd.times, [0, Td / 2, Td], rtol=1e-14)
    np.testing.assert_allclose(zvdd.amplitudes,
                               np.array([1, 3 * K, 3 * K**2, K**3]) / (1 + K) ** 3, rtol=1e-14)
    np.testing.assert_allclose(zvdd.times, [0, Td / 2, Td, 1.5 * Td], rtol=1e-14)
    assert zvd.duration == pytest.approx(Td) and len(zvdd) == 4


def test_ei_undamped_closed_form_and_tolerance():
    f, V = 1.7, 0.05
    ei = shaper("ei", f, 0.0, vibration_tolerance=V)
    np.testing.assert_allclose(ei.amplitudes, [(1 + V) / 4, (1 - V) / 2, (1 + V) / 4],
                               rtol=1e-14)
    np.testing.assert_allclose(ei.times, [0, 0.5 / f, 1 / f], rtol=1e-14)
    assert ei.sensitivity(f) == pytest.approx(V, rel=1e-12)  # EI tolerates V at its frequency
    lo, hi = ei.insensitivity(V)
    # zeros of V at cos(pi f'/f) = -(1 - V)/(1 + V); the 5 % band is the well-known +-20 %
    assert ei.sensitivity([lo, hi]) == pytest.approx([V, V], abs=1e-9)
    assert (hi - lo) / f == pytest.approx(0.40, abs=0.01)


def test_ei_damped_meets_its_constraints_and_singhoses_fit():
    f, z, V = 2.0, 0.1, 0.05
    ei = shaper("ei", f, z, vibration_tolerance=V)
    assert ei.sensitivity(f) == pytest.approx(V, abs=1e-9)
    h = 1e-5 * f
    assert abs(ei.sensitivity(f + h) - ei.sensitivity(f - h)) / (2 * h) < 1e-4
    grid = f * np.linspace(0.7, 1.3, 6001)
    v = ei.sensitivity(grid)
    assert v.min() < 1e-4 and np.all(v[np.abs(grid - f) < 0.05 * f] <= V + 1e-9)
    # Singhose's curve fits (Singhose 2009, Table 2) of the damped EI amplitudes
    a1 = 0.24968 + 0.24961 * V + 0.80008 * z + 1.23328 * V * z + 0.49599 * z**2 \
        + 3.17316 * V * z**2
    a3 = 0.25149 + 0.21474 * V - 0.83249 * z + 1.41498 * V * z + 0.85181 * z**2 \
        - 4.90094 * V * z**2
    np.testing.assert_allclose(ei.amplitudes[[0, 2]], [a1, a3], atol=1e-3)


def _oscillator_residual(s: Shaper, f: float, z: float, man: Maneuver) -> float:
    """Residual amplitude after the shaped step, by exact propagation between impulses.

    x'' + 2 z w x' + w^2 x = w^2 u with u the shaped reference of ``man`` (a unit
    step of phi), piecewise constant, propagated with the matrix exponential.
    """
    w = 2 * np.pi * f
    A = np.array([[0.0, 1.0], [-(w**2), -2 * z * w]])
    B = np.array([0.0, w**2])
    sm = s.shape(man)
    edges = np.append(np.array(sm.impulse_times) + man.t_start, sm.t_end + 3.0 / f)
    x = np.zeros(2)
    for t0, t1 in zip(edges[:-1], edges[1:]):
        u = sm(0.5 * (t0 + t1))[0][0]  # the shaped reference is constant in between
        E = scipy.linalg.expm(np.block([[A, B[:, None]], [np.zeros((1, 3))]]) * (t1 - t0))
        x = E[:2, :2] @ x + E[:2, 2] * u
    wd = w * np.sqrt(1 - z**2)
    e = x - np.array([1.0, 0.0])  # about the end point, at rest
    return float(np.hypot(e[0], (e[1] + z * w * e[0]) / wd))


@pytest.mark.parametrize("kind", ["zv", "zvd", "zvdd"])
@pytest.mark.parametrize("z", [0.0, 0.2])
def test_shaped_step_leaves_no_residual_at_the_design_frequency(kind, z):
    f = 3.0
    man = Maneuver(start=(0.0, 0.0), end=(1.0, 0.0), profile="step", duration=0.0, t_start=0.1)
    s = shaper(kind, f, z)
    assert _oscillator_residual(s, f, z, man) < 1e-9
    # the unshaped step leaves the full oscillation (ratio 1 before decay)
    plain = Shaper([0.0], [1.0])
    assert _oscillator_residual(plain, f, z, man) > 1e-3
    # off the design frequency, the residual ratio is what the sensitivity curve says
    assert _oscillator_residual(s, 1.1 * f, z, man) == pytest.approx(
        s.sensitivity(1.1 * f, z) * _oscillator_residual(plain, 1.1 * f, z, man), rel=1e-6)


def test_zvd_insensitivity_band_is_plus_minus_14_percent():
    f = 2.0
    lo, hi = shaper("zvd", f, 0.0).insensitivity(0.05)
    # undamped ZVD: V = cos^2(pi f' / 2 f), so V = 5 % at f'/f = 1 -+ (1 - 2 acos(sqrt .05)/pi)
    half = 1 - 2 * np.arccos(np.sqrt(0.05)) / np.pi
    assert lo / f == pytest.approx(1 - half, rel=1e-9)
    assert hi / f == pytest.approx(1 + half, rel=1e-9)
    assert half == pytest.approx(0.14, abs=0.005)
    zv_lo, zv_hi = shaper("zv", f, 0.0).insensitivity(0.05)
    assert zv_hi - zv_lo < 0.5 * (hi - lo)  # ZV is far more sensitive


def test_multi_mode_shaper_is_the_convolution():
    m = shaper("zvd", [2.0, 7.0], [0.05, 0.1])
    assert m.kind == "zvd+zvd" and m.frequencies_hz == (2.0, 7.0)
    assert m.sensitivity(2.0, 0.05) < 1e-12 and m.sensitivity(7.0, 0.1) < 1e-12
    a, b = shaper("zvd", 2.0, 0.05), shaper("zvd", 7.0, 0.1)
    assert m.duration == pytest.approx(a.duration + b.duration)
    f = np.linspace(0.5, 10, 50)
    np.testing.assert_allclose(m.sensitivity(f, 0.02),
                               a.sensitivity(f, 0.02) * b.sensitivity(f, 0.02), atol=1e-12)
    assert m.amplitudes.sum() == pytest.approx(1.0)


def test_shaped_quintic_is_the_sum_of_shifted_profiles():
    man = Maneuver(start=(0.1, -0.2), end=(0.9, 1.0), duration=0.8, t_start=0.05)
    s = shaper("zvd", 1.5, 0.1)
    sm = s.shape(man)
    assert isinstance(sm, ShapedManeuver) and isinstance(sm, Maneuver)
    assert sm.t_end == pytest.approx(man.t_end + s.duration)
    t = np.linspace(0, sm.t_end + 0.2, 801)
    th, dth, ddth = sm(t)
    ref = sum(a * man(t - ti)[0] for ti, a in zip(s.times, s.amplitudes))
    np.testing.assert_allclose(th, ref, atol=1e-14)
    np.testing.assert_allclose(np.gradient(th, t, axis=0)[5:-5], dth[5:-5], atol=2e-3)
    np.testing.assert_allclose(sm(sm.t_end)[0], man.end, atol=1e-14)
    assert np.all(sm(t[t >= sm.t_end])[1] == 0)
    assert sm.base == man
    again = s.shape(sm)  # shaping twice convolves the shapers
    assert again.shaper_delay == pytest.approx(2 * s.duration)
    with pytest.raises(ParameterError, match="sum to 1"):
        ShapedManeuver(impulse_times=(0.0, 0.1), impulse_amplitudes=(0.5, 0.4))


@pytest.fixture(scope="module")
def small_arm():
    return FlexibleArm(ArmParameters(n_elements=(2, 2)))


@pytest.mark.parametrize("profile", ["quintic", "step"])
def test_shaped_reference_runs_on_both_paths(small_arm, profile):
    arm = small_arm
    pd = paper_pd(arm)
    man = paper_maneuver(profile, 0.3)
    sm = design_shaper(arm, man.end, kind="zv", controller=pd).shape(man)
    T = sm.t_end + 0.1
    fast = simulate(arm, pd, sm, T, 5e-3, backend="compiled")
    slow = simulate(arm, pd, sm, T, 5e-3, backend="scipy")
    assert fast.info["backend"] == "compiled"
    np.testing.assert_allclose(fast.x, slow.x, atol=1e-6 * np.abs(slow.x).max())
    np.testing.assert_allclose(fast.theta_ref, sm(fast.t)[0], atol=1e-14)


def test_design_shaper_targets_the_arm_modes(small_arm):
    arm = small_arm
    s = design_shaper(arm, (0.0, 1.0), kind="zvd", modes=2)
    np.testing.assert_allclose(s.frequencies_hz, arm.natural_frequencies(0.0, 1.0)[:2],
                               rtol=1e-9)
    assert np.allclose(s.damping, 0.0, atol=1e-9) and s.metadata["modes"] == "free"
    pd = paper_pd(arm)
    c = design_shaper(arm, (0.0, 1.0), kind="zv", controller=pd)
    res = flexctl.modal_analysis(arm, 0.0, 1.0, closed_loop=pd)
    k = np.nonzero(res.damping_ratios < 1)[0][0]
    assert c.frequencies_hz[0] == pytest.approx(res.frequencies[k])
    assert c.damping[0] == pytest.approx(res.damping_ratios[k])
    assert Shaper.from_dict(c.to_dict()).to_dict() == c.to_dict()


def test_shaped_pd_leaves_three_times_less_residual_on_the_papers_arm():
    arm = FlexibleArm()
    pd = paper_pd(arm)
    man = paper_maneuver("quintic", 1.0)
    s = design_shaper(arm, man.end, kind="zvd", controller=pd)
    sm = s.shape(man)
    T = sm.t_end + 1.5
    plain, shaped = simulate(arm, pd, man, T, 2e-3), simulate(arm, pd, sm, T, 2e-3)
    after = plain.t >= sm.t_end  # the same window for both: after the shaped move ends

    def rms(r):
        return np.sqrt(np.mean(r.tip_deflection[after] ** 2))

    assert rms(shaped) * 3 <= rms(plain)
    np.testing.assert_allclose(shaped.x[-1, [arm.i_phi, arm.i_beta]], man.end, atol=1e-3)


def test_robust_shaper_over_the_poses_crossed(small_arm):
    arm = small_arm
    pd = paper_pd(arm)
    big = Maneuver(start=(0.0, 0.0), end=(0.0, 2.5), duration=1.0)
    rob = robust_shaper(arm, big, kind="zvd", controller=pd, n_poses=5)
    lo, hi = rob.metadata["band_hz"]
    assert lo <= rob.frequencies_hz[0] <= hi
    table = shaper_tradeoff(arm, big, kinds=("zv", "zvd"), controller=pd, n_poses=5)
    assert set(table.index) == {f"{k} @ {d}" for k in ("zv", "zvd")
                                for d in ("start", "middle", "end", "robust")}
    for k in ("zv", "zvd"):
        rows = table[table.kind == k]
        assert rows.loc[f"{k} @ robust", "worst_residual_pct"] <= \
            rows.worst_residual_pct.min() + 1e-6
    # more delay buys less residual: ZVD's worst case beats ZV's at the same design
    assert table.loc["zvd @ robust", "delay_s"] > table.loc["zv @ robust", "delay_s"]
    assert table.loc["zvd @ robust", "worst_residual_pct"] < \
        table.loc["zv @ robust", "worst_residual_pct"]
    assert rob.metadata["worst_residual"] * 100 == pytest.approx(
        table.loc["zvd @ robust", "worst_residual_pct"], rel=1e-6)


def test_bad_shaper_input_is_refused():
    with pytest.raises(ParameterError, match="kind"):
        shaper("zz", 1.0)
    with pytest.raises(ParameterError, match="freq_hz"):
        shaper("zv", -1.0)
    with pytest.raises(ParameterError, match="damping"):
        shaper("zv", 1.0, 1.0)
    with pytest.raises(ParameterError, match="start at 0"):
        Shaper([0.1, 0.2], [0.5, 0.5])


def test_compare_runs_shaped_maneuvers_per_controller(small_arm):
    from flexctl import compare
    from flexctl.demo import large_maneuver, shaping_designs

    arm = small_arm
    man = large_maneuver(0.5)
    controllers, maneuvers, shapers = shaping_designs(arm, man, grid=3, n_poses=3)
    assert list(controllers) == ["PD", "PD + ZVD", "LQR", "LQR scheduled",
                                 "LQR scheduled + ZVD"]
    assert set(maneuvers) == set(shapers) == {"PD + ZVD", "LQR scheduled + ZVD"}
    assert controllers["LQR scheduled"].kind == "lqr_scheduled"
    pd = controllers["PD"]
    sm = maneuvers["PD + ZVD"]
    T = sm.t_end + 0.3
    cmp = compare(arm, {"PD": pd, "PD + ZVD": pd}, man, T, 5e-3, maneuvers={"PD + ZVD": sm},
                  residual_window=0.3)
    assert cmp.results["PD + ZVD"].maneuver is sm and cmp.results["PD"].maneuver is man
    table = cmp.table
    assert table.loc["PD + ZVD", "residual_tip_rms_m"] < \
        table.loc["PD", "residual_tip_rms_m"]
    with pytest.raises(ParameterError, match="names no controller"):
        compare(arm, {"PD": pd}, man, T, maneuvers={"other": sm}, residual_window=0.3)
    with pytest.raises(ParameterError, match="shaped"):
        compare(arm, {"PD": pd}, man, sm.t_end + 0.1, maneuvers={"PD": sm},
                residual_window=0.3)


# ------------------------------------------------------- shapers only where a mode rings
def test_one_ringing_threshold_is_the_default_of_every_design():
    import inspect

    from flexctl.demo import shaping_designs
    from flexctl.design import shaping

    assert shaping.RINGING_DAMPING == 0.5
    for fn in (shaping.ringing_modes, shaping.shaper_modes, design_shaper, robust_shaper,
               shaper_tradeoff):
        assert inspect.signature(fn).parameters["max_damping"].default == \
            shaping.RINGING_DAMPING, fn.__name__
    # shaping_designs defers to it (None), and says so instead of "any damping below 1"
    assert inspect.signature(shaping_designs).parameters["max_damping"].default is None
    assert "below 1" not in shaping_designs.__doc__


def test_the_pd_s_ringing_mode_is_shaped_and_the_lqr_is_left_alone():
    from flexctl.design.lqr import design_lqr
    from flexctl.design.shaping import RINGING_SHARE, ringing_modes
    from flexctl.model.modal import modal_analysis
    from flexctl.paper import PAPER_END

    arm = FlexibleArm()  # Table I, 4 + 4
    pd = paper_pd(arm)
    lqr = design_lqr(arm, pose=PAPER_END).controller()
    f, z = ringing_modes(arm, PAPER_END, controller=pd)
    assert f == pytest.approx([1.558], abs=1e-3) and z == pytest.approx([0.384], abs=1e-3)
    # lightly damped closed-loop modes exist, but the reference hardly excites them
    loop = modal_analysis(arm, *PAPER_END, joints="free", closed_loop=pd)
    light = loop.frequencies[(loop.damping_ratios < 0.1) & (loop.eigenvalues.imag > 0)]
    assert light.size >= 3 and RINGING_SHARE == 0.05
    # the LQR's modes are all damped above 0.5 or hardly in the tip's response: nothing rings
    assert ringing_modes(arm, PAPER_END, controller=lqr)[0].size == 0
    s_pd = design_shaper(arm, PAPER_END, controller=pd)
    assert s_pd.kind == "zvd" and s_pd.frequencies_hz == pytest.approx((1.558,), abs=1e-3)
    with pytest.warns(flexctl.errors.FlexctlWarning, match="no closed-loop mode of the "
                      "reference-to-tip response rings at pose .* the reference is left "
                      "unchanged"):
        s_lqr = design_shaper(arm, PAPER_END, controller=lqr)
    assert s_lqr.kind == "none" and s_lqr.is_identity and s_lqr.duration == 0.0
    assert s_lqr.metadata["rings"] is False and "left unchanged" in s_lqr.metadata["note"]
    man = Maneuver(end=PAPER_END, duration=1.0)
    assert s_lqr.shape(man) is man  # no delay for nothing
    with pytest.warns(flexctl.errors.FlexctlWarning, match="at any of the 3 poses"):
        assert robust_shaper(arm, man, kind="zvd", controller=lqr, n_poses=3).is_identity
    # on the nonlinear arm the PD's shaper removes its residual vibration
    shaped = s_pd.shape(man)
    cmp = flexctl.compare(arm, {"PD": pd, "PD + ZVD": pd}, man, shaped.t_end + 1.0, 2e-3,
                          maneuvers={"PD + ZVD": shaped})
    rms = cmp.table.residual_tip_rms_m
    assert rms["PD"] > 1e-3 and rms["PD + ZVD"] < 1e-2 * rms["PD"]


def test_an_identity_shaper_round_trips_through_its_file(tmp_path):
    from flexctl.io.shapers import load_shaper, save_shaper

    s = Shaper.identity("nothing rings")
    save_shaper(tmp_path / "none.json", s)
    back = load_shaper(tmp_path / "none.json")
    assert back.kind == "none" and back.is_identity and back.metadata["note"] == "nothing rings"
