r"""Nonlinear modal reduction of the arm: each link's deflections in a few modes.

Link 1's deflections ``U1 = Phi1 eta1`` and link 2's ``U2 = Phi2 eta2`` are
expressed in the lowest clamped modes of each link (the joints held), so the
reduced coordinates are ``p = (eta1, eta2, beta, phi)`` and ``q = T p`` with
``T = blockdiag(Phi1, Phi2, 1, 1)``. The nonlinear equations are projected
exactly (Galerkin):

.. math::

    T^T M(T p) T\,\ddot p + T^T h(T p, T \dot p) + T^T D T \dot p + T^T K T p
    = T^T B_\tau \tau .

Keeping every mode reproduces the full model. Keeping fewer removes the high
modes: the highest frequency, and so the step count of an explicit
integrator, stops growing with the element count, at the price of the
truncated modes' contribution (quantified in the benchmarks).

The link-1 modes carry link 2 as a point mass at its tip (the constant U1-U1
block of ``M``); the link-2 modes use link 2's nodal masses. A tip slope that
is a coordinate (a housing or payload inertia rides on it) is part of its
link's modes, with that inertia as its mass. Modes are scaled to unit tip
deflection, so ``eta`` is in m. Gravity and the smoothed Coulomb friction are
projected like every other force, and so is geometric stiffening (the shortened
abscissae make the kernel's sums depend on ``q``: O(n k^2) per call then).
"""

from __future__ import annotations

from numbers import Integral

import control as ct
import numpy as np
import scipy.linalg
from numba import njit

from .. import kernels as _kernels
from ..errors import ParameterError
from .arm import FlexibleArm
from .linearization import OperatingPoint, operating_point

__all__ = ["ReducedArm", "link_modes", "check_modes", "link_mass_matrices"]




def check_modes(arm: FlexibleArm, modes) -> tuple[int, int]:
    """Modes kept per link as ``(k1, k2)``, each from 1 to the link's elastic coordinates.

    ``modes`` is an int >= 1 (both links) or a pair.
    """
    if isinstance(modes, Integral):
        pair = (modes, modes)
    else:
        try:
            pair = tuple(modes)
        except TypeError:
            pair = ()
    if len(pair) != 2:
        raise ParameterError(f"modes must be an int or a pair (link 1, link 2); got {modes!r}")
    out = []
    caps = tuple(c.size for c in arm.link_coordinates)  # n, m (+1 per dynamic tip slope)
    for k, (v, cap) in enumerate(zip(pair, caps), start=1):
        if isinstance(v, bool) or not isinstance(v, Integral) or not 1 <= v <= cap:
            raise ParameterError(f"modes[link {k}] must be an integer from 1 to {cap} (the "
                                 f"link's elastic coordinates); got {v!r}")
        out.append(int(v))
    return out[0], out[1]


def link_modes(arm: FlexibleArm, modes) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Lowest clamped modes of each link.

    Parameters
    ----------
    arm : FlexibleArm
    modes : int or (int, int)
        Modes per link (capped at the element counts).

    Returns
    -------
    Phi1 : ndarray, shape (len(arm.link_coordinates[0]), k1)
    Phi2 : ndarray, shape (len(arm.link_coordinates[1]), k2)
        Mode shapes on each link's elastic coordinates (its nodes, then its
        tip slope when that is a coordinate), unit tip deflection.
    f1, f2 : ndarray, shapes (k1,), (k2,)
        Their natural frequencies in Hz.
    """
    k1, k2 = check_modes(arm, modes)
    (K1, K2), (m1, m2) = arm.link_stiffness, link_mass_matrices(arm)
    out = []
    for K, Mk, k, tip in ((K1, m1, k1, arm.n - 1), (K2, m2, k2, arm.m - 1)):
        lam, vec = scipy.linalg.eigh(K, Mk, subset_by_index=(0, k - 1))
        vec = vec / vec[tip]  # unit tip deflection: eta is the tip deflection in m
        out.append((vec, np.sqrt(lam) / (2 * np.pi)))
    (phi1, f1), (phi2, f2) = out
    return phi1, phi2, f1, f2


def link_mass_matrices(arm: FlexibleArm) -> tuple[np.ndarray, np.ndarray]:
    """Each link's mass on its elastic coordinates with the joints held, in kg (kg m^2 on a
    slope): link 2 rides on link 1's tip, a kept slope carries its inertia."""
    (c1, c2), (L1, L2) = arm.link_coordinates, arm.link_mass
    m1, m2 = L1.quadratic.copy(), L2.quadratic.copy()
    m1[arm.n - 1, arm.n - 1] += arm.Gamma
    if c1.size > arm.n:
        m1[arm.n, arm.n] += arm.Jh2
    if c2.size > arm.m:
        m2[arm.m, arm.m] += arm.Jp
    return m1, m2


