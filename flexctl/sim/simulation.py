"""Closed-loop simulation of the nonlinear arm, continuous or sampled."""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.integrate import solve_ivp

from ..errors import ParameterError, SimulationError
from ..model.arm import FlexibleArm
from . import fast, loop
from .controllers import Controller
from .maneuver import Maneuver, segments
from .methods import COMPILED_METHODS, METHODS, resolve_method
from .results import MAX_NFEV, MIN_STEP, SimulationResult, check_run

__all__ = ["simulate", "METHODS"]


def _saturate(tau: np.ndarray, limit: np.ndarray | None) -> np.ndarray:
    return tau if limit is None else np.clip(tau, -limit, limit)


class _Guard:
    """solve_ivp with every run bounded.

    scipy's step control loops for ever once a step size is NaN (a derivative that
    overflows at the start of an interval makes the initial step NaN), so the
    right-hand side is checked: a finite state whose derivative is not finite stops
    the run, and so does a spent budget of ``max_nfev`` evaluations.
    """

    CHECK_EVERY = 5_000  # evaluations between progress checks

    def __init__(self, method: str, max_nfev: int) -> None:
        self.method, self.max_nfev, self.nfev = method, max_nfev, 0

    def solve(self, fun, t_span, y0, **opts):
        # the earliest time evaluated since the last progress check, and before it: the
        # solver stood there, so it must move on (not the latest time: the initial step's
        # probe may already evaluate at the end of the span)
        low = [np.inf, -np.inf]

        def checked(t, y):
            self.nfev += 1
            low[0] = min(low[0], t)
            if self.nfev > self.max_nfev:
                raise _Stop(fast.failure_message(self.method, loop.FAIL_BUDGET, t,
                                                 self.max_nfev))
            if self.nfev % self.CHECK_EVERY == 0:
                # scipy's only floor is the float spacing; steps this short mean divergence
                if low[0] - low[1] < self.CHECK_EVERY * MIN_STEP:
                    raise _Stop(fast.failure_message(self.method, loop.FAIL_STEP, t,
                                                     self.max_nfev))
                low[:] = [np.inf, low[0]]
            dy = fun(t, y)
            if not np.all(np.isfinite(dy)) and np.all(np.isfinite(y)):
                raise _Stop(fast.failure_message(self.method, loop.FAIL_NONFINITE, t,
                                                 self.max_nfev))
            return dy

        try:
            with np.errstate(over="ignore", invalid="ignore"):
                return solve_ivp(checked, t_span, y0, **opts)
        except _Stop as stop:
            raise SimulationError(str(stop)) from None


class _Stop(Exception):
    pass


