"""Robust design: try the synthesis routes, certify each over an uncertainty set, keep the best.

:func:`design_robust` builds candidate output-feedback laws on the measured signals from
several routes (each an :class:`~flexctl.LTIController`, so the winner simulates compiled,
is analysed, saved and exported to C like any other law):

* ``"collocated_pd"``: :func:`~flexctl.design.synthesis.collocated_pd`, the sampled joint
  PD on the motor encoders with a filtered derivative (knobs: bandwidth, derivative filter);
* ``"hinf"``: :func:`~flexctl.design.synthesis.design_hinf`, mixed sensitivity with a
  roll-off weight (knobs: bandwidth, roll-off, ``order``, ``feedforward``; needs slycot,
  ``flexctl[robust]``), plus by default the rigid arm's computed torque along the reference
  (``feedforward="computed"``: on the demo's 1 s quintic beta overshoots by 8.4 % instead
  of the inertia feedforward's 14.6 % on the set of docs/robust_design.md, 4.8 % instead of
  46.8 % on :data:`~flexctl.DEFAULT_UNCERTAINTY`, benchmarks/hinf_feedforward.py
  ``--robust``);
* ``"lqg"``: the discrete LQR with a Kalman filter on the encoders
  (:func:`~flexctl.design_lqg`), as its law on named signals (knobs: the process noise
  ``Qn``, which trades the estimator's bandwidth for its robustness, the regulator's Bryson
  ``torque`` and ``tip_error``, and ``feedforward``); :data:`CERTIFIED_LQG` is the setting
  that certifies on the Table I arm (:func:`certified_lqg`);
* ``"lqg_reduced"``: the same on the rigid motion and ``design_modes`` modes per link
  (:func:`~flexctl.design_lqg_reduced`; knobs: ``design_modes``, ``Qn``, ``ltr``).

The model-based routes design on the arm with at least ``design_damping`` structural
damping (:data:`DESIGN_DAMPING` by default): the law is then certified on the arms of the
set, undamped ones included.

Every candidate is screened by :func:`~flexctl.certify` on the corners of the set; the
ones that pass are ranked by nominal performance (the residual tip RMS after a 1 s quintic
to the design pose, simulated on the nonlinear arm) and the best is certified again on the
full grid (and on a finer mesh when asked). When none passes the screening, the
model-based routes are designed once more at the pose where the closest candidate fails
worst (a law designed where the arm is hardest to control, typically with the elbow
folded, often holds at the easier poses too). When still none passes, the result says so:
the candidate that came closest, its certificate and why every candidate failed. No candidate
is reported as certified that was not.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FlexctlError, ParameterError, SimulationError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize
from ..model.parameters import check_nonnegative, check_positive
from ..sim.comparison import metrics
from ..sim.maneuver import Maneuver
from ..sim.simulation import simulate
from .certify import DEFAULT_UNCERTAINTY, Certificate, Requirements, Uncertainty, certify
from .lqg import LQGController, design_lqg
from .lti import LTIController
from .modal_lqg import design_lqg_reduced
from .sensors import Sensors
from .state_feedback import DESIGN_OUTPUTS, LQRWeights, design_lqr_at_pose
from .synthesis import HINF_FEEDFORWARDS, HinfWeights, collocated_pd, design_hinf

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["ROUTES", "Candidate", "RobustDesign", "design_robust", "default_candidates",
           "certified_lqg", "damped_design_arm", "CERTIFIED_LQG", "LQG_SENSORS"]

#: The synthesis routes :func:`design_robust` knows.
ROUTES = ("collocated_pd", "hinf", "lqg", "lqg_reduced")
#: Structural damping in s the model-based routes assume at least (knob ``design_damping``):
#: synthesis on exactly undamped flexible modes is ill-conditioned (the H-infinity
#: controller of the undamped Table I arm does not even close a stable loop on it).
DESIGN_DAMPING = 1e-4

#: Knobs of the ``"lqg"`` route for an LQG that certifies from the hub encoders at 2 ms:
#: a gentle regulator (Bryson: 0.02 N m of torque, 5 cm of tip error, the other presets of
#: :class:`~flexctl.LQRWeights`), a slow Kalman filter (process noise 3e-5) designed on the
#: arm with :data:`DESIGN_DAMPING`, and the rigid arm's computed torque as feedforward. On
#: the Table I arm at the paper's target: robust over :data:`~flexctl.DEFAULT_UNCERTAINTY`
#: with a worst disk margin of 0.484 (299 points; 0.489 on 8 + 8 elements), against the
#: textbook LQG's (default weights, process noise 1e-3, exact model), which is unstable at
#: most corners of the set. :func:`certified_lqg` builds it.
CERTIFIED_LQG: dict[str, Any] = {"Qn": 3e-5, "torque": 0.02, "tip_error": 0.05,
                                 "feedforward": "rigid", "design_damping": DESIGN_DAMPING}

#: The encoders of the LQG route: 14 bits and 1e-4 rad of noise, as the command line's.
LQG_SENSORS = Sensors(noise_std=1e-4, quantization=2 * np.pi / 2**14, seed=1)


def default_candidates(sample_time: float) -> list[tuple[str, dict[str, Any]]]:
    """The knob settings tried by default: H-infinity, the collocated PD, the LQG.

    Parameters
    ----------
    sample_time : float
        In s: the derivative filters and roll-offs are kept below a fifth of the Nyquist
        frequency.

    Returns
    -------
    list of (route, knobs)
    """
    nyq = 0.5 / sample_time
    out: list[tuple[str, dict[str, Any]]] = []
    for bw in (0.5, 1.0):  # H-infinity, tolerating the hold and one sample of delay
        for fr in (5.0, 20.0):
            if fr < 0.2 * nyq:
                out.append(("hinf", {"bandwidth": bw, "rolloff": fr,
                                     "delay": 1.5 * sample_time,
                                     "design_damping": DESIGN_DAMPING}))
    for bw in (0.5, 1.0):
        for fd in (10.0, 20.0):
            if fd < 0.2 * nyq:
                out.append(("collocated_pd", {"bandwidth": bw, "damping": 0.7,
                                              "derivative_filter": fd}))
    for qn in (1e-3, 0.1, 1.0):
        out.append(("lqg", {"Qn": qn, "design_damping": DESIGN_DAMPING}))
    # the certified LQG; its feedforward follows design_robust's (the computed torque by default)
    out.append(("lqg", {k: v for k, v in CERTIFIED_LQG.items() if k != "feedforward"}))
    for ltr in (None, 1.0):  # rigid motion and two modes per link, with and without LTR
        knobs = {"design_modes": 2, "Qn": 0.1, "design_damping": DESIGN_DAMPING}
        out.append(("lqg_reduced", knobs if ltr is None else {**knobs, "ltr": ltr}))
    return out


def _knob_text(knobs: dict[str, Any]) -> str:
    """``bandwidth=0.5, pose=(1.2, -1)``: numbers with ``g``, poses as pairs."""
    def one(v: Any) -> str:
        if isinstance(v, str):
            return v
        if v is None:
            return "none"
        if isinstance(v, (tuple, list)):
            return "(" + ", ".join(f"{x:g}" for x in v) + ")"
        return f"{v:g}"
    return ", ".join(f"{k}={one(v)}" for k, v in knobs.items())


@dataclass(frozen=True, eq=False)
class Candidate:
    """One design :func:`design_robust` tried.

    Attributes
    ----------
    route : str
        One of :data:`ROUTES`.
    knobs : dict
        Its settings (the H-infinity route's include the ``feedforward`` it was built with).
    controller : LTIController or None
        None when the route could not build it (``error`` says why).
    screening : Certificate or None
        The certificate on the set's corners.
    residual_tip_rms_m : float
        Nominal performance in m (NaN when not simulated: only passing candidates are).
    error : str
    """

    route: str
    knobs: dict[str, Any]
    controller: LTIController | None
    screening: Certificate | None
    residual_tip_rms_m: float = math.nan
    error: str = ""

    @property
    def passed(self) -> bool:
        """True when the screening certificate is ``robust``."""
        return self.screening is not None and self.screening.verdict == "robust"

    @property
    def worst_disk_margin(self) -> float:
        """The least disk margin over the screened points (NaN unless stable at all)."""
        if self.screening is None or self.screening.verdict == "unstable":
            return math.nan
        return float(self.screening.table.disk_margin.min())

    @property
    def unstable_fraction(self) -> float:
        """Share of the screened points where the loop is not stable (1 when not built)."""
        if self.screening is None:
            return 1.0
        return float((~self.screening.table.stable).mean())

    def why(self) -> str:
        """One line: what this candidate missed (or that it passed)."""
        if self.screening is None:
            return self.error or "not built"
        if self.passed:
            return "passed the screening"
        return " ".join(self.screening.failures)


@dataclass(frozen=True, eq=False)
class RobustDesign:
    """Result of :func:`design_robust`.

    Attributes
    ----------
    controller : LTIController or None
        The certified design, or (``certified`` False) the candidate that came closest;
        None when no candidate could be built.
    certified : bool
        True when ``certificate`` (the full grid) is ``robust``.
    route : str
    knobs : dict
    certificate : Certificate or None
        The chosen candidate's certificate on the full grid, on the design mesh.
    mesh_certificate : Certificate or None
        The same on the finer ``mesh`` when one was given (and the design mesh passed).
    candidates : tuple of Candidate
        Everything tried, in order.
    sample_time : float
    requirements : Requirements
    uncertainty : Uncertainty
    elapsed_s : float
    """

    controller: LTIController | None
    certified: bool
    route: str
    knobs: dict[str, Any]
    certificate: Certificate | None
    candidates: tuple[Candidate, ...]
    sample_time: float
    requirements: Requirements
    uncertainty: Uncertainty
    elapsed_s: float = field(default=0.0)
    mesh_certificate: Certificate | None = None

    def to_frame(self) -> pd.DataFrame:
        """One row per candidate: route, knobs, screening verdict, worst disk margin,
        unstable share, nominal residual tip RMS (mm) and why it lost."""
        import pandas as pd

        rows = []
        for c in self.candidates:
            rows.append({"route": c.route,
                         "knobs": _knob_text(c.knobs),
                         "verdict": c.screening.verdict if c.screening is not None else "error",
                         "worst_disk_margin": c.worst_disk_margin,
                         "unstable_share": c.unstable_fraction,
                         "residual_tip_rms_mm": 1e3 * c.residual_tip_rms_m,
                         "why": c.why()})
        return pd.DataFrame(rows)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the chosen design, its certificate, what was tried)."""
        table = self.to_frame()
        table = table.astype(object).where(table.notna(), None)
        return {"certified": self.certified, "route": self.route, "knobs": dict(self.knobs),
                "sample_time": self.sample_time,
                "certificate": None if self.certificate is None else self.certificate.to_dict(),
                "mesh_certificate": None if self.mesh_certificate is None
                else self.mesh_certificate.to_dict(),
                "candidates": table.to_dict(orient="records"), "elapsed_s": self.elapsed_s}

    def __str__(self) -> str:
        knobs = _knob_text(self.knobs)
        n = len(self.candidates)
        if self.controller is None:
            return (f"No candidate could be built at T = {self.sample_time:g} s ({n} tried): "
                    + "; ".join(c.why() for c in self.candidates[:3]))
        if self.certified:
            head = (f"Certified robust: {self.route} ({knobs}) at T = {self.sample_time:g} s, "
                    f"the best-performing of {sum(c.passed for c in self.candidates)} "
                    f"candidate(s) that passed the screening ({n} tried). ")
        else:
            head = (f"NO candidate meets the requirements at T = {self.sample_time:g} s "
                    f"({n} tried); the closest is {self.route} ({knobs}). ")
        text = head + (str(self.certificate) if self.certificate is not None else "")
        if self.mesh_certificate is not None:
            text += " " + str(self.mesh_certificate)
        return text


def damped_design_arm(arm: FlexibleArm, floor: float = DESIGN_DAMPING) -> FlexibleArm:
    """The design model of the model-based routes: ``arm`` with at least ``floor`` s of
    structural damping on each link (``arm`` itself when it has that much)."""
    damp = tuple(max(float(floor), d) for d in arm.params.structural_damping)
    if damp == tuple(arm.params.structural_damping):
        return arm
    return FlexibleArm(arm.params.replace(structural_damping=damp))


def _design_arm(arm: FlexibleArm, knobs: dict[str, Any]) -> tuple[FlexibleArm, dict]:
    """The design model: the arm with at least ``design_damping`` structural damping."""
    k = dict(knobs)
    return damped_design_arm(arm, float(k.pop("design_damping", 0.0))), k


_LQG_KNOBS = ("Qn", "torque", "tip_error", "feedforward")


def _lqg(arm: FlexibleArm, pose, T: float, measured: tuple[str, ...],
         knobs: dict[str, Any], sensors: Sensors | None = None) -> LQGController:
    """The ``"lqg"`` route on the design arm: discrete LQR (Bryson weights with ``torque``
    and ``tip_error`` changed from the presets) and a Kalman filter (``Qn``)."""
    unknown = set(knobs) - set(_LQG_KNOBS)
    if unknown:
        raise ParameterError(f"unknown knob(s) {sorted(unknown)} of the lqg route; known: "
                             f"{', '.join(_LQG_KNOBS)}, design_damping, pose")
    sys = linearize(arm, *pose, outputs=tuple(dict.fromkeys((*DESIGN_OUTPUTS, *measured))))
    presets = LQRWeights()
    weights = LQRWeights(torque=float(knobs.get("torque", presets.torque)),
                         tip_error=knobs.get("tip_error", presets.tip_error))
    lqr = design_lqr_at_pose(sys, weights, sample_time=T)
    if sensors is None:
        sensors = dataclasses.replace(LQG_SENSORS, encoders=tuple(measured))
    return design_lqg(sys, lqr, sensors=sensors, sample_time=T,
                      Qn=float(knobs.get("Qn", 1e-3)),
                      feedforward=knobs.get("feedforward", "none"))


def certified_lqg(arm: FlexibleArm, pose: tuple[float, float] = (0.768, 0.384), *,
                  sample_time: float = 2e-3, sensors: Sensors | None = None,
                  knobs: dict[str, Any] | None = None) -> LQGController:
    """The LQG of :data:`CERTIFIED_LQG`: certified over the default set on the Table I arm.

    A sampled LQR on a Kalman estimate from the hub encoders ``phi`` and ``gamma``,
    designed on ``arm`` with at least :data:`DESIGN_DAMPING` of structural damping, with
    the rigid arm's computed torque as feedforward. The certificate holds for the arm,
    pose and sample time it was measured on; on another, check it with
    :func:`flexctl.certify` (or search with :func:`design_robust`).

    Parameters
    ----------
    arm : FlexibleArm
        The nominal arm (horizontal).
    pose : (float, float)
        Design pose (phi, beta) in rad; the paper's target by default.
    sample_time : float
        In s (2 ms: the rate it is certified at).
    sensors : Sensors, optional
        The encoders (default :data:`LQG_SENSORS`: 14 bits, 1e-4 rad of noise).
    knobs : dict, optional
        Replaces entries of :data:`CERTIFIED_LQG`.

    Returns
    -------
    LQGController

    Examples
    --------
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> lqg = flexctl.certified_lqg(arm)
    >>> lqg.feedforward, lqg.sample_time, flexctl.analyze(arm, lqg).stable
    ('rigid', 0.002, True)
    """
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    check_positive("sample_time", sample_time)
    if knobs is not None and not isinstance(knobs, dict):
        raise ParameterError(f"knobs must be a dict of CERTIFIED_LQG's entries; got "
                             f"{type(knobs).__name__}")
    if sensors is not None and not isinstance(sensors, Sensors):
        raise ParameterError(f"sensors must be a Sensors; got {type(sensors).__name__}")
    k = {**CERTIFIED_LQG, **(knobs or {})}
    pose = k.pop("pose", pose)
    try:
        pose = tuple(float(v) for v in pose)
    except (TypeError, ValueError):
        pose = ()
    if len(pose) != 2 or not all(np.isfinite(pose)):
        raise ParameterError(f"pose must be (phi, beta) in rad; got {pose!r}")
    for name, check in (("Qn", check_positive), ("torque", check_positive),
                        ("design_damping", check_nonnegative)):
        try:
            check(f"knob {name}", k[name])
        except ParameterError:
            raise
        except (TypeError, ValueError) as exc:  # a string or None
            raise ParameterError(f"knob {name} must be a number; got {k[name]!r}") from exc
    design, k = _design_arm(arm, k)
    return _lqg(design, pose, float(sample_time), ("phi", "gamma"), k, sensors)


def _build(arm: FlexibleArm, pose, route: str, knobs: dict[str, Any], T: float,
           measured: tuple[str, ...], torque_limit) -> LTIController:
    arm, knobs = _design_arm(arm, knobs)
    if "pose" in knobs:  # a candidate designed at a pose of its own
        pose = tuple(float(v) for v in knobs.pop("pose"))
    if route == "collocated_pd":
        if tuple(measured) != ("phi", "gamma"):
            raise ParameterError("the collocated PD reads phi and gamma")
        return collocated_pd(arm, pose, sample_time=T, **knobs)
    if route == "hinf":
        k = dict(knobs)
        order = k.pop("order", None)
        ff = k.pop("feedforward", "computed")
        return design_hinf(arm, pose, sample_time=T, measured=measured,
                           weights=HinfWeights(**k), order=order,
                           torque_limit=torque_limit, feedforward=ff).controller
    if route == "lqg":
        return _lqg(arm, pose, T, measured, knobs).lti()
    if route == "lqg_reduced":
        return design_lqg_reduced(arm, pose, sample_time=T, measured=measured, **knobs)
    raise ParameterError(f"unknown route {route!r}; known: {', '.join(ROUTES)}")


def _performance(arm: FlexibleArm, controller, pose, t_final: float = 2.0) -> float:
    """Residual tip RMS in m after the 1 s quintic from rest at (0, 0) to ``pose``."""
    man = Maneuver(start=(0.0, 0.0), end=tuple(pose), duration=1.0, profile="quintic")
    try:
        res = simulate(arm, controller, man, t_final)
    except SimulationError:  # the implicit path can stall where the explicit one runs
        res = simulate(arm, controller, man, t_final, method="RK45")
    value = metrics(res)["residual_tip_rms_m"]
    return value if np.isfinite(value) else math.inf


def _redesign_at_worst_pose(results: list[Candidate], pose) -> list[tuple[str, dict]]:
    """When no candidate passed: the model-based routes again, designed at the pose where the
    closest one fails worst (a law designed where the arm is hardest to control, typically
    the folded elbow, often holds at the easier poses too, while the converse fails)."""
    if any(c.passed for c in results):
        return []
    built = [c for c in results if c.screening is not None and "pose" not in c.knobs]
    if not built:
        return []
    closest = min(built, key=lambda c: (c.unstable_fraction,
                                        -np.nan_to_num(c.worst_disk_margin, nan=-1.0)))
    worst = closest.screening.worst
    row = worst.get("stability") if closest.screening.verdict == "unstable" else None
    if row is None:
        row = next(iter(worst.values()), None)
    if row is None or "phi_rad" not in row:
        return []
    where = (float(row["phi_rad"]), float(row["beta_rad"]))
    if np.allclose(where, pose):
        return []
    return [(c.route, {**c.knobs, "pose": where}) for c in built if c.route != "collocated_pd"]


def design_robust(
    arm: FlexibleArm,
    uncertainty: Uncertainty = DEFAULT_UNCERTAINTY,
    requirements: Requirements | None = None,
    *,
    sample_time: float,
    measured: Sequence[str] = ("phi", "gamma"),
    pose: tuple[float, float] | None = None,
    routes: Sequence[str] | None = None,
    candidates: Sequence[tuple[str, dict[str, Any]]] | None = None,
    mesh: tuple[int, int] | None = None,
    n_per_range: int = 3,
    torque_limit: float | tuple[float, float] | None = None,
    feedforward: str = "computed",
    executor: Executor | None = None,
    progress: Any = None,
) -> RobustDesign:
    """The best-performing certified output-feedback design over ``uncertainty``.

    Parameters
    ----------
    arm : FlexibleArm
        The nominal design arm (its mesh is the design model).
    uncertainty : Uncertainty
        The set every design must be robust over (:data:`~flexctl.DEFAULT_UNCERTAINTY`).
    requirements : Requirements, optional
        Default: a disk margin of 0.3 at the plant input, with the default stability margins.
    sample_time : float
        Sample time of the law in s.
    measured : sequence of str
        The measured signals (two, one per joint).
    pose : (float, float), optional
        (phi, beta) in rad where the candidates are designed; default the first pose of
        the set, or the paper's target.
    routes : sequence of str, optional
        Restrict the default candidates to these routes (:data:`ROUTES`).
    candidates : sequence of (route, knobs), optional
        The settings to try instead of :func:`default_candidates`.
    mesh : (int, int), optional
        Certify the chosen design on this finer mesh as well as on the design mesh.
    n_per_range : int
        Grid values per range of the final certificate (the screening uses the corners).
    torque_limit : float or (float, float), optional
        The law's own output limit in N m (H-infinity route).
    feedforward : {"computed", "rigid", "none"}
        The H-infinity route's reference feedforward (:func:`~flexctl.design_hinf`; a
        candidate's knob ``feedforward`` overrides it): ``"computed"`` (the default), the
        rigid arm's computed torque in N m along the reference (inertia at the reference
        pose, Coriolis and centrifugal terms); ``"rigid"``, the rigid arm's inertia in kg m^2
        at the design pose times the reference accelerations in rad/s^2; ``"none"``. It is
        outside the loop: the certificates do not depend on it, the nominal performance that
        ranks the candidates does. The LQG route has the computed torque alone (its own
        knob ``feedforward="rigid"``, as the LQR names it): its candidates add it unless
        this is ``"none"`` or their knob says otherwise.
    executor : concurrent.futures.Executor, optional
        Runs the certificates' points in parallel.
    progress : callable, optional
        Called with a one-line message before each candidate.

    Returns
    -------
    RobustDesign
        ``certified`` tells whether the requirements are met; when not, the closest
        candidate and every candidate's reason are in it.

    Raises
    ------
    ParameterError
        For arguments of the wrong type or an unknown route.
    """
    t0 = time.perf_counter()
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    if not isinstance(uncertainty, Uncertainty):
        raise ParameterError(f"uncertainty must be an Uncertainty; got "
                             f"{type(uncertainty).__name__}")
    req = Requirements(disk_margin=0.3) if requirements is None else requirements
    if not isinstance(req, Requirements):
        raise ParameterError(f"requirements must be a Requirements; got {type(req).__name__}")
    T = check_positive("sample_time", sample_time)
    if feedforward not in HINF_FEEDFORWARDS:
        raise ParameterError(f"feedforward must be one of {HINF_FEEDFORWARDS}; got "
                             f"{feedforward!r}")
    measured = tuple(measured)
    if pose is None:
        pose = uncertainty.poses[0] if uncertainty.poses is not None else (0.768, 0.384)
    pose = tuple(float(p) for p in pose)
    tried = list(default_candidates(T) if candidates is None else candidates)
    if routes is not None:
        unknown = set(routes) - set(ROUTES)
        if unknown:
            raise ParameterError(f"unknown route(s) {sorted(unknown)}; known: "
                                 f"{', '.join(ROUTES)}")
        tried = [c for c in tried if c[0] in routes]
    if not tried:
        raise ParameterError("no candidate to try (routes and candidates leave none)")
    for route, knobs in tried:
        if route not in ROUTES or not isinstance(knobs, dict):
            raise ParameterError(f"each candidate must be (route, knobs dict) with route in "
                                 f"{ROUTES}; got {(route, knobs)!r}")

    results: list[Candidate] = []

    def screen_all(settings) -> None:
        for route, knobs in settings:
            if route == "hinf":  # the feedforward is one of its knobs: a candidate's own wins
                knobs = {**knobs, "feedforward": knobs.get("feedforward", feedforward)}
            elif route == "lqg":  # the LQG has the computed torque (its "rigid") or nothing
                knobs = {**knobs, "feedforward": knobs.get(
                    "feedforward", "none" if feedforward == "none" else "rigid")}
            if progress is not None:
                progress(f"{route} {_knob_text(knobs)}")
            try:
                ctrl = _build(arm, pose, route, knobs, T, measured, torque_limit)
            except (FlexctlError, np.linalg.LinAlgError, ValueError) as exc:
                results.append(Candidate(route, dict(knobs), None, None, error=str(exc)))
                continue
            screen = certify(arm, ctrl, uncertainty, req, n_per_range=2, refine=False,
                             executor=executor)
            perf = math.nan
            if screen.verdict == "robust":
                perf = _performance(arm, ctrl, pose)
            results.append(Candidate(route, dict(knobs), ctrl, screen, perf))

    screen_all(tried)
    again = _redesign_at_worst_pose(results, pose) if candidates is None else []
    if again:
        screen_all(again)

    passing = sorted((c for c in results if c.passed), key=lambda c: c.residual_tip_rms_m)
    chosen, cert, certified = None, None, False
    fine = None
    for c in passing:  # the best performer that also holds on the full grid (and mesh)
        cert = certify(arm, c.controller, uncertainty, req, n_per_range=n_per_range,
                       executor=executor)
        fine = None
        if cert.verdict == "robust" and mesh is not None:
            fine = certify(arm, c.controller, uncertainty, req, n_per_range=n_per_range,
                           mesh=mesh, executor=executor)
        if cert.verdict == "robust" and (fine is None or fine.verdict == "robust"):
            chosen, certified = c, True
            break
    if chosen is None:
        built = [c for c in results if c.screening is not None]
        if built:  # closest: fewest unstable points, then the largest worst margin
            chosen = min(built, key=lambda c: (c.unstable_fraction,
                                               -np.nan_to_num(c.worst_disk_margin, nan=-1.0)))
            cert = certify(arm, chosen.controller, uncertainty, req, n_per_range=n_per_range,
                           executor=executor)
    if chosen is None:
        return RobustDesign(None, False, "", {}, None, tuple(results), T, req, uncertainty,
                            time.perf_counter() - t0)
    return RobustDesign(chosen.controller, certified, chosen.route, dict(chosen.knobs), cert,
                        tuple(results), T, req, uncertainty, time.perf_counter() - t0,
                        mesh_certificate=fine)

