r"""Gain-scheduled LQR: designs on a grid of joint-2 angles, interpolated on the measured one.

The arm's linear model depends on the pose only through the joint-2 angle
:math:`\theta_2 = \beta - \varphi` (rotating the whole arm about the hub changes
nothing in the horizontal plane; the tip-error weight :math:`C^T C` of
:class:`~flexctl.design.lqr.LQRWeights` is invariant too). So the schedule is
a grid :math:`\theta_{2,1} < \dots < \theta_{2,G}`, with one LQR design
:math:`K_j` at the pose :math:`(0, \theta_{2,j})` of each.

**Interpolation.** During a maneuver the controller measures
:math:`\theta_2 = \beta - \varphi` from the state and applies

.. math::

    \tau = \tau_{ff}(t) - K(\theta_2)\,(x - x_{ref}(t)), \qquad
    K(\theta_2) = (1 - s) K_j + s K_{j+1}, \quad
    s = \frac{\theta_2 - \theta_{2,j}}{\theta_{2,j+1} - \theta_{2,j}},

element by element, between the two grid points that bracket the measured
angle, and the end gain outside the grid (no extrapolation). The *gains*
are interpolated, not the Riccati solutions: the gain is what the controller
applies, and it is a smooth (analytic) function of the model where the
Riccati equation has its stabilising solution, so a grid that resolves the
gain's variation keeps every frozen closed loop stable. Whether a given grid does
is checked over the continuum of the angle, not at a few of them:
:meth:`ScheduledLQRDesign.stability_over` walks the angle with steps that bracket
every crossing of the stability boundary and names the unstable ranges (a coarse
grid over a full turn has whole ranges between its points where the frozen loop
grows). This is python-control's ``gainsched_method="linear"``:
:meth:`ScheduledLQRDesign.statefbk_iosystem` builds the same controller with
:func:`control.create_statefbk_iosystem`.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from ..errors import DesignError, ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import INPUT_NAMES, linearize, zoh
from ..sim.controllers import Controller, check_sample_time
from ..sim.linear import CompiledLaw, interval_weights
from .lqg import LQGController, design_lqg
from .lti import LTIController, cached_view
from .schedule_check import ScheduleStability, stability_over
from .state_feedback import (
    DESIGN_OUTPUTS,
    FEEDFORWARDS,
    LQRController,
    LQRDesign,
    LQRWeights,
    design_lqr_at_pose,
    named_matrix,
    read_named_matrix,
    rigid_feedforward,
)

__all__ = [
    "ScheduledLQRDesign",
    "ScheduledLQRController",
    "ScheduledLQGController",
    "design_scheduled_lqr",
    "design_scheduled_lqg",
    "schedule_grid",
    "SCHEDULE_VARIABLE",
]

#: The scheduling variable: the joint-2 angle beta - phi in rad.
SCHEDULE_VARIABLE = "theta2"


def _check_horizontal(arm: FlexibleArm) -> None:
    """Scheduling on beta - phi alone holds only without gravity (which sees phi and beta)."""
    if arm.g != 0.0:
        raise ParameterError(
            "a schedule on the joint-2 angle beta - phi assumes the horizontal arm: under gravity "
            f"(gravity = {arm.g:g} m/s^2) the linear model depends on phi and beta separately")


def schedule_grid(points: Any) -> np.ndarray:
    """Validate a schedule: at least two finite joint-2 angles in rad, strictly increasing."""
    try:
        p = np.array(points, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"schedule must be joint-2 angles in rad; got {points!r:.60}") from exc
    if p.size < 2 or not np.all(np.isfinite(p)) or np.any(np.diff(p) <= 0):
        raise ParameterError("schedule must hold at least two finite, strictly increasing "
                             f"joint-2 angles (rad); got {p.tolist()}")
    p.flags.writeable = False
    return p


def _interp_gain(points: np.ndarray, gains: np.ndarray, theta2: float) -> np.ndarray:
    """Element-wise linear interpolation of ``gains`` (G, 2, n) at ``theta2``, clamped."""
    j, k, s = interval_weights(points, float(theta2))
    return (1.0 - s) * gains[j] + s * gains[k]


@dataclass(frozen=True, eq=False)
class ScheduledLQRDesign:
    """Result of :func:`flexctl.design_lqr` with ``schedule=``: one LQR per joint-2 angle.

    Attributes
    ----------
    points : ndarray, shape (G,)
        Joint-2 angles ``beta - phi`` of the grid, rad.
    designs : tuple of LQRDesign
        The LQR design at each grid pose ``(0, points[j])``.
    weights : LQRWeights
    sample_time : float or None
        Sample time in s (``None``: continuous).
    state_labels : tuple of str
    """

    points: np.ndarray
    designs: tuple[LQRDesign, ...]
    weights: LQRWeights
    sample_time: float | None
    state_labels: tuple[str, ...]

    @property
    def gains(self) -> np.ndarray:
        """The grid's gains, shape (G, 2, n_x)."""
        return np.stack([d.K for d in self.designs])

    def gain(self, theta2: float) -> np.ndarray:
        """Interpolated gain at a joint-2 angle in rad, shape (2, n_x)."""
        return _interp_gain(self.points, self.gains, float(theta2))

    def controller(self, *, feedforward: str = "none") -> ScheduledLQRController:
        """The :class:`ScheduledLQRController` of this schedule."""
        return ScheduledLQRController(gains=self.gains, points=self.points,
                                      state_labels=self.state_labels,
                                      sample_time=self.sample_time, feedforward=feedforward)

    def check_stability(self, arm: FlexibleArm, theta2: Sequence[float] | np.ndarray | None = None
                        ) -> np.ndarray:
        """Largest closed-loop pole real part (or ``|z|``) of the frozen loops at given angles.

        A few angles can miss a whole unstable range between them: for a verdict over
        the continuum use :meth:`stability_over`.

        Parameters
        ----------
        arm : FlexibleArm
        theta2 : array_like, optional
            Joint-2 angles in rad at which to linearise the arm and close the loop
            with the interpolated gain; by default the grid points and the
            midpoints between them.

        Returns
        -------
        ndarray, shape (N,)
            ``max Re(s)`` (continuous; < 0 is stable) or ``max |z|`` (sampled; < 1).
        """
        if theta2 is None:
            mids = 0.5 * (self.points[1:] + self.points[:-1])
            theta2 = np.sort(np.concatenate((self.points, mids)))
        out = []
        for th in np.atleast_1d(np.asarray(theta2, dtype=float)):
            lam = np.linalg.eigvals(self.frozen_loop(arm, float(th)))
            out.append(np.max(np.abs(lam)) if self.sample_time is not None
                       else np.max(lam.real))
        return np.array(out)

    def frozen_loop(self, arm: FlexibleArm, theta2: float) -> np.ndarray:
        """Closed-loop state matrix at the pose ``(0, theta2)`` with the interpolated gain.

        Shape (n_x, n_x): ``A - B K(theta2)``, of the ZOH model when sampled.
        """
        sys = linearize(arm, 0.0, float(theta2), outputs=("phi",))
        A, B = np.asarray(sys.A), np.asarray(sys.B)
        if self.sample_time is not None:
            A, B = zoh(A, B, self.sample_time)
        return A - B @ self.gain(theta2)

    def stability_over(self, arm: FlexibleArm, span: tuple[float, float] | None = None, *,
                       margin: float = 1e-4, resolution: float = 1e-4,
                       max_step: float = 0.01) -> ScheduleStability:
        """Stability of the frozen loops over the continuum of the joint-2 angle.

        Unlike :meth:`check_stability` at chosen angles, this walks ``span`` with steps
        that bracket every crossing of the stability boundary
        (:func:`flexctl.design.schedule_check.stability_over`) and names the ranges where
        the frozen loop is not stable.

        Parameters
        ----------
        arm : FlexibleArm
        span : (float, float), optional
            Joint-2 angles in rad; the grid's span by default (outside it the end gains
            apply).
        margin : float
            Smallest damping ratio (continuous) or distance to ``|z| = 1`` (sampled)
            counted as stable.
        resolution : float
            Width in rad to which the ends of unstable ranges are located.
        max_step : float
            Largest step in rad (see :func:`~flexctl.design.schedule_check.stability_over`).

        Returns
        -------
        ScheduleStability
        """
        span = (float(self.points[0]), float(self.points[-1])) if span is None else span
        return stability_over(lambda th: self.frozen_loop(arm, th), span,
                              sampled=self.sample_time is not None, kinks=self.points,
                              margin=margin, resolution=resolution, max_step=max_step)

    def statefbk_iosystem(self, arm: FlexibleArm, pose: tuple[float, float] = (0.0, 0.0)):
        """The same gain schedule built by :func:`control.create_statefbk_iosystem`.

        The process is the arm's linear model at ``pose`` with the outputs
        ``theta2`` and then the full state, so that python-control can
        schedule on ``theta2`` (``gainsched_indices=["theta2"]``,
        ``gainsched_method="linear"``) while the last ``n_x`` outputs are the
        state it feeds back. The end gains are repeated 1000 rad beyond the
        grid, since python-control (0.10) raises outside a one-dimensional grid.

        Returns
        -------
        ctrl, clsys : control.NonlinearIOSystem
            The controller (inputs ``xd[i]``, ``ud[i]``, then ``theta2`` and the
            states; outputs ``tau1``, ``tau2``) and the closed loop, as
            python-control returns them.
        """
        sys = linearize(arm, *pose, outputs=(SCHEDULE_VARIABLE,) + tuple(arm.state_names))
        # python-control's 1-D schedule (scipy interp1d) raises beyond the grid; the end
        # gains repeated far out give the clamping of ScheduledLQRController instead
        G, p = self.gains, self.points
        far = 1e3 + float(np.max(np.abs(p)))
        gains = [G[0], *G, G[-1]]
        points = [-far, *p, far]
        with warnings.catch_warnings():  # the first output is theta2, not a state: expected
            warnings.filterwarnings("ignore", message="cannot verify system output")
            return ct.create_statefbk_iosystem(
                sys, (gains, points),
                gainsched_indices=[SCHEDULE_VARIABLE], gainsched_method="linear")


