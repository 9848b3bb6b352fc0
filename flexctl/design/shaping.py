r"""Input (command) shapers: ZV, ZVD, ZVDD, EI and multi-mode shapers.

An input shaper is a sequence of impulses :math:`\sum_i A_i \delta(t - t_i)`
(with :math:`\sum_i A_i = 1`, so the end point of a move is unchanged)
convolved with a reference. For a mode of natural frequency
:math:`\omega` (rad/s) and damping ratio :math:`\zeta`, the residual
vibration the shaped command leaves, relative to the unshaped one, is
(Singer & Seering 1990)

.. math::

    V(\omega, \zeta) = e^{-\zeta\omega t_n}
    \Big|\sum_i A_i\, e^{\zeta\omega t_i}\, e^{j\omega_d t_i}\Big|,
    \qquad \omega_d = \omega\sqrt{1-\zeta^2}.

With :math:`K = \exp(-\zeta\pi/\sqrt{1-\zeta^2})` and the damped period
:math:`T_d = 2\pi/\omega_d`, the closed forms are

=======  =====================================================  ====================================
kind     amplitudes                                             times
=======  =====================================================  ====================================
ZV       :math:`[1, K] / (1 + K)`                               :math:`[0, T_d/2]`
ZVD      :math:`[1, 2K, K^2] / (1 + K)^2`                       :math:`[0, T_d/2, T_d]`
ZVDD     :math:`[1, 3K, 3K^2, K^3] / (1 + K)^3`                 :math:`[0, T_d/2, T_d, 3T_d/2]`
EI       :math:`[(1+V_{tol})/4, (1-V_{tol})/2, (1+V_{tol})/4]`  :math:`[0, T/2, T]` (undamped)
=======  =====================================================  ====================================

ZV, ZVD and ZVDD leave zero vibration at the design frequency, with a flatter
curve (wider insensitivity) as the order grows; each adds half a damped
period of delay. The EI ("extra-insensitive", Singhose, Seering & Singer
1994) shaper accepts a vibration tolerance :math:`V_{tol}` at the design
frequency in exchange for two zeros either side of it, so the band where
:math:`V \le V_{tol}` is much wider than ZVD's for the same delay. For
:math:`\zeta > 0` its impulses solve the EI constraints numerically
(``V(omega) = V_tol``, ``dV/domega = 0`` there, and zero vibration at two
frequencies), seeded by the undamped closed form.

A multi-mode shaper is the convolution of single-mode shapers
(:meth:`Shaper.convolve`); :func:`shaper` builds one when given several
frequencies.

A shaper only pays for itself on a mode that rings: every one delays the move by
half a damped period or more. The designs from the arm model
(:func:`design_shaper`, :func:`robust_shaper`) shape only modes that ring, by one
rule (:func:`ringing_modes`): a damping ratio below :data:`RINGING_DAMPING` (0.5,
a step response that overshoots by more than 16 %) and, under a controller, a share
of at least :data:`RINGING_SHARE` (5 %) of the reference-to-tip step response. Where
no mode rings they say so (a :class:`~flexctl.errors.FlexctlWarning`) and return
:meth:`Shaper.identity`, which leaves the reference unchanged.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.optimize

from ..errors import DesignError, FlexctlWarning, ParameterError
from ..sim.maneuver import Maneuver, ShapedManeuver, check_impulses

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from ..model.arm import FlexibleArm

__all__ = [
    "KINDS",
    "Shaper",
    "shaper",
    "design_shaper",
    "robust_shaper",
    "shaper_modes",
    "ringing_modes",
    "shaper_tradeoff",
    "residual_vibration",
    "RINGING_DAMPING",
    "RINGING_SHARE",
]

#: Single-mode shaper kinds of :func:`shaper`.
KINDS = ("zv", "zvd", "zvdd", "ei")
#: Default vibration tolerance of the EI shaper (5 %, Singhose's usual choice).
EI_TOLERANCE = 0.05
_MERGE_TOL = 1e-12  # s: impulses closer than this are one impulse
#: A mode rings, and is worth shaping, when its damping ratio is below this: its step
#: response then overshoots by more than exp(-pi 0.5 / sqrt(0.75)) = 16 %. A mode damped
#: more than this settles within about a period, and a shaper (half a damped period of
#: delay or more) costs more time than it saves.
RINGING_DAMPING = 0.5
#: Under a controller, a closed-loop mode rings in the move only if its share of the
#: reference-to-tip step response (its modal amplitude there) is at least this fraction
#: of the largest mode's; a lightly damped mode the reference hardly excites needs no shaper.
RINGING_SHARE = 0.05


def residual_vibration(
    times: np.ndarray, amplitudes: np.ndarray, freqs_hz: np.ndarray | float,
    damping: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Residual vibration ratio ``V(omega, zeta)`` of an impulse sequence (module formula).

    Parameters
    ----------
    times : ndarray, shape (n,)
        Impulse times in s.
    amplitudes : ndarray, shape (n,)
        Impulse amplitudes (summing to 1).
    freqs_hz : float or ndarray
        Natural frequencies of the mode in Hz.
    damping : float or ndarray
        Damping ratios (0 <= zeta < 1), broadcast against ``freqs_hz``.

    Returns
    -------
    ndarray
        Residual vibration relative to the unshaped command (1 = no reduction),
        shape of ``freqs_hz`` broadcast with ``damping``.
    """
    t = np.asarray(times, dtype=float)
    a = np.asarray(amplitudes, dtype=float)
    w = 2 * np.pi * np.asarray(freqs_hz, dtype=float)
    z = np.asarray(damping, dtype=float)
    w, z = np.broadcast_arrays(w, z)
    wd = w * np.sqrt(1.0 - z**2)
    tn = t[-1]
    # e^{-z w (tn - ti)} keeps every exponent <= 0 (no overflow for long shapers)
    decay = np.exp(-np.multiply.outer(z * w, tn - t))
    phase = np.exp(1j * np.multiply.outer(wd, t))
    return np.abs(np.sum(a * decay * phase, axis=-1))


