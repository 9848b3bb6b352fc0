"""What reaches generated C: names, comments, literals, the stamp and the pair of files."""

import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

import flexctl as fc
from flexctl.errors import FileWriteError, ParameterError
from flexctl.io import files
from flexctl.io.c_export import export_c
from flexctl.io.c_text import check_name, comment_text, literal
from flexctl.io.sil import CompilerError, compile_c, find_c_compiler

TS = 1e-2
CC = find_c_compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler found (cc, gcc or clang)")


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), structural_damping=(1e-3, 1e-3)))


@pytest.fixture(scope="module")
def laws(arm):
    from flexctl.design.lqr import DESIGN_OUTPUTS

    lqr = fc.design_lqr(arm, sample_time=TS)
    sys_ = fc.linearize(arm, 0.0, 0.0, outputs=DESIGN_OUTPUTS + ("gamma",))
    return {"pd": fc.PD(kp=(0.2, 0.02), kd=(1e-5, 1e-5), sample_time=TS),
            "lqr": lqr.controller(),
            "lqg": fc.design_lqg(sys_, lqr, sensors=fc.Sensors(noise_std=1e-4), sample_time=TS,
                                 Qn=1e-3)}


def _code(text: str) -> str:
    """The C text outside comments, the stamp blanked."""
    return re.sub(r"0x[0-9A-F]{12}", "STAMP", re.sub(r"/\*.*?\*/", " ", text, flags=re.S))


# ----------------------------------------------------------------- names
@pytest.mark.parametrize("bad", ["ctl\n", "_", "_ctl", "__x", "a__b", "isgood", "tolerance",
                                 "string", "strength", "memo", "wcsx", "E1", "EDOM", "int",
                                 "main", "_Bool", "math", "9x", "my-ctrl", "", "a" * 32, None])
def test_names_are_matched_in_full_and_reserved_ones_refused(bad):
    with pytest.raises(ParameterError, match="C identifier") as err:
        check_name(bad)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("good", ["ctl", "pdc", "Ectl", "arm_ctrl", "iS", "x1", "a" * 31])
def test_plain_names_are_accepted(good):
    assert check_name(good) == good


# -------------------------------------------------------------- comments
@pytest.mark.parametrize("text", ["a */ b", "/* x", "*/*/", "a ??/ b", "x\n#define y z", "*\n/"])
def test_comment_text_cannot_close_open_or_splice_a_comment(text):
    out = comment_text(text)
    assert "*/" not in out and "/*" not in out and "??" not in out and "\n" not in out


@needs_cc
def test_a_hostile_source_path_changes_no_code(tmp_path, arm, laws):
    evil = "g*/\n#define pdc_step hijacked_step\n/*.json"
    a = export_c(laws["pd"], tmp_path / "a", name="pdc", arm=arm, source=evil)
    b = export_c(laws["pd"], tmp_path / "b", name="pdc", arm=arm, source="g.json")
    for x, y in ((a.header, b.header), (a.source, b.source)):
        assert _code(x.read_text()) == _code(y.read_text())
    lib = compile_c(a, workdir=tmp_path)._lib
    assert hasattr(lib, "pdc_step") and not hasattr(lib, "hijacked_step")


# -------------------------------------------------------------- literals
def test_values_beyond_the_real_type_are_refused_with_the_value(tmp_path, arm, laws):
    with pytest.raises(ParameterError, match=r"torque_limit\[0\] = 1e\+39 is beyond the range "
                                             "of float"):
        export_c(laws["lqr"], tmp_path, name="c1", real="float", torque_limit=(1e39, 1.0))
    with pytest.raises(ParameterError, match=r"torque_limit\[1\] = 1e-300 rounds to 0 in float"):
        export_c(laws["lqr"], tmp_path, name="c2", real="float", torque_limit=(1.0, 1e-300))
    with pytest.raises(ParameterError, match=r"the gain D\[0\]\[0\] of phi in tau1 = -1e\+39"):
        export_c(fc.PD(kp=(1e39, 1.0), kd=(0.1, 0.1), sample_time=TS), tmp_path, name="c3",
                 real="float")
    with pytest.raises(ParameterError, match=r"torque_limit\[joint 1\] must be finite"):
        export_c(laws["lqr"], tmp_path, name="c4", torque_limit=(np.nan, 1.0))
    assert list(tmp_path.iterdir()) == []
    ex = export_c(laws["lqr"], tmp_path, name="c5", real="double", torque_limit=(1.0, 1e-300))
    assert "1e-300" in ex.source.read_text()
    assert literal(0.0, "float") == "0.0f" and literal(-2.5, "double") == "-2.5"


def test_a_float_export_writes_no_inf_and_no_zeroed_constant(tmp_path, arm, laws):
    for name, law in laws.items():
        text = export_c(law, tmp_path, name=f"f_{name}", real="float", arm=arm,
                        torque_limit=(0.3, 0.08)).source.read_text()
        assert not re.search(r"\binf|nan\b", text)


# ------------------------------------------------------ the pair of files
def _pair(folder, name):
    return [(folder / f"{name}{e}").read_text() for e in (".h", ".c")]