def simulate(
    arm: FlexibleArm,
    controller: Controller,
    maneuver: Maneuver,
    t_final: float,
    dt_out: float = 1e-3,
    *,
    x0: np.ndarray | None = None,
    method: str = "auto",
    rtol: float = 1e-6,
    atol: float = 1e-9,
    max_step: float = np.inf,
    torque_limit: float | tuple[float, float] | None = None,
    backend: str = "auto",
    modes: int | tuple[int, int] | None = None,
    max_nfev: int = MAX_NFEV,
) -> SimulationResult:
    """Simulate the nonlinear arm in closed loop with ``controller``.

    Parameters
    ----------
    arm : FlexibleArm
        The plant.
    controller : Controller
        Any flexctl controller; sampled when ``controller.sample_time`` is set
        (zero-order hold on the torque, plant integrated between samples).
    maneuver : Maneuver
        Reference of (phi, beta).
    t_final : float
        End time in s.
    dt_out : float
        Output spacing in s (<= ``t_final``); the output grid always ends at
        ``t_final``, even when it is not a multiple of ``dt_out``.
    x0 : ndarray, shape (n_x,), optional
        Initial plant state; by default at rest in the static equilibrium of
        ``maneuver.start`` (undeformed in the horizontal plane, with the
        static deflection under gravity).
    method : str
        A :func:`scipy.integrate.solve_ivp` method, or ``"auto"`` (default):
        RK45, except for a stiff model (the highest lumped-FEM frequency above
        :data:`flexctl.sim.methods.STIFF_FREQUENCY`, 3e3 rad/s: from 6 elements
        per link on the paper's arm; or the rate of the joint friction and dampers
        near rest, :func:`flexctl.sim.methods.joint_rate`, above it in a smooth run) in
        a smooth run (a continuous law and a
        maneuver that is not a step, or structural damping that makes the
        highest mode overdamped), where the L-stable Radau IIA takes steps set
        by the motion instead of the highest frequency (:mod:`flexctl.sim.methods`).
        The paper's 4 + 4 arm runs RK45. The chosen method is in
        ``result.info["method"]``. Should the compiled Radau's step size collapse under
        ``"auto"``, the run is repeated with Radau at a tenth and a hundredth of ``atol``,
        then with RK45 (slower on a stiff model), and ``result.warnings`` and
        ``result.info`` (``"fallback_from"``, ``"atol"``) say which run it is.
    rtol, atol : float
        Solver tolerances.
    max_step : float
        Largest solver step in s.
    torque_limit : float or (float, float), optional
        Actuator limits ``|tau_k| <= limit_k`` in N m.
    backend : {"auto", "scipy", "compiled"}
        ``"compiled"`` runs the whole closed loop in compiled code
        (:func:`flexctl.sim.fast.simulate_fast`: the same RK45 or Radau step
        control as scipy, same results to round-off for RK45 and to the solver
        tolerance for Radau), for every controller with a linear form
        (:meth:`flexctl.Controller.compiled_law`: PD, LQR with feedforward,
        integral action, anti-windup, a delay or a schedule, LQG, sampled
        open-loop torques; continuous or sampled). ``"auto"`` takes it
        whenever it applies with ``method`` RK45 or Radau; ``"scipy"`` never does.
        Under gravity the compiled loop evaluates the holding torque and the
        static deflection of the reference pose as the laws do.
    modes : int or (int, int), optional
        Reduce each link's deflections to this many of its lowest clamped
        modes (compiled path). This changes the physics: the higher modes are
        removed (on the paper's maneuver the tip moves by about 4e-5 of its
        peak deflection with 3 modes per link), and the cost stops growing
        with the element count.
    max_nfev : int
        Most evaluations of the dynamics before the run gives up, so that every
        run ends (default 1e8, far above what a stable closed loop needs).

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationError
        If the solver fails (its message is included), the state derivative stops
        being finite (a diverging or overflowing state), or ``max_nfev`` is used up;
        the message names the time reached. Ctrl-C stops either path.

    Examples
    --------
    The default joint PD moving the 2 + 2 element arm to (0.3, 0.2) rad in 0.5 s:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> ref = flexctl.Maneuver(end=(0.3, 0.2), duration=0.5)
    >>> res = flexctl.simulate(arm, flexctl.PD(), ref, t_final=1.0, dt_out=1e-2)
    >>> res.success, res.t.shape, res.x.shape, res.info["backend"], res.warnings
    (True, (101,), (101, 12), 'compiled', ())
    >>> peak = abs(res.tip_deflection).max()
    >>> print(f"phi = {res.phi[-1]:.3f} rad, peak tip deflection {1e3 * peak:.1f} mm")
    phi = 0.287 rad, peak tip deflection 14.0 mm
    """
    if method not in METHODS:
        raise ParameterError(f"method must be one of {METHODS}; got {method!r}")
    run = check_run(arm, controller, maneuver, t_final, dt_out, rtol=rtol, atol=atol,
                    max_step=max_step, torque_limit=torque_limit, x0=x0, max_nfev=max_nfev,
                    modes=modes)
    chosen = method
    method = resolve_method(method, arm, controller, maneuver, x0, modes)
    if backend not in ("auto", "scipy", "compiled"):
        raise ParameterError(f"backend must be 'auto', 'scipy' or 'compiled'; got {backend!r}")
    if not maneuver.compiled and (backend == "compiled" or modes is not None):
        raise ParameterError(f"the compiled backend (and modes=) does not evaluate a "
                             f"{type(maneuver).__name__}; use backend='scipy' or 'auto'")
    wanted = backend == "compiled" or modes is not None
    if wanted and method not in COMPILED_METHODS:
        raise ParameterError("the compiled backend (and modes=) integrates with "
                             f"{' or '.join(COMPILED_METHODS)} only; got method={method!r}")
    if wanted:
        law = fast.required_law(controller, arm, run.t_out[-1])
    elif backend == "auto" and method in COMPILED_METHODS and maneuver.compiled:
        law = fast.checked_law(controller, arm, run.t_out[-1])[0]  # None: the scipy path
    else:
        law = None
    if law is not None:
        return _run_compiled(arm, controller, law, maneuver, run, modes=modes,
                             max_nfev=max_nfev, method=method, chosen=chosen)
    method = resolve_method(chosen, arm, controller, maneuver, x0, modes, compiled=False)
    return _run_scipy(arm, controller, maneuver, run, method=method, max_nfev=max_nfev)


