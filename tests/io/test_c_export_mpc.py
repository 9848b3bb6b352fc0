"""C export of the MPC through OSQP's code generation: compiled, in the loop against the
Python MPC, measured, written all or nothing, and a one-line error without osqp."""

import ctypes
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import flexctl as fc
from flexctl.cli import main
from flexctl.errors import FileWriteError, MissingExtraError, ParameterError
from flexctl.io import c_mpc
from flexctl.io.c_export import export_c
from flexctl.io.sil import check_in_loop, compile_c, find_c_compiler

pytest.importorskip("osqp")
pytest.importorskip("daqp")

CC = find_c_compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler found (cc, gcc or clang): "
                                                 "the software-in-the-loop tests need one")
TS = 2e-3
END = (0.768, 0.384)
LIMIT = 0.03
#: C against the Python MPC (DAQP: the program's exact solution). OSQP stops when its primal
#: and dual residuals are below eps_abs + eps_rel * (size of the terms), 1e-8 each; the
#: Hessian's smallest eigenvalue is about 900 on these programs, so by strong convexity the
#: moves are within about 1e-8 (1 + |q|) / 900 of the optimum, |q| up to a few hundred at
#: the start of the step: some 1e-8 N m, which is what the runs show. 1e-6 N m (3e-5 of the
#: limit) leaves a factor of 100 for other machines and is far below any error in the law.
TOL = 1e-6


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm()  # Table I, 4 + 4 elements


@pytest.fixture(scope="module")
def mpcs(arm):
    common = dict(sample_time=TS, weights=None, torque_limit=LIMIT)
    return {
        "full": fc.design_mpc(arm, END, horizon=8, **common),
        "kalman_rate": fc.design_mpc(arm, END, horizon=8, rate_limit=5.0,
                                     measured=("phi", "gamma"), **common),
    }


@pytest.fixture(scope="module")
def exports(arm, mpcs, tmp_path_factory):
    out = tmp_path_factory.mktemp("mpc")
    return {k: export_c(c, out, name=f"mpc_{k}", arm=arm, check_time=0.6)
            for k, c in mpcs.items()}


@needs_cc
@pytest.mark.parametrize("kind", ["full", "kalman_rate"])
def test_compiled_mpc_in_the_loop_gives_the_python_torques(arm, exports, kind):
    ex = exports[kind]
    r = ex.solver["measured"]
    assert r["samples"] == 300 and r["peak"] == pytest.approx(LIMIT)
    # the limit is active on part of the run and not on the rest
    assert 20 <= r["saturated_samples"] <= 280, r
    assert r["max_abs"] <= TOL, r
    assert r["fallbacks"] == 0 and 1 <= r["iterations_max"] < ex.solver["settings"]["max_iter"]
    # the compiled folder as written, again, on another maneuver: a quintic to the pose
    compiled = compile_c(ex)
    again = check_in_loop(arm, compiled, fc.Maneuver(end=END, duration=0.3), 0.5)
    assert again["samples"] == 250 and again["saturated_samples"] >= 10
    assert again["max_abs"] <= TOL, again


@needs_cc
def test_a_float_export_agrees_to_its_looser_tolerance(arm, mpcs, tmp_path):
    # float has 7 digits: OSQP stops at 1e-5 (FLOAT_EPS) there, about 1e-5 N m on the moves
    ex = export_c(mpcs["kalman_rate"], tmp_path, name="mf", arm=arm, real="float",
                  check_time=0.3, solver_settings={"rho": 0.1})
    r = ex.solver["measured"]
    h = ex.header.read_text()
    assert "typedef float mf_real;" in h and "rho 0.1 (fixed" in h and "replay" not in h
    assert ex.solver["rho_replay"] is None
    assert ex.solver["settings"]["eps_abs"] == c_mpc.FLOAT_EPS
    assert r["samples"] == 150 and r["max_abs"] <= 1e-4 and r["fallbacks"] == 0, r


