"""Linear closed loops of the arm with a static state feedback.

The open-loop modal tools live in :mod:`flexctl.model.modal`; this module closes the
loop with a :class:`flexctl.Controller` (or a gain) so the model stage need not know
the controllers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import control as ct
import numpy as np

from ..model.arm import FlexibleArm
from ..model.linearization import DEFAULT_OUTPUTS, linearize
from ..model.modal import feedback_gain
from ..sim.controllers import Controller

__all__ = ["closed_loop_system", "controller_linearization", "closed_loop_poles",
           "stability_verdict", "input_sensitivity_peak"]


def closed_loop_system(
    arm: FlexibleArm,
    closed_loop: Controller | np.ndarray,
    phi: float = 0.0,
    beta: float = 0.0,
    *,
    outputs: Sequence[str] = DEFAULT_OUTPUTS,
) -> ct.StateSpace:
    """Linear closed loop ``A - B K`` about a pose with a static state feedback.

    Parameters
    ----------
    arm : FlexibleArm
    closed_loop : Controller or ndarray, shape (2, n_x)
        A controller with ``state_feedback(arm) -> (K, F)`` (e.g. :class:`flexctl.PD`)
        or the gain ``K`` itself (``tau = -K dx``).
    phi, beta : float
        Pose in rad.
    outputs : sequence of str
        Outputs of the linear model.

    Returns
    -------
    control.StateSpace
        Inputs ``tau1, tau2`` are torques added to the feedback (disturbances);
        states and outputs named as in :func:`flexctl.model.linearization.linearize`.
    """
    sys = linearize(arm, phi, beta, outputs=outputs)
    K = feedback_gain(arm, closed_loop)
    cl = ct.ss(sys.A - sys.B @ K, sys.B, sys.C - sys.D @ K, sys.D,  # tau = -K x + d
               states=sys.state_labels, inputs=sys.input_labels, outputs=sys.output_labels,
               name="arm_closed_loop")
    cl.operating_point = sys.operating_point
    return cl


def _noiseless(controller: Controller) -> Controller:
    """The controller with ideal sensors (same signals), so its law is affine."""
    sensors = getattr(controller, "sensors", None)
    if sensors is None:
        return controller
    from .sensors import Sensors

    return dataclasses.replace(controller, sensors=Sensors(encoders=sensors.encoders,
                                                           rates=sensors.rates))


def controller_linearization(
    arm: FlexibleArm, controller: Controller, pose: tuple[float, float] = (0.0, 0.0),
    *, step: float = 1e-6,
) -> dict[str, np.ndarray]:
    """The controller's law as matrices about a pose at rest (central differences).

    With deviations ``dx`` of the plant state and ``dxc`` of the controller's
    internal state from their values at rest at ``pose`` (reference held there),
    ``tau = Dx dx + Dc dxc`` and the next internal state (sampled) or its rate
    (continuous) is ``Ux dx + Uc dxc + Ut dtau``. The laws of flexctl's
    controllers are affine in ``(x, xc, tau)``, so the differences are exact up to
    round-off.

    Returns
    -------
    dict
        ``Dx`` (2, n_x), ``Dc`` (2, n_c), ``Ux`` (n_c, n_x), ``Uc`` (n_c, n_c),
        ``Ut`` (n_c, 2).
    """
    c = _noiseless(controller)
    x0 = arm.pose_state(*pose)
    ref = (np.asarray(pose, float), np.zeros(2), np.zeros(2))
    xc0 = np.asarray(c.initial_state(arm, x0), float)
    tau0 = np.asarray(c.output(arm, 0.0, xc0, x0, ref), float)
    sampled = c.sample_time is not None

    def nxt(x, xc, tau):
        return (c.update if sampled else c.derivative)(arm, 0.0, xc, x, ref, tau)

    def jac(f, z0):
        cols = []
        for k in range(z0.size):
            e = np.zeros(z0.size)
            e[k] = step
            cols.append((np.asarray(f(z0 + e), float) - np.asarray(f(z0 - e), float))
                        / (2 * step))
        n_out = np.asarray(f(z0), float).size
        return np.array(cols).T if cols else np.zeros((n_out, 0))

    return {"Dx": jac(lambda x: c.output(arm, 0.0, xc0, x, ref), x0),
            "Dc": jac(lambda xc: c.output(arm, 0.0, xc, x0, ref), xc0),
            "Ux": jac(lambda x: nxt(x, xc0, tau0), x0),
            "Uc": jac(lambda xc: nxt(x0, xc, tau0), xc0),
            "Ut": jac(lambda tau: nxt(x0, xc0, tau), tau0)}


def closed_loop_poles(
    arm: FlexibleArm, controller: Controller, pose: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """Poles of the linear closed loop of the arm and any controller about a pose.

    Sampled controllers close the loop on the zero-order-hold discretisation
    of the plant (z-plane poles); continuous ones on the continuous model
    (s-plane poles, rad/s). Controller internal states (integrators,
    estimators, held torques) are included.

    Returns
    -------
    ndarray, complex, shape (n_x + n_c,)
    """
    sys = linearize(arm, *pose, outputs=("phi",))
    if controller.sample_time is not None:
        sys = ct.c2d(sys, controller.sample_time, method="zoh")
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    m = controller_linearization(arm, controller, pose)
    Acl = np.block([[A + B @ m["Dx"], B @ m["Dc"]],
                    [m["Ux"] + m["Ut"] @ m["Dx"], m["Uc"] + m["Ut"] @ m["Dc"]]])
    return np.linalg.eigvals(Acl)


def stability_verdict(
    arm: FlexibleArm, controller: Controller, pose: tuple[float, float] = (0.0, 0.0),
    *, tol: float = 1e-9,
) -> dict[str, object]:
    """Stability of the linear closed loop about ``pose`` as JSON-ready data.

    Returns
    -------
    dict
        ``verdict`` ("stable", "marginal" or "unstable"), ``measure``
        ("spectral_radius" of the z-plane poles or "max_real_part" in 1/s),
        ``value``, ``pose`` and ``method``.
    """
    poles = closed_loop_poles(arm, controller, pose)
    if controller.sample_time is not None:
        measure, value, edge = "spectral_radius", float(np.max(np.abs(poles))), 1.0
    else:
        measure, value, edge = "max_real_part", float(np.max(poles.real)), 0.0
    verdict = "stable" if value < edge - tol else ("marginal" if value <= edge + tol
                                                    else "unstable")
    return {"verdict": verdict, "measure": measure, "value": value,
            "pose": [float(p) for p in pose],
            "method": "eigenvalues of the linear closed loop (plant linearised at the pose"
                      + (", zero-order hold" if controller.sample_time is not None else "")
                      + ", controller states included)"}


def input_sensitivity_peak(
    arm: FlexibleArm, controller: Controller, pose: tuple[float, float] = (0.0, 0.0),
) -> dict[str, float | str]:
    """Peak of the input sensitivity of the loop :func:`flexctl.simulate` runs, about a pose.

    ``S_i`` maps a torque disturbance ``d`` at the plant input to the torque applied,
    ``tau + d``, while the controller (and any estimator in it) sees only the torque it
    computed, as on the real arm; its peak over frequency (largest singular value) is the
    inverse of the distance of the loop to instability at the input: 2 (6 dB) is a common
    ceiling. This is :meth:`flexctl.analyze(arm, controller, pose).sensitivity_peak("input")
    <flexctl.design.analysis.LoopAnalysis.sensitivity_peak>`, so every sensitivity the
    toolbox reports for a loop is the same number.

    Parameters
    ----------
    arm : FlexibleArm
    controller : Controller
    pose : (float, float)
        (phi, beta) in rad of the linear model.

    Returns
    -------
    dict
        ``value`` (``inf`` for an undamped mode that shows in ``S_i``), ``frequency_hz``
        where it is reached, and ``note`` (why the number bounds nothing: an unstable or
        undamped loop; "" otherwise).
    """
    from .analysis import analyze

    pk = analyze(arm, controller, pose).sensitivity_peak("input")
    return {"value": pk.value, "frequency_hz": pk.frequency_hz, "note": pk.note}
