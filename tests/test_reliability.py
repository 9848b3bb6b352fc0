"""Hostile and careless input: every run ends, every error is one line, files stay intact.

Each test here is a regression test of a failure found by trying hard to break the
toolbox: a hang, a raw traceback, silent garbage, a widened file mode.
"""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest

import flexctl
from flexctl.cli import main
from flexctl.errors import one_line
from flexctl.io.files import atomic_write_text, strict_json_dumps, strict_json_loads


@pytest.fixture(scope="module")
def arm():
    return flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))


@pytest.fixture(scope="module")
def maneuver():
    return flexctl.Maneuver(end=(0.5, 0.2), duration=0.2, profile="quintic")


# ----------------------------------------------------------------- every run ends
@pytest.mark.parametrize("backend", ["scipy", "compiled"])
@pytest.mark.parametrize("rate", [1e150, 1e160, 1e300])
def test_an_overflowing_start_ends_with_a_simulation_error(arm, maneuver, backend, rate):
    x0 = arm.pose_state(0.0, 0.0)
    x0[arm.n_q + arm.i_phi] = rate  # dphi(0)
    with pytest.raises(flexctl.SimulationError, match=r"failed at t = .* s: "):
        flexctl.simulate(arm, flexctl.PD(), maneuver, 0.05, x0=x0, backend=backend)


@pytest.mark.parametrize("backend", ["scipy", "compiled"])
def test_a_start_state_of_1e300_ends(arm, maneuver, backend):
    with pytest.raises(flexctl.SimulationError, match="not finite|step size"):
        flexctl.simulate(arm, flexctl.PD(), maneuver, 0.05, x0=np.full(arm.n_x, 1e300),
                         backend=backend)


@pytest.mark.parametrize("backend", ["scipy", "compiled"])
def test_the_evaluation_budget_bounds_a_run(arm, maneuver, backend):
    with pytest.raises(flexctl.SimulationError, match="max_nfev = 200"):
        flexctl.simulate(arm, flexctl.PD(), maneuver, 0.3, backend=backend, max_nfev=200)
    with pytest.raises(flexctl.ParameterError, match="max_nfev"):
        flexctl.simulate(arm, flexctl.PD(), maneuver, 0.3, max_nfev=0)


def test_a_healthy_run_is_not_taken_for_a_stalled_one(maneuver, monkeypatch):
    # an arm at rest in its static equilibrium under gravity: its derivative is round-off,
    # so scipy's first-step probe evaluates at the end of the span; the progress check
    # must look at where the solver stands, not at the furthest time evaluated
    from flexctl.sim import simulation

    monkeypatch.setattr(simulation._Guard, "CHECK_EVERY", 100)
    vertical = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2), gravity=9.81))
    res = flexctl.simulate(vertical, flexctl.PD(), maneuver, 0.3, backend="scipy")
    assert res.success and res.nfev > 300
    # a real stall still stops: a step size driven to the float spacing by a blow-up
    x0 = vertical.pose_state(0.0, 0.0)
    x0[vertical.n_q + vertical.i_phi] = 1e150
    with pytest.raises(flexctl.SimulationError, match="failed at t = "):
        flexctl.simulate(vertical, flexctl.PD(), maneuver, 0.3, x0=x0, backend="scipy")


def test_sampled_runs_share_the_budget(arm, maneuver):
    pd = flexctl.PD(sample_time=1e-3)
    with pytest.raises(flexctl.SimulationError, match="max_nfev"):
        flexctl.simulate(arm, pd, maneuver, 0.3, backend="compiled", max_nfev=500)
    assert flexctl.simulate(arm, pd, maneuver, 0.3, backend="compiled").success


def test_angles_beyond_any_arm_are_refused():
    with pytest.raises(flexctl.ParameterError, match=r"end angles must be within \+-1000 rad"):
        flexctl.Maneuver(end=(1e100, 0.0))
    assert main(["simulate", "--end", "1e100,0"]) == 1


