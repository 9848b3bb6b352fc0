r"""The compiled closed loop's right-hand side: the arm's dynamics and the linear law (numba).

The kernels mirror :class:`~flexctl.model.arm.FlexibleArm` term by term: the
velocity terms ``h``, the arrow-structure O(n + m) mass solve and the
accelerations of

.. math:: M(q)\,\ddot q + h(q, \dot q) + D \dot q + K q = B_\tau \tau ,

and evaluate a :class:`~flexctl.sim.linear.CompiledLaw` (reference, feedforward, gravity,
observer, measurement) inside them. :func:`rhs` is the closed loop's ``dz/dt`` that both
compiled integrators step, the Dormand-Prince pair of :mod:`flexctl.sim.fast` and Radau
IIA of :mod:`flexctl.sim.implicit`; :func:`rms` their error norm, :func:`rhs_scratch` its
workspace and ``FAIL_*`` the failure codes they return. Here below both integrators, so
neither imports the other's module for them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.extending import overload

from .. import kernels as _kernels
from ..errors import ParameterError
from ..model import fem
from ..model.arm import FlexibleArm
from ..model.reduction import accel_reduced
from .linear import gravity_constants, gravity_state, rigid_arm_constants

__all__ = [
    "FAIL_STEP", "FAIL_NONFINITE", "FAIL_STOPPED", "FAIL_BUDGET",
    "pack_arm", "velocity_terms", "solve_mass", "accelerations", "accel_full", "solve_full_kernel",
    "model_accel",
    "measure", "law_torque", "law_state", "continuous_law", "rhs", "rms", "rhs_scratch",
    "ff_constants", "sag_constants", "rigid_feedforward", "LawArrays", "LawConstants",
    "ARM_PARTS",
]

_HEADER = 8  # l1, Gamma, J1, J2, a1, a2, c1, c2

#: The parts of ``P`` after its header, in order (:func:`pack_arm`); ``dims`` holds the sizes
#: (kind, n, m, has_s1, has_s2, stiffening) and then the offset in ``P`` of each part, read
#: by the kernels through the names below, so no kernel counts the layout itself.
ARM_PARTS = ("M1", "X1", "M2", "X2", "bu", "K1", "K2", "tail", "Ks1", "Ks2", "R1", "R2", "G1",
             "G2")
_N_SIZES = 6
(O_M1, O_X1, O_M2, O_X2, O_BU, O_K1, O_K2, O_TAIL, O_KS1, O_KS2, O_R1, O_R2, O_G1,
 O_G2) = range(_N_SIZES, _N_SIZES + len(ARM_PARTS))

class LawArrays(NamedTuple):
    """The arrays of a :class:`~flexctl.sim.linear.CompiledLaw` as the kernels read them
    (``LW``; built by :func:`flexctl.sim.fast.law_arrays`). ``w = (x, y, r, tau_ff, g(r))``
    is the law's input: state, readings, reference (6,), rigid feedforward (2,) and gravity
    features (4,)."""

    Cc: np.ndarray  #: (2, n_c) torque from the law's state
    Dw: np.ndarray  #: (2, n_w) torque from w
    d0: np.ndarray  #: (2,) constant torque
    Ac: np.ndarray  #: (n_c, n_c) law state from itself
    Bw: np.ndarray  #: (n_c, n_w) law state from w
    Bu: np.ndarray  #: (n_c, 2) law state from the applied (limited) torque
    Bv: np.ndarray  #: (n_c, 2) law state from the commanded torque
    b0: np.ndarray  #: (n_c,) constant
    Cm: np.ndarray  #: (n_y, n_x + n_c + 2) readings from (x, x_c, applied torque)
    noise: np.ndarray  #: (K, n_y) reading noise, one row per noise interval
    limit: np.ndarray  #: (2,) the law's own torque limit in N m
    schedule: np.ndarray  #: a schedule's laws, flat (:func:`_schedule_weights`); int64 if none


class LawConstants(NamedTuple):
    """The law's scalars and the arm's constants it reads (``LS``;
    :func:`flexctl.sim.fast.law_arrays`)."""

    noise_interval: float  #: s, the interval the noise rows hold
    quantization: float  #: encoder step in rad (0: none)
    n_quantized: int  #: the first readings quantised
    feedforward: bool  #: the rigid-arm computed torque is added
    feedforward_constants: np.ndarray  #: (4,) :func:`ff_constants`
    gravity: bool  #: the law reads gravity features
    gravity_constants: np.ndarray  #: (6,) :func:`flexctl.sim.linear.gravity_constants`
    sag: bool  #: the feedforward under gravity, at the reference's static deflection
    sag_constants: np.ndarray  #: (46,) :func:`sag_constants`


# Failure codes of the compiled integrator (status < 0).
FAIL_STEP, FAIL_NONFINITE, FAIL_STOPPED, FAIL_BUDGET = -1, -2, -3, -4


def pack_arm(arm: FlexibleArm) -> tuple[np.ndarray, np.ndarray]:
    """Constant arrays of ``arm`` in the flat layout the kernels read.

    Returns
    -------
    P : ndarray, float64
        ``(l1, Gamma, J1, J2, a1, a2, c1, c2, M1, X1, M2, X2, bu, K1.ravel(),
        K2.ravel(), Jh2, Jp, g, f1, f2, v_f, k_s1, k_s2, K_s1, K_s2[, S1, G1n, S2,
        R2])``: ``bu`` is
        the tau2 column on U1 (``K_slope / k_slope`` with link 1's slope
        condensed, else 0); ``K1``, ``K2`` are each link's stiffness on its
        deflections (K'' when the slope is condensed, K' when it is a
        coordinate, coupled to it through ``K_sk`` (n,) or (m,) and ``k_sk``).
        With geometric stiffening ``R1`` (2n, n1), ``R2`` (2m, m1) (the nodal
        deflections and rotations from each link's elastic coordinates,
        :func:`flexctl.model.fem.rotation_recovery`) and each link's element
        geometric matrix (4, 4) follow, raveled.
    dims : ndarray, int64
        ``(kind = 0, n, m, has_s1, has_s2, stiffening)``, then the offset in ``P`` of
        each of :data:`ARM_PARTS` (``dims[O_M1]``, ...; the parts of geometric
        stiffening start at the end of ``P`` without it).
    """
    if arm.M1 is None:
        raise ParameterError("the arrow-structured kernels need lumped masses; an arm with "
                             "mass='consistent' runs on ReducedArm(arm, 'nodes').pack()")
    p = arm.params
    (a1, a2), (c1, c2) = p.structural_damping, p.joint_damping
    n, m = arm.n, arm.m
    head = [arm.l1, arm.Gamma, arm.J1, arm.J2, a1, a2, c1, c2]
    (k1, k2), has1, has2 = arm.link_stiffness, arm.i_s1 is not None, arm.i_s2 is not None
    bu = np.zeros(n) if has1 else arm.K_slope / arm.k_slope
    tail = [arm.Jh2, arm.Jp, arm.g, *arm.friction, arm.friction_velocity,
            k1[n, n] if has1 else 0.0, k2[m, m] if has2 else 0.0]
    parts = [arm.M1, arm.X1, arm.M2, arm.X2, bu, k1[:n, :n], k2[:m, :m], tail,
             k1[:n, n] if has1 else np.zeros(n), k2[:m, m] if has2 else np.zeros(m)]
    stiff = arm.shortening is not None
    if stiff:
        (ei1, ei2), (l1, l2) = p.flexural_rigidity, p.length
        parts += [fem.rotation_recovery(ei1, l1, n, has1), fem.rotation_recovery(ei2, l2, m, has2),
                  fem.element_geometric_matrix(l1 / n), fem.element_geometric_matrix(l2 / m)]
    flat = [np.ravel(np.asarray(a, float)) for a in parts]
    flat += [np.zeros(0)] * (len(ARM_PARTS) - len(flat))  # no stiffening: empty parts
    offsets = _HEADER + np.concatenate(([0], np.cumsum([a.size for a in flat])[:-1]))
    return (np.ascontiguousarray(np.concatenate([np.asarray(head, float), *flat])),
            np.concatenate(([0, n, m, int(has1), int(has2), int(stiff)], offsets)).astype(np.int64))


# ----------------------------------------------------------------- kernels
@njit(cache=True)
def _stiff_offsets(dims):
    """Offsets in P of R1, R2, link 1's and link 2's element geometric matrices."""
    return dims[O_R1], dims[O_R2], dims[O_G1], dims[O_G2]


@njit(cache=True)
def _link_shortening(R, Ge, q, dq, nn, off, extra, rates, d, dd, ge, delta, rate):
    """One link: nodal DOFs ``d = R u`` (and ``dd = R du``), ``ge = G_e d_e`` per element,
    the shortening ``delta`` of each node and (with ``rates``) its rate, as
    FlexibleArm.foreshortening. ``u`` is ``q[off:off + nn]`` (and ``q[extra]``, the
    tip slope, when ``R`` has one more column)."""
    k = R.shape[1]
    for r in range(nn):  # the deflections are coordinates: R's rows for them are the identity
        d[2 * r], dd[2 * r] = q[off + r], dq[off + r]
        a, b = 0.0, 0.0
        for j in range(k):
            i = off + j if j < nn else extra
            a += R[2 * r + 1, j] * q[i]
            if rates:
                b += R[2 * r + 1, j] * dq[i]
        d[2 * r + 1], dd[2 * r + 1] = a, b
    acc, accr = 0.0, 0.0
    de, dde = np.zeros(4), np.zeros(4)
    for e in range(nn):  # element e joins node e (the root for e = 0) and node e + 1
        for i in range(4):
            r = 2 * e - 2 + i
            de[i] = d[r] if r >= 0 else 0.0
            dde[i] = dd[r] if r >= 0 else 0.0
        for i in range(4):
            g = 0.0
            for j in range(4):
                g += Ge[i, j] * de[j]
            ge[4 * e + i] = g
            acc += 0.5 * de[i] * g
            accr += dde[i] * g
        delta[e] = acc
        rate[e] = accr


@njit(cache=True)
def _link_force(R, ge, F, nn, off, extra, h):
    """Adds ``sum_p F_p G_p u`` to ``h`` at the link's coordinates: the element forces
    ``N_e G_e d_e``, ``N_e = sum_{p >= e} F_p``, carried back through ``R^T``."""
    f = np.zeros(2 * nn)
    N = 0.0
    for e in range(nn - 1, -1, -1):
        N += F[e]
        for i in range(4):
            r = 2 * e - 2 + i
            if r >= 0:
                f[r] += N * ge[4 * e + i]
    for j in range(R.shape[1]):
        acc = f[2 * j] if j < nn else 0.0
        for r in range(nn):
            acc += R[2 * r + 1, j] * f[2 * r + 1]
        h[off + j if j < nn else extra] += acc


@njit(cache=True)
def _shortened(P, dims, q, dq, rates):
    """Shortening of both links (:func:`_link_shortening`): (d1, ge1, delta1, rate1,
    d2, ge2, delta2, rate2)."""
    n, m, has1, has2 = dims[1], dims[2], dims[3], dims[4]
    o1, o2, o3, o4 = _stiff_offsets(dims)
    R1 = P[o1:o2].reshape((2 * n, n + has1))
    R2 = P[o2:o3].reshape((2 * m, m + has2))
    G1, G2 = P[o3:o4].reshape((4, 4)), P[o4 : o4 + 16].reshape((4, 4))
    d1, dd1, ge1, de1, r1 = np.empty(2 * n), np.empty(2 * n), np.empty(4 * n), np.empty(n), \
        np.empty(n)
    d2, dd2, ge2, de2, r2 = np.empty(2 * m), np.empty(2 * m), np.empty(4 * m), np.empty(m), \
        np.empty(m)
    _link_shortening(R1, G1, q, dq, n, 0, n + m, rates, d1, dd1, ge1, de1, r1)
    _link_shortening(R2, G2, q, dq, m, n, n + m + has1, rates, d2, dd2, ge2, de2, r2)
    return R1, R2, ge1, de1, r1, ge2, de2, r2


@njit(cache=True)
def _lengths(P, dims, q):
    """Node abscissae of both links and link 1's length, shortened (FlexibleArm._lengths)."""
    _, _, _, de1, _, _, de2, _ = _shortened(P, dims, q, q, False)
    return _abscissae(P, dims, de1, de2)


