r"""Linear-quadratic regulators: :func:`design_lqr`, at one pose or scheduled.

The front door of the LQR design. The regulator at one pose (its weights, design result
and controller) is :mod:`flexctl.design.state_feedback`; a schedule of them over the
joint-2 angle is :mod:`flexctl.design.scheduling`. Both are re-exported here, so
``from flexctl.design.lqr import LQRController`` keeps working.
"""

from __future__ import annotations

from typing import Any

import control as ct

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from .scheduling import design_scheduled_lqr

# re-exported for ``from flexctl.design.lqr import ...``; documented where they live
from .state_feedback import (  # noqa: F401
    COSTS,
    DELAY_STATES,
    DESIGN_OUTPUTS,
    FEEDFORWARDS,
    INTEGRAL_STATES,
    TRACKING_TIME,
    LQRController,
    LQRDesign,
    LQRWeights,
    design_lqr_at_pose,
    named_matrix,
    read_named_matrix,
    rigid_feedforward,
    rigid_feedforward_constants,
    sampled_weights,
)

__all__ = ["design_lqr"]


def design_lqr(
    model: FlexibleArm | ct.StateSpace,
    weights: LQRWeights | None = None,
    *,
    pose: tuple[float, float] = (0.0, 0.0),
    sample_time: float | None = None,
    integral: bool = False,
    delay: int = 0,
    schedule: Any = None,
    cost: str = "per-sample",
) -> LQRDesign:
    """LQR gains on the linear model of the arm, continuous or sampled, fixed or scheduled.

    Parameters
    ----------
    model : FlexibleArm or control.StateSpace
        An arm (linearised at ``pose`` with outputs :data:`DESIGN_OUTPUTS`) or
        a continuous named linear model from :func:`flexctl.model.linearization.linearize`.
    weights : LQRWeights, optional
        Weights; the presets of :class:`LQRWeights` by default.
    pose : (float, float)
        (phi, beta) in rad at which an arm is linearised.
    sample_time : float, optional
        Sample time in s: discrete design (:func:`control.dlqr`) on the
        zero-order-hold discretisation of the model. The gain differs from
        the continuous one because the plant is sampled, whatever the
        weights: on the Table I arm by about 10 % at 0.1 ms (relative 2-norm,
        either ``cost``), from the hold on the 321/325 Hz modes (0.1 ms is
        already 3 % of their period); it converges to the continuous gain as
        O(T) with either ``cost`` (1 % at 10 us).
    integral : bool
        Add integral action on the joint angles (phi, beta).
    delay : {0, 1}
        Computation delay in samples (sampled designs only). With 1, the torque
        computed from the measurements at sample k is applied from sample
        k + 1 on; the design model carries the pending torque ``w``
        (``x+ = A x + B w``, ``w+ = u``, unweighted in ``Q``) and the law feeds
        it back through ``Kw``.
    schedule : array_like, optional
        Joint-2 angles ``beta - phi`` in rad (strictly increasing, at least
        two): one design per angle, gains interpolated on the measured angle
        (:mod:`flexctl.design.scheduling`); ``model`` must be an arm and
        ``pose`` is then unused.
    cost : {"per-sample", "sampled"}
        How a sampled design weights the signals. ``"per-sample"`` (the
        default): ``sum_k x_k' Q x_k + u_k' R u_k + 2 x_k' N u_k``, the
        weights applied to the samples as given. ``"sampled"``: the continuous
        cost integral over every sample interval with the torque held
        (:func:`sampled_weights`, Van Loan), which also weights what the
        state does between samples. The two agree to O(T) (up to the common
        factor T, which does not change the gain); the choice matters once the
        sample interval is no longer short against the flexible modes: on the
        Table I arm with the default weights at the paper's target pose their
        gains differ (relative 2-norm) by 0.05 % at 0.1 ms, 6 % at 1 ms, 62 %
        at 2 ms and 82 % at 10 ms. Ignored by a continuous design.

    Returns
    -------
    LQRDesign
        Or, with ``schedule``, a :class:`~flexctl.design.scheduling.ScheduledLQRDesign`
        whose ``controller()`` schedules.
        Its :attr:`~LQRDesign.analysis` gives the verdict of the linear closed loop
        (stability, least-damped mode, sensitivity peak, margins).

    Raises
    ------
    DesignError
        If the weights leave a mode that does not decay by itself unweighted
        (:func:`~flexctl.design.riccati.check_detectable`, naming the mode), the
        Riccati equation has no stabilising solution or the closed loop of the design
        model is not stable (the stability gate).

    Examples
    --------
    A continuous LQR at (0.3, 0.2) rad, run with the rigid arm's feedforward, and a sampled
    one at 2 ms:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> design = flexctl.design_lqr(arm, flexctl.LQRWeights(tip_error=0.01), pose=(0.3, 0.2))
    >>> freq, zeta = design.analysis.least_damped
    >>> design.K.shape, design.analysis.stable, f"{freq:.1f} Hz", f"{zeta:.3f}"
    ((2, 12), True, '65.3 Hz', '0.067')
    >>> lqr = design.controller(feedforward="rigid")     # a Controller for flexctl.simulate
    >>> flexctl.design_lqr(arm, pose=(0.3, 0.2), sample_time=2e-3).controller().sample_time
    0.002
    """
    if schedule is not None:
        if integral or delay:
            raise ParameterError("integral action and delay are not available with a schedule")
        if cost != "per-sample":
            raise ParameterError("cost='sampled' is not available with a schedule")
        return design_scheduled_lqr(model, weights, schedule, sample_time=sample_time)
    return design_lqr_at_pose(model, weights, pose=pose, sample_time=sample_time,
                              integral=integral, delay=delay, cost=cost)
