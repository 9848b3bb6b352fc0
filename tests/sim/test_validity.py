"""The model-validity guard: runs that leave the small-deflection range say so."""

import json

import numpy as np
import pytest

from flexctl import PD, ArmParameters, FlexibleArm, Maneuver, simulate
from flexctl.cli import main
from flexctl.sim.results import SMALL_DEFLECTION_LIMIT, SimulationResult, validity_warnings


@pytest.fixture(scope="module")
def arm():
    return FlexibleArm(ArmParameters(n_elements=(2, 2)))


@pytest.mark.parametrize("backend", ["compiled", "scipy"])
def test_absurd_maneuver_returns_with_a_warning(arm, backend):
    r = simulate(arm, PD(), Maneuver(end=(500.0, 0.0), profile="step"), 0.05, 1e-3,
                 backend=backend)
    assert r.success and r.t[-1] == pytest.approx(0.05)  # it still returns
    assert any("link 1 deflects" in w and "small-deflection range" in w for w in r.warnings)


def test_ordinary_maneuver_has_no_warning(arm):
    r = simulate(arm, PD(), Maneuver(end=(0.768, 0.384), duration=1.0), 1.1, 1e-3)
    assert r.warnings == ()
    assert np.abs(r.q[:, : arm.n]).max() < 0.5 * SMALL_DEFLECTION_LIMIT * arm.l1


def test_threshold_is_a_tenth_of_each_link(arm):
    assert SMALL_DEFLECTION_LIMIT == 0.1
    x = np.zeros((3, arm.n_x))
    x[1, arm.n - 1] = SMALL_DEFLECTION_LIMIT * arm.l1  # link 1's tip at the limit: fine
    assert validity_warnings(arm, x) == ()
    x[2, arm.n + arm.m - 1] = 1.01 * SMALL_DEFLECTION_LIMIT * arm.l2  # link 2 just beyond
    (w,) = validity_warnings(arm, x, np.array([0.0, 0.1, 0.2]))
    assert w.startswith("link 2 deflects") and "t = 0.2 s" in w and "10 %" in w
    r = SimulationResult(t=np.arange(3.0), x=x, tau=np.zeros((3, 2)), theta_ref=np.zeros((3, 2)),
                         xc=np.zeros((3, 0)), arm=arm, controller=PD(), maneuver=Maneuver())
    assert len(r.warnings) == 1  # every result checks itself on construction


def test_cli_prints_the_warning_and_still_succeeds(capsys):
    argv = ["simulate", "--elements", "2", "--end", "500,0", "--t-final", "0.05", "--json"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "flexctl simulate: warning: pd: link 1 deflects" in captured.err
    assert any("small-deflection" in w for w in json.loads(captured.out)["warnings"])


def test_deflection_warning_says_when_the_limit_was_first_crossed(arm):
    t = np.linspace(0.0, 1.0, 11)
    x = np.zeros((11, arm.n_x))
    x[:, arm.n - 1] = 0.3 * arm.l1 * np.sin(np.pi * t)  # crosses 10 % at 0.2 s, peaks at 0.5 s
    (w,) = validity_warnings(arm, x, t)
    assert "t = 0.5 s" in w and "first left at t = 0.2 s" in w and "30 %" in w


def test_spin_rate_warning_without_stiffening():
    """A link turning near its first clamped frequency softens toward divergence."""
    arm = FlexibleArm(ArmParameters(n_elements=(3, 2)))
    w1 = 2 * np.pi * arm.clamped_link_frequencies(1, 1)[0]
    t = np.linspace(0.0, 1.0, 11)
    x = np.zeros((11, arm.n_x))
    x[:, arm.n_q + arm.i_phi] = w1 * (t - 0.05)  # 0.7 w1 crossed at 0.75 s, sampled at 0.8 s
    (w,) = validity_warnings(arm, x, t)
    assert w.startswith("link 1 turns") and "first above 0.7" in w and "t = 0.8 s" in w
    x[:, arm.n_q + arm.i_phi] *= 0.69
    assert validity_warnings(arm, x, t) == ()
    stiff = FlexibleArm(arm.params.replace(geometric_stiffening=True))
    x[:, arm.n_q + arm.i_phi] /= 0.69
    assert validity_warnings(stiff, x, t) == ()
