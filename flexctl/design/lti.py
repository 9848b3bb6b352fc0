r"""The one linear law: every linear controller as a state-space law on named signals.

:class:`LTIController` runs a ``control.StateSpace`` as a controller of the arm. Its
inputs are names from the measurement catalogue (``phi``, ``gamma``, ``dphi``,
``tip_acceleration``, ``U1_3``, ...: :func:`flexctl.model.linearization.output_names`),
reference signals (:data:`REFERENCE_ROWS`: ``phi_ref``, ``beta_ref``, their rates and
accelerations, ``gamma_ref = beta_ref - phi_ref``), reference features
(:data:`REFERENCE_FEATURES`: the rigid arm's computed torque along the reference and the
gravity terms of the reference pose, nonlinear in the reference but entering the law
linearly), the torque applied to the arm ``tau1``, ``tau2`` (after any limit; the law's
output may not feed them through) and, sampled, the torque of the last interval
``tau1_prev``, ``tau2_prev``. Its outputs are ``tau1`` and ``tau2``. With ``v`` the input
vector in the system's order, measured signals taken from their operating values ``y0``,
references from ``r0`` and the torques from ``u0``,

.. math::

    \tau_{cmd} = d + C \xi + D v + \tau_{ff}, \qquad
    \tau = \mathrm{clip}(\tau_{cmd}, \pm \tau_{max}), \qquad
    \xi^+ = A \xi + B v + b + W (\tau_{cmd} - \tau) \quad (\text{or } \dot\xi = \dots),

with ``d = u0`` and ``b = 0`` unless given, ``W`` an anti-windup gain (zero unless given) and
``tau_ff`` zero, or with ``feedforward="rigid"`` the rigid arm's computed torque along
the reference, ``M(theta_ref) ddtheta_ref + h(theta_ref, dtheta_ref)``
(:func:`flexctl.design.signals.reference_feedforward`, the LQR's): terms on the
reference alone do not enter the loop (stability and margins are the matrices').

A sampled law reads its sensors at the sample instant, while the torque of the last
interval is still applied (``gamma`` depends on it): unless it reads only signals that
are functions of the plant state (angles, rates, nodal deflections), its internal state is
``(xi, tau_prev)``. A continuous law that feeds a torque-dependent signal through
``D`` is solved for that algebraic loop exactly.

Every view of the law derives from it by one method each, with no branch per
controller kind: the compiled simulation (:meth:`LTIController.compiled_law`, the
kernel's arrays :class:`flexctl.sim.linear.CompiledLaw`), the loop of
:func:`flexctl.analyze` (:meth:`LTIController.linear_law`,
:class:`flexctl.design.laws.LinearLaw`), the gains file (:meth:`LTIController.to_dict`),
the plain-text law (:meth:`LTIController.law_description`), the C code
(:func:`flexctl.export_c`) and its check in the loop (:mod:`flexctl.io.sil`). A law that
reads only measured signals (no plant state by name) runs on any arm that provides them:
a finer mesh, another payload.

Every built-in linear kind is a constructor of it (:func:`law_of`): :func:`pd_lti` for the
PD, and a method ``lti(arm)`` of :class:`flexctl.LQRController`,
:class:`flexctl.LQGController`, :class:`flexctl.design.reduced.ReducedLQG` and the gain
schedules of :mod:`flexctl.design.scheduling`.

A gain schedule is the same form (:meth:`LTIController.scheduled`, :class:`LawSchedule`):
one law per point of a scheduling variable, every matrix and constant interpolated linearly
between the two bracketing laws, the variable a weighted sum of measured signals and
references or of the law's states; the views above derive from it as from any law
(:func:`flexctl.analyze` freezes it at the pose it analyses).
"""

from __future__ import annotations

import dataclasses
import re
import weakref
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import DERIVED_OUTPUTS, output_names
from ..sim.controllers import PD, Controller, Delayed, as_pair
from ..sim.linear import (
    CompiledLaw,
    gravity_features,
    gravity_state,
    interval_weights,
    reference_vector,
)
from .laws import LinearLaw
from .sensors import Sensors, measurement_function
from .signals import FEEDFORWARDS, named_matrix, read_named_matrix, reference_feedforward

__all__ = ["LTIController", "LawSchedule", "law_of", "linear_law", "pd_lti", "delayed_lti",
           "reference_selection", "TRACKED", "REFERENCE_ROWS",
           "REFERENCE_FEATURES", "PREVIOUS_TORQUES", "TORQUES", "EXCESS", "measurement_matrices"]

#: Output names of every controller: the joint torques in N m.
TORQUES = ("tau1", "tau2")
#: Columns of an anti-windup gain: the command's excess over the applied torque, N m.
EXCESS = ("tau1_excess", "tau2_excess")
#: The torque applied over the last sample interval (N m): inputs of a sampled law, which
#: may feed them through (they are known before the new torque is).
PREVIOUS_TORQUES = ("tau1_prev", "tau2_prev")
#: Signals of the reference that are not linear in it: the rigid arm's computed torque
#: along it (N m, :func:`flexctl.design.signals.reference_feedforward`) and the
#: gravity features g(r) (:func:`flexctl.sim.linear.gravity_features`: the holding torques
#: of the reference pose in N m, ``g cos(phi_ref)``, ``g cos(beta_ref)`` in m/s^2; zero in
#: the horizontal plane). A law is linear in them, so the compiled simulation runs it.
REFERENCE_FEATURES = ("tau1_ff", "tau2_ff", "tau1_hold", "tau2_hold", "g_cos_phi_ref",
                      "g_cos_beta_ref")


def _row(*pairs: tuple[int, float]) -> np.ndarray:
    r = np.zeros(6)
    for i, v in pairs:
        r[i] = v
    return r


#: Reference signals a law may read, as rows on ``r = (phi, beta, dphi, dbeta, ddphi,
#: ddbeta)_ref`` (rad, rad/s, rad/s^2); ``gamma_ref`` is the joint-2 motor angle's.
REFERENCE_ROWS: dict[str, np.ndarray] = {
    "phi_ref": _row((0, 1.0)), "beta_ref": _row((1, 1.0)),
    "dphi_ref": _row((2, 1.0)), "dbeta_ref": _row((3, 1.0)),
    "ddphi_ref": _row((4, 1.0)), "ddbeta_ref": _row((5, 1.0)),
    "gamma_ref": _row((1, 1.0), (0, -1.0)), "dgamma_ref": _row((3, 1.0), (2, -1.0)),
    "ddgamma_ref": _row((5, 1.0), (4, -1.0)),
}

_FIXED_SIGNALS = frozenset(("phi", "beta", "dphi", "dbeta", "s1", "ds1", "s2", "ds2")
                           + DERIVED_OUTPUTS)
#: Measured signals that are functions of the plant state alone on every arm: a sampled law
#: that reads only these needs no memory of the torque applied while it reads.
_TORQUE_FREE = frozenset(("phi", "beta", "dphi", "dbeta", "s1", "ds1", "s2", "ds2", "theta2",
                          "dtheta2", "tip_x", "tip_y", "tip_deflection"))
_NOT_MEASURED = frozenset(REFERENCE_ROWS) | set(TORQUES) | set(PREVIOUS_TORQUES) | set(
    REFERENCE_FEATURES)


_VIEWS: dict[tuple[int, int], tuple[Any, Any, Any]] = {}


def cached_view(owner: Any, arm: FlexibleArm, build):
    """``build()``, once per ``owner`` and ``arm`` while both live: the compiled form of a
    frozen law on an arm is a function of the two, and building it (the readings as maps
    of the state) costs about as much as a short compiled run."""
    key = (id(owner), id(arm))
    hit = _VIEWS.get(key)
    if hit is not None and hit[0]() is owner and hit[1]() is arm:
        return hit[2]
    value = build()

    def drop(_, key=key):
        _VIEWS.pop(key, None)

    _VIEWS[key] = (weakref.ref(owner, drop), weakref.ref(arm, drop), value)
    return value


def _node(name: str) -> bool:
    core = name[1:] if name.startswith("d") else name
    head, _, num = core.partition("_")
    return head in ("U1", "U2") and num.isdigit()


def _is_signal(name: str) -> bool:
    """A name some arm measures: a fixed one or a node's ``U1_3``/``dU2_4``."""
    return name in _FIXED_SIGNALS or _node(name)


def _torque_free(name: str) -> bool:
    return name in _TORQUE_FREE or _node(name)


#: The reference a state-feedback law tracks: angles and rates, as inputs of the law.
TRACKED = ("phi", "beta", "dphi", "dbeta")


def reference_selection(what: str, states: tuple[str, ...]) -> np.ndarray:
    """``P`` (n, 4): the reference state ``x_ref = P (phi, beta, dphi, dbeta)_ref`` on
    ``states`` (zero deflection), for a law whose states (or whose estimate's) these are."""
    missing = [s for s in TRACKED if s not in states]
    if missing:
        raise ParameterError(f"{what} states lack {', '.join(missing)}")
    P = np.zeros((len(states), len(TRACKED)))
    for j, s in enumerate(TRACKED):
        P[states.index(s), j] = 1.0
    return P


