r"""Does a calibrated model explain its data? The residual against the data's own noise.

A least-squares fit always returns numbers; whether they mean anything is whether the
fitted model reproduces the record down to what the record cannot resolve. For every
channel ``c`` of a time-series record this module estimates the noise the data allow,

.. math:: \sigma_c = \begin{cases} \text{the stated noise} & \text{if given,}\\
          \max\left(q_c / \sqrt{12},\ \hat\sigma_c\right) & \text{otherwise,}\end{cases}

with ``q_c`` the quantisation step the samples lie on (an encoder's count, found in the
record: :func:`quantization_step`) and :math:`\hat\sigma_c` the white-noise level estimated
from the record's second differences (:func:`noise_level`), and applies one rule:

    **a fit passes when the RMS residual of every channel is at most** :data:`NOISE_FACTOR`
    **times its noise**, :math:`\mathrm{rms}_c \le 10\, \sigma_c`.

An order of magnitude leaves room for a model error of the size of the noise and for
noise that is not white; a fit that stopped in a wrong minimum, or a model that drifts
away from the record (torques replayed open loop through the rigid modes), misses by
hundreds. Frequency responses are compared by their log-ratio and not checked here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError

__all__ = ["NOISE_FACTOR", "ChannelCheck", "FitCheck", "quantization_step", "noise_level",
           "check_fit", "check_noise"]

#: A fit passes when every channel's RMS residual is at most this many times its noise.
NOISE_FACTOR = 10.0
#: Fewest distinct values for a channel to count as quantised (fewer: a flat channel).
_MIN_LEVELS = 3


def quantization_step(y: np.ndarray) -> float:
    """The step a channel's samples lie on (an encoder's count), or 0 if they do not.

    The smallest spacing between distinct values, accepted when every sample is an integer
    multiple of it to 1e-3 of a step and the channel takes at least three values.

    Parameters
    ----------
    y : ndarray, shape (N,)

    Returns
    -------
    float
        In the channel's units; 0 for a channel that is not quantised.
    """
    y = np.asarray(y, dtype=float)
    levels = np.unique(y)
    if levels.size < _MIN_LEVELS:
        return 0.0
    gaps = np.diff(levels)
    q = float(gaps.min())
    scale = float(np.max(np.abs(levels)))
    if q <= 1e-12 * max(scale, 1e-300):
        return 0.0
    k = y / q
    if float(np.max(np.abs(k))) > 1e9:  # too many steps to tell a grid from round-off
        return 0.0
    return q if float(np.max(np.abs(k - np.round(k)))) < 1e-3 else 0.0


def noise_level(y: np.ndarray) -> float:
    r"""White-noise standard deviation of a channel estimated from its second differences.

    For white noise of standard deviation :math:`\sigma` the second difference has variance
    :math:`6 \sigma^2`; the median absolute value (times 1.4826, the normal consistency
    factor) ignores the few samples where the signal itself jumps (a step):
    :math:`\hat\sigma = 1.4826\, \mathrm{median} |\Delta^2 y| / \sqrt 6`. The signal's own
    curvature adds to it, so this is an upper estimate for a smooth record.

    Parameters
    ----------
    y : ndarray, shape (N,)

    Returns
    -------
    float
        In the channel's units.
    """
    y = np.asarray(y, dtype=float)
    if y.size < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(np.diff(y, 2))) / math.sqrt(6.0))


def check_noise(noise: Mapping[str, float] | None) -> dict[str, float]:
    """Validate a stated noise level per channel name (standard deviations, SI units)."""
    if noise is None:
        return {}
    if not isinstance(noise, Mapping):
        raise ParameterError(f"noise must map channel names to standard deviations; got "
                             f"{type(noise).__name__}")
    out = {}
    for name, value in noise.items():
        try:
            v = float(value)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"noise[{name!r}] must be a number; got {value!r}") from exc
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"noise[{name!r}] must be a positive standard deviation; "
                                 f"got {value!r}")
        out[str(name)] = v
    return out


@dataclass(frozen=True)
class ChannelCheck:
    """The residual of one channel of one record against its noise.

    Attributes
    ----------
    source, channel : str
    rms : float
        RMS residual of the fitted model, in the channel's units.
    noise : float
        The noise the data allow, :math:`\\sigma_c` (see the module docstring).
    basis : str
        Where ``noise`` came from: ``"stated"``, ``"quantisation"`` (``q / sqrt 12``) or
        ``"estimated"`` (second differences).
    quantization : float
        The quantisation step found in the record (0 if none).
    """

    source: str
    channel: str
    rms: float
    noise: float
    basis: str
    quantization: float

    @property
    def ratio(self) -> float:
        """``rms / noise`` (``inf`` for a noise of 0 and a residual that is not)."""
        if self.noise > 0:
            return self.rms / self.noise
        return 0.0 if self.rms == 0 else math.inf

    @property
    def passed(self) -> bool:
        """``rms <= NOISE_FACTOR * noise``."""
        return self.ratio <= NOISE_FACTOR


@dataclass(frozen=True)
class FitCheck:
    """:func:`check_fit`'s verdict over every checked channel.

    Attributes
    ----------
    channels : tuple of ChannelCheck
    """

    channels: tuple[ChannelCheck, ...]

    @property
    def passed(self) -> bool:
        """Every channel within :data:`NOISE_FACTOR` times its noise (True if none checked)."""
        return all(c.passed for c in self.channels)

    @property
    def worst(self) -> ChannelCheck | None:
        """The channel furthest above its noise."""
        return max(self.channels, key=lambda c: c.ratio, default=None)

    def sentence(self) -> str:
        """The rule and the worst channel against it, in words."""
        w = self.worst
        if w is None:
            return "no time-series channel to check against its noise"
        verb = "within" if self.passed else "far above"
        return (f"{w.source}: RMS residual of {w.channel} {w.rms:.3g} is {w.ratio:.3g} times "
                f"its noise {w.noise:.3g} ({w.basis}), {verb} the {NOISE_FACTOR:g} times a "
                "fit that explains its data may leave")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the rule, ``passed`` and each channel's numbers."""
        return {"rule": f"rms <= {NOISE_FACTOR:g} * noise per channel", "passed": self.passed,
                "channels": [{"source": c.source, "channel": c.channel, "rms": c.rms,
                              "noise": c.noise, "basis": c.basis,
                              "quantization": c.quantization, "ratio": c.ratio}
                             for c in self.channels]}


