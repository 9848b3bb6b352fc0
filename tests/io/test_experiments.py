"""Experiment CSV files: round trip, and one-line errors naming the file and the column."""

import numpy as np
import pytest

import flexctl as fc
from flexctl.errors import ParameterError
from flexctl.identify.calibration import Experiment
from flexctl.identify.frf import FrequencyExperiment
from flexctl.io.experiments import (
    load_any_experiment,
    load_experiment,
    load_frequency_experiment,
    save_experiment,
    save_frequency_experiment,
)
from flexctl.io.files import load_arm_parameters, save_arm_parameters


def _experiment(n=50, ts=1e-3, pd=None):
    t = np.arange(n) * ts
    tau = np.column_stack((np.sin(t), np.cos(t))) * 1e-3
    ref = np.column_stack((np.full(n, 0.1), np.where(t > 0.01, 0.4, 0.3)))
    return Experiment(t, tau, {"phi": np.full(n, 0.1), "gamma": np.full(n, 0.2)},
                      controller=pd, reference=ref if pd else None, source="x")


def test_round_trip(tmp_path):
    pd = fc.PD(sample_time=1e-3)
    exp = _experiment(pd=pd)
    path = save_experiment(tmp_path / "run.csv", exp)
    back = load_experiment(path, controller=pd)
    assert back.outputs == ("phi", "gamma") and back.source == str(path)
    np.testing.assert_array_equal(back.t, exp.t)
    np.testing.assert_array_equal(back.tau, exp.tau)
    np.testing.assert_array_equal(back.reference_samples(), exp.reference_samples())
    assert back.pose == exp.pose and back.sample_time == pytest.approx(1e-3)
    step = back.maneuver()  # a set-point step becomes a step maneuver between the samples
    assert step.profile == "step" and step.end == (0.1, 0.4)
    assert step(exp.t)[0][:, 1] == pytest.approx(exp.reference_samples()[:, 1])
    assert load_experiment(path, outputs=["gamma"], pose=(0.1, 0.3)).outputs == ("gamma",)


def test_a_simulation_csv_loads_as_an_experiment(tmp_path):
    arm = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2)))
    res = fc.simulate(arm, fc.PD(sample_time=1e-3), fc.Maneuver(end=(0.01, 0.0), profile="step"),
                      0.02, 1e-3)
    path = tmp_path / "sim.csv"
    path.write_text(res.to_pandas().to_csv())
    exp = load_experiment(path, outputs=("phi", "gamma", "tip_y"), controller=res.controller)
    assert exp.closed_loop and exp.n_samples == res.t.size
    np.testing.assert_allclose(exp.measurements["tip_y"], res.tip[:, 1])


def _write(tmp_path, text):
    path = tmp_path / "lab.csv"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, message", [
    ("t,tau1,tau2,phi\n0,0,0,0\n0.001,0,0,\n0.002,0,0,0\n",
     r"lab\.csv: column 'phi' has 1 missing.*data row 2"),
    ("t,tau1,tau2,phi_encoder\n0,0,0,0\n0.001,0,0,0\n0.002,0,0,0\n",
     r"lab\.csv: unknown column 'phi_encoder'"),
    ("t,tau1,phi\n0,0,0\n0.001,0,0\n0.002,0,0\n", r"lab\.csv: no column 'tau2'"),
    ("t,tau1,tau2\n0,0,0\n0.001,0,0\n0.002,0,0\n", r"lab\.csv: no measured column"),
    ("t,tau1,tau2,phi,phi\n0,0,0,0,0\n0.001,0,0,0,0\n0.002,0,0,0,0\n",
     r"lab\.csv: column 'phi' appears twice"),
    ("t,tau1,tau2,phi\n0,0,0,0\n0.001,0,0,0\n0.003,0,0,0\n",
     r"lab\.csv: column 't' is not uniformly spaced"),
    ("t,tau1,tau2,phi,phi_ref\n0,0,0,0,0\n0.001,0,0,0,0\n0.002,0,0,0,0\n",
     r"lab\.csv: the reference needs columns phi_ref and beta_ref"),
])
def test_bad_files_name_the_file_and_column(tmp_path, text, message):
    with pytest.raises(ParameterError, match=message):
        load_experiment(_write(tmp_path, text), pose=(0, 0))


