"""Where the cases of a batch run, each under a time limit.

:func:`flexctl.simulate_many` and :func:`flexctl.sim.batch.map_tasks` hand their cases to one
of three runners here:

- :class:`ProcessPool`, the default: worker processes of our own, fed one case at a time
  (with one more queued, so a worker never waits for the parent). Each case's result comes
  back as soon as it is done, so a worker that dies or has to be terminated loses only the
  case it was running; a fresh worker takes the cases it had queued.
- :func:`run_on_executor`: any :class:`concurrent.futures.Executor` (a thread pool, a process
  pool, a Dask cluster through ``client.get_executor()``).
- :func:`run_serial`: one case after the other in this thread.

Every case runs under a :class:`TimeLimit` where it runs. When the time is up a watchdog
stops it: a compiled kernel (:mod:`flexctl.sim.fast`) at its next step, through the same
guard that Ctrl-C sets, and Python code (the scipy path, an analysis) at its next bytecode,
by an exception raised in the case's thread (from ``SIGALRM`` in a main thread, which also
interrupts sleeps and blocking system calls). Code blocked in one long call into a C library
is stopped only when that call returns; for that case :class:`ProcessPool`
terminates the worker process after a grace period (:func:`grace`), and the other runners
stop waiting once no case has finished for a whole time limit and the grace period (the
case may then still run on its worker thread or remote worker).
"""

from __future__ import annotations

import ctypes
import gc
import math
import multiprocessing
import queue
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_ready
from typing import Any

from ..errors import ParameterError

__all__ = ["CaseFailure", "DEFAULT_TIME_LIMIT", "GRACE", "STARTUP", "TimeLimit", "ProcessPool",
           "check_time_limit", "grace", "run_item", "run_on_executor", "run_serial", "watch_kernel"]

#: Default time limit per case in s: far above any single run this library makes (the full
#: 32-element model takes seconds per simulated second), low enough that a hung case does
#: not hold a sweep for long.
DEFAULT_TIME_LIMIT = 600.0

Task = tuple[int, str, Any]  # (index in the batch, label for messages, the item)


@dataclass(frozen=True)
class CaseFailure:
    """A case that failed, returned in its place (``errors="return"``).

    Attributes
    ----------
    index : int
        Position of the case in the batch.
    label : str
    error_type, message, traceback : str
        The exception raised by the worker; ``"TimeoutError"`` for a case stopped at its
        time limit, ``"WorkerDied"`` for a case whose worker process died under it.
    """

    index: int
    label: str
    error_type: str
    message: str
    traceback: str = ""

    def __str__(self) -> str:
        name = f" ({self.label})" if self.label else ""
        return f"case {self.index}{name}: {self.error_type}: {self.message}"


def check_time_limit(time_limit: Any) -> float | None:
    """``time_limit`` as a float in s (or ``None``), or a one-line ParameterError."""
    if time_limit is None:
        return None
    if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float)) or not (
            math.isfinite(time_limit) and time_limit > 0):
        raise ParameterError(f"time_limit must be a positive number of seconds per case or None "
                             f"(no limit); got {time_limit!r}")
    return float(time_limit)


#: Seconds an executor may take before its first result (its workers start, import flexctl
#: and load or compile the kernels) on top of the wait it is given later (see
#: :func:`run_on_executor`).
STARTUP = 120.0

#: Seconds past a case's time limit before a case that did not stop is given up, plus a
#: tenth of the limit (:func:`grace`).
GRACE = 2.0


def grace(time_limit: float) -> float:
    """Seconds past the time limit before a case that did not stop is given up (s)."""
    return GRACE + 0.1 * time_limit


def _one_line(text: str, limit: int = 300) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


class CaseTimeout(BaseException):
    """Raised in a case's thread when its time is up (not an ``Exception``, so that the
    case's own ``except Exception`` does not swallow it)."""


_current = threading.local()


def watch_kernel(guard) -> None:
    """Hand a compiled kernel's guard to the time limit of this thread, if any.

    :mod:`flexctl.sim.fast` calls this before each kernel run; when the time is up the
    watchdog sets ``guard[0]`` (as Ctrl-C does) and the kernel returns at its next step.
    """
    limit = getattr(_current, "limit", None)
    if limit is not None:
        limit.attach(guard)


def _raise_in(thread_id: int, exc: type[BaseException] | None) -> None:
    """Raise ``exc`` in another thread at its next bytecode (``None`` clears a pending one)."""
    ctypes.pythonapi.PyThreadState_SetAsyncExc(
        ctypes.c_ulong(thread_id), None if exc is None else ctypes.py_object(exc))


