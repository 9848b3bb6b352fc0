"""A sweep and a robustness map on a real Dask cluster (worker processes) equal the local run.

Needs the ``dask`` extra (``pip install 'flexctl[dask]'``); skipped without it. One
``LocalCluster`` of two worker processes (one thread each) serves the whole module. Its
workers are forked from this process after the compiled kernels are loaded: separate
processes all the same (cases and results go through the scheduler, pickled), started in a
fraction of a second instead of the several seconds fresh interpreters take here.
"""

from __future__ import annotations

import logging
import os
import time

import numpy as np
import pytest

import flexctl
from flexctl.sim.batch import Case, CaseFailure, simulate_many

distributed = pytest.importorskip(
    "distributed", reason="dask.distributed is not installed (pip install 'flexctl[dask]')")

MAN = flexctl.Maneuver(profile="quintic", duration=0.05)
P22 = flexctl.ArmParameters(n_elements=(2, 2))


@pytest.fixture(scope="module")
def client():
    import dask

    from flexctl.sim.batch import _warm_up

    _warm_up("auto")  # kernels and the analysis's caches loaded before the workers fork
    flexctl.analyze(flexctl.FlexibleArm(P22), flexctl.PD()).disk_margin("input")
    # a worker that dies fails its task at once instead of taking down three more
    with dask.config.set({"distributed.worker.multiprocessing-method": "fork",
                          "distributed.scheduler.allowed-failures": 0}):
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.ERROR)
    client = distributed.Client(cluster)
    assert len(client.scheduler_info()["workers"]) == 2
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def test_sweep_on_cluster_equals_local_run_and_reports_failures(client, capsys):
    cases = [Case(P22.replace(payload_mass=m), flexctl.PD(), MAN, 0.08, 4e-3, label=f"m {m}")
             for m in (0.0, 0.005, 0.01)]
    cases.insert(1, Case(P22, flexctl.PD(), MAN, -1.0, label="negative time"))
    # far longer than its siblings: 2000 s of motion, stopped by the kernel's guard
    cases.append(Case(P22, flexctl.PD(), MAN, 2000.0, 1.0, label="hangs"))
    ex = client.get_executor()
    remote = simulate_many(cases, executor=ex, errors="return", time_limit=0.5, progress=True)
    err = capsys.readouterr().err
    assert "simulate_many" in err and "5/5" in err and "2 failed" in err
    local = simulate_many(cases[:1] + cases[2:4], max_workers=1)
    for res, ref in zip([remote[0], *remote[2:4]], local):
        assert res.info["backend"] == "compiled"
        np.testing.assert_array_equal(res.t, ref.t)
        np.testing.assert_allclose(res.x, ref.x, rtol=0, atol=1e-12 * np.abs(ref.x).max())
    bad, hung = remote[1], remote[4]
    assert isinstance(bad, CaseFailure) and bad.error_type == "ParameterError"
    assert str(bad).startswith("case 1 (negative time): ParameterError:") and "t_final" in str(bad)
    assert isinstance(hung, CaseFailure) and hung.error_type == "TimeoutError"
    assert str(hung) == ("case 4 (hangs): TimeoutError: stopped at the time limit of 0.5 s per "
                         "case (time_limit=)")
    with pytest.raises(flexctl.SimulationError, match=r"^1 of 4 cases failed: case 1 \(neg"):
        simulate_many(cases[:4], executor=ex)


def test_robustness_map_on_cluster_equals_local_run(client, capsys):
    arm = flexctl.FlexibleArm(P22)
    lqr = flexctl.design_lqr(arm, pose=(0.3, 0.2))
    grid = dict(payload_mass=[0.0, 0.01], poses=[(0.3, 0.2), (0.0, 1.0)])
    remote = flexctl.robustness_map(arm, lqr, executor=client.get_executor(), progress=True,
                                    n_elements=[2, 3], **grid)
    assert "robustness map" in capsys.readouterr().err
    local = flexctl.robustness_map(arm, lqr, max_workers=1, **grid)
    t = remote.table
    two = t[t.n_elements == 2].drop(columns="n_elements").reset_index(drop=True)
    num = ["least_damping", "least_damped_hz", "disk_margin", "sensitivity_peak"]
    np.testing.assert_allclose(two[num].to_numpy(float), local.table[num].to_numpy(float),
                               rtol=1e-9)
    assert list(two.stable) == list(local.table.stable) and two.stable.all()
    # an LQR for the 2 + 2 arm does not fit the 3 + 3 arm: those points fail, each named
    three = t[t.n_elements == 3]
    assert len(three) == 4 and not three.stable.any()
    assert all(e.startswith("ParameterError") for e in three.error)
    assert "4 of 8 grid points failed" in remote.verdict
    assert "payload 0 kg, n_elements 3, pose (0.3, 0.2) rad: ParameterError" in remote.verdict


class _Dies(flexctl.PD):
    """A law that takes its worker process down (on the scipy path: no compiled form)."""

    def state_feedback(self, arm):
        return None

    def compiled_law(self, arm):
        return None

    def output(self, arm, t, xc, x, ref):
        time.sleep(0.1)  # the others' results are collected first
        os._exit(7)


def test_a_lost_worker_fails_only_its_case(client):
    # last, so that no case of ours waits on the worker it takes down (one thread each)
    cases = [Case(P22.replace(payload_mass=m), flexctl.PD(), MAN, 0.08, 4e-3, label=f"m {m}")
             for m in (0.0, 0.01)] + [Case(P22, _Dies(), MAN, 0.08, 4e-3, label="dies")]
    out = simulate_many(cases, executor=client.get_executor(), errors="return")
    assert not isinstance(out[0], CaseFailure) and not isinstance(out[1], CaseFailure)
    assert isinstance(out[2], CaseFailure) and out[2].error_type == "KilledWorker"
    assert str(out[2]).startswith("case 2 (dies): KilledWorker: the executor lost the task")
    assert "\n" not in str(out[2])
