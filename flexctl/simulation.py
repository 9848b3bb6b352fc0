"""Closed-loop simulation of the nonlinear arm, continuous or sampled."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.integrate import solve_ivp

from .controllers import Controller, as_pair
from .errors import ParameterError, SimulationError
from .maneuver import Maneuver
from .model import FlexibleArm
from .parameters import check_positive

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["simulate", "SimulationResult", "METHODS", "check_run", "RunArguments"]

METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Time history of a closed-loop simulation.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time in s.
    x : ndarray, shape (N, n_x)
        Plant states, ordered as ``arm.state_names``.
    tau : ndarray, shape (N, 2)
        Applied joint torques (tau1, tau2) in N m (after any torque limit).
    theta_ref : ndarray, shape (N, 2)
        Reference (phi, beta) in rad.
    xc : ndarray, shape (N, n_c)
        Controller internal states (empty for PD and state feedback).
    arm, controller, maneuver
        What was simulated.
    success, status, message, nfev
        The solver's report (``nfev`` summed over sample intervals).
    """

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    theta_ref: np.ndarray
    xc: np.ndarray
    arm: FlexibleArm
    controller: Controller
    maneuver: Maneuver
    success: bool = True
    status: int = 0
    message: str = ""
    nfev: int = 0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def q(self) -> np.ndarray:
        """Generalized coordinates, shape (N, n_q)."""
        return self.x[:, : self.arm.n_q]

    @property
    def dq(self) -> np.ndarray:
        """Generalized rates, shape (N, n_q)."""
        return self.x[:, self.arm.n_q :]

    @property
    def phi(self) -> np.ndarray:
        """Hub angle in rad, shape (N,)."""
        return self.x[:, self.arm.i_phi]

    @property
    def beta(self) -> np.ndarray:
        """Absolute angle of link 2's root tangent in rad, shape (N,)."""
        return self.x[:, self.arm.i_beta]

    @property
    def gamma(self) -> np.ndarray:
        """Joint-2 motor angle in rad, shape (N,)."""
        return self.arm.gamma(self.q, self.tau[:, 1])

    @property
    def tip(self) -> np.ndarray:
        """Tip position in the base frame in m, shape (N, 2)."""
        return self.arm.tip_position(self.q)

    @property
    def joint2(self) -> np.ndarray:
        """Joint-2 position in the base frame in m, shape (N, 2)."""
        return self.arm.joint2_position(self.q)

    @property
    def tip_deflection(self) -> np.ndarray:
        """Tip offset from the rigid arm at the same joint angles in m, shape (N,)."""
        return self.arm.tip_deflection(self.q)

    @property
    def joint2_deflection(self) -> np.ndarray:
        """Deflection of link 1's free end (joint 2), U1_n, in m, shape (N,)."""
        return self.arm.joint2_deflection(self.q)

    def to_pandas(self) -> pd.DataFrame:
        """Every signal as a column of a DataFrame indexed by time ``t`` (s)."""
        import pandas as pd

        cols: dict[str, np.ndarray] = {"t": self.t}
        cols.update({name: self.x[:, k] for k, name in enumerate(self.arm.state_names)})
        cols.update(tau1=self.tau[:, 0], tau2=self.tau[:, 1])
        cols.update(phi_ref=self.theta_ref[:, 0], beta_ref=self.theta_ref[:, 1])
        cols.update(gamma=self.gamma, tip_x=self.tip[:, 0], tip_y=self.tip[:, 1])
        cols.update(tip_deflection=self.tip_deflection, joint2_deflection=self.joint2_deflection)
        return pd.DataFrame(cols).set_index("t")


@dataclass(frozen=True, eq=False)
class RunArguments:
    """Validated arguments of a closed-loop run (see :func:`check_run`)."""

    t_out: np.ndarray  #: output grid in s, shape (N,)
    x0: np.ndarray  #: initial plant state, shape (n_x,)
    limit: np.ndarray | None  #: torque limits in N m, shape (2,), or None
    rtol: float
    atol: float
    max_step: float  #: s


def check_run(
    arm: FlexibleArm,
    controller: Controller,
    maneuver: Maneuver,
    t_final: float,
    dt_out: float,
    *,
    rtol: float,
    atol: float,
    max_step: float = np.inf,
    torque_limit: float | tuple[float, float] | None = None,
    x0: np.ndarray | None = None,
) -> RunArguments:
    """Validate the arguments shared by every simulation path; errors name the argument."""
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    if not isinstance(controller, Controller):
        raise ParameterError(
            f"controller must be a flexctl Controller; got {type(controller).__name__}"
        )
    if not isinstance(maneuver, Maneuver):
        raise ParameterError(f"maneuver must be a Maneuver; got {type(maneuver).__name__}")
    t_final = check_positive("t_final", t_final)
    dt_out = check_positive("dt_out", dt_out)
    rtol, atol = check_positive("rtol", rtol), check_positive("atol", atol)
    if not (isinstance(max_step, (int, float)) and max_step == np.inf):
        max_step = check_positive("max_step", max_step)
    limit = None if torque_limit is None else as_pair("torque_limit", torque_limit)
    if limit is not None and np.any(limit <= 0):
        raise ParameterError(f"torque_limit must be > 0; got {torque_limit!r}")
    x0 = arm.pose_state(*maneuver.start) if x0 is None else np.asarray(x0, dtype=float)
    if x0.shape != (arm.n_x,) or not np.all(np.isfinite(x0)):
        raise ParameterError(f"x0 must be a finite array of shape ({arm.n_x},); got {x0.shape}")
    if dt_out > t_final:
        raise ParameterError(f"dt_out must be <= t_final ({t_final:g} s); got {dt_out:g}")
    n_out = int(np.floor(t_final / dt_out + 1e-9)) + 1
    t_out = np.arange(n_out) * dt_out
    if t_final - t_out[-1] > 1e-9 * t_final:  # the grid always ends at t_final itself
        t_out = np.append(t_out, t_final)
    return RunArguments(t_out=t_out, x0=x0, limit=limit, rtol=rtol, atol=atol,
                        max_step=float(max_step))