def _check_mode(freq_hz: Any, damping: Any) -> tuple[float, float]:
    try:
        f, z = float(freq_hz), float(damping)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"freq_hz and damping must be numbers; got {freq_hz!r}, "
                             f"{damping!r}") from exc
    if not (np.isfinite(f) and f > 0):
        raise ParameterError(f"freq_hz must be a finite number > 0; got {freq_hz!r}")
    if not (np.isfinite(z) and 0.0 <= z < 1.0):
        raise ParameterError(f"damping must be in [0, 1) (an oscillatory mode); got {damping!r}")
    return f, z


@dataclass(frozen=True, eq=False)
class Shaper:
    """A sequence of impulses to convolve with a reference.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Impulse times in s, ascending, the first one 0.
    amplitudes : ndarray, shape (n,)
        Impulse amplitudes, summing to 1 (to 1e-9).
    kind : str
        ``"zv"``, ``"zvd"``, ``"zvdd"``, ``"ei"``, ``"+"``-joined kinds for a
        multi-mode shaper, or ``"custom"``.
    frequencies_hz : tuple of float
        Design frequency of each mode in Hz.
    damping : tuple of float
        Design damping ratio of each mode.
    vibration_tolerance : float or None
        EI's tolerated residual at the design frequency (fraction).
    """

    times: np.ndarray
    amplitudes: np.ndarray
    kind: str = "custom"
    frequencies_hz: tuple[float, ...] = ()
    damping: tuple[float, ...] = ()
    vibration_tolerance: float | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        times, amps = check_impulses(self.times, self.amplitudes,
                                ("shaper times", "shaper amplitudes"))
        t, a = np.array(times), np.array(amps)
        f = tuple(float(v) for v in self.frequencies_hz)
        z = tuple(float(v) for v in self.damping)
        if len(f) != len(z):
            raise ParameterError("frequencies_hz and damping must have one entry per mode")
        for fi, zi in zip(f, z):
            _check_mode(fi, zi)
        vt = self.vibration_tolerance
        if vt is not None:
            vt = float(vt)
            if not 0.0 < vt < 1.0:
                raise ParameterError(f"vibration_tolerance must be in (0, 1); got {vt!r}")
        t.flags.writeable = False
        a.flags.writeable = False
        set_ = object.__setattr__
        set_(self, "times", t)
        set_(self, "amplitudes", a)
        set_(self, "frequencies_hz", f)
        set_(self, "damping", z)
        set_(self, "vibration_tolerance", vt)
        set_(self, "kind", str(self.kind))

    @classmethod
    def identity(cls, note: str = "", **metadata: Any) -> Shaper:
        """The shaper that changes nothing: one impulse of 1 at 0 s (``kind="none"``).

        What :func:`design_shaper` and :func:`robust_shaper` return where no mode rings;
        ``metadata["note"]`` says why.
        """
        return cls(times=np.zeros(1), amplitudes=np.ones(1), kind="none",
                   metadata={**metadata, "rings": False, "note": note})

    @property
    def is_identity(self) -> bool:
        """True for a single impulse of 1 at 0 s: :meth:`shape` returns the reference as is."""
        return self.times.size == 1 and float(self.amplitudes[0]) == 1.0

    @property
    def duration(self) -> float:
        """Delay the shaper adds to a move, in s (the last impulse time)."""
        return float(self.times[-1])

    def __len__(self) -> int:
        return int(self.times.size)

    def sensitivity(self, freqs: Sequence[float] | np.ndarray | float,
                    damping: float | np.ndarray | None = None) -> np.ndarray:
        """Residual vibration ratio against the mode's frequency (the insensitivity curve).

        Parameters
        ----------
        freqs : float or array_like
            Natural frequencies in Hz.
        damping : float or ndarray, optional
            Damping ratio of the mode; by default the design damping of the
            first mode (0 for a custom shaper).

        Returns
        -------
        ndarray
            ``V`` (1 = the unshaped command's vibration), shape of ``freqs``.
        """
        if damping is None:
            damping = self.damping[0] if self.damping else 0.0
        return residual_vibration(self.times, self.amplitudes, freqs, damping)

    def insensitivity(self, tolerance: float = 0.05, *, freq_hz: float | None = None,
                      damping: float | None = None) -> tuple[float, float]:
        """Band ``(f_lo, f_hi)`` in Hz around ``freq_hz`` where ``V <= tolerance``.

        ``freq_hz`` defaults to the first design frequency. The band is found on
        a fine grid and refined by root finding.
        """
        f0 = freq_hz if freq_hz is not None else (self.frequencies_hz[0] if
                                                   self.frequencies_hz else None)
        if f0 is None:
            raise ParameterError("freq_hz is needed for a shaper without a design frequency")
        z = damping if damping is not None else (self.damping[0] if self.damping else 0.0)

        def g(f):
            return float(self.sensitivity(f, z)) - tolerance

        if g(f0) > 1e-9:
            raise DesignError(f"the shaper leaves {g(f0) + tolerance:.3g} > {tolerance} at "
                              f"{f0:g} Hz")
        out = []
        for end in (2.0, 0.01):  # search up to twice and down to 1 % of f0
            side = f0 * np.linspace(1.0, end, 2001)
            v = self.sensitivity(side, z) - tolerance
            above = np.nonzero(v[1:] > 0)[0]
            if above.size == 0:
                out.append(float(side[-1]))
                continue
            k = above[0] + 1
            out.append(scipy.optimize.brentq(g, side[k - 1], side[k], xtol=1e-12 * f0))
        return min(out), max(out)

    def convolve(self, other: Shaper) -> Shaper:
        """The shaper of both in series (impulse times added, amplitudes multiplied)."""
        if not isinstance(other, Shaper):
            raise ParameterError(f"can only convolve with a Shaper; got {type(other).__name__}")
        t = np.add.outer(self.times, other.times).ravel()
        a = np.multiply.outer(self.amplitudes, other.amplitudes).ravel()
        order = np.argsort(t, kind="stable")
        t, a = t[order], a[order]
        ts, as_ = [t[0]], [a[0]]
        for ti, ai in zip(t[1:], a[1:]):
            if ti - ts[-1] <= _MERGE_TOL:
                as_[-1] += ai
            else:
                ts.append(ti)
                as_.append(ai)
        as_ = np.array(as_)
        as_ /= as_.sum()
        return Shaper(times=np.array(ts), amplitudes=as_, kind=f"{self.kind}+{other.kind}",
                      frequencies_hz=self.frequencies_hz + other.frequencies_hz,
                      damping=self.damping + other.damping,
                      vibration_tolerance=self.vibration_tolerance
                      or other.vibration_tolerance)

    def shape(self, maneuver: Maneuver) -> ShapedManeuver:
        """The maneuver convolved with this shaper.

        Parameters
        ----------
        maneuver : Maneuver
            Any maneuver (step, cubic, quintic, or already shaped: the
            shapers are then convolved).

        Returns
        -------
        ShapedManeuver
            A :class:`~flexctl.Maneuver` (usable with every controller and
            both simulation paths) ending :attr:`duration` s later; for
            :meth:`identity` (``kind="none"``) the maneuver itself.
        """
        if not isinstance(maneuver, Maneuver):
            raise ParameterError(f"maneuver must be a Maneuver; got {type(maneuver).__name__}")
        if self.kind == "none":  # Shaper.identity(): nothing rings, the reference unchanged
            return maneuver  # type: ignore[return-value]
        times, amps = self.times, self.amplitudes
        if isinstance(maneuver, ShapedManeuver):
            inner = Shaper(maneuver.impulse_times, maneuver.impulse_amplitudes)
            both = inner.convolve(self)
            times, amps = both.times, both.amplitudes
        base = maneuver.base if isinstance(maneuver, ShapedManeuver) else maneuver
        return ShapedManeuver(start=base.start, end=base.end, duration=base.duration,
                              profile=base.profile, t_start=base.t_start,
                              impulse_times=tuple(times), impulse_amplitudes=tuple(amps))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (times in s, frequencies in Hz)."""
        return {"type": "Shaper", "kind": self.kind, "times": self.times.tolist(),
                "amplitudes": self.amplitudes.tolist(),
                "frequencies_hz": list(self.frequencies_hz), "damping": list(self.damping),
                "vibration_tolerance": self.vibration_tolerance,
                "metadata": dict(self.metadata)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Shaper:
        """Inverse of :meth:`to_dict`; malformed input raises ParameterError."""
        if not isinstance(data, dict) or data.get("type", "Shaper") != "Shaper":
            raise ParameterError("a shaper description is a mapping with type 'Shaper'")
        known = {"type", "kind", "times", "amplitudes", "frequencies_hz", "damping",
                 "vibration_tolerance", "metadata"}
        unknown = set(data) - known
        if unknown:
            raise ParameterError(f"shaper description has unknown key(s) "
                                 f"{', '.join(sorted(unknown))}")
        missing = {"times", "amplitudes"} - set(data)
        if missing:
            raise ParameterError(f"shaper description lacks {', '.join(sorted(missing))}")
        return cls(times=data["times"], amplitudes=data["amplitudes"],
                   kind=data.get("kind", "custom"),
                   frequencies_hz=tuple(data.get("frequencies_hz", ())),
                   damping=tuple(data.get("damping", ())),
                   vibration_tolerance=data.get("vibration_tolerance"),
                   metadata=dict(data.get("metadata") or {}))


# ------------------------------------------------------------ single modes
def _zv_family(order: int, f: float, z: float) -> tuple[np.ndarray, np.ndarray]:
    """ZV (order 1), ZVD (2), ZVDD (3): binomial amplitudes in K, half-period spacing."""
    K = np.exp(-z * np.pi / np.sqrt(1.0 - z**2))
    Td = 1.0 / (f * np.sqrt(1.0 - z**2))  # damped period in s
    k = np.arange(order + 1)
    binom = np.array([1.0, *np.cumprod((order - k[:-1]) / (k[:-1] + 1))])
    amps = binom * K**k / (1.0 + K) ** order  # C(order, k) K^k / (1 + K)^order
    return k * Td / 2.0, amps


def _ei(f: float, z: float, vtol: float) -> tuple[np.ndarray, np.ndarray]:
    """EI impulses: the undamped closed form, or the EI constraints solved for zeta > 0.

    V depends on the times only through omega t, so the impulses at ``f`` are those
    at 1 Hz with the times divided by ``f`` (solved once per damping and tolerance).
    """
    t, a = _ei_unit(float(z), float(vtol))
    return t / f, a.copy()


@functools.lru_cache(maxsize=256)
def _ei_unit(z: float, vtol: float) -> tuple[np.ndarray, np.ndarray]:
    f = 1.0
    T = 1.0 / f
    a0 = np.array([(1 + vtol) / 4, (1 - vtol) / 2, (1 + vtol) / 4])
    if z == 0.0:
        return np.array([0.0, T / 2, T]), a0
    # The closed form's two zeros of V: cos(pi f'/f) = -(1 - vtol)/(1 + vtol).
    fz = np.arccos(-(1.0 - vtol) / (1.0 + vtol)) / np.pi * f
    seeds = np.array([a0[0], a0[2], 0.5 * T, T, fz, 2 * f - fz])
    # continuation in the damping ratio from the undamped closed form: fsolve alone
    # loses the solution from about zeta = 0.3
    for zk in np.linspace(0.0, z, int(np.ceil(z / 0.05)) + 1)[1:]:
        seeds = _ei_solve(f, zk, vtol, seeds)
    a1, a3, t2, t3 = seeds[:4]
    return np.array([0.0, t2, t3]), np.array([a1, 1 - a1 - a3, a3])


def _ei_solve(f: float, z: float, vtol: float, seeds: np.ndarray) -> np.ndarray:
    """EI unknowns (A1, A3, t2, t3, f_lo, f_hi) at damping z, by fsolve from ``seeds``."""

    def v(p, fr):
        a1, a3, t2, t3 = p[:4]
        return residual_vibration([0.0, t2, t3], [a1, 1 - a1 - a3, a3], fr, z)

    def zero(p, fr):  # the complex sum whose modulus is V, up to a positive factor
        a1, a3, t2, t3 = p[:4]
        t, a = np.array([0.0, t2, t3]), np.array([a1, 1 - a1 - a3, a3])
        w = 2 * np.pi * fr
        s = np.sum(a * np.exp(-z * w * (t3 - t) + 1j * w * np.sqrt(1 - z**2) * t))
        return [s.real, s.imag]

    def eqs(p):
        h = 1e-6 * f
        return [float(v(p, f)) - vtol, float(v(p, f + h) - v(p, f - h)) / (2 * h) * f,
                *zero(p, p[4]), *zero(p, p[5])]

    sol, _, ier, msg = scipy.optimize.fsolve(eqs, seeds, full_output=True, xtol=1e-13)
    a1, a3, t2, t3 = sol[:4]
    amps = np.array([a1, 1 - a1 - a3, a3])
    if np.max(np.abs(eqs(sol))) > 1e-8 or np.any(amps <= 0) or not 0 < t2 < t3:
        raise DesignError(f"no EI shaper found for {f:g} Hz, damping {z:g}, tolerance {vtol:g} "
                          f"({msg.strip()})")
    return sol


def shaper(
    kind: str,
    freq_hz: float | Sequence[float],
    damping: float | Sequence[float] = 0.0,
    *,
    vibration_tolerance: float = EI_TOLERANCE,
) -> Shaper:
    """A ZV, ZVD, ZVDD or EI shaper for one mode, or several convolved.

    Parameters
    ----------
    kind : {"zv", "zvd", "zvdd", "ei"}
        Shaper kind (see the module docstring for the closed forms).
    freq_hz : float or sequence of float
        Natural frequency of each mode to cancel, in Hz (> 0). With several,
        the result is the convolution of one shaper per mode (multi-mode).
    damping : float or sequence of float
        Damping ratio of each mode, in [0, 1).
    vibration_tolerance : float
        EI only: residual vibration tolerated at the design frequency (0 to 1).

    Returns
    -------
    Shaper

    Examples
    --------
    A ZVD shaper for an undamped 25 Hz mode: three impulses over one period (40 ms), no
    vibration left at 25 Hz and about a tenth of it at 30 Hz:

    >>> zvd = flexctl.shaper("zvd", 25.0)
    >>> print(zvd.times.round(4), zvd.amplitudes)      # s, fractions of the command
    [0.   0.02 0.04] [0.25 0.5  0.25]
    >>> print(zvd.sensitivity([25.0, 30.0]).round(3))
    [0.    0.095]
    >>> shaped = zvd.shape(flexctl.Maneuver(end=(0.3, 0.2), duration=0.5))
    >>> round(shaped.t_end, 3)                           # s: the move ends 40 ms later
    0.54
    """
    if kind not in KINDS:
        raise ParameterError(f"kind must be one of {KINDS}; got {kind!r}")
    freqs = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    zetas = np.broadcast_to(np.asarray(damping, dtype=float), freqs.shape) \
        if np.ndim(damping) == 0 else np.asarray(damping, dtype=float)
    if freqs.ndim != 1 or freqs.size == 0 or zetas.shape != freqs.shape:
        raise ParameterError(f"freq_hz and damping must give one value per mode; got "
                             f"{np.shape(freq_hz)} and {np.shape(damping)}")
    vt = float(vibration_tolerance)
    if kind == "ei" and not 0.0 < vt < 1.0:
        raise ParameterError(f"vibration_tolerance must be in (0, 1); got {vibration_tolerance!r}")
    out = None
    for f, z in zip(freqs, zetas):
        f, z = _check_mode(f, z)
        if kind == "ei":
            t, a = _ei(f, z, vt)
        else:
            t, a = _zv_family(KINDS.index(kind) + 1, f, z)
        one = Shaper(times=t, amplitudes=a, kind=kind, frequencies_hz=(f,), damping=(z,),
                     vibration_tolerance=vt if kind == "ei" else None)
        out = one if out is None else out.convolve(one)
    return out


# ------------------------------------------------------- from the arm model
def _frozen_law(controller: Any, pose: tuple[float, float]) -> Any:
    """The controller's static law at a pose: a scheduled one at its gain there."""
    frozen = getattr(controller, "frozen", None)
    if callable(frozen):
        return frozen(pose[1] - pose[0])
    if callable(getattr(controller, "gain", None)):  # a scheduled design: the gain alone
        return controller.gain(pose[1] - pose[0])
    return controller


