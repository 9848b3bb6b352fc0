"""The continuum check of frozen loops: crossings found where a grid of angles misses them."""

import numpy as np
import pytest

from flexctl.design.schedule_check import stability_over
from flexctl.errors import ParameterError


def _family(a):
    """A lightly damped fast mode sliding along the axis plus a slow mode with real part a(th)."""
    def A(th):
        w = 2000.0 + 800.0 * th  # moves fast, parallel to the boundary
        fast = np.array([[-0.05, w], [-w, -0.05]])
        slow = np.array([[a(th), 3.0], [-3.0, a(th)]])
        out = np.zeros((4, 4))
        out[:2, :2], out[2:, 2:] = fast, slow
        return out
    return A


def test_ranges_match_the_closed_form():
    r = stability_over(_family(lambda th: th**2 - 0.25), (-1.0, 1.0), sampled=False, margin=0.0,
                       resolution=1e-6)
    assert not r.stable
    assert len(r.unstable) == 2
    (a0, a1), (b0, b1) = r.unstable
    assert (a0, b1) == (-1.0, 1.0)
    np.testing.assert_allclose([a1, b0], [-0.5, 0.5], atol=2e-6)
    th, worst = r.worst
    assert abs(th) == 1.0 and worst == pytest.approx(0.75)


def test_a_narrow_unstable_range_that_a_fine_grid_misses_is_found():
    width = 1e-3
    a = lambda th: -1.0 + 2.0 * np.exp(-((th - 0.301) / width) ** 2)  # noqa: E731
    grid = np.linspace(-1.0, 1.0, 1001)  # 2 mrad apart: every grid point is stable
    assert all(a(t) < 0 for t in grid)
    # the walk assumes smoothness on the scale of its largest step: one well below the width
    r = stability_over(_family(a), (-1.0, 1.0), sampled=False, margin=0.0, resolution=1e-6,
                       max_step=width / 4)
    assert len(r.unstable) == 1
    lo, hi = r.unstable[0]
    half = width * np.sqrt(np.log(2.0))  # a(th) = 0 there
    np.testing.assert_allclose([lo, hi], [0.301 - half, 0.301 + half], atol=2e-6)


def test_margin_counts_a_mode_damped_below_it_as_not_stable():
    # the fast mode has damping ratio 0.05 / 2000 = 2.5e-5, everywhere below 1e-4
    r = stability_over(_family(lambda th: -1.0), (0.0, 1.0), sampled=False, margin=1e-4)
    assert r.unstable == ((0.0, 1.0),)
    assert stability_over(_family(lambda th: -1.0), (0.0, 1.0), sampled=False,
                          margin=1e-6).stable


def test_sampled_loops_use_the_unit_circle():
    def A(th):
        r = 0.99 + 0.02 * th  # |z| crosses 1 - 1e-4 at th = 0.495
        c, s = np.cos(0.4 + th), np.sin(0.4 + th)
        return r * np.array([[c, -s], [s, c]])
    res = stability_over(A, (0.0, 1.0), sampled=True, resolution=1e-7)
    (lo, hi), = res.unstable
    assert hi == 1.0
    assert lo == pytest.approx((1.0 - 1e-4 - 0.99) / 0.02, abs=1e-6)
    assert res.worst[1] == pytest.approx(1.01)


@pytest.mark.parametrize("kw, match", [
    (dict(span=(1.0, 0.0)), "span"),
    (dict(span=(0.0, np.inf)), "span"),
    (dict(margin=1.0), "margin"),
    (dict(resolution=0.0), "resolution"),
    (dict(resolution=5.0), "resolution"),
    (dict(max_step=1e-6), "max_step"),
])
def test_bad_arguments_are_refused(kw, match):
    args = dict(span=(0.0, 1.0), sampled=False) | kw
    with pytest.raises(ParameterError, match=match):
        stability_over(_family(lambda th: -1.0), **args)


def test_a_walk_that_needs_too_many_loops_is_refused():
    with pytest.raises(ParameterError, match="max_evaluations"):
        stability_over(_family(lambda th: -1.0), (0.0, 1.0), sampled=False, margin=1e-6,
                       max_evaluations=5)
