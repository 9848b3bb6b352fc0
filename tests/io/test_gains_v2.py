"""Gains schema 2: what a file states besides its gains, and version 1 files still load."""

import json

import numpy as np
import pytest

import flexctl as fc
from flexctl.design.closed_loop import closed_loop_poles
from flexctl.design.lqr import DESIGN_OUTPUTS, rigid_feedforward_constants
from flexctl.io.gains import KEYS, KEYS_V1, load_gains, save_gains

DOCS = __import__("pathlib").Path(__file__).resolve().parents[2] / "docs" / "gains_schema.md"


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), structural_damping=(1e-3, 1e-3)))


@pytest.fixture(scope="module")
def design(arm):
    return fc.design_lqr(arm, fc.LQRWeights(tip_error=0.02), pose=(0.3, 0.1), integral=True,
                         sample_time=0.01)


def test_controller_from_a_design_keeps_pose_weights_and_ki(tmp_path, arm, design):
    ctrl = design.controller(feedforward="rigid")
    path = save_gains(tmp_path / "lqr.json", ctrl, arm=arm)  # through the API, no extras
    doc = json.loads(path.read_text())
    assert list(doc) == list(KEYS) and doc["schema_version"] == 2
    assert doc["design"]["pose"] == [0.3, 0.1] and doc["design"]["pose_source"] == \
        "operating_point"
    assert doc["design"]["weights"]["tip_error"] == 0.02
    assert doc["gains"]["Ki"]["cols"] == ["int_phi", "int_beta"]
    assert np.array_equal(doc["gains"]["Ki"]["data"], design.Ki)
    g = load_gains(path)
    assert g.design_pose == (0.3, 0.1) and g.controller.operating_point.pose == (0.3, 0.1)
    assert g.controller.weights.tip_error == 0.02 and g.controller == ctrl
    # saved again from what was loaded: the same file
    again = save_gains(tmp_path / "again.json", g.controller, arm=g.arm)
    assert again.read_text() == path.read_text()


def _named(d):
    return np.array(d["data"], dtype=float).reshape(len(d["rows"]), len(d["cols"]))


class _Firmware:
    """The law a gains file states, run from the file alone (its law section's matrices,
    its reference rows and its feedforward formula): what a firmware engineer writes."""

    ROWS = {"phi_ref": (0, 1), "beta_ref": (1, 1), "dphi_ref": (2, 1), "dbeta_ref": (3, 1)}

    def __init__(self, doc):
        m, self.doc = doc["law"]["matrices"], doc
        g = m["gains"]
        self.A, self.B, self.C, self.D = (_named(g[k]) for k in "ABCD")
        self.inputs, self.measured = m["inputs"], doc["law"]["measured"]
        self.y0, self.r0, self.u0 = (np.array(m[k], dtype=float) for k in ("y0", "r0", "u0"))
        self.d = np.array(m.get("output_offset", self.u0), dtype=float)
        self.b = np.array(m.get("state_offset", np.zeros(len(self.A))), dtype=float)
        self.W = _named(m["antiwindup"]) if "antiwindup" in m else np.zeros((len(self.A), 2))
        self.xi = np.array(m.get("initial_offset", np.zeros(len(self.A))), dtype=float)
        self.start = _named(m["initial_map"])
        self.tau_prev = self.u0.copy()

    def init_measured(self, y):
        """The state from the first reading, as the law section's initial_state says."""
        self.xi = self.xi + self.start @ (y - self.y0)

    def _ff(self, r):
        k = self.doc["feedforward"]["constants"]
        dd = r[1] - r[0]
        cd, sd = k["a"] * np.cos(dd), k["a"] * np.sin(dd)
        ff2 = k["I2"] * r[5] + cd * r[4] + sd * r[2] ** 2
        return np.array([ff2 + k["I1"] * r[4] + cd * r[5] - sd * r[3] ** 2, ff2])

    def step(self, y, r):
        v, yi, ri = np.zeros(len(self.inputs)), iter(y - self.y0), iter(self.r0)
        for j, s in enumerate(self.inputs):
            if s in self.measured:
                v[j] = next(yi)
            elif s in self.ROWS:
                v[j] = r[self.ROWS[s][0]] - next(ri)
            elif s in ("tau1_ff", "tau2_ff"):
                v[j] = self._ff(r)[int(s[3]) - 1]
            elif s in ("tau1_prev", "tau2_prev"):
                v[j] = self.tau_prev[int(s[3]) - 1] - self.u0[int(s[3]) - 1]
        tau = self.d + self.C @ self.xi + self.D @ v  # no limit given: no clip
        for j, s in enumerate(self.inputs):
            if s in ("tau1", "tau2"):
                v[j] = tau[int(s[3]) - 1] - self.u0[int(s[3]) - 1]
        self.xi = self.A @ self.xi + self.B @ v + self.b
        self.tau_prev = tau
        return tau