def _run_compiled(arm, controller, law, maneuver, run, *, modes, max_nfev, method, chosen):
    """The compiled run; under ``method="auto"`` a collapsed Radau is repeated (see simulate)."""
    try:
        return fast.run_compiled(arm, controller, law, maneuver, run, modes=modes,
                                 max_nfev=max_nfev, method=method)
    except SimulationError as exc:
        # "auto" picked the implicit method for a stiff model; where its step size
        # collapses (seen with sampled laws of many states on fine meshes, at the default
        # absolute tolerance) a tighter tolerance, or else the explicit method, still
        # runs: taken, and said in the result, never silently
        if chosen != "auto" or method != "Radau" or "step size fell" not in str(exc):
            raise
        first = str(exc)
        for retry, tol in (("Radau", run.atol / 10), ("Radau", run.atol / 100),
                           ("RK45", run.atol)):
            try:
                res = fast.run_compiled(arm, controller, law, maneuver,
                                        dataclasses.replace(run, atol=tol), modes=modes,
                                        max_nfev=max_nfev, method=retry)
            except SimulationError as again:
                if "step size fell" not in str(again):
                    raise
                continue
            note = (f"method 'auto': Radau stopped ({first}); the run was repeated with "
                    f"{retry} at atol = {tol:g}, whose result this is")
            return dataclasses.replace(res, warnings=(note, *res.warnings),
                                       info={**res.info, "method": retry, "atol": tol,
                                             "fallback_from": "Radau"})
        raise


def _run_scipy(arm, controller, maneuver, run, *, method, max_nfev):
    """The run on scipy's solve_ivp (continuous: one solve per smooth piece of the reference;
    sampled: one per sample)."""
    t_out, x0, limit = run.t_out, run.x0, run.limit
    xc0 = np.asarray(controller.initial_state(arm, x0), dtype=float)
    nx = arm.n_x
    solver_opts = dict(method=method, rtol=run.rtol, atol=run.atol, max_step=run.max_step)
    guard = _Guard(method, max_nfev)
    info = {"backend": "scipy", "method": method, "modes": None}

    if controller.sample_time is None:
        def rhs(t, z):
            x, xc = z[:nx], z[nx:]
            ref = maneuver(t)
            tau = _saturate(controller.output(arm, t, xc, x, ref), limit)
            return np.concatenate(
                (arm.dynamics(t, x, tau), controller.derivative(arm, t, xc, x, ref, tau))
            )

        Z = np.empty((t_out.size, nx + xc0.size))
        z, nfev = np.concatenate((x0, xc0)), 0
        edges = segments(maneuver, t_out[-1])
        for k, (t0, t1) in enumerate(zip(edges[:-1], edges[1:])):
            # one solve per smooth piece of the reference, as the compiled path does
            sel = (t_out >= t0 - 1e-12) & (t_out < t1 - 1e-12)
            if k < edges.size - 2:  # ends one float before the next piece's breakpoint
                t1 = np.nextafter(t1, -np.inf)
            t_eval = np.append(np.clip(t_out[sel], t0, t1), t1)  # t1 last: the next start
            sol = guard.solve(rhs, (t0, t1), z, t_eval=t_eval, **solver_opts)
            if sol.status < 0:
                raise SimulationError(f"{method} failed at t = {sol.t[-1]:.6g} s: "
                                      f"{sol.message}")
            Z[sel], z = sol.y[:, :-1].T, sol.y[:, -1]
            nfev += sol.nfev
        Z[-1] = z
        X, XC = Z[:, :nx], Z[:, nx:]
        tau = np.array([
            _saturate(controller.output(arm, t, xc, x, maneuver(t)), limit)
            for t, xc, x in zip(t_out, XC, X)
        ])
        status, message = sol.status, sol.message
    else:
        X, XC, tau, nfev, xc_end = _simulate_sampled(
            arm, controller, maneuver, t_out, x0, xc0, limit, solver_opts, guard
        )
        status, message = 0, "sampled simulation reached t_final"
        info.update(controller.run_info(xc_end))

    theta_ref = maneuver(t_out)[0]
    return SimulationResult(
        t=t_out, x=X, tau=tau, theta_ref=theta_ref, xc=XC, arm=arm, controller=controller,
        maneuver=maneuver, success=True, status=int(status), message=str(message),
        nfev=int(nfev), info=info,
    )