def design_scheduled_lqr(
    arm: FlexibleArm,
    weights: LQRWeights | None = None,
    schedule: Sequence[float] | np.ndarray = (),
    *,
    sample_time: float | None = None,
) -> ScheduledLQRDesign:
    """LQR designs on a grid of joint-2 angles (see the module docstring).

    Parameters
    ----------
    arm : FlexibleArm
    weights : LQRWeights, optional
        The same weights at every grid pose.
    schedule : array_like, shape (G,)
        Joint-2 angles ``beta - phi`` in rad, strictly increasing, G >= 2.
    sample_time : float, optional
        Sample time in s of a digital design (per grid pose, as :func:`~flexctl.design_lqr`).

    Returns
    -------
    ScheduledLQRDesign

    Raises
    ------
    DesignError
        If the design fails at a grid pose (the angle is named).
    """
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"a scheduled design needs a FlexibleArm; got {type(arm).__name__}")
    _check_horizontal(arm)
    points = schedule_grid(schedule)
    weights = LQRWeights() if weights is None else weights
    designs = []
    for th in points:
        try:
            designs.append(design_lqr_at_pose(arm, weights, pose=(0.0, float(th)),
                                      sample_time=sample_time))
        except DesignError as exc:
            raise DesignError(f"LQR design at theta2 = {th:g} rad failed: {exc}") from exc
    return ScheduledLQRDesign(points=points, designs=tuple(designs), weights=weights,
                              sample_time=check_sample_time(sample_time),
                              state_labels=designs[0].state_labels)


