"""Finite elements of one link: cubic Euler-Bernoulli beams, lumped or consistent mass.

Each link is a cantilever clamped at its root and discretised by ``n`` cubic
(Hermite) elements. The nodal rotations are removed by static condensation: with
the paper's lumped masses they carry no inertia; with consistent mass
(:func:`consistent_link_mass`) the field between the nodes is the one the
condensation recovers, so the mass still reads the condensed coordinates only.
Link 1 keeps its tip slope ``s`` because the joint-2 reaction moment acts on it
(the paper's eqs. 27-30).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .parameters import ArmParameters

__all__ = [
    "element_stiffness",
    "cantilever_stiffness",
    "condensed_stiffness",
    "tip_moment_stiffness",
    "cantilever_flexibility",
    "node_positions",
    "lumped_masses",
    "element_geometric_matrix",
    "shortening_matrices",
    "rotation_recovery",
    "element_mass",
    "LinkMass",
    "lumped_link_mass",
    "consistent_link_mass",
    "MassPoints",
    "lumped_points",
    "consistent_points",
]


def element_stiffness(ei: float, length: float) -> np.ndarray:
    """Stiffness of one cubic beam element, DOFs (w1, theta1, w2, theta2).

    Parameters
    ----------
    ei : float
        Flexural rigidity in N m^2.
    length : float
        Element length in m.

    Returns
    -------
    ndarray, shape (4, 4)
        In N/m, N, N m consistent with displacements in m and rotations in rad.
    """
    L = length
    return (ei / L**3) * np.array(
        [
            [12.0, 6 * L, -12.0, 6 * L],
            [6 * L, 4 * L**2, -6 * L, 2 * L**2],
            [-12.0, -6 * L, 12.0, -6 * L],
            [6 * L, 2 * L**2, -6 * L, 4 * L**2],
        ]
    )


def cantilever_stiffness(ei: float, length: float, n: int) -> np.ndarray:
    """Assembled stiffness of a cantilever of ``n`` equal elements, root clamped.

    Returns
    -------
    ndarray, shape (2n, 2n)
        DOFs ordered (w1, theta1, w2, theta2, ..., wn, thetan) for nodes 1..n.
    """
    ke = element_stiffness(ei, length / n)
    full = np.zeros((2 * (n + 1), 2 * (n + 1)))
    for e in range(n):  # assembly runs once per model, not in the hot path
        sl = slice(2 * e, 2 * e + 4)
        full[sl, sl] += ke
    return full[2:, 2:]


def _condense(k: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Static condensation onto the DOFs ``keep``: K_kk - K_kd K_dd^-1 K_dk."""
    drop = np.setdiff1d(np.arange(k.shape[0]), keep)
    kkk = k[np.ix_(keep, keep)]
    if drop.size == 0:
        return kkk
    kkd = k[np.ix_(keep, drop)]
    kdd = k[np.ix_(drop, drop)]
    return kkk - kkd @ np.linalg.solve(kdd, kkd.T)


def condensed_stiffness(ei: float, length: float, n: int) -> np.ndarray:
    """Nodal-translation stiffness of a cantilever loaded by nodal forces only.

    Equals the inverse of :func:`cantilever_flexibility` at the nodes.

    Returns
    -------
    ndarray, shape (n, n)
        In N/m.
    """
    k = _condense(cantilever_stiffness(ei, length, n), np.arange(0, 2 * n, 2))
    return 0.5 * (k + k.T)


