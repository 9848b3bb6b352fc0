"""The pieces every C export is made of: the result record, the text of a step with its
constants and operation count, and the emitters the laws share (the saturation, the
reference state, the Kalman filter's correction and time update, the header comment).

:func:`flexctl.export_c` (:mod:`flexctl.io.c_export`) and the MPC's export
(:mod:`flexctl.io.c_mpc`) both build on them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..design.lqg import LQGController
from ..sim.controllers import Controller
from .c_fault import fault_paragraph
from .c_text import check_literals, comment_text, literal
from .schema import REFERENCE_SIGNALS, describe_signal

__all__ = ["Code", "saturate", "reference_state", "lqg_estimate", "lqg_start",
           "lqg_update", "header_comment", "header_text"]


@dataclass(frozen=True)
class ExportedC:
    """What :func:`export_c` wrote.

    Attributes
    ----------
    header, source : pathlib.Path
        ``NAME.h`` and ``NAME.c``.
    name : str
        Prefix of every C symbol.
    real : {"double", "float"}
    kind : str
        Controller kind (``pd``, ``lqr``, ``lqg``).
    sample_time : float
        In s.
    measured : tuple of str
        Names of ``y``'s entries, in order.
    state_size : int
        Number of reals in ``NAME_state``; ``tau_prev`` (2) comes first, ``fault``
        (2) last.
    state_fields : tuple of (str, int)
        The fields of ``NAME_state`` in order, with their sizes.
    stamp : str
        The hexadecimal stamp both files carry (``NAME_STAMP``); the source refuses
        to compile with a header of another export.
    torque_limit : ndarray or None
        Torque limits in N m applied inside ``NAME_step``.
    operations : dict of str to int
        Per-sample operation count of ``NAME_step``: ``mul``, ``add``, ``div``,
        ``cmp``, ``trig`` and ``flops`` (mul + add + div).
    controller : Controller
        The exported controller.
    folder : pathlib.Path or None
        The export's own folder (an MPC's: its code, the solver's sources, a
        Makefile); None for a ``.h``/``.c`` pair.
    sources : tuple of pathlib.Path
        Further C sources to compile and link with ``source`` (the solver's).
    include_dirs : tuple of pathlib.Path
        Folders the sources need on the include path.
    solver : dict or None
        An MPC's QP solver: its settings and, measured at export on this machine,
        the worst-case iterations and times per step (see :func:`export_c`).
    """

    header: Path
    source: Path
    name: str
    real: str
    kind: str
    sample_time: float
    measured: tuple[str, ...]
    state_size: int
    torque_limit: np.ndarray | None
    operations: dict[str, int]
    controller: Controller = field(repr=False)
    state_fields: tuple[tuple[str, int], ...] = ()
    stamp: str = ""
    folder: Path | None = None
    sources: tuple[Path, ...] = ()
    include_dirs: tuple[Path, ...] = ()
    solver: dict | None = field(default=None, repr=False)


class Code:
    """C text of one step function with its constants and an operation count."""

    def __init__(self, name: str, real: str) -> None:
        self.name, self.real = name, real
        self.consts: list[str] = []
        self.body: list[str] = []
        self.ops = dict(mul=0, add=0, div=0, cmp=0, trig=0)

    def lit(self, v: float, what: str = "a constant of the law") -> str:
        return literal(v, self.real, what)

    def _entry(self, v: float) -> str:
        """A matrix entry checked by :func:`check_literals` (a negligible one may be 0)."""
        if self.real == "float":
            with np.errstate(under="ignore"):
                return repr(float(np.float32(v))) + "f"
        return repr(float(v))

    def const(self, cname: str, M: np.ndarray) -> str:
        M = np.asarray(M, dtype=float)
        full = f"{self.name}_{cname}"
        check_literals(M, self.real, full)
        if M.ndim == 1:
            vals = ", ".join(self._entry(v) for v in M)
            self.consts.append(f"static const {self.name}_real {full}[{M.size}] = {{{vals}}};")
        else:
            rows = ",\n    ".join("{" + ", ".join(self._entry(v) for v in r) + "}" for r in M)
            self.consts.append(f"static const {self.name}_real {full}[{M.shape[0]}]"
                               f"[{M.shape[1]}] = {{\n    {rows}}};")
        return full

    def line(self, text: str) -> None:
        self.body.append("    " + text)

    def matvec(self, out: str, M: np.ndarray, cname: str, vec: str, op: str = "=") -> None:
        """``out[i] op sum_j M[i][j] vec[j]``; ``op`` is ``=``, ``+=`` or ``-=``."""
        M = np.asarray(M, dtype=float)
        r, c = M.shape
        if c == 0:
            if op == "=":
                self.line(f"for (i = 0; i < {r}; ++i) {out}[i] = 0;")
            return
        full = self.const(cname, M)
        self.line(f"for (i = 0; i < {r}; ++i) {{")
        self.line(f"    acc = {full}[i][0] * {vec}[0];")
        self.line(f"    for (j = 1; j < {c}; ++j) acc += {full}[i][j] * {vec}[j];")
        self.line(f"    {out}[i] {op} acc;")
        self.line("}")
        self.ops["mul"] += r * c
        self.ops["add"] += r * (c - 1) + (0 if op == "=" else r)

    def terms(self, out: str, M: np.ndarray, vec: str, op: str = "+=", cname: str = "M",
              names: tuple | None = None) -> None:
        """``out[i] op sum_j M[i][j] vec[j]`` written out over the nonzero entries only
        (a sparse gain: a PD's, a selection), each a literal; ``names`` (rows, cols) name an
        entry in an error (a value beyond the real type)."""
        M = np.asarray(M, dtype=float)
        for i, row in enumerate(M):
            nz = [j for j in range(row.size) if row[j] != 0.0]
            if not nz:
                if op == "=":
                    self.line(f"{out}[{i}] = 0;")
                continue

            def what(j, i=i):
                where = f"{cname}[{i}][{j}]"
                return where if names is None else (f"the gain {where} of {names[1][j]} in "
                                                    f"{names[0][i]}")

            expr = " + ".join(f"{self.lit(row[j], what(j))} * {vec}[{j}]" for j in nz)
            self.line(f"{out}[{i}] {op} {expr};")
            self.ops["mul"] += len(nz)
            self.ops["add"] += len(nz) - 1 + (0 if op == "=" else 1)

    def product(self, out: str, M: np.ndarray, cname: str, vec: str, op: str = "=",
                names: tuple | None = None) -> None:
        """:meth:`matvec` for a dense ``M``, :meth:`terms` for one at most half full."""
        M = np.asarray(M, dtype=float)
        if M.size and np.count_nonzero(M) <= M.size // 2:
            self.terms(out, M, vec, op, cname, names)
        else:
            self.matvec(out, M, cname, vec, op)

    def count(self, **kw: int) -> None:
        for k, v in kw.items():
            self.ops[k] += v


def saturate(code: Code, limit: np.ndarray | None) -> None:
    code.line(f"ok = ok && {code.name}_finite(tau, 2);  /* the command, before the limit */")
    code.count(cmp=2)
    if limit is None:
        return
    lim = code.const("TAU_LIMIT", limit)
    code.line("for (i = 0; i < 2; ++i) {  /* saturation: clip to [-limit, limit] */")
    code.line(f"    if (tau[i] > {lim}[i]) tau[i] = {lim}[i];")
    code.line(f"    else if (tau[i] < -{lim}[i]) tau[i] = -{lim}[i];")
    code.line("}")
    code.count(cmp=4)


def reference_state(code: Code, arm_names: tuple[str, ...], target) -> None:
    """``xr`` (the reference state): zero but for phi, beta, dphi, dbeta."""
    n = len(arm_names)
    idx = [arm_names.index(s) for s in ("phi", "beta", "dphi", "dbeta")]
    code.line(f"for (i = 0; i < {n}; ++i) xr[i] = 0;")
    if target is None:
        for k, i in enumerate(idx):
            code.line(f"xr[{i}] = ref[{k}];  /* {comment_text(arm_names[i])}_ref */")
    else:
        code.line(f"xr[{idx[0]}] = {code.lit(target[0], 'target phi')};  /* target phi */")
        code.line(f"xr[{idx[1]}] = {code.lit(target[1], 'target beta')};  /* target beta */")


def lqg_estimate(code: Code, c: LQGController) -> int:
    """The estimate's deviation from the reference, ``e = xhat - x_ref``; returns n_x."""
    obs = c.observer
    n, p = len(obs.states), len(obs.outputs)
    x0, u0, y0 = obs.x0, obs.u0, obs.y0
    code.line("/* innovation with the torque applied when y was read */")
    code.line(f"du[0] = s->tau_prev[0] - {code.lit(u0[0])};")
    code.line(f"du[1] = s->tau_prev[1] - {code.lit(u0[1])};")
    code.const("Y0", y0)
    code.line(f"for (i = 0; i < {p}; ++i) ev[i] = y[i] - {code.name}_Y0[i];")
    code.count(add=2 + p)
    code.matvec("ev", obs.C, "C", "s->xp", "-=")
    code.matvec("ev", obs.D, "D", "du", "-=")
    reference_state(code, obs.states, None)
    code.const("X0", x0)
    if c.form == "current":
        code.line(f"for (i = 0; i < {n}; ++i) xf[i] = s->xp[i];")
        code.matvec("xf", obs.M, "M", "ev", "+=")
        code.line(f"for (i = 0; i < {n}; ++i) e[i] = xf[i] + {code.name}_X0[i] - xr[i];")
    else:
        code.line(f"for (i = 0; i < {n}; ++i) e[i] = s->xp[i] + {code.name}_X0[i] - xr[i];")
    code.count(add=2 * n)
    return n


def lqg_start(code: Code, c: LQGController, init: list[str]) -> list[str]:
    """Append the estimate's start to ``init``; the ``NAME_init_measured`` body (or [])."""
    name, obs = code.name, c.observer
    x0 = obs.x0
    start = x0 if c.x_hat0 is None else c.x_hat0
    dev = code.const("XHAT0", np.asarray(start) - x0)
    init.append(f"    memcpy(s->xp, {dev}, sizeof s->xp);  /* xhat0 - x0 */")
    if c.x_hat0 is not None:
        return []
    # the encoders give phi and beta = phi + gamma; deflections and rates are zero
    states, outs = obs.states, obs.outputs
    ip, ib = states.index("phi"), states.index("beta")
    lines = [f"    {name}_init(s);",
             f"    for (i = 0; i < {len(states)}; ++i) s->xp[i] = -{name}_X0[i];"]
    phi = f"y[{outs.index('phi')}]" if "phi" in outs else code.lit(x0[ip])
    lines.append(f"    s->xp[{ip}] = {phi} - {name}_X0[{ip}];")
    beta = f"({phi} + y[{outs.index('gamma')}])" if "gamma" in outs else code.lit(x0[ib])
    lines.append(f"    s->xp[{ib}] = {beta} - {name}_X0[{ib}];")
    return lines


def lqg_update(code: Code, c: LQGController, n: int) -> None:
    obs = c.observer
    code.line(f"du[0] = tau[0] - {code.lit(obs.u0[0])};")
    code.line(f"du[1] = tau[1] - {code.lit(obs.u0[1])};")
    code.count(add=2)
    src = "xf" if c.form == "current" else "s->xp"
    code.line("/* time update in deviations from x0: xp = A (x - x0) + B (tau - u0) */")
    code.matvec("xn", obs.A, "A", src, "=")
    code.matvec("xn", obs.B, "B", "du", "+=")
    if c.form == "predictor":
        code.matvec("xn", obs.L, "L", "ev", "+=")
    code.line("memcpy(s->xp, xn, sizeof xn);")


def header_comment(name, kind, form, T, measured, law, limit, ops, source, version, real,
                    arm, counts, antiwindup=False, extra=()) -> str:
    lines = [f"{name}: {kind} controller{form}, generated by flexctl {version}",
             f"from {source}.", "",
             f"Sample time T = {T!r} s ({1.0 / T:.6g} Hz); real type {real}.",
             "Call NAME_step once per sample, at t_k = k T, right after reading the sensors; "
             "apply tau at once and hold it until the next sample.".replace("NAME", name), "",
             f"y[{len(measured)}] (measured signals, SI units):"]
    for k, s in enumerate(measured):
        d = describe_signal(s, arm)
        lines.append(f"  y[{k}] {s} [{d['unit']}]: {d['meaning']}")
        if counts and s in counts:
            lines.append(f"        encoder: {s} = counts * {counts[s]!r} rad/count")
    lines.append("ref[6] (reference sample at t_k):")
    for k, s in enumerate(REFERENCE_SIGNALS):
        d = describe_signal(s)
        lines.append(f"  ref[{k}] {s} [{d['unit']}]: {d['meaning']}")
    lines += ["tau[2] (output, N m): tau1 (motor 1, ground to hub), tau2 (motor 2, link 1's "
              "tip to link 2's root)", "",
              "Law, in the order NAME_step executes it:".replace("NAME", name)]
    lines += [f"  {k + 1}. {s}" for k, s in enumerate(law["steps"])]
    if law.get("initial_state"):
        lines.append(f"Initial state: {law['initial_state']} (NAME_init_measured; NAME_init "
                     f"starts from the design pose)".replace("NAME", name))
    lines.append("")
    if limit is None:
        lines.append("Torque limits: none (saturate in the drive if it has limits); tau is "
                     "always finite.")
    else:
        lines.append(f"Torque limits: |tau1| <= {float(limit[0])!r} N m, |tau2| <= "
                     f"{float(limit[1])!r} N m; "
                     "tau is clipped before it is returned, and the clipped torque is the one "
                     "the integrator and the estimator use. tau is always finite and within "
                     "the limits, whatever y and ref hold.")
    lines += [fault_paragraph(name),
              f"Stamp: {name.upper()}_STAMP = STAMP_PLACEHOLDER in {name}.h and {name}.c; the "
              "source does not compile with a header of another export."]
    if law.get("state") and "z" in law["state"]:
        aw = antiwindup
        if aw and limit is not None:
            lines.append("Anti-windup: back-calculation, z += (T / T_t) Ki^+ (u - tau) with u "
                         "the command before the limit, as the Python controller does.")
        elif aw:
            lines.append("Anti-windup: none in this code, which has no torque limit to wind "
                         "back from (export with torque_limit to include it).")
        else:
            lines.append("Anti-windup: off (the integrator integrates the angle error also "
                         "while saturated, as the Python controller does).")
    lines.append(f"Operations per sample: {ops['flops']} floating-point ({ops['mul']} mul, "
                 f"{ops['add']} add, {ops['div']} div), {ops['cmp']} comparisons, "
                 f"{ops['trig']} sin/cos.")
    lines += list(extra)
    return "/*\n" + "\n".join((" * " + comment_text(s)).rstrip() for s in lines) + "\n */\n"


def header_text(name: str, real: str, comment: str, state, measured, limit, counts, T: float,
                init_note: str = "") -> str:
    """``NAME.h``: the comment, the macros (a limit's with it, an encoder's counts), the
    state struct of ``state`` ``(field, size, meaning)`` and the four functions every
    exported law has; ``init_note`` adds to the comment of ``NAME_init``."""
    R, N = f"{name}_real", name.upper()
    fields = "\n".join(f"    {R} {s}[{k}];  /* {what} */" for s, k, what in state)
    guard = f"{N}_H"
    macros = [f"#define {N}_STAMP STAMP_PLACEHOLDER",
              f"#define {N}_SAMPLE_TIME {float(T)!r}",
              f"#define {N}_N_Y {len(measured)}",
              f"#define {N}_N_REF 6"]
    if limit is not None:
        macros += [f"#define {N}_TAU1_LIMIT {float(limit[0])!r}",
                   f"#define {N}_TAU2_LIMIT {float(limit[1])!r}"]
    for s, q in counts.items():
        if s.isidentifier() and s.isascii():
            macros.append(f"#define {N}_{s.upper()}_RAD_PER_COUNT {literal(q, 'double')}")
    header = (comment + f"#ifndef {guard}\n#define {guard}\n\n"
              f"typedef {real} {R};\n\n" + "\n".join(macros) + "\n\n"
              f"typedef struct {{\n{fields}\n}} {name}_state;\n\n"
              f"/* Start at the design pose, at rest{init_note}. */\n"
              f"void {name}_init({name}_state *s);\n"
              f"/* Start from the first reading y of the sensors, at rest. */\n"
              f"void {name}_init_measured({name}_state *s, const {R} *y);\n"
              f"/* One sample: y[{N}_N_Y], ref[6] in, tau[2] out (N m); see Faults above. */\n"
              f"void {name}_step({name}_state *s, const {R} *y, const {R} *ref, {R} *tau);\n"
              f"/* 1 if the last {name}_step faulted (held the last good torque), else 0. */\n"
              f"int {name}_fault(const {name}_state *s);\n\n"
              f"#endif /* {guard} */\n")
    return header
