"""The calibrate command: experiment CSVs and a gains file in, a calibrated arm file out."""

import json

import numpy as np
import pytest

import flexctl as fc
from flexctl.cli import main
from flexctl.io.experiments import save_experiment
from flexctl.io.files import load_arm_parameters, save_arm_parameters

TS = 1e-3


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A closed-loop set-point step of an arm whose hub is heavier than the start file says."""
    folder = tmp_path_factory.mktemp("lab")
    start = fc.ArmParameters(n_elements=(2, 2))
    true = start.replace(hub_inertia=2.5e-4)
    pd = fc.PD(sample_time=TS, joint2="motor")
    man = fc.Maneuver(start=(0.2, 0.6), end=(0.45, 0.5), profile="step", t_start=0.01)
    res = fc.simulate(fc.FlexibleArm(true), pd, man, 0.3, TS)
    theta, dtheta, _ = man(res.t)
    exp = fc.Experiment(res.t, res.tau, {"phi": res.phi, "gamma": res.gamma},
                        controller=pd, reference=np.hstack((theta, dtheta)))
    save_experiment(folder / "step.csv", exp)
    save_arm_parameters(folder / "start.toml", start)
    fc.save_gains(folder / "pd.json", pd, arm=fc.FlexibleArm(start))
    return folder, true


def test_calibrate_writes_every_field_and_prints_the_report(lab, capsys):
    folder, true = lab
    out = folder / "fitted.toml"
    code = main(["calibrate", "--arm", str(folder / "start.toml"), "--data",
                 str(folder / "step.csv"), "--gains", str(folder / "pd.json"), "--fit",
                 "hub_inertia,joint1_mass", "--out", str(out), "--max-nfev", "20"])
    text = capsys.readouterr().out
    assert code == 0
    fitted = load_arm_parameters(out)
    assert fitted.hub_inertia == pytest.approx(true.hub_inertia, rel=1e-3)
    assert fitted.replace(hub_inertia=true.hub_inertia) == true  # everything else kept
    assert all(f"{name} =" in out.read_text() for name in true.to_dict())
    assert "hub_inertia" in text and "joint1_mass is not identifiable" in text
    assert f"calibrated arm written to {out}" in text


def test_calibrate_json_and_one_line_errors(lab, capsys):
    folder, _ = lab
    out = folder / "fitted.json"
    args = ["calibrate", "--arm", str(folder / "start.toml"), "--data", str(folder / "step.csv"),
            "--gains", str(folder / "pd.json"), "--fit", "hub_inertia", "--max-nfev", "10",
            "--json", "--out", str(out), "--plot", str(folder / "fit.png")]
    assert main(args) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["parameters"][0]["name"] == "hub_inertia" and out.exists()
    assert (folder / "fit.png").stat().st_size > 1000
    assert json.loads(out.read_text())["n_elements"] == [2, 2]
    bad = folder / "bad.csv"
    bad.write_text("t,tau1,tau2,phi_enc\n0,0,0,0\n0.001,0,0,0\n0.002,0,0,0\n")
    assert main(["calibrate", "--data", str(bad), "--fit", "hub_inertia"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.csv: unknown column 'phi_enc'" in err
    assert main(["calibrate", "--data", str(folder / "step.csv"), "--fit", "hub_inertia"]) == 1
    assert "no controller" in capsys.readouterr().err
    assert main(["calibrate", "--data", str(folder / "step.csv"), "--fit", "mass",
                 "--gains", str(folder / "pd.json")]) == 1
    assert "cannot fit 'mass'" in capsys.readouterr().err
    common = ["calibrate", "--arm", str(folder / "start.toml"), "--data",
              str(folder / "step.csv"), "--gains", str(folder / "pd.json"), "--fit",
              "hub_inertia", "--max-nfev", "2"]
    assert main(common + ["--initial-state", "dphi"]) == 1
    assert "--initial-state takes NAME=VALUE pairs" in capsys.readouterr().err
    assert main(common + ["--initial-state", "dphi=0,dU9_9=1"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--initial-state names 'dU9_9', not a state of the arm" in err


def test_calibrate_fits_a_frequency_response_file(tmp_path, capsys):
    """A swept sine's plant FRF (torque 1 to a tip accelerometer and the hub encoder)."""
    from flexctl.identify.frf import FrequencyExperiment, model_frequency_response
    from flexctl.io.experiments import save_frequency_experiment

    start = fc.ArmParameters(n_elements=(2, 2))
    true = start.replace(hub_inertia=2.5e-4)
    f = np.geomspace(3.0, 150.0, 60)
    keys = [("phi", "tau1"), ("tip_acceleration", "tau1")]
    probe = FrequencyExperiment(f, {k: np.ones(f.size) for k in keys}, (0.2, 0.6))
    G = model_frequency_response(true, probe)
    save_frequency_experiment(tmp_path / "frf.csv", FrequencyExperiment(
        f, {k: G[:, j] for j, k in enumerate(keys)}, (0.2, 0.6)))
    save_arm_parameters(tmp_path / "start.toml", start)
    out = tmp_path / "fitted.toml"
    assert main(["calibrate", "--arm", str(tmp_path / "start.toml"), "--data",
                 str(tmp_path / "frf.csv"), "--fit", "hub_inertia", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert load_arm_parameters(out).hub_inertia == pytest.approx(2.5e-4, rel=1e-4)
    assert "frf.csv: RMS log-ratio residual" in text and "tip_acceleration/tau1" in text
    assert main(["calibrate", "--arm", str(tmp_path / "start.toml"), "--data",
                 str(tmp_path / "frf.csv"), "--fit", "hub_inertia", "--json"]) == 0
    peaks = json.loads(capsys.readouterr().out)["modal_start"]
    assert len(peaks["measured"][0]) >= 1 and len(peaks["matched"]) == 1
    assert main(["calibrate", "--arm", str(tmp_path / "start.toml"), "--data",
                 str(tmp_path / "frf.csv"), "--fit", "hub_inertia", "--init", "start"]) == 0
    assert "modal_start" not in capsys.readouterr().out


def test_a_fit_that_does_not_explain_its_data_fails_and_writes_nothing(tmp_path, capsys):
    """Torques and 14-bit encoders of a closed-loop run, without its reference: the torques
    replayed open loop drift away, and the command says so instead of writing an arm."""
    count = 2 * np.pi / 2**14
    start = fc.ArmParameters(n_elements=(3, 3))
    true = start.replace(hub_inertia=3e-4,
                         flexural_rigidity=tuple(0.8 * e for e in start.flexural_rigidity))
    res = fc.simulate(fc.FlexibleArm(true), fc.PD(sample_time=TS),
                      fc.Maneuver(end=(0.768, 0.384), duration=1.0), 1.5, TS)
    enc = np.round(np.column_stack((res.phi, res.beta)) / count) * count
    save_experiment(tmp_path / "data.csv",
                    fc.Experiment(res.t, res.tau, {"phi": enc[:, 0], "beta": enc[:, 1]}))
    save_arm_parameters(tmp_path / "start.toml", start)
    out = tmp_path / "fitted.toml"
    args = ["calibrate", "--arm", str(tmp_path / "start.toml"), "--data",
            str(tmp_path / "data.csv"), "--fit", "flexural_rigidity,hub_inertia", "--out",
            str(out), "--max-nfev", "20"]
    assert main(args) == 3
    printed = capsys.readouterr()
    assert not out.exists()
    data = tmp_path / "data.csv"
    assert f"FAILED FIT: {data}: RMS residual of " in printed.out
    assert "std err" not in printed.out and "identified by the data" not in printed.out
    assert f"nothing written to {out}: the fit failed (--write-anyway writes it)" in printed.out
    assert printed.err.startswith(f"flexctl calibrate: the fit failed: {data}: RMS residual")
    assert "replayed its measured torques open loop" in printed.err
    assert main(args + ["--json"]) == 3
    doc = json.loads(capsys.readouterr().out)
    assert doc["success"] is False and doc["check"]["passed"] is False and "out" not in doc
    assert all(p["std_error"] is None and p["identifiable"] is False
               for p in doc["parameters"])
    assert main(args + ["--write-anyway"]) == 3
    assert f"arm of the FAILED fit written to {out} (--write-anyway)" in capsys.readouterr().out
    assert out.exists()
    # a stated encoder noise as large as the residual makes the same record pass the check
    assert main(args[:-4] + ["--noise", "phi=1,beta=1", "--max-nfev", "5"]) == 0
    capsys.readouterr()
    assert main(args + ["--noise", "phi"]) == 1
    assert "--noise takes NAME=STD pairs" in capsys.readouterr().err


def test_a_simulate_csv_is_calibration_data_as_it_is(tmp_path, capsys):
    # the round trip: flexctl simulate --csv writes unit-suffixed columns (t_s, phi_rad, ...)
    # and the reference rates; flexctl calibrate --data reads that file unchanged
    truth, start = tmp_path / "truth.toml", tmp_path / "start.toml"
    truth.write_text("n_elements = [2, 2]\nstructural_damping = [1e-4, 1e-4]\n")
    start.write_text("n_elements = [2, 2]\nstructural_damping = [1e-4, 1e-4]\n"
                     "flexural_rigidity = [0.35, 0.35]\n")
    pd, run = tmp_path / "pd.json", tmp_path / "run.csv"
    assert main(["design", "pd", "--arm", str(truth), "--joint2", "motor", "--out", str(pd)]) == 0
    assert main(["simulate", "--arm", str(truth), "--gains", str(pd), "--profile", "quintic",
                 "--end", "0.05,0.02", "--t-final", "1.0", "--csv", str(run)]) == 0
    header = [line for line in run.read_text().splitlines() if not line.startswith("#")][0]
    assert header.startswith("t_s,") and "dphi_ref_rad_per_s" in header
    capsys.readouterr()
    code = main(["calibrate", "--arm", str(start), "--data", str(run), "--fit",
                 "flexural_rigidity", "--gains", str(pd), "--outputs", "phi,gamma,tip_y",
                 "--json"])
    out = capsys.readouterr()
    assert "column" not in out.err  # every column understood
    par = {p["name"]: p for p in json.loads(out.out)["parameters"]}
    fitted = par["flexural_rigidity"]["value"]
    # the linear replay of a 0.05 rad move: EI within 1 % of the truth (0.39 N m^2)
    assert abs(np.mean(fitted) - 0.39) < 0.01 * 0.39
    assert code in (0, 3)  # 3: the noise check says the linear model cannot follow exactly
