r"""Kinematic drive: the arm with a joint's motion prescribed instead of its torque.

A benchmark such as the spin-up of Kane, Ryan and Banerjee (1987) gives the hub angle
as a function of time. Driving it by torque through a huge hub inertia hides the
hub's reaction in the inertia; here the prescribed angles are removed from the
unknowns instead. With ``P`` the prescribed joint coordinates, ``F`` the others and
``lambda`` the torques of the prescribed joints (the drive's, unknown), the
equations of motion ``M ddq = r(q, dq, tau)`` are solved for the free accelerations
and the drive torques together:

.. math::

    \begin{bmatrix} M_{:F} & -B_{:P} \end{bmatrix}
    \begin{bmatrix} \ddot q_F \\ \lambda \end{bmatrix}
    = r(q, \dot q, 0) - M_{:P}\, \ddot q_P(t),

``n_q`` equations for as many unknowns, with ``B_{:P}`` the input columns of the
prescribed joints (joint 1 drives phi, joint 2 beta through its motor). A joint that
is not prescribed gets no torque. :func:`simulate_prescribed` integrates the free
coordinates with :func:`scipy.integrate.solve_ivp`, evaluating the model with the
compiled kernels (or the NumPy reference model, which they mirror).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from ..errors import ParameterError, SimulationError
from ..model.arm import FlexibleArm
from ..model.parameters import check_positive
from .loop import accel_full, pack_arm
from .loop import solve_full_kernel as solve_full
from .results import validity_warnings

__all__ = ["Prescribed", "PrescribedRun", "simulate_prescribed", "spin_up"]

#: A prescribed motion: time in s -> (angle in rad, rate in rad/s, acceleration in rad/s^2).
Motion = Callable[[float], tuple[float, float, float]]


def spin_up(omega: float, period: float) -> Motion:
    r"""The spin-up profile of Kane, Ryan and Banerjee (1987).

    .. math::

        \dot\theta(t) = \frac{\Omega}{T}\Big(t - \frac{T}{2\pi}\sin\frac{2\pi t}{T}\Big)
        \ (t < T), \qquad \dot\theta = \Omega\ (t \ge T),

    from rest at angle 0: the rate rises smoothly (zero acceleration at both ends).

    Parameters
    ----------
    omega : float
        Final rate Omega in rad/s.
    period : float
        Spin-up time T in s (> 0).

    Returns
    -------
    callable
        ``t -> (angle, rate, acceleration)`` in rad, rad/s, rad/s^2.

    Examples
    --------
    To 6 rad/s in 1 s: halfway the rate is half of it, after 1 s it is constant:

    >>> motion = flexctl.spin_up(6.0, 1.0)
    >>> [round(v, 3) for v in motion(0.5)]               # rad, rad/s, rad/s^2
    [0.446, 3.0, 12.0]
    >>> [round(v, 3) for v in motion(2.0)]
    [9.0, 6.0, 0.0]
    """
    omega = float(omega)
    T = check_positive("period", period)
    k = T / (2 * math.pi)

    def motion(t: float) -> tuple[float, float, float]:
        if t < T:
            a = omega / T
            return (a * (t * t / 2 + k * k * (math.cos(t / k) - 1.0)),
                    a * (t - k * math.sin(t / k)), a * (1.0 - math.cos(t / k)))
        return omega * (T / 2 + (t - T)), omega, 0.0

    return motion


@dataclass(frozen=True)
class Prescribed:
    """Which joint coordinates move as given functions of time.

    Parameters
    ----------
    phi : callable, optional
        ``t -> (angle, rate, acceleration)`` of the hub angle phi (rad, rad/s,
        rad/s^2); joint 1 supplies whatever torque that takes.
    beta : callable, optional
        The same for link 2's root angle beta, driven by joint 2's motor.
    """

    phi: Motion | None = None
    beta: Motion | None = None

    def __post_init__(self) -> None:
        for name in ("phi", "beta"):
            f = getattr(self, name)
            if f is not None and not callable(f):
                raise ParameterError(f"Prescribed.{name} must be a callable t -> (angle, rate, "
                                     f"acceleration); got {type(f).__name__}")
        if self.phi is None and self.beta is None:
            raise ParameterError("Prescribed needs phi, beta or both")


@dataclass(frozen=True, eq=False)
class PrescribedRun:
    """Time history of an arm with prescribed joint motion.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time in s.
    x : ndarray, shape (N, n_x)
        States ordered as ``arm.state_names`` (prescribed coordinates included).
    tau : ndarray, shape (N, 2)
        Joint torques (tau1, tau2) in N m: the drive's on prescribed joints, 0 on the others.
    arm : FlexibleArm
    drive : Prescribed
    nfev : int
        Right-hand-side evaluations.
    warnings : tuple of str
        :func:`flexctl.sim.results.validity_warnings` of the run.
    """

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    arm: FlexibleArm
    drive: Prescribed
    nfev: int = 0
    warnings: tuple[str, ...] = field(default=())

    @property
    def joint2_deflection(self) -> np.ndarray:
        """Deflection of link 1's free end ``U1_n`` in m, shape (N,)."""
        return self.x[:, self.arm.i_U1n]

    @property
    def tip_deflection(self) -> np.ndarray:
        """Tip deflection (:meth:`FlexibleArm.tip_deflection`) in m, shape (N,)."""
        return self.arm.tip_deflection(self.x[:, : self.arm.n_q])


