r"""Linear models of the arm about a pose, and the arm as a python-control system.

Every pose ``(phi, beta)`` at rest is an equilibrium: at zero torque with zero
deflection in the horizontal plane, under gravity with the static deflection
and the holding torques ``u0`` of :func:`flexctl.model.statics.equilibrium`.
About it the velocity terms ``h`` (quadratic in the rates) drop out, the
accelerations vanish so ``dM/dq`` does not enter, and ``M(q)`` freezes at
``M0 = M(q0)``:

.. math::

    \delta\dot x = A\,\delta x + B\,\delta\tau, \qquad
    A = \begin{bmatrix} 0 & I \\ -M_0^{-1} (K + K_g) & -M_0^{-1} (D + D_c)
    \end{bmatrix}, \qquad
    B = \begin{bmatrix} 0 \\ M_0^{-1} B_\tau \end{bmatrix},

with ``K``, ``D``, ``B_tau`` the model's stiffness, damping and input
matrices, ``K_g = dG/dq`` the gravity stiffness at ``q0`` and ``D_c`` the
slope of the smoothed Coulomb friction at rest (``coulomb_friction /
friction_velocity`` on each motor rate). :func:`linearize` builds this in
closed form, with the output matrices of :func:`output_matrices`;
:func:`linearize_numeric` differentiates the nonlinear dynamics about any
state (moving or deflected) by central differences. :func:`to_iosystem` wraps the nonlinear arm as a
:class:`control.NonlinearIOSystem`.

Output catalogue (names follow python-control's rules, no dots):

``phi``, ``beta`` and every coordinate name (``U1_3``, ``U2_4``, ...)
    Generalized coordinates, rad or m.
``dphi``, ``dbeta`` and every rate name (``dU1_2``, ...)
    Generalized rates, rad/s or m/s.
``theta2``, ``dtheta2``
    Joint-2 angle ``beta - phi`` (rad) and its rate (rad/s).
``gamma``
    Joint-2 motor angle ``beta - phi - s1`` (rad), what its encoder reads. When
    link 1's tip slope is condensed (``joint2_inertia = 0``) it is
    ``s1 = -(tau2 + K . U1) / k`` and depends on ``tau2`` directly, so the
    linear model has a feedthrough ``D[gamma, tau2] = 1 / k``; with a housing
    inertia ``s1`` is a state and the feedthrough is exactly zero.
``dgamma``
    Motor rate ``dbeta - dphi - ds1`` (rad/s); with the slope condensed, at
    constant torque, ``dbeta - dphi + K . dU1 / k`` (the ``d tau2 / dt`` term is
    left out). The joint-2 damping and friction act on it.
``tip_x``, ``tip_y``
    Tip position in the base frame (m).
``tip_deflection``
    Offset of the tip from the rigid arm at the same joint angles, measured
    along link 2's normal: ``U2_m + cos(beta - phi) U1_n`` (m).
``joint2_deflection``
    Deflection of link 1's free end (joint 2), ``U1_n`` (m).
``tip_acceleration``
    Acceleration of the tip along the normal of link 2's root axis,
    ``n = (-sin beta, cos beta)``: what a tip accelerometer with its sensitive axis across
    the link reads (m/s^2, the small tip slope neglected). The tip is a point mass moved only
    by the link's elastic and damping forces, so the torques reach it through the states: the
    feedthrough of the linear model is zero (to round-off).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import control as ct
import numpy as np
import scipy.linalg

from ..errors import ParameterError
from .base import ArmBase, check_arm
from .parameters import check_real
from .statics import equilibrium

__all__ = [
    "DEFAULT_OUTPUTS",
    "DERIVED_OUTPUTS",
    "INPUT_NAMES",
    "OperatingPoint",
    "linearize",
    "linearize_numeric",
    "operating_point",
    "output_function",
    "output_matrices",
    "output_names",
    "to_iosystem",
    "zoh",
]

#: Inputs of every system built here: joint torques in N m.
INPUT_NAMES = ("tau1", "tau2")
#: Default outputs: the two motor encoders, the tip position and the tip deflection.
DEFAULT_OUTPUTS = ("phi", "gamma", "tip_x", "tip_y", "tip_deflection")
#: Outputs beyond the coordinate and rate names.
DERIVED_OUTPUTS = (
    "theta2", "dtheta2", "gamma", "dgamma", "tip_x", "tip_y", "tip_deflection",
    "joint2_deflection", "tip_acceleration",
)


@dataclass(frozen=True, eq=False)
class OperatingPoint:
    """Where a linear model was taken.

    Parameters
    ----------
    x0 : ndarray, shape (n_x,)
        State, ordered as ``arm.state_names``.
    u0 : ndarray, shape (2,)
        Joint torques (tau1, tau2) in N m.
    pose : (float, float)
        Joint angles (phi, beta) of ``x0`` in rad.
    y0 : ndarray, shape (n_y,), optional
        Outputs at ``(x0, u0)``; the linear model predicts ``y0 + C dx + D du``.
    dx0 : ndarray, shape (n_x,), optional
        ``f(x0, u0)``: zero at an equilibrium, the drift of a moving state.
    """

    x0: np.ndarray
    u0: np.ndarray
    pose: tuple[float, float]
    y0: np.ndarray | None = None
    dx0: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        x0 = np.array(self.x0, dtype=float).reshape(-1)
        u0 = np.array(self.u0, dtype=float).reshape(-1)
        if u0.shape != (2,):
            raise ParameterError(f"u0 must have shape (2,); got {u0.shape}")
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(u0))):
            raise ParameterError("x0 and u0 must be finite")
        pose = tuple(float(p) for p in self.pose)
        if len(pose) != 2:
            raise ParameterError(f"pose must be a pair (phi, beta); got {self.pose!r}")
        for name in ("y0", "dx0"):
            v = getattr(self, name)
            if v is not None:
                v = np.array(v, dtype=float).reshape(-1)
                v.flags.writeable = False
                object.__setattr__(self, name, v)
        if self.dx0 is not None and self.dx0.shape != x0.shape:
            raise ParameterError(f"dx0 must have shape {x0.shape}; got {self.dx0.shape}")
        x0.flags.writeable = False
        u0.flags.writeable = False
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "u0", u0)
        object.__setattr__(self, "pose", pose)

    @property
    def is_equilibrium(self) -> bool:
        """True if ``f(x0, u0) = 0`` (or unknown and taken at a pose at rest)."""
        return self.dx0 is None or bool(np.all(self.dx0 == 0.0))


def operating_point(sys: ct.StateSpace) -> OperatingPoint:
    """The :class:`OperatingPoint` attached to a linear model by :func:`linearize`.

    Parameters
    ----------
    sys : control.StateSpace
        A model from :func:`linearize` or :func:`linearize_numeric`.

    Returns
    -------
    OperatingPoint
        ``x0`` (n_x,), ``u0`` (2,) in N m, ``pose`` (phi, beta) in rad.

    Raises
    ------
    ParameterError
        If ``sys`` carries none (e.g. it was built elsewhere or by combining systems).
    """
    op = getattr(sys, "operating_point", None)
    if not isinstance(op, OperatingPoint):
        raise ParameterError(
            f"system {getattr(sys, 'name', sys)!r} has no operating point; build it with "
            "flexctl.model.linearization.linearize or linearize_numeric"
        )
    return op


# ------------------------------------------------------------------ outputs
def output_names(arm: ArmBase) -> tuple[str, ...]:
    """Every valid output name for ``arm``: coordinates, rates, then derived outputs."""
    return arm.coordinate_names + arm.rate_names + DERIVED_OUTPUTS


def _check_outputs(arm: ArmBase, outputs: Sequence[str] | str) -> tuple[str, ...]:
    if isinstance(outputs, str):
        outputs = (outputs,)
    outputs = tuple(outputs)
    if not outputs:
        raise ParameterError("outputs must name at least one output")
    valid = output_names(arm)
    bad = [o for o in outputs if o not in valid]
    if bad:
        raise ParameterError(
            f"unknown output(s) {', '.join(map(repr, bad))}; valid outputs: {', '.join(valid)}"
        )
    if len(set(outputs)) != len(outputs):
        raise ParameterError(f"outputs must not repeat a name; got {outputs}")
    return outputs


def output_function(
    arm: ArmBase, outputs: Sequence[str] = DEFAULT_OUTPUTS
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """Nonlinear output map ``y(x, tau)``.

    Parameters
    ----------
    arm : FlexibleArm
    outputs : sequence of str
        Output names (see the module docstring).

    Returns
    -------
    callable
        ``y(x, tau)`` with ``x`` shape (..., n_x) and ``tau`` shape (..., 2)
        (broadcast against each other), returning shape (..., n_y) in SI units.
    """
    outputs = _check_outputs(arm, outputs)
    nq = arm.n_q
    index = {name: k for k, name in enumerate(arm.state_names)}
    b2 = arm.input_matrix[:, 1]  # dgamma/dt at constant torque = b2 . dq

    def y(x: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        tau = np.zeros(2) if tau is None else np.asarray(tau, dtype=float)
        q, dq = x[..., :nq], x[..., nq:]
        tip = None
        cols = []
        for name in outputs:
            if name in index:
                v = x[..., index[name]]
            elif name == "theta2":
                v = q[..., arm.i_beta] - q[..., arm.i_phi]
            elif name == "dtheta2":
                v = dq[..., arm.i_beta] - dq[..., arm.i_phi]
            elif name == "gamma":
                v = arm.gamma(q, tau[..., 1])
            elif name == "dgamma":
                v = dq @ b2
            elif name in ("tip_x", "tip_y"):
                if tip is None:
                    tip = arm.tip_position(q)
                v = tip[..., 0 if name == "tip_x" else 1]
            elif name == "tip_deflection":
                v = arm.tip_deflection(q)
            elif name == "tip_acceleration":
                v = _tip_acceleration(arm, x, tau)
            else:  # joint2_deflection
                v = arm.joint2_deflection(q)
            cols.append(np.broadcast_to(v, np.broadcast_shapes(x.shape[:-1], tau.shape[:-1])))
        return np.stack(cols, axis=-1)

    y.outputs = outputs  # type: ignore[attr-defined]
    return y


def _tip_acceleration(arm: ArmBase, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Tip acceleration along link 2's root normal in m/s^2; x (..., n_x), tau (..., 2)."""
    shape = np.broadcast_shapes(x.shape[:-1], tau.shape[:-1])
    X = np.broadcast_to(x, shape + x.shape[-1:]).reshape(-1, arm.n_x)
    T = np.broadcast_to(tau, shape + (2,)).reshape(-1, 2)
    nq, n = arm.n_q, arm.n
    out = np.empty(X.shape[0])
    for k, (xk, tk) in enumerate(zip(X, T)):
        q, dq = xk[:nq], xk[nq:]
        dd = arm.accelerations(q, dq, tk)
        phi, beta, d_phi, d_beta = q[arm.i_phi], q[arm.i_beta], dq[arm.i_phi], dq[arm.i_beta]
        u1, du1, ddu1 = q[n - 1], dq[n - 1], dd[n - 1]
        u2, ddu2 = q[n + arm.m - 1], dd[n + arm.m - 1]
        # d2/dt2 of Q(a) (X, U) = Q(a) [(0, U'') + 2 a' R (0, U') + a'' R (X, U) - a'^2 (X, U)],
        # R the quarter turn; its component along n = Q(beta) e_y
        a2 = ddu2 + dd[arm.i_beta] * arm.l2 - d_beta**2 * u2
        w1 = -2 * d_phi * du1 - dd[arm.i_phi] * u1 - d_phi**2 * arm.l1
        w2 = ddu1 + dd[arm.i_phi] * arm.l1 - d_phi**2 * u1
        d = phi - beta
        out[k] = a2 + np.sin(d) * w1 + np.cos(d) * w2
    return out.reshape(shape)


