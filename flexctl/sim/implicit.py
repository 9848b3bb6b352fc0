r"""Compiled implicit integrator for the closed loop: Radau IIA of order 5.

The full lumped-FEM model is stiff: its highest frequency grows with the square
of the element count (2e3 rad/s at 4 elements per link, 1.5e5 rad/s at 32), and
an explicit method such as RK45 must take steps shorter than its inverse however
smooth the motion. The three-stage Radau IIA collocation method is L-stable, so
its step is set by the accuracy of the motion alone. The kernels here follow
:class:`scipy.integrate.Radau` (Hairer and Wanner's RADAU5) step for step: the
same simplified Newton iteration on the transformed stage equations, the same
error estimate, step-size control, Jacobian and factorisation reuse, and cubic
dense output onto the output grid.

A sampled law (torque held between samples, ``hold``) departs from that in two ways.
The first is the state it integrates: each torque step sets the elastic modes ringing
(or, damped, creeping towards their new deflection in about the damping constant), and
an error control that follows those transients takes tens of steps a sample on a fine
mesh. Their linear part is therefore split off in closed form, from an eigen-
decomposition of the held-torque plant's Jacobian (of its position block alone where the
velocity block is nearly diagonal on its modes, :func:`_second_order_modes`), and the
integrator carries only what is left (:func:`radau_interval`); the decomposition is
rebuilt as the arm moves away from it, by correcting the last one's modes to the new
Jacobian where it is close (:func:`_corrected_modes`: matrix products, not an
eigendecomposition). The split is exact whatever the model (the
model decides only how smooth the rest is), so the solution is the same to the
tolerance. Under the split a first Newton iterate is also accepted when the last step's
contraction factor says it has converged, as in Hairer and Wanner's RADAU5 (scipy always
iterates twice), Newton stops at :data:`SPLIT_NEWTON_TOL` times scipy's tolerance, and
an interval's first step starts it from the tangent ``y_s + c h y_s'`` rather than from
``y_s`` (the jump is in ``delta``, and the rate at the start is known).
The second is the step sizes: they are taken from the ladder ``span / m`` of the sample
interval (m = 1, 2, 3, 4, 6, 8, 12, ...: powers of two and three times them),
each step aligned to a multiple of its own size, and up to
:data:`LU_SLOTS` pairs of factorisations are kept, one per size, for as long as
the Jacobian is; the same few sizes recur in every sample, so a run factorises
a few times per Jacobian instead of several times per sample. The first step
of a sample starts at the size the last sample's first step proposed (the
torque jump excites a transient that the smooth end of the last sample does not
show). The error control and its tolerance are scipy's.

Under a continuous law, a step of the reference or a start off the equilibrium sets
the modes of undamped links ringing for good. There too what rings is split off, from
the closed loop's Jacobian, with the run taken in short intervals at whose starts the
split is updated; the steps then differ from scipy's as well. A smooth run, or a damped
one, is integrated as scipy's Radau does.

What this module adds for the arm is the linear algebra. The state is
:math:`z = (q, \dot q, x_c)` and the first block of the dynamics is exactly
:math:`\dot q = v`, so each of the two Newton matrices
:math:`\mu I - J` (:math:`\mu` real or complex) reduces, by eliminating the
velocity correction :math:`\delta v = \mu\,\delta q - r_q`, to a matrix of the
size of :math:`(q, x_c)`,

.. math:: G(\mu) = \begin{pmatrix} \mu^2 I - A_q - \mu A_v & -A_c \\
          -C_q - \mu C_v & \mu I - C_c \end{pmatrix},

with :math:`(A_q, A_v, A_c)` the Jacobian of the accelerations and
:math:`(C_q, C_v, C_c)` that of the controller states. That halves the order
of the factorisations (one eighth of their cost). The Jacobian is taken by
forward differences of the compiled closed-loop right-hand side, so it holds
the stiffness and damping :math:`M^{-1} K`, :math:`M^{-1} D` with the
arrow-structured mass solve of :mod:`flexctl.sim.fast`, the control law, the
joint friction and the velocity terms alike; it is only evaluated again when
Newton converges slowly. The condensed link stiffness is dense, so the reduced
matrices are dense and factorised by LU with partial pivoting.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import kernels as _kernels
from . import loop

__all__ = ["RADAU_C", "RADAU_E", "RADAU_T", "RADAU_TI", "RADAU_P", "MU_REAL", "MU_COMPLEX",
           "LU_SLOTS", "SPLIT_SAMPLED", "SPLIT_KINK", "SPLIT_REBUILD_EVERY", "SPLIT_REBUILD_COST",
           "SPLIT_RECAPTURE", "SPLIT_SLOWEST", "SPLIT_CONDITION", "SPLIT_CONTINUOUS",
           "SPLIT_SPAN", "SPLIT_RTOL", "SPLIT_SECOND_ORDER", "SPLIT_SECOND_ORDER_RESIDUAL",
           "SPLIT_REBUILD_COST_FULL", "SPLIT_UPDATE_LIMIT", "SPLIT_UPDATE_COST",
           "SPLIT_UPDATE_SWEEPS", "SPLIT_UPDATE_CLOSE", "SPLIT_NEWTON_TOL", "counters",
           "split_span"]

# Radau IIA (order 5) constants, as in scipy.integrate._ivp.radau
_S6 = 6.0**0.5
RADAU_C = np.array([(4.0 - _S6) / 10.0, (4.0 + _S6) / 10.0, 1.0])
RADAU_E = np.array([-13.0 - 7.0 * _S6, -13.0 + 7.0 * _S6, -1.0]) / 3.0
MU_REAL = 3.0 + 3.0 ** (2.0 / 3.0) - 3.0 ** (1.0 / 3.0)
MU_COMPLEX = (3.0 + 0.5 * (3.0 ** (1.0 / 3.0) - 3.0 ** (2.0 / 3.0))
              - 0.5j * (3.0 ** (5.0 / 6.0) + 3.0 ** (7.0 / 6.0)))
RADAU_T = np.array([
    [0.09443876248897524, -0.14125529502095421, 0.03002919410514742],
    [0.25021312296533332, 0.20412935229379994, -0.38294211275726192],
    [1.0, 1.0, 0.0]])
RADAU_TI = np.array([
    [4.17871859155190428, 0.32768282076106237, 0.52337644549944951],
    [-4.17871859155190428, -0.32768282076106237, 0.47662355450055044],
    [0.50287263494578682, -2.57192694985560522, 0.59603920482822492]])
RADAU_P = np.array([
    [13.0 / 3.0 + 7.0 * _S6 / 3.0, -23.0 / 3.0 - 22.0 * _S6 / 3.0, 10.0 / 3.0 + 5.0 * _S6],
    [13.0 / 3.0 - 7.0 * _S6 / 3.0, -23.0 / 3.0 + 22.0 * _S6 / 3.0, 10.0 / 3.0 - 5.0 * _S6],
    [1.0 / 3.0, -8.0 / 3.0, 10.0 / 3.0]])
_NEWTON_MAXITER = 6
_MIN_FACTOR, _MAX_FACTOR = 0.2, 10.0
_EPS = np.finfo(float).eps

# slots of the persistent scalar state st (kept across the intervals of a sampled run)
# (counters: Newton failures, factorisations, Jacobians, accepted and rejected steps;
# _H_FIRST: the size the first accepted step of the last sampled interval proposed)
(_H, _H_OLD, _ERR_OLD, _CURRENT_JAC, _HAVE_J, _NFAIL, _NLU, _NJEV, _NSTEP, _NREJ,
 _H_FIRST) = range(11)
# the transient split of a sampled law (:func:`_transient_model`): off (0), rebuilt when
# due (-1) or every N samples (N), the number of modes kept (-1: none built yet), builds so
# far, the steps per sample just after the last build, the excess steps since
(_SPLIT, _NMODE, _NMODEL, _SBASE, _SEXCESS) = range(11, 16)
#: factor pairs kept per Jacobian (a sampled law's steps take a few sizes of a ladder)
LU_SLOTS = 16
_KEYS = 16  # st[_KEYS + s]: the step size slot s was factorised at (-1: empty)
_USED = _KEYS + LU_SLOTS  # st[_USED + s]: when slot s was last used (in factorisations)
_SINCE = _USED + LU_SLOTS  # samples since the last build of the transient model
_SWANT = _SINCE + 1  # 1: the transient model is to be rebuilt at the next sample
_PXOK = _SWANT + 1  # 1: the fast modes' coordinates of the last sample start are at hand
_RECAP = _PXOK + 1  # |lam| T above which what rings in y_s is moved into the split
_VSPAN = _RECAP + 1  # a continuous law's split interval (s; 0: a sampled law's samples)
_LAST = _VSPAN + 1  # the length of the last interval (s; 0: none yet)
_SO = _LAST + 1  # the modal model's form (see _transient_model; 2: summed as in _delta)
_XNEXT = _SO + 1  # the slot of the modes' step exponentials to be filled next
_FACCON = _XNEXT + 1  # Newton's last contraction factor theta / (1 - theta) (RADAU5's FACCON)
_SAVG = _FACCON + 1  # the steps per sample of the last samples (a moving average)
_PQOK = _SAVG + 1  # 1: the workspace holds the last model's real position modes
_NUPD = _PQOK + 1  # builds of the transient model whose position modes were corrected
_NDRIFT = _NUPD + 1  # builds since the last one on a forward-difference Jacobian
_NMASS = _NDRIFT + 1  # builds on the last Jacobian moved by the mass matrix (loop.mass_drift)
_MAXDRIFT = _NMASS + 1  # SPLIT_MASS_UPDATES of the run (a test may change it)
_DRIFTOK = _MAXDRIFT + 1  # 1: the model has loop.mass_drift (the full one, a sampled law)
_KINK = _DRIFTOK + 1  # 1: the ramp's change of slope is moved into the split (SPLIT_KINK)
_CLIP = _KINK + 1  # 0: the model is real second-order and none of its rates was clipped
_NIT1 = _CLIP + 1  # Newton iterations of the accepted first steps of intervals
_NIT = _NIT1 + 1  # Newton iterations of the other accepted steps
_NREJ1 = _NIT + 1  # rejected attempts at an interval's first step
# samples after a build that set the base of its steps per sample (few: a build on the mass
# drift costs some 9 steps at 32 + 32, and the undamped 1 ms PD there took 18.1 k steps with
# 3, 22.6 k with 10, the base's length capping the builds at one in 11 samples)
_BASE_SAMPLES = 3
#: what a build of the split's modal model is taken to cost, in steps per state (an
#: eigendecomposition of the position block of the plant's Jacobian, of order nq, against a
#: step's solves and stages, of order nq**2)
SPLIT_REBUILD_COST = 0.25
#: whether a sampled law's Radau run splits off the torque steps' transients (see
#: :func:`radau_interval`); ``False`` integrates them with the rest
SPLIT_SAMPLED = True
#: whether, under a sampled law on links that all have structural damping, the free response
#: that the change of the held torque's ramp sets off at a sample instant is moved into the
#: split there (see :func:`radau_interval`; 20 to 27 % fewer right-hand sides at 32 + 32
#: elements). Undamped it is not: there the longer steps it allows took the tip error of
#: the 1 ms PD on 16 + 16 elements from 1.1e-6 to 2.4e-6 of the peak deflection
SPLIT_KINK = True
#: rebuild the split's modal model every this many samples (0: when due)
SPLIT_REBUILD_EVERY = 0
#: whether a continuous law's Radau run splits off what rings along the fast modes (see
#: :func:`radau_interval`), in intervals of :data:`SPLIT_SPAN`
SPLIT_CONTINUOUS = True
#: a continuous law's run is integrated in intervals of about this length (s) when split
SPLIT_SPAN = 2e-3
#: fast modes (|lam| T above this) have what rings of them in the integrated part moved into
#: the split at each sample (``math.inf``: never)
SPLIT_RECAPTURE = 2.0
#: modes slower than this many per sample interval stay in the integrated part (0.1: a
#: 1 ms PD on 4 + 4 elements took 1.1 steps a sample, against 2.0 at 0.2; 0.05 and 0.02
#: kept no more modes there)
SPLIT_SLOWEST = 0.1
#: a mode is left out of the split when its share of the torque's input vector exceeds
#: this many times the vector itself (an ill-conditioned, nearly defective pair)
SPLIT_CONDITION = 1e6
#: a mode whose real part is positive but below this many times its modulus is taken as
#: undamped (the forward-difference Jacobian leaves an undamped mode a real part of either
#: sign: up to 7e-4 of its modulus under the paper's PD at 4 to 16 elements); one above is
#: unstable, and left out
SPLIT_UNDAMPED = 1e-2
#: whether the split's modal model of a sampled law's held-torque plant is built from the
#: position block of its Jacobian alone (see :func:`_second_order_modes`: an
#: eigendecomposition of half the order); ``False``, and always under a continuous law
#: (whose joint damping, the law's, is far from diagonal on the modes, so that the model
#: left more of the paper's step's ringing to the integrated part), from the whole Jacobian
SPLIT_SECOND_ORDER = True
#: the second-order model is used only if its modes faster than the split's slowest solve
#: the whole Jacobian's eigenproblem to this residual over a sample interval T:
#: ``T |L v - lam v| / |v_q|`` = ``T |A_v phi - c phi| / |phi|`` (the part of the velocity
#: block the model leaves out, acting over one sample): equal damping on both links, or
#: none, stays far below it; links damped 1e-4 and 1e-5 s exceed it, and there the model
#: left the split no better than none (``test_the_split_holds_with_links_damped_unlike``)
SPLIT_SECOND_ORDER_RESIDUAL = 0.05
#: :data:`SPLIT_REBUILD_COST` for a model of the whole Jacobian (an eigendecomposition of
#: twice the order, about eight times the position block's)
SPLIT_REBUILD_COST_FULL = 1.0
#: the second-order model's position modes are the last ones corrected to first order
#: (:func:`_corrected_modes`) while no correction exceeds this share of a mode (beyond it,
#: an eigendecomposition)
SPLIT_UPDATE_LIMIT = 0.5
#: corrected again, up to this many sweeps in all, until no correction exceeds
#: :data:`SPLIT_UPDATE_CLOSE`
SPLIT_UPDATE_SWEEPS = 3
#: see :data:`SPLIT_UPDATE_SWEEPS`
SPLIT_UPDATE_CLOSE = 0.02
#: :data:`SPLIT_REBUILD_COST` for a build that corrects the last model's modes (the
#: Jacobian's right-hand-side calls and three matrix products, no eigendecomposition)
SPLIT_UPDATE_COST = 0.08
#: under the split Newton stops at this many times scipy's tolerance: its error estimate
#: below 1 % of the error tolerance at rtol 1e-6, where scipy's is 0.1 %; Hairer and
#: Wanner's RADAU5 stops at some 3 % in scipy's scale (its own working tolerance is
#: ``0.1 rtol**(2/3)``), which took the demo's H-infinity law on fine meshes past 1e-6 of
#: the peak tip deflection from the converged run
SPLIT_NEWTON_TOL = 10.0
#: under the split a sampled law's steps are taken at this share of ``rtol``: with the
#: transients split off their sizes are the tolerance's alone (one to three a sample),
#: and at ``rtol`` itself the tip of the demo's H-infinity law on 8 + 8 elements ended
#: 1.1e-6 of the peak deflection from the converged run (5.5e-7 at half, for 9 % more
#: right-hand sides), the undamped 1 ms PD on 16 + 16 1.1e-6
SPLIT_RTOL = 0.5
#: builds of a sampled law's modal model on the last one's Jacobian moved to the new pose by
#: the mass matrix (:func:`flexctl.sim.loop.mass_drift`) between two on forward differences
#: (the drift of the fast modes as the arm moves is the mass matrix's: at 32 + 32 elements
#: such builds took the same steps as forward differences, 3955 against 3963 rebuilt every
#: 4 samples of the 1 ms PD, with 2n right-hand sides fewer each)
SPLIT_MASS_UPDATES = 8
#: :data:`SPLIT_UPDATE_COST` for a build on such a Jacobian (about 0.4 ms at 32 + 32; of
#: 0.01 to 0.08, the 1 ms PD's steps and builds there cost least from 0.02 down)
SPLIT_DRIFT_COST = 0.02
#: a sampled law's step sizes span / m, m = 1, 2, 3, 4, 6, ..., 2**_LEVELS (rungs j <= 2 _LEVELS)
_LEVELS = 48
_ONE = 3 * 2**_LEVELS  # the span in units of its finest rung span / (3 2**_LEVELS)


def tableau() -> dict[str, np.ndarray | complex]:
    """The method's constants (collocation nodes, transformation, error and dense-output maps)."""
    return {"C": RADAU_C, "E": RADAU_E, "T": RADAU_T, "TI": RADAU_TI, "P": RADAU_P,
            "MU_REAL": MU_REAL, "MU_COMPLEX": MU_COMPLEX}


