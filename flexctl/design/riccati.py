r"""The LQR Riccati equation: the detectability test before it, and its solve.

A stabilising LQR gain exists for every positive definite ``R`` if and only if the
plant is stabilisable and every mode that does not decay by itself (continuous:
:math:`\mathrm{Re}\,s \ge 0`; sampled: :math:`|z| \ge 1`) is seen by the state
weight. The Popov-Belevitch-Hautus (PBH) test states the second condition as

.. math:: \operatorname{rank} \begin{bmatrix} A - \lambda I \\ Q^{1/2} \end{bmatrix} = n
          \quad \text{for every such eigenvalue } \lambda \text{ of } A,

with, for a cross weight ``N``, :math:`A - B R^{-1} N^T` and
:math:`Q - N R^{-1} N^T` in place of ``A`` and ``Q``. Left to the Riccati solver, an
undetectable mode makes it fail on one machine and return a closed loop with a pole
1e-6 from the axis on another; :func:`check_detectable` refuses it with the mode named.

:func:`solve_riccati` solves with SciPy's solver through python-control, whether SLICOT
is installed or not, so a design is the same on every machine (SLICOT's Schur reordering
fails or warns of an inaccurate solution on the Table I arm sampled at 0.1 ms and below,
every mode then within 1e-4 of the unit circle, where SciPy's solves); the caller's
stability gate checks the result.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import control as ct
import numpy as np
import scipy.linalg

from ..errors import DesignError

__all__ = ["DETECTABILITY_RTOL", "undetectable_mode", "check_detectable", "solve_riccati"]

#: Relative tolerance of the PBH test: a mode is unseen when the weight's gain on it,
#: ``|Q^{1/2} v|`` with ``|v| = 1`` (states balanced), is below this fraction of the weight's
#: largest gain ``|Q^{1/2}|``. On the Table I arm the least-seen detectable mode (tip
#: weight only, 325 Hz) is at 1.4e-5, an unweighted rigid mode at rounding level (< 1e-15).
DETECTABILITY_RTOL = 1e-8

_SQRT_EPS = float(np.sqrt(np.finfo(float).eps))


def undetectable_mode(
    A: np.ndarray,
    Q: np.ndarray,
    *,
    sample_time: float | None = None,
    rtol: float = DETECTABILITY_RTOL,
) -> tuple[complex, np.ndarray] | None:
    r"""The first mode of ``A`` that neither decays nor is seen by ``Q``, or None.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        Plant matrix, continuous (``sample_time`` None, 1/s) or of one sample.
    Q : ndarray, shape (n, n)
        Symmetric positive semi-definite state weight.
    sample_time : float, optional
        Sample time in s of a sampled ``A``: the modes to check are those with
        ``|z| >= 1``, tested as ``s = log(z) / T``.
    rtol : float
        Relative tolerance, see :data:`DETECTABILITY_RTOL`. A mode counts as not
        decaying when ``Re s >= -rtol |s|`` (damping ratio below ``rtol``) or ``|s|``
        is below ``sqrt(eps)`` times the size of the (balanced) ``A`` in rad/s, where
        a repeated eigenvalue at ``s = 0`` (a rigid-body mode) is computed.

    Returns
    -------
    (s, v) or None
        ``s`` the mode's continuous exponent in rad/s; ``v`` (n,) its direction in the
        state (unit 2-norm, in the states' own units), the part of the eigenspace
        that ``Q`` sees least.
    """
    A, Q = np.asarray(A, float), np.asarray(Q, float)
    n = A.shape[0]
    # balance A (a sampled one as A - I, about A T): x = D xb, Ab = D^-1 A D, weight D Q D
    _, (D, _) = scipy.linalg.matrix_balance(A if sample_time is None else A - np.eye(n),
                                           permute=False, separate=True)
    Ab = A * D[None, :] / D[:, None]
    # Q^1/2 from the eigenvalues of Q, those at rounding level (n eps |Q|) set to zero: the
    # square root would lift a rounding error of 1e-16 |Q| to a gain of 1e-8 |Q^1/2|
    q, U = np.linalg.eigh(0.5 * (Q + Q.T))
    q = np.where(q > n * np.finfo(float).eps * max(abs(q).max(), 1e-300), q, 0.0)
    Qh = (np.sqrt(q)[:, None] * U.T) * D[None, :]  # Q^1/2 acting on xb
    qh_size = np.linalg.norm(Qh, 2) or 1.0  # the weight's largest gain (nothing weighted: 1)
    # the size of A in rad/s: below sqrt(eps) of it, a mode is numerically at s = 0
    if sample_time is None:
        scale = np.linalg.norm(Ab, 1)
    else:
        scale = np.linalg.norm(Ab - np.eye(n), 1) / sample_time
    floor = _SQRT_EPS * max(scale, 1.0)
    lam_all = np.linalg.eigvals(Ab).astype(complex)
    with np.errstate(divide="ignore", invalid="ignore"):  # z = 0 (a delay): Re s = -inf
        s_all = lam_all if sample_time is None else np.log(lam_all) / sample_time
    tol_null = _SQRT_EPS * max(np.linalg.norm(Ab, 2), 1.0)
    for s, lam in zip(s_all, lam_all):
        if not np.isfinite(s) or not (s.real >= -rtol * abs(s) or abs(s) <= floor):
            continue
        if s.imag < 0:
            continue  # the conjugate of a mode already checked
        # eigenspace of lam: right singular vectors of A - lam I with (near) zero singular value
        _, sv, Vh = np.linalg.svd(Ab - lam * np.eye(n))
        V = Vh[sv <= max(tol_null, sv[-1])].conj().T
        # PBH: the least-seen direction of the eigenspace, min |Q^1/2 V z| over |z| = 1
        _, g, Zh = np.linalg.svd(Qh @ V)
        g_min = g[-1] if g.size == V.shape[1] else 0.0  # fewer rows than columns: a null
        if g_min < rtol * qh_size:
            vb = V @ Zh[-1].conj()
            v = D * vb
            v = v / np.linalg.norm(v)
            k = int(np.argmax(np.abs(v)))
            v = v * (abs(v[k]) / v[k])  # real where it can be: largest component positive
            return complex(s), (v.real if np.allclose(v.imag, 0.0, atol=1e-12) else v)
    return None


def check_detectable(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    N: np.ndarray | None = None,
    *,
    state_labels: Sequence[str] = (),
    sample_time: float | None = None,
    rtol: float = DETECTABILITY_RTOL,
) -> None:
    r"""Refuse LQR weights that leave a mode undetectable (PBH test, see the module).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
        The design plant, continuous or of one sample.
    Q : ndarray, shape (n, n)
    R : ndarray, shape (m, m)
    N : ndarray, shape (n, m), optional
        The weights as the Riccati equation sees them.
    state_labels : sequence of str
        Names of the ``n`` states, for the message.
    sample_time : float, optional
        Sample time in s of a sampled design.
    rtol : float
        Relative tolerance of the test, see :data:`DETECTABILITY_RTOL`.

    Raises
    ------
    DesignError
        If a mode that does not decay by itself is not weighted, naming its
        frequency in Hz and the states that dominate it.
    """
    A, B, Q, R = (np.asarray(M, float) for M in (A, B, Q, R))
    if N is not None and np.any(N):
        N = np.asarray(N, float)
        RiNt = np.linalg.solve(R, N.T)
        A, Q = A - B @ RiNt, Q - N @ RiNt  # the equivalent problem without cross weight
    found = undetectable_mode(A, 0.5 * (Q + Q.T), sample_time=sample_time, rtol=rtol)
    if found is None:
        return
    s, v = found
    labels = list(state_labels) or [f"x{i}" for i in range(len(v))]
    mag = np.abs(v)
    order = [i for i in np.argsort(-mag) if mag[i] >= 0.2 * mag.max()][:4]
    parts = ", ".join(f"{labels[i]} {v[i].real:+.2g}" if np.isrealobj(v) else
                      f"{labels[i]} |{mag[i]:.2g}|" for i in order)
    kind = "grows" if s.real > rtol * abs(s) else "does not decay"
    raise DesignError(
        f"LQR weights leave a mode undetectable: the mode at {abs(s) / (2 * np.pi):.3g} Hz "
        f"(mostly {parts}) {kind} and no weight in Q sees it (PBH test, rtol {rtol:g}); "
        "weight those states (e.g. joint_angle)")


def solve_riccati(
    plant: ct.StateSpace, Q: np.ndarray, R: np.ndarray, N: np.ndarray
) -> tuple[Any, Any, Any]:
    """``(K, S, E)`` of :func:`control.lqr` (continuous ``plant``) or :func:`control.dlqr`.

    Parameters
    ----------
    plant : control.StateSpace
        The design plant; sampled if ``plant.dt`` is a sample time in s.
    Q, R, N : ndarray
        State, input and cross weights.

    Returns
    -------
    K, S, E
        Gain, Riccati solution and closed-loop eigenvalues (1/s, or of one sample).
    """
    solve = ct.lqr if ct.isctime(plant, strict=True) else ct.dlqr
    return solve(plant, Q, R, N, method="scipy")
