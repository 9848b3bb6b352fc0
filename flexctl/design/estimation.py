r"""filterpy state estimators of the flexible arm, run on sampled encoder readings.

The only module of flexctl that imports filterpy. The gains, the noise
discretisation and the sensor model come from :mod:`flexctl.observers`:

- :func:`linear_kalman_filter`: ``KalmanFilter`` on the ZOH-discretised
  linear model, in deviations from the operating point;
- :func:`nonlinear_filter`: :class:`ArmUnscentedKalmanFilter` (filterpy's
  ``UnscentedKalmanFilter``, ``kind="ukf"``) or :class:`ArmExtendedKalmanFilter`
  (filterpy's ``ExtendedKalmanFilter``, ``kind="ekf"``) on the nonlinear arm,
  absolute states. By default (``backend="compiled"``) the sigma points, the
  estimate and the EKF's Jacobian move in compiled code
  (:class:`flexctl.sim.propagation.ArmFlow`), the UKF's transform and update are
  compiled (:mod:`flexctl.design.filter_kernels`) and filterpy does the EKF's
  algebra; ``backend="python"`` is the NumPy reference, one call of
  ``arm.dynamics`` at a time (see :func:`nonlinear_filter` for how closely they agree);
- :func:`estimate` runs any of them, or a :class:`flexctl.design.lqg.LinearObserver`,
  over a simulated trajectory and reports the tip-deflection error
  (:class:`EstimationResult`).
"""

from __future__ import annotations

from copy import deepcopy
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import control as ct
import numpy as np
import scipy.linalg
from filterpy.kalman import (
    ExtendedKalmanFilter,
    KalmanFilter,
    MerweScaledSigmaPoints,
    UnscentedKalmanFilter,
)

from ..errors import ParameterError
from ..model.linearization import linearize_numeric, output_matrices
from ..model.parameters import check_positive
from .observers import (
    acceleration_noise,
    covariance_matrix,
    equilibrium_point,
    finite_vector,
    kalman_gain,
    select_outputs,
    van_loan,
)
from .sensors import Sensors, measurement_function

if TYPE_CHECKING:  # pragma: no cover
    from ..model.arm import FlexibleArm
    from ..sim.results import SimulationResult

__all__ = [
    "UKF_ALPHA",
    "UKF_BETA",
    "UKF_KAPPA",
    "linear_kalman_filter",
    "NONLINEAR_KINDS",
    "FILTER_BACKENDS",
    "ArmExtendedKalmanFilter",
    "ArmUnscentedKalmanFilter",
    "nonlinear_filter",
    "EstimationResult",
    "estimate",
]


#: Default sigma-point spread of the UKF. With :data:`UKF_KAPPA` = 0 the scaling
#: ``lambda = alpha^2 (n + kappa) - n`` is 0 for every state dimension n, so the weights are
#: ``Wm0 = 0``, ``Wc0 = 1 - alpha^2 + beta = 2`` and ``Wi = 1 / (2 n)``: none negative, and
#: the predicted covariance is a non-negative sum of outer products plus Q, positive
#: definite whenever Q is. The sigma points lie at +- sqrt(n) standard deviations. The
#: common alpha = 1e-3 or 0.1 with kappa = 0 give ``Wm0 = 1 - 1 / alpha^2`` (-99 at 0.1)
#: and ``Wc0`` about as negative, and kappa = 3 - n gives ``Wm0 = (3 - n) / 3`` (-5.7 at
#: n = 20, -66 at n = 200): both can make the predicted covariance indefinite.
UKF_ALPHA = 1.0
#: Default prior-knowledge weight of the UKF (2 is optimal for Gaussian states).
UKF_BETA = 2.0
#: Default secondary scaling of the UKF (see :data:`UKF_ALPHA`).
UKF_KAPPA = 0.0


