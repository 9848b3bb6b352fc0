r"""Linear-quadratic regulators on the linear model of the arm about a pose.

The design minimises

.. math:: J = \int_0^\infty x^T Q x + \tau^T R \tau + 2 x^T N \tau \; dt

with :func:`control.lqr` or, for a digital controller, :func:`control.dlqr` on
the zero-order-hold discretisation :func:`control.c2d`, with the weights applied
per sample or the cost integrated over each sample (:func:`sampled_weights`).
:class:`LQRWeights` builds ``Q`` and ``R`` from quantities a user can judge
(Bryson's rule: each weight is the size of an acceptable error), and accepts
full matrices instead.

The resulting :class:`LQRController` tracks a maneuver with state feedback
on the error from a reference state (reference angles and rates, zero
deflection), optionally with a rigid-body computed-torque feedforward and
integral action on the joint angles:

.. math:: \tau = u_0 + \tau_{ff}(t) - K (x - x_{ref}(t)) - K_i z, \qquad
          \dot z = \theta - \theta_{ref}.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import control as ct
import numpy as np
import scipy.linalg

from ..errors import DesignError, ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import INPUT_NAMES
from ..model.parameters import check_positive
from ..sim.controllers import Controller, Reference, check_sample_time, reference_state
from ..sim.linear import CompiledLaw, gravity_state
from .lti import TRACKED, LTIController, cached_view, reference_selection
from .riccati import check_detectable, solve_riccati
from .signals import (
    FEEDFORWARDS,
    named_matrix,
    read_named_matrix,
    reference_feedforward,
    rigid_feedforward,
    rigid_feedforward_constants,
)

if TYPE_CHECKING:  # pragma: no cover
    from ..model.linearization import OperatingPoint

__all__ = [
    "LQRWeights",
    "LQRDesign",
    "LQRController",
    "design_lqr_at_pose",
    "DELAY_STATES",
    "INTEGRAL_STATES",
    "sampled_weights",
    "COSTS",
    "FEEDFORWARDS",
    "TRACKING_TIME",
    "DESIGN_OUTPUTS",
    "named_matrix",
    "read_named_matrix",
    "reference_feedforward",
    "rigid_feedforward",
    "rigid_feedforward_constants",
]

#: How a sampled design weights the state and torque (``design_lqr(..., cost=...)``).
COSTS = ("per-sample", "sampled")
#: Outputs of the linear model built by :func:`~flexctl.design_lqr` from an arm.
DESIGN_OUTPUTS = ("phi", "beta", "tip_x", "tip_y", "tip_deflection")
INTEGRAL_STATES = ("int_phi", "int_beta")
#: The torque computed at the last sample and applied during the coming one (delay = 1), N m.
DELAY_STATES = ("tau1_pending", "tau2_pending")
#: Default anti-windup tracking time of a continuous LQR with integral action, in s.
TRACKING_TIME = 0.01


def _timing(sample_time: float | None) -> str:
    return "continuous" if sample_time is None else f"sample_time={sample_time:g} s"


def _slowest(poles: np.ndarray, sample_time: float | None) -> str:
    """The slowest closed-loop pole as frequency and damping, for a repr."""
    p = np.asarray(poles, dtype=complex)
    if p.size == 0:
        return "no poles"
    s = p if sample_time is None else np.log(np.where(p == 0, 1e-300, p)) / sample_time
    k = int(np.argmin(np.abs(s)))
    wn = abs(s[k])
    zeta = -s[k].real / wn if wn > 0 else 1.0
    return f"slowest pole {wn / (2 * np.pi):.3g} Hz, damping {zeta:.3g}"


def _opt_positive(name: str, v: Any) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)):
        raise ParameterError(f"{name} must be a positive number or None; got {v!r:.60}")
    try:
        v = float(v)
        weight = 1.0 / v**2  # Bryson's weight must be a usable float too
    except (OverflowError, ZeroDivisionError):
        weight = 0.0
    if not (np.isfinite(v) and v > 0 and np.isfinite(weight) and weight > 0):
        raise ParameterError(f"{name} must be a positive number whose 1/{name}^2 is a finite "
                             f"float (about 1e-150 to 1e150) or None; got {v!r}")
    return v


def _opt_matrix(name: str, v: Any, square: bool = True) -> np.ndarray | None:
    if v is None:
        return None
    try:
        M = np.array(v, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ParameterError(f"{name} must be a matrix of numbers; got {v!r:.60}") from exc
    if M.ndim != 2 or (square and M.shape[0] != M.shape[1]):
        raise ParameterError(f"{name} must be a {'square ' if square else ''}matrix; got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ParameterError(f"{name} must be finite")
    M.flags.writeable = False
    return M


@dataclass(frozen=True, eq=False)
class LQRWeights:
    """LQR weights by Bryson's rule, or full matrices.

    Each preset is the size of an acceptable excursion of a signal group; its
    weight is ``1 / value**2`` on every signal of the group. ``None`` leaves
    the group unweighted.

    Parameters
    ----------
    tip_error : float or None
        Acceptable tip position error in m (on ``tip_x`` and ``tip_y``).
    joint_angle : float or None
        Acceptable joint angle error in rad (on ``phi`` and ``beta``). Needed
        for a stable design: the tip position alone leaves one combination
        of the joint angles free.
    deflection : float or None
        Acceptable link deflection in m (every ``U1_i`` and ``U2_j``).
    joint_rate : float or None
        Acceptable joint rate error in rad/s (``dphi``, ``dbeta``).
    deflection_rate : float or None
        Acceptable deflection rate in m/s (every ``dU1_i``, ``dU2_j``).
    torque : float
        Acceptable torque in N m (``R = I / torque**2``).
    integral : float
        Acceptable integrated joint angle error in rad s (used with integral action).
    Q, R, N : ndarray, optional
        Full matrices overriding the presets: ``Q`` (n_s, n_s) with n_s the
        design's state count (n_x, plus 2 with integral action), ``R`` (2, 2),
        ``N`` (n_s, 2).

    Examples
    --------
    Bryson's rule: 1 cm of tip error and 0.05 N m of torque are equally costly.

    >>> w = flexctl.LQRWeights(tip_error=0.01, torque=0.05)
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> design = flexctl.design_lqr(arm, w)
    >>> print(np.diag(design.R).round(1), design.Q.shape)   # 1 / 0.05**2 per torque
    [400. 400.] (12, 12)
    """

    tip_error: float | None = 0.01
    joint_angle: float | None = 0.1
    deflection: float | None = 0.01
    joint_rate: float | None = 1.0
    deflection_rate: float | None = None
    torque: float = 0.05
    integral: float = 0.01
    Q: np.ndarray | None = None
    R: np.ndarray | None = None
    N: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("tip_error", "joint_angle", "deflection", "joint_rate", "deflection_rate"):
            object.__setattr__(self, name, _opt_positive(name, getattr(self, name)))
        for name in ("torque", "integral"):
            v = _opt_positive(name, getattr(self, name))
            if v is None:
                raise ParameterError(f"{name} must be a positive number; got None")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "Q", _opt_matrix("Q", self.Q))
        object.__setattr__(self, "R", _opt_matrix("R", self.R))
        object.__setattr__(self, "N", _opt_matrix("N", self.N, square=False))
        if self.R is not None and self.R.shape != (2, 2):
            raise ParameterError(f"R must be (2, 2); got {self.R.shape}")

    def __repr__(self) -> str:
        parts = [f"{f}={getattr(self, f)!r}" for f in
                 ("tip_error", "joint_angle", "deflection", "joint_rate", "deflection_rate",
                  "torque", "integral") if getattr(self, f) is not None]
        parts += [f"{f}=<{getattr(self, f).shape[0]}x{getattr(self, f).shape[1]} matrix>"
                  for f in ("Q", "R", "N") if getattr(self, f) is not None]
        return f"LQRWeights({', '.join(parts)})"

    def matrices(self, sys: ct.StateSpace, *, integral: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Q, R, N)`` for a named linear model of the arm.

        Parameters
        ----------
        sys : control.StateSpace
            States named like ``arm.state_names``; ``tip_error`` needs the
            outputs ``tip_x`` and ``tip_y``.
        integral : bool
            Append the two integrator states ``int_phi``, ``int_beta``.
        """
        states = list(sys.state_labels)
        n = len(states) + (2 if integral else 0)
        if self.Q is not None:
            Q = np.array(self.Q)
            if Q.shape != (n, n):
                raise ParameterError(f"Q must be ({n}, {n}); got {Q.shape}")
        else:
            Q = np.zeros((n, n))
            groups = {
                "joint_angle": [s for s in states if s in ("phi", "beta")],
                "deflection": [s for s in states if s.startswith(("U1_", "U2_"))],
                "joint_rate": [s for s in states if s in ("dphi", "dbeta")],
                "deflection_rate": [s for s in states if s.startswith(("dU1_", "dU2_"))],
            }
            for name, members in groups.items():
                w = getattr(self, name)
                if w is not None:
                    for s in members:
                        k = states.index(s)
                        Q[k, k] += 1.0 / w**2  # Bryson: 1 / (acceptable value)^2
            if self.tip_error is not None:
                outs = list(sys.output_labels)
                if not {"tip_x", "tip_y"} <= set(outs):
                    raise ParameterError("tip_error needs a model with outputs tip_x and tip_y")
                C = np.asarray(sys.C)[[outs.index("tip_x"), outs.index("tip_y")]]
                Q[: len(states), : len(states)] += C.T @ C / self.tip_error**2
            if integral:
                Q[-2:, -2:] += np.eye(2) / self.integral**2
        R = np.eye(2) / self.torque**2 if self.R is None else np.array(self.R)
        N = np.zeros((n, 2)) if self.N is None else np.array(self.N)
        if N.shape != (n, 2):
            raise ParameterError(f"N must be ({n}, 2); got {N.shape}")
        return Q, R, N

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (presets in SI units, matrices as nested lists or None)."""
        out: dict[str, Any] = {"type": "LQRWeights"}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LQRWeights:
        """Inverse of :meth:`to_dict`; unknown keys raise ParameterError."""
        if not isinstance(data, dict):
            raise ParameterError(f"LQR weights must be a mapping; got {type(data).__name__}")
        data = {k: v for k, v in data.items() if k != "type"}
        unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ParameterError(f"LQR weights have unknown key(s) {', '.join(sorted(unknown))}")
        return cls(**data)


def _augment_delay(sys: ct.StateSpace) -> ct.StateSpace:
    """Append the pending torque ``w``: ``x+ = A x + B w``, ``w+ = u`` (one-sample delay)."""
    n = sys.nstates
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    Aa = np.zeros((n + 2, n + 2))
    Aa[:n, :n], Aa[:n, n:] = A, B
    Ba = np.vstack((np.zeros((n, 2)), np.eye(2)))
    states = list(sys.state_labels) + list(DELAY_STATES)
    return ct.ss(Aa, Ba, np.eye(n + 2), 0, dt=sys.dt, states=states,
                 inputs=list(sys.input_labels), outputs=states, name="lqr_design")


def _augment_integral(sys: ct.StateSpace, dt: float | None) -> ct.StateSpace:
    """Append ``z = int (phi, beta) dt`` (continuous) or ``z+ = z + Ts theta`` (sampled)."""
    states = list(sys.state_labels)
    for s in ("phi", "beta"):
        if s not in states:
            raise ParameterError(f"integral action needs a state named {s!r}")
    n = len(states)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    Ct = np.zeros((2, n))
    Ct[0, states.index("phi")] = Ct[1, states.index("beta")] = 1.0
    Aa = np.zeros((n + 2, n + 2))
    Aa[:n, :n] = A
    Aa[n:, :n] = Ct if dt is None else dt * Ct
    if dt is not None:
        Aa[n:, n:] = np.eye(2)
    Ba = np.vstack((B, np.zeros((2, 2))))
    Ca = np.eye(n + 2)
    return ct.ss(Aa, Ba, Ca, 0, dt=0 if dt is None else dt, states=states + list(INTEGRAL_STATES),
                 inputs=list(sys.input_labels), outputs=states + list(INTEGRAL_STATES),
                 name="lqr_design")


@dataclass(frozen=True, eq=False)
class LQRDesign:
    """Result of :func:`~flexctl.design_lqr`.

    Attributes
    ----------
    K : ndarray, shape (2, n_x)
        State-feedback gain on the plant states ``state_labels`` (N m per SI unit).
    Ki : ndarray, shape (2, 2) or None
        Gain on the integrator states ``int_phi``, ``int_beta`` (N m/(rad s)).
    S : ndarray
        Solution of the Riccati equation (design states).
    poles : ndarray
        Closed-loop poles of the design model (rad/s, or z-plane when sampled).
    Q, R, N : ndarray
        The weights of the cost (continuous; applied per sample as given when
        ``cost == "per-sample"``).
    state_labels : tuple of str
    sample_time : float or None
        Sample time in s (``None``: continuous design).
    operating_point : OperatingPoint or None
    weights : LQRWeights
    model : control.StateSpace
        The (augmented, possibly discretised) design model.
    Kw : ndarray, shape (2, 2) or None
        With a computation delay: gain on the pending torque (the torque
        computed at the last sample, applied during the coming one), N m/N m.
    delay : int
        Computation delay in samples the design accounts for (0 or 1).
    linear_model : control.StateSpace or None
        The continuous linear model the design was made on (what :attr:`analysis` uses).
    cost : {"per-sample", "sampled"}
        How a sampled design weighted the signals (see :func:`~flexctl.design_lqr`).
    discrete_weights : (Qd, Rd, Nd) or None
        The per-sample weights the discrete Riccati equation was solved with
        (``None`` for a continuous design).
    """

    K: np.ndarray
    Ki: np.ndarray | None
    S: np.ndarray
    poles: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    N: np.ndarray
    state_labels: tuple[str, ...]
    sample_time: float | None
    operating_point: OperatingPoint | None
    weights: LQRWeights
    model: ct.StateSpace
    Kw: np.ndarray | None = None
    delay: int = 0
    linear_model: ct.StateSpace | None = None
    cost: str = "per-sample"
    discrete_weights: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def analysis(self):
        """:func:`flexctl.analyze` of this design on its linear model (computed once).

        Its :attr:`~flexctl.LoopAnalysis.verdict` is the stability gate of the design: the
        closed loop at the design pose, its least-damped mode and input sensitivity peak.
        """
        cached = self.__dict__.get("_analysis")
        if cached is None:
            from .analysis import analyze

            if self.linear_model is None:
                raise ParameterError("this LQRDesign has no linear model to analyse")
            cached = analyze(self.linear_model, self.controller())
            self.__dict__["_analysis"] = cached
        return cached

    def __repr__(self) -> str:
        integ = ("" if self.Ki is None else " + 2 integrators") + (
            "" if self.Kw is None else ", one-sample delay")
        return (f"LQRDesign({len(self.state_labels)} states{integ}, "
                f"{_timing(self.sample_time)}, {_slowest(self.poles, self.sample_time)}, "
                f"{self.weights!r})")

    @property
    def K_full(self) -> np.ndarray:
        """Gain on all design states (plant, integrators, pending torque), shape (2, n_s)."""
        return np.hstack([self.K] + [M for M in (self.Ki, self.Kw) if M is not None])

    def closed_loop(self) -> ct.StateSpace:
        """Closed loop ``A - B K`` of the design model.

        Inputs are torque disturbances ``tau1_dist``, ``tau2_dist`` (N m) added
        to the feedback; outputs are the design states.
        """
        A, B = np.asarray(self.model.A), np.asarray(self.model.B)
        states = list(self.model.state_labels)
        return ct.ss(A - B @ self.K_full, B, np.eye(len(states)), 0, dt=self.model.dt,
                     states=states, inputs=["tau1_dist", "tau2_dist"], outputs=states,
                     name="lqr_closed_loop")

    def controller(self, *, feedforward: str = "none",
                   target: tuple[float, float] | None = None, antiwindup: bool = True,
                   tracking_time: float | None = None) -> LQRController:
        """The :class:`LQRController` of this design (see its parameters)."""
        u0 = np.zeros(2) if self.operating_point is None else self.operating_point.u0
        return LQRController(K=self.K, Ki=self.Ki, state_labels=self.state_labels,
                             sample_time=self.sample_time, feedforward=feedforward,
                             target=target, u0=u0, operating_point=self.operating_point,
                             weights=self.weights, Kw=self.Kw, antiwindup=antiwindup,
                             tracking_time=tracking_time)


def sampled_weights(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    N: np.ndarray,
    sample_time: float,
    *,
    held_states: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Weights of the continuous LQR cost integrated over one zero-order-hold sample.

    For :math:`\dot x = A x + B u` with ``u`` (and ``held_states`` further
    states ``z``, such as a forward-Euler integrator) constant over the sample,

    .. math:: \int_0^T \begin{bmatrix} x \\ z \\ u \end{bmatrix}^T
              \begin{bmatrix} Q & N \\ N^T & R \end{bmatrix}
              \begin{bmatrix} x \\ z \\ u \end{bmatrix} dt
              = \begin{bmatrix} x_k \\ z_k \\ u_k \end{bmatrix}^T
              \begin{bmatrix} Q_d & N_d \\ N_d^T & R_d \end{bmatrix}
              \begin{bmatrix} x_k \\ z_k \\ u_k \end{bmatrix}

    exactly, computed by Van Loan's method: with
    :math:`F = \begin{bmatrix} A & 0 & B \\ 0 & 0 & 0 \\ 0 & 0 & 0\end{bmatrix}` and
    :math:`W` the weight above, :math:`\exp\left(\begin{bmatrix} -F^T & W \\ 0 & F
    \end{bmatrix} T\right) = \begin{bmatrix} \cdot & G \\ 0 & e^{F T}\end{bmatrix}`
    and :math:`W_d = e^{F T\,T} G` (Van Loan 1978, Franklin, Powell and Workman, *Digital
    Control of Dynamic Systems*, sec. 9.4).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
        The continuous plant.
    Q : ndarray, shape (n + h, n + h)
        State weight (plant states, then the ``h = held_states`` held states).
    R : ndarray, shape (m, m)
    N : ndarray, shape (n + h, m)
    sample_time : float
        ``T`` in s.
    held_states : int
        Number of design states held constant over the sample.

    Returns
    -------
    Qd, Rd, Nd : ndarray
        The per-sample weights of the same shapes, for :func:`control.dlqr`.
    """
    T = check_positive("sample_time", sample_time)
    A, B = np.asarray(A, float), np.asarray(B, float)
    n, m = B.shape
    ns = n + held_states
    Q, R, N = (np.asarray(M, float) for M in (Q, R, N))
    if Q.shape != (ns, ns) or R.shape != (m, m) or N.shape != (ns, m):
        raise ParameterError(f"Q, R, N must be ({ns}, {ns}), ({m}, {m}), ({ns}, {m}); got "
                             f"{Q.shape}, {R.shape}, {N.shape}")
    k = ns + m
    F = np.zeros((k, k))
    F[:n, :n], F[:n, ns:] = A, B
    W = np.block([[Q, N], [N.T, R]])
    H = np.zeros((2 * k, 2 * k))
    H[:k, :k], H[:k, k:], H[k:, k:] = -F.T, W, F  # Van Loan: [[-F', W], [0, F]] T
    E = scipy.linalg.expm(H * T)
    Wd = E[k:, k:].T @ E[:k, k:]  # int_0^T e^{F's} W e^{Fs} ds
    Wd = 0.5 * (Wd + Wd.T)
    return Wd[:ns, :ns], Wd[ns:, ns:], Wd[:ns, ns:]


