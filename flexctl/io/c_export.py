"""C99 code of a sampled controller, for a microcontroller or a real-time target.

:func:`export_c` writes ``NAME.h`` and ``NAME.c``: no dynamic memory, no
dependency beyond ``<math.h>`` and ``<string.h>``, a state struct, and

.. code-block:: c

    void NAME_init(NAME_state *s);
    void NAME_init_measured(NAME_state *s, const NAME_real *y);
    void NAME_step(NAME_state *s, const NAME_real *y, const NAME_real *ref, NAME_real *tau);

called once per sample: ``y`` holds the measured signals, ``ref`` the
reference sample (phi_ref, beta_ref, dphi_ref, dbeta_ref, ddphi_ref,
ddbeta_ref), ``tau`` receives the saturated torques (tau1, tau2) in N m. The
header lists every signal by index, name and unit, the sample time, the
torque limits and the law in execution order, and says which flexctl version
and gains file made it. The code computes exactly what the Python controller
computes (:mod:`flexctl.io.sil` checks it in the loop).

An MPC is written as a folder with the QP solver OSQP generates for its program
(:mod:`flexctl.io.c_mpc`), checked in the loop and measured at export.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..design.lqg import LQGController
from ..design.lqr import LQRController, rigid_feedforward_constants
from ..design.lti import REFERENCE_ROWS, TORQUES, LTIController, law_of
from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..sim.controllers import Controller, as_pair
from ..sim.maneuver import Maneuver
from .c_emit import (
    Code,
    ExportedC,
    header_comment,
    header_text,
    saturate,
)
from .c_fault import finite_function, step_function
from .c_text import C_KEYWORDS, check_name, comment_text, literal, stamp
from .files import atomic_write_texts, check_writable
from .schema import describe

__all__ = ["export_c", "ExportedC", "REALS", "C_KEYWORDS"]

#: Real types of the generated code.
REALS = ("double", "float")


def _undelay(controller: Controller) -> Controller:
    """``Delayed(c, 1)`` of an LQR or LQG as the same law with ``Kw = 0`` (one pending torque)."""
    from ..sim.controllers import Delayed

    if not isinstance(controller, Delayed):
        return controller
    inner = controller.controller
    if controller.delay == 1 and isinstance(inner, (LQRController, LQGController)) and \
            inner.Kw is None:
        return dataclasses.replace(inner, Kw=np.zeros((2, 2)))
    raise ParameterError(f"no C export for a {controller.delay}-sample delay of a "
                         f"{getattr(inner, 'kind', '?')} controller; exportable: one sample of "
                         f"an lqr or lqg (or design for the delay: design_lqr(..., delay=1))")


def _winds_back(c: LTIController) -> bool:
    """Whether the law (any law of its schedule) feeds the torque excess back (anti-windup)."""
    laws = c.schedule.laws if c.schedule is not None else (c,)
    return any(bool(np.any(law.split()["W"])) for law in laws)


def _rigid_feedforward(code: Code, arm: FlexibleArm | None) -> list[str]:
    """``ff1``, ``ff2``: the rigid arm's computed torque along ``ref``; returns its locals.

    The one emitter of the feedforward of every law that adds it (``feedforward="rigid"``
    on an LQR or a state-space law), as :func:`flexctl.design.lqr.rigid_feedforward`.
    """
    if arm is None:
        raise ParameterError("the rigid feedforward needs the arm (its inertias) to be "
                             "exported")
    k = rigid_feedforward_constants(arm)
    I1, I2, a = (code.lit(k[s]) for s in ("I1", "I2", "a"))
    code.line("d = ref[1] - ref[0];  /* rigid feedforward: d = beta_ref - phi_ref */")
    code.line(f"cd = {a} * {code.name}_COS(d);")
    code.line(f"sd = {a} * {code.name}_SIN(d);")
    code.line(f"ff2 = {I2} * ref[5] + cd * ref[4] + sd * ref[2] * ref[2];")
    code.line(f"ff1 = ff2 + {I1} * ref[4] + cd * ref[5] - sd * ref[3] * ref[3];")
    code.count(add=7, mul=10, trig=2)
    return ["d", "cd", "sd", "ff1", "ff2"]


def _state_space(code: Code, c: LTIController, state: list, locals_: list[str],
                 limit, arm: FlexibleArm | None = None) -> tuple[tuple[str, ...], str]:
    """Any state-space law: ``v`` from y, ref, the features and tau_prev, ``tau = d + C xi +
    D v (+ tau_ff)``, the limit, then ``xi = A xi + B v + b (+ W (tau_cmd - tau))``.

    The one emitter of every linear law (:class:`~flexctl.LTIController` form, which every
    linear kind converts to); it appends the law's state (``xi``) and locals and returns
    the measured signals and a form note.
    """
    A, B, C, D = c.matrices
    k, nv = c.order, len(c.inputs)
    measured = c.measured
    parts = c.split()
    if c.uses_gravity:
        raise ParameterError("the law reads the gravity features (holding torques of the "
                             "reference pose), which the C export does not generate; export "
                             "for the horizontal arm")
    W, (out0, b) = parts["W"], c.constant_terms
    sched = c.schedule  # a schedule: the blend of the bracketing laws, on the absolute inputs
    if k:
        state.append(("xi", k, "state of the law"))
        locals_.append(f"xn[{k}]")
    if nv:
        locals_.append(f"v[{nv}]")
    reads_ff = any(s in ("tau1_ff", "tau2_ff") for s in c.inputs)
    if reads_ff or c.feedforward == "rigid":
        locals_ += _rigid_feedforward(code, arm)
    u0 = np.zeros(2) if sched is not None else c.u0
    y0, r0 = (iter(np.zeros(len(c.y0))), iter(np.zeros(len(c.r0)))) if sched is not None \
        else (iter(c.y0), iter(c.r0))
    for j, s in enumerate(c.inputs):
        if s in ("tau1", "tau2"):
            code.line(f"v[{j}] = 0;  /* {comment_text(s)} applied: set after the limit */")
            continue
        if s in measured:
            code.line(f"v[{j}] = y[{measured.index(s)}] - {code.lit(next(y0))};  "
                      f"/* {comment_text(s)} */")
            code.count(add=1)
            continue
        if s in ("tau1_prev", "tau2_prev"):
            i = ("tau1_prev", "tau2_prev").index(s)
            code.line(f"v[{j}] = s->tau_prev[{i}] - {code.lit(u0[i])};  /* {s} */")
            code.count(add=1)
            continue
        if s in ("tau1_ff", "tau2_ff"):
            code.line(f"v[{j}] = ff{s[3]};  /* {s}: the rigid arm's computed torque */")
            continue
        if s not in REFERENCE_ROWS:
            code.line(f"v[{j}] = 0;  /* {comment_text(s)}: zero in the horizontal plane */")
            continue
        row = REFERENCE_ROWS[s]
        terms = " ".join(f"{'+' if w > 0 else '-'} ref[{i}]" for i, w in enumerate(row) if w)
        terms = terms[2:] if terms.startswith("+ ") else terms
        code.line(f"v[{j}] = {terms} - {code.lit(next(r0))};  /* {comment_text(s)} */")
        code.count(add=int(np.count_nonzero(row)))
    if sched is not None:
        _schedule_weights(code, c)
        stacks = sched._stacks
        _blend(code, "tau", "=", stacks["d0"], [("C", stacks["C"], "s->xi"),
                                                ("D", stacks["D"], "v")])
    else:
        for i in range(2):
            code.line(f"tau[{i}] = {code.lit(out0[i])};")
        if k:
            code.product("tau", C, "C", "s->xi", "+=")
        code.product("tau", D, "D", "v", "+=", names=(TORQUES, c.inputs))
    if c.feedforward == "rigid":
        code.line("tau[0] += ff1;")
        code.line("tau[1] += ff2;")
        code.count(add=2)
    windback = _winds_back(c) and k > 0  # any law of a schedule winding back, either sign
    if windback:
        locals_.append("u[2]")
        code.line("u[0] = tau[0];  /* the command, before the limit */")
        code.line("u[1] = tau[1];")
    saturate(code, limit)
    for j, s in enumerate(c.inputs):
        if s in ("tau1", "tau2"):
            i = ("tau1", "tau2").index(s)
            code.line(f"v[{j}] = tau[{i}] - {code.lit(u0[i])};  /* {comment_text(s)} applied */")
            code.count(add=1)
    if k and sched is not None:
        if windback:
            code.line("u[0] -= tau[0];  /* the command's excess over the applied torque */")
            code.line("u[1] -= tau[1];")
            code.count(add=2)
        pairs = [("A", stacks["A"], "s->xi"), ("B", stacks["B"], "v")]
        _blend(code, "xn", "=", stacks["b0"], pairs + ([("W", stacks["W"], "u")]
                                                       if windback else []))
        code.line("memcpy(s->xi, xn, sizeof xn);")
    elif k:
        code.product("xn", A, "A", "s->xi", "=")
        code.product("xn", B, "B", "v", "+=")
        if np.any(b):
            bc = code.const("B0", b)
            code.line(f"for (i = 0; i < {k}; ++i) xn[i] += {bc}[i];  /* the state map's "
                      "constant */")
            code.count(add=k)
        if windback:  # back-calculation: wind back by the command's excess over the applied
            code.line("u[0] -= tau[0];")
            code.line("u[1] -= tau[1];")
            code.count(add=2)
            code.product("xn", W, "W", "u", "+=")
        code.line("memcpy(s->xi, xn, sizeof xn);")
    return measured, f" ({k} states)"


def _schedule_weights(code: Code, c: LTIController) -> None:
    """``sigma``, the bracketing laws ``sj``, ``sk`` and the weight ``sw`` of the second
    (clamped to the end laws), as :meth:`flexctl.design.lti.LawSchedule.weights`."""
    sc = c.schedule
    G = sc.points.size
    pts = code.const("POINTS", sc.points)
    names = c._state_names() if sc.reads == "state" else c.inputs
    vec = "s->xi" if sc.reads == "state" else "v"
    terms = " + ".join(f"{code.lit(coef)} * {vec}[{names.index(n)}]"
                       for n, coef in sc.variable.items())
    code.line(f"/* the scheduling variable {comment_text(sc.name)} ({comment_text(sc.unit)}) "
              f"and the weights of the bracketing laws */")
    code.line(f"{code.name}_real sigma = {terms}, sw = 0;")
    code.line("int sj = 0, sk;")
    code.line(f"if (sigma >= {pts}[{G - 1}]) sj = {G - 1};")
    code.line(f"else if (sigma > {pts}[0]) {{")
    code.line(f"    while ({pts}[sj + 1] <= sigma) ++sj;")
    code.line(f"    sw = (sigma - {pts}[sj]) / ({pts}[sj + 1] - {pts}[sj]);")
    code.line("}")
    code.line(f"sk = sj < {G - 1} ? sj + 1 : sj;")
    code.count(mul=len(sc.variable), add=len(sc.variable) + 2, div=1, cmp=G + 1)


def _blend(code: Code, out: str, op: str, const: np.ndarray, pairs) -> None:
    """``out[i] op (1 - sw) f_sj[i] + sw f_sk[i]``, ``f_j = const_j + sum M_j vec`` over
    ``pairs`` of (name, stack (G, r, c), vec): a gain schedule's term, tables per law."""
    G, r = const.shape
    c0 = code.const(f"{out.upper()}_CONST", const.reshape(G, r))
    tables = [(code.const(f"{name}_S", M.reshape(G * r, -1)), M.shape[2], vec)
              for name, M, vec in pairs if M.shape[2]]
    code.line(f"for (i = 0; i < {r}; ++i) {{")
    code.line(f"    {code.name}_real a0 = {c0}[sj][i], a1 = {c0}[sk][i];")
    for full, cols, vec in tables:
        code.line(f"    for (j = 0; j < {cols}; ++j) {{")
        code.line(f"        a0 += {full}[sj * {r} + i][j] * {vec}[j];")
        code.line(f"        a1 += {full}[sk * {r} + i][j] * {vec}[j];")
        code.line("    }")
        code.count(mul=2 * r * cols, add=2 * r * cols)
    code.line(f"    {out}[i] {op} (1 - sw) * a0 + sw * a1;")
    code.line("}")
    code.count(mul=2 * r, add=2 * r)


