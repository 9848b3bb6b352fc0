"""Controllers that run on the arm in closed loop.

Every controller (PD, LQR, LQG; continuous or sampled) implements the small
:class:`Controller` interface, so :func:`flexctl.simulate` drives all of them
through one closed-loop path and comparisons are fair.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from ..model.parameters import check_nonnegative, check_positive

if TYPE_CHECKING:  # pragma: no cover
    from ..model.arm import FlexibleArm
    from .linear import CompiledLaw

__all__ = ["Controller", "PD", "OpenLoop", "Delayed", "Reference", "check_sample_time",
           "as_pair", "reference_state"]

#: A reference sample: (theta, dtheta, ddtheta) of (phi, beta), each shape (2,).
Reference = tuple[np.ndarray, np.ndarray, np.ndarray]


def check_sample_time(value: Any) -> float | None:
    """Validate a sample time in s: ``None`` (continuous) or a positive number."""
    return None if value is None else check_positive("sample_time", value)


def as_pair(name: str, value: Any, *, nonnegative: bool = True) -> np.ndarray:
    """A length-2 float array from a number or a pair; finite, optionally >= 0."""
    arr = np.broadcast_to(np.asarray(value, dtype=float), (2,)).copy() if np.ndim(value) == 0 \
        else np.asarray(value, dtype=float)
    if arr.shape != (2,):
        raise ParameterError(f"{name} must be a number or a pair (joint 1, joint 2); got {value!r}")
    for k, v in enumerate(arr):
        (check_nonnegative if nonnegative else _finite)(f"{name}[joint {k + 1}]", v)
    return arr


def reference_state(
    arm: FlexibleArm, theta: np.ndarray, dtheta: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """State and torque a law regulates to at a reference pose.

    The static equilibrium at ``theta`` (undeformed and torque-free in the
    horizontal plane; deflected and held by the gravity torques in a vertical
    one), with the reference rates ``dtheta`` on the joint angles.

    Parameters
    ----------
    arm : FlexibleArm
    theta : ndarray, shape (2,)
        (phi, beta) in rad.
    dtheta : ndarray, shape (2,), optional
        (dphi, dbeta) in rad/s; zero by default.

    Returns
    -------
    x_ref : ndarray, shape (n_x,)
    u_ref : ndarray, shape (2,)
        Holding torques (tau1, tau2) in N m.
    """
    eq = arm.equilibrium((theta[0], theta[1]))
    x = eq.x0.copy()
    if dtheta is not None:
        x[arm.n_q + arm.i_phi], x[arm.n_q + arm.i_beta] = dtheta[0], dtheta[1]
    return x, np.array(eq.u0)


def _finite(name: str, v: float) -> float:
    if not np.isfinite(v):
        raise ParameterError(f"{name} must be finite; got {v!r}")
    return float(v)


class Controller(ABC):
    """Interface of a closed-loop control law for :class:`~flexctl.FlexibleArm`.

    A controller may have an internal state ``xc`` (an observer, an
    integrator). Continuous controllers (``sample_time is None``) give its time
    derivative; sampled ones update it once per sample, and the torque is held
    between samples (zero-order hold).

    The simulation passes the true plant state ``x`` (shape (n_x,)); each
    controller reads from it only what its sensors measure (a PD reads the
    joint angles and rates, an LQG only the hub encoders).
    """

    #: Sample time in s, or ``None`` for a continuous-time controller.
    sample_time: float | None = None
    #: Short name of the controller kind, used in reports and gains files.
    kind: str = "controller"
    #: A sampled controller without a compiled law (an MPC) sets this: the scipy path
    #: then integrates the plant between samples on the compiled model kernels (the
    #: model of :meth:`FlexibleArm.dynamics`, agreeing to rounding) instead of NumPy.
    compiled_plant: bool = False

    def initial_state(self, arm: FlexibleArm, x0: np.ndarray) -> np.ndarray:
        """Internal state at t = 0 given the plant's initial state; empty by default."""
        return np.zeros(0)

    @abstractmethod
    def output(
        self, arm: FlexibleArm, t: float, xc: np.ndarray, x: np.ndarray, ref: Reference
    ) -> np.ndarray:
        """Joint torques (tau1, tau2) in N m, shape (2,)."""

    def derivative(
        self,
        arm: FlexibleArm,
        t: float,
        xc: np.ndarray,
        x: np.ndarray,
        ref: Reference,
        tau: np.ndarray,
    ) -> np.ndarray:
        """Time derivative of the internal state (continuous controllers).

        ``tau`` is the torque actually applied at ``t``: :meth:`output` after
        the simulation's torque limit. An observer predicts with it; a
        controller with integral action compares it with its own command
        (:meth:`torque_excess`) to wind back.
        """
        return np.zeros_like(xc)

    def update(
        self,
        arm: FlexibleArm,
        t: float,
        xc: np.ndarray,
        x: np.ndarray,
        ref: Reference,
        tau: np.ndarray,
    ) -> np.ndarray:
        """Internal state at the next sample (sampled controllers).

        ``tau`` is the torque actually applied (held) over the sample that
        starts at ``t``, after the simulation's torque limit (see :meth:`derivative`).
        """
        return xc

    def torque_excess(
        self,
        arm: FlexibleArm,
        t: float,
        xc: np.ndarray,
        x: np.ndarray,
        ref: Reference,
        tau: np.ndarray,
    ) -> np.ndarray:
        """Commanded minus applied torque in N m, shape (2,); zero unless a limit acted.

        The command is :meth:`output` at the same arguments; ``tau`` is what
        the simulation applied (the argument of :meth:`derivative` and
        :meth:`update`). This is the signal anti-windup works on, so that the
        limit given to :func:`flexctl.simulate` is the one a controller winds
        back from, whatever its kind.
        """
        return np.asarray(self.output(arm, t, xc, x, ref), dtype=float) - np.asarray(tau, float)

    def run_info(self, xc: np.ndarray) -> dict[str, Any]:
        """What a sampled run reports about the controller, from its final internal state.

        :func:`flexctl.simulate` merges it into ``result.info`` (an MPC's solver
        iterations and fallbacks); empty by default.
        """
        return {}

    def state_feedback(self, arm: FlexibleArm) -> tuple[np.ndarray, np.ndarray] | None:
        """``(K, F)`` if the law is ``tau = F @ theta_ref_full - K @ x`` (static), else ``None``.

        ``theta_ref_full = (phi_ref, beta_ref, dphi_ref, dbeta_ref)``, ``K`` is
        (2, n_x) and ``F`` is (2, 4). Fast simulation paths use it to compile
        the whole closed loop.
        """
        return None

    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """This law in the linear form the compiled simulation runs, or ``None``.

        See :class:`flexctl.sim.linear.CompiledLaw`. By default the static
        state feedback of :meth:`state_feedback`; controllers with an internal
        state, measurements or feedforward override it. The compiled path checks
        the form against :meth:`output`, :meth:`derivative` and :meth:`update`
        before it runs it, and a controller without one runs on the scipy path.
        """
        fb = self.state_feedback(arm)
        if fb is None:
            return None
        from .linear import CompiledLaw

        return CompiledLaw.state_feedback(*fb, sample_time=self.sample_time)