def _saturate(tau: np.ndarray, limit: np.ndarray | None) -> np.ndarray:
    return tau if limit is None else np.clip(tau, -limit, limit)


def simulate(
    arm: FlexibleArm,
    controller: Controller,
    maneuver: Maneuver,
    t_final: float,
    dt_out: float = 1e-3,
    *,
    x0: np.ndarray | None = None,
    method: str = "RK45",
    rtol: float = 1e-6,
    atol: float = 1e-9,
    max_step: float = np.inf,
    torque_limit: float | tuple[float, float] | None = None,
    backend: str = "auto",
    modes: int | tuple[int, int] | None = None,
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
        Initial plant state; by default at rest, undeformed, at ``maneuver.start``.
    method : str
        A :func:`scipy.integrate.solve_ivp` method.
    rtol, atol : float
        Solver tolerances.
    max_step : float
        Largest solver step in s.
    torque_limit : float or (float, float), optional
        Actuator limits |tau_k| <= limit_k in N m.
    backend : {"auto", "scipy", "compiled"}
        ``"compiled"`` runs the whole closed loop in compiled code
        (:func:`flexctl.fast.simulate_fast`: the same RK45 step control as
        scipy, same results to round-off), for static state-feedback laws
        (PD, LQR without integral action or feedforward). ``"auto"`` takes it
        whenever it applies with ``method="RK45"``; ``"scipy"`` never does.
    modes : int or (int, int), optional
        Reduce each link's deflections to this many of its lowest clamped
        modes (compiled path). This changes the physics: the higher modes are
        removed (on the paper's maneuver the tip moves by about 4e-5 of its
        peak deflection with 3 modes per link), and the cost stops growing
        with the element count.

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationError
        If the solver fails; its message is included.
    """
    if method not in METHODS:
        raise ParameterError(f"method must be one of {METHODS}; got {method!r}")
    run = check_run(arm, controller, maneuver, t_final, dt_out, rtol=rtol, atol=atol,
                    max_step=max_step, torque_limit=torque_limit, x0=x0)
    if backend not in ("auto", "scipy", "compiled"):
        raise ParameterError(f"backend must be 'auto', 'scipy' or 'compiled'; got {backend!r}")
    if backend == "compiled" or modes is not None or (
        backend == "auto" and method == "RK45" and controller.state_feedback(arm) is not None
    ):
        if method != "RK45":
            raise ParameterError("the compiled backend (and modes=) integrates with RK45 only; "
                                 f"got method={method!r}")
        from . import fast

        return fast.simulate_fast(arm, controller, maneuver, t_final, dt_out, x0=x0,
                                  rtol=rtol, atol=atol, max_step=max_step,
                                  torque_limit=torque_limit, modes=modes)

    t_out, x0, limit = run.t_out, run.x0, run.limit
    xc0 = np.asarray(controller.initial_state(arm, x0), dtype=float)
    nx = arm.n_x
    solver_opts = dict(method=method, rtol=run.rtol, atol=run.atol, max_step=run.max_step)

    if controller.sample_time is None:
        def rhs(t, z):
            x, xc = z[:nx], z[nx:]
            ref = maneuver(t)
            tau = _saturate(controller.output(arm, t, xc, x, ref), limit)
            return np.concatenate(
                (arm.dynamics(t, x, tau), controller.derivative(arm, t, xc, x, ref, tau))
            )

        sol = solve_ivp(rhs, (0.0, t_out[-1]), np.concatenate((x0, xc0)), t_eval=t_out,
                        **solver_opts)
        if sol.status < 0:
            raise SimulationError(f"{method} failed at t = {sol.t[-1]:.6g} s: {sol.message}")
        Z = sol.y.T
        X, XC = Z[:, :nx], Z[:, nx:]
        tau = np.array([
            _saturate(controller.output(arm, t, xc, x, maneuver(t)), limit)
            for t, xc, x in zip(t_out, XC, X)
        ])
        status, message, nfev = sol.status, sol.message, sol.nfev
    else:
        X, XC, tau, nfev = _simulate_sampled(
            arm, controller, maneuver, t_out, x0, xc0, limit, solver_opts
        )
        status, message = 0, "sampled simulation reached t_final"

    theta_ref = maneuver(t_out)[0]
    return SimulationResult(
        t=t_out, x=X, tau=tau, theta_ref=theta_ref, xc=XC, arm=arm, controller=controller,
        maneuver=maneuver, success=True, status=int(status), message=str(message),
        nfev=int(nfev),
    )


def _simulate_sampled(arm, controller, maneuver, t_out, x0, xc0, limit, solver_opts):
    """Zero-order-hold loop: torque computed at each sample, held until the next."""
    Ts = controller.sample_time
    t_final = t_out[-1]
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
            sol = solve_ivp(lambda t, y, tau=tau: arm.dynamics(t, y, tau), (t0, t1), x,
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
    return X, XC, TAU, nfev

