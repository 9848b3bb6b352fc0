"""flexctl.analyze: closed forms (Kalman inequality, separation), python-control agreement,
margins at every crossover, the computation delay."""

from __future__ import annotations

import dataclasses

import control as ct
import numpy as np
import pytest

import flexctl as fc
from flexctl.design.lqr import DESIGN_OUTPUTS
from flexctl.design.margins import FrequencyResponse, loop_crossovers
from flexctl.design.pd import loop_transfer

POSE = (0.768, 0.384)


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=3))


@pytest.fixture(scope="module")
def damped():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=3, structural_damping=(2e-4, 2e-4)))


@pytest.fixture(scope="module")
def model(arm):
    return fc.linearize(arm, *POSE, outputs=DESIGN_OUTPUTS + ("gamma",))


def test_lqr_input_sensitivity_peak_is_one(arm, model):
    # Kalman inequality: with R = rho I and N = 0, (I + L)^H (I + L) >= I, so sigma(S_i) <= 1,
    # and S_i -> I at high frequency: the peak is 1
    an = fc.analyze(arm, fc.design_lqr(model))
    assert an.stable
    pk = an.sensitivity_peak("input")
    assert pk.value == pytest.approx(1.0, rel=1e-2)
    assert an.to_pandas()["sigma_S_input"].max() <= 1.0 + 1e-9
    lm = an.loop_margins("input")
    assert all(m.phase_margin_deg >= 60.0 - 1e-6 for m in lm)  # LQR: PM >= 60 deg per loop


@pytest.mark.parametrize("form", ["current", "predictor"])
def test_lqg_separation_principle(arm, model, form):
    dl = fc.design_lqr(model, sample_time=2e-3)
    lqg = fc.design_lqg(model, dl.K, sensors=fc.Sensors(noise_std=1e-4), sample_time=2e-3,
                        Qn=1e-3, form=form)
    an = fc.analyze(arm, lqg)
    assert an.pose == POSE  # the estimator's operating point
    obs = lqg.observer
    expected = np.concatenate((np.linalg.eigvals(obs.A - obs.B @ lqg.K), obs.poles))
    cl = an.poles[np.abs(an.poles) > 1e-6]  # the previous-torque states sit at z = 0
    assert cl.size == expected.size and an.poles.size - cl.size == 4
    assert max(np.min(np.abs(expected - p)) for p in cl) < 1e-9
    assert max(np.min(np.abs(cl - p)) for p in expected) < 1e-9
    assert set(an.modes.origin) == {"regulator", "estimator", "delay"}


def test_continuous_lqg_separation(arm, model):
    lqg = fc.design_lqg(model, fc.design_lqr(model).K, sensors=fc.Sensors(noise_std=1e-4),
                        Qn=1e-3)
    an = fc.analyze(arm, lqg)
    obs = lqg.observer
    expected = np.concatenate((np.linalg.eigvals(obs.A - obs.B @ lqg.K), obs.poles))
    assert max(np.min(np.abs(expected - p)) / abs(p) for p in an.poles) < 1e-8


def test_disk_margin_equals_python_control_per_loop(damped):
    # the motor PD on a damped arm is stable; each loop with the other closed is a SISO
    # StateSpace (flexctl.design.pd.loop_transfer) that control.disk_margins takes directly
    pd = fc.PD.from_rigid_spec(damped, 2 * np.pi * 2.0, 0.7, joint2="motor")
    an = fc.analyze(damped, pd)
    assert an.stable
    for j in (1, 2):
        mine = an.disk_margin("input", loop=j)
        loop = loop_transfer(damped, pd, j)
        # the exact peak lies between grid points: python-control on the grid tolerates a
        # little more (1.04319 vs 1.04316 for joint 1), and agrees at the peak's frequency
        assert mine.alpha <= ct.disk_margins(loop, an.grid)[0] + 1e-12
        w = 2 * np.pi * mine.frequency_hz
        theirs = ct.disk_margins(loop, np.array([w * (1 - 1e-9), w, w * (1 + 1e-9)]))[0]
        assert mine.alpha == pytest.approx(theirs, rel=1e-8)
    both = an.disk_margin("input")
    # two loops perturbed at once tolerate no more than either alone
    assert both.alpha <= min(an.disk_margin("input", loop=j).alpha for j in (1, 2)) + 1e-12
    assert both.gain_range[0] < 1.0 < both.gain_range[1]


