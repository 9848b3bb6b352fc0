"""What a gains file says in words and numbers besides its gains (schema version 2).

A firmware engineer implements a controller from its gains file alone, so the
file states, as data, the law a sample executes (in order), the units and
meaning of every signal it names, what is measured and how it is scaled, how
the reference and the feedforward are defined, and the torque limits. This
module builds those sections from a controller; :mod:`flexctl.io.gains`
writes and reads them and ``docs/gains_schema.md`` documents them.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from ..design.lqr import rigid_feedforward_constants
from ..design.lti import law_of
from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..sim.controllers import Controller

__all__ = ["REFERENCE_SIGNALS", "describe_signal", "signal_table", "describe"]

#: The reference sample passed to a controller: (theta, dtheta, ddtheta) of (phi, beta).
REFERENCE_SIGNALS = ("phi_ref", "beta_ref", "dphi_ref", "dbeta_ref", "ddphi_ref", "ddbeta_ref")

_NODE = re.compile(r"^(d?)U([12])_(\d+)$")
_XI = re.compile(r"^xi_(\d+)$")
#: The unit of a controller state that is a combination of signals of several units.
NO_UNIT = "-"
_FIXED = {
    "phi": ("rad", "hub angle: absolute angle of link 1's root tangent from the base x axis "
                   "(motor 1's encoder)"),
    "beta": ("rad", "absolute angle of link 2's root tangent from the base x axis"),
    "gamma": ("rad", "joint-2 motor angle (motor 2's encoder): gamma = beta - phi - s1, s1 the "
                     "slope of link 1's tip (the state s1 when joint2_inertia > 0, else "
                     "s1 = -(tau2 + K_slope . U1) / k_slope)"),
    "s1": ("rad", "slope of link 1's tip: rotation of its tip tangent from its root tangent, "
                  "the angle the joint-2 housing (inertia joint2_inertia) turns by beyond phi; "
                  "a state of arms with joint2_inertia > 0"),
    "s2": ("rad", "slope of link 2's tip: rotation of its tip tangent from its root tangent, "
                  "the angle the payload (inertia payload_inertia) turns by beyond beta; "
                  "a state of arms with payload_inertia > 0"),
    "tau1": ("N m", "torque of motor 1, between ground and hub"),
    "tau2": ("N m", "torque of motor 2, between link 1's tip (stator) and link 2's root"),
    "tau1_pending": ("N m", "torque of motor 1 computed at the previous sample and applied at "
                            "this one (a law designed for a one-sample computation delay)"),
    "tau2_pending": ("N m", "torque of motor 2 computed at the previous sample and applied at "
                            "this one (a law designed for a one-sample computation delay)"),
    "int_phi": ("rad s", "integral of phi - phi_ref"),
    "int_beta": ("rad s", "integral of beta - beta_ref"),
    "tip_x": ("m", "x of link 2's tip in the base frame"),
    "tip_y": ("m", "y of link 2's tip in the base frame"),
    "tip_deflection": ("m", "tip's distance from where the rigid arm at (phi, beta) puts it, "
                            "signed along link 2's normal"),
    "tau1_prev": ("N m", "torque of motor 1 applied over the last sample interval (while "
                         "the sensors were read)"),
    "tau2_prev": ("N m", "torque of motor 2 applied over the last sample interval (while "
                         "the sensors were read)"),
    "tau1_excess": ("N m", "command of motor 1 before the limit minus the torque applied (what "
                           "anti-windup winds back from)"),
    "tau2_excess": ("N m", "command of motor 2 before the limit minus the torque applied (what "
                           "anti-windup winds back from)"),
    "tau1_ff": ("N m", "rigid arm's computed torque of motor 1 along the reference (see "
                       "feedforward)"),
    "tau2_ff": ("N m", "rigid arm's computed torque of motor 2 along the reference (see "
                       "feedforward)"),
    "tau1_hold": ("N m", "holding torque of motor 1 at the reference pose under gravity (zero "
                         "in the horizontal plane)"),
    "tau2_hold": ("N m", "holding torque of motor 2 at the reference pose under gravity (zero "
                         "in the horizontal plane)"),
    "g_cos_phi_ref": ("m/s^2", "g cos(phi_ref): the gravity load on link 1 at the reference "
                               "pose (zero in the horizontal plane)"),
    "g_cos_beta_ref": ("m/s^2", "g cos(beta_ref): the gravity load on link 2 at the reference "
                                "pose (zero in the horizontal plane)"),
    "gamma_ref": ("rad", "reference joint-2 motor angle: beta_ref - phi_ref"),
    "ddgamma_ref": ("rad/s^2", "acceleration of gamma_ref"),
    "phi_ref": ("rad", "reference hub angle"),
    "beta_ref": ("rad", "reference angle of link 2's root tangent"),
    "dphi_ref": ("rad/s", "rate of phi_ref"),
    "dbeta_ref": ("rad/s", "rate of beta_ref"),
    "ddphi_ref": ("rad/s^2", "acceleration of phi_ref"),
    "ddbeta_ref": ("rad/s^2", "acceleration of beta_ref"),
}
_RATE_UNIT = {"rad": "rad/s", "m": "m/s"}


def describe_signal(name: str, arm: FlexibleArm | None = None) -> dict[str, str]:
    """Unit and meaning of a signal name (``U1_3``, ``dphi``, ``tau2``, ...).

    Nodal deflections name their link, node and, with ``arm``, the node's
    distance from the link's root.
    """
    m = _NODE.match(name)
    if m:
        rate, link, node = m.group(1), int(m.group(2)), int(m.group(3))
        where = ""
        if arm is not None:
            X = arm.X1 if link == 1 else arm.X2
            if 1 <= node <= X.size:
                where = f", {X[node - 1]:.6g} m from the root"
        angle = "phi" if link == 1 else "beta"
        meaning = (f"transverse deflection of link {link} at node {node}{where}, along the "
                   f"normal of its root tangent (the direction of increasing {angle})")
        if rate:
            return {"unit": "m/s", "meaning": "rate of the " + meaning}
        return {"unit": "m", "meaning": meaning}
    if name in _FIXED:
        unit, meaning = _FIXED[name]
        return {"unit": unit, "meaning": meaning}
    if name.startswith("d") and name[1:] in _FIXED:
        unit, meaning = _FIXED[name[1:]]
        return {"unit": _RATE_UNIT.get(unit, unit + "/s"), "meaning": f"rate of {name[1:]} "
                f"({meaning})"}
    m = _XI.match(name)
    if m:
        return {"unit": NO_UNIT, "meaning": f"state {m.group(1)} of the controller's own state "
                "xi: a linear combination of estimated arm states of several units (a "
                "balanced or synthesised coordinate), so it has no physical unit"}
    if name.endswith("_dev"):
        d = describe_signal(name[:-4], arm)
        return {"unit": d["unit"], "meaning": f"{name[:-4]} minus its value at the design "
                f"operating point (y0 or r0): {d['meaning']}"}
    return {"unit": "", "meaning": "signal named by the controller kind"}


def signal_table(names, arm: FlexibleArm | None = None) -> dict[str, dict[str, str]]:
    """:func:`describe_signal` of each name, in first-seen order, without repeats."""
    return {n: describe_signal(n, arm) for n in dict.fromkeys(names)}


def _measurements(c, law: dict[str, Any]) -> dict[str, Any]:
    sensors = getattr(c, "sensors", None)
    out: dict[str, Any] = {"signals": list(law["measured"])}
    if sensors is None:
        out["scaling"] = {s: {"to_si": 1.0, "note": "in SI units as listed in signals"}
                          for s in law["measured"]}
        out["noise_std"] = None
        return out
    q = sensors.quantization
    out["scaling"] = {s: ({"counts_to_rad": q, "note": "angle = counts * counts_to_rad"}
                          if q > 0 and s in sensors.encoders else
                          {"to_si": 1.0, "note": "in SI units as listed in signals"})
                      for s in law["measured"]}
    out["noise_std"] = [float(v) for v in sensors.std]
    return out


def describe(controller: Controller, arm: FlexibleArm | None) -> dict[str, Any]:
    """The descriptive sections of a gains file for ``controller``.

    Returns
    -------
    dict
        ``law`` (summary, internal state, measured signals, steps in execution
        order), ``measurements``, ``reference``, ``feedforward`` and
        ``signals`` (unit and meaning of every name used).
    """
    kind = getattr(controller, "kind", "")
    try:
        lti = law_of(controller, arm)
    except ParameterError as exc:  # a law that needs the arm to be stated (a sampled motor PD)
        lti, why = None, str(exc)
    else:
        why = "no law description for this kind"
    if lti is not None:
        # every linear law in words from its one state-space form, with the matrices the
        # words name (a state-space law's file holds them as its gains already)
        law, form = lti.law_description(), lti.to_dict()
        if kind != "lti":
            law["matrices"] = {k: v for k, v in form.items()
                               if k not in ("kind", "sample_time", "sensors", "pose", "name")}
    elif hasattr(controller, "law_description"):
        law = controller.law_description()
    else:
        law = {"summary": f"{kind} controller", "state": [], "measured": [], "steps": [],
               "notes": why}
    target = getattr(controller, "target", None)
    reference = {"signals": list(REFERENCE_SIGNALS),
                 "source": "a Maneuver sampled at each sample instant t_k = k T" if
                 target is None else "fixed target pose; the reference input is ignored",
                 "target": None if target is None else list(target)}
    ff: dict[str, Any] = {"type": "none"}
    if getattr(controller, "feedforward", "none") == "rigid" and target is None:
        ff = {"type": "rigid",
              "formula": ["d = beta_ref - phi_ref",
                          "tau2_ff = I2 ddbeta_ref + a cos(d) ddphi_ref + a sin(d) dphi_ref^2",
                          "tau1_ff = tau2_ff + I1 ddphi_ref + a cos(d) ddbeta_ref "
                          "- a sin(d) dbeta_ref^2"],
              "constants": None if arm is None else rigid_feedforward_constants(arm),
              "units": {"I1": "kg m^2", "I2": "kg m^2", "a": "kg m^2"},
              "meaning": "computed torque of the rigid arm (zero deflection) along the "
                         "reference: M ddtheta_ref + h; the law adds it to its torque "
                         "(tau_ff) before the limit"}
    if arm is not None and arm.g != 0.0 and kind in ("lqr", "lqg", "pd"):
        note = (f"under gravity (g = {arm.g:g} m/s^2) x_ref is the reference pose's static "
                "equilibrium (its deflection X_g g(r)) and u0 its holding torque g(r)[:2] "
                "(flexctl.sim.linear.gravity_features), not the values above; a rigid "
                "feedforward is evaluated at that deflected reference. This file does not "
                "carry those gravity terms: a firmware under gravity cannot be implemented "
                "from it alone")
        law = {**law, "notes": "; ".join(filter(None, [law.get("notes", ""), note]))}
    if arm is not None and arm.g != 0.0 and ff["type"] == "rigid":
        ff = {**ff, "meaning": ff["meaning"] + "; under gravity at the reference's static "
              "deflection (the constants are those of zero deflection)"}
    names = list(law["measured"]) + ["tau1", "tau2"] + list(REFERENCE_SIGNALS)
    for m in (getattr(controller, "to_dict", lambda: {})().get("gains") or {}).values():
        names += list(m["rows"]) + list(m["cols"])
    obs = getattr(controller, "observer", None)
    if obs is not None:
        names += list(obs.states) + list(obs.outputs)
    if lti is not None:
        names += list(lti.inputs) + list(form["gains"]["A"]["rows"])
    return {"law": law, "measurements": _measurements(controller, law),
            "reference": reference, "feedforward": ff, "signals": signal_table(names, arm)}


def pose_of(controller: Controller, operating_point: Any) -> list[float] | None:
    """Design pose (phi, beta) in rad: the operating point's, else the estimator's."""
    if operating_point is not None:
        return [float(p) for p in operating_point.pose]
    own = getattr(controller, "design_pose", None)
    if own is not None:
        return [float(p) for p in own]
    obs = getattr(controller, "observer", None)
    if obs is not None and {"phi", "beta"} <= set(obs.states):
        x0 = np.asarray(obs.x0)
        return [float(x0[obs.states.index("phi")]), float(x0[obs.states.index("beta")])]
    return None
