r"""Observers of the flexible arm from its hub encoders: python-control design only.

The sensors of a real arm are the two motor encoders: the hub angle ``phi``
and the joint-2 motor angle ``gamma = beta - phi - s`` (``s`` the tip slope of
link 1, which depends on ``tau2`` directly, so the linear model has a
feedthrough ``D``), optionally with their rates. The deflections are never
measured; they are estimated.

Design code works on a linear model ``sys`` (a :class:`control.StateSpace`
from :func:`flexctl.model.linearization.linearize`, named signals, operating point in
``sys.operating_point``):

- :class:`~flexctl.design.sensors.Sensors` describes what is measured, its noise and quantisation;
- :func:`check_observability` checks that the chosen outputs see every state;
- :func:`luenberger_gain` places the observer poles of the modes below a
  cutoff frequency (``control.place`` on an ordered Schur block);
- :func:`kalman_gain` gives the steady-state Kalman gain (``control.lqe`` or
  ``control.dlqe``), with the process noise discretised by :func:`van_loan`;
- :func:`flexctl.design.lqg.design_observer` packs a model and a gain into a
  runnable :class:`flexctl.design.lqg.LinearObserver`, the estimator of the LQG controller.

The filterpy filters that run on sampled measurements are in
:mod:`flexctl.estimation`. Linear models work in deviations from the
operating point ``(x0, u0)``; every function here takes and returns absolute
states, inputs and outputs.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import control as ct
import numpy as np
import scipy.linalg

from ..errors import DesignError, ParameterError
from ..model.linearization import operating_point
from ..model.parameters import check_positive

__all__ = [
    "Observability",
    "check_observability",
    "select_outputs",
    "CUTOFF_FACTOR",
    "luenberger_gain",
    "KalmanGain",
    "kalman_gain",
    "van_loan",
]

def finite_vector(name: str, value: Any, n: int) -> np.ndarray:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be a finite array of shape ({n},); got {arr.shape}")
    return arr


def equilibrium_point(sys: ct.StateSpace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x0, u0, y0)`` of a linear model; ``y0 = C x0 + D u0`` when not stored."""
    op = operating_point(sys)
    if not op.is_equilibrium:
        raise ParameterError("the linear model must be taken at an equilibrium (dx0 = 0)")
    y0 = op.y0 if op.y0 is not None and op.y0.size == sys.noutputs else \
        np.asarray(sys.C) @ op.x0 + np.asarray(sys.D) @ op.u0
    return op.x0, op.u0, y0


# ------------------------------------------------------------- observability
def select_outputs(sys: ct.StateSpace, outputs: tuple[str, ...] | None) -> ct.StateSpace:
    """The subsystem of ``sys`` with the named outputs (all when ``None``)."""
    if not isinstance(sys, ct.StateSpace):
        raise ParameterError(f"sys must be a control.StateSpace; got {type(sys).__name__}")
    if outputs is None:
        return sys
    outputs = (outputs,) if isinstance(outputs, str) else tuple(outputs)
    missing = [o for o in outputs if o not in sys.output_labels]
    if not outputs or missing:
        raise ParameterError(
            f"outputs {missing or list(outputs)} not among the model's outputs {sys.output_labels}"
        )
    rows = [list(sys.output_labels).index(o) for o in outputs]
    sub = ct.ss(sys.A, sys.B, np.asarray(sys.C)[rows], np.asarray(sys.D)[rows], sys.dt,
                states=list(sys.state_labels), inputs=list(sys.input_labels),
                outputs=list(outputs), name=sys.name)
    op = getattr(sys, "operating_point", None)
    if op is not None:
        y0 = getattr(op, "y0", None)
        sub.operating_point = op if y0 is None else replace(op, y0=np.asarray(y0)[rows])
    return sub


@dataclass(frozen=True)
class Observability:
    """Result of :func:`check_observability`.

    Attributes
    ----------
    rank : int
        Dimension of the observable subspace.
    n_states : int
    outputs : tuple of str
    unobservable : tuple of str
        One line per unobservable mode: frequency in Hz and the states involved.
    """

    rank: int
    n_states: int
    outputs: tuple[str, ...]
    unobservable: tuple[str, ...] = field(default=())

    @property
    def observable(self) -> bool:
        """True when every state is observable."""
        return self.rank == self.n_states


