"""Software in the loop: compile generated C code and run it as a flexctl Controller.

:func:`compile_c` builds the code of :func:`flexctl.export_c` into a shared
library with the system C compiler (``cc -std=c99 -Wall -Wextra -Werror -O2``)
and loads it with :mod:`ctypes`. The result, a :class:`CompiledController`,
runs in :func:`flexctl.simulate` like any controller: at each sample it
reads the sensors the generated code expects from the plant state and calls
``NAME_step``.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..design.sensors import measurement_function
from ..errors import FlexctlError
from ..sim.controllers import Controller
from .c_emit import ExportedC

if TYPE_CHECKING:  # pragma: no cover
    from ..model.arm import FlexibleArm

__all__ = ["CFLAGS", "find_c_compiler", "compile_c", "CompiledController", "CompilerError",
           "Lockstep", "check_in_loop"]

#: Flags every generated file must compile with, warnings as errors.
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")


class CompilerError(FlexctlError, RuntimeError):
    """No C compiler, or the generated code did not compile."""


def find_c_compiler() -> str | None:
    """Path of the C compiler: ``$CC``, else ``cc``, ``gcc`` or ``clang`` on PATH; or None."""
    for cand in filter(None, (os.environ.get("CC"), "cc", "gcc", "clang")):
        path = shutil.which(cand)
        if path:
            return path
    return None


def compile_c(exported: ExportedC, *, compiler: str | None = None,
              workdir: str | os.PathLike | None = None) -> CompiledController:
    """Compile an export into a shared library and load it as a controller.

    Parameters
    ----------
    exported : ExportedC
        What :func:`flexctl.export_c` wrote.
    compiler : str, optional
        C compiler; :func:`find_c_compiler` by default.
    workdir : path-like, optional
        Folder for the library; by default a temporary folder, removed once the
        library is loaded (nothing is left behind).

    Raises
    ------
    CompilerError
        If no compiler is found or the code does not compile (with its output).
    """
    cc = compiler or find_c_compiler()
    if cc is None:
        raise CompilerError("no C compiler found (set CC or install cc, gcc or clang)")
    temporary = None if workdir is not None else tempfile.mkdtemp(prefix="flexctl-sil-")
    folder = Path(workdir or temporary)
    out = folder / f"lib{exported.name}.so"
    inc = [f"-I{d}" for d in exported.include_dirs]
    try:
        objects = []
        if exported.sources:  # the solver's own code: its flags, not our -Werror
            objdir = Path(tempfile.mkdtemp(prefix=f"{exported.name}-obj-", dir=folder))
            _run(cc, [cc, *SOLVER_CFLAGS, "-fPIC", *inc, "-c",
                      *(str(p) for p in exported.sources)], cwd=objdir)
            objects = sorted(str(p) for p in objdir.glob("*.o"))
        timing = folder / f"{exported.name}_sil_timing.c"
        timing.write_text(_TIMING.replace("NAME", exported.name), encoding="utf-8")
        _run(cc, [cc, *CFLAGS, "-shared", "-fPIC", f"-I{exported.header.parent}", *inc, "-o",
                  str(out), str(exported.source), str(timing), *objects, "-lm"])
        lib = ctypes.CDLL(str(out))
    finally:
        if temporary is not None:  # a loaded library stays mapped once its file is gone
            shutil.rmtree(temporary, ignore_errors=True)
    return CompiledController(exported, lib)


#: Flags of a solver's generated sources (OSQP's do not compile warning-free).
SOLVER_CFLAGS = ("-std=c99", "-O2")

#: A step timed by the system clocks, compiled beside (never into) the exported code.
_TIMING = """#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "NAME.h"

void NAME_sil_timed_step(NAME_state *s, const NAME_real *y, const NAME_real *ref,
                         NAME_real *tau, double *ns);

static double NAME_sil_ns(const struct timespec *a, const struct timespec *b)
{
    return (double)(b->tv_sec - a->tv_sec) * 1e9 + (double)(b->tv_nsec - a->tv_nsec);
}

