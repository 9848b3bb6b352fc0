r"""Static equilibria of the arm: deflection and holding torques at a pose.

In a vertical plane (``gravity > 0``) a pose ``(phi, beta)`` is held at rest
only by torques ``u0``, and the links sag under their weight. The equilibrium
solves the static equations with the joint angles fixed,

.. math:: K q + G(q) = B_\tau u_0,

``n_q`` equations for the ``n_flex`` elastic coordinates and the two torques.
With the angles fixed the gravity forces on the elastic coordinates do not
depend on the deflections, and the joint rows depend on them linearly (the
moment arms), so the equilibrium is found exactly, in closed form, without
iteration. In the rigid limit the torques
tend to

.. math::

    \tau_2 = g \cos\beta\,(\rho_2 l_2^2 / 2 + m_p l_2), \qquad
    \tau_1 = g \cos\phi\,(\rho_1 l_1^2 / 2 + (m_{j2} + \rho_2 l_2 + m_p) l_1) + \tau_2 .

In the horizontal plane every pose is an equilibrium with zero deflection and
zero torque.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .base import ArmBase, check_arm
from .parameters import check_real

__all__ = ["Equilibrium", "equilibrium"]


@dataclass(frozen=True, eq=False)
class Equilibrium:
    """A static equilibrium of the arm.

    Attributes
    ----------
    x0 : ndarray, shape (n_x,)
        State at rest: the joint angles of ``pose``, the static deflections
        (and tip slopes when they are coordinates), zero rates.
    u0 : ndarray, shape (2,)
        Holding torques (tau1, tau2) in N m.
    pose : (float, float)
        (phi, beta) in rad.
    """

    x0: np.ndarray
    u0: np.ndarray
    pose: tuple[float, float]

    def __post_init__(self) -> None:
        for name in ("x0", "u0"):
            v = np.array(getattr(self, name), dtype=float).reshape(-1)
            v.flags.writeable = False
            object.__setattr__(self, name, v)

    def __iter__(self):
        """Unpack as ``x0, u0 = equilibrium(arm, pose)``."""
        return iter((self.x0, self.u0))


def _pose(pose) -> tuple[float, float]:
    try:
        items = tuple(pose)
    except TypeError:
        raise ParameterError(f"pose must be a pair (phi, beta) in rad; got {pose!r}") from None
    if len(items) != 2:
        raise ParameterError(f"pose must be a pair (phi, beta) in rad; got {pose!r}")
    return check_real("pose[phi]", items[0]), check_real("pose[beta]", items[1])


def equilibrium(arm: ArmBase, pose: tuple[float, float] = (0.0, 0.0)) -> Equilibrium:
    """The deflected static equilibrium of ``arm`` at ``pose`` and its holding torques.

    Parameters
    ----------
    arm : FlexibleArm
    pose : (float, float)
        Joint angles (phi, beta) in rad.

    Returns
    -------
    Equilibrium
        ``x0`` (n_x,) at rest and ``u0`` (2,) in N m with
        ``arm.dynamics(0, x0, u0) == 0`` to round-off. Without gravity ``x0``
        is the undeformed pose and ``u0`` zero.

    Notes
    -----
    With the angles fixed the elastic rows read ``K_ff q_f = B_f u0 - G_f``,
    with ``G_f = g (cos(phi) S1, cos(beta) S2)`` independent of the
    deflections and ``B_f`` nonzero only in its tau2 column on link 1. So
    ``q_f = -g cos(phi) w1 - g cos(beta) w2 + tau2 v1`` with three fixed
    solutions of ``K_ff`` (computed once per arm), and the two joint rows give
    the torques in closed form:
    ``tau2 = g cos(beta) (sx2 + g sin(beta) S2.w2)`` and
    ``tau1 = tau2 + g (cos(phi) sx1 - sin(phi) S1.U1)``, with ``S1``, ``S2`` the links'
    gravity loads (the nodal masses when lumped, link 2 carried at link 1's tip) and
    ``sx1``, ``sx2`` their first moments.

    Examples
    --------
    The arm held level in a vertical plane: the links sag, and the motors hold them:

    >>> p = flexctl.ArmParameters(n_elements=(2, 2), gravity=flexctl.STANDARD_GRAVITY)
    >>> eq = flexctl.equilibrium(flexctl.FlexibleArm(p), (0.0, 0.0))
    >>> print(eq.u0.round(4), eq.x0.shape)              # N m
    [0.4236 0.05  ] (12,)
    >>> print(f"link 2 tip deflection {1e3 * eq.x0[3]:.2f} mm")
    link 2 tip deflection -3.21 mm
    """
    check_arm(arm)
    phi, beta = _pose(pose)
    x0 = arm.pose_state(phi, beta)
    if arm.g == 0.0:
        return Equilibrium(x0=x0, u0=np.zeros(2), pose=(phi, beta))
    w1, w2, v1, (sx1, a1, b1, sx2, a2) = gravity_basis(arm)
    g = arm.g
    cp, sp, cb, sb = np.cos(phi), np.sin(phi), np.cos(beta), np.sin(beta)
    tau2 = g * cb * (sx2 + g * sb * a2)
    su1 = -g * cp * a1 + tau2 * b1  # S1 . U1
    tau1 = tau2 + g * (cp * sx1 - sp * su1)
    x0[: arm.n_flex] = -g * cp * w1 - g * cb * w2 + tau2 * v1
    return Equilibrium(x0=x0, u0=np.array([tau1, tau2]), pose=(phi, beta))


def gravity_basis(arm: ArmBase):
    """``w1, w2, v1`` (n_flex,) and the sums the torques need, cached on the arm."""
    cached = getattr(arm, "_statics_basis", None)
    if cached is not None:
        return cached
    nf, (c1, c2), L2 = arm.n_flex, arm.link_coordinates, arm.link_mass[1]
    S1, x1 = arm.link1_gravity()
    rhs = np.zeros((nf, 3))
    rhs[c1, 0] = S1  # unit-gravity loads of link 1 (with link 2 at its tip)
    rhs[c2, 1] = L2.load
    rhs[:, 2] = arm.input_matrix[:nf, 1]  # tau2 on the elastic coordinates
    W = np.linalg.solve(arm.stiffness_matrix[:nf, :nf], rhs)
    w1, w2, v1 = W.T
    sums = (x1, S1 @ w1[c1], S1 @ v1[c1], L2.first, L2.load @ w2[c2])
    out = (w1, w2, v1, sums)
    arm._statics_basis = out
    return out
