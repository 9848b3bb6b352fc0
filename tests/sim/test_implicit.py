"""The compiled Radau IIA integrator: scipy's constants, agreement, invariants, convergence."""

import numpy as np
import pytest
import scipy.integrate
import scipy.integrate._ivp.radau as scipy_radau
from numba import njit

import flexctl
from flexctl.model.reduction import ReducedArm
from flexctl.sim import fast, implicit, loop
from flexctl.sim.methods import STIFF_FREQUENCY, highest_frequency, joint_rate, resolve_method

QUINTIC = flexctl.Maneuver(end=(0.5, 0.2), duration=0.3, profile="quintic")


def _arm(n, **kw):
    return flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=n, **kw))


@pytest.fixture(scope="module")
def arm3():
    return _arm((3, 2))


@pytest.fixture(scope="module")
def reference3(arm3):
    """A converged solution: compiled RK45 at rtol 1e-11."""
    return fast.simulate_fast(arm3, flexctl.PD(), QUINTIC, 0.35, dt_out=0.01, method="RK45",
                              rtol=1e-11, atol=1e-14)


def _err(res, ref):
    """Largest state difference over the largest state magnitude."""
    return np.abs(res.x - ref.x).max() / np.abs(ref.x).max()


def _tip_err(res, ref):
    """The benchmarks' error: largest tip-position difference over the peak tip deflection."""
    return np.linalg.norm(res.tip - ref.tip, axis=1).max() / np.abs(ref.tip_deflection).max()


def test_constants_are_scipys():
    for name, ours in (("C", implicit.RADAU_C), ("E", implicit.RADAU_E), ("T", implicit.RADAU_T),
                       ("TI", implicit.RADAU_TI), ("P", implicit.RADAU_P)):
        np.testing.assert_allclose(ours, getattr(scipy_radau, name), rtol=1e-15, atol=1e-15)
    assert implicit.MU_REAL == pytest.approx(scipy_radau.MU_REAL, rel=1e-15)
    assert implicit.MU_COMPLEX == pytest.approx(scipy_radau.MU_COMPLEX, rel=1e-15)
    np.testing.assert_allclose(implicit.RADAU_T @ implicit.RADAU_TI, np.eye(3), atol=1e-14)


def test_reduced_solve_equals_the_dense_one():
    """(mu I - J) x = r through the reduced (q, x_c) system equals a dense solve."""
    rng = np.random.default_rng(5)
    nq, nc = 4, 2
    ny, nr = 2 * nq + nc, nq + nc
    Jb = rng.normal(size=(nr, ny))
    J = np.zeros((ny, ny))
    J[:nq, nq : 2 * nq] = np.eye(nq)
    J[nq:] = Jb
    for mu in (3.7, 2.1 - 3.4j):
        G = np.zeros((nr, nr), dtype=type(mu))
        implicit._form(Jb, mu, nq, G)
        piv = np.zeros(nr, np.int64)
        assert implicit._lu_factor(G, piv)
        r = rng.normal(size=ny) + (1j * rng.normal(size=ny) if isinstance(mu, complex) else 0)
        out, u = np.zeros(ny, dtype=r.dtype), np.zeros(nr, dtype=r.dtype)
        implicit._solve(Jb, G, piv, mu, nq, r, out, u)
        np.testing.assert_allclose(out, np.linalg.solve(mu * np.eye(ny) - J, r), rtol=1e-10)


def test_agrees_with_rk45_and_scipy_radau(arm3, reference3):
    radau = fast.simulate_fast(arm3, flexctl.PD(), QUINTIC, 0.35, dt_out=0.01, method="Radau")
    assert radau.info["method"] == "Radau"
    assert _err(radau, reference3) < 1e-5  # rtol 1e-6
    plain = flexctl.simulate(arm3, flexctl.PD(), QUINTIC, 0.35, dt_out=0.01, method="Radau",
                             backend="scipy")
    assert plain.info == {"backend": "scipy", "method": "Radau", "modes": None}
    assert _err(plain, reference3) < 1e-5 and _err(radau, plain) < 1e-5


def test_error_falls_with_the_tolerance(arm3, reference3):
    errs = [_err(fast.simulate_fast(arm3, flexctl.PD(), QUINTIC, 0.35, dt_out=0.01,
                                    method="Radau", rtol=rtol, atol=rtol * 1e-3), reference3)
            for rtol in (1e-4, 1e-6, 1e-8)]
    assert errs[2] < 1e-7
    assert errs[0] > 10 * errs[1] > 100 * errs[2]  # tolerance proportionality


def test_sampled_and_dynamic_laws_agree_with_rk45():
    arm = _arm((2, 2))
    man = flexctl.Maneuver(end=(0.4, 0.2), duration=0.15, profile="quintic")
    pd = flexctl.PD(sample_time=5e-3)
    a, b = (fast.simulate_fast(arm, pd, man, 0.2, method=m, rtol=1e-9, atol=1e-12)
            for m in ("RK45", "Radau"))
    assert _err(b, a) < 1e-6
    assert np.all(b.tau[1:5] == b.tau[0])  # zero-order hold
    import control as ct

    from flexctl.design.lqg import design_lqg
    from flexctl.design.sensors import ENCODERS
    from flexctl.model.linearization import linearize

    sys = linearize(arm, 0.2, 0.1, outputs=ENCODERS)
    lqg = design_lqg(sys, ct.lqr(sys, np.eye(arm.n_x), np.eye(2))[0], method="luenberger")
    assert lqg.initial_state(arm, arm.pose_state(0.0, 0.0)).size == arm.n_x  # observer states
    a, b = (fast.simulate_fast(arm, lqg, man, 0.2, method=m, rtol=1e-9, atol=1e-12)
            for m in ("RK45", "Radau"))
    assert _err(b, a) < 1e-6 and np.abs(b.xc - a.xc).max() < 1e-6 * np.abs(a.xc).max()


def test_the_ladder_of_a_sampled_laws_step_sizes():
    rungs = [implicit._rung(j) for j in range(2 * implicit._LEVELS + 1)]
    m = [r[0] for r in rungs]
    assert m[:9] == [1, 2, 3, 4, 6, 8, 12, 16, 24] and m == sorted(m)
    assert all(mj * units == implicit._ONE for mj, units in rungs)  # each divides the span


