r"""Frequency responses of large linear systems and stability margins read from them.

:class:`FrequencyResponse` evaluates :math:`H = C (sI - A)^{-1} B + D` (``s = j\omega``,
or ``z = e^{j\omega T}`` when sampled) through one eigendecomposition of ``A``, so a
closed loop of the 16+16 arm costs little per frequency. Margins are read from that
response, never from polynomial roots (which lose every digit for more than a few
elements per link):

* :func:`frequency_grid`: a log grid refined around every lightly damped pole, so a
  resonance of damping ratio 1e-4 is resolved as well as one of 0.5;
* :func:`loop_crossovers`: every gain crossover (``|l| = 1``, a phase margin) and every
  phase crossover (``l`` on the negative real axis, a gain margin) of a SISO loop
  transfer ``l``, located on the grid and refined by :func:`scipy.optimize.brentq`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

__all__ = ["FrequencyResponse", "frequency_grid", "loop_crossovers", "Crossover", "LoopMargins",
           "summarize_crossovers", "pole_damping", "gain_crossover"]


def pole_damping(poles: np.ndarray, dt: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequency (rad/s) and damping ratio of poles (s-plane, or z-plane with ``dt``).

    A z-plane pole is mapped by ``s = log(z) / dt`` (frequencies fold into the Nyquist band);
    a pole at z = 0 gets an infinite frequency and damping ratio 1.
    """
    p = np.asarray(poles, dtype=complex)
    if dt is not None:
        with np.errstate(divide="ignore"):
            p = np.where(p == 0, -np.inf, np.log(np.where(p == 0, 1.0, p)) / dt)
    wn = np.abs(p)
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = np.where(wn > 0, -p.real / np.where(np.isfinite(wn) & (wn > 0), wn, 1.0), 1.0)
    zeta = np.where(np.isinf(wn), 1.0, zeta)
    return wn, zeta


class FrequencyResponse:
    """``H(w) = C (x I - A)^{-1} B + D`` at many frequencies, ``x = jw`` or ``exp(jwT)``.

    Parameters
    ----------
    A, B, C, D : ndarray
        Shapes (n, n), (n, m), (p, n), (p, m).
    dt : float or None
        Sample time in s of a discrete system.

    Notes
    -----
    With ``A = V diag(lambda) V^{-1}`` the response is ``(C V) diag(1 / (x - lambda))
    (V^{-1} B) + D``: one O(n^3) factorisation, then O(n p m) per frequency. When ``V`` is
    ill-conditioned (a defective ``A``), each frequency is solved directly on the Hessenberg
    form instead (slower, exact).
    """

    def __init__(self, A, B, C, D, dt: float | None = None) -> None:
        self.A = np.asarray(A, dtype=float)
        self.B = np.asarray(B, dtype=float)
        self.C = np.asarray(C, dtype=float)
        self.D = np.asarray(D, dtype=float)
        self.dt = dt
        n = self.A.shape[0]
        self.poles, V = np.linalg.eig(self.A) if n else (np.zeros(0, complex), np.eye(0))
        self._modal = n == 0 or np.linalg.cond(V) < 1e8
        if self._modal:
            self._CV = self.C @ V
            self._WB = np.linalg.solve(V, self.B) if n else np.zeros((0, self.B.shape[1]))
        else:
            H, Q = scipy.linalg.hessenberg(self.A, calc_q=True)
            self._H, self._QB, self._CQ = H, Q.T @ self.B, self.C @ Q

    def variable(self, omega: np.ndarray) -> np.ndarray:
        """``jw`` or ``exp(jw dt)`` for frequencies ``omega`` in rad/s."""
        w = np.asarray(omega, dtype=float)
        return 1j * w if self.dt is None else np.exp(1j * w * self.dt)

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        """Response at ``omega`` (rad/s, shape (F,)): complex array of shape (F, p, m)."""
        x = np.atleast_1d(self.variable(omega))
        if self._modal:
            with np.errstate(divide="ignore", invalid="ignore"):
                g = 1.0 / (x[:, None] - self.poles[None, :])  # (F, n)
            return np.einsum("pn,fn,nm->fpm", self._CV, g, self._WB) + self.D
        n = self.A.shape[0]
        out = np.empty((x.size,) + self.D.shape, dtype=complex)
        for k, xk in enumerate(x):  # (x I - H) y = Q^T B, H Hessenberg
            out[k] = self._CQ @ np.linalg.solve(xk * np.eye(n) - self._H, self._QB) + self.D
        return out


