"""Sensor noise: a seeded stream, the same draws on every call (cached, read-only)."""

import numpy as np

from flexctl.design.sensors import Sensors


def test_noise_is_the_seeded_stream_and_a_caller_cannot_spoil_the_cache():
    sen = Sensors(noise_std=1e-3, seed=7)
    want = sen.std * np.random.default_rng((7, 3)).standard_normal(sen.std.size)
    first = sen.noise(3 * sen.noise_interval)
    assert np.array_equal(first, want)
    first[:] = 0.0                                  # the caller owns what it got ...
    assert np.array_equal(sen.noise(3 * sen.noise_interval), want)   # ... the stream is intact
    assert not np.array_equal(sen.noise(4 * sen.noise_interval), want)
    other = Sensors(noise_std=1e-3, seed=8)
    assert not np.array_equal(other.noise(3 * other.noise_interval), want)
