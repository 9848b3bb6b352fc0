r"""Stability of a family of frozen linear loops over the continuum of a scheduling variable.

A gain schedule is checked at a handful of angles at its peril: between two grid points the
interpolated gain and the arm's model both move, and a lightly damped mode can cross the
stability boundary and come back between any two angles one happens to test. This module
walks the variable instead, with steps that bracket every crossing.

**The step rule.** At an accepted angle :math:`\theta_0` the frozen closed-loop matrix
:math:`A_0 = A(\theta_0)` is diagonalised, :math:`A_0 = T \Lambda T^{-1}`, and each
eigenvalue's distance :math:`\delta_i` to the stability boundary is taken (the
damping-ratio cone :math:`\zeta = \zeta_{min}` in continuous time, the circle
:math:`|z| = 1 - \rho_{min}` for a sampled loop). By Gershgorin's theorem every
eigenvalue of :math:`A(\theta)` lies in one of the discs centred on the diagonal entries
of :math:`M = T^{-1} A(\theta) T` with the off-diagonal row sums as radii: a mode that
slides along the boundary (the usual motion of a lightly damped mode as the pose changes)
moves its disc's centre, not its radius. A step to :math:`\theta_1` is accepted when, at
:math:`\theta_1` and at the midpoint, every disc stays on its eigenvalue's side of the
boundary with at least :math:`\delta_i / 2` to spare (the half covers the variation
between the two evaluations of a smooth family; steps never straddle a point where the
family has a kink, such as a schedule's grid point), and halved otherwise. On an
accepted step no eigenvalue can cross the boundary, so every crossing lies in a step
that was refused down to ``resolution``; there the two ends are compared and a crossing
is located by bisection (:func:`scipy.optimize.brentq`) to ``resolution``.

What the walk assumes is smoothness on the scale of its largest step (``max_step``): a
crossing and return narrower than that, falling between a step's checks, can be missed.
The arm's model varies with the joint-2 angle through sines and cosines and a schedule's
gain linearly between its points, so a largest step of 0.01 rad (the default of
:meth:`~flexctl.design.scheduling.ScheduledLQRDesign.stability_over`) is two orders of
magnitude below the scale of either.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..errors import ParameterError

__all__ = ["ScheduleStability", "stability_over"]

#: Default smallest damping ratio (continuous) or distance to the unit circle (sampled) that
#: counts as stable: the same margin as :func:`flexctl.certify`.
MIN_MARGIN = 1e-4


def _margins(lam: np.ndarray, sampled: bool, margin: float) -> np.ndarray:
    """Signed distance of each eigenvalue to the boundary: > 0 inside the stable region."""
    if sampled:
        return (1.0 - margin) - np.abs(lam)
    c, s = np.sqrt(1.0 - margin**2), margin
    x, y = lam.real, np.abs(lam.imag)
    # the boundary rays are -margin * r +- i sqrt(1 - margin^2) r; the signed distance to the
    # line through the upper ray, and the unsigned one to the lower ray's line (a lower bound
    # of the distance to the cone, so the discs built from it never reach the boundary)
    upper = -(x * c + y * s)
    lower = np.abs(x * c - y * s)
    return np.where(upper > 0, np.minimum(upper, lower), upper)


def _discs_keep_side(M: np.ndarray, g0: np.ndarray, sampled: bool, margin: float) -> bool:
    """Whether every Gershgorin disc of ``M`` (in the modal basis of the step's start) keeps
    at least half of its eigenvalue's distance ``g0`` to the boundary, on the same side."""
    centre = np.diag(M)
    radius = np.sum(np.abs(M), axis=1) - np.abs(centre)
    g = _margins(centre, sampled, margin)
    same_side = np.all(np.sign(g) == np.sign(g0))
    return bool(same_side and np.all(np.abs(g) - radius >= 0.5 * np.abs(g0)))


@dataclass(frozen=True, eq=False)
class ScheduleStability:
    """What :func:`stability_over` found along the scheduling variable.

    Attributes
    ----------
    span : (float, float)
        The interval walked, in the variable's unit (rad for ``theta2``).
    sampled : bool
        Sampled loops (eigenvalues ``z``) or continuous (``s``).
    margin : float
        Smallest damping ratio (continuous) or distance to ``|z| = 1`` (sampled) counted as
        stable.
    theta : ndarray, shape (N,)
        Every value of the variable at which the loop was evaluated, sorted.
    abscissa : ndarray, shape (N,)
        ``max Re(s)`` in 1/s (continuous) or ``max |z|`` (sampled) at ``theta``.
    stable_at : ndarray of bool, shape (N,)
        Whether the loop meets the margin at ``theta``.
    unstable : tuple of (float, float)
        The ranges of the variable where the frozen loop does not meet the margin, their
        ends located to ``resolution``.
    resolution : float
        Width to which crossings are located and the smallest step.
    n_evaluations : int
        Frozen loops evaluated.
    """

    span: tuple[float, float]
    sampled: bool
    margin: float
    theta: np.ndarray
    abscissa: np.ndarray
    stable_at: np.ndarray
    unstable: tuple[tuple[float, float], ...]
    resolution: float
    n_evaluations: int

    @property
    def stable(self) -> bool:
        """True when the frozen loop meets the margin over the whole span."""
        return not self.unstable

    @property
    def worst(self) -> tuple[float, float]:
        """``(theta, abscissa)`` of the least stable evaluated loop."""
        i = int(np.argmax(self.abscissa))
        return float(self.theta[i]), float(self.abscissa[i])

    def __str__(self) -> str:
        lo, hi = self.span
        kind = "max |z|" if self.sampled else "max Re(s)"
        unit = "" if self.sampled else " 1/s"
        th, a = self.worst
        means = (f"|z| < 1 - {self.margin:g}" if self.sampled
                 else f"every damping ratio above {self.margin:g}")
        head = (f"frozen loops over [{lo:g}, {hi:g}] ({self.n_evaluations} evaluated, crossings "
                f"located to {self.resolution:g}; stable means {means}): ")
        if self.stable:
            return head + f"stable everywhere; worst {kind} {a:.6g}{unit} at {th:.4g}"
        ranges = ", ".join(f"[{a_:.4f}, {b_:.4f}]" for a_, b_ in self.unstable)
        return head + f"NOT stable on {ranges}; worst {kind} {a:.6g}{unit} at {th:.4g}"


def stability_over(
    closed_loop: Callable[[float], np.ndarray],
    span: tuple[float, float],
    *,
    sampled: bool,
    kinks: Sequence[float] = (),
    margin: float = MIN_MARGIN,
    resolution: float = 1e-4,
    max_step: float | None = None,
    max_evaluations: int = 200_000,
) -> ScheduleStability:
    """Walk ``span`` with steps that bracket every crossing of the stability boundary.

    Parameters
    ----------
    closed_loop : callable
        ``closed_loop(theta)`` -> the frozen closed-loop state matrix, shape (n, n), a
        smooth function of ``theta`` between the ``kinks``.
    span : (float, float)
        The interval of the variable to check, ``lo < hi``.
    sampled : bool
        ``True``: the matrices are sampled-data (stable inside ``|z| < 1 - margin``);
        ``False``: continuous (stable with every damping ratio above ``margin``).
    kinks : sequence of float
        Values where ``closed_loop`` is only continuous (a schedule's grid points); no step
        straddles one.
    margin : float
        See ``sampled``; 1e-4 by default (as :func:`flexctl.certify`).
    resolution : float
        Smallest step, and the width to which crossings are located, in the variable's unit.
    max_step : float, optional
        Largest step (``(hi - lo) / 256`` by default): the scale on which the family is
        assumed smooth, so that the checks at a step's midpoint and end speak for the whole
        step. A feature narrower than this (a crossing and return within it) can be missed.
    max_evaluations : int
        Refuse to go on past this many evaluations (a family that needs more is reported,
        not walked for ever).

    Returns
    -------
    ScheduleStability

    Raises
    ------
    ParameterError
        On a bad span, margin or resolution, or when the walk needs more than
        ``max_evaluations`` loops.
    """
    lo, hi = (float(v) for v in span)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ParameterError(f"span must be two finite values lo < hi; got {span!r}")
    if not 0.0 <= margin < 1.0:
        raise ParameterError(f"margin must be in [0, 1); got {margin:g}")
    if not (np.isfinite(resolution) and 0.0 < resolution < hi - lo):
        raise ParameterError(f"resolution must be in (0, {hi - lo:g}); got {resolution:g}")
    max_step = (hi - lo) / 256 if max_step is None else float(max_step)
    if not (np.isfinite(max_step) and resolution <= max_step):
        raise ParameterError(f"max_step must be finite and >= resolution ({resolution:g}); "
                             f"got {max_step:g}")
    stops = np.unique(np.concatenate(([lo, hi], [k for k in kinks if lo < k < hi])))
    count = 0
    seen: dict[float, np.ndarray] = {}

    def eig(th: float) -> np.ndarray:
        nonlocal count
        if th not in seen:
            if count >= max_evaluations:
                raise ParameterError(f"the loops over [{lo:g}, {hi:g}] need more than "
                                     f"max_evaluations = {max_evaluations} evaluations at "
                                     f"resolution {resolution:g}; raise one of them")
            count += 1
            A = np.asarray(closed_loop(th), dtype=float)
            seen[th] = A
        return seen[th]

    def assess(th: float) -> tuple[float, float]:
        """The least signed margin (> 0: stable) and max |z| or max Re(s), one eigensolve."""
        lam = np.linalg.eigvals(eig(th))
        return (float(np.min(_margins(lam, sampled, margin))),
                float(np.max(np.abs(lam)) if sampled else np.max(lam.real)))

    def worst_margin(th: float) -> float:
        return assess(th)[0]

    m0, a0 = assess(lo)
    theta, marg, absc = [lo], [m0], [a0]
    crossings: list[float] = []
    h = max_step
    for a, b in zip(stops[:-1], stops[1:]):
        th0 = float(a)
        while th0 < b:
            A0 = eig(th0)
            lam, T = np.linalg.eig(A0)
            g0 = _margins(lam, sampled, margin)
            try:
                Ti = np.linalg.inv(T)
            except np.linalg.LinAlgError:  # defective: no disc bound; walk at the resolution
                Ti = None
            h = max(min(h, max_step, b - th0), min(resolution, b - th0))
            while True:
                th1 = b if th0 + h >= b - 1e-12 * (hi - lo) else th0 + h
                if th1 - th0 <= resolution * (1 + 1e-9) or Ti is None:
                    break
                if all(_discs_keep_side(Ti @ eig(t) @ T, g0, sampled, margin)
                       for t in (0.5 * (th0 + th1), th1)):
                    break
                h *= 0.5
            m1, a1 = assess(th1)
            if (m1 > 0) != (marg[-1] > 0):
                f = worst_margin
                crossings.append(brentq(f, th0, th1, xtol=resolution)
                                 if th1 - th0 > resolution else 0.5 * (th0 + th1))
            theta.append(th1)
            marg.append(m1)
            absc.append(a1)
            h = 2.0 * (th1 - th0)
            th0 = th1
            for t in [t for t in seen if t != th0]:  # keep memory flat on long walks
                del seen[t]
    theta_a = np.array(theta)
    stable_at = np.array(marg) > 0
    # ranges: from each crossing into instability to the next one out of it
    edges = iter(sorted(crossings))
    ranges, start = [], None if stable_at[0] else lo
    for c in edges:
        if start is None:
            start = c
        else:
            ranges.append((start, c))
            start = None
    if start is not None:
        ranges.append((start, hi))
    return ScheduleStability(span=(lo, hi), sampled=sampled, margin=margin, theta=theta_a,
                             abscissa=np.array(absc), stable_at=stable_at, unstable=tuple(ranges),
                             resolution=resolution, n_evaluations=count)