# ------------------------------------------------------------ linear algebra
@njit(cache=True)
def _lu_factor(A, piv):
    """LU with partial pivoting of square ``A`` in place (float or complex); False if singular."""
    n = A.shape[0]
    for k in range(n):
        p, big = k, abs(A[k, k])
        for i in range(k + 1, n):
            a = abs(A[i, k])
            if a > big:
                p, big = i, a
        piv[k] = p
        if big == 0.0 or not math.isfinite(big):
            return False
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            A[i, k] *= inv
            lik = A[i, k]
            if lik != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= lik * A[k, j]
    return True


#: the solves' inner products may be summed in any order (vectorised: they are half of a
#: sampled run's step at 32 + 32 elements; their round-off is the factors' in any order)
_REASSOC = {"reassoc", "contract"}


@njit(cache=True, fastmath=_REASSOC)
def _lu_solve(LU, piv, b):
    """Solve with the factors of :func:`_lu_factor`; ``b`` is overwritten by the solution."""
    n = LU.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        acc = b[i]
        for j in range(i):
            acc -= LU[i, j] * b[j]
        b[i] = acc
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= LU[i, j] * b[j]
        b[i] = acc / LU[i, i]


@njit(cache=True)
def _inverse(A):
    """(ok, the inverse of square ``A`` in C order); not ok (and ``A`` returned in its
    place) if LAPACK's LU meets a zero pivot or the inverse is not finite: a singular
    matrix of modes."""
    try:
        Ai = np.ascontiguousarray(np.linalg.inv(A))
    except Exception:  # numba's inv raises on a zero pivot
        return False, A.copy()
    for v in Ai.ravel():
        if not (math.isfinite(v.real) and math.isfinite(v.imag)):
            return False, A.copy()
    return True, Ai


@njit(cache=True)
def _form(Jb, mu, nq, G):
    """G(mu) of the module docstring from the rows ``Jb`` of the Jacobian below dq/dt = v.

    ``Jb`` (n_r, n_z) holds d(ddq, dx_c)/dz; unknown j of the reduced system is
    state j (a deflection or angle, j < nq) or state nq + j (a controller state).
    """
    nr = Jb.shape[0]
    for k in range(nr):
        for j in range(nr):
            cj = j if j < nq else nq + j
            g = -Jb[k, cj]
            if j < nq:
                g -= mu * Jb[k, nq + j]
            G[k, j] = g
        G[k, k] += mu * mu if k < nq else mu


@njit(cache=True, fastmath=_REASSOC)
def _solve(Jb, LU, piv, mu, nq, r, out, u):
    """Solve (mu I - J) out = r (n_z,) with the factors ``LU`` of G(mu); ``u`` scratch (n_r,)."""
    nr = Jb.shape[0]
    for k in range(nr):
        s = nq + k
        acc = r[s]
        if k < nq:
            acc += mu * r[k]
        for j in range(nq):
            acc -= Jb[k, nq + j] * r[j]
        u[k] = acc
    _lu_solve(LU, piv, u)
    for j in range(nq):
        out[j] = u[j]
        out[nq + j] = mu * u[j] - r[j]
    for k in range(nq, nr):
        out[nq + k] = u[k]


@njit(cache=True, fastmath=_REASSOC)
def _solve_split(Jb, LR, LI, piv, mu, nq, rr, ri, outr, outi, ur, ui):
    """:func:`_solve` for the complex shift ``mu``, in real arithmetic: ``LR``, ``LI`` are
    the real and imaginary parts of the factors of G(mu) (:func:`_lu_factor`), ``rr``,
    ``ri`` those of the right-hand side, ``outr``, ``outi`` of the solution; ``ur``,
    ``ui`` scratch (n_r,). (numba's complex products do not vectorise: 7.8 against 5.7
    us at 32 + 32 elements.)"""
    nr = Jb.shape[0]
    mr, mi = mu.real, mu.imag
    for k in range(nr):
        s = nq + k
        ar, ai = rr[s], ri[s]
        if k < nq:
            ar += mr * rr[k] - mi * ri[k]
            ai += mr * ri[k] + mi * rr[k]
        jb = Jb[k]
        for j in range(nq):
            ar -= jb[nq + j] * rr[j]
            ai -= jb[nq + j] * ri[j]
        ur[k], ui[k] = ar, ai
    for k in range(nr):
        p = piv[k]
        if p != k:
            ur[k], ur[p] = ur[p], ur[k]
            ui[k], ui[p] = ui[p], ui[k]
    for i in range(nr):
        ar, ai = ur[i], ui[i]
        lr, li = LR[i], LI[i]
        for j in range(i):
            ar -= lr[j] * ur[j] - li[j] * ui[j]
            ai -= lr[j] * ui[j] + li[j] * ur[j]
        ur[i], ui[i] = ar, ai
    for i in range(nr - 1, -1, -1):
        ar, ai = ur[i], ui[i]
        lr, li = LR[i], LI[i]
        for j in range(i + 1, nr):
            ar -= lr[j] * ur[j] - li[j] * ui[j]
            ai -= lr[j] * ui[j] + li[j] * ur[j]
        dr, di = lr[i], li[i]
        den = dr * dr + di * di
        ur[i], ui[i] = (ar * dr + ai * di) / den, (ai * dr - ar * di) / den
    for j in range(nq):
        outr[j], outi[j] = ur[j], ui[j]
        outr[nq + j] = mr * ur[j] - mi * ui[j] - rr[j]
        outi[nq + j] = mr * ui[j] + mi * ur[j] - ri[j]
    for k in range(nq, nr):
        outr[nq + k], outi[nq + k] = ur[k], ui[k]


