"""Kinematic drive and the spin-up benchmark of Kane, Ryan and Banerjee (1987)."""

import numpy as np
import pytest

from flexctl import ArmParameters, FlexibleArm, ParameterError
from flexctl.sim.prescribed import Prescribed, simulate_prescribed, spin_up

#: Tip deflection of the geometrically exact models (ANCF in Exudyn, a Hermite beam with
#: centrifugal stiffening; they agree to about 1e-3): peak and samples, in m.
PEAK, T_PEAK = -0.529, 6.72
SAMPLES = {5.0: -0.431, 7.0: -0.527, 10.0: -0.337, 15.0: -3e-4, 20.0: -2e-3}
PERIOD = 15.0  # s, the spin-up time T


def beam(stiffening, n=10, mass="lumped"):
    """The benchmark's beam (L = 10 m, E = 7e10 Pa, A = 4e-4 m^2, I = 2e-7 m^4, rho = 2766.67
    kg/m^3) clamped to the hub, with a negligible link 2 (1e-5 kg) left free."""
    return FlexibleArm(ArmParameters(
        length=(10.0, 0.1), flexural_rigidity=(7e10 * 2e-7, 1e-4),
        mass_per_length=(2766.67 * 4e-4, 1e-4), area=(4e-4, 1e-6), n_elements=(n, 1),
        joint2_mass=0.0, payload_mass=0.0, geometric_stiffening=stiffening, mass=mass))


def spin(arm, omega, t_final):
    return simulate_prescribed(arm, Prescribed(phi=spin_up(omega, PERIOD)), t_final, 0.01,
                               method="Radau", rtol=1e-5, atol=1e-6)


def at(run, t):
    return float(run.joint2_deflection[np.argmin(np.abs(run.t - t))])


def test_spin_up_profile():
    f = spin_up(6.0, 15.0)
    t = np.linspace(0.0, 20.0, 2001)
    angle, rate, acc = np.array([f(s) for s in t]).T
    np.testing.assert_allclose(np.gradient(angle, t), rate, atol=2e-3)
    np.testing.assert_allclose(np.gradient(rate, t), acc, atol=2e-3)
    assert f(0.0) == (0.0, 0.0, 0.0) and f(20.0)[1:] == (6.0, 0.0)
    assert f(15.0)[0] == pytest.approx(6.0 * 15.0 / 2)


def test_drive_validation():
    with pytest.raises(ParameterError, match="phi, beta"):
        Prescribed()
    with pytest.raises(ParameterError, match="callable"):
        Prescribed(phi=1.0)
    with pytest.raises(ParameterError, match="backend"):
        simulate_prescribed(FlexibleArm(), Prescribed(phi=spin_up(1, 1)), 0.1, backend="x")


@pytest.mark.parametrize("stiffening, mass", [(False, "lumped"), (True, "lumped"),
                                              (False, "consistent")])
