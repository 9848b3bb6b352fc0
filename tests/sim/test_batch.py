"""Batches of closed-loop runs equal the same runs one by one, on any executor."""

import os
import signal
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import flexctl
from flexctl.sim.batch import Case, CaseFailure, map_tasks, run_case, simulate_many

MAN = flexctl.Maneuver(profile="quintic", duration=0.05)


def _cases(k=4):
    return [
        Case(flexctl.ArmParameters(n_elements=(2, 2), payload_mass=mass), flexctl.PD(), MAN,
             0.08, 4e-3, label=f"payload {mass}")
        for mass in np.linspace(0.0, 0.01, k)
    ]


def _same(a, b):
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-12)


def test_thread_executor_equals_serial_runs_in_order():
    cases = _cases()
    serial = [run_case(c) for c in cases]
    with ThreadPoolExecutor(max_workers=2) as ex:
        batch = simulate_many(cases, executor=ex)
    assert len(batch) == len(cases)
    for a, b in zip(batch, serial):
        _same(a, b)
    assert batch[0].info["backend"] == "compiled"
    # the sweep did something: the payload changes the motion
    assert np.abs(batch[0].x - batch[-1].x).max() > 1e-6


def test_default_process_pool_equals_serial_runs():
    cases = _cases(5)
    serial = [run_case(c) for c in cases]
    batch = simulate_many(cases, max_workers=2, chunksize=2)
    for a, b in zip(batch, serial):
        _same(a, b)


def _blas_threads(_):
    from threadpoolctl import threadpool_info

    return os.getpid(), sorted({pool["num_threads"] for pool in threadpool_info()})


def test_worker_processes_run_one_blas_thread_each():
    # a worker per core, each with a BLAS pool of a thread per core, would oversubscribe
    # the cores (a robustness map on 2 cores took 2.4 times its serial time)
    out = map_tasks(_blas_threads, range(4), max_workers=2)
    assert {pid for pid, _ in out} - {os.getpid()}, "the items ran in worker processes"
    assert all(threads == [1] for _, threads in out), out


def test_modes_and_scipy_backend():
    class Dynamic(flexctl.PD):
        def state_feedback(self, arm):
            return None

    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(3, 3)))
    cases = [Case(arm, flexctl.PD(), MAN, 0.06, 3e-3, options={"modes": 2}),
             Case(arm, Dynamic(), MAN, 0.06, 3e-3)]
    with ThreadPoolExecutor(max_workers=2) as ex:
        red, ref = simulate_many(cases, executor=ex)
    assert red.info["modes"] == (2, 2)
    assert ref.info.get("backend") != "compiled"
    np.testing.assert_allclose(ref.x, flexctl.simulate(arm, flexctl.PD(), MAN, 0.06, 3e-3,
                                                       backend="scipy").x,
                               atol=1e-12)


def test_errors_are_reported_per_case():
    cases = _cases(3)
    bad = Case(cases[1].arm, flexctl.PD(), MAN, -1.0, label="negative time")
    cases[1] = bad
    with ThreadPoolExecutor(max_workers=2) as ex:
        out = simulate_many(cases, executor=ex, errors="return")
        assert isinstance(out[1], CaseFailure) and not isinstance(out[0], CaseFailure)
        assert out[1].index == 1 and out[1].error_type == "ParameterError"
        assert "t_final" in out[1].message and "negative time" in str(out[1])
        with pytest.raises(flexctl.SimulationError, match="1 of 3 cases failed"):
            simulate_many(cases, executor=ex)


def test_argument_checks():
    with pytest.raises(flexctl.ParameterError, match="cases"):
        simulate_many([1])
    with pytest.raises(flexctl.ParameterError, match="backend"):
        simulate_many(_cases(1), backend="gpu")
    with pytest.raises(flexctl.ParameterError, match="executor"):
        simulate_many(_cases(1), executor="local")
    with pytest.raises(flexctl.ParameterError, match="max_workers"):
        simulate_many(_cases(1), max_workers=0)
    with pytest.raises(flexctl.ParameterError, match="options"):
        Case(flexctl.ArmParameters(), flexctl.PD(), MAN, 1.0, options={"tol": 1})
    with pytest.raises(flexctl.ParameterError, match="controller"):
        Case(flexctl.ArmParameters(), "pd", MAN, 1.0)
    assert simulate_many([]) == []


def test_auto_backend_falls_back_to_scipy_for_other_methods():
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    case = Case(arm, flexctl.PD(), MAN, 0.05, 5e-3, options={"method": "LSODA"})
    (res,) = simulate_many([case], executor=ThreadPoolExecutor(max_workers=1))
    assert res.info.get("backend") != "compiled" and res.success


class _Python(flexctl.PD):
    """A PD the compiled path does not take (no state-feedback form): runs on the scipy path."""

    def state_feedback(self, arm):
        return None

    def compiled_law(self, arm):
        return None


class _Spins(_Python):
    """A law whose torque never comes back: a Python loop that does not end."""

    def output(self, arm, t, xc, x, ref):
        while True:
            pass


