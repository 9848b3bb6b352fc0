"""The tuning panel, headless: sliders move, responses, table and verdict follow, gains save."""

import sys

import numpy as np
import pytest

import flexctl
from flexctl.paper import paper_maneuver
from flexctl.sim.comparison import METRICS

pytest.importorskip("ipywidgets", reason="the tuning panel needs ipywidgets (flexctl[jupyter])")
from flexctl.interactive import tune  # noqa: E402


@pytest.fixture(scope="module")
def panel(tmp_path_factory):
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2),
                                                    structural_damping=(1e-4, 1e-4)))
    return tune(arm, paper_maneuver("quintic", 0.5), t_final=1.5, dt_out=4e-3,
                save_dir=tmp_path_factory.mktemp("gains"))


def _tip(panel, k):
    return np.array(panel.figure.axes[1].get_lines()[k].get_ydata())


def test_sliders_redesign_resimulate_and_redraw(panel):
    before_pd, before_lqr = _tip(panel, 0), _tip(panel, 1)
    lines = panel.figure.axes[1].get_lines()
    lqr_run = panel.comparison.results["LQR"]
    table = panel.table.copy()
    panel.sliders["pd_hz"].value = 3.0
    assert panel.controllers["PD"] == flexctl.PD.from_rigid_spec(panel.arm, 2 * np.pi * 3.0, 0.7)
    assert not np.allclose(_tip(panel, 0), before_pd)          # the PD curve moved ...
    assert np.allclose(_tip(panel, 1), before_lqr)             # ... the LQR's did not:
    assert panel.latency.changed == ("PD",)                    # only the PD was re-run
    assert panel.comparison.results["LQR"] is lqr_run
    assert panel.table.loc["PD", "peak_tip_deflection_m"] != table.loc["PD",
                                                                       "peak_tip_deflection_m"]
    panel.sliders["torque"].value = 0.2                        # cheaper torque: a livelier LQR
    assert not np.allclose(_tip(panel, 1), before_lqr)
    assert panel.latency.changed == ("LQR",)
    # the same line objects, new data: the figure is updated, not rebuilt
    assert all(a is b for a, b in zip(panel.figure.axes[1].get_lines(), lines))
    ylim = panel.figure.axes[1].get_ylim()                     # the limits follow the data
    tip = _tip(panel, 0), _tip(panel, 1)
    assert ylim[0] <= min(t.min() for t in tip) and ylim[1] >= max(t.max() for t in tip)
    assert "PD: stable" in panel._verdict.value and "press analyze" in panel._verdict.value
    assert "<table" in panel._table.value


def test_latency_reports_its_parts(panel):
    panel.sliders["joint_rate"].value = 2.0
    lat = panel.latency
    parts = lat.to_dict()
    assert set(parts) == {"design", "simulate", "analyze", "draw", "render", "total"}
    assert all(v >= 0 for v in parts.values()) and lat.total > 0 and float(lat) == lat.total
    assert sum(v for k, v in parts.items() if k != "total") <= lat.total * (1 + 1e-9)
    assert lat.render == 0.0                                   # headless: nothing rasterised
    assert lat.changed == ("LQR",) and str(lat) in panel._timing.value
    assert "simulate" in panel._timing.value and "redone: LQR" in panel._timing.value


def test_the_table_is_that_of_comparing_every_design_at_once(panel):
    panel.sliders["pd_zeta"].value = 0.9                       # PD re-run, LQR kept
    cmp = flexctl.compare(panel.arm, panel.controllers, panel.comparison.maneuver,
                          panel.comparison.options["t_final"], panel.dt_out)
    assert list(panel.table.index) == ["PD", "LQR"]
    assert np.allclose(panel.table[list(METRICS)].to_numpy(float),
                       cmp.table[list(METRICS)].to_numpy(float), equal_nan=True)
    assert (panel.table.bounded == cmp.table.bounded).all()


def test_shaper_choice_reshapes_the_maneuver(panel):
    panel.sliders["shaper"].value = "zvd"
    assert panel.comparison.maneuver.t_end > 0.5               # a shaper adds delay
    panel.sliders["shaper"].value = "none"
    assert panel.comparison.maneuver.t_end == pytest.approx(0.5)


