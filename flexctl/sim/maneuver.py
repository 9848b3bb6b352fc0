"""Reference maneuvers of the joint angles theta = (phi, beta)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import ParameterError
from ..model.parameters import check_nonnegative

__all__ = ["Maneuver", "ShapedManeuver", "PlannedManeuver", "PROFILES", "segments",
           "maneuver_text"]

PROFILES = ("step", "cubic", "quintic")


#: Largest joint angle of a maneuver in rad: beyond it sin and cos lose their digits long
#: before any arm turns that far, and the reference torques overflow.
MAX_ANGLE = 1e3


def _pose(name: str, value) -> tuple[float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a pair (phi, beta) in rad; got {value!r}") from exc
    if arr.shape != (2,):
        raise ParameterError(f"{name} must be a pair (phi, beta) in rad; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite; got {value!r}")
    if np.any(np.abs(arr) > MAX_ANGLE):
        raise ParameterError(f"{name} angles must be within +-{MAX_ANGLE:g} rad (about "
                             f"{MAX_ANGLE / (2 * np.pi):.0f} turns); got {value!r}")
    return float(arr[0]), float(arr[1])


@dataclass(frozen=True)
class Maneuver:
    """Rest-to-rest reference of the joint angles (phi, beta).

    Parameters
    ----------
    start, end : (float, float)
        Poses (phi, beta) in rad.
    duration : float
        Time to go from ``start`` to ``end`` in s (ignored by ``"step"``).
    profile : {"step", "cubic", "quintic"}
        ``"step"`` jumps to ``end`` at ``t_start``; ``"cubic"`` has zero start and
        end rates; ``"quintic"`` also zero start and end accelerations.
    t_start : float
        Time in s at which the motion starts; before it the reference rests at ``start``.

    Examples
    --------
    A quintic move from rest at (0, 0) to (0.768, 0.384) rad in 0.5 s, halfway:

    >>> man = flexctl.Maneuver(start=(0.0, 0.0), end=(0.768, 0.384), duration=0.5)
    >>> theta, dtheta, ddtheta = man(0.25)
    >>> print(theta.round(3), dtheta.round(3), man.t_end)  # rad, rad/s, s
    [0.384 0.192] [2.88 1.44] 0.5
    """

    start: tuple[float, float] = (0.0, 0.0)
    end: tuple[float, float] = (0.768, 0.384)
    duration: float = 1.0
    profile: Literal["step", "cubic", "quintic"] = "quintic"
    t_start: float = 0.0

    #: The compiled simulation evaluates this reference itself (a tabulated one it does not).
    compiled = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _pose("start", self.start))
        object.__setattr__(self, "end", _pose("end", self.end))
        if self.profile not in PROFILES:
            raise ParameterError(f"profile must be one of {PROFILES}; got {self.profile!r}")
        duration = check_nonnegative("duration", self.duration)
        if self.profile != "step" and duration == 0.0:
            raise ParameterError(f"duration must be > 0 for a {self.profile} profile")
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "t_start", check_nonnegative("t_start", self.t_start))

    @property
    def t_end(self) -> float:
        """Time in s at which the reference reaches ``end``."""
        return self.t_start + (0.0 if self.profile == "step" else self.duration)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times in s where the reference is not smooth, ascending.

        The step's jump at ``t_start``; the start and end of a cubic or quintic motion,
        where its acceleration (cubic) or jerk (quintic) jumps. The simulations integrate
        up to each one and start afresh from it, so that no step of the solver straddles
        a kink (both backends alike: their steps stay the same to round-off).
        """
        return (self.t_start,) if self.profile == "step" else (self.t_start, self.t_end)

    def _shape(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Normalised path sigma(s) and its first two derivatives in s."""
        if self.profile == "cubic":
            return 3 * s**2 - 2 * s**3, 6 * s - 6 * s**2, 6 - 12 * s
        return (
            10 * s**3 - 15 * s**4 + 6 * s**5,
            30 * s**2 - 60 * s**3 + 30 * s**4,
            60 * s - 180 * s**2 + 120 * s**3,
        )

    def __call__(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference angles, rates and accelerations at time ``t``.

        Parameters
        ----------
        t : float or ndarray, shape (N,)
            Time in s.

        Returns
        -------
        theta, dtheta, ddtheta : ndarray, shape (2,) or (N, 2)
            (phi, beta) in rad, rad/s, rad/s^2.
        """
        t = np.asarray(t, dtype=float)
        a, b = np.asarray(self.start), np.asarray(self.end)
        if self.profile == "step":
            sig = (t >= self.t_start).astype(float)
            dsig = ddsig = np.zeros_like(t)
            T = 1.0
        else:
            T = self.duration
            s = np.clip((t - self.t_start) / T, 0.0, 1.0)
            sig, dsig, ddsig = self._shape(s)
            moving = (t > self.t_start) & (t < self.t_start + T)
            dsig, ddsig = np.where(moving, dsig, 0.0), np.where(moving, ddsig, 0.0)
        d = b - a
        theta = a + np.multiply.outer(sig, d)
        dtheta = np.multiply.outer(dsig / T, d)
        ddtheta = np.multiply.outer(ddsig / T**2, d)
        return theta, dtheta, ddtheta


def check_impulses(times, amplitudes, names: tuple[str, str] = ("impulse_times",
                                                             "impulse_amplitudes"),
              ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Impulse sequence checked: non-empty, finite, times from 0 increasing, sum 1."""
    nt, na = names
    try:
        t = np.asarray(times, dtype=float).reshape(-1)
        a = np.asarray(amplitudes, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{nt} and {na} must be numbers: {exc}") from exc
    if t.size == 0 or t.shape != a.shape:
        raise ParameterError(f"{nt} and {na} must be non-empty and of "
                             f"equal length; got {t.size} and {a.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
        raise ParameterError(f"{nt} and {na} must be finite")
    if t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise ParameterError(f"{nt} must start at 0 s and increase; got {t.tolist()}")
    if abs(a.sum() - 1.0) > 1e-9:
        raise ParameterError(f"{na} must sum to 1; got {a.sum():.12g}")
    return tuple(map(float, t)), tuple(map(float, a))


@dataclass(frozen=True)
class ShapedManeuver(Maneuver):
    r"""A maneuver convolved with a sequence of impulses (an input shaper).

    .. math:: \theta_s(t) = \sum_i A_i\, \theta(t - t_i), \qquad \sum_i A_i = 1,

    where :math:`\theta` is the base maneuver (its fields are this one's), so the
    reference, its rate and acceleration are sums of shifted base profiles
    (what both simulation paths evaluate). Build one with
    :meth:`flexctl.design.shaping.Shaper.shape`.

    Parameters
    ----------
    start, end, duration, profile, t_start
        The base maneuver (see :class:`Maneuver`).
    impulse_times : tuple of float
        Impulse times in s, ascending from 0.
    impulse_amplitudes : tuple of float
        Impulse amplitudes, summing to 1.
    """

    impulse_times: tuple[float, ...] = (0.0,)
    impulse_amplitudes: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        super().__post_init__()
        t, a = check_impulses(self.impulse_times, self.impulse_amplitudes)
        object.__setattr__(self, "impulse_times", t)
        object.__setattr__(self, "impulse_amplitudes", a)

    @property
    def base(self) -> Maneuver:
        """The unshaped maneuver."""
        return Maneuver(start=self.start, end=self.end, duration=self.duration,
                        profile=self.profile, t_start=self.t_start)

    @property
    def shaper_delay(self) -> float:
        """Time in s the shaping adds to the move (the last impulse time)."""
        return self.impulse_times[-1]

    @property
    def t_end(self) -> float:
        """Time in s at which the shaped reference reaches ``end``."""
        return super().t_end + self.shaper_delay

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times in s where the reference is not smooth: the base maneuver's, once per
        impulse (shifted by its time), ascending."""
        base = self.base.breakpoints
        return tuple(sorted({b + ti for ti in self.impulse_times for b in base}))

    def __call__(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        out = None
        for ti, ai in zip(self.impulse_times, self.impulse_amplitudes):
            th, dth, ddth = Maneuver.__call__(self, t - ti)
            if out is None:
                out = [ai * th, ai * dth, ai * ddth]
            else:
                out[0] = out[0] + ai * th
                out[1] = out[1] + ai * dth
                out[2] = out[2] + ai * ddth
        return out[0], out[1], out[2]


def _table(name: str, value, shape: tuple[int, int]) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be a finite array of shape {shape}; got "
                             f"{arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False, kw_only=True)
class PlannedManeuver(Maneuver):
    """A tabulated rest-to-rest reference with its feedforward torque (a planned motion).

    The motion starts at t = 0 and is sampled every ``sample_time``: node ``k`` at
    ``t_k = k T`` holds the planned state and the torque held over ``[t_k, t_k+1)``. The
    reference angles and rates are interpolated linearly between nodes, the acceleration
    is the interval's mean (exact at the nodes a sampled controller reads); before 0 the
    reference rests at ``start``, after ``t_end`` at ``end``. Every controller tracks its
    angles; a tracker of the planned state and torque (:func:`flexctl.plan_maneuver`'s
    ``tracker``) also uses the feedforward. The compiled simulation does not evaluate
    tabulated references: runs with one take the scipy path.

    Parameters
    ----------
    start, end : (float, float)
        Poses (phi, beta) in rad.
    sample_time : float
        Node spacing ``T`` in s.
    states : ndarray, shape (N + 1, n_x)
        The planned state of the arm at the nodes.
    torque : ndarray, shape (N, 2)
        Feedforward torque (tau1, tau2) in N m held over each interval.
    theta_index : (int, int)
        Indices of phi and beta in the state (their rates are ``n_x / 2`` further).
    rigid_minimum_time : float, optional
        The rigid arm's minimum time under the same limit in s, reported beside the plan.
    torque_limit : ndarray, shape (2,), optional
        The limit the plan was made for, N m.
    """

    sample_time: float = 1e-3
    states: np.ndarray = None  # type: ignore[assignment]
    torque: np.ndarray = None  # type: ignore[assignment]
    theta_index: tuple[int, int] = (0, 1)
    rigid_minimum_time: float | None = None
    torque_limit: np.ndarray | None = None
    compiled = False

    def __post_init__(self) -> None:
        from ..model.parameters import check_positive

        object.__setattr__(self, "sample_time", check_positive("sample_time", self.sample_time))
        tau = np.array(self.torque, dtype=float)
        if tau.ndim != 2 or tau.shape[1] != 2 or tau.shape[0] < 1:
            raise ParameterError(f"torque must have shape (N, 2); got {tau.shape}")
        n = tau.shape[0]
        X = np.array(self.states, dtype=float)
        if X.ndim != 2 or X.shape[0] != n + 1 or X.shape[1] % 2:
            raise ParameterError(f"states must have shape ({n + 1}, n_x) with n_x even; got "
                                 f"{X.shape}")
        object.__setattr__(self, "torque", _table("torque", tau, (n, 2)))
        object.__setattr__(self, "states", _table("states", X, X.shape))
        object.__setattr__(self, "duration", n * self.sample_time)
        object.__setattr__(self, "profile", "quintic")
        object.__setattr__(self, "t_start", 0.0)
        super().__post_init__()
        if self.torque_limit is not None:
            object.__setattr__(self, "torque_limit",
                               _table("torque_limit", np.broadcast_to(
                                   np.asarray(self.torque_limit, float), (2,))[None], (1, 2))[0])

    def __repr__(self) -> str:
        rigid = ("" if self.rigid_minimum_time is None
                 else f", rigid minimum time {self.rigid_minimum_time:g} s")
        return (f"PlannedManeuver({self.start} -> {self.end} in {self.duration:g} s, "
                f"{self.n_intervals} samples of {self.sample_time:g} s{rigid})")

    @property
    def n_intervals(self) -> int:
        """Number of planned intervals N."""
        return self.torque.shape[0]

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Every node: the held torque (and the acceleration) changes there."""
        return tuple(float(k * self.sample_time) for k in range(self.n_intervals + 1))

    def feedforward(self, t: float) -> np.ndarray:
        """Planned torque (tau1, tau2) in N m at ``t`` (zero outside the motion)."""
        k = int(np.floor(t / self.sample_time + 1e-9))
        return self.torque[k].copy() if 0 <= k < self.n_intervals else np.zeros(2)

    def state(self, t: float) -> np.ndarray:
        """Planned state at ``t`` (the node at or before it; the end node after it)."""
        k = int(np.clip(np.floor(t / self.sample_time + 1e-9), 0, self.n_intervals))
        return self.states[k].copy()

    def __call__(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        X, h, n = self.states, self.sample_time, self.n_intervals
        i, half = list(self.theta_index), X.shape[1] // 2
        th_nodes, dth_nodes = X[:, i], X[:, [half + j for j in i]]
        s = np.clip(t / h, 0.0, float(n))
        k = np.minimum(np.floor(s + 1e-9).astype(int), n - 1)
        w = np.clip(s - k, 0.0, 1.0)[..., None]
        theta = th_nodes[k] * (1 - w) + th_nodes[k + 1] * w
        dtheta = dth_nodes[k] * (1 - w) + dth_nodes[k + 1] * w
        ddtheta = (dth_nodes[k + 1] - dth_nodes[k]) / h
        moving = ((t >= 0.0) & (t < n * h))[..., None]
        theta = np.where(t[..., None] < 0.0, np.asarray(self.start), theta)
        theta = np.where(t[..., None] >= n * h, np.asarray(self.end), theta)
        return theta, np.where(moving, dtheta, 0.0), np.where(moving, ddtheta, 0.0)


def segments(maneuver, t_final: float) -> np.ndarray:
    """Edges ``(0, b_1, ..., t_final)`` in s of the smooth pieces of a reference.

    ``b_k`` are the maneuver's :attr:`~Maneuver.breakpoints` inside the run (a reference
    without the attribute is one piece). Continuous laws are integrated piece by piece.
    """
    inner = {float(b) for b in getattr(maneuver, "breakpoints", ())
             if 1e-12 < b < t_final - 1e-12}
    return np.array([0.0, *sorted(inner), float(t_final)])


def _pose_text(p) -> str:
    return f"({p[0]:.3g}, {p[1]:.3g})"


def maneuver_text(maneuver) -> str:
    """A maneuver in words for a title: ``"quintic 1 s move (0, 0) -> (0.768, 0.384) rad"``.

    Parameters
    ----------
    maneuver : Maneuver or ShapedManeuver
        Poses in rad, duration in s; a shaped maneuver adds its shaper delay (s), another
        kind of reference is named by its type.

    Returns
    -------
    str
    """
    if not hasattr(maneuver, "profile"):
        return type(maneuver).__name__
    move = "step" if maneuver.profile == "step" else (
        f"{maneuver.profile} {maneuver.duration:g} s move")
    text = f"{move} {_pose_text(maneuver.start)} -> {_pose_text(maneuver.end)} rad"
    delay = getattr(maneuver, "shaper_delay", None)
    if delay is not None:
        text += f", shaped (+{delay:.3g} s)"
    return text
