"""Geometric stiffening: the axial shortening of the links and the terms it adds."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexctl import ArmParameters, FlexibleArm, ParameterError
from flexctl.model import fem
from flexctl.model.linearization import linearize_numeric
from flexctl.model.reduction import ReducedArm, accel_reduced
from flexctl.sim import loop

VARIANTS = [{}, {"joint2_inertia": 1e-3}, {"joint2_inertia": 2e-4, "payload_inertia": 1e-4},
            {"payload_inertia": 1e-4}]


MASSES = ["lumped", "consistent"]


def stiff_arm(n=(3, 4), **kw):
    return FlexibleArm(ArmParameters(n_elements=n, geometric_stiffening=True, **kw))


def random_state(arm, rng, deflection=0.02, rate=3.0):
    q = deflection * rng.standard_normal(arm.n_q)
    q[-2:] = rng.uniform(-np.pi, np.pi, 2)
    return q, rate * rng.standard_normal(arm.n_q)


def beam(n, stiffening=True, mass="lumped"):
    """The spin-up benchmark's beam (10 m, EI = 14000 N m^2) on a negligible link 2."""
    return FlexibleArm(ArmParameters(
        length=(10.0, 0.1), flexural_rigidity=(14000.0, 1e-4),
        mass_per_length=(2766.67 * 4e-4, 1e-4), area=(4e-4, 1e-6), n_elements=(n, 1),
        joint2_mass=0.0, payload_mass=0.0, geometric_stiffening=stiffening, mass=mass))


def test_default_is_the_papers_model():
    assert ArmParameters().geometric_stiffening is False
    arm = FlexibleArm()
    assert arm.shortening is None
    assert not np.any(np.concatenate(arm.foreshortening(np.ones(arm.n_q))))
    assert ArmParameters.from_dict(ArmParameters(geometric_stiffening=True).to_dict()) \
        .geometric_stiffening is True
    with pytest.raises(ParameterError, match="geometric_stiffening"):
        ArmParameters(geometric_stiffening=1)


@pytest.mark.parametrize("keep_slope", [False, True])
def test_shortening_of_the_static_shapes(keep_slope):
    """delta(L) = 1/2 int w'^2 of the cantilever shapes, which cubic elements reproduce."""
    ei, L, n = 2.0, 1.5, 5
    x = fem.node_positions(L, n)
    G = fem.shortening_matrices(ei, L, n, keep_slope)
    if keep_slope:  # tip moment Mt: w = Mt x^2 / (2 EI), w' = Mt x / EI
        Mt = 0.3
        u = np.append(Mt * x**2 / (2 * ei), Mt * L / ei)
        expected = 0.5 * (Mt / ei) ** 2 * L**3 / 3
    else:  # tip force P: w' = P (2 L x - x^2) / (2 EI)
        P = 0.7
        u = P * x**2 * (3 * L - x) / (6 * ei)
        expected = 0.5 * (P / (2 * ei)) ** 2 * L**5 * 8 / 15
    assert 0.5 * u @ G[-1] @ u == pytest.approx(expected, rel=1e-12)
    # the shortening grows along the link
    d = np.array([0.5 * u @ g @ u for g in G])
    assert np.all(np.diff(d) > 0)


@pytest.mark.parametrize("mass", MASSES)
@pytest.mark.parametrize("kw", VARIANTS)
def test_velocity_terms_are_those_of_the_mass_matrix(kw, mass):
    """h = dM/dt dq - 1/2 dq' dM/dq dq: the model stays Lagrangian (so energy is conserved)."""
    arm = stiff_arm(mass=mass, **kw)
    q, dq = random_state(arm, np.random.default_rng(1))
    eps = 1e-6
    dM = np.stack([(arm.mass_matrix(q + eps * e) - arm.mass_matrix(q - eps * e)) / (2 * eps)
                   for e in np.eye(arm.n_q)])
    h = np.einsum("kij,k,j->i", dM, dq, dq) - 0.5 * np.einsum("i,kij,j->k", dq, dM, dq)
    np.testing.assert_allclose(arm.velocity_terms(q, dq), h, rtol=0,
                               atol=1e-8 * np.abs(h).max())
    # and the stiffening changed them
    plain = FlexibleArm(arm.params.replace(geometric_stiffening=False))
    assert np.abs(plain.velocity_terms(q, dq) - h).max() > 1e-3 * np.abs(h).max()


