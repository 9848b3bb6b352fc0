"""PD vs LQR on the paper's maneuver, on the nonlinear plant; metrics and figure."""

import numpy as np
import pytest

from flexctl import PD, ArmParameters, FlexibleArm, Maneuver, ParameterError
from flexctl.design.lqr import LQRWeights, design_lqr
from flexctl.sim.comparison import METRIC_INFO, METRICS, compare, metrics, round_metrics
from flexctl.sim.results import SimulationResult

PAPER_END = (0.768, 0.384)


@pytest.fixture(scope="module")
def arm():
    return FlexibleArm(ArmParameters(n_elements=(3, 3)))


@pytest.fixture(scope="module")
def comparison(arm):
    pd = PD.from_rigid_spec(arm, 2 * np.pi * 2.0, 0.7)
    weights = LQRWeights(tip_error=0.01, joint_angle=0.1, deflection=0.01, joint_rate=1.0,
                         torque=0.05)
    lqr = design_lqr(arm, weights).controller(feedforward="rigid")
    man = Maneuver(end=PAPER_END, duration=1.0, profile="quintic")
    return compare(arm, {"pd": pd, "lqr": lqr}, man, 2.0, 2e-3)


def test_lqr_leaves_less_residual_vibration_at_comparable_torque(comparison):
    tab = comparison.table
    pd, lqr = tab.loc["pd"], tab.loc["lqr"]
    ratio = lqr.peak_tau1_Nm / pd.peak_tau1_Nm
    assert 0.7 <= ratio <= 1.3, f"peak torque ratio {ratio:.2f}"
    assert lqr.residual_tip_rms_m < 0.3 * pd.residual_tip_rms_m
    assert lqr.residual_tip_peak_m < 0.5 * pd.residual_tip_peak_m


def test_lqr_wins_also_with_a_torque_limit_below_the_pd_peak(arm, comparison):
    limit = 0.6 * comparison.table.loc["pd", "peak_tau1_Nm"]
    lqr = design_lqr(arm).controller(feedforward="rigid")
    c = compare(arm, {"lqr_limited": lqr}, comparison.maneuver, 2.0, 2e-3, torque_limit=limit)
    row = c.table.loc["lqr_limited"]
    assert row.peak_tau1_Nm == pytest.approx(limit)  # the limit is active
    assert row.residual_tip_rms_m < 0.5 * comparison.table.loc["pd", "residual_tip_rms_m"]


def test_table_columns_and_metric_values(comparison):
    tab = comparison.table
    assert list(tab.columns) == [*METRICS, "bounded", "diverged"]
    assert list(tab.index) == ["pd", "lqr"]
    assert tab.bounded.all() and not tab.diverged.any() and comparison.unbounded == {}
    assert tab.index.name == "controller"
    r = comparison.results["pd"]
    after = r.t >= 1.0
    assert tab.loc["pd", "peak_tip_deflection_m"] == pytest.approx(
        np.abs(r.tip_deflection).max())
    # the residual RMS is a time average over [1 s, 2 s] (trapezoidal), near the sample mean
    d = r.tip_deflection[after]
    assert tab.loc["pd", "residual_tip_rms_m"] == pytest.approx(
        np.sqrt(np.trapezoid(d**2, r.t[after]) / 1.0), rel=1e-12)
    assert tab.loc["pd", "residual_tip_rms_m"] == pytest.approx(np.sqrt(np.mean(d**2)), rel=5e-3)
    assert tab.loc["pd", "residual_tip_peak_m"] == np.abs(r.tip_deflection[after]).max()
    assert tab.loc["pd", "peak_tau1_Nm"] == pytest.approx(np.abs(r.tau[:, 0]).max())
    assert tab.loc["pd", "control_effort_N2m2s"] == pytest.approx(
        np.trapezoid(np.sum(r.tau**2, axis=1), r.t))
    # the tip settles to 1 mm after the maneuver: inside from then on, outside just before
    target = r.arm.rigid_tip_position(*PAPER_END)
    for name in tab.index:
        res, ts = comparison.results[name], tab.loc[name, "settling_time_s"]
        err = np.linalg.norm(res.tip - target, axis=1)
        k = int(np.argmin(np.abs(res.t - (1.0 + ts))))
        assert np.all(err[k:] <= 1e-3) and (ts == 0 or err[k - 1] > 1e-3)
    assert tab.loc["lqr", "settling_time_s"] < tab.loc["pd", "settling_time_s"]
    for col in ("phi_overshoot_pct", "beta_overshoot_pct", "tip_overshoot_pct"):
        assert np.all(tab[col] >= 0) and tab.loc["lqr", col] < tab.loc["pd", col]
    assert np.all(tab.control_energy_J > 0)
    assert "peak_torque_Nm" not in tab.columns  # peak_tau1_Nm and peak_tau2_Nm say it