class TimeLimit:
    """Stop the code running in this thread after ``seconds`` (``None``: never).

    Use as ``with TimeLimit(5.0) as limit: ...`` and read :attr:`expired` afterwards; the
    code is stopped by :class:`CaseTimeout` (or, in a compiled kernel, by its guard, after
    which the run raises its "interrupted" error). In the main thread on POSIX the watchdog
    is an interval timer (``SIGALRM``, unless another timer is armed), which also interrupts
    sleeps and blocking system calls; elsewhere it is a thread that raises the exception in
    this one (``PyThreadState_SetAsyncExc``; a thread that the case code itself is starting
    at that moment may receive it too, so this is not used for the main thread, where the
    compiled path starts one per run).
    """

    def __init__(self, seconds: float | None) -> None:
        self.seconds = seconds
        self.expired = False
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._guards: list = []
        self._timer: threading.Timer | None = None
        self._signal: Any = None  # the SIGALRM handler replaced, in signal mode
        self._thread = threading.get_ident()
        self._outer = None

    def attach(self, guard) -> None:
        with self._lock:
            if self.expired:
                guard[0] = 1.0
            elif not self._closed.is_set():
                self._guards.append(guard)

    def _stop_here(self) -> None:
        self.expired = True
        for guard in self._guards:
            guard[0] = 1.0  # the kernel returns at its next step

    def _alarm(self, signum, frame) -> None:
        # runs in this (the main) thread, between bytecodes: no lock (it may be held here)
        if not self._closed.is_set():
            self._stop_here()
            raise CaseTimeout

    def _expire(self) -> None:
        # raised again a few times: an exception that lands in a callback the interpreter
        # runs for this thread (a weakref or GC callback) is printed and dropped there
        for _ in range(8):
            with self._lock:
                if self._closed.is_set():
                    return
                self._stop_here()
                _raise_in(self._thread, CaseTimeout)  # Python code stops at its next bytecode
            if self._closed.wait(0.25):
                return

    def __enter__(self) -> TimeLimit:
        self._thread = threading.get_ident()
        self._outer = getattr(_current, "limit", None)
        if self.seconds is None:
            return self
        _current.limit = self
        if (threading.current_thread() is threading.main_thread()
                and hasattr(signal, "setitimer")
                and signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)):
            previous = signal.signal(signal.SIGALRM, self._alarm)
            self._signal = signal.SIG_DFL if previous is None else previous
            signal.setitimer(signal.ITIMER_REAL, self.seconds, 0.25)  # again every 0.25 s
        else:
            self._timer = threading.Timer(self.seconds, self._expire)
            self._timer.daemon = True
            self._timer.start()
        return self

    def close(self) -> None:
        """Cancel the watchdog and any stop not yet delivered (idempotent)."""
        self._closed.set()
        if self._signal is not None:
            signal.setitimer(signal.ITIMER_REAL, 0.0, 0.0)
            signal.signal(signal.SIGALRM, self._signal)
            self._signal = None
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
            if self.expired and self._timer is not None:
                _raise_in(self._thread, None)
            self._guards.clear()
        _current.limit = self._outer

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _close(limit: TimeLimit) -> None:
    # a stop delivered just before close() took its lock lands here: close again (unrolled,
    # so that no loop jump between the attempts can take one)
    try:
        return limit.close()
    except CaseTimeout:
        pass
    try:
        return limit.close()
    except CaseTimeout:
        pass
    limit.close()


def run_item(fn: Callable[[Any], Any], task: Task, time_limit: float | None) -> Any:
    """``fn(item)`` under the time limit; a :class:`CaseFailure` if it raised or timed out."""
    index, label, item = task
    limit = TimeLimit(time_limit)
    value, error = None, None
    try:  # until the limit is closed, a CaseTimeout may land anywhere: keep this block bare
        try:
            with limit:
                value = fn(item)
        except CaseTimeout:
            pass
        except Exception as exc:  # reported per case; the batch goes on
            error = exc
    except CaseTimeout:
        pass
    _close(limit)
    if limit.expired:
        return CaseFailure(index, label, "TimeoutError",
                           f"stopped at the time limit of {time_limit:g} s per case "
                           "(time_limit=)")
    if error is not None:
        return CaseFailure(index, label, type(error).__name__, str(error),
                           "".join(traceback.format_exception(error)))
    return value


def run_chunk(fn: Callable[[Any], Any], chunk: Sequence[Task], time_limit: float | None,
              prepare: Callable[[], None] | None = None) -> list[tuple[int, Any]]:
    """Task sent to an executor: ``prepare()`` (not timed: loading the compiled kernels on a
    fresh worker), then each item of ``chunk`` under its own time limit."""
    if prepare is not None:
        prepare()
    return [(task[0], run_item(fn, task, time_limit)) for task in chunk]


