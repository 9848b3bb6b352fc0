"""Anti-windup of the integral LQR: back-calculation from the torque the simulation applied."""

from pathlib import Path

import numpy as np
import pytest

from flexctl import (
    ArmParameters,
    FlexibleArm,
    Maneuver,
    ParameterError,
    load_gains,
    save_gains,
    simulate,
)
from flexctl.design.lqr import TRACKING_TIME, LQRController, design_lqr
from flexctl.sim.comparison import metrics

TARGET = (0.768, 0.384)


def test_the_integral_lqr_under_a_tight_torque_limit_overshoots_no_more_and_settles():
    """The Table I arm, default weights at the target pose, 1 s quintic, |tau| <= 0.03 N m.

    Without anti-windup the integral LQR overshoots phi by about 140 % and is still
    0.74 rad off at 3 s; the same LQR without the integrator overshoots by about 63 %.
    """
    arm = FlexibleArm()
    man = Maneuver(end=TARGET, duration=1.0, profile="quintic")
    plain = design_lqr(arm, pose=TARGET).controller()
    integral = design_lqr(arm, pose=TARGET, integral=True).controller()
    assert integral.antiwindup and integral.effective_tracking_time == TRACKING_TIME
    runs = {name: simulate(arm, c, man, 3.3, 2e-3, torque_limit=0.03)
            for name, c in (("plain", plain), ("integral", integral))}
    m = {name: metrics(r) for name, r in runs.items()}
    assert m["integral"]["peak_tau1_Nm"] == pytest.approx(0.03)  # the limit is active
    assert np.all(np.abs(runs["integral"].tau) <= 0.03 + 1e-15)
    for joint in ("phi", "beta"):
        assert m["integral"][f"{joint}_overshoot_pct"] <= m["plain"][f"{joint}_overshoot_pct"]
        assert np.isfinite(m["integral"][f"{joint}_settling_time_s"])  # within 1 mrad
    assert np.isfinite(m["integral"]["settling_time_s"])  # the tip within 1 mm
    r = runs["integral"]
    assert abs(r.phi[-1] - TARGET[0]) < 1e-3 and abs(r.beta[-1] - TARGET[1]) < 1e-3
    # what the README says of this case
    root = Path(__file__).parents[2]  # the README and the docs pages it points to
    readme = "\n".join(p.read_text() for p in [root / "README.md",
                                               *sorted((root / "docs").glob("*.md"))])
    said = (f"keeps phi's overshoot at {m['integral']['phi_overshoot_pct']:.0f} %, below the "
            f"{m['plain']['phi_overshoot_pct']:.0f} % of the same LQR")
    assert said in " ".join(readme.split()), said


@pytest.fixture(scope="module")
def small():
    arm = FlexibleArm(ArmParameters(n_elements=(2, 2)))
    return arm, design_lqr(arm, pose=TARGET, integral=True)


def _point(arm, seed=3):
    rng = np.random.default_rng(seed)
    x = arm.pose_state(*TARGET) + 1e-2 * rng.standard_normal(arm.n_x)
    man = Maneuver(end=TARGET, duration=1.0)
    return x, 1e-2 * rng.standard_normal(2), man(0.4)


def test_back_calculation_winds_the_command_back_onto_the_applied_torque(small):
    arm, design = small
    x, z, ref = _point(arm)
    c = design.controller(tracking_time=0.02)
    cmd = c.output(arm, 0.4, z, x, ref)
    applied = np.clip(cmd, -0.5 * np.abs(cmd), 0.5 * np.abs(cmd))  # a limit at half the command
    np.testing.assert_allclose(c.torque_excess(arm, 0.4, z, x, ref, applied), cmd - applied)
    free = c.derivative(arm, 0.4, z, x, ref, cmd)  # no limit acted: dz/dt = e
    np.testing.assert_allclose(free, x[[arm.i_phi, arm.i_beta]] - ref[0], rtol=1e-12)
    wound = c.derivative(arm, 0.4, z, x, ref, applied)
    # tau_cmd = ... - Ki z, so the back-calculation term moves the command towards the
    # applied torque at the rate (tau_cmd - tau_applied) / T_t
    np.testing.assert_allclose(-design.Ki @ (wound - free), -(cmd - applied) / 0.02, rtol=1e-9)
    off = design.controller(antiwindup=False)
    np.testing.assert_allclose(off.derivative(arm, 0.4, z, x, ref, applied), free, rtol=1e-12)


