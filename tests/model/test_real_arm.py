"""Real-arm extensions: tip inertias, gravity, Coulomb friction, published and analytic checks."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from flexctl import ArmParameters, FlexibleArm, ParameterError
from flexctl.io.files import load_arm_parameters
from flexctl.model import fem
from flexctl.model.linearization import linearize, linearize_numeric
from flexctl.model.reduction import ReducedArm, accel_reduced
from flexctl.model.statics import equilibrium
from flexctl.sim import fast

ARMS = Path(__file__).resolve().parents[2] / "examples" / "arms"

#: Every new field on, with damping, on a small uneven mesh.
EVERYTHING = dict(n_elements=(3, 2), joint2_inertia=2e-3, payload_inertia=3e-4, gravity=9.81,
                  coulomb_friction=(0.02, 0.01), joint_damping=(3e-3, 1e-3),
                  structural_damping=(1e-3, 2e-3), payload_mass=0.03)
CASES = {
    "housing": dict(n_elements=(3, 3), joint2_inertia=2e-3),
    "payload": dict(n_elements=(2, 3), payload_inertia=3e-4),
    "everything": EVERYTHING,
}


def random_state(arm, rng, deflection=0.02, rate=1.0):
    x = np.zeros(arm.n_x)
    x[: arm.n_flex] = deflection * rng.standard_normal(arm.n_flex)
    x[arm.i_beta], x[arm.i_phi] = rng.uniform(-np.pi, np.pi, 2)
    x[arm.n_q :] = rate * rng.standard_normal(arm.n_q)
    return x


@pytest.fixture(scope="module", params=list(CASES))
def arm(request):
    return FlexibleArm(ArmParameters(**CASES[request.param]))


# ------------------------------------------------------------------- parameters
def test_new_fields_default_to_the_paper_arm():
    p = ArmParameters()
    assert (p.joint2_inertia, p.payload_inertia, p.gravity) == (0.0, 0.0, 0.0)
    assert p.coulomb_friction == (0.0, 0.0)
    a = FlexibleArm(p)
    assert a.n_q == 10 and a.i_s1 is None and a.i_s2 is None
    assert a.gamma_feedthrough == 1.0 / a.k_slope


@pytest.mark.parametrize("field, value, match", [
    ("joint2_inertia", -1e-3, "joint2_inertia must be >= 0"),
    ("payload_inertia", -1.0, "payload_inertia must be >= 0"),
    ("gravity", float("nan"), "gravity must be finite"),
    ("gravity", -9.81, "gravity must be >= 0"),
    ("coulomb_friction", (0.1, 0.2, 0.3), r"coulomb_friction must be a pair \(joint 1, joint 2\)"),
    ("coulomb_friction", (0.1, -0.2), r"coulomb_friction\[joint 2\] must be >= 0"),
    ("friction_velocity", 0.0, "friction_velocity must be > 0"),
    ("joint2_inertia", "big", "joint2_inertia must be a real number"),
])
def test_bad_new_fields_are_refused_by_name(field, value, match):
    with pytest.raises(ParameterError, match=match):
        ArmParameters(**{field: value})


def test_new_fields_round_trip_through_dict_and_files(tmp_path):
    p = ArmParameters(**EVERYTHING)
    assert ArmParameters.from_dict(p.to_dict()) == p
    path = tmp_path / "arm.json"
    path.write_text(json.dumps(p.to_dict()))
    assert load_arm_parameters(path) == p


# -------------------------------------------------------------------- mass matrix
def test_mass_matrix_equals_point_mass_kinetics_plus_tip_inertias(arm):
    """M = sum M_k J_k^T J_k + J1, J2 + Jh2 on phi + s1 + Jp on beta + s2."""
    q = random_state(arm, np.random.default_rng(3), deflection=0.05)[: arm.n_q]
    eps = 1e-6
    J = np.stack([(arm.node_positions(q + eps * e) - arm.node_positions(q - eps * e)) / (2 * eps)
                  for e in np.eye(arm.n_q)], axis=-1)
    masses = np.concatenate(([0.0], arm.M1, arm.M2))
    M = np.einsum("k,kdi,kdj->ij", masses, J, J)
    M[arm.i_phi, arm.i_phi] += arm.J1
    M[arm.i_beta, arm.i_beta] += arm.J2
    for i, Jt, j in ((arm.i_s1, arm.Jh2, arm.i_phi), (arm.i_s2, arm.Jp, arm.i_beta)):
        if i is not None:
            w = np.zeros(arm.n_q)
            w[[i, j]] = 1.0
            M += Jt * np.outer(w, w)
    np.testing.assert_allclose(arm.mass_matrix(q), M, rtol=1e-8, atol=1e-12)
    assert np.linalg.eigvalsh(M).min() > 0


def test_arrow_solve_and_compiled_kernels_match_the_dense_model(arm):
    rng = np.random.default_rng(4)
    x = random_state(arm, rng)
    q, dq = x[: arm.n_q], x[arm.n_q :]
    rhs = rng.standard_normal(arm.n_q)
    M = arm.mass_matrix(q)
    np.testing.assert_allclose(arm.solve_mass(q, rhs), np.linalg.solve(M, rhs), rtol=1e-10)
    tau = rng.standard_normal(2)
    ref = arm.accelerations(q, dq, tau)
    np.testing.assert_allclose(fast.accelerations(arm, q, dq, tau), ref, rtol=1e-11,
                               atol=1e-12 * np.abs(ref).max())
    # modes= reduction: every mode kept reproduces the full model, in NumPy and compiled
    red = ReducedArm(arm, tuple(c.size for c in arm.link_coordinates))
    y = red.reduce(x)
    p, dp = y[: red.n_q], y[red.n_q :]
    out = np.empty(red.n_q)
    P, dims = red.pack()
    accel_reduced(P, dims, p, dp, tau, np.empty(red.n_q + red.n_q**2), out)
    for acc in (red.accelerations(p, dp, tau), out):
        np.testing.assert_allclose(acc @ red.T.T, ref, rtol=1e-9, atol=1e-10 * np.abs(ref).max())


def test_tip_slope_with_inertia_removes_the_gamma_feedthrough():
    for n in (2, 4, 8):
        arm = FlexibleArm(ArmParameters(n_elements=(n, 2), joint2_inertia=1e-3))
        sys = linearize(arm, 0.2, 0.5, outputs=("gamma", "dgamma"))
        assert sys.D[0, 1] == 0.0 and arm.gamma_feedthrough == 0.0
        # gamma = beta - phi - s1 is a plain state output
        C = np.zeros(arm.n_x)
        C[[arm.i_beta, arm.i_phi, arm.i_s1]] = 1.0, -1.0, -1.0
        np.testing.assert_array_equal(sys.C[0], C)


def test_frequencies_approach_the_condensed_model_as_the_housing_inertia_vanishes():
    base = FlexibleArm(ArmParameters(n_elements=(3, 3)))
    f0 = base.natural_frequencies(0.0, 0.4)
    gaps = []
    for J in (1e-6, 1e-8, 1e-10):
        f = FlexibleArm(ArmParameters(n_elements=(3, 3), joint2_inertia=J)).natural_frequencies(
            0.0, 0.4)
        gaps.append(np.abs(f[: f0.size] / f0 - 1).max())
    assert gaps[0] < 1e-2 and gaps[1] < 1e-3 * 1.1 * 10 and gaps[2] < 1e-5
    assert gaps[0] > gaps[1] > gaps[2]  # the extra (slope) mode goes to infinite frequency


# ----------------------------------------------------------------- energy, power
def _energy_rate(arm, x, tau):
    """dE/dt = grad E . f(x, tau), by central differences."""
    f = arm.dynamics(0.0, x, tau)
    eps = 1e-7
    return sum((arm.energy(x + eps * fi * e) - arm.energy(x - eps * fi * e)) / (2 * eps)
               for fi, e in zip(f, np.eye(arm.n_x)) if fi != 0.0)


def test_power_balance_with_every_new_field():
    """dE/dt = tau . (dphi, dgamma) - dq' D dq - friction power, E with gravity's potential."""
    arm = FlexibleArm(ArmParameters(**EVERYTHING))
    rng = np.random.default_rng(7)
    for _ in range(3):
        x = random_state(arm, rng, deflection=0.01, rate=0.05)  # rates near v_f: tanh curved
        dq = x[arm.n_q :]
        tau = rng.standard_normal(2) * 0.1
        rates = dq @ arm.input_matrix  # (dphi, dgamma)
        predicted = (tau @ rates - dq @ arm.damping_matrix @ dq
                     - np.asarray(arm.friction) @ (np.tanh(rates / arm.friction_velocity) * rates))
        assert _energy_rate(arm, x, tau) == pytest.approx(predicted, rel=1e-6, abs=1e-9)


def test_energy_is_conserved_with_inertias_and_gravity():
    from scipy.integrate import solve_ivp

    arm = FlexibleArm(ArmParameters(n_elements=(2, 1), joint2_inertia=2e-3,
                                    payload_inertia=3e-4, gravity=9.81, flexural_rigidity=0.1))
    x0 = random_state(arm, np.random.default_rng(2), deflection=0.005, rate=0.5)
    sol = solve_ivp(lambda t, x: arm.dynamics(t, x, np.zeros(2)), (0, 0.2), x0,
                    method="DOP853", rtol=1e-10, atol=1e-12, t_eval=np.linspace(0, 0.2, 5))
    E = arm.energy(sol.y.T)
    scale = arm.kinetic_energy(x0) + abs(arm.potential_energy(x0))
    assert np.abs(E - E[0]).max() < 1e-7 * scale


# ------------------------------------------------------------------------ gravity
def test_equilibrium_holds_still_and_its_torques_tend_to_the_rigid_arm():
    arm = FlexibleArm(ArmParameters(**EVERYTHING))
    eq = equilibrium(arm, (0.4, -0.7))
    q0 = eq.x0[: arm.n_q]
    np.testing.assert_allclose(arm.stiffness_matrix @ q0 + arm.gravity_forces(q0),
                               arm.input_matrix @ eq.u0, atol=1e-12)
    assert not np.any(eq.x0[arm.n_q :])
    # rigid limit
    p = ArmParameters(**{**EVERYTHING, "flexural_rigidity": 1e9})
    phi, beta = 0.4, -0.7
    u0 = equilibrium(FlexibleArm(p), (phi, beta)).u0
    (l1, l2), (r1, r2), g = p.length, p.mass_per_length, p.gravity
    tau2 = g * np.cos(beta) * (r2 * l2**2 / 2 + p.payload_mass * l2)
    tau1 = g * np.cos(phi) * (r1 * l1**2 / 2 + (p.joint2_mass + r2 * l2 + p.payload_mass) * l1)
    np.testing.assert_allclose(u0, [tau1 + tau2, tau2], rtol=1e-8)


def _cantilever(x, L, EI, w, P, M):
    """Deflection (up) under a uniform load w (N/m down), tip force P (down), tip moment M."""
    return -(w * x**2 * (6 * L**2 - 4 * L * x + x**2) / (24 * EI)
             + P * x**2 * (3 * L - x) / (6 * EI) + M * x**2 / (2 * EI))


@pytest.mark.parametrize("j2", [0.0, 1e-3])
def test_gravity_sag_equals_the_cantilever_formulas(j2):
    """Horizontal pose: link 2 a uniformly loaded cantilever with the payload at its tip;
    link 1 the same with link 2's weight and its holding torque at its end."""
    g, mp, mj = 9.81, 0.02, 0.08
    base = dict(gravity=g, payload_mass=mp, joint2_mass=mj, joint2_inertia=j2)
    errs = []
    for n in (8, 16, 32):
        arm = FlexibleArm(ArmParameters(n_elements=(n, n), **base))
        p = arm.params
        eq = equilibrium(arm, (0.0, 0.0))
        (l1, l2), (ei1, ei2), (r1, r2) = p.length, p.flexural_rigidity, p.mass_per_length
        # exact for the lumped (nodal) loads at every mesh: the flexibility matrix
        tau2 = eq.u0[1]
        np.testing.assert_allclose(
            eq.x0[n : 2 * n], -fem.cantilever_flexibility(ei2, arm.X2) @ (g * arm.M2), rtol=1e-9)
        lumped1 = -fem.cantilever_flexibility(ei1, arm.X1) @ (g * arm.M1_total) \
            - tau2 * arm.X1**2 / (2 * ei1)
        np.testing.assert_allclose(eq.x0[:n], lumped1, rtol=1e-9)
        # and converging to the uniformly loaded continuum
        u2 = _cantilever(arm.X2, l2, ei2, r2 * g, mp * g, 0.0)
        u1 = _cantilever(arm.X1, l1, ei1, r1 * g, (mj + r2 * l2 + mp) * g, tau2)
        assert tau2 == pytest.approx(g * (r2 * l2**2 / 2 + mp * l2), rel=1e-3)
        errs.append(max(abs(eq.x0[n - 1] / u1[-1] - 1), abs(eq.x0[2 * n - 1] / u2[-1] - 1)))
    assert errs[-1] < 1e-3
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.1)  # 1/n^2


