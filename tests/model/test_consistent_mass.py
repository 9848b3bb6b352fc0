"""Consistent mass (``ArmParameters(mass="consistent")``): the model, its paths, its convergence.

The consistent-mass arm is the lumped one's kinematics with each link's mass spread over
the cubic deflection field between the nodes. It is checked against what does not share
its derivation: the kinetic energy integrated by Gauss quadrature over the field, the
Christoffel identity of its velocity terms, energy conservation, the continuum frequency
equation (1/n^4), the rigid arm's holding torques, and the lumped model where both apply.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_real_arm import _tip_body_roots  # tests/model is on the path (rootdir-relative)

from flexctl import PD, ArmParameters, FlexibleArm, Maneuver, simulate
from flexctl.errors import ParameterError
from flexctl.model import fem
from flexctl.model.linearization import linearize, linearize_numeric
from flexctl.model.reduction import ReducedArm
from flexctl.model.statics import equilibrium

EVERYTHING = dict(n_elements=(3, 4), joint2_inertia=2e-5, payload_inertia=1e-5, gravity=9.81,
                  structural_damping=(1e-3, 2e-3), joint_damping=(1e-3, 2e-3),
                  coulomb_friction=(0.01, 0.02), payload_mass=0.01)


def _state(arm, rng, scale=0.01):
    q = rng.normal(size=arm.n_q) * scale
    q[arm.i_phi], q[arm.i_beta] = 0.3, 1.1
    return q, rng.normal(size=arm.n_q)


@pytest.mark.parametrize("stiffening", [False, True])
@pytest.mark.parametrize("kw", [{}, {"n_elements": (3, 5), "joint2_inertia": 2e-5,
                                     "payload_inertia": 1e-5}])
def test_the_integral_form_with_lumped_masses_is_the_arrow_model(kw, stiffening):
    """The one integral form reads each link's mass through LinkMass (and MassPoints when
    the links stiffen); with the nodal masses it must be the arrow-structured model the
    paper's equations give."""
    arm = FlexibleArm(ArmParameters(**kw, geometric_stiffening=stiffening))
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, dq = _state(arm, rng)
        M = arm.mass_matrix(q)
        np.testing.assert_allclose(arm._integral_mass(q), M, rtol=0, atol=1e-14 * abs(M).max())
        h = arm.velocity_terms(q, dq)
        np.testing.assert_allclose(arm._integral_velocity_terms(q, dq), h, rtol=0,
                                   atol=1e-13 * abs(h).max())


def _field_positions(arm, q, x_gauss, link):
    """Base-frame positions of link points at abscissae x (along each element), from the
    Hermite interpolation of the nodal values recovered from q (independent kinematics)."""
    p = arm.params
    n = p.n_elements[link - 1]
    length, ei = p.length[link - 1], p.flexural_rigidity[link - 1]
    c = arm.link_coordinates[link - 1]
    R = fem.rotation_recovery(ei, length, n, c.size > n)
    d = np.concatenate(([0.0, 0.0], R @ q[c]))
    le = length / n
    pts = []
    for e in range(n):
        for xi in x_gauss:
            s = xi / le
            N = np.array([1 - 3 * s**2 + 2 * s**3, le * (s - 2 * s**2 + s**3), 3 * s**2 - 2 * s**3,
                          le * (-(s**2) + s**3)])
            pts.append((e * le + xi, N @ d[2 * e : 2 * e + 4]))
    x, w = np.array(pts).T
    if link == 1:
        a = q[arm.i_phi]
        return np.stack((np.cos(a) * x - np.sin(a) * w, np.sin(a) * x + np.cos(a) * w), axis=-1)
    a, tip = q[arm.i_beta], arm.joint2_position(q)
    return tip + np.stack((np.cos(a) * x - np.sin(a) * w, np.sin(a) * x + np.cos(a) * w), axis=-1)