def test_mimo_disk_margin_of_decoupled_loops_is_the_worse_loop():
    # L = diag(l1, l2): mu of a diagonal matrix is its largest entry, so the two-loop disk
    # margin is the smaller SISO one
    from flexctl.design.analysis import _mu_upper

    rng = np.random.default_rng(1)
    for _ in range(5):
        d = rng.standard_normal(2) + 1j * rng.standard_normal(2)
        assert _mu_upper(np.diag(d)[None])[0] == pytest.approx(np.max(np.abs(d)), rel=1e-12)
        M = rng.standard_normal((2, 2)) + 1j * rng.standard_normal((2, 2))
        mu = _mu_upper(M[None])[0]  # exact for two blocks: max(|eig|) <= mu <= sigma_max
        assert np.max(np.abs(np.linalg.eigvals(M))) - 1e-9 <= mu <= np.linalg.norm(M, 2) + 1e-9
        # and it is the minimum over the scaling: a brute-force search finds no lower value
        t = np.logspace(-4, 4, 2001)[:, None, None]
        scaled = M[None] * np.array([[1.0, 1.0], [0.0, 1.0]]) * np.where(
            np.array([[False, True], [False, False]]), t, 1.0)
        scaled[:, 1, 0] = M[1, 0] / t[:, 0, 0]
        brute = np.linalg.norm(scaled, 2, axis=(1, 2)).min()
        assert mu == pytest.approx(brute, rel=1e-4) and mu <= brute + 1e-12
        # three loops: the bound lies between the spectral radius and sigma_max
        M3 = rng.standard_normal((1, 3, 3)) + 1j * rng.standard_normal((1, 3, 3))
        mu3 = _mu_upper(M3)[0]
        assert np.max(np.abs(np.linalg.eigvals(M3[0]))) - 1e-9 <= mu3
        assert mu3 <= np.linalg.norm(M3[0], 2) + 1e-9