class _Sleeps(_Python):
    """A law stuck in one call into C that no signal interrupts: nothing inside the process
    can stop it."""

    def output(self, arm, t, xc, x, ref):
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
        time.sleep(3600)


class _Dies(_Python):
    """A law that takes its worker process down."""

    def output(self, arm, t, xc, x, ref):
        os._exit(7)


LIMIT = 0.25


def _with(*extra):
    """Two good cases around the given ones, so that the good results must survive."""
    good = _cases(2)
    return [good[0], *extra, good[1]], good


def _bad(law, label, t_final=0.08, dt_out=4e-3, ctl=None):
    return Case(flexctl.ArmParameters(n_elements=(2, 2)), ctl or law(), MAN, t_final, dt_out,
                label=label)


def _check(out, good, expect):
    """Good cases equal their serial runs; each bad one failed with the expected reason."""
    for res, ref in zip([out[0], out[-1]], [run_case(c) for c in good]):
        _same(res, ref)
    for k, (kind, text) in enumerate(expect, start=1):
        f = out[k]
        assert isinstance(f, CaseFailure) and f.index == k and f.error_type == kind, f
        assert text in str(f) and str(f).startswith(f"case {k} (") and "\n" not in str(f)


# 2000 s of motion on the compiled path: stopped through the kernel's guard
LONG = dict(law=flexctl.PD, label="long run", t_final=2000.0, dt_out=1.0)
STOPPED = ("TimeoutError", f"stopped at the time limit of {LIMIT:g} s per case")


def test_time_limit_on_the_default_process_pool(monkeypatch):
    from flexctl.sim import workers

    monkeypatch.setattr(workers, "GRACE", 0.2)  # the terminate-after-grace branch, quickly
    cases, good = _with(_bad(**LONG), _bad(_Spins, "spins"), _bad(_Sleeps, "sleeps"),
                        _bad(_Dies, "dies"))
    out = simulate_many(cases, max_workers=2, errors="return", time_limit=LIMIT)
    _check(out, good, [STOPPED, STOPPED,
                       ("TimeoutError", "its worker process was terminated 0.225 s later"),
                       ("WorkerDied", "the worker process running it died (exit code 7)")])


def test_time_limit_serially_and_on_threads():
    cases, good = _with(_bad(**LONG), _bad(_Spins, "spins"))
    _check(simulate_many(cases, max_workers=1, errors="return", time_limit=LIMIT), good,
           [STOPPED, STOPPED])
    with ThreadPoolExecutor(max_workers=2) as ex:
        _check(simulate_many(cases, executor=ex, errors="return", time_limit=LIMIT), good,
               [STOPPED, STOPPED])


def test_an_executor_that_loses_its_worker_fails_case_by_case():
    from concurrent.futures import ProcessPoolExecutor

    cases, good = _with(_bad(_Dies, "dies"))
    with ProcessPoolExecutor(max_workers=1) as ex:
        out = simulate_many(cases[:2], executor=ex, errors="return")
    assert isinstance(out[1], CaseFailure) and out[1].error_type == "BrokenProcessPool"
    assert str(out[1]).startswith("case 1 (dies): BrokenProcessPool: the executor lost the task")


def test_time_limit_and_executor_checks():
    for bad in (0, -1.0, float("nan"), "10", True):
        with pytest.raises(flexctl.ParameterError, match="^time_limit must be a positive"):
            simulate_many(_cases(1), time_limit=bad)

    class Client:  # what a Dask client looks like to the check
        def get_executor(self):
            raise AssertionError

    with pytest.raises(flexctl.ParameterError,
                       match=r"Executor; got Client; for a Dask Client pass client"):
        simulate_many(_cases(1), executor=Client())
    with pytest.raises(flexctl.ParameterError, match="labels"):
        map_tasks(abs, [1, 2], labels=["one"])
    # no limit: the same results
    with ThreadPoolExecutor(max_workers=1) as ex:
        (res,) = simulate_many(_cases(1), executor=ex, time_limit=None)
    _same(res, run_case(_cases(1)[0]))


def _spin(_):
    while True:
        pass


def test_readme_states_the_time_limit_and_its_message():
    from flexctl.sim import workers

    root = Path(__file__).parents[2]  # the README and the docs pages it points to
    text = " ".join("\n".join(p.read_text() for p in [
        root / "README.md", *sorted((root / "docs").glob("*.md"))]).split())
    assert f"time limit, `time_limit=` seconds of wall time per case, " \
           f"{workers.DEFAULT_TIME_LIMIT:g} s by default" in text
    assert workers.grace(100.0) == workers.GRACE + 10.0
    assert f"terminate the worker {workers.GRACE:g} s + 10 % of the limit later" in text
    msg = str(workers.run_item(_spin, (3, "payload 0.02", None), 0.05))
    assert msg == ("case 3 (payload 0.02): TimeoutError: stopped at the time limit of 0.05 s "
                   "per case (time_limit=)")
    assert msg.replace("0.05 s", f"{workers.DEFAULT_TIME_LIMIT:g} s") in text