# ------------------------------------------------------------------ filterpy
def linear_kalman_filter(
    sys: ct.StateSpace,
    Qn: np.ndarray,
    Rn: np.ndarray,
    sample_time: float,
    *,
    G: np.ndarray | None = None,
    x_hat0: np.ndarray | None = None,
    P0: np.ndarray | None = None,
) -> KalmanFilter:
    """A filterpy ``KalmanFilter`` on the ZOH-discretised linear model.

    ``F, B`` are the ZOH model, ``Q`` the Van Loan process-noise covariance of
    ``Qn`` (:func:`kalman_gain` conventions), ``H = C``, ``R = Rn``. The filter
    works in deviations from the operating point: feed it ``u = tau - u0`` and
    ``z = y - y0 - D (tau - u0)``; its ``x`` is ``xhat - x0`` (:func:`estimate`
    does this). After many steps its gain ``K`` is the filter gain
    :attr:`KalmanGain.M`, not the predictor gain of ``control.dlqe``.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous model with the measured outputs only.
    Qn, Rn : ndarray
        Process-noise spectral density and per-sample measurement covariance.
    sample_time : float
        In s.
    G : ndarray, optional
        Process-noise input matrix (``[0; I]`` by default).
    x_hat0 : ndarray, shape (n_x,), optional
        Initial estimate (absolute); the operating point by default.
    P0 : ndarray, shape (n_x, n_x), optional
        Initial covariance; the steady-state a-priori covariance by default.
    """
    kg = kalman_gain(sys, Qn, Rn, sample_time=sample_time, G=G)
    n, p = sys.nstates, sys.noutputs
    x0 = equilibrium_point(sys)[0]
    kf = KalmanFilter(dim_x=n, dim_z=p, dim_u=sys.ninputs)
    kf.F, kf.B, kf.H = kg.Ad.copy(), kg.Bd.copy(), np.asarray(sys.C, float).copy()
    kf.Q, kf.R = kg.Qd.copy(), covariance_matrix("Rn", Rn, p)
    kf.x = np.zeros(n) if x_hat0 is None else finite_vector("x_hat0", x_hat0, n) - x0
    kf.P = kg.P.copy() if P0 is None else covariance_matrix("P0", P0, n)
    return kf


def _rk4(arm: FlexibleArm, x: np.ndarray, tau: np.ndarray, dt: float, steps: int) -> np.ndarray:
    h = dt / steps
    for _ in range(steps):
        k1 = arm.dynamics(0.0, x, tau)
        k2 = arm.dynamics(0.0, x + 0.5 * h * k1, tau)
        k3 = arm.dynamics(0.0, x + 0.5 * h * k2, tau)
        k4 = arm.dynamics(0.0, x + h * k3, tau)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


#: Kinds of :func:`nonlinear_filter`.
NONLINEAR_KINDS = ("ukf", "ekf")
#: Backends of :func:`nonlinear_filter`: compiled propagation (the default) or the NumPy
#: reference, one call of ``arm.dynamics`` at a time.
FILTER_BACKENDS = ("compiled", "python")
# Outputs whose Jacobian does not depend on the state (indices, or the constant b2 . q of gamma)
_STATE_FREE_OUTPUTS = frozenset({"gamma", "dgamma", "theta2", "dtheta2", "joint2_deflection"})


def _flow(arm: FlexibleArm, sample_time: float, substeps: int, backend: str):
    """The compiled one-sample flow, or None for the NumPy reference."""
    if backend == "python":
        return None
    from ..sim.propagation import ArmFlow  # numba only when the compiled path is used

    return ArmFlow(arm, sample_time, substeps)


