"""The demo's reference designs on an arm with Coulomb friction: designed without it."""

from pathlib import Path

import numpy as np

from flexctl import FlexibleArm, simulate
from flexctl.demo import reference_designs
from flexctl.io.files import load_arm_parameters
from flexctl.paper import paper_maneuver

ARM = Path(__file__).parent.parent / "examples" / "arms" / "quanser_2dsfl_like.toml"


def test_lqg_of_the_friction_arm_keeps_the_tip_bounded():
    arm = FlexibleArm(load_arm_parameters(ARM).replace(n_elements=(2, 2)))
    assert any(arm.params.coulomb_friction)
    lqg = reference_designs(arm, lqg="textbook")["LQG"]
    res = simulate(arm, lqg, paper_maneuver("quintic", duration=0.5), 0.6, 0.02)
    # designed with the friction slope in its model it diverged (0.46 m of tip deflection)
    assert np.abs(res.tip_deflection).max() < 0.01
    np.testing.assert_allclose(res.x[-1, [arm.i_phi, arm.i_beta]], (0.768, 0.384), atol=0.15)
    # the demo's default LQG (the preset certified on the Table I arm) also leaves friction
    # out of its design model, and stays bounded on this arm too
    certified = reference_designs(arm)["LQG"]
    res = simulate(arm, certified, paper_maneuver("quintic", duration=0.5), 0.6, 0.02)
    assert np.abs(res.tip_deflection).max() < 0.02  # 11.9 mm measured
    np.testing.assert_allclose(res.x[-1, [arm.i_phi, arm.i_beta]], (0.768, 0.384), atol=0.15)
