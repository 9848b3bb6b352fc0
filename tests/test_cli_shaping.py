"""The command line for shapers and scheduled LQR: design, files, simulate --shaper, compare."""

import json

import numpy as np
import pytest

from flexctl import load_gains, shaper
from flexctl.cli import SHAPER_KINDS, main
from flexctl.design.shaping import KINDS
from flexctl.io.shapers import load_shaper, save_shaper


def test_cli_kinds_are_the_modules():
    assert SHAPER_KINDS == KINDS


def test_design_shaper_then_simulate_with_it(tmp_path, capsys):
    out = tmp_path / "zvd.json"
    argv = ["design", "shaper", "--elements", "2", "--pose", "0,0", "--kind", "zvd",
            "--closed-loop", "pd", "--out", str(out), "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    s = load_shaper(out)
    assert doc["frequencies_hz"] == list(s.frequencies_hz) and s.kind == "zvd"
    assert s.duration == pytest.approx(doc["duration_s"]) and s.metadata["modes"] == "closed_loop"
    argv = ["simulate", "--elements", "2", "--profile", "quintic", "--duration", "0.5",
            "--t-final", "1.5", "--dt-out", "0.01", "--shaper", str(out), "--json"]
    assert main(argv) == 0
    run = json.loads(capsys.readouterr().out)
    assert run["shaper_delay_s"] == pytest.approx(s.duration)
    assert run["final_phi_rad"] == pytest.approx(0.768, abs=0.01)
    # too short a run for the shaped move: one line, non-zero
    argv[argv.index("1.5")] = "0.6"
    assert main(argv) == 1
    assert "shaped move" in capsys.readouterr().err


def test_design_robust_shaper_over_a_range(capsys):
    argv = ["design", "shaper", "--elements", "2", "--pose", "0,0", "--to", "0,2.5",
            "--kind", "ei", "--closed-loop", "pd", "--max-damping", "0.5", "--poses", "4",
            "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    lo, hi = doc["band_hz"]
    assert lo < doc["frequencies_hz"][0] < hi and doc["shaper_kind"] == "ei"


def test_design_scheduled_lqr_file(tmp_path, capsys):
    out = tmp_path / "sched.json"
    argv = ["design", "lqr", "--elements", "2", "--schedule", "3", "--schedule-range=0,2.5",
            "--feedforward", "none", "--out", str(out), "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["stable_over_span"] and doc["schedule_rad"] == [0.0, 1.25, 2.5]
    assert doc["unstable_ranges_rad"] == []
    gf = load_gains(out)
    assert gf.kind == "lqr_scheduled"
    np.testing.assert_array_equal(gf.controller.points, [0.0, 1.25, 2.5])
    assert main(["design", "pd", "--schedule", "3"]) == 2  # an lqr option only
    assert "--schedule" in capsys.readouterr().err


def test_shaper_file_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"kind": "shaper"}')
    assert main(["simulate", "--shaper", str(bad)]) == 1
    err = capsys.readouterr().err
    assert str(bad) in err and len(err.strip().splitlines()) == 1
    good = save_shaper(tmp_path / "s.json", shaper("zv", 2.0))
    doc = json.loads(good.read_text())
    doc["shaper"]["amplitudes"] = [0.5, 0.6]
    bad.write_text(json.dumps(doc))
    assert main(["simulate", "--shaper", str(bad)]) == 1
    assert "sum to 1" in capsys.readouterr().err


def test_design_shaper_says_when_nothing_rings(tmp_path, capsys):
    lqr = tmp_path / "lqr.json"
    # a static state feedback (a rigid feedforward would make the law time-varying)
    assert main(["design", "lqr", "--feedforward", "none", "--out", str(lqr)]) == 0
    capsys.readouterr()
    argv = ["design", "shaper", "--closed-loop", str(lqr), "--pose", "0.768,0.384"]
    assert main(argv + ["--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["rings"] is False and doc["duration_s"] == 0.0 and doc["amplitudes"] == [1.0]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert text.startswith("No shaper: no closed-loop mode of the reference-to-tip response "
                           "rings at pose (0.768, 0.384) (damping ratio below 0.5")


def test_compare_shaping_sees_the_fixed_lqr_diverge_and_shapes_only_what_rings(capsys):
    """The issue's case: the LQR designed at the start pose diverges after its residual
    window; the PD's ringing mode is shaped, the scheduled LQR has none to shape."""
    assert main(["compare", "--shaping", "--end", "0,2.5", "--quiet", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    table = doc["table"]
    assert table["LQR"]["diverged"] is True and table["LQR"]["residual_tip_rms_m"] is None
    assert all(not table[k]["diverged"] for k in table if k != "LQR")
    assert any("link 1 deflects" in w for w in doc["unbounded"]["LQR"])
    assert doc["stability"]["LQR"]["stable"] is False and doc["stability"]["LQR"]["worst"] == \
        "end"
    assert table["PD + ZVD"]["residual_tip_rms_m"] < 0.1 * table["PD"]["residual_tip_rms_m"]
    assert table["LQR scheduled + ZVD"]["shaper_delay_s"] == 0.0
    assert doc["notes"] == ["LQR scheduled + ZVD: no mode rings (damping ratio below 0.5 in "
                            "the reference-to-tip response), so no shaper: the unshaped move"]
