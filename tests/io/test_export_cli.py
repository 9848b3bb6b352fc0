"""The export-c command: C code from a gains file, operation count, one-line refusals."""

import json

from flexctl import ArmParameters, FlexibleArm, design_lqr, save_gains
from flexctl.cli import main


def test_export_c_from_a_gains_file(tmp_path, capsys):
    arm = FlexibleArm(ArmParameters(n_elements=(2, 2)))
    gains = save_gains(tmp_path / "lqr.json", design_lqr(arm, sample_time=0.002,
                                                         integral=True), arm=arm,
                       torque_limit=(1.0, 0.2))
    out = tmp_path / "c"
    assert main(["export-c", str(gains), "--out", str(out), "--name", "arm_ctrl",
                 "--real", "float"]) == 0
    text = capsys.readouterr().out
    assert "operations per sample:" in text and "float" in text
    header = (out / "arm_ctrl.h").read_text()
    assert str(gains) in header and "|tau1| <= 1.0 N m" in header
    assert "typedef float arm_ctrl_real;" in header
    # again: refused without --force, in one line, files untouched
    before = (out / "arm_ctrl.c").read_text()
    assert main(["export-c", str(gains), "--out", str(out), "--name", "arm_ctrl"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--force" in err
    assert (out / "arm_ctrl.c").read_text() == before
    assert main(["export-c", str(gains), "--out", str(out), "--name", "arm_ctrl", "--force",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["operations"]["flops"] > 0 and doc["real"] == "double"


def test_export_c_refusals(tmp_path, capsys):
    arm = FlexibleArm(ArmParameters(n_elements=(2, 2)))
    cont = save_gains(tmp_path / "cont.json", design_lqr(arm), arm=arm)
    assert main(["export-c", str(cont), "--out", str(tmp_path / "c")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "continuous" in err and "--sample-time" in err
    samp = save_gains(tmp_path / "s.json", design_lqr(arm, sample_time=0.01), arm=arm)
    assert main(["export-c", str(samp), "--out", str(tmp_path / "c"), "--name", "9x"]) == 1
    assert "C identifier" in capsys.readouterr().err
    doc = json.loads(samp.read_text())
    doc["schema_version"] = 7
    samp.write_text(json.dumps(doc))
    assert main(["export-c", str(samp), "--out", str(tmp_path / "c")]) == 1
    assert "newer" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_export_c_of_a_reduced_lqg(tmp_path, capsys):
    from flexctl import Sensors, design_lqg, linearize
    from flexctl.design.lqr import DESIGN_OUTPUTS

    arm = FlexibleArm(ArmParameters(n_elements=(2, 2), structural_damping=(1e-3, 1e-3)))
    sys = linearize(arm, 0.0, 0.0, outputs=DESIGN_OUTPUTS + ("gamma",))
    lqg = design_lqg(sys, design_lqr(sys, sample_time=0.01), sensors=Sensors(noise_std=1e-4),
                     sample_time=0.01, Qn=1e-3)
    gains = save_gains(tmp_path / "lqg.json", lqg, arm=arm)
    assert main(["export-c", str(gains), "--out", str(tmp_path / "c"), "--reduce", "8",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "reduced_lqg" and doc["state_size"] == 2 + 8 + 2
    assert doc["reduction"]["stability"]["verdict"] == "stable"
    assert doc["reduction"]["full_order"] == arm.n_x + 2
    full = json.loads(json.dumps(doc))  # the full controller costs more per sample
    assert main(["export-c", str(gains), "--out", str(tmp_path / "f"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["operations"]["flops"] > \
        full["operations"]["flops"]
    pd = save_gains(tmp_path / "lqr.json", design_lqr(arm, sample_time=0.01), arm=arm)
    assert main(["export-c", str(pd), "--out", str(tmp_path / "x"), "--reduce", "4"]) == 1
    assert "--reduce applies to an lqg" in capsys.readouterr().err


def test_export_c_refuses_a_law_whose_loop_is_unstable_unless_forced(tmp_path, capsys):
    gains = tmp_path / "pd.json"
    # the paper's PD on beta, sampled: its 325 Hz mode grows on the undamped Table I arm
    assert main(["design", "pd", "--sample-time", "1e-3", "--out", str(gains)]) == 0
    assert "NOT stable" in capsys.readouterr().out
    out = tmp_path / "c"
    assert main(["export-c", str(gains), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "is NOT stable: no code written (--force writes it anyway)" in err
    assert not out.exists()
    assert main(["export-c", str(gains), "--out", str(out), "--force"]) == 0
    capsys.readouterr()
    assert main(["export-c", str(gains), "--out", str(out), "--force"]) == 0  # replaces
    capsys.readouterr()
    assert main(["export-c", str(gains), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "exist(s); --force replaces them" in err and "force=True" not in err