def _state_space_init(code: Code, c: LTIController) -> list[str]:
    """``NAME_init`` lines of the law's state: its initial offset (after the memset)."""
    x0 = c.start_state
    return [f"    s->xi[{i}] = {code.lit(v)};" for i, v in enumerate(x0) if v != 0.0]


def _state_space_start(code: Code, c: LTIController) -> list[str]:
    """``NAME_init_measured`` body of a law whose state starts from the first reading."""
    X = np.asarray(c.initial_map, dtype=float)
    if not np.any(X):
        return []
    lines = [f"    {code.name}_init(s);"]
    xm = code.const("XI0_MAP", X)
    for i in range(X.shape[0]):
        terms = " + ".join(f"{xm}[{i}][{j}] * (y[{j}] - {code.lit(y)})"
                           for j, y in enumerate(c.y0) if X[i, j] != 0.0)
        if terms:
            lines.append(f"    s->xi[{i}] += {terms};")
    return lines


def _pending_states(c: LTIController) -> list[str]:
    """The C lvalues of the law's pending torques (states named ``tau1_pending``,
    ``tau2_pending``), which a fault sets to the held torque."""
    names = tuple(c.system.state_labels)
    return [f"s->xi[{names.index(s)}]" for s in ("tau1_pending", "tau2_pending")
            if s in names]


