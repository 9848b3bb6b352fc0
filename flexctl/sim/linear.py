r"""The compiled form of a control law: a linear controller with sensors and limits.

:class:`CompiledLaw` is the kernel's view of a law on one arm: the readings as maps of
the plant state, the law as arrays (:meth:`flexctl.Controller.compiled_law`), which
:func:`flexctl.sim.fast.simulate_fast` runs in compiled code. Every linear kind derives it
from its one state-space form (:meth:`flexctl.LTIController.compiled_law`); the PD here
states its own (static state feedback: this stage does not import the design stage), and
gain schedules theirs. With the
plant state ``x`` (n_x,), the controller state ``x_c`` (n_c,), the reference
``r = (phi, beta, dphi, dbeta, ddphi, ddbeta)_ref`` (6,) and the measurement

.. math:: y = \mathrm{quantise}(C_y x + D_{yc} x_c + D_{yt} \tau + n(t)),

the law is

.. math::

    v &= C_c x_c + D_x x + D_y y + D_r r + d_0 + \tau_{ff}(r) + D_g g(r)
         + K_s(\sigma) (x, r), \qquad
    u = \mathrm{clip}(v, \pm u_{max}), \qquad \tau = \mathrm{clip}(u, \pm\tau_{max}),

    \dot x_c \text{ or } x_c^+ &= A_c x_c + B_x x + B_y y + B_r r + B_u \tau + B_v v
         + B_f \tau_{ff}(r) + B_g g(r) + b_0,

continuous (``sample_time is None``) or updated once per sample with the torque
held in between. ``tau_max`` is the simulation's actuator limit, ``u_max`` the
controller's own; ``B_u`` and ``B_v`` see the applied and the unlimited torque,
which is what anti-windup needs. ``tau_ff`` is the rigid arm's computed torque
along the reference (:func:`flexctl.design.lqr.rigid_feedforward`) when
``feedforward`` is set (a law may also store it, ``B_f``: a computation delay).
Under gravity ``g(r) = (u_1, u_2, g \cos\varphi_r, g \cos\beta_r)`` are the
holding torques of the reference pose and the two gravity loads its static
deflection is linear in (:func:`gravity_features`, closed form as in
:mod:`flexctl.model.statics`), so a law that regulates to the reference pose's
equilibrium is linear in them. A scheduled gain ``K_s(sigma)`` (2, n_x + 6) is
interpolated linearly between ``G`` grid gains at ``sigma = c . x`` (clamped to
the end gains), as :mod:`flexctl.design.scheduling` does.

A continuous law must not feed ``y`` through to ``v`` (no
algebraic loop), and a sampled one reads ``y`` before the new torque is known, so
its ``D_yt`` is zero (the torque still applied is part of ``x_c`` if needed).

:func:`check_law` evaluates the form in NumPy against the controller's own
``output``/``derivative``/``update`` at random probe points; the compiled path
runs a law only when they agree, and otherwise falls back to the scipy path.

**Quantised encoders.** A quantised loop is discontinuous in the state: the two
paths integrate the same equations with sums in different orders, and where a
reading lands within that round-off of a quantisation step they read one quantum
apart and their runs part by a finite amount (the demo's LQG at 4+4 elements:
some 0.7 of the peak). No bound on the states can hold there, so agreement is
stated, and tested, in two parts: the same loop without quantisation agrees with
the scipy path to 1e-9 of the peak, and the quantised readings are the
controller's own: every sample of a compiled run, replayed through the
controller's ``output`` and ``update`` from the run's plant states, gives the run's
torques and controller states to 1e-9.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from ..model.arm import FlexibleArm

__all__ = ["CompiledLaw", "ObserverSchedule", "check_law", "reference_vector", "gravity_features",
           "gravity_constants", "gravity_state", "N_REF", "N_GRAVITY"]

#: Length of the reference vector r: angles, rates and accelerations of (phi, beta).
N_REF = 6
#: Length of the gravity features g(r): holding torques and the loads g cos(phi), g cos(beta).
N_GRAVITY = 4


def gravity_constants(arm: FlexibleArm) -> np.ndarray:
    """``(g, M1_total.X1, M1_total.w1, M1_total.v1, M2.X2, M2.w2)``: what g(r) needs (6,)."""
    from ..model.statics import gravity_basis

    if arm.g == 0.0:
        return np.zeros(6)
    return np.array([arm.g, *gravity_basis(arm)[3]], dtype=float)


def gravity_features(arm: FlexibleArm, r: np.ndarray) -> np.ndarray:
    """g(r) (4,): the holding torques (N m) and ``g cos(phi_r), g cos(beta_r)`` (m/s^2).

    Zero in the horizontal plane. The torques are those of
    :func:`flexctl.model.statics.equilibrium` at the pose ``(r[0], r[1])``.
    """
    g, sx1, a1, b1, sx2, a2 = gravity_constants(arm)
    if g == 0.0:
        return np.zeros(N_GRAVITY)
    cp, sp, cb, sb = np.cos(r[0]), np.sin(r[0]), np.cos(r[1]), np.sin(r[1])
    tau2 = g * cb * (sx2 + g * sb * a2)
    tau1 = tau2 + g * (cp * sx1 - sp * (-g * cp * a1 + tau2 * b1))
    return np.array([tau1, tau2, g * cp, g * cb])


def rigid_arm_constants(arm: FlexibleArm) -> dict[str, float]:
    """``I1``, ``I2``, ``a`` in kg m^2 of the rigid arm's computed torque, tip inertias
    included (see :func:`flexctl.design.lqr.rigid_feedforward_constants`)."""
    return {"I1": float(arm.J1 + arm.M1 @ arm.X1**2 + arm.Gamma * arm.l1**2 + arm.Jh2),
            "I2": float(arm.J2 + arm.M2 @ arm.X2**2 + arm.Jp),
            "a": float(arm.l1 * (arm.M2 @ arm.X2))}


def gravity_state(arm: FlexibleArm) -> np.ndarray:
    """``X_g`` (n_x, 4): the static deflection of the reference pose is ``X_g g(r)``.

    With it the equilibrium state of :func:`flexctl.sim.controllers.reference_state`
    is ``P r + X_g g(r)`` (``P`` puts the angles and rates in place) and its
    torque ``g(r)[:2]``.
    """
    from ..model.statics import gravity_basis

    X = np.zeros((arm.n_x, N_GRAVITY))
    if arm.g != 0.0:
        w1, w2, v1, _ = gravity_basis(arm)
        nf = arm.n_flex
        X[:nf, 1], X[:nf, 2], X[:nf, 3] = v1, -w1, -w2
    return X


def reference_vector(ref) -> np.ndarray:
    """``r`` (6,) from a reference sample ``(theta, dtheta, ddtheta)``."""
    return np.concatenate([np.asarray(v, dtype=float).reshape(2) for v in ref])


OBSERVER_FORMS = ("continuous", "predictor", "current")


@dataclass(frozen=True, eq=False)
class ObserverSchedule:
    r"""An LQG whose matrices all follow a scheduling variable of its own estimate.

    At ``sigma = c . x_c`` (the estimated joint-2 angle) every matrix is interpolated
    linearly between the ``G`` grid designs with one weight, clamped to the end
    designs, and the law runs the LQG's equations with them (products of interpolated
    matrices, so not a linear law with interpolated coefficients). With the measurement
    ``y`` and ``x_ref = P_r r``:

    * ``"continuous"``, ``x_c = x_hat``: ``tau = u0 - K (x_hat - x_ref)``,
      ``dx_hat/dt = A (x_hat - x0) + B (tau - u0) + L e``;
    * sampled, ``x_c = (x[k|k-1], tau[k-1])``: ``x[k|k] = x[k|k-1] + M e`` (``"current"``)
      or ``x[k|k-1]`` (``"predictor"``), ``tau = u0 - K (x[k|k] - x_ref)``, and
      ``x[k+1|k] = x0 + A (x[k|k] - x0) + B (tau - u0)`` (``+ L e`` for the predictor),

    with the innovation ``e = (y - y0) - C (x_hat - x0) - D (u - u0)`` (``u`` the torque
    applied while ``y`` was read). As :class:`flexctl.design.scheduling.ScheduledLQGController`.

    Parameters
    ----------
    form : {"continuous", "predictor", "current"}
    points : ndarray, shape (G,)
        Grid of sigma, strictly increasing.
    selector : ndarray, shape (n_c,)
        ``c`` of ``sigma = c . x_c``.
    A, B, C, D, L, M, K : ndarray
        Shapes (G, n, n), (G, n, 2), (G, p, n), (G, p, 2), (G, n, p), (G, n, p), (G, 2, n).
    x0, u0, y0 : ndarray
        Operating points, shapes (G, n), (G, 2), (G, p).
    Pr : ndarray, shape (n, 6)
        ``x_ref = Pr r``.
    """

    form: str
    points: np.ndarray
    selector: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    L: np.ndarray
    M: np.ndarray
    K: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    y0: np.ndarray
    Pr: np.ndarray

    def __post_init__(self) -> None:
        if self.form not in OBSERVER_FORMS:
            raise ParameterError(f"ObserverSchedule.form must be one of {OBSERVER_FORMS}; "
                                 f"got {self.form!r}")
        G = np.size(self.points)
        n, p = np.shape(self.A)[-1], np.shape(self.C)[1]
        shapes = {"points": (G,), "A": (G, n, n), "B": (G, n, 2), "C": (G, p, n),
                  "D": (G, p, 2), "L": (G, n, p), "M": (G, n, p), "K": (G, 2, n),
                  "x0": (G, n), "u0": (G, 2), "y0": (G, p), "Pr": (n, N_REF)}
        for name, shape in shapes.items():
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != shape or not np.all(np.isfinite(arr)):
                raise ParameterError(f"ObserverSchedule.{name} must be finite, {shape}; got "
                                     f"{arr.shape}")
            object.__setattr__(self, name, np.ascontiguousarray(arr))
        sel = np.ascontiguousarray(np.array(self.selector, dtype=float).reshape(-1))
        object.__setattr__(self, "selector", sel)
        if G < 1 or not np.all(np.diff(self.points) > 0):
            raise ParameterError("ObserverSchedule.points must be strictly increasing")

    @property
    def n_c(self) -> int:
        """Controller states: the estimate, and the previous torque when sampled."""
        n = self.A.shape[1]
        return n if self.form == "continuous" else n + 2

    def matrices(self, xc: np.ndarray) -> dict[str, np.ndarray]:
        """Every matrix interpolated at ``sigma = selector . xc``."""
        pts, sigma = self.points, float(self.selector @ xc)
        if sigma <= pts[0]:
            j = k = 0
            s = 0.0
        elif sigma >= pts[-1]:
            j = k = pts.size - 1
            s = 0.0
        else:
            j = int(np.searchsorted(pts, sigma, side="right")) - 1
            k, s = j + 1, float((sigma - pts[j]) / (pts[j + 1] - pts[j]))
        return {name: (1.0 - s) * getattr(self, name)[j] + s * getattr(self, name)[k]
                for name in ("A", "B", "C", "D", "L", "M", "K", "x0", "u0", "y0")}

    def _estimate(self, xc, y, tau):
        """(m, x_hat used by the output, innovation e, the torque in e)."""
        n = self.A.shape[1]
        m = self.matrices(xc)
        xh = xc[:n]
        u = tau if self.form == "continuous" else xc[n : n + 2]
        e = (y - m["y0"]) - m["C"] @ (xh - m["x0"]) - m["D"] @ (u - m["u0"])
        xf = xh + m["M"] @ e if self.form == "current" else xh
        return m, xh, xf, e

    def output(self, xc: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The torque ``u0 - K (x_hat - x_ref)`` (2,) in N m."""
        m, _, xf, _ = self._estimate(xc, y, np.zeros(2))
        return m["u0"] - m["K"] @ (xf - self.Pr @ r)

    def state(self, xc: np.ndarray, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """dx_c/dt (continuous) or x_c at the next sample (sampled), ``tau`` applied."""
        m, xh, xf, e = self._estimate(xc, y, tau)
        if self.form == "continuous":
            return m["A"] @ (xh - m["x0"]) + m["B"] @ (tau - m["u0"]) + m["L"] @ e
        x_next = m["x0"] + m["A"] @ (xf - m["x0"]) + m["B"] @ (tau - m["u0"])
        if self.form == "predictor":
            x_next = x_next + m["L"] @ e
        return np.concatenate((x_next, tau))


@dataclass(frozen=True, eq=False)
class CompiledLaw:
    """A controller in the linear form the compiled simulation runs (see the module doc).

    Matrix arguments left ``None`` are zero. Shapes: ``n_x`` plant states,
    ``n_c`` controller states, ``p`` measured signals.

    Parameters
    ----------
    n_x, n_c : int
        Plant and controller state dimensions.
    sample_time : float or None
        In s; ``None`` for a continuous law.
    Cc, Dx, Dy, Dr : ndarray
        Output map, shapes (2, n_c), (2, n_x), (2, p), (2, 6).
    d0 : ndarray, shape (2,)
        Constant torque in N m.
    Ac, Bx, By, Br, Bu, Bv : ndarray
        State map, shapes (n_c, n_c), (n_c, n_x), (n_c, p), (n_c, 6), (n_c, 2), (n_c, 2).
    b0 : ndarray, shape (n_c,)
    Bf : ndarray, shape (n_c, 2)
        State map on the rigid feedforward torque (evaluated when set or ``feedforward``).
    Df : ndarray, shape (2, 2)
        Output map on the rigid feedforward torque (``feedforward=True`` adds the identity).
    Dg, Bg : ndarray, shapes (2, 4), (n_c, 4)
        Output and state maps on the gravity features g(r).
    schedule_points : ndarray, shape (G,), optional
        Grid of the scheduling variable ``sigma = schedule_selector . x``, increasing.
    schedule_selector : ndarray, shape (n_x,)
    schedule_gains : ndarray, shape (G, 2, n_x + 6)
        Output map on ``(x, r)`` at each grid point, interpolated linearly.
    Cy, Dyc, Dyt : ndarray
        Measurement map, shapes (p, n_x), (p, n_c), (p, 2).
    quantization : float
        Quantisation step of the first ``n_quantized`` measured signals (0: none).
    n_quantized : int
    noise : callable, optional
        ``noise(t) -> (p,)``, constant on ``[k, k + 1) * noise_interval``.
    noise_interval : float
        In s.
    feedforward : bool
        Add the rigid arm's computed torque along the reference (stored as ``Df`` plus
        the identity; the attribute then reads ``False``).
    limit : ndarray, shape (2,)
        The controller's own output limit in N m (``inf``: none).
    observer : ObserverSchedule, optional
        A scheduled LQG run in its own equations, its output added to ``v`` and its
        state map replacing the linear one (``n_c`` its states).
    """

    n_x: int
    n_c: int = 0
    sample_time: float | None = None
    Cc: np.ndarray | None = None
    Dx: np.ndarray | None = None
    Dy: np.ndarray | None = None
    Dr: np.ndarray | None = None
    d0: np.ndarray | None = None
    Ac: np.ndarray | None = None
    Bx: np.ndarray | None = None
    By: np.ndarray | None = None
    Br: np.ndarray | None = None
    Bu: np.ndarray | None = None
    Bv: np.ndarray | None = None
    b0: np.ndarray | None = None
    Bf: np.ndarray | None = None
    Df: np.ndarray | None = None
    Dg: np.ndarray | None = None
    Bg: np.ndarray | None = None
    schedule_points: np.ndarray | None = None
    schedule_selector: np.ndarray | None = None
    schedule_gains: np.ndarray | None = None
    Cy: np.ndarray | None = None
    Dyc: np.ndarray | None = None
    Dyt: np.ndarray | None = None
    quantization: float = 0.0
    n_quantized: int = 0
    noise: Callable[[float], np.ndarray] | None = None
    noise_interval: float = 1e-3
    feedforward: bool = False
    limit: np.ndarray = field(default_factory=lambda: np.full(2, np.inf))
    observer: ObserverSchedule | None = None

    def __post_init__(self) -> None:
        n, c = int(self.n_x), int(self.n_c)
        p = 0 if self.Cy is None else np.shape(self.Cy)[0]
        set_ = object.__setattr__
        set_(self, "n_x", n)
        set_(self, "n_c", c)
        shapes = {"Cc": (2, c), "Dx": (2, n), "Dy": (2, p), "Dr": (2, N_REF), "d0": (2,),
                  "Ac": (c, c), "Bx": (c, n), "By": (c, p), "Br": (c, N_REF), "Bu": (c, 2),
                  "Bv": (c, 2), "b0": (c,), "Cy": (p, n), "Dyc": (p, c), "Dyt": (p, 2),
                  "limit": (2,), "Bf": (c, 2), "Df": (2, 2), "Dg": (2, N_GRAVITY),
                  "Bg": (c, N_GRAVITY)}
        G = 0 if self.schedule_points is None else np.size(self.schedule_points)
        shapes.update(schedule_points=(G,), schedule_selector=(n,),
                      schedule_gains=(G, 2, n + N_REF))
        for name, shape in shapes.items():
            v = getattr(self, name)
            arr = np.zeros(shape) if v is None else np.array(v, dtype=float)
            if arr.shape != shape:
                raise ParameterError(f"CompiledLaw.{name} must be {shape}; got {arr.shape}")
            if name != "limit" and not np.all(np.isfinite(arr)):
                raise ParameterError(f"CompiledLaw.{name} must be finite")
            set_(self, name, np.ascontiguousarray(arr))
        if self.feedforward:  # the flag is the identity on the feedforward torque
            set_(self, "Df", self.Df + np.eye(2))
            set_(self, "feedforward", False)
        if G and not np.all(np.diff(self.schedule_points) > 0):
            raise ParameterError("CompiledLaw.schedule_points must be strictly increasing")
        if np.any(self.limit <= 0) or np.any(np.isnan(self.limit)):
            raise ParameterError(f"CompiledLaw.limit must be > 0; got {self.limit}")
        if not 0 <= self.n_quantized <= p:
            raise ParameterError(f"n_quantized must be in [0, {p}]; got {self.n_quantized}")
        if self.sample_time is None and np.any(self.Dy):
            raise ParameterError("a continuous CompiledLaw must not feed y through to the torque "
                                 "(an algebraic loop)")
        if self.sample_time is not None and np.any(self.Dyt):
            raise ParameterError("a sampled CompiledLaw reads y before the torque: Dyt must be 0")
        obs = self.observer
        if obs is not None:
            if obs.n_c != c or obs.selector.shape != (c,) or obs.C.shape[1] != p:
                raise ParameterError(f"CompiledLaw.observer must have n_c = {c} states and "
                                     f"p = {p} measured signals")
            if (obs.form == "continuous") != (self.sample_time is None):
                raise ParameterError("CompiledLaw.observer: a continuous form for a continuous "
                                     "law, a sampled one for a sampled law")

    @property
    def n_y(self) -> int:
        """Number of measured signals p."""
        return self.Cy.shape[0]

    @classmethod
    def state_feedback(cls, K: np.ndarray, F: np.ndarray,
                       sample_time: float | None = None) -> CompiledLaw:
        """The static law ``tau = F (theta_ref, dtheta_ref) - K x`` (K (2, n_x), F (2, 4))."""
        K, F = np.asarray(K, dtype=float), np.asarray(F, dtype=float)
        return cls(n_x=K.shape[1], sample_time=sample_time, Dx=-K,
                   Dr=np.hstack((F, np.zeros((2, 2)))))

    @property
    def uses_feedforward(self) -> bool:
        """True if the law reads the rigid feedforward torque (in its output or its state)."""
        return bool(np.any(self.Df) or np.any(self.Bf))

    @property
    def uses_gravity(self) -> bool:
        """True if the law reads the gravity features g(r)."""
        return bool(np.any(self.Dg) or np.any(self.Bg))

    def reduced(self, T2: np.ndarray) -> CompiledLaw:
        """The law on reduced plant coordinates ``y_r`` with ``x = T2 y_r`` (T2 (n_x, k))."""
        G = self.schedule_gains
        n = self.n_x
        Gr = np.concatenate((G[:, :, :n] @ T2, G[:, :, n:]), axis=2)
        return CompiledLaw(**{**self.__dict__, "n_x": T2.shape[1], "Dx": self.Dx @ T2,
                            "Bx": self.Bx @ T2, "Cy": self.Cy @ T2,
                            "schedule_selector": self.schedule_selector @ T2,
                            "schedule_gains": Gr})

    # ------------------------------------------------- NumPy evaluation of the form
    def measure(self, t: float, x: np.ndarray, xc: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The measurement y (p,) at time t."""
        y = self.Cy @ x + self.Dyc @ xc + self.Dyt @ tau
        if self.noise is not None:
            y = y + self.noise(t)
        if self.quantization > 0 and self.n_quantized:
            k, q = self.n_quantized, self.quantization
            y[:k] = q * np.round(y[:k] / q)
        return y

    def scheduled_gain(self, x: np.ndarray) -> np.ndarray:
        """``K_s(sigma)`` (2, n_x + 6) at the plant state ``x``; zeros without a schedule."""
        pts, G = self.schedule_points, self.schedule_gains
        if pts.size == 0:
            return np.zeros((2, self.n_x + N_REF))
        sigma = float(self.schedule_selector @ x)
        if sigma <= pts[0]:
            return G[0]
        if sigma >= pts[-1]:
            return G[-1]
        j = int(np.searchsorted(pts, sigma, side="right")) - 1
        s = (sigma - pts[j]) / (pts[j + 1] - pts[j])
        return (1.0 - s) * G[j] + s * G[j + 1]

    def torque(self, x, xc, y, r, ff, gf=None) -> tuple[np.ndarray, np.ndarray]:
        """(v, u): the unlimited and the controller-limited torque in N m."""
        v = self.Cc @ xc + self.Dx @ x + self.Dy @ y + self.Dr @ r + self.d0
        if np.any(self.Df):
            v = v + self.Df @ ff
        if gf is not None:
            v = v + self.Dg @ gf
        if self.schedule_points.size:
            v = v + self.scheduled_gain(x) @ np.concatenate((x, r))
        if self.observer is not None:
            v = v + self.observer.output(xc, y, r)
        return v, np.clip(v, -self.limit, self.limit)

    def state_map(self, x, xc, y, r, tau, v, ff=None, gf=None) -> np.ndarray:
        """dx_c/dt (continuous) or x_c at the next sample (sampled)."""
        out = (self.Ac @ xc + self.Bx @ x + self.By @ y + self.Br @ r + self.Bu @ tau
               + self.Bv @ v + self.b0)
        if ff is not None:
            out = out + self.Bf @ ff
        if gf is not None:
            out = out + self.Bg @ gf
        if self.observer is not None:
            out = out + self.observer.state(xc, y, tau)
        return out


def check_law(law: CompiledLaw, controller: Any, arm: FlexibleArm, t_final: float,
              feedforward: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
              *, probes: int = 3, rtol: float = 1e-9, seed: int = 7) -> str | None:
    """Compare ``law`` with the controller's own methods; ``None`` if they agree, else why.

    Probes random plant states, controller states, times and references (with the
    controller's limit in force, and without), and compares the torque and the
    state map to ``rtol`` of their size, the state map both with the torque the
    law commands applied and with a different one (an actuator limit acting), since
    observers predict and anti-windup winds back with the applied torque.
    """
    rng = np.random.default_rng(seed)
    nx = arm.n_x
    xc0 = np.asarray(controller.initial_state(arm, arm.pose_state(0.1, -0.2)), dtype=float)
    if xc0.shape != (law.n_c,) or law.n_x != nx:
        return f"state sizes differ: law ({law.n_x}, {law.n_c}), controller ({nx}, {xc0.size})"
    for _ in range(probes):
        x = arm.pose_state(*rng.normal(0, 0.5, 4)) + rng.normal(0, 1e-3, nx)
        xc = xc0 + rng.normal(0, 1e-2, xc0.size)
        t = float(rng.uniform(0.0, t_final if 0 < t_final < np.inf else 1.0))
        ref = tuple(rng.normal(0, 0.5, 2) for _ in range(3))
        r = reference_vector(ref)
        ff = np.zeros(2) if feedforward is None else feedforward(arm, r)
        gf = gravity_features(arm, r)
        want_tau = np.asarray(controller.output(arm, t, xc, x, ref), dtype=float)
        if law.sample_time is None:
            v, u = law.torque(x, xc, np.zeros(law.n_y), r, ff, gf)
        else:
            y = law.measure(t, x, xc, np.zeros(2))
            v, u = law.torque(x, xc, y, r, ff, gf)
        checks = [("torque", u, want_tau)]
        for tau in (u, 0.5 * u - 0.01):  # applied = commanded, and a limit acting
            if law.sample_time is None:
                y = law.measure(t, x, xc, tau)
                want = controller.derivative(arm, t, xc, x, ref, tau)
            else:
                want = controller.update(arm, t, xc, x, ref, tau)
            got = law.state_map(x, xc, y, r, tau, v, ff, gf)
            checks.append(("state map", got, np.asarray(want, dtype=float)))
        for what, got, want in checks:
            if got.shape != want.shape:
                return f"{what} shapes differ: {got.shape} vs {want.shape}"
            scale = max(1.0, float(np.abs(want).max(initial=0.0)))
            if np.abs(got - want).max(initial=0.0) > rtol * scale:
                return f"{what} differs by {np.abs(got - want).max():.3g} at t = {t:.4g} s"
    return None
