"""The yardstick: a straightforward NumPy model integrated by scipy's RK45.

Each right-hand-side call assembles the dense mass matrix from the node
Jacobians, ``M = sum_k M_k J_k^T J_k``, and the velocity terms
``h = sum_k M_k J_k^T (dJ_k/dt) dq``, then solves with ``np.linalg.solve``.
It shares nothing with flexctl's model but the constants (node positions,
masses, stiffness), so it is also an independent check of the dynamics.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from flexctl import FlexibleArm, Maneuver

__all__ = ["BaselineArm", "simulate_baseline"]


def _rot(a: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]]), np.array([[-s, -c], [c, -s]])  # Q and dQ/da


class BaselineArm:
    """Dense model of the arm, assembled per call from the kinematics of every node."""

    def __init__(self, arm: FlexibleArm) -> None:
        self.arm = arm
        self.n, self.m, self.nq = arm.n, arm.m, arm.n_q
        self.K, self.D, self.B = arm.stiffness_matrix, arm.damping_matrix, arm.input_matrix

    def mass_and_velocity_terms(self, q: np.ndarray, dq: np.ndarray):
        """Dense M(q) (n_q, n_q) and h(q, dq) (n_q,)."""
        a, n, m, nq = self.arm, self.n, self.m, self.nq
        ib, ip = n + m, n + m + 1
        Q1, dQ1 = _rot(q[ip])
        Q2, dQ2 = _rot(q[ib])
        dphi, dbeta = dq[ip], dq[ib]
        M = np.zeros((nq, nq))
        h = np.zeros(nq)
        for i in range(n):  # link 1: p = Q(phi) (X, U)
            v = np.array([a.X1[i], q[i]])
            J = np.zeros((2, nq))
            J[:, i] = Q1[:, 1]
            J[:, ip] = dQ1 @ v
            a0 = -(dphi**2) * (Q1 @ v) + 2 * dphi * dq[i] * dQ1[:, 1]
            M += a.M1[i] * J.T @ J
            h += a.M1[i] * J.T @ a0
        v1 = np.array([a.l1, q[n - 1]])
        for j in range(m):  # link 2: p = Q(beta) (X, U) + Q(phi) (l1, U1_n)
            v = np.array([a.X2[j], q[n + j]])
            J = np.zeros((2, nq))
            J[:, n + j] = Q2[:, 1]
            J[:, ib] = dQ2 @ v
            J[:, n - 1] = Q1[:, 1]
            J[:, ip] = dQ1 @ v1
            a0 = (-(dbeta**2) * (Q2 @ v) + 2 * dbeta * dq[n + j] * dQ2[:, 1]
                  - dphi**2 * (Q1 @ v1) + 2 * dphi * dq[n - 1] * dQ1[:, 1])
            M += a.M2[j] * J.T @ J
            h += a.M2[j] * J.T @ a0
        M[ib, ib] += a.J2
        M[ip, ip] += a.J1
        return M, h

    def dynamics(self, t: float, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """dx/dt, shape (2 n_q,)."""
        q, dq = x[: self.nq], x[self.nq :]
        M, h = self.mass_and_velocity_terms(q, dq)
        rhs = self.B @ tau - self.K @ q - self.D @ dq - h
        return np.concatenate((dq, np.linalg.solve(M, rhs)))


def simulate_baseline(arm: FlexibleArm, kp, kd, maneuver: Maneuver, t_final: float,
                      dt_out: float = 1e-3, *, rtol: float = 1e-6, atol: float = 1e-9):
    """Joint PD closed loop through ``solve_ivp`` RK45.

    Returns
    -------
    t : ndarray, shape (N,)
    x : ndarray, shape (N, n_x)
    nfev : int
    """
    base = BaselineArm(arm)
    kp, kd = np.asarray(kp, float), np.asarray(kd, float)
    idx = [arm.i_phi, arm.i_beta]
    rates = [arm.n_q + arm.i_phi, arm.n_q + arm.i_beta]

    def rhs(t, x):
        th, dth, _ = maneuver(t)
        tau = kp * (th - x[idx]) + kd * (dth - x[rates])
        return base.dynamics(t, x, tau)

    n_out = int(np.floor(t_final / dt_out + 1e-9)) + 1
    t_out = np.arange(n_out) * dt_out
    sol = solve_ivp(rhs, (0.0, t_out[-1]), arm.pose_state(*maneuver.start), method="RK45",
                    t_eval=t_out, rtol=rtol, atol=atol)
    return sol.t, sol.y.T, sol.nfev
