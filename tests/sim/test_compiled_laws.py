"""Every controller kind on the compiled path, against the scipy path.

Small arms (2+2 elements) and short maneuvers: the forms are the same at every
element count, and ``tests/sim/test_fast.py`` covers the kernels' size dependence.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

import flexctl
from flexctl.design.lqr import DESIGN_OUTPUTS, rigid_feedforward
from flexctl.sim import fast
from flexctl.sim.controllers import Controller
from flexctl.sim.linear import CompiledLaw, check_law

POSE = (0.5, 0.3)
T_FINAL = 0.3


@pytest.fixture(scope="module")
def arm():
    return flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=2))


@pytest.fixture(scope="module")
def model(arm):
    return flexctl.linearize(arm, *POSE, outputs=DESIGN_OUTPUTS + ("gamma",))


@pytest.fixture(scope="module")
def maneuver():
    return flexctl.Maneuver(profile="quintic", duration=0.2, end=POSE)


def _lqr(model, ts=None, integral=False, ff="none", **kw):
    return flexctl.design_lqr(model, sample_time=ts, integral=integral, **kw).controller(
        feedforward=ff)


def _lqg(model, ts=None, form="current", quantization=0.0, noise=1e-4, delay=0):
    sensors = flexctl.Sensors(noise_std=noise, quantization=quantization, seed=3)
    d = flexctl.design_lqr(model, sample_time=ts, delay=delay)
    return flexctl.design_lqg(model, d if delay else d.K, sensors=sensors, sample_time=ts,
                              form=form, Qn=1e-3, Rn=np.diag([1e-8, 1e-8]))


def _scheduled_lqg(arm, grid, ts=None, form="current"):
    from flexctl.design.scheduling import ScheduledLQGController, design_scheduled_lqg

    sensors = flexctl.Sensors(noise_std=1e-4, quantization=QUANTUM, seed=3)
    ctrl = design_scheduled_lqg(arm, schedule=grid, sensors=sensors, sample_time=ts,
                                form=form, Qn=1e-3)
    if ts is None:  # held noise and quantised readings jump: a continuous law reads them clean
        quiet = flexctl.Sensors(noise_std=0.0, quantization=0.0)
        ctrl = ScheduledLQGController(ctrl.points, ctrl.controllers, sensors=quiet)
    return ctrl


QUANTUM = 2 * np.pi / 2**14
KINDS = {
    "pd": lambda a, m: flexctl.PD(),
    "pd sampled": lambda a, m: flexctl.PD(sample_time=2e-3),
    "pd motor": lambda a, m: flexctl.PD(joint2="motor"),
    "lqr feedforward": lambda a, m: _lqr(m, ff="rigid"),
    "lqr integral": lambda a, m: _lqr(m, integral=True),
    "lqr sampled integral feedforward": lambda a, m: _lqr(m, 2e-3, True, "rigid"),
    "lqr delay integral feedforward": lambda a, m: _lqr(m, 2e-3, True, "rigid", delay=1),
    "lqr scheduled": lambda a, m: flexctl.design_lqr(a, schedule=(0.0, 0.2, 0.4)).controller(
        feedforward="rigid"),
    "lqg": lambda a, m: _lqg(m, noise=0.0),
    # the move takes theta2 from 0 to -0.2: across two grid points when sampled; inside one
    # interval when continuous (the interpolation's kinks at the points would part the steps)
    "lqg scheduled current": lambda a, m: _scheduled_lqg(a, (-0.3, -0.1, 0.1), 2e-3),
    "lqg scheduled predictor": lambda a, m: _scheduled_lqg(a, (-0.3, -0.1, 0.1), 2e-3,
                                                           "predictor"),
    "lqg scheduled continuous": lambda a, m: _scheduled_lqg(a, (-0.4, 0.1)),
    "lqg sampled current": lambda a, m: _lqg(m, 2e-3, "current", QUANTUM),
    "lqg sampled predictor": lambda a, m: _lqg(m, 2e-3, "predictor", QUANTUM),
    "lqg delay": lambda a, m: _lqg(m, 2e-3, "current", delay=1),
    "delayed lqg": lambda a, m: flexctl.Delayed(_lqg(m, 2e-3, "predictor"), delay=2),
    "delayed lqr": lambda a, m: flexctl.Delayed(_lqr(m, 2e-3, True, "rigid")),
    "reduced lqg": lambda a, m: flexctl.reduce_lqg(_lqg(m, 2e-3, "current", QUANTUM), 8,
                                                   arm=a).controller,
    "open loop record": lambda a, m: flexctl.OpenLoop(
        np.outer(np.sin(np.arange(120) * 0.1), [0.05, 0.01]), sample_time=2e-3),
    "open loop sampled": lambda a, m: flexctl.OpenLoop(
        lambda t: (0.03 * np.cos(9 * t), 0.01), sample_time=3e-3),
}


def _agree(kind, arm, model, maneuver, limit, tol, **options):
    return _agree_controller(KINDS[kind](arm, model), arm, maneuver, tol, limit, **options)


def _agree_controller(ctrl, arm, maneuver, tol, limit=None, same_steps=True, **tolerances):
    assert fast.supports(ctrl, arm)
    ref = flexctl.simulate(arm, ctrl, maneuver, T_FINAL, backend="scipy", torque_limit=limit,
                           **tolerances)
    res = flexctl.simulate(arm, ctrl, maneuver, T_FINAL, torque_limit=limit, **tolerances)
    assert res.info["backend"] == "compiled"
    err = np.abs(res.x - ref.x).max(axis=0) / np.abs(ref.x).max(axis=0)
    assert err.max() <= tol, (ctrl, err.max())  # every state, to tol of its peak
    assert np.allclose(res.tau, ref.tau, rtol=0, atol=tol * np.abs(ref.tau).max())
    assert res.xc.shape == ref.xc.shape
    assert np.allclose(res.xc, ref.xc, rtol=0, atol=tol * max(np.abs(ref.xc).max(initial=0), 1))
    # the same step-size control: the same steps, give or take a step where an error norm at the
    # acceptance threshold rounds the other way (6 evaluations a step, 1 % of the run)
    assert abs(res.nfev - ref.nfev) <= max(12, 0.01 * ref.nfev) or not same_steps
    return res


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_runs_compiled_with_the_scipy_result(kind, arm, model, maneuver):
    _agree(kind, arm, model, maneuver, None, 1e-9)


@pytest.mark.parametrize("kind", ["pd sampled", "lqr feedforward", "lqg sampled current",
                                  "lqr integral", "lqr sampled integral feedforward",
                                  "lqr delay integral feedforward"])
def test_torque_limits_compiled(kind, arm, model, maneuver):
    # joint 2 saturates during the move. At the default rtol the kink at the limit can
    # turn round-off into a step accepted on one path and rejected on the other, and
    # from there the runs differ at the solver tolerance, so they are compared at
    # rtol 1e-9, where they take the same steps. A sampled law clips at the samples only
    # and agrees to round-off; a continuous law's kink falls inside a step, whose error
    # there is of the tolerance's order, and round-off in where it falls moves the result
    # by some 3e-8 of the peak (and may part the steps)
    continuous = kind in ("lqr feedforward", "lqr integral")
    res = _agree(kind, arm, model, maneuver, (5.0, 0.06), 1e-7 if continuous else 1e-9,
                 same_steps=not continuous, rtol=1e-9, atol=1e-12)
    assert np.isclose(np.abs(res.tau[:, 1]).max(), 0.06)


def test_continuous_lqg_with_noisy_encoders(arm, model, maneuver):
    # the noise is held over 1 ms: a discontinuous right-hand side, slow on the scipy path
    ctrl = _lqg(model)
    ref = flexctl.simulate(arm, ctrl, maneuver, 0.01, backend="scipy")
    res = flexctl.simulate(arm, ctrl, maneuver, 0.01)
    assert res.info["backend"] == "compiled"
    assert np.all(np.abs(res.x - ref.x) <= 1e-9 * np.abs(ref.x).max(axis=0) + 1e-15)
    assert np.allclose(res.xc, ref.xc, rtol=0, atol=1e-9 * np.abs(ref.xc).max())


@pytest.mark.parametrize("inertias", [{}, {"joint2_inertia": 2e-3, "payload_inertia": 1e-3}])
def test_compiled_rigid_feedforward_is_the_design_one(arm, maneuver, inertias):
    arm = flexctl.FlexibleArm(arm.params.replace(**inertias))
    rng = np.random.default_rng(0)
    for _ in range(5):
        r = rng.normal(0, 1, 6)
        x_ref = arm.pose_state(r[0], r[1], r[2], r[3])
        assert np.allclose(fast.rigid_feedforward(arm, r), rigid_feedforward(arm, x_ref, r[4:]),
                           rtol=1e-12, atol=1e-14)
    # so an LQR with it runs compiled on an arm with tip inertias too (it fell back before)
    lqr = flexctl.design_lqr(arm, pose=POSE).controller(feedforward="rigid")
    _agree_controller(lqr, arm, maneuver, 1e-9)


def test_reduced_arm_runs_every_kind(arm, model, maneuver):
    ctrl = _lqg(model, 2e-3)
    full = flexctl.simulate(arm, ctrl, maneuver, T_FINAL)
    reduced = flexctl.simulate(arm, ctrl, maneuver, T_FINAL, modes=2)  # 2 elements: all modes
    assert np.allclose(reduced.x, full.x, rtol=0, atol=1e-6 * np.abs(full.x).max())


class _Wrong(Controller):
    """A controller whose declared linear form does not match what it does."""

    def output(self, arm, t, xc, x, ref):
        return -2.0 * x[[arm.i_phi, arm.i_beta]]

    def compiled_law(self, arm):
        K = np.zeros((2, arm.n_x))
        K[0, arm.i_phi] = K[1, arm.i_beta] = 1.0  # half the true gain
        return CompiledLaw.state_feedback(K, np.zeros((2, 4)))


class _Nonlinear(Controller):
    def output(self, arm, t, xc, x, ref):
        return -np.sin(x[[arm.i_phi, arm.i_beta]])


def test_a_wrong_or_missing_form_falls_back_to_scipy(arm, maneuver):
    law, why = fast.checked_law(_Wrong(), arm)
    assert law is None and "torque differs" in why
    assert check_law(_Wrong().compiled_law(arm), _Wrong(), arm, 1.0) is not None
    for ctrl in (_Wrong(), _Nonlinear()):
        assert not fast.supports(ctrl, arm)
        res = flexctl.simulate(arm, ctrl, maneuver, 0.05)
        assert res.info.get("backend") != "compiled"
        with pytest.raises(flexctl.ParameterError, match="compiled path cannot run"):
            flexctl.simulate(arm, ctrl, maneuver, 0.05, backend="compiled")


def test_law_validation():
    with pytest.raises(flexctl.ParameterError, match="Dx must be"):
        CompiledLaw(n_x=4, Dx=np.zeros((2, 3)))
    with pytest.raises(flexctl.ParameterError, match="algebraic"):
        CompiledLaw(n_x=4, Cy=np.zeros((1, 4)), Dy=np.ones((2, 1)))
    with pytest.raises(flexctl.ParameterError, match="Dyt must be 0"):
        CompiledLaw(n_x=4, sample_time=1e-3, Cy=np.zeros((1, 4)), Dyt=np.ones((1, 2)))


def test_antiwindup_acts_on_the_compiled_path(arm, model, maneuver):
    # the limit acts: the integrator winds back, so the run differs from one without it
    on = _lqr(model, integral=True)
    off = dataclasses.replace(on, antiwindup=False)
    runs = [flexctl.simulate(arm, c, maneuver, T_FINAL, torque_limit=(5.0, 0.06))
            for c in (on, off)]
    assert all(r.info["backend"] == "compiled" for r in runs)
    assert np.abs(runs[0].xc - runs[1].xc).max() > 1e-2 * np.abs(runs[1].xc).max()


def test_shaped_maneuver_compiled(arm):
    shaped = flexctl.ShapedManeuver(profile="quintic", duration=0.1, end=POSE,
                                    impulse_times=(0.0, 0.04), impulse_amplitudes=(0.5, 0.5))
    ctrl = _lqr(flexctl.linearize(arm, *POSE, outputs=DESIGN_OUTPUTS), 2e-3, True, "rigid")
    ref = flexctl.simulate(arm, ctrl, shaped, 0.15, backend="scipy")
    res = flexctl.simulate(arm, ctrl, shaped, 0.15)
    assert res.info["backend"] == "compiled"
    assert np.abs(res.x - ref.x).max() <= 1e-9 * np.abs(ref.x).max()


@pytest.fixture(scope="module")
def vertical():
    return flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2), gravity=9.81,
                                                     structural_damping=2e-3))


@pytest.mark.parametrize("kind", ["pd motor", "lqr integral", "lqg delay", "lqr feedforward",
                                  "lqr delay integral feedforward"])
def test_gravity_runs_compiled_with_the_scipy_result(kind, vertical, maneuver):
    # the rigid feedforward reads the mass matrix at the reference's static deflection
    model = flexctl.linearize(vertical, *POSE, outputs=DESIGN_OUTPUTS + ("gamma",))
    _agree(kind, vertical, model, maneuver, None, 1e-9)


def test_the_feedforward_under_gravity_is_the_design_one_at_the_sagging_reference():
    from flexctl.sim.controllers import reference_state

    rng = np.random.default_rng(4)
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(
        n_elements=(3, 2), gravity=9.81, payload_mass=0.05, payload_inertia=1e-3,
        joint2_inertia=2e-3))
    for r in rng.normal(0, 1, (10, 6)):
        x_ref = reference_state(arm, r[:2], r[2:4])[0]
        assert np.any(x_ref[: arm.n_flex])  # the reference sags
        assert np.allclose(fast.rigid_feedforward(arm, r), rigid_feedforward(arm, x_ref, r[4:]),
                           rtol=1e-12, atol=1e-15)


def test_gravity_features_are_the_equilibrium(vertical):
    from flexctl.model.statics import equilibrium
    from flexctl.sim.linear import gravity_features, gravity_state

    for pose in ((0.0, 0.0), (0.7, -0.4), (-1.2, 2.0)):
        eq = equilibrium(vertical, pose)
        gf = gravity_features(vertical, np.array([*pose, 0, 0, 0, 0]))
        np.testing.assert_allclose(gf[:2], eq.u0, rtol=1e-13)
        x = vertical.pose_state(*pose) + gravity_state(vertical) @ gf
        np.testing.assert_allclose(x, eq.x0, rtol=1e-12, atol=1e-15)


def test_continuous_open_loop_stays_on_the_scipy_path(arm):
    ctrl = flexctl.OpenLoop(lambda t: (0.01, 0.0))
    assert ctrl.compiled_law(arm) is None and not fast.supports(ctrl, arm)


def replay_error(ctrl, arm, res):
    """Largest difference between a sampled run's torques and controller states and what the
    controller's own methods compute from the run's plant states at the samples."""
    step = round(ctrl.sample_time / (res.t[1] - res.t[0]))  # output points per sample
    idx = np.arange(0, res.t.size - 1, step)  # the last row holds the last sample's state
    err = 0.0
    for i, j in zip(idx[:-1], idx[1:]):
        t, x, xc = res.t[i], res.x[i], res.xc[i]
        ref = res.maneuver(t)
        tau = ctrl.output(arm, t, xc, x, ref)
        nxt = ctrl.update(arm, t, xc, x, ref, res.tau[i])
        err = max(err, np.abs(tau - res.tau[i]).max(), np.abs(nxt - res.xc[j]).max())
    return err


def test_quantised_encoders_read_what_the_controller_reads(arm, model, maneuver):
    # A quantised loop is discontinuous in the state: where a reading lands within round-off
    # of a step, the two paths read one quantum apart and part. So the agreement is stated as
    # (a) the same loop without quantisation agrees to 1e-9 of the peak (in KINDS), and (b)
    # every sample of the compiled run, replayed through the controller's own methods from
    # the run's plant states, gives the run's torques and controller states: the compiled
    # readings are the controller's readings.
    ctrl = _lqg(model, 2e-3, "current", QUANTUM)
    res = flexctl.simulate(arm, ctrl, maneuver, T_FINAL)
    assert res.info["backend"] == "compiled"
    assert replay_error(ctrl, arm, res) <= 1e-9 * np.abs(res.xc).max()
    plain = dataclasses.replace(ctrl, sensors=dataclasses.replace(ctrl.sensors, quantization=0))
    _agree_controller(plain, arm, maneuver, 1e-9)


def test_the_kernels_are_cached_on_disk(arm, maneuver):
    # the closed loop's kernel came from disk (the kernels shipped with the package, or
    # numba's cache) or was written to numba's cache, so the next process loads it
    flexctl.simulate(arm, flexctl.PD(), maneuver, 0.01)
    stats = fast._run.stats
    cache = fast._run._cache
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    assert sum(stats.cache_hits.values()) > 0 or (index is not None and os.path.exists(index))
