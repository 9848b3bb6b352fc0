"""C99 code of an MPC through OSQP's code generation: the ``mpc`` kind of :func:`export_c`.

DAQP, the default solver of :func:`flexctl.design_mpc`, generates no C; OSQP does. The
export sets OSQP up on the MPC's condensed program (the Hessian, constraint rows and
bounds of the Python controller, :class:`flexctl.design.mpc.CondensedQP`), has it generate its
embedded workspace (``parameters="vectors"``: the linear term and the bounds change per
sample, the matrices do not) and writes ``NAME_step`` around it:

1. the estimate (the Kalman filter's correction, as the LQG's code) or the measured state;
2. ``e = x - x_ref`` and the program's linear term ``q = F T e`` (``F`` of the program,
   ``T`` the design states); with a rate limit the bounds of the first rate rows from
   ``tau_prev``; ``osqp_update_data_vec``, ``osqp_solve``;
3. ``tau = u0 + du_0`` if OSQP reports the program solved, else the fallback law
   (``u0 - K T e``, as the Python controller's ``lqr_clipped``); the rate window, the
   finite check and the clip to the torque limits; the estimator's time update.

Everything goes into one folder, ``DIR/NAME/``, built aside and renamed into place
(:func:`flexctl.io.files.atomic_write_folder`), after the export has compiled it and run
it in closed loop against the Python controller (:func:`flexctl.io.sil.check_in_loop`) to
measure the solver's worst-case iterations and time per step on this machine, which go
into the header and :attr:`ExportedC.solver`.
"""

from __future__ import annotations

import importlib
import os
import platform
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..design.mpc import CondensedQP, MPCController
from ..errors import FlexctlError, FlexctlWarning, MissingExtraError, ParameterError
from ..model.arm import FlexibleArm
from ..sim.controllers import as_pair
from .c_emit import (
    Code,
    ExportedC,
    header_comment,
    header_text,
    lqg_estimate,
    lqg_start,
    lqg_update,
    reference_state,
    saturate,
)
from .c_fault import finite_function, step_function
from .c_text import comment_text, stamp
from .files import atomic_write_folder
from .schema import describe

__all__ = ["export_mpc_c", "choose_rho", "OSQP_SETTINGS", "RHO_CANDIDATES", "CodegenError"]

#: Settings of the generated solver. Embedded OSQP neither polishes nor adapts rho, so
#: the tolerances are tight (the moves then agree with the exact solution to about 1e-8 N m
#: on well-conditioned programs) and rho is fixed: ``"auto"`` is the one of
#: :data:`RHO_CANDIDATES` with the fewest worst-case iterations in a replay (:func:`choose_rho`).
OSQP_SETTINGS = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 20000, "rho": "auto",
                 "sigma": 1e-6, "alpha": 1.6, "check_termination": 5, "scaling": 10}
#: The rho values :func:`choose_rho` tries: OSQP's default first, then smaller (a program of
#: moves held long, ill-conditioned, needs ten times fewer iterations at 0.01).
RHO_CANDIDATES = (0.1, 0.01, 0.001)
#: The tolerances with real="float": 1e-8 is below float's resolution.
FLOAT_EPS = 1e-5
_EXTRA = "pip install 'flexctl[mpc]'"
_MEASURED = "MEASURED_AT_EXPORT"


class CodegenError(FlexctlError, RuntimeError):
    """OSQP's code generation failed."""


def _osqp():
    """The osqp module with code generation (osqp >= 1.0), or a one-line error."""
    try:
        osqp = importlib.import_module("osqp")
    except ImportError:
        raise MissingExtraError(f"the C export of an MPC generates its QP solver with OSQP, "
                                f"which is not installed: {_EXTRA} (or pip install osqp)"
                                ) from None
    if not callable(getattr(getattr(osqp, "OSQP", None), "codegen", None)) or \
            int(str(getattr(osqp, "__version__", "0")).split(".")[0]) < 1:
        raise MissingExtraError(f"the C export of an MPC needs osqp >= 1.0 (its code "
                                f"generation); found {getattr(osqp, '__version__', '?')}: "
                                f"{_EXTRA}")
    return osqp