def ringing_modes(
    arm: FlexibleArm,
    pose: tuple[float, float] = (0.0, 0.0),
    *,
    controller: Any = None,
    max_damping: float = RINGING_DAMPING,
) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies (Hz) and damping ratios of the modes that ring at a pose, lowest first.

    Without ``controller``: the flexible modes with the joints free whose damping ratio is
    below ``max_damping``. With a static state-feedback ``controller`` (PD, LQR) or a
    scheduled LQR (frozen at the pose): the closed-loop modes of the reference-to-tip
    response, ``x' = (A - B K) x + B F r`` to the tip position, whose damping ratio is below
    ``max_damping`` and whose modal amplitude in that step response (largest over the
    references phi_ref, beta_ref and the tip coordinates, ``|C v_i w_i^T B F| / |lambda_i|``)
    is at least :data:`RINGING_SHARE` of the largest mode's.

    Parameters
    ----------
    arm : FlexibleArm
    pose : (float, float)
        (phi, beta) in rad.
    controller : Controller, optional
    max_damping : float
        In (0, 1]; :data:`RINGING_DAMPING` by default, the one threshold of this module.

    Returns
    -------
    freqs : ndarray
        Undamped natural frequencies in Hz (possibly empty: nothing rings).
    damping : ndarray
    """
    from ..model.linearization import linearize
    from ..model.modal import feedback_gain, modal_analysis

    if not 0.0 < max_damping <= 1.0:
        raise ParameterError(f"max_damping must be in (0, 1]; got {max_damping!r}")
    phi, beta = _pose(pose)
    limit = min(max_damping, 1.0 - 1e-9)
    if controller is None:
        res = modal_analysis(arm, phi, beta, joints="free")
        keep = (res.damping_ratios < limit) & (res.eigenvalues.imag > 0)
        return res.frequencies[keep], np.clip(res.damping_ratios[keep], 0.0, None)
    law = _frozen_law(controller, (phi, beta))
    sys = linearize(arm, phi, beta, outputs=("tip_x", "tip_y"))
    A, B, C = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
    K = feedback_gain(arm, law)
    fb = law.state_feedback(arm) if callable(getattr(law, "state_feedback", None)) else None
    F = np.asarray(fb[1], dtype=float)[:, :2] if fb is not None else K[:, [arm.i_phi,
                                                                          arm.i_beta]]
    lam, V = np.linalg.eig(A - B @ K)  # x' = (A - B K) x + B F r
    W = np.linalg.solve(V, np.eye(V.shape[0]))
    osc = np.flatnonzero(lam.imag > 1e-9 * np.maximum(np.abs(lam), 1.0))
    if osc.size == 0:
        return np.zeros(0), np.zeros(0)
    wn = np.abs(lam[osc])
    zeta = np.clip(-lam[osc].real / wn, 0.0, None)
    # step amplitude of each mode in the tip: |C v_i| |w_i^T B F| / |lambda_i|
    amp = np.array([np.abs(np.outer(C @ V[:, i], W[i] @ B @ F)).max() / abs(lam[i])
                    for i in osc])
    keep = (zeta < limit) & (amp >= RINGING_SHARE * amp.max())
    order = np.argsort(wn[keep], kind="stable")
    return wn[keep][order] / (2 * np.pi), zeta[keep][order]


def shaper_modes(
    arm: FlexibleArm,
    pose: tuple[float, float] = (0.0, 0.0),
    *,
    modes: int = 1,
    controller: Any = None,
    max_damping: float = RINGING_DAMPING,
) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies (Hz) and damping ratios of the modes a shaper designed at ``pose`` targets.

    The lowest ``modes`` of :func:`ringing_modes`: without ``controller`` the free-joint
    flexible modes, with one the closed-loop modes of the reference-to-tip response,
    in both cases only those with a damping ratio below ``max_damping``
    (:data:`RINGING_DAMPING`). Across the workspace two closed-loop modes can cross in
    frequency, so "the lowest mode that rings" is the one that follows the ringing mode
    from pose to pose.

    Returns
    -------
    freqs : ndarray, shape (modes,)
    damping : ndarray, shape (modes,)

    Raises
    ------
    DesignError
        If fewer than ``modes`` modes ring at the pose.
    """
    if isinstance(modes, bool) or not isinstance(modes, (int, np.integer)) or modes < 1:
        raise ParameterError(f"modes must be an integer >= 1; got {modes!r}")
    f, z = ringing_modes(arm, pose, controller=controller, max_damping=max_damping)
    if f.size < modes:
        where = "closed-loop mode(s) of the reference-to-tip response" if controller is not \
            None else "free-joint flexible mode(s)"
        raise DesignError(f"only {f.size} {where} ring at pose {tuple(_pose(pose))} (damping "
                          f"ratio below {max_damping:g}); asked for {modes}")
    return f[:modes], z[:modes]


