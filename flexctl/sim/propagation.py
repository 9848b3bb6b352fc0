r"""Compiled one-sample motion of the arm for sampled state estimators (numba).

A filter on the nonlinear arm moves states over one sample with the torque held:
the unscented filter its ``2 n_x + 1`` sigma points, the extended filter its
estimate, together with the Jacobian of the dynamics about it. :class:`ArmFlow`
does both in compiled code on the model kernels of :mod:`flexctl.sim.fast`
(``accel_full``; with consistent mass the dense kernel of
:class:`~flexctl.model.reduction.ReducedArm` with every coordinate kept), with the
arithmetic of the NumPy reference path of :mod:`flexctl.design.estimation`, so the two
agree to rounding:

- classical RK4 with ``substeps`` equal steps of ``h = T / substeps``,

  .. math:: x_{j+1} = x_j + \tfrac{h}{6} (k_1 + 2 k_2 + 2 k_3 + k_4),

  for a whole batch of states in one call;
- the central-difference Jacobian of :func:`flexctl.model.linearization.linearize_numeric`,
  ``A[:, k] = (f(x + h_k e_k) - f(x - h_k e_k)) / (2 h_k)`` with
  ``h_k = eps max(1, |x_k|)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .. import kernels as _kernels
from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.parameters import check_positive
from ..model.reduction import ReducedArm
from .loop import model_accel, pack_arm

__all__ = ["ArmFlow"]


@njit(cache=True)
def _rhs(P, dims, x, tau, W, out):
    """dx/dt = (dq, ddq) into ``out`` (n_x,); ``W`` scratch (>= n_q)."""
    nq = x.size // 2
    for i in range(nq):
        out[i] = x[nq + i]
    model_accel(P, dims, x[:nq], x[nq:], tau, W, out[nq:])


@njit(cache=True, nogil=True)
def rk4_batch(P, dims, X, tau, h, steps, Y):
    """Every row of ``X`` (k, n_x) over ``steps`` RK4 steps of ``h`` into ``Y`` (k, n_x).

    Positions and velocities are kept apart, so the acceleration kernel reads them
    without slicing (the slope of the positions is the stage velocity, copied); the
    operations and their order are those of the NumPy reference, so the rounding is too.
    """
    n = X.shape[1]
    nq = n // 2
    S = np.empty((11, nq))
    yq, yv, sq, sv = S[0], S[1], S[2], S[3]
    k1v, k2v, k3v, k4v, k2q, k3q, k4q = S[4], S[5], S[6], S[7], S[8], S[9], S[10]
    W = np.empty(n + nq * nq)  # the dense (consistent-mass) kernel's mass matrix too
    for r in range(X.shape[0]):
        for i in range(nq):
            yq[i] = X[r, i]
            yv[i] = X[r, nq + i]
        for _ in range(steps):
            model_accel(P, dims, yq, yv, tau, W, k1v)  # k1 = (yv, k1v)
            for i in range(nq):
                sq[i] = yq[i] + 0.5 * h * yv[i]
                sv[i] = yv[i] + 0.5 * h * k1v[i]
                k2q[i] = sv[i]
            model_accel(P, dims, sq, sv, tau, W, k2v)
            for i in range(nq):
                sq[i] = yq[i] + 0.5 * h * k2q[i]
                sv[i] = yv[i] + 0.5 * h * k2v[i]
                k3q[i] = sv[i]
            model_accel(P, dims, sq, sv, tau, W, k3v)
            for i in range(nq):
                sq[i] = yq[i] + h * k3q[i]
                sv[i] = yv[i] + h * k3v[i]
                k4q[i] = sv[i]
            model_accel(P, dims, sq, sv, tau, W, k4v)
            for i in range(nq):  # x + h/6 (k1 + 2 k2 + 2 k3 + k4)
                yq[i] = yq[i] + (h / 6.0) * (yv[i] + 2 * k2q[i] + 2 * k3q[i] + k4q[i])
                yv[i] = yv[i] + (h / 6.0) * (k1v[i] + 2 * k2v[i] + 2 * k3v[i] + k4v[i])
        for i in range(nq):
            Y[r, i] = yq[i]
            Y[r, nq + i] = yv[i]


@njit(cache=True, nogil=True)
def _jacobian(P, dims, x, tau, eps, A):
    """Central-difference ``A = df/dx`` (n_x, n_x) about ``(x, tau)``, as linearize_numeric."""
    n = x.size
    z, fp, fm, W = x.copy(), np.empty(n), np.empty(n), np.empty(n + n * n)
    for k in range(n):
        hk = eps * max(1.0, abs(x[k]))
        z[k] = x[k] + hk
        _rhs(P, dims, z, tau, W, fp)
        z[k] = x[k] - hk
        _rhs(P, dims, z, tau, W, fm)
        z[k] = x[k]
        for i in range(n):
            A[i, k] = (fp[i] - fm[i]) / (2 * hk)


def _states(name: str, X, n: int) -> np.ndarray:
    X = np.ascontiguousarray(X, dtype=np.float64)
    if X.ndim not in (1, 2) or X.shape[-1] != n:
        raise ParameterError(f"{name} must have shape ({n},) or (k, {n}); got {X.shape}")
    return X


def _torque(tau) -> np.ndarray:
    tau = np.ascontiguousarray(tau, dtype=np.float64)
    if tau.shape != (2,):
        raise ParameterError(f"tau must have shape (2,); got {tau.shape}")
    return tau


@dataclass(frozen=True, eq=False)
class ArmFlow:
    """One sample of the arm's motion with the torque held, in compiled code.

    Parameters
    ----------
    arm : FlexibleArm
    sample_time : float
        The sample ``T`` in s.
    substeps : int
        RK4 steps per sample (``h = T / substeps``).

    Examples
    --------
    >>> flow = ArmFlow(arm, 5e-4, 3)                 # doctest: +SKIP
    >>> X1 = flow.propagate(sigma_points, tau)       # (2 n_x + 1, n_x), one call
    >>> A = flow.jacobian(x, tau)                    # df/dx, (n_x, n_x)
    """

    arm: FlexibleArm
    sample_time: float
    substeps: int
    _packed: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.arm, FlexibleArm):
            raise ParameterError(f"arm must be a FlexibleArm; got {type(self.arm).__name__}")
        object.__setattr__(self, "sample_time", check_positive("sample_time", self.sample_time))
        s = self.substeps
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1:
            raise ParameterError(f"substeps must be an integer >= 1; got {s!r}")
        object.__setattr__(self, "substeps", int(s))
        if self.arm.M1 is None:  # consistent mass: the dense kernel, every coordinate kept
            red = ReducedArm(self.arm, "nodes")
            if not np.array_equal(red.T, np.eye(self.arm.n_q)):
                raise ParameterError(
                    "the nonlinear estimators propagate a consistent-mass arm only without "
                    "tip slopes as coordinates (joint2_inertia = payload_inertia = 0); design "
                    "the estimator on the arm with mass='lumped'")
            P, dims = red.pack()
            packed = (P, dims.astype(np.int32))  # int32: the dense kernel (loop.model_accel)
        else:
            packed = pack_arm(self.arm)
        object.__setattr__(self, "_packed", packed)

    def propagate(self, X: np.ndarray, tau: np.ndarray, dt: float | None = None,
                  out: np.ndarray | None = None) -> np.ndarray:
        """States after one sample under the held torque ``tau`` (N m, shape (2,)).

        Parameters
        ----------
        X : ndarray, shape (n_x,) or (k, n_x)
            One state or a batch (e.g. the sigma points), integrated in one call.
        tau : ndarray, shape (2,)
        dt : float, optional
            Interval in s, ``sample_time`` by default (``substeps`` steps either way).
        out : ndarray, shape of ``X``, optional
            Written in place and returned (float64, C-contiguous).

        Returns
        -------
        ndarray, shape of ``X``
        """
        X = _states("X", X, self.arm.n_x)
        h = (self.sample_time if dt is None else check_positive("dt", dt)) / self.substeps
        Y = np.empty_like(X) if out is None else out
        if Y.shape != X.shape or Y.dtype != np.float64 or not Y.flags.c_contiguous:
            raise ParameterError(f"out must be a C-contiguous float64 array of shape {X.shape}")
        X2, Y2 = (X[None], Y.reshape(1, -1)) if X.ndim == 1 else (X, Y)
        rk4_batch(*self._packed, X2, _torque(tau), h, self.substeps, Y2)
        return Y

    def jacobian(self, x: np.ndarray, tau: np.ndarray, eps: float = 1e-6) -> np.ndarray:
        """``df/dx`` about ``(x, tau)`` by central differences, shape (n_x, n_x).

        The steps are those of :func:`flexctl.model.linearization.linearize_numeric`
        (coordinate k moves by ``eps * max(1, |x_k|)``), so the two agree to rounding.
        """
        x = _states("x", x, self.arm.n_x)
        if x.ndim != 1:
            raise ParameterError(f"x must have shape ({self.arm.n_x},); got {x.shape}")
        if not (np.isfinite(eps) and eps > 0):
            raise ParameterError(f"eps must be > 0; got {eps!r}")
        A = np.empty((x.size, x.size))
        _jacobian(*self._packed, x, _torque(tau), float(eps), A)
        return A


_kernels.install(globals())  # the kernels compiled at install are read after numba's cache
