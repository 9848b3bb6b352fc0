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

A sampled design is synthesised on the plant the law actually sees (:func:`sampled_plant`:
the zero-order hold, aliasing, ``gamma`` read while the last torque is held, optionally a
computation delay), mapped to the w-plane (:func:`from_tustin`); the controller mapped back
by Tustin closes exactly the sampled loop that was designed. ``W_3`` on the complementary
sensitivity (:attr:`HinfWeights.delay`) asks for tolerance of a delay.

The arm's rigid modes (double integrators) and undamped flexible modes lie on the
imaginary axis, where the H-infinity Riccati equations have no solution: the synthesis
plant is shifted by ``shift`` (``A - shift I``), a standard device. The controller is the
suboptimal one at ``relax`` times the optimal level (SLICOT ``sb10ad``), reduced by
balanced truncation when asked (unstable part kept), and checked on the true plant. Every
number that decides is in the returned :class:`HinfDesign`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from ..errors import DesignError, ParameterError, one_line
from ..model.arm import FlexibleArm
from ..model.linearization import linearize, operating_point
from ..model.parameters import check_positive
from ..sim.controllers import PD
from .analysis import analyze
from .lti import REFERENCE_ROWS, TORQUES, LTIController
from .state_feedback import rigid_feedforward_constants

__all__ = ["HinfWeights", "HinfDesign", "design_hinf", "collocated_pd", "require_slycot",
           "sampled_plant", "from_tustin", "residualize_fast", "HINF_FEEDFORWARDS"]

#: Feedforward options of :func:`design_hinf`: the rigid arm's inertia at the design pose on
#: the reference accelerations (a term of the state-space law), its computed torque along the
#: reference (``LTIController(feedforward="rigid")``), or none.
HINF_FEEDFORWARDS = ("rigid", "computed", "none")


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
    delay : float
        ``tau`` in s: a delay the loop must tolerate (0: none). Adds the weight
        ``W_3(s) = 2.1 tau s / (1 + tau s)`` on the complementary sensitivity ``T``, the
        standard bound on the multiplicative error ``|exp(-j omega tau) - 1|`` of a
        delay up to ``tau`` (a computation delay of d samples and the hold: about
        ``(d + 1/2) T``).
    """

    bandwidth: float = 2.0
    peak: float = 2.0
    low_frequency: float = 1e-3
    effort: float = 0.1
    rolloff: float = 20.0
    rolloff_gain: float = 100.0
    delay: float = 0.0

    def __post_init__(self) -> None:
        for name in ("bandwidth", "peak", "low_frequency", "effort", "rolloff", "rolloff_gain"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not np.isfinite(d) or d < 0:
            raise ParameterError(f"delay must be a finite number >= 0 in s; got {d!r}")
        object.__setattr__(self, "delay", float(d))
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

    def complementary(self, p: int) -> ct.StateSpace | None:
        """``W_3`` on ``p`` channels (None without a delay)."""
        if self.delay == 0.0:
            return None
        tau = self.delay
        return ct.append(*([ct.ss(ct.tf([2.1 * tau, 0.0], [tau, 1.0]))] * p))

    def to_dict(self) -> dict[str, float]:
        """JSON-ready parameters (Hz, s and plain numbers)."""
        return {k: float(getattr(self, k)) for k in ("bandwidth", "peak", "low_frequency",
                                                     "effort", "rolloff", "rolloff_gain",
                                                     "delay")}


@dataclass(frozen=True, eq=False)
class HinfDesign:
    """Result of :func:`design_hinf`.

    Attributes
    ----------
    controller : LTIController
        The sampled (or continuous) law on the measured signals and their references.
    gamma : float
        The level of the weighted closed loop the controller guarantees (``relax`` times
        the optimum; < 1 meets the weights).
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