def measurement_matrices(arm: FlexibleArm, names: tuple[str, ...]):
    """``(Cy, Dt)`` with ``y(x, tau) = Cy x + Dt tau``, or ``(None, None)`` if not linear.

    Parameters
    ----------
    arm : FlexibleArm
    names : tuple of str
        Signals of the measurement catalogue.

    Returns
    -------
    Cy : ndarray, shape (p, n_x)
    Dt : ndarray, shape (p, 2)
        The torque feedthrough (``gamma`` through the tip slope; the tip acceleration).
    """
    y = measurement_function(arm, tuple(names))
    n = arm.n_x
    Cy = np.asarray(y(np.eye(n), np.zeros(2)), dtype=float).T
    y00 = np.asarray(y(np.zeros(n), np.zeros(2)), dtype=float)
    Dt = np.asarray(y(np.zeros(n), np.eye(2)), dtype=float).T - y00[:, None]
    rng = np.random.default_rng(3)
    x, tau = rng.normal(size=n), rng.normal(size=2)
    if not np.allclose(y(x, tau), Cy @ x + Dt @ tau + y00, rtol=1e-12, atol=1e-12) or np.any(
            y00):
        return None, None
    return Cy.reshape(len(names), n), Dt.reshape(len(names), 2)


def _vec(name: str, v: Any, n: int) -> np.ndarray:
    arr = np.zeros(n) if v is None else np.asarray(v, dtype=float).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ParameterError(f"LTIController {name} must be {n} finite numbers; got {v!r}")
    return arr


SCHEDULE_READS = ("inputs", "state")

#: Signals a schedule may not read: their value with the arm at rest at a pose (which
#: ``analyze`` freezes a schedule at) needs the arm's geometry.
_AT_REST_UNKNOWN = frozenset({"tip_x", "tip_y"})


@dataclass(frozen=True, eq=False)
class LawSchedule:
    r"""The laws of a gain schedule: one state-space law per point of a scheduling variable.

    :math:`\sigma = \sum_i c_i s_i` over named signals ``variable = {name: c_i}``: the
    law's measured inputs (signals that do not depend on the torque) and reference inputs
    (``reads="inputs"``), or its states (``reads="state"``: an estimate's). Between two
    points every matrix and constant of the law is interpolated linearly with the one
    weight; outside the grid the end law applies. Build it with
    :meth:`LTIController.scheduled`.

    Parameters
    ----------
    points : array_like, shape (G,)
        The scheduling variable at the laws, strictly increasing, G >= 2.
    variable : dict of str to float
        The signals sigma combines and their coefficients.
    laws : tuple of LTIController
        The law at each point: unscheduled, the same inputs, states, sample time, sensors,
        limit and feedforward.
    reads : {"inputs", "state"}
        What ``variable`` names.
    name, unit : str
        The variable's name and unit, for reports (``"theta2"``, ``"rad"``).
    estimates : dict of str to str, optional
        For ``reads="state"``: the plant signal each state of ``variable`` estimates
        (``{"xi_5": "beta"}``), which :meth:`value_at_rest` reads; by default a state is
        taken as the estimate of the signal it is named after.
    """

    points: Any
    variable: Any
    laws: tuple[Any, ...]
    reads: str = "inputs"
    name: str = "sigma"
    unit: str = "rad"
    estimates: Any = None

    def __post_init__(self) -> None:
        try:
            p = np.array(self.points, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"schedule points must be numbers; got {self.points!r:.60}"
                                 ) from exc
        laws = tuple(self.laws)
        if p.size < 2 or not np.all(np.isfinite(p)) or np.any(np.diff(p) <= 0):
            raise ParameterError(f"schedule points must be at least two finite, strictly "
                                 f"increasing numbers; got {p.tolist()}")
        if len(laws) != p.size:
            raise ParameterError(f"a schedule needs one law per point: {p.size} points, "
                                 f"{len(laws)} laws")
        if self.reads not in SCHEDULE_READS:
            raise ParameterError(f"schedule reads must be one of {SCHEDULE_READS}; got "
                                 f"{self.reads!r}")
        if not isinstance(self.variable, dict) or not self.variable or not all(
                isinstance(k, str) and isinstance(c, (int, float)) and not isinstance(c, bool)
                and np.isfinite(c) for k, c in self.variable.items()):
            raise ParameterError(f"schedule variable must map signal names to finite "
                                 f"coefficients; got {self.variable!r}")
        first = laws[0] if laws else None
        for w in laws:
            if not isinstance(w, LTIController) or w.schedule is not None:
                raise ParameterError("each law of a schedule must be an unscheduled "
                                     "LTIController")
            same = (w.inputs == first.inputs and w._state_names() == first._state_names()
                    and w.sample_time == first.sample_time and w.sensors == first.sensors
                    and np.array_equal(w.limit, first.limit)
                    and w.feedforward == first.feedforward
                    and w.holds_previous_torque == first.holds_previous_torque)
            if not same:
                raise ParameterError("the laws of a schedule must share inputs, states, "
                                     "sample time, sensors, torque limit and feedforward")
        names = first._state_names() if self.reads == "state" else first.inputs
        for k in self.variable:
            if k not in names:
                raise ParameterError(f"schedule variable reads {k!r}, which is not among the "
                                     f"law's {'states' if self.reads == 'state' else 'inputs'}")
            if self.reads == "inputs" and k not in REFERENCE_ROWS and (
                    k in _NOT_MEASURED or not _torque_free(k)):
                raise ParameterError(f"a schedule may read measured signals that do not "
                                     f"depend on the torque and references; {k!r} is not one")
        est = {} if self.estimates is None else self.estimates
        if not isinstance(est, dict) or not all(
                k in self.variable and isinstance(v, str) for k, v in est.items()):
            raise ParameterError(f"schedule estimates must map names of the variable to "
                                 f"signal names; got {self.estimates!r}")
        for k in self.variable:  # value_at_rest knows angles, rates and deflections only
            if est.get(k, k) in _AT_REST_UNKNOWN:
                raise ParameterError(f"a schedule may not read {est.get(k, k)!r}: its value "
                                     f"at rest depends on the arm's lengths; schedule on the "
                                     f"joint angles (phi, beta, gamma, theta2)")
        object.__setattr__(self, "estimates", dict(est))
        p.flags.writeable = False
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "laws", laws)
        object.__setattr__(self, "variable", {k: float(c) for k, c in self.variable.items()})
        forms = [_absolute(w) for w in laws]
        object.__setattr__(self, "_stacks", {key: np.stack([f[key] for f in forms])
                                             for key in forms[0]})
        sel = np.zeros(len(names))
        for k, c in self.variable.items():
            sel[names.index(k)] = c
        object.__setattr__(self, "selector", sel)

    def weights(self, sigma: float) -> tuple[int, int, float]:
        """``(j, k, s)``: the bracketing laws and the weight of the second, clamped."""
        return interval_weights(self.points, float(sigma))

    def matrices_at(self, sigma: float) -> dict[str, np.ndarray]:
        """Every matrix and constant on the absolute inputs at ``sigma``: ``A, B, C, D, W``
        and ``d0``, ``b0`` (the output's and the state map's constant)."""
        j, k, s = self.weights(float(sigma))
        return {key: (1.0 - s) * v[j] + s * v[k] for key, v in self._stacks.items()}

    def value_at_rest(self, pose: tuple[float, float]) -> float:
        """sigma with the arm at rest at ``pose`` (phi, beta) in rad in the horizontal plane.

        A state of the variable is read as the signal :attr:`estimates` maps it to (by
        default the signal it is named after); the angles take their pose values, rates and
        deflections zero, a reference its value at the pose, anything else zero."""
        phi, beta = (float(v) for v in pose)
        at_rest = {"phi": phi, "beta": beta, "gamma": beta - phi, "theta2": beta - phi}
        total = 0.0
        for k, c in self.variable.items():
            if k in REFERENCE_ROWS:
                total += c * float(REFERENCE_ROWS[k] @ np.array([phi, beta, 0, 0, 0, 0]))
            else:  # rates and deflections are zero at rest in the horizontal plane
                total += c * at_rest.get(self.estimates.get(k, k), 0.0)
        return total

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the variable, the points and each law's description."""
        return {"name": self.name, "unit": self.unit, "reads": self.reads,
                "variable": dict(self.variable), "estimates": dict(self.estimates),
                "points": [float(v) for v in self.points],
                "interpolation": "every matrix and constant linear in the variable, "
                                 "clamped to the end laws",
                "laws": [w.to_dict() for w in self.laws]}


def _absolute(law: LTIController) -> dict[str, np.ndarray]:
    """A law's matrices on its inputs taken absolute (not from y0, r0, u0) and its
    constants ``d0``, ``b0`` on them: what a schedule interpolates."""
    A, B, C, D = law.matrices
    d0, b0 = law.offsets()
    return {"A": A, "B": B, "C": C, "D": D, "W": law.split()["W"], "d0": d0, "b0": b0}