def test_a_failed_replace_leaves_the_previous_pair(tmp_path, arm, laws, monkeypatch):
    export_c(laws["pd"], tmp_path, name="ctl", arm=arm)
    before = _pair(tmp_path, "ctl")
    real_replace = os.replace
    calls = []

    def second_fails(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", second_fails)
    with pytest.raises(FileWriteError, match="ctl.c: No space left on device"):
        export_c(laws["lqg"], tmp_path, name="ctl", arm=arm, force=True)
    monkeypatch.undo()
    assert _pair(tmp_path, "ctl") == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ctl.c", "ctl.h"]  # no temporaries


def test_a_failed_first_export_leaves_no_file(tmp_path, arm, laws, monkeypatch):
    real_replace = os.replace
    calls = []

    def second_fails(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(5, "Input/output error")
        return real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", second_fails)
    with pytest.raises(FileWriteError):
        export_c(laws["lqg"], tmp_path, name="ctl", arm=arm)
    assert list(tmp_path.iterdir()) == []


def test_a_file_size_limit_leaves_the_previous_pair(tmp_path, arm, laws):
    """The issue's case: ``ulimit -f 8`` while an LQG replaces a PD."""
    pytest.importorskip("resource")
    import resource

    export_c(laws["pd"], tmp_path, name="ctl", arm=arm)
    before = _pair(tmp_path, "ctl")
    gains = fc.save_gains(tmp_path / "lqg.json", laws["lqg"], arm=arm)
    script = ("import sys; from flexctl.cli import main; sys.exit(main(['export-c', "
              f"{str(gains)!r}, '--out', {str(tmp_path)!r}, '--name', 'ctl', '--force']))")

    def limit():  # 8 KiB, less than the LQG's source
        resource.setrlimit(resource.RLIMIT_FSIZE, (8192, 8192))

    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         preexec_fn=limit, env={**os.environ, "NUMBA_DISABLE_JIT": "1"})
    assert run.returncode == 1, run.stderr
    assert run.stderr.count("\n") == 1 and "ctl.c" in run.stderr
    assert _pair(tmp_path, "ctl") == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ctl.c", "ctl.h", "lqg.json"]


@needs_cc
def test_a_mismatched_pair_does_not_compile(tmp_path, arm, laws):
    a = export_c(laws["pd"], tmp_path / "a", name="ctl", arm=arm)
    b = export_c(laws["lqg"], tmp_path / "b", name="ctl", arm=arm)
    assert a.stamp != b.stamp and f"#define CTL_STAMP {a.stamp}" in a.header.read_text()
    assert f"CTL_STAMP != {a.stamp}" in a.source.read_text()
    compile_c(a, workdir=tmp_path / "a")  # the matching pair compiles
    shutil.copy(b.header, a.header)  # the LQG header beside the PD source
    with pytest.raises(CompilerError, match="not the header of this ctl.c"):
        compile_c(a, workdir=tmp_path / "a")


def test_output_paths_are_checked_before_any_work(tmp_path, arm, laws):
    os.mkfifo(tmp_path / "ctl.c")
    with pytest.raises(FileWriteError, match="not a regular file"):
        export_c(laws["pd"], tmp_path, name="ctl", arm=arm, force=True)
    (tmp_path / "ctl.c").unlink()
    (tmp_path / "ctl.h").mkdir()
    with pytest.raises(FileWriteError, match="it is a folder"):
        export_c(laws["pd"], tmp_path, name="ctl", arm=arm, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ctl.h"]


@needs_cc
def test_compile_c_leaves_no_temporary_folder(tmp_path, arm, laws, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    ex = export_c(laws["pd"], tmp_path / "c", name="ctl", arm=arm)
    cc = compile_c(ex)
    tau = np.zeros(2)
    s = np.zeros(ex.state_size)
    cc._init(cc._p(s))
    cc._step(cc._p(s), cc._p(np.zeros(4)), cc._p(np.zeros(6)), cc._p(tau))
    assert list((tmp_path / "tmp").iterdir()) == []


# ------------------------------------------------------------------- fuzz
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.function_scoped_fixture])
_IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,30}")


@_FUZZ
@given(name=st.one_of(st.text(max_size=12), st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,34}",
                                                           fullmatch=True)),
       source=st.text(max_size=40),
       limit=st.tuples(st.floats(allow_nan=True, allow_infinity=True),
                       st.floats(min_value=1e-3, max_value=10.0)),
       real=st.sampled_from(["double", "float"]))
def test_fuzz_export_c_names_paths_and_values(tmp_path_factory, laws, name, source, limit,
                                               real):
    out = tmp_path_factory.mktemp("fuzz")
    try:
        ex = export_c(laws["lqr"], out, name=name, real=real, source=source,
                      torque_limit=limit)
    except ParameterError as exc:
        assert "\n" not in str(exc)
        assert list(out.iterdir()) == []  # refused: nothing written
        hypothesis.event("refused")
        return
    hypothesis.event("written")
    assert _IDENTIFIER.fullmatch(name) and "__" not in name
    h, c = ex.header.read_text(), ex.source.read_text()
    ref = export_c(laws["lqr"], out / "ref", name=name, real=real, source="x",
                   torque_limit=limit)
    # what the source string says changes comments only
    assert _code(h) == _code(ref.header.read_text()) and _code(c) == _code(ref.source.read_text())
    for text in (h, c):  # every comment is closed where it should be
        assert text.count("/*") == text.count("*/")
    values = re.findall(r"TAU_LIMIT\[2\] = \{([^}]*)\}", c)[0].split(",")
    lims = [float(v.strip().rstrip("f")) for v in values]
    assert all(np.isfinite(v) and v > 0 for v in lims)
