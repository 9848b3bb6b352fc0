"""Named matrices and the rigid arm's computed torque: what every law on signals shares.

:func:`named_matrix` writes a gain with the names of its rows and columns (the form of
every gains file), :func:`read_named_matrix` reads it back. :func:`rigid_feedforward` is
the computed torque of the rigid arm along a reference, which :class:`flexctl.LQRController`
and :class:`flexctl.LTIController` add with ``feedforward="rigid"``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..sim.controllers import Reference, reference_state
from ..sim.linear import rigid_arm_constants

__all__ = ["FEEDFORWARDS", "named_matrix", "read_named_matrix", "rigid_feedforward",
           "reference_feedforward", "rigid_feedforward_constants"]

#: Feedforward options of :class:`flexctl.LQRController` and :class:`flexctl.LTIController`.
FEEDFORWARDS = ("none", "rigid")


def named_matrix(M: np.ndarray, rows: tuple[str, ...], cols: tuple[str, ...]) -> dict[str, Any]:
    """JSON-ready matrix with its signal names: ``{"rows", "cols", "data"}``."""
    M = np.asarray(M, dtype=float)
    return {"rows": list(rows), "cols": list(cols), "data": [[float(v) for v in r] for r in M]}


def read_named_matrix(name: str, d: Any) -> tuple[np.ndarray, tuple[str, ...], tuple[str, ...]]:
    """Inverse of :func:`named_matrix`, checking shape against the labels."""
    if not isinstance(d, dict) or set(d) != {"rows", "cols", "data"}:
        raise ParameterError(f"{name} must be a mapping with keys rows, cols, data; got {d!r:.80}")
    rows, cols = d["rows"], d["cols"]
    for part, labels in (("rows", rows), ("cols", cols)):
        if not isinstance(labels, list) or not all(isinstance(s, str) for s in labels):
            raise ParameterError(f"{name}.{part} must be a list of signal names")
    data = d["data"]
    ok = isinstance(data, list) and all(
        isinstance(r, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                    for v in r) for r in data)
    if not ok:
        raise ParameterError(f"{name}.data must be a list of rows of numbers")
    if len(data) != len(rows) or any(len(r) != len(cols) for r in data):
        shape = (len(data), len(data[0]) if data else 0)
        raise ParameterError(
            f"{name} must be ({len(rows)}, {len(cols)}) to match its rows and cols; got {shape}")
    M = np.array(data, dtype=float).reshape(len(rows), len(cols))
    if not np.all(np.isfinite(M)):
        raise ParameterError(f"{name} must be finite")
    return M, tuple(rows), tuple(cols)



def rigid_feedforward(arm: FlexibleArm, x_ref: np.ndarray, ddtheta: np.ndarray) -> np.ndarray:
    """Computed torque (tau1, tau2) in N m of the rigid arm (zero deflection) along a reference.

    Solves the (beta, phi) rows of ``M(q) ddq + h(q, dq) = B_tau tau`` with the
    deflections held at zero.
    """
    nq = arm.n_q
    q, dq = x_ref[:nq], x_ref[nq:]
    dd = np.zeros(nq)
    dd[arm.i_phi], dd[arm.i_beta] = ddtheta[0], ddtheta[1]
    rows = [arm.i_beta, arm.i_phi]
    Qr = (arm.mass_matrix(q) @ dd + arm.velocity_terms(q, dq))[rows]
    return np.linalg.solve(arm.input_matrix[rows], Qr)


def reference_feedforward(arm: FlexibleArm, ref: Reference) -> np.ndarray:
    """The computed torque (tau1, tau2) in N m a law with ``feedforward="rigid"`` adds.

    :func:`rigid_feedforward` along the reference sample ``ref = (theta, dtheta,
    ddtheta)``: at the reference angles and rates with zero deflection, under gravity at
    the reference pose's static deflection (:func:`flexctl.sim.controllers.reference_state`),
    as :class:`LQRController` and :class:`flexctl.LTIController` run it and the compiled
    simulation evaluates it (:func:`flexctl.sim.loop.rigid_feedforward`).
    """
    th, dth, ddth = (np.asarray(v, dtype=float).reshape(2) for v in ref)
    if arm.g != 0.0:
        xr = reference_state(arm, th, dth)[0]
    else:
        xr = arm.pose_state(th[0], th[1], dth[0], dth[1])
    return rigid_feedforward(arm, xr, ddth)


def rigid_feedforward_constants(arm: FlexibleArm) -> dict[str, float]:
    r"""Constants of :func:`rigid_feedforward` in closed form.

    With the deflections at zero, the (beta, phi) rows of the arm's equations
    reduce to those of a rigid two-link arm in absolute angles, with
    ``d = beta - phi``:

    .. math::
        \tau_2 &= I_2 \ddot\beta + a \cos d \, \ddot\phi + a \sin d \, \dot\phi^2 \\
        \tau_1 &= \tau_2 + I_1 \ddot\phi + a \cos d \, \ddot\beta - a \sin d \, \dot\beta^2

    Returns
    -------
    dict
        ``I1 = J1 + sum M1 X1^2 + Gamma l1^2 + Jh2`` and ``I2 = J2 + sum M2 X2^2 + Jp``
        in kg m^2 (``Jh2``, ``Jp``: the joint-2 housing's and the payload's rotary
        inertias, which turn with link 1's and link 2's tip), ``a = l1 sum M2 X2`` in
        kg m^2.
    """
    return rigid_arm_constants(arm)