@dataclass(frozen=True, eq=False)
class LTIController(Controller):
    """A ``control.StateSpace`` on named signals, run as a controller of the arm.

    Parameters
    ----------
    system : control.StateSpace
        Inputs named from the measurement catalogue, :data:`REFERENCE_ROWS`,
        :data:`REFERENCE_FEATURES`, the applied torque :data:`TORQUES` and (sampled)
        :data:`PREVIOUS_TORQUES`; outputs ``tau1``, ``tau2`` (N m). Continuous
        (``dt = 0``) or sampled (``dt`` the sample time in s).
    initial_map : array_like, shape (k, p), optional
        The law's state at t = 0 from the first reading, ``xi(0) = initial_offset +
        initial_map (y(0) - y0)`` (an estimator starting from the encoders); zero by
        default.
    y0 : array_like, shape (p,), optional
        Operating values of the measured inputs, in their order in ``system``'s inputs
        (rad, rad/s, m, ...); zero by default.
    r0 : array_like, shape (m,), optional
        Operating values of the reference inputs; zero by default.
    u0 : array_like, shape (2,), optional
        Torque at the operating point in N m: the applied and previous torques are read
        from it, and the output is centred on it unless ``output_offset`` is given; zero
        by default.
    torque_limit : float or (float, float), optional
        The controller's own output limit in N m (the torque is clipped to it).
    sensors : Sensors, optional
        Noise and quantisation of the measured signals; ``sensors.outputs`` must be
        the measured inputs in order. Exact readings by default.
    pose : (float, float), optional
        Design pose (phi, beta) in rad: where :func:`flexctl.analyze` linearises by
        default and what a gains file records.
    name : str
        A label for reports.
    feedforward : {"none", "rigid"}
        ``"rigid"`` adds the rigid arm's computed torque along the reference
        (pose-dependent inertia, Coriolis and centrifugal terms; under gravity at the
        reference pose's static deflection) to the output, as
        :class:`flexctl.LQRController` does with ``feedforward="rigid"`` (the same as
        inputs ``tau1_ff``, ``tau2_ff`` with unit gain).
    antiwindup : array_like, shape (k, 2), optional
        ``W``: the state map adds ``W (tau_cmd - tau)``, the excess of the command before
        any limit over the torque applied (back-calculation); zero by default.
    output_offset : array_like, shape (2,), optional
        ``d`` in N m: the output is ``d + C xi + D v``; ``u0`` by default.
    state_offset : array_like, shape (k,), optional
        ``b``: a constant added to the state map; zero by default.
    initial_offset : array_like, shape (k,), optional
        ``xi(0)`` before the first reading's term; zero by default.
    design_poles : dict, optional
        ``{"regulator": ..., "estimator": ...}``: the separation-principle poles of an
        observer-based law, which :func:`flexctl.analyze` uses to label modes (not part
        of the law, so not saved or compared).
    schedule : LawSchedule, optional
        A gain schedule (built by :meth:`scheduled`): the law's matrices and constants
        follow a scheduling variable; ``system`` and the other arguments are then the
        first law's.

    Notes
    -----
    Internal state ``xc = xi``, and for a sampled law that reads a signal which may
    depend on the torque (``gamma``, the tip acceleration) or the previous torque,
    ``(xi, tau_prev)``: the torque applied while the sensors are read.

    Examples
    --------
    A static PD on the hub angle and the joint-2 motor angle, sampled at 1 ms:

    >>> import control as ct, numpy as np, flexctl
    >>> K = np.array([[-1.7, 0.0, 1.7, 0.0], [0.0, -0.2, 0.0, 0.2]])
    >>> sys = ct.ss([], [], [], K, dt=1e-3, inputs=["phi", "gamma", "phi_ref", "gamma_ref"],
    ...             outputs=["tau1", "tau2"])
    >>> c = flexctl.LTIController(sys)
    >>> c.measured, c.references
    (('phi', 'gamma'), ('phi_ref', 'gamma_ref'))
    """

    system: ct.StateSpace
    y0: Any = None
    r0: Any = None
    u0: Any = None
    torque_limit: Any = None
    sensors: Sensors | None = None
    pose: tuple[float, float] | None = None
    name: str = "lti"
    initial_map: Any = None
    feedforward: str = "none"
    antiwindup: Any = None
    output_offset: Any = None
    state_offset: Any = None
    initial_offset: Any = None
    design_poles: Any = None
    schedule: LawSchedule | None = None
    kind = "lti"

    def __post_init__(self) -> None:
        sys = self.system
        if isinstance(sys, ct.TransferFunction):
            raise ParameterError("system must be a control.StateSpace with named inputs; "
                                 "convert the transfer function with control.ss(..., "
                                 "inputs=[...], outputs=['tau1', 'tau2'])")
        if not isinstance(sys, ct.StateSpace):
            raise ParameterError(f"system must be a control.StateSpace; got "
                                 f"{type(sys).__name__}")
        outs, ins = tuple(sys.output_labels), tuple(sys.input_labels)
        if outs != TORQUES:
            raise ParameterError(f"system outputs must be named ('tau1', 'tau2'); got {outs}")
        if len(set(ins)) != len(ins):
            raise ParameterError(f"system inputs must be distinct; got {ins}")
        bad = [s for s in ins if s not in _NOT_MEASURED and not _is_signal(s)]
        if bad:
            raise ParameterError(
                f"system input(s) {', '.join(bad)} are neither measured signals (phi, gamma, "
                f"dphi, tip_acceleration, U1_3, ...), references ({', '.join(REFERENCE_ROWS)}), "
                f"reference features ({', '.join(REFERENCE_FEATURES)}) nor the applied or "
                f"previous torque (tau1, tau2, tau1_prev, tau2_prev)")
        dt = sys.dt
        if dt is True:
            raise ParameterError("system.dt is True (unspecified): give the sample time in s")
        dt = None if dt in (0, None) else float(dt)
        if dt is not None and not (np.isfinite(dt) and dt > 0):
            raise ParameterError(f"system.dt must be 0 (continuous) or > 0 s; got {sys.dt!r}")
        mats = [np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D)]
        if not all(np.all(np.isfinite(m)) for m in mats):
            raise ParameterError("system matrices must be finite")
        set_ = object.__setattr__
        set_(self, "_dt", dt)
        set_(self, "_mats", tuple(m.copy() for m in mats))
        iy = [i for i, s in enumerate(ins) if s not in _NOT_MEASURED]
        ir = [i for i, s in enumerate(ins) if s in REFERENCE_ROWS]
        iu = [(i, TORQUES.index(s)) for i, s in enumerate(ins) if s in TORQUES]
        ip = [(i, PREVIOUS_TORQUES.index(s)) for i, s in enumerate(ins)
              if s in PREVIOUS_TORQUES]
        i_f = [(i, REFERENCE_FEATURES.index(s)) for i, s in enumerate(ins)
               if s in REFERENCE_FEATURES]
        if iu and np.any(mats[3][:, [i for i, _ in iu]]):
            raise ParameterError("the law's output may not feed the applied torque (inputs "
                                 "tau1, tau2) through: D must be zero in those columns")
        if ip and dt is None:
            raise ParameterError("inputs tau1_prev, tau2_prev (the torque of the last sample "
                                 "interval) need a sampled law")
        set_(self, "_iy", np.array(iy, dtype=int))
        set_(self, "_ir", np.array(ir, dtype=int))
        set_(self, "_iu", tuple(iu))
        set_(self, "_ip", tuple(ip))
        set_(self, "_if", tuple(i_f))
        # a reading that may depend on the torque (gamma, the tip acceleration)
        set_(self, "_reads_torque", not all(_torque_free(ins[i]) for i in iy))
        set_(self, "_held", dt is not None and (bool(ip) or self._reads_torque))
        k = mats[0].shape[0]
        if self.initial_map is None:
            set_(self, "initial_map", np.zeros((k, len(iy))))
        else:
            X = np.asarray(self.initial_map, dtype=float)
            if X.shape != (k, len(iy)) or not np.all(np.isfinite(X)):
                raise ParameterError(f"initial_map must be finite, ({k}, {len(iy)}); got "
                                     f"{X.shape}")
            set_(self, "initial_map", X.copy())
        set_(self, "y0", _vec("y0", self.y0, len(iy)))
        set_(self, "r0", _vec("r0", self.r0, len(ir)))
        set_(self, "u0", _vec("u0", self.u0, 2))
        set_(self, "_out0", self.u0 if self.output_offset is None else _vec(
            "output_offset", self.output_offset, 2))
        set_(self, "_b", _vec("state_offset", self.state_offset, k))
        set_(self, "_xi0", _vec("initial_offset", self.initial_offset, k))
        if self.antiwindup is None:
            set_(self, "_W", np.zeros((k, 2)))
        else:
            W = np.asarray(self.antiwindup, dtype=float)
            if W.shape != (k, 2) or not np.all(np.isfinite(W)):
                raise ParameterError(f"antiwindup must be finite, ({k}, 2); got {W.shape}")
            set_(self, "_W", W.copy())
        if self.torque_limit is not None:
            lim = as_pair("torque_limit", self.torque_limit)
            if np.any(lim <= 0):
                raise ParameterError(f"torque_limit must be > 0; got {self.torque_limit!r}")
            set_(self, "torque_limit", lim)
        if self.sensors is not None:
            if not isinstance(self.sensors, Sensors):
                raise ParameterError(f"sensors must be a Sensors; got "
                                     f"{type(self.sensors).__name__}")
            if tuple(self.sensors.outputs) != self.measured:
                raise ParameterError(f"sensors read {self.sensors.outputs}; the system's "
                                     f"measured inputs are {self.measured}")
        if self.pose is not None:
            p = np.asarray(self.pose, dtype=float).reshape(-1)
            if p.shape != (2,) or not np.all(np.isfinite(p)):
                raise ParameterError(f"pose must be a finite pair (phi, beta); got "
                                     f"{self.pose!r}")
            set_(self, "pose", (float(p[0]), float(p[1])))
        if not isinstance(self.name, str) or not self.name:
            raise ParameterError(f"name must be a non-empty string; got {self.name!r}")
        if self.feedforward not in FEEDFORWARDS:
            raise ParameterError(f"feedforward must be one of {FEEDFORWARDS}; got "
                                 f"{self.feedforward!r}")
        if self.design_poles is not None and (not isinstance(self.design_poles, dict) or set(
                self.design_poles) != {"regulator", "estimator"}):
            raise ParameterError("design_poles must be a dict with the keys regulator, "
                                 "estimator")
        if self.schedule is not None:
            sc = self.schedule
            if not isinstance(sc, LawSchedule):
                raise ParameterError(f"schedule must be a LawSchedule (LTIController.scheduled);"
                                     f" got {type(sc).__name__}")
            if sc.laws[0].inputs != self.inputs or sc.laws[0].order != self.order or (
                    sc.laws[0].sample_time != dt):
                raise ParameterError("a scheduled law's system must be its first law's")
            if self.sensors != sc.laws[0].sensors or not np.array_equal(
                    self.limit, sc.laws[0].limit):  # dataclasses.replace(law, sensors=...):
                sc = dataclasses.replace(sc, laws=tuple(  # every law of it reads the same
                    dataclasses.replace(w, sensors=self.sensors, torque_limit=self.torque_limit)
                    for w in sc.laws))
                set_(self, "schedule", sc)
            if sc.reads == "inputs":
                set_(self, "_sel_in", sc.selector)
                set_(self, "_sel_xi", np.zeros(self.order))
            else:
                set_(self, "_sel_in", np.zeros(len(ins)))
                set_(self, "_sel_xi", sc.selector)

    @classmethod
    def scheduled(cls, laws, points, variable: dict[str, float], *, reads: str = "inputs",
                  variable_name: str = "sigma", unit: str = "rad", pose=None,
                  name: str | None = None,
                  estimates: dict[str, str] | None = None) -> LTIController:
        """A gain schedule of state-space laws, as one law (see :class:`LawSchedule`).

        Parameters
        ----------
        laws : sequence of LTIController
            The law at each point (the same signals, states, sample time, sensors, limit
            and feedforward).
        points : array_like, shape (G,)
            The scheduling variable at each law, strictly increasing.
        variable : dict of str to float
            ``{signal: coefficient}``: sigma is their weighted sum (``{"beta": 1, "phi":
            -1}``: the joint-2 angle).
        reads : {"inputs", "state"}
            Whether ``variable`` names measured or reference inputs, or the law's states.
        variable_name, unit : str
            For reports.
        pose : (float, float), optional
            The design pose for reports; the first law's by default.
        name : str, optional
            A label; the first law's by default.
        estimates : dict of str to str, optional
            With ``reads="state"``, the signal each state of ``variable`` estimates (for
            the value at a pose at rest; see :class:`LawSchedule`).

        Examples
        --------
        Two static laws on ``theta2`` (the gain halves from 0 to 1 rad):

        >>> import control as ct, flexctl
        >>> def law(k):
        ...     return flexctl.LTIController(ct.ss([], [], [], [[-k, 0, k, 0], [0, -k, 0, k]],
        ...         dt=1e-3, inputs=["phi", "beta", "phi_ref", "beta_ref"],
        ...         outputs=["tau1", "tau2"]))
        >>> c = flexctl.LTIController.scheduled([law(2.0), law(1.0)], [0.0, 1.0],
        ...                                      {"beta": 1.0, "phi": -1.0})
        >>> float(c.frozen(0.5).matrices[3][0, 0])
        -1.5
        """
        laws = tuple(laws)
        if not laws or not isinstance(laws[0], LTIController):
            raise ParameterError("laws must be LTIController, one per point")
        sc = LawSchedule(points, variable, laws, reads=reads, name=variable_name,
                         unit=unit, estimates=estimates)
        first = laws[0]
        return cls(first.system, y0=first.y0, r0=first.r0, u0=first.u0,
                   torque_limit=first.torque_limit, sensors=first.sensors,
                   pose=first.pose if pose is None else pose,
                   name=first.name if name is None else name, initial_map=first.initial_map,
                   feedforward=first.feedforward, antiwindup=first.antiwindup,
                   output_offset=first.output_offset, state_offset=first.state_offset,
                   initial_offset=first.initial_offset, schedule=sc)

    def frozen(self, sigma: float) -> LTIController:
        """The unscheduled law at the scheduling variable ``sigma`` (its matrices and
        constants interpolated; this law itself without a schedule). It starts as the
        schedule does, from its first law's initial state, except that, being on absolute
        inputs, it takes that first reading and its previous torque at zero torque."""
        if self.schedule is None:
            return self
        m = self.schedule.matrices_at(float(sigma))
        j, _, s = self.schedule.weights(float(sigma))
        poles = self.schedule.laws[j].design_poles if s == 0.0 else None  # labels: at a point
        sys = ct.ss(m["A"], m["B"], m["C"], m["D"], dt=0 if self._dt is None else self._dt,
                    inputs=list(self.inputs), outputs=list(TORQUES),
                    states=list(self._state_names()) if self.order else None)
        first = self.schedule.laws[0]  # a schedule starts as its first law does
        start = first._xi0 - first.initial_map @ first.y0
        return LTIController(sys, torque_limit=self.torque_limit, sensors=self.sensors,
                             pose=self.pose, name=self.name, feedforward=self.feedforward,
                             antiwindup=m["W"] if np.any(m["W"]) else None,
                             output_offset=m["d0"], state_offset=m["b0"],
                             initial_map=first.initial_map, initial_offset=start,
                             design_poles=poles)

    def frozen_at_rest(self, pose: tuple[float, float]) -> LTIController:
        """The unscheduled law at the scheduling variable of the arm at rest at ``pose``."""
        if self.schedule is None:
            return self
        return self.frozen(self.schedule.value_at_rest(pose))

    def _sigma(self, v_abs: np.ndarray, xc: np.ndarray) -> float:
        return float(self._sel_in @ v_abs + self._sel_xi @ xc[:self.order])

    # ----------------------------------------------------------- the law itself
    @property
    def sample_time(self) -> float | None:  # type: ignore[override]
        """Sample time in s; ``None`` for a continuous law."""
        return self._dt

    @property
    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` on the inputs in order (copies)."""
        return tuple(m.copy() for m in self._mats)

    @property
    def order(self) -> int:
        """Number of states of the law, k."""
        return self._mats[0].shape[0]

    @property
    def inputs(self) -> tuple[str, ...]:
        """Names of the input vector ``v`` in order."""
        return tuple(self.system.input_labels)

    @property
    def measured(self) -> tuple[str, ...]:
        """The measured signals, in their order among the inputs."""
        return tuple(self.inputs[i] for i in self._iy)

    @property
    def references(self) -> tuple[str, ...]:
        """The reference signals, in their order among the inputs."""
        return tuple(self.inputs[i] for i in self._ir)

    @property
    def holds_previous_torque(self) -> bool:
        """True for a sampled law whose state ends with ``tau_prev`` (see Notes)."""
        return self._held

    @property
    def uses_gravity(self) -> bool:
        """True if the law reads the gravity features (holding torques, g cos)."""
        f = self.split()
        return bool(np.any(f["Df"][:, 2:]) or np.any(f["Bf"][:, 2:]))

    @property
    def design_pose(self) -> tuple[float, float] | None:
        """(phi, beta) in rad where the law was designed, if known."""
        return self.pose

    @property
    def reference_map(self) -> np.ndarray:
        """``S`` (m, 6): the reference inputs are ``S r``."""
        return np.array([REFERENCE_ROWS[s] for s in self.references]).reshape(-1, 6)

    def split(self) -> dict[str, np.ndarray]:
        """The matrices by signal group: ``A, By, Br, Bu, Bp, Bf, C, Dy, Dr, Dp, Df, W``.

        ``Br`` and ``Dr`` act on r (6), ``Bu`` on the applied torque (tau1, tau2), ``Bp``
        and ``Dp`` on the previous torque, ``Bf`` and ``Df`` on the features
        :data:`REFERENCE_FEATURES` (6; ``Df`` includes the ``feedforward="rigid"`` unit
        gain), ``W`` the anti-windup gain.
        """
        A, B, C, D = self._mats
        k = A.shape[0]
        S = self.reference_map
        Bu, Bp, Dp = np.zeros((k, 2)), np.zeros((k, 2)), np.zeros((2, 2))
        for i, j in self._iu:
            Bu[:, j] = B[:, i]
        for i, j in self._ip:
            Bp[:, j], Dp[:, j] = B[:, i], D[:, i]
        Bf, Df = np.zeros((k, 6)), np.zeros((2, 6))
        for i, j in self._if:
            Bf[:, j], Df[:, j] = B[:, i], D[:, i]
        if self.feedforward == "rigid":
            Df[:, :2] += np.eye(2)
        return {"A": A, "By": B[:, self._iy], "Br": B[:, self._ir] @ S, "Bu": Bu, "Bp": Bp,
                "Bf": Bf, "C": C, "Dy": D[:, self._iy], "Dr": D[:, self._ir] @ S, "Dp": Dp,
                "Df": Df, "W": self._W.copy()}

    def offsets(self) -> tuple[np.ndarray, np.ndarray]:
        """``(d0, b0)``: the constant terms of the output and the state map."""
        m = self.split()
        A, B, C, D = self._mats
        d0 = self._out0 - D[:, self._iy] @ self.y0 - D[:, self._ir] @ self.r0 - m["Dp"] @ self.u0
        b0 = (self._b - B[:, self._iy] @ self.y0 - B[:, self._ir] @ self.r0
              - (m["Bu"] + m["Bp"]) @ self.u0)
        return d0, b0

    @property
    def constant_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """``(d, b)``: the output's constant (2,) in N m and the state map's (k,), on the
        inputs ``v`` taken from their operating values (copies)."""
        return self._out0.copy(), self._b.copy()

    @property
    def start_state(self) -> np.ndarray:
        """``xi(0)`` before the first reading's term (k,) (a copy)."""
        return self._xi0.copy()

    @property
    def limit(self) -> np.ndarray:
        """The output limit (2,) in N m, ``inf`` for none."""
        return np.full(2, np.inf) if self.torque_limit is None else np.asarray(
            self.torque_limit)

    # ---------------------------------------------------------------- Controller
    def _check_arm(self, arm: FlexibleArm) -> None:
        have = set(output_names(arm))
        missing = [s for s in self.measured if s not in have]
        if missing:
            raise ParameterError(f"the {self.name} law reads {', '.join(missing)}, which this "
                                 f"arm ({arm.n} + {arm.m} elements) does not provide")

    def on_arm(self, arm: FlexibleArm) -> LTIController:
        """This law, checked to run on ``arm`` (it reads named signals, so it is unchanged)."""
        self._check_arm(arm)
        return self

    def initial_state(self, arm, x0):
        self._check_arm(arm)
        if self.schedule is not None:  # the first law's start (an estimate from encoders)
            return self.schedule.laws[0].initial_state(arm, x0)
        xi = self._xi0.copy()
        if np.any(self.initial_map):
            xi = xi + self.initial_map @ (self._read(arm, 0.0, x0, self.u0) - self.y0)
        return np.concatenate((xi, self.u0)) if self.holds_previous_torque else xi

    def _read(self, arm, t, x, tau):
        if self.sensors is not None:
            return self.sensors.measure(arm, x, tau, t, interval=self._dt)
        return np.asarray(measurement_function(arm, self.measured)(x, tau), dtype=float)

    def _prev(self, xc) -> np.ndarray:
        """The torque applied while a sampled law reads (its state's last two entries)."""
        k = self.order
        return xc[k:k + 2] if self.holds_previous_torque else self.u0

    def _v(self, arm, y, ref, tau=None, prev=None, absolute=False) -> np.ndarray:
        v = np.zeros(len(self.inputs))
        y0, r0, u0 = (0.0, 0.0, np.zeros(2)) if absolute else (self.y0, self.r0, self.u0)
        v[self._iy] = y - y0
        v[self._ir] = self.reference_map @ np.concatenate(ref) - r0
        if tau is not None:
            for i, j in self._iu:
                v[i] = tau[j] - u0[j]
        if prev is not None:
            for i, j in self._ip:
                v[i] = prev[j] - u0[j]
        if self._if:
            f = self._features(arm, ref)
            for i, j in self._if:
                v[i] = f[j]
        return v

    def _features(self, arm, ref) -> np.ndarray:
        """The six :data:`REFERENCE_FEATURES` at ``ref`` (those the law reads; zeros else)."""
        f = np.zeros(6)
        want = {j for _, j in self._if}
        if want & {0, 1}:
            f[:2] = reference_feedforward(arm, ref)
        if want & {2, 3, 4, 5}:
            f[2:] = gravity_features(arm, reference_vector(ref))
        return f

    def _feedforward(self, arm, ref) -> np.ndarray:
        """``tau_ff`` (2,) in N m: zero, or the rigid arm's computed torque along ``ref``."""
        if self.feedforward == "rigid":
            return reference_feedforward(arm, ref)
        return np.zeros(2)

    def _scheduled(self, arm, t, xc, x, ref, tau=None):
        """(matrices at sigma, v on the absolute inputs, the reading y) of a
        scheduled law; ``tau`` the applied torque (state map) or None (output)."""
        prev = self._prev(xc) if self._dt is not None else (
            np.zeros(2) if tau is None else np.asarray(tau, dtype=float))
        y = self._read(arm, t, x, prev)
        v = self._v(arm, y, ref, tau, prev if self._dt is not None else None, absolute=True)
        return self.schedule.matrices_at(self._sigma(v, xc)), v, y

    def _scheduled_command(self, arm, t, xc, x, ref):
        m, v, y = self._scheduled(arm, t, xc, x, ref)
        k = self.order
        rhs = m["d0"] + m["C"] @ xc[:k] + m["D"] @ v + self._feedforward(arm, ref)
        if self._dt is not None:
            return rhs
        return self._solve_reading_loop(arm, t, x, y, m["D"][:, self._iy], rhs)

    def _solve_reading_loop(self, arm, t, x, y_a, Dy, rhs):
        """A continuous law's torque with its reading's torque dependence solved: ``y =
        y_a + Dt tau`` (``y_a`` read at zero torque), ``tau = rhs + Dy Dt tau``."""
        if not np.any(Dy) or not self._reads_torque:
            return rhs
        Dt = np.column_stack([self._read(arm, t, x, e) - y_a for e in np.eye(2)])
        return np.linalg.solve(np.eye(2) - Dy @ Dt.reshape(len(self.measured), 2), rhs)

    def _scheduled_state(self, arm, t, xc, x, ref, tau):
        m, v, _ = self._scheduled(arm, t, xc, x, ref, tau)
        k = self.order
        xi = m["A"] @ xc[:k] + m["B"] @ v + m["b0"]
        if np.any(m["W"]):
            xi = xi + m["W"] @ (self._scheduled_command(arm, t, xc, x, ref)
                                - np.asarray(tau, dtype=float))
        return xi

    def _command(self, arm, t, xc, x, ref):
        """The torque before the controller's limit (2,) in N m."""
        if self.schedule is not None:
            return self._scheduled_command(arm, t, xc, x, ref)
        A, B, C, D = self._mats
        k = self.order
        ff = self._feedforward(arm, ref)
        if self._dt is not None:
            prev = self._prev(xc)
            v = self._v(arm, self._read(arm, t, x, prev), ref, prev=prev)
            return self._out0 + C @ xc[:k] + D @ v + ff
        # continuous: y = y(x, 0) + Dt tau, solved for tau (the algebraic loop of gamma)
        y_a = self._read(arm, t, x, np.zeros(2))
        rhs = self._out0 + C @ xc + D @ self._v(arm, y_a, ref) + ff
        return self._solve_reading_loop(arm, t, x, y_a, D[:, self._iy], rhs)

    def output(self, arm, t, xc, x, ref):
        return np.clip(self._command(arm, t, xc, x, ref), -self.limit, self.limit)

    def _wind_back(self, arm, t, xc, x, ref, tau) -> np.ndarray:
        if not np.any(self._W):
            return np.zeros(self.order)
        return self._W @ (self._command(arm, t, xc, x, ref) - np.asarray(tau, dtype=float))

    def derivative(self, arm, t, xc, x, ref, tau):
        if self.schedule is not None:
            return self._scheduled_state(arm, t, xc, x, ref, tau)
        A, B, _, _ = self._mats
        return (A @ xc + B @ self._v(arm, self._read(arm, t, x, tau), ref, tau) + self._b
                + self._wind_back(arm, t, xc, x, ref, tau))

    def update(self, arm, t, xc, x, ref, tau):
        if self.schedule is not None:
            xi = self._scheduled_state(arm, t, xc, x, ref, tau)
            return np.concatenate((xi, np.asarray(tau, dtype=float))) \
                if self.holds_previous_torque else xi
        A, B, _, _ = self._mats
        k = self.order
        prev = self._prev(xc)
        v = self._v(arm, self._read(arm, t, x, prev), ref, tau, prev)
        xi = A @ xc[:k] + B @ v + self._b + self._wind_back(arm, t, xc, x, ref, tau)
        if not self.holds_previous_torque:
            return xi
        return np.concatenate((xi, np.asarray(tau, dtype=float)))

    # ------------------------------------------------------------------- views
    def compiled_law(self, arm: FlexibleArm) -> CompiledLaw | None:
        """The form the compiled simulation runs (:class:`flexctl.sim.linear.CompiledLaw`).

        ``None`` when a measured signal is not linear in the state (the tip position):
        the simulation then runs the law on the scipy path.
        """
        self._check_arm(arm)
        return cached_view(self, arm, lambda: self._compiled(arm))

    def _compiled_schedule(self, arm: FlexibleArm) -> CompiledLaw | None:
        """The schedule's laws compiled, each on the absolute inputs, and sigma's selector
        on ``(x, y, r, x_c)``."""
        sc = self.schedule
        laws = [w._compiled(arm) for w in sc.laws]
        if any(w is None for w in laws):
            return None
        first = laws[0]
        n, c, p = first.n_x, first.n_c, first.n_y
        sel = np.zeros(n + p + 6 + c)
        if sc.reads == "state":
            sel[n + p + 6:n + p + 6 + self.order] = sc.selector
        else:
            Cy, _ = measurement_matrices(arm, self.measured)
            for name, coef in sc.variable.items():
                if name in REFERENCE_ROWS:
                    sel[n + p:n + p + 6] += coef * REFERENCE_ROWS[name]
                elif p == 0:  # exact readings of the plant state, folded into x
                    sel[:n] += coef * Cy[self.measured.index(name)]
                else:
                    sel[n + self.measured.index(name)] += coef
        if self._dt is None and np.any(sel[n:n + p]):
            return None  # a continuous law forms its torque before it reads: scipy path
        if self._dt is None:  # each law solves its own loop through a torque-dependent
            _, Dt = measurement_matrices(arm, self.measured)  # reading; the blend of those
            loops = [w.split()["Dy"] @ Dt for w in sc.laws]  # solutions is the law only
            if any(not np.array_equal(g, loops[0]) for g in loops[1:]):  # when they agree
                return None
        return CompiledLaw(
            n_x=n, n_c=c, sample_time=first.sample_time, Cy=first.Cy, Dyc=first.Dyc,
            Dyt=first.Dyt, quantization=first.quantization, n_quantized=first.n_quantized,
            noise=first.noise, noise_interval=first.noise_interval, limit=first.limit,
            schedule_points=sc.points, schedule_selector=sel, schedule_laws=tuple(laws))

    def _compiled(self, arm: FlexibleArm) -> CompiledLaw | None:
        if self.schedule is not None:
            return self._compiled_schedule(arm)
        Cy, Dt = measurement_matrices(arm, self.measured)
        if Cy is None:
            return None
        m = self.split()
        d0, b0 = self.offsets()
        W = m["W"]
        k, p, Z = self.order, len(self.measured), np.zeros
        sen = self.sensors
        extra: dict[str, Any] = {}
        if sen is not None:
            interval = sen.noise_interval if self._dt is None else self._dt
            if np.any(sen.std):
                def noise(t, sen=sen, interval=interval):
                    return sen.noise(t, interval=interval)
                extra["noise"] = noise
            extra.update(noise_interval=interval, quantization=sen.quantization,
                         n_quantized=len(sen.encoders))
        Df, Dg, Bf, Bg = m["Df"][:, :2], m["Df"][:, 2:], m["Bf"][:, :2], m["Bf"][:, 2:]
        if sen is None and not np.any(Dt):  # exact readings of the plant state: folded in
            fold = dict(Dx=m["Dy"] @ Cy, Bx=m["By"] @ Cy)
            if self._dt is not None and self.holds_previous_torque:
                fold["Bx"] = np.vstack((fold["Bx"], Z((2, arm.n_x))))
            Cy, Dt, p = Z((0, arm.n_x)), Z((0, 2)), 0
            m["Dy"], m["By"] = Z((2, 0)), Z((k, 0))
        else:
            fold = {}
        if self._dt is None:  # v = E (C xi + Dy Cy x + Dr r + Df f + d0), E = (I - Dy Dt)^-1
            E = np.linalg.inv(np.eye(2) - m["Dy"] @ Dt)
            Dx = fold.get("Dx", m["Dy"] @ Cy)
            return CompiledLaw(
                n_x=arm.n_x, n_c=k, Cc=E @ m["C"], Dx=E @ Dx, Dr=E @ m["Dr"],
                d0=E @ d0, Df=E @ Df, Dg=E @ Dg, Ac=m["A"], Bx=fold.get("Bx"), By=m["By"],
                Br=m["Br"], Bu=m["Bu"] - W, Bv=W, b0=b0, Bf=Bf, Bg=Bg, Cy=Cy, Dyt=Dt,
                limit=self.limit, **extra)
        if not self.holds_previous_torque:  # reads the plant state alone
            return CompiledLaw(
                n_x=arm.n_x, n_c=k, sample_time=self._dt, Cc=m["C"], Dx=fold.get("Dx"),
                Dy=m["Dy"], Dr=m["Dr"], d0=d0, Df=Df, Dg=Dg, Ac=m["A"], Bx=fold.get("Bx"),
                By=m["By"], Br=m["Br"], Bu=m["Bu"] - W, Bv=W, b0=b0, Bf=Bf, Bg=Bg, Cy=Cy,
                limit=self.limit, **extra)
        # x_c = (xi, tau_prev); y[k] = Cy x + Dt tau_prev
        Ac = Z((k + 2, k + 2))
        Ac[:k, :k], Ac[:k, k:] = m["A"], m["Bp"]

        def rows(a):  # the state map's rows of xi, then tau_prev's (zero)
            return np.vstack((a, Z((2, a.shape[1]))))

        return CompiledLaw(
            n_x=arm.n_x, n_c=k + 2, sample_time=self._dt, Cc=np.hstack((m["C"], m["Dp"])),
            Dx=fold.get("Dx"), Bx=fold.get("Bx"), Dy=m["Dy"], Dr=m["Dr"], d0=d0, Df=Df, Dg=Dg,
            Ac=Ac, By=rows(m["By"]),
            Br=rows(m["Br"]), Bu=np.vstack((m["Bu"] - W, np.eye(2))), Bv=rows(W),
            b0=np.concatenate((b0, Z(2))), Bf=rows(Bf), Bg=rows(Bg), Cy=Cy,
            Dyc=np.hstack((Z((p, k)), Dt)), limit=self.limit, **extra)

    def linear_law(self, model=None) -> LinearLaw:
        """The loop view for :func:`flexctl.analyze`: from the measured signals (and the
        applied torque) to the torque, on the design model or an arm.

        The features and offsets act outside the loop, and the anti-windup only when a
        limit acts, so neither enters it. The previous torque of a sampled law becomes a
        state of the view. A scheduled law has a loop view only frozen at one value of its
        variable (:meth:`frozen`, :meth:`frozen_at_rest`; :func:`flexctl.analyze` freezes
        it at the pose it analyses).
        """
        if self.schedule is not None:
            raise ParameterError("a scheduled law is analysed frozen at one value of its "
                                 "variable: law.frozen(sigma), or analyze(..., pose=...) "
                                 "freezes it at the pose")
        m = self.split()
        dp = self.design_poles or {}
        poles = dict(regulator_poles=dp.get("regulator"), estimator_poles=dp.get("estimator"))
        if not self._ip:
            return LinearLaw(m["A"], m["By"], m["Bu"], m["C"], m["Dy"], np.zeros((2, 2)),
                             self._dt, self.measured,
                             read_previous_torque=self.holds_previous_torque, **poles)
        k, p, Z = self.order, len(self.measured), np.zeros
        A = np.block([[m["A"], m["Bp"]], [Z((2, k + 2))]])
        return LinearLaw(A, np.vstack((m["By"], Z((2, p)))), np.vstack((m["Bu"], np.eye(2))),
                         np.hstack((m["C"], m["Dp"])), m["Dy"], Z((2, 2)), self._dt,
                         self.measured, read_previous_torque=True, **poles)

    def lti(self, arm: FlexibleArm | None = None) -> LTIController:
        """This law (the common form every linear kind converts to)."""
        return self

    def as_statespace(self) -> ct.StateSpace:
        """The law as a named ``control.StateSpace`` (a copy of :attr:`system`)."""
        A, B, C, D = self._mats
        return ct.ss(A, B, C, D, dt=0 if self._dt is None else self._dt,
                     inputs=list(self.inputs), outputs=list(TORQUES),
                     states=list(self._state_names()), name=self.name)

    def _state_names(self) -> tuple[str, ...]:
        """The system's state names, or ``xi_1``, ... where python-control chose them."""
        names = tuple(self.system.state_labels)
        if any(re.fullmatch(r"x\[\d+\]", s) for s in names) or len(set(names)) != len(names):
            return tuple(f"xi_{i + 1}" for i in range(self.order))
        return names

    def law_description(self) -> dict[str, Any]:
        """The ``law`` section of a gains file: summary, state, signals and steps."""
        held = self.holds_previous_torque
        W = np.any(self._W)
        b = " + b" if np.any(self._b) else ""
        aw = " + W (tau_cmd - tau)" if W else ""
        step = (f"xi = A xi + B v{b}{aw}" if self._dt is not None
                else f"dxi/dt = A xi + B v{b}{aw}")
        state = ["xi"] + (["tau_prev"] if held else [])
        sat = "tau = clip(tau, -limit, +limit)" if self.torque_limit is not None \
            else "tau = saturate(tau) if a torque limit is given"
        groups = ["measured - y0", "references - r0"]
        if self._if:
            groups.append("reference features (computed torque, gravity terms)")
        if self._iu:
            groups.append("applied torque - u0")
        if self._ip:
            groups.append("tau_prev - u0")
        read = f"v = ({', '.join(groups)}) in the order of inputs"
        if held:
            read += "; the sensors are read while tau_prev is applied"
        ff = " + tau_ff(theta_ref, dtheta_ref, ddtheta_ref)" if self.feedforward == "rigid" \
            else ""
        d = "d" if self.output_offset is not None else "u0"
        steps = [read, f"tau = {d} + C xi + D v{ff}"]
        if W:
            steps.append("tau_cmd = tau  (the command, before the limit)")
        steps += [sat, step]
        if held:
            steps.append("tau_prev = tau")
        notes = "a linear law on named signals (flexctl.LTIController)"
        if ff:
            notes += ("; tau_ff is the rigid arm's computed torque along the reference (see "
                      "feedforward)")
        if W:
            notes += "; W winds the state back when a torque limit acts (back-calculation)"
        start = "xi = xi_start" if np.any(self._xi0) else "xi = 0"
        if np.any(self.initial_map):
            start += " + initial_map (y(0) - y0)"
        out = {"summary": f"tau = {d} + C xi + D v{ff}, {step} ({self.name}, {self.order} "
                          f"states)",
               "state": state, "measured": list(self.measured), "steps": steps,
               "inputs": list(self.inputs),
               "initial_state": start + (", tau_prev = u0" if held else ""),
               "notes": notes}
        sc = self.schedule
        if sc is None:
            return out
        terms = " + ".join(f"{c:g} {('xi.' if sc.reads == 'state' else '') + k}"
                           for k, c in sc.variable.items())
        W_s = any(np.any(w.split()["W"]) for w in sc.laws)
        aw = " + W (tau_cmd - tau)" if W_s else ""
        step = (f"xi = A xi + B v + b0{aw}" if self._dt is not None
                else f"dxi/dt = A xi + B v + b0{aw}")
        steps = [f"{sc.name} = {terms}  ({sc.unit})",
                 f"j = the grid interval with points[j] <= {sc.name} < points[j+1]; s = "
                 f"({sc.name} - points[j]) / (points[j+1] - points[j]); the end law outside",
                 "every matrix M of A, B, C, D, W, d0, b0 below is (1 - s) M_j + s M_{j+1}, "
                 "M_j the law at points[j] on its absolute inputs",
                 "v = the inputs in their order, absolute (not from y0, r0, u0)",
                 f"tau = d0 + C xi + D v{ff}"]
        if W_s:
            steps.append("tau_cmd = tau  (the command, before the limit)")
        steps += [sat, step] + (["tau_prev = tau"] if held else [])
        out.update(summary=f"a gain schedule of {len(sc.laws)} state-space laws on {sc.name} "
                           f"({self.name}, {self.order} states), interpolated linearly",
                   steps=steps,
                   notes=notes + f"; schedule.points ({sc.unit}) lists the grid, "
                                 f"schedule.laws each point's law")
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: the four matrices with signal names and the offsets.

        ``antiwindup``, ``output_offset``, ``state_offset`` and ``initial_offset`` are
        written only when given.
        """
        A, B, C, D = self._mats
        xi, v = self._state_names(), self.inputs
        out = {"kind": self.kind, "sample_time": self._dt,
               "gains": {"A": named_matrix(A, xi, xi), "B": named_matrix(B, xi, v),
                         "C": named_matrix(C, TORQUES, xi), "D": named_matrix(D, TORQUES, v)},
               "inputs": list(v), "y0": self.y0.tolist(), "r0": self.r0.tolist(),
               "u0": self.u0.tolist(),
               "torque_limit": None if self.torque_limit is None else
               [float(t) for t in self.torque_limit],
               "sensors": None if self.sensors is None else self.sensors.to_dict(),
               "pose": None if self.pose is None else list(self.pose), "name": self.name,
               "initial_map": named_matrix(self.initial_map, xi, self.measured),
               "feedforward": self.feedforward}
        if self.antiwindup is not None:
            out["antiwindup"] = named_matrix(self._W, xi, EXCESS)
        for key, val in (("output_offset", self._out0), ("state_offset", self._b),
                         ("initial_offset", self._xi0)):
            if getattr(self, key) is not None:
                out[key] = [float(x) for x in val]
        if self.schedule is not None:
            out["schedule"] = self.schedule.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LTIController:
        """Inverse of :meth:`to_dict` (exact: the matrices are stored as written).

        ``feedforward`` may be absent (files written before it existed): ``"none"``; so
        may the optional keys of :meth:`to_dict`.
        """
        keys = {"kind", "sample_time", "gains", "inputs", "y0", "r0", "u0", "torque_limit",
                "sensors", "pose", "name", "initial_map"}
        optional = {"feedforward", "antiwindup", "output_offset", "state_offset",
                    "initial_offset", "schedule"}
        if not isinstance(data, dict) or set(data) - optional != keys:
            got = sorted(data) if isinstance(data, dict) else type(data).__name__
            raise ParameterError(f"an lti description must have the keys {sorted(keys)} "
                                 f"(and optionally {', '.join(sorted(optional))}); "
                                 f"got {got}")
        if "schedule" in data:
            return cls._from_schedule(data)
        g, inputs = data["gains"], data["inputs"]
        if not isinstance(g, dict) or set(g) != {"A", "B", "C", "D"}:
            raise ParameterError("lti gains must be A, B, C, D")
        if not isinstance(inputs, list) or not all(isinstance(s, str) for s in inputs):
            raise ParameterError("lti inputs must be a list of signal names")
        mats = {}
        for name in "ABCD":
            M, rows, cols = read_named_matrix(f"gains.{name}", g[name])
            mats[name] = (M, rows, cols)
        xi = mats["A"][1]
        want = {"A": (xi, xi), "B": (xi, tuple(inputs)), "C": (TORQUES, xi),
                "D": (TORQUES, tuple(inputs))}
        for name, (rows, cols) in want.items():
            if mats[name][1:] != (rows, cols):
                raise ParameterError(f"gains.{name} maps {list(mats[name][2])} to "
                                     f"{list(mats[name][1])}; expected {list(cols)} to "
                                     f"{list(rows)}")
        k = len(xi)
        dt = data["sample_time"]
        A, B = mats["A"][0].reshape(k, k), mats["B"][0].reshape(k, len(inputs))
        C, D = mats["C"][0].reshape(2, k), mats["D"][0].reshape(2, len(inputs))
        sys = ct.ss(A, B, C, D, dt=0 if dt is None else dt, inputs=list(inputs),
                    outputs=list(TORQUES), states=list(xi) if k else None)
        sensors = None if data["sensors"] is None else Sensors.from_dict(data["sensors"])
        X, rows, cols = read_named_matrix("initial_map", data["initial_map"])
        measured = tuple(s for s in inputs if s not in _NOT_MEASURED)
        if rows != xi or cols != measured:
            raise ParameterError(f"initial_map maps {list(cols)} to {list(rows)}; expected "
                                 f"{list(measured)} to {list(xi)}")
        W = None
        if "antiwindup" in data:
            W, r2, c2 = read_named_matrix("antiwindup", data["antiwindup"])
            if r2 != xi or c2 != EXCESS:
                raise ParameterError(f"antiwindup maps {list(c2)} to {list(r2)}; expected "
                                     f"{list(EXCESS)} to {list(xi)}")
            W = W.reshape(k, 2)
        return cls(sys, y0=data["y0"], r0=data["r0"], u0=data["u0"],
                   torque_limit=data["torque_limit"], sensors=sensors,
                   pose=None if data["pose"] is None else tuple(data["pose"]),
                   name=data["name"], initial_map=X.reshape(k, len(measured)),
                   feedforward=data.get("feedforward", "none"), antiwindup=W,
                   output_offset=data.get("output_offset"),
                   state_offset=data.get("state_offset"),
                   initial_offset=data.get("initial_offset"))

    @classmethod
    def _from_schedule(cls, data: dict[str, Any]) -> LTIController:
        sc = data["schedule"]
        keys = {"name", "unit", "reads", "variable", "estimates", "points", "interpolation",
                "laws"}
        if not isinstance(sc, dict) or set(sc) != keys:
            raise ParameterError(f"an lti schedule must have the keys {sorted(keys)}")
        if not isinstance(sc["laws"], list) or not all(isinstance(d, dict) and "schedule"
                                                       not in d for d in sc["laws"]):
            raise ParameterError("lti schedule.laws must be a list of unscheduled laws")
        laws = [cls.from_dict(d) for d in sc["laws"]]
        out = cls.scheduled(laws, sc["points"], sc["variable"], reads=sc["reads"],
                            variable_name=sc["name"], unit=sc["unit"],
                            estimates=sc["estimates"],
                            pose=None if data["pose"] is None else tuple(data["pose"]),
                            name=data["name"])
        rest = {k: v for k, v in data.items() if k != "schedule"}
        if out.to_dict() != {**rest, "schedule": sc}:
            raise ParameterError("an lti schedule's top-level law must be its first law")
        return out

    def __eq__(self, other: object) -> bool:
        return isinstance(other, LTIController) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        ts = "continuous" if self._dt is None else f"sample_time={self._dt:g} s"
        ff = "" if self.feedforward == "none" else f", feedforward={self.feedforward!r}"
        sc = "" if self.schedule is None else (
            f", scheduled on {self.schedule.name} at {self.schedule.points.size} points")
        return (f"LTIController({self.name!r}, {self.order} states, inputs "
                f"{self.inputs}, {ts}{ff}{sc})")


def _gamma_feedthrough(model) -> float:
    """d gamma / d tau2 (rad/(N m)) of an arm or of a linear model that outputs gamma."""
    if isinstance(model, FlexibleArm):
        return float(model.gamma_feedthrough)
    if isinstance(model, ct.StateSpace) and "gamma" in tuple(model.output_labels):
        i = tuple(model.output_labels).index("gamma")
        return float(np.asarray(model.D)[i, 1])
    raise ParameterError("a sampled PD on the joint-2 motor angle needs the arm (or a linear "
                         "model with the output gamma): its encoder reads the torque of the "
                         "last interval through the tip slope")


def pd_lti(c: PD, model: FlexibleArm | ct.StateSpace | None = None) -> LTIController:
    r"""The PD as a state-space law on its encoders: the one form its views derive from.

    ``tau = Kp (theta_ref - theta) + Kd (dtheta_ref - dtheta)`` on ``(phi, beta)`` or, with
    ``joint2="motor"``, on ``(phi, gamma)`` against ``gamma_ref``, a static law. Continuous,
    the law's algebraic loop through ``gamma``'s dependence on ``tau2`` is solved as the
    PD solves it. Sampled, the encoder reads ``gamma`` while the torque of the last
    interval is applied, so the law reads ``tau2_prev`` too: with ``f = d gamma / d tau2``,

    .. math:: \tau_2 = \frac{K_{p2} (\gamma_{ref} - \gamma + f \tau_{2,prev})
              + K_{d2} (\dot\gamma_{ref} - \dot\gamma)}{1 + K_{p2} f},

    the PD's own law at the torque it applies. Under gravity (``model`` an arm) the law
    adds the reference pose's holding torque and what its static deflection changes in
    the readings, from the gravity features.

    Parameters
    ----------
    c : PD
    model : FlexibleArm or control.StateSpace, optional
        Needed by a sampled motor-angle PD (``f``) and under gravity.
    """
    kp, kd = np.asarray(c.kp), np.asarray(c.kd)
    motor = c.joint2 == "motor"
    j2 = "gamma" if motor else "beta"
    measured = ["phi", j2, "dphi", f"d{j2}"]
    refs = ["phi_ref", f"{j2}_ref", "dphi_ref", f"d{j2}_ref"]
    Kp, Kd = np.diag(kp), np.diag(kd)
    D = np.hstack((-Kp, -Kd, Kp, Kd))
    inputs = measured + refs
    if motor and c.sample_time is not None:
        f = _gamma_feedthrough(model)
        D[1] /= 1.0 + kp[1] * f
        D = np.hstack((D, [[0.0], [kp[1] * f / (1.0 + kp[1] * f)]]))
        inputs.append("tau2_prev")
    if isinstance(model, FlexibleArm) and model.g != 0.0:
        K = c.state_feedback(model)[0]
        Dg = np.hstack((np.eye(2), np.zeros((2, 2)))) + K @ gravity_state(model)
        D = np.hstack((D, Dg))
        inputs += ["tau1_hold", "tau2_hold", "g_cos_phi_ref", "g_cos_beta_ref"]
    sys = ct.ss(np.zeros((0, 0)), np.zeros((0, len(inputs))), np.zeros((2, 0)), D,
                dt=0 if c.sample_time is None else c.sample_time, inputs=inputs,
                outputs=list(TORQUES))
    return LTIController(sys, name="pd")


def delayed_lti(law: LTIController, delay: int) -> LTIController:
    """``law`` run ``delay`` samples late (:class:`flexctl.Delayed`): one state-space law.

    Its state is ``(xi, w_1, ..., w_delay)`` (then ``tau_prev`` if the law holds it): ``w_1``
    takes the torque the law computes, the others shift by one, and ``w_delay`` is applied;
    the law's own state map sees the applied torque. A law with its own torque limit or
    anti-windup has no such form (its command is not linear in its state).
    """
    if law.sample_time is None:
        raise ParameterError("a computation delay needs a sampled law")
    if law.schedule is not None:
        raise ParameterError("a delayed gain schedule has no state-space form here (its "
                             "pending torques would need the schedule's own blend)")
    if law.torque_limit is not None or np.any(law.split()["W"]):
        raise ParameterError("a delayed law with its own torque limit or anti-windup is not "
                             "linear in its state: it has no state-space form")
    A, B, C, D = law.matrices
    inputs = list(law.inputs)
    if law.feedforward == "rigid":  # the computed torque enters w_1's update: an input
        for s in ("tau1_ff", "tau2_ff"):
            if s not in inputs:
                inputs.append(s)
                B, D = np.hstack((B, np.zeros((B.shape[0], 1)))), np.hstack((D, np.zeros((2, 1))))
            D[:, inputs.index(s)] += np.eye(2)[:, ("tau1_ff", "tau2_ff").index(s)]
    k, nv, nw = A.shape[0], len(inputs), 2 * delay
    d0, b0 = law.constant_terms
    Ad = np.zeros((k + nw, k + nw))
    Ad[:k, :k], Ad[k:k + 2, :k] = A, C
    for j in range(1, delay):  # w_(j+1) <- w_j
        Ad[k + 2 * j:k + 2 * j + 2, k + 2 * j - 2:k + 2 * j] = np.eye(2)
    Bd = np.vstack((B, D, np.zeros((nw - 2, nv))))
    Cd = np.zeros((2, k + nw))
    Cd[:, -2:] = np.eye(2)
    names = list(law.system.state_labels) + [f"tau{i}_delay_{j + 1}" for j in range(delay)
                                             for i in (1, 2)]
    sys = ct.ss(Ad, Bd, Cd, np.zeros((2, nv)), dt=law.sample_time, inputs=inputs,
                outputs=list(TORQUES), states=names)
    rest = np.tile(law.u0, delay)
    return LTIController(
        sys, y0=law.y0, r0=law.r0, u0=law.u0, sensors=law.sensors, pose=law.pose,
        name=f"{law.name}_delayed_{delay}", output_offset=np.zeros(2),
        state_offset=np.concatenate((b0, d0, np.zeros(nw - 2))),
        initial_offset=np.concatenate((law.start_state, rest)),
        initial_map=np.vstack((law.initial_map, np.zeros((nw, len(law.measured))))),
        design_poles=law.design_poles)


def law_of(controller: Controller, model: FlexibleArm | ct.StateSpace | None = None
           ) -> LTIController | None:
    """The one state-space law of a linear controller, or ``None`` (an MPC, a shaper).

    A PD's is :func:`pd_lti`, a :class:`flexctl.Delayed` law's :func:`delayed_lti` of the
    wrapped law's; every other linear kind gives its own through ``lti(arm)``.
    Each view of a law (the loop :func:`flexctl.analyze` closes, the gains file's law
    section, the C code) derives from what this returns.
    """
    if isinstance(controller, PD):
        return pd_lti(controller, model)
    if isinstance(controller, Delayed):
        inner = law_of(controller.controller, model)
        return None if inner is None else delayed_lti(inner, controller.delay)
    own = getattr(controller, "lti", None)
    if not callable(own):
        return None
    return own(model if isinstance(model, FlexibleArm) else None)


def linear_law(model, controller: Controller,
               pose: tuple[float, float] | None = None) -> LinearLaw:
    """The loop view (:class:`~flexctl.design.laws.LinearLaw`) of a controller on a model.

    Parameters
    ----------
    model : FlexibleArm or control.StateSpace
        The arm, or a named linear model, the law is analysed on.
    controller : Controller
        A linear kind (:func:`law_of`), or one with a method ``linear_law(model)`` (an
        MPC: its unconstrained law).
    pose : (float, float), optional
        The pose (phi, beta) in rad a gain schedule is frozen at (at rest there).
    """
    law = law_of(controller, model)
    if law is not None:
        if law.schedule is not None:
            if pose is None:
                raise ParameterError("a scheduled law is analysed frozen at a pose: give "
                                     "pose=(phi, beta)")
            law = law.frozen_at_rest(pose)
        return law.linear_law(model)
    own = getattr(controller, "linear_law", None)
    if callable(own):
        return own(model)
    raise ParameterError(f"no linear model of controller kind {type(controller).__name__!r} "
                         f"for analyze: it has no state-space form (lti) nor a "
                         f"linear_law(model) method")
