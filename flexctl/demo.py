"""The main job: the paper's maneuver with its PD, then PD, tuned PD, LQR, LQG and H-inf compared.

:func:`reference_designs` builds the controllers the project uses as a baseline
comparison, :func:`robust_design` the certified output-feedback law that replaces the
LQG as the one to take to hardware, and :func:`run_demo` runs everything the
``flexctl demo`` command promises, writing figures, the table, the gains and their
certificates into a folder.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .design.analysis import analyze
from .design.certify import DEFAULT_UNCERTAINTY, Certificate, Requirements, certify
from .design.lqg import design_lqg
from .design.lqr import DESIGN_OUTPUTS, design_lqr
from .design.lti import LTIController
from .design.pd import tune_pd
from .design.robust import certified_lqg
from .design.sensors import Sensors
from .design.synthesis import HinfWeights, design_hinf
from .errors import DesignError, ParameterError
from .io.files import atomic_write_text, check_output_folder, strict_json_dumps
from .io.gains import save_gains
from .model.arm import FlexibleArm
from .model.linearization import linearize
from .paper import (
    PAPER_END,
    PAPER_PD_OMEGA_HZ,
    paper_maneuver,
    paper_pd,
    run_paper_maneuver,
    summarize,
)
from .sim.comparison import Comparison, compare
from .sim.controllers import Controller
from .sim.maneuver import Maneuver

__all__ = ["reference_designs", "robust_design", "run_demo", "DemoResult", "DEMO_SENSORS",
           "DEMO_SAMPLE_TIME", "ROBUST_POSE", "ROBUST_WEIGHTS", "DEMO_REQUIREMENTS",
           "LARGE_START", "LARGE_END", "large_maneuver", "shaping_designs", "shaping_comparison"]

#: Hub encoders of the demo's LQG: 14-bit encoders with 1e-4 rad of noise.
DEMO_SENSORS = Sensors(noise_std=1e-4, quantization=2 * np.pi / 2**14, seed=1)
#: Sample time of the demo's digital LQG, in s (500 Hz).
DEMO_SAMPLE_TIME = 2e-3
#: Where the demo's H-infinity law is synthesised: theta2 = -0.9 rad, between the paper's
#: target and the folded pose (1.2, -1) of :data:`~flexctl.DEFAULT_UNCERTAINTY`. Designed at
#: the paper's target, the same weights keep a disk margin of only 0.19 at the folded pose
#: with one sample of delay (0.03 with the roll-off at 5 Hz); designed at the folded pose,
#: 0.87 over the whole set but 0.63 mm of residual tip RMS on the paper's maneuver; designed
#: here, 0.45 and 0.45 mm (the set's grid of three values per range; these tip RMS values with
#: the inertia feedforward, ``feedforward="rigid"``: with the computed torque the demo adds,
#: 0.42 mm here, benchmarks/hinf_feedforward.py).
ROBUST_POSE = (0.3, -0.6)
#: Weights of the demo's H-infinity law: 0.5 Hz bandwidth, roll-off from 3 Hz, tolerance
#: of 3 ms of delay (the hold's half sample and one sample of computation).
ROBUST_WEIGHTS = HinfWeights(bandwidth=0.5, rolloff=3.0, delay=3e-3)
#: What the demo certifies its output-feedback laws against (over DEFAULT_UNCERTAINTY).
DEMO_REQUIREMENTS = Requirements(disk_margin=0.3)
#: Structural damping (s) of the model the H-infinity law is synthesised on (the law is
#: certified on the set's arms; see :data:`flexctl.design.robust.DESIGN_DAMPING`).
_DESIGN_DAMPING = 1e-4


def reference_designs(
    arm: FlexibleArm,
    *,
    pose: tuple[float, float] = PAPER_END,
    sample_time: float = DEMO_SAMPLE_TIME,
    sensors: Sensors = DEMO_SENSORS,
    lqg: str = "certified",
) -> dict[str, Controller]:
    """The baseline designs: the paper's PD, a tuned PD, an LQR and an LQG.

    * ``PD``: :func:`flexctl.paper.paper_pd` (2 Hz, damping ratio 0.7 per rigid joint).
    * ``PD tuned``: :func:`flexctl.tune_pd` at ``pose`` with the same 2 Hz bandwidth as a
      floor (or the first joints-locked mode, if the arm is slower than that): the rigid
      spec that maximises the smallest closed-loop damping ratio of the flexible linear
      model (the damping ratio comes out near 1).
    * ``LQR``: :func:`flexctl.design_lqr` with its default weights on the linear model
      at ``pose``, full state feedback, rigid-body computed-torque feedforward.
    * ``LQG``: a discrete LQR at ``sample_time`` with a steady-state Kalman estimator
      reading only the encoders ``phi`` and ``gamma`` (``sensors``). ``lqg="certified"``
      (default): :func:`flexctl.certified_lqg`, a gentle regulator and a slow filter on the
      arm with 1e-4 s of structural damping, plus the rigid arm's computed torque, robust
      over :data:`~flexctl.DEFAULT_UNCERTAINTY` on the Table I arm at 2 ms;
      ``lqg="textbook"``: the LQR's default weights and process noise 1e-3 on the exact
      model, which rests on an exact model of the aliased 321/325 Hz modes and is unstable
      at most points of that set (a one-sample delay, structural damping, another payload).

    The linear designs see the arm without its Coulomb friction (if it has any):
    linearised at rest, the smoothed friction is a viscous damper of slope
    ``coulomb_friction / friction_velocity``, valid only below ``friction_velocity``;
    a law or an estimator that counts on that damping loses it as soon as the
    joints move (on the Quanser-like example arm the LQG then diverges). Friction
    stays in the plant the designs are simulated on.

    Parameters
    ----------
    arm : FlexibleArm
    pose : (float, float)
        Design pose (phi, beta) in rad; the paper's target by default.
    sample_time : float
        Sample time of the LQG in s.
    sensors : Sensors
        Encoder noise and quantisation of the LQG.
    lqg : {"certified", "textbook"}
        Which LQG (see above).
    """
    if lqg not in ("certified", "textbook"):
        raise ParameterError(f"lqg must be 'certified' or 'textbook'; got {lqg!r}")
    design_arm = arm
    if any(arm.params.coulomb_friction):
        design_arm = FlexibleArm(arm.params.replace(coulomb_friction=(0.0, 0.0)))
    sys = linearize(design_arm, *pose, outputs=DESIGN_OUTPUTS + ("gamma",))
    lqr = design_lqr(sys).controller(feedforward="rigid")
    if lqg == "certified":
        lqg_design = certified_lqg(design_arm, pose, sample_time=sample_time, sensors=sensors)
    else:
        dlqr = design_lqr(sys, sample_time=sample_time)
        lqg_design = design_lqg(sys, dlqr.K, sensors=sensors, sample_time=sample_time,
                                Qn=1e-3)
    pd = paper_pd(arm)
    # the same 2 Hz floor as the paper's PD, lowered to the first joints-locked mode of an arm
    # slower than the paper's (3.0 Hz there), where tune_pd searches up to twice that mode
    f_lock = float(arm.natural_frequencies(*pose, joints="locked")[0])
    tuned = tune_pd(design_arm, pose=pose,
                    omega_min=2 * np.pi * min(PAPER_PD_OMEGA_HZ, f_lock)).pd
    return {"PD": pd, "PD tuned": tuned, "LQR": lqr, "LQG": lqg_design}


def robust_design(arm: FlexibleArm, *, sample_time: float = DEMO_SAMPLE_TIME,
                  feedforward: str = "computed") -> LTIController:
    """The demo's certified output-feedback law: H-infinity from the hub encoders.

    :func:`flexctl.design_hinf` on the encoders ``phi`` and ``gamma`` at
    :data:`ROBUST_POSE` with :data:`ROBUST_WEIGHTS`, synthesised on the sampled plant at
    ``sample_time`` on the arm with a structural damping of at least 1e-4 s (the weights of
    :func:`flexctl.design_robust`'s first H-infinity candidate, with the roll-off lowered
    from 5 to 3 Hz). :func:`run_demo` certifies the law it gets, on whatever arm it is
    given: the settings are the Table I arm's.

    Parameters
    ----------
    arm : FlexibleArm
    sample_time : float
        In s.
    feedforward : {"computed", "rigid", "none"}
        :func:`flexctl.design_hinf`'s: by default the rigid arm's computed torque along the
        reference (pose-dependent inertia, Coriolis and centrifugal terms, the LQR's
        feedforward); ``"rigid"`` its inertia at :data:`ROBUST_POSE` alone.

    Raises
    ------
    DesignError
        Without slycot (``pip install 'flexctl[robust]'``), or when the synthesis fails.
    """
    damp = tuple(max(_DESIGN_DAMPING, d) for d in arm.params.structural_damping)
    design_arm = FlexibleArm(arm.params.replace(structural_damping=damp,
                                                coulomb_friction=(0.0, 0.0)))
    return design_hinf(design_arm, ROBUST_POSE, sample_time=sample_time,
                       measured=("phi", "gamma"), weights=ROBUST_WEIGHTS,
                       feedforward=feedforward).controller


@dataclass(frozen=True, eq=False)
class DemoResult:
    """What :func:`run_demo` made: the comparison and the files it wrote.

    ``paper_warnings`` are the paper maneuver's :attr:`SimulationResult.warnings`
    (its step bends link 1 beyond the small-deflection range). ``certificates`` holds the
    output-feedback laws' :func:`flexctl.certify` verdicts over the corners of
    :data:`~flexctl.DEFAULT_UNCERTAINTY`; ``notes`` what the demo left out and why (the
    H-infinity law without slycot).
    """

    comparison: Comparison
    paper_summary: Any
    files: dict[str, Path] = field(default_factory=dict)
    #: :func:`flexctl.analyze` of each design at the design pose (the verdict in its file)
    stability: dict[str, Any] = field(default_factory=dict)
    paper_warnings: tuple[str, ...] = ()
    certificates: dict[str, Certificate] = field(default_factory=dict)
    notes: tuple[str, ...] = ()


#: Files the demo writes whatever its designs are called (the gains files add one each).
OUTPUT_NAMES = ("fig3_tip_vibrations.png", "fig4_joint_angles.png", "arm_shapes.png",
                "comparison.png", "comparison.csv", "summary.json", "gains_pd.json",
                "gains_pd_tuned.json", "gains_lqr.json", "gains_lqg.json", "gains_hinf.json")


def run_demo(
    out: str | os.PathLike = "flexctl-out",
    *,
    arm: FlexibleArm | None = None,
    t_final: float = 2.0,
    progress: Callable[[str], None] | None = None,
) -> DemoResult:
    """Run the demo on the paper's arm and write its outputs into ``out``.

    1. The paper's maneuver (step references, 1.5 s) with the reference PD:
       Figures 3 and 4 of the paper and the deformed arm.
    2. :func:`reference_designs` at the paper's target pose.
    3. :func:`robust_design` (with slycot), and the LQG and it certified over the corners of
       :data:`~flexctl.DEFAULT_UNCERTAINTY` (payload, damping, EI, delay, five poses)
       against :data:`DEMO_REQUIREMENTS`: the LQG is not robust there, the H-infinity law is
       (``flexctl certify`` checks the full grid).
    4. All of them on the nonlinear plant, on the paper's maneuver as a 1 s quintic
       rest-to-rest motion simulated for ``t_final`` s.

    Files: ``fig3_tip_vibrations.png``, ``fig4_joint_angles.png``,
    ``arm_shapes.png``, ``comparison.png``, ``comparison.csv``,
    ``gains_pd.json``, ``gains_pd_tuned.json``, ``gains_lqr.json``, ``gains_lqg.json``,
    ``gains_hinf.json`` (with slycot; these two carry their certificates),
    ``summary.json``.

    Parameters
    ----------
    out : path
        Output folder (created if missing).
    arm : FlexibleArm, optional
        The Table I arm (4 elements per link) by default.
    t_final : float
        Length of the comparison runs in s.
    progress : callable, optional
        Called with a short message before each step.
    """
    from . import plots

    say = progress or (lambda msg: None)
    arm = FlexibleArm() if arm is None else arm
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"cannot write into {out}: it is a file, not a folder")
    check_output_folder(out, OUTPUT_NAMES, what="output folder")  # before any work
    files: dict[str, Path] = {}

    # compute everything first: a failing design leaves no partial set of files behind
    say("simulating the paper's maneuver with the reference PD")
    res = run_paper_maneuver(arm)
    summary = summarize(res)
    say("tuning a PD and designing LQR and LQG at the target pose")
    designs = reference_designs(arm)
    notes: list[str] = []
    say("designing the H-infinity law on the hub encoders")
    try:
        designs["H-inf"] = robust_design(arm)
    except DesignError as exc:
        notes.append(f"no H-inf design: {exc}")
        say(f"  {notes[-1]}")
    certificates = {}
    for name in ("LQG", "H-inf"):
        if name in designs:
            say(f"certifying the {name} over the corners of the default uncertainty set")
            certificates[name] = certify(arm, designs[name], DEFAULT_UNCERTAINTY,
                                         DEMO_REQUIREMENTS, n_per_range=2, refine=False)
            say(f"  {name}: {certificates[name].verdict}")
    stability = {name: analyze(arm, ctrl, PAPER_END) for name, ctrl in designs.items()}
    low = min(DEFAULT_UNCERTAINTY.values(2)["structural_damping"])
    for name, cert in certificates.items():
        if (cert.verdict == "robust" and not stability[name].stable
                and max(arm.params.structural_damping) < low):
            notes.append(f"the {name} law is certified over structural damping from {low:g} s; "
                         f"on this arm, which has "
                         f"{max(arm.params.structural_damping):g} s, it is not stable "
                         f"({stability[name].verdict.split(': ', 1)[-1].split(';')[0]}): "
                         "a mode the law barely acts on takes the sign of the law's phase lag "
                         "there as its damping, and only the arm's own damping outweighs it")
    design_op = linearize(arm, *PAPER_END, outputs=("phi",)).operating_point  # the PDs' pose
    for name, loop in stability.items():
        say(f"  {name}: {loop.verdict}")
    say("comparing them on the nonlinear plant")
    cmp = compare(arm, designs, paper_maneuver("quintic", duration=1.0), t_final,
                  progress=lambda msg: say(f"  {msg}"))

    say(f"writing into {out}")
    out.mkdir(parents=True, exist_ok=True)
    for name, make in (
        ("fig3_tip_vibrations", lambda: plots.plot_deflections(res)),
        ("fig4_joint_angles", lambda: plots.plot_joint_angles(res)),
        ("arm_shapes", lambda: plots.plot_arm_shapes(
            res, [0.0, 0.05, 0.15, 0.3, 0.6, res.t[-1]], exaggeration=2.0)),
        ("comparison", cmp.figure),
    ):
        files[name] = out / f"{name}.png"
        plots.save_figure(make(), files[name])
    files["table"] = out / "comparison.csv"
    atomic_write_text(files["table"], cmp.to_csv())
    for name, ctrl in designs.items():
        key = "gains_" + name.lower().replace(" ", "_").replace("-", "")
        files[key] = out / f"{key}.json"
        # the file's stability section is flexctl.analyze's verdict at the design pose
        save_gains(files[key], ctrl, arm=arm,
                   operating_point=None if getattr(ctrl, "operating_point", None) is not None
                   or hasattr(ctrl, "observer") or isinstance(ctrl, LTIController)
                   else design_op, certificate=certificates.get(name))
    files["summary"] = out / "summary.json"
    cmp_doc = cmp.to_dict()
    doc = {
        "paper_maneuver": summary.to_dict(),
        "warnings": {"paper maneuver": list(res.warnings),
                     **{k: list(r.warnings) for k, r in cmp.results.items()}},
        "comparison": cmp_doc["table"],
        "certificates": {k: c.to_dict() for k, c in certificates.items()},
        "notes": notes,
        "metric_definitions": cmp_doc["definitions"],
        "files": {k: str(v) for k, v in files.items() if k != "summary"},
    }
    atomic_write_text(files["summary"], strict_json_dumps(doc, indent=2) + "\n")
    return DemoResult(comparison=cmp, paper_summary=summary, files=files, stability=stability,
                      paper_warnings=res.warnings, certificates=certificates,
                      notes=tuple(notes))


# ------------------------------------------- shaping and scheduling comparison
#: Start and end poses (phi, beta) in rad of the large maneuver: joint 2 from 0 to 2.5 rad.
LARGE_START = (0.0, 0.0)
LARGE_END = (0.0, 2.5)


def large_maneuver(duration: float = 1.0, *, back: bool = False) -> Maneuver:
    """The large quintic maneuver: joint 2 from 0 to 2.5 rad (``back``: from 2.5 to 0)."""
    start, end = (LARGE_END, LARGE_START) if back else (LARGE_START, LARGE_END)
    return Maneuver(start=start, end=end, duration=duration, profile="quintic")


def shaping_designs(
    arm: FlexibleArm,
    maneuver: Maneuver | None = None,
    *,
    grid: int = 6,
    kind: str = "zvd",
    n_poses: int = 7,
    max_damping: float | None = None,
) -> tuple[dict[str, Controller], dict[str, Maneuver], dict[str, Any]]:
    """PD, PD + shaper, fixed LQR, scheduled LQR, scheduled LQR + shaper for a maneuver.

    * ``PD``: :func:`flexctl.paper.paper_pd`.
    * ``PD + ZVD`` (or the ``kind`` chosen): the shaper robust over the poses the
      maneuver crosses (:func:`flexctl.robust_shaper`) for the PD's lowest
      closed-loop mode that rings (damping ratio below ``max_damping``, by default
      :data:`flexctl.design.shaping.RINGING_DAMPING`, in its reference-to-tip response).
    * ``LQR``: the default-weight LQR designed at the maneuver's start pose.
    * ``LQR scheduled``: the same weights on ``grid`` joint-2 angles spanning
      the maneuver (:func:`flexctl.design_lqr` with ``schedule``).
    * ``LQR scheduled + ZVD``: that controller with a robust shaper for its own
      lowest closed-loop mode that rings by the same rule; where none does (the LQR damps
      the modes its reference excites), the shaper is the identity and the maneuver the
      unshaped one.

    Returns
    -------
    controllers : dict of str to Controller
    maneuvers : dict of str to Maneuver
        The shaped maneuvers of the shaped designs (for :func:`flexctl.compare`).
    shapers : dict of str to Shaper
    """
    from .design.shaping import RINGING_DAMPING, robust_shaper

    max_damping = RINGING_DAMPING if max_damping is None else max_damping
    maneuver = large_maneuver() if maneuver is None else maneuver
    th0 = maneuver.start[1] - maneuver.start[0]
    th1 = maneuver.end[1] - maneuver.end[0]
    if th0 == th1:
        raise ParameterError("the maneuver must move joint 2 for a schedule over its poses")
    pd = paper_pd(arm)
    fixed = design_lqr(arm, pose=maneuver.start).controller()
    sched = design_lqr(arm, schedule=np.linspace(min(th0, th1), max(th0, th1), grid))
    lqr_s = sched.controller()
    label = kind.upper()
    # where nothing rings robust_shaper warns and returns the identity: the row is then the
    # unshaped move
    shapers = {
        f"PD + {label}": robust_shaper(arm, maneuver, kind=kind, controller=pd,
                                       max_damping=max_damping, n_poses=n_poses),
        f"LQR scheduled + {label}": robust_shaper(arm, maneuver, kind=kind, controller=lqr_s,
                                                  max_damping=max_damping, n_poses=n_poses),
    }
    controllers = {"PD": pd, f"PD + {label}": pd, "LQR": fixed, "LQR scheduled": lqr_s,
                   f"LQR scheduled + {label}": lqr_s}
    maneuvers = {name: s.shape(maneuver) for name, s in shapers.items()}
    return controllers, maneuvers, shapers


def shaping_comparison(
    arm: FlexibleArm | None = None,
    maneuver: Maneuver | None = None,
    *,
    settle: float = 1.5,
    dt_out: float = 2e-3,
    grid: int = 6,
    kind: str = "zvd",
    progress: Callable[[str], None] | None = None,
) -> Comparison:
    """:func:`shaping_designs` compared on the nonlinear arm with :func:`flexctl.compare`.

    Every run lasts until ``settle`` s (at least the residual window, 1 s) after
    the latest (shaped) move ends. The metrics of a shaped design are taken
    against its own shaped maneuver; the table adds ``shaper_delay_s`` (what the
    shaper adds to the move) and ``move_time_s``, the time from the start of
    the move until the tip settles (the end of the design's own reference,
    less the start, plus its ``settling_time_s``), which includes the delay.
    """
    import dataclasses

    from .sim.comparison import RESIDUAL_WINDOW

    arm = FlexibleArm() if arm is None else arm
    maneuver = large_maneuver() if maneuver is None else maneuver
    controllers, maneuvers, _ = shaping_designs(arm, maneuver, grid=grid, kind=kind)
    t_final = max(m.t_end for m in maneuvers.values()) + max(settle, RESIDUAL_WINDOW)
    cmp = compare(arm, controllers, maneuver, t_final, dt_out, maneuvers=maneuvers,
                  progress=progress)
    table = cmp.table.copy()
    own = {name: r.maneuver for name, r in cmp.results.items()}
    table.insert(0, "shaper_delay_s", [own[n].t_end - maneuver.t_end for n in table.index])
    table.insert(1, "move_time_s", [own[n].t_end - maneuver.t_start for n in table.index]
                 + table["settling_time_s"])
    return dataclasses.replace(cmp, table=table)