def check_observability(
    sys: ct.StateSpace,
    outputs: tuple[str, ...] | None = None,
    *,
    tol: float = 1e-9,
    raise_error: bool = True,
) -> Observability:
    """Check that the outputs of ``sys`` see every state.

    The observability matrix of a flexible arm is hopelessly ill-conditioned
    (its powers of ``A`` span the ratio of the highest to the lowest modal
    frequency to the power ``n_x``), so its rank is taken mode by mode: an
    ordered real Schur form isolates the invariant subspace of each cluster of
    eigenvalues, and ``control.obsv`` of ``(A, C)`` restricted to it (shifted
    and scaled to unit frequency) gives that mode's observable dimension. The
    sum is the rank of the observability matrix.

    Parameters
    ----------
    sys : control.StateSpace
        Linear model with named outputs.
    outputs : tuple of str, optional
        The measured outputs; all outputs of ``sys`` by default.
    tol : float
        Relative tolerance on singular values (relative to ``|C|``).
    raise_error : bool
        Raise :class:`DesignError` when a state is unobservable.

    Returns
    -------
    Observability

    Raises
    ------
    DesignError
        If ``raise_error`` and the outputs leave a mode unobservable; the
        message names the outputs and the unobservable states.
    """
    sub = select_outputs(sys, outputs)
    A, C = np.asarray(sub.A, float), np.asarray(sub.C, float)
    n = A.shape[0]
    names = list(sub.state_labels)
    cnorm = max(np.linalg.norm(C, 2), np.finfo(float).tiny)
    eigs = np.linalg.eigvals(A)
    ctol = 1e-6 * max(1.0, np.linalg.norm(A, 2))
    # each eigenvalue (with its conjugate) belongs to the first cluster that takes it, and a
    # Schur eigenvalue to its nearest eigenvalue's cluster: the clusters partition the
    # spectrum, so no state is counted twice where clusters would overlap
    owner = np.full(n, -1)
    rank, notes = 0, []
    for i, lam in enumerate(eigs):
        if owner[i] >= 0:
            continue
        member = ((np.abs(eigs - lam) <= ctol) | (np.abs(eigs - np.conj(lam)) <= ctol)) & (
            owner < 0)
        owner[member] = i
        lam = complex(lam.real, abs(lam.imag))

        def pick(re, im, i=i):
            z = re + 1j * im
            return bool(owner[np.argmin(np.minimum(np.abs(eigs - z),
                                                   np.abs(eigs - np.conj(z))))] == i)

        T, Z, k = scipy.linalg.schur(A, output="real", sort=pick)
        if k == 0:
            continue
        scale = max(abs(lam), 1.0)
        A_r = (T[:k, :k] - lam.real * np.eye(k)) / scale  # same observability, unit frequency
        C_r = C @ Z[:, :k]
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # reported below if it fails
                _, s, Vt = np.linalg.svd(ct.obsv(A_r, C_r))
        except np.linalg.LinAlgError as exc:  # the powers of a large cluster's block
            raise DesignError(
                f"the observability of the {n}-state model from {tuple(sub.output_labels)} "
                f"could not be computed ({exc}, for a cluster of {k} eigenvalues near "
                f"{abs(lam.imag) / (2 * np.pi):.4g} Hz): on a mesh this fine, design the "
                f"estimator on a coarser mesh or a reduced model (flexctl.design_lqg_reduced)"
                f" and judge it on this one with flexctl.certify") from exc
        r = int(np.sum(s > tol * cnorm))
        rank += r
        if r < k:
            direction = np.abs(Z[:, :k] @ Vt[r:].T).max(axis=1)
            involved = [names[j] for j in np.flatnonzero(direction > 0.3 * direction.max())]
            notes.append(f"{k - r} state(s) of the mode at {abs(lam.imag) / (2 * np.pi):.4g} Hz "
                         f"(involving {', '.join(involved)})")
    info = Observability(rank=rank, n_states=n, outputs=tuple(sub.output_labels),
                         unobservable=tuple(notes))
    if raise_error and not info.observable:
        raise DesignError(
            f"outputs {info.outputs} are not enough: observability rank {rank} < {n}; "
            f"unobservable: {'; '.join(notes)}"
        )
    return info


# --------------------------------------------------------------------- gains
def _is_discrete(sys: ct.StateSpace) -> bool:
    return ct.isdtime(sys, strict=True)


#: Default band of :func:`luenberger_gain`: modes below this multiple of the
#: first free flexible frequency get new poles, the ones above are left alone.
CUTOFF_FACTOR = 2.5


