"""The exact H-infinity norm and crossings against slycot's ab13dd and closed forms."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.linalg

from flexctl.design.hinf import axis_crossings, bilinear, level_crossings, linf_norm, sigma_max


def _random_system(rng, discrete: bool, light: bool):
    n, m, p = int(rng.integers(1, 14)), int(rng.integers(1, 4)), int(rng.integers(1, 4))
    if light:  # a modal system with resonances of damping ratio 1e-5 to 1e-2
        k = max(n // 2, 1)
        wn, z = np.sort(rng.uniform(1.0, 300.0, k)), 10 ** rng.uniform(-5, -2, k)
        A = scipy.linalg.block_diag(*[np.array([[0.0, 1.0], [-w * w, -2 * zz * w]])
                                      for w, zz in zip(wn, z)])
        n = A.shape[0]
    else:
        A = rng.standard_normal((n, n))
        A -= (np.max(np.linalg.eigvals(A).real) + rng.uniform(0.05, 1.0)) * np.eye(n)
    B, C = rng.standard_normal((n, m)), rng.standard_normal((p, n))
    D = rng.standard_normal((p, m)) * rng.integers(0, 2)
    sys = ct.ss(A, B, C, D)
    return ct.c2d(sys, 3e-3 if light else 0.05) if discrete else sys


@pytest.mark.parametrize("discrete", [False, True])
def test_linf_norm_equals_ab13dd_on_random_systems(discrete):
    rng = np.random.default_rng(23)
    for trial in range(40):
        sys = _random_system(rng, discrete, light=trial % 2 == 0)
        dt = sys.dt if discrete else None
        mine, w = linf_norm(sys.A, sys.B, sys.C, sys.D, dt)
        theirs, _ = ct.linfnorm(sys, tol=1e-12)  # slycot's ab13dd
        assert mine == pytest.approx(theirs, rel=1e-8), trial
        # and the frequency returned is where the response reaches it
        assert sigma_max(sys.A, sys.B, sys.C, sys.D, [w], dt)[0] == pytest.approx(mine,
                                                                                  rel=1e-9)


def test_bilinear_map_keeps_the_response():
    rng = np.random.default_rng(2)
    sys = _random_system(rng, True, light=False)
    Ac, Bc, Cc, Dc = bilinear(sys.A, sys.B, sys.C, sys.D)
    theta = np.array([0.1, 1.0, 3.0])
    Gd = np.moveaxis(ct.frequency_response(sys, theta / sys.dt).complex, -1, 0).reshape(
        3, sys.noutputs, sys.ninputs)
    for k, th in enumerate(theta):
        Gc = Cc @ np.linalg.solve(1j * np.tan(th / 2) * np.eye(Ac.shape[0]) - Ac, Bc) + Dc
        np.testing.assert_allclose(Gc, Gd[k], rtol=1e-10, atol=1e-12)


def test_level_crossings_bracket_the_resonance():
    # |G(jw)| = 1 / |w0^2 - w^2 + 2 j z w0 w|: the level g is crossed where that is 1 / g
    w0, z, g = 10.0, 1e-3, 2.0  # the peak is 1 / (2 z w0^2) = 5
    sys = ct.ss(ct.tf([1.0], [1.0, 2 * z * w0, w0**2]))
    found = level_crossings(sys.A, sys.B, sys.C, sys.D, g)
    # (w0^2 - w^2)^2 + (2 z w0 w)^2 = 1 / g^2, a quadratic in w^2
    c = np.roots([1.0, 4 * z * z * w0 * w0 - 2 * w0 * w0, w0**4 - 1 / g**2])
    np.testing.assert_allclose(found, np.sqrt(np.sort(c.real)), rtol=1e-10)


def test_axis_crossings_of_a_resonant_loop_match_the_polynomials():
    # the loop of test_analysis: a rigid loop with a resonance that crosses the axis again
    k, w0, z0, w1, z1 = 2.0, 9.0, 0.3, 10.0, 0.005
    num = k * np.array([1.0, 2 * z0 * w0, w0**2])
    den = np.polymul([1.0, 1.0, 0.0], [1.0, 2 * z1 * w1, w1**2])
    sys = ct.ss(ct.tf(num, den))
    phase, gain = axis_crossings(sys.A, sys.B, sys.C, sys.D)
    w = np.logspace(-3, 3, 200001)
    lw = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    sign = np.nonzero(np.diff(np.sign(lw.imag)))[0]
    mag = np.nonzero(np.diff(np.sign(np.abs(lw) - 1)))[0]
    np.testing.assert_allclose(phase, w[sign], rtol=1e-4)
    np.testing.assert_allclose(gain, w[mag], rtol=1e-4)
    for x in phase:
        assert abs((np.polyval(num, 1j * x) / np.polyval(den, 1j * x)).imag) < 1e-9