@needs_cc
def test_the_header_carries_the_measured_worst_case(exports):
    ex = exports["kalman_rate"]
    h = ex.header.read_text()
    r = ex.solver["measured"]
    assert f"OSQP iterations per step: worst {r['iterations_max']}, mean" in h
    m = re.search(r"Time per mpc_kalman_rate_step: worst ([0-9.]+) ms of CPU", h)
    assert m and float(m.group(1)) == pytest.approx(r["cpu_max"] * 1e3, abs=1e-4)
    assert "in closed loop on the nonlinear arm over 300 samples" in h
    assert f"eps_abs {c_mpc.OSQP_SETTINGS['eps_abs']!r}" in h and "OSQP 1." in h
    # rho chosen by the replay: the candidate with the fewest worst-case iterations
    rho, replay = ex.solver["settings"]["rho"], ex.solver["rho_replay"]
    assert set(replay) == set(c_mpc.RHO_CANDIDATES) and replay[rho] is not None
    assert all(w is None or w >= replay[rho] for w in replay.values())
    assert f"rho {rho!r} (fixed" in h and "in a replay of the check's programs" in h


def test_the_folder_keeps_the_c_interface(exports):
    ex = exports["full"]
    name = ex.name
    assert ex.folder.name == name and ex.header.parent == ex.folder
    files = {p.name for p in ex.folder.iterdir()}
    assert {f"{name}.h", f"{name}.c", f"{name}_workspace.c", f"{name}_workspace.h",
            "osqp_configure.h", "Makefile", "src", "inc"} <= files
    assert "emosqp.c" not in files  # OSQP's example program, with a main()
    assert not [p for p in ex.folder.parent.iterdir() if p.name.startswith(".")]
    h, c = ex.header.read_text(), ex.source.read_text()
    R = f"{name}_real"
    for sig in (f"void {name}_init({name}_state *s);",
                f"void {name}_init_measured({name}_state *s, const {R} *y);",
                f"void {name}_step({name}_state *s, const {R} *y, const {R} *ref, {R} *tau);",
                f"int {name}_fault(const {name}_state *s);"):
        assert sig in h
    assert "#include" not in h.split("*/", 1)[1]  # the header stands alone
    assert set(re.findall(r"#include\s+(\S+)", c)) == {
        "<math.h>", "<string.h>", '"osqp.h"', f'"{name}_workspace.h"', f'"{name}.h"'}
    assert not re.search(r"\b(malloc|calloc|free|printf)\b", c)
    assert ex.stamp in h and ex.stamp in c
    assert dict(ex.state_fields) == {"tau_prev": 2, "qp": 2, "fault": 2}
    assert ex.kind == "mpc" and ex.measured == exports["full"].controller.state_labels
    assert exports["kalman_rate"].measured == ("phi", "gamma")


@needs_cc
def test_a_non_finite_measurement_holds_the_torque(arm, exports):
    ex = exports["full"]
    lib = compile_c(ex)._lib
    dbl = ctypes.POINTER(ctypes.c_double)
    s = np.zeros(ex.state_size)
    ref = np.array([END[0], END[1], 0, 0, 0, 0], float)
    tau = np.zeros(2)
    lib.mpc_full_init(s.ctypes.data_as(dbl))
    y = arm.pose_state(0.0, 0.0)
    lib.mpc_full_step(s.ctypes.data_as(dbl), y.ctypes.data_as(dbl), ref.ctypes.data_as(dbl),
                      tau.ctypes.data_as(dbl))
    good = tau.copy()
    assert np.all(np.abs(good) <= LIMIT) and np.abs(good).max() == pytest.approx(LIMIT)
    assert lib.mpc_full_fault(s.ctypes.data_as(dbl)) == 0 and s[2] >= 1  # iterations
    y[0] = np.nan
    lib.mpc_full_step(s.ctypes.data_as(dbl), y.ctypes.data_as(dbl), ref.ctypes.data_as(dbl),
                      tau.ctypes.data_as(dbl))
    assert lib.mpc_full_fault(s.ctypes.data_as(dbl)) == 1
    np.testing.assert_array_equal(tau, good)


def test_a_failure_midway_leaves_nothing(arm, mpcs, tmp_path, monkeypatch):
    def fail(*args, **kwargs):
        raise RuntimeError("disk full")

    # after OSQP has generated its sources into the folder being built
    monkeypatch.setattr(c_mpc, "_makefile", fail)
    with pytest.raises(RuntimeError, match="disk full"):
        export_c(mpcs["full"], tmp_path / "out", name="m", arm=arm, check_time=0.01)
    assert list((tmp_path / "out").iterdir()) == []
    # an earlier export stays as it was
    old = tmp_path / "out" / "m"
    old.mkdir()
    (old / "m.h").write_text("earlier")
    with pytest.raises(RuntimeError, match="disk full"):
        export_c(mpcs["full"], tmp_path / "out", name="m", arm=arm, check_time=0.01,
                 force=True)
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["m"]
    assert [p.name for p in old.iterdir()] == ["m.h"] and (old / "m.h").read_text() == "earlier"
    monkeypatch.undo()
    with pytest.raises(ParameterError, match="force=True"):
        export_c(mpcs["full"], tmp_path / "out", name="m", arm=arm, check_time=0.01)