def _continuous_eigs(eigs: np.ndarray, dt: float | None) -> np.ndarray:
    """s-plane equivalents ``s = log(z) / dt`` of z-plane eigenvalues (same if ``dt`` is None)."""
    eigs = np.asarray(eigs, dtype=complex)
    return eigs if dt is None else np.log(eigs) / dt


def _is_rigid(s: np.ndarray) -> np.ndarray:
    """Zero-frequency (rigid-body) eigenvalues among the s-plane ones."""
    w = np.abs(s)
    return w < 1e-6 * max(1.0, float(w.max(initial=0.0)))


def _modal_band(
    A: np.ndarray, dt: float | None, cutoff: float | None
) -> tuple[np.ndarray, np.ndarray, float]:
    """Orthonormal basis ``Z1`` (n, k) and block ``T11`` (k, k) of the modes below ``cutoff``.

    An ordered real Schur form ``A = Z T Z'`` puts the eigenvalues with
    ``|s| < cutoff`` (rad/s, ``s = log(z) / dt`` for a discrete model) first:
    ``A Z1 = Z1 T11``. ``cutoff=None`` is :data:`CUTOFF_FACTOR` times the lowest
    nonzero frequency. Returns ``(Z1, T11, cutoff)``.
    """
    s = _continuous_eigs(np.linalg.eigvals(A), dt)
    if cutoff is None:
        flexible = np.abs(s[~_is_rigid(s)])
        cutoff = CUTOFF_FACTOR * float(flexible.min()) if flexible.size else np.inf
    if not np.isfinite(cutoff):
        return np.eye(A.shape[0]), A.copy(), float(cutoff)

    def pick(re, im):
        return abs(_continuous_eigs(re + 1j * im, dt)) < cutoff

    try:
        T, Z, k = scipy.linalg.schur(A, output="real", sort=pick)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"cannot separate the modes below cutoff_frequency {cutoff:.4g} "
                          f"rad/s: {exc}") from exc
    return Z[:, :k], T[:k, :k], float(cutoff)