def _nothing_rings(arm: FlexibleArm, where: str, controller: Any, max_damping: float,
                   **metadata: Any) -> Shaper:
    """The identity shaper, and a warning that says why."""
    modes = "closed-loop mode of the reference-to-tip response" if controller is not None \
        else "free-joint flexible mode"
    note = (f"no {modes} rings {where} (damping ratio below {max_damping:g}"
            + (f" with at least {100 * RINGING_SHARE:g} % of the step response" if controller
               is not None else "") + "): the reference is left unchanged, since a shaper "
            "would only delay it")
    warnings.warn(note, FlexctlWarning, stacklevel=3)
    return Shaper.identity(note, modes="closed_loop" if controller is not None else "free",
                           n_elements=list(arm.params.n_elements), **metadata)


def _pose(pose: Any) -> tuple[float, float]:
    try:
        p = np.asarray(pose, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"pose must be a pair (phi, beta) in rad; got {pose!r}") from exc
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ParameterError(f"pose must be a finite pair (phi, beta) in rad; got {pose!r}")
    return float(p[0]), float(p[1])


def design_shaper(
    arm: FlexibleArm,
    pose: tuple[float, float] = (0.0, 0.0),
    *,
    kind: str = "zvd",
    modes: int = 1,
    controller: Any = None,
    vibration_tolerance: float = EI_TOLERANCE,
    max_damping: float = RINGING_DAMPING,
) -> Shaper:
    """A shaper for the arm's lowest modes that ring at a pose.

    Parameters
    ----------
    arm : FlexibleArm
    pose : (float, float)
        (phi, beta) in rad; only ``beta - phi`` matters.
    kind : {"zv", "zvd", "zvdd", "ei"}
    modes : int
        How many modes that ring, lowest first, to shape for (convolved); fewer if fewer
        ring.
    controller : Controller, optional
        A static state-feedback law (PD, LQR): shape for the closed-loop
        modes of its reference-to-tip response instead of the free-joint modes.
    vibration_tolerance : float
        EI's tolerance.
    max_damping : float
        A mode rings below this damping ratio (:data:`RINGING_DAMPING`; see
        :func:`ringing_modes`).

    Returns
    -------
    Shaper
        ``metadata`` holds the design pose and whether the modes are free or
        closed-loop. Where no mode rings, :meth:`Shaper.identity` (the reference
        unchanged) with a :class:`~flexctl.errors.FlexctlWarning` and the reason in
        ``metadata["note"]``.

    Examples
    --------
    A ZVD shaper for the lowest free mode of the arm at (0.3, 0.2) rad:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> zvd = flexctl.design_shaper(arm, (0.3, 0.2))
    >>> print(f"{zvd.kind} at {zvd.frequencies_hz[0]:.2f} Hz, {1e3 * zvd.duration:.1f} ms long")
    zvd at 25.25 Hz, 39.6 ms long
    >>> zvd.metadata["modes"]
    'free'
    """
    if isinstance(modes, bool) or not isinstance(modes, (int, np.integer)) or modes < 1:
        raise ParameterError(f"modes must be an integer >= 1; got {modes!r}")
    f, z = ringing_modes(arm, pose, controller=controller, max_damping=max_damping)
    if f.size == 0:
        return _nothing_rings(arm, f"at pose {tuple(_pose(pose))}", controller, max_damping,
                              pose=list(_pose(pose)))
    f, z = f[:modes], z[:modes]
    s = shaper(kind, f, z, vibration_tolerance=vibration_tolerance)
    meta = {"pose": list(_pose(pose)), "modes": "closed_loop" if controller is not None
            else "free", "n_elements": list(arm.params.n_elements), "rings": True}
    return Shaper(s.times, s.amplitudes, kind=s.kind, frequencies_hz=s.frequencies_hz,
                  damping=s.damping, vibration_tolerance=s.vibration_tolerance, metadata=meta)


