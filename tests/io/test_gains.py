"""Gains files: exact round trips, refusal of corrupt or mismatched files, atomic writes."""

import json
import os

import numpy as np
import pytest

from flexctl import PD, ArmParameters, Controller, FlexibleArm, GainsFileError
from flexctl.design.lqr import LQRWeights, design_lqr
from flexctl.io.gains import KINDS, SCHEMA_VERSION, load_gains, register_kind, save_gains


@pytest.fixture(scope="module")
def arm():
    return FlexibleArm(ArmParameters(n_elements=(2, 3), structural_damping=(1e-4, 2e-4)))


@pytest.fixture(scope="module")
def lqr_design(arm):
    return design_lqr(arm, LQRWeights(tip_error=0.02, torque=0.07), pose=(0.3, 0.1),
                      integral=True, sample_time=0.004)


@pytest.fixture
def lqr_file(tmp_path, arm, lqr_design):
    return save_gains(tmp_path / "lqr.json", lqr_design, arm=arm, metadata={"note": "test"})


def _edit(path, change):
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("sample_time", [None, 0.001])
def test_pd_round_trip_is_exact(tmp_path, arm, sample_time):
    pd = PD.from_rigid_spec(arm, 2 * np.pi * 2.0, 0.7, sample_time=sample_time)
    g = load_gains(save_gains(tmp_path / "pd.json", pd, arm=arm))
    assert g.controller == pd and g.kind == "pd" and g.sample_time == sample_time
    assert g.params == arm.params
    assert g.labels["Kp"] == (("tau1", "tau2"), ("phi", "beta"))
    np.testing.assert_array_equal(g.gains["Kd"], np.diag(pd.kd))
    assert g.schema_version == SCHEMA_VERSION and g.flexctl_version


@pytest.mark.parametrize("options", [{}, {"feedforward": "rigid"}, {"target": (0.5, -0.25)}])
def test_lqr_round_trip_is_exact(tmp_path, arm, options):
    d = design_lqr(arm, pose=(0.3, 0.1))
    c = d.controller(**options)
    g = load_gains(save_gains(tmp_path / "lqr.json", c, arm=arm,
                              operating_point=d.operating_point, weights=d.weights))
    assert g.controller == c
    assert np.array_equal(g.controller.K, d.K)
    assert g.operating_point.pose == (0.3, 0.1)
    assert np.array_equal(g.operating_point.x0, d.operating_point.x0)
    assert np.array_equal(g.operating_point.y0, d.operating_point.y0)
    assert g.weights.to_dict() == d.weights.to_dict()


def test_lqr_design_with_integral_and_sample_time(lqr_file, lqr_design, arm):
    g = load_gains(lqr_file)
    assert g.controller == lqr_design.controller()
    assert np.array_equal(g.controller.Ki, lqr_design.Ki)
    assert g.sample_time == 0.004 and g.metadata == {"note": "test"}
    assert g.labels["K"][1] == arm.state_names
    assert g.labels["Ki"] == (("tau1", "tau2"), ("int_phi", "int_beta"))
    assert isinstance(g.weights, LQRWeights) and g.weights.tip_error == 0.02
    assert g.arm.n_x == arm.n_x
    doc = json.loads(lqr_file.read_text())
    assert doc["kind"] == "lqr" and doc["schema_version"] == SCHEMA_VERSION == 2
    assert doc["arm"] == arm.params.to_dict()


def test_weights_with_full_matrices_round_trip(tmp_path, arm):
    rng = np.random.default_rng(3)
    G = rng.normal(size=(arm.n_x, arm.n_x))
    w = LQRWeights(Q=G @ G.T + np.eye(arm.n_x), R=np.diag([3.0, 0.1]))
    d = design_lqr(arm, w)
    g = load_gains(save_gains(tmp_path / "w.json", d, arm=arm))
    assert np.array_equal(g.weights.Q, w.Q) and np.array_equal(g.weights.R, w.R)


