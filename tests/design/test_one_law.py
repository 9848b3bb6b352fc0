"""Every built-in linear kind is a constructor of the one state-space law.

``law_of(c, arm)`` is what analyze, the gains file's law section and the C export use; the
compiled simulation of LQR, LQG and reduced LQG runs its compiled form. Here each kind's own
Python law and its state-space form give the same run (so the views cannot drift apart).
"""

import numpy as np
import pytest

import flexctl as fc
from flexctl.design.lti import law_of
from flexctl.design.scheduling import design_scheduled_lqg
from flexctl.sim import fast
from flexctl.sim.linear import check_law

TS = 2e-3
MANEUVER = fc.Maneuver(start=(0.1, 0.0), end=(0.4, 0.3), duration=0.2, profile="quintic")


@pytest.fixture(scope="module")
def arm():
    return fc.FlexibleArm(fc.ArmParameters(n_elements=(2, 3), structural_damping=(1e-3, 1e-3)))


@pytest.fixture(scope="module")
def kinds(arm):
    sys = fc.linearize(arm, 0.3, 0.2, outputs=fc.design.lqr.DESIGN_OUTPUTS + ("gamma",))
    lqr = fc.design_lqr(sys, sample_time=TS)
    lqri = fc.design_lqr(sys, sample_time=TS, integral=True)
    late = fc.design_lqr(sys, sample_time=TS, integral=True, delay=1)
    late_lqg = fc.design_lqr(sys, sample_time=TS, delay=1)
    cont = fc.design_lqr(sys, integral=True)
    exact = dict(sensors=fc.Sensors(), Qn=1e-3, Rn=1e-8 * np.eye(2))
    return {
        "pd": fc.PD(),
        "pd_sampled": fc.PD(sample_time=TS / 4),  # the paper's PD: marginal at 2 ms
        "pd_motor": fc.PD(joint2="motor"),
        "pd_motor_sampled": fc.PD(sample_time=TS, joint2="motor"),
        "lqr": lqr.controller(),
        "lqr_integral_ff": lqri.controller(feedforward="rigid"),
        "lqr_continuous_integral": cont.controller(feedforward="rigid"),
        "lqr_delay": late.controller(),
        "lqr_target": lqr.controller(target=(0.35, 0.25)),
        "lqg_current": fc.design_lqg(sys, lqr, sample_time=TS, **exact),
        "lqg_predictor": fc.design_lqg(sys, lqr, sample_time=TS, form="predictor", **exact),
        "lqg_delay": fc.design_lqg(sys, late_lqg, sample_time=TS, **exact),
        "lqg_continuous": fc.design_lqg(sys, fc.design_lqr(sys), **exact),
        "lqr_scheduled": fc.design_lqr(arm, schedule=(0.0, 0.2, 0.4), sample_time=TS
                                       ).controller(feedforward="rigid"),
        "lqg_scheduled": design_scheduled_lqg(arm, schedule=(0.0, 0.2, 0.4), sample_time=TS,
                                              sensors=fc.Sensors(), Qn=1e-3,
                                              Rn=1e-8 * np.eye(2)),
    }


NAMES = ("pd", "pd_sampled", "pd_motor", "pd_motor_sampled", "lqr", "lqr_integral_ff",
         "lqr_continuous_integral", "lqr_delay", "lqr_target", "lqg_current", "lqg_predictor",
         "lqg_delay", "lqg_continuous", "lqr_scheduled", "lqg_scheduled")


@pytest.mark.parametrize("name", NAMES)
def test_the_kind_and_its_state_space_form_run_alike(arm, kinds, name):
    c = kinds[name]
    law = law_of(c, arm)
    assert isinstance(law, fc.LTIController)
    limit = (0.4, 0.08)  # a limit that acts: the anti-windup and the estimators see it
    kw = dict(backend="scipy", torque_limit=limit, rtol=1e-10, atol=1e-12)
    a = fc.simulate(arm, c, MANEUVER, 0.35, **kw)
    b = fc.simulate(arm, law, MANEUVER, 0.35, **kw)
    assert np.abs(a.tau).max() > 1e-3
    assert np.abs(a.x - b.x).max() <= 1e-8 * np.abs(a.x).max(), name
    assert np.allclose(a.tau, b.tau, rtol=0, atol=1e-8 * np.abs(a.tau).max())


@pytest.mark.parametrize("name", [n for n in NAMES if not n.startswith("pd")])
def test_the_compiled_form_is_the_state_space_forms_and_checks_against_the_kind(arm, kinds,
                                                                                name):
    c = kinds[name]
    law = c.compiled_law(arm)
    assert law is not None and fast.supports(c, arm)
    assert check_law(law, c, arm, 1.0, fast.rigid_feedforward) is None
    again = law_of(c, arm).compiled_law(arm)
    for field in ("Cc", "Dx", "Dy", "Dr", "Ac", "Bx", "By", "Br", "Bu", "Bv", "b0", "d0"):
        assert np.array_equal(getattr(law, field), getattr(again, field)), field


@pytest.mark.parametrize("name", ["pd", "pd_sampled", "pd_motor"])
def test_the_pds_own_compiled_form_is_its_state_space_forms_law(arm, kinds, name):
    # the PD's compiled form is stated in flexctl.sim (static state feedback); the form's
    # compiled law is checked against the PD's methods as the kernels check every law
    c = kinds[name]
    assert check_law(law_of(c, arm).compiled_law(arm), c, arm, 1.0, fast.rigid_feedforward,
                     probes=8) is None
    assert check_law(c.compiled_law(arm), law_of(c, arm), arm, 1.0, fast.rigid_feedforward,
                     probes=8) is None


def test_analysis_reads_the_state_space_form(arm, kinds):
    for name in ("pd_motor_sampled", "lqr_delay", "lqg_current"):
        c = kinds[name]
        a = fc.analyze(arm, c, pose=(0.3, 0.2))
        b = fc.analyze(arm, law_of(c, arm), pose=(0.3, 0.2))
        assert np.allclose(np.sort_complex(a.poles), np.sort_complex(b.poles), atol=1e-9)
        assert a.stable == b.stable


@pytest.mark.parametrize("name,delay", [("lqr", 1), ("lqg_current", 2), ("pd_motor_sampled", 1)])
def test_a_delayed_law_is_the_law_with_its_pending_torques_as_states(arm, kinds, name, delay):
    c = fc.Delayed(kinds[name], delay)
    law = law_of(c, arm)
    assert law.order == law_of(kinds[name], arm).order + 2 * delay
    kw = dict(backend="scipy", rtol=1e-10, atol=1e-12)
    a = fc.simulate(arm, c, MANEUVER, 0.3, **kw)
    b = fc.simulate(arm, law, MANEUVER, 0.3, **kw)
    assert np.abs(a.tau).max() > 1e-3
    assert np.abs(a.x - b.x).max() <= 1e-8 * np.abs(a.x).max()
    an1, an2 = fc.analyze(arm, c, pose=(0.3, 0.2)), fc.analyze(arm, law, pose=(0.3, 0.2))
    assert np.allclose(np.sort_complex(an1.poles), np.sort_complex(an2.poles), atol=1e-9)