# ------------------------------------------------------------------ kernels
@njit(cache=True)
def _jacobian(P, dims, t, y, f, nx, LW, LS, man, lim, hold, tau, S, W, Jb, ytmp, ftmp):
    """Forward-difference rows below dq/dt = v of the Jacobian at (t, y) into ``Jb``."""
    ny, nq = y.size, nx // 2
    for j in range(ny):
        ytmp[j] = y[j]
    for j in range(ny):
        d = math.sqrt(_EPS) * max(abs(y[j]), 1.0)
        ytmp[j] = y[j] + d
        d = ytmp[j] - y[j]  # the step actually taken
        loop.rhs(P, dims, t, ytmp, nx, LW, LS, man, lim, hold, tau, S, W, ftmp)
        for k in range(ny - nq):
            Jb[k, j] = (ftmp[nq + k] - f[nq + k]) / d
        ytmp[j] = y[j]
    return ny


@njit(cache=True)
def _predict_factor(h_abs, h_abs_old, err, err_old):
    """Gustafsson's predictive step-size factor (scipy's predict_factor)."""
    if err_old < 0.0 or h_abs_old < 0.0 or err == 0.0:
        multiplier = 1.0
    else:
        multiplier = h_abs / h_abs_old * (err_old / err) ** 0.25
    if err == 0.0:
        return np.inf
    return min(1.0, multiplier) * err**-0.25


@njit(cache=True)
def workspace(ny, nq, split, rebuild_every, recapture, span, kink):
    """Persistent arrays of :func:`radau_interval` for ``ny`` states, ``nq`` coordinates.

    ``split`` turns on the transient split (see :func:`radau_interval`): of a sampled law
    (``span`` 0), or of a continuous one, whose run is then integrated in intervals of
    about ``span`` (s, :func:`split_span`),
    its modal model rebuilt every ``rebuild_every`` samples (0: when due, see
    :func:`_rebuild_when_due`), what rings along its modes faster than ``recapture``
    (|lam| T) moved into it at each sample (``np.inf``: never), with the free response of
    a change of the held torque's ramp too if ``kink`` (:data:`SPLIT_KINK`). The arrays
    after the six of the integrator hold that model (:func:`_transient_model`): the kept modes'
    weighted eigenvectors (real and imaginary parts, one row each), their eigenvalues,
    their shares of the two torques' input vectors, their amplitudes at the current
    sample, the torques of the last two samples,
    the model's Jacobian rows, the modes' left eigenvectors and their coordinates at the
    last sample's start, y_s there (to resolve it on the modes of a new model), and the
    modes' exponentials ``exp(lam_k C_s h)`` over the stages of the ladder's step sizes
    ``h`` (and of one step off it, the last slot) with those sizes (-1: empty), the last
    model's real position modes, their inverse and eigenvalues (:func:`_corrected_modes`),
    the positions its Jacobian was taken or moved at (:func:`flexctl.sim.loop.mass_drift`),
    for a model with real position shapes each kept mode's position mode and the
    coefficients of its left eigenvector (:func:`_real_second_order_model`), and the real
    and imaginary parts of the complex factors, apart (:func:`_solve_split`).
    """
    nr = ny - nq
    st = np.zeros(_NREJ1 + 1)
    st[_MAXDRIFT] = SPLIT_MASS_UPDATES
    st[_FACCON] = 1.0
    st[_RECAP] = recapture
    st[_KINK] = 1.0 if kink else 0.0
    st[_VSPAN] = span if split else 0.0
    st[_H] = -1.0
    st[_KEYS:_USED] = -1.0
    st[_SPLIT] = (float(rebuild_every) if rebuild_every > 0 else -1.0) if split else 0.0
    st[_NMODE] = -1.0
    nm = ny if split else 0
    nqm = nq if split else 0
    return (np.zeros((nr, ny)), np.zeros((LU_SLOTS, nr, nr)),
            np.zeros((LU_SLOTS, nr, nr), np.complex128),
            np.zeros((LU_SLOTS, nr), np.int64), np.zeros((LU_SLOTS, nr), np.int64), st,
            np.zeros((nm, ny)), np.zeros((nm, ny)), np.zeros(nm, np.complex128),
            np.zeros((nm, 2), np.complex128), np.zeros(nm, np.complex128), np.zeros(4),
            np.zeros((nr if split else 0, ny)), np.zeros((nm, ny), np.complex128),
            np.zeros(nm, np.complex128), np.zeros(nm),
            np.zeros((LU_SLOTS + 1, 3, nm), np.complex128), np.full(LU_SLOTS, -1.0),
            np.zeros((nqm, nqm)), np.zeros((nqm, nqm)), np.zeros(nqm), np.zeros(nqm),
            np.zeros(nm, np.int64), np.zeros((nm, 2), np.complex128),
            np.zeros((LU_SLOTS, nr, nr)), np.zeros((LU_SLOTS, nr, nr)))


@njit(cache=True)
def split_span(ws):
    """The interval (s) a continuous law's split run is integrated in (0: not split)."""
    return ws[5][_VSPAN]


def counters(ws) -> dict[str, int]:
    """What a Radau run did, from its workspace: steps, rejections, Newton's Jacobians,
    factorisations, Newton failures, builds of the split's modal model (and of those, the
    ones that corrected the last model's modes, :func:`_corrected_modes`), the modes the
    last one kept (-1: the split off, or not built), and the Newton iterations of the
    accepted steps, of intervals' first steps (a sampled law's: the step after each torque
    jump) and of the others apart, with the rejections of first steps (by the error
    estimate, or for a non-finite error; Newton's failures are counted apart)."""
    st = ws[5]
    return {"steps": int(st[_NSTEP]), "rejected": int(st[_NREJ]), "jacobians": int(st[_NJEV]),
            "factorisations": int(st[_NLU]), "newton_failures": int(st[_NFAIL]),
            "transient_models": int(st[_NMODEL]), "corrected_models": int(st[_NUPD]),
            "mass_drift_models": int(st[_NMASS]),
            "modes": int(st[_NMODE]), "first_step_iterations": int(st[_NIT1]),
            "other_step_iterations": int(st[_NIT]), "first_steps_rejected": int(st[_NREJ1])}


@njit(cache=True)
def _transient_model(P, dims, t, y, f, nx, LW, LS, man, lim, hold, tau, S, W, Jb, Mr, Mi,
                     lam_k, Bt, eta, D, ftmp, span, Wl, Pq, Ps, mq, Kp, Cw, st):
    """The modal model of the fast transients at (t, y); (modes, nfev, its form).

    The Jacobian ``L`` (its acceleration and controller rows from ``Jb``) of the
    held-torque plant (``hold``: ``f`` its rate) or of the closed loop under a continuous
    law is diagonalised, ``L V = V diag(lam)``, and the torques' input vectors
    ``b_j = d f / d tau_j`` (forward differences of the plant with the torque ``tau``
    held) are resolved on its eigenvectors, ``V^-1 b_j``. Kept are the modes faster than
    ``lam_min`` = :data:`SPLIT_SLOWEST` / ``span`` (1/s; ``span`` the interval), stable,
    with a bounded share of the input (see
    :data:`SPLIT_CONDITION`); of a complex pair one, with weight 2 (their sum is twice
    the real part of either). Row k of ``Mr``, ``Mi`` holds the weighted real and
    imaginary parts of kept mode k's eigenvector, row k of ``Wl`` its left eigenvector (the
    row of ``V^-1``), ``eta[k]`` its amplitude in the transient ``D`` (ny,) that the last
    model split off, resolved on the new eigenvectors. For a held-torque plant without
    controller states the decomposition is :func:`_second_order_modes`'s
    (:data:`SPLIT_SECOND_ORDER`) if it solves the whole Jacobian's eigenproblem closely
    enough (:data:`SPLIT_SECOND_ORDER_RESIDUAL`). The form returned is 0.0 for the whole
    Jacobian's model, 1.0 for a second-order one, 2.0 for one whose position shapes are
    also real (:func:`_real_second_order_model`: then only the position part of ``Mr``'s
    rows is written, and ``Kp``, ``Cw`` take the place of ``Wl``).
    """
    ny, nq = y.size, nx // 2
    lam_min = SPLIT_SLOWEST / span
    Bm = np.zeros((ny, 3), np.complex128)  # the two input vectors and the last transient
    bmax, nf = 0.0, 2
    fh = f
    if not hold:  # the law's torque at (t, y) into tau, and the plant's rate under it
        fh = np.empty(ny)
        loop.rhs(P, dims, t, y, nx, LW, LS, man, lim, False, tau, S, W, fh)
        nf += 1
    for j in range(2):
        tj = tau[j]
        tau[j] = tj + math.sqrt(_EPS) * max(abs(tj), 1.0)
        d = tau[j] - tj
        loop.rhs(P, dims, t, y, nx, LW, LS, man, lim, True, tau, S, W, ftmp)
        tau[j] = tj
        for i in range(nx):  # the controller's rows (a continuous law's) take no torque
            Bm[i, j] = (ftmp[i] - fh[i]) / d
            bmax = max(bmax, abs(Bm[i, j]))
    for k in range(ny - nq):
        for j in range(ny):
            if not math.isfinite(Jb[k, j]):
                return 0, nf, 0.0
    if bmax == 0.0:
        return 0, nf, 0.0
    realpos, second = False, False
    if SPLIT_SECOND_ORDER and hold and ny == nx:
        lam, Phi, Psi, realpos, resid, updated = _second_order_modes(
            Jb, nq, lam_min, Pq, Ps, mq, st[_PQOK] != 0.0)
        second = resid * span <= SPLIT_SECOND_ORDER_RESIDUAL
        realpos = realpos and second
        # the position modes kept for the next build to correct (real ones only)
        st[_PQOK] = 1.0 if realpos else 0.0
        st[_NUPD] += 1.0 if updated else 0.0
        if realpos:  # real shapes: the model in real products of order nq alone
            for i in range(ny):
                Bm[i, 2] = D[i]
            nk = _real_second_order_model(lam, Pq, Ps, Bm, nq, lam_min, bmax, lam_k, Bt, eta,
                                          Mr, Kp, Cw)
            st[_CLIP] = 0.0
            for k in range(nk):
                if lam_k[k].real == 0.0:  # (clipped, or undamped exactly: either way)
                    st[_CLIP] = 1.0
            return nk, nf, 2.0
        if second:
            if lam.size == 0:
                return 0, nf, 0.0
            V, Vinv = _second_order_vectors(lam, Phi, Psi)
    st[_CLIP] = 1.0
    if not second:
        L = np.zeros((ny, ny), np.complex128)
        for i in range(nq):
            L[i, nq + i] = 1.0
        for k in range(ny - nq):
            for j in range(ny):
                L[nq + k, j] = Jb[k, j]
        lam, V = np.linalg.eig(L)
        ok, Vinv = _inverse(V)
        if not ok:  # a singular V: no model (the split is off)
            return 0, nf, 0.0
    if lam.size == 0:
        return 0, nf, 0.0
    for i in range(ny):
        Bm[i, 2] = D[i]
    X = np.dot(np.ascontiguousarray(Vinv), Bm)  # the input vectors and D on the modes
    nk = 0
    for i in range(ny):
        li = lam[i]
        wgt = _kept_weight(li, lam_min)
        if wgt == 0.0:
            continue
        vmax = 0.0
        for k in range(ny):
            vmax = max(vmax, abs(V[k, i]))
        share = vmax * max(abs(X[i, 0]), abs(X[i, 1]))
        if not share <= SPLIT_CONDITION * bmax:
            continue
        lam_k[nk] = _clipped(li)
        for k in range(ny):
            Wl[nk, k] = Vinv[i, k]
        Bt[nk, 0], Bt[nk, 1], eta[nk] = X[i, 0], X[i, 1], X[i, 2]
        for k in range(ny):
            Mr[nk, k] = wgt * V[k, i].real
            Mi[nk, k] = wgt * V[k, i].imag
        nk += 1
    return nk, nf, (2.0 if realpos else 1.0) if second else 0.0