@njit(cache=True)
def _abscissae(P, dims, de1, de2):
    """``X - delta`` of both links' nodes and link 1's shortened length."""
    n, m = dims[1], dims[2]
    o1, o2 = dims[O_X1], dims[O_X2]
    X1, X2 = np.empty(n), np.empty(m)
    for i in range(n):
        X1[i] = P[o1 + i] - de1[i]
    for j in range(m):
        X2[j] = P[o2 + j] - de2[j]
    return X1, X2, X1[n - 1]


@njit(cache=True)
def _stiffening_terms(P, dims, q, dq, h, X1, X2, l1):
    """Adds FlexibleArm._stiffening_terms to ``h`` (n_q,) at the shortened lengths."""
    R1, R2, ge1, _, r1, ge2, _, r2 = _shortened(P, dims, q, dq, True)
    _stiffening_forces(P, dims, q, dq, h, X1, X2, l1, R1, R2, ge1, r1, ge2, r2)


@njit(cache=True)
def _stiffening_forces(P, dims, q, dq, h, X1, X2, l1, R1, R2, ge1, r1, ge2, r2):
    """:func:`_stiffening_terms` from the shortening already computed (:func:`_shortened`)."""
    n, m, has1, has2 = dims[1], dims[2], dims[3], dims[4]
    ib = n + m + has1 + has2
    ip = ib + 1
    M1, M2, gam = P[dims[O_M1] : dims[O_M1] + n], P[dims[O_M2] : dims[O_M2] + m], P[1]
    d = q[ib] - q[ip]
    c, s = math.cos(d), math.sin(d)
    dphi, dbeta = dq[ip], dq[ib]
    us, dus = q[n - 1], dq[n - 1]
    F1, F2 = np.empty(n), np.empty(m)
    s2v1, s2r2, s2x, s2v2 = 0.0, 0.0, 0.0, 0.0
    hb, hp = 0.0, 0.0
    for j in range(m):
        u2, du2 = q[n + j], dq[n + j]
        v1y = dus + dphi * l1 - s * dbeta * u2 + c * (du2 + dbeta * X2[j])  # in frame 1
        v2y = s * dphi * us + c * (dus + dphi * l1) + du2 + dbeta * X2[j]  # in frame 2
        F2[j] = M2[j] * dbeta * v2y
        s2v1 += M2[j] * (v1y + dphi * l1)
        s2r2 += M2[j] * r2[j]
        s2x += M2[j] * (c * X2[j] - s * u2)
        s2v2 += M2[j] * (v2y + dbeta * X2[j]) * r2[j]
        h[n + j] -= M2[j] * dbeta * r2[j]
    for i in range(n):
        F1[i] = M1[i] * dphi * (dq[i] + dphi * X1[i])
        h[i] -= M1[i] * dphi * r1[i]
        hp -= M1[i] * (dq[i] + 2.0 * dphi * X1[i]) * r1[i]
    f2 = 0.0
    for j in range(m):
        v1y = dus + dphi * l1 - s * dbeta * q[n + j] + c * (dq[n + j] + dbeta * X2[j])
        f2 += M2[j] * v1y
    F1[n - 1] += dphi * f2
    rn = r1[n - 1]
    # link 2's masses through link 1's tip, then through their own abscissae
    hp -= rn * s2v1 + dbeta * (s * us + c * l1) * s2r2
    h[n - 1] -= rn * dphi * gam + dbeta * c * s2r2
    for j in range(m):
        h[n + j] -= rn * dphi * c * M2[j]
    hb -= rn * dphi * s2x + s2v2
    h[ip] += hp
    h[ib] += hb
    _link_force(R1, ge1, F1, n, 0, n + m, h)
    _link_force(R2, ge2, F2, m, n, n + m + has1, h)