def check_fit(records: list[tuple[str, tuple[str, ...], np.ndarray, np.ndarray]],
              noise: Mapping[str, float] | None = None) -> FitCheck:
    """Each channel's RMS residual against the noise its data allow.

    Parameters
    ----------
    records : list of (source, channels, data, rms)
        Per time-series record: its name, its channel names, the measured data (N, c) and the
        fitted model's RMS residual per channel (c,).
    noise : mapping of str to float, optional
        Stated noise standard deviation per channel name (SI units); it replaces the
        estimate for that channel in every record.

    Returns
    -------
    FitCheck
    """
    stated = check_noise(noise)
    out = []
    for source, names, data, rms in records:
        for k, name in enumerate(names):
            y = np.asarray(data[:, k], dtype=float)
            q = quantization_step(y)
            if name in stated:
                sigma, basis = stated[name], "stated"
            else:
                est = noise_level(y)
                sigma, basis = ((q / math.sqrt(12.0), "quantisation")
                                if q / math.sqrt(12.0) >= est else (est, "estimated"))
                # round-off of the record itself: a noiseless record still has its digits
                sigma = max(sigma, 1e-12 * float(np.max(np.abs(y), initial=0.0)))
            out.append(ChannelCheck(source, name, float(rms[k]), float(sigma), basis, q))
    return FitCheck(tuple(out))