@njit(cache=True)
def _kept_weight(li, lam_min):
    """The weight of eigenvalue ``li`` in the split (0: not kept): faster than ``lam_min``,
    stable (:data:`SPLIT_UNDAMPED`) and finite; of a complex pair the one of positive
    imaginary part, with weight 2 (their sum is twice the real part of either)."""
    a = abs(li)
    if not (a > lam_min and li.real <= SPLIT_UNDAMPED * a and math.isfinite(a)):
        return 0.0
    if li.imag < -1e-9 * a:  # the conjugate of a kept mode
        return 0.0
    return 2.0 if li.imag > 1e-9 * a else 1.0


@njit(cache=True)
def _clipped(li):
    """A kept eigenvalue as the split carries it: an undamped mode's real part is round-off
    of either sign, and a positive one is taken as zero, so that what the split carries of
    it does not grow over a run."""
    return complex(min(li.real, 0.0), li.imag)


@njit(cache=True)
def _real_second_order_model(lam, Pq, Ps, Bm, nq, lam_min, bmax, lam_k, Bt, eta, Mr, Kp, Cw):
    """The kept modes of :func:`_transient_model` for a second-order model with real
    position modes ``Pq`` (columns; ``Ps`` their inverse): the number kept.

    The same modes as from the eigenvectors of :func:`_second_order_vectors`, without
    forming them (two matrices of order 2 nq, complex): the inputs ``Bm`` (ny, 3; real
    values) are resolved on the modes by ``Ps`` alone (:func:`_second_order_left`), row k
    of ``Mr`` gets the weighted real shape in its first nq entries (the velocity part is
    ``lam_k`` times it, see :func:`_delta`), ``Kp[k]`` its position mode and ``Cw[k]``
    the coefficients of its left eigenvector (:func:`_on_modes`)."""
    Bq, Bv = np.empty((nq, 3)), np.empty((nq, 3))
    for i in range(nq):
        for j in range(3):
            Bq[i, j] = Bm[i, j].real
            Bv[i, j] = Bm[nq + i, j].real
    U, Uv = np.dot(Ps, Bq), np.dot(Ps, Bv)
    pmax = np.zeros(nq)
    for i in range(nq):
        for p in range(nq):
            pmax[p] = max(pmax[p], abs(Pq[i, p]))
    nk = 0
    for i in range(2 * nq):
        li = lam[i]
        a = abs(li)
        wgt = _kept_weight(li, lam_min)
        if wgt == 0.0:
            continue
        p, cq, cv = _second_order_left(lam, nq, i)
        x0 = cq * U[p, 0] + cv * Uv[p, 0]
        x1 = cq * U[p, 1] + cv * Uv[p, 1]
        share = pmax[p] * max(1.0, a) * max(abs(x0), abs(x1))
        if not share <= SPLIT_CONDITION * bmax:
            continue
        lam_k[nk] = _clipped(li)
        Bt[nk, 0], Bt[nk, 1], eta[nk] = x0, x1, cq * U[p, 2] + cv * Uv[p, 2]
        for k in range(nq):
            Mr[nk, k] = wgt * Pq[k, p]
        Kp[nk], Cw[nk, 0], Cw[nk, 1] = p, cq, cv
        nk += 1
    return nk


@njit(cache=True)
def _on_modes(nk, nq, Ps, Kp, Cw, X, out):
    """The coordinates ``out`` (m, nk) of the columns of ``X`` (ny, m) on the kept modes of
    a model of :func:`_real_second_order_model` (``w_k x`` with ``w_k`` the left
    eigenvector), by two real products with ``Ps`` rather than nk products of length ny
    in complex arithmetic."""
    U, Uv = np.dot(Ps, X[:nq]), np.dot(Ps, X[nq:])
    for k in range(nk):
        p, cq, cv = Kp[k], Cw[k, 0], Cw[k, 1]
        for j in range(X.shape[1]):
            out[j, k] = cq * U[p, j] + cv * Uv[p, j]


@njit(cache=True)
def _position_modes(Aq, nq, lam_min, Pq, Ps, mq, update):
    """Eigenvalues ``mu``, eigenvectors ``Phi`` and the inverse ``Psi`` of ``Phi`` of the
    position block ``Aq`` (nq, nq), whether they are real and whether they are the last
    ones corrected; ``Pq``, ``Ps``, ``mq`` hold the last real ones (``update``: valid), and
    get these if real, which are then not returned (``Phi`` and ``Psi`` empty, (0, 0): a
    complex copy of each cost as much as the rest of the update).

    With ``update`` they are the last ones corrected to first order (:func:`_corrected_modes`)
    where that is close enough; otherwise, and when the eigenvalues are not real, LAPACK's.
    ``mu`` is empty when the modes are singular.
    """
    none = np.zeros((0, 0), np.complex128)
    if update:
        ok, mu, Phi, Psi = _corrected_modes(Aq, nq, lam_min, Pq, Ps, mq)
        if ok:
            Pq[:, :], Ps[:, :], mq[:] = Phi, Psi, mu
            return mu.astype(np.complex128), none, none, True, True
    try:  # real LAPACK when the eigenvalues are real (the usual case; cheaper)
        mr, Pr = np.linalg.eig(Aq)
    except Exception:  # complex eigenvalues: numba's real eig does not change domain
        mu, Phi = np.linalg.eig(Aq.astype(np.complex128))
        ok, Psi = _inverse(Phi)
        if not ok:
            return np.zeros(0, np.complex128), none, none, False, False
        return mu, Phi, Psi, False, False
    ok, Pi = _inverse(Pr)
    if not ok:
        return np.zeros(0, np.complex128), none, none, False, False
    Pq[:, :], Ps[:, :], mq[:] = Pr, Pi, mr
    return mr.astype(np.complex128), none, none, True, False


@njit(cache=True)
def _corrected_modes(Aq, nq, lam_min, Pq, Ps, mq):
    r"""The real modes ``Pq`` (columns; ``Ps`` their inverse, ``mq`` their eigenvalues) of
    an earlier position block, corrected to first order to those of ``Aq``: (ok, mu, Phi,
    Psi).

    In the old modes the new block is ``C = Psi A_q Phi``, diagonal up to the drift; mode
    k becomes :math:`\phi_k + \sum_{j \ne k} \phi_j C_{jk} / (C_{kk} - C_{jj})` and its
    eigenvalue :math:`C_{kk} + \sum_{j \ne k} C_{kj} C_{jk} / (C_{kk} - C_{jj})` (Rayleigh-
    Schroedinger perturbation theory; three products of order nq and an inverse against an
    eigendecomposition). The corrected modes are corrected again, up to
    :data:`SPLIT_UPDATE_SWEEPS` times in all, until no correction exceeds
    :data:`SPLIT_UPDATE_CLOSE` (each sweep squares the error, as a Jacobi sweep does: the
    first mode of a link, whose shape and frequency change most with the pose, can take a
    large share of a faster one over a fast maneuver;
    ``test_corrected_modes_are_second_order_accurate`` shows the order). Not ok when
    a correction exceeds :data:`SPLIT_UPDATE_LIMIT` (a pair of modes that came close, or a
    drift too large). Pairs of modes
    both slower than ``lam_min`` (``sqrt|mu|``; the rigid modes of the held-torque plant are
    degenerate) are not mixed: those modes are left out of the split, and any basis of
    their span serves.
    """
    Phi, Psi = Pq, Ps
    mu = np.empty(nq)
    slow = np.empty(nq, np.bool_)
    for _ in range(SPLIT_UPDATE_SWEEPS):
        C = np.dot(Psi, np.dot(Aq, Phi))
        E = np.zeros((nq, nq))
        for k in range(nq):
            slow[k] = math.sqrt(abs(C[k, k])) <= lam_min
        big = 0.0
        for k in range(nq):
            ck = C[k, k]
            m = ck
            for j in range(nq):
                if j == k or (slow[j] and slow[k]):
                    continue
                gap = ck - C[j, j]
                if gap == 0.0:
                    return False, mq, Pq, Ps
                e = C[j, k] / gap
                E[j, k] = e
                big = max(big, abs(e))
                m += C[k, j] * e
            mu[k] = m
            E[k, k] = 1.0
        if not big <= SPLIT_UPDATE_LIMIT:
            return False, mq, Pq, Ps
        Phi = np.dot(Phi, E)
        ok, Psi = _inverse(Phi)
        if not ok:
            return False, mq, Pq, Ps
        if big <= SPLIT_UPDATE_CLOSE:
            break
    return True, mu, Phi, Psi


@njit(cache=True)
def _second_order_modes(Jb, nq, lam_min, Pq, Ps, mq, update):
    r"""Eigenvalues of ``L = [[0, I], [A_q, A_v]]`` (``Jb`` = ``[A_q, A_v]``, nq x 2 nq)
    with ``A_v`` taken diagonal on the modes of ``A_q``, those modes ``Phi`` (columns) and
    the inverse ``Psi`` of their matrix, whether they are real, the residual below and
    whether they are the last ones corrected (see :func:`_position_modes`; ``Pq``, ``Ps``,
    ``mq``, ``update`` are its; real modes are in ``Pq``, ``Ps`` alone, and ``Phi``, ``Psi``
    are then empty). :func:`_second_order_vectors` makes ``L``'s eigenvectors of them.

    With ``A_q phi_k = mu_k phi_k`` and ``c_k = psi_k A_v phi_k`` (``psi_k`` row k of
    ``Psi``), each mode of ``A_q`` gives the two roots of
    :math:`\lambda^2 - c_k \lambda - \mu_k = 0`, ``lam[k]`` and ``lam[nq + k]``; the
    fifth value returned is the largest residual ``|L v - lam v| / |v_q| = |A_v phi_k -
    c_k phi_k| / |phi_k|`` (1/s) of a mode faster than ``lam_min``. That is exact when
    ``A_v`` is a polynomial in ``A_q`` (structural damping proportional to stiffness, on
    both links the same); the arm's velocity terms and a link damped unlike the other
    leave ``A_v`` off-diagonal parts, which :data:`SPLIT_SECOND_ORDER_RESIDUAL` bounds. The
    split is exact whatever the model, which decides only how many steps are taken. An
    eigendecomposition of order nq costs about an eighth of one of order 2 nq. A singular
    ``phi`` gives no modes (``lam`` empty).
    """
    Aq = np.empty((nq, nq))
    Av = np.empty((nq, nq))
    for i in range(nq):
        for j in range(nq):
            Aq[i, j] = Jb[i, j]
            Av[i, j] = Jb[i, nq + j]
    mu, Phi, Psi, realpos, updated = _position_modes(Aq, nq, lam_min, Pq, Ps, mq, update)
    if mu.size == 0:  # singular modes
        return (np.zeros(0, np.complex128), Phi, Psi, False, math.inf, False)
    lam = np.empty(2 * nq, np.complex128)
    resid = 0.0
    if realpos:  # A_v on the modes in real arithmetic (BLAS), and the rest of it too
        AvP = np.dot(Av, Pq)
        for k in range(nq):
            c = 0.0
            for i in range(nq):
                c += Ps[k, i] * AvP[i, k]
            disc = np.sqrt(complex(c * c + 4.0 * mu[k].real, 0.0))
            l1, l2 = 0.5 * (c + disc), 0.5 * (c - disc)
            lam[k], lam[nq + k] = l1, l2
            if abs(l1) > lam_min or abs(l2) > lam_min:
                rn, pn = 0.0, 0.0
                for i in range(nq):
                    rn += (AvP[i, k] - c * Pq[i, k]) ** 2
                    pn += Pq[i, k] ** 2
                resid = max(resid, math.sqrt(rn / pn))
        return lam, Phi, Psi, realpos, resid, updated
    AvPhi = np.dot(Av.astype(np.complex128), np.ascontiguousarray(Phi))
    for k in range(nq):
        c = 0.0j
        for i in range(nq):
            c += Psi[k, i] * AvPhi[i, k]
        disc = np.sqrt(c * c + 4.0 * mu[k])
        l1, l2 = 0.5 * (c + disc), 0.5 * (c - disc)
        lam[k], lam[nq + k] = l1, l2
        if abs(l1) > lam_min or abs(l2) > lam_min:
            rn, pn = 0.0, 0.0
            for i in range(nq):
                rn += abs(AvPhi[i, k] - c * Phi[i, k]) ** 2
                pn += abs(Phi[i, k]) ** 2
            resid = max(resid, math.sqrt(rn / pn))
    return lam, Phi, Psi, realpos, resid, updated