@njit(cache=True)
def _h_full(P, dims, q, dq, h):
    """Velocity terms h(q, dq) into ``h`` (n_q,), as FlexibleArm.velocity_terms."""
    if dims[5]:  # geometric stiffening: the shortened lengths, then the shortening's terms
        X1e, X2e, l1e = _lengths(P, dims, q)
        _h_core(P, dims, q, dq, h, l1e, X2e)
        _stiffening_terms(P, dims, q, dq, h, X1e, X2e, l1e)
    else:
        _h_core(P, dims, q, dq, h, P[0], P[dims[O_X2] : dims[O_X2] + dims[2]])


@njit(cache=True)
def _h_core(P, dims, q, dq, h, l1, X2):
    """:func:`_h_full` for link 1's length ``l1`` and link 2's node abscissae ``X2``."""
    n, m = dims[1], dims[2]
    ib = n + m + dims[3] + dims[4]
    ip = ib + 1
    M1, M2 = P[dims[O_M1] : dims[O_M1] + n], P[dims[O_M2] : dims[O_M2] + m]
    d = q[ib] - q[ip]
    c, s = math.cos(d), math.sin(d)
    us = q[n - 1]
    w1, w2 = s * l1 - c * us, c * l1 + s * us
    dphi, dbeta, dus = dq[ip], dq[ib], dq[n - 1]
    acc = 0.0
    for i in range(n):  # link 1 in frame 1: (-2 dphi dU - dphi^2 X, -dphi^2 U)
        h[i] = -M1[i] * dphi**2 * q[i]
        acc += M1[i] * q[i] * dq[i]
    ax = dphi**2 * w2 + 2.0 * c * dphi * dus  # joint-2 acceleration seen in frame 2
    ay = dphi**2 * w1 + 2.0 * s * dphi * dus
    fxs, fys, hb = 0.0, 0.0, 0.0
    for j in range(m):
        fx = M2[j] * (-(dbeta**2) * X2[j] - 2.0 * dbeta * dq[n + j] - ax)
        fy = M2[j] * (-(dbeta**2) * q[n + j] + ay)
        h[n + j] = fy
        hb += fy * X2[j] - fx * q[n + j]
        fxs += fx
        fys += fy
    h[ib] = hb
    h[ip] = 2.0 * dphi * acc + w1 * fxs + w2 * fys
    h[n - 1] += s * fxs + c * fys
    for i in range(n + m, ib):  # tip inertias turn at constant inertia: no velocity terms
        h[i] = 0.0


@njit(cache=True)
def _solve_full(P, dims, q, rhs, out):
    """Solve M(q) out = rhs in O(n + m): Schur complement on (U1_n, beta, phi).

    ``out`` may be ``rhs`` itself. A dynamic tip slope is one more diagonal
    entry (the housing or payload inertia J) coupled by J to phi (s1) or beta
    (s2): it adds J to that corner entry and the Schur complement removes it
    again, so S is unchanged and only the right-hand side and the
    back-substitution see it. With geometric stiffening ``M`` is the same at
    the shortened lengths.
    """
    n, m = dims[1], dims[2]
    if dims[5]:
        X1e, X2e, l1e = _lengths(P, dims, q)
        _solve_core(P, dims, q, rhs, out, l1e, X1e, X2e)
    else:
        _solve_core(P, dims, q, rhs, out, P[0], P[dims[O_X1] : dims[O_X1] + n],
                    P[dims[O_X2] : dims[O_X2] + m])


