r"""The nonlinear model of the planar two-link flexible arm.

Generalized coordinates ``q = (U1_1..U1_n, U2_1..U2_m, [s1], [s2], beta, phi)``
and state ``x = (q, dq/dt)``. The tip slopes ``s1`` (link 1) and ``s2`` (link 2)
are coordinates only when a rotary inertia rides on them (``joint2_inertia > 0``,
``payload_inertia > 0``); otherwise they carry no inertia and are condensed
out. The equations of motion follow from Newton's law for each lumped mass
projected on the coordinates (Kane's method, equivalent to the paper's
Newton-Euler route):

.. math::

    M(q)\,\ddot q + h(q, \dot q) + D \dot q + K q + G(q) + F_c(\dot q) = B_\tau \tau,

with :math:`M = \sum_k M_k J_k^T J_k + \mathrm{diag}(J_2, J_1)` on (beta, phi)
(plus the housing and payload inertias on ``phi + s1`` and ``beta + s2``),
:math:`h = \sum_k M_k J_k^T \dot J_k \dot q`, the gravity forces
:math:`G = \partial V_g / \partial q`, :math:`V_g = g \sum_k M_k y_k`, and the
smoothed Coulomb friction :math:`F_c = \sum_j f_j \tanh(b_j^T \dot q / v_f)\, b_j`
on the motor rates :math:`b_j^T \dot q` (``b_j`` the columns of ``B_tau``).
``M`` has the paper's arrow structure (eq. 31), which
:meth:`FlexibleArm.solve_mass` uses for an O(n + m) solve. The derivation is
in the design notes; the printed equations of the paper have typesetting
errors and are not used.
"""

from __future__ import annotations

import warnings
from typing import Literal

import numpy as np
import scipy.linalg

from ..errors import ConditioningWarning, ParameterError
from . import fem
from .base import ArmBase
from .parameters import ArmParameters, check_real

__all__ = ["FlexibleArm"]


#: Largest condition number of the (diagonally scaled) mass matrix for which the
#: natural frequencies are computed without a warning; beyond it the lowest
#: frequencies can be wrong in the leading digits.
MASS_CONDITION_LIMIT = 1e10


