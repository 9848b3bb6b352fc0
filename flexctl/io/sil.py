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
from .c_export import ExportedC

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
    out = Path(workdir or temporary) / f"lib{exported.name}.so"
    try:
        cmd = [cc, *CFLAGS, "-shared", "-fPIC", "-o", str(out), str(exported.source), "-lm"]
        try:
            run = subprocess.run(cmd, capture_output=True, text=True)
        except OSError as exc:
            raise CompilerError(f"cannot run {cc}: {exc.strerror or exc}") from None
        if run.returncode != 0:
            raise CompilerError(f"{' '.join(cmd)} failed: {run.stderr.strip()}")
        lib = ctypes.CDLL(str(out))
    finally:
        if temporary is not None:  # a loaded library stays mapped once its file is gone
            shutil.rmtree(temporary, ignore_errors=True)
    return CompiledController(exported, lib)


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
        self._init = getattr(lib, f"{name}_init")
        self._init.argtypes = [ptr]
        self._init_measured = getattr(lib, f"{name}_init_measured")
        self._init_measured.argtypes = [ptr, ptr]
        self._ptr = ptr
        self._sensors = getattr(exported.controller, "sensors", None)

    def _p(self, a: np.ndarray):
        return a.ctypes.data_as(self._ptr)

    def _measure(self, arm: FlexibleArm, t: float, x: np.ndarray, tau_prev: np.ndarray):
        if self._sensors is not None:
            y = self._sensors.measure(arm, x, tau_prev, t, interval=self.sample_time)
        elif self.exported.kind == "lqr":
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
        return s.astype(float)

    def _run(self, arm, t, xc, x, ref):
        s = np.array(xc, dtype=self._dtype)  # a copy: output() must not change xc
        y = self._measure(arm, t, x, np.asarray(xc[:2], float))
        r = np.ascontiguousarray(np.concatenate(ref), dtype=self._dtype)
        tau = np.zeros(2, dtype=self._dtype)
        self._step(self._p(s), self._p(y), self._p(r), self._p(tau))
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
        ``saturated_samples`` (samples with a torque at its limit).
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
    return {"max_abs": diff, "max_rel": diff / peak if peak > 0 else diff, "peak": peak,
            "samples": len(lock.log), "saturated_samples": saturated}