def _held_workspaces(monkeypatch):
    """The Radau workspaces the runs after this call create, in order."""
    held, real = [], implicit.workspace

    def workspace(*args):
        held.append(real(*args))
        return held[-1]

    monkeypatch.setattr(implicit, "workspace", workspace)
    return held


def test_a_sampled_law_factorises_per_jacobian_not_per_sample(monkeypatch):
    held = _held_workspaces(monkeypatch)
    monkeypatch.setattr(implicit, "SPLIT_SAMPLED", False)  # every transient integrated
    arm = _arm((6, 6), structural_damping=(1e-4, 1e-4))
    man = flexctl.Maneuver(end=(0.4, 0.2), duration=0.15, profile="quintic")
    pd = flexctl.PD(sample_time=2e-3)
    b = fast.simulate_fast(arm, pd, man, 0.3, method="Radau")
    a = fast.simulate_fast(arm, pd, man, 0.3, method="RK45", rtol=1e-11, atol=1e-14)
    assert _tip_err(b, a) < 1e-6
    c = implicit.counters(held[-1])
    n_samples = 150
    assert c["transient_models"] == 0
    assert c["steps"] > 2 * n_samples  # several steps a sample, of a few sizes ...
    assert c["factorisations"] < n_samples
    assert c["factorisations"] <= 6 * c["jacobians"]  # ... each factorised once a Jacobian


@pytest.fixture(scope="module")
def damped10():
    """A 10 + 10 arm with structural damping under a 1 ms sampled PD, and its converged run."""
    arm = _arm(10, structural_damping=(1e-4, 1e-4))
    man = flexctl.Maneuver(end=(0.6, -0.3), duration=0.25, profile="quintic")
    pd = flexctl.PD(sample_time=1e-3)
    ref = fast.simulate_fast(arm, pd, man, 0.35, method="RK45", rtol=1e-11, atol=1e-14)
    return arm, pd, man, ref


def test_the_split_off_transient_leaves_the_solution_and_cuts_the_steps(monkeypatch, damped10):
    """The split is exact whatever its model: with it, without it and with the model
    rebuilt at every sample the runs agree with the converged one to the tolerance; with it
    the error control no longer follows each torque step's transient down."""
    arm, pd, man, ref = damped10
    held = _held_workspaces(monkeypatch)
    runs, steps = {}, {}
    for name, split, every in (("split", True, 0), ("plain", False, 0), ("fresh", True, 1)):
        monkeypatch.setattr(implicit, "SPLIT_SAMPLED", split)
        monkeypatch.setattr(implicit, "SPLIT_REBUILD_EVERY", every)
        for rtol in (1e-6, 1e-8):
            runs[name, rtol] = fast.simulate_fast(arm, pd, man, 0.35, method="Radau",
                                                  rtol=rtol, atol=rtol * 1e-3)
        c = implicit.counters(held[-1])
        steps[name] = c["steps"] + c["rejected"]
        assert (c["transient_models"] == 0) == (not split)
        assert not every or c["transient_models"] == 350  # one a sample
    for name in ("split", "plain", "fresh"):
        assert _tip_err(runs[name, 1e-6], ref) < 1e-6
        assert _tip_err(runs[name, 1e-8], ref) < 2e-8  # it falls with the tolerance
    assert steps["split"] < 0.6 * steps["plain"]
    assert steps["fresh"] < steps["split"]  # a fresh model leaves the least transient


def test_the_newton_counters_account_for_every_accepted_step(monkeypatch, damped10):
    """Each sample is an interval with one accepted first step; every accepted step took
    from one to _NEWTON_MAXITER Newton iterations, counted for first steps and the others
    apart, and the first steps' rejections are among the rejections."""
    arm, pd, man, _ = damped10
    held = _held_workspaces(monkeypatch)
    fast.simulate_fast(arm, pd, man, 0.35, method="Radau")
    c = implicit.counters(held[-1])
    n_samples, most = 350, implicit._NEWTON_MAXITER
    assert n_samples <= c["first_step_iterations"] <= most * n_samples
    others = c["steps"] - n_samples
    assert others <= c["other_step_iterations"] <= most * others
    assert 0 <= c["first_steps_rejected"] <= c["rejected"]


def test_the_ramps_kinks_are_moved_into_the_split_on_damped_links(monkeypatch, damped10):
    """At each sample the integrated part's torque ramp changes slope; moving the free
    response that sets off into the closed form leaves the solution as it was (the split
    is exact) and saves steps. It is done on damped links only (implicit.SPLIT_KINK)."""
    arm, pd, man, ref = damped10
    held = _held_workspaces(monkeypatch)
    steps = {}
    for kink in (True, False):
        monkeypatch.setattr(implicit, "SPLIT_KINK", kink)
        for rtol in (1e-6, 1e-8):
            run = fast.simulate_fast(arm, pd, man, 0.35, method="Radau", rtol=rtol,
                                     atol=rtol * 1e-3)
            assert _tip_err(run, ref) < (1e-6 if rtol == 1e-6 else 2e-8)
            assert held[-1][5][implicit._KINK] == float(kink)
        c = implicit.counters(held[-1])
        steps[kink] = c["steps"] + c["rejected"]
    assert steps[True] < 0.85 * steps[False]  # 3687 against 5122 steps
    monkeypatch.setattr(implicit, "SPLIT_KINK", True)
    fast.simulate_fast(_arm(4), pd, man, 0.05, method="Radau")  # undamped: not moved
    assert held[-1][5][implicit._KINK] == 0.0