Done = Callable[[int, Any], None]  # on_done(index, result or CaseFailure)


def run_serial(fn, tasks: Sequence[Task], time_limit: float | None, on_done: Done,
               prepare: Callable[[], None] | None = None) -> None:
    """Each task in this thread, one after the other."""
    if prepare is not None:
        prepare()
    for task in tasks:
        on_done(task[0], run_item(fn, task, time_limit))


def run_on_executor(executor: Executor, fn, tasks: Sequence[Task], chunksize: int,
                    time_limit: float | None, on_done: Done,
                    prepare: Callable[[], None] | None = None) -> None:
    """Each chunk of ``chunksize`` tasks as one ``executor.submit``; failures per case.

    A chunk whose task is lost (the executor lost its worker, the task could not be sent)
    fails case by case with the executor's reason. With a time limit, once no chunk has
    finished for ``chunksize`` time limits and the grace period (and :data:`STARTUP` more
    before the first result), the chunks left are cancelled and reported (their cases did
    not stop where they run).
    """
    chunks = [list(tasks[i : i + chunksize]) for i in range(0, len(tasks), chunksize)]
    futures = {}

    def lost(chunk, why: str, kind: str) -> None:
        for index, label, _ in chunk:
            on_done(index, CaseFailure(index, label, kind, why))

    for chunk in chunks:
        try:
            futures[executor.submit(run_chunk, fn, chunk, time_limit, prepare)] = chunk
        except Exception as exc:  # shut-down executor, unpicklable case
            lost(chunk, f"could not be sent to the executor: {_one_line(exc)}",
                 type(exc).__name__)
    window = None if time_limit is None else chunksize * time_limit + grace(time_limit)
    left, last, first = set(futures), time.monotonic(), True
    while left:
        patience = None if window is None else window + (STARTUP if first else 0.0)
        timeout = None if patience is None else max(0.0, last + patience - time.monotonic())
        done, left = wait(left, timeout=timeout, return_when=FIRST_COMPLETED)
        for fut in done:
            try:
                for index, value in fut.result():
                    on_done(index, value)
            except BaseException as exc:  # the task itself was lost
                if isinstance(exc, KeyboardInterrupt):
                    raise
                lost(futures[fut], "the executor lost the task: "
                                   f"{_one_line(exc) or 'no message'}", type(exc).__name__)
        if done:
            last, first = time.monotonic(), False
        elif left:
            for fut in left:
                fut.cancel()
                lost(futures[fut], f"no result {patience:g} s after the last one: not stopped at "
                                   f"the time limit of {time_limit:g} s per case where it ran "
                                   "(it may still be running there)", "TimeoutError")
            return