@pytest.mark.parametrize("kw", VARIANTS)
def test_compiled_kernel_matches_the_model(kw):
    arm = stiff_arm(structural_damping=1e-3, joint_damping=(0.01, 0.02), **kw)
    rng = np.random.default_rng(2)
    for _ in range(3):
        q, dq = random_state(arm, rng)
        tau = rng.standard_normal(2)
        a = arm.accelerations(q, dq, tau)
        np.testing.assert_allclose(loop.accelerations(arm, q, dq, tau), a, rtol=0,
                                   atol=1e-12 * np.abs(a).max())
        h = arm.velocity_terms(q, dq)
        np.testing.assert_allclose(loop.velocity_terms(arm, q, dq), h, rtol=0,
                                   atol=1e-13 * np.abs(h).max())


@pytest.mark.parametrize("mass", MASSES)
@pytest.mark.parametrize("kw", [{}, {"joint2_inertia": 1e-3, "payload_inertia": 1e-4}])
def test_reduction_with_every_mode_is_the_full_model(kw, mass):
    arm = stiff_arm((3, 3), mass=mass, **kw)
    red = ReducedArm(arm, tuple(c.size for c in arm.link_coordinates))
    rng = np.random.default_rng(3)
    q, dq = random_state(arm, rng)
    tau = rng.standard_normal(2)
    p, dp = red.reduce(np.concatenate((q, dq))).reshape(2, -1)
    a = arm.accelerations(q, dq, tau)
    np.testing.assert_allclose(red.T @ red.accelerations(p, dp, tau), a, rtol=0,
                               atol=1e-9 * np.abs(a).max())


@pytest.mark.parametrize("mass", MASSES)
@pytest.mark.parametrize("kw", [{}, {"joint2_inertia": 1e-3, "payload_inertia": 1e-4}])
@pytest.mark.parametrize("modes", [(1, 1), (2, 3), None])
def test_modal_kernel_matches_the_projection(kw, modes, mass):
    arm = stiff_arm((4, 3), mass=mass, **kw)
    red = ReducedArm(arm, modes or tuple(c.size for c in arm.link_coordinates))
    P, dims = red.pack()
    rng = np.random.default_rng(6)
    p, dp = random_state(red, rng, deflection=3e-3)
    tau = rng.standard_normal(2)
    out = np.empty(red.n_q)
    accel_reduced(P, dims.astype(np.int32), p, dp, tau, np.empty(red.n_q + red.n_q**2), out)
    a = red.accelerations(p, dp, tau)
    np.testing.assert_allclose(out, a, rtol=0, atol=1e-11 * np.abs(a).max())


def test_mass_matrix_stays_positive_definite_at_large_curved_deflections():
    """The shortened lengths enter the transverse velocities exactly, so M stays a Gram
    matrix (a second-order expansion would lose definiteness against a small hub)."""
    arm = stiff_arm((4, 4))
    rng = np.random.default_rng(5)
    for _ in range(20):
        q, _ = random_state(arm, rng, deflection=0.05)
        assert np.linalg.eigvalsh(arm.mass_matrix(q))[0] > 0