def design_lqr_at_pose(
    model: FlexibleArm | ct.StateSpace,
    weights: LQRWeights | None = None,
    *,
    pose: tuple[float, float] = (0.0, 0.0),
    sample_time: float | None = None,
    integral: bool = False,
    delay: int = 0,
    cost: str = "per-sample",
) -> LQRDesign:
    """:func:`flexctl.design_lqr` at one pose (no ``schedule``), which documents it."""
    if weights is None:
        weights = LQRWeights()
    if not isinstance(weights, LQRWeights):
        raise ParameterError(f"weights must be LQRWeights; got {type(weights).__name__}")
    dt = check_sample_time(sample_time)
    if isinstance(model, FlexibleArm):
        from ..model.linearization import linearize

        sys = linearize(model, *pose, outputs=DESIGN_OUTPUTS)
    elif isinstance(model, ct.StateSpace):
        sys = model
        if not ct.isctime(sys, strict=True):
            raise ParameterError("model must be a continuous-time StateSpace (give sample_time "
                                 "to design a digital controller)")
    else:
        raise ParameterError(f"model must be a FlexibleArm or control.StateSpace; "
                             f"got {type(model).__name__}")
    if sys.ninputs != 2:
        raise ParameterError(f"model must have 2 inputs (tau1, tau2); got {sys.ninputs}")
    if isinstance(delay, bool) or delay not in (0, 1):
        raise ParameterError(f"delay must be 0 or 1 (samples); got {delay!r}")
    if delay and dt is None:
        raise ParameterError("a computation delay needs a sampled design: give sample_time")
    if cost not in COSTS:
        raise ParameterError(f"cost must be one of {COSTS}; got {cost!r}")
    if delay and cost == "sampled":
        raise ParameterError("cost='sampled' is not available with a computation delay; use "
                             "cost='per-sample'")
    Q, R, N = weights.matrices(sys, integral=integral)
    plant = sys if dt is None else ct.c2d(sys, dt, method="zoh")
    if integral:
        plant = _augment_integral(plant, dt)
    if delay:
        plant = _augment_delay(plant)
        Q = np.pad(Q, ((0, 2), (0, 2)))
        N = np.pad(N, ((0, 2), (0, 0)))
    Qu, Ru, Nu = Q, R, N  # the weights the Riccati equation sees
    if dt is not None and cost == "sampled":
        # the integrator z of a sampled design is held over the sample (forward Euler)
        Qu, Ru, Nu = sampled_weights(sys.A, sys.B, Q, R, N, dt,
                                     held_states=2 if integral else 0)
    # PBH on (A, Q^1/2) before the solver, which may fail or return a pole 1e-6 from the axis
    check_detectable(plant.A, plant.B, Qu, Ru, Nu, state_labels=plant.state_labels,
                     sample_time=dt)
    try:
        K, S, E = solve_riccati(plant, Qu, Ru, Nu)
    except (ValueError, np.linalg.LinAlgError, ct.ControlArgument) as exc:
        raise DesignError(f"LQR design failed ({exc}); check that every mode is weighted "
                          "(e.g. joint_angle) and R > 0") from exc
    E = np.asarray(E)
    stable = np.all(np.abs(E) < 1.0) if dt is not None else np.all(E.real < 0.0)
    if not stable:
        worst = np.max(np.abs(E)) if dt is not None else np.max(E.real)
        raise DesignError(f"LQR closed loop of the design model is not stable (worst pole "
                          f"{'|z|' if dt is not None else 'Re s'} = {worst:.3g})")
    n = sys.nstates
    K = np.asarray(K)
    Kp, Ki = K[:, :n].copy(), (K[:, n:n + 2].copy() if integral else None)
    Kw = K[:, -2:].copy() if delay else None
    return LQRDesign(K=Kp, Ki=Ki, S=np.asarray(S), poles=E, Q=Q, R=R, N=N,
                     state_labels=tuple(sys.state_labels), sample_time=dt,
                     operating_point=getattr(sys, "operating_point", None), weights=weights,
                     model=plant, Kw=Kw, delay=int(delay), linear_model=sys,
                     cost=cost if dt is not None else "per-sample",
                     discrete_weights=None if dt is None else (Qu, Ru, Nu))