@dataclass(frozen=True, eq=False)
class ScheduledLQRController(Controller):
    r"""State feedback with gains scheduled on the measured joint-2 angle.

    .. math:: \tau = \tau_{ff}(t) - K(\beta - \varphi)\,(x - x_{ref}(t))

    with :math:`K(\theta_2)` interpolated linearly between the grid's gains
    (the end gains outside the grid; see :mod:`flexctl.design.scheduling`).
    ``x_ref`` has the reference angles and rates and zero deflection.

    The law is not a static state feedback (``state_feedback`` returns
    ``None``); its compiled form (:meth:`compiled_law`) carries the grid of gains,
    so :func:`flexctl.simulate` runs it on the compiled path.

    Parameters
    ----------
    gains : ndarray, shape (G, 2, n_x)
        LQR gain at each grid angle, on the states ``state_labels``.
    points : ndarray, shape (G,)
        Joint-2 angles of the grid in rad, strictly increasing.
    state_labels : tuple of str
        Must equal ``arm.state_names``.
    sample_time : float, optional
        Sample time in s (zero-order hold), ``None`` for continuous.
    feedforward : {"none", "rigid"}
        ``"rigid"`` adds the rigid arm's computed torque along the reference.
    """

    gains: np.ndarray
    points: np.ndarray
    state_labels: tuple[str, ...] = ()
    sample_time: float | None = None
    feedforward: str = "none"
    kind = "lqr_scheduled"

    def __post_init__(self) -> None:
        points = schedule_grid(self.points)
        try:
            G = np.array(self.gains, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"gains must be numbers: {exc}") from exc
        if G.ndim != 3 or G.shape[0] != points.size or G.shape[1] != 2:
            raise ParameterError(f"gains must be ({points.size}, 2, n_x), one per grid angle; "
                                 f"got {G.shape}")
        if not np.all(np.isfinite(G)):
            raise ParameterError("gains must be finite")
        labels = tuple(self.state_labels)
        if len(labels) != G.shape[2] or not all(isinstance(s, str) for s in labels):
            raise ParameterError(f"state_labels must name the {G.shape[2]} columns of the gains; "
                                 f"got {len(labels)} names")
        if self.feedforward not in FEEDFORWARDS:
            raise ParameterError(f"feedforward must be one of {FEEDFORWARDS}; "
                                 f"got {self.feedforward!r}")
        G.flags.writeable = False
        set_ = object.__setattr__
        set_(self, "gains", G)
        set_(self, "points", points)
        set_(self, "state_labels", labels)
        set_(self, "sample_time", check_sample_time(self.sample_time))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ScheduledLQRController) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def gain(self, theta2: float) -> np.ndarray:
        """Interpolated gain (2, n_x) at the joint-2 angle ``theta2`` in rad."""
        return _interp_gain(self.points, self.gains, float(theta2))

    def frozen(self, theta2: float) -> LQRController:
        """The fixed LQR of the gain at one joint-2 angle (the law linearised at that pose).

        About a pose at rest the scheduling adds nothing to first order (the gain's
        derivative multiplies ``x - x_ref``, zero there), so this is the linear closed
        loop's controller at that pose, e.g. for :func:`flexctl.analyze`.
        """
        return LQRController(K=self.gain(theta2), state_labels=self.state_labels,
                             sample_time=self.sample_time, feedforward=self.feedforward)

    def initial_state(self, arm: FlexibleArm, x0: np.ndarray) -> np.ndarray:
        if tuple(arm.state_names) != self.state_labels:
            raise ParameterError(f"scheduled LQR gains have {len(self.state_labels)} states; the "
                                 f"arm has {arm.n_x} ({arm.n} + {arm.m} elements)")
        return np.zeros(0)

    def output(self, arm, t, xc, x, ref):
        th, dth = ref[0], ref[1]
        xr = arm.pose_state(th[0], th[1], dth[0], dth[1])
        K = self.gain(x[arm.i_beta] - x[arm.i_phi])  # scheduled on the measured angle
        tau = -K @ (x - xr)
        if self.feedforward == "rigid":
            tau = tau + rigid_feedforward(arm, xr, ref[2])
        return tau

    def lti(self, arm: FlexibleArm | None = None) -> LTIController:
        """The schedule as one state-space law: each grid gain's
        :meth:`LQRController.lti <flexctl.LQRController.lti>`, scheduled on the measured
        ``beta - phi`` (:meth:`flexctl.LTIController.scheduled`)."""
        if arm is not None:
            _check_horizontal(arm)
        laws = [LQRController(K=K, state_labels=self.state_labels, sample_time=self.sample_time,
                              feedforward=self.feedforward).lti(arm) for K in self.gains]
        return LTIController.scheduled(laws, self.points, {"beta": 1.0, "phi": -1.0},
                                       variable_name=SCHEDULE_VARIABLE, unit="rad",
                                       name="lqr_scheduled")

    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """Compiled form: its state-space law's (:meth:`lti`)."""
        if tuple(arm.state_names) != self.state_labels or arm.g != 0.0:
            return None
        law = cached_view(self, arm, lambda: self.lti(arm))
        return law.compiled_law(arm)

    # ------------------------------------------------------------------- data
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: one named gain per grid angle and the schedule."""
        gains = {f"K_{j}": named_matrix(K, INPUT_NAMES, self.state_labels)
                 for j, K in enumerate(self.gains)}
        return {"kind": self.kind, "sample_time": self.sample_time, "gains": gains,
                "schedule": {"variable": SCHEDULE_VARIABLE, "unit": "rad",
                             "points": [float(p) for p in self.points],
                             "interpolation": "linear, clamped to the end gains",
                             "gains": [f"K_{j}" for j in range(self.points.size)]},
                "feedforward": self.feedforward}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScheduledLQRController:
        """Inverse of :meth:`to_dict`; malformed input raises ParameterError."""
        if not isinstance(data, dict):
            raise ParameterError(f"scheduled LQR description must be a mapping; got "
                                 f"{type(data).__name__}")
        if data.get("kind", cls.kind) != cls.kind:
            raise ParameterError(f"description has kind {data.get('kind')!r}, expected "
                                 f"{cls.kind!r}")
        unknown = set(data) - {"kind", "sample_time", "gains", "schedule", "feedforward"}
        if unknown:
            raise ParameterError(f"scheduled LQR description has unknown key(s) "
                                 f"{', '.join(sorted(unknown))}")
        sched = data.get("schedule")
        if not isinstance(sched, dict) or "points" not in sched:
            raise ParameterError("scheduled LQR description lacks schedule.points")
        if sched.get("variable", SCHEDULE_VARIABLE) != SCHEDULE_VARIABLE:
            raise ParameterError(f"schedule.variable must be {SCHEDULE_VARIABLE!r}")
        points = schedule_grid(sched["points"])
        gains = data.get("gains")
        names = [f"K_{j}" for j in range(points.size)]
        if not isinstance(gains, dict) or set(gains) != set(names):
            raise ParameterError(f"scheduled LQR gains must be {', '.join(names)}, one per "
                                 f"schedule point")
        Ks, labels = [], None
        for name in names:
            K, rows, cols = read_named_matrix(f"gains.{name}", gains[name])
            if rows != INPUT_NAMES or (labels is not None and cols != labels):
                raise ParameterError(f"gains.{name} must map the same states to {INPUT_NAMES}")
            labels = cols
            Ks.append(K)
        return cls(gains=np.stack(Ks), points=points, state_labels=labels,
                   sample_time=data.get("sample_time"),
                   feedforward=data.get("feedforward", "none"))


# ------------------------------------------------------------- scheduled LQG
@dataclass(frozen=True, eq=False)
class ScheduledLQGController(Controller):
    r"""LQG whose regulator and estimator gains and model follow the estimated joint-2 angle.

    One :class:`~flexctl.design.lqg.LQGController` per grid angle (same
    sensors, form and sample time), run as one gain-scheduled state-space law
    (:meth:`lti`): at every step the controller takes the joint-2 angle of its own
    estimate, :math:`\hat\theta_2 = \hat\beta - \hat\varphi` (of the prediction
    ``xhat[k|k-1]`` when sampled, so it is known before the encoders are read), and
    interpolates *every* matrix and constant of the grid designs' state-space laws
    (:meth:`LQGController.lti <flexctl.LQGController.lti>`: the estimator and regulator
    combined, on the absolute readings) linearly between the two bracketing designs,
    with the same weight (end designs outside the grid). At a grid angle that is the
    grid design; between, it differs from interpolating the design's factors ``K``,
    ``L``, ``A``, ... separately by terms of second order in the grid's spacing. Both
    keep every pose at rest an equilibrium (the grid models share the rigid motion).

    Parameters
    ----------
    points : ndarray, shape (G,)
        Joint-2 angles of the grid in rad, strictly increasing.
    controllers : tuple of LQGController
        The design at each grid angle.
    sensors : Sensors, optional
        Replace the grid's sensors (signals, noise, quantisation) by these;
        by default the grid's own, which must be shared.
    """

    points: np.ndarray
    controllers: tuple[Any, ...]
    sensors: Any = None
    kind = "lqg_scheduled"

    def __post_init__(self) -> None:
        import dataclasses

        points = schedule_grid(self.points)
        cs = tuple(self.controllers)
        if len(cs) != points.size or not all(isinstance(c, LQGController) for c in cs):
            raise ParameterError(f"controllers must be {points.size} LQGController, one per "
                                 f"grid angle")
        if self.sensors is not None:  # the same estimators reading other sensors
            cs = tuple(dataclasses.replace(c, sensors=self.sensors) for c in cs)
        object.__setattr__(self, "sensors", cs[0].sensors)
        first = cs[0]
        for c in cs[1:]:
            same = (c.sample_time == first.sample_time and c.form == first.form
                    and c.sensors == first.sensors and c.observer.states == first.observer.states
                    and c.observer.outputs == first.observer.outputs)
            if not same:
                raise ParameterError("the grid's LQG designs must share sample time, form, "
                                     "sensors, states and outputs")
        set_ = object.__setattr__
        set_(self, "points", points)
        set_(self, "controllers", cs)
        stack = {}
        for name in ("A", "B", "C", "D", "L", "M", "x0", "u0", "y0"):
            vals = [getattr(c.observer, name) for c in cs]
            stack[name] = None if vals[0] is None else np.stack(vals)
        stack["K"] = np.stack([c.K for c in cs])
        set_(self, "_stack", stack)

    @property
    def sample_time(self) -> float | None:  # type: ignore[override]
        """Sample time in s of the grid's designs (``None``: continuous)."""
        return self.controllers[0].sample_time

    def matrices(self, theta2: float) -> dict[str, np.ndarray]:
        """The grid designs' factors ``K, L, M, A, B, C, D, x0, u0, y0`` interpolated at the
        joint-2 angle ``theta2`` in rad (a view of the designs; the law interpolates its
        state-space form, :meth:`lti`)."""
        j, k, s = interval_weights(self.points, float(theta2))
        return {name: None if v is None else (1.0 - s) * v[j] + s * v[k]
                for name, v in self._stack.items()}

    def estimator_poles(self, theta2: float) -> np.ndarray:
        """Poles of the law's estimator frozen at ``theta2`` (s- or z-plane): the
        eigenvalues of its state map on the estimate (``A - L C``, or ``A (I - M C)`` in
        the current form, as the law interpolates them)."""
        n = len(self.controllers[0].observer.states)
        A = self.lti().frozen(float(theta2)).matrices[0]
        return np.linalg.eigvals(A[:n, :n])

    def lti(self, arm: FlexibleArm | None = None) -> LTIController:
        """The schedule as one state-space law: each grid design's
        :meth:`LQGController.lti <flexctl.LQGController.lti>`, scheduled on its own
        estimate's ``beta - phi`` (:meth:`flexctl.LTIController.scheduled`)."""
        if arm is not None:
            _check_horizontal(arm)
        laws = [c.lti(arm) for c in self.controllers]
        states = self.controllers[0].observer.states  # the law's states xi_1, ... are these
        beta, phi = (f"xi_{states.index(s) + 1}" for s in ("beta", "phi"))
        return LTIController.scheduled(laws, self.points, {beta: 1.0, phi: -1.0},
                                       reads="state", variable_name="theta2_hat", unit="rad",
                                       name="lqg_scheduled",
                                       estimates={beta: "beta", phi: "phi"})

    def _law(self, arm: FlexibleArm) -> LTIController:
        return cached_view(self, arm, lambda: self.lti(arm))

    def initial_state(self, arm: FlexibleArm, x0: np.ndarray) -> np.ndarray:
        self.controllers[0]._check(arm)
        return self._law(arm).initial_state(arm, x0)  # from the encoders, pose-free

    def output(self, arm, t, xc, x, ref):
        return self._law(arm).output(arm, t, xc, x, ref)

    def derivative(self, arm, t, xc, x, ref, tau):
        return self._law(arm).derivative(arm, t, xc, x, ref, tau)

    def update(self, arm, t, xc, x, ref, tau):
        return self._law(arm).update(arm, t, xc, x, ref, tau)

    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """Compiled form: its state-space law's (:meth:`lti`)."""
        if arm.g != 0.0:
            return None
        return self._law(arm).compiled_law(arm)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ScheduledLQGController) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: the grid's regulator gains, the schedule and every design."""
        states = self.controllers[0].observer.states
        gains = {f"K_{j}": named_matrix(c.K, INPUT_NAMES, states)
                 for j, c in enumerate(self.controllers)}
        designs = []
        for c in self.controllers:
            d = c.to_dict()
            d.pop("gains")  # K is in this description's gains, once
            designs.append(d)
        return {"kind": self.kind, "sample_time": self.sample_time, "gains": gains,
                "estimator": {"schedule": {
                    "variable": "theta2_hat", "unit": "rad",
                    "points": [float(p) for p in self.points],
                    "interpolation": "every matrix linear in the estimate's beta - phi, "
                                     "clamped to the end designs"},
                    "designs": designs}}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScheduledLQGController:
        """Inverse of :meth:`to_dict`; malformed input raises ParameterError."""
        if not isinstance(data, dict) or data.get("kind", cls.kind) != cls.kind:
            raise ParameterError(f"a scheduled LQG description is a mapping of kind {cls.kind!r}")
        unknown = set(data) - {"kind", "sample_time", "gains", "estimator"}
        if unknown:
            raise ParameterError(f"scheduled LQG description has unknown key(s) "
                                 f"{', '.join(sorted(unknown))}")
        est = data.get("estimator")
        if not isinstance(est, dict) or set(est) != {"schedule", "designs"}:
            raise ParameterError("scheduled LQG estimator must hold schedule and designs")
        sched = est["schedule"]
        if not isinstance(sched, dict) or "points" not in sched:
            raise ParameterError("scheduled LQG estimator lacks schedule.points")
        points = schedule_grid(sched["points"])
        designs, gains = est["designs"], data.get("gains")
        names = [f"K_{j}" for j in range(points.size)]
        if not isinstance(designs, list) or len(designs) != points.size:
            raise ParameterError(f"scheduled LQG needs {points.size} designs, one per point")
        if not isinstance(gains, dict) or set(gains) != set(names):
            raise ParameterError(f"scheduled LQG gains must be {', '.join(names)}")
        cs = []
        for name, d in zip(names, designs):
            if not isinstance(d, dict):
                raise ParameterError("each scheduled LQG design must be a mapping")
            cs.append(LQGController.from_dict({**d, "gains": {"K": gains[name]}}))
        if any(c.sample_time != data.get("sample_time") for c in cs):
            raise ParameterError("sample_time differs from the grid designs'")
        return cls(points=points, controllers=tuple(cs))