def _run_from_file(doc, arm, ctrl, sensors=None):
    """Torques of the file's law against the controller's own, on the controller's run."""
    res = fc.simulate(arm, ctrl, fc.Maneuver(start=(0.3, 0.1), end=(0.5, 0.3), duration=0.2),
                      0.3, 0.01)
    fw = _Firmware(doc)
    read = fc.design.sensors.measurement_function(arm, tuple(doc["law"]["measured"]))
    got = []
    fw.init_measured(read(res.x[0], fw.tau_prev))
    for i, t in enumerate(res.t[:-1]):
        got.append(fw.step(read(res.x[i], fw.tau_prev), np.concatenate(res.maneuver(t))))
    return np.array(got), res.tau[:-1]


def test_law_signals_reference_and_feedforward_are_stated(tmp_path, arm, design):
    ctrl = design.controller(feedforward="rigid")
    doc = json.loads(save_gains(tmp_path / "l.json", ctrl, arm=arm).read_text())
    steps = doc["law"]["steps"]
    order = [next(i for i, s in enumerate(steps) if s.startswith(p))
             for p in ("v = (measured - y0", "tau = d + C xi + D v", "tau = saturate",
                       "xi = A xi + B v")]
    assert order == sorted(order)
    assert doc["law"]["measured"] == list(arm.state_names)
    assert doc["law"]["matrices"]["gains"]["A"]["rows"] == ["int_phi", "int_beta"]
    sig = doc["signals"]
    assert sig["U1_2"]["unit"] == "m" and f"link 1 at node 2, {arm.l1:.6g} m from the root" in \
        sig["U1_2"]["meaning"]
    assert sig["dU2_1"]["unit"] == "m/s" and sig["int_phi"]["unit"] == "rad s"
    assert sig["ddbeta_ref"]["unit"] == "rad/s^2" and sig["tau2"]["unit"] == "N m"
    assert sig["tau1_ff"]["unit"] == "N m"
    assert all(name in sig for name in doc["gains"]["K"]["cols"])
    ff = doc["feedforward"]
    assert ff["type"] == "rigid" and ff["constants"] == rigid_feedforward_constants(arm)
    assert doc["reference"]["signals"][:2] == ["phi_ref", "beta_ref"]
    assert doc["sample_time"] == 0.01
    got, want = _run_from_file(doc, arm, ctrl)  # the file alone gives the controller's torques
    assert np.abs(want).max() > 1e-3
    assert np.allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


def test_stability_verdict_is_the_closed_loop_eigenvalues(tmp_path, arm, design):
    g = load_gains(save_gains(tmp_path / "s.json", design, arm=arm))
    assert g.stability["verdict"] == "stable" and g.stability["measure"] == "spectral_radius"
    # the loop closed on the plant has the design's poles (plus none: a static law)
    assert g.stability["value"] == pytest.approx(np.max(np.abs(design.poles)), rel=1e-7)
    poles = closed_loop_poles(arm, design.controller(), (0.3, 0.1))
    assert np.allclose(np.sort(np.abs(poles)), np.sort(np.abs(design.poles)), atol=1e-7)
    unstable = fc.PD(kp=(1.0, 0.1), kd=(0.2, 0.02), sample_time=0.01)  # kd T / J1 > 2
    doc = json.loads(save_gains(tmp_path / "pd.json", unstable, arm=arm).read_text())
    assert doc["stability"]["verdict"] == "unstable" and doc["design"]["pose_source"] == \
        "default"
    nothing = json.loads(save_gains(tmp_path / "n.json", unstable).read_text())
    assert nothing["stability"]["verdict"] == "unknown"