def test_a_compiled_run_stops_on_ctrl_c(tmp_path):
    # A long compiled run in a child process: SIGINT ends it at once, with code 130, one line.
    # The child first makes the same call briefly, so that nothing is left to compile (a
    # compile in progress cannot be interrupted) when the signal comes.
    script = tmp_path / "long.py"
    script.write_text(
        # Ctrl-C as in a terminal: a shell without job control starts background commands
        # with SIGINT ignored, and the child of such a test run would inherit that
        "import signal\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "import contextlib, io, sys\n"
        "from flexctl.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):  # imports, and the same kernels\n"
        "    main(['simulate', '--elements', '24', '--t-final', '0.002', '--dt-out', '0.001'])\n"
        "print('started', flush=True)\n"
        "sys.exit(main(['simulate', '--elements', '24', '--t-final', '400', "
        "'--dt-out', '0.1']))\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout.readline().strip() == "started", proc.communicate(timeout=60)[1]
        time.sleep(2.0)  # well into the compiled run
        assert proc.poll() is None, proc.communicate(timeout=60)[1]
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        try:  # communicate drains both pipes: a full one would block the child
            _, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            tail = proc.communicate()[1][-2000:]
            pytest.fail(f"still running 120 s after Ctrl-C; stderr: {tail}")
        waited = time.monotonic() - t0
    finally:
        proc.kill()
    err = err.strip().splitlines()
    assert proc.returncode == 130 and err == ["flexctl: interrupted"], (proc.returncode, err)
    assert waited < 30


def test_sweeps_and_outputs_have_caps(arm, maneuver):
    assert main(["modes", "--sweep", "100000000"]) == 1
    with pytest.raises(flexctl.ParameterError, match="GiB"):
        flexctl.simulate(arm, flexctl.PD(), maneuver, 1.0, dt_out=1e-7)
    big = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(100, 100)))
    with pytest.raises(flexctl.ParameterError, match="GiB"):
        flexctl.simulate(big, flexctl.PD(), maneuver, 1.0, dt_out=1e-6)


@pytest.mark.parametrize("limit", ["1", True, ("1", 1), (True, 1.0), b"1"])
def test_torque_limits_must_be_numbers(arm, maneuver, limit):
    with pytest.raises(flexctl.ParameterError, match="torque_limit"):
        flexctl.simulate(arm, flexctl.PD(), maneuver, 0.05, torque_limit=limit)


def test_more_modes_than_elements_are_refused(arm, maneuver):
    with pytest.raises(flexctl.ParameterError, match=r"modes\[link 1\].* from 1 to 2 .*got 99"):
        flexctl.simulate(arm, flexctl.PD(), maneuver, 0.05, modes=99)


# ----------------------------------------------------------------- silent garbage
@pytest.mark.parametrize("field, value, match", [
    ("mass_per_length", 1e-308, r"mass_per_length\[link 1\] = 1e-308 kg/m .*\[1e-12, 1e\+06\]"),
    ("length", 1e308, r"length\[link 1\] .* m is outside"),
    ("flexural_rigidity", 1e308, r"flexural_rigidity\[link 1\] .* N m\^2"),
    ("hub_inertia", 5e-324, r"hub_inertia = 5e-324 kg m\^2 is outside"),
    ("payload_mass", 1e-30, r"payload_mass .* \(or 0\)"),
    ("structural_damping", 1e9, r"structural_damping\[link 1\]"),
])
def test_implausible_parameters_are_refused_with_their_range(field, value, match):
    with pytest.raises(flexctl.ParameterError, match=match):
        flexctl.ArmParameters(**{field: value})


def test_json_output_is_strict(capsys):
    text = strict_json_dumps({"a": float("nan"), "b": [1.0, float("inf")], "c": 2})
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": 2}
    assert main(["simulate", "--end", "5,0", "--t-final", "0.5", "--json"]) == 0
    out = capsys.readouterr().out
    json.loads(out, parse_constant=lambda name: pytest.fail(f"{name} in JSON output"))


# ----------------------------------------------------------------- files
def test_a_replaced_file_keeps_its_mode(tmp_path):
    path = tmp_path / "g.json"
    path.write_text("{}")
    os.chmod(path, 0o600)
    atomic_write_text(path, "{\"a\": 1}\n")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert path.read_text() == "{\"a\": 1}\n"


