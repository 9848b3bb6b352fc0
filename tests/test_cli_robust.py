"""`flexctl certify` and `flexctl design robust` as a user runs them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexctl import load_gains
from flexctl.cli import EXIT_NOT_MET, main

SET = """\
payload_mass = [0.0, 0.01]
structural_damping = {values = [1e-3]}
delay_samples = [0, 1]
poses = [[0.768, 0.384]]

[requirements]
disk_margin = 0.2
"""


@pytest.fixture()
def files(tmp_path):
    (tmp_path / "set.toml").write_text(SET)
    gains = tmp_path / "lqg.json"
    assert main(["design", "lqg", "--elements", "2", "--preset", "textbook", "--out",
                 str(gains)]) == 0
    return tmp_path, gains


def test_certify_names_the_failing_delay_and_stores_the_verdict(files, capsys):
    tmp, gains = files
    capsys.readouterr()
    code = main(["certify", str(gains), "--uncertainty", str(tmp / "set.toml"), "--grid", "2",
                 "--write", "--table", str(tmp / "points.csv"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == EXIT_NOT_MET and out["verdict"] != "robust"
    assert out["points"] == 4 and out["requirements"]["disk_margin"] == 0.2
    assert (tmp / "points.csv").read_text().count("\n") == 5  # header and four points
    stored = load_gains(gains).certificate
    assert stored["verdict"] == out["verdict"] and stored["points"] == 4


def test_certify_of_a_design_that_holds_exits_zero(files, capsys):
    tmp, _ = files
    pd = tmp / "pd.json"
    assert main(["design", "pd", "--elements", "2", "--joint2", "motor", "--sample-time",
                 "1e-3", "--omega-hz", "1", "--out", str(pd)]) == 0
    (tmp / "easy.toml").write_text("payload_mass = [0.0, 0.005]\nstructural_damping = "
                                   "{values = [1e-3]}\nposes = [[0.768, 0.384]]\n")
    capsys.readouterr()
    code = main(["certify", str(pd), "--uncertainty", str(tmp / "easy.toml"), "--grid", "2",
                 "--disk-margin", "0.05"])
    text = capsys.readouterr().out
    assert code == 0, text
    assert text.startswith("The controller is robust over")


@pytest.mark.parametrize("content, match", [
    ("payload_mass = [1, 2, 3]", "payload_mass range must be"),
    ("payload = [0, 1]", "unknown uncertainty 'payload'"),
    ("payload_mass = [0, 0.01]\n[requirements]\ndisk = 0.3", "unknown requirement(s) disk"),
    ("not toml at all [", "not valid TOML"),
])
def test_a_bad_uncertainty_file_is_one_line_naming_the_file(files, capsys, content, match):
    tmp, gains = files
    bad = tmp / "bad.toml"
    bad.write_text(content)
    capsys.readouterr()
    assert main(["certify", str(gains), "--uncertainty", str(bad)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err and match in err


def test_design_robust_writes_a_certified_law_or_nothing(files, capsys):
    tmp, _ = files
    (tmp / "small.toml").write_text("payload_mass = [0.0, 0.005]\nstructural_damping = "
                                    "{values = [1e-3]}\nposes = [[0.768, 0.384]]\n")
    out = tmp / "robust.json"
    code = main(["design", "robust", "--elements", "2", "--sample-time", "1e-3", "--routes",
                 "collocated_pd", "--uncertainty", str(tmp / "small.toml"), "--disk-margin",
                 "0.05", "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert code == 0 and text.startswith("Certified robust: collocated_pd")
    gf = load_gains(out)
    assert gf.kind == "lti" and gf.certificate["verdict"] == "robust"
    none = tmp / "none.json"
    code = main(["design", "robust", "--elements", "2", "--sample-time", "1e-3", "--routes",
                 "collocated_pd", "--uncertainty", str(tmp / "small.toml"), "--disk-margin",
                 "0.99", "--out", str(none), "--quiet"])
    text = capsys.readouterr().out
    assert code == EXIT_NOT_MET and text.startswith("NO candidate meets the requirements")
    assert not none.exists()


@pytest.mark.parametrize("extra, expected", [([], "computed"),
                                              (["--feedforward", "rigid"], "rigid")])
def test_design_robust_adds_the_computed_torque_unless_told(monkeypatch, capsys, extra,
                                                            expected):
    import flexctl.design.robust as robust
    from flexctl.errors import DesignError

    seen = {}

    def fake(*args, **kwargs):
        seen.update(kwargs)
        raise DesignError("stopped after the arguments")

    monkeypatch.setattr(robust, "design_robust", fake)
    assert main(["design", "robust", "--elements", "2", "--quiet", *extra]) == 1
    assert "stopped after the arguments" in capsys.readouterr().err
    assert seen["feedforward"] == expected


def test_design_certify_prints_the_certificate_and_keeps_it(files, capsys):
    tmp, _ = files
    out = tmp / "lqg_cert.json"
    code = main(["design", "lqg", "--elements", "2", "--preset", "textbook", "--certify",
                 "--uncertainty", str(tmp / "set.toml"), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0 and "The controller is NOT robustly stable over" in text
    assert load_gains(out).certificate["requirements"]["disk_margin"] == 0.2
    assert main(["design", "lqr", "--elements", "2", "--certify"]) == 1  # continuous, delays
    assert "needs a sampled design" in capsys.readouterr().err


def test_compare_reports_the_certificates_gains_files_carry(files, capsys):
    tmp, plain = files
    certified = tmp / "lqg_cert.json"
    assert main(["design", "lqg", "--elements", "2", "--preset", "textbook", "--certify",
                 "--uncertainty", str(tmp / "set.toml"), "--out", str(certified)]) == 0
    stored = load_gains(certified).certificate
    capsys.readouterr()
    assert main(["compare", "--gains", str(certified), str(plain), "--quiet"]) == 0
    lines = capsys.readouterr().out.splitlines()
    said = [line for line in lines if "certificate stored in" in line]
    assert len(said) == 1  # the file without one says nothing of it
    assert said[0].startswith(f"lqg_cert: certificate stored in {certified}")
    assert f"{stored['verdict']} over {stored['points']} point(s)" in said[0]
    assert "not re-checked here" in said[0] and stored["failures"][0] in said[0]


def test_design_lqg_by_default_is_the_certified_lqg(tmp_path, capsys):
    # the default preset: robust over the default set's corners on the Table I arm at 2 ms
    gains = tmp_path / "lqg.json"
    assert main(["design", "lqg", "--out", str(gains)]) == 0
    text = capsys.readouterr().out
    assert "note: the certified LQG (flexctl.certified_lqg)" in text
    assert "less structural damping than the set's 1e-4 s" in text  # the Table I arm's
    c = load_gains(gains).controller
    assert c.feedforward == "rigid" and c.sample_time == 2e-3
    assert main(["certify", str(gains), "--grid", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] == "robust" and out["worst"]["disk_margin"]["disk_margin"] >= 0.4
    # an option changed (or another pose): no longer the preset, and the note says so
    for other in (["--process-noise", "1e-3"], ["--pose", "1.2,-1"]):
        assert main(["design", "lqg", "--elements", "2", *other]) == 0
        assert "not certified over any uncertainty set" in capsys.readouterr().out
    # the preset's own value typed out is still the preset
    assert main(["design", "lqg", "--elements", "2", "--design-damping", "1e-4"]) == 0
    assert "note: the certified LQG" in capsys.readouterr().out


def test_the_textbook_preset_is_the_previous_default(tmp_path):
    import flexctl as fc
    from flexctl.demo import DEMO_SENSORS
    from flexctl.design.lqr import DESIGN_OUTPUTS

    gains = tmp_path / "textbook.json"
    assert main(["design", "lqg", "--elements", "2", "--preset", "textbook",
                 "--out", str(gains)]) == 0
    c = load_gains(gains).controller
    arm = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2)))
    lin = fc.linearize(arm, 0.768, 0.384, outputs=DESIGN_OUTPUTS + ("gamma",))
    old = fc.design_lqg(lin, fc.design_lqr(lin, sample_time=2e-3).K, sensors=DEMO_SENSORS,
                        sample_time=2e-3, Qn=1e-3)
    assert c.feedforward == "none"
    np.testing.assert_allclose(c.K, old.K, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c.observer.L, old.observer.L, rtol=1e-12, atol=1e-15)