@pytest.mark.parametrize("sample_time", [None, 0.002])
def test_lqg_round_trip_is_exact(tmp_path, arm, sample_time):
    from flexctl.design.lqg import design_lqg
    from flexctl.model.linearization import linearize

    d = design_lqr(arm, sample_time=sample_time)
    c = design_lqg(linearize(arm), d.K, method="luenberger", sample_time=sample_time)
    p = save_gains(tmp_path / "lqg.json", c, arm=arm, operating_point=d.operating_point,
                   weights=d.weights)
    g = load_gains(p)
    assert g.kind == "lqg" and g.sample_time == sample_time
    assert g.controller.to_dict() == c.to_dict()
    assert np.array_equal(g.controller.observer.L, c.observer.L)
    assert g.labels["K"] == (("tau1", "tau2"), arm.state_names)
    _edit(p, lambda doc: doc["estimator"]["L"]["data"].pop())
    with pytest.raises(GainsFileError, match="estimator.L must be"):
        load_gains(p)


class _Toy(Controller):
    """A controller of a kind registered in one line."""

    kind = "toy"

    def __init__(self, gain, sample_time=None):
        self.gain, self.sample_time = np.asarray(gain, float), sample_time

    def output(self, arm, t, xc, x, ref):
        return -self.gain @ x[:2]

    def to_dict(self):
        return {"kind": "toy", "sample_time": self.sample_time,
                "gains": {"G": {"rows": ["tau1", "tau2"], "cols": ["U1_1", "U1_2"],
                                "data": self.gain.tolist()}},
                "estimator": {"L": {"rows": ["U1_1"], "cols": ["phi"], "data": [[0.5]]},
                              "order": 1},
                "label": "x"}

    @classmethod
    def from_dict(cls, d):
        assert d["label"] == "x" and d["estimator"]["order"] == 1
        return cls(d["gains"]["G"]["data"], d["sample_time"])


def test_registering_a_kind_takes_one_line(tmp_path):
    register_kind("toy", _Toy)
    try:
        c = _Toy([[0.1, 1 / 3], [2.0, -7e-5]], sample_time=0.01)
        g = load_gains(save_gains(tmp_path / "toy.json", c))
        assert np.array_equal(g.controller.gain, c.gain) and g.sample_time == 0.01
        assert g.estimator["order"] == 1
    finally:
        KINDS.pop("toy")
    assert "lqg" in KINDS


# ------------------------------------------------------------ refused files
@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.5, 0.9, 0.999])
def test_truncated_files_are_refused(lqr_file, fraction):
    text = lqr_file.read_text()
    lqr_file.write_text(text[: int(len(text) * fraction)])
    with pytest.raises(GainsFileError, match="truncated|empty") as err:
        load_gains(lqr_file)
    assert str(lqr_file) in str(err.value)


