r"""H-infinity mixed-sensitivity synthesis from the hub encoders, as one law on named signals.

:func:`design_hinf` shapes the loop from the joint torques to the measured signals
(``phi``, ``gamma`` by default) with three frequency weights per channel, solves the
mixed-sensitivity problem with python-control's :func:`control.mixsyn` (SLICOT, the
``flexctl[robust]`` extra) and returns an :class:`~flexctl.LTIController` that runs on any
arm providing those signals:

.. math::

    \min_K \left\| \begin{bmatrix} W_1 S \\ W_2 K S \end{bmatrix} \right\|_\infty, \qquad
    W_1(s) = \frac{s / M + \omega_b}{s + \omega_b A}, \qquad
    W_2(s) = k_u \frac{1 + s / \omega_r}{1 + s / (c\, \omega_r)},

``S = (I + G K)^{-1}``. ``W_1`` asks for tracking below the bandwidth ``omega_b`` (``|S|``
below ``A`` at low frequency, its peak below ``M``); ``W_2`` bounds the control effort and,
rising by ``c`` above the roll-off ``omega_r``, makes the controller's gain fall off where
the model is least trusted (the high flexible modes, what a coarse mesh places wrongly).

The arm's rigid modes (double integrators) and undamped flexible modes lie on the
imaginary axis, where the H-infinity Riccati equations have no solution: the synthesis
plant is shifted by ``shift`` (``A - shift I``), a standard device; the controller is then
checked on the true plant, reduced by balanced truncation (unstable part kept),
discretised (Tustin) and checked again. Every number that decides is in the returned
:class:`HinfDesign`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from ..errors import DesignError, ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize, operating_point
from ..model.parameters import check_positive
from ..sim.controllers import PD
from .analysis import analyze
from .lti import REFERENCE_ROWS, TORQUES, LTIController

__all__ = ["HinfWeights", "HinfDesign", "design_hinf", "collocated_pd", "require_slycot"]


def require_slycot(what: str) -> None:
    """Raise a one-line error naming the extra when SLICOT (slycot) is missing."""
    try:
        import slycot  # noqa: F401
    except ImportError as exc:
        raise DesignError(f"{what} needs slycot (SLICOT): pip install 'flexctl[robust]'") \
            from exc


@dataclass(frozen=True)
class HinfWeights:
    """The mixed-sensitivity weights' parameters (the same on every channel).

    Parameters
    ----------
    bandwidth : float
        ``omega_b / 2 pi`` in Hz: where ``|S|`` reaches 1.
    peak : float
        ``M``: the bound on ``|S|`` (> 1; 2 is 6 dB).
    low_frequency : float
        ``A``: the bound on ``|S|`` at low frequency (tracking error per unit reference).
    effort : float
        ``k_u``: the weight on ``K S`` below the roll-off, in (N m/rad)^-1.
    rolloff : float
        ``omega_r / 2 pi`` in Hz, where the weight on ``K S`` starts rising.
    rolloff_gain : float
        ``c``: how far it rises (the controller's gain falls by about as much).
    """

    bandwidth: float = 2.0
    peak: float = 2.0
    low_frequency: float = 1e-3
    effort: float = 0.1
    rolloff: float = 20.0
    rolloff_gain: float = 100.0

    def __post_init__(self) -> None:
        for name in ("bandwidth", "peak", "low_frequency", "effort", "rolloff", "rolloff_gain"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        if self.peak <= 1.0:
            raise ParameterError(f"peak must be > 1; got {self.peak!r}")
        if self.low_frequency >= 1.0:
            raise ParameterError(f"low_frequency must be < 1; got {self.low_frequency!r}")
        if self.rolloff_gain < 1.0:
            raise ParameterError(f"rolloff_gain must be >= 1; got {self.rolloff_gain!r}")

    def systems(self, p: int, m: int) -> tuple[ct.StateSpace, ct.StateSpace]:
        """``(W_1, W_2)`` as diagonal state-space systems of ``p`` and ``m`` channels."""
        wb, wr = 2 * np.pi * self.bandwidth, 2 * np.pi * self.rolloff
        w1 = ct.ss(ct.tf([1.0 / self.peak, wb], [1.0, wb * self.low_frequency]))
        c, k = self.rolloff_gain, self.effort
        w2 = ct.ss(ct.tf([k / wr, k], [1.0 / (c * wr), 1.0]))
        return ct.append(*([w1] * p)), ct.append(*([w2] * m))

    def to_dict(self) -> dict[str, float]:
        """JSON-ready parameters (Hz and plain numbers)."""
        return {k: float(getattr(self, k)) for k in ("bandwidth", "peak", "low_frequency",
                                                     "effort", "rolloff", "rolloff_gain")}


@dataclass(frozen=True, eq=False)
class HinfDesign:
    """Result of :func:`design_hinf`.

    Attributes
    ----------
    controller : LTIController
        The sampled (or continuous) law on the measured signals and their references.
    gamma : float
        The achieved H-infinity norm of the weighted closed loop (< 1 meets the weights).
    full_order, order : int
        States of the synthesised controller and of the (reduced) law.
    weights : HinfWeights
    continuous : control.StateSpace
        The synthesised continuous controller, ``u = K (r - y)``.
    nominal_stable : bool
        The reduced sampled law closes a stable loop on the design arm at the pose.
    """

    controller: LTIController
    gamma: float
    full_order: int
    order: int
    weights: HinfWeights
    continuous: ct.StateSpace
    nominal_stable: bool

    def __repr__(self) -> str:
        return (f"HinfDesign(gamma={self.gamma:.3g}, order {self.order} of {self.full_order}, "
                f"{'stable' if self.nominal_stable else 'NOT stable'} at the design pose)")


def _reduce(K: ct.StateSpace, order: int | None) -> ct.StateSpace:
    """Balanced truncation to ``order`` states (the unstable part kept, by SLICOT)."""
    if order is None or order >= K.nstates:
        return K
    try:
        return ct.balred(K, order)
    except Exception as exc:  # SLICOT reports an order below the unstable part this way
        raise DesignError(f"cannot reduce the H-infinity controller to {order} states: "
                          f"{exc}") from exc


def design_hinf(
    arm: FlexibleArm,
    pose: tuple[float, float] = (0.0, 0.0),
    *,
    sample_time: float | None,
    measured: tuple[str, ...] = ("phi", "gamma"),
    weights: HinfWeights | dict[str, Any] | None = None,
    order: int | None = None,
    shift: float = 0.5,
    torque_limit: float | tuple[float, float] | None = None,
) -> HinfDesign:
    r"""H-infinity mixed-sensitivity controller from the measured signals to the torques.

    Parameters
    ----------
    arm : FlexibleArm
        The design arm (its mesh is the design model).
    pose : (float, float)
        (phi, beta) in rad where the arm is linearised.
    sample_time : float or None
        Sample time in s of the law (Tustin discretisation of the synthesised controller);
        ``None`` keeps it continuous.
    measured : tuple of str
        Two measured signals, one per joint (tracking ``phi_ref`` for ``phi``,
        ``gamma_ref`` for ``gamma``, ``beta_ref`` for ``beta``).
    weights : HinfWeights or dict, optional
        The weights' parameters; defaults of :class:`HinfWeights`.
    order : int, optional
        Reduce the controller to this many states (balanced truncation) before it is
        discretised; the full order by default.
    shift : float
        In 1/s: the synthesis plant is ``A - shift I`` (see the module doc), > 0.
    torque_limit : float or (float, float), optional
        The law's own output limit in N m.

    Returns
    -------
    HinfDesign

    Raises
    ------
    DesignError
        Without slycot, or when the synthesis finds no controller.

    Examples
    --------
    >>> import flexctl
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> d = flexctl.design_hinf(arm, (0.3, 0.2), sample_time=2e-3)  # doctest: +SKIP
    >>> d.controller.measured  # doctest: +SKIP
    ('phi', 'gamma')
    """
    require_slycot("design_hinf")
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    measured = tuple(measured)
    refs = []
    for s in measured:
        ref = f"{s}_ref"
        if ref not in REFERENCE_ROWS:
            raise ParameterError(f"measured signal {s!r} has no reference; measure two of phi, "
                                 f"beta, gamma (one per joint)")
        refs.append(ref)
    if len(measured) != 2:
        raise ParameterError(f"measured must name two signals (one per joint); got {measured}")
    if isinstance(weights, dict):
        weights = HinfWeights(**weights)
    weights = HinfWeights() if weights is None else weights
    if not isinstance(weights, HinfWeights):
        raise ParameterError(f"weights must be HinfWeights or a dict; got "
                             f"{type(weights).__name__}")
    shift = check_positive("shift", shift)
    T = None if sample_time is None else check_positive("sample_time", sample_time)
    G = linearize(arm, *pose, outputs=measured)
    n = G.nstates
    Gs = ct.ss(np.asarray(G.A) - shift * np.eye(n), G.B, G.C, G.D)
    W1, W2 = weights.systems(len(measured), 2)
    try:
        with warnings.catch_warnings():  # python-control's own use of its deprecated connect()
            warnings.filterwarnings("ignore", category=FutureWarning, module="control")
            K, _, info = ct.mixsyn(Gs, W1, W2, None)
    except Exception as exc:  # SLICOT's failures carry their reason
        raise DesignError(f"H-infinity synthesis failed: {exc}") from exc
    gamma = float(info[0])
    full = K.nstates
    Kr = _reduce(K, order)
    Kd = Kr if T is None else ct.c2d(Kr, T, method="tustin")
    A, B, C, D = (np.asarray(M, dtype=float) for M in (Kd.A, Kd.B, Kd.C, Kd.D))
    # u = K (r - y): the law's inputs are the measured signals and their references
    law = ct.ss(A, np.hstack((-B, B)), C, np.hstack((-D, D)), dt=0 if T is None else T,
                inputs=list(measured) + refs, outputs=list(TORQUES))
    op = operating_point(G)
    y0 = np.asarray(op.y0, dtype=float) if op.y0 is not None else np.zeros(2)
    ctrl = LTIController(law, y0=y0, r0=y0, u0=op.u0, torque_limit=torque_limit,
                         pose=tuple(float(p) for p in pose), name="hinf")
    stable = bool(analyze(arm, ctrl, pose=pose).stable)
    return HinfDesign(controller=ctrl, gamma=gamma, full_order=full, order=Kd.nstates,
                      weights=weights, continuous=K, nominal_stable=stable)


def collocated_pd(
    arm: FlexibleArm,
    pose: tuple[float, float] = (0.0, 0.0),
    *,
    sample_time: float,
    bandwidth: float = 1.0,
    damping: float = 0.7,
    derivative_filter: float = 20.0,
) -> LTIController:
    r"""A sampled joint PD on the motor encoders with a filtered derivative, as one law.

    Joint 1 feeds back the hub angle ``phi``, joint 2 the motor angle ``gamma``: each torque
    and its sensor are collocated, so in continuous time the loop only adds springs and
    dampers to the motors and cannot destabilise a link mode. Per joint, with
    ``e = y - y_ref`` and ``a = exp(-2 pi f_d T)``,

    .. math:: d[k] = a\, d[k-1] + (1 - a) \frac{e[k] - e[k-1]}{T}, \qquad
              \tau = -k_p e[k] - k_d d[k],

    ``k_p = I omega^2``, ``k_d = 2 zeta omega I`` on the joint's rigid inertia ``I`` at
    ``pose`` (:meth:`flexctl.PD.from_rigid_spec`).

    Parameters
    ----------
    arm : FlexibleArm
    pose : (float, float)
        (phi, beta) in rad where the inertias are taken.
    sample_time : float
        In s.
    bandwidth : float
        ``omega / 2 pi`` in Hz.
    damping : float
        ``zeta``.
    derivative_filter : float
        ``f_d`` in Hz, below the Nyquist frequency.

    Returns
    -------
    LTIController
        Four states (the last error and the filtered derivative per joint), inputs
        ``phi, gamma, phi_ref, gamma_ref``.
    """
    T = check_positive("sample_time", sample_time)
    fd = check_positive("derivative_filter", derivative_filter)
    if fd >= 0.5 / T:
        raise ParameterError(f"derivative_filter {fd:g} Hz must be below the Nyquist frequency "
                             f"{0.5 / T:g} Hz")
    pd = PD.from_rigid_spec(arm, 2 * np.pi * check_positive("bandwidth", bandwidth),
                            check_positive("damping", damping), pose=pose, joint2="motor")
    a = np.exp(-2 * np.pi * fd * T)
    g = (1 - a) / T
    A, B = np.zeros((4, 4)), np.zeros((4, 4))
    C, D = np.zeros((2, 4)), np.zeros((2, 4))
    for j in range(2):  # states (e_prev, d) of joint j; inputs (y_1, y_2, ref_1, ref_2)
        ie, idd = 2 * j, 2 * j + 1
        B[ie, j], B[ie, 2 + j] = 1.0, -1.0                       # e_prev+ = e
        A[idd, idd], A[idd, ie] = a, -g                          # d = a d + g (e - e_prev)
        B[idd, j], B[idd, 2 + j] = g, -g
        kp, kd = pd.kp[j], pd.kd[j]
        C[j, idd], C[j, ie] = -kd * a, kd * g                    # tau = -kp e - kd d
        D[j, j], D[j, 2 + j] = -kp - kd * g, kp + kd * g
    sys = ct.ss(A, B, C, D, dt=T, inputs=["phi", "gamma", "phi_ref", "gamma_ref"],
                outputs=list(TORQUES))
    op = operating_point(linearize(arm, *pose, outputs=("phi", "gamma")))
    y0 = np.asarray(op.y0, dtype=float)
    # e_prev = 0 at the start: the arm starts on its reference
    return LTIController(sys, y0=y0, r0=y0, u0=op.u0, pose=tuple(float(p) for p in pose),
                         name="collocated_pd")