def test_consistent_mass_matrix_is_the_kinetic_energy_integrated_over_the_field():
    p = ArmParameters(n_elements=(3, 4), joint2_inertia=2e-5, payload_inertia=1e-5,
                      payload_mass=0.01, mass="consistent")
    arm = FlexibleArm(p)
    rng = np.random.default_rng(3)
    q, _ = _state(arm, rng, 0.02)
    xg, wg = np.polynomial.legendre.leggauss(5)
    M = np.zeros((arm.n_q, arm.n_q))
    eps = 1e-6
    for link in (1, 2):
        le = p.length[link - 1] / p.n_elements[link - 1]
        xi, wt = (xg + 1) * le / 2, wg * le / 2 * p.mass_per_length[link - 1]
        J = np.stack([(_field_positions(arm, q + eps * e, xi, link)
                       - _field_positions(arm, q - eps * e, xi, link)) / (2 * eps)
                      for e in np.eye(arm.n_q)], axis=-1)  # (points, 2, n_q)
        weights = np.tile(wt, p.n_elements[link - 1])
        M += np.einsum("k,kai,kaj->ij", weights, J, J)
    # the point masses (joint 2 at link 1's tip, the payload at link 2's) and rotary inertias
    for mass, pos in ((p.joint2_mass, arm.joint2_position), (p.payload_mass, arm.tip_position)):
        J = np.stack([(pos(q + eps * e) - pos(q - eps * e)) / (2 * eps) for e in np.eye(arm.n_q)],
                     axis=-1)
        M += mass * J.T @ J
    for J, angle in ((arm.J1, [arm.i_phi]), (arm.J2, [arm.i_beta]),
                     (arm.Jh2, [arm.i_phi, arm.i_s1]), (arm.Jp, [arm.i_beta, arm.i_s2])):
        v = np.zeros(arm.n_q)
        v[angle] = 1.0
        M += J * np.outer(v, v)
    np.testing.assert_allclose(arm.mass_matrix(q), M, rtol=0, atol=1e-9 * abs(M).max())


def test_consistent_velocity_terms_are_the_christoffel_terms_of_the_mass_matrix():
    """h = dM/dt dq - 1/2 d(dq' M dq)/dq, with M differentiated numerically."""
    arm = FlexibleArm(ArmParameters(n_elements=(3, 4), joint2_inertia=2e-5,
                                    payload_inertia=1e-5, mass="consistent"))
    rng = np.random.default_rng(4)
    q, dq = _state(arm, rng, 0.02)
    eps = 1e-6
    dM = [(arm.mass_matrix(q + eps * e) - arm.mass_matrix(q - eps * e)) / (2 * eps)
          for e in np.eye(arm.n_q)]
    Mdot = sum(d * v for d, v in zip(dM, dq))
    h = Mdot @ dq - 0.5 * np.array([dq @ d @ dq for d in dM])
    np.testing.assert_allclose(arm.velocity_terms(q, dq), h, rtol=0, atol=1e-7 * abs(h).max())