@njit(cache=True)
def _solve_core(P, dims, q, rhs, out, l1, X1, X2):
    """:func:`_solve_full` for link 1's length ``l1`` and node abscissae ``X1``, ``X2``."""
    n, m, has1, has2 = dims[1], dims[2], dims[3], dims[4]
    ib = n + m + has1 + has2
    ip = ib + 1
    gam, J1, J2 = P[1], P[2], P[3]
    jo = dims[O_TAIL]
    Jh2, Jp = P[jo], P[jo + 1]
    M1, M2 = P[dims[O_M1] : dims[O_M1] + n], P[dims[O_M2] : dims[O_M2] + m]
    d = q[ib] - q[ip]
    c, s = math.cos(d), math.sin(d)
    us = q[n - 1]
    w1, w2 = s * l1 - c * us, c * l1 + s * us
    su2, uu2, uu1 = 0.0, 0.0, 0.0
    for j in range(m):
        su2 += M2[j] * q[n + j]
        uu2 += M2[j] * q[n + j] ** 2
    for i in range(n):
        uu1 += M1[i] * q[i] ** 2
    mn = M1[n - 1]
    # S = A - C2^T D2^-1 C2 - b1 b1^T / d1 (corner), simplified in closed form
    s00 = mn + gam * s * s
    s01 = -s * su2
    s02 = mn * l1 + gam * s * w1
    s11 = uu2 + J2
    s12 = -w1 * su2
    s22 = mn * l1 * l1 + uu1 + gam * w1 * w1 + J1
    # rc = r_corner - C2^T D2^-1 r2 - e_phi b1^T D1^-1 r1
    r0, r1, r2 = rhs[n - 1], rhs[ib], rhs[ip]
    for j in range(m):
        r0 -= c * rhs[n + j]
        r1 -= X2[j] * rhs[n + j]
        r2 -= w2 * rhs[n + j]
    for i in range(n - 1):
        r2 -= X1[i] * rhs[i]
    rs1, rs2 = 0.0, 0.0
    if has1:
        rs1 = rhs[n + m]
        r2 -= rs1
    if has2:
        rs2 = rhs[n + m + has1]
        r1 -= rs2
    # 3x3 symmetric solve by cofactors (S is positive definite)
    c00 = s11 * s22 - s12 * s12
    c01 = s02 * s12 - s01 * s22
    c02 = s01 * s12 - s02 * s11
    c11 = s00 * s22 - s02 * s02
    c12 = s01 * s02 - s00 * s12
    c22 = s00 * s11 - s01 * s01
    det = s00 * c00 + s01 * c01 + s02 * c02
    x0 = (c00 * r0 + c01 * r1 + c02 * r2) / det
    x1 = (c01 * r0 + c11 * r1 + c12 * r2) / det
    x2 = (c02 * r0 + c12 * r1 + c22 * r2) / det
    for i in range(n - 1):
        out[i] = rhs[i] / M1[i] - X1[i] * x2
    for j in range(m):
        out[n + j] = rhs[n + j] / M2[j] - (c * x0 + X2[j] * x1 + w2 * x2)
    out[n - 1], out[ib], out[ip] = x0, x1, x2
    if has1:
        out[n + m] = rs1 / Jh2 - x2
    if has2:
        out[n + m + has1] = rs2 / Jp - x1


@njit(cache=True)
def accel_full(P, dims, q, dq, tau, W, out):
    """ddq from M ddq = B tau - K q - D dq - h - G - F_c into ``out``; ``W`` scratch (>= n_q)."""
    rhs = W[: dims[1] + dims[2] + dims[3] + dims[4] + 2]
    if dims[5]:  # geometric stiffening: the shortening once, for h and for M
        R1, R2, ge1, de1, r1, ge2, de2, r2 = _shortened(P, dims, q, dq, True)
        X1e, X2e, l1e = _abscissae(P, dims, de1, de2)
        _h_core(P, dims, q, dq, rhs, l1e, X2e)
        _stiffening_forces(P, dims, q, dq, rhs, X1e, X2e, l1e, R1, R2, ge1, r1, ge2, r2)
        _forces(P, dims, q, dq, tau, rhs)
        _solve_core(P, dims, q, rhs, out, l1e, X1e, X2e)
    else:
        _h_full(P, dims, q, dq, rhs)
        _forces(P, dims, q, dq, tau, rhs)
        _solve_full(P, dims, q, rhs, out)