@pytest.mark.parametrize("mass", MASSES)
def test_energy_conserved_while_spinning(mass):
    """No torque, no damping: the hub spins, the link is bent; T + V stays put."""
    arm = stiff_arm((3, 3), mass=mass)
    x0 = np.zeros(arm.n_x)
    x0[: arm.n] = 0.01 * arm.X1**2 / arm.l1**2
    x0[arm.n_q + arm.i_phi] = x0[arm.n_q + arm.i_beta] = 20.0  # rad/s
    sol = solve_ivp(lambda t, x: arm.dynamics(t, x, np.zeros(2)), (0, 0.3), x0,
                    method="DOP853", rtol=1e-12, atol=1e-13, t_eval=np.linspace(0, 0.3, 13))
    E = arm.energy(sol.y.T)
    assert np.abs(E - E[0]).max() < 1e-8 * E[0]
    # the links shorten, and by a varying amount
    d = np.array([arm.foreshortening(x[: arm.n_q])[0][-1] for x in sol.y.T])
    assert np.ptp(d) > 1e-2 * d.max() > 0


@pytest.mark.parametrize("mass", MASSES)
def test_power_balance_with_torques(mass):
    arm = stiff_arm((2, 3), joint_damping=(0.01, 0.002), structural_damping=(1e-3, 2e-3),
                    mass=mass)
    rng = np.random.default_rng(4)
    q, dq = random_state(arm, rng, rate=5.0)
    x, tau, eps = np.concatenate((q, dq)), np.array([0.3, -0.07]), 1e-7
    f = arm.dynamics(0.0, x, tau)
    dE = (arm.energy(x + eps * f) - arm.energy(x - eps * f)) / (2 * eps)
    dgamma = (arm.gamma(q + eps * dq, tau[1]) - arm.gamma(q - eps * dq, tau[1])) / (2 * eps)
    expected = tau[0] * dq[arm.i_phi] + tau[1] * dgamma - dq @ arm.damping_matrix @ dq
    assert dE == pytest.approx(expected, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("mass", MASSES)
@pytest.mark.parametrize("stiffening", [False, True])
def test_spin_matrices_against_central_differences(stiffening, mass):
    arm = FlexibleArm(ArmParameters(n_elements=(3, 4), geometric_stiffening=stiffening,
                                    joint2_inertia=1e-3, payload_inertia=1e-4, mass=mass))
    spin, phi, beta = 3.0, 0.2, 0.9
    Ks, Cs = arm.spin_matrices(spin, phi, beta)
    q0 = arm.pose_state(phi, beta)[: arm.n_q]
    dq0 = arm.pose_state(0.0, 0.0, spin, spin)[arm.n_q :]
    nf, eps = arm.n_flex, 1e-6
    dh = [(arm.velocity_terms(q0 + eps * e, dq0) - arm.velocity_terms(q0 - eps * e, dq0))
          for e in np.eye(arm.n_q)[:nf]]
    dv = [(arm.velocity_terms(q0, dq0 + eps * e) - arm.velocity_terms(q0, dq0 - eps * e))
          for e in np.eye(arm.n_q)[:nf]]
    np.testing.assert_allclose(np.array(dh).T[:nf] / (2 * eps), Ks, atol=1e-9 * np.abs(Ks).max())
    np.testing.assert_allclose(np.array(dv).T[:nf] / (2 * eps), Cs, atol=1e-9 * np.abs(Cs).max())
    np.testing.assert_allclose(Cs, -Cs.T)


def test_spin_frequencies_without_stiffening_soften_as_sqrt_w1_sq_minus_spin_sq():
    arm = beam(8, stiffening=False)
    w0 = 2 * np.pi * arm.natural_frequencies(joints="locked")
    w = 2 * np.pi * arm.natural_frequencies(joints="locked", spin=3.0)
    np.testing.assert_allclose(w, np.sqrt(w0**2 - 9.0), rtol=1e-9)


@pytest.mark.parametrize("mass, n, tol", [("lumped", 16, 3e-4), ("consistent", 8, 5e-5)])
def test_spin_frequency_slope_is_the_southwell_coefficient(mass, n, tol):
    """d(w1^2)/d(spin^2) at rest is K_s - 1 of the in-plane mode; K_s = 1.1933 (uniform
    cantilever, no hub radius): both meshes converge to it, the consistent one faster."""
    arm, spin = beam(n, mass=mass), 0.01
    w0, w = (2 * np.pi * arm.natural_frequencies(joints="locked", spin=s)[0] for s in (0, spin))
    assert (w**2 - w0**2) / spin**2 + 1.0 == pytest.approx(1.1933, abs=tol)
    with pytest.raises(ParameterError, match="locked"):
        arm.natural_frequencies(spin=1.0)


def test_linearisation_at_rest_is_unchanged_and_matches_central_differences():
    """At rest the stiffening terms (quadratic in the rates) drop out of the linear model."""
    arm = stiff_arm((3, 3), joint2_inertia=1e-3)
    plain = FlexibleArm(arm.params.replace(geometric_stiffening=False))
    closed = arm.linearize(0.3, -0.4, outputs=("phi", "tip_deflection"))
    np.testing.assert_array_equal(closed.A, plain.linearize(0.3, -0.4,
                                                            outputs=("phi", "tip_deflection")).A)
    numeric = linearize_numeric(arm, arm.pose_state(0.3, -0.4), np.zeros(2),
                                outputs=("phi", "tip_deflection"))
    np.testing.assert_allclose(numeric.A, closed.A, atol=1e-6 * np.abs(closed.A).max())


@pytest.mark.parametrize("mass", MASSES)
def test_node_positions_sit_at_the_shortened_abscissae(mass):
    """With stiffening the reported nodes are where the kinetic energy has them; a bent link
    1 then keeps its tip at the arc length: |p_n| = sqrt((l1 - delta)^2 + U_n^2)."""
    arm = stiff_arm((4, 3), mass=mass)
    rng = np.random.default_rng(8)
    q, _ = random_state(arm, rng, deflection=0.03)
    d1, d2 = arm.foreshortening(q)
    pts = arm.node_positions(q)
    r1 = np.hypot(arm.X1 - d1, q[: arm.n])
    np.testing.assert_allclose(np.linalg.norm(pts[1 : arm.n + 1], axis=1), r1, rtol=1e-13)
    rel = pts[arm.n + 1 :] - pts[arm.n]
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1),
                               np.hypot(arm.X2 - d2, q[arm.n : arm.n + arm.m]), rtol=1e-13)
    assert np.all(d1 > 0) and np.all(np.diff(d1) > 0)
    # a batch of states gives the same as one at a time
    Q = np.stack([q, 0.5 * q, -q])
    np.testing.assert_allclose(arm.node_positions(Q)[1], arm.node_positions(0.5 * q), rtol=1e-14)
    plain = FlexibleArm(arm.params.replace(geometric_stiffening=False))
    np.testing.assert_allclose(np.linalg.norm(plain.node_positions(q)[arm.n]),
                               np.hypot(arm.l1, q[arm.n - 1]), rtol=1e-13)


@pytest.mark.parametrize("mass", MASSES)
def test_tip_outputs_linearise_at_the_shortened_lengths_under_gravity(mass):
    """Sagging under gravity, the tip sits at the shortened lengths: the closed-form tip_x
    and tip_y rows follow the nonlinear outputs (central differences)."""
    from flexctl.model.linearization import linearize

    arm = stiff_arm((3, 3), mass=mass, gravity=9.81)
    outs = ("tip_x", "tip_y", "tip_deflection")
    sys = linearize(arm, 0.4, -0.3, outputs=outs)
    op = sys.operating_point
    assert np.abs(op.x0[: arm.n_flex]).max() > 1e-3  # a real sag, so the shortening counts
    num = linearize_numeric(arm, op.x0, op.u0, outputs=outs)
    np.testing.assert_allclose(sys.C, num.C, atol=1e-8)
    np.testing.assert_allclose(op.y0[:2], arm.tip_position(op.x0[: arm.n_q]), rtol=1e-14)