@njit(cache=True)
def _second_order_left(lam, nq, i):
    """The left eigenvector of root ``i`` of :func:`_second_order_modes` (position mode
    ``p = i % nq``) is ``(cq psi_p, cv psi_p)``: (p, cq, cv). With ``g = 1 / (l2 - l1)``
    (infinite for a critically damped pair, which is then not kept), root 1 has
    ``(l2 g, -g)``, root 2 ``(-l1 g, g)``."""
    p = i % nq
    l1, l2 = lam[p], lam[nq + p]
    g = 1.0 / (l2 - l1) if l2 != l1 else complex(math.inf, 0.0)
    if i < nq:
        return p, l2 * g, -g
    return p, -l1 * g, g


@njit(cache=True)
def _second_order_vectors(lam, Phi, Psi):
    """Right eigenvectors ``V`` (columns) and left ones (rows of ``Vinv``) of the model of
    :func:`_second_order_modes`: ``(phi_k, lam phi_k)`` for both roots of mode k, and the
    left ones of :func:`_second_order_left`."""
    nq = Phi.shape[0]
    ny = 2 * nq
    V, Vinv = np.empty((ny, ny), np.complex128), np.empty((ny, ny), np.complex128)
    for j in range(ny):
        p, cq, cv = _second_order_left(lam, nq, j)
        lj = lam[j]
        for i in range(nq):
            v, w = Phi[i, p], Psi[p, i]
            V[i, j], V[nq + i, j] = v, lj * v
            Vinv[j, i], Vinv[j, nq + i] = cq * w, cv * w
    return V, Vinv


@njit(cache=True)
def _amplitude(lk, s, span, eta0, beta, il, il2):
    """Mode amplitude and its rate at time s of the interval (see :func:`radau_interval`);
    ``il`` = 1 / lk, ``il2`` = 1 / (lk**2 span)."""
    if s == 0.0:  # (an interval's start, at every sample: no exponential to take)
        return eta0, lk * eta0 + beta
    z = lk * s
    e = np.exp(z)
    if z.real * z.real + z.imag * z.imag < 1e-4:
        # |z| < 1e-2: s phi_1(z) - s**2 phi_2(z) / span by the series (the closed form cancels)
        p1 = 1.0 + z * (1.0 / 2 + z * (1.0 / 6 + z * (1.0 / 24 + z * (1.0 / 120 + z / 720))))
        p2 = 1.0 / 2 + z * (1.0 / 6 + z * (1.0 / 24 + z * (1.0 / 120 + z * (1.0 / 720
                                                                          + z / 5040))))
        g = s * p1 - s * s * p2 / span
    else:
        g = (e - 1.0) * il - (e - 1.0 - z) * il2
    eta = e * eta0 + beta * g
    return eta, lk * eta + beta * (1.0 - s / span)


@njit(cache=True)
def _delta_stages(t, h, nk, Mr, Mi, lam, A, LA, B0, B1, D, Dp, nso, E, X):
    """:func:`_delta` at the three collocation nodes ``t + C h`` at once (one pass over
    the eigenvectors) into the rows of ``D``, ``Dp`` (3, ny).

    Mode k's amplitude is ``A e + B0 + B1 s`` and its rate ``LA e + B1`` at time s with
    e = exp(lam_k s) (:func:`_stage_constants`); ``E[k]`` = exp(lam_k t) and ``X[c, k]`` =
    exp(lam_k C_c h), so that at node c e is their product."""
    ny = D.shape[1]
    for c in range(3):
        for i in range(ny):
            D[c, i] = 0.0
            Dp[c, i] = 0.0
    d0, d1, d2, p0, p1, p2 = D[0], D[1], D[2], Dp[0], Dp[1], Dp[2]
    s0, s1, s2 = t + h * RADAU_C[0], t + h * RADAU_C[1], t + h * RADAU_C[2]
    for k in range(nk):
        ek, a, la, b0, b1 = E[k], A[k], LA[k], B0[k], B1[k]
        x0, x1, x2 = ek * X[0, k], ek * X[1, k], ek * X[2, k]
        e0, e1, e2 = a * x0 + b0 + b1 * s0, a * x1 + b0 + b1 * s1, a * x2 + b0 + b1 * s2
        r0, r1, r2 = la * x0 + b1, la * x1 + b1, la * x2 + b1
        if nso > 0:  # real position shapes, velocities lam times them: a quarter of the work
            lk = lam[k]
            a0, a1, a2 = e0.real, e1.real, e2.real
            v0, v1, v2 = (lk * e0).real, (lk * e1).real, (lk * e2).real
            c0, c1, c2 = r0.real, r1.real, r2.real
            g0, g1, g2 = (lk * r0).real, (lk * r1).real, (lk * r2).real
            mr = Mr[k]
            for i in range(nso):
                u = mr[i]
                j = nso + i
                d0[i] += a0 * u
                d1[i] += a1 * u
                d2[i] += a2 * u
                d0[j] += v0 * u
                d1[j] += v1 * u
                d2[j] += v2 * u
                p0[i] += c0 * u
                p1[i] += c1 * u
                p2[i] += c2 * u
                p0[j] += g0 * u
                p1[j] += g1 * u
                p2[j] += g2 * u
            continue
        a0, q0, a1, q1, a2, q2 = e0.real, e0.imag, e1.real, e1.imag, e2.real, e2.imag
        c0, g0, c1, g1, c2, g2 = r0.real, r0.imag, r1.real, r1.imag, r2.real, r2.imag
        mr, mi = Mr[k], Mi[k]
        for i in range(ny):
            u, w = mr[i], mi[i]
            d0[i] += a0 * u - q0 * w
            d1[i] += a1 * u - q1 * w
            d2[i] += a2 * u - q2 * w
            p0[i] += c0 * u - g0 * w
            p1[i] += c1 * u - g1 * w
            p2[i] += c2 * u - g2 * w


@njit(cache=True)
def _stage_constants(nk, lam, eta0, beta, il, il2, span, A, LA, B0, B1):
    """The constants of :func:`_delta_stages` for the current interval: the amplitude of
    :func:`_amplitude`, ``eta0 e + beta g`` with ``g = (e - 1) il - (e - 1 - lam s) il2``,
    is ``A e + B0 + B1 s`` (its rate ``lam A e + B1``). For small ``|lam s|`` the sum
    cancels to about ``1e-16 |beta| / (|lam| min(1, |lam| span))`` (``|lam| span`` >=
    :data:`SPLIT_SLOWEST` for a kept mode), as the closed form of :func:`_amplitude` does
    beyond its series: the round-off of a state of the transient's size."""
    for k in range(nk):
        a = eta0[k] + beta[k] * (il[k] - il2[k])
        A[k], LA[k] = a, lam[k] * a
        B0[k] = beta[k] * (il2[k] - il[k])
        B1[k] = beta[k] * il[k] / span


@njit(cache=True)
def _delta(s, span, nk, Mr, Mi, lam, eta0, beta, il, il2, D, Dp, rate, nso):
    """The split-off transient at time s of the interval into ``D`` (and its rate into
    ``Dp`` if ``rate``).

    ``nso`` > 0: the model is second-order (:func:`_second_order_modes`) with real
    position shapes, the first ``nso`` entries of the rows of ``Mr`` (weighted), and the
    velocity part of mode k's eigenvector is ``lam[k]`` times its position part; the
    transient is then summed over the positions alone (with ``lam`` as kept, its real
    part clipped, so that ``Dp`` is the exact rate of ``D``)."""
    ny = D.size
    for i in range(ny):
        D[i] = 0.0
        Dp[i] = 0.0
    if nso > 0:
        for k in range(nk):
            lk = lam[k]
            eta, deta = _amplitude(lk, s, span, eta0[k], beta[k], il[k], il2[k])
            a, v = eta.real, (lk * eta).real
            c, g = deta.real, (lk * deta).real
            mr = Mr[k]
            for i in range(nso):
                u = mr[i]
                D[i] += a * u
                D[nso + i] += v * u
                if rate:
                    Dp[i] += c * u
                    Dp[nso + i] += g * u
        return
    for k in range(nk):
        eta, deta = _amplitude(lam[k], s, span, eta0[k], beta[k], il[k], il2[k])
        a, b = eta.real, eta.imag
        for i in range(ny):
            D[i] += a * Mr[k, i] - b * Mi[k, i]
        if rate:
            a, b = deta.real, deta.imag
            for i in range(ny):
                Dp[i] += a * Mr[k, i] - b * Mi[k, i]


@njit(cache=True)
def _rung(j):
    """(m, units) of rung j of the ladder: steps span / m, ``units`` of span / _ONE."""
    if j == 0:
        return 1, _ONE
    if j % 2 == 1:
        k = (j + 1) // 2
        return 2**k, 3 * 2**(_LEVELS - k)
    k = j // 2
    return 3 * 2**(k - 1), 2**(_LEVELS - k + 1)


@njit(cache=True)
def _forget_factors(st):
    for s in range(LU_SLOTS):
        st[_KEYS + s] = -1.0


@njit(cache=True)
def restart(ws):
    """Forget the step size, Jacobian, factors and split carried in ``ws``: the next
    interval starts as a new ``solve_ivp(Radau)`` does (the counters are kept), with a new
    split if it has one."""
    st = ws[5]
    st[_H], st[_H_OLD], st[_ERR_OLD], st[_H_FIRST] = -1.0, 0.0, 0.0, -1.0
    st[_CURRENT_JAC], st[_HAVE_J] = 0.0, 0.0
    st[_NMODE], st[_PXOK], st[_LAST], st[_SO], st[_FACCON] = -1.0, 0.0, 0.0, 0.0, 1.0
    _forget_factors(st)