def test_margins_at_every_crossover_of_a_resonant_loop():
    # l(s) = k (s^2 + 2 z0 w0 s + w0^2) / (s (s + 1) (s^2 + 2 z1 w1 s + w1^2)): a rigid loop
    # with a lightly damped resonance at w1 that crosses |l| = 1 and the negative axis again
    k, w0, z0, w1, z1 = 2.0, 9.0, 0.3, 10.0, 0.005
    num = k * np.array([1.0, 2 * z0 * w0, w0**2])
    den = np.polymul([1.0, 1.0, 0.0], [1.0, 2 * z1 * w1, w1**2])
    sys = ct.ss(ct.tf(num, den))
    fr = FrequencyResponse(sys.A, sys.B, sys.C, sys.D)
    grid = np.union1d(np.logspace(-2, 3, 400),
                      w1 + 6 * z1 * w1 * np.linspace(-1, 1, 41))
    found = loop_crossovers(lambda w: fr(w)[:, 0, 0], grid)

    # independent reference: the roots of |N(jw)|^2 - |D(jw)|^2 and of Im(N(jw) conj D(jw))
    def jw(p):  # coefficients of p(jw) as a polynomial in w, real and imaginary parts
        n = len(p) - 1
        c = np.array([p[i] * (1j) ** (n - i) for i in range(n + 1)])
        return c.real, c.imag

    nr, ni = jw(num)
    dr, di = jw(den)
    gain = np.polysub(np.polyadd(np.polymul(nr, nr), np.polymul(ni, ni)),
                      np.polyadd(np.polymul(dr, dr), np.polymul(di, di)))
    phase = np.polysub(np.polymul(ni, dr), np.polymul(nr, di))

    def positive(r):
        r = r[np.abs(r.imag) < 1e-9 * np.abs(r)].real
        return np.sort(r[r > 1e-9])

    wg = positive(np.roots(gain))
    w_axis = positive(np.roots(phase))
    on_axis = np.polyval(num, 1j * w_axis) / np.polyval(den, 1j * w_axis)
    wp = w_axis[on_axis.real < 0]
    assert wg.size >= 3 and wp.size >= 1  # the resonance adds crossovers
    got_g = np.array([c.frequency for c in found if c.kind == "gain"])
    got_p = np.array([c.frequency for c in found if c.kind == "phase"])
    np.testing.assert_allclose(got_g, wg, rtol=1e-8)
    np.testing.assert_allclose(got_p, wp, rtol=1e-8)
    for c in found:
        lc = np.polyval(num, 1j * c.frequency) / np.polyval(den, 1j * c.frequency)
        if c.kind == "gain":  # the smallest rotation onto -1, lag or lead: never negative
            arg = np.degrees(np.angle(lc))
            assert c.phase_margin_deg == pytest.approx(180 - abs(arg), abs=1e-6)
            assert c.direction == ("lag" if arg <= 0 else "lead")
            rotated = lc * np.exp(1j * np.radians(c.phase_margin_deg) * (
                -1 if c.direction == "lag" else 1))
            assert rotated == pytest.approx(-1.0, abs=1e-6)
        else:
            assert c.gain_margin == pytest.approx(1 / abs(lc), rel=1e-8)


def test_undamped_pd_is_unstable_and_said():
    arm = fc.FlexibleArm()  # Table I, 4 + 4: the PD on beta leaves a ~325 Hz mode growing
    an = fc.analyze(arm, fc.PD.from_rigid_spec(arm, 2 * np.pi * 2.0, 0.7), pose=POSE)
    assert not an.stable
    assert any("NOT stable" in w for w in an.warnings)
    assert an.disk_margin("input").alpha == 0.0
    assert "NOT stable" in an.verdict


def test_sampled_lqg_warns_of_aliasing_and_weak_modes():
    arm = fc.FlexibleArm()
    sys = fc.linearize(arm, *POSE, outputs=DESIGN_OUTPUTS + ("gamma",))
    dl = fc.design_lqr(sys, sample_time=2e-3)
    lqg = fc.design_lqg(sys, dl.K, sensors=fc.Sensors(noise_std=1e-4), sample_time=2e-3,
                        Qn=1e-3)
    an = fc.analyze(arm, lqg)
    text = "\n".join(an.warnings)
    f = arm.natural_frequencies(*POSE)
    above = f[f > 250.0]
    assert above.size == 2
    for fa in above:  # each named with its alias
        assert f"{fa:.1f} Hz -> {abs(fa - 500.0 * round(fa / 500.0)):.1f} Hz" in text
    weak = next(w for w in an.warnings if w.startswith("weakly observable from (phi, gamma)"))
    assert f"mode(s) {f[5]:.1f} Hz (2.6 %)," in weak  # the 186 Hz mode, and only it
    assert "estimator pole" in text
    assert an.stable and an.sensitivity_peak("input").value > 5.0


def test_delay_adds_a_sample_and_matches_the_wrapper(arm, model):
    dl = fc.design_lqr(model, sample_time=1e-3)
    ctrl = dl.controller()
    a1 = fc.analyze(arm, ctrl, POSE, delay=1)
    a2 = fc.analyze(arm, fc.Delayed(ctrl), POSE)
    np.testing.assert_allclose(np.sort_complex(a1.poles), np.sort_complex(a2.poles), atol=1e-12)
    assert a1.poles.size == fc.analyze(arm, ctrl, POSE).poles.size + 2
    # the delay costs robustness
    assert a1.disk_margin().alpha < fc.analyze(arm, ctrl, POSE).disk_margin().alpha
    with pytest.raises(fc.ParameterError, match="delay needs a sampled loop"):
        fc.analyze(arm, fc.design_lqr(model).controller(), delay=1)
    with pytest.raises(fc.ParameterError, match="sampled controller"):
        fc.Delayed(fc.design_lqr(model).controller())