def test_sampled_anti_windup_conditions_the_integrator_each_sample(small):
    arm, _ = small
    Ts = 2e-3
    d = design_lqr(arm, pose=TARGET, integral=True, sample_time=Ts)
    c = d.controller()
    assert c.effective_tracking_time == Ts
    x, z, ref = _point(arm)
    cmd = c.output(arm, 0.4, z, x, ref)
    applied = 0.3 * cmd
    z_next = c.update(arm, 0.4, z, x, ref, applied)
    e = x[[arm.i_phi, arm.i_beta]] - ref[0]
    # with T_t = Ts the integrator absorbs the whole excess: Ki (z+ - z - Ts e) = cmd - applied
    np.testing.assert_allclose(d.Ki @ (z_next - z - Ts * e), cmd - applied, rtol=1e-9)
    np.testing.assert_allclose(c.update(arm, 0.4, z, x, ref, cmd), z + Ts * e, rtol=1e-12)


def test_gains_file_records_the_setting(small, tmp_path):
    arm, design = small
    for c in (design.controller(), design.controller(antiwindup=False, tracking_time=0.05)):
        path = tmp_path / "lqr.json"
        save_gains(path, c, arm=arm)
        loaded = load_gains(path).controller
        assert loaded == c and loaded.antiwindup == c.antiwindup
        assert loaded.tracking_time == c.tracking_time
    d = design.controller().to_dict()
    del d["antiwindup"], d["tracking_time"]  # a file written before the setting existed
    assert LQRController.from_dict(d).antiwindup is True
    assert "antiwindup" not in design_lqr(arm, pose=TARGET).controller().to_dict()


def test_bad_settings_are_refused(small):
    _, design = small
    with pytest.raises(ParameterError, match="antiwindup"):
        design.controller(antiwindup="yes")
    with pytest.raises(ParameterError, match="tracking_time"):
        design.controller(tracking_time=0.0)


def test_with_a_computation_delay_it_winds_back_from_the_pending_torque(small):
    arm, _ = small
    Ts = 2e-3
    d = design_lqr(arm, pose=TARGET, integral=True, sample_time=Ts, delay=1)
    c = d.controller()
    x, z, ref = _point(arm)
    w = np.array([0.2, -0.05])  # computed at the last sample, applied now
    xc = np.concatenate((z, w))
    np.testing.assert_array_equal(c.output(arm, 0.4, xc, x, ref), w)
    applied = np.clip(w, -0.1, 0.1)
    e = x[[arm.i_phi, arm.i_beta]] - ref[0]
    z_next = c.update(arm, 0.4, xc, x, ref, applied)[:2]
    np.testing.assert_allclose(d.Ki @ (z_next - z - Ts * e), w - applied, rtol=1e-9, atol=1e-15)


def test_command_line_choices(tmp_path, capsys):
    from flexctl.cli import main

    path = tmp_path / "lqr.json"
    argv = ["design", "lqr", "--elements", "2", "--integral", "--sample-time", "2e-3",
            "--no-antiwindup", "--cost", "sampled", "--out", str(path)]
    assert main(argv) == 0
    capsys.readouterr()
    c = load_gains(path).controller
    assert c.Ki is not None and c.antiwindup is False
    arm = FlexibleArm(ArmParameters(n_elements=(2, 2)))
    d = design_lqr(arm, pose=TARGET, integral=True, sample_time=2e-3, cost="sampled")
    np.testing.assert_allclose(c.K, d.K, rtol=1e-9, atol=1e-12)
