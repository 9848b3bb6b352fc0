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
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..design.lqg import LQGController
from ..design.lqr import LQRController, rigid_feedforward_constants
from ..design.lti import REFERENCE_ROWS, LTIController
from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..sim.controllers import PD, Controller, as_pair
from .c_fault import fault_paragraph, finite_function, step_function
from .c_text import C_KEYWORDS, check_literals, check_name, comment_text, literal, stamp
from .files import atomic_write_texts, check_writable
from .schema import REFERENCE_SIGNALS, describe, describe_signal

__all__ = ["export_c", "ExportedC", "REALS", "C_KEYWORDS"]

#: Real types of the generated code.
REALS = ("double", "float")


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


class _Code:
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

    def count(self, **kw: int) -> None:
        for k, v in kw.items():
            self.ops[k] += v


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


def _saturate(code: _Code, limit: np.ndarray | None) -> None:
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


def _pd(code: _Code, c: PD, arm: FlexibleArm | None) -> tuple[tuple[str, ...], list[str]]:
    kp = (code.lit(v, f"kp[{i}]") for i, v in enumerate(c.kp))
    kd = (code.lit(v, f"kd[{i}]") for i, v in enumerate(c.kd))
    (kp1, kp2), (kd1, kd2) = kp, kd
    code.line(f"tau[0] = {kp1} * (ref[0] - y[0]) + {kd1} * (ref[2] - y[2]);")
    code.count(mul=2, add=3)
    if c.joint2 == "beta":
        code.line(f"tau[1] = {kp2} * (ref[1] - y[1]) + {kd2} * (ref[3] - y[3]);")
        code.count(mul=2, add=3)
        return ("phi", "beta", "dphi", "dbeta"), []
    if arm is None:
        raise ParameterError("a PD on the joint-2 motor angle needs the arm (its tip-slope "
                             "stiffness k_slope) to be exported")
    if arm.gamma_feedthrough == 0.0:  # a housing inertia: link 1's tip slope is a state
        code.line(f"tau[1] = {kp2} * (ref[1] - ref[0] - y[1]) + {kd2} * (ref[3] - ref[2] - y[3]);")
        code.count(mul=2, add=5)
        return ("phi", "gamma", "dphi", "dgamma"), []
    k = code.lit(arm.k_slope, "the arm's k_slope")
    code.line(f"g0 = y[1] - s->tau_prev[1] / {k};  /* motor angle at zero torque */")
    code.line(f"tau[1] = ({kp2} * (ref[1] - ref[0] - g0) + {kd2} * (ref[3] - ref[2] - y[3]))"
              f" / (({code.lit(1.0)}) + {kp2} / {k});")
    code.count(mul=2, add=7, div=3)
    return ("phi", "gamma", "dphi", "dgamma"), ["g0"]


def _reference_state(code: _Code, arm_names: tuple[str, ...], target) -> None:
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


def _delayed_output(code: _Code, limit) -> None:
    """With a computation delay: apply the torque computed at the last sample."""
    code.line("tau[0] = s->w[0];  /* computed at the last sample, applied now */")
    code.line("tau[1] = s->w[1];")
    _saturate(code, limit)


def _pending(code: _Code, Kw: np.ndarray, u0: np.ndarray) -> None:
    """``w = u - Kw (tau - u0)``: the torque to apply at the next sample."""
    code.line(f"du[0] = tau[0] - {code.lit(u0[0])};")
    code.line(f"du[1] = tau[1] - {code.lit(u0[1])};")
    code.count(add=2)
    code.matvec("u", Kw, "KW", "du", "-=")
    code.line("s->w[0] = u[0];  /* pending: applied at the next sample */")
    code.line("s->w[1] = u[1];")


def _lqr(code: _Code, c: LQRController, arm: FlexibleArm | None, out: str = "tau"):
    names = c.state_labels
    n = len(names)
    ip, ib = names.index("phi"), names.index("beta")
    _reference_state(code, names, c.target)
    code.line(f"for (i = 0; i < {n}; ++i) e[i] = y[i] - xr[i];")
    code.count(add=n)
    for k in range(2):
        code.line(f"{out}[{k}] = {code.lit(c.u0[k])};")
    code.matvec(out, c.K, "K", "e", "-=")
    if c.Ki is not None:
        code.matvec(out, c.Ki, "KI", "s->z", "-=")
    if c.feedforward == "rigid" and c.target is None:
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
        code.line(f"{out}[0] += ff1;")
        code.line(f"{out}[1] += ff2;")
        code.count(add=9, mul=10, trig=2)
    extra = ["d", "cd", "sd", "ff1", "ff2"] if c.feedforward == "rigid" and c.target is None \
        else []
    return names, n, (ip, ib), extra