def test_save_button_writes_a_gains_file_that_loads(panel):
    panel._which.value, panel._file.value = "LQR", "lqr_tuned.json"
    panel._save.click()
    path = panel.save_dir / "lqr_tuned.json"
    assert "saved" in panel._status.value
    loaded = flexctl.load_gains(path)
    assert loaded.controller == panel.controllers["LQR"] and loaded.weights is not None
    panel._file.value = "no_such_folder/x.json"
    panel._save.click()
    assert "not saved" in panel._status.value


def test_check_on_moves_and_verdict_on_request_are_the_loop_analysis(panel):
    panel.sliders["joint_angle"].value = 0.2                   # a new LQR: its verdict dropped
    assert "LQR" not in panel.verdicts
    for name, c in panel.controllers.items():
        an = flexctl.analyze(panel.arm, c, panel.pose)
        check = panel.checks[name]
        assert check["stable"] == an.stable
        assert np.allclose([check["least_damped"]["frequency_hz"],
                            check["least_damped"]["damping"]], an.least_damped, rtol=1e-5)
    panel._analyze.click()                                     # the full verdict, on request
    for name, c in panel.controllers.items():
        assert panel.verdicts[name] == flexctl.analyze(panel.arm, c, panel.pose).summary()
    assert panel.verdicts["LQR"]["stable"] and "input disk margin" in panel._verdict.value
    assert "press analyze" not in panel._verdict.value
    panel.sliders["shaper"].value = "zv"                       # the same designs re-run:
    assert set(panel.verdicts) == {"PD", "LQR"}                # their verdicts stay
    panel.sliders["shaper"].value = "none"
    panel.sliders["pd_hz"].value = 2.5                         # the PD's verdict goes ...
    assert set(panel.verdicts) == {"LQR"}                      # ... the LQR's stays
    with pytest.raises(flexctl.ParameterError, match="design must be one of"):
        panel.analyze("MPC")


def test_lqg_panel_reruns_only_what_the_noise_ratio_changes(tmp_path):
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2),
                                                    structural_damping=(1e-4, 1e-4)))
    p = tune(arm, paper_maneuver("quintic", 0.5), designs=("lqr", "lqg"), t_final=1.5,
             dt_out=4e-3, save_dir=tmp_path)
    lqr_run, lqg_run = p.comparison.results["LQR"], p.comparison.results["LQG"]
    p.sliders["noise_ratio"].value = 1e4
    assert p.latency.changed == ("LQG",) and p.comparison.results["LQR"] is lqr_run
    assert not np.allclose(p.comparison.results["LQG"].tip, lqg_run.tip)
    an = flexctl.analyze(arm, p.controllers["LQG"], p.pose)
    assert p.checks["LQG"]["stable"] == an.stable
    assert np.allclose(list(p.checks["LQG"]["least_damped"].values()), an.least_damped,
                       rtol=1e-5)
    p.sliders["shaper"].value = "zv"                           # a new maneuver: both re-run
    assert p.latency.changed == ("LQR", "LQG")


def test_without_ipywidgets_the_message_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ipywidgets", None)
    with pytest.raises(ImportError, match=r"pip install 'flexctl\[jupyter\]'"):
        tune(flexctl.FlexibleArm(), paper_maneuver("quintic", 0.5))


def test_headless_updates_print_nothing_and_torques_have_their_own_axes(panel, capfd):
    panel.sliders["pd_zeta"].value = 0.8
    out = capfd.readouterr().out
    assert "Figure(" not in out and "\x1b[2K" not in out, repr(out[:80])
    axes = panel.figure.axes
    assert len(axes) == 4 and "tau1" in axes[2].get_ylabel() and "tau2" in axes[3].get_ylabel()
    assert "on quintic 0.5 s move" in axes[0].get_title()


def test_certify_button_checks_the_chosen_design_and_saves_its_certificate(panel):
    cert = panel.certify("LQR")
    # the same verdict as flexctl.certify over the corners (continuous law: no delay items)
    again = flexctl.certify(panel.arm, panel.controllers["LQR"], flexctl.Uncertainty.from_dict(
        {**flexctl.DEFAULT_UNCERTAINTY.to_dict(), "delay_samples": [0, 0]}),
        flexctl.Requirements(disk_margin=0.3), n_per_range=2, refine=False)
    assert cert.verdict == again.verdict and len(cert.table) == len(again.table) == 8 * 5
    assert "LQR:" in panel._cert.value and cert.verdict in panel._cert.value
    path = panel.save("certified.json", "LQR")
    assert flexctl.load_gains(path).certificate["verdict"] == cert.verdict
    panel.sliders["torque"].value = panel.sliders["torque"].value * 2  # a new design
    assert panel.certificates == {} and panel._cert.value == ""
    with pytest.raises(flexctl.ParameterError, match="design must be one of"):
        panel.certify("MPC")