def sampled_plant(G: ct.StateSpace, T: float, delay: int = 0) -> ct.StateSpace:
    """The plant a sampled law sees: zero-order hold, the sensors read before the new torque.

    ``x+ = Ad x + Bd u``; a measurement with torque feedthrough (``gamma``) is read while the
    last interval's torque is applied, ``y[k] = C x[k] + D u[k-1]``, so the sampled plant is
    strictly proper (with a state ``u[k-1]`` when ``D`` is not zero); ``delay`` samples of
    computation delay add as many torque states.

    Parameters
    ----------
    G : control.StateSpace
        Continuous, inputs the torques.
    T : float
        Sample time in s.
    delay : int
        Samples of computation delay.

    Returns
    -------
    control.StateSpace
        Discrete, ``dt = T``.
    """
    Gd = ct.c2d(ct.ss(G.A, G.B, G.C, np.zeros_like(np.asarray(G.D))), T, method="zoh")
    A, B, C = (np.asarray(M, dtype=float) for M in (Gd.A, Gd.B, Gd.C))
    D = np.asarray(G.D, dtype=float)
    n, m = B.shape
    p = C.shape[0]
    if np.any(D):  # y[k] = C x[k] + D u[k-1]
        A = np.block([[A, B], [np.zeros((m, n)), np.zeros((m, m))]])
        B = np.vstack((np.zeros((n, m)), np.eye(m)))
        C = np.hstack((C, D))
    for _ in range(int(delay)):  # the torque computed at k is applied from k + 1
        k = A.shape[0]
        A = np.block([[A, B], [np.zeros((m, k)), np.zeros((m, m))]])
        B = np.vstack((np.zeros((k, m)), np.eye(m)))
        C = np.hstack((C, np.zeros((p, m))))
    return ct.ss(A, B, C, np.zeros((p, m)), T)


def from_tustin(Gd: ct.StateSpace) -> ct.StateSpace:
    r"""The continuous system whose Tustin discretisation is ``Gd`` (the w-plane model).

    With ``a = 2 / T``: ``A = a (A_d + I)^{-1} (A_d - I)``, ``B = a (A_d + I)^{-1} B_d``,
    ``C = 2 C_d (A_d + I)^{-1}``, ``D = D_d - C_d (A_d + I)^{-1} B_d``, the inverse of
    :func:`control.c2d` with ``method="tustin"``. A controller designed for it and mapped back by
    Tustin closes exactly the loop that the continuous one closes on it.

    Raises
    ------
    DesignError
        When ``Gd`` has a pole at ``z = -1`` (no continuous counterpart).
    """
    T = float(Gd.dt)
    A, B, C, D = (np.asarray(M, dtype=float) for M in (Gd.A, Gd.B, Gd.C, Gd.D))
    n = A.shape[0]
    E = A + np.eye(n)
    if np.linalg.cond(E) > 1e12:
        raise DesignError("the sampled plant has a pole at z = -1: no w-plane model")
    Ei = np.linalg.inv(E)
    a = 2.0 / T
    return ct.ss(a * Ei @ (A - np.eye(n)), a * Ei @ B, 2.0 * C @ Ei, D - C @ Ei @ B)


def _mixsyn(G: ct.StateSpace, W1, W2, W3, relax: float) -> tuple[ct.StateSpace, float]:
    """Mixed-sensitivity controller (``u = -K y``) at ``relax`` times the optimal gamma.

    The optimal controller (what :func:`control.mixsyn` returns) tends to have a pole at a
    numerically infinite frequency; a slightly suboptimal one (SLICOT ``sb10ad``, job 4) is
    as good a design and well conditioned. Returns ``(K, gamma)``.
    """
    from slycot import sb10ad

    with warnings.catch_warnings():  # python-control's own use of its deprecated connect()
        warnings.filterwarnings("ignore", category=FutureWarning, module="control")
        P = ct.augw(G, W1, W2, W3)
    A, B, C, D = (np.asarray(M, dtype=float) for M in (P.A, P.B, P.C, P.D))
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    nmeas, ncon = G.noutputs, G.ninputs
    try:
        opt = sb10ad(n, m, p, ncon, nmeas, 1e100, A, B, C, D)
    except Exception as exc:  # SLICOT's failures carry their reason
        raise DesignError(f"H-infinity synthesis failed: {one_line(exc)}") from exc
    gopt = float(opt[0])
    level = relax
    while level > 1.0 and level < 4.0:
        # the bisection's optimum can sit a little below what the suboptimal formulas
        # accept numerically: raise the level until they do
        try:
            out = sb10ad(n, m, p, ncon, nmeas, level * gopt, A, B, C, D, job=4)
        except Exception:  # noqa: BLE001 - SLICOT: no controller at this level
            level *= 1.1
            continue
        Ak, Bk, Ck, Dk = out[1:5]
        return ct.ss(Ak, Bk, Ck, Dk), level * gopt
    Ak, Bk, Ck, Dk = opt[1:5]
    return ct.ss(Ak, Bk, Ck, Dk), gopt


