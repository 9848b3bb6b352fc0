r"""Minimum-time rest-to-rest maneuvers under a torque limit that leave no vibration.

:func:`plan_maneuver` plans on the zero-order-hold model of the arm's linearisation at the
middle pose of the move, reduced to its rigid modes and ``design_modes`` flexible modes per
link (:func:`flexctl.modal_truncation`), with the torque held over each sample ``T``. For
``N`` samples the end state is linear in the torques,

.. math:: e_N = A^N e_0 + \sum_{k=0}^{N-1} A^{N-1-k} B u_k ,

so "at rest at the target, every kept mode at rest, ``|u_k| <= m \tau_{max}``" is a linear
program in ``u``, feasible or not, and feasibility grows with ``N``. The minimum time is the
least feasible ``N`` (bisection, each step one HiGHS linear program); among the torques of
that ``N`` the plan takes the one of least total variation ``sum |u_k - u_(k-1)|`` (few
switches: the bang-bang torque of a minimum-time move, with the flexible modes cancelled),
with the margin ``m`` (0.9 by default) left to the feedback that tracks it. The rigid arm's
minimum time under the full limit is computed the same way on the rigid modes alone.

The plan is a :class:`~flexctl.sim.maneuver.PlannedManeuver`: the planned state of the arm
(the reduced state expanded to every coordinate) and the feedforward torque at every
sample. :class:`PlanTracker` runs it with a sampled LQR about the planned state,
``tau = u_plan(t) - K (x - x_plan(t))``; any other controller tracks its angles.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np
import scipy.optimize
import scipy.sparse as sp

from ..errors import DesignError, ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize
from ..model.parameters import check_positive
from ..sim.controllers import Controller, as_pair
from ..sim.maneuver import PlannedManeuver
from .mpc import design_model
from .state_feedback import DESIGN_OUTPUTS, LQRWeights, design_lqr_at_pose

__all__ = ["plan_maneuver", "PlanTracker", "minimum_time"]

#: Share of the torque limit the plan uses by default; the rest is the feedback's.
MARGIN = 0.9


def _reach(A: np.ndarray, B: np.ndarray, n: int) -> np.ndarray:
    """``[A^(n-1) B, ..., A B, B]``: the end state's map from the torques, (n_d, 2 n)."""
    blocks, M = [], B
    for _ in range(n):
        blocks.append(M)
        M = A @ M
    return np.hstack(blocks[::-1])


