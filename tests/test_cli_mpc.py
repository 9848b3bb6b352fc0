"""The command line for the MPC: design, the gains file, a simulation from it."""

import json

import numpy as np
import pytest

from flexctl import MPCController, load_gains
from flexctl.cli import main

pytest.importorskip("daqp")


def test_design_mpc_then_simulate_with_it(tmp_path, capsys):
    out = tmp_path / "mpc.json"
    argv = ["design", "mpc", "--elements", "2", "--torque-limit", "0.03", "--rate-limit", "5",
            "--out", str(out), "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    c = load_gains(out).controller
    assert isinstance(c, MPCController) and doc["hold"] == list(c.hold)
    assert doc["horizon"] == c.horizon == 20 and doc["prediction_s"] == pytest.approx(0.512)
    assert doc["torque_limit"] == [0.03, 0.03] and doc["rate_limit"] == [5.0, 5.0]
    assert doc["stability_of"].startswith("the unconstrained law")
    np.testing.assert_allclose(doc["K"], c.K_full)
    argv = ["simulate", "--elements", "2", "--profile", "step", "--t-final", "0.1",
            "--dt-out", "0.002", "--gains", str(out), "--json"]
    assert main(argv) == 0
    run = json.loads(capsys.readouterr().out)
    assert run["controller"] == "mpc"


def test_design_mpc_refuses_a_short_lookahead(capsys):
    assert main(["design", "mpc", "--elements", "2", "--horizon", "5"]) != 0
    assert "--hold lookahead has 20 moves" in capsys.readouterr().err


def test_plan_then_track(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    argv = ["plan", "--elements", "2", "--simulate", "--settle", "0.2", "--out", str(out),
            "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["rigid_minimum_time_s"] <= doc["duration_s"] <= 1.2 * doc["rigid_minimum_time_s"]
    assert doc["tracked_tip_error_after_end_m"] <= 1e-3
    table = np.loadtxt(out, delimiter=",", skiprows=2)
    assert table.shape == (round(doc["duration_s"] / 2e-3), 5)
    assert np.all(np.abs(table[:, 1:3]) <= 0.9 * 0.03 + 1e-15)