def test_what_rings_in_the_integrated_part_is_moved_into_the_split(monkeypatch):
    """Undamped, what the model's drift leaves ringing in the integrated part never decays;
    moving it into the closed form at each sample saves steps and leaves the solution."""
    import math

    arm = _arm(10)
    man = flexctl.Maneuver(end=(0.6, -0.3), duration=0.25, profile="quintic")
    pd = flexctl.PD(sample_time=1e-3)
    ref = fast.simulate_fast(arm, pd, man, 0.35, method="RK45", rtol=1e-11, atol=1e-14)
    held = _held_workspaces(monkeypatch)
    steps, default = {}, implicit.SPLIT_RECAPTURE
    for recapture in (default, math.inf):
        monkeypatch.setattr(implicit, "SPLIT_RECAPTURE", recapture)
        run = fast.simulate_fast(arm, pd, man, 0.35, method="Radau")
        assert _tip_err(run, ref) < 1e-6
        c = implicit.counters(held[-1])
        steps[recapture] = c["steps"] + c["rejected"]
    assert steps[default] < 0.75 * steps[math.inf]


def test_the_split_holds_for_output_between_samples_limits_gravity_and_a_dynamic_law():
    """Dense output inside a sample adds the transient at the output time; clipped torques,
    gravity and a law with states of its own (an LQG designed on 4 + 4 elements, run on
    8 + 8) are all the same to it."""
    from flexctl.design.lqr import DESIGN_OUTPUTS

    Ts, damping = 2e-3, (5e-5, 5e-5)
    vertical = _arm(8, structural_damping=damping, gravity=9.81)
    flat = _arm(8, structural_damping=damping)
    sys = flexctl.linearize(_arm(4), 0.5, 0.2, outputs=DESIGN_OUTPUTS + ("gamma",))
    lqg = flexctl.design_lqg(sys, flexctl.design_lqr(sys, sample_time=Ts).K,
                             sensors=flexctl.Sensors(noise_std=0.0, quantization=0.0),
                             sample_time=Ts, Qn=1e-3, Rn=np.diag([1e-8, 1e-8]))
    cases = ((vertical, flexctl.PD(sample_time=Ts / 2), (1.4, 0.1), (1.7, -0.2), (0.3, 0.05)),
             (flat, lqg.on_arm(flat), (0.2, 0.0), (0.5, 0.2), None))
    for arm, law, start, end, limit in cases:
        man = flexctl.Maneuver(start=start, end=end, duration=0.2, profile="quintic")
        kw = dict(dt_out=law.sample_time / 4, torque_limit=limit)
        ref = fast.simulate_fast(arm, law, man, 0.3, method="RK45", rtol=1e-11, atol=1e-14, **kw)
        run = fast.simulate_fast(arm, law, man, 0.3, method="Radau", **kw)
        if limit is not None:
            assert np.abs(ref.tau).max(axis=0)[1] == pytest.approx(limit[1])  # it bites
        assert _tip_err(run, ref) < 1e-6
        assert np.abs(run.tau - ref.tau).max() < 1e-5 * np.abs(ref.tau).max()
        if ref.xc.shape[1]:
            assert np.abs(run.xc - ref.xc).max() < 1e-5 * np.abs(ref.xc).max()


def test_the_transient_modes_solve_their_equation():
    """eta' = lam eta + beta (1 - s / T), eta(0) = eta0, in closed form on both sides of the
    series' switch, against scipy's solution; and the rate it returns is that derivative."""
    T = 1e-3
    for lam in (-3e4 + 2e3j, -20.0 + 9e3j, -2.5e6 + 0j, 300j, -1.0 + 5.0j):
        eta0, beta = 0.3 - 0.7j, 1.1 + 0.4j
        il, il2 = 1.0 / lam, 1.0 / (lam * lam * T)

        def rhs(s, y, lam=lam, beta=beta):
            e = y[0] + 1j * y[1]
            d = lam * e + beta * (1.0 - s / T)
            return [d.real, d.imag]

        switch = 1e-2 / abs(lam)  # where the series gives way to the closed form
        grid = np.unique(np.clip([0.0, 1e-9, 0.999 * switch, 1.001 * switch, 3e-4, T], 0.0, T))
        sol = scipy.integrate.solve_ivp(rhs, (0.0, T), [eta0.real, eta0.imag], t_eval=grid,
                                        method="DOP853", rtol=1e-12, atol=1e-14)
        for s, re, im in zip(grid, *sol.y):
            eta, rate = implicit._amplitude(lam, s, T, eta0, beta, il, il2)
            assert abs(eta - (re + 1j * im)) < 1e-9 * (1 + abs(beta) / abs(lam) + abs(eta0))
            assert abs(rate - (lam * eta + beta * (1 - s / T))) <= 1e-12 * abs(lam * eta)


def test_the_stage_values_are_the_closed_form():
    """The stages' transient, from each step size's exponentials and per-interval constants
    (and, for a second-order model, summed over the positions alone), equals the closed
    form at the three nodes, and its rate is the closed form's."""
    rng = np.random.default_rng(3)
    nq, T, t, h = 5, 1e-3, 2.5e-4, 1.25e-4
    lam = np.array([-3e4 + 2e3j, -20.0 + 9e3j, -2.5e6 + 0j, 300j, -4e2 + 0j])
    eta0 = rng.normal(size=5) + 1j * rng.normal(size=5)
    beta = rng.normal(size=5) + 1j * rng.normal(size=5)
    il, il2 = 1.0 / lam, 1.0 / (lam * lam * T)
    phi = rng.normal(size=(5, nq))  # real position shapes, weighted
    Mr = np.hstack([phi, lam.real[:, None] * phi])
    Mi = np.hstack([np.zeros_like(phi), lam.imag[:, None] * phi])
    A, LA, B0, B1 = (np.zeros(5, complex) for _ in range(4))
    implicit._stage_constants(5, lam, eta0, beta, il, il2, T, A, LA, B0, B1)
    E, X = np.exp(lam * t), np.exp(np.outer(implicit.RADAU_C * h, lam))
    d, dp = np.zeros(2 * nq), np.zeros(2 * nq)
    for nso in (0, nq):
        D, Dp = np.zeros((3, 2 * nq)), np.zeros((3, 2 * nq))
        implicit._delta_stages(t, h, 5, Mr, Mi, lam, A, LA, B0, B1, D, Dp, nso, E, X)
        for c in range(3):
            implicit._delta(t + implicit.RADAU_C[c] * h, T, 5, Mr, Mi, lam, eta0, beta, il,
                            il2, d, dp, True, nso)
            np.testing.assert_allclose(D[c], d, rtol=1e-10, atol=1e-12 * np.abs(d).max())
            np.testing.assert_allclose(Dp[c], dp, rtol=1e-10, atol=1e-12 * np.abs(dp).max())


