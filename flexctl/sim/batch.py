"""Many closed-loop simulations in one call, on every core or on a cluster.

:func:`simulate_many` runs a list of :class:`Case` (a payload sweep, a gain
sweep, a Monte-Carlo robustness study) on worker processes of its own (one per
core), in this process (``max_workers=1``), or on any
:class:`concurrent.futures.Executor`, for example a Dask cluster::

    from dask.distributed import Client

    client = Client("tcp://scheduler-host:8786")   # or Client() for a local cluster
    results = simulate_many(cases, executor=client.get_executor())

Results come back in the order of ``cases``. Each case runs under a time limit
(``time_limit``, :data:`~flexctl.sim.workers.DEFAULT_TIME_LIMIT` s by default):
a case that hangs is stopped and reported as failed, and the others' results are
kept (:mod:`flexctl.sim.workers` says how, and where that has limits). Static
state-feedback laws and every controller with a checked compiled form run on the
compiled path (:func:`flexctl.sim.fast.simulate_fast`), others on
:func:`flexctl.simulate`.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any, Literal

from ..errors import ParameterError, SimulationError
from ..model.arm import FlexibleArm
from ..model.parameters import ArmParameters
from .controllers import Controller
from .maneuver import Maneuver
from .methods import COMPILED_METHODS, resolve_method
from .progress import progress_bar
from .workers import (
    DEFAULT_TIME_LIMIT,
    CaseFailure,
    ProcessPool,
    check_time_limit,
    run_on_executor,
    run_serial,
)

__all__ = ["Case", "CaseFailure", "run_case", "simulate_many", "map_tasks", "BACKENDS",
           "DEFAULT_TIME_LIMIT"]

BACKENDS = ("auto", "compiled", "scipy")
_OPTIONS = ("x0", "rtol", "atol", "max_step", "torque_limit", "modes", "method")


@dataclass(frozen=True, eq=False)
class Case:
    """One closed-loop simulation of a batch.

    Parameters
    ----------
    arm : FlexibleArm or ArmParameters
        The plant, or its parameters (the model is then built by the worker,
        which is cheaper to send than the model).
    controller : Controller
    maneuver : Maneuver
    t_final : float
        End time in s.
    dt_out : float
        Output spacing in s.
    options : mapping
        Keyword arguments of the simulation: ``x0``, ``rtol``, ``atol``,
        ``max_step``, ``torque_limit``, ``modes`` (compiled path only) and
        ``method`` (scipy path only).
    label : str
        A name for reports and error messages.
    """

    arm: FlexibleArm | ArmParameters
    controller: Controller
    maneuver: Maneuver
    t_final: float
    dt_out: float = 1e-3
    options: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.arm, (FlexibleArm, ArmParameters)):
            raise ParameterError(
                f"Case.arm must be a FlexibleArm or ArmParameters; got {type(self.arm).__name__}"
            )
        if not isinstance(self.controller, Controller):
            raise ParameterError(
                f"Case.controller must be a flexctl Controller; "
                f"got {type(self.controller).__name__}"
            )
        if not isinstance(self.maneuver, Maneuver):
            raise ParameterError(
                f"Case.maneuver must be a Maneuver; got {type(self.maneuver).__name__}"
            )
        unknown = sorted(set(self.options) - set(_OPTIONS))
        if unknown:
            raise ParameterError(
                f"Case.options has unknown key(s) {', '.join(unknown)}; "
                f"known: {', '.join(_OPTIONS)}"
            )


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ParameterError(f"backend must be one of {BACKENDS}; got {backend!r}")


def run_case(case: Case, backend: Literal["auto", "compiled", "scipy"] = "auto"):
    """Run one case in this process and return its :class:`~flexctl.SimulationResult`.

    ``backend="auto"`` uses the compiled path for static state feedback and
    :func:`flexctl.simulate` otherwise (``options["modes"]`` then is an error).
    """
    from . import fast
    from .simulation import simulate

    _check_backend(backend)
    arm = case.arm if isinstance(case.arm, FlexibleArm) else FlexibleArm(case.arm)
    opts = dict(case.options)
    chosen = opts.get("method", "auto")
    opts["method"] = resolve_method(chosen, arm, case.controller, case.maneuver,
                                    opts.get("x0"), opts.get("modes"))
    compiled = backend == "compiled" or (
        backend == "auto" and opts["method"] in COMPILED_METHODS and arm.g == 0.0
        and fast.checked_law(case.controller, arm, case.t_final)[0] is not None
    )
    if not compiled:
        opts["method"] = resolve_method(chosen, arm, case.controller, case.maneuver,
                                        opts.get("x0"), opts.get("modes"), compiled=False)
    if compiled:
        if opts["method"] not in COMPILED_METHODS:
            raise ParameterError(f"the compiled path integrates with "
                                 f"{' or '.join(COMPILED_METHODS)} only; change 'method'")
        return fast.simulate_fast(arm, case.controller, case.maneuver, case.t_final,
                                  case.dt_out, **opts)
    if opts.get("modes") is not None:
        raise ParameterError("options['modes'] needs the compiled path (a state-feedback law)")
    opts.pop("modes", None)
    return simulate(arm, case.controller, case.maneuver, case.t_final, case.dt_out, **opts)


def _check_count(name: str, value: Any) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
        raise ParameterError(f"{name} must be an integer >= 1; got {value!r}")


def _check_executor(executor: Any) -> None:
    if executor is None or isinstance(executor, Executor):
        return
    hint = "; for a Dask Client pass client.get_executor()" if hasattr(
        executor, "get_executor") else ""
    raise ParameterError(f"executor must be a concurrent.futures.Executor; "
                         f"got {type(executor).__name__}{hint}")


class _Collector:
    """Results in batch order as they arrive, and the progress display."""

    def __init__(self, n: int, progress: bool | Callable[[int], None], desc: str) -> None:
        self.results: list[Any] = [None] * n
        self.count = self.failed = 0
        self.callback = progress if callable(progress) else None
        self.bar = progress_bar(n, desc, enabled=bool(progress) and not callable(progress),
                                notebook=True)

    def done(self, index: int, value: Any) -> None:
        self.results[index] = value
        self.count += 1
        if isinstance(value, CaseFailure):
            self.failed += 1
            self.bar.set_postfix_str(f"{self.failed} failed")
        self.bar.update(1)
        if self.callback is not None:
            self.callback(self.count)

    def __enter__(self) -> _Collector:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.bar.close()


def _dispatch(fn: Callable[[Any], Any], items: Sequence[Any], labels: Sequence[str], *,
              executor: Executor | None, max_workers: int | None, chunksize: int | None,
              time_limit: float | None, on_done: Callable[[int, Any], None],
              warm_up: Callable[[], None] | None = None) -> None:
    """Run ``fn`` on every item where the caller asked, each under ``time_limit``."""
    tasks = [(k, label, item) for k, (label, item) in enumerate(zip(labels, items))]
    if warm_up is not None:
        # here, before workers fork (ours, a process pool's) or share it (threads); a fresh
        # worker elsewhere warms up before its first case: not counted in the time limit
        warm_up()
    if executor is not None:
        run_on_executor(executor, fn, tasks, chunksize or 1, time_limit, on_done, warm_up)
    elif max_workers == 1:
        run_serial(fn, tasks, time_limit, on_done)
    else:
        workers = min(max_workers or os.cpu_count() or 1, len(tasks))
        ProcessPool(workers, chunksize or 1).run(fn, tasks, time_limit, on_done, warm_up)


def simulate_many(
    cases: Iterable[Case],
    *,
    executor: Executor | None = None,
    max_workers: int | None = None,
    backend: Literal["auto", "compiled", "scipy"] = "auto",
    chunksize: int | None = None,
    errors: Literal["raise", "return"] = "raise",
    time_limit: float | None = DEFAULT_TIME_LIMIT,
    progress: bool = False,
) -> list:
    """Run many closed-loop simulations in parallel; results in the order of ``cases``.

    Parameters
    ----------
    cases : iterable of Case
    executor : concurrent.futures.Executor, optional
        Where to run. ``None`` starts (and stops) worker processes of this call, one per
        core or ``max_workers``. Any executor is accepted: a ``ThreadPoolExecutor`` (the
        compiled kernels release the GIL), a ``ProcessPoolExecutor``, or a Dask
        ``distributed`` client's ``client.get_executor()`` to spread the batch over a
        cluster (``pip install 'flexctl[dask]'``).
    max_workers : int, optional
        Worker processes when ``executor`` is None; all cores (``os.cpu_count()``) by
        default. ``1`` runs the cases one after the other in this process. Ignored when
        ``executor`` is given.
    backend : {"auto", "compiled", "scipy"}
        See :func:`run_case`.
    chunksize : int, optional
        Cases per task sent to a worker; 1 by default (a worker has one more queued, so it
        does not wait for the next).
    errors : {"raise", "return"}
        ``"raise"``: after every case has run, raise :class:`SimulationError` naming the
        failed cases. ``"return"``: put a :class:`CaseFailure` in place of each failed
        case's result.
    time_limit : float or None
        Most wall time in s one case may take (:data:`DEFAULT_TIME_LIMIT` = 600 s by
        default; ``None``: no limit). A case past it is stopped where it runs and fails
        with ``TimeoutError``; the other cases go on. A compiled run stops at its next step
        and Python code at its next bytecode (and, in a main thread, a sleep or blocking
        system call); code stuck inside one call into a C library stops only when that call
        returns, so the default worker processes are then terminated (2 s + 10 % of the
        limit later) and, on other executors, the batch stops waiting for it after a whole
        time limit without any result.
    progress : bool
        Show a progress bar (tqdm; a widget in Jupyter), with the count of failed cases.

    Returns
    -------
    list of SimulationResult (or CaseFailure with ``errors="return"``)

    Raises
    ------
    ParameterError
        For an invalid argument or a case that is not a :class:`Case`.
    SimulationError
        With ``errors="raise"``, if any case failed; the message names each (up to three).

    Examples
    --------
    The same PD and move with two payloads; ``max_workers=1`` runs them here, one after the
    other (the default starts a process per core):

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> ref = flexctl.Maneuver(end=(0.3, 0.2), duration=0.5)
    >>> cases = [flexctl.Case(arm.params.replace(payload_mass=m), flexctl.PD(), ref, 1.0,
    ...                       dt_out=1e-2) for m in (0.0, 0.01)]                # kg
    >>> runs = flexctl.simulate_many(cases, max_workers=1)
    >>> [f"{1e3 * abs(r.tip_deflection).max():.1f} mm" for r in runs]
    ['13.7 mm', '14.4 mm']
    """
    cases = list(cases)
    for k, c in enumerate(cases):
        if not isinstance(c, Case):
            raise ParameterError(f"cases[{k}] must be a Case; got {type(c).__name__}")
    _check_backend(backend)
    if errors not in ("raise", "return"):
        raise ParameterError(f"errors must be 'raise' or 'return'; got {errors!r}")
    _check_executor(executor)
    _check_count("max_workers", max_workers)
    _check_count("chunksize", chunksize)
    time_limit = check_time_limit(time_limit)
    if not cases:
        return []

    with _Collector(len(cases), progress, "simulate_many") as out:
        _dispatch(functools.partial(run_case, backend=backend), cases,
                  [c.label for c in cases], executor=executor, max_workers=max_workers,
                  chunksize=chunksize, time_limit=time_limit, on_done=out.done,
                  warm_up=functools.partial(_warm_up, backend))
    results = out.results
    failures = [r for r in results if isinstance(r, CaseFailure)]
    if failures and errors == "raise":
        more = (f"; and {len(failures) - 3} more (errors='return' gives each)"
                if len(failures) > 3 else "")
        raise SimulationError(f"{len(failures)} of {len(cases)} cases failed: "
                              + "; ".join(str(f) for f in failures[:3]) + more)
    return results


def map_tasks(
    fn: Callable[[Any], Any],
    items: Iterable[Any],
    *,
    executor: Executor | None = None,
    max_workers: int | None = None,
    chunksize: int | None = None,
    progress: bool | Callable[[int], None] = False,
    time_limit: float | None = DEFAULT_TIME_LIMIT,
    labels: Sequence[str] | None = None,
    desc: str = "tasks",
) -> list:
    """``[fn(item) for item in items]`` on the executor machinery of :func:`simulate_many`.

    Parameters
    ----------
    fn : callable
        A picklable (module-level) function of one item.
    items : iterable
    executor, max_workers, chunksize, time_limit
        As in :func:`simulate_many`.
    progress : bool or callable
        ``True`` shows a progress bar labelled ``desc`` (as in :func:`simulate_many`); a
        callable is called with the number of items done as each finishes.
    labels : sequence of str, optional
        A name per item for failure messages.
    desc : str
        Label of the progress bar.

    Returns
    -------
    list
        In the order of ``items``; an item whose call raised or timed out gets a
        :class:`CaseFailure`.
    """
    items = list(items)
    _check_executor(executor)
    _check_count("max_workers", max_workers)
    _check_count("chunksize", chunksize)
    time_limit = check_time_limit(time_limit)
    labels = [""] * len(items) if labels is None else [str(x) for x in labels]
    if len(labels) != len(items):
        raise ParameterError(f"labels must have one entry per item ({len(items)}); "
                             f"got {len(labels)}")
    if not items:
        return []
    with _Collector(len(items), progress, desc) as out:
        _dispatch(fn, items, labels, executor=executor, max_workers=max_workers,
                  chunksize=chunksize, time_limit=time_limit, on_done=out.done)
    return out.results


_WARM: set[str] = set()


def _warm_up(backend: str) -> None:
    """Load the compiled kernels once in this process (before workers fork)."""
    if backend == "scipy" or "compiled" in _WARM:
        return
    from . import fast
    from .controllers import PD

    arm = FlexibleArm(ArmParameters(n_elements=1))
    fast.simulate_fast(arm, PD(), Maneuver(), 1e-3, 1e-3)
    fast.simulate_fast(arm, PD(), Maneuver(), 1e-3, 1e-3, modes=1)
    _WARM.add("compiled")