@njit(cache=True)
def radau_interval(P, dims, y, t0, t1, tev, Yev, rtol, atol, max_step,
                   nx, LW, LS, man, lim, hold, tau, ws, guard):
    """Integrate from t0 to t1 as solve_ivp(Radau) does; y becomes y(t1).

    Same contract as the RK45 interval of :mod:`flexctl.sim.fast`: writes y(tev[k]) into
    Yev[k] (dense output) and returns (nfev, status, t), status 0 or one of the
    ``_FAIL_*`` codes; ``guard`` = (stop flag, budget of right-hand-side calls
    left, smallest step). ``ws`` (:func:`workspace`) carries the Jacobian, the
    factorisations and the step size from one interval to the next, so a
    sampled law does not pay for them at every sample.

    Under a sampled law with the split on (:func:`workspace`) the interval integrates
    ``y_s = y - delta(t)`` instead of ``y``, where ``delta`` is the transient the torque
    steps excite, in closed form: per kept mode k of the held-torque plant's Jacobian
    ``L`` (:func:`_transient_model`), ``eta_k' = lam_k eta_k + beta_k (1 - s / T)`` over
    the sample (s from its start, T its length), ``beta_k`` the mode's share of the jump
    ``tau - tau_prev``, so that ``delta`` is the response of ``L`` to the torque's
    staircase less its continuous ramp through the last two samples. Then
    ``y_s' = f(y_s + delta, tau) - delta'`` exactly, whatever the model, and the error
    control acts on y_s, which the jumps no longer set ringing or creeping as long as the
    model matches the plant: a few steps a sample, flat in the element count, in place
    of the steps that would follow each transient down. The model drifts from the plant
    as the arm moves (the mass matrix changes with the pose), and is rebuilt once
    the steps it no longer saves cost about as much as a build (:func:`_rebuild_when_due`),
    on the last build's Jacobian moved to the new pose by the mass matrix
    (:func:`flexctl.sim.loop.mass_drift`; on forward differences at every
    :data:`SPLIT_MASS_UPDATES` + 1-th build, where the model has none, or the last modes
    were not real);
    what the drift leaves ringing along a fast mode in y_s, estimated at each sample start
    from its rate along the mode less the slow part's (the change of the mode's coordinate
    over the last sample), is moved into ``delta`` there, so that undamped it does not
    pile up. On links that all have structural damping (:data:`SPLIT_KINK`) so is, along
    every kept mode, the free response of the ramp's change of slope at the sample instant
    (``y_s`` is driven by the torque's ramp through the last two samples, and its slope
    steps there): exact in the model, it leaves y_s no transient of those kinks.

    Under a continuous law with the split on (:func:`workspace` with a ``span``: a step
    of the reference or a start off the equilibrium on undamped links,
    :func:`flexctl.sim.methods.rings`), the run is integrated in intervals of that span
    (:func:`flexctl.sim.fast._run`) and the model is the closed loop's. The torque does not
    jump (``beta`` is zero); what rings is in the state itself. At the first interval it is
    estimated from the rate alone (``w_k y' / lam_k``, exact for a linear plant under a
    constant input), and at every later one as under a sampled law. The intervals end in
    two equal steps rather than a sliver, and a step whose size is far from its factors'
    is factorised anew.
    """
    Jb, LUr, LUc, pr, pc, st, Mr, Mi, lam_k, Bt, eta, tp, Jt, Wl, px, ysp, Xc, xkey, Pq, Ps, \
        mq, qj, Kp, Cw, LCr, LCi = ws
    ny, nq = y.size, nx // 2
    nr = ny - nq
    sp = st[_SPLIT] != 0.0 and (hold or st[_VSPAN] > 0.0)
    st[_DRIFTOK] = 1.0 if hold and ny == nx and loop.has_mass_drift(dims) else 0.0
    nso = nq if st[_SO] == 2.0 else 0  # second-order, real shapes (see _delta)
    # the split: the state integrated below is y - delta(t), delta the transient (zero
    # without the split); Dc, Dpc are delta and its rate at the current step's start, Ds,
    # Dps at the stages, yf, ff the full state and its rate for a Jacobian
    Dc, Dpc, Ds, Dps = np.zeros(ny), np.zeros(ny), np.zeros((3, ny)), np.zeros((3, ny))
    yf, ff = np.empty(ny), np.empty(ny)
    nmodes, onepoint = 0, False
    nm = ny if sp else 0
    eta0, beta = np.zeros(nm, np.complex128), np.zeros(nm, np.complex128)
    il, il2 = np.zeros(nm, np.complex128), np.zeros(nm, np.complex128)
    Ek = np.ones(nm, np.complex128)  # exp(lam_k (t - t0)) at the current step's start
    # vectors to resolve on a real second-order model's modes, and their coordinates
    Y2, C2 = np.empty((ny if sp else 0, 2)), np.empty((2, nm), np.complex128)
    A, LA = np.zeros(nm, np.complex128), np.zeros(nm, np.complex128)
    B0, B1 = np.zeros(nm, np.complex128), np.zeros(nm, np.complex128)
    xs = LU_SLOTS  # the slot of Xc the current step's exponentials are in
    C, E, T, TI, PP = RADAU_C, RADAU_E, RADAU_T, RADAU_TI, RADAU_P
    S, W = loop.rhs_scratch(nx, ny, LW)
    f, fnew = np.empty(ny), np.empty(ny)
    ytmp, ftmp, scale, err = np.empty(ny), np.empty(ny), np.empty(ny), np.empty(ny)
    ur, ui = np.empty(nr), np.empty(nr)
    rr, ri = np.empty(ny), np.empty(ny)
    Z, Z0, Wt, F, dW = (np.zeros((3, ny)), np.zeros((3, ny)), np.zeros((3, ny)),
                        np.zeros((3, ny)), np.zeros((3, ny)))
    Q, ynew, y_old = np.zeros((ny, 3)), np.empty(ny), np.empty(ny)
    loop.rhs(P, dims, t0, y, nx, LW, LS, man, lim, hold, tau, S, W, f)
    nfev = 1
    for i in range(ny):
        if not math.isfinite(f[i]):
            return nfev, loop.FAIL_NONFINITE, t0
    span = abs(t1 - t0)
    if sp and hold:
        rtol = rtol * SPLIT_RTOL
    newton_tol = max(10.0 * _EPS / rtol, min(0.03, rtol**0.5))
    if sp:  # (the split's runs do not follow scipy step for step in any case)
        newton_tol *= SPLIT_NEWTON_TOL
    if st[_H] <= 0.0:  # first interval: scipy's select_initial_step for order 3
        for i in range(ny):
            scale[i] = atol + abs(y[i]) * rtol
        d0, d1 = loop.rms(y, scale), loop.rms(f, scale)
        h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
        h0 = min(h0, span)
        if not h0 > 0.0:
            return nfev, loop.FAIL_NONFINITE if not math.isfinite(d1) else loop.FAIL_STEP, t0
        for i in range(ny):
            ytmp[i] = y[i] + h0 * f[i]
        loop.rhs(P, dims, t0 + h0, ytmp, nx, LW, LS, man, lim, hold, tau, S, W, ftmp)
        nfev += 1
        for i in range(ny):
            err[i] = ftmp[i] - f[i]
        d2 = loop.rms(err, scale) / h0
        if d1 <= 1e-15 and d2 <= 1e-15:
            h1 = max(1e-6, h0 * 1e-3)
        else:
            h1 = (0.01 / max(d1, d2)) ** 0.25
        st[_H] = min(100 * h0, h1, span, max_step)
        if not (math.isfinite(st[_H]) and st[_H] > 0.0):
            return nfev, loop.FAIL_NONFINITE, t0
        st[_HAVE_J] = 0.0
    st[_H_OLD], st[_ERR_OLD] = -1.0, -1.0  # the torque may have jumped: no history
    if st[_HAVE_J] == 0.0:
        nfev += _jacobian(P, dims, t0, y, f, nx, LW, LS, man, lim, hold, tau, S, W, Jb,
                          ytmp, ftmp)
        st[_NJEV] += 1
        st[_HAVE_J], st[_CURRENT_JAC] = 1.0, 1.0
        _forget_factors(st)
    if sp:
        if st[_NMODE] < 0.0 or st[_SWANT] != 0.0:  # (re)build the modal model here
            # its own Jacobian: Newton's (and its factors) stay as long as Newton converges
            if _drift_build(st) and loop.mass_drift(P, dims, y[:nq], qj, Jt):
                st[_NDRIFT] += 1.0
                st[_NMASS] += 1.0
            else:
                nfev += _jacobian(P, dims, t0, y, f, nx, LW, LS, man, lim, hold, tau, S, W, Jt,
                                  ytmp, ftmp)
                st[_NDRIFT] = 0.0
            for i in range(nq):
                qj[i] = y[i]
            if st[_NMODE] < 0.0:  # the first: no transient split off yet, no torque jump
                tp[0], tp[1] = tau[0], tau[1]
                tp[2], tp[3] = tau[0], tau[1]
                onepoint = not hold
            else:  # the transient the last model carries over, handed on to the new one
                _delta(0.0, span, int(st[_NMODE]), Mr, Mi, lam_k, eta, beta, il, il2, Dc, Dpc,
                       False, nso)
            nk, nf, form = _transient_model(P, dims, t0, y, f, nx, LW, LS, man, lim, hold,
                                               tau, S, W, Jt, Mr, Mi, lam_k, Bt, eta, Dc,
                                               ftmp, span, Wl, Pq, Ps, mq, Kp, Cw, st)
            st[_SO] = form
            nso = nq if form == 2.0 else 0
            for slot in range(LU_SLOTS):  # the exponentials of the last model's modes
                xkey[slot] = -1.0
            if st[_PXOK] != 0.0:  # the last start's y_s on the new modes
                if nso > 0:
                    for i in range(ny):
                        Y2[i, 0], Y2[i, 1] = ysp[i], 0.0
                    _on_modes(nk, nq, Ps, Kp, Cw, Y2, C2)
                    for k in range(nk):
                        px[k] = C2[0, k]
                else:
                    for k in range(nk):
                        a = 0.0j
                        for i in range(ny):
                            a += Wl[k, i] * ysp[i]
                        px[k] = a
            nfev += nf
            st[_NMODE], st[_NMODEL], st[_SWANT] = float(nk), st[_NMODEL] + 1.0, 0.0
            st[_SINCE], st[_SBASE], st[_SEXCESS] = 0.0, 0.0, 0.0
        nmodes = int(st[_NMODE])
        for k in range(nmodes):
            eta0[k] = eta[k]
            # a continuous law's torque does not jump: its transients are all in eta
            beta[k] = (Bt[k, 0] * (tau[0] - tp[0]) + Bt[k, 1] * (tau[1] - tp[1])) if hold \
                else 0.0
            il[k] = 1.0 / lam_k[k]
            il2[k] = il[k] * il[k] / span
        # (a real second-order model none of whose rates was clipped resolves delta on its
        # modes as eta0 and its rate as lam eta0 + beta, exactly: delta is summed once)
        own = nso > 0 and st[_CLIP] == 0.0
        if not own:
            _delta(0.0, span, nmodes, Mr, Mi, lam_k, eta0, beta, il, il2, Dc, Dpc, True, nso)
        # what rings in the integrated part along a fast mode (the model's drift leaves some
        # there; under a continuous law, whatever the start or a step of the reference set
        # ringing) is moved into the split: w_k y_s' = dp_k/dt + lam_k rho_k, with the slow
        # part's rate dp_k/dt from the change of w_k y_s over the last interval; without
        # one (a continuous law's first interval, at its start) taken as zero. Under a
        # sampled law y_s is driven by the torque's ramp from the last sample's torque to
        # this one's (the rest is in delta): at the instant its slope steps from the last
        # ramp's, beta_prev / T, to beta / T, y_s along mode k lies off the new ramp's
        # quasi-static response by (beta - beta_prev) / (T lam_k^2), a free response that
        # is moved into delta too (exact, as the rest of the split: with it, y_s carries
        # no transient of the ramp's kinks)
        recapture = False
        kinks = hold and st[_KINK] != 0.0
        first = st[_PXOK] == 0.0
        last = st[_LAST] if st[_LAST] > 0.0 else span
        if nso > 0:  # y_s and its rate on the modes, by real products (_on_modes)
            for i in range(ny):
                if own:
                    Y2[i, 0], Y2[i, 1] = y[i], f[i]
                else:
                    Y2[i, 0], Y2[i, 1] = y[i] - Dc[i], f[i] - Dpc[i]
            _on_modes(nmodes, nq, Ps, Kp, Cw, Y2, C2)
        for k in range(nmodes):
            a, b = 0.0j, 0.0j
            if nso > 0:
                a, b = C2[0, k], C2[1, k]
                if own:
                    a -= eta0[k]
                    b -= lam_k[k] * eta0[k] + beta[k]
            else:
                wl = Wl[k]
                for i in range(ny):
                    a += wl[i] * (y[i] - Dc[i])
                    b += wl[i] * (f[i] - Dpc[i])
            rho = 0.0j
            if kinks:
                rho = (beta[k] - Bt[k, 0] * (tp[0] - tp[2]) - Bt[k, 1] * (tp[1] - tp[3])) \
                    * il2[k]
            if abs(lam_k[k]) * span > st[_RECAP] and (not first or onepoint):
                rho += (b if first else b - (a - px[k]) / last) * il[k]
            if rho != 0.0:
                eta0[k] += rho
                a -= rho
                recapture = True
            px[k] = a
        st[_PXOK] = 1.0
        if recapture or own:
            _delta(0.0, span, nmodes, Mr, Mi, lam_k, eta0, beta, il, il2, Dc, Dpc, True, nso)
        _stage_constants(nmodes, lam_k, eta0, beta, il, il2, span, A, LA, B0, B1)
        for i in range(ny):
            y[i] -= Dc[i]
            f[i] -= Dpc[i]
            ysp[i] = y[i]
    n_steps = st[_NSTEP] + st[_NREJ]
    have_sol, t_old, h_prev = False, t0, 1.0
    balance = sp and not hold
    # cur: the slot of the factors the current step uses (-1: none chosen yet); slot s holds
    # those of step size st[_KEYS + s] for the current Jacobian. A step of one of those sizes
    # reuses them, also across sample instants. A sampled law's steps are taken from the
    # ladder span / m (:func:`_rung`), each aligned to a multiple of itself within the
    # sample (pos counts units of span / _ONE), so that the same few sizes recur in every
    # sample: factorising the same matrices again at each sample was most of such a run's
    # cost on a fine mesh. A step shorter than the finest rung leaves the ladder.
    cur, h_lu, rung = -1, -1.0, 0
    ladder = hold
    pos, one = 0, _ONE
    st[_H] = min(st[_H], span)
    if hold and st[_H_FIRST] > 0.0:
        # the torque has jumped: the step after it starts at the size the last sample's
        # first step was accepted with, not at the one its smooth end proposed (which the
        # error control rejected at nearly every sample of a damped fine mesh)
        st[_H] = min(st[_H], st[_H_FIRST])
    t, k_out, n_out = t0, 0, tev.size
    while k_out < n_out and tev[k_out] <= t0:  # an output at the start: the state itself
        for i in range(ny):
            Yev[k_out, i] = y[i] + (Dc[i] if sp else 0.0)
        k_out += 1
    while t != t1:
        if guard[0] != 0.0:
            return nfev, loop.FAIL_STOPPED, t
        if nfev > guard[1]:
            return nfev, loop.FAIL_BUDGET, t
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        h_abs, h_abs_old, err_old = st[_H], st[_H_OLD], st[_ERR_OLD]
        if h_abs > max_step:
            h_abs, h_abs_old, err_old = max_step, -1.0, -1.0
        elif h_abs < min_step:
            h_abs, h_abs_old, err_old = min_step, -1.0, -1.0
        rejected, accepted, nonfinite, shrunk = False, False, False, False
        n_iter, rate, err_norm, safety, h = 0, 0.0, 0.0, 0.9, h_abs
        t_new = t
        while not accepted:
            # a first attempt may be shorter than guard[2] (see the RK45 interval in fast)
            if h_abs < min_step or ((rejected or shrunk) and h_abs < guard[2]
                                    and h_abs < t1 - t):
                return nfev, loop.FAIL_NONFINITE if nonfinite else loop.FAIL_STEP, t
            units = 0
            if ladder:
                # the largest span / m not above h_abs that pos is a multiple of
                r = span / h_abs * (1.0 - 1e-9)
                rung = max(0, 2 * int(math.floor(math.log2(max(r, 1.0)))) - 3)
                m, units = _rung(rung)
                while rung <= 2 * _LEVELS and (m < r or pos % units != 0):
                    rung += 1
                    m, units = _rung(rung)
                if rung > 2 * _LEVELS:
                    ladder, units = False, 0
                else:
                    h_abs = span / m
            if units > 0:
                t_new = t1 if pos + units >= one else t0 + span * ((pos + units) / one)
            else:
                t_new = t + h_abs
                if t_new - t1 > 0 or (hold and t1 - t_new < 1e-9 * h_abs):
                    t_new = t1
                elif balance and t_new < t1 and t1 - t < 2.0 * h_abs:
                    # a continuous law's split interval ends in two equal steps, not in
                    # one cut short to a sliver (Newton's factors would not fit it)
                    t_new = t1 if t1 - t <= h_abs * (1.0 + 1e-9) else t + 0.5 * (t1 - t)
            h = t_new - t
            h_abs = abs(h)
            # the size the factors are keyed by: on the ladder the nominal one (t_new - t is
            # that to rounding, which is more than 1e-9 of a short step late in a run)
            h_key = span / m if units > 0 else h_abs
            if balance and cur >= 0 and abs(h_key - st[_KEYS + cur]) > 0.2 * h_key:
                cur = -1  # factors of a size far from this step's: factorise anew
            if sp:
                # the modes' exponentials over this step's stages: kept for each step size
                # of the ladder (they recur in every sample), computed afresh off it
                xs, hx = LU_SLOTS, h
                # (matched as the factors are: a sample's span, and so h_key, differs from
                # the last one's in its last bits)
                fresh = True
                if units > 0:
                    hx = h_key
                    for slot in range(LU_SLOTS):
                        if xkey[slot] > 0.0 and abs(h_key - xkey[slot]) <= 1e-9 * h_key:
                            xs, fresh = slot, False
                    if xs == LU_SLOTS:
                        xs = int(st[_XNEXT])
                        st[_XNEXT] = float((xs + 1) % LU_SLOTS)
                if fresh:
                    for k in range(nmodes):
                        for c in range(3):
                            Xc[xs, c, k] = np.exp(lam_k[k] * (C[c] * hx))
                    if xs < LU_SLOTS:
                        xkey[xs] = h_key
                _delta_stages(t - t0, h, nmodes, Mr, Mi, lam_k, A, LA, B0, B1, Ds, Dps, nso,
                              Ek, Xc[xs])
            # predictor: the last step's collocation polynomial; without one (an interval's
            # first step), under the split the tangent y + c h f (the torque's jump is in
            # delta, and y_s's rate at the start is known; fewer Newton iterations than
            # from y, where scipy starts: docs/performance.md), else y
            for s in range(3):
                for i in range(ny):
                    if have_sol:
                        x = (t + h * C[s] - t_old) / h_prev
                        Z0[s, i] = (y_old[i] + Q[i, 0] * x + Q[i, 1] * x * x
                                    + Q[i, 2] * x * x * x - y[i])
                    elif sp:
                        Z0[s, i] = C[s] * h * f[i]
                    else:
                        Z0[s, i] = 0.0
            for i in range(ny):
                scale[i] = atol + abs(y[i]) * rtol
            converged = False
            while not converged:
                if cur < 0:  # the factors of this step size, if at hand
                    for slot in range(LU_SLOTS):
                        key = st[_KEYS + slot]
                        if key > 0.0 and abs(h_key - key) <= 1e-9 * h_key:
                            cur = slot
                if cur < 0:
                    cur = 0
                    if ladder:  # the slot used least recently (off the ladder: one slot)
                        for slot in range(LU_SLOTS):
                            if st[_USED + slot] < st[_USED + cur]:
                                cur = slot
                    _form(Jb, MU_REAL / h_key, nq, LUr[cur])
                    ok = _lu_factor(LUr[cur], pr[cur])
                    _form(Jb, MU_COMPLEX / h_key, nq, LUc[cur])
                    ok = _lu_factor(LUc[cur], pc[cur]) and ok
                    for i in range(nr):  # apart, for _solve_split
                        for j in range(nr):
                            LCr[cur, i, j] = LUc[cur, i, j].real
                            LCi[cur, i, j] = LUc[cur, i, j].imag
                    st[_NLU] += 1
                    st[_KEYS + cur] = h_key if ok else -1.0
                    if not ok:
                        return nfev, loop.FAIL_NONFINITE, t
                h_lu = st[_KEYS + cur]
                st[_USED + cur] = st[_NLU] + st[_NSTEP] + st[_NREJ] + st[_NFAIL]
                LUrc, prc, pcc = LUr[cur], pr[cur], pc[cur]
                # solve_collocation_system (residuals use this step's h)
                hr, hc = MU_REAL / h, MU_COMPLEX / h
                hcr, hci = hc.real, hc.imag
                for s in range(3):
                    for i in range(ny):
                        Wt[s, i] = TI[s, 0] * Z0[0, i] + TI[s, 1] * Z0[1, i] + TI[s, 2] * Z0[2, i]
                        Z[s, i] = Z0[s, i]
                dw_old, rate, converged, finite = -1.0, -1.0, False, True
                mr, mc = MU_REAL / h_lu, MU_COMPLEX / h_lu  # the factors' own shifts
                # under the split, as in Hairer and Wanner's RADAU5 (not scipy), a first
                # iterate is accepted when the last contraction factor says the rest is
                # below the tolerance (the factor grows as ^0.8 each step it is not renewed)
                fc = max(st[_FACCON], _EPS) ** 0.8 if sp else math.inf
                st[_FACCON] = fc
                for k in range(_NEWTON_MAXITER):
                    n_iter = k + 1
                    for s in range(3):
                        for i in range(ny):
                            ytmp[i] = y[i] + Z[s, i] + Ds[s, i]
                        loop.rhs(P, dims, t + h * C[s], ytmp, nx, LW, LS, man, lim, hold,
                                  tau, S, W, F[s])
                        for i in range(ny):
                            F[s, i] -= Dps[s, i]
                    nfev += 3
                    for s in range(3):
                        for i in range(ny):
                            if not math.isfinite(F[s, i]):
                                finite = False
                    if not finite:
                        break
                    for i in range(ny):
                        fr = F[0, i] * TI[0, 0] + F[1, i] * TI[0, 1] + F[2, i] * TI[0, 2]
                        ytmp[i] = fr - hr * Wt[0, i]
                        # F (TI[1] + i TI[2]) - hc (Wt[1] + i Wt[2]), apart
                        rr[i] = (F[0, i] * TI[1, 0] + F[1, i] * TI[1, 1] + F[2, i] * TI[1, 2]
                                 - (hcr * Wt[1, i] - hci * Wt[2, i]))
                        ri[i] = (F[0, i] * TI[2, 0] + F[1, i] * TI[2, 1] + F[2, i] * TI[2, 2]
                                 - (hcr * Wt[2, i] + hci * Wt[1, i]))
                    _solve(Jb, LUrc, prc, mr, nq, ytmp, dW[0], ur)
                    _solve_split(Jb, LCr[cur], LCi[cur], pcc, mc, nq, rr, ri, dW[1], dW[2],
                                 ur, ui)
                    acc = 0.0
                    for i in range(ny):
                        for s in range(3):
                            acc += (dW[s, i] / scale[i]) ** 2
                    dw = math.sqrt(acc / (3 * ny))
                    if dw_old >= 0.0:
                        rate = dw / dw_old
                        if sp and rate < 1.0:
                            st[_FACCON] = rate / (1.0 - rate)
                    if rate >= 0.0 and (rate >= 1.0 or rate ** (_NEWTON_MAXITER - k)
                                        / (1.0 - rate) * dw > newton_tol):
                        break
                    for s in range(3):
                        for i in range(ny):
                            Wt[s, i] += dW[s, i]
                    for s in range(3):
                        for i in range(ny):
                            Z[s, i] = T[s, 0] * Wt[0, i] + T[s, 1] * Wt[1, i] + T[s, 2] * Wt[2, i]
                    if dw == 0.0 or (rate >= 0.0 and rate / (1.0 - rate) * dw < newton_tol) or (
                            k == 0 and fc * dw < newton_tol):
                        converged = True
                        break
                    dw_old = dw
                nonfinite = not finite
                if not converged:
                    if st[_CURRENT_JAC] != 0.0:
                        break
                    for i in range(ny):
                        yf[i], ff[i] = y[i] + Dc[i], f[i] + Dpc[i]
                    nfev += _jacobian(P, dims, t, yf, ff, nx, LW, LS, man, lim, hold, tau,
                                      S, W, Jb, ytmp, ftmp)
                    st[_NJEV] += 1
                    st[_CURRENT_JAC] = 1.0
                    cur = -1
                    _forget_factors(st)
            if not converged:
                h_abs *= 0.5
                cur = -1
                st[_NFAIL] += 1
                shrunk = True
                continue
            for i in range(ny):
                ynew[i] = y[i] + Z[2, i]
                ze = (Z[0, i] * E[0] + Z[1, i] * E[1] + Z[2, i] * E[2]) / h
                ftmp[i] = ze
                ytmp[i] = f[i] + ze
            _solve(Jb, LUrc, prc, MU_REAL / h_lu, nq, ytmp, err, ur)
            for i in range(ny):
                scale[i] = atol + max(abs(y[i]), abs(ynew[i])) * rtol
            err_norm = loop.rms(err, scale)
            safety = 0.9 * (2 * _NEWTON_MAXITER + 1) / (2 * _NEWTON_MAXITER + n_iter)
            # the estimate improved by one more solve on a rejected step (scipy) and, as
            # Hairer and Wanner's RADAU5 does on a first step, on the first step of a sample,
            # which follows the jump of the held torque: the stiff part of the jump in f
            # would otherwise inflate the estimate and shrink that step many times over
            if (rejected or (hold and t == t0)) and err_norm > 1.0:
                for i in range(ny):
                    ytmp[i] = y[i] + err[i] + Dc[i]
                loop.rhs(P, dims, t, ytmp, nx, LW, LS, man, lim, hold, tau, S, W, fnew)
                nfev += 1
                for i in range(ny):
                    ytmp[i] = fnew[i] - Dpc[i] + ftmp[i]
                _solve(Jb, LUrc, prc, MU_REAL / h_lu, nq, ytmp, err, ur)
                err_norm = loop.rms(err, scale)
            if not err_norm <= 1.0:  # rejected: too large an error, or not a finite one
                if math.isfinite(err_norm):
                    factor = _predict_factor(h_abs, h_abs_old, err_norm, err_old)
                    h_abs *= max(_MIN_FACTOR, safety * factor)
                else:
                    h_abs *= _MIN_FACTOR
                    nonfinite = True
                cur = -1
                st[_NREJ] += 1
                st[_NREJ1] += 1.0 if t == t0 else 0.0
                rejected = True
            else:
                accepted = True
        # (under the split, not for a first step taken without a predictor, whose Newton
        # iteration is slow for want of one, not of a fresh Jacobian)
        recompute_jac = n_iter > 2 and rate > 1e-3 and (have_sol or not sp)
        factor = min(_MAX_FACTOR, safety * _predict_factor(h_abs, h_abs_old, err_norm, err_old))
        if not recompute_jac and factor < 1.2:
            factor = 1.0
        else:
            cur = -1
        st[_NSTEP] += 1
        st[_NIT1 if t == t0 else _NIT] += n_iter
        if hold and t == t0:  # the size it proposes for a step like it (it may grow)
            st[_H_FIRST] = h_abs * factor
        pos += units
        for i in range(ny):
            yf[i] = ynew[i] + Ds[2, i]
        loop.rhs(P, dims, t_new, yf, nx, LW, LS, man, lim, hold, tau, S, W, ff)
        nfev += 1
        for i in range(ny):
            fnew[i] = ff[i] - Dps[2, i]
        if recompute_jac:
            nfev += _jacobian(P, dims, t_new, yf, ff, nx, LW, LS, man, lim, hold, tau,
                              S, W, Jb, ytmp, ftmp)
            st[_NJEV] += 1
            st[_CURRENT_JAC] = 1.0
            _forget_factors(st)
        else:
            st[_CURRENT_JAC] = 0.0
        st[_H_OLD], st[_ERR_OLD], st[_H] = h_abs, err_norm, h_abs * factor
        # dense output y(t + x h) = y + Q (x, x^2, x^3), Q = Z' P
        for i in range(ny):
            for c in range(3):
                Q[i, c] = Z[0, i] * PP[0, c] + Z[1, i] * PP[1, c] + Z[2, i] * PP[2, c]
            y_old[i] = y[i]
        t_old, h_prev, have_sol = t, h, True
        while k_out < n_out and tev[k_out] <= t_new:
            x = (tev[k_out] - t) / h
            if sp:
                if abs(tev[k_out] - t_new) <= 1e-12 * span:  # at the step's end: Ds[2]
                    for i in range(ny):
                        yf[i] = Ds[2, i]
                else:
                    _delta(tev[k_out] - t0, span, nmodes, Mr, Mi, lam_k, eta0, beta, il, il2,
                           yf, ff, False, nso)
            for i in range(ny):
                Yev[k_out, i] = (y[i] + Q[i, 0] * x + Q[i, 1] * x * x + Q[i, 2] * x * x * x
                                 + (yf[i] if sp else 0.0))
            k_out += 1
        t = t_new
        for i in range(ny):
            y[i] = ynew[i]
            f[i] = fnew[i]
            Dc[i], Dpc[i] = Ds[2, i], Dps[2, i]
        for k in range(nmodes):  # exp(lam_k (t - t0)) on to the new step's start
            e = Ek[k] * Xc[xs, 2, k]
            # (a mode decayed below 1e-200 is taken as gone: no subnormal arithmetic)
            Ek[k] = e if abs(e.real) + abs(e.imag) > 1e-200 else 0.0j
    if sp:
        for i in range(ny):
            y[i] += Dc[i]
        for k in range(nmodes):
            eta[k] = _amplitude(lam_k[k], span, span, eta0[k], beta[k], il[k], il2[k])[0]
        tp[2], tp[3] = tp[0], tp[1]
        tp[0], tp[1] = tau[0], tau[1]
        st[_LAST] = span
        _rebuild_when_due(st, st[_NSTEP] + st[_NREJ] - n_steps, ny)
    return nfev, 0, t