def test_linearisation_about_the_deflected_equilibrium_matches_central_differences():
    arm = FlexibleArm(ArmParameters(**EVERYTHING))
    outs = ("phi", "gamma", "dgamma", "tip_x", "tip_y", "tip_deflection", "joint2_deflection")
    sys = linearize(arm, 0.4, -0.3, outputs=outs)
    op = sys.operating_point
    eq = equilibrium(arm, (0.4, -0.3))
    np.testing.assert_array_equal(op.x0, eq.x0)
    np.testing.assert_array_equal(op.u0, eq.u0)
    assert op.is_equilibrium and np.abs(op.u0).min() > 0 and np.abs(op.x0[: arm.n_flex]).max() > 0
    num = linearize_numeric(arm, op.x0, op.u0, outputs=outs)
    assert np.abs(num.operating_point.dx0).max() < 1e-9
    for name in "ABCD":
        a, b = getattr(sys, name), getattr(num, name)
        np.testing.assert_allclose(a, b, atol=1e-8 * max(1.0, np.abs(a).max()), err_msg=name)


# ------------------------------------------------------- published and continuum
def _tip_body_roots(mu, j, k=2):
    """Roots lambda l of a clamped beam with tip mass mu = M / (rho l), inertia j = J / (rho l^3).

    1 + cos cosh + mu L (cos sinh - sin cosh) - j L^3 (cosh sin + sinh cos)
    + mu j L^4 (1 - cos cosh) = 0.
    """

    def f(L):
        c, s, ch, sh = np.cos(L), np.sin(L), np.cosh(L), np.sinh(L)
        return (1 + c * ch + mu * L * (c * sh - s * ch) - j * L**3 * (ch * s + sh * c)
                + mu * j * L**4 * (1 - c * ch)) / ch

    xs = np.linspace(0.05, 20.0, 4000)
    fx = f(xs)
    roots = [brentq(f, a, b) for a, b, fa, fb in zip(xs[:-1], xs[1:], fx[:-1], fx[1:])
             if fa * fb < 0]
    return np.array(roots[:k])