def test_second_order_modes_are_the_jacobians():
    """With the velocity block a polynomial in the position block (damping proportional to
    stiffness) the modes built from the position block alone are the whole Jacobian's,
    with real or complex position modes; their left eigenvectors invert the right ones."""
    rng = np.random.default_rng(8)
    nq = 6
    S = rng.normal(size=(nq, nq))
    for mu in (-np.linspace(1e2, 4e6, nq),  # real modes (a few overdamped below)
               np.array([-1e4 + 3e3j, -1e4 - 3e3j, -5e5, -2e3, -8e5 + 1e4j, -8e5 - 1e4j])):
        Aq = np.real(S @ np.diag(mu) @ np.linalg.inv(S)) if np.isrealobj(mu) else None
        if Aq is None:  # a real matrix with these complex-conjugate eigenvalues
            blocks = np.zeros((nq, nq))
            for i in (0, 4):
                blocks[i:i + 2, i:i + 2] = [[mu[i].real, mu[i].imag], [-mu[i].imag, mu[i].real]]
            blocks[2, 2], blocks[3, 3] = mu[2].real, mu[3].real
            Aq = S @ blocks @ np.linalg.inv(S)
        Av = 1e-4 * Aq - 3.0 * np.eye(nq)
        Jb = np.hstack([Aq, Av])
        L = np.block([[np.zeros((nq, nq)), np.eye(nq)], [Aq, Av]])
        keep = np.zeros((nq, nq)), np.zeros((nq, nq)), np.zeros(nq)
        lam, Phi, Psi, realpos, resid, updated = implicit._second_order_modes(
            Jb, nq, 0.0, *keep, False)
        if realpos:  # real modes are returned in the workspace's arrays alone
            assert Phi.size == Psi.size == 0
            Phi, Psi = keep[0], keep[1]
        V, Vinv = implicit._second_order_vectors(lam, Phi, Psi)
        assert not updated
        if realpos:  # the real modes are kept for the next build to correct
            np.testing.assert_allclose(Aq @ keep[0], keep[0] * keep[2],
                                       atol=1e-9 * np.abs(Aq).max())
            np.testing.assert_allclose(keep[1] @ keep[0], np.eye(nq), atol=1e-9)
        assert resid <= 1e-9 * np.abs(Av).max()  # exact here (to round-off)
        assert realpos == np.isrealobj(mu)
        np.testing.assert_allclose(L @ V, V * lam, atol=1e-9 * np.abs(L @ V).max())
        np.testing.assert_allclose(Vinv @ V, np.eye(2 * nq), atol=1e-8)
        ref = np.linalg.eigvals(L)  # each of ours is one of numpy's (pairs: either order)
        gap = np.abs(lam[:, None] - ref[None, :]).min(axis=1)
        assert np.all(gap <= 1e-9 * np.abs(lam))
        assert np.allclose(np.sort(np.abs(lam)), np.sort(np.abs(ref)), rtol=1e-9)


def test_the_real_second_order_model_is_the_eigenvectors_one():
    """With real position modes the kept modes, their shares of the inputs, their shapes
    and their coordinates of a state come from products with the modes' inverse alone:
    the same as from the eigenvectors of order 2 nq, which they never form."""
    rng = np.random.default_rng(5)
    nq = 7
    mu = -np.array([0.0, 1e-9, 3e3, 4e5, 2.5e7, 9e8, 4e9])  # two rigid, up to overdamped
    Aq = _modes(rng, nq, mu)
    Jb = np.hstack([Aq, 1e-4 * Aq - 2.0 * np.eye(nq)])
    keep = np.zeros((nq, nq)), np.zeros((nq, nq)), np.zeros(nq)
    lam, _, _, realpos, _, _ = implicit._second_order_modes(Jb, nq, 50.0, *keep, False)
    assert realpos
    V, Vinv = implicit._second_order_vectors(lam, keep[0], keep[1])
    ny = 2 * nq
    Bm = np.zeros((ny, 3), complex)
    Bm[nq:, :2] = rng.normal(size=(nq, 2))  # the torques enter the accelerations
    Bm[:, 2] = rng.normal(size=ny)  # a transient carried over
    X = Vinv @ Bm
    out = [np.zeros(ny, complex), np.zeros((ny, 2), complex), np.zeros(ny, complex),
           np.zeros((ny, ny)), np.zeros(ny, np.int64), np.zeros((ny, 2), complex)]
    nk = implicit._real_second_order_model(lam, keep[0], keep[1], Bm, nq, 50.0,
                                           np.abs(Bm[:, :2]).max(), *out)
    lam_k, Bt, eta, Mr, Kp, Cw = out
    kept = [i for i in range(ny) if abs(lam[i]) > 50.0 and lam[i].imag >= -1e-9 * abs(lam[i])]
    # three underdamped pairs (one root each) and two overdamped modes (both roots)
    assert nk == len(kept) == 7
    np.testing.assert_allclose(lam_k[:nk], lam[kept], rtol=1e-12)
    np.testing.assert_allclose(Bt[:nk], X[kept, :2], rtol=1e-9, atol=1e-12 * np.abs(X).max())
    np.testing.assert_allclose(eta[:nk], X[kept, 2], rtol=1e-9, atol=1e-12 * np.abs(X).max())
    wgt = np.where(np.abs(lam[kept].imag) > 1e-9 * np.abs(lam[kept]), 2.0, 1.0)
    np.testing.assert_allclose(Mr[:nk, :nq], wgt[:, None] * V[:nq, kept].real.T, rtol=1e-12)
    Y = rng.normal(size=(ny, 2))
    C2 = np.zeros((2, ny), complex)
    implicit._on_modes(nk, nq, keep[1], Kp, Cw, Y, C2)
    np.testing.assert_allclose(C2[:, :nk], (Vinv[kept] @ Y).T, rtol=1e-9,
                               atol=1e-12 * np.abs(Vinv[kept] @ Y).max())


