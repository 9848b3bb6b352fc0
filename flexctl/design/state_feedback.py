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
from ..sim.linear import N_GRAVITY, N_REF, CompiledLaw, gravity_state, rigid_arm_constants
from .laws import LinearLaw, check_states, pending_torque, state_names, static_law
from .riccati import check_detectable, solve_riccati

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
#: Feedforward options of :class:`LQRController`.
FEEDFORWARDS = ("none", "rigid")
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


def named_matrix(M: np.ndarray, rows: tuple[str, ...], cols: tuple[str, ...]) -> dict[str, Any]:
    """JSON-ready matrix with its signal names: ``{"rows", "cols", "data"}``."""
    M = np.asarray(M, dtype=float)
    return {"rows": list(rows), "cols": list(cols), "data": [[float(v) for v in r] for r in M]}


def read_named_matrix(name: str, d: Any) -> tuple[np.ndarray, tuple[str, ...], tuple[str, ...]]:
    """Inverse of :func:`named_matrix`, checking shape against the labels."""
    if not isinstance(d, dict) or set(d) != {"rows", "cols", "data"}:
        raise ParameterError(f"{name} must be a mapping with keys rows, cols, data; got {d!r:.80}")
    rows, cols = d["rows"], d["cols"]
    for part, labels in (("rows", rows), ("cols", cols)):
        if not isinstance(labels, list) or not all(isinstance(s, str) for s in labels):
            raise ParameterError(f"{name}.{part} must be a list of signal names")
    data = d["data"]
    ok = isinstance(data, list) and all(
        isinstance(r, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                    for v in r) for r in data)
    if not ok:
        raise ParameterError(f"{name}.data must be a list of rows of numbers")
    if len(data) != len(rows) or any(len(r) != len(cols) for r in data):
        shape = (len(data), len(data[0]) if data else 0)
        raise ParameterError(
            f"{name} must be ({len(rows)}, {len(cols)}) to match its rows and cols; got {shape}")
    M = np.array(data, dtype=float).reshape(len(rows), len(cols))
    if not np.all(np.isfinite(M)):
        raise ParameterError(f"{name} must be finite")
    return M, tuple(rows), tuple(cols)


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

    def linear_law(self, model) -> LinearLaw:
        """The law ``tau = -K x (- Ki z)`` for :func:`flexctl.analyze` on ``model`` (an arm
        or linear model whose states are the gain's)."""
        states = state_names(model)
        check_states("the LQR gain", self.state_labels, states)
        names = tuple(states)
        if self.Ki is None:
            law = static_law(-np.asarray(self.K), names, self.sample_time)
            return LinearLaw(law.A, law.By, law.Bu, law.C, law.Dy, pending_torque(self), law.dt,
                             names)
        Ct = np.zeros((2, len(names)))
        Ct[0, names.index("phi")] = Ct[1, names.index("beta")] = 1.0
        dt = self.sample_time
        # dz/dt = theta - theta_ref (z+ = z + T e), tau = -K x - Ki z
        A = np.zeros((2, 2)) if dt is None else np.eye(2)
        By = Ct if dt is None else dt * Ct
        return LinearLaw(A, By, np.zeros((2, 2)), -np.asarray(self.Ki), -np.asarray(self.K),
                         pending_torque(self), dt, names)

    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """Compiled form: ``tau = u0 + tau_ff - K (x - x_ref) - Ki z`` with its states.

        ``z`` the integral (with back-calculation from the applied torque) and, with
        ``Kw``, the pending torque ``w``. Under gravity ``x_ref`` and ``u0`` are the
        reference pose's equilibrium, linear in the gravity features g(r).
        """
        if tuple(arm.state_names) != self.state_labels:
            return None
        n = arm.n_x
        sel = np.zeros((2, n))  # (phi, beta) of the plant state
        sel[0, arm.i_phi] = sel[1, arm.i_beta] = 1.0
        P = np.zeros((n, N_REF))  # x_ref = P r (angles and rates, zero deflection)
        P[arm.i_phi, 0] = P[arm.i_beta, 1] = 1.0
        P[arm.n_q + arm.i_phi, 2] = P[arm.n_q + arm.i_beta, 3] = 1.0
        K = np.asarray(self.K)
        Lg = np.zeros((2, N_GRAVITY))
        if self.target is None:  # the law L = l0 + Lr r + Lg g(r) - K x (+ tau_ff) - Ki z
            Lr, l0, theta_r, theta_0 = K @ P, self.u0, P[[arm.i_phi, arm.i_beta]], np.zeros(2)
            if arm.g != 0.0:
                Lg = np.hstack((np.eye(2), np.zeros((2, 2)))) + K @ gravity_state(arm)
                l0 = np.zeros(2)
        else:
            xt, ut = self._reference(arm, (None, None, None))[::2]
            Lr, l0 = np.zeros((2, N_REF)), ut + K @ xt
            theta_r, theta_0 = np.zeros((2, N_REF)), np.asarray(self.target)
        ff = self.feedforward == "rigid" and self.target is None
        Ts, nz = self.sample_time, 0 if self.Ki is None else 2
        nc = nz + (0 if self.Kw is None else 2)
        Z = np.zeros
        Lc = Z((2, nc))
        Lc[:, :nz] = -self.Ki if nz else Z((2, 0))
        if nc == 0:
            return CompiledLaw(n_x=n, sample_time=Ts, Dx=-K, Dr=Lr, d0=l0, Dg=Lg,
                               feedforward=ff)
        g = 1.0 if Ts is None else Ts
        # z' (or (z+ - z) / Ts) = (phi, beta) - theta_ref + aw (tau_cmd - tau_applied)
        aw = (self._Ki_pinv / self.effective_tracking_time if nz and self.antiwindup
              else Z((2, 2)))
        Ac, Bx, Br, Bu, Bv = Z((nc, nc)), Z((nc, n)), Z((nc, N_REF)), Z((nc, 2)), Z((nc, 2))
        b0, Bf, Bg = Z(nc), Z((nc, 2)), Z((nc, N_GRAVITY))
        if nz:
            Ac[:2, :2] = Z((2, 2)) if Ts is None else np.eye(2)
            Bx[:2], Br[:2], b0[:2], Bu[:2] = g * sel, -g * theta_r, -g * theta_0, -g * aw
        if self.Kw is None:  # the command is the output v
            if nz:
                Bv[:2] = g * aw
            return CompiledLaw(n_x=n, n_c=nc, sample_time=Ts, Cc=Lc, Dx=-K, Dr=Lr, d0=l0,
                               Dg=Lg, Ac=Ac, Bx=Bx, Br=Br, Bu=Bu, Bv=Bv, b0=b0, feedforward=ff)
        # the command is the pending torque w (applied now); w+ = L - Kw (tau - u0)
        Ac[:nz, nz:] = g * aw
        Ac[nz:] = Lc
        Bx[nz:], Br[nz:], b0[nz:], Bu[nz:] = -K, Lr, l0 + self.Kw @ self.u0, -self.Kw
        Bg[nz:] = Lg
        if ff:
            Bf[nz:] = np.eye(2)
        Cc = Z((2, nc))
        Cc[:, nz:] = np.eye(2)
        return CompiledLaw(n_x=n, n_c=nc, sample_time=Ts, Cc=Cc, Ac=Ac, Bx=Bx, Br=Br, Bu=Bu,
                           b0=b0, Bf=Bf, Bg=Bg)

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