@njit(cache=True)
def _forces(P, dims, q, dq, tau, rhs):
    """``rhs`` holding h becomes B tau - K q - D dq - h - G - F_c (n_q,)."""
    n, m, has1, has2 = dims[1], dims[2], dims[3], dims[4]
    ib = n + m + has1 + has2
    ip = ib + 1
    is1, is2 = n + m, n + m + has1
    a1, a2, c1, c2 = P[4], P[5], P[6], P[7]
    bu = P[dims[O_BU] : dims[O_BU] + n]
    K1 = P[dims[O_K1] : dims[O_K1] + n * n].reshape((n, n))
    K2 = P[dims[O_K2] : dims[O_K2] + m * m].reshape((m, m))
    o = dims[O_TAIL]  # Jh2, Jp, g, f1, f2, v_f, k_s1, k_s2
    grav, f1, f2, vf, ks1, ks2 = P[o + 2], P[o + 3], P[o + 4], P[o + 5], P[o + 6], P[o + 7]
    kv1, kv2 = P[dims[O_KS1] : dims[O_KS1] + n], P[dims[O_KS2] : dims[O_KS2] + m]
    t1, t2 = tau[0], tau[1]
    # slopes with stiffness and structural damping: e = s + a ds
    e1 = q[is1] + a1 * dq[is1] if has1 else 0.0
    e2 = q[is2] + a2 * dq[is2] if has2 else 0.0
    acc1, acc2 = 0.0, 0.0
    for i in range(n):  # K1 (U1 + a1 dU1): stiffness and structural damping together
        acc = kv1[i] * e1
        for k in range(n):
            acc += K1[i, k] * (q[k] + a1 * dq[k])
        acc1 += kv1[i] * (q[i] + a1 * dq[i])
        rhs[i] = bu[i] * t2 - acc - rhs[i]
    for j in range(m):
        acc = kv2[j] * e2
        for k in range(m):
            acc += K2[j, k] * (q[n + k] + a2 * dq[n + k])
        acc2 += kv2[j] * (q[n + j] + a2 * dq[n + j])
        rhs[n + j] = -acc - rhs[n + j]
    if has1:  # Q_s1 = -tau2; h on a slope is zero unless the links stiffen
        rhs[is1] = -t2 - acc1 - ks1 * e1 - rhs[is1]
    if has2:
        rhs[is2] = -acc2 - ks2 * e2 - rhs[is2]
    rhs[ib] = t2 - rhs[ib]
    rhs[ip] = t1 - t2 - c1 * dq[ip] - rhs[ip]
    if f1 != 0.0:  # smoothed Coulomb friction on dphi/dt
        rhs[ip] -= f1 * math.tanh(dq[ip] / vf)
    if c2 != 0.0 or f2 != 0.0:  # joint-2 damping and friction act on dgamma/dt = B[:, 1] . dq
        g = dq[ib] - dq[ip]
        for i in range(n):
            g += bu[i] * dq[i]
        if has1:
            g -= dq[is1]
        tq = c2 * g + f2 * math.tanh(g / vf)
        for i in range(n):
            rhs[i] -= tq * bu[i]
        if has1:
            rhs[is1] += tq
        rhs[ib] -= tq
        rhs[ip] += tq
    if grav != 0.0:  # G(q) = dV_g/dq, V_g = g sum M_k y_k
        M1, X1 = P[dims[O_M1] : dims[O_M1] + n], P[dims[O_X1] : dims[O_X1] + n]
        M2, X2 = P[dims[O_M2] : dims[O_M2] + m], P[dims[O_X2] : dims[O_X2] + m]
        gam = P[1]
        cp, sp = math.cos(q[ip]), math.sin(q[ip])
        cb, sb = math.cos(q[ib]), math.sin(q[ib])
        sx1, su1, sx2, su2 = gam * X1[n - 1], gam * q[n - 1], 0.0, 0.0
        for i in range(n):
            mt = M1[i] + (gam if i == n - 1 else 0.0)
            rhs[i] -= grav * cp * mt
            sx1 += M1[i] * X1[i]
            su1 += M1[i] * q[i]
        for j in range(m):
            rhs[n + j] -= grav * cb * M2[j]
            sx2 += M2[j] * X2[j]
            su2 += M2[j] * q[n + j]
        rhs[ib] -= grav * (cb * sx2 - sb * su2)
        rhs[ip] -= grav * (cp * sx1 - sp * su1)


@njit(cache=True)
def _mass_drift_full(P, dims, q, q_old, Jt):
    """The acceleration rows ``Jt`` (n_q, 2 n_q) of the held plant's Jacobian at positions
    ``q_old`` moved to ``q`` in what the mass matrix makes of the elastic forces: in the
    column of elastic coordinate j, ``+ (M(q_old)^-1 - M(q)^-1) k_j`` (``k_j`` column j of
    the stiffness, :func:`_forces`), and ``a`` (the link's structural damping, s) times that
    in the column of its rate. The velocity terms', gravity's and friction's parts stay
    those of ``q_old``. Two O(n_q) mass solves a column (:func:`_solve_full`), against a
    right-hand side of O(n_q**2) a column for a forward difference."""
    n, m, has1, has2 = dims[1], dims[2], dims[3], dims[4]
    is1, is2 = n + m, n + m + has1
    nq = n + m + has1 + has2 + 2
    a1, a2 = P[4], P[5]
    K1 = P[dims[O_K1] : dims[O_K1] + n * n].reshape((n, n))
    K2 = P[dims[O_K2] : dims[O_K2] + m * m].reshape((m, m))
    o = dims[O_TAIL]
    ks1, ks2 = P[o + 6], P[o + 7]
    kv1, kv2 = P[dims[O_KS1] : dims[O_KS1] + n], P[dims[O_KS2] : dims[O_KS2] + m]
    col, new, old = np.zeros(nq), np.empty(nq), np.empty(nq)
    for j in range(n + m + has1 + has2):
        col[:] = 0.0
        if j < n:
            col[:n] = K1[:, j]
            if has1:
                col[is1] = kv1[j]
            a = a1
        elif j < n + m:
            col[n : n + m] = K2[:, j - n]
            if has2:
                col[is2] = kv2[j - n]
            a = a2
        elif has1 and j == is1:
            col[:n] = kv1
            col[is1] = ks1
            a = a1
        else:
            col[n : n + m] = kv2
            col[is2] = ks2
            a = a2
        _solve_full(P, dims, q, col, new)
        _solve_full(P, dims, q_old, col, old)
        for i in range(nq):
            d = old[i] - new[i]
            Jt[i, j] += d
            Jt[i, nq + j] += a * d
    return True


def mass_drift(P, dims, q, q_old, Jt):
    """:func:`_mass_drift_full` for the full model; the modal one (``dims`` int32) has no such
    update, and leaves ``Jt`` as it is (False)."""


@overload(mass_drift)
def mass_drift_by_type(P, dims, q, q_old, Jt):
    if dims.dtype == types.int32:
        return lambda P, dims, q, q_old, Jt: False
    return lambda P, dims, q, q_old, Jt: _mass_drift_full(P, dims, q, q_old, Jt)


def has_mass_drift(dims):
    """Whether the model of ``dims`` has :func:`mass_drift` (the full one)."""


@overload(has_mass_drift)
def has_mass_drift_by_type(dims):
    if dims.dtype == types.int32:
        return lambda dims: False
    return lambda dims: True


#: the compiled mass solve ``(P, dims, q, rhs, out)`` for callers that keep ``pack_arm``'s arrays
solve_full_kernel = _solve_full