def _one_blas_thread() -> None:
    """Limit this process's BLAS and OpenMP pools to one thread.

    The pool has a worker per core; a forked worker inherits the parent's BLAS pool of a
    thread per core, so the small matrices of an analysis would put cores x cores threads
    on the cores and spend their time waiting for each other (a 32-point robustness map on
    2 cores took 2.4 times its serial time). Inside a worker one thread is as fast.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # a dependency, but only an optimisation: never fail a worker on it
        return
    threadpool_limits(limits=1)


def _worker_main(tasks, results, fn, time_limit: float | None, prepare, inherited) -> None:
    """A worker process of :class:`ProcessPool`: run the chunks it is sent, case by case."""
    for conn in inherited:  # the parent's ends of the other workers' pipes (fork)
        conn.close()
    if prepare is not None:
        prepare()
    _one_blas_thread()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    inbox: queue.SimpleQueue = queue.SimpleQueue()

    def read() -> None:  # keeps the task pipe drained, so the parent never blocks on it
        while True:
            try:
                msg = tasks.recv()
            except (EOFError, OSError):
                msg = None
            inbox.put(msg)
            if msg is None:
                return

    threading.Thread(target=read, daemon=True).start()
    try:
        while (chunk := inbox.get()) is not None:
            for task in chunk:
                results.send(("start", task[0]))
                value = run_item(fn, task, time_limit)
                try:
                    results.send(("done", task[0], value))
                except (OSError, EOFError):
                    raise
                except Exception as exc:  # the result does not pickle
                    results.send(("done", task[0], CaseFailure(
                        task[0], task[1], type(exc).__name__,
                        f"its result could not be sent back: {_one_line(exc)}")))
    except (OSError, EOFError):  # the parent is gone
        return


class _Worker:
    def __init__(self, ctx, fn, time_limit, prepare, others: list[_Worker]) -> None:
        task_r, self.tasks = ctx.Pipe(duplex=False)
        self.results, result_w = ctx.Pipe(duplex=False)
        inherited = ([c for w in others for c in (w.tasks, w.results)]
                     if ctx.get_start_method() == "fork" else [])
        self.process = ctx.Process(target=_worker_main, name="flexctl-worker",
                                   args=(task_r, result_w, fn, time_limit, prepare, inherited))
        self.process.start()
        task_r.close()
        result_w.close()
        self.queue: deque[Task] = deque()  # sent, not yet done, in order
        self.started: float | None = None  # when queue[0] started (monotonic s)
        self.eof = self.broken = False  # its results pipe ended; a task could not be sent

    def stop(self, kill: bool = False) -> None:
        if kill:
            self.process.kill()
        else:
            try:
                self.tasks.send(None)
            except OSError:
                pass
        self.process.join(None if kill else 2.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.tasks.close()
        self.results.close()


class ProcessPool:
    """Worker processes of our own for one batch (see the module docstring).

    Parameters
    ----------
    workers : int
        Number of worker processes.
    chunksize : int
        Cases per message to a worker.
    """

    def __init__(self, workers: int, chunksize: int = 1) -> None:
        self.workers, self.chunksize = workers, chunksize
        # fork shares the already loaded compiled kernels with the workers on Linux
        self.ctx = multiprocessing.get_context(
            "fork" if sys.platform.startswith("linux") else None)

    def run(self, fn, tasks: Sequence[Task], time_limit: float | None, on_done: Done,
            prepare: Callable[[], None] | None = None) -> None:
        """Run every task; ``on_done`` is called in this process as each case finishes."""
        pending: deque[Task] = deque(tasks)
        left = len(tasks)
        pool: list[_Worker] = []

        def spawn() -> None:
            # frozen objects are left alone by the children's garbage collector, so their
            # memory pages stay shared with this process instead of being copied (fork)
            gc.freeze()
            try:
                pool.append(_Worker(self.ctx, fn, time_limit, prepare, pool))
            finally:
                gc.unfreeze()

        def replace(w: _Worker, failure: CaseFailure) -> None:
            nonlocal left
            w.queue.popleft()
            on_done(failure.index, failure)
            left -= 1
            pending.extendleft(reversed(w.queue))  # a fresh worker takes them
            pool.remove(w)
            w.stop(kill=True)
            if pending:
                spawn()

        try:
            for _ in range(min(self.workers, len(tasks))):
                spawn()
            while left:
                for w in pool:  # one chunk running and one queued per worker
                    while pending and not w.broken and len(w.queue) < 2 * self.chunksize:
                        chunk = [pending.popleft()
                                 for _ in range(min(self.chunksize, len(pending)))]
                        try:
                            w.tasks.send(chunk)
                        except OSError:  # it died: handled below with the others
                            pending.extendleft(reversed(chunk))
                            w.broken = True
                        else:
                            w.queue.extend(chunk)
                timeout = None
                if time_limit is not None:
                    starts = [w.started for w in pool if w.started is not None]
                    if starts:
                        timeout = max(0.0, min(starts) + time_limit + grace(time_limit)
                                      - time.monotonic())
                ready = set(wait_ready([c for w in pool for c in (w.results,
                                                                  w.process.sentinel)],
                                       timeout))
                for w in list(pool):
                    if w.results in ready or w.process.sentinel in ready:
                        left -= self._drain(w, on_done)
                    if w.eof or w.broken or not w.process.is_alive():
                        left -= self._drain(w, on_done)  # what it sent before it died
                        w.process.join(1.0)
                        code = w.process.exitcode
                        if w.queue:
                            index, label, _ = w.queue[0]
                            replace(w, CaseFailure(
                                index, label, "WorkerDied", "the worker process running it "
                                "died" + ("" if code is None else f" (exit code {code})")))
                        else:
                            pool.remove(w)
                            w.stop(kill=True)
                            if pending:
                                spawn()
                    elif time_limit is not None and w.started is not None and (
                            time.monotonic() > w.started + time_limit + grace(time_limit)):
                        index, label, _ = w.queue[0]
                        replace(w, CaseFailure(
                            index, label, "TimeoutError",
                            f"not stopped at the time limit of {time_limit:g} s per case; its "
                            f"worker process was terminated {grace(time_limit):g} s later"))
        finally:
            for w in pool:
                w.stop(kill=bool(left))

    @staticmethod
    def _drain(w: _Worker, on_done: Done) -> int:
        """Read every message ``w`` has sent; the number of cases done."""
        n = 0
        try:
            while not w.eof and w.results.poll():
                msg = w.results.recv()
                if msg[0] == "start":
                    w.started = time.monotonic()
                else:
                    w.queue.popleft()
                    w.started = None
                    on_done(msg[1], msg[2])
                    n += 1
        except (EOFError, OSError):
            w.eof = True
        return n