def frequency_grid(poles: np.ndarray, dt: float | None, *, points: int = 400,
                   f_min: float | None = None, f_max: float | None = None,
                   light: float = 0.3) -> np.ndarray:
    """Frequencies in rad/s, log-spaced, refined around every lightly damped pole.

    Parameters
    ----------
    poles : ndarray
        Poles of the system (s- or z-plane).
    dt : float or None
        Sample time in s; the grid then ends at the Nyquist frequency ``pi / dt``.
    points : int
        Points of the log grid.
    f_min, f_max : float, optional
        Band in Hz; by default from a decade below the slowest pole to three times the
        fastest (continuous) or Nyquist (sampled).
    light : float
        Poles with a damping ratio below this get 41 extra points across
        ``w_d +- 6 zeta w_n`` (its resonance) and the damped frequency itself.
    """
    wn, zeta = pole_damping(poles, dt)
    finite = np.isfinite(wn) & (wn > 1e-6)
    w_lo = 0.1 * np.min(wn[finite]) if finite.any() else 1e-2
    w_hi = 3.0 * np.max(wn[finite]) if finite.any() else 1e3
    if dt is not None:
        w_hi = np.pi / dt
    w_lo = 2 * np.pi * f_min if f_min is not None else min(w_lo, 2 * np.pi * 0.01)
    w_hi = 2 * np.pi * f_max if f_max is not None else w_hi
    grid = [np.logspace(np.log10(w_lo), np.log10(w_hi), points)]
    for w, z in zip(wn[finite], zeta[finite]):
        if z < light:
            wd = w * np.sqrt(max(1.0 - z * z, 0.0))
            half = max(6.0 * abs(z) * w, 1e-9 * w)
            grid.append(wd + half * np.linspace(-1.0, 1.0, 41))
            grid.append(np.array([wd]))
    g = np.unique(np.concatenate(grid))
    return g[(g >= w_lo) & (g <= w_hi)]


@dataclass(frozen=True)
class Crossover:
    """One crossover of a SISO loop transfer ``l``.

    Attributes
    ----------
    kind : {"gain", "phase"}
        ``"gain"``: ``|l| = 1`` (gives a phase margin); ``"phase"``: ``l`` real and
        negative (gives a gain margin).
    frequency : float
        In rad/s.
    gain_margin : float
        ``1 / |l|`` at a phase crossover (< 1: the gain may only shrink by that factor), nan
        at a gain crossover.
    phase_margin_deg : float
        At a gain crossover, the smallest phase change in degrees that puts ``l`` on -1
        there, ``180 - |arg l|`` in [0, 180] (``arg l`` in (-180, 180]); nan otherwise.
        It is never negative: a crossover far from -1 has a large margin whichever way
        the phase would have to turn, and whether the loop is stable is the closed loop's
        poles' business (:attr:`LoopMargins.classical`), not the sign of a margin.
    direction : str
        At a gain crossover, ``"lag"`` when a phase lag of :attr:`phase_margin_deg` puts
        ``l`` on -1 (the classical case, ``arg l`` in [-180, 0]), ``"lead"`` when a phase
        lead does; "" at a phase crossover.
    """

    kind: str
    frequency: float
    gain_margin: float
    phase_margin_deg: float
    direction: str = ""


def gain_crossover(frequency: float, lc: complex) -> Crossover:
    """The gain crossover at ``frequency`` (rad/s) where the loop transfer is ``lc`` (``|lc| = 1``).

    Its phase margin is the smallest rotation of ``lc`` onto -1, ``180 - |arg lc|`` in
    degrees, lag when ``arg lc <= 0`` and lead otherwise (see :class:`Crossover`).
    """
    arg = float(np.degrees(np.angle(lc)))
    return Crossover("gain", float(frequency), float("nan"), 180.0 - abs(arg),
                     "lag" if arg <= 0.0 else "lead")


def _refine(f: Callable[[float], float], a: float, b: float) -> float:
    try:
        return float(scipy.optimize.brentq(f, a, b, xtol=1e-12 * max(a, 1e-12), rtol=1e-12))
    except ValueError:  # no sign change on the exact response: keep the grid's midpoint
        return 0.5 * (a + b)


