r"""LQG on a reduced design model: the rigid motion and a few flexible modes per link.

The LQG of :func:`flexctl.design_lqg` estimates every state of the design mesh, and its
stability rests on an exact model of modes the mesh does not even place right (a 4-element
link puts its third mode hundreds of hertz off). :func:`design_lqg_reduced` designs the
regulator and the estimator on the arm's linearisation projected onto its joint angles and
the lowest ``design_modes`` clamped modes of each link
(:meth:`flexctl.model.reduction.ReducedArm.project_linear`); the modes left out are
unmodelled dynamics the law must be robust to, not states it counts on. The law reads only
the measured signals, so it runs on any arm that provides them
(:meth:`flexctl.LQGController.lti`): the certificate (:func:`flexctl.certify`) is where its
robustness is judged, on the full model and on finer meshes.

**Loop-transfer recovery at the plant input** (``ltr=q``): the estimator is designed with
fictitious process noise of intensity :math:`q^2` entering with the torques,

.. math:: Q_n \to \mathrm{diag}(Q_n I, q^2 I_2), \qquad G \to [G_0\;\; B],

so that as :math:`q` grows the loop broken at the plant input approaches the LQR's own
(its disk margin of the full-state design), at the price of a faster estimator that
listens to more noise (Doyle and Stein, 1979; for the sampled current-form estimator the
recovery is partial, limited by the sample's delay).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize
from ..model.parameters import check_positive
from ..model.reduction import ReducedArm
from ..sim.controllers import check_sample_time
from .lqg import design_lqg
from .lti import LTIController
from .observers import acceleration_noise
from .sensors import Sensors
from .state_feedback import DESIGN_OUTPUTS, LQRWeights, design_lqr_at_pose

__all__ = ["design_lqg_reduced"]

#: The encoders of the command line's LQG: 14 bits, 1e-4 rad of noise.
DEFAULT_SENSORS = Sensors(noise_std=1e-4, quantization=2 * np.pi / 2**14)


def design_lqg_reduced(
    arm: FlexibleArm,
    pose: tuple[float, float] = (0.768, 0.384),
    *,
    sample_time: float,
    design_modes: int | tuple[int, int] = 1,
    measured: Sequence[str] = ("phi", "gamma"),
    weights: LQRWeights | None = None,
    sensors: Sensors | None = None,
    Qn: float = 1e-3,
    ltr: float | None = None,
) -> LTIController:
    """Sampled LQG designed on the rigid motion plus ``design_modes`` modes per link.

    Parameters
    ----------
    arm : FlexibleArm
        The design arm (its mesh gives the mode shapes).
    pose : (float, float)
        (phi, beta) in rad where the arm is linearised.
    sample_time : float
        In s (zero-order hold, current-form estimator).
    design_modes : int or (int, int)
        Clamped modes kept per link (at least 1).
    measured : sequence of str
        Encoders read by the estimator (``Sensors.encoders``); the law reads only these.
    weights : LQRWeights, optional
        Regulator weights (tip error, joint angles and rates, torque), as for
        :func:`flexctl.design_lqr`.
    sensors : Sensors, optional
        Noise and quantisation of the encoders (14-bit encoders with 1e-4 rad of noise by
        default); their covariance is the Kalman filter's measurement noise.
    Qn : float
        Process noise on every reduced coordinate's acceleration, (m/s^2)^2 s or
        (rad/s^2)^2 s.
    ltr : float, optional
        Loop-transfer recovery at the plant input: the intensity ``q`` in N m s^(1/2) of
        the fictitious torque noise (see the module docstring); none by default.

    Returns
    -------
    LTIController
        The law from the measured signals and the reference to the torques, with
        ``2 (2 + k1 + k2) + 2`` states (the reduced estimate and the torque held while the
        encoders are read).

    Raises
    ------
    ParameterError
        On bad arguments.
    DesignError
        When a Riccati equation has no stabilising solution.
    """
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    T = check_sample_time(sample_time)
    if T is None:
        raise ParameterError("design_lqg_reduced designs a sampled law: give sample_time")
    Qn = check_positive("Qn", Qn)
    if ltr is not None:
        ltr = check_positive("ltr", ltr)
    measured = tuple(measured)
    base = DEFAULT_SENSORS if sensors is None else sensors
    sensors = Sensors(encoders=measured, noise_std=base.noise_std,
                      quantization=base.quantization, seed=base.seed)
    reduced = ReducedArm(arm, design_modes)
    full = linearize(arm, *pose, outputs=tuple(dict.fromkeys((*DESIGN_OUTPUTS, *measured))))
    sys = reduced.project_linear(full)
    lqr = design_lqr_at_pose(sys, weights, sample_time=T)
    options = {}
    if ltr is not None:
        n = sys.nstates
        G0 = acceleration_noise(n)
        G = np.hstack((G0, np.asarray(sys.B)))
        w0 = G0.shape[1]
        Q = np.diag(np.concatenate((np.full(w0, Qn), np.full(2, ltr**2))))
        options = {"G": G}
        Qn = Q
    return design_lqg(sys, lqr.K, sensors=sensors, sample_time=T, Qn=Qn, **options).lti()