def test_delayed_simulation_applies_the_previous_samples_torque(arm, model):
    Ts = 2e-3
    ctrl = fc.design_lqr(model, sample_time=Ts).controller()
    man = fc.Maneuver(start=(0.7, 0.3), end=POSE, duration=0.0, profile="step")
    res = fc.simulate(arm, fc.Delayed(ctrl), man, 0.02, Ts)
    assert np.all(res.tau[0] == 0.0)  # nothing computed yet: the operating-point torque
    for k in range(1, res.t.size - 1):  # torque at sample k = law on the state at k - 1
        expected = ctrl.output(arm, res.t[k - 1], np.zeros(0), res.x[k - 1], man(res.t[k - 1]))
        np.testing.assert_allclose(res.tau[k], expected, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("case", ["motor_pd", "delayed_lqg"])
def test_sensitivities_equal_the_loop_of_plant_and_law(arm, model, case):
    # S_i = (I - K P)^-1 and S_o = (I - P K)^-1 (u = K y) from python-control's frequency
    # responses of the plant and the law, against the closed-form interconnection
    if case == "motor_pd":
        ctrl = fc.PD.from_rigid_spec(arm, 2 * np.pi * 2.0, 0.7, joint2="motor")
    else:
        dl = fc.design_lqr(model, sample_time=2e-3)
        ctrl = fc.Delayed(fc.design_lqg(model, dl.K, sensors=fc.Sensors(noise_std=1e-4),
                                        sample_time=2e-3, Qn=1e-3))
    an = fc.analyze(arm, ctrl, POSE)
    w = np.array([2.0, 60.0, 700.0])
    P = np.moveaxis(np.asarray(ct.frequency_response(an._plant, w).complex), -1, 0)
    K = np.moveaxis(np.asarray(ct.frequency_response(an._controller, w).complex), -1, 0)
    Si = np.linalg.inv(np.eye(2) - K @ P)
    So = np.linalg.inv(np.eye(P.shape[1]) - P @ K)
    np.testing.assert_allclose(an.sensitivity("input", w), Si, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(an.sensitivity("output", w), So, rtol=1e-7, atol=1e-9)
    # one loop alone tolerates at least what all of them together do
    dm = an.disk_margin("output")
    for j in range(1, len(an.measured) + 1):
        assert an.disk_margin("output", loop=j).alpha >= dm.alpha - 1e-9
    assert an.complementary_peak("output").value > 0.0


def test_laws_designed_for_the_delay_close_the_loop_they_were_designed_for(arm, model):
    # design_lqr(delay=1): the law feeds back the pending torque (Kw) and runs with the delay;
    # analyzed, its closed loop is the design model's; with an estimator, the separation
    # principle holds on the delayed loop too
    d1 = fc.design_lqr(model, sample_time=2e-3, delay=1)
    an = fc.analyze(arm, d1)
    assert an.delay == 1 and an.stable
    np.testing.assert_allclose(np.sort_complex(an.poles), np.sort_complex(d1.poles), atol=1e-10)
    lqg = fc.design_lqg(model, d1, sensors=fc.Sensors(noise_std=1e-4), sample_time=2e-3,
                        Qn=1e-3)
    a2 = fc.analyze(arm, lqg)
    expected = np.concatenate((d1.poles, lqg.observer.poles, np.zeros(4)))  # + the held torques
    assert a2.poles.size == expected.size
    assert max(np.min(np.abs(expected - p)) for p in a2.poles) < 1e-6
    assert max(np.min(np.abs(a2.poles - p)) for p in expected) < 1e-6
    # the same LQR unaware of the delay (Kw = 0) is less robust than the one designed for it;
    # Delayed(law) and the law with Kw = 0 are one loop
    plain = fc.design_lqr(model, sample_time=2e-3).controller()
    blind = fc.analyze(arm, fc.Delayed(plain), POSE)
    assert blind.disk_margin().alpha < an.disk_margin().alpha
    zero = fc.analyze(arm, dataclasses.replace(plain, Kw=np.zeros((2, 2))), POSE)
    np.testing.assert_allclose(np.sort_complex(zero.poles), np.sort_complex(blind.poles),
                               atol=1e-10)


def _closed_at_gain(an, j, k):
    """The analysed loop with loop j's torque (0-based) scaled by k: its spectral radius."""
    from flexctl.design.laws import close_loop

    P, K = an._plant, an._controller
    E = np.eye(2)
    E[j, j] = k
    Kk = ct.ss(K.A, K.B, E @ K.C, E @ K.D, dt=K.dt)
    return np.max(np.abs(np.linalg.eigvals(np.asarray(close_loop(P, Kk).A))))


def test_demo_lqg_gain_margin_is_where_the_loop_loses_stability():
    # project issue 23: on the grid, the tau2 gain margin of the textbook LQG (2 ms, hub
    # encoders; the demo's LQG before it became the certified one)
    # read 1.616 at 21.06 Hz; the loop loses stability at 1.561 at 186.23 Hz, where two phase
    # crossings 8 mHz apart (186.227, 186.235 Hz) fell between grid points
    from flexctl.demo import reference_designs

    arm = fc.FlexibleArm()
    an = fc.analyze(arm, reference_designs(arm, lqg="textbook")["LQG"])
    tau2 = an.loop_margins("input")[1]
    # 1.5609 with SciPy's Riccati solver (1.5612 with SLICOT's): the LQG itself differs
    assert tau2.gain_margin == pytest.approx(1.561, abs=1e-3)
    assert tau2.phase_crossover / (2 * np.pi) == pytest.approx(186.227, abs=1e-3)
    phase = [c.frequency / (2 * np.pi) for c in tau2.crossovers if c.kind == "phase"]
    assert min(abs(np.array(phase) - 186.235)) < 1e-3  # its twin is found too
    for lm in an.loop_margins("input"):  # the margin is where stability flips, both loops
        j, k = lm.joint - 1, lm.gain_margin
        assert _closed_at_gain(an, j, 1.0) < 1.0
        inside, outside = (k * (1 - 1e-3), k * (1 + 1e-3)) if k > 1 else (k * (1 + 1e-3),
                                                                          k * (1 - 1e-3))
        assert _closed_at_gain(an, j, inside) < 1.0 < _closed_at_gain(an, j, outside)
    # the peaks are H-infinity norms: slycot's ab13dd on the input sensitivity agrees
    A, B, C, D = an._ss("input")
    peak, _ = ct.linfnorm(ct.ss(A, B, C, D, an.sample_time), tol=1e-12)
    assert an.sensitivity_peak("input").value == pytest.approx(peak, rel=1e-8)


# ------------------------------------------------------- one sensitivity per loop
def _si_of_the_linearized_loop(arm, ctrl, pose, *, estimator_sees_d):
    """sigma_max(S_i) at given frequencies in Hz, built independently of analyze: the ZOH
    plant and the controller's law differentiated about the pose (central differences of
    its output and update). The torque disturbance d enters the plant; with
    ``estimator_sees_d`` also the controller's update, as if it knew d."""
    from flexctl.design.closed_loop import controller_linearization

    dt = ctrl.sample_time
    sys = ct.c2d(fc.linearize(arm, *pose, outputs=("phi",)), dt, method="zoh")
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    m = controller_linearization(arm, ctrl, pose)
    Acl = np.block([[A + B @ m["Dx"], B @ m["Dc"]],
                    [m["Ux"] + m["Ut"] @ m["Dx"], m["Uc"] + m["Ut"] @ m["Dc"]]])
    Bcl = np.vstack((B, m["Ut"] if estimator_sees_d else np.zeros_like(m["Ut"])))
    fr = FrequencyResponse(Acl, Bcl, np.hstack((m["Dx"], m["Dc"])), np.eye(2), dt)

    def sigma(f_hz):
        return np.linalg.svd(fr(2 * np.pi * np.atleast_1d(f_hz)), compute_uv=False)[:, 0]

    return sigma


def test_input_sensitivity_peak_is_the_one_analyze_gives_for_the_simulated_loop(arm, model):
    from flexctl.design.closed_loop import input_sensitivity_peak

    dl = fc.design_lqr(model, sample_time=2e-3)
    lqr = dl.controller()
    band = np.linspace(1e-3, 0.5 / 2e-3, 20000)
    # the independent construction agrees with analyze where nothing is ambiguous: the
    # sampled LQR reads the state, so d reaches the law only through the plant
    pk = fc.analyze(arm, lqr, POSE).sensitivity_peak("input")
    sigma = _si_of_the_linearized_loop(arm, lqr, POSE, estimator_sees_d=False)
    assert sigma(pk.frequency_hz)[0] == pytest.approx(pk.value, rel=1e-6)
    assert sigma(band).max() <= pk.value * (1 + 1e-9)
    lqg = fc.design_lqg(model, dl.K, sensors=fc.Sensors(noise_std=1e-4), sample_time=2e-3,
                        Qn=1e-3)
    an = fc.analyze(arm, lqg, POSE)
    got = input_sensitivity_peak(arm, lqg, POSE)
    assert (got["value"], got["frequency_hz"]) == (an.sensitivity_peak("input").value,
                                                   an.sensitivity_peak("input").frequency_hz)
    # breaking the loop where the estimator is told the disturbance cancels its effect and
    # leaves the sampled LQR's own S_i: a different, much smaller number, not this loop's
    told = _si_of_the_linearized_loop(arm, lqg, POSE, estimator_sees_d=True)(band).max()
    assert told == pytest.approx(pk.value, rel=1e-3)
    assert got["value"] > 2 * told


def test_phase_margins_are_never_negative_and_mean_nothing_for_an_unstable_loop(arm, model):
    an = fc.analyze(arm, fc.design_lqr(model))  # continuous LQR: several crossovers per loop
    every = an.margins("input")
    gains = every[every.crossover == "gain"]
    assert len(gains) > 2 and (gains.phase_margin_deg >= 0).all()
    assert set(gains.direction) == {"lag", "lead"} and an.stable  # a lead one was negative
    bad = fc.analyze(fc.FlexibleArm(), fc.PD.from_rigid_spec(fc.FlexibleArm(), 2 * np.pi * 2.0,
                                                             0.7), pose=POSE)
    assert not bad.stable
    assert not any(lm.classical for lm in bad.loop_margins("input"))
    assert "sensitivity peak" not in bad.verdict.split(";")[-1].replace(
        "sensitivity peaks and margins do not apply", "")
    assert bad.verdict.endswith("sensitivity peaks and margins do not apply")


def test_analyze_says_which_pose_it_used_for_a_controller_without_one(arm):
    pd = fc.PD.from_rigid_spec(arm, 2 * np.pi * 2.0, 0.7)
    an = fc.analyze(arm, pd)
    assert an.pose == (0.0, 0.0) and an.pose_source == "default"
    assert an.warnings[0].startswith("no pose given and the PD carries none: analysed at pose "
                                     "(0, 0) rad")
    given = fc.analyze(arm, pd, POSE)
    assert given.pose_source == "given" and not any("no pose given" in w for w in given.warnings)
    lqr = fc.design_lqr(arm, pose=POSE)
    assert fc.analyze(arm, lqr).pose_source == "model"