def _compiled_dynamics(arm: FlexibleArm):
    """``dx/dt = f(t, x, tau)`` of the arm on the compiled model kernels (the model of
    :meth:`FlexibleArm.dynamics`, to rounding), for the scipy path's sampled loop."""
    from .loop import accel_full, pack_arm

    if arm.M1 is None:  # consistent mass: no arrow-structured kernel
        return arm.dynamics
    P, dims = pack_arm(arm)
    nq = arm.n_q
    W = np.empty(nq)

    def f(t, x, tau):
        dx = np.empty(2 * nq)
        dx[:nq] = x[nq:]
        accel_full(P, dims, np.ascontiguousarray(x[:nq]), np.ascontiguousarray(x[nq:]),
                   np.ascontiguousarray(tau, dtype=np.float64), W, dx[nq:])
        return dx

    return f


def _simulate_sampled(arm, controller, maneuver, t_out, x0, xc0, limit, solver_opts, guard):
    """Zero-order-hold loop: torque computed at each sample, held until the next.

    Returns the states, controller states and torques on the output grid, the
    evaluation count and the controller state after the last sample's update.
    """
    Ts = controller.sample_time
    t_final = t_out[-1]
    dynamics = _compiled_dynamics(arm) if controller.compiled_plant else arm.dynamics
    n_samples = int(np.ceil(t_final / Ts - 1e-9))
    X = np.empty((t_out.size, arm.n_x))
    XC = np.empty((t_out.size, xc0.size))
    TAU = np.empty((t_out.size, 2))
    x, xc, nfev = x0.copy(), xc0.copy(), 0
    for k in range(n_samples):
        t0, t1 = k * Ts, min((k + 1) * Ts, t_final)
        ref = maneuver(t0)
        tau = _saturate(controller.output(arm, t0, xc, x, ref), limit)
        last = k == n_samples - 1  # t_final itself is stored after the loop's last step
        sel = (t_out >= t0 - 1e-12) & (t_out < t1 - 1e-12)
        if t1 - t0 > 1e-14:
            t_eval = np.append(np.clip(t_out[sel], t0, t1), t1)  # t1 last: the next sample
            sol = guard.solve(lambda t, y, tau=tau: dynamics(t, y, tau), (t0, t1), x,
                              t_eval=t_eval, **solver_opts)
            if sol.status < 0:
                raise SimulationError(
                    f"{solver_opts['method']} failed at t = {sol.t[-1]:.6g} s: {sol.message}"
                )
            nfev += sol.nfev
            X[sel] = sol.y[:, :-1].T
            x_next = sol.y[:, -1]
            if last:
                X[-1] = x_next
        else:
            X[sel], x_next = x, x
        XC[sel] = xc
        TAU[sel] = tau
        if last:
            XC[-1], TAU[-1] = xc, tau
        xc = controller.update(arm, t0, xc, x, ref, tau)
        x = x_next
    return X, XC, TAU, nfev, xc