def residualize_fast(K: ct.StateSpace, wmax: float) -> ct.StateSpace:
    """``K`` with its modes faster than ``wmax`` (rad/s) replaced by their static gain.

    The singular-perturbation approximation: with the states split (by an ordered real Schur
    form and a Sylvester equation) into slow ``x_s`` and fast ``x_f`` parts, the fast ones
    are set to their equilibrium ``x_f = -A_f^-1 B_f u``; exact at zero frequency, with an
    error of order ``omega / |lambda_f|`` at ``omega``. The central H-infinity controller
    often has a pole at a numerically infinite frequency (1e8 rad/s and more), which Tustin
    maps next to ``z = -1``: an undamped ringing at half the sample rate that is not part of
    the design.

    Parameters
    ----------
    K : control.StateSpace
        Continuous.
    wmax : float
        In rad/s.

    Returns
    -------
    control.StateSpace
    """
    import scipy.linalg as sla

    A, B, C, D = (np.asarray(M, dtype=float) for M in (K.A, K.B, K.C, K.D))
    n = A.shape[0]
    if n == 0:
        return K
    T_, Z, ns = sla.schur(A, output="real", sort=lambda re, im: np.hypot(re, im) <= wmax)
    if ns == n:
        return K
    A11, A12, A22 = T_[:ns, :ns], T_[:ns, ns:], T_[ns:, ns:]
    # [[I, X], [0, I]] block-diagonalises the Schur form when A11 X - X A22 = -A12
    X = sla.solve_sylvester(A11, -A22, -A12)
    Bz, Cz = Z.T @ B, C @ Z
    Bs, Bf = Bz[:ns] + X @ Bz[ns:], Bz[ns:]
    Cs = Cz[:, :ns]
    Cf = Cz[:, ns:] - Cs @ X
    if np.any(np.linalg.eigvals(A22).real >= 0):
        raise DesignError(f"the controller has unstable modes faster than {wmax:.3g} rad/s")
    return ct.ss(A11, Bs, Cs, D - Cf @ np.linalg.solve(A22, Bf))