@njit(cache=True)
def _drift_build(st):
    """Whether the next build of the modal model takes the last Jacobian moved by the mass
    matrix (:data:`SPLIT_MASS_UPDATES`): the model has the move, a model was built since the
    last :func:`restart`, its modes are real (second-order) and the forward differences are
    not due."""
    return (st[_DRIFTOK] != 0.0 and st[_NMODE] >= 0.0 and st[_PQOK] != 0.0
            and st[_NDRIFT] < st[_MAXDRIFT])


@njit(cache=True)
def _rebuild_when_due(st, steps, ny):
    """Ask for a new transient model once the steps it no longer saves cost about as much
    as building it: the modal model drifts from the plant as the arm moves, and more of
    the transient is left to the integrated part. The steps of the first
    :data:`_BASE_SAMPLES` samples after a build set the base, which then falls to any lower
    moving average of the steps that follows (a model built in a busy stretch of the run
    would otherwise count the quieter samples after it as no drift at all); a build is
    taken to cost :data:`SPLIT_REBUILD_COST` ``* ny`` steps (an eigendecomposition against
    a step's solves; :data:`SPLIT_REBUILD_COST_FULL` for a model of the whole Jacobian,
    :data:`SPLIT_UPDATE_COST` for one that corrects the last model's real modes,
    :data:`SPLIT_DRIFT_COST` for one that does so on the Jacobian moved by the mass matrix).
    With ``rebuild_every`` set (:func:`workspace`) the model is rebuilt on that count
    instead."""
    st[_SINCE] += 1.0
    if st[_SPLIT] > 0.0:
        if st[_SINCE] >= st[_SPLIT]:
            st[_SWANT] = 1.0
        return
    if st[_SINCE] <= _BASE_SAMPLES:
        st[_SBASE] += steps / _BASE_SAMPLES
        st[_SAVG] = st[_SBASE] * _BASE_SAMPLES / st[_SINCE]
        return
    # the base falls to a lower average that follows (a build in a busy stretch of the
    # run, its first samples' steps set by the motion, would otherwise never be renewed)
    st[_SAVG] += (steps - st[_SAVG]) / _BASE_SAMPLES
    st[_SBASE] = min(st[_SBASE], st[_SAVG])
    st[_SEXCESS] += max(steps - st[_SBASE], 0.0)
    cost = SPLIT_REBUILD_COST_FULL if st[_SO] == 0.0 else (
        SPLIT_UPDATE_COST if st[_PQOK] != 0.0 else SPLIT_REBUILD_COST)
    if _drift_build(st):
        cost = SPLIT_DRIFT_COST
    if st[_SEXCESS] > cost * ny:
        st[_SWANT] = 1.0


_kernels.install(globals())  # the kernels compiled at install are read after numba's cache