def test_consistent_arm_conserves_energy_and_balances_power():
    arm = FlexibleArm(ArmParameters(n_elements=(3, 4), joint2_inertia=2e-5, payload_inertia=1e-5,
                                    mass="consistent", gravity=9.81))
    x0 = arm.pose_state(0.2, -0.4, 1.0, -2.0)
    x0[: arm.n_flex] = 1e-3
    sol = solve_ivp(lambda t, x: arm.dynamics(t, x, np.zeros(2)), (0, 0.3), x0, method="DOP853",
                    rtol=1e-11, atol=1e-13, dense_output=True)
    E = arm.energy(sol.y.T)
    assert np.ptp(E) < 1e-8 * np.abs(E).max()
    # with torques: dE/dt = tau1 dphi + tau2 dgamma at every state
    tau = np.array([0.2, -0.05])
    for x in sol.y.T[::40]:
        dx = arm.dynamics(0.0, x, tau)
        eps = 1e-7
        dE = (arm.energy(x + eps * dx) - arm.energy(x - eps * dx)) / (2 * eps)
        power = tau @ (arm.input_matrix.T @ x[arm.n_q :])
        assert dE == pytest.approx(power, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("tip", [(0.15, 2e-3), (0.0, 0.0), (0.15, 0.0)])
def test_consistent_link_frequencies_converge_as_1_over_n4(tip):
    L, rho, EI = 0.4, 0.3, 2.0
    Mt, Jt = tip
    lam = _tip_body_roots(Mt / (rho * L), Jt / (rho * L**3))
    exact = lam**2 * np.sqrt(EI / (rho * L**4)) / (2 * np.pi)
    errs = {}
    for mass in ("lumped", "consistent"):
        errs[mass] = np.array([np.abs(FlexibleArm(ArmParameters(
            length=L, mass_per_length=rho, flexural_rigidity=EI, n_elements=n,
            payload_mass=Mt, payload_inertia=Jt, mass=mass)).clamped_link_frequencies(2)
            / exact - 1) for n in (4, 8, 16)])
    c = errs["consistent"]
    assert np.all(c[:, 0][:-1] / c[:, 0][1:] > 14.0)  # 1/n^4 (16), not the lumped 1/n^2 (4)
    np.testing.assert_allclose(errs["lumped"][1, 0] / errs["lumped"][2, 0], 4.0, rtol=0.05)
    assert c[1, 0] < 1e-5  # 8 elements: the first frequency
    if Mt > 0:  # with the tip body the issue names: both frequencies under 1e-4 at 8
        assert np.all(c[1] < 1e-4)
    assert np.all(c[1] < errs["lumped"][2])  # 8 consistent beat 16 lumped


def test_consistent_arm_frequencies_converge_with_the_mesh():
    """The whole arm (joints free, four lowest modes) against 64 consistent elements:
    1/n^4, 8 elements within 1e-4, closer than 32 lumped ones."""
    f = {(mass, n): FlexibleArm(ArmParameters(n_elements=n, mass=mass)).natural_frequencies()[:4]
         for mass, n in (("lumped", 32), ("lumped", 64), ("consistent", 8), ("consistent", 16),
                         ("consistent", 64))}
    ref = f["consistent", 64]
    err = {k: np.abs(v / ref - 1) for k, v in f.items()}
    assert err["consistent", 8].max() < 1e-4
    assert np.all(err["consistent", 8] / err["consistent", 16] > 14.0)  # 1/n^4
    assert err["consistent", 8].max() < err["lumped", 32].max()
    np.testing.assert_allclose(f["lumped", 64], ref, rtol=3e-4)  # the same limit


def test_consistent_holding_torques_are_the_rigid_arms_exactly_in_the_rigid_limit():
    """The consistent loads are the integral of rho g over each link, so a stiff arm's
    holding torques are the closed forms of the model notes at any mesh (the lumped ones
    only as the mesh is refined)."""
    g, (phi, beta) = 9.81, (0.3, -0.5)
    for n in (1, 3):
        p = ArmParameters(n_elements=n, gravity=g, flexural_rigidity=1e7, mass="consistent")
        eq = equilibrium(FlexibleArm(p), (phi, beta))
        (l1, l2), (r1, r2) = p.length, p.mass_per_length
        tau2 = g * np.cos(beta) * (r2 * l2**2 / 2 + p.payload_mass * l2)
        tau1 = g * np.cos(phi) * (r1 * l1**2 / 2 + (p.joint2_mass + r2 * l2 + p.payload_mass)
                                  * l1) + tau2
        np.testing.assert_allclose(eq.u0, (tau1, tau2), rtol=1e-6)
        assert np.abs(FlexibleArm(p).dynamics(0.0, eq.x0, eq.u0)).max() < 1e-9


def test_consistent_linearisation_matches_central_differences():
    arm = FlexibleArm(ArmParameters(**EVERYTHING, mass="consistent"))
    outs = ("phi", "gamma", "tip_deflection", "tip_y")
    sys = linearize(arm, 0.4, -0.3, outputs=outs)
    op = sys.operating_point
    num = linearize_numeric(arm, op.x0, op.u0, outputs=outs)
    assert np.abs(num.operating_point.dx0).max() < 1e-9
    for name in "ABCD":
        a, b = getattr(sys, name), getattr(num, name)
        np.testing.assert_allclose(a, b, atol=1e-7 * max(1.0, np.abs(a).max()), err_msg=name)


@pytest.mark.parametrize("kw", [{}, EVERYTHING, {"geometric_stiffening": True}])
def test_compiled_kernel_agrees_with_the_numpy_model(kw):
    arm = FlexibleArm(ArmParameters(**kw, mass="consistent"))
    red = ReducedArm(arm, "nodes")
    rng = np.random.default_rng(6)
    for _ in range(3):
        q, dq = _state(arm, rng)
        x = np.concatenate((q, dq))
        ref = arm.dynamics(0.0, x, np.array([0.3, -0.1]))
        y = red.reduce(x)
        got = red.expand(red.dynamics(0.0, y, np.array([0.3, -0.1])))
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("kw", [{}, dict(EVERYTHING, coulomb_friction=(0.0, 0.0))])
def test_simulate_paths_agree_on_consistent_mass(kw):
    arm = FlexibleArm(ArmParameters(**kw, mass="consistent"))
    pd, man = PD(), Maneuver(duration=0.4)
    fast = simulate(arm, pd, man, t_final=0.5)
    ref = simulate(arm, pd, man, t_final=0.5, backend="scipy")
    assert fast.info["backend"] == "compiled" and fast.info["modes"] is None
    peak = np.abs(ref.tip_deflection).max()
    assert np.abs(fast.tip_deflection - ref.tip_deflection).max() < 1e-6 * peak
    # and it is another model than the lumped one, by the mesh's error
    lumped = simulate(FlexibleArm(ArmParameters(**kw)), pd, man, t_final=0.5)
    assert np.abs(lumped.tip_deflection - ref.tip_deflection).max() > 1e-4 * peak


def test_modal_reduction_of_a_consistent_arm_keeps_its_mass():
    arm = FlexibleArm(ArmParameters(n_elements=6, mass="consistent"))
    full = ReducedArm(arm, 6)  # every mode: the full model in modal coordinates
    red = ReducedArm(arm, 2)
    f_full = FlexibleArm(ArmParameters(n_elements=6, mass="consistent")).natural_frequencies()
    sys = red.project_linear(linearize(arm))
    w = np.sort(np.abs(np.linalg.eigvals(sys.A).imag))[::2] / (2 * np.pi)
    w = w[w > 1e-6][:2]
    np.testing.assert_allclose(w, f_full[:2], rtol=2e-3)
    rng = np.random.default_rng(7)
    q, dq = _state(arm, rng)
    x = np.concatenate((q, dq))
    np.testing.assert_allclose(full.expand(full.dynamics(0.0, full.reduce(x), np.zeros(2))),
                               arm.dynamics(0.0, x, np.zeros(2)), rtol=1e-9, atol=1e-9)
    man = Maneuver(duration=0.5)
    res = simulate(arm, PD(), man, t_final=0.6, modes=3)
    ref = simulate(arm, PD(), man, t_final=0.6)
    assert res.info["modes"] == (3, 3)
    peak = np.abs(ref.tip_deflection).max()
    assert np.abs(res.tip_deflection - ref.tip_deflection).max() < 0.05 * peak


def test_consistent_mass_is_refused_where_it_is_not_built():
    """Bad values by name; the lumped-only kernels say so."""
    with pytest.raises(ParameterError, match="mass must be one of"):
        ArmParameters(mass="diagonal")
    from flexctl.sim.loop import pack_arm
    from flexctl.sim.propagation import ArmFlow

    arm = FlexibleArm(ArmParameters(mass="consistent"))
    with pytest.raises(ParameterError, match="lumped"):
        pack_arm(arm)
    with pytest.raises(ParameterError, match="without tip slopes"):
        ArmFlow(FlexibleArm(ArmParameters(mass="consistent", joint2_inertia=1e-5)), 1e-3, 2)


def test_estimators_propagate_a_consistent_arm_in_compiled_code():
    """ArmFlow (the EKF's and UKF's one-sample motion) runs the dense kernel: RK4 and the
    central-difference Jacobian agree with the NumPy model to rounding."""
    from flexctl.model.linearization import linearize_numeric
    from flexctl.sim.propagation import ArmFlow

    arm = FlexibleArm(ArmParameters(n_elements=(3, 3), mass="consistent", gravity=9.81,
                                    structural_damping=1e-4))
    flow = ArmFlow(arm, 1e-3, 4)
    rng = np.random.default_rng(9)
    q, dq = _state(arm, rng)
    x, tau, h = np.concatenate((q, dq)), np.array([0.2, -0.05]), 1e-3 / 4
    ref = x.copy()
    for _ in range(4):  # classical RK4 on the NumPy model
        k1 = arm.dynamics(0, ref, tau)
        k2 = arm.dynamics(0, ref + 0.5 * h * k1, tau)
        k3 = arm.dynamics(0, ref + 0.5 * h * k2, tau)
        k4 = arm.dynamics(0, ref + h * k3, tau)
        ref = ref + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(flow.propagate(x, tau), ref, rtol=0,
                               atol=1e-12 * np.abs(ref).max())
    A = flow.jacobian(x, tau)
    np.testing.assert_allclose(A, linearize_numeric(arm, x, tau).A, rtol=0,
                               atol=1e-6 * np.abs(A).max())


def test_mass_round_trips_through_an_arm_file(tmp_path):
    from flexctl.io.files import load_arm_parameters, save_arm_parameters

    p = ArmParameters(n_elements=(5, 3), mass="consistent")
    path = tmp_path / "arm.toml"
    save_arm_parameters(path, p)
    assert load_arm_parameters(path) == p


@pytest.mark.parametrize("keep_slope", [False, True])
def test_mass_points_integrate_the_consistent_mass_exactly(keep_slope):
    """With stiffening the links' mass is read at Gauss points; unshortened, their sums are
    the consistent integrals, and the tip's shortening is that of the condensed shape."""
    ei, rho, L, n, tip = 0.39, 0.1, 0.3, 4, 0.08
    pts = fem.consistent_points(ei, rho, L, n, keep_slope, tip)
    lm = fem.consistent_link_mass(ei, rho, L, n, keep_slope, tip)
    np.testing.assert_allclose((pts.across * pts.mass[:, None]).T @ pts.across, lm.quadratic,
                               atol=1e-15)
    np.testing.assert_allclose(pts.mass @ pts.across, lm.load, atol=1e-15)
    np.testing.assert_allclose((pts.mass * pts.x) @ pts.across, lm.moment, atol=1e-15)
    assert (pts.mass @ pts.x, pts.mass @ pts.x**2, pts.mass.sum()) == pytest.approx(
        (lm.first, lm.second, lm.total), rel=1e-13)
    np.testing.assert_allclose(pts.shortening[-1],
                               fem.shortening_matrices(ei, L, n, keep_slope)[-1], atol=1e-12)
    assert pts.x[-1] == L and np.all(np.diff(pts.x) > 0)