class ArmExtendedKalmanFilter(ExtendedKalmanFilter):
    r"""filterpy's ``ExtendedKalmanFilter`` on the nonlinear arm.

    Built by :func:`nonlinear_filter` with ``kind="ekf"``; call
    ``predict(tau=tau)`` and ``update(z, tau=tau)`` as with the UKF. The
    state is absolute. Each prediction linearises the continuous dynamics
    about the current estimate and held torque by central differences
    (those of :func:`flexctl.model.linearization.linearize_numeric`), ``A = df/dx``,
    and takes the exact discrete Jacobian of that linear model over the sample,

    .. math:: F = e^{A T}, \qquad
              Q = \int_0^T e^{A s} G Q_n G^T e^{A^T s}\, ds \ \text{(Van Loan)}

    (``Q`` fixed instead when the filter was given a per-sample ``Q``), while
    the state itself is integrated on the nonlinear model (RK4). The encoder
    outputs are linear in the state, so the measurement Jacobian ``H`` is
    :func:`flexctl.model.linearization.output_matrices`' ``C`` (``gamma``'s ``tau2``
    term enters the predicted measurement only).

    Parameters
    ----------
    arm : FlexibleArm
    outputs : tuple of str
        Measured outputs (``Sensors.outputs``).
    sample_time : float
        In s.
    substeps : int
        RK4 steps per sample.
    Q : ndarray, shape (n_x, n_x), or None
        Fixed per-sample process-noise covariance.
    Qn : ndarray, shape (w, w), or None
        Spectral density of the process noise, discretised at every step.
    G : ndarray, shape (n_x, w)
        Process-noise input matrix.
    backend : {"compiled", "python"}
        ``"compiled"``: the Jacobian and the RK4 step in compiled code
        (:class:`flexctl.sim.propagation.ArmFlow`), ``H`` built once when it does
        not depend on the state; ``"python"``: the NumPy reference
        (``linearize_numeric`` and ``arm.dynamics``). The integrated state agrees to
        rounding; ``A`` to the rounding of its central differences (steps of 1e-6),
        about 1e-10 of its largest entry, which moves the estimates by about 1e-7 of
        their peaks.
    """

    def __init__(self, arm: FlexibleArm, outputs: tuple[str, ...], sample_time: float,
                 substeps: int, Q: np.ndarray | None, Qn: np.ndarray | None,
                 G: np.ndarray, backend: str = "compiled") -> None:
        super().__init__(dim_x=arm.n_x, dim_z=len(outputs), dim_u=2)
        self.arm, self.outputs, self.sample_time = arm, tuple(outputs), float(sample_time)
        self.substeps, self.Qn, self.G, self.backend = int(substeps), Qn, G, backend
        if Q is not None:
            self.Q = Q
        self._hx = measurement_function(arm, self.outputs)
        self._flow = _flow(arm, self.sample_time, self.substeps, backend)
        self._H = None
        if self._flow is not None and all(o in arm.state_names or o in _STATE_FREE_OUTPUTS
                                          for o in self.outputs):
            self._H = output_matrices(arm, 0.0, 0.0, self.outputs)[0]

    def predict_x(self, u: np.ndarray = (0.0, 0.0)) -> None:
        """Jacobian ``F`` (and ``Q``) about the estimate, then ``x = f(x, tau)`` over a sample."""
        tau = np.asarray(u, dtype=float)
        T = self.sample_time
        if self._flow is None:
            A = np.asarray(linearize_numeric(self.arm, self.x, tau, outputs=("phi",)).A, float)
        else:
            A = self._flow.jacobian(self.x, tau)  # A = df/dx, the same central differences
        if self.Qn is None:
            self.F = scipy.linalg.expm(A * T)  # F = e^{A T}
        else:
            # F = e^{A T},  Q = int_0^T e^{As} G Qn G' e^{A's} ds
            self.F, self.Q = van_loan(A, self.G, self.Qn, T)
        # x[k+1|k] = x[k|k] + int f dt
        if self._flow is None:
            self.x = _rk4(self.arm, self.x, tau, T, self.substeps)
        else:
            self.x = self._flow.propagate(self.x, tau)

    def predict(self, tau: np.ndarray = (0.0, 0.0)) -> None:  # type: ignore[override]
        """Time update with the torque ``tau`` (N m, shape (2,)) held over the sample."""
        super().predict(u=tau)  # P[k+1|k] = F P[k|k] F' + Q
        self.P = 0.5 * (self.P + self.P.T)
        self.P_prior = self.P.copy()

    def update(self, z: np.ndarray, tau: np.ndarray = (0.0, 0.0)) -> None:  # type: ignore[override]
        """Measurement update with the encoder readings ``z`` (shape (p,)) taken under ``tau``."""
        tau = np.asarray(tau, dtype=float)
        x = self.x
        H = self._H
        if H is None:
            H = output_matrices(self.arm, x[self.arm.i_phi], x[self.arm.i_beta], self.outputs)[0]
        # K = P H' (H P H' + R)^-1;  x = x + K (z - h(x, tau));  P = (I-KH)P(I-KH)' + KRK'
        super().update(np.asarray(z, dtype=float), HJacobian=lambda _x: H,
                       Hx=lambda xs: np.asarray(self._hx(xs, tau), dtype=float))


