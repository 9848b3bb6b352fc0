r"""Compiled time and measurement updates of the unscented filter on the arm (numba).

:class:`flexctl.design.estimation.ArmUnscentedKalmanFilter` (``backend="compiled"``)
calls these instead of filterpy's ``predict`` and ``update``; they are filterpy's
equations (``UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints`` and the plain
unscented transform), in the same order, so the two agree to rounding (the tests
hold them to 1e-12). With ``U`` the Cholesky factor of ``(lambda + n) P`` and the
weights ``Wm``, ``Wc``:

.. math::

    \chi_0 = x, \quad \chi_{1..n} = x + U_i, \quad \chi_{n+1..2n} = x - U_i, \qquad
    X_i = f(\chi_i, \tau)

    x^- = \textstyle\sum_i W^m_i X_i, \qquad
    P^- = \textstyle\sum_i W^c_i (X_i - x^-)(X_i - x^-)^T + Q

and, with the sigma points redrawn from ``(x^-, P^-)`` and mapped by ``h`` to ``Z_i``,

.. math::

    \hat z = \textstyle\sum_i W^m_i Z_i, \quad
    S = \textstyle\sum_i W^c_i (Z_i - \hat z)(Z_i - \hat z)^T + R, \quad
    P_{xz} = \textstyle\sum_i W^c_i (\chi_i - x^-)(Z_i - \hat z)^T

    K = P_{xz} S^{-1}, \quad x = x^- + K (z - \hat z), \quad P = P^- - K S K^T .
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .. import kernels as _kernels
from ..sim.propagation import rk4_batch

__all__: list[str] = []


@njit(cache=True)
def _sigma_points(x, P, scale, out):
    """filterpy's scaled sigma points of (x, P) into ``out`` (2n + 1, n)."""
    n = x.size
    L = np.linalg.cholesky(scale * P)  # L L' = (lambda + n) P; filterpy's rows U_i = L[:, i]
    for j in range(n):
        out[0, j] = x[j]
    for k in range(n):
        for j in range(n):
            out[k + 1, j] = x[j] + L[j, k]
            out[n + k + 1, j] = x[j] - L[j, k]


@njit(cache=True)
def _transform(Y, Wm, Wc, noise, mean, cov):
    """Unscented transform: ``mean = sum Wm Y_i``, ``cov = sum Wc (Y_i - mean)(...)' + noise``."""
    k, n = Y.shape
    for j in range(n):
        acc = 0.0
        for i in range(k):
            acc += Wm[i] * Y[i, j]
        mean[j] = acc
    D = np.empty((k, n))
    for i in range(k):
        for j in range(n):
            D[i, j] = Y[i, j] - mean[j]
    for a in range(n):
        for b in range(a, n):  # one triangle, mirrored: cov is exactly symmetric
            acc = 0.0
            for i in range(k):
                acc += D[i, a] * Wc[i] * D[i, b]
            cov[a, b] = acc + noise[a, b]
            cov[b, a] = acc + noise[b, a]


@njit(cache=True, nogil=True)
def ukf_predict(P, dims, x, Pc, Q, Wm, Wc, scale, tau, h, steps):
    """Time update: returns ``(x^-, P^-, sigma points of (x^-, P^-))``."""
    n = x.size
    chi = np.empty((2 * n + 1, n))
    _sigma_points(x, Pc, scale, chi)
    Y = np.empty_like(chi)
    rk4_batch(P, dims, chi, tau, h, steps, Y)  # X_i = f(chi_i, tau), one sample of RK4
    xm, Pm = np.empty(n), np.empty((n, n))
    _transform(Y, Wm, Wc, Q, xm, Pm)
    _sigma_points(xm, Pm, scale, chi)  # filterpy redraws them for the update
    return xm, Pm, chi


@njit(cache=True, nogil=True)
def ukf_update(x, Pc, sigmas, Z, z, R, Wm, Wc):
    """Measurement update: returns ``(x, P, K, S, SI, y, zp)``."""
    n, p = x.size, z.size
    zp, S = np.empty(p), np.empty((p, p))
    _transform(Z, Wm, Wc, R, zp, S)
    SI = np.linalg.inv(S)
    Pxz = np.zeros((n, p))
    for i in range(sigmas.shape[0]):
        for a in range(n):
            dx = Wc[i] * (sigmas[i, a] - x[a])
            for b in range(p):
                Pxz[a, b] += dx * (Z[i, b] - zp[b])
    K = Pxz @ SI
    y = z - zp
    xn = x + K @ y
    Pn = Pc - K @ (S @ K.T)
    return xn, Pn, K, S, SI, y, zp


_kernels.install(globals())  # the kernels compiled at install are read after numba's cache
