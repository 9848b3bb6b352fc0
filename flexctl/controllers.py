"""Controllers that run on the arm in closed loop.

Every controller (PD, LQR, LQG; continuous or sampled) implements the small
:class:`Controller` interface, so :func:`flexctl.simulate` drives all of them
through one closed-loop path and comparisons are fair.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import ParameterError
from .parameters import check_nonnegative, check_positive

if TYPE_CHECKING:  # pragma: no cover
    from .model import FlexibleArm

__all__ = ["Controller", "PD", "Reference", "check_sample_time", "as_pair"]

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
        """Time derivative of the internal state (continuous controllers)."""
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
        """Internal state at the next sample (sampled controllers)."""
        return xc

    def state_feedback(self, arm: FlexibleArm) -> tuple[np.ndarray, np.ndarray] | None:
        """``(K, F)`` if the law is ``tau = F @ theta_ref_full - K @ x`` (static), else ``None``.

        ``theta_ref_full = (phi_ref, beta_ref, dphi_ref, dbeta_ref)``, ``K`` is
        (2, n_x) and ``F`` is (2, 4). Fast simulation paths use it to compile
        the whole closed loop.
        """
        return None


@dataclass(frozen=True)
class PD(Controller):
    """Joint PD controller on theta = (phi, beta), as in the paper.

    .. math:: \\tau = K_p (\\theta_{ref} - \\theta) + K_d (\\dot\\theta_{ref} - \\dot\\theta)

    Parameters
    ----------
    kp : (float, float)
        Proportional gains of joints 1 and 2 in N m/rad (>= 0).
    kd : (float, float)
        Derivative gains in N m s/rad (>= 0).
    sample_time : float or None
        Sample time in s for a digital PD (zero-order hold), ``None`` for continuous.
    """

    kp: tuple[float, float] = (1.754, 0.1908)
    kd: tuple[float, float] = (0.1954, 0.02125)
    sample_time: float | None = None
    kind = "pd"

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", tuple(map(float, as_pair("kp", self.kp))))
        object.__setattr__(self, "kd", tuple(map(float, as_pair("kd", self.kd))))
        object.__setattr__(self, "sample_time", check_sample_time(self.sample_time))

    def output(self, arm, t, xc, x, ref):
        th = x[[arm.i_phi, arm.i_beta]]
        dth = x[[arm.n_q + arm.i_phi, arm.n_q + arm.i_beta]]
        return np.asarray(self.kp) * (ref[0] - th) + np.asarray(self.kd) * (ref[1] - dth)

    @classmethod
    def from_rigid_spec(
        cls,
        arm: FlexibleArm,
        omega_n: float,
        zeta: float = 0.7,
        *,
        pose: tuple[float, float] = (0.0, 0.0),
        sample_time: float | None = None,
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
        """
        w = as_pair("omega_n", omega_n)
        z = as_pair("zeta", zeta)
        if np.any(w <= 0):
            raise ParameterError(f"omega_n must be > 0; got {omega_n!r}")
        M0 = arm.mass_matrix(arm.pose_state(*pose)[: arm.n_q])
        inertia = np.array([M0[arm.i_phi, arm.i_phi], M0[arm.i_beta, arm.i_beta]])
        return cls(kp=tuple(inertia * w**2), kd=tuple(2 * z * w * inertia),
                   sample_time=sample_time)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: kind, gains in N m/rad and N m s/rad, sample time in s."""
        return {"kind": self.kind, "kp": list(self.kp), "kd": list(self.kd),
                "sample_time": self.sample_time}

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
        unknown = set(data) - {"kind", "kp", "kd", "sample_time"}
        if unknown:
            raise ParameterError(f"PD description has unknown key(s) {', '.join(sorted(unknown))}")
        return cls(kp=data["kp"], kd=data["kd"], sample_time=data.get("sample_time"))

    def state_feedback(self, arm):
        K = np.zeros((2, arm.n_x))
        F = np.zeros((2, 4))
        for j, (i, kp, kd) in enumerate(zip((arm.i_phi, arm.i_beta), self.kp, self.kd)):
            K[j, i], K[j, arm.n_q + i] = kp, kd
            F[j, j], F[j, 2 + j] = kp, kd
        return K, F