def _lqr_integrator(code: _Code, c: LQRController, ip: int, ib: int,
                    excess: str | None = None) -> None:
    th = ("ref[0]", "ref[1]") if c.target is None else (code.lit(c.target[0]),
                                                         code.lit(c.target[1]))
    T = code.lit(c.sample_time, "sample_time")
    code.line(f"s->z[0] += {T} * (y[{ip}] - {th[0]});  /* z = z + T (phi - phi_ref) */")
    code.line(f"s->z[1] += {T} * (y[{ib}] - {th[1]});  /* z = z + T (beta - beta_ref) */")
    code.count(mul=2, add=4)
    if excess is not None:  # back-calculation: z += (T / T_t) Ki^+ (command - applied)
        gain = float(c.sample_time) / c.effective_tracking_time * np.linalg.pinv(c.Ki)
        code.matvec("s->z", gain, "KAW", excess, "+=")


def _lqg_step(code: _Code, c: LQGController, out: str = "tau") -> None:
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
    _reference_state(code, obs.states, None)
    code.const("X0", x0)
    if c.form == "current":
        code.line(f"for (i = 0; i < {n}; ++i) xf[i] = s->xp[i];")
        code.matvec("xf", obs.M, "M", "ev", "+=")
        code.line(f"for (i = 0; i < {n}; ++i) e[i] = xf[i] + {code.name}_X0[i] - xr[i];")
    else:
        code.line(f"for (i = 0; i < {n}; ++i) e[i] = s->xp[i] + {code.name}_X0[i] - xr[i];")
    code.count(add=2 * n)
    for k in range(2):
        code.line(f"{out}[{k}] = {code.lit(u0[k])};")
    code.matvec(out, c.K, "K", "e", "-=")
    return n


def _lqg_update(code: _Code, c: LQGController, n: int) -> None:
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


def _state_space(code: _Code, c: LTIController, state: list, locals_: list[str],
                 limit) -> tuple[tuple[str, ...], str]:
    """Any state-space law: ``v`` from y and ref, ``tau = u0 + C xi + D v``, ``xi = A xi + B v``.

    The one emitter of every law in :class:`~flexctl.LTIController` form; it appends the
    law's state (``xi``) and locals and returns the measured signals and a form note.
    """
    A, B, C, D = c.matrices
    k, nv = c.order, len(c.inputs)
    measured = c.measured
    if k:
        state.append(("xi", k, "state of the law"))
        locals_.append(f"xn[{k}]")
    if nv:
        locals_.append(f"v[{nv}]")
    y0, r0 = iter(c.y0), iter(c.r0)
    for j, s in enumerate(c.inputs):
        if s in ("tau1", "tau2"):
            code.line(f"v[{j}] = 0;  /* {comment_text(s)} applied: set after the limit */")
            continue
        if s in measured:
            code.line(f"v[{j}] = y[{measured.index(s)}] - {code.lit(next(y0))};  "
                      f"/* {comment_text(s)} */")
            code.count(add=1)
            continue
        row = REFERENCE_ROWS[s]
        terms = " ".join(f"{'+' if w > 0 else '-'} ref[{i}]" for i, w in enumerate(row) if w)
        terms = terms[2:] if terms.startswith("+ ") else terms
        code.line(f"v[{j}] = {terms} - {code.lit(next(r0))};  /* {comment_text(s)} */")
        code.count(add=int(np.count_nonzero(row)))
    for i in range(2):
        code.line(f"tau[{i}] = {code.lit(c.u0[i])};")
    if k:
        code.matvec("tau", C, "C", "s->xi", "+=")
    code.matvec("tau", D, "D", "v", "+=")
    _saturate(code, limit)
    for j, s in enumerate(c.inputs):
        if s in ("tau1", "tau2"):
            i = ("tau1", "tau2").index(s)
            code.line(f"v[{j}] = tau[{i}] - {code.lit(c.u0[i])};  /* {comment_text(s)} applied */")
            code.count(add=1)
    if k:
        code.matvec("xn", A, "A", "s->xi", "=")
        code.matvec("xn", B, "B", "v", "+=")
        code.line("memcpy(s->xi, xn, sizeof xn);")
    return measured, f" ({k} states)"


def _state_space_start(code: _Code, c: LTIController) -> list[str]:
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
            lines.append(f"    s->xi[{i}] = {terms};")
    return lines