def test_energy_is_the_motor_work(arm):
    # a pure hub rotation at constant rate against a constant torque: work = tau * angle
    from flexctl.sim.results import SimulationResult

    t = np.linspace(0.0, 1.0, 101)
    x = np.zeros((t.size, arm.n_x))
    x[:, arm.i_phi], x[:, arm.i_beta] = 0.5 * t, 0.8 * t
    x[:, arm.n_q + arm.i_phi], x[:, arm.n_q + arm.i_beta] = 0.5, 0.8
    tau = np.tile([0.2, 0.05], (t.size, 1))  # motor 2 turns at dgamma = 0.8 - 0.5 rad/s
    r = SimulationResult(t=t, x=x, tau=tau, theta_ref=x[:, [arm.i_phi, arm.i_beta]],
                         xc=np.zeros((t.size, 0)), arm=arm, controller=PD(),
                         maneuver=Maneuver(end=(0.5, 0.8), duration=0.5))
    assert metrics(r)["control_energy_J"] == pytest.approx(0.2 * 0.5 + 0.05 * 0.3)


def test_figure_overlays_every_controller(comparison):
    fig = comparison.figure()
    axes = fig.axes
    assert len(axes) == 4
    assert "(rad)" in axes[0].get_ylabel() and "(mm)" in axes[1].get_ylabel()
    assert "(N m)" in axes[2].get_ylabel() and "(s)" in axes[3].get_xlabel()
    assert len(axes[1].lines) >= 2


def test_bad_arguments(arm):
    man = Maneuver(duration=1.0)
    with pytest.raises(ParameterError, match="t_final"):
        compare(arm, [PD()], man, 0.5)
    with pytest.raises(ParameterError, match="residual window 1 s"):
        compare(arm, [PD()], man, 1.9)  # the window [1 s, 2 s] is not covered
    with pytest.raises(ParameterError, match="settle_band"):
        compare(arm, [PD()], man, 2.0, settle_band=0.0)
    with pytest.raises(ParameterError, match="empty"):
        compare(arm, {}, man, 2.0)
    with pytest.raises(ParameterError, match="Controller"):
        compare(arm, {"x": "pd"}, man, 2.0)


def test_every_controller_kind_runs_through_one_path(arm, comparison):
    from flexctl.design.lqg import design_lqg
    from flexctl.model.linearization import linearize

    Ts = 0.002
    dd = design_lqr(arm, sample_time=Ts)
    lqg = design_lqg(linearize(arm), dd.K, method="luenberger", sample_time=Ts)
    c = compare(arm, [dd.controller(feedforward="rigid"), lqg], comparison.maneuver, 2.0, 5e-4)
    tab = c.table
    assert list(tab.index) == ["lqr", "lqg"]
    for name in tab.index:
        r = c.results[name]
        assert r.controller.sample_time == Ts
        assert abs(r.phi[-1] - PAPER_END[0]) < 5e-3 and abs(r.beta[-1] - PAPER_END[1]) < 5e-3
        # zero-order hold: four outputs per sample share one torque, the next sample changes it
        k = int(np.argmin(np.abs(r.t - 0.5)))
        assert np.all(r.tau[k : k + 4] == r.tau[k]) and np.any(r.tau[k + 4] != r.tau[k])
    # the estimator sees only the hub encoders and still beats the PD's residual vibration
    assert tab.loc["lqg", "residual_tip_rms_m"] < comparison.table.loc["pd", "residual_tip_rms_m"]