def _scaled_eigh(K: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``K v = lam M v`` with the symmetric Jacobi scaling ``S M S``, ``S = diag(M)^-1/2``.

    The scaling leaves the eigenvalues unchanged and removes the ill-conditioning
    that comes from masses of very different sizes (a nearly massless beam with
    lumped joint masses: ``cond(M)`` 1e12, scaled about 1.4). What remains after
    it is genuine and is reported with a :class:`~flexctl.errors.ConditioningWarning`.
    The eigenvalues are then the Rayleigh quotients of the computed shapes.
    """
    s = 1.0 / np.sqrt(np.diag(M))
    Ms, Ks = M * s[:, None] * s[None, :], K * s[:, None] * s[None, :]
    cond = np.linalg.cond(Ms)
    if not np.isfinite(cond) or cond > MASS_CONDITION_LIMIT:
        warnings.warn(f"mass matrix condition number {cond:.3g} (after diagonal scaling) "
                      f"exceeds {MASS_CONDITION_LIMIT:.0e}: the natural frequencies may be "
                      "wrong; check the masses and inertias of the arm",
                      ConditioningWarning, stacklevel=3)
    lam, vec = scipy.linalg.eigh(Ks, Ms)
    vec = vec * s[:, None]  # back to mass-normalised shapes of (K, M)
    # eigh's eigenvalues carry an absolute error of eps * lam_max, which is large for the
    # low modes when the highest is far up; the Rayleigh quotient v'Kv / v'Mv of the same
    # vectors with the unscaled matrices is accurate to the square of the vector error
    lam = np.einsum("ij,ik,kj->j", vec, K, vec) / np.einsum("ij,ik,kj->j", vec, M, vec)
    order = np.argsort(lam)
    return lam[order], vec[:, order]


class FlexibleArm(ArmBase):
    """Nonlinear FEM model of the two-link flexible arm.

    Parameters
    ----------
    params : ArmParameters, optional
        Arm parameters; the paper's Table I by default.

    Attributes
    ----------
    n, m : int
        Elements of link 1 and link 2.
    n_q, n_x : int
        Number of generalized coordinates (n + m + 2, plus one per dynamic tip
        slope) and states (2 n_q).
    n_flex : int
        Number of elastic coordinates (deflections and dynamic tip slopes), n_q - 2.
    coordinate_names, rate_names, state_names : tuple of str
        ``U1_1..U1_n, U2_1..U2_m, [s1], [s2], beta, phi``, the same with a ``d``
        prefix for rates (``dU1_1``, ``dbeta``, ...), and both together.
    i_s1, i_s2 : int or None
        Indices of the tip slopes of link 1 and link 2 in ``q`` when they are
        coordinates (an inertia rides on them), else ``None``.
    gamma_feedthrough : float
        ``d gamma / d tau2`` at fixed ``q`` in rad/(N m): ``1 / k_slope`` when
        link 1's tip slope is condensed, exactly 0 when it is a coordinate.
    X1, X2 : ndarray
        Undeformed node positions along each link in m, shapes (n,), (m,).
    mass_model : {"lumped", "consistent"}
        The parameter ``mass``.
    link_mass : (LinkMass, LinkMass)
        How each link's mass (with joint 2's mass at link 1's tip and the payload
        at link 2's) enters the kinetic energy and gravity, on
        ``link_coordinates`` (:class:`flexctl.model.fem.LinkMass`); for both mass
        models.
    M1, M2 : ndarray or None
        Lumped nodal masses in kg, shapes (n,), (m,); ``None`` with consistent mass.
    K1, K2 : ndarray
        Condensed link stiffness matrices in N/m, shapes (n, n), (m, m);
        ``K1`` is the paper's K'' (tip slope eliminated).
    K_slope, k_slope : ndarray, float
        Coupling vector K (N/rad) and tip-slope stiffness k (N m/rad) of link 1,
        eq. (27); the condensed tip slope is ``s = -(tau2 + K_slope @ U1) / k_slope``.
    link_coordinates : (ndarray, ndarray)
        Indices in ``q`` of each link's elastic coordinates: ``(U1[, s1])`` and
        ``(U2[, s2])``.
    link_stiffness : (ndarray, ndarray)
        Stiffness of each link on ``link_coordinates`` (K'' when the slope is
        condensed, ``[[K', K], [K^T, k]]`` when it is a coordinate).
    stiffness_matrix, damping_matrix : ndarray, shape (n_q, n_q)
    input_matrix : ndarray, shape (n_q, 2)
        Generalized forces of (tau1, tau2): ``Q = input_matrix @ tau``.
    geometric_stiffening : bool
        Whether the links' axial shortening is in the kinetic energy (the
        parameter of the same name; ``docs/geometric_stiffening.md``).
    shortening : tuple of ndarray or None
        With stiffening, the forms ``(S1, G1n, S2, R2)`` (n_q, n_q) of the geometric
        stiffness at a spin rate (:meth:`spin_matrices`); ``None`` without.
    mass_points : (MassPoints, MassPoints) or None
        With stiffening, each link's mass as points riding on its field (the nodes when
        lumped, Gauss points and the tip with consistent mass;
        :class:`flexctl.model.fem.MassPoints`): what the shortening moves.

    Examples
    --------
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> arm.n_q, arm.n_x, arm.coordinate_names
    (6, 12, ('U1_1', 'U1_2', 'U2_1', 'U2_2', 'beta', 'phi'))
    >>> print(np.round(arm.natural_frequencies(phi=0.0, beta=0.0, joints="free"), 1))  # Hz
    [25.3 29.5 65.9 69.4]
    """

    def __init__(self, params: ArmParameters | None = None) -> None:
        if params is None:
            params = ArmParameters()
        if not isinstance(params, ArmParameters):
            raise ParameterError(
                f"params must be an ArmParameters instance; got {type(params).__name__}"
            )
        self.params = params
        n, m = params.n_elements
        self.n, self.m = n, m
        # a tip slope is a coordinate only when an inertia turns with it
        slopes = [name for name, J in (("s1", params.joint2_inertia),
                                       ("s2", params.payload_inertia)) if J > 0.0]
        self.n_flex = n + m + len(slopes)
        self.n_q = self.n_flex + 2
        self.n_x = 2 * self.n_q
        self.i_U1 = np.arange(n)
        self.i_U2 = np.arange(n, n + m)
        self.i_U1n = n - 1
        self.i_s1 = n + m if "s1" in slopes else None
        self.i_s2 = n + m + slopes.index("s2") if "s2" in slopes else None
        self.i_beta = self.n_flex
        self.i_phi = self.n_flex + 1
        self.coordinate_names = tuple(
            [f"U1_{i}" for i in range(1, n + 1)] + [f"U2_{j}" for j in range(1, m + 1)]
            + slopes + ["beta", "phi"]
        )
        self.rate_names = tuple("d" + c for c in self.coordinate_names)
        self.state_names = self.coordinate_names + self.rate_names

        (l1, l2), (ei1, ei2) = params.length, params.flexural_rigidity
        self.l1, self.l2 = l1, l2
        self.X1 = fem.node_positions(l1, n)
        self.X2 = fem.node_positions(l2, m)
        self.mass_model = params.mass
        rho1, rho2 = params.mass_per_length
        if self.mass_model == "lumped":
            self.M1, self.M2 = fem.lumped_masses(params)
            self.link_mass = (fem.lumped_link_mass(self.M1, self.X1, self.i_s1 is not None),
                              fem.lumped_link_mass(self.M2, self.X2, self.i_s2 is not None))
        else:  # no nodal masses: the arrow-structured kernels do not apply
            self.M1 = self.M2 = None
            self.link_mass = (
                fem.consistent_link_mass(ei1, rho1, l1, n, self.i_s1 is not None,
                                         params.joint2_mass),
                fem.consistent_link_mass(ei2, rho2, l2, m, self.i_s2 is not None,
                                         params.payload_mass))
        self.Gamma = self.link_mass[1].total  # link 2's mass, carried at link 1's tip
        self.J1, self.J2 = params.hub_inertia, params.rotor_inertia
        self.Jh2, self.Jp = params.joint2_inertia, params.payload_inertia
        self.g = params.gravity
        # link 1's nodal masses with link 2 carried at its tip: the masses gravity loads link 1 with
        self.M1_total = None
        if self.M1 is not None:
            self.M1_total = self.M1.copy()
            self.M1_total[-1] += self.Gamma

        self.K2 = fem.condensed_stiffness(ei2, l2, m)
        kp, kv, ks = fem.tip_moment_stiffness(ei1, l1, n)
        self.K1 = kp - np.outer(kv, kv) / ks  # eq. (30): K'' = K' - K K^T / k
        self.K1 = 0.5 * (self.K1 + self.K1.T)
        self.K_slope, self.k_slope = kv, ks
        self.gamma_feedthrough = 0.0 if self.i_s1 is not None else 1.0 / ks

        nq = self.n_q
        idx1, idx2 = np.arange(n), np.arange(n, n + m)
        k1, k2 = self.K1, self.K2
        if self.i_s1 is not None:  # keep link 1's tip slope: eq. (27) uncondensed
            idx1 = np.append(idx1, self.i_s1)
            k1 = np.block([[kp, kv[:, None]], [kv[None, :], np.array([[ks]])]])
        if self.i_s2 is not None:
            kp2, kv2, ks2 = fem.tip_moment_stiffness(ei2, l2, m)
            idx2 = np.append(idx2, self.i_s2)
            k2 = np.block([[kp2, kv2[:, None]], [kv2[None, :], np.array([[ks2]])]])
        self.link_coordinates = (idx1, idx2)
        self.link_stiffness = (k1, k2)
        self.geometric_stiffening = params.geometric_stiffening
        self.shortening = None
        self.mass_points = None
        if self.geometric_stiffening:
            has1, has2 = self.i_s1 is not None, self.i_s2 is not None
            self._g1 = fem.shortening_matrices(ei1, l1, n, has1)
            self._g2 = fem.shortening_matrices(ei2, l2, m, has2)
            if self.mass_model == "lumped":  # the nodes carry the mass
                self.mass_points = (fem.lumped_points(self.M1, self.X1, self._g1),
                                    fem.lumped_points(self.M2, self.X2, self._g2))
            else:
                self.mass_points = (
                    fem.consistent_points(ei1, rho1, l1, n, has1, params.joint2_mass),
                    fem.consistent_points(ei2, rho2, l2, m, has2, params.payload_mass))
            self.shortening = self._shortening_forms()
        K = np.zeros((nq, nq))
        K[np.ix_(idx1, idx1)] = k1
        K[np.ix_(idx2, idx2)] = k2
        self.stiffness_matrix = K

        B = np.zeros((nq, 2))
        B[self.i_phi, 0] = 1.0  # tau1 acts between ground and hub
        # tau2 acts between link 1's tip (stator) and link 2's root (rotor): its
        # virtual work tau2 * dgamma with gamma = beta - phi - s1
        B[self.i_phi, 1] = -1.0
        B[self.i_beta, 1] = 1.0
        if self.i_s1 is not None:
            B[self.i_s1, 1] = -1.0
        else:  # massless slope eliminated: s1 = -(tau2 + K.U1)/k
            B[:n, 1] = kv / ks
        self.input_matrix = B

        (a1, a2), (c1, c2) = params.structural_damping, params.joint_damping
        D = np.zeros((nq, nq))
        D[np.ix_(idx1, idx1)] = a1 * k1
        D[np.ix_(idx2, idx2)] = a2 * k2
        D[self.i_phi, self.i_phi] += c1
        D += c2 * np.outer(B[:, 1], B[:, 1])  # joint-2 damping acts on dgamma/dt = B[:,1] . dq
        self.damping_matrix = D
        self._damped = bool(np.any(D))
        self.friction = params.coulomb_friction
        self.friction_velocity = params.friction_velocity
        self._rubbing = bool(np.any(self.friction))

    def _shortening_forms(self) -> tuple[np.ndarray, ...]:
        """The quadratic forms of the shortening at spin, each (n_q, n_q), in kg and kg m.

        ``S1``: sum of ``M_i X_i G_i`` over link 1's mass points (link 2's mass at its tip),
        ``G1n``: ``G_n`` of link 1's tip, ``S2``: sum of ``M_j X_j G_j`` over link 2,
        ``R2``: sum of ``M_j G_j`` over link 2 (the points of :attr:`mass_points`: the nodes
        when lumped, ``delta_i = 1/2 u' G_i u``); they make the geometric stiffness of
        :meth:`spin_matrices` and the modal kernel's.
        """
        (idx1, idx2), nq = self.link_coordinates, self.n_q

        def full(block, idx):
            out = np.zeros((nq, nq))
            out[np.ix_(idx, idx)] = block
            return out

        P1, P2 = self.mass_points
        mt1 = P1.mass.copy()
        mt1[-1] += self.Gamma  # link 2 at link 1's tip
        return (full(np.einsum("i,ijk->jk", mt1 * P1.x, P1.shortening), idx1),
                full(P1.shortening[-1], idx1),
                full(np.einsum("i,ijk->jk", P2.mass * P2.x, P2.shortening), idx2),
                full(np.einsum("i,ijk->jk", P2.mass, P2.shortening), idx2))

    def foreshortening(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Axial shortening ``delta`` of every node from its link's deflection, in m.

        ``delta_i = 1/2 u' G_i u`` (:func:`fem.shortening_matrices`, ``u`` the link's
        elastic coordinates); zero when ``geometric_stiffening`` is off.

        Parameters
        ----------
        q : ndarray, shape (..., n_q)

        Returns
        -------
        delta1 : ndarray, shape (..., n)
        delta2 : ndarray, shape (..., m)
        """
        q = np.asarray(q, dtype=float)
        if self.shortening is None:
            return np.zeros(q.shape[:-1] + (self.n,)), np.zeros(q.shape[:-1] + (self.m,))
        (c1, c2) = self.link_coordinates
        u1, u2 = q[..., c1], q[..., c2]
        return (0.5 * np.einsum("pij,...i,...j->...p", self._g1, u1, u1),
                0.5 * np.einsum("pij,...i,...j->...p", self._g2, u2, u2))

    def _lengths(self, q: np.ndarray):
        """Abscissae of the mass points (the nodes when lumped) along each link and link 1's
        length, shortened when the links stiffen."""
        if self.shortening is None:
            return self.X1, self.X2, self.l1
        (c1, c2), (P1, P2) = self.link_coordinates, self.mass_points
        u1, u2 = q[c1], q[c2]
        X1 = P1.x - 0.5 * np.einsum("pij,i,j->p", P1.shortening, u1, u1)
        return X1, P2.x - 0.5 * np.einsum("pij,i,j->p", P2.shortening, u2, u2), X1[-1]

    def _stiffening_terms(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """What the shortening adds to ``h`` beyond the rigid terms at the shortened lengths.

        The kinetic energy is the paper's with ``X -> X - delta(q)`` (the axial velocity
        ``d delta/dt`` of the shortening left out), so Lagrange's equations gain
        ``sum_p F_p G_p u - sum_p H_p d(delta_p)/dt``, with ``F_p = dT/dX_p`` and
        ``H_p = d^2 T / (d dq dX_p)`` (``docs/geometric_stiffening.md``).
        """
        ip, ib, iu = self.i_phi, self.i_beta, self.i_U1n
        (c1, c2), (P1, P2) = self.link_coordinates, self.mass_points
        X1, X2, l1 = self._lengths(q)
        M1, M2 = P1.mass, P2.mass
        u2 = P2.across @ q[c2]  # the points' deflections
        du1, du2 = P1.across @ dq[c1], P2.across @ dq[c2]
        dphi, dbeta = dq[ip], dq[ib]
        d = q[ib] - q[ip]
        c, s = np.cos(d), np.sin(d)
        us, dus = q[iu], dq[iu]
        g1 = P1.shortening @ q[c1]  # (points, k1): G_p u of each point
        g2 = P2.shortening @ q[c2]
        r1, r2 = g1 @ dq[c1], g2 @ dq[c2]  # d(delta_p)/dt
        vy1 = du1 + dphi * X1  # link 1's points across the link, in frame 1
        v1y = dus + dphi * l1 - s * dbeta * u2 + c * (du2 + dbeta * X2)  # link 2's, frame 1
        v2y = s * dphi * us + c * (dus + dphi * l1) + du2 + dbeta * X2  # link 2's, frame 2
        F1 = M1 * dphi * vy1
        F1[-1] += dphi * (M2 @ v1y)
        F2 = M2 * dbeta * v2y
        E = np.zeros(self.n_q)
        E[c1] += g1.T @ F1
        E[c2] += g2.T @ F2
        # - sum_p H_p r_p: link 1's own masses
        E[c1] -= P1.across.T @ (M1 * dphi * r1)
        E[ip] -= (M1 * (du1 + 2.0 * dphi * X1)) @ r1
        # link 2's masses through link 1's tip (X_n = l1)
        E[ip] -= r1[-1] * (M2 @ (v1y + dphi * l1))
        E[iu] -= r1[-1] * dphi * self.Gamma
        E[c2] -= r1[-1] * dphi * c * (P2.across.T @ M2)
        E[ib] -= r1[-1] * dphi * (M2 @ (c * X2 - s * u2))
        # link 2's masses through their own abscissae
        E[ib] -= (M2 * (v2y + dbeta * X2)) @ r2
        E[ip] -= dbeta * (s * us + c * l1) * (M2 @ r2)
        E[iu] -= dbeta * c * (M2 @ r2)
        E[c2] -= P2.across.T @ (M2 * dbeta * r2)
        return E

    # ------------------------------------------------------------ bookkeeping
    def __repr__(self) -> str:
        return f"FlexibleArm(n_elements=({self.n}, {self.m}))"

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Split states ``(..., n_x)`` into ``q`` and ``dq``, each ``(..., n_q)``."""
        x = np.asarray(x, dtype=float)
        if x.shape[-1] != self.n_x:
            raise ParameterError(f"state must have {self.n_x} entries; got shape {x.shape}")
        return x[..., : self.n_q], x[..., self.n_q :]

    def pose_state(
        self, phi: float = 0.0, beta: float = 0.0, dphi: float = 0.0, dbeta: float = 0.0
    ) -> np.ndarray:
        """State at a pose with zero deflection: angles in rad, rates in rad/s, shape (n_x,)."""
        x = np.zeros(self.n_x)
        x[self.i_phi], x[self.i_beta] = phi, beta
        x[self.n_q + self.i_phi], x[self.n_q + self.i_beta] = dphi, dbeta
        if not np.all(np.isfinite(x)):
            raise ParameterError("pose angles and rates must be finite")
        return x

    # ---------------------------------------------------------------- dynamics
    def _link2_geometry(self, q: np.ndarray, l1: float):
        """cos/sin of beta - phi and w = (S l1 - C U*, C l1 + S U*), U* = U1_n."""
        d = q[self.i_beta] - q[self.i_phi]
        c, s = np.cos(d), np.sin(d)
        us = q[self.i_U1n]
        return c, s, s * l1 - c * us, c * l1 + s * us

    def _arrow_blocks(self, q: np.ndarray):
        """Diagonal, coupling and 3x3 corner blocks of M(q), without the tip inertias.

        Corner order is (U1_n, beta, phi). ``d1`` (n-1,) couples with phi only
        through ``b1``; ``d2`` (m,) couples with the corner through ``C2`` (m, 3).
        The housing inertia adds ``Jh2`` to the (s1, s1), (s1, phi) and
        (phi, phi) entries, the payload inertia ``Jp`` to (s2, s2), (s2, beta)
        and (beta, beta): each slope is one more diagonal entry coupled to one
        corner coordinate, so the arrow survives.
        """
        n, m = self.n, self.m
        u1, u2 = q[:n], q[n : n + m]
        X1, X2, l1 = self._lengths(q)
        c, s, w1, w2 = self._link2_geometry(q, l1)
        M1, M2 = self.M1, self.M2
        C2 = np.empty((m, 3))
        C2[:, 0] = M2 * c
        C2[:, 1] = M2 * X2
        C2[:, 2] = M2 * w2
        sx2, su2 = M2 @ X2, M2 @ u2
        A = np.empty((3, 3))
        A[0, 0] = M1[-1] + self.Gamma
        A[0, 1] = A[1, 0] = c * sx2 - s * su2
        A[0, 2] = A[2, 0] = (M1[-1] + self.Gamma) * l1
        A[1, 1] = M2 @ (X2 * X2 + u2 * u2) + self.J2
        A[1, 2] = A[2, 1] = w2 * sx2 - w1 * su2
        A[2, 2] = M1 @ (X1 * X1 + u1 * u1) + self.Gamma * (l1 * l1 + u1[-1] ** 2) + self.J1
        A[1, 1] += self.Jp
        A[2, 2] += self.Jh2
        return M1[:-1], M1[:-1] * X1[:-1], M2, C2, A

    def _integral_sums(self, q: np.ndarray):
        """What the integral form reads of ``q``: the link-2 geometry and the link sums.

        Returns ``c, s, w1, w2, us, su2`` (``su2 = integral rho2 w2`` with the payload) and
        the sums that hold the abscissae: ``X1 = integral rho1 x w1 / u1`` (a vector on
        link 1's coordinates), ``xx1 = integral rho1 x^2``, ``x2``, ``X2``, ``xx2`` likewise
        for link 2, shortened with the links when they stiffen (then summed over the mass
        points), and link 1's length ``l1``.
        """
        c2, (L1, L2) = self.link_coordinates[1], self.link_mass
        if self.shortening is None:
            sums, l1 = (L1.moment, L1.second, L2.first, L2.moment, L2.second), self.l1
        else:
            (P1, P2), (Xa, Xb, l1) = self.mass_points, self._lengths(q)
            sums = (P1.across.T @ (P1.mass * Xa), P1.mass @ Xa**2, P2.mass @ Xb,
                    P2.across.T @ (P2.mass * Xb), P2.mass @ Xb**2)
        c, s, w1, w2 = self._link2_geometry(q, l1)
        return c, s, w1, w2, q[self.i_U1n], L2.load @ q[c2], sums, l1

    def _integral_mass(self, q: np.ndarray) -> np.ndarray:
        """M(q) from the links' :class:`~flexctl.model.fem.LinkMass` (any mass model).

        ``T`` is the integral over each link of ``1/2 rho |v|^2``: link 1's points move in
        its frame at ``(-dphi w1, dw1 + dphi x)``, link 2's at joint 2's velocity plus
        ``(-dbeta w2, dw2 + dbeta x)`` in link 2's frame; joint 2's velocity in that
        frame is ``(vx, vy) = (s (dU* + dphi l1) - c dphi U*, c (dU* + dphi l1) + s dphi U*)``
        (``c, s`` of beta - phi, ``U* = U1_n``); the rotary inertias as in the notes.
        """
        (c1, c2), (L1, L2) = self.link_coordinates, self.link_mass
        ib, ip, iu = self.i_beta, self.i_phi, self.i_U1n
        c, s, w1, w2, us, su2, (mo1, xx1, x2, mo2, xx2), _ = self._integral_sums(q)
        u1, u2 = q[c1], q[c2]
        gam = self.Gamma
        M = np.zeros((self.n_q, self.n_q))
        # link 1 (with joint 2's mass)
        M[np.ix_(c1, c1)] += L1.quadratic
        M[c1, ip] += mo1
        M[ip, c1] += mo1
        M[ip, ip] += xx1 + u1 @ L1.quadratic @ u1 + self.J1
        # link 2 moves with joint 2: (vx, vy) = lx . dq, ly . dq
        lx, ly = np.zeros(self.n_q), np.zeros(self.n_q)
        lx[iu], lx[ip] = s, w1
        ly[iu], ly[ip] = c, w2
        M += gam * (np.outer(lx, lx) + np.outer(ly, ly))
        eb = np.zeros(self.n_q)
        eb[ib] = 1.0
        cross = np.outer(ly, eb) * x2 - np.outer(lx, eb) * su2
        M += cross + cross.T
        M[np.ix_(c2, c2)] += L2.quadratic
        M[c2, :] += np.outer(L2.load, ly)
        M[:, c2] += np.outer(ly, L2.load)
        M[c2, ib] += mo2
        M[ib, c2] += mo2
        M[ib, ib] += xx2 + u2 @ L2.quadratic @ u2 + self.J2
        for i, J, j in ((self.i_s1, self.Jh2, ip), (self.i_s2, self.Jp, ib)):
            if i is not None:  # 1/2 J (d(angle) + ds)^2
                M[i, i] += J
                M[i, j] += J
                M[j, i] += J
                M[j, j] += J
        return M

    def _integral_velocity_terms(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``h(q, dq)`` of :meth:`_integral_mass`'s kinetic energy (any mass model).

        Link 1's points accelerate at zero ``ddq`` by ``(-2 dphi dw1 - dphi^2 x,
        -dphi^2 w1)`` in its frame, link 2's by joint 2's acceleration ``-(ax, ay)``
        plus ``(-2 dbeta dw2 - dbeta^2 x, -dbeta^2 w2)`` in link 2's frame, with
        ``ax = dphi^2 w2 + 2 c dphi dU*``, ``ay = dphi^2 w1 + 2 s dphi dU*``.
        """
        (c1, c2), (L1, L2) = self.link_coordinates, self.link_mass
        ib, ip, iu = self.i_beta, self.i_phi, self.i_U1n
        c, s, w1, w2, us, su2, (_, _, sx2, _, _), _ = self._integral_sums(q)
        u1, u2, du1, du2 = q[c1], q[c2], dq[c1], dq[c2]
        dphi, dbeta, dus = dq[ip], dq[ib], dq[iu]
        gam = self.Gamma
        dsu2 = L2.load @ du2
        ax = dphi**2 * w2 + 2.0 * c * dphi * dus
        ay = dphi**2 * w1 + 2.0 * s * dphi * dus
        fx = -(dbeta**2) * sx2 - 2.0 * dbeta * dsu2 - ax * gam  # force on link 2, its frame
        fy = -(dbeta**2) * su2 + ay * gam
        h = np.zeros(self.n_q)
        h[c1] = -(dphi**2) * (L1.quadratic @ u1)
        h[iu] += s * fx + c * fy
        h[c2] = -(dbeta**2) * (L2.quadratic @ u2) + ay * L2.load
        h[ib] = ay * sx2 + 2.0 * dbeta * (u2 @ L2.quadratic @ du2) + ax * su2
        h[ip] = 2.0 * dphi * (u1 @ L1.quadratic @ du1) + w1 * fx + w2 * fy
        if self.shortening is not None:
            h += self._stiffening_terms(q, dq)
        return h

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Dense mass matrix M(q) in SI units, shape (n_q, n_q), symmetric positive definite."""
        q = np.asarray(q, dtype=float)
        if self.M1 is None:
            return self._integral_mass(q)
        n, m = self.n, self.m
        d1, b1, d2, C2, A = self._arrow_blocks(q)
        corner = [self.i_U1n, self.i_beta, self.i_phi]
        M = np.zeros((self.n_q, self.n_q))
        i1, i2 = np.arange(n - 1), np.arange(n, n + m)
        M[i1, i1] = d1
        M[i1, self.i_phi] = M[self.i_phi, i1] = b1
        M[i2, i2] = d2
        M[np.ix_(i2, corner)] = C2
        M[np.ix_(corner, i2)] = C2.T
        M[np.ix_(corner, corner)] = A
        for i, J, j in ((self.i_s1, self.Jh2, self.i_phi), (self.i_s2, self.Jp, self.i_beta)):
            if i is not None:  # 1/2 J (d(angle) + ds)^2
                M[i, i] = M[i, j] = M[j, i] = J
        return M

    def solve_mass(self, q: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Solve ``M(q) a = rhs`` in O(n + m) with the arrow structure (Schur complement).

        With consistent mass the links' blocks are dense: a Cholesky solve, O(n_q^3).

        Parameters
        ----------
        q : ndarray, shape (n_q,)
        rhs : ndarray, shape (n_q,) or (n_q, k)
        """
        if self.M1 is None:  # consistent mass: dense link blocks, no arrow
            return scipy.linalg.cho_solve(scipy.linalg.cho_factor(self._integral_mass(q)),
                                          np.asarray(rhs, dtype=float))
        n, m = self.n, self.m
        d1, b1, d2, C2, A = self._arrow_blocks(q)
        rhs = np.asarray(rhs, dtype=float)
        r1, r2 = rhs[: n - 1], rhs[n : n + m]
        rc = rhs[[self.i_U1n, self.i_beta, self.i_phi]]
        # Schur complement on the corner: S = A - B^T D^-1 B
        S = A - C2.T @ (C2 / d2[:, None])
        S[2, 2] -= b1 @ (b1 / d1)
        g1 = r1 / d1 if rhs.ndim == 1 else r1 / d1[:, None]
        g2 = r2 / d2 if rhs.ndim == 1 else r2 / d2[:, None]
        rc = rc - C2.T @ g2
        rc[2] -= b1 @ g1
        # a slope with inertia J coupled by J to corner entry c: S[c, c] -= J, rc[c] -= r_s
        slopes = [(i, J, c) for i, J, c in ((self.i_s1, self.Jh2, 2), (self.i_s2, self.Jp, 1))
                  if i is not None]
        for i, J, c in slopes:
            S[c, c] -= J
            rc[c] -= rhs[i]
        xc = np.linalg.solve(S, rc)
        out = np.empty_like(rhs)
        out[[self.i_U1n, self.i_beta, self.i_phi]] = xc
        for i, J, c in slopes:
            out[i] = rhs[i] / J - xc[c]
        if rhs.ndim == 1:
            out[: n - 1] = g1 - b1 * xc[2] / d1
            out[n : n + m] = g2 - C2 @ xc / d2
        else:
            out[: n - 1] = g1 - np.outer(b1 / d1, xc[2])
            out[n : n + m] = g2 - (C2 @ xc) / d2[:, None]
        return out

    def velocity_terms(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Centrifugal and Coriolis terms ``h(q, dq) = sum M_k J_k^T dJ_k/dt dq``, shape (n_q,)."""
        if self.M1 is None:
            return self._integral_velocity_terms(np.asarray(q, float), np.asarray(dq, float))
        n, m = self.n, self.m
        u1, u2 = q[:n], q[n : n + m]
        du1, du2 = dq[:n], dq[n : n + m]
        dphi, dbeta = dq[self.i_phi], dq[self.i_beta]
        _, X2, l1 = self._lengths(q)
        c, s, w1, w2 = self._link2_geometry(q, l1)
        dus = du1[-1]
        M1, M2 = self.M1, self.M2
        h = np.zeros(self.n_q)
        # link 1 nodes, in frame 1: acceleration at zero ddq is
        # (-2 dphi dU - dphi^2 X, -dphi^2 U)
        h[:n] = -M1 * dphi**2 * u1
        h[self.i_phi] = 2.0 * dphi * (M1 @ (u1 * du1))
        # link 2 nodes, in frame 2
        a0x = -(dbeta**2) * X2 - 2.0 * dbeta * du2 - dphi**2 * w2 - 2.0 * c * dphi * dus
        a0y = -(dbeta**2) * u2 + dphi**2 * w1 + 2.0 * s * dphi * dus
        fx, fy = M2 * a0x, M2 * a0y
        h[n : n + m] = fy
        h[self.i_beta] = fy @ X2 - fx @ u2
        h[self.i_phi] += w1 * fx.sum() + w2 * fy.sum()
        h[self.i_U1n] += s * fx.sum() + c * fy.sum()
        if self.shortening is not None:
            h += self._stiffening_terms(q, dq)
        return h

    def generalized_forces(self, tau: np.ndarray) -> np.ndarray:
        """Generalized forces of the joint torques (tau1, tau2) in N m, shape (n_q,)."""
        return self.input_matrix @ np.asarray(tau, dtype=float)

    def gravity_forces(self, q: np.ndarray) -> np.ndarray:
        """Gravity forces ``G(q) = dV_g/dq`` (on the left-hand side), shape (..., n_q).

        ``V_g = g integral rho y`` over both links (the nodal masses when lumped:
        ``g sum_k M_k y_k``), with the point masses; the rotary inertias turn
        about their own centres and carry no gravity load.
        """
        q = np.asarray(q, dtype=float)
        G = np.zeros(q.shape)
        if self.g == 0.0:
            return G
        g, (c1, c2), L2 = self.g, self.link_coordinates, self.link_mass[1]
        phi, beta = q[..., self.i_phi], q[..., self.i_beta]
        cp, sp, cb, sb = np.cos(phi), np.sin(phi), np.cos(beta), np.sin(beta)
        S1, x1 = self.link1_gravity()
        # y1(x) = sin(phi) x + cos(phi) w1(x); y2(x) = sin(beta) x + cos(beta) w2(x) + y1(l1)
        G[..., c1] = g * cp[..., None] * S1
        G[..., c2] = g * cb[..., None] * L2.load
        G[..., self.i_beta] = g * (cb * L2.first - sb * (q[..., c2] @ L2.load))
        G[..., self.i_phi] = g * (cp * x1 - sp * (q[..., c1] @ S1))
        return G

    def link1_gravity(self) -> tuple[np.ndarray, float]:
        """Link 1's gravity load vector and first moment, with link 2 carried at its tip.

        Returns
        -------
        S : ndarray, shape (len(link_coordinates[0]),)
            In kg (kg m on a slope): ``integral rho1 w1 + Gamma U1_n = S . u1``.
        first : float
            In kg m: ``integral rho1 x + Gamma l1``.
        """
        L1 = self.link_mass[0]
        S = L1.load.copy()
        S[self.n - 1] += self.Gamma
        return S, L1.first + self.Gamma * self.l1

    def gravity_stiffness(self, q: np.ndarray) -> np.ndarray:
        """Jacobian ``dG/dq`` of :meth:`gravity_forces` at ``q``, shape (n_q, n_q), in SI units.

        Symmetric (the Hessian of ``V_g``); it couples each link's deflections to
        its own angle only.
        """
        q = np.asarray(q, dtype=float)
        nq, g, (c1, c2), L2 = self.n_q, self.g, self.link_coordinates, self.link_mass[1]
        Kg = np.zeros((nq, nq))
        if g == 0.0:
            return Kg
        ip, ib = self.i_phi, self.i_beta
        cp, sp, cb, sb = np.cos(q[ip]), np.sin(q[ip]), np.cos(q[ib]), np.sin(q[ib])
        S1, x1 = self.link1_gravity()
        Kg[c1, ip] = Kg[ip, c1] = -g * sp * S1
        Kg[c2, ib] = Kg[ib, c2] = -g * sb * L2.load
        Kg[ip, ip] = -g * (sp * x1 + cp * (S1 @ q[c1]))
        Kg[ib, ib] = -g * (sb * L2.first + cb * (L2.load @ q[c2]))
        return Kg

    def friction_forces(self, dq: np.ndarray) -> np.ndarray:
        """Smoothed Coulomb friction of both joints (left-hand side), shape (..., n_q).

        Joint k resists its motor rate ``r_k = b_k . dq`` (``b_k`` the k-th column
        of ``input_matrix``: dphi/dt and the joint-2 motor rate) with the torque
        ``f_k tanh(r_k / v_f)``, ``f_k = coulomb_friction[k]`` and
        ``v_f = friction_velocity``: smooth (so implicit and explicit solvers
        see a Lipschitz right-hand side), within 1 - tanh(3) = 0.5 % of the
        ideal Coulomb law above ``3 v_f``, and as a linear damper of slope
        ``f_k / v_f`` near rest.
        """
        dq = np.asarray(dq, dtype=float)
        B = self.input_matrix
        rates = dq @ B
        return (np.asarray(self.friction) * np.tanh(rates / self.friction_velocity)) @ B.T

    def friction_damping(self) -> np.ndarray:
        """Slope ``dF_c/d(dq)`` of :meth:`friction_forces` at rest, shape (n_q, n_q), N m s/rad."""
        B = self.input_matrix
        return (B * (np.asarray(self.friction) / self.friction_velocity)) @ B.T

    def accelerations_rhs(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``B tau - K q - D dq - h - G - F_c``: what ``M(q) ddq`` equals, shape (n_q,), SI."""
        rhs = self.input_matrix @ tau - self.stiffness_matrix @ q - self.velocity_terms(q, dq)
        if self._damped:
            rhs -= self.damping_matrix @ dq
        if self.g != 0.0:
            rhs -= self.gravity_forces(q)
        if self._rubbing:
            rhs -= self.friction_forces(dq)
        return rhs

    def accelerations(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``ddq`` from ``M ddq = B tau - K q - D dq - h - G - F_c``, shape (n_q,)."""
        return self.solve_mass(q, self.accelerations_rhs(q, dq, tau))

    def dynamics(self, t: float, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """First-order dynamics ``dx/dt = f(x, tau)``.

        Parameters
        ----------
        t : float
            Time in s (the arm is time invariant; kept for solver signatures).
        x : ndarray, shape (n_x,)
        tau : ndarray, shape (2,)
            Joint torques (tau1, tau2) in N m.
        """
        q, dq = x[: self.n_q], x[self.n_q :]
        return np.concatenate((dq, self.accelerations(q, dq, tau)))

    # ------------------------------------------------------------------ energy
    def kinetic_energy(self, x: np.ndarray) -> np.ndarray:
        """Kinetic energy in J; ``x`` shape (n_x,) or (N, n_x)."""
        x = np.atleast_2d(x)
        out = np.array([0.5 * dq @ self.mass_matrix(q) @ dq for q, dq in zip(*self.split(x))])
        return out if out.size > 1 else out[0]

    def potential_energy(self, x: np.ndarray) -> np.ndarray:
        """Strain plus gravity energy ``1/2 q'K q + g integral rho y`` in J.

        ``x`` shape (n_x,) or (N, n_x). The gravity part is zero with the links
        horizontal and undeformed (all ``y_k = 0``).
        """
        q, _ = self.split(x)
        V = 0.5 * np.einsum("...i,ij,...j->...", q, self.stiffness_matrix, q)
        if self.g != 0.0:  # the integral of rho g y over both links (:meth:`gravity_forces`)
            (c1, c2), L2 = self.link_coordinates, self.link_mass[1]
            S1, x1 = self.link1_gravity()
            phi, beta = q[..., self.i_phi], q[..., self.i_beta]
            V = V + self.g * (np.sin(phi) * x1 + np.cos(phi) * (q[..., c1] @ S1)
                              + np.sin(beta) * L2.first + np.cos(beta) * (q[..., c2] @ L2.load))
        return V

    def energy(self, x: np.ndarray) -> np.ndarray:
        """Total mechanical energy T + V in J."""
        return self.kinetic_energy(x) + self.potential_energy(x)

    # -------------------------------------------------------------- kinematics
    def tip_slope(self, q: np.ndarray, tau2: float | np.ndarray = 0.0) -> np.ndarray:
        """Slope s1 of link 1's tip in rad; q shape (..., n_q).

        The coordinate ``s1`` when it is one (``joint2_inertia > 0``), else the
        condensed ``s = -(tau2 + K . U1) / k`` (``tau2`` in N m).
        """
        q = np.asarray(q, dtype=float)
        if self.i_s1 is not None:
            return q[..., self.i_s1] + 0.0 * np.asarray(tau2)
        return -(np.asarray(tau2) + q[..., : self.n] @ self.K_slope) / self.k_slope

    def gamma(self, q: np.ndarray, tau2: float | np.ndarray = 0.0) -> np.ndarray:
        """Joint-2 motor angle ``gamma = beta - phi - s`` in rad (what the encoder reads)."""
        q = np.asarray(q, dtype=float)
        return q[..., self.i_beta] - q[..., self.i_phi] - self.tip_slope(q, tau2)

    def node_positions(self, q: np.ndarray) -> np.ndarray:
        """Base-frame positions of every node in m.

        With ``geometric_stiffening`` the nodes sit at their shortened abscissae
        ``X - delta(q)`` (:meth:`foreshortening`), where the model's kinetic energy has
        them; otherwise at ``X``, as in the paper.

        Returns
        -------
        ndarray, shape (..., n + m + 1, 2)
            The hub (origin), link 1's nodes 1..n, then link 2's nodes 1..m.
        """
        q = np.asarray(q, dtype=float)
        n, m = self.n, self.m
        phi, beta = q[..., self.i_phi, None], q[..., self.i_beta, None]
        u1, u2 = q[..., :n], q[..., n : n + m]
        d1, d2 = self.foreshortening(q)  # zero without stiffening
        X1, X2 = self.X1 - d1, self.X2 - d2
        x1 = np.cos(phi) * X1 - np.sin(phi) * u1
        y1 = np.sin(phi) * X1 + np.cos(phi) * u1
        x2 = np.cos(beta) * X2 - np.sin(beta) * u2 + x1[..., -1:]
        y2 = np.sin(beta) * X2 + np.cos(beta) * u2 + y1[..., -1:]
        zero = np.zeros(q.shape[:-1] + (1,))
        xs = np.concatenate((zero, x1, x2), axis=-1)
        ys = np.concatenate((zero, y1, y2), axis=-1)
        return np.stack((xs, ys), axis=-1)

    def tip_position(self, q: np.ndarray) -> np.ndarray:
        """Base-frame tip position (link 2's last node) in m, shape (..., 2)."""
        return self.node_positions(q)[..., -1, :]

    def joint2_position(self, q: np.ndarray) -> np.ndarray:
        """Base-frame position of joint 2 (link 1's last node) in m, shape (..., 2)."""
        return self.node_positions(q)[..., self.n, :]

    def joint2_deflection(self, q: np.ndarray) -> np.ndarray:
        """Deflection of link 1's free end (joint 2) from the x1 axis, U1_n, in m."""
        return np.asarray(q, dtype=float)[..., self.i_U1n]

    def tip_deflection(self, q: np.ndarray) -> np.ndarray:
        """Tip deflection in m: offset of the tip from the rigid arm at the same (phi, beta).

        The rigid arm's tip is ``Q(phi) [l1, 0] + Q(beta) [l2, 0]``; the offset
        measured along link 2's normal is ``U2_m + cos(beta - phi) U1_n``.
        """
        q = np.asarray(q, dtype=float)
        d = q[..., self.i_beta] - q[..., self.i_phi]
        return q[..., self.n + self.m - 1] + np.cos(d) * q[..., self.i_U1n]

    def rigid_tip_position(self, phi: np.ndarray, beta: np.ndarray) -> np.ndarray:
        """Tip of the rigid arm with the same joint angles, in m, shape (..., 2)."""
        phi, beta = np.asarray(phi, dtype=float), np.asarray(beta, dtype=float)
        x = self.l1 * np.cos(phi) + self.l2 * np.cos(beta)
        y = self.l1 * np.sin(phi) + self.l2 * np.sin(beta)
        return np.stack((x, y), axis=-1)

    # ------------------------------------------------------------------- modes
    def modes(
        self,
        phi: float = 0.0,
        beta: float = 0.0,
        joints: Literal["free", "locked"] = "free",
    ) -> tuple[np.ndarray, np.ndarray]:
        """Undamped natural frequencies and mode shapes about a pose at rest.

        The linearised motion about the equilibrium ``q0`` at the pose is
        ``M0 ddq + (K + K_g) q = 0`` (h is quadratic in the rates), with
        ``M0 = M(q0)`` and ``K_g`` the gravity stiffness (zero, and ``q0``
        undeformed, in the horizontal plane).

        Parameters
        ----------
        phi, beta : float
            Pose in rad (only ``beta - phi`` matters without gravity).
        joints : {"free", "locked"}
            ``"free"``: both joints turn freely (holding torques constant); the
            two joint modes (rigid, zero frequency without gravity; pendulum
            modes under gravity) are left out. ``"locked"``: phi and beta held.

        Returns
        -------
        freqs : ndarray, shape (n_flex,)
            Natural frequencies in Hz, ascending.
        shapes : ndarray, shape (n_q, n_flex)
            Mass-normalised mode shapes in the coordinates ``coordinate_names``
            (zero rows for phi and beta when locked).
        """
        if joints not in ("free", "locked"):
            raise ParameterError(f"joints must be 'free' or 'locked'; got {joints!r}")
        if self.g == 0.0:
            q0 = self.pose_state(phi, beta)[: self.n_q]
            K = self.stiffness_matrix
        else:
            q0 = self.equilibrium((phi, beta)).x0[: self.n_q]
            K = self.stiffness_matrix + self.gravity_stiffness(q0)
        M0 = self.mass_matrix(q0)
        nf = self.n_flex
        sel = slice(0, nf) if joints == "locked" else slice(0, self.n_q)
        lam, vec = _scaled_eigh(K[sel, sel], M0[sel, sel])
        if joints == "locked":
            shapes = np.zeros((self.n_q, nf))
            shapes[:nf] = vec
        else:
            lam, shapes = lam[2:], vec[:, 2:]  # the two joint modes (lam = 0 without gravity)
        return np.sqrt(np.clip(lam, 0.0, None)) / (2 * np.pi), shapes

    def clamped_link_frequencies(self, link: int, k: int = 2) -> np.ndarray:
        """Clamped-mass natural frequencies of one link, as De Luca and Siciliano (1991) tabulate.

        The link is clamped at its root and everything beyond its tip is a
        rigid body carried as a tip mass and a rotary inertia about the tip,
        without the first-moment coupling. For link 1 the tip mass is
        ``joint2_mass + rho2 l2 + payload_mass`` and the tip inertia
        ``joint2_inertia + rotor_inertia + rho2 l2^3 / 3 + payload_mass l2^2 +
        payload_inertia``; for link 2 they are ``payload_mass`` and
        ``payload_inertia``. The link itself is discretised as in the model
        (its ``n_elements`` cubic elements, its ``mass`` model, the tip slope kept
        as a coordinate when a tip inertia rides on it), so the frequencies
        converge as 1/n^2 (lumped) or 1/n^4 (consistent) to the continuum
        frequency equation of a clamped beam with tip mass and tip inertia.

        Parameters
        ----------
        link : {1, 2}
            Which link.
        k : int
            Number of frequencies, 1 to the link's element count.

        Returns
        -------
        ndarray, shape (k,)
            Lowest natural frequencies in Hz, ascending.
        """
        if link not in (1, 2) or isinstance(link, bool):
            raise ParameterError(f"link must be 1 or 2; got {link!r}")
        p = self.params
        ne = p.n_elements[link - 1]
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= ne:
            raise ParameterError(f"k must be an integer from 1 to {ne}; got {k!r}")
        length, ei, rho = (v[link - 1] for v in (p.length, p.flexural_rigidity,
                                                 p.mass_per_length))
        if link == 1:
            l2, rho2 = p.length[1], p.mass_per_length[1]
            m_tip = p.joint2_mass + rho2 * l2 + p.payload_mass
            j_tip = (p.joint2_inertia + p.rotor_inertia + rho2 * l2**3 / 3
                     + p.payload_mass * l2**2 + p.payload_inertia)
        else:
            m_tip, j_tip = p.payload_mass, p.payload_inertia
        if self.mass_model == "lumped":
            masses = np.full(ne, rho * length / ne)
            masses[-1] = rho * length / (2 * ne) + m_tip
            M = np.diag(np.append(masses, [j_tip] if j_tip > 0.0 else []))
        else:
            M = fem.consistent_link_mass(ei, rho, length, ne, j_tip > 0.0, m_tip).quadratic
            if j_tip > 0.0:
                M[ne, ne] += j_tip
        if j_tip > 0.0:
            kp, kv, ks = fem.tip_moment_stiffness(ei, length, ne)
            K = np.block([[kp, kv[:, None]], [kv[None, :], np.array([[ks]])]])
        else:
            K = fem.condensed_stiffness(ei, length, ne)
        lam = scipy.linalg.eigh(K, M, eigvals_only=True, subset_by_index=(0, k - 1))
        return np.sqrt(lam) / (2 * np.pi)

    def spin_matrices(self, spin: float, phi: float = 0.0, beta: float = 0.0
                      ) -> tuple[np.ndarray, np.ndarray]:
        r"""Stiffness and gyroscopic matrices of the deflections while both joints turn at ``spin``.

        The velocity terms linearised about the undeformed arm with
        ``dphi = dbeta = spin`` and the deflections at rest, on the elastic
        coordinates (the first ``n_flex``):

        .. math::

            K_\Omega = \frac{\partial h}{\partial q} = \Omega^2 (K_G - M_u), \qquad
            C_\Omega = \frac{\partial h}{\partial \dot q},

        with ``M_u`` the deflections' block of ``M`` (the centrifugal softening; the
        tip slopes carry none), ``K_G = S1 + c sx2 G1n + S2 + c l1 R2`` the
        geometric stiffness of the centripetal axial loads (zero without
        ``geometric_stiffening``; the forms of ``shortening``) and ``C_Omega`` the skew
        Coriolis coupling ``2 s Omega M2`` between link 1's tip and link 2's
        nodes (``c, s`` of ``beta - phi``).

        Parameters
        ----------
        spin : float
            Rate of both joints in rad/s.
        phi, beta : float
            Pose in rad.

        Returns
        -------
        K_spin : ndarray, shape (n_flex, n_flex)
            In N/m (on translations).
        C_spin : ndarray, shape (n_flex, n_flex)
            In N s/m, skew-symmetric.
        """
        spin, phi, beta = (check_real(k, v) for k, v in
                           (("spin", spin), ("phi", phi), ("beta", beta)))
        nf = self.n_flex
        q0 = self.pose_state(phi, beta)[: self.n_q]
        c, s = np.cos(beta - phi), np.sin(beta - phi)
        Mu = self.mass_matrix(q0)[:nf, :nf].copy()
        for i, J in ((self.i_s1, self.Jh2), (self.i_s2, self.Jp)):
            if i is not None:  # a tip inertia turns at constant inertia
                Mu[i, i] -= J
        K = -Mu
        if self.shortening is not None:
            S1, G1n, S2, R2 = self.shortening
            K = K + (S1 + c * self.link_mass[1].first * G1n + S2 + c * self.l1 * R2)[:nf, :nf]
        C = np.zeros((nf, nf))
        c2 = self.link_coordinates[1]
        C[c2, self.i_U1n] = 2.0 * s * spin * self.link_mass[1].load
        C[self.i_U1n, c2] = -2.0 * s * spin * self.link_mass[1].load
        return spin**2 * K, C

    def natural_frequencies(
        self,
        phi: float = 0.0,
        beta: float = 0.0,
        joints: Literal["free", "locked"] = "free",
        *,
        spin: float = 0.0,
    ) -> np.ndarray:
        """Natural frequencies in Hz at a pose, ascending, rigid zero modes left out.

        See :meth:`modes`. With ``spin`` (rad/s, ``joints="locked"`` only, the
        horizontal plane) both joints are driven at that constant rate and the
        deflections vibrate about the undeformed arm with :meth:`spin_matrices`
        added: ``M_f ddq + C_spin dq + (K + K_spin) q = 0``, frequencies in the
        rotating link frames. The undeformed arm is the steady state when
        ``beta = phi``; otherwise the spin also bends link 2 statically, which
        this leaves out. Without ``geometric_stiffening`` the first frequency
        falls with the spin (``sqrt(w1^2 - spin^2)`` for one link) and reaches
        zero at the first clamped frequency: the paper's model then diverges.
        """
        spin = check_real("spin", spin)
        if spin == 0.0:
            return self.modes(phi, beta, joints)[0]
        if joints != "locked" or self.g != 0.0:
            raise ParameterError("natural frequencies at a spin rate need joints='locked' and "
                                 "no gravity (the joints are driven at the spin rate)")
        nf = self.n_flex
        Ks, Cs = self.spin_matrices(spin, phi, beta)
        M = self.mass_matrix(self.pose_state(phi, beta)[: self.n_q])[:nf, :nf]
        K = self.stiffness_matrix[:nf, :nf] + Ks
        if not np.any(Cs):
            lam = _scaled_eigh(K, M)[0]
            return np.sqrt(np.clip(lam, 0.0, None)) / (2 * np.pi)
        # gyroscopic: the eigenvalues i w of the first-order form come in conjugate pairs
        Minv = np.linalg.inv(M)
        A = np.block([[np.zeros((nf, nf)), np.eye(nf)], [-Minv @ K, -Minv @ Cs]])
        w = np.sort(np.abs(np.linalg.eigvals(A).imag))[::2]
        return w / (2 * np.pi)

    # ------------------------------------------------- linear and IO systems
    # Thin forwarding methods so that ``arm.linearize(...)`` reads naturally; the work
    # lives in flexctl.model.statics and .linearization, which import only the arm's
    # base (flexctl.model.base), so the dependency points from here down to them.
    def equilibrium(self, pose: tuple[float, float] = (0.0, 0.0)):
        """Static equilibrium at a pose; see :func:`flexctl.model.statics.equilibrium`."""
        from .statics import equilibrium

        return equilibrium(self, pose)

    def linearize(self, phi: float = 0.0, beta: float = 0.0, **kwargs):
        """Linear model about a pose; see :func:`flexctl.model.linearization.linearize`."""
        from .linearization import linearize

        return linearize(self, phi, beta, **kwargs)

    def to_iosystem(self, **kwargs):
        """python-control nonlinear system; see :func:`flexctl.model.linearization.to_iosystem`."""
        from .linearization import to_iosystem

        return to_iosystem(self, **kwargs)