def _scale(G: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``G u = rhs`` scaled to unit norm (the modal rows differ by decades)."""
    s = np.linalg.norm(G, axis=1)
    s = np.where(s > 0, s, 1.0)
    return G / s[:, None], rhs / s


def _feasible(A, B, e0, n, lim) -> bool:
    G = _reach(A, B, n)
    rhs = -np.linalg.matrix_power(A, n) @ e0
    Gs, rs = _scale(G, rhs)
    res = scipy.optimize.linprog(np.zeros(2 * n), A_eq=Gs, b_eq=rs,
                                 bounds=list(zip(-np.tile(lim, n), np.tile(lim, n))),
                                 method="highs")
    return res.status == 0


def minimum_time(A: np.ndarray, B: np.ndarray, e0: np.ndarray, lim: np.ndarray,
                 sample_time: float, *, lower: int = 0, n_max: int = 100_000) -> int:
    """Least number of samples ``N`` that bring ``e0`` to rest at 0 with ``|u| <= lim``.

    Parameters
    ----------
    A, B : ndarray
        ZOH model at ``sample_time`` (design state deviation from the target).
    e0 : ndarray
        Initial deviation.
    lim : ndarray, shape (2,)
        Torque bound in N m.
    sample_time : float
        In s (only for the messages).
    lower : int
        Where the search starts: a count believed feasible at the earliest, e.g. the
        minimum of a relaxation (``lower - 1`` is checked to be infeasible; if it is not,
        the search starts from 0).
    n_max : int
        Give up beyond this many samples.

    Raises
    ------
    DesignError
        If no ``N <= n_max`` is feasible.
    """
    lo, step = max(int(lower), 1) - 1, 4  # lo: infeasible (or 0)
    if lo > 0 and _feasible(A, B, e0, lo, lim):  # not a bound after all: search from 0
        lo = 0
    hi = lo + step
    while not _feasible(A, B, e0, hi, lim):  # grow the bracket: lo stays infeasible
        lo, step = hi, 2 * step
        hi = lo + step
        if hi > n_max:
            raise DesignError(f"no rest-to-rest motion within {n_max * sample_time:g} s under "
                              f"the limit {lim.tolist()} N m")
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _feasible(A, B, e0, mid, lim):
            hi = mid
        else:
            lo = mid
    return hi


def _least_variation(A, B, e0, n, lim) -> np.ndarray:
    """The torques (n, 2) reaching rest with the least ``sum |u_k - u_(k-1)|`` (u_(-1) = 0)."""
    nu = 2 * n
    G = _reach(A, B, n)
    rhs = -np.linalg.matrix_power(A, n) @ e0
    Gs, rs = _scale(G, rhs)
    # variables (u, s): minimise sum s subject to -s <= D u <= s, D the first difference
    D = sp.eye(nu) - sp.eye(nu, k=-2)
    Id = sp.eye(nu)
    A_ub = sp.vstack((sp.hstack((D, -Id)), sp.hstack((-D, -Id)))).tocsc()
    A_eq = sp.hstack((sp.csc_matrix(Gs), sp.csc_matrix((Gs.shape[0], nu)))).tocsc()
    c = np.concatenate((np.zeros(nu), np.ones(nu)))
    bounds = list(zip(-np.tile(lim, n), np.tile(lim, n))) + [(0, None)] * nu
    res = scipy.optimize.linprog(c, A_ub=A_ub, b_ub=np.zeros(2 * nu), A_eq=A_eq, b_eq=rs,
                                 bounds=bounds, method="highs")
    if res.status != 0:
        raise DesignError(f"the least-variation plan failed: {res.message}")
    return np.clip(res.x[:nu].reshape(n, 2), -lim, lim)


@dataclass(frozen=True, eq=False)
class PlanTracker(Controller):
    r"""Sampled tracking of a :class:`~flexctl.sim.maneuver.PlannedManeuver` by state feedback.

    .. math:: \tau = u_{plan}(t) - K (x - x_{plan}(t))

    with ``x_plan`` and ``u_plan`` the plan's state and torque of the current sample (after
    the plan: its end state, at rest, and zero torque). The maneuver given to
    :func:`flexctl.simulate` should be the same plan (its angles are what the run records
    as the reference).

    Parameters
    ----------
    K : ndarray, shape (2, n_x)
        Gain on the arm's state (a sampled LQR's, N m per SI unit).
    plan : PlannedManeuver
    sample_time : float
        In s; the plan's sample time.
    """

    K: np.ndarray
    plan: PlannedManeuver
    sample_time: float = 2e-3
    kind = "plan_tracker"
    compiled_plant = True

    def __post_init__(self) -> None:
        if not isinstance(self.plan, PlannedManeuver):
            raise ParameterError(f"plan must be a PlannedManeuver; got "
                                 f"{type(self.plan).__name__}")
        ts = check_positive("sample_time", self.sample_time)
        if not np.isclose(ts, self.plan.sample_time, rtol=1e-12, atol=0):
            raise ParameterError(f"sample_time {ts:g} s differs from the plan's "
                                 f"{self.plan.sample_time:g} s")
        K = np.array(self.K, dtype=float)
        if K.shape != (2, self.plan.states.shape[1]) or not np.all(np.isfinite(K)):
            raise ParameterError(f"K must be finite (2, {self.plan.states.shape[1]}); got "
                                 f"{K.shape}")
        K.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "sample_time", ts)

    def output(self, arm, t, xc, x, ref):
        return self.plan.feedforward(t) - self.K @ (x - self.plan.state(t))


def plan_maneuver(
    arm: FlexibleArm,
    start: tuple[float, float],
    end: tuple[float, float],
    *,
    torque_limit: float | tuple[float, float],
    residual_tip: float = 1e-3,
    design_modes: int = 2,
    sample_time: float = 2e-3,
    margin: float = MARGIN,
    weights: LQRWeights | None = None,
) -> tuple[PlannedManeuver, PlanTracker, dict[str, Any]]:
    """Minimum-time rest-to-rest maneuver under a torque limit, arriving without vibration.

    Parameters
    ----------
    arm : FlexibleArm
        The arm (horizontal plane), linearised at the middle pose of the move.
    start, end : (float, float)
        Poses (phi, beta) in rad.
    torque_limit : float or (float, float)
        ``|tau_k| <= torque_limit_k`` in N m.
    residual_tip : float
        Tip distance from the target in m the plan must leave after its end: checked on the
        design model at the planned end (exactly at rest there, so 0 up to round-off) and
        reported; the nonlinear arm tracked by the feedback is the run's to show.
    design_modes : int
        Flexible modes kept per link (about; ``2 design_modes`` modes of the linear model).
    sample_time : float
        In s: the torque is held over each sample (the tracker's sample time).
    margin : float
        Share of the limit the plan uses (0 < margin <= 1), the rest left to the feedback.
    weights : LQRWeights, optional
        Weights of the tracker's sampled LQR (the presets by default).

    Returns
    -------
    plan : PlannedManeuver
        With ``rigid_minimum_time`` (the rigid arm under the full limit) and the torque.
    tracker : PlanTracker
        The sampled LQR about the planned state, with the planned feedforward.
    report : dict
        ``duration_s``, ``rigid_minimum_time_s``, their ratio, ``planning_time_s``,
        ``design_states``, ``margin``, ``residual_tip_m`` (design model, at the end).

    Raises
    ------
    ParameterError
        Under gravity (the plan assumes the horizontal plane) or for bad arguments.
    DesignError
        If no motion reaches the target under the limit.
    """
    t0 = time.perf_counter()
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    if arm.g != 0.0:
        raise ParameterError("plan_maneuver plans in the horizontal plane (gravity 0)")
    lim = as_pair("torque_limit", torque_limit)
    if np.any(lim <= 0):
        raise ParameterError(f"torque_limit must be > 0 (N m); got {torque_limit!r}")
    ts = check_positive("sample_time", sample_time)
    residual_tip = check_positive("residual_tip", residual_tip)
    if not 0.0 < float(margin) <= 1.0:
        raise ParameterError(f"margin must be in (0, 1]; got {margin!r}")
    start = tuple(float(v) for v in start)
    end = tuple(float(v) for v in end)
    mid = tuple(0.5 * (a + b) for a, b in zip(start, end))
    sys = linearize(arm, *mid, outputs=DESIGN_OUTPUTS)
    x_start, x_end = arm.pose_state(*start), arm.pose_state(*end)

    def model(modes):
        red, T, V = design_model(sys, modes)
        d = ct.c2d(red, ts, method="zoh")
        return np.asarray(d.A), np.asarray(d.B), T, V

    Ar, Br, Tr, _ = model(0)
    er = Tr @ (x_start - x_end)
    n_rigid = minimum_time(Ar, Br, er, lim, ts)
    # the rigid modes are a block of the modal model: their minimum under the plan's limit
    # is a lower bound of the flexible plan's, where its search starts
    n_low = minimum_time(Ar, Br, er, margin * lim, ts, lower=n_rigid)
    A, B, T, V = model(design_modes)
    e0 = T @ (x_start - x_end)
    n = minimum_time(A, B, e0, margin * lim, ts, lower=n_low)
    U = _least_variation(A, B, e0, n, margin * lim)
    E = np.empty((n + 1, e0.size))
    E[0] = e0
    for k in range(n):  # e_(k+1) = A e_k + B u_k
        E[k + 1] = A @ E[k] + B @ U[k]
    X = x_end + E @ V.T
    tip_end = float(np.linalg.norm(arm.tip_position(X[-1, : arm.n_q])
                                   - arm.rigid_tip_position(*end)))
    if tip_end > residual_tip:
        raise DesignError(f"the plan ends {tip_end:.3g} m from the target on its own model "
                          f"(residual_tip {residual_tip:g} m): an ill-conditioned design model")
    plan = PlannedManeuver(start=start, end=end, sample_time=ts, states=X, torque=U,
                           theta_index=(arm.i_phi, arm.i_beta),
                           rigid_minimum_time=n_rigid * ts, torque_limit=lim)
    lqr = design_lqr_at_pose(arm, weights, pose=end, sample_time=ts)
    tracker = PlanTracker(K=lqr.K, plan=plan, sample_time=ts)
    report = {"duration_s": n * ts, "rigid_minimum_time_s": n_rigid * ts,
              "ratio_to_rigid": n / n_rigid, "planning_time_s": time.perf_counter() - t0,
              "design_states": int(e0.size), "margin": float(margin),
              "residual_tip_m": tip_end, "largest_torque_Nm": np.abs(U).max(axis=0).tolist()}
    return plan, tracker, report
