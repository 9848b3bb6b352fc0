r"""Exact peaks and crossings of frequency responses: the Hamiltonian (level-set) method.

A frequency grid, however refined, can step over a resonance or over two crossings of the
negative real axis a few mHz apart. The functions here find them from eigenvalues instead:

* :func:`level_crossings`: every frequency where a singular value of ``G`` equals
  ``gamma``. They are the imaginary-axis zeros of :math:`\Phi(s) = G^\sim(s) G(s) -
  \gamma^2 I`, ``G~(s) = G(-s)^T``, i.e. the imaginary generalised eigenvalues of

  .. math::

      \begin{bmatrix} A & 0 & B \\ -C^T C & -A^T & -C^T D \\ D^T C & B^T & D^T D - \gamma^2 I
      \end{bmatrix} - \lambda \begin{bmatrix} I & & \\ & I & \\ & & 0 \end{bmatrix},

  which needs no inverse of :math:`D^T D - \gamma^2 I`.
* :func:`linf_norm`: :math:`\|G\|_\infty = \max_\omega \sigma_{max}(G(j\omega))` by the
  Boyd-Balakrishnan / Bruinsma-Steinbuch bisection on those level sets: from a lower bound
  :math:`\gamma_{lb}`, the level :math:`(1 + 2\,tol)\gamma_{lb}` either has no crossing (so
  it bounds the norm from above) or its crossings bracket the frequencies where
  :math:`\sigma_{max}` exceeds it, and the midpoints raise the lower bound (quadratic
  convergence).
* :func:`axis_crossings`: every frequency where a SISO ``l(jw)`` is real, the imaginary
  zeros of ``l(s) - l(-s)`` (a system of twice the order).

A sampled system (``dt``) is mapped to continuous time by the bilinear transform :math:`z =
(1 + s) / (1 - s)`, which carries the unit circle onto the imaginary axis (:math:`e^{j\theta}
\leftrightarrow j \tan(\theta / 2)`) and keeps every value of the response; the frequencies
are mapped back. Candidates from the eigenvalues are then polished by
:func:`scipy.optimize.brentq` on the exact response, and kept only if the response says so:
an eigenvalue that is spurious (an uncontrollable undamped mode, round-off) costs one
evaluation and never adds a crossing.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.linalg
import scipy.optimize

__all__ = ["linf_norm", "level_crossings", "axis_crossings", "bilinear", "sigma_max"]

#: |Re lambda| / |lambda| below which a generalised eigenvalue counts as imaginary (loose on
#: purpose: every candidate is checked on the exact response).
AXIS_TOL = 1e-5
#: |Re lambda| / |lambda| below which :func:`linf_norm` also maximises the response near
#: Im lambda (two crossings that nearly coincide leave the axis by round-off).
NEAR_AXIS = 1e-2


def bilinear(A, B, C, D) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    r"""Continuous system with the same response on the imaginary axis as a discrete one.

    With :math:`z = (1 + s) / (1 - s)`: :math:`A_c = (A + I)^{-1}(A - I)`, :math:`B_c =
    \sqrt2 (A + I)^{-1} B`, :math:`C_c = \sqrt2 C (A + I)^{-1}`, :math:`D_c = D - C (A +
    I)^{-1} B`; :math:`G_c(j\nu) = G_d(e^{j\theta})` for :math:`\nu = \tan(\theta / 2)`.

    Raises
    ------
    numpy.linalg.LinAlgError
        When ``A`` has an eigenvalue at -1 (a pole at the Nyquist frequency).
    """
    A, B, C, D = (np.asarray(m, dtype=float) for m in (A, B, C, D))
    n = A.shape[0]
    Ap = A + np.eye(n)
    if n and np.linalg.cond(Ap) > 1e12:
        raise np.linalg.LinAlgError("a pole at z = -1: no bilinear image")
    FB = np.linalg.solve(Ap, B)  # (A + I)^-1 B
    CF = np.linalg.solve(Ap.T, C.T).T  # C (A + I)^-1
    Ac = np.linalg.solve(Ap, A - np.eye(n))
    return Ac, np.sqrt(2.0) * FB, np.sqrt(2.0) * CF, D - C @ FB


def _to_nu(omega, dt):
    return np.asarray(omega, dtype=float) if dt is None else np.tan(0.5 * np.asarray(omega) * dt)


def _to_omega(nu, dt):
    return np.asarray(nu, dtype=float) if dt is None else 2.0 * np.arctan(np.asarray(nu)) / dt


class _System:
    """A continuous (or bilinear-mapped) system, scaled in frequency."""

    def __init__(self, A, B, C, D, dt):
        A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, D))
        if A.size == 0:
            A = np.zeros((0, 0))
            B, C = np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0))
        self.dt = dt
        if dt is not None:
            A, B, C, D = bilinear(A, B, C, D)
        n = A.shape[0]
        if n:
            # scale s = w0 sigma so that the poles' magnitudes straddle 1 (no balancing: a
            # round-off entry of A would make its diagonal scaling huge)
            mags = np.abs(np.linalg.eigvals(A))
            mags = mags[mags > 1e-12 * max(mags.max(initial=0.0), 1e-300)]
            self.w0 = float(np.exp(np.mean(np.log(mags)))) if mags.size else 1.0
        else:
            self.w0 = 1.0
        self.A, self.B, self.C, self.D = A / self.w0, B, C / self.w0, D
        self.poles = np.linalg.eigvals(self.A) if n else np.zeros(0, complex)

    def response(self, sigma: np.ndarray) -> np.ndarray:
        """G at s = j sigma (scaled frequency), shape (F, p, m)."""
        sig = np.atleast_1d(np.asarray(sigma, dtype=float))
        n = self.A.shape[0]
        out = np.empty((sig.size,) + self.D.shape, dtype=complex)
        for k, s in enumerate(sig):
            out[k] = self.D if n == 0 else (
                self.C @ np.linalg.solve(1j * s * np.eye(n) - self.A, self.B) + self.D)
        return out

    def sigma_max(self, sigma) -> np.ndarray:
        with np.errstate(all="ignore"):
            return np.linalg.svd(self.response(sigma), compute_uv=False)[:, 0]

    def level_eigenvalues(self, gamma: float) -> np.ndarray:
        """Finite generalised eigenvalues of the level-gamma pencil (scaled frequencies)."""
        A, B, C, D = self.A, self.B, self.C, self.D
        n, m = A.shape[0], B.shape[1]
        Z = np.zeros
        M = np.block([[A, Z((n, n)), B],
                      [-C.T @ C, -A.T, -C.T @ D],
                      [D.T @ C, B.T, D.T @ D - gamma**2 * np.eye(m)]])
        N = np.diag(np.concatenate((np.ones(2 * n), np.zeros(m))))
        lam = scipy.linalg.eigvals(M, N)
        return lam[np.isfinite(lam)]

    def level(self, gamma: float) -> np.ndarray:
        """Scaled frequencies >= 0 where a singular value equals gamma (candidates, sorted)."""
        return _imaginary(self.level_eigenvalues(gamma))

    def axis(self) -> np.ndarray:
        """Scaled frequencies >= 0 where the SISO response is real: zeros of l(s) - l(-s)."""
        A, b, c = self.A, self.B[:, :1], self.C[:1]
        n = A.shape[0]
        A2 = scipy.linalg.block_diag(A, -A)
        M = np.block([[A2, np.vstack((b, b))], [np.hstack((c, c)), np.zeros((1, 1))]])
        N = np.diag(np.concatenate((np.ones(2 * n), [0.0])))
        return _imaginary(scipy.linalg.eigvals(M, N))


def _imaginary(lam: np.ndarray) -> np.ndarray:
    lam = lam[np.isfinite(lam)]
    on = np.abs(lam.real) <= AXIS_TOL * np.maximum(np.abs(lam), 1e-3)
    nu = np.abs(lam[on].imag)
    return np.unique(nu)


def sigma_max(A, B, C, D, omega, dt: float | None = None) -> np.ndarray:
    """Largest singular value of ``G`` at frequencies ``omega`` in rad/s (shape (F,))."""
    s = _System(A, B, C, D, dt)
    return s.sigma_max(_to_nu(omega, dt) / s.w0)


def _start(sys: _System) -> np.ndarray:
    """Where to look first: 0, the poles' frequencies, the band's end."""
    p = sys.poles
    cand = [0.0, 1e6]
    if p.size:
        cand += list(np.abs(p.imag)) + list(np.abs(p))
    return np.unique(np.asarray(cand, dtype=float))


def linf_norm(A, B, C, D, dt: float | None = None, *, tol: float = 1e-10,
              max_iter: int = 60) -> tuple[float, float]:
    r"""L-infinity norm :math:`\max_\omega \sigma_{max}(G)` and where it is reached.

    Parameters
    ----------
    A, B, C, D : array_like
        State-space matrices, shapes (n, n), (n, m), (p, n), (p, m).
    dt : float, optional
        Sample time in s of a discrete system (the response on the unit circle, up to the
        Nyquist frequency ``pi / dt``).
    tol : float
        Relative tolerance: the true norm lies in ``[gamma, (1 + 2 tol) gamma]``.
    max_iter : int
        Most bisection steps (each one eigenvalue problem of size ``2n + m``).

    Returns
    -------
    gamma : float
        The norm (``inf`` for a pole on the imaginary axis or unit circle that shows).
    omega : float
        Frequency of the peak in rad/s.

    Notes
    -----
    The H-infinity norm of a stable system; for an unstable one without poles on the axis
    the same number is its L-infinity norm (the peak of its frequency response). Where two
    crossings of a level nearly coincide (the top of a sharp resonance) their eigenvalues
    leave the axis by round-off; every eigenvalue within :data:`NEAR_AXIS` of it is
    therefore a candidate too, and the response is maximised locally around it.
    """
    try:
        sys = _System(A, B, C, D, dt)
    except np.linalg.LinAlgError:  # a pole at Nyquist
        return float("inf"), float(np.pi / dt)
    w0 = sys.w0
    cand = _start(sys)
    vals = sys.sigma_max(cand)
    if dt is not None:  # nu = inf is the Nyquist frequency: the value there is D_c's
        cand = np.append(cand, np.inf)
        vals = np.append(vals, np.linalg.norm(sys.D, 2) if sys.D.size else 0.0)
    if not np.all(np.isfinite(vals)):
        k = int(np.nonzero(~np.isfinite(vals))[0][0])
        return float("inf"), float(_to_omega(cand[k] * w0, dt))
    k = int(np.argmax(vals))
    best, where = float(vals[k]), float(cand[k])
    if sys.A.shape[0] == 0 or best == 0.0:
        return best, float(_to_omega(where * w0, dt))

    def consider(points):
        nonlocal best, where
        v = sys.sigma_max(points)
        bad = ~np.isfinite(v)
        if bad.any():
            return float(points[np.nonzero(bad)[0][0]])
        k = int(np.argmax(v))
        if v[k] > best:
            best, where = float(v[k]), float(points[k])
        return None

    searched: list[tuple[float, float]] = []
    for _ in range(max_iter):
        before = best
        gamma = (1.0 + 2.0 * tol) * best
        lam = sys.level_eigenvalues(gamma)
        near = lam[np.abs(lam.real) <= NEAR_AXIS * np.maximum(np.abs(lam), 1e-3)]
        if near.size == 0:
            break  # no crossing: gamma bounds the norm from above
        nu = np.unique(np.abs(near.imag))
        pts = np.unique(np.concatenate((nu, [0.0])))
        mids = 0.5 * (pts[:-1] + pts[1:]) if pts.size > 1 else pts
        hit = consider(np.concatenate((mids, nu)))
        if hit is not None:
            return float("inf"), float(_to_omega(hit * w0, dt))
        off = near[(near.imag > 0) & (np.abs(near.real) > AXIS_TOL * np.abs(near))]
        for lm in off:  # off the axis by round-off: the top of a resonance may be nearby
            c, r = lm.imag, 4.0 * abs(lm.real) + 1e-12 * abs(lm)
            if c - r <= 0 or any(abs(c - c0) <= r0 for c0, r0 in searched):
                continue
            searched.append((c, r))
            res = scipy.optimize.minimize_scalar(lambda s: -sys.sigma_max(s)[0],
                                                 bounds=(c - r, c + r), method="bounded",
                                                 options={"xatol": 1e-13 * c})
            if -res.fun > best:
                best, where = float(-res.fun), float(res.x)
        if best <= before * (1.0 + tol):  # spurious candidates only
            break
    if np.isfinite(where):  # polish the frequency of the peak on the exact response
        lo, hi = where * (1 - 1e-6), where * (1 + 1e-6) + 1e-12
        res = scipy.optimize.minimize_scalar(lambda s: -sys.sigma_max(s)[0], bounds=(lo, hi),
                                             method="bounded", options={"xatol": 1e-14 * hi})
        if -res.fun > best:
            best, where = float(-res.fun), float(res.x)
    return best, float(_to_omega(where * w0, dt))


def _polish(f: Callable[[float], float], w: float, rel: float = 1e-12) -> float | None:
    """A root of ``f`` near ``w`` (brackets widened from 1e-11 to 1e-4 relative), else None."""
    f0 = f(w)
    if f0 == 0.0:
        return w
    for d in (1e-11, 1e-9, 1e-7, 1e-5, 1e-4):
        a, b = w * (1 - d), w * (1 + d)
        fa, fb = f(a), f(b)
        for x0, x1, g0, g1 in ((a, w, fa, f0), (w, b, f0, fb)):
            if np.isfinite(g0) and np.isfinite(g1) and g0 * g1 < 0:
                return float(scipy.optimize.brentq(f, x0, x1, xtol=rel * w, rtol=1e-15))
    return None


def level_crossings(A, B, C, D, gamma: float, dt: float | None = None) -> np.ndarray:
    """Frequencies in rad/s where the largest singular value of ``G`` crosses ``gamma``.

    Parameters
    ----------
    A, B, C, D : array_like
        State-space matrices.
    gamma : float
        The level (> 0).
    dt : float, optional
        Sample time in s of a discrete system.

    Returns
    -------
    ndarray
        Sorted frequencies in rad/s (each polished on the exact response).
    """
    sys = _System(A, B, C, D, dt)
    out = []
    for nu in sys.level(gamma):
        if nu <= 0.0:
            continue
        r = _polish(lambda s: float(sys.sigma_max(s)[0] - gamma), float(nu))
        if r is not None:
            out.append(r)
    return _distinct(_to_omega(np.asarray(out) * sys.w0, dt))


def _distinct(w: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Sorted values with those within ``rtol`` of the previous one dropped."""
    w = np.sort(np.asarray(w, dtype=float))
    keep = np.ones(w.size, dtype=bool)
    keep[1:] = np.diff(w) > rtol * np.abs(w[1:])
    return w[keep]