def test_compare_refuses_what_is_not_a_maneuver(arm):
    with pytest.raises(ParameterError, match="maneuver must be a Maneuver"):
        compare(arm, [PD()], "paper", 2.0)


def test_metrics_do_not_depend_on_t_final(arm, comparison):
    """The same 1 s maneuver run for 2 s and 3 s: the residual metrics identical (1e-9),
    and every other metric too (a settling time may only turn from nan into a number).

    Compiled path (the PD here), and scipy's on a short case (PD forced onto it).
    """
    man, pd = comparison.maneuver, comparison.results["pd"].controller
    long = compare(arm, {"pd": pd}, man, 3.0, 2e-3)
    small = FlexibleArm(ArmParameters(n_elements=(2, 2)))
    quick = Maneuver(end=PAPER_END, duration=0.3)
    opts = dict(residual_window=0.3, backend="scipy")
    short_scipy = compare(small, {"pd": pd}, quick, 0.6, 2e-3, **opts)
    long_scipy = compare(small, {"pd": pd}, quick, 0.9, 2e-3, **opts)
    for a, b in ((comparison.table.loc["pd"], long.table.loc["pd"]),
                 (short_scipy.table.loc["pd"], long_scipy.table.loc["pd"])):
        for name in ("residual_tip_rms_m", "residual_tip_peak_m"):
            assert a[name] == pytest.approx(b[name], rel=1e-9, abs=0.0), name
        for name in METRICS:
            if not ("settling" in name and np.isnan(a[name])):
                assert a[name] == pytest.approx(b[name], rel=1e-9, abs=1e-15), name
    assert np.isnan(comparison.table.loc["pd", "beta_settling_time_s"])  # not yet at 2 s
    assert long.table.loc["pd", "beta_settling_time_s"] == pytest.approx(1.084)
    # a run that does not cover the window has no residual numbers, rather than wrong ones
    short = metrics(comparison.results["pd"], residual_window=1.5)
    assert np.isnan(short["residual_tip_rms_m"]) and np.isnan(short["residual_tip_peak_m"])


def _synthetic(arm, phi, beta, t, man):
    x = np.zeros((t.size, arm.n_x))
    x[:, arm.i_phi], x[:, arm.i_beta] = phi, beta
    x[:, arm.n_q + arm.i_phi] = np.gradient(phi, t)
    x[:, arm.n_q + arm.i_beta] = np.gradient(beta, t)
    return SimulationResult(t=t, x=x, tau=np.zeros((t.size, 2)), theta_ref=x[:, [arm.i_phi,
                            arm.i_beta]], xc=np.zeros((t.size, 0)), arm=arm, controller=PD(),
                            maneuver=man)


def test_joint_settling_and_overshoot_in_closed_form(arm):
    # phi = end + 0.05 exp(-(t - 1) / 0.1) after a 1 s motion: inside 1 mrad from
    # 0.1 ln(50) = 0.391 s on, the next sample of the 1 ms grid; beta overshoots by 10 %
    man = Maneuver(end=(0.5, 0.4), duration=1.0)
    t = np.linspace(0.0, 3.0, 3001)
    phi = np.where(t < 1.0, 0.55 * t, 0.5 + 0.05 * np.exp(-(t - 1.0) / 0.1))
    beta = 0.4 * (1.0 + 0.1 * np.sin(np.pi * np.clip(t - 1.0, 0.0, 1.0)))
    m = metrics(_synthetic(arm, phi, beta, t, man), joint_band=1e-3)
    assert m["phi_settling_time_s"] == pytest.approx(np.ceil(1e3 * 0.1 * np.log(50)) / 1e3)
    assert m["phi_overshoot_pct"] == pytest.approx(100 * 0.05 / 0.5)
    assert m["beta_overshoot_pct"] == pytest.approx(10.0, rel=1e-6)
    # beta is back within 1 mrad once 0.04 sin(pi s) < 1e-3, s = 1 - asin(1 / 40) / pi
    assert m["beta_settling_time_s"] == pytest.approx(np.ceil(1e3 * (1 - np.arcsin(1 / 40) / np.pi))
                                                      / 1e3)
    assert m["residual_tip_rms_m"] == 0.0 and m["peak_tip_deflection_m"] == 0.0  # rigid


