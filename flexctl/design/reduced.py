r"""Reduced-order LQG: balanced truncation of the sampled controller to k states.

A sampled LQG carries an estimate of every state of the arm (40 and more for a
fine mesh). As a linear system from the measured deviations and the reference
to the torque, the controller can be reduced: :func:`reduce_lqg` writes it in
state-space form, keeps its unstable part (an LQG controller is often
unstable on its own) and truncates the balanced realisation of its stable
part (discrete Lyapunov gramians, square-root method). The result,
:class:`ReducedLQG`, runs in :func:`flexctl.simulate`, goes into gains files
and exports to C like the full controller; :class:`LQGReduction` reports the
closed-loop verdict and the input sensitivity peak of both.

The reduced law, with ``v = (y - y0, r - r0)``, ``r = (phi_ref, beta_ref,
dphi_ref, dbeta_ref)`` and ``r0`` their values at the design pose:

.. math:: \tau = u_0 + C_c \xi + D_c v, \qquad \xi^+ = A_c \xi + B_c v.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import control as ct
import numpy as np
import scipy.linalg

from ..errors import DesignError, ParameterError
from ..sim.controllers import Controller
from .lqg import LQGController, checked_matrix, checked_vector, read_labelled
from .lti import TORQUES, LTIController, cached_view
from .sensors import Sensors
from .signals import FEEDFORWARDS, reference_feedforward
from .state_feedback import named_matrix

if TYPE_CHECKING:  # pragma: no cover
    from ..model.arm import FlexibleArm
    from ..sim.linear import CompiledLaw

__all__ = ["ReducedLQG", "LQGReduction", "lqg_state_space", "reduce_lqg", "REFERENCE_INPUTS"]

#: Reference signals the controller's state-space form takes (deviations from the pose).
REFERENCE_INPUTS = ("phi_ref", "beta_ref", "dphi_ref", "dbeta_ref")


def lqg_state_space(c: LQGController) -> tuple[np.ndarray, ...]:
    """A sampled LQG as ``xi+ = Ac xi + Bc v``, ``dtau = Cc xi + Dc v``.

    The state is ``(xhat[k|k-1] - x0, tau[k-1] - u0)``; ``v = (y - y0, r - r0)``, and with
    ``feedforward="rigid"`` also the rigid arm's computed torque ``f`` (N m), which the
    torque adds and the estimator sees through the torque it applies. Exact as long as the
    torque is not saturated.

    Returns
    -------
    Ac, Bc, Cc, Dc, r0 : ndarray
    """
    obs = c.observer
    if c.sample_time is None:
        raise ParameterError("reduce a sampled LQG (sample_time set)")
    if c.Kw is not None:
        raise ParameterError("an LQG with a computation delay is not reduced here")
    A, B, C, D, K = obs.A, obs.B, obs.C, obs.D, c.K
    n, p = A.shape[0], C.shape[0]
    P = np.zeros((n, 4))
    for j, s in enumerate(("phi", "beta", "dphi", "dbeta")):
        P[obs.states.index(s), j] = 1.0
    r0 = P.T @ obs.x0
    KP = K @ P
    ff = c.feedforward == "rigid"
    if c.form == "predictor":
        # dtau = -K xp + K P r; xp+ = A xp + B dtau + L (dy - C xp - D tp); tp+ = dtau
        L = obs.L
        Cc = np.hstack((-K, np.zeros((2, 2))))
        Dc = np.hstack((np.zeros((2, p)), KP))
        Ac = np.block([[A - B @ K - L @ C, -L @ D], [-K, np.zeros((2, 2))]])
        Bc = np.block([[L, B @ KP], [np.zeros((2, p)), KP]])
    else:
        # xf = (I - M C) xp + M dy - M D tp; dtau = -K xf + K P r; xp+ = A xf + B dtau
        M = obs.M
        Fx, Fy, Ft = np.eye(n) - M @ C, M, -M @ D
        Cc = np.hstack((-K @ Fx, -K @ Ft))
        Dc = np.hstack((-K @ Fy, KP))
        Ac = np.block([[A @ Fx + B @ Cc[:, :n], A @ Ft + B @ Cc[:, n:]], [Cc]])
        Bc = np.block([[A @ Fy + B @ Dc[:, :p], B @ KP], [Dc]])
    if ff:  # dtau += f: the output, the torque the estimator predicts with, tau[k-1]
        Dc = np.hstack((Dc, np.eye(2)))
        Bc = np.hstack((Bc, np.vstack((B, np.eye(2)))))
    return Ac, Bc, Cc, Dc, r0


def _split_unstable(A, B, C, tol=1e-9):
    """Similarity that block-diagonalises A into |z| >= 1 - tol (kept) and stable parts."""
    T, Z, n_u = scipy.linalg.schur(A, output="real", sort=lambda re, im: np.hypot(re, im)
                                   >= 1.0 - tol)
    n = A.shape[0]
    A11, A12, A22 = T[:n_u, :n_u], T[:n_u, n_u:], T[n_u:, n_u:]
    X = scipy.linalg.solve_sylvester(A11, -A22, -A12)  # A11 X - X A22 + A12 = 0
    S = np.eye(n)
    S[:n_u, n_u:] = X
    Si = np.eye(n)
    Si[:n_u, n_u:] = -X
    # x = Z S w: A_w = S^-1 T S is block diagonal
    Aw = Si @ T @ S
    Bw = Si @ Z.T @ B
    Cw = C @ Z @ S
    return Aw, Bw, Cw, n_u


def _psd_root(W: np.ndarray) -> np.ndarray:
    """``R`` with ``R R^T = W`` for a symmetric positive semidefinite ``W``."""
    w, U = np.linalg.eigh(0.5 * (W + W.T))
    return U * np.sqrt(np.clip(w, 0.0, None))[None, :]


def _balanced_truncation(A, B, C, k):
    """Square-root balanced truncation of a stable discrete system to at most k states.

    States that are uncontrollable or unobservable (Hankel singular value below
    1e-12 of the largest) are never kept, so the result may be smaller.
    """
    Lc = _psd_root(scipy.linalg.solve_discrete_lyapunov(A, B @ B.T))  # Wc = A Wc A' + B B'
    Lo = _psd_root(scipy.linalg.solve_discrete_lyapunov(A.T, C.T @ C))  # Wo = A' Wo A + C' C
    U, hsv, Vt = np.linalg.svd(Lo.T @ Lc)
    k = min(k, int(np.sum(hsv > 1e-12 * hsv[0]))) if hsv.size else 0
    s = hsv[:k] ** -0.5
    Tl = (s[:, None] * U[:, :k].T) @ Lo.T  # k x n, Tl Tr = I
    Tr = Lc @ Vt[:k].T * s[None, :]  # n x k
    return Tl @ A @ Tr, Tl @ B, C @ Tr, hsv


@dataclass(frozen=True, eq=False)
class ReducedLQG(Controller):
    """A sampled LQG reduced to ``k`` states (see :func:`reduce_lqg`).

    Parameters
    ----------
    Ac, Bc, Cc, Dc : ndarray
        The reduced law, shapes (k, k), (k, m), (2, k), (2, m): ``m = p + 4`` inputs, the
        measurements' and the reference's deviations, then with a feedforward the rigid
        arm's computed torque (``m = p + 6``).
    sensors : Sensors
        What ``y`` holds (the full LQG's encoders).
    y0, r0, u0 : ndarray
        Measurements, reference (phi, beta, dphi, dbeta) and torque at the
        design pose.
    sample_time : float
        In s (required).
    feedforward : {"none", "rigid"}
        ``"rigid"``: the law reads the rigid arm's computed torque along the reference
        (the reduced :class:`~flexctl.LQGController` with ``feedforward="rigid"``).

    Notes
    -----
    Internal state ``xc = (xi, tau[k-1])``: the reduced state and the torque
    applied when the encoders are read (``gamma`` depends on it).
    """

    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    sensors: Sensors
    y0: np.ndarray
    r0: np.ndarray
    u0: np.ndarray
    sample_time: float = None  # type: ignore[assignment]  # required; checked below
    feedforward: str = "none"
    kind = "reduced_lqg"

    def __post_init__(self) -> None:
        k = np.shape(self.Ac)[0] if np.ndim(self.Ac) == 2 else -1
        p = len(self.sensors.outputs) if isinstance(self.sensors, Sensors) else -1
        if p < 0:
            raise ParameterError("sensors must be a Sensors")
        set_ = object.__setattr__
        if self.feedforward not in FEEDFORWARDS:
            raise ParameterError(f"feedforward must be one of {FEEDFORWARDS}; got "
                                 f"{self.feedforward!r}")
        m = p + 4 + (2 if self.feedforward == "rigid" else 0)
        for name, shape in (("Ac", (k, k)), ("Bc", (k, m)), ("Cc", (2, k)),
                            ("Dc", (2, m))):
            set_(self, name, checked_matrix(name, getattr(self, name), shape))
        for name, n in (("y0", p), ("r0", 4), ("u0", 2)):
            set_(self, name, checked_vector(name, getattr(self, name), n))
        if self.sample_time is None or not self.sample_time > 0:
            raise ParameterError("a reduced LQG is sampled: sample_time must be > 0")
        set_(self, "sample_time", float(self.sample_time))

    @property
    def order(self) -> int:
        """Number of controller states k."""
        return self.Ac.shape[0]

    @property
    def design_pose(self) -> tuple[float, float]:
        """(phi, beta) in rad of the design: the reference at the operating point."""
        return float(self.r0[0]), float(self.r0[1])

    def lti(self, arm: FlexibleArm | None = None) -> LTIController:
        """The law in the common state-space form (:class:`flexctl.LTIController`); it reads
        only its sensors, so it is the same on every arm."""
        ff = ["tau1_ff", "tau2_ff"] if self.feedforward == "rigid" else []
        sys = ct.ss(self.Ac, self.Bc, self.Cc, self.Dc, dt=self.sample_time,
                    inputs=list(self.sensors.outputs + REFERENCE_INPUTS) + ff,
                    outputs=list(TORQUES))
        return LTIController(sys, y0=self.y0, r0=self.r0, u0=self.u0, sensors=self.sensors,
                             pose=self.design_pose, name=self.kind)

    def on_arm(self, arm: FlexibleArm) -> ReducedLQG:
        """This law, checked to run on ``arm`` (it reads only its sensors, so it is unchanged)."""
        self.lti().on_arm(arm)
        return self

    def initial_state(self, arm, x0):
        return np.concatenate((np.zeros(self.order), self.u0))

    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """Compiled form: that of :meth:`lti`."""
        return cached_view(self, arm, lambda: self.lti().compiled_law(arm))

    def _v(self, arm, t, xc, x, ref):
        y = self.sensors.measure(arm, x, xc[-2:], t, interval=self.sample_time)
        r = np.concatenate((ref[0], ref[1]))
        f = reference_feedforward(arm, ref) if self.feedforward == "rigid" else np.zeros(0)
        return np.concatenate((y - self.y0, r - self.r0, f))

    def output(self, arm, t, xc, x, ref):
        v = self._v(arm, t, xc, x, ref)
        return self.u0 + self.Cc @ xc[:-2] + self.Dc @ v  # tau = u0 + Cc xi + Dc v

    def update(self, arm, t, xc, x, ref, tau):
        v = self._v(arm, t, xc, x, ref)
        return np.concatenate((self.Ac @ xc[:-2] + self.Bc @ v, tau))  # xi+ = Ac xi + Bc v

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ReducedLQG) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def _names(self):
        xi = tuple(f"xi_{i + 1}" for i in range(self.order))
        v = tuple(f"{s}_dev" for s in self.sensors.outputs) + tuple(
            f"{s}_dev" for s in REFERENCE_INPUTS) + (
            ("tau1_ff", "tau2_ff") if self.feedforward == "rigid" else ())
        return xi, v

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: the four matrices with signal names, sensors, pose values."""
        xi, v = self._names()
        tau = ("tau1", "tau2")
        return {"kind": self.kind, "sample_time": self.sample_time,
                "gains": {"Ac": named_matrix(self.Ac, xi, xi),
                          "Bc": named_matrix(self.Bc, xi, v),
                          "Cc": named_matrix(self.Cc, tau, xi),
                          "Dc": named_matrix(self.Dc, tau, v)},
                "sensors": self.sensors.to_dict(), "y0": self.y0.tolist(),
                "r0": self.r0.tolist(), "u0": self.u0.tolist(),
                **({"feedforward": self.feedforward} if self.feedforward != "none" else {})}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ReducedLQG:
        """Inverse of :meth:`to_dict`."""
        keys = {"kind", "sample_time", "gains", "sensors", "y0", "r0", "u0"}
        if not isinstance(data, dict) or not keys <= set(data) <= keys | {"feedforward"}:
            raise ParameterError(f"reduced LQG description must have the keys {sorted(keys)} "
                                 "(and feedforward)")
        ff = data.get("feedforward", "none")
        m = 4 + (2 if ff == "rigid" else 0)
        g = data["gains"]
        if not isinstance(g, dict) or set(g) != {"Ac", "Bc", "Cc", "Dc"}:
            raise ParameterError("reduced LQG gains must be Ac, Bc, Cc, Dc")
        sensors = Sensors.from_dict(data["sensors"])
        k = len(g["Ac"]["rows"])
        probe = cls(Ac=np.zeros((k, k)), Bc=np.zeros((k, len(sensors.outputs) + m)),
                    Cc=np.zeros((2, k)), Dc=np.zeros((2, len(sensors.outputs) + m)),
                    sample_time=data["sample_time"], sensors=sensors, y0=data["y0"],
                    r0=data["r0"], u0=data["u0"], feedforward=ff)
        xi, v = probe._names()
        tau = ("tau1", "tau2")
        mats = {name: read_labelled(f"gains.{name}", g[name], rows, cols) for name, rows, cols in
                (("Ac", xi, xi), ("Bc", xi, v), ("Cc", tau, xi), ("Dc", tau, v))}
        return cls(**mats, sample_time=data["sample_time"], sensors=sensors, y0=data["y0"],
                   r0=data["r0"], u0=data["u0"], feedforward=ff)


@dataclass(frozen=True, eq=False)
class LQGReduction:
    """Result of :func:`reduce_lqg`.

    Attributes
    ----------
    controller : ReducedLQG
    full_order, order : int
        States of the full controller (n_x + 2) and of the reduced one.
    unstable_states : int
        Controller poles with ``|z| >= 1`` kept exactly.
    hankel_singular_values : ndarray
        Of the stable part, largest first; the first dropped one bounds the error.
    stability, full_stability : dict or None
        :func:`flexctl.design.closed_loop.stability_verdict` of the loop closed on the arm
        by the reduced and the full controller (with ``arm``).
    sensitivity_peak, full_sensitivity_peak : dict or None
        Input sensitivity peak (``value``, ``frequency_hz``) of both loops, from
        :func:`flexctl.analyze`.
    """

    controller: ReducedLQG
    full_order: int
    order: int
    unstable_states: int
    hankel_singular_values: np.ndarray
    stability: dict[str, Any] | None = None
    full_stability: dict[str, Any] | None = None
    sensitivity_peak: dict[str, float] | None = None
    full_sensitivity_peak: dict[str, float] | None = None


def reduce_lqg(lqg: LQGController, order: int, *, arm: FlexibleArm | None = None,
               pose: tuple[float, float] | None = None) -> LQGReduction:
    """Balanced truncation of a sampled LQG controller to ``order`` states.

    Parameters
    ----------
    lqg : LQGController
        Sampled, no computation delay.
    order : int
        States of the reduced controller; at least its unstable poles' count. States
        that do not reach the torque (Hankel singular value zero) are dropped even
        when ``order`` asks for them, so ``LQGReduction.order`` may be smaller.
    arm : FlexibleArm, optional
        With the arm, the reduced and the full loops are checked: stability
        verdict and input sensitivity peak at ``pose`` (the design pose by default).

    Returns
    -------
    LQGReduction
        The reduced controller starts at the design pose (``xi = 0``); the full
        one starts there too when given ``x_hat0``, else from its first encoder
        reading.

    Raises
    ------
    DesignError
        If ``order`` is below the number of unstable controller poles or above the
        full order.

    Examples
    --------
    A 2 ms LQG of the 2 + 2 element arm (14 states) cut to 11, checked on the arm:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> sys = flexctl.linearize(arm, 0.3, 0.2, outputs=("phi", "gamma", "tip_x", "tip_y"))
    >>> lqg = flexctl.design_lqg(sys, flexctl.design_lqr(sys, sample_time=2e-3),
    ...                          sensors=flexctl.Sensors(noise_std=1e-4), sample_time=2e-3, Qn=1e-3)
    >>> red = flexctl.reduce_lqg(lqg, 11, arm=arm)
    >>> red.full_order, red.order, red.stability["verdict"]
    (14, 11, 'stable')
    >>> print(f"input sensitivity peak {red.sensitivity_peak['value']:.2f} "
    ...       f"(full order {red.full_sensitivity_peak['value']:.2f})")
    input sensitivity peak 5.30 (full order 4.13)
    """
    if not isinstance(lqg, LQGController):
        raise ParameterError(f"lqg must be an LQGController; got {type(lqg).__name__}")
    Ac, Bc, Cc, Dc, r0 = lqg_state_space(lqg)
    full = Ac.shape[0]
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not \
            1 <= order <= full:
        raise DesignError(f"order must be an integer from 1 to {full}; got {order!r}")
    Aw, Bw, Cw, n_u = _split_unstable(Ac, Bc, Cc)
    if order < n_u:
        raise DesignError(f"the controller has {n_u} poles with |z| >= 1, kept exactly: order "
                          f"must be >= {n_u}; got {order}")
    As, Bs, Cs, hsv = _balanced_truncation(Aw[n_u:, n_u:], Bw[n_u:], Cw[:, n_u:], order - n_u)
    Ar = scipy.linalg.block_diag(Aw[:n_u, :n_u], As)
    Br = np.vstack((Bw[:n_u], Bs))
    Cr = np.hstack((Cw[:, :n_u], Cs))
    obs = lqg.observer
    red = ReducedLQG(Ac=Ar, Bc=Br, Cc=Cr, Dc=Dc, sample_time=lqg.sample_time,
                     sensors=lqg.sensors, y0=obs.y0, r0=r0, u0=obs.u0,
                     feedforward=lqg.feedforward)
    out = dict(controller=red, full_order=full, order=red.order, unstable_states=int(n_u),
               hankel_singular_values=hsv)
    if arm is not None:
        from .analysis import analyze
        from .closed_loop import stability_verdict

        if pose is None:
            pose = red.design_pose

        def peak(c):
            pk = analyze(arm, c, pose).sensitivity_peak("input")
            return {"value": float(pk.value), "frequency_hz": float(pk.frequency_hz)}

        out.update(stability=stability_verdict(arm, red, pose),
                   full_stability=stability_verdict(arm, lqg, pose),
                   sensitivity_peak=peak(red), full_sensitivity_peak=peak(lqg))
    return LQGReduction(**out)