def test_a_symlink_is_written_through(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    atomic_write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


def test_stale_temporaries_of_dead_writers_are_removed(tmp_path):
    target = tmp_path / "g.json"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".g.json-{dead.pid}-abc123.tmp"
    stale.write_text("half")
    mine = tmp_path / f".g.json-{os.getpid()}-zzz.tmp"  # a write in progress here
    mine.write_text("busy")
    other = tmp_path / ".h.json-1-abc.tmp"  # another target's: not ours to touch
    other.write_text("x")
    atomic_write_text(target, "ok")
    assert not stale.exists() and mine.exists() and other.exists()
    assert sorted(p.name for p in tmp_path.glob(".g.json-*.tmp")) == [mine.name]


def test_a_kill_during_a_save_leaves_no_temporary_behind_after_the_next_save(tmp_path):
    target = tmp_path / "g.json"
    code = ("import sys, os, flexctl.io.files as f\n"
            "def w(tmp):\n"
            "    open(tmp, 'w').write('half')\n"
            "    os.kill(os.getpid(), 9)\n"
            f"f.atomic_write({str(target)!r}, w)\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    for _ in range(2):
        assert subprocess.run([sys.executable, "-c", code], env=env).returncode == -9
    # each killed write removed its predecessor's leftover: one is left, the last one
    assert len(list(tmp_path.glob(".g.json-*.tmp"))) == 1 and not target.exists()
    atomic_write_text(target, "whole")
    assert list(tmp_path.glob(".g.json-*.tmp")) == [] and target.read_text() == "whole"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_named_not_the_temporary_file(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    os.chmod(folder, 0o500)
    try:
        with pytest.raises(flexctl.FileWriteError, match=f"cannot write {folder}/g.json") as err:
            atomic_write_text(folder / "g.json", "x")
        assert ".tmp" not in str(err.value)
    finally:
        os.chmod(folder, 0o700)


def test_read_only_targets_are_refused_before_work(tmp_path, monkeypatch):
    # os.access answers for the folder's writability; root passes every check, so the
    # check itself is exercised through it.
    ran = []
    monkeypatch.setattr("flexctl.cli._simulate", lambda *a, **k: ran.append(1))
    monkeypatch.setattr("flexctl.io.files.os.access", lambda path, mode: False)
    assert main(["simulate", "--csv", str(tmp_path / "out.csv")]) == 1
    assert ran == []


def test_compare_refuses_an_existing_file_as_out_before_simulating(tmp_path, monkeypatch, capsys):
    import flexctl.demo  # noqa: F401  (bound to the real compare before it is replaced here)

    existing = tmp_path / "existing.json"
    existing.write_text("{}")
    monkeypatch.setattr("flexctl.sim.comparison.compare",
                        lambda *a, **k: pytest.fail("simulated before checking --out"))
    assert main(["compare", "--out", str(existing), "--quiet"]) == 1
    assert "not a folder" in capsys.readouterr().err


# ----------------------------------------------------------------- files read back
def test_duplicate_keys_and_constants_are_refused():
    with pytest.raises(flexctl.ParameterError, match=r"x.json: duplicate key 'a'"):
        strict_json_loads('{"a": 1, "a": 2}', "x.json")
    with pytest.raises(flexctl.ParameterError, match="NaN"):
        strict_json_loads('{"a": NaN}', "x.json")


def test_a_deeply_nested_arm_file_names_the_file(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(flexctl.ParameterError, match="deep.json: JSON nested too deeply"):
        flexctl.io.files.load_arm_parameters(path)
    toml = tmp_path / "deep.toml"
    toml.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(flexctl.ParameterError, match="deep.toml"):
        flexctl.io.files.load_arm_parameters(toml)


@pytest.fixture(scope="module")
def lqr_doc(tmp_path_factory):
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    lqr = flexctl.design_lqr(arm).controller()
    path = tmp_path_factory.mktemp("g") / "lqr.json"
    flexctl.save_gains(path, lqr, arm=arm)
    return json.loads(path.read_text())


def _write(tmp_path, doc, name="g.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_gains_columns_must_be_the_arm_state_names_in_order(tmp_path, lqr_doc):
    doc = json.loads(json.dumps(lqr_doc))
    cols = doc["gains"]["K"]["cols"]
    i, j = cols.index("phi"), cols.index("beta")
    cols[i], cols[j] = cols[j], cols[i]
    with pytest.raises(flexctl.GainsFileError, match=r"g.json: .*another order.*'phi' at position"):
        flexctl.load_gains(_write(tmp_path, doc))
    doc["gains"]["K"]["cols"] = [f"x{k}" for k in range(len(cols))]
    with pytest.raises(flexctl.GainsFileError, match=r"g.json: .*not as arm.state_names: 'x0'"):
        flexctl.load_gains(_write(tmp_path, doc))


def test_gains_files_with_duplicate_keys_are_refused(tmp_path, lqr_doc):
    text = json.dumps(lqr_doc)
    path = tmp_path / "dup.json"
    path.write_text(text[:-1] + ', "kind": "pd"}')
    with pytest.raises(flexctl.GainsFileError, match="dup.json: duplicate key 'kind'"):
        flexctl.load_gains(path)


def test_a_signal_name_with_a_newline_stays_on_one_line(tmp_path, lqr_doc, capsys):
    doc = json.loads(json.dumps(lqr_doc))
    doc["gains"]["K"]["cols"][0] = "U1_1\nrm -rf"
    path = _write(tmp_path, doc)
    assert main(["simulate", "--gains", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "\\n" in err
    assert one_line("a\nb\x1b") == "a\\nb\\x1b"


def test_the_dimension_message_names_different_numbers(tmp_path, lqr_doc):
    doc = json.loads(json.dumps(lqr_doc))
    doc["arm"]["n_elements"] = [3, 2]
    with pytest.raises(flexctl.GainsFileError) as err:
        flexctl.load_gains(_write(tmp_path, doc))
    msg = str(err.value)
    assert "g.json" in msg and "12 signals" in msg and "14 states" in msg, msg


# ----------------------------------------------------------------- fuzz
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_FIELDS = ["length", "flexural_rigidity", "mass_per_length", "n_elements", "joint2_mass",
           "payload_mass", "hub_inertia", "rotor_inertia", "joint_damping",
           "structural_damping", "bogus"]
_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
    st.text(max_size=5), st.booleans(), st.none(),
    st.lists(st.floats(-1e12, 1e12), max_size=3), st.lists(st.integers(-5, 40), max_size=3))
_FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.function_scoped_fixture])


def _outcome_is_clean(rc: int, err: str) -> None:
    assert rc in (0, 1, 2)
    lines = err.strip().splitlines()
    if rc != 0:
        assert len(lines) == 1 and "Traceback" not in err, err


@_FUZZ
@given(doc=st.dictionaries(st.sampled_from(_FIELDS), _values, max_size=4))
def test_fuzz_arm_files(tmp_path, capsys, doc):
    path = tmp_path / "arm.json"
    path.write_text(json.dumps(doc))
    rc = main(["modes", "--arm", str(path), "--json"])
    _outcome_is_clean(rc, capsys.readouterr().err)


@_FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(["kind", "sample_time", "gains", "arm",
                                                 "settings", "schema_version", "estimator"]),
                                _values), min_size=1, max_size=3),
       cut=st.integers(0, 4000))
def test_fuzz_gains_files(tmp_path, capsys, lqr_doc, edits, cut):
    doc = json.loads(json.dumps(lqr_doc))
    for key, value in edits:
        doc[key] = value
    text = json.dumps(doc)
    path = tmp_path / "g.json"
    path.write_text(text[: len(text) - cut % max(len(text), 1)])
    before = path.read_bytes()
    rc = main(["simulate", "--gains", str(path), "--t-final", "0.05", "--dt-out", "0.01"])
    _outcome_is_clean(rc, capsys.readouterr().err)
    assert path.read_bytes() == before


_TOKENS = ["simulate", "design", "pd", "lqr", "modes", "compare", "--pose", "--end", "--sweep",
           "--t-final", "--dt-out", "--torque-limit", "--elements", "--sample-time", "--json",
           "1e308", "-1", "nan", "0", "0.01", "3,2", "1e100,0", "x", "--profile", "step"]


@_FUZZ
@given(argv=st.lists(st.sampled_from(_TOKENS), max_size=6))
def test_fuzz_command_lines(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    if "compare" in argv:  # four full simulations per example: keep to its argument checks
        argv = [*argv, "--t-final", "x"]
    rc = main([*argv, "--quiet"] if argv[:1] == ["compare"] else argv)
    out = capsys.readouterr()
    _outcome_is_clean(rc, out.err)
    assert list(tmp_path.iterdir()) == []  # nothing written, nothing half-written
