"""Command-line limits: sizes that ask for --force, bounded options, outputs checked first."""

import os
import subprocess
import sys

import numpy as np

from flexctl.cli import ELEMENTS_GUARD, EXIT_PIPE, MAX_SCHEDULE, main
from flexctl.errors import one_line


def _one_line_error(capsys, needle):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err, err
    return err


def test_many_elements_ask_for_force_with_a_time_estimate(capsys):
    n = ELEMENTS_GUARD // 2 + 1
    assert main(["modes", "--elements", str(n), "--count", "1"]) == 1
    err = _one_line_error(capsys, "--force runs it anyway")
    assert f"{4 * 2 * n + 4} states" in err and "would take about" in err
    assert main(["design", "lqr", "--elements", "1000", "--sample-time", "1e-3"]) == 1
    _one_line_error(capsys, "n_elements 1000 + 1000 (8004 states)")


def test_the_guard_lets_a_forced_or_small_arm_through(capsys):
    assert main(["modes", "--elements", "2", "--count", "1", "--json"]) == 0
    n = ELEMENTS_GUARD // 2 + 1
    assert main(["modes", "--elements", f"{n},1", "--count", "1", "--json", "--force"]) == 0
    capsys.readouterr()


def test_bounded_options_are_refused_in_one_line(capsys):
    assert main(["design", "lqr", "--elements", "2", "--schedule",
                 str(MAX_SCHEDULE + 1)]) == 1
    _one_line_error(capsys, f"--schedule must be from 2 to {MAX_SCHEDULE}")
    assert main(["modes", "--elements", "2", "--pose", "1e300,0"]) == 2
    _one_line_error(capsys, "a pose is two angles within +-1000 rad")
    assert main(["simulate", "--elements", "2", "--profile", "cubic",
                 "--duration", "1e-300"]) == 1
    _one_line_error(capsys, "--duration must be at least 1e-06 s; got 1e-300")


def test_outputs_are_checked_before_any_work(tmp_path, capsys):
    fifo = tmp_path / "run.csv"
    os.mkfifo(fifo)
    assert main(["simulate", "--elements", "2", "--csv", str(fifo)]) == 1
    _one_line_error(capsys, "not a regular file")
    assert fifo.is_fifo()  # not replaced by a regular file
    long = tmp_path / ("a" * 244 + ".csv")
    assert main(["simulate", "--elements", "2", "--csv", str(long)]) == 1
    _one_line_error(capsys, "its name is too long")
    loop = tmp_path / "loop.csv"
    os.symlink(tmp_path / "loop2.csv", loop)
    os.symlink(loop, tmp_path / "loop2.csv")
    assert main(["simulate", "--elements", "2", "--csv", str(loop)]) == 1
    _one_line_error(capsys, "symbolic link loop")
    (tmp_path / "demo" / "summary.json").mkdir(parents=True)
    assert main(["demo", "--out", str(tmp_path / "demo"), "--quiet"]) == 1
    _one_line_error(capsys, "summary.json: it is a folder")
    assert sorted(p.name for p in (tmp_path / "demo").iterdir()) == ["summary.json"]


def test_a_closed_pipe_ends_quietly(tmp_path):
    # about 300 kB of JSON, more than a pipe holds: the writer meets the closed pipe
    script = ("import sys; from flexctl.cli import main; "
              "sys.exit(main(['modes', '--elements', '2', '--sweep', '2000', '--json', "
              "'--quiet']))")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env={**os.environ, "NUMBA_DISABLE_JIT": "1"})
    proc.stdout.read(10)
    proc.stdout.close()  # as `| head -c 10` does
    err = proc.stderr.read().decode()
    assert proc.wait() == EXIT_PIPE and "Broken pipe" not in err and "Traceback" not in err


def test_messages_print_numbers_as_numbers():
    text = f"pose {(np.float64(0.5), np.float64(-1e-3))} count {np.int64(3)!r}"
    assert one_line(text) == "pose (0.5, -0.001) count 3"


def test_an_overflow_deep_down_is_one_plain_line(monkeypatch, capsys):
    import flexctl.cli as cli

    def overflow(args):
        raise OverflowError(34, "Numerical result out of range")

    monkeypatch.setattr(cli, "cmd_modes", overflow)
    assert main(["modes"]) == 1
    err = _one_line_error(capsys, "a number went out of range in the computation "
                                  "(OverflowError: Numerical result out of range)")
    assert "(34," not in err