def _modes(rng, nq, mu):
    """A real matrix with eigenvalues mu and well-conditioned, not orthogonal modes."""
    S = np.linalg.qr(rng.normal(size=(nq, nq)))[0] @ np.diag(rng.uniform(0.5, 2.0, nq))
    S = S + 0.1 * rng.normal(size=(nq, nq))
    return S @ np.diag(mu) @ np.linalg.inv(S)


def test_corrected_modes_are_second_order_accurate():
    """The last modes corrected to first order for a drifted position block: the
    eigenvector residual falls from first order in the drift to second, the eigenvalues
    match numpy's to second order, a pair of modes that came close is refused, and a
    degenerate pair of slow (rigid) modes is left unmixed."""
    rng = np.random.default_rng(3)
    nq = 8
    mu0 = -np.array([0.0, 1e-9, 4e4, 2.5e5, 9e5, 4e6, 1.1e7, 3e7])  # two rigid modes
    A0 = _modes(rng, nq, mu0)
    m0, P0 = np.linalg.eig(A0)
    P0, m0 = np.ascontiguousarray(np.real(P0)), np.real(m0)  # C order, as the workspace's
    dA = rng.normal(size=(nq, nq)) * np.abs(A0).max()
    resid = {}
    for eps in (1e-7, 1e-8):
        A = A0 + eps * dA
        ok, mu, Phi, Psi = implicit._corrected_modes(A, nq, 100.0, P0, np.linalg.inv(P0), m0)
        assert ok
        np.testing.assert_allclose(Psi @ Phi, np.eye(nq), atol=1e-9)
        fast_ = np.abs(mu) > 1e4 * 1.01
        res = np.linalg.norm(A @ Phi - Phi * mu, axis=0) / np.abs(mu) / np.linalg.norm(Phi,
                                                                                       axis=0)
        res_old = np.linalg.norm(A @ P0 - P0 * m0, axis=0) / np.abs(m0 + 1e-300) / \
            np.linalg.norm(P0, axis=0)
        assert np.all(res[fast_] < 1e-2 * res_old[fast_])  # far below first order
        exact = np.sort(np.linalg.eigvals(A).real)[:-2]  # the fast ones (the two rigid last)
        assert np.allclose(np.sort(mu)[:-2], exact, rtol=1e3 * eps**2, atol=0)
        resid[eps] = res[fast_].max()
    assert resid[1e-8] < 0.03 * resid[1e-7]  # second order: 100 times less, give or take
    # two fast modes that came close: the first-order correction would be large, refused
    mu1 = mu0.copy()
    mu1[4] = mu1[5] * (1 + 1e-6)
    A1 = _modes(rng, nq, mu1)
    m1, P1 = np.linalg.eig(A1)
    P1, m1 = np.ascontiguousarray(np.real(P1)), np.real(m1)
    ok = implicit._corrected_modes(A1 + 1e-4 * np.abs(A1).max() * rng.normal(size=(nq, nq)),
                                   nq, 100.0, P1, np.linalg.inv(P1), m1)[0]
    assert not ok


def test_the_split_holds_with_links_damped_unlike(monkeypatch):
    """Links damped unlike leave the velocity block off-diagonal on the position modes:
    the second-order model is then far from the Jacobian's, and the whole Jacobian's is
    built instead; the split stays exact and saves most steps, as with equal damping."""
    man = flexctl.Maneuver(end=(0.6, -0.3), duration=0.25, profile="quintic")
    pd = flexctl.PD(sample_time=1e-3)
    held = _held_workspaces(monkeypatch)
    steps = {}
    for damping, split in (((1e-4, 1e-5), True), ((1e-4, 1e-5), False), ((1e-4, 1e-4), True)):
        arm = _arm(8, structural_damping=damping)
        ref = fast.simulate_fast(arm, pd, man, 0.35, method="RK45", rtol=1e-11, atol=1e-14)
        monkeypatch.setattr(implicit, "SPLIT_SAMPLED", split)
        run = fast.simulate_fast(arm, pd, man, 0.35, method="Radau")
        assert _tip_err(run, ref) < 1e-6
        c = implicit.counters(held[-1])
        steps[damping, split] = c["steps"] + c["rejected"]
        form = held[-1][5][implicit._SO]  # the last model: the whole Jacobian's (0) or not
        assert form == (2.0 if damping[1] == 1e-4 else 0.0)
        if damping[1] == 1e-4:  # renewed by correcting the last model's modes
            assert c["transient_models"] > 2
            assert c["corrected_models"] == c["transient_models"] - 1
        elif split:
            assert c["corrected_models"] == 0
    assert steps[(1e-4, 1e-5), True] < 0.4 * steps[(1e-4, 1e-5), False]


def _fd_jacobian(arm, q, h=1e-6):
    """[d ddq / dq, d ddq / d dq] at rest (velocities and torques zero), central differences."""
    nq = arm.n_q
    J = np.empty((nq, 2 * nq))
    for j in range(2 * nq):
        x = np.concatenate((q, np.zeros(nq)))
        x[j] += h
        a = loop.accelerations(arm, x[:nq], x[nq:], np.zeros(2))
        x[j] -= 2 * h
        b = loop.accelerations(arm, x[:nq], x[nq:], np.zeros(2))
        J[:, j] = (a - b) / (2 * h)
    return J


@njit
def _mass_drift(P, dims, q, q_old, Jt):
    return loop.mass_drift(P, dims, q, q_old, Jt)  # (an overload: callable compiled only)


def test_the_mass_drift_moves_the_jacobian_to_the_new_pose():
    """At rest and undeflected the held plant's Jacobian is -M(q)^-1 [K, A K] (the velocity
    terms are quadratic in the rates, the elastic forces zero), so moving it from one pose to
    another by the mass matrix alone is exact there: every stiffness and damping column,
    both tip slopes and links damped unlike."""
    arm = _arm((5, 4), structural_damping=(1e-4, 3e-5), joint2_inertia=1e-5,
               payload_inertia=2e-6)
    P, dims = loop.pack_arm(arm)
    assert dims[3] and dims[4]  # both tip slopes are coordinates
    q1, q2 = (arm.pose_state(p, b)[: arm.n_q] for p, b in ((0.3, 0.9), (-0.4, 2.1)))
    J1, J2 = _fd_jacobian(arm, q1), _fd_jacobian(arm, q2)
    Jt = J1.copy()
    assert _mass_drift(P, dims, q2, q1, Jt)
    drift = np.abs(J2 - J1).max()
    assert drift > 1e-3 * np.abs(J2).max()  # the pose moves the Jacobian
    assert np.abs(Jt - J2).max() < 1e-5 * drift
    # the modal model has none: the Jacobian is left as it is
    Pr, dr = ReducedArm(arm, 3).pack()
    Jr = J1.copy()
    assert not _mass_drift(Pr, dr.astype(np.int32), q2, q1, Jr)
    assert np.array_equal(Jr, J1)