def export_c(
    controller: Controller,
    directory: str | Path,
    *,
    name: str = "flexctl_ctrl",
    real: str = "double",
    arm: FlexibleArm | None = None,
    torque_limit: float | tuple[float, float] | None = None,
    source: str | None = None,
    force: bool = False,
    check_maneuver: Maneuver | None = None,
    check_time: float = 1.0,
    solver_settings: dict | None = None,
) -> ExportedC:
    """Write the C99 code of a sampled controller: ``NAME.h`` and ``NAME.c``.

    An :class:`~flexctl.MPCController` is written as the folder ``directory/NAME/``
    instead: ``NAME.h`` and ``NAME.c`` (the same public interface, its state struct
    with a ``qp`` field: the last step's solver iterations and fallback flag), the
    QP solver OSQP generates for the MPC's program (``NAME_workspace.c``/``.h``,
    ``osqp_configure.h``, ``src/``, ``inc/``, from the ``mpc`` extra) and a
    ``Makefile`` for ``libNAME.a``. The program is OSQP's whatever solver the Python
    controller uses (DAQP generates no code), with the tolerances of
    :data:`flexctl.io.c_mpc.OSQP_SETTINGS`; a step OSQP does not solve uses the
    fallback law as the Python controller does. The folder is built aside, compiled
    and run in closed loop on ``arm`` against the Python controller
    (:func:`flexctl.io.sil.check_in_loop`: ``check_maneuver`` for ``check_time``),
    and renamed into place only then (all or nothing). The worst-case and mean
    solver iterations and the worst and median CPU and wall-clock times of
    ``NAME_step`` measured on this machine in that run, and the largest torque
    difference, go into the header comment and :attr:`ExportedC.solver` (not
    measured, and said so, without a C compiler).

    Parameters
    ----------
    controller : Controller
        A sampled :class:`~flexctl.PD`, :class:`~flexctl.LQRController` (with or
        without integral action, feedforward, target, computation delay),
        :class:`~flexctl.LQGController` (current or predictor form, computation
        delay), :class:`~flexctl.design.reduced.ReducedLQG` or
        :class:`~flexctl.MPCController` (full state or Kalman filter, move blocking,
        rate limit).
    directory : str or Path
        Output folder; created if missing.
    name : str
        Prefix of the files and of every C symbol; a C identifier.
    real : {"double", "float"}
        Real type of the computation.
    arm : FlexibleArm, optional
        The arm; needed by the rigid feedforward and the motor-angle PD, and
        used for the signals' node positions in the header.
    torque_limit : float or (float, float), optional
        Torque limits in N m; ``NAME_step`` clips the torque to them. By default a
        state-space law's own ``torque_limit`` (:class:`~flexctl.LTIController`), else
        none.
    source : str, optional
        Where the controller came from (a gains file's path), for the header.
    force : bool
        Replace existing files; otherwise an existing ``NAME.h``/``NAME.c`` (an
        MPC's folder ``NAME``) is an error.
    check_maneuver : Maneuver, optional
        An MPC's closed-loop check at export; by default a step from (0, 0) to its
        design pose (to (0.768, 0.384) rad if that is (0, 0)).
    check_time : float
        Length of that check in s (default 1).
    solver_settings : dict, optional
        An MPC's OSQP settings over :data:`~flexctl.io.c_mpc.OSQP_SETTINGS`
        (``eps_abs``, ``eps_rel``, ``max_iter``, ``rho``, ...): fewer iterations for
        looser tolerances, or a ``rho`` that suits the program.

    Returns
    -------
    ExportedC

    Raises
    ------
    ParameterError
        A continuous controller, a kind without C export, a name that is not a
        C identifier, an unknown real type or existing files without
        ``force``; for an MPC also no ``arm`` or a ``torque_limit`` other than its
        own. Nothing is written then; the two files are written
        atomically (both or, on a failure, neither), an MPC's folder too.
    MissingExtraError
        An MPC without osqp >= 1.0 (``pip install 'flexctl[mpc]'``).
    CodegenError
        OSQP's code generation failed (:mod:`flexctl.io.c_mpc`).
    CompilerError
        The generated MPC code did not compile (with the compiler's output).
    """
    from .. import __version__

    name = check_name(name)
    if real not in REALS:
        raise ParameterError(f"real must be one of {REALS}; got {real!r}")
    if not isinstance(controller, Controller):
        raise ParameterError(f"controller must be a flexctl Controller; got "
                             f"{type(controller).__name__}")
    controller = _undelay(controller)
    T = controller.sample_time
    kind = getattr(controller, "kind", "?")
    if kind == "mpc":
        from ..design.mpc import MPCController
        from .c_mpc import export_mpc_c

        if isinstance(controller, MPCController):
            if arm is not None:
                controller.initial_state(arm, arm.pose_state())  # refuses another arm's MPC
                if arm.g != 0.0:
                    raise ParameterError("under gravity the MPC adds the holding torque of "
                                         "the reference pose, which the C export does not "
                                         "generate; export for the horizontal arm")
            return export_mpc_c(controller, Path(directory), name=name, real=real, arm=arm,
                                torque_limit=torque_limit, source=source, force=force,
                                check_maneuver=check_maneuver, check_time=check_time,
                                solver_settings=solver_settings)
    if T is None:
        raise ParameterError(f"the {kind} controller is continuous: C code runs at a sample "
                             f"rate, so design it with a sample time (sample_time=..., or "
                             f"--sample-time on the command line)")
    if arm is not None and hasattr(controller, "initial_state"):
        controller.initial_state(arm, arm.pose_state())  # refuses another arm's law
    if arm is not None and arm.g != 0.0:
        raise ParameterError("under gravity (arm.params.gravity > 0) the laws add the holding "
                             "torque of the reference pose, which the C export does not "
                             "generate; export for the horizontal arm")
    lti = law_of(controller, arm)
    if lti is None:
        raise ParameterError(f"no C export for controller kind {kind!r}; exportable: mpc and "
                             f"every law with a state-space form (pd, lqr, lqg, lti, "
                             f"reduced_lqg)")
    if torque_limit is None:  # the law's own limit, as it runs in Python
        torque_limit = lti.torque_limit
    limit = None if torque_limit is None else as_pair("torque_limit", torque_limit)
    if limit is not None and not np.all(limit > 0):  # NaN fails too
        raise ParameterError(f"torque_limit must be > 0; got {[float(v) for v in limit]}")
    if limit is not None:
        for i, v in enumerate(limit):
            literal(v, real, f"torque_limit[{i}]")
    directory = Path(directory)
    paths = _output_paths(directory, name, force)

    code = Code(name, real)
    state = [("tau_prev", 2, "torque returned by the last step, N m")]
    locals_: list[str] = []
    measured, form = _state_space(code, lti, state, locals_, limit, arm)
    code.line("s->tau_prev[0] = tau[0];")
    code.line("s->tau_prev[1] = tau[1];")
    state.append(("fault", 2, "[0]: 1 if the last step faulted, else 0; [1]: faulted steps "
                              "since init"))
    checked = [(f, k) for f, k, _ in state if f not in ("tau_prev", "fault")]
    code.count(cmp=len(measured) + 6 + 2 + sum(k for _, k in checked))
    ops = dict(code.ops)
    ops["flops"] = ops["mul"] + ops["add"] + ops["div"]

    info = describe(controller, arm)
    sensors = getattr(controller, "sensors", None)
    counts = {s: sensors.quantization for s in sensors.encoders} if (
        sensors is not None and sensors.quantization > 0) else {}
    src = source or f"a {type(controller).__name__} object"
    comment = header_comment(name, kind, form, T, measured, info["law"], limit, ops, src,
                              __version__, real, arm, counts,
                              antiwindup=_winds_back(lti))
    header = header_text(name, real, comment, state, measured, limit, counts, T)
    init = ["    memset(s, 0, sizeof *s);",
            f"    s->tau_prev[0] = {code.lit(lti.u0[0])};",
            f"    s->tau_prev[1] = {code.lit(lti.u0[1])};"] + _state_space_init(code, lti)
    init_measured = _state_space_start(code, lti) or [f"    {name}_init(s);"]
    pending = _pending_states(lti)
    src_text = _source_text(code, name, real, src, init, init_measured, locals_, checked,
                            limit is not None, pending)
    if "memcpy" not in src_text and "memset" not in src_text:  # pragma: no cover
        raise AssertionError("generated code lost its string.h use")
    tag = stamp(header, src_text)
    header = header.replace("STAMP_PLACEHOLDER", tag)
    src_text = src_text.replace("STAMP_PLACEHOLDER", tag)

    directory.mkdir(parents=True, exist_ok=True)
    atomic_write_texts({paths[0]: header, paths[1]: src_text})  # both, or neither
    n_state = sum(k for _, k, _ in state)
    return ExportedC(header=paths[0], source=paths[1], name=name, real=real, kind=kind,
                     sample_time=float(T), measured=tuple(measured), state_size=n_state,
                     torque_limit=limit, operations=ops, controller=controller,
                     state_fields=tuple((f, k) for f, k, _ in state), stamp=tag)


