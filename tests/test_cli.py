"""The command line, through ``main(argv)``: every command, and the bad-input paths."""

import json
import math
import re
from pathlib import Path

import pytest

from flexctl import ArmParameters, FlexibleArm, analyze, load_gains
from flexctl.cli import main
from flexctl.io.files import load_arm_parameters
from flexctl.paper import paper_pd


def _documentation() -> str:
    """The README and the docs pages it moved its long sections into."""
    root = Path(__file__).parent.parent
    return "\n".join(p.read_text() for p in [root / "README.md",
                                             *sorted((root / "docs").glob("*.md"))])


DEMO_FILES = {
    "fig3_tip_vibrations.png", "fig4_joint_angles.png", "arm_shapes.png", "comparison.png",
    "comparison.csv", "gains_pd.json", "gains_pd_tuned.json", "gains_lqr.json", "gains_lqg.json",
    "gains_hinf.json", "summary.json",
}
DEMO_DESIGNS = {"PD", "PD tuned", "LQR", "LQG", "H-inf"}


def test_quick_start_demo_writes_the_promised_files(tmp_path, capsys):
    """The README's first Quick start line, `flexctl demo`, as Python (install is CI's job)."""
    out = tmp_path / "flexctl-out"
    assert main(["demo", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == DEMO_FILES
    printed = capsys.readouterr()
    assert "residual_tip_rms_m" in printed.out and str(out.resolve()) in printed.out
    assert "[flexctl demo]" in printed.err  # progress feedback
    warning = "flexctl demo: warning: the paper's maneuver: link 1 deflects by 0.0513 m (17.1 %"
    assert warning in printed.err  # the paper's step leaves the small-deflection range
    readme_text = " ".join(_documentation().split())
    assert "(17.1 % of link 1's length, beyond the small-deflection range" in readme_text
    summary = json.loads((out / "summary.json").read_text())
    table = summary["comparison"]
    assert set(table) == DEMO_DESIGNS
    residual = {k: v["residual_tip_rms_m"] for k, v in table.items()}
    assert residual["LQR"] < residual["PD tuned"] < residual["PD"]
    # as the README says: the LQR, then the LQG and H-inf (the encoders only), then the PDs
    assert residual["LQR"] < residual["LQG"] < residual["H-inf"] < residual["PD tuned"]
    units = ("_m", "_rad", "_Nm", "_hz")
    assert all(k.endswith(units) for k in summary["paper_maneuver"]), summary["paper_maneuver"]
    assert set(summary["metric_definitions"]["metrics"]) == set(table["LQR"])
    # the CSV says what its columns mean, then holds the same rounded numbers
    csv_text = (out / "comparison.csv").read_text()
    header = [line for line in csv_text.splitlines() if line.startswith("#")]
    assert len(header) == 1 + len(table["LQR"]) and "residual_window = 1 s" in header[0]
    import pandas as pd

    frame = pd.read_csv(out / "comparison.csv", comment="#", index_col=0)
    assert frame.loc["LQR", "residual_tip_rms_m"] == residual["LQR"]
    for kind in ("pd", "lqr", "lqg"):
        assert load_gains(out / f"gains_{kind}.json").kind == kind
    # the numbers the README's pages state about this comparison are this run's
    readme = _documentation()
    said = re.search(r"the LQR leaves ([\d.]+) mm RMS residual.*?against the PD's ([\d.]+) mm "
                     r"\(([\d.]+) mm once tuned.*?with (\d+) % less peak torque.*?leaves\s+"
                     r"([\d.]+) mm\. The LQR's tip settles within 1 mm of its target ([\d.]+) s "
                     r"after the reference stops,\s+the PD's after ([\d.]+) s", readme, re.S)
    assert said is not None
    hinf = f"The H-infinity law on the same two encoders leaves {1e3 * residual['H-inf']:.2f} mm."
    assert hinf in " ".join(readme.split()), hinf
    h = table["H-inf"]  # its tracking with the computed-torque feedforward, as the docs say
    said_hinf = (f"beta overshoots its travel by {h['beta_overshoot_pct']:.1f} % and phi by "
                 f"{h['phi_overshoot_pct']:.1f} %; phi is within 1 mrad "
                 f"{h['phi_settling_time_s']:.3f} s after the reference stops, beta "
                 f"{h['beta_settling_time_s']:.3f} s after it, the tip within 1 mm "
                 f"{h['settling_time_s']:.3f} s after it; the residual tip RMS is "
                 f"{1e3 * residual['H-inf']:.2f} mm")
    assert said_hinf in " ".join(readme.split()), said_hinf
    assert load_gains(out / "gains_hinf.json").controller.feedforward == "rigid"
    lqr, pd_ = table["LQR"], table["PD"]
    assert said.groups() == (
        f"{1e3 * residual['LQR']:.2f}", f"{1e3 * residual['PD']:.2f}",
        f"{1e3 * residual['PD tuned']:.2f}",
        f"{100 * (1 - lqr['peak_tau1_Nm'] / pd_['peak_tau1_Nm']):.0f}",
        f"{1e3 * residual['LQG']:.2f}", f"{lqr['settling_time_s']:.3f}",
        f"{pd_['settling_time_s']:.3f}")
    # every exported design carries its linear closed-loop verdict, and stdout states it
    verdicts = {name: load_gains(out / f"gains_{name}.json").stability
                for name in ("pd", "pd_tuned", "lqr", "lqg")}
    assert verdicts["pd"]["verdict"] == "unstable"  # the beta PD on the undamped arm
    assert verdicts["pd"]["least_damped"]["damping"] < 0  # ~325 Hz grows
    assert verdicts["lqr"]["verdict"] == "stable"
    # the certified LQG on the exactly undamped arm, outside its set: said, not hidden (below)
    assert verdicts["lqg"]["verdict"] == "unstable"
    assert all(v["pose"] == [0.768, 0.384] for v in verdicts.values())
    growth = {k: -v["least_damped"]["damping"] * 2 * math.pi * v["least_damped"]["frequency_hz"]
              for k, v in verdicts.items() if k.startswith("pd")}
    assert (round(growth["pd"], 1), round(growth["pd_tuned"], 1)) == (0.9, 1.2)  # README
    damped = FlexibleArm(ArmParameters(structural_damping=(1e-4, 1e-4)))  # the notebooks' arm
    for name in ("pd", "pd_tuned"):
        assert analyze(damped, load_gains(out / f"gains_{name}.json").controller,
                       (0.768, 0.384)).stable
    for name, v in (("PD", verdicts["pd"]), ("LQR", verdicts["lqr"])):
        state = "is stable" if v["verdict"] == "stable" else "is NOT stable"
        assert any(line.strip().startswith(f"{name}: linear closed loop") and state in line
                   for line in printed.out.splitlines())
    # the output-feedback laws over the default set: both robust, and both files carry the
    # certificate stdout states
    certs = {name: load_gains(out / f"gains_{name}.json").certificate for name in ("lqg", "hinf")}
    for name, key in (("lqg", "LQG"), ("hinf", "H-inf")):
        assert certs[name]["verdict"] == "robust"
        assert certs[name]["worst"]["disk_margin"]["disk_margin"] >= 0.3
        assert summary["certificates"][key]["verdict"] == "robust"
    assert load_gains(out / "gains_lqg.json").controller.feedforward == "rigid"
    lines = printed.out.splitlines()
    for name in ("LQG", "H-inf"):
        assert any(line.strip().startswith(f"{name}: The controller is robust") for line in lines)
    # the nominal arm is undamped, outside the certified range: said, not hidden
    for name in ("LQG", "H-inf"):
        assert f"the {name} law is certified over structural damping from 0.0001 s" in printed.out


def test_demo_json_on_a_small_arm(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--elements", "2", "--json", "--quiet"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert set(doc["table"]) == DEMO_DESIGNS
    # quiet: no progress; warnings are not progress (the paper's step bends link 1 by 17 %)
    lines = captured.err.splitlines()
    assert lines and all(line.startswith("flexctl demo: warning: ") for line in lines)


@pytest.mark.parametrize("command", ["demo", "simulate", "design", "compare", "modes",
                                     "export-c", None])
def test_help_everywhere(command, capsys):
    argv = ([command] if command else []) + ["--help"]
    assert main(argv) == 0
    assert "usage: flexctl" in capsys.readouterr().out


def test_simulate_with_files(tmp_path, capsys):
    arm_file = tmp_path / "arm.toml"
    arm_file.write_text("n_elements = [2, 2]\npayload_mass = 0.005\n")
    csv, png = tmp_path / "run.csv", tmp_path / "run.png"
    argv = ["simulate", "--arm", str(arm_file), "--profile", "quintic", "--t-final", "1.2",
            "--csv", str(csv), "--plot", str(png), "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["n_elements"] == [2, 2]
    assert doc["final_phi_rad"] == pytest.approx(0.768, abs=0.02)
    assert "residual_tip_rms_m" in doc["metric_definitions"]["metrics"]
    first, columns = csv.read_text().splitlines()[:2]
    assert first.startswith("# flexctl simulate")
    assert columns.startswith("t_s,") and "tau1_Nm" in columns and "dphi_rad_per_s" in columns
    assert png.stat().st_size > 10_000


def test_design_then_simulate_and_compare_the_gains(tmp_path, capsys):
    pd_file, lqr_file = tmp_path / "pd.json", tmp_path / "lqr.json"
    assert main(["design", "pd", "--elements", "2", "--out", str(pd_file), "--json"]) == 0
    pd_doc = json.loads(capsys.readouterr().out)
    reference = paper_pd(FlexibleArm(ArmParameters(n_elements=(2, 2))))
    assert pd_doc["kp"] == pytest.approx(reference.kp, rel=1e-12)
    assert pd_doc["kd"] == pytest.approx(reference.kd, rel=1e-12)
    assert main(["design", "lqr", "--elements", "2", "--out", str(lqr_file), "--integral"]) == 0
    assert "gains written to" in capsys.readouterr().out
    saved = load_gains(lqr_file)
    assert saved.controller.Ki is not None and saved.controller.feedforward == "rigid"
    assert saved.operating_point.pose == (0.768, 0.384) and saved.weights is not None
    assert main(["simulate", "--elements", "2", "--gains", str(lqr_file), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "lqr"
    assert main(["compare", "--elements", "2", "--gains", str(pd_file), str(lqr_file),
                 "--out", str(tmp_path / "cmp"), "--json"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert set(doc["table"]) == {"pd", "lqr"}
    assert doc["metric_definitions"]["residual_window_s"] == 1.0
    assert "[flexctl compare] simulating lqr (2/2)" in captured.err
    assert (tmp_path / "cmp" / "comparison.csv").exists()


def test_modes_json_and_sweep_progress(capsys):
    assert main(["modes", "--elements", "2", "--sweep", "5", "--json"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert len(doc["free_hz"]) == 4 and len(doc["sweep"]["hz"]) == 5
    assert "sweep" in captured.err and "5/5" in captured.err


def _one_line_error(capsys, argv, code, needle):
    assert main(argv) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err


def test_bad_input_gives_one_line_and_nonzero_exit(tmp_path, capsys):
    _one_line_error(capsys, ["frobnicate"], 2, "invalid choice")
    _one_line_error(capsys, ["simulate", "--bogus"], 2, "unrecognized arguments")
    _one_line_error(capsys, ["modes", "--pose", "1"], 2, "expected two numbers")
    _one_line_error(capsys, ["simulate", "--arm", str(tmp_path / "none.json")], 1,
                    "cannot read arm file")
    bad = tmp_path / "bad.json"
    bad.write_text('{"length": [0.3, -0.1]}')
    _one_line_error(capsys, ["modes", "--arm", str(bad)], 1, "length[link 2] must be > 0")
    bad.write_text('{"hub_inertia": 0}')
    _one_line_error(capsys, ["modes", "--arm", str(bad)], 1, "hub_inertia (J1) must be > 0")
    _one_line_error(capsys, ["simulate", "--elements", "2", "--t-final", "-1"], 1,
                    "--t-final must be > 0")
    _one_line_error(capsys, ["simulate", "--elements", "0"], 1, "n_elements[link 1]")
    trunc = tmp_path / "trunc.json"
    trunc.write_text('{"schema_version": 1, "kind": "pd", "gai')
    _one_line_error(capsys, ["simulate", "--gains", str(trunc)], 1, "trunc.json")


def test_gains_files_bring_their_arm_and_another_arm_is_refused(tmp_path, capsys):
    path = tmp_path / "lqr.json"
    assert main(["design", "lqr", "--elements", "2", "--out", str(path)]) == 0
    capsys.readouterr()
    assert ArmParameters(n_elements=(2, 2)) == load_gains(path).params
    assert main(["simulate", "--gains", str(path), "--json"]) == 0  # the file's arm: 2 + 2
    assert json.loads(capsys.readouterr().out)["n_elements"] == [2, 2]
    _one_line_error(capsys, ["simulate", "--elements", "3", "--gains", str(path)], 1,
                    "n_elements [2, 2] (arm: [3, 3])")
    _one_line_error(capsys, ["simulate", "--gains", str(path), "--kp", "1,1"], 1,
                    "drop --kp")


def test_on_arm_runs_a_design_on_another_arm_and_prints_the_mismatch(tmp_path, capsys):
    lqr, lqg = tmp_path / "lqr.json", tmp_path / "lqg.json"
    assert main(["design", "lqr", "--elements", "2", "--out", str(lqr)]) == 0
    assert main(["design", "lqg", "--elements", "2", "--sample-time", "2e-3",
                 "--out", str(lqg)]) == 0
    capsys.readouterr()
    truth = tmp_path / "truth.toml"
    truth.write_text("n_elements = [2, 2]\npayload_mass = 0.02\n")
    _one_line_error(capsys, ["simulate", "--arm", str(truth), "--gains", str(lqr)], 1,
                    "add --on-arm")
    argv = ["simulate", "--arm", str(truth), "--gains", str(lqr), "--on-arm",
            "--t-final", "1", "--json"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert "payload_mass 0.002 (arm: 0.02)" in doc["design_arm_mismatch"]
    assert "on another arm: payload_mass 0.002 (arm: 0.02)" in captured.err
    assert doc["final_phi_rad"] == pytest.approx(0.768, abs=0.05)
    # a full-state law needs the arm's states: a clear refusal naming the CLI option
    _one_line_error(capsys, ["simulate", "--elements", "3", "--gains", str(lqr), "--on-arm"],
                    1, "is tied to every state of the arm")
    _one_line_error(capsys, ["simulate", "--elements", "3", "--gains", str(lqr), "--on-arm"],
                    1, "--elements 2,2")
    # an LQG reads only the encoders: it runs on a finer mesh
    assert main(["simulate", "--elements", "3", "--gains", str(lqg), "--on-arm",
                 "--t-final", "1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["n_elements"] == [3, 3] and "n_elements [2, 2] (arm: [3, 3])" in \
        doc["design_arm_mismatch"]
    _one_line_error(capsys, ["simulate", "--elements", "2", "--on-arm"], 1, "give --gains")
    assert main(["compare", "--arm", str(truth), "--gains", str(lqr), "--on-arm",
                 "--json"]) == 0  # compare takes it too
    assert "on another arm: payload_mass" in capsys.readouterr().err


def test_numeric_edge_cases_are_one_line_errors(tmp_path, capsys):
    _one_line_error(capsys, ["design", "lqr", "--elements", "2", "--joint-angle", "1e-300"], 1,
                    "--joint-angle must be a positive number")
    _one_line_error(capsys, ["design", "lqg", "--elements", "2", "--sample-time", "2e-3",
                             "--encoder-bits", "2000"], 1, "--encoder-bits must be from 1 to 32")
    _one_line_error(capsys, ["modes", "--count", "0"], 1, "--count must be >= 1")
    _one_line_error(capsys, ["modes", "--sweep", "-1"], 1, "--sweep must be from 0 to 10000")
    _one_line_error(capsys, ["simulate", "--elements", "2", "--t-final", "0.5", "--dt-out", "1"],
                    1, "--dt-out must be <= --t-final")
    huge = tmp_path / "huge.json"
    huge.write_text('{"payload_mass": 1' + "0" * 400 + "}")
    _one_line_error(capsys, ["modes", "--arm", str(huge)], 1, "payload_mass must be finite")
    blocker = tmp_path / "taken"
    blocker.write_text("a file, not a folder")
    _one_line_error(capsys, ["demo", "--out", str(blocker), "--elements", "2", "--quiet"], 1,
                    "taken")


def test_more_bad_input_is_one_line(tmp_path, capsys):
    _one_line_error(capsys, ["simulate", "--elements", "2", "--sample-time", "1e-300"], 1,
                    "at most 1e+07 are simulated")
    _one_line_error(capsys, ["simulate", "--elements", "2", "--duration", "2"], 1,
                    "--duration applies to the cubic and quintic profiles")
    _one_line_error(capsys, ["simulate", "--elements", "2", "--profile", "quintic",
                             "--duration", "nan"], 1, "duration must be finite")
    _one_line_error(capsys, ["compare", "--elements", "2", "--t-final", "-1"], 1,
                    "--t-final must be > 0")
    _one_line_error(capsys, ["modes", "--elements", "200000"], 1, "must be from 1 to 1000")
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000)
    _one_line_error(capsys, ["simulate", "--gains", str(deep)], 1, "deep.json")
    _one_line_error(capsys, ["simulate", "--elements", "2", "--csv", str(tmp_path / "a.csv"),
                             "--plot", str(tmp_path / "missing" / "x.png")], 1,
                    "does not exist")
    assert not (tmp_path / "a.csv").exists()  # refused before anything was written
    _one_line_error(capsys, ["simulate", "--elements", "2", "--csv", str(tmp_path)], 1,
                    "must end in")
    _one_line_error(capsys, ["design", "pd", "--elements", "2", "--out", str(tmp_path / "a.txt")],
                    1, "must end in one of .json")
    code = main(["design", "pd", "--elements", "2", "--sample-time", "1e9"])
    captured = capsys.readouterr()
    assert code in (0, 1) and captured.err.count("\n") <= 1 and "Traceback" not in captured.err


def test_design_pd_reports_instability_and_tunes_with_a_floor(capsys):
    assert main(["design", "pd"]) == 0  # the paper's PD on the undamped 4 + 4 arm
    out = capsys.readouterr().out
    assert "NOT stable: a mode at 324.9 Hz" in out and "--joint2 motor" in out
    assert main(["design", "pd", "--joint2", "motor", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stable"] is True
    assert main(["design", "pd", "--tune", "--elements", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["omega_n_hz"] >= 2.0 - 1e-9
    assert main(["design", "lqg", "--elements", "2", "--json"]) == 0  # 2 ms by default
    assert json.loads(capsys.readouterr().out)["sample_time"] == 2e-3


def _help(capsys, argv) -> str:
    assert main(argv + ["--help"]) == 0
    return capsys.readouterr().out


def test_design_help_is_specific_to_the_kind(capsys):
    lqr = _help(capsys, ["design", "lqr"])
    assert "--integral" in lqr and "--tip-error" in lqr and "--omega-hz" not in lqr
    assert "--noise-std" not in lqr
    pd = _help(capsys, ["design", "pd"])
    assert "--omega-hz" in pd and "--tip-error" not in pd and "--integral" not in pd
    lqg = _help(capsys, ["design", "lqg"])
    assert "--noise-std" in lqg and "default 2e-3" in lqg
    assert "--feedforward" in lqg and "--preset" in lqg


def test_compare_help_states_its_real_defaults_and_poses_agree(capsys):
    text = " ".join(_help(capsys, ["compare"]).split())
    assert "default: quintic" in text and "(default 2)" in text and "default 1.5" not in text
    from flexctl.cli import DEFAULT_POSE, build_parser

    parser = build_parser()
    assert parser.parse_args(["modes"]).pose == parser.parse_args(["design", "lqr"]).pose
    assert parser.parse_args(["modes"]).pose == DEFAULT_POSE


def test_csv_values_are_rounded(tmp_path, capsys):
    csv = tmp_path / "run.csv"
    assert main(["simulate", "--elements", "2", "--t-final", "0.05", "--csv", str(csv)]) == 0
    rows = [line for line in csv.read_text().splitlines() if not line.startswith("#")][1:]
    digits = [len(v.lstrip("-").split("e")[0].replace(".", "").lstrip("0"))
              for row in rows for v in row.split(",")]
    assert max(digits) <= 7 and len(rows) == 51


ARM_FILES = sorted((Path(__file__).parent.parent / "examples" / "arms").glob("*.toml"))


@pytest.mark.parametrize("path", ARM_FILES, ids=[p.name for p in ARM_FILES])
def test_modes_of_each_example_arm_file(path, capsys):
    assert main(["modes", "--arm", str(path), "--json", "--count", "2"]) == 0
    data = json.loads(capsys.readouterr().out)
    arm = FlexibleArm(load_arm_parameters(path))
    assert data["clamped_link_hz"][0] == pytest.approx(list(arm.clamped_link_frequencies(1)))
    if path.name.startswith("deluca"):  # the published table, to its two decimals
        assert data["clamped_link_hz"] == [pytest.approx([0.48, 1.80], abs=5e-3),
                                           pytest.approx([2.18, 15.91], abs=5e-3)]


@pytest.mark.parametrize("n", [8, 16])
def test_design_pd_at_many_elements_reports_its_verdict(n, tmp_path, capsys):
    # 6 or more elements per link used to fail inside np.roots
    out = tmp_path / "pd.json"
    args = ["design", "pd", "--elements", str(n), "--joint2", "motor", "--out", str(out)]
    assert main(args + (["--tune"] if n == 16 else [])) == 0
    text = capsys.readouterr().out
    assert "joint 2 loop: phase margin" in text and "Linear closed loop at pose" in text
    stability = load_gains(out).stability
    assert stability["verdict"] == "stable" and stability["sensitivity_peak"]["value"] > 1.0
    assert stability["pose"] == [0.768, 0.384]  # the design pose, recorded with the PD
    if n == 16:
        return
    assert main(["compare", "--gains", str(out), "--elements", str(n), "--duration", "0.2",
                 "--t-final", "1.25", "--quiet", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    # the verdict is taken at the poses the maneuver passes through, not at one pose
    poses = doc["stability"]["pd"]["poses"]
    assert [p["pose"] for p in poses.values()] == [[0.0, 0.0], [0.768, 0.384]]
    assert doc["stability"]["pd"]["stable"] is all(p["stable"] for p in poses.values())
    # the 0.2 s move bends the links beyond the small-deflection range, then settles
    assert doc["table"]["pd"]["diverged"] is False and doc["table"]["pd"]["bounded"] is False
    assert doc["table"]["pd"]["residual_tip_rms_m"] is not None


def test_compare_marks_a_design_that_diverges_after_the_window(tmp_path, capsys):
    """An LQR designed at (0, 0) on a move to (0, 2.5) rad: it looks fine over the residual
    window and diverges after it, and its loop is unstable at the end pose."""
    lqr = tmp_path / "lqr.json"
    assert main(["design", "lqr", "--pose", "0,0", "--out", str(lqr)]) == 0
    capsys.readouterr()
    args = ["compare", "--gains", str(lqr), "--end", "0,2.5", "--t-final", "4", "--quiet"]
    assert main(args + ["--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    row = doc["table"]["lqr"]
    assert row["bounded"] is False and row["diverged"] is True
    assert row["residual_tip_rms_m"] is None  # not a number to rank
    assert any("beyond the small-deflection range" in w for w in doc["unbounded"]["lqr"])
    stability = doc["stability"]["lqr"]
    assert stability["stable"] is False and stability["worst"] == "end"
    assert stability["poses"]["start"]["stable"] is True
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "lqr: NOT bounded over the run (0 to 4 s): link 1 deflects" in text
    assert "the run diverges, so its metrics are left out (nan) and not ranked" in text
    assert "lqr: NOT stable at 1 of the 2 poses the maneuver passes through (end)" in text


def test_errors_name_command_line_options_not_python_keywords(tmp_path, capsys):
    from flexctl.cli import build_parser, cli_message

    args = build_parser().parse_args(["export-c", "g.json", "--out", "x", "--force"])
    assert cli_message("x.h exist(s); force=True replaces them", args) == \
        "x.h exist(s); --force replaces them"
    args = build_parser().parse_args(["simulate"])
    assert cli_message("dt_out must be <= t_final; 1/t_final^2, arm.t_final", args) == \
        "--dt-out must be <= --t-final; 1/t_final^2, arm.t_final"
    _one_line_error(capsys, ["simulate", "--elements", "2", "--torque-limit", "0,1"], 1,
                    "--torque-limit")