@dataclass(frozen=True, eq=False)
class LQRController(Controller):
    """State feedback on the error from a reference state, with options.

    .. math:: \\tau = u_0 + \\tau_{ff}(t) - K (x - x_{ref}(t)) - K_i z

    ``x_ref`` has the reference angles and rates and zero deflection. Under
    gravity ``x_ref`` is the static equilibrium of the reference pose (its
    deflection) and ``u_0`` that pose's holding torque, so the arm at rest in
    equilibrium stays there (:func:`flexctl.sim.controllers.reference_state`).

    Parameters
    ----------
    K : ndarray, shape (2, n_x)
        Gain on the plant state (ordered as ``state_labels``).
    Ki : ndarray, shape (2, 2), optional
        Gain on ``z``, the integral of ``(phi, beta) - (phi_ref, beta_ref)`` in rad s.
    state_labels : tuple of str
        Names of the states ``K`` acts on; must equal ``arm.state_names``.
    sample_time : float, optional
        Sample time in s (digital, zero-order hold); ``None`` for continuous.
    feedforward : {"none", "rigid"}
        ``"rigid"`` adds the computed torque of the rigid arm (zero
        deflection) along the reference: ``M ddtheta_ref + h``.
    target : (float, float), optional
        Fixed target pose (phi, beta) in rad; the maneuver is then ignored.
    u0 : ndarray, shape (2,)
        Torque at the operating point in N m (zero in the horizontal plane).
    operating_point : OperatingPoint, optional
        Where the design model was linearised; carried into gains files
        (not part of the law, so not compared by ``==``).
    weights : LQRWeights, optional
        The design weights; carried like ``operating_point``.
    Kw : ndarray, shape (2, 2), optional
        Sampled only: a one-sample computation delay designed for
        (:func:`~flexctl.design_lqr` with ``delay=1``). The torque computed at sample k,
        ``u0 + tau_ff - K e - Ki z - Kw (w - u0)`` with ``w`` the torque applied
        during the coming interval, is held pending and applied from sample
        k + 1 on. ``Kw = 0`` is the undesigned law run with the delay.
    antiwindup : bool
        With integral action: wind the integrator back when the applied torque
        differs from the command (a torque limit acted), by back-calculation
        (on by default; ``False`` integrates the angle error alone)::

            dz/dt = e + Ki^+ (tau_cmd - tau_applied) / T_t          (continuous)
            z[k+1] = z[k] + T e[k] + (T / T_t) Ki^+ (tau_cmd - tau_applied)

        ``Ki^+`` the pseudo-inverse of ``Ki``: the excess of the command over the
        applied torque decays with time constant ``T_t``. The applied torque is
        what :func:`flexctl.simulate` hands the controller after its
        ``torque_limit``, so the controller needs no copy of the limit.
    tracking_time : float, optional
        ``T_t`` in s. Default: the sample time of a sampled controller (the
        integrator is reset each sample so that the command equals the applied
        torque: conditioning), :data:`TRACKING_TIME` for a continuous one.
    """

    K: np.ndarray
    Ki: np.ndarray | None = None
    state_labels: tuple[str, ...] = ()
    sample_time: float | None = None
    feedforward: str = "none"
    target: tuple[float, float] | None = None
    u0: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    operating_point: OperatingPoint | None = None
    weights: LQRWeights | None = None
    Kw: np.ndarray | None = None
    antiwindup: bool = True
    tracking_time: float | None = None
    kind = "lqr"

    def __post_init__(self) -> None:
        K = _opt_matrix("K", self.K, square=False)
        if K is None or K.shape[0] != 2:
            raise ParameterError(f"K must be (2, n_x); got {None if K is None else K.shape}")
        labels = tuple(self.state_labels)
        if len(labels) != K.shape[1] or not all(isinstance(s, str) for s in labels):
            raise ParameterError(f"state_labels must name the {K.shape[1]} columns of K; "
                                 f"got {len(labels)} names")
        Ki = _opt_matrix("Ki", self.Ki)
        if Ki is not None and Ki.shape != (2, 2):
            raise ParameterError(f"Ki must be (2, 2); got {Ki.shape}")
        Kw = _opt_matrix("Kw", self.Kw)
        if Kw is not None and Kw.shape != (2, 2):
            raise ParameterError(f"Kw must be (2, 2); got {Kw.shape}")
        if Kw is not None and self.sample_time is None:
            raise ParameterError("Kw (a computation delay) needs a sample_time")
        if self.feedforward not in FEEDFORWARDS:
            raise ParameterError(f"feedforward must be one of {FEEDFORWARDS}; "
                                 f"got {self.feedforward!r}")
        target = self.target
        if target is not None:
            target = tuple(float(v) for v in np.asarray(target, dtype=float).reshape(-1))
            if len(target) != 2 or not np.all(np.isfinite(target)):
                raise ParameterError(
                    f"target must be a finite pair (phi, beta); got {self.target!r}")
        u0 = np.array(self.u0, dtype=float).reshape(-1)
        if u0.shape != (2,) or not np.all(np.isfinite(u0)):
            raise ParameterError(f"u0 must be a finite pair; got {self.u0!r}")
        u0.flags.writeable = False
        if self.weights is not None and not isinstance(self.weights, LQRWeights):
            raise ParameterError(f"weights must be LQRWeights or None; got "
                                 f"{type(self.weights).__name__}")
        if not isinstance(self.antiwindup, (bool, np.bool_)):
            raise ParameterError(f"antiwindup must be True or False; got {self.antiwindup!r}")
        tracking = None if self.tracking_time is None else check_positive(
            "tracking_time", self.tracking_time)
        set_ = object.__setattr__
        set_(self, "antiwindup", bool(self.antiwindup))
        set_(self, "tracking_time", tracking)
        set_(self, "_Ki_pinv", None if Ki is None else np.linalg.pinv(Ki))
        set_(self, "K", K)
        set_(self, "Ki", Ki)
        set_(self, "Kw", Kw)
        set_(self, "state_labels", labels)
        set_(self, "sample_time", check_sample_time(self.sample_time))
        set_(self, "target", target)
        set_(self, "u0", u0)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, LQRController) and self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        integ = "no integral" if self.Ki is None else "integral action"
        target = "" if self.target is None else f", target={self.target}"
        return (f"LQRController(K {self.K.shape[0]}x{self.K.shape[1]}, {integ}, "
                f"{_timing(self.sample_time)}, feedforward={self.feedforward!r}{target})")

    __hash__ = None  # type: ignore[assignment]

    # ------------------------------------------------------------- control law
    def _check_arm(self, arm: FlexibleArm) -> None:
        if tuple(arm.state_names) != self.state_labels:
            raise ParameterError(f"LQR gain has {len(self.state_labels)} states "
                                 f"{self.state_labels[:3]}...; the arm has {arm.n_x} "
                                 f"{arm.state_names[:3]}...")

    def _reference(self, arm: FlexibleArm, ref: Reference
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference state x_ref (n_x,), reference angles (2,) and torque u_ref (2,).

        ``u_ref`` is the design's ``u0``, or under gravity the holding torque of the reference.
        """
        th, dth = (np.asarray(self.target), None) if self.target is not None else ref[:2]
        if arm.g != 0.0:
            xr, ur = reference_state(arm, th, dth)
            return xr, th, ur
        if self.target is not None:
            return arm.pose_state(*self.target), th, self.u0
        return arm.pose_state(th[0], th[1], dth[0], dth[1]), th, self.u0

    @property
    def delay(self) -> int:
        """Computation delay in samples the law runs with (1 when ``Kw`` is set)."""
        return 0 if self.Kw is None else 1

    def initial_state(self, arm: FlexibleArm, x0: np.ndarray) -> np.ndarray:
        self._check_arm(arm)
        z = np.zeros(0 if self.Ki is None else 2)
        return z if self.Kw is None else np.concatenate((z, self.u0))  # w: nothing yet

    def _law(self, arm, xc, x, ref):
        xr, th, ur = self._reference(arm, ref)
        tau = ur - self.K @ (x - xr)
        if self.Ki is not None:
            tau = tau - self.Ki @ xc[:2]
        if self.feedforward == "rigid" and self.target is None:
            tau = tau + rigid_feedforward(arm, xr, ref[2])
        return tau

    def output(self, arm, t, xc, x, ref):
        if self.Kw is not None:
            return np.array(xc[-2:])  # the torque computed at the last sample
        return self._law(arm, xc, x, ref)

    def _angle_error(self, arm, x, ref):
        th = np.asarray(self.target) if self.target is not None else ref[0]
        return x[[arm.i_phi, arm.i_beta]] - th

    @property
    def effective_tracking_time(self) -> float:
        """``T_t`` of the anti-windup in s (see ``tracking_time``)."""
        if self.tracking_time is not None:
            return self.tracking_time
        return TRACKING_TIME if self.sample_time is None else self.sample_time

    def _wind_back(self, arm, t, xc, x, ref, tau) -> np.ndarray:
        """Ki^+ (tau_cmd - tau_applied) / T_t in rad: the back-calculation term."""
        if not self.antiwindup:
            return np.zeros(2)
        excess = self.torque_excess(arm, t, xc, x, ref, tau)
        return self._Ki_pinv @ excess / self.effective_tracking_time

    def derivative(self, arm, t, xc, x, ref, tau):
        if self.Ki is None:
            return np.zeros(0)
        # dz/dt = e + Ki^+ (tau_cmd - tau) / T_t
        return self._angle_error(arm, x, ref) + self._wind_back(arm, t, xc, x, ref, tau)

    def update(self, arm, t, xc, x, ref, tau):
        z = xc[:2] if self.Ki is not None else xc[:0]
        if self.Ki is not None:
            # z+ = z + Ts (e + Ki^+ (tau_cmd - tau) / T_t), tau_cmd the torque output now
            z = z + self.sample_time * (self._angle_error(arm, x, ref)
                                        + self._wind_back(arm, t, xc, x, ref, tau))
        if self.Kw is None:
            return z
        # u = u0 + ff - K e - Ki z - Kw (w - u0), w = tau the torque applied now
        u = self._law(arm, xc, x, ref) - self.Kw @ (np.asarray(tau, float) - self.u0)
        return np.concatenate((z, u))

    def state_feedback(self, arm: FlexibleArm) -> tuple[np.ndarray, np.ndarray] | None:
        if (self.Ki is not None or self.Kw is not None or self.feedforward != "none"
                or self.target is not None
                or np.any(self.u0) or tuple(arm.state_names) != self.state_labels):
            return None
        # x_ref = P @ (phi_ref, beta_ref, dphi_ref, dbeta_ref), so tau = K P r - K x
        P = np.zeros((arm.n_x, 4))
        P[arm.i_phi, 0] = P[arm.i_beta, 1] = 1.0
        P[arm.n_q + arm.i_phi, 2] = P[arm.n_q + arm.i_beta, 3] = 1.0
        return np.array(self.K), np.array(self.K) @ P

    @property
    def design_pose(self) -> tuple[float, float] | None:
        """(phi, beta) in rad of the fixed target this gain regulates to, if any."""
        return None if self.target is None else tuple(float(v) for v in self.target)

    def lti(self, arm: FlexibleArm | None = None) -> LTIController:
        """The law as a state-space law on named signals (:class:`flexctl.LTIController`).

        It reads the plant states by name (every state of ``state_labels``), the
        reference angles and rates, the computed torque (``feedforward="rigid"``), under
        gravity the gravity features, and with ``Kw`` the applied torque; its state is
        ``z`` (integral action) then ``w`` (the pending torque), as :meth:`initial_state`:

        * ``tau = L = u_ref - K (x - x_ref) - Ki z (+ tau_ff)``, or ``tau = w`` with ``Kw``,
          and then ``w+ = L - Kw (tau - u0)``;
        * ``dz/dt = (phi, beta) - theta_ref + W (tau_cmd - tau)`` (sampled: ``z+ = z + T
          (...)``), ``W = Ki^+ / T_t`` with anti-windup.

        Parameters
        ----------
        arm : FlexibleArm, optional
            Needed under gravity (the reference equilibrium's deflection and holding
            torque are the arm's); its states must be ``state_labels``.
        """
        if arm is not None:
            self._check_arm(arm)
        gravity = arm is not None and arm.g != 0.0
        names, n = self.state_labels, len(self.state_labels)
        P = reference_selection("the LQR gain's", names)  # x_ref = P (phi, beta, dphi, dbeta)
        ip, ib = names.index("phi"), names.index("beta")
        K, Z = np.asarray(self.K), np.zeros
        tracking = self.target is None
        ff = self.feedforward == "rigid" and tracking
        refs = [f"{s}_ref" for s in TRACKED] if tracking else []
        feats = (["tau1_ff", "tau2_ff"] if ff else []) + (
            ["tau1_hold", "tau2_hold", "g_cos_phi_ref", "g_cos_beta_ref"] if gravity and tracking
            else [])
        delayed, nz = self.Kw is not None, 0 if self.Ki is None else 2
        torques = ["tau1", "tau2"] if delayed else []
        inputs = list(names) + refs + feats + torques
        # the law L = l0 + Ly x + Lr r + Lf f - Ki z, on the inputs
        Ly, Lr = -K, K @ P if tracking else Z((2, 0))
        Lf = Z((2, 0))
        if ff:
            Lf = np.eye(2)
        if gravity and tracking:  # u_ref = (I 0) g(r), x_ref = P r + X_g g(r)
            Lf = np.hstack((Lf, np.hstack((np.eye(2), Z((2, 2)))) + K @ gravity_state(arm)))
            l0 = Z(2)
        elif tracking:
            l0 = np.asarray(self.u0, dtype=float)
        elif gravity:  # the target's equilibrium and its holding torque
            xt, _, ut = self._reference(arm, (None, None, None))
            l0 = ut + K @ xt
        else:
            l0 = np.asarray(self.u0, dtype=float) + K @ P @ np.r_[self.target, 0.0, 0.0]
        L_in = np.hstack((Ly, Lr, Lf, Z((2, len(torques)))))
        g = 1.0 if self.sample_time is None else self.sample_time
        k = nz + (2 if delayed else 0)
        A, B, C, D = Z((k, k)), Z((k, len(inputs))), Z((2, k)), Z((2, len(inputs)))
        b, W = Z(k), Z((k, 2))
        if nz:  # z: the angle error, wound back from the command's excess
            if self.sample_time is not None:
                A[:2, :2] = np.eye(2)
            B[0, ip] = B[1, ib] = g
            if tracking:
                B[0, n], B[1, n + 1] = -g, -g
            else:
                b[:2] = -g * np.asarray(self.target)
            if self.antiwindup:
                W[:2] = g * self._Ki_pinv / self.effective_tracking_time
        if delayed:  # tau = w; w+ = L - Kw (tau - u0)
            C[:, nz:] = np.eye(2)
            if nz:
                A[nz:, :nz] = -self.Ki
            B[nz:] = L_in
            B[nz:, -2:] = -self.Kw
            b[nz:] = l0
            d = Z(2)
        else:
            if nz:
                C[:, :nz] = -self.Ki
            D[:] = L_in
            d = l0
        sys = ct.ss(A, B, C, D, dt=0 if self.sample_time is None else self.sample_time,
                    inputs=inputs, outputs=["tau1", "tau2"],
                    states=list(INTEGRAL_STATES[:nz]) + (list(DELAY_STATES) if delayed else [])
                    or None)
        return LTIController(sys, u0=self.u0, output_offset=d, state_offset=b,
                             antiwindup=W if nz and self.antiwindup else None,
                             initial_offset=np.concatenate((Z(nz), self.u0)) if delayed else None,
                             pose=self.design_pose, name="lqr")

    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """The compiled form: :meth:`lti`'s (``None`` on an arm with other states)."""
        if tuple(arm.state_names) != self.state_labels:
            return None
        return cached_view(self, arm, lambda: self.lti(arm).compiled_law(arm))

    # ------------------------------------------------------------------- data
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: gains as named matrices, settings, sample time in s."""
        gains = {"K": named_matrix(self.K, INPUT_NAMES, self.state_labels)}
        if self.Ki is not None:
            gains["Ki"] = named_matrix(self.Ki, INPUT_NAMES, INTEGRAL_STATES)
        if self.Kw is not None:
            gains["Kw"] = named_matrix(self.Kw, INPUT_NAMES, DELAY_STATES)
        out = {"kind": self.kind, "sample_time": self.sample_time, "gains": gains,
               "feedforward": self.feedforward,
               "target": None if self.target is None else list(self.target),
               "u0": [float(v) for v in self.u0]}
        if self.Ki is not None:  # the anti-windup only exists with integral action
            out.update(antiwindup=self.antiwindup, tracking_time=self.tracking_time)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LQRController:
        """Inverse of :meth:`to_dict`; malformed input raises ParameterError."""
        if not isinstance(data, dict):
            raise ParameterError(f"LQR description must be a mapping; got {type(data).__name__}")
        if data.get("kind", "lqr") != "lqr":
            raise ParameterError(f"LQR description has kind {data.get('kind')!r}, expected 'lqr'")
        known = {"kind", "sample_time", "gains", "feedforward", "target", "u0", "antiwindup",
                 "tracking_time"}
        unknown = set(data) - known
        if unknown:
            raise ParameterError(f"LQR description has unknown key(s) {', '.join(sorted(unknown))}")
        gains = data.get("gains")
        if not isinstance(gains, dict) or "K" not in gains:
            raise ParameterError("LQR description lacks gains.K")
        extra = sorted(set(gains) - {"K", "Ki", "Kw"})
        if extra:
            raise ParameterError(f"LQR gains have unknown matrices {extra}")
        K, rows, cols = read_named_matrix("gains.K", gains["K"])
        if rows != INPUT_NAMES:
            raise ParameterError(f"gains.K rows must be {INPUT_NAMES}; got {rows}")
        Ki = None
        if "Ki" in gains:
            Ki, r2, c2 = read_named_matrix("gains.Ki", gains["Ki"])
            if r2 != INPUT_NAMES or c2 != INTEGRAL_STATES:
                raise ParameterError(f"gains.Ki must map {INTEGRAL_STATES} to {INPUT_NAMES}")
        Kw = None
        if "Kw" in gains:
            Kw, r3, c3 = read_named_matrix("gains.Kw", gains["Kw"])
            if r3 != INPUT_NAMES or c3 != DELAY_STATES:
                raise ParameterError(f"gains.Kw must map {DELAY_STATES} to {INPUT_NAMES}")
        return cls(K=K, Ki=Ki, Kw=Kw, state_labels=cols, sample_time=data.get("sample_time"),
                   feedforward=data.get("feedforward", "none"), target=data.get("target"),
                   u0=data.get("u0", [0.0, 0.0]), antiwindup=data.get("antiwindup", True),
                   tracking_time=data.get("tracking_time"))