def _settings(given: dict | None, real: str) -> dict[str, Any]:
    out = dict(OSQP_SETTINGS)
    if real == "float":
        out.update(eps_abs=FLOAT_EPS, eps_rel=FLOAT_EPS)
    integers = ("max_iter", "check_termination", "scaling")
    for k, v in (given or {}).items():
        if k not in OSQP_SETTINGS:
            raise ParameterError(f"solver_settings may set {sorted(OSQP_SETTINGS)}; got {k!r}")
        if k == "rho" and v == "auto":
            out[k] = v
            continue
        number = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
        ok = number and np.isfinite(v) and v > 0 and (k not in integers or float(v).is_integer())
        if not ok:
            what = "integer" if k in integers else "number"
            raise ParameterError(f"solver_settings[{k!r}] must be a positive {what}; got {v!r}")
        out[k] = int(v) if k in integers else float(v)
    return out


def _setup(osqp, qp: CondensedQP, c: MPCController, settings: dict[str, Any], q: np.ndarray):
    """OSQP on the program with the linear term ``q`` and ``tau_prev = u0``.

    OSQP scales the cost by the size of ``P`` and ``q`` at setup, and the embedded
    code keeps that scaling, so ``q`` should be typical (that of the check's first
    sample): set up at ``q = 0`` the same solver takes about ten times the iterations.
    """
    import scipy.sparse as sp

    lo, hi = qp.bounds(c.u0, c.u0)
    solver = osqp.OSQP()
    solver.setup(sp.triu(sp.csc_matrix(qp.H), format="csc"), q, qp.A_osqp(),
                 lo, hi, verbose=False, warm_starting=True, polishing=False,
                 adaptive_rho=False, **settings)
    return solver


def choose_rho(osqp, qp: CondensedQP, c: MPCController, settings: dict[str, Any],
               q0: np.ndarray, arm: FlexibleArm, maneuver, t_final: float
               ) -> tuple[float, dict[float, int | None]]:
    """The rho of :data:`RHO_CANDIDATES` with the fewest worst-case OSQP iterations.

    The Python MPC runs the check's closed loop; OSQP in Python, with the embedded code's
    settings (no polishing, no rho adaptation: the same iterations), then solves the
    program of each of its samples (from its state or estimate and its last torque).
    A candidate is dropped once its worst case so far exceeds twice the least one's
    (plus 25 iterations).

    Returns
    -------
    rho : float
    worst : dict of float to int or None
        Worst-case iterations per candidate (None: dropped).
    """
    from ..sim.simulation import simulate

    run = simulate(arm, c, maneuver, t_final, torque_limit=tuple(c.torque_limit),
                   dt_out=c.sample_time)
    th, dth, _ = maneuver(run.t)
    x_ref = np.array([arm.pose_state(a[0], a[1], b[0], b[1]) for a, b in zip(th, dth)])
    x_hat, n, est = run.x.copy(), arm.n_x, c.estimator
    if est is not None:  # the estimate x[k|k] the MPC started from, from its state xc[k]
        for k, (t, x, xc) in enumerate(zip(run.t, run.x, run.xc)):
            y = est.sensors.measure(arm, x, xc[n:n + 2], t, interval=c.sample_time)
            x_hat[k] = est.observer.correct(xc[:n], y, xc[n:n + 2])
    Q = qp.F @ c.T @ (x_hat - x_ref).T  # the linear terms, one column per sample
    tau_prev = run.xc[:, n:n + 2] if est is not None else run.xc[:, :2]  # of sample k - 1
    live = {rho: _setup(osqp, qp, c, dict(settings, rho=rho), q0) for rho in RHO_CANDIDATES}
    worst: dict[float, int | None] = dict.fromkeys(RHO_CANDIDATES, 0)
    for k in range(Q.shape[1]):  # sample by sample, so that a slow candidate stops early
        lo, hi = qp.bounds(c.u0, tau_prev[k])
        for rho, solver in live.items():
            solver.update(q=Q[:, k], l=lo, u=hi)
            worst[rho] = max(worst[rho], int(solver.solve(raise_error=False).info.iter))
        least = min(worst[r] for r in live)
        for rho in [r for r in live if worst[r] > 2 * least + 25]:  # hopeless: dropped
            del live[rho]
            worst[rho] = None
    return min(live, key=lambda r: worst[r]), worst


