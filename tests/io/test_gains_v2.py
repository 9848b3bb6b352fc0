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


def test_law_signals_reference_and_feedforward_are_stated(tmp_path, arm, design):
    doc = json.loads(save_gains(tmp_path / "l.json", design.controller(feedforward="rigid"),
                                arm=arm).read_text())
    steps = doc["law"]["steps"]
    order = [next(i for i, s in enumerate(steps) if s.startswith(p))
             for p in ("x_ref", "e = x - x_ref", "tau = u0 - K e - Ki z + tau_ff",
                       "tau = saturate", "z = z + T", "tau_prev = tau")]
    assert order == sorted(order)
    assert doc["law"]["measured"] == list(arm.state_names)
    sig = doc["signals"]
    assert sig["U1_2"]["unit"] == "m" and f"link 1 at node 2, {arm.l1:.6g} m from the root" in \
        sig["U1_2"]["meaning"]
    assert sig["dU2_1"]["unit"] == "m/s" and sig["int_phi"]["unit"] == "rad s"
    assert sig["ddbeta_ref"]["unit"] == "rad/s^2" and sig["tau2"]["unit"] == "N m"
    assert all(name in sig for name in doc["gains"]["K"]["cols"])
    ff = doc["feedforward"]
    assert ff["type"] == "rigid" and ff["constants"] == rigid_feedforward_constants(arm)
    assert doc["reference"]["signals"][:2] == ["phi_ref", "beta_ref"]
    assert doc["sample_time"] == 0.01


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
    assert steps[1].startswith("e = (y - y0) - C (xp - x0) - D (tau_prev - u0)")
    assert steps[2].startswith("xf = xp + M e") and steps[-2].startswith("xp = x0 + A (xf")
    assert doc["measurements"]["signals"] == ["phi", "gamma"]
    assert doc["measurements"]["scaling"]["gamma"]["counts_to_rad"] == sensors.quantization
    assert doc["design"]["pose"] == pytest.approx([0.2, 0.1]) and \
        doc["design"]["weights"]["type"] == "LQRWeights"
    assert doc["stability"]["verdict"] == "stable"
    assert load_gains(tmp_path / "g.json").controller == c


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
