"""Modal reduction: exact Galerkin projection, compiled kernel, truncation error."""

import numpy as np
import pytest

import flexctl
from flexctl.model.reduction import ReducedArm, accel_reduced, check_modes, link_modes
from flexctl.sim import fast


def _arm(nm, damped=True):
    extra = dict(structural_damping=(2e-3, 1e-3), joint_damping=(0.01, 0.02)) if damped else {}
    return flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=nm, **extra))


def _kernel(red, p, dp, tau):
    P, dims = red.pack()
    out = np.empty(red.n_q)
    accel_reduced(P, dims, p, dp, np.asarray(tau, float), np.empty(red.n_q * (red.n_q + 1)),
                   out)
    return out


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("nm, modes", [((1, 1), 1), ((4, 4), 2), ((6, 3), (3, 1)), ((8, 8), 3)])
@pytest.mark.parametrize("damped", [False, True])
def test_kernel_equals_projected_model(nm, modes, damped):
    rng = np.random.default_rng(7)
    red = ReducedArm(_arm(nm, damped), modes)
    for _ in range(5):
        p = 0.02 * rng.normal(size=red.n_q)
        p[-2:] = rng.uniform(-3, 3, size=2)
        dp, tau = rng.normal(size=red.n_q), rng.normal(size=2)
        assert _rel(_kernel(red, p, dp, tau), red.accelerations(p, dp, tau)) < 1e-11


def test_projection_is_galerkin():
    rng = np.random.default_rng(1)
    arm = _arm((5, 4))
    red = ReducedArm(arm, 2)
    p, dp = 0.01 * rng.normal(size=red.n_q), rng.normal(size=red.n_q)
    T = red.T
    np.testing.assert_allclose(red.mass_matrix(p), T.T @ arm.mass_matrix(T @ p) @ T)
    np.testing.assert_allclose(red.velocity_terms(p, dp), T.T @ arm.velocity_terms(T @ p, T @ dp))
    np.testing.assert_allclose(red.stiffness_matrix, T.T @ arm.stiffness_matrix @ T)


def test_all_modes_kept_equals_full_model():
    rng = np.random.default_rng(2)
    arm = _arm((4, 3))
    red = ReducedArm(arm, (4, 3))  # every mode of each link: nothing dropped
    assert (red.k1, red.k2) == (4, 3)
    Tinv = np.linalg.inv(red.T)
    for _ in range(3):
        q = 0.02 * rng.normal(size=arm.n_q)
        dq, tau = rng.normal(size=arm.n_q), rng.normal(size=2)
        p, dp = Tinv @ q, Tinv @ dq
        assert _rel(red.T @ _kernel(red, p, dp, tau), arm.accelerations(q, dq, tau)) < 1e-10
    x = np.concatenate((q, dq))
    np.testing.assert_allclose(red.expand(red.reduce(x)), x, atol=1e-14)
    man = flexctl.Maneuver(profile="quintic", duration=0.1)
    full = fast.simulate_fast(arm, flexctl.PD(), man, 0.15)
    kept = fast.simulate_fast(arm, flexctl.PD(), man, 0.15, modes=(4, 3))
    assert kept.info["modes"] == (4, 3)
    assert np.abs(kept.x - full.x).max() < 1e-5 * np.abs(full.x).max()


def test_more_modes_than_elements_are_refused():
    arm = _arm((4, 3))
    with pytest.raises(flexctl.ParameterError, match=r"modes\[link 1\].* from 1 to 4 .*got 99"):
        ReducedArm(arm, 99)
    with pytest.raises(flexctl.ParameterError, match=r"modes\[link 2\].* from 1 to 3 .*got 4"):
        flexctl.simulate(arm, flexctl.PD(), flexctl.Maneuver(), 0.01, modes=4)


def test_modes_are_the_clamped_link_modes():
    arm = _arm((6, 6), damped=False)
    phi1, phi2, f1, f2 = link_modes(arm, 3)
    assert phi1.shape == (6, 3) and phi2.shape == (6, 3)
    np.testing.assert_allclose(phi1[-1], 1.0)
    np.testing.assert_allclose(phi2[-1], 1.0)
    assert np.all(np.diff(f1) > 0) and np.all(np.diff(f2) > 0)
    # the locked-joint frequencies of the link-2 modes are those of link 2 alone
    lam = np.linalg.eigvals(np.linalg.solve(np.diag(arm.M2), arm.K2))
    np.testing.assert_allclose(np.sort(np.sqrt(lam.real))[:3] / (2 * np.pi), f2, rtol=1e-10)


def test_truncation_error_is_small_on_a_smooth_maneuver():
    arm = _arm((8, 8), damped=False)
    man = flexctl.Maneuver(profile="quintic", duration=0.3)
    full = fast.simulate_fast(arm, flexctl.PD(), man, 0.4)
    red = fast.simulate_fast(arm, flexctl.PD(), man, 0.4, modes=3)
    peak = np.abs(full.tip_deflection).max()
    err = np.linalg.norm(red.tip - full.tip, axis=1).max()
    assert peak > 1e-4 and err < 0.01 * peak
    assert red.nfev < full.nfev  # the high modes no longer limit the step


def test_check_modes():
    arm = _arm((4, 2))
    assert check_modes(arm, 2) == (2, 2)
    assert check_modes(arm, (4, 1)) == (4, 1)
    for bad in (0, (1, 0), (1, 2, 3), 1.5, True, 3, (1, 5), (5, 1)):
        with pytest.raises(flexctl.ParameterError, match="modes"):
            check_modes(arm, bad)
    with pytest.raises(flexctl.ParameterError, match="arm"):
        ReducedArm("arm", 2)