class _Drive:
    """The free accelerations and drive torques at (t, q, dq)."""

    def __init__(self, arm: FlexibleArm, drive: Prescribed, backend: str) -> None:
        self.arm = arm
        self.motions = [(i, f) for i, f in ((arm.i_phi, drive.phi), (arm.i_beta, drive.beta))
                        if f is not None]
        self.P = np.array([i for i, _ in self.motions])
        self.F = np.setdiff1d(np.arange(arm.n_q), self.P)
        self.cols = [0 if i == arm.i_phi else 1 for i, _ in self.motions]
        # consistent mass has no arrow-structured kernel: the NumPy model, same equations
        self.compiled = backend == "compiled" and arm.M1 is not None
        if self.compiled:
            self.packed = pack_arm(arm)
            self.W, self.a0 = np.empty(arm.n_q), np.empty(arm.n_q)
            self.B = np.ascontiguousarray(arm.input_matrix[:, self.cols].T)
            self.Mb = np.empty((len(self.cols), arm.n_q))

    def full(self, t: float, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, dq and the prescribed accelerations at t from the free state z."""
        arm, nf = self.arm, self.F.size
        q, dq = np.empty(arm.n_q), np.empty(arm.n_q)
        q[self.F], dq[self.F] = z[:nf], z[nf:]
        acc = np.empty(self.P.size)
        for k, (i, f) in enumerate(self.motions):
            q[i], dq[i], acc[k] = f(t)
        return q, dq, acc

    def solve(self, t: float, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ddq_F, drive torques) at t."""
        arm = self.arm
        q, dq, acc = self.full(t, z)
        if self.compiled:
            # ddq = a0 + sum_k lambda_k M^-1 b_k with a0 the accelerations at no torque;
            # the prescribed rows give lambda, the same solution as the dense system
            P, dims = self.packed
            accel_full(P, dims, q, dq, np.zeros(2), self.W, self.a0)
            for k, b in enumerate(self.B):
                solve_full(P, dims, q, b, self.Mb[k])
            lam = np.linalg.solve(self.Mb[:, self.P].T, acc - self.a0[self.P])
            return (self.a0 + lam @ self.Mb)[self.F], lam
        M = arm.mass_matrix(q)
        r = arm.accelerations_rhs(q, dq, np.zeros(2)) - M[:, self.P] @ acc
        Amat = np.hstack((M[:, self.F], -arm.input_matrix[:, self.cols]))
        sol = np.linalg.solve(Amat, r)
        return sol[: self.F.size], sol[self.F.size :]

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        nf = self.F.size
        return np.concatenate((z[nf:], self.solve(t, z)[0]))


def simulate_prescribed(
    arm: FlexibleArm,
    drive: Prescribed,
    t_final: float,
    dt_out: float = 0.01,
    *,
    x0: np.ndarray | None = None,
    method: str = "RK45",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_step: float = np.inf,
    backend: str = "compiled",
) -> PrescribedRun:
    """Simulate the arm with joint motion prescribed (a kinematic drive), no other torque.

    Parameters
    ----------
    arm : FlexibleArm
    drive : Prescribed
        The prescribed joint motions.
    t_final : float
        End time in s.
    dt_out : float
        Output spacing in s.
    x0 : ndarray, shape (n_x,), optional
        Initial state; by default undeformed and at rest. The prescribed coordinates
        are taken from the drive at t = 0 whatever ``x0`` says.
    method : str
        A :func:`scipy.integrate.solve_ivp` method.
    rtol, atol : float
        Its tolerances.
    max_step : float
        Largest step in s.
    backend : {"compiled", "numpy"}
        ``"compiled"`` (default) evaluates the model with the compiled kernels of
        :mod:`flexctl.sim.loop`, ``"numpy"`` with the NumPy reference model; the two
        agree to rounding.

    Returns
    -------
    PrescribedRun

    Raises
    ------
    SimulationError
        If the solver fails; the message names the time reached.
    """
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    if not isinstance(drive, Prescribed):
        raise ParameterError(f"drive must be a Prescribed; got {type(drive).__name__}")
    t_final, dt_out = check_positive("t_final", t_final), check_positive("dt_out", dt_out)
    if backend not in ("compiled", "numpy"):
        raise ParameterError(f"backend must be 'compiled' or 'numpy'; got {backend!r}")
    d = _Drive(arm, drive, backend)
    x0 = np.zeros(arm.n_x) if x0 is None else np.asarray(x0, dtype=float)
    if x0.shape != (arm.n_x,):
        raise ParameterError(f"x0 must have shape ({arm.n_x},); got {x0.shape}")
    z0 = np.concatenate((x0[d.F], x0[arm.n_q + d.F]))
    t_out = np.arange(0.0, t_final + 0.5 * dt_out, dt_out)
    t_out[-1] = min(t_out[-1], t_final)
    sol = solve_ivp(d.rhs, (0.0, t_final), z0, method=method, t_eval=t_out, rtol=rtol,
                    atol=atol, max_step=max_step)
    if not sol.success:
        raise SimulationError(f"{method} failed at t = {sol.t[-1]:.6g} s: {sol.message}")
    X, tau = np.empty((t_out.size, arm.n_x)), np.zeros((t_out.size, 2))
    for k, (t, z) in enumerate(zip(sol.t, sol.y.T)):
        q, dq, _ = d.full(t, z)
        X[k, : arm.n_q], X[k, arm.n_q :] = q, dq
        tau[k, d.cols] = d.solve(t, z)[1]
    return PrescribedRun(t=sol.t, x=X, tau=tau, arm=arm, drive=drive, nfev=int(sol.nfev),
                         warnings=validity_warnings(arm, X, sol.t))
