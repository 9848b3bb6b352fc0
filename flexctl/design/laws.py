"""The loop a control law closes with the arm's linear model.

:class:`LinearLaw` is the loop view of a law, ``u_c = K(y, u_a)``: from the signals it
measures ``y`` and the torque applied to the plant ``u_a`` (which an estimator uses) to the
torque it computes; every linear kind's comes from its one state-space form
(:meth:`flexctl.LTIController.linear_law`, through :func:`flexctl.design.lti.linear_law`).
:func:`plant_model` is the arm's (or a linear model's) map from torque to those signals,
on the zero-order-hold model for a sampled law, and :func:`close_loop` closes
``u = u_c + du``, ``y_m = y + dy`` in closed form.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize

__all__ = ["LinearLaw", "plant_model", "close_loop", "check_states", "state_names"]


@dataclass(frozen=True, eq=False)
class LinearLaw:
    """A control law as a linear system, ``u_c = K(y, u_a)``.

    ``x+ = A x + By y + Bu u_a`` (or ``dx/dt``), ``u_c = C x + Dy y + Du u_a``, with ``y`` the
    measured signals and ``u_a`` the torque applied to the plant as the controller knows it
    (an estimator, and a law designed for a computation delay through ``Du = -Kw``, use
    it). Without delay ``u_a = u_c``.

    Attributes
    ----------
    A, By, Bu, C, Dy, Du : ndarray
    dt : float or None
        Sample time in s.
    measured : tuple of str
        Names of ``y`` (outputs of :func:`flexctl.linearize`).
    read_previous_torque : bool
        A sampled law that reads ``gamma`` with the torque of the previous interval (LQG).
    regulator_poles, estimator_poles : ndarray or None
        The separation-principle poles of an observer-based law (for labelling modes).
    """

    A: np.ndarray
    By: np.ndarray
    Bu: np.ndarray
    C: np.ndarray
    Dy: np.ndarray
    Du: np.ndarray
    dt: float | None
    measured: tuple[str, ...]
    read_previous_torque: bool = False
    regulator_poles: np.ndarray | None = None
    estimator_poles: np.ndarray | None = None

    @property
    def full_state(self) -> bool:
        """True when the law reads every plant state (LQR)."""
        return len(self.measured) > 6

    def closed(self, delay: int = 0) -> ct.StateSpace:
        """The law from ``y`` to the applied torque, with ``delay`` samples of computation delay."""
        n, p = self.A.shape[0], len(self.measured)
        if delay == 0:  # u_a = u_c: (I - Du) u = C x + Dy y
            E = np.linalg.solve(np.eye(2) - self.Du, np.hstack((self.C, self.Dy)))
            Cu, Du = E[:, :n], E[:, n:]
            A = self.A + self.Bu @ Cu
            B = self.By + self.Bu @ Du
            return ct.ss(A, B, Cu, Du, dt=0 if self.dt is None else self.dt)
        # states (x, w_1..w_d): w_1+ = u_c, w_k+ = w_(k-1), applied torque u_a = w_d
        nd = 2 * delay
        A = np.zeros((n + nd, n + nd))
        B = np.zeros((n + nd, p))
        A[:n, :n], A[:n, n + nd - 2:] = self.A, self.Bu
        A[n:n + 2, :n], A[n:n + 2, n + nd - 2:] = self.C, self.Du
        B[:n], B[n:n + 2] = self.By, self.Dy
        for k in range(1, delay):
            A[n + 2 * k:n + 2 * k + 2, n + 2 * k - 2:n + 2 * k] = np.eye(2)
        C = np.zeros((2, n + nd))
        C[:, n + nd - 2:] = np.eye(2)
        return ct.ss(A, B, C, np.zeros((2, p)), dt=self.dt)


def state_names(model) -> tuple[str, ...]:
    """The state names of an arm, a named linear model, or the names themselves."""
    if isinstance(model, FlexibleArm):
        return tuple(model.state_names)
    if isinstance(model, ct.StateSpace):
        return tuple(model.state_labels)
    return tuple(model)


def check_states(what: str, mine: tuple[str, ...], states: tuple[str, ...]) -> None:
    if tuple(mine) != tuple(states):
        raise ParameterError(f"{what} was designed for {len(mine)} states {tuple(mine)[:3]}...; "
                             f"the model has {len(states)} {tuple(states)[:3]}...")


def _measure(sys: ct.StateSpace, measured: tuple[str, ...]) -> ct.StateSpace:
    """The continuous model with outputs ``measured`` (named outputs, or every state)."""
    outs, states = tuple(sys.output_labels), tuple(sys.state_labels)
    if set(measured) <= set(outs):
        rows = [outs.index(o) for o in measured]
        C, D = np.asarray(sys.C)[rows], np.asarray(sys.D)[rows]
    elif tuple(measured) == states:
        C, D = np.eye(len(states)), np.zeros((len(states), sys.ninputs))
    else:
        missing = sorted(set(measured) - set(outs))
        raise ParameterError(f"the model lacks the measured output(s) {', '.join(missing)}; "
                             "linearize it with them among its outputs")
    return ct.ss(sys.A, sys.B, C, D, states=list(states), inputs=list(sys.input_labels),
                 outputs=list(measured))


def plant_model(model, pose, law: LinearLaw, dt: float | None) -> ct.StateSpace:
    """The plant from torque to the law's measured signals (ZOH model when ``dt`` is set).

    ``model`` is a FlexibleArm (linearised at ``pose``) or a continuous linear model. A law
    that reads ``gamma`` with the previous interval's torque (a sampled LQG) gets the
    plant ``y[k] = C x[k] + D u[k-1]``.
    """
    if isinstance(model, FlexibleArm):
        sys = linearize(model, *pose, outputs=law.measured)
    else:
        sys = _measure(model, law.measured)
    if dt is None:
        return sys
    d = ct.c2d(sys, dt, method="zoh")
    if not law.read_previous_torque:
        return d
    # y[k] = C x[k] + D u[k-1]: the encoders read while the previous torque is still applied
    n, p = d.nstates, d.noutputs
    A = np.zeros((n + 2, n + 2))
    A[:n, :n] = d.A
    B = np.vstack((np.asarray(d.B), np.eye(2)))
    C = np.hstack((np.asarray(d.C), np.asarray(d.D)))
    return ct.ss(A, B, C, np.zeros((p, 2)), dt=dt)


def close_loop(P: ct.StateSpace, K: ct.StateSpace) -> ct.StateSpace:
    """The loop ``u = uc + du``, ``ym = y + dy`` in closed form, from ``(du, dy)`` to ``(u, ym)``.

    Written out rather than by :func:`control.interconnect`, which linearises numerically and
    refuses the algebraic loop of a static law through ``gamma``'s feedthrough.
    """
    Ap, Bp, Cp, Dp = (np.asarray(m, dtype=float) for m in (P.A, P.B, P.C, P.D))
    Ak, Bk, Ck, Dk = (np.asarray(m, dtype=float) for m in (K.A, K.B, K.C, K.D))
    n, nk, p = Ap.shape[0], Ak.shape[0], Cp.shape[0]
    # (I - Dk Dp) u = Dk Cp x + Ck xk + du + Dk dy
    E = np.linalg.solve(np.eye(2) - Dk @ Dp, np.hstack((Dk @ Cp, Ck, np.eye(2), Dk)))
    Ux, Uk, Ud, Uy = E[:, :n], E[:, n:n + nk], E[:, n + nk:n + nk + 2], E[:, n + nk + 2:]
    # ym = Cp x + Dp u + dy
    Yx, Yk, Yd, Yy = Cp + Dp @ Ux, Dp @ Uk, Dp @ Ud, Dp @ Uy + np.eye(p)
    A = np.block([[Ap + Bp @ Ux, Bp @ Uk], [Bk @ Yx, Ak + Bk @ Yk]])
    B = np.block([[Bp @ Ud, Bp @ Uy], [Bk @ Yd, Bk @ Yy]])
    C = np.block([[Ux, Uk], [Yx, Yk]])
    D = np.block([[Ud, Uy], [Yd, Yy]])
    return ct.ss(A, B, C, D, dt=P.dt, name="closed_loop",
                 states=[f"plant_{i}" for i in range(n)] + [f"controller_{i}" for i in range(nk)],
                 inputs=[f"du[{i}]" for i in range(2)] + [f"dy[{i}]" for i in range(p)],
                 outputs=[f"u[{i}]" for i in range(2)] + [f"ym[{i}]" for i in range(p)])