def test_builds_on_the_mass_drift_take_the_steps_of_forward_differences(monkeypatch):
    """A sampled law's modal model rebuilt on the last Jacobian moved by the mass matrix
    (:data:`implicit.SPLIT_MASS_UPDATES`) takes as many steps as on forward differences,
    for n_x right-hand sides fewer a build (one a state)."""
    man = flexctl.Maneuver(end=(0.8, -0.5), duration=0.25, profile="quintic")
    pd = flexctl.PD(sample_time=1e-3)
    arm = _arm(8, structural_damping=(1e-4, 1e-4))
    ref = fast.simulate_fast(arm, pd, man, 0.35, method="RK45", rtol=1e-11, atol=1e-14)
    held, real, runs = [], implicit.workspace, {}
    for updates in (implicit.SPLIT_MASS_UPDATES, 0):
        def workspace(*args, updates=updates):
            held.append(real(*args))
            held[-1][5][implicit._MAXDRIFT] = updates
            return held[-1]

        monkeypatch.setattr(implicit, "workspace", workspace)
        monkeypatch.setattr(implicit, "SPLIT_REBUILD_EVERY", 3)
        run = fast.simulate_fast(arm, pd, man, 0.35, method="Radau")
        assert _tip_err(run, ref) < 1e-6
        runs[updates] = run.nfev, implicit.counters(held[-1])
    (nf_drift, c), (nf_fd, c0) = runs[implicit.SPLIT_MASS_UPDATES], runs[0]
    assert c0["mass_drift_models"] == 0 and c0["transient_models"] > 50
    # all but the first and every (SPLIT_MASS_UPDATES + 1)-th after it
    assert c["mass_drift_models"] == (c["transient_models"] - 1) - (
        (c["transient_models"] - 2) // (implicit.SPLIT_MASS_UPDATES + 1))
    # as many to within 3 % (1206 against 1178; 1397 and 1397 before the ramp's kinks were
    # split off, at half the tolerance: the fewer steps move more with the model)
    assert abs(c["steps"] - c0["steps"]) <= 0.03 * c0["steps"]
    assert nf_fd - nf_drift > 0.9 * c["mass_drift_models"] * arm.n_x


def test_a_model_built_in_a_busy_stretch_is_still_renewed():
    """The rebuild rule's base falls to a lower average that follows its first samples
    (built in a busy stretch, their steps would otherwise never count as drift)."""
    ny = 40
    st = implicit.workspace(ny, ny // 2, True, 0, 2.0, 0.0, True)[5]
    st[implicit._SO] = 2.0  # a second-order model (the cheaper build)
    for steps in [20.0] * implicit._BASE_SAMPLES + [3.0] * 40:  # busy, then quiet
        implicit._rebuild_when_due(st, steps, ny)
    assert st[implicit._SWANT] == 0.0
    n = 0
    while st[implicit._SWANT] == 0.0 and n < 1000:  # the model drifts: 6 steps a sample
        implicit._rebuild_when_due(st, 6.0, ny)
        n += 1
    assert 0 < n <= implicit.SPLIT_REBUILD_COST * ny / 2  # about 3 excess steps a sample


@pytest.fixture(scope="module")
def step8():
    """The paper's step (continuous PD) on 8 + 8 undamped elements, and its converged run."""
    arm, man = _arm(8), flexctl.Maneuver(profile="step")
    ref = fast.simulate_fast(arm, flexctl.PD(), man, 0.15, method="RK45", rtol=1e-11,
                             atol=1e-14)
    return arm, man, ref


def test_what_a_step_sets_ringing_is_split_off_under_a_continuous_law(monkeypatch, step8):
    """Undamped, a step of the reference rings in every mode for good. Split off in closed
    form (and what the model's drift leaves moved into the split at every interval), the
    run agrees with the converged one, its error falls with the tolerance, and it takes a
    fraction of the steps."""
    arm, man, ref = step8
    held = _held_workspaces(monkeypatch)
    steps, errs = {}, {}
    for split in (True, False):
        monkeypatch.setattr(implicit, "SPLIT_CONTINUOUS", split)
        for rtol, tol in ((1e-6, 1e-6), (1e-8, 2e-8)):
            run = fast.simulate_fast(arm, flexctl.PD(), man, 0.15, method="Radau", rtol=rtol,
                                     atol=rtol * 1e-3)
            errs[split, rtol] = _tip_err(run, ref)
            assert errs[split, rtol] < tol
            c = implicit.counters(held[-1])
            steps[split, rtol] = c["steps"] + c["rejected"]
            assert (c["transient_models"] > 0) == split
            assert not split or c["modes"] >= 2 * 8 - 2  # the elastic modes, split
    for rtol in (1e-6, 1e-8):
        assert steps[True, rtol] < 0.4 * steps[False, rtol]
    assert errs[True, 1e-8] < 0.1 * errs[True, 1e-6]  # it falls with the tolerance


def test_a_start_off_equilibrium_is_split_with_a_dynamic_continuous_law(monkeypatch):
    """A start off the equilibrium sets the modes ringing as a step does; a continuous law
    with states of its own (an LQG's estimator) is integrated with the plant, its rows of
    the Jacobian in the modal model, and the split leaves the solution."""
    arm = _arm(6)
    sys = flexctl.linearize(arm, 0.2, 0.1)
    lqg = flexctl.design_lqg(sys, flexctl.design_lqr(sys).K,
                             sensors=flexctl.Sensors(noise_std=0.0, quantization=0.0),
                             Qn=1e-3, Rn=np.diag([1e-8, 1e-8]))
    man = flexctl.Maneuver(end=(0.4, 0.2), duration=0.15, profile="quintic")
    x0 = arm.pose_state(0.05, -0.02)
    ref = fast.simulate_fast(arm, lqg, man, 0.2, method="RK45", rtol=1e-11, atol=1e-14, x0=x0)
    held = _held_workspaces(monkeypatch)
    steps = {}
    for split in (True, False):
        monkeypatch.setattr(implicit, "SPLIT_CONTINUOUS", split)
        run = fast.simulate_fast(arm, lqg, man, 0.2, method="Radau", x0=x0)
        assert _tip_err(run, ref) < 1e-6
        assert np.abs(run.xc - ref.xc).max() < 1e-5 * np.abs(ref.xc).max()
        c = implicit.counters(held[-1])
        assert (c["transient_models"] > 0) == split
        steps[split] = c["steps"] + c["rejected"]
    assert steps[True] < 0.5 * steps[False]


def test_only_runs_that_ring_for_good_are_split(monkeypatch):
    """A smooth run from the equilibrium has nothing to split; a damped step's ringing dies
    out within a few periods of its fast modes, and is integrated as it is."""
    from flexctl.sim.methods import rings

    undamped, damped = _arm(6), _arm(6, structural_damping=1e-4)
    step = flexctl.Maneuver(profile="step")
    assert rings(undamped, step) and rings(undamped, QUINTIC, x0_default=False)
    assert not rings(undamped, QUINTIC) and not rings(damped, step)
    assert rings(_arm(6, structural_damping=(1e-4, 0.0)), step)  # link 2 rings on
    held = _held_workspaces(monkeypatch)
    for arm, man, split in ((undamped, QUINTIC, False), (damped, step, False),
                            (undamped, step, True)):
        fast.simulate_fast(arm, flexctl.PD(), man, 0.05, method="Radau")
        assert (implicit.counters(held[-1])["transient_models"] > 0) == split


def test_energy_is_conserved_on_the_free_undamped_arm():
    arm = _arm((2, 2))
    x0 = arm.pose_state(0.1, -0.2)
    x0[: arm.n + arm.m] = [2e-3, 5e-3, -4e-3, -9e-3]
    x0[arm.n_q + arm.i_phi] = 1.0
    free = flexctl.PD(kp=(0.0, 0.0), kd=(0.0, 0.0))
    res = fast.simulate_fast(arm, free, flexctl.Maneuver(), 0.3, dt_out=0.005, x0=x0,
                             method="Radau", rtol=1e-9, atol=1e-12)
    e = arm.energy(res.x)
    assert np.abs(e - e[0]).max() < 1e-7 * e[0]


def test_sixteen_elements_against_the_reference():
    """The stiff case the method is for: within 1e-3 of the peak tip deflection, far fewer calls."""
    arm = _arm(16)
    man = flexctl.Maneuver(end=(0.5, 0.25), duration=0.2, profile="quintic")
    ref = fast.simulate_fast(arm, flexctl.PD(), man, 0.25, method="RK45", rtol=1e-10,
                             atol=1e-13)
    rk45 = fast.simulate_fast(arm, flexctl.PD(), man, 0.25, method="RK45")
    res = flexctl.simulate(arm, flexctl.PD(), man, 0.25)  # the default path
    assert res.info["method"] == "Radau"
    assert _tip_err(res, ref) < 1e-3
    assert rk45.nfev > 5 * res.nfev


def test_the_joint_dampers_rate_is_that_of_the_linear_model():
    """joint_rate (a 2 x 2 pencil on the motor rates) against the eigenvalues of the
    velocity block -M^-1 D of flexctl.linearize at rest, an independent path: equal to
    1e-9, growing with the mesh as the inertia of the last element of link 1 shrinks."""
    rates = []
    for n in (4, 8):
        arm = _arm(n, coulomb_friction=(0.01, 0.004), joint_damping=(0.01, 0.0),
                   payload_mass=0.05)
        model = flexctl.linearize(arm, 0.0, 0.0)
        nq = arm.n_q
        lin = np.abs(np.linalg.eigvals(model.A[nq:2 * nq, nq:2 * nq])).max()
        assert joint_rate(arm) == pytest.approx(lin, rel=1e-9)
        rates.append(joint_rate(arm))
    assert rates[1] > 4 * rates[0] > 4 * STIFF_FREQUENCY
    assert joint_rate(_arm(8)) == 0.0  # the paper's arm: no dampers


def test_a_stiff_friction_takes_radau_in_a_smooth_run():
    """Friction 0.01 N m (its slope 1 N m s/rad at rest) on the 4 + 4 arm: the highest
    frequency is below STIFF_FREQUENCY, the dampers' rate far above it, and "auto" runs
    Radau in a smooth run, at a third of RK45's right-hand sides or fewer (which follows
    the friction's rate near rest), to the same answer; a step and a sampled law keep
    RK45 there."""
    arm = _arm(4, coulomb_friction=(0.01, 0.01), joint_damping=(0.01, 0.01))
    pd = flexctl.PD()
    assert highest_frequency(arm) < STIFF_FREQUENCY < joint_rate(arm)
    assert resolve_method("auto", arm, pd, QUINTIC) == "Radau"
    assert resolve_method("auto", arm, pd, flexctl.Maneuver(profile="step")) == "RK45"
    assert resolve_method("auto", arm, flexctl.PD(sample_time=1e-3), QUINTIC) == "RK45"
    assert resolve_method("auto", _arm(4), pd, QUINTIC) == "RK45"
    man = flexctl.Maneuver(profile="quintic", duration=1.0)  # and 0.5 s at rest after it
    res = flexctl.simulate(arm, pd, man, 1.5)
    assert res.info["method"] == "Radau" and not res.warnings
    rk45 = flexctl.simulate(arm, pd, man, 1.5, method="RK45")
    ref = flexctl.simulate(arm, pd, man, 1.5, method="RK45", rtol=1e-10, atol=1e-13)
    assert _tip_err(res, ref) < 1e-6 and _tip_err(rk45, ref) < 1e-6
    assert rk45.nfev > 3 * res.nfev


def test_the_default_method():
    pd, step = flexctl.PD(), flexctl.Maneuver(profile="step")
    paper, fine = _arm(4), _arm(8)
    assert highest_frequency(paper) < STIFF_FREQUENCY < highest_frequency(fine)
    w = np.sqrt(np.linalg.eigvals(np.linalg.solve(paper.mass_matrix(np.zeros(paper.n_q)),
                                                  paper.stiffness_matrix)).real.max())
    assert highest_frequency(paper) == pytest.approx(w, rel=0.02)
    assert resolve_method("auto", paper, pd, QUINTIC) == "RK45"  # the paper's arm: unchanged
    assert resolve_method("auto", fine, pd, QUINTIC) == "Radau"
    assert resolve_method("auto", fine, pd, QUINTIC, modes=3) == "RK45"
    assert resolve_method("auto", fine, pd, step) == "RK45"  # every mode rings
    sampled = flexctl.PD(sample_time=1e-3)  # its transients split off on the compiled path
    assert resolve_method("auto", fine, sampled, step) == "Radau"
    assert resolve_method("auto", fine, sampled, QUINTIC, compiled=False) == "RK45"
    assert resolve_method("auto", paper, sampled, QUINTIC) == "RK45"  # not stiff
    assert flexctl.simulate(fine, sampled, QUINTIC, 0.01).info["method"] == "Radau"
    assert flexctl.simulate(fine, sampled, QUINTIC, 0.01,
                            backend="scipy").info["method"] == "RK45"
    damped = _arm(8, structural_damping=1e-3)
    assert resolve_method("auto", damped, flexctl.PD(sample_time=1e-3), step) == "Radau"
    assert resolve_method("BDF", fine, pd, QUINTIC) == "BDF"
    with pytest.raises(flexctl.ParameterError, match="method must be one of"):
        flexctl.simulate(paper, pd, QUINTIC, 0.1, method="Euler")


def test_failures_are_reported(arm3):
    pd = flexctl.PD()
    with pytest.raises(flexctl.SimulationError, match="Radau .compiled. failed.*max_nfev = 300"):
        fast.simulate_fast(arm3, pd, QUINTIC, 0.4, method="Radau", max_nfev=300)
    with pytest.raises(flexctl.SimulationError, match="not finite|step size"):
        fast.simulate_fast(arm3, pd, QUINTIC, 0.05, method="Radau",
                           x0=np.full(arm3.n_x, 1e300))
    x0 = arm3.pose_state(0.0, 0.0)
    x0[arm3.n_q + arm3.i_phi] = 1e160
    with pytest.raises(flexctl.SimulationError, match=r"failed at t = .* s: "):
        fast.simulate_fast(arm3, pd, QUINTIC, 0.05, method="Radau", x0=x0)


def test_the_stop_flag_ends_the_interval(arm3):
    """Ctrl-C sets guard[0]; the kernel returns the stopped code at the next step."""
    law, _ = fast.checked_law(flexctl.PD(), arm3, 0.4)
    P, dims = fast.pack_arm(arm3)
    lim = np.full(2, np.inf)
    LW, LS = fast.law_arrays(law, arm3, 0.4)
    t = np.linspace(0.0, 0.4, 5)
    for stop, code in ((1.0, loop.FAIL_STOPPED), (0.0, 0)):
        guard = np.array([stop, 1e8, 1e-12])
        nfev, status, t_end = implicit.radau_interval(
            P, dims, arm3.pose_state(0.0, 0.0), 0.0, 0.4, t, np.zeros((5, arm3.n_x)), 1e-6,
            1e-9, np.inf, arm3.n_x, LW, LS, fast._maneuver_array(QUINTIC), lim, False,
            np.zeros(2), implicit.workspace(arm3.n_x, arm3.n_q, False, 0, np.inf, 0.0, False),
            guard)
        assert status == code and t_end == (0.0 if stop else 0.4)


def test_a_collapsed_radau_step_under_auto_is_repeated_and_said(monkeypatch):
    fine, pd = _arm(8), flexctl.PD()
    assert resolve_method("auto", fine, pd, QUINTIC) == "Radau"
    real, calls = fast.run_compiled, []

    def stalling(arm, controller, law, maneuver, run, *, method, below=0.0, **kw):
        calls.append((method, run.atol))
        if method == "Radau" and run.atol > below:  # what the compiled Radau reports
            raise flexctl.SimulationError("Radau (compiled) failed at t = 0.01 s: the step "
                                          "size fell below 1e-12 s")
        return real(arm, controller, law, maneuver, run, method=method, **kw)

    # a tighter tolerance gets through: the run is Radau's, at that tolerance
    monkeypatch.setattr(fast, "run_compiled", lambda *a, **k: stalling(*a, below=5e-10, **k))
    res = flexctl.simulate(fine, pd, QUINTIC, 0.02)
    assert calls == [("Radau", 1e-9), ("Radau", 1e-10)]
    assert res.info["method"] == "Radau" and res.info["atol"] == 1e-10
    assert res.info["fallback_from"] == "Radau"
    assert res.warnings[0].startswith("method 'auto': Radau stopped (Radau (compiled) failed")
    assert "repeated with Radau at atol = 1e-10" in res.warnings[0]
    # none does: the explicit method at the tolerance asked for
    calls.clear()
    monkeypatch.setattr(fast, "run_compiled", stalling)
    res = flexctl.simulate(fine, pd, QUINTIC, 0.02)
    assert [c[0] for c in calls] == ["Radau", "Radau", "Radau", "RK45"]
    assert res.info["method"] == "RK45" and res.info["atol"] == 1e-9
    # the same run asked for by name keeps its failure
    with pytest.raises(flexctl.SimulationError, match="step size fell"):
        flexctl.simulate(fine, pd, QUINTIC, 0.02, method="Radau")
    # other failures are not retried
    monkeypatch.setattr(fast, "run_compiled", lambda *a, **k: (_ for _ in ()).throw(
        flexctl.SimulationError("Radau (compiled) failed at t = 0 s: max_nfev = 3 used up")))
    with pytest.raises(flexctl.SimulationError, match="max_nfev"):
        flexctl.simulate(fine, pd, QUINTIC, 0.02)