def test_malformed_json_is_refused(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text('{"schema_version": 1,, }')
    with pytest.raises(GainsFileError, match="not valid JSON at line 1"):
        load_gains(p)
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(GainsFileError, match="cannot read"):
        load_gains(p)
    p.write_text("[1, 2]")
    with pytest.raises(GainsFileError, match="JSON object"):
        load_gains(p)
    with pytest.raises(GainsFileError, match="cannot read"):
        load_gains(tmp_path / "missing.json")


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("gains"), "missing key.*gains"),
    (lambda d: d.update(extra=1), "unknown key.*extra"),
    (lambda d: d.update(schema_version=3), "schema version 3, newer than this flexctl"),
    (lambda d: d.update(schema_version=0), "unsupported schema_version 0"),
    (lambda d: d.update(schema_version="1"), "schema_version must be an integer"),
    (lambda d: d.update(kind="nmpc"), "unknown controller kind 'nmpc'"),
    (lambda d: d.update(sample_time="fast"), "sample_time"),
    (lambda d: d.update(sample_time=-1.0), "sample_time"),
    (lambda d: d.update(gains=[1, 2]), "gains has the wrong type"),
    (lambda d: d["gains"]["K"]["data"].pop(), r"gains.K must be \(2, 14\).*got \(1, 14\)"),
    (lambda d: d["gains"]["K"]["cols"].pop(), r"gains.K must be \(2, 13\)"),
    (lambda d: d["gains"]["K"]["data"][0].__setitem__(3, "x"), "gains.K.data"),
    (lambda d: d["gains"]["Ki"].update(cols=["int_beta", "int_phi"]), "gains.Ki must map"),
    (lambda d: d["arm"].update(n_elements=[4, 4]), "the arm has 20 states"),
    (lambda d: d["arm"].update(length=[-1, 1]), "invalid arm parameters.*length"),
    (lambda d: d["design"]["operating_point"].update(x0=[0.0] * 3),
     "operating_point.x0 must have 14"),
    (lambda d: d["settings"].update(feedforward="magic"), "invalid lqr controller.*feedforward"),
    (lambda d: d["design"]["weights"].update(torque=-1), "invalid weights.*torque"),
    (lambda d: d["design"]["weights"].update(Q="abc"), "lqr.json: .*Q"),
    (lambda d: d["design"]["operating_point"].update(pose=[1.0, 2.0]), "pose .* contradicts x0"),
    (lambda d: d["gains"]["K"].update(cols=d["gains"]["K"]["cols"][::-1]), "another order"),
    (lambda d: d["gains"]["K"]["data"][0].__setitem__(0, 10**400), "lqr.json: "),
])
def test_mismatched_or_mistyped_files_are_refused(lqr_file, change, message):
    with pytest.raises(GainsFileError, match=message) as info:
        load_gains(_edit(lqr_file, change))
    assert str(info.value).startswith(str(lqr_file))


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_numbers_are_refused(lqr_file, token):
    doc = json.loads(lqr_file.read_text())
    doc["gains"]["K"]["data"][1][2] = 12345.678
    lqr_file.write_text(json.dumps(doc).replace("12345.678", token))
    with pytest.raises(GainsFileError, match="finite"):
        load_gains(lqr_file)


def test_non_diagonal_pd_gain_is_refused(tmp_path, arm):
    p = save_gains(tmp_path / "pd.json", PD(), arm=arm)
    _edit(p, lambda d: d["gains"]["Kp"]["data"][0].__setitem__(1, 0.1))
    with pytest.raises(GainsFileError, match="diagonal"):
        load_gains(p)


# ------------------------------------------------------------ atomic writes
def test_failed_serialisation_writes_nothing(tmp_path, arm):
    target = tmp_path / "out.json"
    with pytest.raises(GainsFileError, match="cannot write"):
        save_gains(target, PD(), arm=arm, metadata={"bad": float("nan")})
    with pytest.raises(GainsFileError, match="cannot write"):
        save_gains(target, PD(), metadata={"bad": object()})
    assert os.listdir(tmp_path) == []


def test_mismatched_arm_is_refused_before_writing(tmp_path, lqr_design):
    with pytest.raises(GainsFileError, match="the arm has 20 states"):
        save_gains(tmp_path / "x.json", lqr_design, arm=FlexibleArm())
    assert os.listdir(tmp_path) == []


def test_failed_rename_keeps_the_old_file(tmp_path, arm, monkeypatch):
    target = save_gains(tmp_path / "pd.json", PD(), arm=arm)
    before = target.read_text()

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr("flexctl.io.files.os.replace", boom)
    with pytest.raises(OSError, match="disk full"):
        save_gains(target, PD(kp=(1.0, 2.0)), arm=arm)
    assert target.read_text() == before
    assert os.listdir(tmp_path) == ["pd.json"]


def test_gains_file_keeps_a_real_arm_and_its_operating_point(tmp_path):
    """Tip inertias, gravity and friction travel with the gains; u0 is the holding torque."""
    real = FlexibleArm(ArmParameters(n_elements=(2, 2), joint2_inertia=1e-3, payload_inertia=1e-4,
                                     gravity=9.81, coulomb_friction=(0.02, 0.01)))
    design = design_lqr(real, pose=(0.3, 0.1))
    path = save_gains(tmp_path / "real.json", design, arm=real)
    back = load_gains(path)
    assert back.params == real.params
    assert back.controller == design.controller()
    np.testing.assert_allclose(back.controller.u0, real.equilibrium((0.3, 0.1)).u0, rtol=1e-12)
    assert "s1" in back.controller.state_labels and "s2" in back.controller.state_labels