def test_sample_time_must_agree_with_the_time_column(tmp_path):
    path = _write(tmp_path, "t,tau1,tau2,phi,gamma\n0,0,0,0,0\n0.001,0,0,0,0\n0.002,0,0,0,0\n")
    with pytest.raises(ParameterError, match=r"lab\.csv: sample time 0\.002 s disagrees with "
                                             r"column 't' \(spacing 0\.001 s\)"):
        load_experiment(path, sample_time=2e-3)
    with pytest.raises(ParameterError, match=r"lab\.csv: no measured column 'tip_y'"):
        load_experiment(path, outputs=["tip_y"])
    with pytest.raises(ParameterError, match="no such file"):
        load_experiment(tmp_path / "missing.csv")


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_arm_files_round_trip_every_field(tmp_path, suffix):
    params = fc.ArmParameters(hub_inertia=3.0000000000000003e-4, structural_damping=(2e-4, 1e-4),
                              n_elements=(3, 5))
    path = save_arm_parameters(tmp_path / f"arm{suffix}", params)
    assert load_arm_parameters(path) == params
    text = path.read_text()
    assert all(name in text for name in params.to_dict())
    with pytest.raises(ParameterError, match="ends in .toml or .json"):
        save_arm_parameters(tmp_path / "arm.yaml", params)


def test_frequency_response_round_trip_and_magnitude_phase_columns(tmp_path):
    pd = fc.PD(sample_time=1e-3)
    f = np.array([2.0, 5.0, 10.0, 20.0])
    G = np.array([1 + 1j, -2.0, 0.5j, 3 - 1j])
    exp = FrequencyExperiment(f, {("tip_acceleration", "tau1"): G, ("phi", "phi_ref"): 2 * G},
                              (0.3, 0.5), controller=pd, coherence={("phi", "phi_ref"):
                                                                   np.full(4, 0.9)})
    path = save_frequency_experiment(tmp_path / "frf.csv", exp)
    assert path.read_text().startswith("# pose = 0.3, 0.5\n# sample_time = 0.001\nf,")
    back = load_any_experiment(path, controller=pd)
    assert isinstance(back, FrequencyExperiment) and back.channels == exp.channels
    np.testing.assert_array_equal(back.G, exp.G)
    assert back.pose == (0.3, 0.5) and back.sample_time == 1e-3
    np.testing.assert_array_equal(back.coherence[("phi", "phi_ref")], 0.9)
    mag = _write(tmp_path, "# pose = 0, 1.2\nf,gamma_tau2_mag,gamma_tau2_phase\n1,2,90\n"
                           "2,1,180\n3,0.5,-90\n")
    G = load_frequency_experiment(mag).responses[("gamma", "tau2")]
    np.testing.assert_allclose(G, [2j, -1, -0.5j], atol=1e-15)


@pytest.mark.parametrize("text, message", [
    ("f,phi_tau1_re,phi_tau1_im\n1,1,0\n2,1,0\n3,1,0\n", r"lab\.csv: no pose"),
    ("# pose = 0, 0\nf,phi_tau1_re\n1,1\n2,1\n3,1\n",
     r"lab\.csv: channel 'phi_tau1' needs columns phi_tau1_re and phi_tau1_im"),
    ("# pose = 0, 0\nf,phi_tau3_re,phi_tau3_im\n1,1,0\n2,1,0\n3,1,0\n",
     r"lab\.csv: unknown column 'phi_tau3_re'"),
    ("# pose = 0, 0\nf,phi_tau1_mag,phi_tau1_phase\n1,1,0\n2,,0\n3,1,0\n",
     r"lab\.csv: column 'phi_tau1_mag' has 1 missing.*data row 2"),
    ("# pose = 0, 0\nf,phi_tau1_mag,phi_tau1_phase\n1,1,0\n2,0,0\n3,1,0\n",
     r"lab\.csv: column 'phi_tau1_mag' is a zero response at data row 2"),
    ("# pose = 0, 0\nf,phi_tau1_re,phi_tau1_im\n1,1,0\n3,1,0\n2,1,0\n",
     r"lab\.csv: column 'f' must be positive and increasing \(Hz\); data row 3"),
    ("# pose = 0, 0\n# sample_time = 0.01\nf,phi_tau1_re,phi_tau1_im\n1,1,0\n2,1,0\n60,1,0\n",
     r"lab\.csv: column 'f' reaches 60 Hz, at or above the Nyquist frequency 50 Hz"),
    ("# pose = 0, 0\nf,phi_d1_re,phi_d1_im\n1,1,0\n2,1,0\n3,1,0\n",
     r"lab\.csv: channel 'phi/d1' is a closed-loop response; give the controller"),
])
def test_bad_frequency_files_name_the_file_and_column(tmp_path, text, message):
    with pytest.raises(ParameterError, match=message):
        load_any_experiment(_write(tmp_path, text))
