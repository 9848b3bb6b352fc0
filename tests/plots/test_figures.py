"""Figures show what they claim: every curve visible, legends off the data, one unit style."""

import matplotlib.pyplot as plt
import numpy as np
import pytest

import flexctl
from flexctl.paper import paper_maneuver, paper_pd
from flexctl.plots import plot_bode, plot_mode_shapes, plot_pole_zero, plot_root_locus
from flexctl.plots.checks import hidden_lines, labelled_lines, legend_overlaps
from flexctl.plots.modal import plot_frequency_map


@pytest.fixture(scope="module")
def arm():
    return flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))


@pytest.fixture(scope="module")
def comparison(arm):
    # the LQR sampled at 1 ms lies on the continuous one: the case a figure must not hide
    lqr = flexctl.design_lqr(arm, pose=(0.768, 0.384)).controller(feedforward="rigid")
    lqr_1ms = flexctl.design_lqr(arm, pose=(0.768, 0.384), sample_time=1e-3).controller(
        feedforward="rigid")
    return flexctl.compare(arm, {"PD": paper_pd(arm), "LQR": lqr, "LQR 1 ms": lqr_1ms},
                           paper_maneuver("quintic", 1.0), 2.0, 2e-3)


def _labels(fig):
    return [t.get_text() for ax in fig.axes for t in (ax.xaxis.label, ax.yaxis.label)
            if t.get_text()]


def _clean(fig):
    assert not hidden_lines(fig), hidden_lines(fig)
    assert not legend_overlaps(fig), legend_overlaps(fig)
    for text in _labels(fig):
        assert "[" not in text, text  # one unit style: "(rad)"
    plt.close(fig)


def test_the_checks_catch_a_hidden_curve_and_a_legend_on_the_data():
    fig, ax = plt.subplots()
    t = np.linspace(0, 1, 50)
    ax.plot(t, np.sin(t), label="LQR")
    ax.plot(t, np.sin(t) + 1e-6, label="LQG")      # same pixels, solid, same width
    ax.legend(loc="center")
    assert hidden_lines(fig) == [("axes", "LQR", "LQG")]
    assert legend_overlaps(fig) and legend_overlaps(fig)[0][1] > 0
    ax.get_lines()[1].set_linestyle("--")           # dashed on top: the lower shows through
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    assert hidden_lines(fig) == [] and legend_overlaps(fig) == []
    plt.close(fig)


def test_comparison_figure(comparison):
    fig = comparison.figure()
    labels = labelled_lines(fig)
    assert labels.count("phi reference") == 1 and labels.count("beta reference") == 1
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "end of maneuver (1 s)" in legend
    assert "PD, LQR, LQR 1 ms on quintic 1 s move" in fig._suptitle.get_text()
    for name in comparison.results:               # every controller in every panel
        for ax in fig.axes[1:]:
            assert name in [ln.get_label() for ax_ in [ax] for ln in ax_.get_lines()]
    _clean(fig)


def test_modal_figures(arm):
    fig = plot_mode_shapes(arm, 0.0, 0.5, n_modes=4)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("+ shape" in t for t in legend) and any("- shape" in t for t in legend)
    _clean(fig)
    fig = plot_pole_zero(arm, 0.768, 0.384)
    full, zoom = fig.axes[:2]
    assert np.diff(zoom.get_ylim())[0] < 0.5 * np.diff(full.get_ylim())[0]
    _clean(fig)
    fig = plot_bode(arm, 0.768, 0.384, outputs=("phi",), inputs=("tau1",))
    phase = fig.axes[1].get_lines()[0].get_ydata()
    assert np.isnan(phase).any()                    # the undamped jumps are gaps
    assert np.nanmax(np.abs(np.diff(phase))) < 90   # no vertical strokes
    _clean(fig)
    fig = plot_frequency_map(arm, np.linspace(-3, 3, 5), n_modes=2)
    fig.canvas.draw()
    ticks = [t.get_text() for t in fig.axes[0].get_yticklabels(minor=True)
             + fig.axes[0].get_yticklabels()]
    assert ticks and not any("times" in t or "^" in t for t in ticks), ticks
    _clean(fig)