@dataclass(frozen=True)
class PD(Controller):
    r"""Joint PD controller, as in the paper.

    .. math:: \tau = K_p (\theta_{ref} - \theta) + K_d (\dot\theta_{ref} - \dot\theta)

    Joint 1 always feeds back the hub angle phi. Joint 2 feeds back either

    * ``joint2="beta"`` (the paper's form, default): the angle of link 2's root
      tangent, ``theta = (phi, beta)``. It differs from the motor angle by the
      slope of link 1's tip, so sensor and actuator are not collocated: on the
      undamped arm a high link mode can be left marginally unstable;
    * ``joint2="motor"``: the joint-2 motor angle ``gamma = beta - phi - s``
      (what its encoder reads) against ``beta_ref - phi_ref``. This is collocated
      with tau2: the loop acts as a spring and a damper on the motor coordinates
      and cannot destabilise any link mode. ``gamma`` depends on tau2 through the
      slope ``s = -(tau2 + K . U1) / k``; the law is solved for that feedthrough
      exactly, and the rate term uses the motor rate at constant torque. With
      a joint-2 housing inertia the slope is a state and there is nothing to solve.

    Under gravity the law regulates to the static equilibrium of the reference
    pose and adds its holding torques (see :func:`reference_state`), so an arm
    at rest there stays at rest: ``tau = u_eq(r) + K (x_eq(r) - x) + ...``.
    :meth:`state_feedback` still gives the linear part ``(K, F)``.

    Parameters
    ----------
    kp : (float, float)
        Proportional gains of joints 1 and 2 in N m/rad (>= 0).
    kd : (float, float)
        Derivative gains in N m s/rad (>= 0).
    sample_time : float or None
        Sample time in s for a digital PD (zero-order hold), ``None`` for continuous.
    joint2 : {"beta", "motor"}
        What joint 2 feeds back (see above).
    """

    kp: tuple[float, float] = (1.754, 0.1908)
    kd: tuple[float, float] = (0.1954, 0.02125)
    sample_time: float | None = None
    joint2: str = "beta"
    kind = "pd"

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", tuple(map(float, as_pair("kp", self.kp))))
        object.__setattr__(self, "kd", tuple(map(float, as_pair("kd", self.kd))))
        object.__setattr__(self, "sample_time", check_sample_time(self.sample_time))
        if self.joint2 not in ("beta", "motor"):
            raise ParameterError(f"joint2 must be 'beta' or 'motor'; got {self.joint2!r}")

    def output(self, arm, t, xc, x, ref):
        K, F = self._law(arm)
        tau = F @ np.concatenate((ref[0], ref[1])) - K @ x
        if arm.g != 0.0:  # hold the reference pose's equilibrium: its torque and its deflection
            xr, ur = reference_state(arm, ref[0])
            tau = tau + ur + K[:, : arm.n_flex] @ xr[: arm.n_flex]
        return tau

    @classmethod
    def from_rigid_spec(
        cls,
        arm: FlexibleArm,
        omega_n: float,
        zeta: float = 0.7,
        *,
        pose: tuple[float, float] = (0.0, 0.0),
        sample_time: float | None = None,
        joint2: str = "beta",
    ) -> PD:
        """PD gains from a rigid-body specification, joint by joint.

        Each joint is treated as a rigid inertia ``I_k`` (the diagonal entry of
        the mass matrix at ``pose`` with zero deflection), so
        ``kp = I_k omega_n^2`` and ``kd = 2 zeta omega_n I_k``.

        Parameters
        ----------
        arm : FlexibleArm
        omega_n : float or (float, float)
            Closed-loop natural frequency of each joint in rad/s.
        zeta : float or (float, float)
            Damping ratio of each joint.
        pose : (float, float)
            (phi, beta) in rad at which the inertias are taken.
        sample_time : float, optional
            Sample time in s of a digital PD.
        joint2 : {"beta", "motor"}
            What joint 2 feeds back (see :class:`PD`).
        """
        w = as_pair("omega_n", omega_n)
        z = as_pair("zeta", zeta)
        if np.any(w <= 0):
            raise ParameterError(f"omega_n must be > 0; got {omega_n!r}")
        M0 = arm.mass_matrix(arm.pose_state(*pose)[: arm.n_q])
        inertia = np.array([M0[arm.i_phi, arm.i_phi], M0[arm.i_beta, arm.i_beta]])
        return cls(kp=tuple(inertia * w**2), kd=tuple(2 * z * w * inertia),
                   sample_time=sample_time, joint2=joint2)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: kind, gains in N m/rad and N m s/rad, sample time in s."""
        return {"kind": self.kind, "kp": list(self.kp), "kd": list(self.kd),
                "sample_time": self.sample_time, "joint2": self.joint2}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PD:
        """Inverse of :meth:`to_dict`; missing or unknown keys raise ParameterError."""
        if not isinstance(data, dict):
            raise ParameterError(f"PD description must be a mapping; got {type(data).__name__}")
        if data.get("kind", "pd") != "pd":
            raise ParameterError(f"PD description has kind {data.get('kind')!r}, expected 'pd'")
        missing = {"kp", "kd"} - set(data)
        if missing:
            raise ParameterError(f"PD description lacks {', '.join(sorted(missing))}")
        unknown = set(data) - {"kind", "kp", "kd", "sample_time", "joint2"}
        if unknown:
            raise ParameterError(f"PD description has unknown key(s) {', '.join(sorted(unknown))}")
        return cls(kp=data["kp"], kd=data["kd"], sample_time=data.get("sample_time"),
                   joint2=data.get("joint2", "beta"))

    def state_feedback(self, arm):
        return self._law(arm)

    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """Compiled form: ``tau = F r - K x``, under gravity plus ``u_eq(r) + K x_eq(r)``."""
        from .linear import CompiledLaw, gravity_state

        fb = self.state_feedback(arm)
        if fb is None:
            return None
        K, F = fb
        law = CompiledLaw.state_feedback(K, F, sample_time=self.sample_time)
        if arm.g == 0.0:
            return law
        # u_eq(r) + K x_eq(r) = (I 0) g(r) + K X_g g(r): linear in the gravity features
        Dg = np.hstack((np.eye(2), np.zeros((2, 2)))) + K @ gravity_state(arm)
        return dataclasses.replace(law, Dg=Dg)

    def _law(self, arm: FlexibleArm) -> tuple[np.ndarray, np.ndarray]:
        """(K, F) of ``tau = F @ (theta_ref, dtheta_ref) - K @ x``."""
        kp, kd = self.kp, self.kd
        K = np.zeros((2, arm.n_x))
        F = np.zeros((2, 4))
        K[0, arm.i_phi], K[0, arm.n_q + arm.i_phi] = kp[0], kd[0]
        F[0, 0], F[0, 2] = kp[0], kd[0]
        if self.joint2 == "beta":
            K[1, arm.i_beta], K[1, arm.n_q + arm.i_beta] = kp[1], kd[1]
            F[1, 1], F[1, 3] = kp[1], kd[1]
        else:
            # gamma = b . q + tau2 / k with b the tau2 column of the input map, so
            # tau2 = kp (gamma_ref - b.q - tau2/k) + kd (dgamma_ref - b.dq), solved for tau2
            # (no feedthrough, c = 1, when link 1's tip slope is a state)
            b = arm.input_matrix[:, 1]
            c = 1.0 + kp[1] * arm.gamma_feedthrough
            K[1, : arm.n_q], K[1, arm.n_q :] = kp[1] * b / c, kd[1] * b / c
            F[1] = np.array([-kp[1], kp[1], -kd[1], kd[1]]) / c  # gamma_ref = beta_ref - phi_ref
        return K, F


@dataclass(frozen=True, eq=False)
class OpenLoop(Controller):
    """An open-loop torque input: no feedback, the torque is a function of time only.

    It goes through the same :func:`flexctl.simulate` / :func:`flexctl.compare`
    path as every feedback law (the reference of the maneuver is ignored), so a
    hand-made input (a bang-bang torque, a chirp, a measured torque record) is
    simulated and measured the same way.

    Parameters
    ----------
    torque : callable or array_like
        Either ``torque(t) -> (tau1, tau2)`` in N m, evaluated at every solver
        step (or at every sample when ``sample_time`` is set), or a sampled
        record of shape (N, 2) in N m, held over each sample (zero-order hold):
        ``tau(t) = torque[floor(t / sample_time)]``, and zero after the record
        (``t >= N * sample_time``). A record needs ``sample_time``.
    sample_time : float, optional
        Sample time in s: of the record, or at which a callable is sampled and held.

    Examples
    --------
    >>> import numpy as np, flexctl
    >>> bang = flexctl.OpenLoop(lambda t: (0.05 if t < 0.1 else -0.05 if t < 0.2 else 0.0, 0.0))
    >>> record = flexctl.OpenLoop(np.tile([0.02, 0.0], (100, 1)), sample_time=1e-3)
    """

    torque: Callable[[float], Any] | np.ndarray
    sample_time: float | None = None
    kind = "open_loop"

    def __post_init__(self) -> None:
        object.__setattr__(self, "sample_time", check_sample_time(self.sample_time))
        if callable(self.torque):
            tau = np.asarray(self.torque(0.0), dtype=float)
            if tau.shape != (2,) or not np.all(np.isfinite(tau)):
                raise ParameterError(f"torque(t) must return two finite torques (tau1, tau2) "
                                     f"in N m; torque(0) gave {tau!r}")
            return
        rec = np.array(self.torque, dtype=float)
        if rec.ndim != 2 or rec.shape[1] != 2 or rec.shape[0] == 0:
            raise ParameterError(f"torque record must have shape (N, 2) (tau1, tau2 per sample); "
                                 f"got {rec.shape}")
        if not np.all(np.isfinite(rec)):
            raise ParameterError("torque record must be finite")
        if self.sample_time is None:
            raise ParameterError("a torque record needs sample_time (s per row)")
        rec.flags.writeable = False
        object.__setattr__(self, "torque", rec)

    @property
    def duration(self) -> float | None:
        """Length of a torque record in s (``None`` for a callable)."""
        return None if callable(self.torque) else self.torque.shape[0] * self.sample_time

    def output(self, arm, t, xc, x, ref):
        if callable(self.torque):
            return np.asarray(self.torque(t), dtype=float).reshape(2)
        k = int(np.floor(t / self.sample_time + 1e-9))  # samples are taken at k * Ts
        return self.torque[k].copy() if 0 <= k < self.torque.shape[0] else np.zeros(2)

    def _held(self, t: float) -> np.ndarray:
        """The torque of the sample that holds at ``t`` (the compiled form's "reading")."""
        return self.output(None, t, None, None, None)

    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """Compiled form when sampled: the torque of each sample read as a known input.

        The law has no measurement of the plant (``Cy = 0``): its "reading" is the
        torque of the sample, tabulated once per sample before the run, and it is
        fed through (``Dy = I``). A continuous callable is evaluated at every solver
        step and runs on the scipy path.
        """
        if self.sample_time is None:
            return None
        from .linear import CompiledLaw

        return CompiledLaw(n_x=arm.n_x, sample_time=self.sample_time, Cy=np.zeros((2, arm.n_x)),
                           Dy=np.eye(2), noise=self._held, noise_interval=self.sample_time)

    def __repr__(self) -> str:
        src = (getattr(self.torque, "__name__", type(self.torque).__name__)
               if callable(self.torque) else f"record of {self.torque.shape[0]} samples")
        ts = "continuous" if self.sample_time is None else f"sample_time={self.sample_time:g} s"
        return f"OpenLoop({src}, {ts})"


@dataclass(frozen=True, eq=False)
class Delayed(Controller):
    """A sampled controller with a computation delay of ``delay`` samples.

    The torque computed from the measurements at sample k is applied from sample
    ``k + delay`` on (``delay=1``: the processor needs a whole sample to compute it). The
    wrapped controller runs unchanged; it is not designed for the delay, so this shows
    what the delay costs (:func:`flexctl.analyze` sees the same loop).

    The wrapped controller's :meth:`~Controller.update` receives the torque actually
    applied during the coming interval (the delayed one, after any torque limit), so an
    estimator inside it predicts with the right torque and reads ``gamma``'s feedthrough
    with the torque that was applied when the encoders were read.

    Parameters
    ----------
    controller : Controller
        A sampled controller (``sample_time`` set).
    delay : int
        Samples of delay (>= 1).

    Notes
    -----
    Internal state ``xc = (inner state, w_1, ..., w_delay)``: the torques computed but not
    yet applied, ``w_delay`` applied now. Before the first computed torque arrives the
    applied torque is the wrapped controller's operating-point torque (``u0``, zero in the
    horizontal plane).
    """

    controller: Controller
    delay: int = 1
    kind = "delayed"

    def __post_init__(self) -> None:
        if not isinstance(self.controller, Controller):
            raise ParameterError(f"controller must be a flexctl Controller; got "
                                 f"{type(self.controller).__name__}")
        if self.controller.sample_time is None:
            raise ParameterError("a computation delay needs a sampled controller "
                                 "(sample_time set); the controller is continuous")
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 1:
            raise ParameterError(f"delay must be an integer >= 1 (samples); got {d!r}")
        object.__setattr__(self, "delay", int(d))
        if getattr(self.controller, "antiwindup", False):
            # the inner law's command is applied `delay` samples late, so its own
            # command-minus-applied excess is not the clip: run it without anti-windup
            # (design_lqr(..., delay=1) gives a delayed law that winds back correctly)
            import dataclasses

            object.__setattr__(self, "controller",
                               dataclasses.replace(self.controller, antiwindup=False))

    @property
    def sample_time(self) -> float:  # type: ignore[override]
        """Sample time in s (the wrapped controller's)."""
        return self.controller.sample_time

    def _rest_torque(self) -> np.ndarray:
        c = self.controller
        u0 = getattr(c, "u0", None)
        if u0 is None:
            u0 = getattr(getattr(c, "observer", None), "u0", None)
        return np.zeros(2) if u0 is None else np.asarray(u0, dtype=float).reshape(2)

    def initial_state(self, arm, x0):
        inner = np.asarray(self.controller.initial_state(arm, x0), dtype=float)
        return np.concatenate([inner] + [self._rest_torque()] * self.delay)

    def _split(self, xc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = xc.size - 2 * self.delay
        return xc[:n], xc[n:].reshape(self.delay, 2)

    def output(self, arm, t, xc, x, ref):
        return self._split(xc)[1][-1].copy()  # the oldest pending torque is applied now

    def update(self, arm, t, xc, x, ref, tau):
        inner, pending = self._split(xc)
        computed = self.controller.output(arm, t, inner, x, ref)
        inner = self.controller.update(arm, t, inner, x, ref, tau)  # tau: applied torque
        pending = np.vstack((computed[None, :], pending[:-1]))
        return np.concatenate((inner, pending.reshape(-1)))

    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """Compiled form: the wrapped law's, with the pending torques as more states.

        ``x_c = (x_i, w_1, ..., w_d)``: the output is ``w_d``; ``w_1`` takes the
        torque the wrapped law computes (its output map becomes a state map), the
        others shift by one, and the wrapped law's own state map sees the applied
        torque. Needs a wrapped form without its own output limit, anti-windup on
        its command or a schedule (those are not linear in the state).
        """
        inner = self.controller.compiled_law(arm)
        if (inner is None or np.any(np.isfinite(inner.limit)) or np.any(inner.Bv)
                or inner.schedule_laws):
            return None
        from .linear import CompiledLaw

        ni, d = inner.n_c, self.delay
        nc = ni + 2 * d
        Z = np.zeros

        def stack(a_inner, a_w1):  # inner rows, w_1 rows, then the shifted torques
            return np.vstack((a_inner, a_w1, Z((2 * (d - 1), a_inner.shape[1]))))

        Ac = Z((nc, nc))
        Ac[:ni, :ni] = inner.Ac
        Ac[ni : ni + 2, :ni] = inner.Cc
        for k in range(1, d):  # w_{k+1} <- w_k
            Ac[ni + 2 * k : ni + 2 * k + 2, ni + 2 * (k - 1) : ni + 2 * k] = np.eye(2)
        Cc = Z((2, nc))
        Cc[:, nc - 2 :] = np.eye(2)
        return CompiledLaw(
            n_x=inner.n_x, n_c=nc, sample_time=inner.sample_time, Cc=Cc, Ac=Ac,
            Bx=stack(inner.Bx, inner.Dx), By=stack(inner.By, inner.Dy),
            Br=stack(inner.Br, inner.Dr), Bu=stack(inner.Bu, Z((2, 2))),
            Bf=stack(inner.Bf, inner.Df), Bg=stack(inner.Bg, inner.Dg),
            b0=np.concatenate((inner.b0, inner.d0, Z(2 * (d - 1)))),
            Cy=inner.Cy, Dyc=np.hstack((inner.Dyc, Z((inner.n_y, 2 * d)))),
            quantization=inner.quantization, n_quantized=inner.n_quantized, noise=inner.noise,
            noise_interval=inner.noise_interval)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: the delay in samples and the wrapped controller's own."""
        return {"kind": self.kind, "sample_time": self.sample_time, "delay": self.delay,
                "controller": self.controller.to_dict()}