def _header_comment(name, kind, form, T, measured, law, limit, ops, source, version, real,
                    arm, counts, antiwindup=False) -> str:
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
    return "/*\n" + "\n".join((" * " + comment_text(s)).rstrip() for s in lines) + "\n */\n"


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
) -> ExportedC:
    """Write the C99 code of a sampled controller: ``NAME.h`` and ``NAME.c``.

    Parameters
    ----------
    controller : Controller
        A sampled :class:`~flexctl.PD`, :class:`~flexctl.LQRController` (with or
        without integral action, feedforward, target, computation delay),
        :class:`~flexctl.LQGController` (current or predictor form, computation
        delay) or :class:`~flexctl.design.reduced.ReducedLQG`.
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
        Torque limits in N m; ``NAME_step`` clips the torque to them.
    source : str, optional
        Where the controller came from (a gains file's path), for the header.
    force : bool
        Replace existing files; otherwise an existing ``NAME.h``/``NAME.c`` is
        an error.

    Returns
    -------
    ExportedC

    Raises
    ------
    ParameterError
        A continuous controller, a kind without C export, a name that is not a
        C identifier, an unknown real type or existing files without
        ``force``. Nothing is written then; the two files are written
        atomically (both or, on a failure, neither).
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
    if T is None:
        raise ParameterError(f"the {kind} controller is continuous: C code runs at a sample "
                             f"rate, so design it with a sample time (sample_time=..., or "
                             f"--sample-time on the command line)")
    lti = None
    if not isinstance(controller, (PD, LQRController, LQGController)):
        if not callable(getattr(controller, "lti", None)):
            raise ParameterError(f"no C export for controller kind {kind!r}; exportable: pd, "
                                 f"lqr, lqg, and every law with a state-space form (lti, "
                                 f"reduced_lqg)")
        lti = controller.lti()
    limit = None if torque_limit is None else as_pair("torque_limit", torque_limit)
    if limit is not None and not np.all(limit > 0):  # NaN fails too
        raise ParameterError(f"torque_limit must be > 0; got {[float(v) for v in limit]}")
    if limit is not None:
        for i, v in enumerate(limit):
            literal(v, real, f"torque_limit[{i}]")
    if arm is not None and hasattr(controller, "initial_state"):
        controller.initial_state(arm, arm.pose_state())  # refuses a controller of another arm
    if arm is not None and arm.g != 0.0:
        raise ParameterError("under gravity (arm.params.gravity > 0) the laws add the holding "
                             "torque of the reference pose, which the C export does not "
                             "generate; export for the horizontal arm")
    directory = Path(directory)
    paths = (directory / f"{name}.h", directory / f"{name}.c")
    existing = [str(p) for p in paths if p.exists() or p.is_symlink()]
    if existing and not force:
        raise ParameterError(f"{', '.join(existing)} exist(s); force=True replaces them")
    if directory.exists() and not directory.is_dir():
        raise ParameterError(f"{directory} is not a folder")
    if directory.is_dir():
        for p in paths:
            check_writable(p)

    code = _Code(name, real)
    form = ""
    locals_: list[str] = []
    state = [("tau_prev", 2, "torque returned by the last step, N m")]
    u0 = np.zeros(2)
    if isinstance(controller, PD):
        measured, extra = _pd(code, controller, arm)
        locals_ += extra
        _saturate(code, limit)
    elif isinstance(controller, LQRController):
        delayed = controller.Kw is not None
        if delayed:
            _delayed_output(code, limit)
        names, n, (ip, ib), extra = _lqr(code, controller, arm, "u" if delayed else "tau")
        measured = names
        locals_ += extra
        locals_ += [f"xr[{n}]", f"e[{n}]"]
        # anti-windup winds back from the clip of the torque applied now, so it needs the
        # command before the clip (and a limit exported with the law)
        windback = controller.Ki is not None and controller.antiwindup and limit is not None
        if delayed:
            locals_ += ["u[2]", "du[2]"]
            if windback:  # the clip of w, the torque computed at the last sample
                locals_.append("dw[2]")
                code.line("dw[0] = s->w[0] - tau[0];  /* command minus applied torque */")
                code.line("dw[1] = s->w[1] - tau[1];")
                code.count(add=2)
            _pending(code, controller.Kw, controller.u0)
        else:
            if windback:
                locals_ += ["u[2]", "dw[2]"]
                code.line("u[0] = tau[0];  /* the command, before the limit */")
                code.line("u[1] = tau[1];")
            _saturate(code, limit)
            if windback:
                code.line("dw[0] = u[0] - tau[0];  /* command minus applied torque */")
                code.line("dw[1] = u[1] - tau[1];")
                code.count(add=2)
        if controller.Ki is not None:
            state.append(("z", 2, "integral of (phi, beta) - reference, rad s"))
            _lqr_integrator(code, controller, ip, ib, "dw" if windback else None)
        if delayed:
            state.append(("w", 2, "pending torque: computed at the last sample, N m"))
        u0 = controller.u0
    elif lti is not None:
        measured, form = _state_space(code, lti, state, locals_, limit)
        u0 = lti.u0
    else:
        obs = controller.observer
        n, p = len(obs.states), len(obs.outputs)
        form = f" ({controller.form} form)"
        state.append(("xp", n, "xhat[k|k-1] - x0, deviation of the predicted estimate"))
        locals_ += ["du[2]", f"ev[{p}]", f"xr[{n}]", f"e[{n}]", f"xn[{n}]"]
        if controller.form == "current":
            locals_.append(f"xf[{n}]")
        delayed = controller.Kw is not None
        if delayed:
            state.append(("w", 2, "pending torque: computed at the last sample, N m"))
            locals_.append("u[2]")
            _delayed_output(code, limit)
        _lqg_step(code, controller, "u" if delayed else "tau")
        if delayed:
            _pending(code, controller.Kw, obs.u0)
        else:
            _saturate(code, limit)
        _lqg_update(code, controller, n)
        measured = obs.outputs
        u0 = obs.u0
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
    comment = _header_comment(name, kind, form, T, measured, info["law"], limit, ops, src,
                              __version__, real, arm, counts,
                              antiwindup=bool(getattr(controller, "antiwindup", False)))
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
              f"/* Start at the design pose, at rest. */\n"
              f"void {name}_init({name}_state *s);\n"
              f"/* Start from the first reading y of the sensors, at rest. */\n"
              f"void {name}_init_measured({name}_state *s, const {R} *y);\n"
              f"/* One sample: y[{N}_N_Y], ref[6] in, tau[2] out (N m); see Faults above. */\n"
              f"void {name}_step({name}_state *s, const {R} *y, const {R} *ref, {R} *tau);\n"
              f"/* 1 if the last {name}_step faulted (held the last good torque), else 0. */\n"
              f"int {name}_fault(const {name}_state *s);\n\n"
              f"#endif /* {guard} */\n")

    init = ["    memset(s, 0, sizeof *s);",
            f"    s->tau_prev[0] = {code.lit(u0[0])};",
            f"    s->tau_prev[1] = {code.lit(u0[1])};"]
    if any(f[0] == "w" for f in state):
        init += [f"    s->w[0] = {code.lit(u0[0])};", f"    s->w[1] = {code.lit(u0[1])};"]
    init_measured = [f"    {name}_init(s);"]
    if lti is not None:
        init_measured = _state_space_start(code, lti) or init_measured
    if isinstance(controller, LQGController):
        obs = controller.observer
        x0 = obs.x0
        start = x0 if controller.x_hat0 is None else controller.x_hat0
        dev = code.const("XHAT0", np.asarray(start) - x0)
        init.append(f"    memcpy(s->xp, {dev}, sizeof s->xp);  /* xhat0 - x0 */")
        if controller.x_hat0 is None:
            # the encoders give phi and beta = phi + gamma; deflections and rates are zero
            states, outs = obs.states, obs.outputs
            ip, ib = states.index("phi"), states.index("beta")
            init_measured = [f"    {name}_init(s);",
                             f"    for (i = 0; i < {len(states)}; ++i) s->xp[i] = "
                             f"-{name}_X0[i];"]
            phi = f"y[{outs.index('phi')}]" if "phi" in outs else code.lit(x0[ip])
            init_measured.append(f"    s->xp[{ip}] = {phi} - {name}_X0[{ip}];")
            beta = f"({phi} + y[{outs.index('gamma')}])" if "gamma" in outs \
                else code.lit(x0[ib])
            init_measured.append(f"    s->xp[{ib}] = {beta} - {name}_X0[{ib}];")
    uses_y_in_init = any("y[" in s for s in init_measured)
    uses_i_in_init = any("i = 0" in s for s in init_measured)
    loops = any("for (i" in s for s in code.body)
    loops_j = any("for (j" in s for s in code.body)
    decl = ["    int ok = 1;"]
    if loops:
        decl.append("    int i;")
    if loops_j:
        decl += ["    int j;", f"    {R} acc;"]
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
        + step_function(name, R, checked, limit is not None, any(f[0] == "w" for f in state))
        + f"int {name}_fault(const {name}_state *s)\n{{\n    return s->fault[0] != 0;\n}}\n")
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