def test_robust_design_is_the_demos_certified_law_and_no_slider_moves_it(tmp_path):
    pytest.importorskip("slycot", reason="the H-infinity synthesis needs slycot "
                                         "(flexctl[robust])")
    from flexctl.demo import robust_design

    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2),
                                                    structural_damping=(1e-4, 1e-4)))
    p = tune(arm, paper_maneuver("quintic", 0.5), designs=("lqr", "robust"), t_final=1.5,
             dt_out=4e-3, save_dir=tmp_path)
    law = p.controllers["ROBUST"]
    want = robust_design(arm, sample_time=p.sample_time)
    for a, b in zip(law.matrices, want.matrices):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    assert p.checks["ROBUST"]["stable"] == flexctl.analyze(arm, law, p.pose).stable
    run = p.comparison.results["ROBUST"]
    p.sliders["torque"].value = p.sliders["torque"].value * 2  # an LQR slider: not this one
    assert p.latency.changed == ("LQR",) and p.controllers["ROBUST"] is law
    assert p.comparison.results["ROBUST"] is run
    p.sliders["shaper"].value = "zv"  # a new maneuver re-runs it
    assert "ROBUST" in p.latency.changed
    assert flexctl.load_gains(p.save("robust.json", "ROBUST")).kind == "lti"


def test_with_ipympl_the_figure_is_a_live_canvas_widget_in_the_panel(panel):
    pytest.importorskip("ipympl", reason="the live canvas needs ipympl (flexctl[jupyter])")
    assert panel.live_canvas and panel.figure.canvas in panel.widget.children
    panel.sliders["pd_hz"].value = 2.2
    assert panel.latency.render == 0.0  # the canvas draws after the move, not in it
    assert len(panel.figure.axes) == 4 and panel.figure.axes[0].get_lines()


def test_without_ipympl_the_figure_is_shown_as_a_png(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ipympl.backend_nbagg", None)  # as if not installed
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    p = tune(arm, paper_maneuver("quintic", 0.5), designs=("pd",), t_final=1.0, dt_out=4e-3,
             save_dir=tmp_path)
    assert not p.live_canvas and p._plot_out in p.widget.children
    assert p.figure.canvas not in p.widget.children


def test_loop_check_of_a_gain_schedule_is_analyze_at_the_pose():
    # loop_check freezes a schedule at the pose as analyze does (it refused one before)
    from flexctl.interactive import loop_check

    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    c = flexctl.design_lqr(arm, schedule=(0.0, 0.6, 1.2), sample_time=2e-3).controller()
    for pose in ((0.0, 0.3), (0.2, 1.1)):
        got = loop_check(arm, c, pose)
        an = flexctl.analyze(arm, c, pose=pose).summary()
        assert got["stable"] == an["stable"]
        assert got["least_damped"]["frequency_hz"] == pytest.approx(
            an["least_damped"]["frequency_hz"], rel=1e-5)
        assert got["least_damped"]["damping"] == pytest.approx(
            an["least_damped"]["damping"], rel=1e-5, abs=1e-9)


def test_the_panels_lqg_starts_as_the_certified_lqg(tmp_path):
    # its sliders start at CERTIFIED_LQG: the same law as flexctl.certified_lqg, and the
    # certify button finds it robust over the default set's corners on the Table I arm
    arm = flexctl.FlexibleArm()
    p = tune(arm, paper_maneuver("quintic", 1.0), designs=("lqg",), t_final=2.0,
             dt_out=4e-3, save_dir=tmp_path)
    lqg, want = p.controllers["LQG"], flexctl.certified_lqg(arm, p.pose)
    np.testing.assert_allclose(lqg.K, want.K, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(lqg.observer.L, want.observer.L, rtol=1e-9, atol=1e-12)
    assert lqg.feedforward == "rigid"
    cert = p.certify("LQG")
    assert cert.verdict == "robust" and cert.worst["disk_margin"]["disk_margin"] >= 0.3
    assert p.comparison.table.loc["LQG", "residual_tip_rms_m"] < 0.3e-3
    p.sliders["lqg_torque"].value = 0.05  # the LQG's own regulator slider moves only it
    assert p.latency.changed == ("LQG",) and p.certificates == {}