def _default_poles(s: np.ndarray, speed: float, damping: float,
                   rigid_frequency: float | None) -> np.ndarray:
    """s-plane observer poles for the s-plane eigenvalues ``s`` (see luenberger_gain)."""
    w = np.abs(s)
    rigid = _is_rigid(s)
    flexible = w[~rigid & (s.imag > 0)]
    w_r = rigid_frequency or (0.5 * flexible.min() if flexible.size else 1.0)
    wd = np.sqrt(1 - damping**2)
    pair = np.array([-damping + 1j * wd, -damping - 1j * wd])
    poles: list[complex] = []
    for wk in flexible:
        poles.extend(speed * wk * pair)
    for k in range(int(rigid.sum()) // 2):
        poles.extend(speed * w_r * (1 + 0.25 * k) * pair)
    if rigid.sum() % 2:
        poles.append(-speed * w_r)
    poles.extend(-speed * w[~rigid & (s.imag == 0)])  # real (overdamped) modes
    p = np.array(poles)
    for k in range(p.size):  # place() accepts each pole at most rank(C) times: keep them distinct
        while np.any(np.abs(p[:k] - p[k]) < 1e-9 * max(1.0, abs(p[k]))):
            p[k] *= 1.001
    return p


def _check_placement(M: np.ndarray, poles: np.ndarray) -> None:
    """Raise DesignError unless every requested pole is an eigenvalue of ``M``.

    An eigenvalue of condition number ``kappa`` (``1 / |w' v|``, unit left and
    right eigenvectors) is computed to within about ``eps kappa |M|``, so each
    pole ``p`` is accepted within ``1e-6 |p| + 1e3 eps kappa |M|``: a tight
    check for well-conditioned poles, an honest one for ill-conditioned ones.
    """
    got, vl, vr = scipy.linalg.eig(M, left=True, right=True)
    kappa = 1.0 / np.maximum(np.abs(np.sum(vl.conj() * vr, axis=0)), np.finfo(float).tiny)
    norm = np.linalg.norm(M, 2)
    for pk in poles:
        j = int(np.argmin(np.abs(got - pk)))
        tol = 1e-6 * max(1.0, abs(pk)) + 1e3 * np.finfo(float).eps * kappa[j] * norm
        if abs(got[j] - pk) > tol:
            raise DesignError(
                f"observer pole placement missed the pole {pk:.6g} by {abs(got[j] - pk):.3g} "
                f"(tolerance {tol:.3g}, eigenvalue condition number {kappa[j]:.3g})"
            )


def luenberger_gain(
    sys: ct.StateSpace,
    poles: np.ndarray | None = None,
    *,
    speed: float = 1.0,
    damping: float = 0.5,
    rigid_frequency: float | None = None,
    cutoff_frequency: float | None = None,
) -> np.ndarray:
    r"""Observer gain by pole placement on the modes of a frequency band.

    Placing all ``n_x`` poles of a finely meshed arm from two encoders is
    hopelessly ill-conditioned (gains of 1e8 at 4 + 4 elements). So only the
    modes below ``cutoff_frequency`` are moved: with the ordered real Schur
    form ``A Z = Z T``, ``T = [[T11, T12], [0, T22]]``, the band's basis ``Z1``
    and ``C1 = C Z1``,

    .. math::

        L = Z_1 L_1, \qquad
        Z^T (A - L C) Z = \begin{bmatrix} T_{11} - L_1 C_1 & T_{12} - L_1 C_2 \\
                                          0 & T_{22} \end{bmatrix},

    so the band gets the poles of ``T11 - L1 C1`` (``control.place`` on
    ``(T11', C1')``) and the modes above the band keep their open-loop
    eigenvalues (lightly damped or undamped, yet not destabilised: little can
    be done with them from the hub encoders).

    Parameters
    ----------
    sys : control.StateSpace
        Linear model, continuous or discrete, with the measured outputs only.
    poles : array_like, optional
        Poles to place (z-plane ones for a discrete ``sys``): shape (n_x,) for
        every mode when ``cutoff_frequency`` is not given, else one per
        eigenvalue below it. By default, see ``speed``.
    speed : float
        Without ``poles``: each flexible mode of the band, of frequency ``w``,
        gets a pole pair of frequency ``speed * w`` and damping ratio
        ``damping``; the rigid modes get pairs at ``speed * rigid_frequency``
        (times 1, 1.25).
    damping : float
        Damping ratio of the default poles, in (0, 1).
    rigid_frequency : float, optional
        Frequency in rad/s given to the rigid (zero-frequency) modes; half the
        lowest flexible frequency by default.
    cutoff_frequency : float, optional
        Upper end of the band in rad/s (``|s|``, with ``s = log(z) / dt`` for a
        discrete model). By default :data:`CUTOFF_FACTOR` (2.5) times the first
        free flexible frequency; ``numpy.inf`` places every pole. A discrete
        model gets the default poles as ``z = exp(p dt)``.

    Returns
    -------
    L : ndarray, shape (n_x, p)
        Continuous: ``dxhat/dt = A xhat + B u + L (y - C xhat - D u)``.
        Discrete: predictor gain,
        ``xhat[k+1] = A xhat[k] + B u[k] + L (y[k] - C xhat[k] - D u[k])``.

    Raises
    ------
    DesignError
        If placement fails (unobservable band, poles repeated too often, poles
        not reached within the accuracy their conditioning allows).
    """
    check_positive("speed", speed)
    if not 0.0 < float(damping) < 1.0:
        raise ParameterError(f"damping must be in (0, 1); got {damping!r}")
    if rigid_frequency is not None:
        rigid_frequency = check_positive("rigid_frequency", rigid_frequency)
    if cutoff_frequency is not None and not (np.isreal(cutoff_frequency)
                                             and float(cutoff_frequency) == np.inf):
        cutoff_frequency = check_positive("cutoff_frequency", cutoff_frequency)  # or inf
    n = sys.nstates
    dt = float(sys.dt) if _is_discrete(sys) else None
    A, C = np.asarray(sys.A, float), np.asarray(sys.C, float)
    if poles is not None and cutoff_frequency is None:
        Z1, T11 = np.eye(n), A  # explicit poles for every mode
    else:
        Z1, T11, cutoff_frequency = _modal_band(A, dt, cutoff_frequency)
    k = T11.shape[0]
    if k == 0:
        raise DesignError(f"no mode below cutoff_frequency {cutoff_frequency:.4g} rad/s")
    if poles is None:
        s = _default_poles(_continuous_eigs(np.linalg.eigvals(T11), dt), float(speed),
                           float(damping), rigid_frequency)
        poles = s if dt is None else np.exp(s * dt)  # z = exp(s dt)
    poles = np.asarray(poles, dtype=complex).ravel()
    if poles.shape != (k,):
        what = "" if k == n else f" (the modes below cutoff_frequency {cutoff_frequency:.4g} rad/s)"
        raise ParameterError(f"poles must have {k} entries{what}; got {poles.shape[0]}")
    C1 = C @ Z1  # the band seen by the outputs
    try:
        with warnings.catch_warnings():  # YT's conditioning iteration may stop early: the
            warnings.filterwarnings("ignore", "Convergence was not reached")  # poles are checked
            L1 = np.asarray(ct.place(T11.T, C1.T, poles)).T  # eig(T11' - C1'L1') = eig(T11 - L1 C1)
    except ValueError as exc:
        raise DesignError(f"observer pole placement failed for poles {poles}: {exc}") from exc
    L = Z1 @ L1  # L = Z1 L1: no injection into the modes above the band
    _check_placement(A - L @ C, poles)
    return L


def van_loan(
    A: np.ndarray, G: np.ndarray | None, Qc: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    r"""Discretise ``dx/dt = A x + G w`` with white noise of spectral density ``Qc``.

    .. math::

        \Phi = e^{A\,dt}, \qquad
        Q_d = \int_0^{dt} e^{A s} G Q_c G^T e^{A^T s}\, ds

    computed with one matrix exponential (Van Loan, 1978).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    G : ndarray, shape (n, w), or None for the identity
    Qc : ndarray, shape (w, w)
        Spectral density of w (units of w squared times s).
    dt : float
        Sample time in s.

    Returns
    -------
    Phi, Qd : ndarray, shape (n, n)
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    G = np.eye(n) if G is None else np.asarray(G, dtype=float)
    Qc = np.atleast_2d(np.asarray(Qc, dtype=float))
    if A.shape != (n, n) or G.shape[0] != n or Qc.shape != (G.shape[1], G.shape[1]):
        raise ParameterError(f"Qc must be ({G.shape[1]}, {G.shape[1]}); got {Qc.shape}")
    dt = check_positive("dt", dt)
    # F = [[-A, G Qc G'], [0, A']] dt;  expm(F) = [[., Phi^-1 Qd], [0, Phi']]
    F = np.zeros((2 * n, 2 * n))
    F[:n, :n] = -A
    F[:n, n:] = G @ Qc @ G.T
    F[n:, n:] = A.T
    E = scipy.linalg.expm(F * dt)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]  # Qd = Phi (Phi^-1 Qd)
    return Phi, 0.5 * (Qd + Qd.T)


@dataclass(frozen=True, eq=False)
class KalmanGain:
    """Steady-state Kalman gains of :func:`kalman_gain`.

    Attributes
    ----------
    L : ndarray, shape (n_x, p)
        Continuous: ``dxhat/dt = A xhat + B u + L (y - C xhat - D u)``.
        Discrete: the *predictor* gain that ``control.dlqe`` returns,
        ``xhat[k+1|k] = Ad xhat[k|k-1] + Bd u[k] + L (y[k] - C xhat[k|k-1] - D u[k])``.
    M : ndarray, shape (n_x, p), or None
        Discrete only: the *filter* (current) gain, the one filterpy's
        ``KalmanFilter.K`` converges to,
        ``xhat[k|k] = xhat[k|k-1] + M (y[k] - C xhat[k|k-1] - D u[k])``; ``L = Ad M``.
    P : ndarray, shape (n_x, n_x)
        Continuous: error covariance. Discrete: a-priori covariance P[k|k-1].
    P_filtered : ndarray or None
        Discrete: a-posteriori covariance P[k|k].
    poles : ndarray
        Eigenvalues of ``A - L C`` (``Ad - L C``).
    sample_time : float or None
    Ad, Bd, Qd : ndarray or None
        Discrete: the ZOH model and the process-noise covariance (Van Loan).
    """

    L: np.ndarray
    M: np.ndarray | None
    P: np.ndarray
    P_filtered: np.ndarray | None
    poles: np.ndarray
    sample_time: float | None
    Ad: np.ndarray | None = None
    Bd: np.ndarray | None = None
    Qd: np.ndarray | None = None


def covariance_matrix(name: str, value: Any, n: int) -> np.ndarray:
    arr = np.atleast_2d(np.asarray(value, dtype=float))
    if arr.shape != (n, n):
        raise ParameterError(f"{name} must be ({n}, {n}); got {arr.shape}")
    if not np.all(np.isfinite(arr)) or not np.allclose(arr, arr.T, atol=0.0, rtol=1e-12):
        raise ParameterError(f"{name} must be finite and symmetric")
    arr = 0.5 * (arr + arr.T)
    if np.linalg.eigvalsh(arr).min() < -1e-12 * max(1.0, np.abs(arr).max()):
        raise ParameterError(f"{name} must be positive semidefinite (a covariance)")
    return arr


def acceleration_noise(n: int) -> np.ndarray:
    """``G = [0; I]``: white noise on the acceleration of every coordinate."""
    return np.vstack((np.zeros((n // 2, n // 2)), np.eye(n // 2)))


def kalman_gain(
    sys: ct.StateSpace,
    Qn: np.ndarray,
    Rn: np.ndarray,
    *,
    sample_time: float | None = None,
    G: np.ndarray | None = None,
) -> KalmanGain:
    """Steady-state Kalman gain of the linear model (``control.lqe`` / ``control.dlqe``).

    The model is ``dx/dt = A x + B u + G w``, ``y = C x + D u + v``. By default
    w is a white acceleration noise on every coordinate (``G = [0; I]``, the
    states being ``(q, dq)``): model errors act on every coordinate. Noise on
    the torques only (``G = B``) makes a poor estimator of a flexible arm: its
    poles go to the lightly damped antiresonances of the hub-to-encoder path.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous linear model with the measured outputs only.
    Qn : float or ndarray, shape (w, w)
        Spectral density of the process noise w (a number: times identity);
        with the default ``G``, (m/s^2)^2 s or (rad/s^2)^2 s per coordinate.
    Rn : ndarray, shape (p, p)
        Continuous: spectral density of v (rad^2 s; a sampled sensor of
        variance ``sigma^2`` at interval ``h`` has ``sigma^2 h``). Discrete:
        covariance of each sample (e.g. :attr:`Sensors.covariance`).
    sample_time : float, optional
        Design a discrete filter for this sample time in s: ZOH model,
        process noise by :func:`van_loan`, ``control.dlqe``.
    G : ndarray, shape (n_x, w), optional
        Process-noise input matrix; ``[0; I]`` (n_x, n_x / 2) by default.

    Returns
    -------
    KalmanGain
        ``L`` continuous or predictor gain, ``M`` filter gain (discrete).

    Raises
    ------
    DesignError
        If the Riccati equation has no stabilising solution.
    """
    if _is_discrete(sys):
        raise ParameterError("sys must be continuous; pass sample_time for a discrete filter")
    A, B, C = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
    n, p = A.shape[0], C.shape[0]
    G = acceleration_noise(n) if G is None else np.asarray(G, dtype=float)
    if G.ndim != 2 or G.shape[0] != n:
        raise ParameterError(f"G must be ({n}, w); got {G.shape}")
    Qn = covariance_matrix("Qn", np.eye(G.shape[1]) * Qn if np.ndim(Qn) == 0 else Qn, G.shape[1])
    Rn = covariance_matrix("Rn", Rn, p)
    if np.any(np.linalg.eigvalsh(Rn) <= 0):
        raise ParameterError("Rn must be positive definite")
    try:
        if sample_time is None:
            W = G @ Qn @ G.T  # noise enters as G w: pass G Qn G' (symmetrised) with G = I
            L, P, E = ct.lqe(A, np.eye(n), C, 0.5 * (W + W.T), Rn, method="scipy")
            return KalmanGain(L=np.asarray(L), M=None, P=np.asarray(P), P_filtered=None,
                              poles=np.asarray(E), sample_time=None)
        sample_time = check_positive("sample_time", sample_time)
        sysd = ct.c2d(sys, sample_time, "zoh")
        Ad, Qd = van_loan(A, G, Qn, sample_time)
        # dlqe: L = Ad P C' (C P C' + R)^-1 with P the a-priori covariance (predictor form)
        L, P, E = ct.dlqe(Ad, np.eye(n), C, Qd, Rn, method="scipy")
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"Kalman design failed: {exc}") from exc
    P = np.asarray(P)
    S = C @ P @ C.T + Rn  # S = C P C' + R
    M = np.linalg.solve(S, C @ P).T  # M = P C' S^-1
    IMC = np.eye(n) - M @ C
    P_f = IMC @ P @ IMC.T + M @ Rn @ M.T  # P = (I-MC)P(I-MC)' + MRM'
    return KalmanGain(L=np.asarray(L), M=M, P=P, P_filtered=P_f, poles=np.asarray(E),
                      sample_time=sample_time, Ad=Ad, Bd=np.asarray(sysd.B), Qd=Qd)