def test_lqg_states_its_estimator_updates_and_encoder_scaling(tmp_path, arm):
    sys = fc.linearize(arm, 0.2, 0.1, outputs=DESIGN_OUTPUTS + ("gamma",))
    lqr = fc.design_lqr(sys, sample_time=0.01)
    sensors = fc.Sensors(noise_std=1e-4, quantization=2 * np.pi / 2**14)
    c = fc.design_lqg(sys, lqr, sensors=sensors, sample_time=0.01, Qn=1e-3)
    doc = json.loads(save_gains(tmp_path / "g.json", c, arm=arm).read_text())
    steps = doc["law"]["steps"]
    assert "the sensors are read while tau_prev is applied" in steps[0]
    assert steps[-1] == "tau_prev = tau" and doc["law"]["state"] == ["xi", "tau_prev"]
    assert doc["measurements"]["signals"] == ["phi", "gamma"]
    assert doc["measurements"]["scaling"]["gamma"]["counts_to_rad"] == sensors.quantization
    assert doc["design"]["pose"] == pytest.approx([0.2, 0.1]) and \
        doc["design"]["weights"]["type"] == "LQRWeights"
    assert doc["stability"]["verdict"] == "stable"
    assert load_gains(tmp_path / "g.json").controller == c
    exact = fc.design_lqg(sys, lqr, sensors=fc.Sensors(), sample_time=0.01, Qn=1e-3,
                          Rn=1e-8 * np.eye(2))
    doc = json.loads(save_gains(tmp_path / "e.json", exact, arm=arm).read_text())
    got, want = _run_from_file(doc, arm, exact)  # the file alone gives the LQG's torques
    assert np.abs(want).max() > 1e-3
    assert np.allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


def test_version_1_files_keep_loading(tmp_path, arm, design):
    doc = json.loads(save_gains(tmp_path / "v2.json", design, arm=arm).read_text())
    v1 = {k: doc[k] for k in KEYS_V1 if k in doc}
    v1.update(schema_version=1, operating_point=doc["design"]["operating_point"],
              weights=doc["design"]["weights"])
    (tmp_path / "v1.json").write_text(json.dumps(v1))
    g = load_gains(tmp_path / "v1.json")
    assert g.schema_version == 1 and g.controller == design.controller()
    assert g.design_pose == (0.3, 0.1) and g.controller.weights.tip_error == 0.02
    assert g.stability is None and g.sections == {}


def test_newer_schema_is_refused_in_one_line(tmp_path, arm, design):
    p = save_gains(tmp_path / "x.json", design, arm=arm)
    doc = json.loads(p.read_text())
    doc["schema_version"] = 3
    p.write_text(json.dumps(doc))
    with pytest.raises(fc.GainsFileError, match=r"x.json: written with gains schema version "
                                                r"3, newer .* upgrade flexctl") as info:
        load_gains(p)
    assert "\n" not in str(info.value)


def test_docs_describe_every_section():
    text = DOCS.read_text()
    for key in KEYS:
        assert f"`{key}`" in text, key
    for word in ("law", "steps", "counts_to_rad", "tau_prev", "x_ref", "I1", "Ki",
                 "schema_version 1"):
        assert word in text


def test_every_signal_has_a_unit_and_a_meaning_with_tip_slopes(tmp_path):
    """Arms with joint-2 housing and payload inertias carry s1, s2 as states; a reduced LQG
    names its own states xi_k and its inputs *_dev: each is described, none by the fallback."""
    from flexctl.io.c_export import export_c
    from flexctl.io.schema import describe_signal

    arm = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), joint2_inertia=1e-4,
                                          payload_inertia=1e-5))
    assert {"s1", "s2", "ds1", "ds2"} <= set(arm.state_names)
    sys = fc.linearize(arm, 0.2, 0.1, outputs=DESIGN_OUTPUTS + ("gamma",))
    lqr = fc.design_lqr(sys, sample_time=0.01)
    sensors = fc.Sensors(noise_std=1e-4, quantization=2 * np.pi / 2**14)
    lqg = fc.design_lqg(sys, lqr, sensors=sensors, sample_time=0.01, Qn=1e-3)
    reduced = fc.reduce_lqg(lqg, 4, arm=arm).controller
    fallback = describe_signal("no_such_signal")["meaning"]
    delayed = fc.design_lqr(sys, sample_time=0.01, delay=1).controller()
    for name, ctrl in (("lqr", lqr.controller()), ("lqg", lqg), ("reduced", reduced),
                       ("delayed", delayed)):
        doc = json.loads(save_gains(tmp_path / f"{name}.json", ctrl, arm=arm).read_text())
        for signal, d in doc["signals"].items():
            assert d["unit"] and d["meaning"] != fallback, (name, signal, d)
        header = export_c(ctrl, tmp_path / name, arm=arm).header.read_text()
        assert "[]" not in header and fallback not in header, name
        if name == "lqr":
            assert "s1 [rad]: slope of link 1's tip" in header
    assert describe_signal("s1")["unit"] == "rad" and describe_signal("ds2")["unit"] == "rad/s"
    assert "joint-2 housing" in describe_signal("s1")["meaning"]
    assert describe_signal("gamma_dev")["unit"] == "rad"