def rigid_inertia(arm: FlexibleArm, pose: tuple[float, float]) -> np.ndarray:
    r"""The rigid arm's torques per joint acceleration at ``pose``, shape (2, 2), kg m^2.

    From :func:`flexctl.design.lqr.rigid_feedforward_constants` at rest (the rate terms are
    quadratic), with ``d = beta - phi``:
    ``tau_2 = a cos d phi'' + I_2 beta''``,
    ``tau_1 = (I_1 + a cos d) phi'' + (I_2 + a cos d) beta''``.
    """
    k = rigid_feedforward_constants(arm)
    c = k["a"] * np.cos(pose[1] - pose[0])
    return np.array([[k["I1"] + c, k["I2"] + c], [c, k["I2"]]])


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
    discretization: str = "w-plane",
    plant_delay: int = 0,
    relax: float = 1.1,
    feedforward: str = "computed",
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
    discretization : {"w-plane", "tustin"}
        A sampled design: ``"w-plane"`` (the default) synthesises on the sampled plant
        (:func:`sampled_plant`: the hold, aliasing and the sensors' timing exactly), mapped
        to the w-plane (:func:`from_tustin`), and maps the controller back by Tustin, so
        the sampled loop is the one designed; ``"tustin"`` designs on the continuous plant
        and discretises the controller (an approximation that degrades as the flexible
        modes approach the Nyquist frequency).
    plant_delay : int
        Samples of computation delay in the w-plane design plant (0 or more).
    relax : float
        The controller is the suboptimal one at ``relax`` times the optimal gamma (>= 1;
        1: the optimal one, which tends to have a pole at infinite frequency).
    feedforward : {"computed", "rigid", "none"}
        ``"rigid"``: the law also reads the reference accelerations ``ddphi_ref``,
        ``ddbeta_ref`` and adds the rigid arm's torque for them at ``pose``
        (:func:`rigid_inertia`: a linear term of the state-space law);
        ``"computed"``: the law adds the rigid arm's computed torque along the reference
        (its inertia at the reference pose, Coriolis and centrifugal terms:
        ``LTIController(feedforward="rigid")``, the LQR's feedforward), so the feedback
        only corrects what the rigid model misses. Neither enters the loop (stability
        and margins are the feedback's). ``"computed"`` by default, as in
        :func:`~flexctl.design_robust`, ``flexctl design robust`` and the demo: on the demo's
        1 s quintic beta's overshoot is 0.1 to 0.6 times the inertia term's
        (benchmarks/hinf_feedforward.py).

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
    relax = check_positive("relax", relax)
    if relax < 1.0:
        raise ParameterError(f"relax must be >= 1; got {relax!r}")
    T = None if sample_time is None else check_positive("sample_time", sample_time)
    if feedforward not in HINF_FEEDFORWARDS:
        raise ParameterError(f"feedforward must be one of {HINF_FEEDFORWARDS}; got "
                             f"{feedforward!r}")
    if discretization not in ("w-plane", "tustin"):
        raise ParameterError(f"discretization must be 'w-plane' or 'tustin'; got "
                             f"{discretization!r}")
    if isinstance(plant_delay, bool) or not isinstance(plant_delay, (int, np.integer)) \
            or plant_delay < 0:
        raise ParameterError(f"plant_delay must be an integer >= 0; got {plant_delay!r}")
    if plant_delay and (T is None or discretization != "w-plane"):
        raise ParameterError("plant_delay needs a sampled w-plane design")
    G = linearize(arm, *pose, outputs=measured)
    wplane = T is not None and discretization == "w-plane"
    Gdes = from_tustin(sampled_plant(G, T, plant_delay)) if wplane else G
    n = Gdes.nstates
    Gs = ct.ss(np.asarray(Gdes.A) - shift * np.eye(n), Gdes.B, Gdes.C, Gdes.D)
    W1, W2 = weights.systems(len(measured), 2)
    K, gamma = _mixsyn(Gs, W1, W2, weights.complementary(len(measured)), relax)
    full = K.nstates
    # a pole a thousand times beyond the plant's fastest (or the w-plane's 2/T) is at
    # infinity for the loop: its static gain is kept (residualize_fast)
    fastest = max(np.abs(np.linalg.eigvals(np.asarray(Gdes.A))).max(),
                  2.0 / T if wplane else 0.0, 1.0)
    K = residualize_fast(K, 1e3 * fastest)
    Kr = _reduce(K, order)
    Kd = Kr if T is None else ct.c2d(Kr, T, method="tustin")
    A, B, C, D = (np.asarray(M, dtype=float) for M in (Kd.A, Kd.B, Kd.C, Kd.D))
    # u = K (r - y): the law's inputs are the measured signals and their references
    Bl, Dl, inputs = np.hstack((-B, B)), np.hstack((-D, D)), list(measured) + refs
    if feedforward == "rigid":  # plus the rigid arm's torque for the reference acceleration
        Bl = np.hstack((Bl, np.zeros((B.shape[0], 2))))
        Dl = np.hstack((Dl, rigid_inertia(arm, pose)))
        inputs += ["ddphi_ref", "ddbeta_ref"]
    law = ct.ss(A, Bl, C, Dl, dt=0 if T is None else T, inputs=inputs, outputs=list(TORQUES))
    op = operating_point(G)
    y0 = np.asarray(op.y0, dtype=float) if op.y0 is not None else np.zeros(2)
    r0 = y0 if feedforward != "rigid" else np.concatenate((y0, np.zeros(2)))  # at rest
    ctrl = LTIController(law, y0=y0, r0=r0, u0=op.u0, torque_limit=torque_limit,
                         pose=tuple(float(p) for p in pose), name="hinf",
                         feedforward="rigid" if feedforward == "computed" else "none")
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