class ReducedArm:
    """The arm with each link's deflections reduced to its lowest modes.

    This class is the plain NumPy reference: every term is the projection of
    :class:`~flexctl.model.arm.FlexibleArm`'s. The compiled kernel used by
    :func:`flexctl.sim.fast.simulate_fast` evaluates the same terms in O(k^2)
    operations, independent of the element count (O(n k^2) with geometric stiffening).

    Parameters
    ----------
    arm : FlexibleArm
        Full model.
    modes : int or (int, int) or "nodes"
        Modes kept per link; at least 1, capped at the element counts. ``"nodes"``
        keeps every coordinate as it is (the basis the identity): the full model in
        this class's kernel, which is how the compiled path runs consistent mass.

    Attributes
    ----------
    k1, k2 : int
        Modes kept on links 1 and 2.
    n_q, n_x : int
        Reduced coordinates ``(eta1, eta2, beta, phi)`` (k1 + k2 + 2) and states.
    T : ndarray, shape (arm.n_q, n_q)
        ``q = T p``.
    frequencies : (ndarray, ndarray)
        Clamped-mode frequencies of the kept modes in Hz.
    stiffness_matrix, damping_matrix : ndarray, shape (n_q, n_q)
    input_matrix : ndarray, shape (n_q, 2)

    Examples
    --------
    The paper's 4 + 4 element arm with two clamped modes per link:

    >>> red = flexctl.ReducedArm(flexctl.FlexibleArm(), 2)
    >>> red.n_q, red.n_x
    (6, 12)
    >>> [f.round(1).tolist() for f in red.frequencies]   # Hz, link 1 then link 2
    [[3.0, 54.5], [10.7, 65.6]]
    """

    def __init__(self, arm: FlexibleArm, modes) -> None:
        if not isinstance(arm, FlexibleArm):
            raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
        self.arm = arm
        self.nodes = isinstance(modes, str) and modes == "nodes"
        if self.nodes:  # every coordinate kept as it is: the full model in this kernel's form
            c1, c2 = (c.size for c in arm.link_coordinates)
            *_, f1, f2 = link_modes(arm, (c1, c2))
            self.Phi1, self.Phi2 = np.eye(c1), np.eye(c2)
        else:
            self.Phi1, self.Phi2, f1, f2 = link_modes(arm, modes)
        self.frequencies = (f1, f2)
        self.k1, self.k2 = self.Phi1.shape[1], self.Phi2.shape[1]
        k1, k2 = self.k1, self.k2
        self.n_q = k1 + k2 + 2
        self.n_x = 2 * self.n_q
        T = np.zeros((arm.n_q, self.n_q))
        c1, c2 = arm.link_coordinates
        T[c1, :k1] = self.Phi1
        T[c2, k1 : k1 + k2] = self.Phi2
        T[arm.i_beta, k1 + k2] = T[arm.i_phi, k1 + k2 + 1] = 1.0
        self.T = T
        self.stiffness_matrix = T.T @ arm.stiffness_matrix @ T
        self.damping_matrix = T.T @ arm.damping_matrix @ T
        self.input_matrix = T.T @ arm.input_matrix
        # mass-weighted left inverse: the projection used by reduce()
        Mq = arm.mass_matrix(np.zeros(arm.n_q))
        self._left = np.linalg.solve(T.T @ Mq @ T, T.T @ Mq)

    def __repr__(self) -> str:
        return f"ReducedArm(n_elements=({self.arm.n}, {self.arm.m}), modes=({self.k1}, {self.k2}))"

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        """``eta1_1 .. eta1_k1, eta2_1 .. eta2_k2, beta, phi``: modal amplitudes (m, scaled
        as the mode shapes) and the joint angles (rad)."""
        if self.nodes:
            names = self.arm.coordinate_names
            return tuple(names[i] for c in self.arm.link_coordinates for i in c) + ("beta", "phi")
        return (tuple(f"eta1_{i + 1}" for i in range(self.k1))
                + tuple(f"eta2_{i + 1}" for i in range(self.k2)) + ("beta", "phi"))

    def project_linear(self, sys: ct.StateSpace) -> ct.StateSpace:
        r"""The full arm's linear model projected onto the kept modes (Galerkin).

        From ``sys`` (:func:`~flexctl.model.linearization.linearize` of :attr:`arm`, states
        ``(q, dq)``), with the mass matrix :math:`M` at its pose:
        :math:`K = -M A_{21}`, :math:`D = -M A_{22}`, :math:`B_q = M B_2`, and with
        ``q = T p``: :math:`M_r = T^T M T`, :math:`K_r = T^T K T`, :math:`D_r = T^T D T`,
        :math:`B_r = T^T B_q`; the outputs :math:`C\,\mathrm{diag}(T, T)`. The rigid
        motion is kept exactly (the joint angles are coordinates of both), and the
        operating point carries over (``p0 = (T^T M T)^{-1} T^T M q0``).

        Parameters
        ----------
        sys : control.StateSpace
            Continuous linear model of :attr:`arm` with its operating point.

        Returns
        -------
        control.StateSpace
            States ``coordinate_names`` and their rates (``d`` prefixed), the inputs and
            outputs of ``sys``, with an operating point.

        Raises
        ------
        ParameterError
            If ``sys`` is not a continuous model of this arm with an operating point.
        """
        op = operating_point(sys)
        n, r = self.arm.n_q, self.n_q
        A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
        if A.shape != (2 * n, 2 * n) or not sys.isctime():
            raise ParameterError(f"sys must be the continuous linear model of this arm "
                                 f"({2 * n} states); got {A.shape[0]} states")
        M = self.arm.mass_matrix(op.x0[:n])
        K, Dm, Bq = -M @ A[n:, :n], -M @ A[n:, n:], M @ B[n:]
        T = self.T
        Mr = T.T @ M @ T
        Ar = np.zeros((2 * r, 2 * r))
        Ar[:r, r:] = np.eye(r)
        Ar[r:, :r] = -np.linalg.solve(Mr, T.T @ K @ T)
        Ar[r:, r:] = -np.linalg.solve(Mr, T.T @ Dm @ T)
        Br = np.zeros((2 * r, B.shape[1]))
        Br[r:] = np.linalg.solve(Mr, T.T @ Bq)
        Tx = scipy.linalg.block_diag(T, T)
        left = np.linalg.solve(Mr, T.T @ M)
        names = self.coordinate_names
        out = ct.ss(Ar, Br, C @ Tx, D, states=list(names) + [f"d{s}" for s in names],
                    inputs=list(sys.input_labels), outputs=list(sys.output_labels),
                    name=f"{sys.name}_modes")
        x0 = np.concatenate((left @ op.x0[:n], left @ op.x0[n:]))
        # a pose at rest lies in the span of T exactly: round-off is not a deflection
        x0[np.abs(x0) < 1e-12 * max(1.0, float(np.max(np.abs(op.x0))))] = 0.0
        out.operating_point = OperatingPoint(x0=x0, u0=op.u0, pose=op.pose, y0=op.y0,
                                             dx0=None if op.dx0 is None else np.zeros(2 * r))
        return out

    # ----------------------------------------------------------- coordinates
    def expand(self, x: np.ndarray) -> np.ndarray:
        """Full states ``(..., arm.n_x)`` from reduced states ``(..., n_x)``."""
        x = np.asarray(x, dtype=float)
        r = self.n_q
        return np.concatenate((x[..., :r] @ self.T.T, x[..., r:] @ self.T.T), axis=-1)

    def reduce(self, x: np.ndarray) -> np.ndarray:
        """Reduced states from full ones by mass-weighted projection (exact in the span)."""
        x = np.asarray(x, dtype=float)
        nq = self.arm.n_q
        return np.concatenate((x[..., :nq] @ self._left.T, x[..., nq:] @ self._left.T), axis=-1)

    # ----------------------------------------------------- projected dynamics
    def mass_matrix(self, p: np.ndarray) -> np.ndarray:
        """``T^T M(T p) T``, shape (n_q, n_q)."""
        return self.T.T @ self.arm.mass_matrix(self.T @ p) @ self.T

    def velocity_terms(self, p: np.ndarray, dp: np.ndarray) -> np.ndarray:
        """``T^T h(T p, T dp)``, shape (n_q,)."""
        return self.T.T @ self.arm.velocity_terms(self.T @ p, self.T @ dp)

    def accelerations(self, p: np.ndarray, dp: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Reduced accelerations, shape (n_q,)."""
        rhs = (self.input_matrix @ tau - self.stiffness_matrix @ p
               - self.damping_matrix @ dp - self.velocity_terms(p, dp))
        a = self.arm
        if a.g != 0.0:
            rhs -= self.T.T @ a.gravity_forces(self.T @ p)
        if np.any(a.friction):
            rhs -= self.T.T @ a.friction_forces(self.T @ dp)
        return np.linalg.solve(self.mass_matrix(p), rhs)

    def dynamics(self, t: float, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``dx/dt`` of the reduced state, shape (n_x,); t in s, tau (2,) in N m."""
        p, dp = x[: self.n_q], x[self.n_q :]
        return np.concatenate((dp, self.accelerations(p, dp, tau)))

    # ----------------------------------------------------------- for kernels
    def pack(self) -> tuple[np.ndarray, np.ndarray]:
        """Constant arrays in the flat layout of the compiled kernel.

        The kernel needs only these sums (``1`` the ones vector, ``e_n`` link
        1's tip, ``P1``, ``P2`` the node rows of the modes, ``t1``, ``t2`` their
        tip-slope rows or zero): ``phin = P1[-1]``,
        ``cphi = P1^T (M1 X1 + Gamma l1 e_n) + Jh2 t1``, ``mu2 = P2^T M2``,
        ``xi2 = P2^T (M2 X2) + Jp t2``,
        ``G1 = P1^T (diag M1 + Gamma e_n e_n^T) P1 + Jh2 t1 t1^T``,
        ``H1 = P1^T diag(M1) P1``, ``G2 = P2^T diag(M2) P2``, the projected K,
        D, B, then the tail ``(Jp, g, f1, f2, v_f, M1_total X1, t2, mu1 =
        P1^T M1_total)``; the head's J1, J2 include Jh2 and Jp. With geometric
        stiffening the mass points of each link (:attr:`FlexibleArm.mass_points`: the
        nodes when lumped, Gauss points and the tip with consistent mass) follow: their
        deflections in the modes ``P1``, ``P2``, their shortening forms in the modes
        (``Gm_p = Phi' G_p Phi``, (n, k1, k1) and (m, k2, k2), n and m the points), their
        masses and abscissae ``M1, X1, M2, X2`` and ``t1``: the abscissae ``X - delta``
        then change the sums above with ``q``, which costs O(n k^2) per call instead of
        O(k^2). ``dims`` is ``(1, k1, k2, stiffening, n, m)`` and then the offset in ``P``
        of each of
        :data:`REDUCED_PARTS` (``dims[R_G1]``, ...), which the kernel reads by name.
        """
        a = self.arm
        L1, L2 = a.link_mass
        F1, F2 = self.Phi1, self.Phi2  # on each link's coordinates (nodes, then a slope)
        P1 = F1[: a.n]
        t1 = F1[a.n] if a.i_s1 is not None else np.zeros(self.k1)
        t2 = F2[a.m] if a.i_s2 is not None else np.zeros(self.k2)
        S1, sxt1 = a.link1_gravity()  # link 2 at link 1's tip
        e_n = np.zeros(F1.shape[0])
        e_n[a.n - 1] = 1.0
        head = [a.l1, a.Gamma, a.J1 + a.Jh2, a.J2 + a.Jp, L2.first, L2.second, L1.second]
        H1 = F1.T @ L1.quadratic @ F1
        G1 = H1 + a.Gamma * np.outer(P1[-1], P1[-1]) + a.Jh2 * np.outer(t1, t1)
        tail = [a.Jp, a.g, *a.friction, a.friction_velocity, sxt1]
        parts = [
            P1[-1], F1.T @ (L1.moment + a.Gamma * a.l1 * e_n) + a.Jh2 * t1,
            F2.T @ L2.load, F2.T @ L2.moment + a.Jp * t2, G1, H1,
            F2.T @ L2.quadratic @ F2, self.stiffness_matrix, self.damping_matrix,
            self.input_matrix, np.asarray(tail), t2, F1.T @ S1,
        ]
        stiff = a.geometric_stiffening
        n_pts = (a.n, a.m)
        if stiff:  # the shortening of every mass point, in the modes: 1/2 eta' Gm_p eta
            Q1, Q2 = a.mass_points  # the nodes when lumped; the tip is the last point
            gm1 = np.einsum("ia,pij,jb->pab", F1, Q1.shortening, F1)
            gm2 = np.einsum("ia,pij,jb->pab", F2, Q2.shortening, F2)
            parts += [Q1.across @ F1, Q2.across @ F2, gm1, gm2, Q1.mass, Q1.x, Q2.mass, Q2.x,
                      t1, [a.Jh2]]
            n_pts = (Q1.mass.size, Q2.mass.size)
        flat = [np.ravel(np.asarray(v, float)) for v in parts]
        flat += [np.zeros(0)] * (len(REDUCED_PARTS) - len(flat))  # no stiffening: empty parts
        offsets = len(head) + np.concatenate(([0], np.cumsum([v.size for v in flat])[:-1]))
        P = np.ascontiguousarray(np.concatenate([np.asarray(head, float), *flat]))
        sizes = [1, self.k1, self.k2, int(stiff), *n_pts]
        return P, np.concatenate((sizes, offsets)).astype(np.int64)


#: The parts of the reduced model's ``P`` after its 7-value head, in order
#: (:meth:`ReducedArm.pack`); ``dims`` holds 6 sizes and then their offsets, read by name.
REDUCED_PARTS = ("phin", "cphi", "mu2", "xi2", "G1", "H1", "G2", "K", "D", "B", "tail", "t2",
                 "mu1", "P1", "P2", "Gm1", "Gm2", "M1", "X1", "M2", "X2", "t1", "Jh2")
(R_PHIN, R_CPHI, R_MU2, R_XI2, R_G1, R_H1, R_G2, R_K, R_D, R_B, R_TAIL, R_T2, R_MU1, R_P1,
 R_P2, R_GM1, R_GM2, R_M1, R_X1, R_M2, R_X2, R_T1, R_JH2) = range(6, 6 + len(REDUCED_PARTS))


@njit(cache=True)
def _part(P, dims, k, size):
    """The part of ``P`` whose offset ``dims[k]`` holds, ``size`` values long."""
    return P[dims[k] : dims[k] + size]


@njit(cache=True)
def _modal_stiffening(q, dq, h, k1, k2, n, m, P1, P2, Y1, Y2, r1, r2, X1e, X2e, M1, M2, gam,
                      l1, c, s, us, dus, dphi, dbeta):
    """Adds ``T' E`` to ``h`` (r,), ``E`` the shortening's terms of the full model in node
    space (:meth:`FlexibleArm._stiffening_terms`); ``Y`` holds ``Gm_p eta`` per node."""
    U1, dU1, U2, dU2 = np.zeros(n), np.zeros(n), np.zeros(m), np.zeros(m)
    for i in range(n):
        for a in range(k1):
            U1[i] += P1[i, a] * q[a]
            dU1[i] += P1[i, a] * dq[a]
    for j in range(m):
        for a in range(k2):
            U2[j] += P2[j, a] * q[k1 + a]
            dU2[j] += P2[j, a] * dq[k1 + a]
    F1, F2, e1, e2 = np.empty(n), np.empty(m), np.empty(n), np.empty(m)
    rn = r1[n - 1]
    s2v1, s2r2, s2x, s2v2, f2 = 0.0, 0.0, 0.0, 0.0, 0.0
    for j in range(m):
        v1y = dus + dphi * l1 - s * dbeta * U2[j] + c * (dU2[j] + dbeta * X2e[j])  # frame 1
        v2y = s * dphi * us + c * (dus + dphi * l1) + dU2[j] + dbeta * X2e[j]  # frame 2
        F2[j] = M2[j] * dbeta * v2y
        f2 += M2[j] * v1y
        s2v1 += M2[j] * (v1y + dphi * l1)
        s2r2 += M2[j] * r2[j]
        s2x += M2[j] * (c * X2e[j] - s * U2[j])
        s2v2 += M2[j] * (v2y + dbeta * X2e[j]) * r2[j]
    hp, hb = 0.0, 0.0
    for i in range(n):
        F1[i] = M1[i] * dphi * (dU1[i] + dphi * X1e[i])
        e1[i] = -M1[i] * dphi * r1[i]
        hp -= M1[i] * (dU1[i] + 2.0 * dphi * X1e[i]) * r1[i]
    F1[n - 1] += dphi * f2
    hp -= rn * s2v1 + dbeta * (s * us + c * l1) * s2r2
    e1[n - 1] -= rn * dphi * gam + dbeta * c * s2r2
    for j in range(m):
        e2[j] = -rn * dphi * c * M2[j] - M2[j] * dbeta * r2[j]
    hb -= rn * dphi * s2x + s2v2
    for a in range(k1):
        acc = 0.0
        for i in range(n):
            acc += P1[i, a] * e1[i] + F1[i] * Y1[i, a]
        h[a] += acc
    for a in range(k2):
        acc = 0.0
        for j in range(m):
            acc += P2[j, a] * e2[j] + F2[j] * Y2[j, a]
        h[k1 + a] += acc
    h[k1 + k2] += hb
    h[k1 + k2 + 1] += hp


@njit(cache=True)
def accel_reduced(P, dims, q, dq, tau, W, out):
    """Reduced accelerations into ``out`` (r,); ``W`` scratch (>= r + r^2). See ReducedArm.pack."""
    k1, k2 = dims[1], dims[2]
    r = k1 + k2 + 2
    ib, ip = k1 + k2, k1 + k2 + 1
    l1, gam, J1, J2, sx2, sxx2, sxx1 = P[0], P[1], P[2], P[3], P[4], P[5], P[6]
    phin, cphi = _part(P, dims, R_PHIN, k1), _part(P, dims, R_CPHI, k1)
    mu2, xi2 = _part(P, dims, R_MU2, k2), _part(P, dims, R_XI2, k2)
    G1 = _part(P, dims, R_G1, k1 * k1).reshape((k1, k1))
    H1 = _part(P, dims, R_H1, k1 * k1).reshape((k1, k1))
    G2 = _part(P, dims, R_G2, k2 * k2).reshape((k2, k2))
    Kr = _part(P, dims, R_K, r * r).reshape((r, r))
    Dr = _part(P, dims, R_D, r * r).reshape((r, r))
    Br = _part(P, dims, R_B, 2 * r).reshape((r, 2))
    o = dims[R_TAIL]  # Jp, g, f1, f2, v_f, M1_total X1
    Jp, grav, f1, f2, vf, sxt1 = P[o], P[o + 1], P[o + 2], P[o + 3], P[o + 4], P[o + 5]
    t2, mu1 = _part(P, dims, R_T2, k2), _part(P, dims, R_MU1, k1)
    rhs = W[:r]
    M = W[r : r + r * r].reshape((r, r))
    stiff = dims[3] != 0
    if stiff:  # shortened abscissae: the sums that hold X, l1 move with q
        n, m = dims[4], dims[5]
        P1 = _part(P, dims, R_P1, n * k1).reshape((n, k1))
        P2 = _part(P, dims, R_P2, m * k2).reshape((m, k2))
        Gm1 = _part(P, dims, R_GM1, n * k1 * k1).reshape((n, k1, k1))
        Gm2 = _part(P, dims, R_GM2, m * k2 * k2).reshape((m, k2, k2))
        M1n, X1n = _part(P, dims, R_M1, n), _part(P, dims, R_X1, n)
        M2n, X2n = _part(P, dims, R_M2, m), _part(P, dims, R_X2, m)
        t1 = _part(P, dims, R_T1, k1)
        Jh2 = P[dims[R_JH2]]
        Y1, Y2 = np.empty((n, k1)), np.empty((m, k2))  # Gm_p eta of every node
        X1e, X2e, r1, r2 = np.empty(n), np.empty(m), np.empty(n), np.empty(m)
        for p_ in range(n):
            dl, rt = 0.0, 0.0
            for a in range(k1):
                y = 0.0
                for b in range(k1):
                    y += Gm1[p_, a, b] * q[b]
                Y1[p_, a] = y
                dl += 0.5 * q[a] * y
                rt += y * dq[a]
            X1e[p_], r1[p_] = X1n[p_] - dl, rt
        for p_ in range(m):
            dl, rt = 0.0, 0.0
            for a in range(k2):
                y = 0.0
                for b in range(k2):
                    y += Gm2[p_, a, b] * q[k1 + b]
                Y2[p_, a] = y
                dl += 0.5 * q[k1 + a] * y
                rt += y * dq[k1 + a]
            X2e[p_], r2[p_] = X2n[p_] - dl, rt
        l1 = X1e[n - 1]
        sx2, sxx2, sxx1 = 0.0, 0.0, 0.0
        for j in range(m):
            sx2 += M2n[j] * X2e[j]
            sxx2 += M2n[j] * X2e[j] ** 2
        for i in range(n):
            sxx1 += M1n[i] * X1e[i] ** 2
        cphi, xi2 = np.empty(k1), np.empty(k2)
        for a in range(k1):
            v = gam * l1 * P1[n - 1, a] + Jh2 * t1[a]
            for i in range(n):
                v += P1[i, a] * M1n[i] * X1e[i]
            cphi[a] = v
        for a in range(k2):
            v = 0.0
            for j in range(m):
                v += P2[j, a] * M2n[j] * X2e[j]
            xi2[a] = v + Jp * t2[a]

    us, dus, su2, dsu2 = 0.0, 0.0, 0.0, 0.0
    for a in range(k1):
        us += phin[a] * q[a]
        dus += phin[a] * dq[a]
    for b in range(k2):
        su2 += mu2[b] * q[k1 + b]
        dsu2 += mu2[b] * dq[k1 + b]
    d = q[ib] - q[ip]
    c, s = np.cos(d), np.sin(d)
    w1, w2 = s * l1 - c * us, c * l1 + s * us
    dphi, dbeta = dq[ip], dq[ib]
    # quadratic forms eta1' H1 eta1, eta1' H1 deta1, eta2' G2 eta2, eta2' G2 deta2
    e1h, e1hd, e2g, e2gd = 0.0, 0.0, 0.0, 0.0
    for a in range(k1):
        for b in range(k1):
            e1h += q[a] * H1[a, b] * q[b]
            e1hd += q[a] * H1[a, b] * dq[b]
    for a in range(k2):
        for b in range(k2):
            e2g += q[k1 + a] * G2[a, b] * q[k1 + b]
            e2gd += q[k1 + a] * G2[a, b] * dq[k1 + b]

    # mass matrix T' M(Tp) T (upper triangle, then mirrored)
    for a in range(k1):
        for b in range(k1):
            M[a, b] = G1[a, b]
        for b in range(k2):
            M[a, k1 + b] = c * phin[a] * mu2[b]
        M[a, ib] = phin[a] * (c * sx2 - s * su2)
        M[a, ip] = cphi[a]
    for a in range(k2):
        for b in range(k2):
            M[k1 + a, k1 + b] = G2[a, b] + Jp * t2[a] * t2[b]
        M[k1 + a, ib] = xi2[a]
        M[k1 + a, ip] = w2 * mu2[a]
    M[ib, ib] = sxx2 + e2g + J2
    M[ib, ip] = w2 * sx2 - w1 * su2
    M[ip, ip] = sxx1 + e1h + gam * (l1 * l1 + us * us) + J1
    for a in range(r):
        for b in range(a):
            M[a, b] = M[b, a]

    # velocity terms T' h(Tp, T dp); ax, ay: joint-2 acceleration seen in frame 2
    ax = dphi**2 * w2 + 2.0 * c * dphi * dus
    ay = dphi**2 * w1 + 2.0 * s * dphi * dus
    fx = -(dbeta**2) * sx2 - 2.0 * dbeta * dsu2 - ax * gam  # total force on link 2's nodes
    fy = -(dbeta**2) * su2 + ay * gam
    for a in range(k1):
        acc = 0.0
        for b in range(k1):
            acc += H1[a, b] * q[b]
        rhs[a] = -(dphi**2) * acc + phin[a] * (s * fx + c * fy)
    for a in range(k2):
        acc = 0.0
        for b in range(k2):
            acc += G2[a, b] * q[k1 + b]
        rhs[k1 + a] = -(dbeta**2) * acc + ay * mu2[a]
    rhs[ib] = ay * sx2 + 2.0 * dbeta * e2gd + ax * su2
    rhs[ip] = 2.0 * dphi * e1hd + w1 * fx + w2 * fy
    if stiff:  # FlexibleArm._stiffening_terms, projected on the modes
        _modal_stiffening(q, dq, rhs, k1, k2, n, m, P1, P2, Y1, Y2, r1, r2, X1e, X2e, M1n, M2n,
                          gam, l1, c, s, us, dus, dphi, dbeta)

    # rhs = B tau - K p - D dp - h
    for a in range(r):
        acc = Br[a, 0] * tau[0] + Br[a, 1] * tau[1] - rhs[a]
        for b in range(r):
            acc -= Kr[a, b] * q[b] + Dr[a, b] * dq[b]
        rhs[a] = acc
    if f1 != 0.0 or f2 != 0.0:  # smoothed Coulomb friction on the motor rates B' dp
        for j in range(2):
            v = 0.0
            for a in range(r):
                v += Br[a, j] * dq[a]
            fr = (f1 if j == 0 else f2) * np.tanh(v / vf)
            for a in range(r):
                rhs[a] -= fr * Br[a, j]
    if grav != 0.0:  # T' G(T p)
        cp, sp, cb, sb = np.cos(q[ip]), np.sin(q[ip]), np.cos(q[ib]), np.sin(q[ib])
        su1 = 0.0
        for a in range(k1):
            rhs[a] -= grav * cp * mu1[a]
            su1 += mu1[a] * q[a]
        for b in range(k2):
            rhs[k1 + b] -= grav * cb * mu2[b]
        rhs[ib] -= grav * (cb * sx2 - sb * su2)
        rhs[ip] -= grav * (cp * sxt1 - sp * su1)
    # Cholesky M = L L' in place (lower triangle), then two triangular solves
    for j in range(r):
        v = M[j, j]
        for k in range(j):
            v -= M[j, k] * M[j, k]
        v = np.sqrt(v)
        M[j, j] = v
        for i in range(j + 1, r):
            w = M[i, j]
            for k in range(j):
                w -= M[i, k] * M[j, k]
            M[i, j] = w / v
    for i in range(r):
        v = rhs[i]
        for k in range(i):
            v -= M[i, k] * out[k]
        out[i] = v / M[i, i]
    for i in range(r - 1, -1, -1):
        v = out[i]
        for k in range(i + 1, r):
            v -= M[k, i] * out[k]
        out[i] = v / M[i, i]


_kernels.install(globals())  # the kernels compiled at install are read after numba's cache