def test_without_osqp_a_one_line_error_names_the_extra(arm, mpcs, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "osqp", None)  # import osqp raises ImportError
    with pytest.raises(MissingExtraError) as err:
        export_c(mpcs["full"], tmp_path, name="m", arm=arm)
    msg = str(err.value)
    assert "\n" not in msg and "flexctl[mpc]" in msg and "osqp" in msg
    assert list(tmp_path.iterdir()) == []


def test_a_failed_code_generation_is_one_line_naming_the_extra(arm, mpcs, tmp_path,
                                                              monkeypatch):
    import osqp

    def codegen(self, folder, **kwargs):
        (Path(folder) / "half.c").write_text("/* half */")
        raise AssertionError("Codegen failed with error code 7")

    monkeypatch.setattr(osqp.OSQP, "codegen", codegen)
    with pytest.raises(c_mpc.CodegenError) as err:
        export_c(mpcs["full"], tmp_path, name="m", arm=arm, check_time=0.01)
    msg = str(err.value)
    assert "\n" not in msg and "error code 7" in msg and "flexctl[mpc]" in msg
    assert list(tmp_path.iterdir()) == []


def test_without_a_compiler_the_header_says_not_measured(arm, mpcs, tmp_path, monkeypatch):
    from flexctl.io import sil

    monkeypatch.setattr(sil, "find_c_compiler", lambda: None)
    ex = export_c(mpcs["full"], tmp_path, name="m", arm=arm, check_time=0.01)
    assert ex.solver["measured"] is None
    assert "Measured at export: not measured (no C compiler found at export)." in \
        ex.header.read_text()


def test_mpc_export_refusals(arm, mpcs, tmp_path):
    c = mpcs["full"]
    with pytest.raises(ParameterError, match="give arm="):
        export_c(c, tmp_path, name="m")
    with pytest.raises(ParameterError, match="design input"):
        export_c(c, tmp_path, name="m", arm=arm, torque_limit=0.05)
    with pytest.raises(ParameterError, match="solver_settings may set"):
        export_c(c, tmp_path, name="m", arm=arm, solver_settings={"polishing": True})
    with pytest.raises(ParameterError, match="positive integer"):
        export_c(c, tmp_path, name="m", arm=arm, solver_settings={"max_iter": 0.5})
    with pytest.raises(ParameterError, match="check_maneuver must be a Maneuver"):
        export_c(c, tmp_path, name="m", arm=arm, check_maneuver=(0.1, 0.2))
    with pytest.raises(ParameterError, match="taken by OSQP's generated"):
        export_c(c, tmp_path, name="osqp", arm=arm, check_time=0.01)
    other = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2)))
    with pytest.raises(ParameterError, match="designed for states"):
        export_c(c, tmp_path, name="m", arm=other)
    (tmp_path / "f").write_text("a file")
    with pytest.raises(FileWriteError, match="not a folder"):
        export_c(c, tmp_path, name="f", arm=arm, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


def test_export_c_command_writes_an_mpc_gains_file(tmp_path, capsys):
    gains = tmp_path / "mpc.json"
    assert main(["design", "mpc", "--elements", "2", "--horizon", "6", "--hold", "1",
                 "--out", str(gains)]) == 0
    capsys.readouterr()
    out = tmp_path / "c"
    assert main(["export-c", str(gains), "--out", str(out), "--name", "arm_mpc",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "mpc" and doc["folder"] == str(out / "arm_mpc")
    assert (out / "arm_mpc" / "arm_mpc.h").is_file()
    assert str(gains) in (out / "arm_mpc" / "arm_mpc.h").read_text()
    if CC is not None:
        r = doc["solver"]["measured"]
        assert r["samples"] == 500 and r["max_abs"] <= TOL and r["iterations_max"] >= 1
    assert main(["export-c", str(gains), "--out", str(out), "--name", "arm_mpc"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--force" in err