def test_root_locus_shows_its_direction(arm):
    fig = plot_root_locus(flexctl.root_locus(arm, paper_pd(arm), joint=1), f_max=40)
    arrows = [c for c in fig.axes[0].texts if getattr(c, "arrow_patch", None) is not None]
    assert len(arrows) >= 2
    _clean(fig)


def test_a_run_that_is_not_bounded_is_clipped_with_a_note(arm):
    pd = paper_pd(arm)
    lost = flexctl.PD(kp=(30 * pd.kp[0], 30 * pd.kp[1]), kd=(30 * pd.kd[0], 30 * pd.kd[1]),
                      sample_time=0.01)  # a sampled PD far too stiff for its sample time
    cmp = flexctl.compare(arm, {"PD": pd, "stiff PD": lost}, paper_maneuver("quintic", 1.0),
                          2.0, 2e-3)
    assert not cmp.table.loc["stiff PD", "bounded"]
    fig = cmp.figure()
    tip = fig.axes[1]
    peak = 1e3 * np.max(np.abs(cmp.results["PD"].tip_deflection))
    lo, hi = tip.get_ylim()
    assert hi < 2 * peak and lo > -2 * peak  # the bounded run sets the scale
    notes = [t.get_text() for t in tip.texts]
    assert any("stiff PD leaves the axis at" in n for n in notes), notes
    assert "simulated to 2 s" in fig._suptitle.get_text()
    plt.close(fig)


def test_time_response_figures_say_what_was_run(arm):
    res = flexctl.simulate(arm, paper_pd(arm), paper_maneuver("step"), 1.0)
    for plot in (flexctl.plots.plot_deflections, flexctl.plots.plot_joint_angles,
                 flexctl.plots.plot_torques):
        fig = plot(res)
        assert "PD, step (0, 0) -> (0.768, 0.384) rad" in fig.axes[0].get_title()
        _clean(fig)
    fig = flexctl.plots.plot_arm_shapes(res, [0.0, 0.1, 0.5])
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert {"joint 2", "base (joint 1)", "FEM node"} <= set(legend)
    colours = {ln.get_color() for ln in fig.axes[0].get_lines() if ln.get_label().startswith("t =")}
    assert len(colours) == 3
    _clean(fig)


@pytest.mark.parametrize("lo, hi, wanted", [(20.0, 300.0, {"20", "50", "100", "200"}),
                                            (23.0, 65.0, {"25", "30", "40", "50", "60"})])
def test_log_axes_have_enough_plain_tick_labels(lo, hi, wanted):
    from flexctl.plots.modal import plain_log_ticks

    fig, ax = plt.subplots(figsize=(4, 3), layout="constrained")
    ax.plot([0, 1], [lo, hi])
    ax.set_yscale("log")
    plain_log_ticks(ax.yaxis)
    fig.canvas.draw()
    shown = {t.get_text() for minor in (False, True)
             for t, v in zip(ax.yaxis.get_ticklabels(minor=minor),
                             ax.yaxis.get_ticklocs(minor=minor))
             if t.get_text() and lo * 0.9 <= v <= hi * 1.1}
    assert wanted <= shown, shown
    plt.close(fig)


def test_clip_runs_keeps_the_bounded_scale_and_notes_the_lost_run():
    from flexctl.sim.comparison import clip_runs

    fig, ax = plt.subplots()
    t = np.linspace(0.0, 1.0, 101)
    ax.plot(t, np.sin(6 * t), label="PD")
    ax.plot(t, np.exp(8 * t) - 1, label="LQR")
    ax.axvline(0.5)  # in axes coordinates: not data, ignored
    notes = clip_runs(ax, ["LQR"], "mm")
    lo, hi = ax.get_ylim()
    assert -1.4 < lo < -0.9 and 0.9 < hi < 1.4
    assert len(notes) == 1 and notes[0].startswith("LQR leaves the axis at 0.")
    assert np.isnan(ax.get_lines()[1].get_ydata()[-1])       # not drawn beyond the axis
    plt.close(fig)