def _law(code: Code, c: MPCController, qp: CondensedQP, state: list, locals_: list[str]) -> tuple:
    """The C of the MPC's step (see the module); returns the measured signals."""
    name, est = code.name, c.estimator
    nx, nv = len(c.state_labels), qp.nv
    m = nv + qp.D.shape[0]
    if est is not None:
        obs = est.observer
        p = len(obs.outputs)
        state.append(("xp", nx, "xhat[k|k-1] - x0, deviation of the predicted estimate"))
        locals_ += ["du[2]", f"ev[{p}]", f"xr[{nx}]", f"e[{nx}]", f"xn[{nx}]", f"xf[{nx}]"]
        lqg_estimate(code, est)  # e = xhat[k|k] - x_ref
        measured = obs.outputs
    else:
        locals_ += [f"xr[{nx}]", f"e[{nx}]"]
        reference_state(code, c.state_labels, None)
        code.line(f"for (i = 0; i < {nx}; ++i) e[i] = y[i] - xr[i];  /* e = x - x_ref */")
        code.count(add=nx)
        measured = c.state_labels
    state.append(("qp", 2, "[0]: OSQP iterations of the last step; [1]: 1 if it used the "
                           "fallback law, else 0"))
    locals_ += [f"q[{nv}]"]
    code.line("/* the program's linear term q = F T e (F: the condensed prediction) */")
    code.matvec("q", qp.F @ c.T, "FT", "e", "=")
    u0 = c.u0
    if qp.rate:
        locals_ += [f"l[{m}]", f"u[{m}]", "d", "lo", "hi"]
        lo, hi = qp.bounds(u0, u0)
        LO, HI = code.const("LO", lo), code.const("HI", hi)
        step = code.const("STEP", c.rate_limit * c.sample_time)
        code.line(f"memcpy(l, {LO}, sizeof l);")
        code.line(f"memcpy(u, {HI}, sizeof u);")
        code.line("for (i = 0; i < 2; ++i) {  /* du_0 - (tau_prev - u0) within one step */")
        code.line(f"    d = s->tau_prev[i] - {name}_U0[i];")
        code.line(f"    l[{nv} + i] = d - {step}[i];")
        code.line(f"    u[{nv} + i] = d + {step}[i];")
        code.line("}")
        code.count(add=6)
        update = f"osqp_update_data_vec(&{name}_solver, q, l, u)"
    else:  # the bounds of the setup hold at every sample
        update = f"osqp_update_data_vec(&{name}_solver, q, NULL, NULL)"
    code.const("U0", u0)
    code.line(f"solved = {update} == 0")
    code.line(f"    && osqp_solve(&{name}_solver) == 0")
    code.line(f"    && {name}_solver.info->status_val == OSQP_SOLVED;")
    code.line("if (solved) {  /* tau = u0 + du_0 */")
    code.line(f"    tau[0] = {name}_U0[0] + {name}_solver.solution->x[0];")
    code.line(f"    tau[1] = {name}_U0[1] + {name}_solver.solution->x[1];")
    code.line("} else {  /* the fallback law (lqr_clipped): tau = u0 - K T e */")
    code.line(f"    tau[0] = {name}_U0[0];")
    code.line(f"    tau[1] = {name}_U0[1];")
    code.matvec("tau", c.K_full, "KT", "e", "-=")
    code.line("}")
    code.count(add=2)
    code.line(f"s->qp[0] = ({name}_real){name}_solver.info->iter;")
    code.line("s->qp[1] = solved ? 0 : 1;")
    if qp.rate:
        code.line("for (i = 0; i < 2; ++i) {  /* the window the rate limit leaves */")
        code.line(f"    lo = s->tau_prev[i] - {name}_STEP[i];")
        code.line(f"    hi = s->tau_prev[i] + {name}_STEP[i];")
        code.line("    if (tau[i] > hi) tau[i] = hi;")
        code.line("    else if (tau[i] < lo) tau[i] = lo;")
        code.line("}")
        code.count(add=4, cmp=4)
    saturate(code, c.torque_limit)
    if est is not None:
        lqg_update(code, est, nx)
    code.line("s->tau_prev[0] = tau[0];")
    code.line("s->tau_prev[1] = tau[1];")
    return measured


