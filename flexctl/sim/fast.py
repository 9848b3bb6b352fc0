r"""Compiled dynamics and closed-loop simulation of the arm (numba).

The kernels of :mod:`flexctl.sim.loop` mirror :class:`~flexctl.model.arm.FlexibleArm`
term by term (the velocity terms ``h``, the arrow-structure O(n + m) mass solve and the
accelerations of

.. math:: M(q)\,\ddot q + h(q, \dot q) + D \dot q + K q = B_\tau \tau )

and evaluate the law; this module integrates them (its compiled wrappers of the model
are re-exported here).
:func:`simulate_fast` integrates the whole closed loop in compiled code for
every controller with a linear form (:meth:`flexctl.Controller.compiled_law`,
:class:`flexctl.sim.linear.CompiledLaw`): PD, LQR with feedforward, integral
action and anti-windup, computation delays, scheduled gains, LQG with its observer
and encoders (noise and quantisation), sampled open-loop torques, continuous or
sampled with a zero-order hold, with torque limits, gravity and the (shaped)
maneuver evaluated inside the kernel. A law runs only after it has been checked against the
controller's own methods (:func:`checked_law`); other controllers run on the
scipy path.
The integrator is the Dormand-Prince 5(4) pair with the step-size control and
quartic dense output of :class:`scipy.integrate.RK45`, so its results agree
with :func:`flexctl.simulate` (``method="RK45"``) to the solver tolerance, or,
for stiff models, Radau IIA (:mod:`flexctl.sim.implicit`, as
:class:`scipy.integrate.Radau`); ``method="auto"`` chooses
(:mod:`flexctl.sim.methods`).
With ``modes`` set, each link's deflections are reduced to a few of its
clamped modes (:mod:`flexctl.reduction`), which changes the physics by
removing the high modes.

The plain NumPy model stays the reference implementation; the tests compare
every kernel against it.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import scipy.integrate
from numba import njit, types
from numba.extending import overload

from .. import kernels as _kernels
from ..errors import ParameterError, SimulationError
from ..model.arm import FlexibleArm
from ..model.reduction import ReducedArm
from . import implicit
from .controllers import Controller
from .linear import (
    CompiledLaw,
    check_law,
    gravity_constants,
)
from .loop import (
    FAIL_BUDGET,
    FAIL_NONFINITE,
    FAIL_STEP,
    FAIL_STOPPED,
    LawArrays,
    LawConstants,
    accelerations,
    continuous_law,
    ff_constants,
    law_state,
    law_torque,
    measure,
    pack_arm,
    rhs,
    rhs_scratch,
    rigid_feedforward,
    rms,
    sag_constants,
    solve_mass,
    velocity_terms,
)
from .maneuver import PROFILES, Maneuver, segments
from .methods import COMPILED_METHODS, resolve_method, rings
from .results import MAX_NFEV, MIN_STEP, RunArguments, SimulationResult, check_run
from .workers import watch_kernel

__all__ = [
    "pack_arm",
    "velocity_terms",
    "solve_mass",
    "accelerations",
    "supports",
    "checked_law",
    "rigid_feedforward",
    "simulate_fast",
    "run_compiled",
    "law_arrays",
]




def failure_message(solver: str, status: int, t: float, max_nfev: int) -> str:
    """One line saying why a run stopped at ``t`` (s); shared by both simulation paths."""
    why = {
        FAIL_STEP: f"the step size fell below {MIN_STEP:g} s (or the spacing of floating-point "
                    "numbers): the state diverges or the dynamics are far too stiff",
        FAIL_NONFINITE: "the state derivative is not finite (the state diverged or "
                         "overflowed)",
        FAIL_STOPPED: "interrupted",
        FAIL_BUDGET: f"gave up after max_nfev = {max_nfev} right-hand-side evaluations "
                      "(the dynamics are too stiff or diverge; raise max_nfev to go on)",
    }[status]
    return f"{solver} failed at t = {t:.6g} s: {why}"


def _interruptible(kernel, *args):
    """Run a nogil kernel in a thread so that Ctrl-C reaches the main thread.

    The kernel polls ``args[-1][0]`` (the guard) at every step; on KeyboardInterrupt
    it is set, the kernel returns within one step, and the interrupt is re-raised. A
    per-case time limit of a batch (:mod:`flexctl.sim.workers`) sets it the same way.
    """
    watch_kernel(args[-1])
    if threading.current_thread() is not threading.main_thread():
        return kernel(*args)  # signals reach only the main thread: no need to poll
    out: list = []
    errors: list = []

    def target():
        try:
            out.append(kernel(*args))
        except BaseException as exc:  # pragma: no cover - kernels raise nothing by design
            errors.append(exc)

    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(0.05)
    except KeyboardInterrupt:
        args[-1][0] = 1.0
        worker.join()
        raise
    if errors:
        raise errors[0]
    return out[0]


# ------------------------------------------------------ closed-loop integrator
# Dormand-Prince 5(4) tableau, error weights and dense-output matrix of scipy's RK45.
_RK = scipy.integrate.RK45
_A = np.ascontiguousarray(_RK.A, dtype=np.float64)
_B = np.ascontiguousarray(_RK.B, dtype=np.float64)
_C = np.ascontiguousarray(_RK.C, dtype=np.float64)
_E = np.ascontiguousarray(_RK.E, dtype=np.float64)
_PD = np.ascontiguousarray(_RK.P, dtype=np.float64)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0


@njit(cache=True)
def _interval(P, dims, y, t0, t1, tev, Yev, rtol, atol, max_step,
              nx, LW, LS, man, lim, hold, tau, guard):
    """Integrate from t0 to t1 as solve_ivp(RK45) does; y becomes y(t1) (dense output).

    Writes y(tev[k]) into Yev[k]. Returns (nfev, status, t): status 0 on
    success, or one of the ``_FAIL_*`` codes. ``guard[0]`` is set by the caller to
    stop the run (Ctrl-C); ``guard[1]`` is the budget of right-hand-side calls left;
    ``guard[2]`` the smallest step in s.
    """
    A, B, C, E, PD = _A, _B, _C, _E, _PD  # the tableau: constants of the compiled code
    ny = y.size
    S, W = rhs_scratch(nx, ny, LW)
    K = np.empty((7, ny))
    ynew, ytmp, scale, Q = np.empty(ny), np.empty(ny), np.empty(ny), np.empty((ny, 4))
    f = np.empty(ny)
    rhs(P, dims, t0, y, nx, LW, LS, man, lim, hold, tau, S, W, f)
    nfev = 1
    for i in range(ny):  # a non-finite start would make every step size NaN
        if not math.isfinite(f[i]):
            return nfev, FAIL_NONFINITE, t0
    span = abs(t1 - t0)
    # initial step (scipy.integrate._ivp.common.select_initial_step, order 4)
    for i in range(ny):
        scale[i] = atol + abs(y[i]) * rtol
    d0, d1 = rms(y, scale), rms(f, scale)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, span)
    if not h0 > 0.0:  # d1 so large that the first step underflows: nothing to integrate
        return nfev, FAIL_NONFINITE if not math.isfinite(d1) else FAIL_STEP, t0
    for i in range(ny):
        ytmp[i] = y[i] + h0 * f[i]
    rhs(P, dims, t0 + h0, ytmp, nx, LW, LS, man, lim, hold, tau, S, W, K[1])
    nfev += 1
    for i in range(ny):
        ynew[i] = K[1, i] - f[i]
    d2 = rms(ynew, scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** 0.2
    h_abs = min(100 * h0, h1, span, max_step)
    if not (math.isfinite(h_abs) and h_abs > 0.0):
        return nfev, FAIL_NONFINITE, t0

    t, k_out, n_out = t0, 0, tev.size
    while t != t1:
        if guard[0] != 0.0:
            return nfev, FAIL_STOPPED, t
        if nfev > guard[1]:
            return nfev, FAIL_BUDGET, t
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        h_abs = min(max(h_abs, min_step), max_step)
        rejected = False
        while True:  # one attempt per pass; scipy's _step_impl
            # a first attempt may be shorter than guard[2] (scipy's initial step for a
            # state near zero and a large derivative); shrinking below it after a
            # rejection is what a diverging run does
            if h_abs < min_step or (rejected and h_abs < guard[2] and h_abs < t1 - t):
                return nfev, FAIL_STEP, t
            t_new = t + h_abs
            if t_new - t1 > 0:
                t_new = t1
            h = t_new - t
            h_abs = abs(h)
            for i in range(ny):
                K[0, i] = f[i]
            for s in range(1, 6):
                for i in range(ny):
                    acc = 0.0
                    for j in range(s):
                        acc += K[j, i] * A[s, j]
                    ytmp[i] = y[i] + acc * h
                rhs(P, dims, t + C[s] * h, ytmp, nx, LW, LS, man, lim, hold, tau, S, W,
                     K[s])
            for i in range(ny):
                acc = 0.0
                for j in range(6):
                    acc += K[j, i] * B[j]
                ynew[i] = y[i] + h * acc
            rhs(P, dims, t + h, ynew, nx, LW, LS, man, lim, hold, tau, S, W, K[6])
            nfev += 6
            err = 0.0
            for i in range(ny):
                acc = 0.0
                for j in range(7):
                    acc += K[j, i] * E[j]
                sc = atol + max(abs(y[i]), abs(ynew[i])) * rtol
                err += (acc * h / sc) ** 2
            err = math.sqrt(err / ny)
            if not math.isfinite(err):  # an overflowing trial step: retry much shorter
                h_abs *= _MIN_FACTOR
                rejected = True
                continue
            if err < 1.0:
                factor = _MAX_FACTOR if err == 0.0 else min(_MAX_FACTOR, _SAFETY * err**-0.2)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= max(_MIN_FACTOR, _SAFETY * err**-0.2)
            rejected = True
        # dense output on (t, t_new]: y(t + x h) = y + h Q (x, x^2, x^3, x^4), Q = K' P
        if (k_out < n_out and tev[k_out] <= t_new) or t_new == t1:
            for i in range(ny):
                for c in range(4):
                    acc = 0.0
                    for j in range(7):
                        acc += K[j, i] * PD[j, c]
                    Q[i, c] = acc
            while k_out < n_out and tev[k_out] <= t_new:
                _interp(y, h, Q, (tev[k_out] - t) / h, Yev[k_out])
                k_out += 1
            if t_new == t1:
                _interp(y, h, Q, 1.0, ytmp)
                for i in range(ny):
                    ynew[i] = ytmp[i]
        t = t_new
        for i in range(ny):
            y[i] = ynew[i]
            f[i] = K[6, i]
    return nfev, 0, t


@njit(cache=True)
def _interp(y_old, h, Q, x, out):
    for i in range(y_old.size):
        out[i] = y_old[i] + h * (Q[i, 0] * x + Q[i, 1] * x**2 + Q[i, 2] * x**3 + Q[i, 3] * x**4)


@njit(cache=True)
def _copy(src, dst):
    """dst[:] = src by a loop: array assignment compiles shape checks and their messages."""
    for i in range(src.size):
        dst[i] = src[i]


def _integrate(P, dims, y, t0, t1, tev, Yev, rtol, atol, max_step, nx, LW, LS, man, lim,
               hold, tau, ws, guard):
    """One interval with the integrator that ``ws`` names: RK45 for an integer, Radau IIA
    for Radau's workspace (:func:`flexctl.sim.implicit.workspace`, a tuple).

    Typed by its overload below, which picks the integrator by the type of ``ws``
    when ``_run`` is compiled: each specialisation of ``_run`` holds (and compiles)
    one integrator only, and both stay on numba's fast dispatch.
    """
    raise NotImplementedError("compiled code only")


@overload(_integrate)
def _integrate_by_type(P, dims, y, t0, t1, tev, Yev, rtol, atol, max_step, nx, LW, LS,
                       man, lim, hold, tau, ws, guard):
    if isinstance(ws, types.BaseTuple):
        def radau(P, dims, y, t0, t1, tev, Yev, rtol, atol, max_step, nx, LW, LS, man,
                  lim, hold, tau, ws, guard):
            return implicit.radau_interval(P, dims, y, t0, t1, tev, Yev, rtol, atol,
                                           max_step, nx, LW, LS, man, lim, hold, tau, ws, guard)
        return radau

    def rk45(P, dims, y, t0, t1, tev, Yev, rtol, atol, max_step, nx, LW, LS, man, lim,
             hold, tau, ws, guard):
        return _interval(P, dims, y, t0, t1, tev, Yev, rtol, atol, max_step, nx, LW, LS,
                         man, lim, hold, tau, guard)
    return rk45


def _restart(ws):
    """Start the next interval afresh, as a new solve does: Radau forgets its step size,
    Jacobian and factors (:func:`flexctl.sim.implicit.restart`); RK45 keeps nothing."""
    raise NotImplementedError("compiled code only")


@overload(_restart)
def _restart_by_type(ws):
    if isinstance(ws, types.BaseTuple):
        def radau(ws):
            implicit.restart(ws)
        return radau

    def rk45(ws):
        pass
    return rk45


def _split_span(ws):
    """The interval (s) a continuous law's run is integrated in: Radau's split
    (:func:`flexctl.sim.implicit.split_span`), or 0 for one solve per piece."""
    raise NotImplementedError("compiled code only")


@overload(_split_span)
def _split_span_by_type(ws):
    if isinstance(ws, types.BaseTuple):
        return lambda ws: implicit.split_span(ws)
    return lambda ws: 0.0


@njit(cache=True, nogil=True)  # threads of a batch run in parallel
def _run(P, dims, x0, xc0, t_out, edges, Ts, rtol, atol, max_step, LW, LS, man, lim,
         Y, XC, TAU, ws, guard):
    """Whole closed loop on the grid t_out; returns (nfev, status, t_fail).

    Continuous laws integrate z = (x, x_c) together, as solve_ivp does in
    flexctl.simulate, one solve per smooth piece of the reference (between ``edges``,
    :func:`flexctl.sim.maneuver.segments`), taken in intervals of about
    :func:`_split_span` when Radau splits what rings off; sampled laws integrate the
    plant between samples with the torque held and update x_c once per sample. ``ws`` chooses the
    integrator: 0 for RK45 (:func:`_interval`), Radau's workspace for Radau IIA
    (:func:`flexctl.sim.implicit.radau_interval`), which keeps its Jacobian, factors and
    step size there from one sample to the next.
    """
    nx, nc, ny = x0.size, xc0.size, LW.Cm.shape[0]
    nw = nx + ny + 12
    tau, w, v = np.zeros(2), np.zeros(nw), np.zeros(2)
    N = t_out.size
    t_final = t_out[N - 1]
    # a run-time flag, not a literal: one specialisation of _interval and rhs for both
    hold = Ts > 0.0
    if not hold:  # continuous law: one solve per smooth piece of the reference
        z = np.empty(nx + nc)
        _copy(x0, z[:nx])
        _copy(xc0, z[nx:])
        Z = np.empty((N, nx + nc))
        nfev, i0 = 0, 0
        span = _split_span(ws)
        for k in range(edges.size - 1):
            ta, t1 = edges[k], edges[k + 1]
            i1 = i0
            while i1 < N and t_out[i1] < t1 - 1e-12:
                i1 += 1
            # a piece ends one float before the next breakpoint, so that it never reads
            # the reference past it (a step there is the next piece's)
            if k < edges.size - 2:
                t1 = np.nextafter(t1, -np.inf)
            if k > 0:  # past a kink of the reference: a new solve, as on the scipy path
                _restart(ws)
            # Radau's split takes the piece in equal intervals of about span (one otherwise)
            n_sub = max(1, int(math.ceil((t1 - ta) / span - 1e-9))) if span > 0.0 else 1
            for j in range(n_sub):
                t0 = ta + (t1 - ta) * j / n_sub
                tb = t1 if j == n_sub - 1 else ta + (t1 - ta) * (j + 1) / n_sub
                ib = i0
                while ib < i1 and (j == n_sub - 1 or t_out[ib] < tb - 1e-12):
                    ib += 1
                tev = np.empty(ib - i0)
                for i in range(i0, ib):
                    tev[i - i0] = min(max(t_out[i], t0), tb)
                nf, status, t = _integrate(P, dims, z, t0, tb, tev, Z[i0:ib], rtol, atol,
                                           max_step, nx, LW, LS, man, lim, hold, tau, ws,
                                           guard)
                nfev += nf
                guard[1] -= nf
                if status < 0:
                    return nfev, status, t
                i0 = ib
        _copy(z, Z[N - 1])
        dxc = np.empty(0)
        for k in range(N):
            _copy(Z[k, :nx], Y[k])
            _copy(Z[k, nx:], XC[k])
            continuous_law(t_out[k], Z[k, :nx], Z[k, nx:], man, LW, LS, lim, w, v, TAU[k],
                            dxc)
        return nfev, 0, t_final
    # sampled law with zero-order hold, sample by sample as flexctl.simulate does
    x, xc, xc_next = x0.copy(), xc0.copy(), np.empty(nc)
    n_samples = int(math.ceil(t_final / Ts - 1e-9))
    nfev, i0 = 0, 0
    for k in range(n_samples):
        t0, t1 = k * Ts, min((k + 1) * Ts, t_final)
        # y[k] read with the torque still applied (in x_c if the law needs it), then
        # tau[k] and x_c[k + 1] from x[k]
        measure(t0, x, xc, np.zeros(2), LW, LS, w[nx : nx + ny])
        law_torque(t0, x, xc, man, LW, LS, w, v, tau)
        for j in range(2):
            tau[j] = min(max(tau[j], -lim[j]), lim[j])
        law_state(xc, w, tau, v, LW, xc_next)
        last = k == n_samples - 1
        while i0 < N and t_out[i0] < t0 - 1e-12:
            i0 += 1
        i1 = i0
        while i1 < N and t_out[i1] < t1 - 1e-12:
            i1 += 1
        if t1 - t0 > 1e-14:
            tev = np.empty(i1 - i0)
            for i in range(i0, i1):
                tev[i - i0] = min(max(t_out[i], t0), t1)
            nf, status, t = _integrate(P, dims, x, t0, t1, tev, Y[i0:i1], rtol, atol,
                                       max_step, nx, LW, LS, man, lim, hold, tau, ws, guard)
            nfev += nf
            guard[1] -= nf
            if status < 0:
                return nfev, status, t
            if last:
                _copy(x, Y[N - 1])
        else:
            for i in range(i0, i1):
                _copy(x, Y[i])
        for i in range(i0, i1):
            _copy(tau, TAU[i])
            _copy(xc, XC[i])
        if last:
            _copy(tau, TAU[N - 1])
            _copy(xc, XC[N - 1])
        for i in range(nc):
            xc[i] = xc_next[i]
        i0 = i1
    return nfev, 0, t_final


@njit(cache=True)
def _expand(Y, T):
    """Full states from reduced ones, X = Y blockdiag(T, T)' (as ReducedArm.expand).

    Plain loops: a threaded BLAS call here can stall when other processes load the cores.
    """
    nq, r = T.shape
    X = np.zeros((Y.shape[0], 2 * nq))
    for k in range(Y.shape[0]):
        for i in range(nq):
            a, b = 0.0, 0.0
            for j in range(r):
                a += T[i, j] * Y[k, j]
                b += T[i, j] * Y[k, r + j]
            X[k, i], X[k, nq + i] = a, b
    return X


# ----------------------------------------------------------------- public API
def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def checked_law(controller: Controller, arm: FlexibleArm,
                 t_final: float = 1.0) -> tuple[CompiledLaw | None, str]:
    """The :class:`~flexctl.sim.linear.CompiledLaw` the compiled path runs, and why not if ``None``.

    The controller's form (:meth:`flexctl.Controller.compiled_law`) is checked
    against its own methods (:func:`flexctl.sim.linear.check_law`); a law that
    does not reproduce them is not run.
    """
    if not isinstance(controller, Controller):
        return None, f"{type(controller).__name__} is not a flexctl Controller"
    try:
        law = controller.compiled_law(arm)
    except ParameterError as exc:
        return None, str(exc)
    if law is None:
        return None, f"{type(controller).__name__} has no linear form"
    if law.sample_time != controller.sample_time:
        return None, "the law's sample time differs from the controller's"
    why = check_law(law, controller, arm, t_final, rigid_feedforward)
    return (None, why) if why else (law, "")


def supports(controller: Controller, arm: FlexibleArm | None = None) -> bool:
    """True if the compiled path can run ``controller`` (on ``arm``, the paper's by default)."""
    probe = arm if arm is not None else FlexibleArm()
    return checked_law(controller, probe)[0] is not None


def _schedule_array(law: CompiledLaw) -> np.ndarray:
    """A schedule's laws in the flat layout :func:`flexctl.sim.loop._schedule_weights`
    reads; an integer placeholder without one (its kernels then hold no schedule code)."""
    if not law.schedule_laws:
        return np.zeros(0, np.int64)
    nc, ns = law.n_c, law.n_x + law.n_y + 6
    parts = [np.array([law.schedule_points.size, nc, ns + 6, ns], dtype=float),
             law.schedule_points, law.schedule_selector]
    for w in law.schedule_laws:
        parts += [w.Cc, np.hstack((w.Dx, w.Dy, w.Dr, w.Df, w.Dg)), w.d0, w.Ac,
                  np.hstack((w.Bx, w.By, w.Br, w.Bf, w.Bg)), w.Bu, w.Bv, w.b0]
    return _f64(np.concatenate([np.ravel(a) for a in parts]))


def law_arrays(law: CompiledLaw, arm: FlexibleArm,
               t_final: float) -> tuple[LawArrays, LawConstants]:
    """The named arrays and constants the kernels read for ``law`` (``LW``, ``LS``)."""
    p = law.n_y
    Dw = np.hstack((law.Dx, law.Dy, law.Dr, law.Df, law.Dg))  # w = (x, y, r, tau_ff, g(r))
    Bw = np.hstack((law.Bx, law.By, law.Br, law.Bf, law.Bg))
    Cm = np.hstack((law.Cy, law.Dyc, law.Dyt))
    if law.noise is None:
        NT, interval = np.zeros((1, p)), 1.0
    else:  # noise(t) is constant on [k, k + 1) * interval: one row per interval
        interval = law.noise_interval
        n = int(math.floor(t_final / interval + 1e-6)) + 2
        NT = np.array([law.noise(k * interval) for k in range(n)], dtype=float).reshape(n, p)
    LW = LawArrays(*(_f64(a) for a in (
        law.Cc, Dw, law.d0, law.Ac, Bw, law.Bu, law.Bv, law.b0, Cm, NT, law.limit)),
        schedule=_schedule_array(law))
    LS = LawConstants(
        noise_interval=float(interval), quantization=float(law.quantization),
        n_quantized=int(law.n_quantized), feedforward=bool(law.uses_feedforward),
        feedforward_constants=_f64(ff_constants(arm)), gravity=bool(law.uses_gravity),
        gravity_constants=_f64(gravity_constants(arm)),
        sag=bool(law.uses_feedforward and arm.g != 0.0), sag_constants=_f64(sag_constants(arm)))
    return LW, LS


def _maneuver_array(maneuver: Maneuver) -> np.ndarray:
    """The layout :func:`_reference` reads; a shaped maneuver brings its impulses."""
    if not getattr(maneuver, "compiled", True):
        raise ParameterError(f"the compiled simulation does not evaluate a "
                             f"{type(maneuver).__name__}; run it with flexctl.simulate")
    times = getattr(maneuver, "impulse_times", (0.0,))
    amps = getattr(maneuver, "impulse_amplitudes", (1.0,))
    return np.array([float(PROFILES.index(maneuver.profile)), maneuver.t_start, maneuver.duration,
                     *maneuver.start, *maneuver.end, float(len(times)), *times, *amps],
                    dtype=np.float64)


def simulate_fast(
    arm: FlexibleArm,
    controller: Controller,
    maneuver: Maneuver,
    t_final: float,
    dt_out: float = 1e-3,
    *,
    x0: np.ndarray | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    max_step: float = np.inf,
    torque_limit: float | tuple[float, float] | None = None,
    modes: int | tuple[int, int] | None = None,
    max_nfev: int = MAX_NFEV,
    method: str = "auto",
):
    """Compiled closed-loop simulation; same arguments and result as :func:`flexctl.simulate`.

    The integrator is RK45 (Dormand-Prince 5(4)) or Radau IIA (order 5,
    :mod:`flexctl.sim.implicit`), each with scipy's step-size control, so with
    ``modes=None`` the result equals ``flexctl.simulate(..., backend="scipy")``
    with the same method to the solver tolerance, typically 10-100 times faster.

    Parameters
    ----------
    arm : FlexibleArm
    controller : Controller
        Any controller whose :meth:`~flexctl.Controller.compiled_law` passes
        :func:`checked_law`, continuous or sampled (zero-order hold).
    maneuver : Maneuver
    t_final : float
        End time in s.
    dt_out : float
        Output spacing in s.
    x0 : ndarray, shape (n_x,), optional
        Initial state; by default at rest, undeformed, at ``maneuver.start``.
        With ``modes`` it is projected onto the kept modes.
    rtol, atol : float
        Tolerances of the error control (on the reduced state with ``modes``;
        modal coordinates are tip deflections in m).
    max_step : float
        Largest step in s.
    torque_limit : float or (float, float), optional
        Actuator limits ``|tau_k| <= limit_k`` in N m.
    modes : int or (int, int), optional
        Keep only this many clamped modes per link (:class:`ReducedArm`).
        This changes the physics: the higher modes are removed. ``None``
        simulates the full model.
    max_nfev : int
        Most right-hand-side evaluations before the run gives up (bounds its time).
    method : {"auto", "RK45", "Radau"}
        ``"auto"`` (default) is RK45 unless the model is stiff and the run smooth
        (:func:`flexctl.sim.methods.resolve_method`), as in :func:`flexctl.simulate`.

    Returns
    -------
    SimulationResult
        Full-model states (expanded from the modes when reduced); ``info``
        holds ``backend="compiled"``, ``method`` and ``modes``.

    Raises
    ------
    ParameterError
        For invalid arguments or a controller without a checked compiled form.
    SimulationError
        If the step size becomes too small, the state derivative is not finite, or
        ``max_nfev`` is exhausted; the message names the time reached.
    """
    if method not in ("auto", *COMPILED_METHODS):
        raise ParameterError(f"the compiled path integrates with {' or '.join(COMPILED_METHODS)}"
                             f" (or 'auto') only; got method={method!r}")
    run = check_run(arm, controller, maneuver, t_final, dt_out, rtol=rtol, atol=atol,
                    max_step=max_step, torque_limit=torque_limit, x0=x0, max_nfev=max_nfev,
                    modes=modes)
    method = resolve_method(method, arm, controller, maneuver, x0, modes)
    return run_compiled(arm, controller, required_law(controller, arm, run.t_out[-1]), maneuver,
                        run, modes=modes, max_nfev=max_nfev, method=method)


def required_law(controller: Controller, arm: FlexibleArm, t_final: float) -> CompiledLaw:
    """The law :func:`checked_law` returns, or a :class:`ParameterError` saying why not."""
    law, why = checked_law(controller, arm, t_final)
    if law is None:
        raise ParameterError(f"the compiled path cannot run {type(controller).__name__} (neither "
                             f"static state-feedback nor a checked compiled_law): {why}")
    return law


def run_compiled(arm: FlexibleArm, controller: Controller, law: CompiledLaw,
                 maneuver: Maneuver, run: RunArguments, *, modes: int | tuple[int, int] | None,
                 max_nfev: int, method: str) -> SimulationResult:
    """The compiled run of arguments already checked (:func:`~flexctl.sim.results.check_run`)
    with the law :func:`checked_law` returned and a resolved ``method``; what
    :func:`simulate_fast` and :func:`flexctl.simulate` share, so neither checks twice."""
    rtol, atol, max_step, x0, t_out = run.rtol, run.atol, run.max_step, run.x0, run.t_out
    n_out = t_out.size
    lim = np.full(2, np.inf) if run.limit is None else run.limit
    xc0 = np.asarray(controller.initial_state(arm, x0), dtype=float)

    if modes is None and arm.M1 is not None:
        red, (P, dims), y0 = None, pack_arm(arm), x0
    else:  # modes, or consistent mass: the dense kernel (every coordinate kept: "nodes")
        red = ReducedArm(arm, "nodes" if modes is None else modes)
        P, dims = red.pack()
        dims = dims.astype(np.int32)  # int32: the modal kernel (see model_accel)
        y0 = red.reduce(x0)
        law = law.reduced(np.kron(np.eye(2), red.T))  # x = blockdiag(T, T) y
    LW, LS = law_arrays(law, arm, float(t_out[-1]))
    Y, XC, tau = np.zeros((n_out, y0.size)), np.zeros((n_out, xc0.size)), np.zeros((n_out, 2))
    Ts = -1.0 if controller.sample_time is None else float(controller.sample_time)
    guard = np.array([0.0, float(max_nfev), MIN_STEP])
    # the integrator, by type: 0 for RK45, Radau's workspace (over z = (x, x_c) for a
    # continuous law, over x for a sampled one) for Radau
    nz = y0.size + (xc0.size if Ts <= 0.0 else 0)
    # (Radau splits off the torque steps' transients of a sampled law, and what a step of
    # the reference or a start off equilibrium sets ringing under a continuous one, in
    # intervals of SPLIT_SPAN; a smooth run has nothing to split: implicit.SPLIT_*)
    split = implicit.SPLIT_SAMPLED if Ts > 0.0 else (
        implicit.SPLIT_CONTINUOUS and method == "Radau" and rings(arm, maneuver, run.x0_default))
    span = 0.0 if Ts > 0.0 else float(implicit.SPLIT_SPAN)
    # (the ramp's kinks moved into the split only on damped links: implicit.SPLIT_KINK)
    kink = implicit.SPLIT_KINK and min(arm.params.structural_damping) > 0.0
    ws = (implicit.workspace(nz, y0.size // 2, split, implicit.SPLIT_REBUILD_EVERY,
                             implicit.SPLIT_RECAPTURE, span, kink) if method == "Radau" else 0)
    nfev, status, t_fail = _interruptible(
        _run, P, dims, _f64(y0), _f64(xc0), t_out,
        segments(maneuver, float(t_out[-1])), Ts, rtol, atol,
        float(max_step), LW, LS, _maneuver_array(maneuver), lim, Y, XC,
        tau, ws, guard,  # the guard last: _interruptible sets it
    )
    if status < 0:
        raise SimulationError(failure_message(f"{method} (compiled)", status, t_fail, max_nfev))
    X = Y if red is None else _expand(Y, red.T)
    message = ("The solver successfully reached the end of the integration interval."
               if Ts <= 0 else "sampled simulation reached t_final")
    return SimulationResult(
        t=t_out, x=X, tau=tau, theta_ref=maneuver(t_out)[0], xc=XC, arm=arm,
        controller=controller, maneuver=maneuver, success=True, status=0, message=message,
        nfev=int(nfev), info={"backend": "compiled", "method": method,
                              "modes": None if red is None or red.nodes else (red.k1, red.k2)},
    )


_kernels.install(globals())  # the kernels compiled at install are read after numba's cache
