import numpy as np
import pytest

from flexctl import ArmParameters, FlexibleArm, plots
from flexctl.paper import (
    dominant_frequency,
    paper_maneuver,
    paper_pd,
    run_paper_maneuver,
    summarize,
)


def test_reference_pd_gains_are_two_hertz_rigid_design():
    pd = paper_pd(FlexibleArm())
    np.testing.assert_allclose(pd.kp, (1.754, 0.1908), rtol=1e-3)
    np.testing.assert_allclose(pd.kd, (0.1954, 0.02125), rtol=1e-3)


def test_dominant_frequency_of_a_known_signal():
    t = np.arange(0, 2, 1e-3)
    y = 0.3 + np.sin(2 * np.pi * 7.3 * t) + 0.1 * np.sin(2 * np.pi * 40 * t)
    assert dominant_frequency(t, y) == pytest.approx(7.3, abs=0.05)
    assert np.isnan(dominant_frequency(t, np.ones_like(t)))


@pytest.fixture(scope="module")
def paper_run():
    # a coarser arm than Table I's 4 elements keeps the suite fast; same maneuver and PD
    return run_paper_maneuver(FlexibleArm(ArmParameters(n_elements=(2, 2))), dt_out=2e-3)


def test_paper_maneuver_runs_and_shows_flexibility(paper_run):
    s = summarize(paper_run)
    assert s.final_phi == pytest.approx(0.768, abs=0.01)
    assert s.final_beta == pytest.approx(0.384, abs=0.01)
    # the step excites the links: centimetres of deflection that decay under the PD
    assert 0.01 < s.peak_tip_deflection < 0.2
    assert s.residual_tip_peak < 0.3 * s.peak_tip_deflection
    assert 0.1 < s.residual_frequency_hz < 50
    assert "peak tip deflection" in str(s)
    assert paper_maneuver().profile == "step"


def test_paper_figures_are_written(paper_run, tmp_path):
    for name, fig in {
        "fig3_tip_vibrations": plots.plot_deflections(paper_run),
        "fig4_joint_angles": plots.plot_joint_angles(paper_run),
        "torques": plots.plot_torques(paper_run),
        "arm_shapes": plots.plot_arm_shapes(paper_run, [0, 0.05, 0.3, 1.5], exaggeration=2),
    }.items():
        ax = fig.axes[0]
        assert ax.get_xlabel() and ax.get_ylabel()
        plots.save_figure(fig, tmp_path / f"{name}.png")
        assert (tmp_path / f"{name}.png").stat().st_size > 5000
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "arm_shapes.png", "fig3_tip_vibrations.png", "fig4_joint_angles.png", "torques.png"]
