r"""Linear observers and the LQG controller: LQR state feedback on estimated states.

The estimate comes from the hub encoders only (:class:`~flexctl.design.observers.Sensors`),
read from the true plant state inside the closed loop, with noise and
quantisation when configured. The control law tracks the maneuver in the
same form as the LQR,

.. math:: \tau = u_0 - K (\hat x - x_{ref}(t)),

with ``x_ref`` the reference angles and rates at zero deflection. Continuous
controllers integrate the observer (its state is ``xc``); sampled ones hold
the torque (ZOH) and update the estimate once per sample in the current
(filter) or predictor form. At a sample the encoders read the plant while
the previous torque is still applied, so ``gamma``'s feedthrough ``D`` uses
the previous torque and there is no algebraic loop.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import control as ct
import numpy as np

from ..errors import ParameterError, StabilityWarning
from ..model.parameters import check_positive
from ..sim.controllers import Controller, Reference, reference_state
from ..sim.linear import CompiledLaw, gravity_state
from .lti import TRACKED, LTIController, cached_view, reference_selection
from .observers import (
    check_observability,
    equilibrium_point,
    kalman_gain,
    luenberger_gain,
    select_outputs,
)
from .sensors import ENCODERS, Sensors
from .signals import FEEDFORWARDS, rigid_feedforward
from .state_feedback import DELAY_STATES, LQRDesign, named_matrix, read_named_matrix

if TYPE_CHECKING:  # pragma: no cover
    from ..model.arm import FlexibleArm

__all__ = ["LinearObserver", "design_observer", "LQGController", "design_lqg", "FORMS"]

#: Forms of a sampled estimator: filter (current) or one-step predictor.
FORMS = ("current", "predictor")


def checked_matrix(name: str, value: Any, shape: tuple[int, int]) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.ndim == 1 and shape[1] == 1:
        arr = arr[:, None]
    if arr.shape != shape:
        raise ParameterError(f"{name} must be {shape}; got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite")
    arr.setflags(write=False)
    return arr


def checked_vector(name: str, value: Any, n: int) -> np.ndarray:
    return checked_matrix(name, np.reshape(np.asarray(value, dtype=float), (-1, 1)), (n, 1))[:, 0]


def read_labelled(name: str, d: Any, rows, cols) -> np.ndarray:
    M, r, c = read_named_matrix(name, d)
    if r != tuple(rows) or c != tuple(cols):
        raise ParameterError(f"{name} maps {list(c)} to {list(r)}; expected {list(cols)} to "
                             f"{list(rows)}")
    return M


@dataclass(frozen=True, eq=False)
class LinearObserver:
    r"""A linear state estimator about an operating point, continuous or sampled.

    With deviations :math:`\tilde x = \hat x - x_0`, :math:`\tilde u = u - u_0`
    and the innovation :math:`e = y - y_0 - C \tilde x - D \tilde u`:

    - continuous: :math:`\dot{\hat x} = A \tilde x + B \tilde u + L e`;
    - sampled, current form: :math:`\hat x[k|k] = \hat x[k|k-1] + M e[k]`,
      then :math:`\hat x[k+1|k] = x_0 + A \tilde x[k|k] + B \tilde u[k]`;
    - sampled, predictor form: :math:`\hat x[k+1|k] = x_0 + A \tilde x[k|k-1]
      + B \tilde u[k] + L e[k]`, with ``L = A M``.

    Parameters
    ----------
    A, B, C, D : ndarray
        Model (discretised with ZOH when ``sample_time`` is set), shapes
        (n_x, n_x), (n_x, 2), (p, n_x), (p, 2).
    L : ndarray, shape (n_x, p)
        Continuous gain, or the discrete predictor gain.
    M : ndarray, shape (n_x, p), or None
        Discrete filter (current) gain; ``None`` when continuous.
    sample_time : float or None
        In s.
    states, inputs, outputs : tuple of str
        Signal names.
    x0, u0, y0 : ndarray
        Operating point: state, torque in N m, outputs.
    method : {"kalman", "luenberger"}
        How the gain was designed (informational).
    Qn, Rn : ndarray or None
        Noise intensities used by a Kalman design (informational).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    L: np.ndarray
    M: np.ndarray | None
    sample_time: float | None
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    x0: np.ndarray
    u0: np.ndarray
    y0: np.ndarray
    method: Literal["kalman", "luenberger"] = "kalman"
    Qn: np.ndarray | None = None
    Rn: np.ndarray | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in ("states", "inputs", "outputs"):
            set_(self, name, tuple(str(s) for s in getattr(self, name)))
        n, m, p = len(self.states), len(self.inputs), len(self.outputs)
        for name, shape in (("A", (n, n)), ("B", (n, m)), ("C", (p, n)), ("D", (p, m)),
                            ("L", (n, p))):
            set_(self, name, checked_matrix(name, getattr(self, name), shape))
        if self.M is not None:
            set_(self, "M", checked_matrix("M", self.M, (n, p)))
        set_(self, "sample_time", None if self.sample_time is None
             else check_positive("sample_time", self.sample_time))
        if (self.M is None) != (self.sample_time is None):
            raise ParameterError("M (filter gain) is required exactly when sample_time is set")
        for name, k in (("x0", n), ("u0", m), ("y0", p)):
            set_(self, name, checked_vector(name, getattr(self, name), k))
        if self.method not in ("kalman", "luenberger"):
            raise ParameterError(f"method must be 'kalman' or 'luenberger'; got {self.method!r}")
        for name in ("Qn", "Rn"):
            v = getattr(self, name)
            if v is not None:
                v = np.atleast_2d(np.asarray(v, dtype=float))
                set_(self, name, checked_matrix(name, v, v.shape))

    def __repr__(self) -> str:
        ts = "continuous" if self.sample_time is None else f"sample_time={self.sample_time:g} s"
        return (f"LinearObserver({self.method}, {len(self.states)} states, measures "
                f"{', '.join(self.outputs)}, {ts})")

    @property
    def poles(self) -> np.ndarray:
        """Estimator poles: eigenvalues of ``A - L C``."""
        return np.linalg.eigvals(self.A - self.L @ self.C)

    def innovation(self, x_hat: np.ndarray, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``e = (y - y0) - C (xhat - x0) - D (u - u0)``, shape (p,)."""
        return (y - self.y0) - self.C @ (x_hat - self.x0) - self.D @ (u - self.u0)

    def derivative(self, x_hat: np.ndarray, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Continuous observer: ``dxhat/dt = A (xhat - x0) + B (u - u0) + L e``."""
        return self.A @ (x_hat - self.x0) + self.B @ (u - self.u0) \
            + self.L @ self.innovation(x_hat, y, u)

    def correct(self, x_pred: np.ndarray, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Measurement update: ``xhat[k|k] = xhat[k|k-1] + M e[k]``."""
        return x_pred + self.M @ self.innovation(x_pred, y, u)

    def predict(self, x_filt: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Time update: ``xhat[k+1|k] = x0 + Ad (xhat[k|k] - x0) + Bd (u - u0)``."""
        return self.x0 + self.A @ (x_filt - self.x0) + self.B @ (u - self.u0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: every matrix with its row and column signal names."""
        s, i, o = self.states, self.inputs, self.outputs
        return {
            "method": self.method, "sample_time": self.sample_time,
            "states": list(s), "inputs": list(i), "outputs": list(o),
            "A": named_matrix(self.A, s, s), "B": named_matrix(self.B, s, i),
            "C": named_matrix(self.C, o, s), "D": named_matrix(self.D, o, i),
            "L": named_matrix(self.L, s, o),
            "M": None if self.M is None else named_matrix(self.M, s, o),
            "x0": self.x0.tolist(), "u0": self.u0.tolist(), "y0": self.y0.tolist(),
            "Qn": None if self.Qn is None else self.Qn.tolist(),
            "Rn": None if self.Rn is None else self.Rn.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LinearObserver:
        """Inverse of :meth:`to_dict`; missing, unknown or mismatched entries raise."""
        keys = {"method", "sample_time", "states", "inputs", "outputs", "A", "B", "C", "D",
                "L", "M", "x0", "u0", "y0", "Qn", "Rn"}
        if not isinstance(data, dict):
            raise ParameterError(f"observer must be a mapping; got {type(data).__name__}")
        if set(data) != keys:
            wrong = sorted(keys ^ set(data))
            raise ParameterError(f"observer description has missing/unknown key(s) {wrong}")
        s, i, o = data["states"], data["inputs"], data["outputs"]
        shapes = {"A": (s, s), "B": (s, i), "C": (o, s), "D": (o, i), "L": (s, o)}
        mats = {k: read_labelled(k, data[k], *rc) for k, rc in shapes.items()}
        M = None if data["M"] is None else read_labelled("M", data["M"], s, o)
        return cls(**mats, M=M, sample_time=data["sample_time"], states=s, inputs=i,
                   outputs=o, x0=data["x0"], u0=data["u0"], y0=data["y0"],
                   method=data["method"], Qn=data["Qn"], Rn=data["Rn"])


def design_observer(
    sys: ct.StateSpace,
    *,
    outputs: tuple[str, ...] = ENCODERS,
    method: Literal["kalman", "luenberger"] = "kalman",
    sample_time: float | None = None,
    Qn: np.ndarray | None = None,
    Rn: np.ndarray | None = None,
    G: np.ndarray | None = None,
    poles: np.ndarray | None = None,
    speed: float = 1.0,
    damping: float = 0.5,
    rigid_frequency: float | None = None,
    cutoff_frequency: float | None = None,
) -> LinearObserver:
    """Design a :class:`LinearObserver` from the hub outputs of a linear model.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous linear model (:func:`flexctl.model.linearization.linearize`) with at
        least ``outputs``; its ``operating_point`` gives ``x0``, ``u0``, ``y0``.
    outputs : tuple of str
        Measured outputs (e.g. :attr:`Sensors.outputs`); observability is
        checked first.
    method : {"kalman", "luenberger"}
        Steady-state Kalman gain (:func:`kalman_gain`, needs ``Qn``, ``Rn``)
        or pole placement (:func:`luenberger_gain` with ``poles`` or
        ``speed``, ``damping``; for a sampled observer the default poles map
        by ``z = exp(s dt)``).
    sample_time : float, optional
        Sampled observer on the ZOH model, in s.
    Qn, Rn, G : ndarray
        Noise model of :func:`kalman_gain`.
    poles, speed, damping, rigid_frequency, cutoff_frequency
        See :func:`flexctl.design.observers.luenberger_gain`: by default only the
        modes below 2.5 times the first flexible frequency get new poles.

    Returns
    -------
    LinearObserver

    Raises
    ------
    DesignError
        If the outputs leave a state unobservable or the design fails.
    """
    sub = select_outputs(sys, outputs)
    if ct.isdtime(sub, strict=True):
        raise ParameterError("sys must be continuous; pass sample_time for a sampled observer")
    check_observability(sub)
    x0, u0, y0 = equilibrium_point(sub)
    C, D = np.asarray(sub.C, float), np.asarray(sub.D, float)
    model = sub if sample_time is None else ct.c2d(sub, check_positive("sample_time",
                                                                      sample_time), "zoh")
    A, B = np.asarray(model.A, float), np.asarray(model.B, float)
    if method == "kalman":
        if Qn is None or Rn is None:
            raise ParameterError("a Kalman observer needs Qn and Rn")
        kg = kalman_gain(sub, Qn, Rn, sample_time=sample_time, G=G)
        L, M = kg.L, kg.M
        Qn, Rn = np.atleast_2d(Qn), np.atleast_2d(Rn)
    elif method == "luenberger":
        L = luenberger_gain(model, poles, speed=speed, damping=damping,
                            rigid_frequency=rigid_frequency, cutoff_frequency=cutoff_frequency)
        M = None if sample_time is None else np.linalg.solve(A, L)  # L = Ad M
    else:
        raise ParameterError(f"method must be 'kalman' or 'luenberger'; got {method!r}")
    return LinearObserver(A=A, B=B, C=C, D=D, L=L, M=M, sample_time=sample_time,
                          states=sub.state_labels, inputs=sub.input_labels,
                          outputs=sub.output_labels, x0=x0, u0=u0, y0=y0, method=method,
                          Qn=Qn if method == "kalman" else None,
                          Rn=Rn if method == "kalman" else None)




@dataclass(frozen=True, eq=False)
class LQGController(Controller):
    """LQR state feedback on the estimate of a :class:`LinearObserver`.

    Parameters
    ----------
    K : ndarray, shape (2, n_x)
        State-feedback gain in N m per state unit (``control.lqr`` /
        ``control.dlqr`` on the same model).
    observer : LinearObserver
        The estimator; its sample time is the controller's.
    sensors : Sensors
        What is measured (must match ``observer.outputs``), noise, quantisation.
    form : {"current", "predictor"}
        Sampled only: feed back ``xhat[k|k]`` (uses the measurement of the same
        sample) or ``xhat[k|k-1]`` (one sample older, more time to compute).
    x_hat0 : ndarray, shape (n_x,), optional
        Initial estimate. By default: the angles read by the encoders at rest
        (``phi``, ``beta = phi + gamma``), zero deflections and rates.
    weights : LQRWeights, optional
        The weights of the state-feedback design, carried into gains files
        (not part of the law, so not compared by ``==``).
    Kw : ndarray, shape (2, 2), optional
        Sampled only: a one-sample computation delay designed for (the
        ``Kw`` of :func:`~flexctl.design.lqr.design_lqr` with ``delay=1``). The
        torque computed at sample k, ``u0 - K (xhat - x_ref) - Kw (w - u0)``
        with ``w`` the torque applied during the coming interval, is applied
        from sample k + 1 on.
    feedforward : {"none", "rigid"}
        ``"rigid"`` adds the rigid arm's computed torque along the reference
        (:func:`~flexctl.design.state_feedback.rigid_feedforward`, as the LQR's
        ``feedforward="rigid"``): the loop then only corrects what the rigid model misses.
        It is outside the loop, so it changes no margin or certificate.

    Notes
    -----
    Internal state ``xc``: continuous, the estimate ``xhat`` (n_x,); sampled,
    ``(xhat[k|k-1], tau[k-1])`` (n_x + 2,), the torque still applied when the
    encoders are read, with a delay ``(xhat[k|k-1], w, tau[k-1])`` (n_x + 4,), ``w``
    the pending torque.
    """

    K: np.ndarray
    observer: LinearObserver
    sensors: Sensors = Sensors()
    form: Literal["current", "predictor"] = "current"
    x_hat0: np.ndarray | None = None
    weights: Any = None
    Kw: np.ndarray | None = None
    feedforward: str = "none"
    kind = "lqg"

    def __post_init__(self) -> None:
        if not isinstance(self.observer, LinearObserver):
            raise ParameterError(f"observer must be a LinearObserver; got "
                                 f"{type(self.observer).__name__}")
        if not isinstance(self.sensors, Sensors):
            raise ParameterError(f"sensors must be a Sensors; got {type(self.sensors).__name__}")
        obs = self.observer
        n = len(obs.states)
        object.__setattr__(self, "K", checked_matrix("K", self.K, (len(obs.inputs), n)))
        if self.sensors.outputs != obs.outputs:
            raise ParameterError(f"sensors measure {self.sensors.outputs} but the observer "
                                 f"expects {obs.outputs}")
        if self.form not in FORMS:
            raise ParameterError(f"form must be one of {FORMS}; got {self.form!r}")
        if self.x_hat0 is not None:
            object.__setattr__(self, "x_hat0", checked_vector("x_hat0", self.x_hat0, n))
        if self.Kw is not None:
            if obs.sample_time is None:
                raise ParameterError("Kw (a computation delay) needs a sampled estimator")
            object.__setattr__(self, "Kw", checked_matrix("Kw", self.Kw, (2, 2)))
        if self.feedforward not in FEEDFORWARDS:
            raise ParameterError(f"feedforward must be one of {FEEDFORWARDS}; got "
                                 f"{self.feedforward!r}")

    def __repr__(self) -> str:
        form = "" if self.sample_time is None else f", form={self.form!r}"
        ff = "" if self.feedforward == "none" else f", feedforward={self.feedforward!r}"
        return (f"LQGController(K {self.K.shape[0]}x{self.K.shape[1]}, {self.observer!r}"
                f"{form}, {self.sensors!r}{ff})")

    @property
    def sample_time(self) -> float | None:  # type: ignore[override]
        """Sample time in s (the observer's), or ``None`` for continuous."""
        return self.observer.sample_time

    @property
    def delay(self) -> int:
        """Computation delay in samples the law runs with (1 when ``Kw`` is set)."""
        return 0 if self.Kw is None else 1

    def _check(self, arm: FlexibleArm) -> None:
        if tuple(arm.state_names) != self.observer.states:
            raise ParameterError(f"LQG designed for states {self.observer.states[:3]}... "
                                 f"({len(self.observer.states)}); the arm has {arm.n_x}: to "
                                 f"run it on this arm (it reads only its encoders), pass "
                                 f"lqg.on_arm(arm)")

    def initial_state(self, arm: FlexibleArm, x0: np.ndarray) -> np.ndarray:
        self._check(arm)
        obs = self.observer
        if self.x_hat0 is not None:
            xh = self.x_hat0.copy()
        else:
            y = self.sensors.measure(arm, x0, obs.u0, 0.0, interval=self.sample_time)
            read = dict(zip(self.sensors.outputs, y))
            phi = read.get("phi", obs.x0[arm.i_phi])
            beta = phi + read["gamma"] if "gamma" in read else obs.x0[arm.i_beta]
            xh = arm.pose_state(phi, beta)
            if arm.g != 0.0:  # at rest in equilibrium: gamma reads beta - phi - s1 there
                eq = arm.equilibrium((phi, beta))
                if "gamma" in read:
                    beta += float(arm.tip_slope(eq.x0[: arm.n_q], eq.u0[1]))
                xh = arm.equilibrium((phi, beta)).x0.copy()
        if self.sample_time is None:
            return xh
        return np.concatenate((xh, obs.u0) + ((obs.u0,) if self.Kw is not None else ()))

    def _reference(self, arm: FlexibleArm, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        """``(x_ref, u_ref)``: the reference state (angles and rates, zero deflection) and
        the design torque ``u0``; under gravity the reference pose's static equilibrium
        and its holding torque."""
        if arm.g != 0.0:
            return reference_state(arm, ref[0], ref[1])
        (phi, beta), (dphi, dbeta) = ref[0], ref[1]
        return arm.pose_state(phi, beta, dphi, dbeta), self.observer.u0


    def _read(self, arm, t, xc, x):
        """Sampled: ``(xhat[k|k-1], tau[k-1], y[k])`` with y read at t."""
        n = arm.n_x
        j = n + (0 if self.Kw is None else 2)  # after the pending torque w, if any
        xp, u_prev = xc[:n], xc[j:j + 2]
        return xp, u_prev, self.sensors.measure(arm, x, u_prev, t, interval=self.sample_time)

    def output(self, arm, t, xc, x, ref):
        obs = self.observer
        if self.Kw is not None:
            return np.array(xc[arm.n_x:arm.n_x + 2])  # computed at the last sample, applied now
        if self.sample_time is None:
            x_hat = xc
        else:
            xp, u_prev, y = self._read(arm, t, xc, x)
            # x[k|k] = x[k|k-1] + M (y - C x[k|k-1] - D u)
            x_hat = obs.correct(xp, y, u_prev) if self.form == "current" else xp
        return self._law(arm, x_hat, ref)

    def _law(self, arm, x_hat, ref):
        """``u_ref - K (xhat - x_ref)``, plus the rigid arm's computed torque if asked."""
        xr, ur = self._reference(arm, ref)
        tau = ur - self.K @ (x_hat - xr)
        if self.feedforward == "rigid":
            tau = tau + rigid_feedforward(arm, xr, ref[2])
        return tau

    def derivative(self, arm, t, xc, x, ref, tau):
        y = self.sensors.measure(arm, x, tau, t)
        return self.observer.derivative(xc, y, tau)  # dxhat/dt = A xhat + B u + L e

    def update(self, arm, t, xc, x, ref, tau):
        obs = self.observer
        xp, u_prev, y = self._read(arm, t, xc, x)
        if self.form == "current":
            x_hat = obs.correct(xp, y, u_prev)
            x_next = obs.predict(x_hat, tau)  # x[k+1|k] = Ad x[k|k] + Bd u
        else:  # x[k+1|k] = Ad x[k|k-1] + Bd u + L (y - C x[k|k-1] - D u)
            x_hat = xp
            x_next = obs.predict(xp, tau) + obs.L @ obs.innovation(xp, y, u_prev)
        if self.Kw is None:
            return np.concatenate((x_next, tau))
        # u = u0 - K (xhat - xref) - Kw (w - u0), w = tau the torque applied now
        u = self._law(arm, x_hat, ref) - self.Kw @ (tau - obs.u0)
        return np.concatenate((x_next, u, tau))

    @property
    def design_pose(self) -> tuple[float, float] | None:
        """(phi, beta) in rad of the estimator's operating point (None without them)."""
        o = self.observer
        if not {"phi", "beta"} <= set(o.states):
            return None
        return float(o.x0[o.states.index("phi")]), float(o.x0[o.states.index("beta")])

    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """The compiled form: :meth:`lti`'s (``None`` on an arm with other states)."""
        if tuple(arm.state_names) != self.observer.states:
            return None
        return cached_view(self, arm, lambda: self.lti(arm).compiled_law(arm))

    def on_arm(self, arm: FlexibleArm) -> Controller:
        """This law, to run on ``arm``: itself on an arm with the design model's states, else
        its :meth:`lti` form, which reads only the sensors (another mesh or payload).

        Raises
        ------
        ParameterError
            When the arm's states differ and the law has no state-space form (see
            :meth:`lti`), or the arm lacks a measured signal.
        """
        if tuple(arm.state_names) == self.observer.states:
            return self
        if arm.g != 0.0:
            raise ParameterError("under gravity the LQG regulates to the reference equilibrium "
                                 "of its own design arm; run it on an arm with the "
                                 "estimator's states")
        return self.lti().on_arm(arm)

    def lti(self, arm: FlexibleArm | None = None) -> LTIController:
        r"""The law on named signals: an :class:`~flexctl.LTIController` that runs on any arm.

        With ``dy = y - y0``, ``du`` the applied torque's and ``dp`` the previous
        torque's deviation from ``u0`` (the inputs ``tau1``, ``tau2``, ``tau1_prev``,
        ``tau2_prev``) and ``x_ref = P r`` (the reference angles and rates at zero
        deflection; under gravity plus the reference equilibrium's deflection
        ``X_g g(r)``, and ``u_ref`` its holding torque, from the gravity features):

        * continuous: :math:`\dot{\hat x} = A (\hat x - x_0) + B du + L e`,
          :math:`e = dy - C (\hat x - x_0) - D du`, :math:`\tau = u_{ref} - K (\hat x - x_{ref})`;
        * sampled, state ``x_p`` (then ``w`` with ``Kw``, then the torque applied while
          the encoders are read): :math:`e = dy - C (x_p - x_0) - D dp`, the fed-back estimate
          :math:`x_f = x_p + M e` (current form) or :math:`x_p` (predictor), :math:`\tau =
          u_{ref} - K (x_f - x_{ref})` (or ``w``, and :math:`w^+ = \tau - K_w du`),
          :math:`x_p^+ = x_0 + A (x_f - x_0) + B du` (:math:`+ L e` for the predictor).

        The same equations as :meth:`output` and :meth:`update`, so the same runs; its
        first state is the one :meth:`initial_state` reads from the encoders (on the
        horizontal arm). The estimator keeps the design model's states, but reads only the
        sensors, so the law runs on a finer mesh or another payload: what a robustness
        check needs.

        Parameters
        ----------
        arm : FlexibleArm, optional
            Needed under gravity (the reference equilibrium is the arm's); its states
            must be the estimator's.
        """
        if arm is not None:
            self._check(arm)
        gravity = arm is not None and arm.g != 0.0
        obs, K = self.observer, np.asarray(self.K)
        A, B, C, D, x0, u0 = obs.A, obs.B, obs.C, obs.D, obs.x0, obs.u0
        n, p = A.shape[0], C.shape[0]
        P = reference_selection("the estimator's", obs.states)
        Z, I2 = np.zeros, np.eye(2)
        Ts = self.sample_time
        delayed = self.Kw is not None
        ff = self.feedforward == "rigid"
        feats = (["tau1_ff", "tau2_ff"] if ff else []) + (
            ["tau1_hold", "tau2_hold", "g_cos_phi_ref", "g_cos_beta_ref"] if gravity else [])
        prev = ["tau1_prev", "tau2_prev"] if Ts is not None else []
        inputs = list(obs.outputs) + [f"{s}_ref" for s in TRACKED] + feats + ["tau1", "tau2"] + prev
        ny, nr, ng = p, 4, len(feats)
        cols = np.cumsum([0, ny, nr, ng, 2, len(prev)])  # y, r, g, u, p
        Dg = (np.hstack((I2, Z((2, 2)))) + K @ gravity_state(arm)) if gravity else Z((2, 0))
        if ff:  # the computed torque passes straight to the torque
            Dg = np.hstack((I2, Dg))
        u_out = Z(2) if gravity else u0  # the output's torque at the reference
        if Ts is None:  # the estimate is fed back: x_f = xhat
            Fx, f0, Fy, Fp = np.eye(n), Z(n), Z((n, p)), Z((n, 0))
            Ax, By, Bu, b = A - obs.L @ C, obs.L, B - obs.L @ D, -A @ x0 + obs.L @ C @ x0
            Bp = Z((n, 0))
        elif self.form == "current":  # x_f = Fx x_p + f0 + Fy dy + Fp dp
            M = obs.M
            Fx, f0, Fy, Fp = np.eye(n) - M @ C, M @ C @ x0, M, -M @ D
            Ax, By, Bp, Bu, b = A @ Fx, A @ Fy, A @ Fp, B, x0 - A @ x0 + A @ f0
        else:
            L = obs.L
            Fx, f0, Fy, Fp = np.eye(n), Z(n), Z((n, p)), Z((n, 2))
            Ax, By, Bp, Bu, b = A - L @ C, L, -L @ D, B, x0 - A @ x0 + L @ C @ x0
        # the torque law on (x_p, inputs): tau = l0 + Lx x_p + Lin v
        Lx, l0 = -K @ Fx, u_out - K @ f0
        Lin = np.hstack((-K @ Fy, K @ P, Dg, Z((2, 2)), -K @ Fp))
        Bin = np.hstack((By, Z((n, nr + ng)), Bu, Bp))
        k = n + (2 if delayed else 0)
        Al, Bl, Cl, Dl, bl = Z((k, k)), Z((k, len(inputs))), Z((2, k)), Z((2, len(inputs))), Z(k)
        Al[:n, :n], Bl[:n], bl[:n] = Ax, Bin, b
        if delayed:  # the output is w; w+ = tau - Kw du
            Al[n:, :n], Bl[n:], bl[n:] = Lx, Lin, l0
            Bl[n:, cols[3]:cols[4]] -= self.Kw
            Cl[:, n:], d = I2, Z(2)
        else:
            Cl[:], Dl[:], d = Lx, Lin, l0
        X0 = Z((k, p))  # the initial estimate from the encoders: phi, and beta = phi + gamma
        outs = obs.outputs
        if self.x_hat0 is None:
            if "phi" in outs:
                X0[obs.states.index("phi"), outs.index("phi")] = 1.0
                X0[obs.states.index("beta"), outs.index("phi")] = 1.0
            if "gamma" in outs:
                X0[obs.states.index("beta"), outs.index("gamma")] = 1.0
            start = x0
        else:
            start = self.x_hat0
        start = np.concatenate((start, u0)) if delayed else start
        sys = ct.ss(Al, Bl, Cl, Dl, dt=0 if Ts is None else Ts, inputs=inputs,
                    outputs=["tau1", "tau2"], states=[f"xi_{i + 1}" for i in range(n)] + (
                        list(DELAY_STATES) if delayed else []))
        r0 = P.T @ x0
        return LTIController(
            sys, y0=obs.y0, u0=u0, output_offset=d, state_offset=bl, initial_offset=start,
            sensors=self.sensors, pose=(float(r0[0]), float(r0[1])), name="lqg",
            initial_map=X0, design_poles={"regulator": np.linalg.eigvals(A - B @ K),
                                          "estimator": obs.poles})

    def __eq__(self, other: object) -> bool:
        """Equal when the descriptions (gains, observer, sensors, settings) are."""
        return isinstance(other, LQGController) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: gain K, estimator, sensors, form, initial estimate."""
        obs = self.observer
        gains = {"K": named_matrix(self.K, obs.inputs, obs.states)}
        if self.Kw is not None:
            gains["Kw"] = named_matrix(self.Kw, obs.inputs, DELAY_STATES)
        out = {"kind": self.kind, "sample_time": self.sample_time, "gains": gains,
               "estimator": obs.to_dict(), "sensors": self.sensors.to_dict(),
               "form": self.form,
               "x_hat0": None if self.x_hat0 is None else self.x_hat0.tolist()}
        if self.feedforward != "none":  # written only when set: older files stay valid
            out["feedforward"] = self.feedforward
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LQGController:
        """Inverse of :meth:`to_dict`; missing, unknown or mismatched entries raise."""
        keys = {"kind", "sample_time", "gains", "estimator", "sensors", "form", "x_hat0"}
        if not isinstance(data, dict):
            raise ParameterError(f"LQG description must be a mapping; got {type(data).__name__}")
        if data.get("kind") != "lqg":
            raise ParameterError(f"LQG description has kind {data.get('kind')!r}, expected 'lqg'")
        if not keys <= set(data) <= keys | {"feedforward"}:
            raise ParameterError(f"LQG description has missing/unknown key(s) "
                                 f"{sorted((keys ^ set(data)) - {'feedforward'})}")
        obs = LinearObserver.from_dict(data["estimator"])
        if data["sample_time"] != obs.sample_time:
            raise ParameterError(f"sample_time {data['sample_time']!r} differs from the "
                                 f"estimator's {obs.sample_time!r}")
        gains = data["gains"]
        if not isinstance(gains, dict) or set(gains) not in ({"K"}, {"K", "Kw"}):
            raise ParameterError("LQG gains must hold K (and Kw with a computation delay)")
        K = read_labelled("gains.K", gains["K"], obs.inputs, obs.states)
        Kw = read_labelled("gains.Kw", gains["Kw"], obs.inputs, DELAY_STATES) if "Kw" in gains \
            else None
        return cls(K=K, observer=obs, sensors=Sensors.from_dict(data["sensors"]),
                   form=data["form"], x_hat0=data["x_hat0"], Kw=Kw,
                   feedforward=data.get("feedforward", "none"))


def design_lqg(
    sys: ct.StateSpace,
    K: np.ndarray | Any,
    *,
    sensors: Sensors | None = None,
    method: Literal["kalman", "luenberger"] = "kalman",
    sample_time: float | None = None,
    Qn: np.ndarray | float | None = None,
    Rn: np.ndarray | None = None,
    form: Literal["current", "predictor"] = "current",
    x_hat0: np.ndarray | None = None,
    feedforward: str = "none",
    **observer_options: Any,
) -> LQGController:
    """LQG controller from a state-feedback gain and an observer of the hub encoders.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous linear model (:func:`flexctl.model.linearization.linearize`) with the
        sensors' outputs among its outputs.
    K : ndarray, shape (2, n_x), or LQRDesign
        LQR gain (continuous, or for the ZOH model at ``sample_time``); an
        :class:`~flexctl.design.lqr.LQRDesign` (without integral action) gives
        its gain and its weights, which the controller carries, and, designed
        with ``delay=1``, its ``Kw``: the LQG then runs with and is designed for
        a one-sample computation delay.
    sensors : Sensors, optional
        Encoders ``phi``, ``gamma`` without noise by default.
    method : {"kalman", "luenberger"}
        Observer design (:func:`design_observer`).
    sample_time : float, optional
        Sampled controller (ZOH), in s.
    Qn : float or ndarray
        Kalman process noise (see :func:`flexctl.design.observers.kalman_gain`).
    Rn : ndarray, optional
        Kalman measurement noise; by default ``sensors.covariance`` (sampled)
        or ``sensors.covariance * sensors.noise_interval`` (continuous).
    form : {"current", "predictor"}
        Sampled estimator form.
    x_hat0 : ndarray, optional
        Initial estimate (see :class:`LQGController`).
    feedforward : {"none", "rigid"}
        ``"rigid"``: add the rigid arm's computed torque along the reference (outside the
        loop: the same margins, better tracking).
    **observer_options
        ``G``, ``poles``, ``speed``, ``damping``, ``rigid_frequency``,
        ``cutoff_frequency`` of :func:`design_observer`.

    Returns
    -------
    LQGController
        ``tau = u0 - K (xhat - x_ref)`` with the observer's estimate ``xhat``. Its verdict
        (stability, margins, sensitivity, warnings) is ``flexctl.analyze(sys, lqg)``.

    Warns
    -----
    StabilityWarning
        If the linear closed loop on ``sys`` is not stable (separation principle: the
        regulator poles of ``K`` or the estimator poles are not stable).

    Examples
    --------
    A sampled LQG at 2 ms that reads only the hub encoders:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> sys = flexctl.linearize(arm, 0.3, 0.2, outputs=("phi", "gamma", "tip_x", "tip_y"))
    >>> K = flexctl.design_lqr(sys, sample_time=2e-3)
    >>> lqg = flexctl.design_lqg(sys, K, sensors=flexctl.Sensors(noise_std=1e-4),
    ...                          sample_time=2e-3, Qn=1e-3)
    >>> an = flexctl.analyze(arm, lqg)
    >>> type(lqg).__name__, lqg.sample_time, an.stable
    ('LQGController', 0.002, True)
    """
    weights = Kw = None
    if isinstance(K, LQRDesign):
        if K.Ki is not None:
            raise ParameterError("an LQG has no integral action: design the LQR with "
                                 "integral=False")
        if K.sample_time != sample_time:
            raise ParameterError(f"the LQR was designed for sample_time {K.sample_time!r}, "
                                 f"the LQG asks for {sample_time!r}")
        K, weights, Kw = K.K, K.weights, K.Kw
    sensors = Sensors() if sensors is None else sensors
    if method == "kalman" and Rn is None:
        Rn = sensors.covariance * (1.0 if sample_time else sensors.noise_interval)
        if np.any(np.diag(Rn) <= 0):
            raise ParameterError("Rn is needed: the sensors have no noise nor quantisation")
    obs = design_observer(sys, outputs=sensors.outputs, method=method, sample_time=sample_time,
                          Qn=Qn, Rn=Rn, **observer_options)
    ctrl = LQGController(K=K, observer=obs, sensors=sensors, form=form, x_hat0=x_hat0,
                         weights=weights, Kw=Kw, feedforward=feedforward)
    _gate(ctrl)
    return ctrl


def _gate(ctrl: LQGController) -> None:
    """Stability gate: on its own model an LQG's closed-loop poles are the regulator's and the
    estimator's (separation principle); warn if either set is not stable."""
    obs = ctrl.observer
    if ctrl.Kw is None:
        reg = np.linalg.eigvals(obs.A - obs.B @ ctrl.K)
    else:  # with the pending torque w: x+ = A x + B w, w+ = -K x - Kw w
        reg = np.linalg.eigvals(np.block([[obs.A, obs.B], [-ctrl.K, -ctrl.Kw]]))
    for name, poles in (("regulator", reg), ("estimator", obs.poles)):
        bad = np.abs(poles) >= 1.0 if obs.sample_time else poles.real >= 0.0
        if np.any(bad):
            warnings.warn(f"the LQG's linear closed loop at its design pose is NOT stable: the "
                          f"{name} poles {poles[bad][:3]} are not inside the stability region "
                          "(was K designed for this model and sample time?)", StabilityWarning,
                          stacklevel=3)
            return