def rigid_feedforward(arm: FlexibleArm, x_ref: np.ndarray, ddtheta: np.ndarray) -> np.ndarray:
    """Computed torque (tau1, tau2) in N m of the rigid arm (zero deflection) along a reference.

    Solves the (beta, phi) rows of ``M(q) ddq + h(q, dq) = B_tau tau`` with the
    deflections held at zero.
    """
    nq = arm.n_q
    q, dq = x_ref[:nq], x_ref[nq:]
    dd = np.zeros(nq)
    dd[arm.i_phi], dd[arm.i_beta] = ddtheta[0], ddtheta[1]
    rows = [arm.i_beta, arm.i_phi]
    Qr = (arm.mass_matrix(q) @ dd + arm.velocity_terms(q, dq))[rows]
    return np.linalg.solve(arm.input_matrix[rows], Qr)


def reference_feedforward(arm: FlexibleArm, ref: Reference) -> np.ndarray:
    """The computed torque (tau1, tau2) in N m a law with ``feedforward="rigid"`` adds.

    :func:`rigid_feedforward` along the reference sample ``ref = (theta, dtheta,
    ddtheta)``: at the reference angles and rates with zero deflection, under gravity at
    the reference pose's static deflection (:func:`flexctl.sim.controllers.reference_state`),
    as :class:`LQRController` and :class:`flexctl.LTIController` run it and the compiled
    simulation evaluates it (:func:`flexctl.sim.loop.rigid_feedforward`).
    """
    th, dth, ddth = (np.asarray(v, dtype=float).reshape(2) for v in ref)
    if arm.g != 0.0:
        xr = reference_state(arm, th, dth)[0]
    else:
        xr = arm.pose_state(th[0], th[1], dth[0], dth[1])
    return rigid_feedforward(arm, xr, ddth)


def rigid_feedforward_constants(arm: FlexibleArm) -> dict[str, float]:
    r"""Constants of :func:`rigid_feedforward` in closed form.

    With the deflections at zero, the (beta, phi) rows of the arm's equations
    reduce to those of a rigid two-link arm in absolute angles, with
    ``d = beta - phi``:

    .. math::
        \tau_2 &= I_2 \ddot\beta + a \cos d \, \ddot\phi + a \sin d \, \dot\phi^2 \\
        \tau_1 &= \tau_2 + I_1 \ddot\phi + a \cos d \, \ddot\beta - a \sin d \, \dot\beta^2

    Returns
    -------
    dict
        ``I1 = J1 + sum M1 X1^2 + Gamma l1^2 + Jh2`` and ``I2 = J2 + sum M2 X2^2 + Jp``
        in kg m^2 (``Jh2``, ``Jp``: the joint-2 housing's and the payload's rotary
        inertias, which turn with link 1's and link 2's tip), ``a = l1 sum M2 X2`` in
        kg m^2.
    """
    return rigid_arm_constants(arm)