def axis_crossings(A, B, C, D, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every frequency where a SISO ``l(jw)`` (``l(e^{jwT})``) crosses the real axis.

    Parameters
    ----------
    A, B, C, D : array_like
        A SISO state-space realisation of ``l``.
    dt : float, optional
        Sample time in s of a discrete ``l``.

    Returns
    -------
    phase : ndarray
        Frequencies in rad/s (> 0) where ``Im l`` changes sign, polished.
    gain : ndarray
        Frequencies in rad/s where ``|l| = 1`` (:func:`level_crossings` at 1).
    """
    sys = _System(A, B, C, D, dt)

    def imag(s):
        v = sys.response(s)[0, 0, 0]
        return float(v.imag / abs(v)) if np.isfinite(v) and v != 0 else float("nan")

    out = []
    for nu in sys.axis():
        if nu <= 0.0:
            continue
        r = _polish(imag, float(nu))
        if r is not None:
            out.append(r)
    gain = []
    for nu in sys.level(1.0):
        if nu <= 0.0:
            continue
        r = _polish(lambda s: float(np.log(sys.sigma_max(s)[0])), float(nu))
        if r is not None:
            gain.append(r)
    return (_distinct(_to_omega(np.asarray(out) * sys.w0, dt)),
            _distinct(_to_omega(np.asarray(gain) * sys.w0, dt)))


def loop_crossings(A, B, C, D, dt: float | None = None, *, negligible: float = 1e-6) -> list:
    """Every gain and phase crossover of a SISO loop transfer ``l``, from its realisation.

    Parameters
    ----------
    A, B, C, D : array_like
        A SISO state-space realisation of ``l`` (shapes (n, n), (n, 1), (1, n), (1, 1)).
    dt : float, optional
        Sample time in s of a discrete ``l``.
    negligible : float
        A phase crossing where ``|l|`` is below this is dropped (a gain margin beyond
        ``1 / negligible`` means nothing), as in :func:`~flexctl.design.margins.loop_crossovers`.

    Returns
    -------
    list of Crossover
        Sorted by frequency (rad/s), duplicates within 1e-9 relative merged: phase
        crossovers (``l`` real and negative) with their gain margin ``1 / |l|``, gain
        crossovers (``|l| = 1``) with their phase margin ``180 - |arg l|`` in degrees
        (:func:`~flexctl.design.margins.gain_crossover`).
    """
    from .margins import Crossover, gain_crossover

    sys = _System(A, B, C, D, dt)
    phase, gain = axis_crossings(A, B, C, D, dt)

    def value(w):
        return complex(sys.response(_to_nu(w, dt) / sys.w0)[0, 0, 0])

    out = []
    for w in phase:
        lc = value(w)
        if np.isfinite(lc) and lc.real < 0 and abs(lc) > negligible:
            out.append(Crossover("phase", float(w), float(1.0 / abs(lc)), float("nan")))
    for w in gain:
        out.append(gain_crossover(float(w), value(w)))
    return merge_crossovers(out)


def merge_crossovers(*lists, rtol: float = 1e-9) -> list:
    """Crossovers of several lists by frequency, one of each kind within ``rtol`` kept."""
    every = sorted((c for lst in lists for c in lst), key=lambda c: c.frequency)
    out: list = []
    for c in every:
        if any(o.kind == c.kind and abs(o.frequency - c.frequency) <= rtol * c.frequency
               for o in out[-4:]):
            continue
        out.append(c)
    return out