def _check_maneuver(c: MPCController):
    from ..sim.maneuver import Maneuver

    end = c.pose if any(c.pose) else (0.768, 0.384)
    return Maneuver(start=(0.0, 0.0), end=end, profile="step")


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _measured_lines(rec: dict[str, Any], name: str) -> list[str]:
    if rec.get("measured") is None:
        return [f"Measured at export: not measured ({rec['why']})."]
    r = rec["measured"]
    return [
        f"Measured at export on this machine ({rec['machine']}; compiled with {rec['cc']} "
        f"-O2; load average {rec['load']:.2f}), in closed loop on the nonlinear arm over "
        f"{r['samples']} samples ({rec['maneuver']}; {r['saturated_samples']} with a torque "
        f"at its limit):",
        f"  OSQP iterations per step: worst {r['iterations_max']}, mean "
        f"{r['iterations_mean']:.1f}; {r['fallbacks']} step(s) used the fallback law.",
        f"  Time per {name}_step: worst {r['cpu_max'] * 1e3:.4f} ms of CPU "
        f"({r['wall_max'] * 1e3:.4f} ms wall-clock, which counts preemption), median "
        f"{r['cpu_median'] * 1e3:.4f} ms; the sample time is {rec['sample_time'] * 1e3:g} ms.",
        f"  Torques against the Python controller ({rec['python_solver']}): largest "
        f"difference {r['max_abs']:.3g} N m ({r['max_rel']:.3g} of the peak {r['peak']:.3g} "
        f"N m).",
        "These figures are of this machine; measure on the target (the iterations carry "
        "over, the time does not)."] + (
        ["WARNING: the worst step took longer than the sample time here; loosen the "
         "tolerances or change rho (export_c solver_settings), or shorten the horizon."]
        if r["cpu_max"] > rec["sample_time"] else [])


def _makefile(name: str, version: str) -> str:
    return (f"# lib{name}.a: the controller {name}.c and OSQP's embedded solver, "
            f"generated by flexctl {version}.\n"
            + "CC ?= cc\nCFLAGS ?= -std=c99 -O2\nINCLUDES = -I. -Iinc/public -Iinc/private\n"
            f"SRCS = {name}.c {name}_workspace.c $(wildcard src/*.c)\n"
            "OBJS = $(SRCS:.c=.o)\n\n"
            f"lib{name}.a: $(OBJS)\n\t$(AR) rcs $@ $^\n\n"
            "%.o: %.c\n\t$(CC) $(CFLAGS) $(INCLUDES) -c $< -o $@\n\n"
            f".PHONY: clean\nclean:\n\trm -f $(OBJS) lib{name}.a\n")