/* NAME_step, and its wall-clock and thread CPU time in ns in ns[0], ns[1]. */
void NAME_sil_timed_step(NAME_state *s, const NAME_real *y, const NAME_real *ref,
                         NAME_real *tau, double *ns)
{
    struct timespec w0, w1, c0, c1;
    clock_gettime(CLOCK_MONOTONIC, &w0);
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c0);
    NAME_step(s, y, ref, tau);
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c1);
    clock_gettime(CLOCK_MONOTONIC, &w1);
    ns[0] = NAME_sil_ns(&w0, &w1);
    ns[1] = NAME_sil_ns(&c0, &c1);
}
"""


def _run(cc: str, cmd: list[str], cwd: Path | None = None) -> None:
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    except OSError as exc:
        raise CompilerError(f"cannot run {cc}: {exc.strerror or exc}") from None
    if run.returncode != 0:
        raise CompilerError(f"{' '.join(cmd)} failed: {run.stderr.strip()}")


class CompiledController(Controller):
    """A controller whose law is the compiled ``NAME_step`` of generated C code.

    Its internal state ``xc`` is the C state struct as reals (``tau_prev``
    first). ``output`` runs a step on a copy of it, ``update`` keeps the
    result, so it fits :func:`flexctl.simulate`'s sampled loop exactly. The
    measured signals come from the plant state: the full state for an LQR,
    the joint angles and rates (with ``gamma`` read while ``tau_prev`` is
    applied) for a PD, the controller's :class:`~flexctl.Sensors` (noise and
    quantisation included) for an LQG.
    """

    kind = "c"

    def __init__(self, exported: ExportedC, lib: ctypes.CDLL) -> None:
        self.exported = exported
        self.sample_time = exported.sample_time
        self._lib = lib
        self._dtype = np.float64 if exported.real == "double" else np.float32
        ctype = ctypes.c_double if exported.real == "double" else ctypes.c_float
        ptr = ctypes.POINTER(ctype)
        name = exported.name
        self._step = getattr(lib, f"{name}_step")
        self._step.argtypes = [ptr, ptr, ptr, ptr]
        self._step.restype = None
        self._timed_step = getattr(lib, f"{name}_sil_timed_step")
        self._timed_step.argtypes = [ptr, ptr, ptr, ptr, ctypes.POINTER(ctypes.c_double)]
        self._timed_step.restype = None
        #: Per step run: wall-clock and thread CPU time of ``NAME_step`` in s.
        self.step_times: list[tuple[float, float]] = []
        #: Per step run of an MPC: the QP's iterations and 1 if the step fell back.
        self.solver_log: list[tuple[int, int]] = []
        fields = dict(exported.state_fields)
        names = [f for f, _ in exported.state_fields]
        self._qp_at = (sum(fields[f] for f in names[:names.index("qp")])
                       if "qp" in fields else None)
        self._last = None
        self.compiled_plant = bool(getattr(exported.controller, "compiled_plant", False))
        self._init = getattr(lib, f"{name}_init")
        self._init.argtypes = [ptr]
        self._init_measured = getattr(lib, f"{name}_init_measured")
        self._init_measured.argtypes = [ptr, ptr]
        self._ptr = ptr
        ctrl = exported.controller
        self._sensors = getattr(ctrl, "sensors", None)
        if exported.kind == "mpc" and ctrl.estimator is not None:
            self._sensors = ctrl.estimator.sensors

    def _p(self, a: np.ndarray):
        return a.ctypes.data_as(self._ptr)

    def _measure(self, arm: FlexibleArm, t: float, x: np.ndarray, tau_prev: np.ndarray):
        if self._sensors is not None:
            y = self._sensors.measure(arm, x, tau_prev, t, interval=self.sample_time)
        elif self.exported.kind == "mpc":  # a full-state MPC reads the state itself
            y = x
        else:
            y = measurement_function(arm, self.exported.measured)(x, tau_prev)
        return np.ascontiguousarray(y, dtype=self._dtype)

    def initial_state(self, arm: FlexibleArm, x0: np.ndarray) -> np.ndarray:
        c = self.exported.controller
        c.initial_state(arm, x0)  # the same checks of the arm as the Python controller
        s = np.zeros(self.exported.state_size, dtype=self._dtype)
        self._init(self._p(s))
        # every law's NAME_init_measured: those that start from the first reading do so
        y = self._measure(arm, 0.0, np.asarray(x0, float), np.asarray(s[:2], float))
        self._init_measured(self._p(s), self._p(y))
        self._last = None
        self.step_times, self.solver_log = [], []
        return s.astype(float)

    def _run(self, arm, t, xc, x, ref):
        r = np.ascontiguousarray(np.concatenate(ref), dtype=self._dtype)
        # one step per sample: output() and update() of a sample share it (an MPC's
        # solver keeps its warm start outside the state, so a second step would differ)
        key = (t, np.asarray(xc, float).tobytes(), np.asarray(x, float).tobytes(), r.tobytes())
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        s = np.array(xc, dtype=self._dtype)  # a copy: output() must not change xc
        y = self._measure(arm, t, x, np.asarray(xc[:2], float))
        tau = np.zeros(2, dtype=self._dtype)
        ns = np.zeros(2)
        self._timed_step(self._p(s), self._p(y), self._p(r), self._p(tau),
                         ns.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        self.step_times.append((ns[0] * 1e-9, ns[1] * 1e-9))
        if self._qp_at is not None:
            self.solver_log.append((int(s[self._qp_at]), int(s[self._qp_at + 1])))
        self._last = (key, (s, tau))
        return s, tau

    def output(self, arm, t, xc, x, ref):
        return self._run(arm, t, xc, x, ref)[1].astype(float)

    def update(self, arm, t, xc, x, ref, tau):
        return self._run(arm, t, xc, x, ref)[0].astype(float)


class Lockstep(Controller):
    """The compiled controller in the loop, its Python original in its shadow.

    At each sample the compiled controller's torque is applied; the Python
    controller reads the same plant state and sensors, computes its torque
    (clipped to ``torque_limit`` like the plant's actuators would) and updates
    its state with the torque actually applied, so both see the same history
    and the comparison is sample by sample. ``log`` holds
    ``(t, tau_compiled, tau_python)`` per sample.
    """

    kind = "lockstep"

    def __init__(self, compiled: CompiledController,
                 torque_limit: np.ndarray | None = None) -> None:
        self.compiled = compiled
        self.python = compiled.exported.controller
        self.sample_time = compiled.sample_time
        self.limit = None if torque_limit is None else np.asarray(torque_limit, float)
        self.log: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._n = compiled.exported.state_size
        self.compiled_plant = compiled.compiled_plant

    def initial_state(self, arm, x0):
        self.log = []
        return np.concatenate((self.compiled.initial_state(arm, x0),
                               self.python.initial_state(arm, x0)))

    def output(self, arm, t, xc, x, ref):
        return self.compiled.output(arm, t, xc[: self._n], x, ref)

    def update(self, arm, t, xc, x, ref, tau):
        xa, xb = xc[: self._n], xc[self._n:]
        tau_py = np.asarray(self.python.output(arm, t, xb, x, ref), float)
        if self.limit is not None:
            tau_py = np.clip(tau_py, -self.limit, self.limit)
        self.log.append((t, np.array(tau, float), tau_py))
        return np.concatenate((self.compiled.update(arm, t, xa, x, ref, tau),
                               self.python.update(arm, t, xb, x, ref, tau)))


def check_in_loop(arm, compiled: CompiledController, maneuver, t_final: float,
                  **simulate_options) -> dict[str, float]:
    """Run ``compiled`` as the controller of the nonlinear arm, its Python original in lockstep.

    Parameters
    ----------
    arm : FlexibleArm
    compiled : CompiledController
    maneuver : Maneuver
    t_final : float
        In s.
    **simulate_options
        Passed to :func:`flexctl.simulate` (``dt_out``, ``rtol``, ...); the
        export's torque limits are the actuators'.

    Returns
    -------
    dict
        ``max_abs`` (N m) and ``max_rel`` (relative to the peak torque)
        difference between the torques, ``peak`` (N m), ``samples`` and
        ``saturated_samples`` (samples with a torque at its limit); the compiled
        step's largest and median wall-clock and thread CPU times ``wall_max``,
        ``wall_median``, ``cpu_max``, ``cpu_median`` (s, on this machine, through
        the system clocks around ``NAME_step``); for an MPC also ``iterations_max``,
        ``iterations_mean`` (of the QP solver) and ``fallbacks`` (steps that used the
        fallback law).
    """
    from ..sim.simulation import simulate

    limit = compiled.exported.torque_limit
    lock = Lockstep(compiled, limit)
    opts = dict(simulate_options)
    opts.setdefault("dt_out", compiled.sample_time)
    simulate(arm, lock, maneuver, t_final, torque_limit=None if limit is None
             else tuple(limit), **opts)
    tc = np.array([r[1] for r in lock.log])
    tp = np.array([r[2] for r in lock.log])
    peak = float(np.abs(tp).max())
    diff = float(np.abs(tc - tp).max())
    saturated = 0 if limit is None else int(np.sum(np.any(np.abs(tc) >= limit, axis=1)))
    times = np.array(compiled.step_times).reshape(-1, 2)
    out = {"max_abs": diff, "max_rel": diff / peak if peak > 0 else diff, "peak": peak,
           "samples": len(lock.log), "saturated_samples": saturated,
           "wall_max": float(times[:, 0].max()), "wall_median": float(np.median(times[:, 0])),
           "cpu_max": float(times[:, 1].max()), "cpu_median": float(np.median(times[:, 1]))}
    if compiled.solver_log:
        its = np.array(compiled.solver_log)
        out.update(iterations_max=int(its[:, 0].max()), iterations_mean=float(its[:, 0].mean()),
                   fallbacks=int(its[:, 1].sum()))
    return out