def output_matrices(
    arm: ArmBase,
    phi: float = 0.0,
    beta: float = 0.0,
    outputs: Sequence[str] = DEFAULT_OUTPUTS,
    *,
    x0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form output matrices about a pose at rest (its static equilibrium).

    Parameters
    ----------
    arm : FlexibleArm
    phi, beta : float
        Pose in rad.
    outputs : sequence of str
        Output names (see the module docstring).
    x0 : ndarray, shape (n_x,), optional
        State about which to differentiate (its angles replace ``phi``,
        ``beta``); by default the equilibrium at the pose (undeformed without
        gravity).

    Returns
    -------
    C : ndarray, shape (n_y, n_x)
    D : ndarray, shape (n_y, 2)
        ``dy = C dx + D dtau`` in SI units.
    """
    outputs = _check_outputs(arm, outputs)
    nq, nx = arm.n_q, arm.n_x
    ip, ib, iu1, iu2 = arm.i_phi, arm.i_beta, arm.i_U1n, arm.n + arm.m - 1
    if x0 is None:
        x0 = equilibrium(arm, (phi, beta)).x0
    else:
        x0 = np.asarray(x0, dtype=float)
        phi, beta = x0[ip], x0[ib]
    us, u2m = x0[iu1], x0[iu2]  # deflections at joint 2 and at the tip
    # with stiffening the tip sits at the shortened lengths l - delta(q) (node_positions)
    l1, l2 = arm.l1, arm.l2
    grad1, grad2 = np.zeros(nq), np.zeros(nq)
    if getattr(arm, "shortening", None) is not None:
        (c1, c2) = arm.link_coordinates
        d1, d2 = arm.foreshortening(x0[:nq])
        l1, l2 = l1 - d1[-1], l2 - d2[-1]
        # d(delta_tip)/du = G_tip u; the tip is each link's last mass point
        (P1, P2) = arm.mass_points
        grad1[c1], grad2[c2] = P1.shortening[-1] @ x0[c1], P2.shortening[-1] @ x0[c2]
    index = {name: k for k, name in enumerate(arm.state_names)}
    C = np.zeros((len(outputs), nx))
    D = np.zeros((len(outputs), 2))
    # gamma = beta - phi + (tau2 + K . U1) / k = b2 . q + tau2 / k, b2 the tau2 column of the
    # input map (virtual work of tau2 on the motor angle)
    g = arm.input_matrix[:, 1]
    sp, cp, sb, cb = np.sin(phi), np.cos(phi), np.sin(beta), np.cos(beta)
    for r, name in enumerate(outputs):
        if name in index:
            C[r, index[name]] = 1.0
        elif name == "theta2":
            C[r, ib], C[r, ip] = 1.0, -1.0
        elif name == "dtheta2":
            C[r, nq + ib], C[r, nq + ip] = 1.0, -1.0
        elif name == "gamma":
            C[r, :nq] = g
            D[r, 1] = arm.gamma_feedthrough
        elif name == "dgamma":
            C[r, nq:] = g
        elif name == "tip_x":  # tip = Q(phi) [l1, U1_n] + Q(beta) [l2, U2_m]
            C[r, :nq] = -cp * grad1 - cb * grad2
            C[r, ip], C[r, iu1] = -l1 * sp - cp * us, C[r, iu1] - sp
            C[r, ib], C[r, iu2] = -l2 * sb - cb * u2m, C[r, iu2] - sb
        elif name == "tip_y":
            C[r, :nq] = -sp * grad1 - sb * grad2
            C[r, ip], C[r, iu1] = l1 * cp - sp * us, C[r, iu1] + cp
            C[r, ib], C[r, iu2] = l2 * cb - sb * u2m, C[r, iu2] + cb
        elif name == "tip_deflection":  # U2_m + cos(beta - phi) U1_n
            sd = np.sin(beta - phi) * us
            C[r, iu2], C[r, iu1] = 1.0, np.cos(beta - phi)
            if sd != 0.0:
                C[r, ib], C[r, ip] = -sd, sd
        elif name == "tip_acceleration":
            # n . d2(tip)/dt2 = c . ddq at rest, c = d(n . tip)/dq;
            # ddq = M0^-1 (B tau - (K + K_g) q - (D + D_c) dq) about the equilibrium
            c = np.zeros(nq)
            cd = np.cos(beta - phi)
            c[ip], c[iu1], c[ib], c[iu2] = arm.l1 * cd - np.sin(phi - beta) * us, cd, arm.l2, 1.0
            K, Dm = arm.stiffness_matrix, arm.damping_matrix
            if arm.g != 0.0:
                K = K + arm.gravity_stiffness(x0[:nq])
            if np.any(arm.friction):
                Dm = Dm + arm.friction_damping()
            minv = arm.solve_mass(x0[:nq], np.hstack((K, Dm, arm.input_matrix)))
            C[r, :nq], C[r, nq:] = -c @ minv[:, :nq], -c @ minv[:, nq : 2 * nq]
            D[r] = c @ minv[:, 2 * nq :]
        else:  # joint2_deflection
            C[r, iu1] = 1.0
    return C, D


# ------------------------------------------------------------ linear models
def _statespace(arm, A, B, C, D, outputs, name, op, states=None) -> ct.StateSpace:
    states = arm.state_names if states is None else states
    sys = ct.ss(A, B, C, D, states=list(states), inputs=list(INPUT_NAMES),
                outputs=list(outputs), name=name)
    sys.operating_point = op
    return sys


def linearize(
    arm: ArmBase,
    phi: float = 0.0,
    beta: float = 0.0,
    *,
    outputs: Sequence[str] = DEFAULT_OUTPUTS,
    joints: Literal["free", "locked"] = "free",
    name: str | None = None,
) -> ct.StateSpace:
    """Closed-form linear model about the static equilibrium at a pose.

    Parameters
    ----------
    arm : FlexibleArm
    phi, beta : float
        Pose in rad. In the horizontal plane every such pose is an equilibrium
        at zero torque and zero deflection; under gravity the model is taken
        about the deflected equilibrium with its holding torques
        (:func:`flexctl.model.statics.equilibrium`).
    outputs : sequence of str
        Output names (see the module docstring); default :data:`DEFAULT_OUTPUTS`.
    joints : {"free", "locked"}
        ``"free"``: the whole arm, both joints driven by their torques.
        ``"locked"``: phi and beta held at the pose (the clamped structure of
        ``modal_analysis(..., joints="locked")``): only the deflections and their
        rates are states, and the torques act on them directly through the
        input map's deflection rows (tau2 bends link 1's tip through its slope).
    name : str, optional
        System name; by default ``"arm_lin"`` (``"arm_lin_locked"`` when locked).

    Returns
    -------
    control.StateSpace
        States ``arm.state_names`` (deviations from the equilibrium; without phi,
        beta and their rates when locked), inputs ``tau1, tau2`` (deviations from
        the holding torques, N m), the requested outputs. Its
        :class:`OperatingPoint` is ``sys.operating_point`` (or
        :func:`operating_point`): ``x0``, ``u0`` the equilibrium, ``dx0`` zero.

    Notes
    -----
    The smoothed Coulomb friction enters as its slope at rest, a viscous
    damper ``coulomb_friction / friction_velocity`` on each motor rate: the
    linear model is valid for rates well below ``friction_velocity``.

    Examples
    --------
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> sys = flexctl.linearize(arm, 0.768, 0.384, outputs=("phi", "gamma", "tip_deflection"))
    >>> sys.nstates, sys.input_labels, sys.output_labels
    (12, ['tau1', 'tau2'], ['phi', 'gamma', 'tip_deflection'])
    >>> op = sys.operating_point            # the pose in rad, the holding torque in N m
    >>> op.pose, op.u0.tolist()
    ((0.768, 0.384), [0.0, 0.0])
    """
    check_arm(arm)
    if joints not in ("free", "locked"):
        raise ParameterError(f"joints must be 'free' or 'locked'; got {joints!r}")
    outputs = _check_outputs(arm, outputs)
    phi, beta = check_real("phi", phi), check_real("beta", beta)
    eq = equilibrium(arm, (phi, beta))
    x0, u0 = np.array(eq.x0), np.array(eq.u0)
    nq = arm.n_q
    # M0 at the equilibrium; h (quadratic in dq) and dM/dq * ddq0 (ddq0 = 0) vanish there
    K, D = arm.stiffness_matrix, arm.damping_matrix
    if arm.g != 0.0:
        K = K + arm.gravity_stiffness(x0[:nq])
    if np.any(arm.friction):
        D = D + arm.friction_damping()
    blocks = (K, D, arm.input_matrix)
    if joints == "free":
        nk = nq
        keep = np.arange(arm.n_x)
        minv = arm.solve_mass(x0[:nq], np.hstack(blocks))
    else:
        nk = arm.n_flex  # the elastic coordinates (deflections, dynamic slopes) come first in q
        keep = np.concatenate((np.arange(nk), nq + np.arange(nk)))
        M0 = arm.mass_matrix(x0[:nq])[:nk, :nk]
        minv = np.linalg.solve(M0, np.hstack([b[:nk, :nk] for b in blocks[:2]]
                                             + [blocks[2][:nk]]))
    A = np.zeros((2 * nk, 2 * nk))
    A[:nk, nk:] = np.eye(nk)                  # d(q)/dt = dq
    A[nk:, :nk] = -minv[:, :nk]               # -M0^-1 (K + K_g)
    A[nk:, nk:] = -minv[:, nk : 2 * nk]       # -M0^-1 (D + D_c)
    B = np.zeros((2 * nk, 2))
    B[nk:] = minv[:, 2 * nk :]                # M0^-1 B_tau
    C, D = output_matrices(arm, phi, beta, outputs, x0=x0)
    y0 = output_function(arm, outputs)(x0, u0)
    op = OperatingPoint(x0=x0[keep], u0=u0, pose=(float(phi), float(beta)), y0=y0,
                        dx0=np.zeros(keep.size))
    default = "arm_lin" if joints == "free" else "arm_lin_locked"
    return _statespace(arm, A, B, C[:, keep], D, outputs, name or default, op,
                       states=[arm.state_names[i] for i in keep])


def linearize_numeric(
    arm: ArmBase,
    x0: np.ndarray,
    u0: np.ndarray | None = None,
    *,
    outputs: Sequence[str] = DEFAULT_OUTPUTS,
    eps: float = 1e-6,
    name: str | None = None,
) -> ct.StateSpace:
    """Jacobian linearisation about any state by central differences.

    For a moving or deflected state ``x0`` is not an equilibrium: the model
    describes deviations from the trajectory through it,
    ``d(dx)/dt = A dx + B du`` with ``dx = x - x(t)``, and ``f(x0, u0)`` is
    kept as ``operating_point.dx0``.

    Parameters
    ----------
    arm : FlexibleArm
    x0 : ndarray, shape (n_x,)
        State, ordered as ``arm.state_names``.
    u0 : ndarray, shape (2,), optional
        Torques in N m; zero by default.
    outputs : sequence of str
        Output names (see the module docstring).
    eps : float
        Relative step: coordinate k moves by ``eps * max(1, |x0_k|)``.
    name : str, optional
        System name; by default ``"arm_lin"``.

    Returns
    -------
    control.StateSpace
        Named like :func:`linearize`, with ``sys.operating_point``.
    """
    check_arm(arm)
    outputs = _check_outputs(arm, outputs)
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (arm.n_x,) or not np.all(np.isfinite(x0)):
        raise ParameterError(f"x0 must be a finite array of shape ({arm.n_x},); got {x0.shape}")
    u0 = np.zeros(2) if u0 is None else np.asarray(u0, dtype=float)
    if u0.shape != (2,) or not np.all(np.isfinite(u0)):
        raise ParameterError(f"u0 must be a finite array of shape (2,); got {u0.shape}")
    if not (np.isfinite(eps) and eps > 0):
        raise ParameterError(f"eps must be > 0; got {eps!r}")
    yfun = output_function(arm, outputs)
    z0 = np.concatenate((x0, u0))

    def fy(z):
        x, u = z[: arm.n_x], z[arm.n_x :]
        return np.concatenate((arm.dynamics(0.0, x, u), yfun(x, u)))

    J = np.empty((arm.n_x + len(outputs), z0.size))
    for k in range(z0.size):
        h = eps * max(1.0, abs(z0[k]))
        dz = np.zeros_like(z0)
        dz[k] = h
        J[:, k] = (fy(z0 + dz) - fy(z0 - dz)) / (2 * h)  # central difference
    nx = arm.n_x
    A, B, C, D = J[:nx, :nx], J[:nx, nx:], J[nx:, :nx], J[nx:, nx:]
    op = OperatingPoint(x0=x0, u0=u0, pose=(float(x0[arm.i_phi]), float(x0[arm.i_beta])),
                        y0=yfun(x0, u0), dx0=arm.dynamics(0.0, x0, u0))
    return _statespace(arm, A, B, C, D, outputs, name or "arm_lin", op)


# --------------------------------------------------------------- IO system
def to_iosystem(
    arm: ArmBase,
    *,
    outputs: Sequence[str] = DEFAULT_OUTPUTS,
    name: str | None = None,
) -> ct.NonlinearIOSystem:
    """The nonlinear arm as a python-control system.

    Parameters
    ----------
    arm : FlexibleArm
    outputs : sequence of str
        Output names (see the module docstring).
    name : str, optional
        System name; by default ``"arm"``.

    Returns
    -------
    control.NonlinearIOSystem
        ``updfcn(t, x, u, params) = arm.dynamics(t, x, u)``; states
        ``arm.state_names``, inputs ``tau1, tau2`` (N m), the requested
        outputs. Works with ``control.input_output_response``,
        ``control.interconnect``, ``control.find_operating_point`` and
        ``control.linearize(..., copy_names=True)``.
    """
    check_arm(arm)
    outputs = _check_outputs(arm, outputs)
    yfun = output_function(arm, outputs)

    def updfcn(t, x, u, params):
        return arm.dynamics(t, x, u)

    def outfcn(t, x, u, params):
        return yfun(x, u)

    return ct.nlsys(updfcn, outfcn, states=list(arm.state_names), inputs=list(INPUT_NAMES),
                    outputs=list(outputs), name=name or "arm")


def zoh(A: np.ndarray, B: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation: ``exp([[A, B], [0, 0]] ts) = [[Ad, Bd], [0, I]]``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    ts : float
        Sample time in s.

    Returns
    -------
    Ad : ndarray, shape (n, n)
    Bd : ndarray, shape (n, m)
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * ts, B * ts
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]
