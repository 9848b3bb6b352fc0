"""The hub encoders: which signals are measured, their noise and quantisation.

The measured outputs are the two motor encoders, the hub angle ``phi`` and the
joint-2 motor angle ``gamma`` (optionally their rates). Measurements are read
from the true plant state through the linear model's output catalogue
(:func:`flexctl.model.linearization.output_function`), so ``gamma`` includes the tip
slope's dependence on tau2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from ..model.linearization import output_function
from ..model.parameters import check_nonnegative, check_positive

if TYPE_CHECKING:  # pragma: no cover
    from ..model.arm import FlexibleArm

__all__ = ["ENCODERS", "Sensors", "measurement_function"]


@lru_cache(maxsize=1 << 14)
def _standard_normal(seed: int, k: int, n: int) -> np.ndarray:
    """Draw ``k`` of the seeded noise stream: ``n`` standard normal numbers, read-only.

    Cached: every run of a sampled law draws the same samples again (a tuning panel's
    re-simulation, a sweep), and seeding a generator costs some 40 us a sample.
    """
    out = np.random.default_rng((seed, k)).standard_normal(n)
    out.flags.writeable = False
    return out

#: The two motor encoders: hub angle and joint-2 motor angle.
ENCODERS = ("phi", "gamma")


@lru_cache(maxsize=64)
def measurement_function(arm: FlexibleArm, outputs: tuple[str, ...]):
    """:func:`flexctl.model.linearization.output_function`, cached per arm and outputs.

    Filters and controllers call it once per sample, so it is built once.
    """
    return output_function(arm, outputs)


@dataclass(frozen=True)
class Sensors:
    """The measured hub signals, their noise and quantisation.

    Parameters
    ----------
    encoders : tuple of {"phi", "gamma"}
        Encoders read: the hub angle and/or the joint-2 motor angle.
    rates : bool
        Also measure their rates (``dphi``, ``dgamma``, in rad/s).
    noise_std : float
        Standard deviation of the white noise on each angle in rad.
    rate_noise_std : float
        Standard deviation of the noise on each rate in rad/s.
    quantization : float
        Encoder resolution (one count) in rad; 0 for none. Angles are rounded
        to a multiple of it after the noise is added.
    seed : int
        Seed of the noise. The noise is a deterministic function of the seed
        and the sample index ``floor(t / interval)``, so a sample read twice
        gives the same value.
    noise_interval : float
        Interval in s on which the noise is held constant when a continuous-time
        estimator reads the sensors (sampled ones use their sample time).

    Examples
    --------
    The two hub encoders with 0.1 mrad of noise and 14-bit resolution:

    >>> sensors = flexctl.Sensors(noise_std=1e-4, quantization=2 * np.pi / 2**14)
    >>> sensors.outputs, f"{sensors.quantization:.3e} rad"
    (('phi', 'gamma'), '3.835e-04 rad')
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> y = sensors.measure(arm, np.zeros(arm.n_x), np.zeros(2))
    >>> y.shape, bool(np.allclose(y / sensors.quantization, np.round(y / sensors.quantization)))
    ((2,), True)
    """

    encoders: tuple[str, ...] = ENCODERS
    rates: bool = False
    noise_std: float = 0.0
    rate_noise_std: float = 0.0
    quantization: float = 0.0
    seed: int = 0
    noise_interval: float = 1e-3

    def __post_init__(self) -> None:
        enc = (self.encoders,) if isinstance(self.encoders, str) else tuple(self.encoders)
        bad = [e for e in enc if e not in ENCODERS]
        if not enc or bad or len(set(enc)) != len(enc):
            raise ParameterError(
                f"encoders must be distinct names from {ENCODERS}; got {self.encoders!r}"
            )
        object.__setattr__(self, "encoders", enc)
        object.__setattr__(self, "rates", bool(self.rates))
        for name in ("noise_std", "rate_noise_std", "quantization"):
            object.__setattr__(self, name, check_nonnegative(name, getattr(self, name)))
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise ParameterError(f"seed must be an integer >= 0; got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "noise_interval",
                           check_positive("noise_interval", self.noise_interval))

    @property
    def outputs(self) -> tuple[str, ...]:
        """Names of the measured signals: the encoders, then their rates."""
        return self.encoders + (tuple("d" + e for e in self.encoders) if self.rates else ())

    @property
    def std(self) -> np.ndarray:
        """Noise standard deviation of each output (rad or rad/s), shape (p,)."""
        n = len(self.encoders)
        return np.array([self.noise_std] * n + [self.rate_noise_std] * (len(self.outputs) - n))

    @property
    def covariance(self) -> np.ndarray:
        """Per-sample measurement covariance in rad^2 (rad^2/s^2), shape (p, p).

        The noise variance plus ``q^2 / 12`` for the quantisation of the angles.
        """
        var = self.std**2
        var[: len(self.encoders)] += self.quantization**2 / 12.0
        return np.diag(var)

    def noise(self, t: float, *, interval: float | None = None) -> np.ndarray:
        """The noise sample at time ``t`` in s (held over ``interval``), shape (p,)."""
        std = self.std
        if not std.any():
            return np.zeros(std.size)
        k = math.floor(t / (interval or self.noise_interval) + 1e-6)
        return std * _standard_normal(self.seed, max(k, 0), std.size)

    def measure(
        self,
        arm: FlexibleArm,
        x: np.ndarray,
        tau: np.ndarray,
        t: float = 0.0,
        *,
        interval: float | None = None,
    ) -> np.ndarray:
        """What the sensors read from the true state.

        Parameters
        ----------
        arm : FlexibleArm
        x : ndarray, shape (n_x,)
            True plant state.
        tau : ndarray, shape (2,)
            Torque applied at that instant in N m (``gamma`` depends on ``tau2``).
        t : float
            Time in s (selects the noise sample).
        interval : float, optional
            Sample time in s of the reader; ``noise_interval`` by default.

        Returns
        -------
        ndarray, shape (p,)
            The outputs ``self.outputs``, noisy and quantised.
        """
        y = measurement_function(arm, self.outputs)(np.asarray(x, float), np.asarray(tau, float))
        y = np.asarray(y, dtype=float) + self.noise(t, interval=interval)
        if self.quantization > 0:
            n = len(self.encoders)
            y[:n] = self.quantization * np.round(y[:n] / self.quantization)
        return y

    def measure_many(
        self,
        arm: FlexibleArm,
        x: np.ndarray,
        tau: np.ndarray,
        t: np.ndarray,
        *,
        interval: float | None = None,
    ) -> np.ndarray:
        """:meth:`measure` at many instants in one call of the output function.

        Parameters
        ----------
        arm : FlexibleArm
        x : ndarray, shape (K, n_x)
            True plant states.
        tau : ndarray, shape (K, 2)
            Torques applied at those instants in N m.
        t : ndarray, shape (K,)
            Times in s.
        interval : float, optional
            Sample time in s of the reader; ``noise_interval`` by default.

        Returns
        -------
        ndarray, shape (K, p)
            Row k equals ``measure(arm, x[k], tau[k], t[k], interval=interval)``.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        y = measurement_function(arm, self.outputs)(np.asarray(x, float), np.asarray(tau, float))
        y = np.asarray(y, dtype=float).reshape(t.size, len(self.outputs))
        y = y + np.array([self.noise(tk, interval=interval) for tk in t]).reshape(y.shape)
        if self.quantization > 0:
            n = len(self.encoders)
            y[:, :n] = self.quantization * np.round(y[:, :n] / self.quantization)
        return y

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"encoders": list(self.encoders), "rates": self.rates,
                "noise_std": self.noise_std, "rate_noise_std": self.rate_noise_std,
                "quantization": self.quantization, "seed": self.seed,
                "noise_interval": self.noise_interval}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Sensors:
        """Inverse of :meth:`to_dict`; unknown keys raise ParameterError."""
        if not isinstance(data, dict):
            raise ParameterError(f"sensors must be a mapping; got {type(data).__name__}")
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ParameterError(f"sensors have unknown key(s) {', '.join(sorted(unknown))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