def test_clamped_beam_with_tip_mass_and_inertia_converges_to_the_continuum():
    L, rho, EI, Mt, Jt = 0.4, 0.3, 2.0, 0.15, 2e-3
    lam = _tip_body_roots(Mt / (rho * L), Jt / (rho * L**3))
    exact = lam**2 * np.sqrt(EI / (rho * L**4)) / (2 * np.pi)
    errs = []
    for n in (8, 16, 32):
        p = ArmParameters(length=L, mass_per_length=rho, flexural_rigidity=EI, n_elements=n,
                          payload_mass=Mt, payload_inertia=Jt)
        errs.append(np.abs(FlexibleArm(p).clamped_link_frequencies(2) / exact - 1))
    assert np.all(errs[-1] < 1e-3)
    np.testing.assert_allclose(errs[0] / errs[1], 4.0, rtol=0.1)


def test_de_luca_siciliano_table_is_reproduced_with_1_over_n2_convergence():
    p = load_arm_parameters(ARMS / "deluca_siciliano_1991.toml")
    published = {1: (0.48, 1.80), 2: (2.18, 15.91)}
    arm = FlexibleArm(p)
    for link, f in published.items():
        np.testing.assert_allclose(arm.clamped_link_frequencies(link, k=2), f, atol=5e-3)
    # the continuum: each link with the rigid tip body the table assumes
    (l1, l2), (r1, r2), (ei1, ei2) = p.length, p.mass_per_length, p.flexural_rigidity
    tip = {1: (p.joint2_mass + r2 * l2 + p.payload_mass,
               p.joint2_inertia + p.rotor_inertia + r2 * l2**3 / 3 + p.payload_mass * l2**2
               + p.payload_inertia),
           2: (p.payload_mass, p.payload_inertia)}
    for link, (length, rho, ei) in ((1, (l1, r1, ei1)), (2, (l2, r2, ei2))):
        m_t, j_t = tip[link]
        lam = _tip_body_roots(m_t / (rho * length), j_t / (rho * length**3))
        exact = lam**2 * np.sqrt(ei / (rho * length**4)) / (2 * np.pi)
        np.testing.assert_allclose(exact, published[link], atol=5e-3)
        errs = [np.abs(FlexibleArm(p.replace(n_elements=n)).clamped_link_frequencies(link)
                       - exact) for n in (8, 16, 32)]
        assert np.all(errs[-1] < 1e-3 * exact)
        np.testing.assert_allclose(errs[1] / errs[2], 4.0, rtol=0.1)  # 1/n^2


def test_clamped_link_frequencies_validate_their_arguments():
    arm = FlexibleArm()
    with pytest.raises(ParameterError, match="link must be 1 or 2"):
        arm.clamped_link_frequencies(3)
    with pytest.raises(ParameterError, match="k must be an integer from 1 to 4"):
        arm.clamped_link_frequencies(1, k=5)


@pytest.mark.parametrize("name", ["paper_table1.toml", "deluca_siciliano_1991.toml",
                                  "quanser_2dsfl_like.toml"])
def test_example_arm_files_load(name):
    p = load_arm_parameters(ARMS / name)
    arm = FlexibleArm(p)
    assert np.all(np.isfinite(arm.natural_frequencies()))
    if name == "paper_table1.toml":  # the defaults, EI written out as 0.39
        ref = ArmParameters()
        assert p.replace(flexural_rigidity=ref.flexural_rigidity) == ref
        np.testing.assert_allclose(p.flexural_rigidity, ref.flexural_rigidity, rtol=1e-15)