def loop_crossovers(loop: Callable[[np.ndarray], np.ndarray], omega: np.ndarray
                    ) -> list[Crossover]:
    """Every gain and phase crossover of a SISO loop transfer, by frequency.

    Parameters
    ----------
    loop : callable
        ``loop(omega) -> l`` complex, shape (F,), for frequencies in rad/s.
    omega : ndarray
        Grid in rad/s (e.g. :func:`frequency_grid`); crossovers between grid points are
        found by a sign change and refined on the exact response.

    Returns
    -------
    list of Crossover
        Sorted by frequency. A phase crossover is a sign change of ``Im l`` where ``Re l <
        0``; no phase unwrapping is needed, so resonances cannot confuse it.
    """
    w = np.asarray(omega, dtype=float)
    lw = loop(w)
    ok = np.isfinite(lw)
    out = []
    mag = np.log(np.abs(np.where(ok, lw, 1.0)))

    def logmag(x):
        return float(np.log(np.abs(loop(np.array([x]))[0])))

    def imag(x):
        return float(loop(np.array([x]))[0].imag)

    for k in range(w.size - 1):
        if not (ok[k] and ok[k + 1]):
            continue
        if mag[k] == 0.0 or mag[k] * mag[k + 1] < 0:
            wc = w[k] if mag[k] == 0.0 else _refine(logmag, w[k], w[k + 1])
            out.append(gain_crossover(wc, loop(np.array([wc]))[0]))
        im0, im1 = lw[k].imag, lw[k + 1].imag
        if (im0 == 0.0 or im0 * im1 < 0) and min(lw[k].real, lw[k + 1].real) < 0:
            wc = w[k] if im0 == 0.0 else _refine(imag, w[k], w[k + 1])
            lc = loop(np.array([wc]))[0]
            if lc.real < 0 and abs(lc) > 1e-6:  # a crossing at negligible gain means nothing
                out.append(Crossover("phase", wc, float(1.0 / abs(lc)), float("nan")))
    return sorted(out, key=lambda c: c.frequency)


@dataclass(frozen=True)
class LoopMargins:
    """Stability margins of one loop, broken at one signal with the other loops closed.

    Attributes
    ----------
    joint : int
        Loop number (1-based: joint 1 or 2 at the plant input, or the measured signal's
        position at the outputs).
    gain_margin : float
        The gain margin closest to 1 (in dB) over all phase crossovers (a factor;
        ``inf`` if ``l`` never crosses the negative real axis).
    phase_margin_deg : float
        The smallest phase margin in degrees over all gain crossovers, in [0, 180]
        (``inf`` if ``|l|`` never crosses 1; see :attr:`Crossover.phase_margin_deg`).
    stability_margin : float
        Smallest distance of ``l`` to -1 over frequency, ``1 / max |1 / (1 + l)|``.
    phase_crossover : float
        Frequency of :attr:`gain_margin` in rad/s (nan if none).
    gain_crossover : float
        Frequency of :attr:`phase_margin_deg` in rad/s (nan if none).
    crossovers : tuple of Crossover
        Every crossover, by frequency.
    unstable_poles : int
        Unstable poles of ``l`` itself (the plant with this loop open, the others
        closed). If nonzero, the classical margins do not apply: the closed loop's
        stability needs that many encirclements of -1, not distance from it.
    signal : str
        Name of the signal the loop is broken at.
    bandwidth_crossover : float
        The lowest gain crossover in rad/s, where the loop's bandwidth is (nan if none).
    bandwidth_phase_margin_deg : float
        The phase margin there, in degrees; the crossovers above it come from resonances.
    closed_loop_stable : bool
        Whether the closed loop the margins are read on is stable. When it is not, a
        margin measures the distance to an instability the loop already has, and
        :attr:`classical` is False.
    """

    joint: int
    gain_margin: float
    phase_margin_deg: float
    stability_margin: float
    phase_crossover: float
    gain_crossover: float
    crossovers: tuple[Crossover, ...] = ()
    unstable_poles: int = 0
    signal: str = ""
    bandwidth_crossover: float = float("nan")
    bandwidth_phase_margin_deg: float = float("nan")
    closed_loop_stable: bool = True

    @property
    def classical(self) -> bool:
        """True when the closed loop and the loop transfer are both stable, so gain and phase
        margins mean what they say (the distance to an instability the loop does not have)."""
        return self.unstable_poles == 0 and self.closed_loop_stable


def summarize_crossovers(joint: int, crossings: list[Crossover], stability_margin: float,
                         unstable_poles: int = 0, signal: str = "", *,
                         closed_loop_stable: bool = True) -> LoopMargins:
    """:class:`LoopMargins` from every crossover: worst gain margin (in dB) and phase margin."""
    gms = [c for c in crossings if c.kind == "phase"]
    pms = [c for c in crossings if c.kind == "gain"]
    gm = min(gms, key=lambda c: abs(np.log(c.gain_margin)), default=None)
    pm = min(pms, key=lambda c: c.phase_margin_deg, default=None)
    return LoopMargins(joint=joint,
                       gain_margin=float("inf") if gm is None else gm.gain_margin,
                       phase_margin_deg=float("inf") if pm is None else pm.phase_margin_deg,
                       stability_margin=float(stability_margin),
                       phase_crossover=float("nan") if gm is None else gm.frequency,
                       gain_crossover=float("nan") if pm is None else pm.frequency,
                       crossovers=tuple(crossings), unstable_poles=int(unstable_poles),
                       signal=signal,
                       bandwidth_crossover=pms[0].frequency if pms else float("nan"),
                       bandwidth_phase_margin_deg=pms[0].phase_margin_deg if pms else float("nan"),
                       closed_loop_stable=bool(closed_loop_stable))