class ArmUnscentedKalmanFilter(UnscentedKalmanFilter):
    """filterpy's ``UnscentedKalmanFilter`` on the nonlinear arm.

    Built by :func:`nonlinear_filter` with ``kind="ukf"``; call
    ``predict(tau=tau)`` and ``update(z, tau=tau)``. ``fx`` integrates one
    sigma point over a sample (RK4, torque held) and ``hx`` is the encoder
    output function, as filterpy expects.

    With ``backend="compiled"`` a prediction is one compiled call
    (:func:`flexctl.design.filter_kernels.ukf_predict`: the sigma points, all
    ``2 n_x + 1`` of them integrated together, the unscented transform and the
    redrawn sigma points) and an update is one vectorised call of the output
    function and one compiled call (:func:`~flexctl.design.filter_kernels.ukf_update`);
    they are filterpy's equations in filterpy's order and leave the same
    attributes (``x``, ``P``, ``x_prior``, ``P_prior``, ``x_post``, ``P_post``,
    ``sigmas_f``, ``sigmas_h``, ``K``, ``S``, ``SI``, ``y``, ``z``), equal to
    rounding. ``backend="python"``, or passing ``fx=``, ``hx=`` or ``UT=``, or
    replacing filterpy's mean, residual or square-root functions, runs filterpy's
    own ``predict`` and ``update`` on the Python ``fx`` and ``hx``: the reference.

    Parameters
    ----------
    arm : FlexibleArm
    outputs : tuple of str
        Measured outputs (``Sensors.outputs``).
    sample_time : float
        In s.
    substeps : int
        RK4 steps per sample.
    points : filterpy.kalman.MerweScaledSigmaPoints
        Sigma points of dimension ``arm.n_x``.
    backend : {"compiled", "python"}
    """

    def __init__(self, arm: FlexibleArm, outputs: tuple[str, ...], sample_time: float,
                 substeps: int, points: MerweScaledSigmaPoints,
                 backend: str = "compiled") -> None:
        hx_fn = measurement_function(arm, tuple(outputs))

        def fx(x, dt, tau=(0.0, 0.0)):
            return _rk4(arm, x, np.asarray(tau, float), dt, int(substeps))

        def hx(x, tau=(0.0, 0.0)):
            return np.asarray(hx_fn(x, np.asarray(tau, float)), dtype=float)

        super().__init__(dim_x=arm.n_x, dim_z=len(outputs), dt=sample_time, hx=hx, fx=fx,
                         points=points)
        self.arm, self.outputs, self.substeps, self.backend = (arm, tuple(outputs),
                                                               int(substeps), backend)
        self._hx_batch = hx_fn
        self._flow = _flow(arm, float(sample_time), int(substeps), backend)

    def _compiled(self) -> bool:
        """True if the compiled steps are filterpy's: the default functions throughout."""
        pts = self.points_fn
        return (self._flow is not None and isinstance(pts, MerweScaledSigmaPoints)
                and pts.sqrt is scipy.linalg.cholesky and pts.subtract is np.subtract
                and self.x_mean is None and self.z_mean is None
                and self.residual_x is np.subtract and self.residual_z is np.subtract
                and self.state_add is np.add)

    def predict(self, dt=None, UT=None, fx=None, **fx_args) -> None:
        """Time update with the torque ``tau`` (N m, shape (2,), in ``fx_args``) held."""
        if UT is not None or fx is not None or not self._compiled():
            return super().predict(dt=dt, UT=UT, fx=fx, **fx_args)
        from .filter_kernels import ukf_predict

        dt = self._dt if dt is None else check_positive("dt", dt)
        tau = np.ascontiguousarray(fx_args.get("tau", (0.0, 0.0)), dtype=float)
        n, pts = self._dim_x, self.points_fn
        scale = pts.alpha**2 * (n + pts.kappa) - n + n  # lambda + n, as filterpy
        # x-, P- = UT(f(chi_i)), Q;  sigmas_f = chi(x-, P-)
        self.x, self.P, self.sigmas_f = ukf_predict(
            *self._flow._packed, _f64(self.x), _f64(self.P), _f64(self.Q), _f64(self.Wm),
            _f64(self.Wc), float(scale), tau, dt / self.substeps, self.substeps)
        self.x_prior = np.copy(self.x)
        self.P_prior = np.copy(self.P)
        return None

    def update(self, z, R=None, UT=None, hx=None, **hx_args) -> None:
        """Measurement update with ``z`` (shape (p,)) taken under ``tau`` (in ``hx_args``)."""
        if z is None or UT is not None or hx is not None or not self._compiled():
            return super().update(z, R=R, UT=UT, hx=hx, **hx_args)
        from .filter_kernels import ukf_update

        R = self.R if R is None else (np.eye(self._dim_z) * R if np.isscalar(R) else R)
        tau = np.asarray(hx_args.get("tau", (0.0, 0.0)), dtype=float)
        # Z_i = h(chi_i, tau) for every sigma point in one call
        self.sigmas_h = _f64(np.atleast_2d(self._hx_batch(self.sigmas_f, tau)))
        zf = _f64(np.ravel(z))
        # K = Pxz S^-1;  x = x + K (z - zp);  P = P - K S K'
        self.x, self.P, self.K, self.S, self.SI, self.y, _ = ukf_update(
            _f64(self.x), _f64(self.P), _f64(self.sigmas_f), self.sigmas_h, zf, _f64(R),
            _f64(self.Wm), _f64(self.Wc))
        self.z = deepcopy(z)
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()
        self._log_likelihood = self._likelihood = self._mahalanobis = None
        return None


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def nonlinear_filter(
    arm: FlexibleArm,
    sensors: Sensors,
    sample_time: float,
    *,
    x_hat0: np.ndarray,
    P0: np.ndarray,
    Q: np.ndarray | None = None,
    Qn: np.ndarray | float | None = None,
    G: np.ndarray | None = None,
    R: np.ndarray | None = None,
    kind: str = "ukf",
    substeps: int | None = None,
    alpha: float = UKF_ALPHA,
    beta: float = UKF_BETA,
    kappa: float = UKF_KAPPA,
    backend: str = "compiled",
) -> ArmUnscentedKalmanFilter | ArmExtendedKalmanFilter:
    """A filterpy unscented or extended Kalman filter on the nonlinear arm.

    The transition integrates the arm's dynamics over one sample with the torque
    held (RK4, ``substeps`` steps), the measurement is the encoder output
    function. Call ``predict(tau=tau)`` and ``update(z, tau=tau)``; the state
    is absolute.

    - ``kind="ukf"``: :class:`ArmUnscentedKalmanFilter` (filterpy's
      ``UnscentedKalmanFilter``) with ``MerweScaledSigmaPoints`` (``2 n_x + 1``
      integrations per sample).
    - ``kind="ekf"``: :class:`ArmExtendedKalmanFilter` (filterpy's
      ``ExtendedKalmanFilter``): one integration and one central-difference
      Jacobian per sample, ``F = expm(A T)``.

    Parameters
    ----------
    arm : FlexibleArm
    sensors : Sensors
        Measured outputs; ``R`` defaults to ``sensors.covariance``.
    sample_time : float
        In s.
    x_hat0 : ndarray, shape (n_x,)
        Initial estimate.
    P0 : ndarray, shape (n_x, n_x)
        Initial covariance.
    Q : ndarray, shape (n_x, n_x), optional
        Process-noise covariance per sample (e.g. ``van_loan(...)[1]``).
    Qn : float or ndarray, shape (w, w), optional
        Instead of ``Q``: spectral density of the process noise ``w`` entering
        as ``G w`` (:func:`kalman_gain` conventions). The EKF discretises it
        with :func:`van_loan` about the estimate at every step; the UKF once,
        about ``x_hat0``.
    G : ndarray, shape (n_x, w), optional
        With ``Qn``: process-noise input matrix, ``[0; I]`` by default.
    R : ndarray, shape (p, p), optional
        Measurement covariance.
    kind : {"ukf", "ekf"}
        Unscented or extended filter.
    substeps : int, optional
        RK4 steps per sample; by default so that the highest natural frequency
        times the step is at most 0.5.
    alpha, beta, kappa : float
        ``MerweScaledSigmaPoints`` parameters (UKF only); the defaults
        :data:`UKF_ALPHA`, :data:`UKF_BETA`, :data:`UKF_KAPPA` keep every weight
        non-negative at any state dimension (see there).
    backend : {"compiled", "python"}
        ``"compiled"`` (default): states, sigma points and the EKF's Jacobian move
        in compiled code (:class:`flexctl.sim.propagation.ArmFlow`), and the UKF's
        transform and update are compiled too (``python benchmarks/run.py --only
        filters`` measures the speed); ``"python"``: the NumPy reference, one call of
        ``arm.dynamics`` at a time. The UKF's estimates agree to rounding, the EKF's to
        the rounding of its central-difference Jacobian (about 1e-7 of a state's peak).

    Returns
    -------
    ArmUnscentedKalmanFilter or ArmExtendedKalmanFilter
    """
    if kind not in NONLINEAR_KINDS:
        raise ParameterError(f"kind must be one of {NONLINEAR_KINDS}; got {kind!r}")
    if backend not in FILTER_BACKENDS:
        raise ParameterError(f"backend must be one of {FILTER_BACKENDS}; got {backend!r}")
    dt = check_positive("sample_time", sample_time)
    n, p = arm.n_x, len(sensors.outputs)
    if substeps is None:
        w_max = 2 * np.pi * float(np.max(arm.natural_frequencies(), initial=1.0))
        substeps = max(1, int(np.ceil(dt * w_max / 0.5)))
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ParameterError(f"substeps must be an integer >= 1; got {substeps!r}")
    if (Q is None) == (Qn is None):
        raise ParameterError("give exactly one of Q (per sample) and Qn (spectral density)")
    x_hat0 = finite_vector("x_hat0", x_hat0, n)
    if Qn is not None:
        G = acceleration_noise(n) if G is None else np.asarray(G, dtype=float)
        if G.ndim != 2 or G.shape[0] != n:
            raise ParameterError(f"G must be ({n}, w); got {G.shape}")
        Qn = covariance_matrix("Qn", np.eye(G.shape[1]) * Qn if np.ndim(Qn) == 0 else Qn,
                               G.shape[1])
    else:
        Q = covariance_matrix("Q", Q, n)
    if kind == "ekf":
        filt = ArmExtendedKalmanFilter(arm, sensors.outputs, dt, int(substeps), Q, Qn, G,
                                       backend)
    else:
        points = MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa)
        filt = ArmUnscentedKalmanFilter(arm, sensors.outputs, dt, int(substeps), points,
                                        backend)
        if Q is None:
            A = np.asarray(linearize_numeric(arm, x_hat0, outputs=("phi",)).A, float)
            Q = van_loan(A, G, Qn, dt)[1]  # Q = int e^{As} G Qn G' e^{A's} ds
        filt.Q = Q
    filt.x = x_hat0.copy()
    filt.P = covariance_matrix("P0", P0, n)
    filt.R = sensors.covariance if R is None else covariance_matrix("R", R, p)
    return filt