def test_definitions_and_rounding(comparison):
    assert set(METRIC_INFO) == set(METRICS)
    for name, info in METRIC_INFO.items():  # the unit is in the name, and it is defined
        assert name.endswith({"s": "_s", "%": "_pct", "m": "_m", "N m": "_Nm", "J": "_J",
                              "N^2 m^2 s": "_N2m2s"}[info.unit]) and len(info.definition) > 20
    row = comparison.table.loc["lqr"].to_dict()
    rounded = round_metrics(row)
    assert rounded["residual_tip_rms_m"] == pytest.approx(row["residual_tip_rms_m"], rel=1e-3)
    assert rounded["settling_time_s"] == row["settling_time_s"]  # already on the grid
    v = rounded["peak_tip_deflection_m"]
    assert float(f"{v:.4g}") == v and v != row["peak_tip_deflection_m"]  # 4 significant digits
    text = comparison.to_csv()
    # the settings, then one line per column: the metrics, bounded and diverged
    assert text.count("\n# ") + text.startswith("# ") == 3 + len(METRICS)
    doc = comparison.to_dict()
    assert doc["definitions"]["settle_band_m"] == 1e-3
    assert doc["table"]["lqr"]["residual_tip_rms_m"] == rounded["residual_tip_rms_m"]


def test_a_run_that_diverges_after_the_window_is_marked_and_not_ranked():
    # the LQR designed at (0, 0) loses the Table I arm at (0, 2.5) rad, after the residual
    # window closes: over the window its numbers look better than the PD's
    arm = FlexibleArm()
    lqr = design_lqr(arm, pose=(0.0, 0.0)).controller()
    pd = PD.from_rigid_spec(arm, 2 * np.pi * 2.0, 0.7)
    man = Maneuver(end=(0.0, 2.5), duration=1.0)
    c = compare(arm, {"pd": pd, "lqr": lqr}, man, 4.0, 2e-3)
    window = metrics(c.results["lqr"])
    assert np.isfinite(window["residual_tip_rms_m"])
    assert window["residual_tip_rms_m"] < metrics(c.results["pd"])["residual_tip_rms_m"]
    assert list(c.table.bounded) == [True, False] and list(c.table.diverged) == [False, True]
    assert c.table.loc["lqr", list(METRICS)].isna().all()
    assert np.isfinite(c.table.loc["pd", "residual_tip_rms_m"])
    assert list(c.ranking()) == [c.table.loc["pd", "residual_tip_rms_m"]]
    assert list(c.ranking().index) == ["pd"]
    (why,) = c.unbounded.values()
    assert any("link 1 deflects" in w and "beyond the small-deflection range" in w for w in why)
    doc = c.to_dict()
    assert doc["table"]["lqr"]["bounded"] is False and doc["unbounded"]["lqr"] == list(why)
    assert "# lqr is not bounded: link 1 deflects" in c.to_csv()
    with pytest.raises(ParameterError, match="metric must be a metric column"):
        c.ranking("bounded")


def test_a_fast_move_beyond_the_deflection_range_is_marked_but_keeps_its_metrics():
    # the PD bends the links beyond the small-deflection range during a 0.3 s move, then
    # settles: not bounded (its numbers lose accuracy, no rank), but it did not diverge
    small = FlexibleArm(ArmParameters(n_elements=(2, 2)))
    pd = PD.from_rigid_spec(small, 2 * np.pi * 2.0, 0.7)
    c = compare(small, {"pd": pd}, Maneuver(end=PAPER_END, duration=0.3), 0.9, 2e-3,
                residual_window=0.3)
    assert not c.table.loc["pd", "bounded"] and not c.table.loc["pd", "diverged"]
    assert np.isfinite(c.table.loc["pd", "residual_tip_rms_m"]) and c.ranking().empty
    assert "deflects" in c.unbounded["pd"][0]