def _output_paths(directory: Path, name: str, force: bool) -> tuple[Path, Path]:
    """``NAME.h`` and ``NAME.c`` in ``directory``, refused if they exist (unless ``force``)
    or cannot be written, before any code is generated."""
    paths = (directory / f"{name}.h", directory / f"{name}.c")
    existing = [str(p) for p in paths if p.exists() or p.is_symlink()]
    if existing and not force:
        raise ParameterError(f"{', '.join(existing)} exist(s); force=True replaces them")
    if directory.exists() and not directory.is_dir():
        raise ParameterError(f"{directory} is not a folder")
    if directory.is_dir():
        for p in paths:
            check_writable(p)
    return paths


def _source_text(code: Code, name: str, real: str, src: str, init: list[str],
                 init_measured: list[str], locals_: list[str], checked, limited: bool,
                 pending: list[str]) -> str:
    """``NAME.c``: the constants, the checks, init, the law and the step around it."""
    from .. import __version__

    R, N = f"{name}_real", name.upper()
    uses_y_in_init = any("y[" in s for s in init_measured)
    uses_i_in_init = any("i = 0" in s for s in init_measured)
    loops = any("for (i" in s for s in code.body)
    loops_j = any("for (j" in s for s in code.body)
    decl = ["    int ok = 1;"]
    if loops:
        decl.append("    int i;")
    if loops_j:
        decl.append("    int j;")
    if any("acc " in s for s in code.body):
        decl.append(f"    {R} acc;")
    if locals_:
        decl.append(f"    {R} " + ", ".join(locals_) + ";")
    trig = ""
    if code.ops["trig"]:
        fn = ("cos", "sin") if real == "double" else ("cosf", "sinf")
        trig = (f"#define {name}_COS(v) {fn[0]}(v)\n#define {name}_SIN(v) {fn[1]}(v)\n\n")
    src_text = (
        f"/* {name}.c: generated by flexctl {__version__} from {comment_text(src)}; see "
        f"{name}.h. */\n"
        f"#include <math.h>\n#include <string.h>\n\n#include \"{name}.h\"\n\n"
        f"#if !defined({N}_STAMP) || {N}_STAMP != STAMP_PLACEHOLDER\n"
        f"#error \"{name}.h is not the header of this {name}.c (another export): export both "
        f"again\"\n#endif\n\n" + trig
        + "\n".join(code.consts) + ("\n\n" if code.consts else "")
        + finite_function(name, R)
        + f"void {name}_init({name}_state *s)\n{{\n" + "\n".join(init) + "\n}\n\n"
        + f"void {name}_init_measured({name}_state *s, const {R} *y)\n{{\n"
        + ("    int i;\n" if uses_i_in_init else "")
        + ("" if uses_y_in_init else "    (void)y;\n")
        + "\n".join(init_measured) + "\n}\n\n"
        + "/* The law; 0 if its command before the limit was not finite. */\n"
        + f"static int {name}_law({name}_state *s, const {R} *y, const {R} *ref, {R} *tau)"
        + "\n{\n" + "\n".join(decl) + "\n"
        + ("    (void)ref;\n" if not any("ref[" in b for b in code.body) else "")
        + "\n".join(code.body) + "\n    return ok;\n}\n\n"
        + step_function(name, R, checked, limited, pending)
        + f"int {name}_fault(const {name}_state *s)\n{{\n    return s->fault[0] != 0;\n}}\n")
    return src_text