# -------------------------------------------------------------------- runner
@dataclass(frozen=True, eq=False)
class EstimationResult:
    """Estimates along a simulated trajectory, at the estimator's samples.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Sample times in s.
    x, x_hat : ndarray, shape (K, n_x)
        True and estimated states (the estimate uses the measurement at t).
    y : ndarray, shape (K, p)
        The measurements used.
    tip_deflection, tip_deflection_hat : ndarray, shape (K,)
        True and estimated tip deflection in m.
    """

    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    y: np.ndarray
    tip_deflection: np.ndarray
    tip_deflection_hat: np.ndarray

    @property
    def tip_error(self) -> np.ndarray:
        """Estimated minus true tip deflection in m, shape (K,)."""
        return self.tip_deflection_hat - self.tip_deflection

    def rms_tip_error(self, t_from: float = 0.0) -> float:
        """RMS tip-deflection error in m over ``t >= t_from`` (s)."""
        e = self.tip_error[self.t >= t_from - 1e-12]
        return float(np.sqrt(np.mean(e**2)))

    @property
    def final_tip_error(self) -> float:
        """Absolute tip-deflection error at the last sample, in m."""
        return float(abs(self.tip_error[-1]))

    @property
    def state_error(self) -> np.ndarray:
        """``x_hat - x``, shape (K, n_x)."""
        return self.x_hat - self.x