def test_compiled_drive_matches_the_numpy_model(stiffening, mass):
    """Both prescribed: the drive torques close the power balance; both backends agree
    (consistent mass runs its NumPy model on both)."""
    arm = FlexibleArm(ArmParameters(n_elements=(3, 2), geometric_stiffening=stiffening,
                                    mass=mass))
    drive = Prescribed(phi=spin_up(20.0, 0.2), beta=spin_up(-10.0, 0.3))
    runs = [simulate_prescribed(arm, drive, 0.25, 0.001, backend=b, method="DOP853",
                                rtol=1e-10, atol=1e-12) for b in ("compiled", "numpy")]
    np.testing.assert_allclose(runs[0].x, runs[1].x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(runs[0].tau, runs[1].tau, rtol=1e-6, atol=1e-9)
    run = runs[0]
    q, dq = run.x[:, : arm.n_q], run.x[:, arm.n_q :]
    power = run.tau[:, 0] * dq[:, arm.i_phi] + run.tau[:, 1] * (
        dq[:, arm.i_beta] - dq[:, arm.i_phi]
        + (dq[:, : arm.n] @ arm.K_slope) / arm.k_slope)  # joint 2's motor rate
    E = arm.energy(run.x)
    work = np.concatenate(([0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(run.t))))
    # the trapezoidal work integral is second order in the output step: 1.3e-4 here
    assert np.abs(E - E[0] - work).max() < 1e-3 * np.abs(work).max()
    for motion, i in ((drive.phi, arm.i_phi), (drive.beta, arm.i_beta)):
        np.testing.assert_allclose(q[:, i], [motion(t)[0] for t in run.t])


@pytest.mark.parametrize("mass, peak_tol, sample_tol", [("lumped", 0.05, 0.02),
                                                        ("consistent", 0.005, 0.005)])
def test_spin_up_with_stiffening_follows_the_geometrically_exact_models(mass, peak_tol,
                                                                         sample_tol):
    """Within the issue's 5 % and 2 %; consistent mass (8 elements) within 0.5 %: its
    peak -0.5288 m against -0.529 m (lumped -0.533 m at 10)."""
    run = spin(beam(True, 10 if mass == "lumped" else 8, mass), 6.0, 20.0)
    u = run.joint2_deflection
    k = int(np.argmax(np.abs(u)))
    assert u[k] == pytest.approx(PEAK, rel=peak_tol)
    assert run.t[k] == pytest.approx(T_PEAK, abs=0.05)
    for t, ref in SAMPLES.items():
        assert abs(at(run, t) - ref) < sample_tol * abs(PEAK), t
    assert np.abs(u[run.t >= PERIOD]).max() < 0.02 * abs(PEAK)  # back toward zero after T
    assert not run.warnings


def test_spin_up_without_stiffening_diverges():
    run = spin(beam(False), 6.0, 10.0)
    assert at(run, 5.0) == pytest.approx(-0.481, rel=0.01)  # already 12 % too large
    assert at(run, 7.0) == pytest.approx(-0.983, rel=0.01)
    assert abs(at(run, 10.0)) > 40.0
    assert any("t = " in w for w in run.warnings)


def test_vibration_after_a_slow_spin_up_has_the_stiffened_frequency():
    """Omega = 3 rad/s, below the first clamped frequency (3.94 rad/s): after T the beam
    vibrates at 4.15 rad/s in the rotating frame (sqrt(w1^2 - Omega^2) = 2.51 rad/s without
    the stiffening)."""
    def residual(run):
        u, t = run.joint2_deflection[run.t > PERIOD + 0.5], run.t[run.t > PERIOD + 0.5]
        k = np.nonzero((u[:-1] < 0) & (u[1:] >= 0))[0]  # rising zero crossings, interpolated
        tz = t[k] - u[k] * (t[k + 1] - t[k]) / (u[k + 1] - u[k])
        return 2 * np.pi / np.mean(np.diff(tz))

    arm = beam(True)
    run = spin(arm, 3.0, 21.0)  # four periods after T
    w = residual(run)
    assert w == pytest.approx(4.15, rel=0.01)
    assert w == pytest.approx(2 * np.pi * arm.natural_frequencies(joints="locked", spin=3.0)[0],
                              rel=2e-3)
    assert np.abs(run.joint2_deflection).max() == pytest.approx(0.283, rel=0.02)
    assert not run.warnings
    plain = beam(False)
    run = spin(plain, 3.0, 23.0)  # the default model: softened, 30 % too large, and it warns
    w1 = 2 * np.pi * plain.clamped_link_frequencies(1, 1)[0]
    assert residual(run) == pytest.approx(np.sqrt(w1**2 - 9.0), rel=3e-3)
    assert np.abs(run.joint2_deflection).max() == pytest.approx(0.368, rel=0.01)
    assert [w for w in run.warnings if w.startswith("link 1 turns")]