def export_mpc_c(c: MPCController, directory: Path, *, name: str, real: str,
                 arm: FlexibleArm | None, torque_limit, source: str | None, force: bool,
                 check_maneuver=None, check_time: float = 1.0,
                 solver_settings: dict | None = None) -> ExportedC:
    """The MPC's export (see :func:`flexctl.export_c`, which checks name, real and arm)."""
    from .. import __version__
    from .sil import check_in_loop, compile_c, find_c_compiler

    if arm is None:
        raise ParameterError("the C export of an MPC runs it in closed loop on the arm to "
                             "measure its solver's iterations and time: give arm=")
    if torque_limit is not None:
        lim = as_pair("torque_limit", torque_limit)
        if not np.allclose(lim, c.torque_limit, rtol=1e-12, atol=0):
            raise ParameterError(f"the MPC's torque limit {c.torque_limit.tolist()} N m is a "
                                 f"design input; torque_limit={lim.tolist()} differs (design "
                                 f"the MPC with that limit)")
    check_time = float(check_time)
    if not np.isfinite(check_time) or check_time < c.sample_time:
        raise ParameterError(f"check_time must be at least one sample ({c.sample_time:g} s); "
                             f"got {check_time!r}")
    from ..sim.maneuver import Maneuver

    maneuver = _check_maneuver(c) if check_maneuver is None else check_maneuver
    if not isinstance(maneuver, Maneuver):
        raise ParameterError(f"check_maneuver must be a Maneuver or None; got "
                             f"{type(maneuver).__name__}")
    settings = _settings(solver_settings, real)
    folder = Path(directory) / name
    if (folder.exists() or folder.is_symlink()) and not force:
        raise ParameterError(f"{folder} exists; force=True replaces it")
    osqp = _osqp()
    qp = CondensedQP(c, solver="osqp")
    x_start = arm.pose_state(*maneuver.start)
    x_end = arm.pose_state(*maneuver.end)
    q0 = qp.F @ (c.T @ (x_start - x_end))
    replay = None
    if settings["rho"] == "auto":
        rho, replay = choose_rho(osqp, qp, c, settings, q0, arm, maneuver, check_time)
        settings["rho"] = rho
    solver = _setup(osqp, qp, c, settings, q0)
    if hasattr(solver, "has_capability") and not solver.has_capability("OSQP_CAPABILITY_CODEGEN"):
        raise CodegenError(f"this osqp build cannot generate code: {_EXTRA} (the PyPI wheels "
                           f"can)")

    code = Code(name, real)
    state = [("tau_prev", 2, "torque returned by the last step, N m")]
    locals_: list[str] = []
    measured = _law(code, c, qp, state, locals_)
    state.append(("fault", 2, "[0]: 1 if the last step faulted, else 0; [1]: faulted steps "
                              "since init"))
    checked = [(f, k) for f, k, _ in state if f not in ("tau_prev", "fault")]
    code.count(cmp=len(measured) + 6 + 2 + sum(k for _, k in checked))
    ops = dict(code.ops)
    ops["flops"] = ops["mul"] + ops["add"] + ops["div"]
    init = ["    memset(s, 0, sizeof *s);", f"    s->tau_prev[0] = {code.lit(c.u0[0])};",
            f"    s->tau_prev[1] = {code.lit(c.u0[1])};"]
    init_measured = [f"    {name}_init(s);"]
    if c.estimator is not None:
        init_measured = lqg_start(code, c.estimator, init) or init_measured
    init.append(f"    osqp_cold_start(&{name}_solver);  /* the solver's iterates from zero */")

    R, N = f"{name}_real", name.upper()
    nv, m = qp.nv, qp.nv + qp.D.shape[0]
    src = source or f"a {type(c).__name__} object"
    info = describe(c, arm)
    rho_note = "" if replay is None else (
        "; of " + ", ".join(f"{r!r}" for r in RHO_CANDIDATES) + " the one with the fewest "
        "worst-case iterations in a replay of the check's programs: " + ", ".join(
            f"{w if w is not None else 'more'}" for w in replay.values()))
    extra = [
        "",
        f"QP solver: OSQP {osqp.__version__}, its embedded code (generated by OSQP, mode 1: "
        f"q, l and u change per sample, the matrices not) in this folder: {nv} moves, {m} "
        f"constraint rows, eps_abs {settings['eps_abs']!r}, eps_rel {settings['eps_rel']!r}, "
        f"max_iter {settings['max_iter']}, rho {settings['rho']!r} (fixed: embedded OSQP "
        f"neither adapts rho nor polishes{rho_note}), sigma {settings['sigma']!r}, alpha "
        f"{settings['alpha']!r}, check_termination {settings['check_termination']}, "
        f"warm-started from the last sample. A step whose program OSQP does not report "
        f"solved uses the fallback law tau = u0 - K T (x - x_ref), clipped; s->qp holds the "
        f"last step's iterations and whether it fell back.",
        f"One controller per program: the solver's workspace is the global {name}_solver of "
        f"{name}_workspace.c (OSQP's own functions are not prefixed: link one exported MPC "
        f"per image). Build: every .c of this folder and of src/ with -I. -Iinc/public "
        f"-Iinc/private (make builds lib{name}.a); no dynamic memory.",
        "The operation count above leaves out the QP solve (its iterations are below).",
        _MEASURED]
    comment = header_comment(name, "mpc", f" (horizon {c.horizon} moves, OSQP)",
                              c.sample_time, measured, info["law"], c.torque_limit, ops, src,
                              __version__, real, arm, {}, extra=extra)
    header = header_text(name, real, comment, state, measured, c.torque_limit, {},
                         c.sample_time, init_note=" (and the solver from zero)")
    decl = ["    int ok = 1, solved;", "    int i;", "    int j;", f"    {R} acc;",
            f"    {R} " + ", ".join(locals_) + ";"]
    uses_y = any("y[" in s for s in init_measured)
    src_text = (
        f"/* {name}.c: generated by flexctl {__version__} from {comment_text(src)}; see "
        f"{name}.h. */\n"
        f"#include <math.h>\n#include <string.h>\n\n#include \"osqp.h\"\n"
        f"#include \"{name}_workspace.h\"\n#include \"{name}.h\"\n\n"
        f"#if !defined({N}_STAMP) || {N}_STAMP != STAMP_PLACEHOLDER\n"
        f"#error \"{name}.h is not the header of this {name}.c (another export): export both "
        f"again\"\n#endif\n\n"
        + "\n".join(code.consts) + "\n\n"
        + finite_function(name, R)
        + f"void {name}_init({name}_state *s)\n{{\n" + "\n".join(init) + "\n}\n\n"
        + f"void {name}_init_measured({name}_state *s, const {R} *y)\n{{\n"
        + ("    int i;\n" if any("i = 0" in s for s in init_measured) else "")
        + ("" if uses_y else "    (void)y;\n")
        + "\n".join(init_measured) + "\n}\n\n"
        + "/* The law; 0 if its command before the limit was not finite. */\n"
        + f"static int {name}_law({name}_state *s, const {R} *y, const {R} *ref, {R} *tau)"
        + "\n{\n" + "\n".join(decl) + "\n" + "\n".join(code.body) + "\n    return ok;\n}\n\n"
        + step_function(name, R, checked, True, [])
        + f"int {name}_fault(const {name}_state *s)\n{{\n    return s->fault[0] != 0;\n}}\n")
    tag = stamp(header, src_text)  # of the code: the measured lines come after
    header = header.replace("STAMP_PLACEHOLDER", tag)
    src_text = src_text.replace("STAMP_PLACEHOLDER", tag)
    n_state = sum(k for _, k, _ in state)
    fields_t = tuple((f, k) for f, k, _ in state)

    def exported(where: Path, record: dict | None) -> ExportedC:
        srcs = (where / f"{name}_workspace.c",) + tuple(sorted((where / "src").glob("*.c")))
        return ExportedC(
            header=where / f"{name}.h", source=where / f"{name}.c", name=name, real=real,
            kind="mpc", sample_time=float(c.sample_time), measured=tuple(measured),
            state_size=n_state, torque_limit=c.torque_limit, operations=ops, controller=c,
            state_fields=fields_t, stamp=tag, folder=where, sources=srcs,
            include_dirs=(where, where / "inc" / "public", where / "inc" / "private"),
            solver=record)

    def fill(tmp: Path) -> dict[str, Any]:
        try:
            solver.codegen(str(tmp), parameters="vectors", extension_name=None,
                           force_rewrite=True, use_float=real == "float", prefix=f"{name}_")
        except Exception as exc:  # OSQP reports failures by assert and by OSError
            raise CodegenError(f"OSQP's code generation failed ({type(exc).__name__}: "
                               f"{comment_text(exc) or 'no message'}); {_EXTRA} installs a "
                               f"working osqp") from None
        for junk in ("emosqp.c", "Makefile"):  # OSQP's example program and its build
            (tmp / junk).unlink(missing_ok=True)
        ours = {f"{name}.h", f"{name}.c"}
        clash = sorted(str(p.relative_to(tmp)) for p in tmp.rglob("*") if p.name in ours)
        if clash:  # "osqp.h", "types.h": ours would shadow (or be) OSQP's
            raise ParameterError(f"name {name!r} is taken by OSQP's generated {clash[0]}; "
                                 f"choose another")
        (tmp / "Makefile").write_text(_makefile(name, __version__), encoding="utf-8")
        (tmp / f"{name}.c").write_text(src_text, encoding="utf-8")
        (tmp / f"{name}.h").write_text(header, encoding="utf-8")
        record: dict[str, Any] = {"solver": "osqp", "osqp_version": osqp.__version__,
                                  "settings": dict(settings), "moves": nv, "rows": m,
                                  "sample_time": float(c.sample_time),
                                  "python_solver": c.solver, "measured": None,
                                  "rho_replay": replay}
        cc = find_c_compiler()
        if cc is None:
            record["why"] = "no C compiler found at export"
        else:
            compiled = compile_c(exported(tmp, None), compiler=cc)
            report = check_in_loop(arm, compiled, maneuver, check_time)
            record.update(measured=report, machine=_cpu_model(), cc=os.path.basename(cc),
                          load=os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan"),
                          maneuver=f"{maneuver.profile} from {tuple(maneuver.start)} to "
                                   f"{tuple(maneuver.end)} rad, {check_time:g} s")
        text = "\n".join((" * " + comment_text(s)).rstrip()
                         for s in _measured_lines(record, name))
        (tmp / f"{name}.h").write_text(header.replace(f" * {_MEASURED}", text),
                                       encoding="utf-8")
        return record

    Path(directory).mkdir(parents=True, exist_ok=True)
    record = atomic_write_folder(folder, fill, overwrite=force)
    r = record["measured"]
    if r is not None and r["cpu_max"] > c.sample_time:
        warnings.warn(f"the exported MPC's worst step took {r['cpu_max'] * 1e3:.3g} ms of CPU "
                      f"here ({r['iterations_max']} OSQP iterations), more than its sample "
                      f"time {c.sample_time * 1e3:g} ms: see solver_settings of export_c",
                      FlexctlWarning, stacklevel=3)
    return exported(folder, record)