def estimate(
    result: SimulationResult,
    estimator: Any,
    sensors: Sensors,
    *,
    sample_time: float | None = None,
    x_hat0: np.ndarray | None = None,
    model: ct.StateSpace | None = None,
) -> EstimationResult:
    """Run an estimator on measurements of a simulated trajectory.

    The measurements are generated from the true states with ``sensors``
    (noise, quantisation); the torque is taken as held between samples.
    ``x_hat[k]`` is the filtered estimate x[k|k] (measurement ``k`` included)
    for sampled observers and filterpy filters, and the continuous observer's
    state at ``t[k]`` (measurements held up to ``t[k-1]``) for a continuous one.

    Parameters
    ----------
    result : SimulationResult
        The true trajectory (``flexctl.simulate``).
    estimator : LinearObserver, KalmanFilter, UnscentedKalmanFilter or ArmExtendedKalmanFilter
        A :class:`flexctl.design.lqg.LinearObserver` (continuous ones are discretised
        exactly over the sample, measurement held); filterpy filters are used
        as configured (their current ``x`` and ``P`` are the initial ones).
    sensors : Sensors
        Must match the estimator's outputs.
    sample_time : float, optional
        Estimation interval in s, a multiple of the output spacing of
        ``result``. Defaults: the observer's or the UKF's/EKF's own, else the
        output spacing. Required for a ``KalmanFilter``.
    x_hat0 : ndarray, shape (n_x,), optional
        Initial estimate for a LinearObserver; the operating point by default.
    model : control.StateSpace, optional
        The linear model a ``KalmanFilter`` was built from (for ``x0``, ``u0``, ``D``).

    Returns
    -------
    EstimationResult
    """
    arm = result.arm
    n = arm.n_x
    linear = all(hasattr(estimator, a) for a in ("correct", "predict", "innovation", "L"))
    if isinstance(estimator, UnscentedKalmanFilter):
        Ts = estimator._dt
    elif isinstance(estimator, ArmExtendedKalmanFilter):
        Ts = estimator.sample_time
    elif isinstance(estimator, KalmanFilter):
        if model is None or sample_time is None:
            raise ParameterError("a KalmanFilter needs model and sample_time")
        Ts = sample_time
    elif linear:
        Ts = estimator.sample_time or sample_time
        if tuple(estimator.outputs) != sensors.outputs:
            raise ParameterError(f"sensors measure {sensors.outputs}, the observer expects "
                                 f"{estimator.outputs}")
    else:
        raise ParameterError(f"unsupported estimator {type(estimator).__name__}")
    dt_out = float(result.t[1] - result.t[0])
    Ts = dt_out if Ts is None else check_positive("sample_time", Ts)
    stride = int(round(Ts / dt_out))
    if stride < 1 or abs(stride * dt_out - Ts) > 1e-9 * Ts:
        raise ParameterError(f"sample_time {Ts} s must be a multiple of the output spacing "
                             f"{dt_out} s")
    idx = np.arange(0, result.t.size, stride)
    t, X, TAU = result.t[idx], result.x[idx], result.tau[idx]
    Y = sensors.measure_many(arm, X, TAU, t, interval=Ts)
    XH = np.empty_like(X)
    if linear:
        obs = estimator
        xh = obs.x0.copy() if x_hat0 is None else finite_vector("x_hat0", x_hat0, n).copy()
        if obs.sample_time is None:
            # exact ZOH of dx/dt = (A - LC) x + [B - LD, L] [u; y] over one sample
            cl = ct.c2d(ct.ss(obs.A - obs.L @ obs.C, np.hstack((obs.B - obs.L @ obs.D, obs.L)),
                              np.eye(n), 0.0), Ts, "zoh")
            Phi, Gam = np.asarray(cl.A), np.asarray(cl.B)
            for k, (y, u) in enumerate(zip(Y, TAU)):
                XH[k] = xh
                e = Phi @ (xh - obs.x0) + Gam @ np.concatenate((u - obs.u0, y - obs.y0))
                xh = obs.x0 + e
        else:
            for k, (y, u) in enumerate(zip(Y, TAU)):
                XH[k] = obs.correct(xh, y, u)  # x[k|k] = x[k|k-1] + M e
                xh = obs.predict(XH[k], u)  # x[k+1|k] = Ad x[k|k] + Bd u
    elif isinstance(estimator, (UnscentedKalmanFilter, ArmExtendedKalmanFilter)):
        for k, (y, u) in enumerate(zip(Y, TAU)):
            estimator.update(y, tau=u)
            XH[k] = estimator.x
            estimator.predict(tau=u)
    else:
        sub = select_outputs(model, sensors.outputs)
        x0, u0, y0 = equilibrium_point(sub)
        D = np.asarray(sub.D, float)
        for k, (y, u) in enumerate(zip(Y, TAU)):
            estimator.update(y - y0 - D @ (u - u0))  # z = y - y0 - D (u - u0)
            XH[k] = x0 + estimator.x
            estimator.predict(u=u - u0)
    q, qh = X[:, : arm.n_q], XH[:, : arm.n_q]
    return EstimationResult(t=t, x=X, x_hat=XH, y=Y, tip_deflection=arm.tip_deflection(q),
                            tip_deflection_hat=arm.tip_deflection(qh))
