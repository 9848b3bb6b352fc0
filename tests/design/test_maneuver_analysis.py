"""The linear closed loop at every pose a maneuver passes through."""

import numpy as np
import pytest

import flexctl as fc
from flexctl import Maneuver, ParameterError
from flexctl.design.lqr import design_lqr
from flexctl.design.maneuver_analysis import analyze_maneuver, maneuver_poses
from flexctl.sim.maneuver import ShapedManeuver


def test_poses_are_the_ends_and_the_largest_relative_angle():
    man = Maneuver(start=(0.2, 0.1), end=(0.768, 0.384))
    assert maneuver_poses(man) == {"start": (0.2, 0.1), "end": (0.768, 0.384)}
    # a shaper with a negative impulse carries the elbow past its end and back
    shaped = ShapedManeuver(start=(0.0, 0.0), end=(0.0, 1.0), duration=1.0,
                            impulse_times=(0.0, 0.5), impulse_amplitudes=(1.5, -0.5))
    poses = maneuver_poses(shaped)
    t = np.linspace(shaped.t_start, shaped.t_end, 2001)
    theta = shaped(t)[0]
    widest = np.max(np.abs(theta[:, 1] - theta[:, 0]))
    assert widest > 1.3
    assert poses["largest relative angle"][1] == pytest.approx(widest, rel=1e-4)
    with pytest.raises(ParameterError, match="maneuver must be a Maneuver"):
        maneuver_poses((0, 1))
    with pytest.raises(ParameterError, match="samples must be an integer >= 2"):
        maneuver_poses(man, samples=1)


def test_the_verdict_sees_the_end_pose_where_a_fixed_lqr_is_lost():
    arm = fc.FlexibleArm()
    lqr = design_lqr(arm, pose=(0.0, 0.0)).controller()
    man = Maneuver(end=(0.0, 2.5))
    ma = analyze_maneuver(arm, lqr, man)
    assert ma.analyses["start"].stable and not ma.analyses["end"].stable
    assert not ma.stable and ma.worst == "end"
    assert ma.verdict.startswith("NOT stable at 1 of the 2 poses the maneuver passes through "
                                 "(end)")
    assert "sensitivity peak " not in ma.verdict.replace("sensitivity peaks and margins", "")
    doc = ma.summary()
    assert doc["stable"] is False and doc["poses"]["end"]["pose"] == [0.0, 2.5]
    # the same weights scheduled over the move keep every pose stable; each pose is
    # analysed with the gain the schedule has there
    sched = design_lqr(arm, schedule=np.linspace(0.0, 2.5, 4)).controller()
    ms = analyze_maneuver(arm, sched, man)
    assert ms.stable and ms.verdict.startswith("linear closed loop stable at all 2 poses")
    assert "approached at high frequency" in ms.verdict  # S_i -> I: no megahertz peak
