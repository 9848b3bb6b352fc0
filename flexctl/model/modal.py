r"""Modal analysis and reduced-order linear models of the arm.

Modes are read from the eigenvalues of the linear model's ``A`` (so joint and
structural damping, and a closed loop, are all accounted for): each complex
pair :math:`\lambda = -\zeta\omega_n \pm j\omega_n\sqrt{1-\zeta^2}` is one mode
with natural frequency :math:`\omega_n / 2\pi` (Hz) and damping ratio
:math:`\zeta`; a real eigenvalue counts as one (overdamped) mode with
:math:`\omega_n = |\lambda|`.

The free arm has two rigid modes (both joints turn with nothing to stop them):
``A`` has a double, defective eigenvalue at 0 for each. They are left out of
:func:`modal_analysis` and kept in full by :func:`modal_truncation` and
:func:`balanced_reduction`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import control as ct
import numpy as np
import scipy.linalg

from ..errors import DesignError, ParameterError
from .arm import FlexibleArm
from .linearization import linearize

__all__ = [
    "ModalResult",
    "FrequencyMap",
    "ReductionResult",
    "modal_analysis",
    "system_modes",
    "frequency_map",
    "transmission_zeros",
    "nonminimum_phase_zeros",
    "modal_truncation",
    "balanced_reduction",
    "frequency_response_error",
    "flexible_dcgain",
]

#: Eigenvalues with |lambda| below this (rad/s) are rigid-body modes.
RIGID_TOL = 1e-2


@dataclass(frozen=True, eq=False)
class ModalResult:
    """Modes of a linear model, ascending in natural frequency.

    Attributes
    ----------
    eigenvalues : ndarray, shape (k,)
        One eigenvalue per mode (the one with Im >= 0), rad/s.
    frequencies : ndarray, shape (k,)
        Undamped natural frequencies ``|lambda| / (2 pi)`` in Hz.
    damping_ratios : ndarray, shape (k,)
        ``-Re(lambda) / |lambda|`` (dimensionless; 1 for a real eigenvalue).
    shapes : ndarray, shape (len(names), k), complex
        Mode shapes, each scaled so its largest entry is 1 (real for undamped modes).
    names : tuple of str
        What the rows of ``shapes`` are (``arm.coordinate_names`` for the arm).
    pose : (float, float) or None
        (phi, beta) in rad.
    joints : str
        ``"free"``, ``"locked"``, ``"closed_loop"`` or ``"system"``.
    """

    eigenvalues: np.ndarray
    frequencies: np.ndarray
    damping_ratios: np.ndarray
    shapes: np.ndarray
    names: tuple[str, ...]
    pose: tuple[float, float] | None
    joints: str

    def __post_init__(self) -> None:
        k = np.shape(self.eigenvalues)[0]
        for name in ("frequencies", "damping_ratios"):
            if np.shape(getattr(self, name)) != (k,):
                raise ParameterError(f"{name} must have shape ({k},)")
        if np.shape(self.shapes) != (len(self.names), k):
            raise ParameterError(f"shapes must be ({len(self.names)}, {k}); got "
                                 f"{np.shape(self.shapes)}")

    @property
    def damped_frequencies(self) -> np.ndarray:
        """Damped natural frequencies ``Im(lambda) / (2 pi)`` in Hz, shape (k,)."""
        return self.eigenvalues.imag / (2 * np.pi)

    def __len__(self) -> int:
        return len(self.frequencies)


def _modes(lam: np.ndarray, vec: np.ndarray, drop_rigid: bool) -> tuple[np.ndarray, np.ndarray]:
    """One eigenvalue per mode (Im >= 0), sorted by |lambda|; rigid ones dropped if asked."""
    keep = lam.imag >= 0
    if drop_rigid:
        keep &= np.abs(lam) >= RIGID_TOL
    lam, vec = lam[keep], vec[:, keep]
    order = np.lexsort((lam.imag, np.abs(lam)))
    lam, vec = lam[order], vec[:, order]
    if vec.size:
        big = vec[np.argmax(np.abs(vec), axis=0), np.arange(vec.shape[1])]
        vec = vec / big  # largest entry = 1: removes the arbitrary complex phase
    return lam, vec


def _result(lam, shapes, names, pose, joints) -> ModalResult:
    wn = np.abs(lam)
    zeta = np.where(wn > 0, -lam.real / np.where(wn > 0, wn, 1.0), 0.0)
    return ModalResult(eigenvalues=lam, frequencies=wn / (2 * np.pi), damping_ratios=zeta,
                       shapes=shapes, names=tuple(names), pose=pose, joints=joints)


def feedback_gain(arm: FlexibleArm, closed_loop) -> np.ndarray:
    # Duck-typed so the model stage needs nothing from the simulation stage: any
    # object with ``state_feedback(arm) -> (K, F) or None`` (a Controller) or K itself.
    state_feedback = getattr(closed_loop, "state_feedback", None)
    if callable(state_feedback):
        fb = state_feedback(arm)
        if fb is None:
            raise ParameterError(
                f"closed_loop {type(closed_loop).__name__} is not a static state feedback; "
                "build the loop with control.interconnect and use system_modes"
            )
        K = np.asarray(fb[0], dtype=float)
    else:
        K = np.asarray(closed_loop, dtype=float)
    if K.shape != (2, arm.n_x) or not np.all(np.isfinite(K)):
        raise ParameterError(f"closed_loop gain must be a finite (2, {arm.n_x}) array; "
                             f"got shape {K.shape}")
    return K


def modal_analysis(
    arm: FlexibleArm,
    phi: float = 0.0,
    beta: float = 0.0,
    *,
    joints: Literal["free", "locked"] = "free",
    closed_loop: object | None = None,
) -> ModalResult:
    """Natural frequencies, damping ratios and mode shapes at a pose.

    Parameters
    ----------
    arm : FlexibleArm
    phi, beta : float
        Pose in rad (only ``beta - phi`` matters).
    joints : {"free", "locked"}
        ``"free"``: zero torque, the two rigid modes left out (undamped, these
        are ``arm.natural_frequencies``). ``"locked"``: phi and beta held.
    closed_loop : Controller or ndarray, shape (2, n_x), optional
        Static state feedback (a :class:`flexctl.PD`, or ``K`` with
        ``tau = -K dx``): modes of ``A - B K``, rigid modes included.

    Returns
    -------
    ModalResult
        Shapes are over ``arm.coordinate_names`` (zero rows for phi and beta when locked).

    Examples
    --------
    The flexible modes of the free arm at rest, then the closed loop under the default PD:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> modes = flexctl.modal_analysis(arm, 0.0, 0.0)
    >>> print(modes.frequencies.round(1), modes.shapes.shape)  # Hz; rows arm.coordinate_names
    [25.3 29.5 65.9 69.4] (6, 4)
    >>> cl = flexctl.modal_analysis(arm, 0.0, 0.0, closed_loop=flexctl.PD())
    >>> i = cl.damping_ratios.argmin()
    >>> print(f"least damped {cl.frequencies[i]:.1f} Hz, damping ratio {cl.damping_ratios[i]:.3f}")
    least damped 52.0 Hz, damping ratio 0.051
    """
    if joints not in ("free", "locked"):
        raise ParameterError(f"joints must be 'free' or 'locked'; got {joints!r}")
    if closed_loop is not None and joints != "free":
        raise ParameterError("closed_loop acts through the joints; use joints='free' with it")
    nq = arm.n_q
    pose = (float(phi), float(beta))
    if closed_loop is not None:
        sys = linearize(arm, phi, beta, outputs=("phi",))
        A = sys.A - sys.B @ feedback_gain(arm, closed_loop)  # tau = -K dx
        lam, vec = np.linalg.eig(A)
        lam, vec = _modes(lam, vec[:nq], drop_rigid=False)
        return _result(lam, vec, arm.coordinate_names, pose, "closed_loop")
    A = linearize(arm, phi, beta, outputs=("phi",)).A
    if joints == "locked":
        nf = arm.n_flex  # keep the elastic states (deflections, dynamic slopes) and their rates
        keep = np.concatenate((np.arange(nf), nq + np.arange(nf)))
        Al = linearize(arm, phi, beta, outputs=("phi",), joints="locked").A
        lam, vec = np.linalg.eig(Al)
        full = np.zeros((2 * nq, vec.shape[1]), dtype=complex)
        full[keep] = vec
        lam, vec = _modes(lam, full[:nq], drop_rigid=False)
        return _result(lam, vec, arm.coordinate_names, pose, "locked")
    lam, vec = np.linalg.eig(A)
    lam, vec = _modes(lam, vec[:nq], drop_rigid=True)
    return _result(lam, vec, arm.coordinate_names, pose, "free")


def system_modes(sys: ct.StateSpace, *, drop_rigid: bool = False) -> ModalResult:
    """Modes of any linear system (e.g. a loop closed with ``control.interconnect``).

    Parameters
    ----------
    sys : control.StateSpace
    drop_rigid : bool
        Leave out eigenvalues with ``|lambda| < RIGID_TOL`` rad/s.

    Returns
    -------
    ModalResult
        Shapes over ``sys.state_labels``.
    """
    lam, vec = np.linalg.eig(np.asarray(sys.A, dtype=float))
    lam, vec = _modes(lam, vec, drop_rigid=drop_rigid)
    op = getattr(sys, "operating_point", None)
    return _result(lam, vec, sys.state_labels, getattr(op, "pose", None), "system")


@dataclass(frozen=True, eq=False)
class FrequencyMap:
    """Modal frequencies across the workspace.

    Attributes
    ----------
    theta2 : ndarray, shape (N,)
        Joint-2 angle ``beta - phi`` in rad.
    frequencies, damping_ratios : ndarray, shape (N, k)
        Per pose, ascending (Hz; dimensionless); NaN where a pose has fewer modes.
    joints : str
    """

    theta2: np.ndarray
    frequencies: np.ndarray
    damping_ratios: np.ndarray
    joints: str


def frequency_map(
    arm: FlexibleArm,
    theta2_values: Sequence[float] | np.ndarray,
    *,
    joints: Literal["free", "locked"] = "free",
    closed_loop: object | None = None,
    phi: float = 0.0,
) -> FrequencyMap:
    """Natural frequencies and damping against the joint-2 angle.

    Parameters
    ----------
    arm : FlexibleArm
    theta2_values : array_like, shape (N,)
        Joint-2 angles ``beta - phi`` in rad.
    joints, closed_loop
        As in :func:`modal_analysis`.
    phi : float
        Hub angle in rad (irrelevant for the dynamics; kept for closed loops).

    Returns
    -------
    FrequencyMap
    """
    th = np.atleast_1d(np.asarray(theta2_values, dtype=float))
    if th.ndim != 1 or th.size == 0 or not np.all(np.isfinite(th)):
        raise ParameterError("theta2_values must be a non-empty 1-D array of finite angles")
    res = [modal_analysis(arm, phi, phi + t, joints=joints, closed_loop=closed_loop) for t in th]
    k = max(len(r) for r in res)
    f = np.full((th.size, k), np.nan)
    z = np.full((th.size, k), np.nan)
    for i, r in enumerate(res):
        f[i, : len(r)], z[i, : len(r)] = r.frequencies, r.damping_ratios
    return FrequencyMap(theta2=th, frequencies=f, damping_ratios=z,
                        joints="closed_loop" if closed_loop is not None else joints)


# ------------------------------------------------------------------ zeros
def transmission_zeros(
    sys: ct.StateSpace, output: str, input: str, *, max_magnitude: float | None = None
) -> np.ndarray:
    """Finite zeros of one channel ``input -> output`` in rad/s, sorted by real part.

    The states are scaled first (``scipy.linalg.matrix_balance``: positions and
    rates of a stiff arm differ by orders of magnitude). Zeros larger than
    ``max_magnitude`` (default ten times the fastest pole) are left out: they
    lie beyond the model's bandwidth, and the pencil computes them badly (the
    numerically infinite zeros land there).
    """
    for label, names, kind in ((output, sys.output_labels, "output"),
                               (input, sys.input_labels, "input")):
        if label not in names:
            raise ParameterError(f"unknown {kind} {label!r}; valid: {', '.join(names)}")
    siso = ct.ss(sys[output, input])
    A = np.asarray(siso.A, dtype=float)
    _, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    # similarity x = T xb with T = diag(scale): A_b = T^-1 A T, B_b = T^-1 B, C_b = C T
    bal = ct.ss(A * scale[None, :] / scale[:, None], siso.B / scale[:, None],
                siso.C * scale[None, :], siso.D)
    z = bal.zeros()
    if max_magnitude is None:
        max_magnitude = 10 * np.abs(np.linalg.eigvals(A)).max()
    z = z[np.abs(z) <= max_magnitude]
    return z[np.argsort(z.real)]


def nonminimum_phase_zeros(
    sys: ct.StateSpace, output: str, input: str, *, tol: float = 1e-6,
    max_magnitude: float | None = None,
) -> np.ndarray:
    """Zeros of ``input -> output`` in the right half plane (``Re z > tol |z|``), rad/s.

    These limit what feedback from ``output`` can do: a non-collocated output
    such as the tip position has them, the collocated hub angle does not.
    """
    z = transmission_zeros(sys, output, input, max_magnitude=max_magnitude)
    # zeros within RIGID_TOL of the origin are round-off of the rigid poles' cancellation
    return z[(z.real > tol * np.abs(z)) & (np.abs(z) >= RIGID_TOL)]


# --------------------------------------------------------------- reduction
@dataclass(frozen=True, eq=False)
class ReductionResult:
    """A reduced linear model and its frequency-response error.

    Attributes
    ----------
    sys : control.StateSpace
        Reduced model (same inputs and outputs; states ``xr_1..xr_r``).
    error : float
        ``max_w sigma_max(G - Gr) / sigma_max(G)`` over ``freqs``.
    errors : ndarray, shape (N,)
        The relative error at each frequency.
    freqs : ndarray, shape (N,)
        Frequency grid in rad/s.
    to_reduced : ndarray, shape (r, n)
        ``z = to_reduced @ dx`` maps a full deviation state to the reduced one.
    to_full : ndarray, shape (n, r)
        ``dx ~ to_full @ z``.
    method : str
    hankel_singular_values : ndarray or None
        Of the stable part (balanced reduction only), descending.
    """

    sys: ct.StateSpace
    error: float
    errors: np.ndarray
    freqs: np.ndarray
    to_reduced: np.ndarray
    to_full: np.ndarray
    method: str
    hankel_singular_values: np.ndarray | None = None


def frequency_response_error(
    full: ct.StateSpace, reduced: ct.StateSpace, freqs: np.ndarray
) -> np.ndarray:
    """Relative error ``sigma_max(G - Gr) / sigma_max(G)`` at each frequency (rad/s)."""
    g = ct.frequency_response(full, freqs).frdata
    gr = ct.frequency_response(reduced, freqs).frdata
    g, gr = np.moveaxis(g, -1, 0), np.moveaxis(gr, -1, 0)
    return np.linalg.norm(g - gr, 2, axis=(1, 2)) / np.linalg.norm(g, 2, axis=(1, 2))


def _split(A: np.ndarray, select) -> tuple:
    """Block-diagonalise A = V diag(T11, T22) V^-1 with the selected eigenvalues in T11.

    Real Schur form with the selection sorted to the top left, then the Sylvester
    equation T11 X - X T22 = -T12 decouples the blocks.
    """
    T, Z, sdim = scipy.linalg.schur(A, output="real", sort=select)
    T11, T12, T22 = T[:sdim, :sdim], T[:sdim, sdim:], T[sdim:, sdim:]
    X = scipy.linalg.solve_sylvester(T11, -T22, -T12) if sdim < A.shape[0] else T12
    n = A.shape[0]
    W = np.eye(n)
    W[:sdim, sdim:] = X
    Winv = np.eye(n)
    Winv[:sdim, sdim:] = -X
    return sdim, T11, T22, Z @ W, Winv @ Z.T  # x = V z, z = V^-1 x


def flexible_dcgain(sys: ct.StateSpace, *, include_feedthrough: bool = True) -> np.ndarray:
    r"""Static gain of the flexible part of a system that has rigid modes.

    ``control.dcgain`` of the free arm is ``nan``/``inf``: its rigid modes are
    double integrators. Splitting the state space into the rigid block (the
    eigenvalues with ``|lambda| < RIGID_TOL``) and the flexible block
    :math:`(A_f, B_f, C_f)` gives

    .. math:: G(s) = G_{rigid}(s) + C_f (sI - A_f)^{-1} B_f + D,
       \qquad G_{flex}(0) = -C_f A_f^{-1} B_f + D,

    the quasi-static deflection per unit torque that the flexible modes add
    on top of the rigid motion (for an undamped mode ``i`` with mass-normalised
    shape the term is :math:`c_i b_i^T / \omega_i^2`).

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time system, e.g. :func:`flexctl.linearize`.
    include_feedthrough : bool
        Add ``D`` (the motor angle's direct ``1/k`` dependence on tau2).

    Returns
    -------
    ndarray, shape (n_outputs, n_inputs)
        In output units per N m, rows ``sys.output_labels``, columns ``sys.input_labels``.

    Raises
    ------
    ParameterError
        If ``sys`` is sampled, or has no flexible part (every mode rigid).
    """
    if not isinstance(sys, ct.StateSpace) or not sys.isctime():
        raise ParameterError("flexible_dcgain needs a continuous-time control.StateSpace")
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    sdim, _, Af, V, Vinv = _split(A, lambda re, im: np.hypot(re, im) < RIGID_TOL)
    if sdim == A.shape[0]:
        raise ParameterError("the system has no flexible modes (every |lambda| < RIGID_TOL)")
    Bf, Cf = (Vinv @ B)[sdim:], (C @ V)[:, sdim:]
    G = -Cf @ np.linalg.solve(Af, Bf)
    return G + D if include_feedthrough else G


def _named(sys: ct.StateSpace, A, B, C, D, name: str) -> ct.StateSpace:
    red = ct.ss(A, B, C, D, states=[f"xr_{i + 1}" for i in range(A.shape[0])],
                inputs=sys.input_labels, outputs=sys.output_labels, name=name)
    op = getattr(sys, "operating_point", None)
    if op is not None:
        red.operating_point = op
    return red


def _grid(lam_all: np.ndarray, w_hi: float, freqs) -> np.ndarray:
    if freqs is not None:
        freqs = np.asarray(freqs, dtype=float)
        if freqs.ndim != 1 or freqs.size == 0 or np.any(freqs <= 0):
            raise ParameterError("freqs must be a non-empty 1-D array of positive rad/s")
        return freqs
    w = np.abs(lam_all)
    w_lo = min(w[w >= RIGID_TOL].min(), w_hi) / 10
    return np.logspace(np.log10(w_lo), np.log10(w_hi), 200)


def _check_method(method: str) -> None:
    if method not in ("truncate", "matchdc"):
        raise ParameterError(f"method must be 'truncate' or 'matchdc'; got {method!r}")


def modal_truncation(
    sys: ct.StateSpace,
    k: int,
    *,
    method: Literal["truncate", "matchdc"] = "truncate",
    freqs: np.ndarray | None = None,
) -> ReductionResult:
    """Keep the rigid modes and the ``k`` lowest other modes of a linear model.

    Parameters
    ----------
    sys : control.StateSpace
        A linear model, e.g. from :func:`flexctl.linearize` (open or closed loop).
    k : int
        Modes to keep beyond the rigid ones (a complex pair or a real pole each), >= 0.
    method : {"truncate", "matchdc"}
        ``"truncate"`` drops the other modes; ``"matchdc"`` keeps their static
        response in ``D`` (residualisation, ``D - C2 A22^-1 B2``).
    freqs : ndarray, optional
        Frequency grid in rad/s for the error; by default the band the reduced
        model claims: from a tenth of the lowest non-rigid pole to 1.1 times the
        last kept pole (half the first pole when ``k = 0``).

    Returns
    -------
    ReductionResult
    """
    _check_method(method)
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
        raise ParameterError(f"k must be an integer >= 0; got {k!r}")
    A = np.asarray(sys.A, dtype=float)
    lam = np.linalg.eigvals(A)
    modes = np.sort(np.abs(lam[(lam.imag >= 0) & (np.abs(lam) >= RIGID_TOL)]))
    if k > modes.size:
        raise ParameterError(f"k must be <= {modes.size} (the non-rigid modes); got {k}")
    if k == modes.size:  # nothing dropped
        w_cut = w_hi = 2 * modes[-1] if k else 1.0
    elif k == 0:  # rigid modes only: a model valid well below the first mode
        w_cut, w_hi = np.sqrt(RIGID_TOL * modes[0]), 0.5 * modes[0]
    else:
        if np.isclose(modes[k - 1], modes[k], rtol=1e-9):
            raise DesignError(f"modes {k} and {k + 1} have the same frequency; choose another k")
        w_cut = np.sqrt(modes[k - 1] * modes[k])
        w_hi = min(1.1 * modes[k - 1], w_cut)
    sdim, T11, T22, V, Vinv = _split(A, lambda re, im: np.hypot(re, im) < w_cut)
    B, C, D = Vinv @ sys.B, sys.C @ V, np.asarray(sys.D, dtype=float)
    Br, Cr, Dr = B[:sdim], C[:, :sdim], D
    if method == "matchdc" and sdim < A.shape[0]:
        Dr = D - C[:, sdim:] @ np.linalg.solve(T22, B[sdim:])  # D - C2 A22^-1 B2
    red = _named(sys, T11, Br, Cr, Dr, f"{sys.name}_modal{k}")
    w = _grid(lam, w_hi, freqs)
    err = frequency_response_error(sys, red, w)
    return ReductionResult(sys=red, error=float(err.max()), errors=err, freqs=w,
                           to_reduced=Vinv[:sdim], to_full=V[:, :sdim], method=method)


def _balanced_truncation(A, B, C, order):
    """Square-root balanced truncation of a stable (A, B, C): returns (Ar, Br, Cr, Tl, Tr, hsv)."""
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)    # A P + P A' + B B' = 0
    Q = scipy.linalg.solve_continuous_lyapunov(A.T, -C.T @ C)  # A'Q + Q A + C'C = 0
    def factor(G):
        s, U = np.linalg.eigh(0.5 * (G + G.T))
        return U * np.sqrt(np.clip(s, 0.0, None))               # G = L L'
    Lc, Lo = factor(P), factor(Q)
    U, hsv, Vt = np.linalg.svd(Lo.T @ Lc)
    if order > 0 and hsv[order - 1] <= 1e-14 * hsv[0]:
        raise DesignError(f"order {order} exceeds the minimal order of the stable part")
    s = 1.0 / np.sqrt(hsv[:order])
    Tr = Lc @ Vt[:order].T * s                                  # x = Tr z
    Tl = (U[:, :order] * s).T @ Lo.T                            # z = Tl x, Tl Tr = I
    return Tl @ A @ Tr, Tl @ B, C @ Tr, Tl, Tr, hsv


def balanced_reduction(
    sys: ct.StateSpace,
    order: int,
    *,
    method: Literal["truncate", "matchdc"] = "truncate",
    freqs: np.ndarray | None = None,
) -> ReductionResult:
    """Balanced reduction of the stable part, rigid modes kept in full.

    Balanced truncation needs a stable system. The free arm has rigid poles at
    0: they are split off (block diagonalisation) and kept exactly, and the
    stable rest is reduced by the square-root method on scipy's Lyapunov solver
    (the same result whether slycot is installed or not). Undamped flexible modes
    (no structural damping, open loop) are not stable, so the method does not
    apply: add damping or reduce a closed loop.

    Parameters
    ----------
    sys : control.StateSpace
    order : int
        Total order of the reduced model, rigid states included.
    method : {"truncate", "matchdc"}
        ``"matchdc"`` residualises the dropped balanced states (DC gain of the
        stable part kept).
    freqs : ndarray, optional
        Frequency grid in rad/s; by default from a tenth of the lowest
        non-rigid pole to 1.1 times the largest pole of the reduced model.

    Returns
    -------
    ReductionResult

    Raises
    ------
    DesignError
        If ``sys`` has poles on or right of the imaginary axis other than rigid ones.
    """
    _check_method(method)
    A = np.asarray(sys.A, dtype=float)
    n = A.shape[0]
    lam = np.linalg.eigvals(A)
    rigid = np.abs(lam) < RIGID_TOL
    unstable = ~rigid & (lam.real >= -1e-8 * np.abs(lam))
    if np.any(unstable):
        raise DesignError(
            f"balanced reduction needs the non-rigid poles stable; {int(unstable.sum())} are "
            "on or right of the imaginary axis (undamped modes?): add structural damping or "
            "reduce a closed loop"
        )
    n_rigid = int(rigid.sum())
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) \
            or not n_rigid <= order <= n:
        raise ParameterError(f"order must be an integer in [{n_rigid}, {n}]; got {order!r}")
    sdim, T11, T22, V, Vinv = _split(A, lambda re, im: np.hypot(re, im) < RIGID_TOL)
    B, C, D = Vinv @ sys.B, sys.C @ V, np.asarray(sys.D, dtype=float)
    A2, B2, C2 = T22, B[sdim:], C[:, sdim:]
    r = order - sdim
    # the square-root method here, with or without slycot: one result whatever is installed,
    # and a state map (python-control's balred through slycot returns none)
    Ar, Br, Cr, Tl, Tr, hsv = _balanced_truncation(A2, B2, C2, n - sdim)
    Dr = D
    if method == "matchdc" and r < n - sdim:  # singular perturbation of balanced states
        A11, A12, A21, A22 = Ar[:r, :r], Ar[:r, r:], Ar[r:, :r], Ar[r:, r:]
        B1b, B2b, C1b, C2b = Br[:r], Br[r:], Cr[:, :r], Cr[:, r:]
        Ar = A11 - A12 @ np.linalg.solve(A22, A21)
        Br = B1b - A12 @ np.linalg.solve(A22, B2b)
        Cr = C1b - C2b @ np.linalg.solve(A22, A21)
        Dr = D - C2b @ np.linalg.solve(A22, B2b)
    else:
        Ar, Br, Cr = Ar[:r, :r], Br[:r], Cr[:, :r]
    Tl, Tr = Tl[:r], Tr[:, :r]
    nr = sdim + r
    Af = np.zeros((nr, nr))
    Af[:sdim, :sdim], Af[sdim:, sdim:] = T11, Ar
    Bf = np.vstack((B[:sdim], Br))
    Cf = np.hstack((C[:, :sdim], Cr))
    red = _named(sys, Af, Bf, Cf, Dr, f"{sys.name}_bal{order}")
    to_red = np.vstack((Vinv[:sdim], Tl @ Vinv[sdim:]))
    to_full = np.hstack((V[:, :sdim], V[:, sdim:] @ Tr))
    lam_r = np.abs(np.linalg.eigvals(Af))
    w_hi = 1.1 * lam_r.max() if lam_r.max() >= RIGID_TOL else 0.5 * np.abs(lam[~rigid]).min()
    w = _grid(lam, w_hi, freqs)
    err = frequency_response_error(sys, red, w)
    return ReductionResult(sys=red, error=float(err.max()), errors=err, freqs=w,
                           to_reduced=to_red, to_full=to_full, method=f"balanced_{method}",
                           hankel_singular_values=hsv)