def _poses_of(maneuver_or_poses: Any, n_poses: int) -> np.ndarray:
    if isinstance(maneuver_or_poses, Maneuver):
        m = maneuver_or_poses
        s = np.linspace(0.0, 1.0, n_poses)[:, None]
        return np.asarray(m.start) + s * (np.asarray(m.end) - np.asarray(m.start))
    p = np.asarray(maneuver_or_poses, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] == 0 or not np.all(np.isfinite(p)):
        raise ParameterError("poses must be a Maneuver or an (N, 2) array of (phi, beta) in rad")
    return p


def robust_shaper(
    arm: FlexibleArm,
    poses: Maneuver | Sequence[tuple[float, float]] | np.ndarray,
    *,
    kind: str = "ei",
    controller: Any = None,
    mode: int = 1,
    vibration_tolerance: float = EI_TOLERANCE,
    n_poses: int = 9,
    max_damping: float = RINGING_DAMPING,
) -> Shaper:
    """A shaper for one mode that rings over the range of poses a maneuver crosses.

    The mode's frequency and damping are computed at every pose (for a
    :class:`Maneuver`, ``n_poses`` poses evenly along its straight joint-space
    path). The shaper's design frequency is the one, within that band, that
    minimises the worst residual vibration over the poses; its damping is the
    mean over the poses.

    Parameters
    ----------
    arm : FlexibleArm
    poses : Maneuver or array_like, shape (N, 2)
    kind : {"zv", "zvd", "zvdd", "ei"}
    controller : Controller, optional
        Shape for the closed-loop modes of this static state feedback.
    mode : int
        Which oscillatory mode, 1 = the lowest.
    vibration_tolerance : float
        EI's tolerance.
    n_poses : int
        Poses sampled along a maneuver.
    max_damping : float
        A mode rings below this damping ratio (:data:`RINGING_DAMPING`); ``mode`` counts
        only modes that ring (see :func:`ringing_modes`).

    Returns
    -------
    Shaper
        ``metadata`` has the band (``band_hz``), ``worst_residual`` over the poses
        and the poses' frequencies and damping ratios. Where the mode rings at none of
        the poses, :meth:`Shaper.identity` with a warning (see :func:`design_shaper`);
        poses where it does not ring are left out of the band.
    """
    P = _poses_of(poses, n_poses)
    found = [ringing_modes(arm, p, controller=controller, max_damping=max_damping) for p in P]
    ringing = [k for k, (fk, _) in enumerate(found) if fk.size >= mode]
    if not ringing:
        return _nothing_rings(arm, f"at any of the {len(P)} poses", controller, max_damping,
                              poses=P.tolist())
    P = P[ringing]
    fz = np.array([[found[k][0][mode - 1], found[k][1][mode - 1]] for k in ringing])
    f, z = fz[:, 0], fz[:, 1]
    zc = float(np.mean(z))

    def worst(fc):
        s = shaper(kind, fc, zc, vibration_tolerance=vibration_tolerance)
        return float(np.max(s.sensitivity(f, z)))

    lo, hi = float(f.min()), float(f.max())
    if hi - lo < 1e-9 * hi:
        fc = lo
    else:
        fc = scipy.optimize.minimize_scalar(worst, bounds=(lo, hi), method="bounded",
                                            options={"xatol": 1e-6 * hi}).x
    s = shaper(kind, fc, zc, vibration_tolerance=vibration_tolerance)
    meta = {"poses": P.tolist(), "band_hz": [lo, hi], "pose_frequencies_hz": f.tolist(),
            "pose_damping": z.tolist(), "worst_residual": worst(fc),
            "modes": "closed_loop" if controller is not None else "free",
            "n_elements": list(arm.params.n_elements), "rings": True}
    return Shaper(s.times, s.amplitudes, kind=s.kind, frequencies_hz=s.frequencies_hz,
                  damping=s.damping, vibration_tolerance=s.vibration_tolerance, metadata=meta)


