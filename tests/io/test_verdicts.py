"""The stored stability verdict of a gains file is recomputed on load, not trusted."""

import json

import pytest

import flexctl as fc
from flexctl.cli import main
from flexctl.design.lqr import DESIGN_OUTPUTS


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), structural_damping=(1e-3, 1e-3)))


@pytest.fixture(scope="module")
def lqr_doc(arm, tmp_path_factory):
    path = tmp_path_factory.mktemp("g") / "lqr.json"
    fc.save_gains(path, fc.design_lqr(arm, sample_time=1e-3), arm=arm)
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def lqg_doc(arm, tmp_path_factory):
    path = tmp_path_factory.mktemp("g") / "lqg.json"
    sys_ = fc.linearize(arm, 0.0, 0.0, outputs=DESIGN_OUTPUTS + ("gamma",))
    lqr = fc.design_lqr(sys_, sample_time=1e-2)
    fc.save_gains(path, fc.design_lqg(sys_, lqr, sensors=fc.Sensors(noise_std=1e-4),
                                      sample_time=1e-2, Qn=1e-3), arm=arm)
    return json.loads(path.read_text())


def _negate_k(doc):
    doc["gains"]["K"]["data"] = [[-v for v in row] for row in doc["gains"]["K"]["data"]]


def _slower(doc):
    doc["sample_time"] = 0.01


def _scale_a(doc):
    A = doc["estimator"]["A"]
    A["data"] = [[10 * v for v in row] for row in A["data"]]


def _write(tmp_path, doc):
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("edit, which", [(_negate_k, "lqr"), (_slower, "lqr"),
                                         (_scale_a, "lqg"), (_negate_k, "lqg")])
def test_an_edited_file_is_refused_with_both_verdicts(tmp_path, lqr_doc, lqg_doc, edit, which):
    doc = json.loads(json.dumps(lqr_doc if which == "lqr" else lqg_doc))
    assert doc["stability"]["verdict"] == "stable"
    edit(doc)
    path = _write(tmp_path, doc)
    with pytest.raises(fc.GainsFileError) as err:
        fc.load_gains(path)
    msg = str(err.value)
    assert msg.startswith(str(path)) and "stored stability verdict 'stable' (spectral radius" \
        in msg and "'unstable' (spectral radius" in msg, msg
    gf = fc.load_gains(path, verdict="recompute")  # the explicit override
    assert gf.stability["verdict"] == "unstable" and gf.stability["value"] > 1.0
    assert gf.stability["stored"]["verdict"] == "stable"


def test_an_unedited_file_loads_with_its_verdict(tmp_path, lqr_doc, lqg_doc):
    for doc in (lqr_doc, lqg_doc):
        gf = fc.load_gains(_write(tmp_path, doc))
        assert gf.stability == doc["stability"]


def test_a_verdict_edited_to_stable_is_refused(tmp_path, lqr_doc):
    doc = json.loads(json.dumps(lqr_doc))
    _negate_k(doc)
    path = tmp_path / "x.json"
    fc.save_gains(path, fc.load_gains(_write(tmp_path, doc), verdict="recompute").controller,
                  arm=fc.FlexibleArm(fc.ArmParameters.from_dict(doc["arm"])))
    bad = json.loads(path.read_text())
    assert bad["stability"]["verdict"] == "unstable"
    bad["stability"]["verdict"] = "stable"
    with pytest.raises(fc.GainsFileError, match="verdict 'stable'.*'unstable'"):
        fc.load_gains(_write(tmp_path, bad))
    with pytest.raises(fc.ParameterError, match="verdict must be one of"):
        fc.load_gains(path, verdict="trust")


def test_export_c_refuses_an_edited_file_in_one_line(tmp_path, capsys, lqr_doc):
    doc = json.loads(json.dumps(lqr_doc))
    _negate_k(doc)
    path = _write(tmp_path, doc)
    for extra in ([], ["--force"]):
        assert main(["export-c", str(path), "--out", str(tmp_path / "c"), *extra]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "stored stability verdict 'stable'" in err
    assert not (tmp_path / "c").exists()
