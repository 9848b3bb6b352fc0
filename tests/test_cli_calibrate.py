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
    assert err.count("\n") == 0 and "initial_state names 'dU9_9', not a state of the arm" in err


def test_calibrate_fits_a_frequency_response_file(tmp_path, capsys):
    """A swept sine's plant FRF (torque 1 to a tip accelerometer and the hub encoder)."""
    from flexctl.design.frf import FrequencyExperiment, model_frequency_response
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