def shaper_tradeoff(
    arm: FlexibleArm,
    maneuver: Maneuver,
    *,
    kinds: Sequence[str] = KINDS,
    controller: Any = None,
    mode: int = 1,
    n_poses: int = 9,
    vibration_tolerance: float = EI_TOLERANCE,
    max_damping: float = RINGING_DAMPING,
) -> pd.DataFrame:
    """Residual vibration against added delay, for shapers designed at different poses.

    For every kind: designed at the maneuver's start, middle and end poses, and
    robust over the poses crossed (:func:`robust_shaper`). The residual is
    the linear prediction ``V`` of each pose's mode (frequency and damping
    computed at ``n_poses`` poses along the path). ``kinds``, ``controller``,
    ``mode``, ``vibration_tolerance`` and ``max_damping`` are as in :func:`robust_shaper`.

    Returns
    -------
    pandas.DataFrame
        Indexed by ``shaper`` (e.g. ``"zvd @ start"``), columns ``kind``,
        ``design``, ``design_hz``, ``delay_s`` (the shaper's duration),
        ``worst_residual_pct`` and ``mean_residual_pct`` over the poses,
        ``residual_start_pct``, ``residual_end_pct``.
    """
    import pandas as pd

    if not isinstance(maneuver, Maneuver):
        raise ParameterError(f"maneuver must be a Maneuver; got {type(maneuver).__name__}")
    P = _poses_of(maneuver, n_poses)
    fz = np.array([[v[mode - 1] for v in shaper_modes(arm, p, modes=mode, controller=controller,
                                                       max_damping=max_damping)] for p in P])
    f, z = fz[:, 0], fz[:, 1]
    mid = 0.5 * (np.asarray(maneuver.start) + np.asarray(maneuver.end))
    rows = {}
    for kind in kinds:
        cands = {}
        for name, pose in (("start", maneuver.start), ("middle", mid), ("end", maneuver.end)):
            fm, zm = shaper_modes(arm, pose, modes=mode, controller=controller,
                                  max_damping=max_damping)
            cands[name] = shaper(kind, fm[-1], zm[-1], vibration_tolerance=vibration_tolerance)
        cands["robust"] = robust_shaper(arm, P, kind=kind, controller=controller, mode=mode,
                                        vibration_tolerance=vibration_tolerance,
                                        max_damping=max_damping)
        for name, s in cands.items():
            v = 100.0 * s.sensitivity(f, z)
            rows[f"{kind} @ {name}"] = {
                "kind": kind, "design": name, "design_hz": s.frequencies_hz[0],
                "delay_s": s.duration, "worst_residual_pct": float(v.max()),
                "mean_residual_pct": float(v.mean()), "residual_start_pct": float(v[0]),
                "residual_end_pct": float(v[-1])}
    table = pd.DataFrame.from_dict(rows, orient="index")
    table.index.name = "shaper"
    return table