def tip_moment_stiffness(ei: float, length: float, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Stiffness keeping the tip slope: the paper's eq. (27).

    Returns
    -------
    Kp : ndarray, shape (n, n)
        K' in N/m.
    K : ndarray, shape (n,)
        Coupling of the translations with the tip slope, in N/rad.
    k : float
        Tip-slope stiffness in N m/rad.

    Notes
    -----
    ``[[Kp, K], [K^T, k]] @ [U; s] = [f; T]``; eliminating ``s`` gives
    ``K'' = Kp - K K^T / k``, equal to :func:`condensed_stiffness`.
    """
    keep = np.append(np.arange(0, 2 * n, 2), 2 * n - 1)
    kk = _condense(cantilever_stiffness(ei, length, n), keep)
    kk = 0.5 * (kk + kk.T)
    return kk[:n, :n], kk[:n, n].copy(), float(kk[n, n])


def cantilever_flexibility(ei: float, x: np.ndarray) -> np.ndarray:
    """Closed-form flexibility of a cantilever at the points ``x``.

    ``F_ij = x_i^2 (3 x_j - x_i) / (6 EI)`` for ``x_i <= x_j`` (symmetric):
    the deflection at ``x_j`` under a unit force at ``x_i``.

    Parameters
    ----------
    ei : float
        Flexural rigidity in N m^2.
    x : array_like, shape (k,)
        Distances from the clamped root in m.

    Returns
    -------
    ndarray, shape (k, k)
        In m/N.
    """
    x = np.asarray(x, dtype=float)
    a = np.minimum.outer(x, x)
    b = np.maximum.outer(x, x)
    return a**2 * (3 * b - a) / (6 * ei)


def node_positions(length: float, n: int) -> np.ndarray:
    """Undeformed positions ``X_i = i l / n`` of nodes 1..n in m, shape (n,)."""
    return length * np.arange(1, n + 1) / n


def lumped_masses(p: ArmParameters) -> tuple[np.ndarray, np.ndarray]:
    """Lumped nodal masses of both links in kg.

    Interior nodes get ``rho l / n``, end nodes half of that. Node n of link 1
    (joint 2) also carries half an element of link 2 and the joint-2 mass;
    node m of link 2 carries the payload. The root nodes sit on the joint
    axes and move with no translation, so they are left out.

    Returns
    -------
    M1 : ndarray, shape (n,)
    M2 : ndarray, shape (m,)
    """
    (l1, l2), (r1, r2), (n, m) = p.length, p.mass_per_length, p.n_elements
    m1 = np.full(n, r1 * l1 / n)
    m1[-1] = r1 * l1 / (2 * n) + r2 * l2 / (2 * m) + p.joint2_mass
    m2 = np.full(m, r2 * l2 / m)
    m2[-1] = r2 * l2 / (2 * m) + p.payload_mass
    return m1, m2


def element_geometric_matrix(length: float) -> np.ndarray:
    """``G_e`` with ``integral of w'^2 dx = d^T G_e d`` over one cubic element.

    Parameters
    ----------
    length : float
        Element length in m.

    Returns
    -------
    ndarray, shape (4, 4)
        DOFs (w1, theta1, w2, theta2), in 1/m, 1, m consistent with displacements
        in m and rotations in rad: the geometric stiffness of the element under a
        unit axial tension (N).
    """
    L = length
    return np.array(
        [
            [36.0, 3 * L, -36.0, 3 * L],
            [3 * L, 4 * L**2, -3 * L, -(L**2)],
            [-36.0, -3 * L, 36.0, -3 * L],
            [3 * L, -(L**2), -3 * L, 4 * L**2],
        ]
    ) / (30.0 * L)


def rotation_recovery(ei: float, length: float, n: int, keep_slope: bool = False) -> np.ndarray:
    """Nodal deflections and rotations of a cantilever from its condensed coordinates.

    The condensed rotations follow from ``K_dd d_d + K_dk u = 0`` (no moment on them):
    the shape under nodal forces, whose strain energy the condensed stiffness stores.

    Parameters
    ----------
    ei : float
        Flexural rigidity in N m^2 (the result does not depend on it).
    length : float
        Link length in m.
    n : int
        Number of elements.
    keep_slope : bool
        The tip slope is a coordinate: ``u = (w_1..w_n, theta_n)``, else ``(w_1..w_n)``.

    Returns
    -------
    ndarray, shape (2n, n or n + 1)
        ``(w_1, theta_1, ..., w_n, theta_n) = R u`` (1 on translations, 1/m on rotations).
    """
    full = cantilever_stiffness(ei, length, n)
    keep = np.arange(0, 2 * n, 2)
    if keep_slope:
        keep = np.append(keep, 2 * n - 1)
    drop = np.setdiff1d(np.arange(2 * n), keep)
    R = np.zeros((2 * n, keep.size))
    R[keep, np.arange(keep.size)] = 1.0
    if drop.size:
        R[drop] = -np.linalg.solve(full[np.ix_(drop, drop)], full[np.ix_(drop, keep)])
    return R


def shortening_matrices(ei: float, length: float, n: int, keep_slope: bool = False
                        ) -> np.ndarray:
    r"""Axial shortening of each node of a cantilever from its transverse deflection.

    The node at ``X_i`` comes closer to the root by
    :math:`\delta_i = \tfrac12 \int_0^{X_i} w'(x)^2\,dx = \tfrac12 u^T G_i u`,
    with ``w`` the cubic interpolation of the element nodal values and the
    rotations the model condenses recovered as the statics of the condensation
    gives them (the rotations of the beam under the same nodal forces, no moment
    at the tip unless its slope is kept), so the shape is the one the condensed
    stiffness stores its strain energy in.

    Parameters
    ----------
    ei : float
        Flexural rigidity in N m^2 (sets the shape only; the result does not
        depend on its value).
    length : float
        Link length in m.
    n : int
        Number of elements.
    keep_slope : bool
        ``u = (w_1..w_n, theta_n)`` (the tip slope is a coordinate) instead of
        ``u = (w_1..w_n)``.

    Returns
    -------
    ndarray, shape (n, k, k)
        ``G_i`` for nodes 1..n, in 1/m on translations (``k = n`` or ``n + 1``).
    """
    R = np.vstack((np.zeros((2, n + keep_slope)), rotation_recovery(ei, length, n, keep_slope)))
    ge = element_geometric_matrix(length / n)  # the clamped root: w0 = theta0 = 0 above
    k = R.shape[1]
    out = np.empty((n, k, k))
    acc = np.zeros((k, k))
    for e in range(n):  # once per model
        Re = R[2 * e : 2 * e + 4]
        acc = acc + Re.T @ ge @ Re
        out[e] = 0.5 * (acc + acc.T)
    return out


def element_mass(rho: float, length: float) -> np.ndarray:
    """Consistent mass of one cubic beam element, DOFs (w1, theta1, w2, theta2).

    ``integral of rho w^2 dx = d^T M_e d`` with ``w`` the cubic (Hermite)
    interpolation of the nodal values ``d``.

    Parameters
    ----------
    rho : float
        Mass per length in kg/m.
    length : float
        Element length in m.

    Returns
    -------
    ndarray, shape (4, 4)
        In kg, kg m, kg m^2 consistent with displacements in m and rotations in rad.
    """
    L = length
    return (rho * L / 420.0) * np.array(
        [
            [156.0, 22 * L, 54.0, -13 * L],
            [22 * L, 4 * L**2, 13 * L, -3 * L**2],
            [54.0, 13 * L, 156.0, -22 * L],
            [-13 * L, -3 * L**2, -22 * L, 4 * L**2],
        ]
    )


def _hermite_moments(length: float) -> tuple[np.ndarray, np.ndarray]:
    """``integral of N dxi`` and ``integral of xi N dxi`` over one element, (4,) each."""
    L = length
    return (np.array([L / 2, L**2 / 12, L / 2, -(L**2) / 12]),
            np.array([3 * L**2 / 20, L**3 / 30, 7 * L**2 / 20, -(L**3) / 20]))


class LinkMass(NamedTuple):
    """How a link's mass enters the kinetic energy and gravity, on its elastic coordinates.

    With ``w(x)`` the link's deflection field and ``u`` its coordinates (nodal
    deflections, then the tip slope when it is one), the link's own mass (and the
    point mass at its tip: joint 2 on link 1, the payload on link 2) gives
    ``integral rho w^2 = u' quadratic u``, ``integral rho w = load . u`` and
    ``integral rho x w = moment . u``; ``first`` and ``second`` are ``integral
    rho x`` and ``integral rho x^2`` of the undeformed link (kg m, kg m^2) and
    ``total`` its mass (kg). For lumped masses ``quadratic`` is diagonal and
    ``load`` holds the nodal masses.
    """

    quadratic: np.ndarray  #: (k, k) in kg (kg m, kg m^2 on a slope)
    load: np.ndarray  #: (k,) in kg (kg m on a slope)
    moment: np.ndarray  #: (k,) in kg m (kg m^2 on a slope)
    first: float  #: kg m
    second: float  #: kg m^2
    total: float  #: kg


def lumped_link_mass(masses: np.ndarray, X: np.ndarray, keep_slope: bool) -> LinkMass:
    """:class:`LinkMass` of nodal point masses ``masses`` (kg) at abscissae ``X`` (m)."""
    k = masses.size + int(keep_slope)
    Q = np.zeros((k, k))
    Q[np.arange(masses.size), np.arange(masses.size)] = masses
    load, moment = np.zeros(k), np.zeros(k)
    load[: masses.size], moment[: masses.size] = masses, masses * X
    return LinkMass(Q, load, moment, float(masses @ X), float(masses @ X**2),
                    float(masses.sum()))


def consistent_link_mass(ei: float, rho: float, length: float, n: int, keep_slope: bool,
                         tip_mass: float) -> LinkMass:
    """:class:`LinkMass` of a cantilever's distributed mass on cubic elements (consistent mass).

    The field between nodes is the cubic interpolation of the nodal deflections
    and rotations, the rotations recovered from the condensed coordinates as the
    statics of the condensation gives them (:func:`rotation_recovery`: the shape
    the condensed stiffness stores its strain energy in). This is the
    Rayleigh-Ritz method on that shape space (C2 cubic splines): the frequencies
    converge as ``1/n^4`` instead of the lumped ``1/n^2``.

    Parameters
    ----------
    ei : float
        Flexural rigidity in N m^2 (sets the recovered shape only).
    rho : float
        Mass per length in kg/m.
    length : float
        Link length in m.
    n : int
        Number of elements.
    keep_slope : bool
        The tip slope is a coordinate (``u = (w_1..w_n, theta_n)``).
    tip_mass : float
        Point mass at the tip in kg.
    """
    le = length / n
    full = np.zeros((2 * (n + 1), 2 * (n + 1)))
    load, moment = np.zeros(2 * (n + 1)), np.zeros(2 * (n + 1))
    me = element_mass(rho, le)
    s0, s1 = _hermite_moments(le)
    for e in range(n):  # once per model
        sl = slice(2 * e, 2 * e + 4)
        full[sl, sl] += me
        load[sl] += rho * s0
        moment[sl] += rho * (e * le * s0 + s1)  # x = x_e + xi
    R = rotation_recovery(ei, length, n, keep_slope)
    Q = R.T @ full[2:, 2:] @ R
    Q = 0.5 * (Q + Q.T)
    ld, mo = R.T @ load[2:], R.T @ moment[2:]
    Q[n - 1, n - 1] += tip_mass
    ld[n - 1] += tip_mass
    mo[n - 1] += tip_mass * length
    return LinkMass(Q, ld, mo, rho * length**2 / 2 + tip_mass * length,
                    rho * length**3 / 3 + tip_mass * length**2, rho * length + tip_mass)


class MassPoints(NamedTuple):
    """A link's mass as points that ride on its deflection field, for geometric stiffening.

    Point ``p`` of mass ``mass[p]`` sits at abscissa ``x[p]``, deflects by ``across[p] . u``
    and comes closer to the root by ``1/2 u' shortening[p] u`` (``u`` the link's
    coordinates). The last point is the link's tip (its row of ``across`` picks the tip
    deflection). With lumped masses the points are the nodes; with consistent mass they are
    Gauss points of every element and the tip, whose sums integrate the consistent
    integrals of :class:`LinkMass` exactly.
    """

    across: np.ndarray  #: (P, k)
    shortening: np.ndarray  #: (P, k, k) in 1/m on translations
    mass: np.ndarray  #: (P,) in kg
    x: np.ndarray  #: (P,) in m


def lumped_points(masses: np.ndarray, X: np.ndarray, G: np.ndarray) -> MassPoints:
    """The nodes as :class:`MassPoints`: ``masses`` (kg), abscissae ``X`` (m) and the nodes'
    shortening forms ``G`` (n, k, k) of :func:`shortening_matrices`."""
    n, k = masses.size, G.shape[1]
    across = np.zeros((n, k))
    across[np.arange(n), np.arange(n)] = 1.0
    return MassPoints(across, G, masses.copy(), X.copy())


#: Gauss points per element of :func:`consistent_points`: 4 integrate ``rho N N'`` (degree
#: 6) exactly.
GAUSS_POINTS = 4


def consistent_points(ei: float, rho: float, length: float, n: int, keep_slope: bool,
                      tip_mass: float) -> MassPoints:
    """A link's consistent mass as :class:`MassPoints`: Gauss points and the tip.

    Each element carries :data:`GAUSS_POINTS` Gauss-Legendre points of mass ``rho w_g``
    (the weights); the field there is the Hermite interpolation of the nodal values that
    :func:`rotation_recovery` gives, and the shortening is
    ``1/2 integral_0^x w'^2`` up to the point. The tip is one more point with
    ``tip_mass`` (which may be 0). The sums of mass, ``mass x``, ``mass x^2``, ``mass
    across`` and ``mass across across'`` equal :func:`consistent_link_mass`'s integrals.
    """
    le = length / n
    R = np.vstack((np.zeros((2, n + keep_slope)), rotation_recovery(ei, length, n, keep_slope)))
    k = R.shape[1]
    xg, wg = np.polynomial.legendre.leggauss(GAUSS_POINTS)
    x3, w3 = np.polynomial.legendre.leggauss(3)  # w'^2 is of degree 4 on an element

    def shape(xi):
        s = xi / le
        N = np.array([1 - 3 * s**2 + 2 * s**3, le * (s - 2 * s**2 + s**3), 3 * s**2 - 2 * s**3,
                      le * (-(s**2) + s**3)])
        dN = np.array([(-6 * s + 6 * s**2) / le, 1 - 4 * s + 3 * s**2, (6 * s - 6 * s**2) / le,
                       -2 * s + 3 * s**2])
        return N, dN

    def partial(xi):  # integral_0^xi N' N'^T over one element
        out = np.zeros((4, 4))
        for a, w in zip(x3, w3):
            _, dN = shape((a + 1) * xi / 2)
            out += (w * xi / 2) * np.outer(dN, dN)
        return out

    across, short, mass, xs = [], [], [], []
    done = np.zeros((k, k))  # the shortening forms of the whole elements before this one
    for e in range(n):
        Re = R[2 * e : 2 * e + 4]
        for a, w in zip(xg, wg):
            xi = (a + 1) * le / 2
            N, _ = shape(xi)
            across.append(N @ Re)
            short.append(done + Re.T @ partial(xi) @ Re)
            mass.append(rho * w * le / 2)
            xs.append(e * le + xi)
        done = done + Re.T @ element_geometric_matrix(le) @ Re
    tip = np.zeros(k)
    tip[n - 1] = 1.0
    across.append(tip)
    short.append(done)
    mass.append(tip_mass)
    xs.append(length)
    short = np.array(short)
    return MassPoints(np.array(across), 0.5 * (short + short.transpose(0, 2, 1)),
                      np.array(mass), np.array(xs))
