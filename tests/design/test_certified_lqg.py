"""The LQG with the rigid arm's computed torque as feedforward, and the certified LQG preset:
robust over the default uncertainty set from the hub encoders at 2 ms, where the textbook
LQG (default weights, process noise 1e-3, exact model) is not."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import flexctl as fc
from flexctl.design.lqr import DESIGN_OUTPUTS
from flexctl.design.robust import CERTIFIED_LQG
from flexctl.errors import ParameterError
from flexctl.io.sil import check_in_loop, compile_c, find_c_compiler
from flexctl.paper import PAPER_END, paper_maneuver

MOVE = fc.Maneuver(start=(0.3, 0.5), end=(0.6, 0.9), duration=0.3)


@pytest.fixture(scope="module")
def small():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2), structural_damping=(1e-4, 1e-4)))


def _lqg(arm, dt=2e-3, delay=0, feedforward="rigid"):
    lin = fc.linearize(arm, 0.3, 0.5, outputs=DESIGN_OUTPUTS + ("gamma",))
    lqr = fc.design_lqr(lin, sample_time=dt, delay=delay)
    return fc.design_lqg(lin, lqr, sensors=fc.Sensors(noise_std=1e-4), sample_time=dt,
                         Qn=1e-3, feedforward=feedforward)


@pytest.mark.parametrize("dt, delay", [(2e-3, 0), (2e-3, 1), (None, 0)])
def test_the_feedforward_adds_the_computed_torque_on_every_path(small, dt, delay):
    c = _lqg(small, dt, delay)
    plain = dataclasses.replace(c, feedforward="none")
    py = fc.simulate(small, c, MOVE, 0.4, backend="scipy")
    form = fc.simulate(small, c.lti(small), MOVE, 0.4, backend="scipy")
    fast = fc.simulate(small, c, MOVE, 0.4)
    without = fc.simulate(small, plain, MOVE, 0.4)
    assert fast.info["backend"] == "compiled"
    scale = np.abs(py.tau).max()
    tol = 1e-9 if dt is not None else 1e-3  # continuous: two error-controlled runs
    assert np.abs(form.tau - py.tau).max() <= tol * scale
    assert np.abs(fast.tau - py.tau).max() <= tol * scale
    assert np.abs(without.tau - py.tau).max() > 0.1 * scale  # and it does something
    # outside the loop: the same linear closed loop, so the same poles
    np.testing.assert_allclose(np.sort_complex(fc.analyze(small, c).poles),
                               np.sort_complex(fc.analyze(small, plain).poles), atol=1e-9)


def test_the_feedforward_is_saved_and_old_files_still_load(small, tmp_path):
    c = _lqg(small)
    back = fc.load_gains(fc.save_gains(tmp_path / "lqg.json", c, arm=small)).controller
    assert back == c and back.feedforward == "rigid"
    d = dataclasses.replace(c, feedforward="none").to_dict()
    assert "feedforward" not in d  # a file without it is the one older versions wrote
    assert fc.LQGController.from_dict(d).feedforward == "none"
    with pytest.raises(ParameterError, match="feedforward must be one of"):
        dataclasses.replace(c, feedforward="computed")


@pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler found")
def test_the_generated_c_adds_the_same_feedforward(small, tmp_path):
    c = _lqg(fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2))))
    arm = fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 2)))
    ex = fc.export_c(c, tmp_path, name="lqg_ff", arm=arm)
    report = check_in_loop(arm, compile_c(ex, workdir=tmp_path), MOVE, 0.4, rtol=1e-9)
    assert report["max_rel"] <= 1e-12, report


@pytest.fixture(scope="module")
def table_i():
    return fc.FlexibleArm()


@pytest.fixture(scope="module")
def certified(table_i):
    return fc.certified_lqg(table_i)


def test_the_certified_lqg_is_robust_over_the_default_set_on_4_and_8_elements(table_i,
                                                                               certified):
    req = fc.Requirements(disk_margin=0.3)
    for mesh in (None, (8, 8)):
        cert = fc.certify(table_i, certified, fc.DEFAULT_UNCERTAINTY, req, n_per_range=2,
                          mesh=mesh)
        assert cert.verdict == "robust", str(cert)
        assert cert.worst["disk_margin"]["disk_margin"] >= 0.4  # 0.48 to 0.53 measured
    # the textbook LQG on the same corners: unstable at most of them
    lin = fc.linearize(table_i, *PAPER_END, outputs=DESIGN_OUTPUTS + ("gamma",))
    textbook = fc.design_lqg(lin, fc.design_lqr(lin, sample_time=2e-3),
                             sensors=certified.sensors, sample_time=2e-3, Qn=1e-3)
    bad = fc.certify(table_i, textbook, fc.DEFAULT_UNCERTAINTY, req, n_per_range=2,
                     refine=False)
    assert bad.verdict == "unstable" and (~bad.table.stable).mean() > 0.3


def test_the_certified_lqg_tracks_better_than_the_textbook_lqg(table_i, certified):
    # the paper's arm with the notebooks' damping (inside the certified set), 1 s quintic
    arm = fc.FlexibleArm(fc.ArmParameters(structural_damping=(1e-4, 1e-4)))
    lin = fc.linearize(arm, *PAPER_END, outputs=DESIGN_OUTPUTS + ("gamma",))
    textbook = fc.design_lqg(lin, fc.design_lqr(lin, sample_time=2e-3),
                             sensors=certified.sensors, sample_time=2e-3, Qn=1e-3)
    cmp = fc.compare(arm, {"certified": certified, "textbook": textbook},
                     paper_maneuver("quintic", duration=1.0), 2.0)
    rms = cmp.table["residual_tip_rms_m"]
    assert rms["certified"] <= 0.6e-3 and rms["certified"] < rms["textbook"]
    assert certified.feedforward == "rigid" and certified.sample_time == 2e-3


def test_certified_lqg_knobs_and_bad_input(table_i):
    c = fc.certified_lqg(table_i, knobs={"Qn": 1e-4})
    assert not np.allclose(c.observer.L, fc.certified_lqg(table_i).observer.L)
    with pytest.raises(ParameterError, match="unknown knob"):
        fc.certified_lqg(table_i, knobs={"bandwidth": 1.0})
    with pytest.raises(ParameterError, match="sample_time"):
        fc.certified_lqg(table_i, sample_time=-1.0)
    assert CERTIFIED_LQG["feedforward"] == "rigid"


@pytest.mark.parametrize("form", ["current", "predictor"])
def test_the_reduced_lqg_keeps_the_feedforward(small, form, tmp_path):
    c = _lqg(small)  # started at the design pose, as the reduced law starts
    c = dataclasses.replace(c, form=form, x_hat0=c.observer.x0)
    full = fc.reduce_lqg(c, c.observer.A.shape[0] + 2).controller  # every state: exact
    assert full.feedforward == "rigid"
    a = fc.simulate(small, c, MOVE, 0.4)
    b = fc.simulate(small, full, MOVE, 0.4)
    without = fc.simulate(small, dataclasses.replace(full, feedforward="none",
                                                     Bc=full.Bc[:, :-2], Dc=full.Dc[:, :-2]),
                          MOVE, 0.4)
    scale = np.abs(a.tau).max()
    assert np.abs(b.tau - a.tau).max() <= 1e-8 * scale
    assert np.abs(without.tau - a.tau).max() > 0.1 * scale
    back = fc.load_gains(fc.save_gains(tmp_path / "red.json", full, arm=small)).controller
    assert back == full and back.feedforward == "rigid"
    if find_c_compiler() is not None:
        ex = fc.export_c(full, tmp_path, name="red_ff", arm=small)
        report = check_in_loop(small, compile_c(ex, workdir=tmp_path), MOVE, 0.4, rtol=1e-9)
        assert report["max_rel"] <= 1e-12, report


def test_on_another_mesh_the_lqg_says_how_to_run_it_and_then_runs(certified):
    fine = fc.FlexibleArm(fc.ArmParameters(n_elements=(6, 6), structural_damping=(1e-4, 1e-4)))
    move = paper_maneuver("quintic", duration=1.0)
    with pytest.raises(ParameterError, match=r"the arm has 28: .*lqg\.on_arm\(arm\)"):
        fc.simulate(fine, certified, move, 1.5)
    res = fc.simulate(fine, certified.on_arm(fine), move, 1.5)
    assert res.info["backend"] == "compiled"
    assert np.abs(res.tip_deflection[res.t >= 1.4]).max() < 2e-4  # m, settled on 6 + 6
