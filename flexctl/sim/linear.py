r"""The compiled form of a control law: a linear controller with sensors and limits.

:class:`CompiledLaw` is the kernel's view of a law on one arm: the readings as maps of
the plant state, the law as arrays (:meth:`flexctl.Controller.compiled_law`), which
:func:`flexctl.sim.fast.simulate_fast` runs in compiled code. Every linear kind derives it
from its one state-space form (:meth:`flexctl.LTIController.compiled_law`); the PD here
states its own (static state feedback: this stage does not import the design stage). With the
plant state ``x`` (n_x,), the controller state ``x_c`` (n_c,), the reference
``r = (phi, beta, dphi, dbeta, ddphi, ddbeta)_ref`` (6,) and the measurement

.. math:: y = \mathrm{quantise}(C_y x + D_{yc} x_c + D_{yt} \tau + n(t)),

the law is

.. math::

    v &= C_c x_c + D_x x + D_y y + D_r r + d_0 + \tau_{ff}(r) + D_g g(r), \qquad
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
equilibrium is linear in them. A scheduled law (a gain schedule) holds ``G`` such laws,
``schedule_laws``, at the points ``schedule_points`` of a scheduling variable
``sigma = c . (x, y, r, x_c)``: its torque and state map are the two bracketing laws'
(:math:`(1 - s) f_j + s f_{j+1}`, clamped to the end laws), added to its own.

A continuous law must not feed ``y`` through to ``v`` (no
algebraic loop), and a sampled one reads ``y`` before the new torque is known, so
its ``D_yt`` is zero (the torque still applied is part of ``x_c`` if needed).

:func:`check_law` evaluates the form in NumPy against the controller's own
``output``/``derivative``/``update`` at random probe points; the compiled path
runs a law only when they agree, and otherwise falls back to the scipy path.

**Quantised encoders.** A quantised loop is discontinuous in the state: the two
paths integrate the same equations with sums in different orders, and where a
reading lands within that round-off of a quantisation step they read one quantum
apart and their runs part by a finite amount (the textbook LQG at 4+4 elements:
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

__all__ = ["CompiledLaw", "check_law", "interval_weights", "reference_vector", "gravity_features",
           "gravity_constants", "gravity_state", "N_REF", "N_GRAVITY"]

#: Length of the reference vector r: angles, rates and accelerations of (phi, beta).
N_REF = 6
#: Length of the gravity features g(r): holding torques and the loads g cos(phi), g cos(beta).
N_GRAVITY = 4


def gravity_constants(arm: FlexibleArm) -> np.ndarray:
    """``(g, sx1, S1.w1, S1.v1, sx2, S2.w2)``: what g(r) needs (6,)
    (:func:`flexctl.model.statics.gravity_basis`)."""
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
    L1, L2 = arm.link_mass
    return {"I1": float(arm.J1 + L1.second + arm.Gamma * arm.l1**2 + arm.Jh2),
            "I2": float(arm.J2 + L2.second + arm.Jp),
            "a": float(arm.l1 * L2.first)}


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


def interval_weights(points: np.ndarray, sigma: float) -> tuple[int, int, float]:
    """``(j, k, s)``: the points bracketing ``sigma`` in the increasing grid ``points`` and
    the weight ``s`` of the second (a value is ``(1 - s) f_j + s f_k``), clamped to the end
    points (``j = k``, ``s = 0`` outside the grid): the interpolation of every gain schedule.
    A value that is not finite (a run that has blown up) takes the first law, as the
    kernels and the generated C do."""
    if not np.isfinite(sigma) or sigma <= points[0]:
        return 0, 0, 0.0
    if sigma >= points[-1]:
        return points.size - 1, points.size - 1, 0.0
    j = int(np.searchsorted(points, sigma, side="right")) - 1
    return j, j + 1, float((sigma - points[j]) / (points[j + 1] - points[j]))


def reference_vector(ref) -> np.ndarray:
    """``r`` (6,) from a reference sample ``(theta, dtheta, ddtheta)``."""
    return np.concatenate([np.asarray(v, dtype=float).reshape(2) for v in ref])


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
        Grid of the scheduling variable, strictly increasing (none: an unscheduled law).
    schedule_selector : ndarray, shape (n_x + p + 6 + n_c,)
        ``c`` of ``sigma = c . (x, y, r, x_c)``; a continuous law's may not read ``y``.
    schedule_laws : tuple of CompiledLaw, length G
        The law at each point (unscheduled, with this law's ``n_x``, ``n_c`` and ``p``;
        their readings and limits are this law's).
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
    schedule_laws: tuple[CompiledLaw, ...] = ()
    Cy: np.ndarray | None = None
    Dyc: np.ndarray | None = None
    Dyt: np.ndarray | None = None
    quantization: float = 0.0
    n_quantized: int = 0
    noise: Callable[[float], np.ndarray] | None = None
    noise_interval: float = 1e-3
    feedforward: bool = False
    limit: np.ndarray = field(default_factory=lambda: np.full(2, np.inf))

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
        shapes.update(schedule_points=(G,), schedule_selector=(n + p + N_REF + c,))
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
        laws = tuple(self.schedule_laws)
        if len(laws) != G or any(not isinstance(w, CompiledLaw) or w.schedule_laws
                                 or (w.n_x, w.n_c, w.n_y) != (n, c, p) for w in laws):
            raise ParameterError(f"CompiledLaw.schedule_laws must be {G} unscheduled laws with "
                                 f"n_x = {n}, n_c = {c} and p = {p}, one per point")
        set_(self, "schedule_laws", laws)
        if self.sample_time is None and np.any(self.schedule_selector[n:n + p]):
            raise ParameterError("a continuous CompiledLaw's schedule may not read y (it forms "
                                 "its torque before it reads)")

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
        return bool(np.any(self.Df) or np.any(self.Bf)
                    or any(w.uses_feedforward for w in self.schedule_laws))

    @property
    def uses_gravity(self) -> bool:
        """True if the law reads the gravity features g(r)."""
        return bool(np.any(self.Dg) or np.any(self.Bg)
                    or any(w.uses_gravity for w in self.schedule_laws))

    def reduced(self, T2: np.ndarray) -> CompiledLaw:
        """The law on reduced plant coordinates ``y_r`` with ``x = T2 y_r`` (T2 (n_x, k))."""
        n = self.n_x
        sel = self.schedule_selector
        return CompiledLaw(**{**self.__dict__, "n_x": T2.shape[1], "Dx": self.Dx @ T2,
                            "Bx": self.Bx @ T2, "Cy": self.Cy @ T2,
                            "schedule_selector": np.concatenate((sel[:n] @ T2, sel[n:])),
                            "schedule_laws": tuple(w.reduced(T2) for w in self.schedule_laws)})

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

    def schedule_weights(self, x: np.ndarray, y: np.ndarray, r: np.ndarray,
                         xc: np.ndarray) -> tuple[int, int, float]:
        """``(j, k, s)``: the bracketing points and the weight ``s`` of the second at
        ``sigma = c . (x, y, r, x_c)``, clamped to the end points (``s = 0`` there)."""
        sigma = float(self.schedule_selector @ np.concatenate((x, y, r, xc)))
        return interval_weights(self.schedule_points, sigma)

    def _own_torque(self, x, xc, y, r, ff, gf) -> np.ndarray:
        v = self.Cc @ xc + self.Dx @ x + self.Dy @ y + self.Dr @ r + self.d0
        if np.any(self.Df):
            v = v + self.Df @ ff
        if gf is not None:
            v = v + self.Dg @ gf
        return v

    def _own_state(self, x, xc, y, r, tau, v, ff, gf) -> np.ndarray:
        out = (self.Ac @ xc + self.Bx @ x + self.By @ y + self.Br @ r + self.Bu @ tau
               + self.Bv @ v + self.b0)
        if ff is not None:
            out = out + self.Bf @ ff
        if gf is not None:
            out = out + self.Bg @ gf
        return out

    def torque(self, x, xc, y, r, ff, gf=None) -> tuple[np.ndarray, np.ndarray]:
        """(v, u): the unlimited and the controller-limited torque in N m."""
        v = self._own_torque(x, xc, y, r, ff, gf)
        if self.schedule_laws:
            j, k, s = self.schedule_weights(x, y, r, xc)
            laws = self.schedule_laws
            v = v + (1.0 - s) * laws[j]._own_torque(x, xc, y, r, ff, gf)
            if s:
                v = v + s * laws[k]._own_torque(x, xc, y, r, ff, gf)
        return v, np.clip(v, -self.limit, self.limit)

    def state_map(self, x, xc, y, r, tau, v, ff=None, gf=None) -> np.ndarray:
        """dx_c/dt (continuous) or x_c at the next sample (sampled)."""
        out = self._own_state(x, xc, y, r, tau, v, ff, gf)
        if self.schedule_laws:
            j, k, s = self.schedule_weights(x, y, r, xc)
            laws = self.schedule_laws
            out = out + (1.0 - s) * laws[j]._own_state(x, xc, y, r, tau, v, ff, gf)
            if s:
                out = out + s * laws[k]._own_state(x, xc, y, r, tau, v, ff, gf)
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