def design_scheduled_lqg(
    arm: FlexibleArm,
    weights: LQRWeights | None = None,
    schedule: Sequence[float] | np.ndarray = (),
    *,
    sensors: Any = None,
    sample_time: float | None = None,
    Qn: float | np.ndarray | None = None,
    Rn: np.ndarray | None = None,
    form: str = "current",
) -> ScheduledLQGController:
    """LQG designs (LQR plus Kalman estimator of the encoders) on a grid of joint-2 angles.

    Parameters
    ----------
    arm : FlexibleArm
    weights : LQRWeights, optional
        LQR weights, the same at every grid pose.
    schedule : array_like, shape (G,)
        Joint-2 angles ``beta - phi`` in rad, strictly increasing, G >= 2.
    sensors : Sensors, optional
        The encoders (``phi``, ``gamma`` without noise by default).
    sample_time : float, optional
        Sample time in s of a digital design.
    Qn : float or ndarray, optional
        Kalman process noise (see :func:`flexctl.design_lqg`).
    Rn : ndarray, optional
        Kalman measurement noise (see :func:`flexctl.design_lqg`); by default the sensors'.
    form : {"current", "predictor"}
        Sampled estimator form.

    Returns
    -------
    ScheduledLQGController
    """
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"a scheduled design needs a FlexibleArm; got {type(arm).__name__}")
    _check_horizontal(arm)
    points = schedule_grid(schedule)
    out = []
    for th in points:
        sys = linearize(arm, 0.0, float(th), outputs=DESIGN_OUTPUTS + ("gamma",))
        try:
            lqr = design_lqr_at_pose(sys, weights, sample_time=sample_time)
            out.append(design_lqg(sys, lqr, sensors=sensors, sample_time=sample_time, Qn=Qn,
                                  Rn=Rn, form=form))
        except DesignError as exc:
            raise DesignError(f"LQG design at theta2 = {th:g} rad failed: {exc}") from exc
    return ScheduledLQGController(points=points, controllers=tuple(out))