# --------------------------------------------------- Python-facing wrappers
def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def velocity_terms(arm: FlexibleArm, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Compiled :meth:`FlexibleArm.velocity_terms`; q, dq shape (n_q,), returns (n_q,)."""
    P, dims = pack_arm(arm)
    h = np.empty(arm.n_q)
    _h_full(P, dims, _f64(q), _f64(dq), h)
    return h


def solve_mass(arm: FlexibleArm, q: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Compiled :meth:`FlexibleArm.solve_mass` for one right-hand side of shape (n_q,)."""
    P, dims = pack_arm(arm)
    out = np.empty(arm.n_q)
    _solve_full(P, dims, _f64(q), _f64(rhs), out)
    return out


def accelerations(arm: FlexibleArm, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Compiled :meth:`FlexibleArm.accelerations`: ddq in SI units, shape (n_q,)."""
    P, dims = pack_arm(arm)
    out = np.empty(arm.n_q)
    accel_full(P, dims, _f64(q), _f64(dq), _f64(tau), np.empty(arm.n_q), out)
    return out





@njit(cache=True)
def _reference(man, t, r4):
    """(phi, beta, dphi, dbeta, ddphi, ddbeta)_ref at t into r4 (6,), as Maneuver.__call__.

    ``man = (profile code, t_start, duration, phi0, beta0, phi1, beta1, n,
    t_1..t_n, A_1..A_n)``: the base profile convolved with n impulses (an input
    shaper; n = 1, t_1 = 0, A_1 = 1 for a plain maneuver).
    """
    code, ts, dur = man[0], man[1], man[2]
    n = int(man[7])
    sig, dsig, ddsig, T = 0.0, 0.0, 0.0, 1.0
    for k in range(n):
        tk, ak = t - man[8 + k], man[8 + n + k]
        if code == 0.0:
            sig += ak * (1.0 if tk >= ts else 0.0)
        else:
            T = dur
            s = min(max((tk - ts) / T, 0.0), 1.0)
            if code == 1.0:
                sk, dk, ddk = 3 * s**2 - 2 * s**3, 6 * s - 6 * s**2, 6 - 12 * s
            else:
                sk, dk = 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4
                ddk = 60 * s - 180 * s**2 + 120 * s**3
            if not (tk > ts and tk < ts + dur):
                dk = ddk = 0.0
            sig += ak * sk
            dsig += ak * dk
            ddsig += ak * ddk
    for j in range(2):
        dj = man[5 + j] - man[3 + j]
        r4[j] = man[3 + j] + sig * dj
        r4[2 + j] = dsig / T * dj
        r4[4 + j] = ddsig / T**2 * dj


@njit(cache=True)
def _rigid_ff(FF, r, out):
    """Computed torque of the rigid arm along r (6,), as flexctl.design.lqr.rigid_feedforward.

    ``FF = (l1, sx2, sxx2 + J2, sxx1 + Gamma l1^2 + J1)`` (the links' first and second
    moments, :class:`flexctl.model.fem.LinkMass`; ``sum M2 X2`` ... when lumped): the
    (beta, phi) rows of ``M(q) ddq + h(q, dq)`` at zero deflection, then the input map.
    """
    l1, sx2, a11, a22 = FF[0], FF[1], FF[2], FF[3]
    d = r[1] - r[0]
    c, s = math.cos(d), math.sin(d)
    a12 = c * l1 * sx2
    q_beta = a11 * r[5] + a12 * r[4] + r[2] ** 2 * s * l1 * sx2
    q_phi = a12 * r[5] + a22 * r[4] - r[3] ** 2 * s * l1 * sx2
    out[1] = q_beta  # beta row: tau2
    out[0] = q_phi + q_beta  # phi row: tau1 - tau2


@njit(cache=True)
def _rigid_ff_sag(C, r, g, out):
    """Computed torque along r (6,) at the reference's static deflection ``X_g g(r)``
    (under gravity), as flexctl.design.lqr.rigid_feedforward at the sagging reference.

    ``C = (l1, Gamma, I1, I2, sx2, m2, a_us (4), a_su (4), Q1 (16), Q2 (16))``
    (:func:`sag_constants`; ``sx2``, ``m2`` link 2's first moment and mass): U1_n = a_us . g
    and ``integral rho2 w2`` = a_su . g are linear in the gravity features,
    ``integral rho1 w1^2`` and ``integral rho2 w2^2`` quadratic (Q1, Q2), and with the
    deflection rates zero these are all the (beta, phi) rows of M ddq + h need.
    """
    l1, gam, i1, i2, sx2, m2 = C[0], C[1], C[2], C[3], C[4], C[5]
    us, su2, q1, q2 = 0.0, 0.0, 0.0, 0.0
    for a in range(4):
        us += C[6 + a] * g[a]
        su2 += C[10 + a] * g[a]
        for b in range(4):
            q1 += C[14 + 4 * a + b] * g[a] * g[b]
            q2 += C[30 + 4 * a + b] * g[a] * g[b]
    d = r[1] - r[0]
    c, s = math.cos(d), math.sin(d)
    w1, w2 = s * l1 - c * us, c * l1 + s * us
    a11 = i2 + q2
    a12 = w2 * sx2 - w1 * su2
    a22 = i1 + q1 + gam * us * us
    ax, ay = r[2] ** 2 * w2, r[2] ** 2 * w1  # joint-2 acceleration in link 2's frame
    h_beta = ay * sx2 + ax * su2
    h_phi = w1 * (-(r[3] ** 2) * sx2 - ax * m2) + w2 * (-(r[3] ** 2) * su2 + ay * m2)
    q_beta = a11 * r[5] + a12 * r[4] + h_beta
    q_phi = a12 * r[5] + a22 * r[4] + h_phi
    out[1] = q_beta  # beta row: tau2
    out[0] = q_phi + q_beta  # phi row: tau1 - tau2


@njit(cache=True)
def measure(t, x, xc, tau, LW, LS, y):
    """y = quantise(Cy x + Dyc xc + Dyt tau + noise(t)) (see flexctl.sim.linear)."""
    Cm, NT = LW.Cm, LW.noise
    nx, nc = x.size, xc.size
    interval, quant, nquant = LS.noise_interval, LS.quantization, LS.n_quantized
    k = 0
    if NT.shape[0] > 1:
        k = min(max(int(math.floor(t / interval + 1e-6)), 0), NT.shape[0] - 1)
    for i in range(y.size):
        acc = 0.0
        for j in range(nx):
            acc += Cm[i, j] * x[j]
        for j in range(nc):
            acc += Cm[i, nx + j] * xc[j]
        acc += Cm[i, nx + nc] * tau[0] + Cm[i, nx + nc + 1] * tau[1]
        y[i] = acc + NT[k, i]
        if i < nquant and quant > 0.0:
            y[i] = quant * np.rint(y[i] / quant)


@njit(cache=True)
def _gravity_features(GC, r, out):
    """g(r) (4,) into ``out``, as flexctl.sim.linear.gravity_features (GC its constants)."""
    g, sx1, a1, b1, sx2, a2 = GC[0], GC[1], GC[2], GC[3], GC[4], GC[5]
    cp, sp, cb, sb = math.cos(r[0]), math.sin(r[0]), math.cos(r[1]), math.sin(r[1])
    tau2 = g * cb * (sx2 + g * sb * a2)
    out[0] = tau2 + g * (cp * sx1 - sp * (-g * cp * a1 + tau2 * b1))
    out[1] = tau2
    out[2] = g * cp
    out[3] = g * cb


# A schedule (the laws of a gain schedule at its points) is one flat array, ``LW.schedule``
# (none: an empty integer placeholder, see _scheduled_torque), so that the law's tuple stays
# short (it is passed along every right-hand-side call):
# (G, n_c, n_w, n_s, points (G), selector (n_s + n_c), then per point Cc (2 n_c),
#  Dw (2 n_w), d0 (2), Ac (n_c n_c), Bw (n_c n_w), Bu (n_c 2), Bv (n_c 2), b0 (n_c)),
# with n_s = n_x + n_y + 6: sigma = selector . (x, y, r, x_c), the first n_s entries of w
# and x_c.
_SCHEDULE_HEADER = 4


@njit(cache=True)
def _schedule_weights(sc, w, xc):
    """(j0, j1, s, offset of point j0's block, of j1's, n_c, n_w) at sigma."""
    G, nc, nw, nxy = int(sc[0]), int(sc[1]), int(sc[2]), int(sc[3])
    o_pts = _SCHEDULE_HEADER
    o_sel = o_pts + G
    sigma = 0.0
    for i in range(nxy):
        sigma += sc[o_sel + i] * w[i]
    for i in range(nc):
        sigma += sc[o_sel + nxy + i] * xc[i]
    j0, j1, s = 0, 0, 0.0
    if sigma >= sc[o_pts + G - 1]:
        j0 = j1 = G - 1
    elif sigma > sc[o_pts]:
        while sc[o_pts + j0 + 1] <= sigma:
            j0 += 1
        j1 = j0 + 1
        s = (sigma - sc[o_pts + j0]) / (sc[o_pts + j1] - sc[o_pts + j0])
    block = 2 * nc + 2 * nw + 2 + nc * nc + nc * nw + 5 * nc
    base = o_sel + nxy + nc
    return j0, j1, s, base + j0 * block, base + j1 * block, nc, nw


@njit(cache=True)
def _sched_torque(sc, xc, w, v):
    """Adds (1 - s) v_j0 + s v_j1 of the bracketing laws (Cc x_c + Dw w + d0) to v."""
    _, _, s, o0, o1, nc, nw = _schedule_weights(sc, w, xc)
    for o, wt in ((o0, 1.0 - s), (o1, s)):
        if wt == 0.0:
            continue
        for j in range(2):
            acc = sc[o + 2 * nc + 2 * nw + j]
            for i in range(nc):
                acc += sc[o + j * nc + i] * xc[i]
            for i in range(nw):
                acc += sc[o + 2 * nc + j * nw + i] * w[i]
            v[j] += wt * acc


@njit(cache=True)
def _sched_state(sc, xc, w, tau, v, out):
    """Adds the bracketing laws' state maps (Ac x_c + Bw w + Bu tau + Bv v + b0) to out."""
    _, _, s, o0, o1, nc, nw = _schedule_weights(sc, w, xc)
    for o, wt in ((o0, 1.0 - s), (o1, s)):
        if wt == 0.0:
            continue
        oa = o + 2 * nc + 2 * nw + 2
        ob = oa + nc * nc
        ou = ob + nc * nw
        ov = ou + 2 * nc
        o_b0 = ov + 2 * nc
        for i in range(nc):
            acc = (sc[o_b0 + i] + sc[ou + 2 * i] * tau[0] + sc[ou + 2 * i + 1] * tau[1]
                   + sc[ov + 2 * i] * v[0] + sc[ov + 2 * i + 1] * v[1])
            for j in range(nc):
                acc += sc[oa + i * nc + j] * xc[j]
            for j in range(nw):
                acc += sc[ob + i * nw + j] * w[j]
            out[i] += wt * acc


def _scheduled_torque(sc, xc, w, v):
    """Adds a schedule's torque to v (:func:`_sched_torque`); nothing for a law without
    one. Typed by its overload: a law without a schedule carries an integer placeholder in
    its place, so its kernels hold no schedule code at all (the branch alone slowed every
    other law by some 15 %)."""
    raise NotImplementedError("compiled code only")


@overload(_scheduled_torque, inline="always")  # a call alone costs reference counts
def _scheduled_torque_by_type(sc, xc, w, v):
    if isinstance(sc, types.Array) and sc.dtype == types.float64:
        return lambda sc, xc, w, v: _sched_torque(sc, xc, w, v)

    def none(sc, xc, w, v):
        pass
    return none


def _scheduled_state(sc, xc, w, tau, v, out):
    """Adds a schedule's state map to out (:func:`_sched_state`); see above."""
    raise NotImplementedError("compiled code only")


@overload(_scheduled_state, inline="always")
def _scheduled_state_by_type(sc, xc, w, tau, v, out):
    if isinstance(sc, types.Array) and sc.dtype == types.float64:
        return lambda sc, xc, w, tau, v, out: _sched_state(sc, xc, w, tau, v, out)

    def none(sc, xc, w, tau, v, out):
        pass
    return none


@njit(cache=True)
def law_torque(t, x, xc, man, LW, LS, w, v, u):
    """w = (x, y, r(t), tau_ff, g(r)); v = Cc xc + Dw w + d0 (+ a schedule's); u limited.

    The y part of w is already set.
    """
    Cc, Dw, d0, lim_c = LW.Cc, LW.Dw, LW.d0, LW.limit
    nx, nw = x.size, w.size
    for i in range(nx):
        w[i] = x[i]
    ir = nw - 12  # r at w[ir : ir + 6], tau_ff at w[ir + 6 : ir + 8], g(r) at w[ir + 8 :]
    _reference(man, t, w[ir : ir + 6])
    if LS.gravity or LS.sag:
        _gravity_features(LS.gravity_constants, w[ir : ir + 6], w[ir + 8 :])
    else:
        for i in range(4):
            w[ir + 8 + i] = 0.0
    if LS.sag:  # under gravity: at the reference's static deflection
        _rigid_ff_sag(LS.sag_constants, w[ir : ir + 6], w[ir + 8 :], w[ir + 6 : ir + 8])
    elif LS.feedforward:
        _rigid_ff(LS.feedforward_constants, w[ir : ir + 6], w[ir + 6 : ir + 8])
    else:
        w[ir + 6], w[ir + 7] = 0.0, 0.0
    for j in range(2):
        acc = d0[j]
        for i in range(xc.size):
            acc += Cc[j, i] * xc[i]
        for i in range(nw):
            acc += Dw[j, i] * w[i]
        v[j] = acc
    _scheduled_torque(LW.schedule, xc, w, v)  # a gain schedule (no code for other laws)
    for j in range(2):
        u[j] = min(max(v[j], -lim_c[j]), lim_c[j])


@njit(cache=True)
def law_state(xc, w, tau, v, LW, out):
    """x_c' (or x_c at the next sample) = Ac xc + Bw w + Bu tau + Bv v + b0 into ``out``."""
    Ac, Bw, Bu, Bv, b0 = LW.Ac, LW.Bw, LW.Bu, LW.Bv, LW.b0
    for i in range(xc.size):
        acc = b0[i] + Bu[i, 0] * tau[0] + Bu[i, 1] * tau[1] + Bv[i, 0] * v[0] + Bv[i, 1] * v[1]
        for j in range(xc.size):
            acc += Ac[i, j] * xc[j]
        for j in range(w.size):
            acc += Bw[i, j] * w[j]
        out[i] = acc
    _scheduled_state(LW.schedule, xc, w, tau, v, out)


@njit(cache=True)
def continuous_law(t, x, xc, man, LW, LS, lim, w, v, tau, dxc):
    """Torque of a continuous law into ``tau`` (actuator-limited) and, if dxc.size, dxc/dt."""
    nx, ny = x.size, LW.Cm.shape[0]
    law_torque(t, x, xc, man, LW, LS, w, v, tau)
    for j in range(2):
        tau[j] = min(max(tau[j], -lim[j]), lim[j])
    if dxc.size:
        measure(t, x, xc, tau, LW, LS, w[nx : nx + ny])
        law_state(xc, w, tau, v, LW, dxc)


@njit(cache=True)
def rhs(P, dims, t, z, nx, LW, LS, man, lim, hold, tau, S, W, dz):
    """dz/dt of z = (x, x_c); with ``hold`` the torque ``tau`` is held (sampled law)."""
    nq = nx // 2
    if not hold:
        nw = nx + LW.Cm.shape[0] + 12
        continuous_law(t, z[:nx], z[nx:], man, LW, LS, lim, S[:nw], S[nw : nw + 2], tau,
                        dz[nx:])
    for i in range(nq):
        dz[i] = z[nq + i]
    model_accel(P, dims, z[:nq], z[nq:nx], tau, W, dz[nq:nx])


def model_accel(P, dims, q, dq, tau, W, out):
    """ddq of the full model (``dims`` int64, :func:`pack_arm`) or the modal one (int32).

    The kernel is chosen by the type of ``dims`` when the caller is compiled, so a
    run compiles only the model it integrates (``kind``, its run-time twin, stays in
    the signatures for the callers' bookkeeping).
    """


@overload(model_accel)
def model_accel_by_type(P, dims, q, dq, tau, W, out):
    if dims.dtype == types.int32:
        return lambda P, dims, q, dq, tau, W, out: accel_reduced(P, dims, q, dq, tau, W, out)
    return lambda P, dims, q, dq, tau, W, out: accel_full(P, dims, q, dq, tau, W, out)


@njit(cache=True)
def rms(v, scale):
    acc = 0.0
    for i in range(v.size):
        acc += (v[i] / scale[i]) ** 2
    return math.sqrt(acc / v.size)


@njit(cache=True)
def rhs_scratch(nx, ny, LW):
    """The scratch arrays ``(S, W)`` that :func:`rhs` needs, for every integrator.

    ``S`` holds the law's work vector, reference and torques; ``W`` the model's
    mass-solve workspace. One definition, so no integrator can allocate less.
    Zeroed, not empty: a continuous law forms its torque before it measures (its
    readings' columns of ``Dw`` are zero), and 0 times a NaN left in fresh memory
    would poison the torque.
    """
    return np.zeros(nx + LW.Cm.shape[0] + 14), np.zeros(ny + ny * ny // 4 + 16)


# ------------------------------------------------------- the rigid feedforward
def ff_constants(arm: FlexibleArm) -> np.ndarray:
    """The rigid-arm constants :func:`_rigid_ff` reads (:func:`rigid_arm_constants`)."""
    k = rigid_arm_constants(arm)
    return np.array([arm.l1, arm.link_mass[1].first, k["I2"], k["I1"]])


def sag_constants(arm: FlexibleArm) -> np.ndarray:
    """The constants :func:`_rigid_ff_sag` reads (46,): the rigid arm's and the static
    deflection's ``X_g`` (:func:`flexctl.sim.linear.gravity_state`) reduced to what the
    (beta, phi) rows of the mass matrix and velocity terms read of it."""
    k = rigid_arm_constants(arm)
    (c1, c2), (L1, L2) = arm.link_coordinates, arm.link_mass
    Xg = gravity_state(arm)
    X1, X2 = Xg[c1], Xg[c2]  # each link's coordinates (U1_n at n - 1) per gravity feature
    Q1, Q2 = X1.T @ L1.quadratic @ X1, X2.T @ L2.quadratic @ X2
    return np.concatenate(([arm.l1, arm.Gamma, k["I1"], k["I2"], L2.first, L2.total],
                           X1[arm.n - 1], L2.load @ X2, Q1.ravel(), Q2.ravel()))


def rigid_feedforward(arm: FlexibleArm, r: np.ndarray) -> np.ndarray:
    """Compiled rigid-arm computed torque along a reference ``r`` (6,), in N m, shape (2,).

    Under gravity at the reference's static deflection, as the laws read it.
    """
    out, r = np.empty(2), _f64(r)
    if arm.g != 0.0:
        g = np.empty(4)
        _gravity_features(_f64(gravity_constants(arm)), r, g)
        _rigid_ff_sag(sag_constants(arm), r, g, out)
    else:
        _rigid_ff(ff_constants(arm), r, out)
    return out


_kernels.install(globals())  # the kernels compiled at install are read after numba's cache
