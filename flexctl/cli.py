"""The ``flexctl`` command line: demo, simulate, design, compare, modes, export-c, calibrate.

Every command takes ``--help``. Errors in the input (unknown option,
unreadable or invalid file, impossible parameter) print one line on stderr
and return a non-zero exit code; nothing is left half-written.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import __version__
from .errors import FlexctlError, FlexctlWarning, ParameterError, one_line
from .io.files import (
    atomic_write_text,
    check_output_folder,
    check_writable,
    load_arm_parameters,
    load_table,
    strict_json_dumps,
)
from .model.parameters import ArmParameters, check_positive
from .sim.controllers import PD, Controller
from .sim.maneuver import MAX_ANGLE, PROFILES, Maneuver

if TYPE_CHECKING:  # pragma: no cover - the model (scipy) loads when a command needs it
    from .model.arm import FlexibleArm

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_ERROR, EXIT_USAGE = 0, 1, 2
#: Exit code when the reader of stdout went away (``| head``): 128 + SIGPIPE, as a shell
#: reports ``cat`` killed by the signal; nothing is printed.
EXIT_PIPE = 141
#: Exit code of ``certify`` and ``design robust`` when the requirements are not met, and of
#: ``calibrate`` when the fit does not explain its data.
EXIT_NOT_MET = 3
#: Shaper kinds of ``design shaper --kind`` (flexctl.design.shaping.KINDS, not imported
#: here so that ``--help`` stays fast).
SHAPER_KINDS = ("zv", "zvd", "zvdd", "ei")
#: Most joint-2 angles `modes --sweep` computes (each is an eigenproblem of the arm).
MAX_SWEEP = 10_000
#: Most grid angles of `design lqr --schedule` (one per degree; each is an LQR design).
MAX_SCHEDULE = 360
#: Elements of both links together beyond which a command asks for --force: the linear
#: algebra of a design grows as the cube of the states (4 per element and link, plus 4).
ELEMENTS_GUARD = 64
#: (states, seconds) of one sampled LQR design measured on a 2-core machine (32 + 32
#: elements): the reference of the time estimate beyond ELEMENTS_GUARD.
_DESIGN_TIME = (132, 12.0)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr (exit code 2)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def _pair(text: str) -> tuple[float, float]:
    """Two numbers 'A,B' (a leading minus needs the form --option=-1,2)."""
    parts = text.replace(",", " ").split()
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected two numbers 'A,B'; got {text!r}")
    try:
        return float(parts[0]), float(parts[1])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected two numbers 'A,B'; got {text!r}") from exc


#: Largest |phi|, |beta| in rad of a pose option (as of a maneuver's angles).
MAX_POSE = MAX_ANGLE
#: Shortest cubic or quintic move in s (the model's fastest mode is far slower).
MIN_DURATION = 1e-6


def _pose(text: str) -> tuple[float, float]:
    """A pose 'PHI,BETA' in rad: finite and within +-MAX_POSE."""
    phi, beta = _pair(text)
    if not (abs(phi) <= MAX_POSE and abs(beta) <= MAX_POSE):  # NaN fails too
        raise argparse.ArgumentTypeError(f"a pose is two angles within +-{MAX_POSE:g} rad; "
                                         f"got {text!r}")
    return phi, beta


def _elements(text: str) -> tuple[int, int]:
    parts = text.replace(",", " ").split()
    try:
        vals = [int(p) for p in parts]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected an integer or 'N,M'; got {text!r}") from exc
    if len(vals) == 1:
        vals *= 2
    if len(vals) != 2:
        raise argparse.ArgumentTypeError(f"expected an integer or 'N,M'; got {text!r}")
    return vals[0], vals[1]


def _arm_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arm", metavar="FILE", type=Path,
                   help="arm parameters as JSON or TOML (default: the paper's Table I)")
    p.add_argument("--elements", metavar="N[,M]", type=_elements,
                   help="elements per link (overrides the arm file)")
    p.add_argument("--force", action="store_true",
                   help=f"run even with more than {ELEMENTS_GUARD} elements in all (slow)")


#: Pose (phi, beta) in rad at which ``design`` and ``modes`` work by default: the
#: paper's target, where the designs regulate.
DEFAULT_POSE = (0.768, 0.384)


def _maneuver_args(p: argparse.ArgumentParser, *, profile: str = "step",
                   t_final: float = 1.5) -> None:
    note = ", as in the paper" if profile == "step" else ""
    p.add_argument("--start", type=_pair, default=(0.0, 0.0), metavar="PHI,BETA",
                   help="start pose in rad (default 0,0)")
    p.add_argument("--end", type=_pair, default=DEFAULT_POSE, metavar="PHI,BETA",
                   help="target pose in rad (default: the paper's 0.768,0.384)")
    p.add_argument("--profile", choices=PROFILES, default=profile,
                   help=f"reference profile (default: {profile}{note})")
    p.add_argument("--duration", type=float,
                   help="duration of a cubic or quintic profile in s (default 1.0)")
    p.add_argument("--t-final", type=float, default=t_final,
                   help=f"simulated time in s (default {t_final:g})")
    p.add_argument("--dt-out", type=float, default=1e-3, help="output spacing in s (default 1e-3)")


def _sim_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--torque-limit", type=_pair, metavar="T1,T2", help="torque limits in N m")
    p.add_argument("--modes", type=int, metavar="K",
                   help="keep K clamped modes per link (faster; removes higher modes)")


def _json_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true",
                   help="print machine-readable JSON on stdout instead of text")


def load_arm(args: argparse.Namespace, default: ArmParameters | None = None) -> FlexibleArm:
    """The arm of ``--arm`` / ``--elements``; else ``default`` (else the paper's arm)."""
    from .model.arm import FlexibleArm

    if args.arm is not None:
        params = load_arm_parameters(args.arm)
    else:
        params = default if default is not None else ArmParameters()
    if getattr(args, "elements", None) is not None:
        params = params.replace(n_elements=args.elements)
    _check_size(params, getattr(args, "force", False))
    return FlexibleArm(params)


def _check_size(params: ArmParameters, force: bool) -> None:
    """Refuse, unless forced, an arm whose design would take minutes: say how long."""
    n1, n2 = params.n_elements
    if n1 + n2 <= ELEMENTS_GUARD or force:
        return
    states = 4 * (n1 + n2) + 4
    ref_states, ref_s = _DESIGN_TIME
    seconds = ref_s * (states / ref_states) ** 3
    took = f"{seconds / 60:.0f} min" if seconds < 7200 else f"{seconds / 3600:.0f} h"
    raise ParameterError(f"n_elements {n1} + {n2} ({states} states) exceeds {ELEMENTS_GUARD} "
                         f"elements in all: one linear design would take about {took} (the time "
                         f"grows as the cube of the states; {ref_s:g} s at {ref_states}), a "
                         f"simulation longer; --force runs it anyway")


def maneuver_from(args: argparse.Namespace) -> Maneuver:
    if args.profile == "step":
        if args.duration is not None:
            raise ParameterError("--duration applies to the cubic and quintic profiles, not to "
                                 "a step")
        duration = 0.0
    else:
        duration = 1.0 if args.duration is None else args.duration
        if 0 < duration < MIN_DURATION:  # (NaN, inf, <= 0: the maneuver's own message)
            raise ParameterError(f"--duration must be at least {MIN_DURATION:g} s; got "
                                 f"{duration:g}")
    return Maneuver(start=args.start, end=args.end, duration=duration, profile=args.profile)


def _emit(args: argparse.Namespace, data: dict[str, Any], text: str) -> None:
    if args.json:
        print(strict_json_dumps(data, indent=2, default=_jsonable))
    else:
        print(text)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# ------------------------------------------------------------------ commands
def _arm_mismatch(design: ArmParameters, arm: ArmParameters) -> str:
    """``"name design (arm: value), ..."`` for every parameter in which two arms differ."""
    mine, theirs = arm.to_dict(), design.to_dict()
    return ", ".join(f"{k} {theirs[k]} (arm: {mine[k]})" for k in mine if mine[k] != theirs[k])


def _load_gains(paths: Sequence[Path], args: argparse.Namespace):
    """The arm and the controllers of gains files.

    Without ``--arm`` / ``--elements`` the arm is the one the files were designed
    for; every file must be for the same arm, unless ``--on-arm`` asks to run the
    designs on the given one (:func:`_on_arm`).
    """
    from .io.gains import load_gains

    files = [(path, load_gains(path)) for path in paths]
    # the certificates the files carry, for the report (stored, not re-checked)
    args.certificates = {path: gf.certificate for path, gf in files
                         if gf.certificate is not None}
    stored = [gf.params for _, gf in files if gf.params is not None]
    arm = load_arm(args, default=stored[0] if stored else None)
    on_arm = getattr(args, "on_arm", False)
    ctrls = []
    for path, gf in files:
        ctrl = gf.controller
        if gf.params is not None and gf.params != arm.params:
            diff = _arm_mismatch(gf.params, arm.params)
            if not on_arm:
                raise ParameterError(f"gains file {path} is for another arm: {diff}; add "
                                     "--on-arm to run its design on this arm")
            ctrl = _on_arm(ctrl, arm, path, gf.params)
            print(f"flexctl: running the design of {path} on another arm: {diff}",
                  file=sys.stderr)
            args.design_arm_mismatch = diff
        ctrls.append(ctrl)
    return arm, ctrls


def _on_arm(ctrl: Controller, arm: FlexibleArm, path: Path, design: ArmParameters):
    """The controller of gains file ``path`` (designed for ``design``) to run on ``arm``.

    A PD runs on any arm; an output-feedback law through its ``on_arm(arm)``; a
    full-state law only on an arm with the same states (node counts and tip slopes).
    """
    from .model.arm import FlexibleArm

    own = getattr(ctrl, "on_arm", None)
    if isinstance(ctrl, PD):
        return ctrl
    if callable(own):
        return own(arm)
    states = FlexibleArm(design).state_names
    if tuple(arm.state_names) != tuple(states):
        slopes = [s for s in ("s1", "s2") if s in states]
        same = (f"--elements {design.n_elements[0]},{design.n_elements[1]}"
                + (f" and the tip slope state(s) {', '.join(slopes)} (joint2_inertia, "
                   "payload_inertia > 0)" if slopes else ""))
        raise ParameterError(
            f"gains file {path}: the {ctrl.kind} law is tied to every state of the arm it was "
            f"designed for (it feeds them back, or estimates them with no form that reads only "
            f"its sensors; {design.n_elements[0]} + {design.n_elements[1]} elements, "
            f"{len(states)} states); this arm has {arm.n} + {arm.m} elements, {arm.n_x} "
            f"states: --on-arm runs it only on an arm with {same}, or design for this arm")
    return ctrl


def _controller_from(args: argparse.Namespace) -> tuple[FlexibleArm, Controller]:
    if args.gains is not None:
        given = [f"--{k.replace('_', '-')}" for k in ("kp", "kd", "sample_time")
                 if getattr(args, k) is not None]
        if given:
            raise ParameterError(f"--gains takes the controller from the file; drop "
                                 f"{', '.join(given)}")
        arm, (ctrl,) = _load_gains([args.gains], args)
        return arm, ctrl
    if getattr(args, "on_arm", False):
        raise ParameterError("--on-arm runs a gains file's design on another arm: give --gains")
    from .paper import paper_pd

    arm = load_arm(args)
    pd = paper_pd(arm, sample_time=args.sample_time)
    if args.kp is not None or args.kd is not None:
        pd = PD(kp=args.kp or pd.kp, kd=args.kd or pd.kd, sample_time=args.sample_time)
    return arm, pd


def _result_summary(res) -> dict[str, Any]:
    from .sim.comparison import metrics, round_metrics

    return {"controller": res.controller.kind, "n_elements": list(res.arm.params.n_elements),
            "t_final_s": float(res.t[-1]), "final_phi_rad": float(res.phi[-1]),
            "final_beta_rad": float(res.beta[-1]), "nfev": res.nfev,
            **round_metrics(metrics(res)), "warnings": list(res.warnings)}


def _warn(command: str, results: dict[str, Any]) -> None:
    """Every result's warnings on stderr (stdout stays machine readable); runs still count."""
    for name, res in results.items():
        for w in res.warnings:
            print(f"flexctl {command}: warning: {name}: {w}", file=sys.stderr)


#: ``float_format`` of every CSV time history the command line writes: 7 significant
#: digits, more than the model's accuracy and far fewer than Python's 17 (the metrics are
#: rounded to what each means, see :func:`flexctl.sim.comparison.round_metrics`).
CSV_FLOAT_FORMAT = "%.7g"


def _history_csv(res) -> str:
    """The time history as CSV: a comment line saying what it is, units in every column."""
    head = (f"# flexctl simulate: closed-loop time history ({res.controller.kind}, "
            f"{res.arm.n}+{res.arm.m} elements); SI units in every column name; "
            "tip_deflection_m is the tip offset from the rigid arm at the same joint angles\n")
    return head + res.to_pandas(units=True).to_csv(float_format=CSV_FLOAT_FORMAT)


def _check_output(path: Path | None, suffixes: tuple[str, ...]) -> None:
    """Refuse an output path before any work is done, so nothing is half written."""
    if path is None:
        return
    if path.suffix.lower() not in suffixes:
        raise ParameterError(f"{path}: the file name must end in one of {', '.join(suffixes)}")
    check_writable(path)


def _check_output_dir(folder: Path | None, names: Sequence[str]) -> None:
    """Refuse an output folder before any work: it must be (or become) a writable folder."""
    if folder is not None:
        check_output_folder(folder, tuple(names))


def cmd_simulate(args: argparse.Namespace) -> int:
    _check_output(args.csv, (".csv",))
    _check_output(args.plot, (".png", ".pdf", ".svg"))
    arm, ctrl = _controller_from(args)
    maneuver = maneuver_from(args)
    if args.shaper is not None:
        from .io.shapers import load_shaper

        maneuver = load_shaper(args.shaper).shape(maneuver)
        if args.t_final <= maneuver.t_end:
            raise ParameterError(f"--t-final must exceed the shaped move's end "
                                 f"({maneuver.t_end:g} s); got {args.t_final:g}")
    res = _simulate(args, arm, ctrl, maneuver)
    data = _result_summary(res)
    if getattr(args, "design_arm_mismatch", None):
        data["design_arm_mismatch"] = args.design_arm_mismatch
    if args.shaper is not None:
        data.update(shaper=str(args.shaper), shaper_delay_s=maneuver.shaper_delay)
    _warn("simulate", {res.controller.kind: res})
    if args.csv is not None:
        atomic_write_text(args.csv, _history_csv(res))
        data["csv"] = str(args.csv)
    if args.plot is not None:
        _save_overview(res, args.plot)
        data["plot"] = str(args.plot)
    text = "\n".join(f"{k:>26}: {v}" for k, v in data.items())
    if args.json:
        from .sim.comparison import metric_definitions

        data["metric_definitions"] = metric_definitions()
    _emit(args, data, text)
    return EXIT_OK


def _simulate(args, arm, ctrl, maneuver):
    from .sim.simulation import simulate

    return simulate(arm, ctrl, maneuver, args.t_final, args.dt_out,
                    torque_limit=args.torque_limit, modes=args.modes)


def _save_overview(res, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import plots

    fig, axes = plt.subplots(3, 1, figsize=(7, 9), layout="constrained", sharex=True)
    plots.plot_joint_angles(res, axes[0])
    plots.plot_deflections(res, axes[1])
    plots.plot_torques(res, axes[2])
    plots.save_figure(fig, path)


def _design_shaper(args: argparse.Namespace, arm: FlexibleArm) -> int:
    import warnings

    from .design.shaping import RINGING_DAMPING, design_shaper, robust_shaper

    if args.max_damping is None:
        args.max_damping = RINGING_DAMPING
    pose = tuple(args.pose)
    closed = None
    if args.closed_loop == "pd":
        from .paper import paper_pd

        closed = paper_pd(arm)
    elif args.closed_loop != "none":
        arm, (closed,) = _load_gains([Path(args.closed_loop)], args)
    with warnings.catch_warnings():  # "nothing rings" is said below, in the report
        warnings.simplefilter("ignore", FlexctlWarning)
        if args.to is not None:
            if args.poses < 2:
                raise ParameterError(f"--poses must be >= 2; got {args.poses}")
            s = robust_shaper(arm, np.linspace(pose, tuple(args.to), args.poses),
                              kind=args.shaper_kind,
                              controller=closed, mode=args.modes,
                              vibration_tolerance=args.tolerance, max_damping=args.max_damping)
        else:
            s = design_shaper(arm, pose, kind=args.shaper_kind, modes=args.modes,
                              controller=closed, vibration_tolerance=args.tolerance,
                              max_damping=args.max_damping)
    if s.is_identity:
        data = {"kind": "shaper", "shaper_kind": s.kind, "pose": list(pose), "rings": False,
                "note": s.metadata["note"], "duration_s": 0.0, "times_s": s.times,
                "amplitudes": s.amplitudes}
        text = f"No shaper: {s.metadata['note']}"
        if args.out is not None:
            from .io.shapers import save_shaper

            save_shaper(args.out, s, arm=arm)
            data["shaper_file"] = str(args.out)
            text += f"\nidentity shaper written to {args.out}"
        _emit(args, data, text)
        return EXIT_OK
    data: dict[str, Any] = {"kind": "shaper", "shaper_kind": s.kind, "pose": list(pose),
                            "n_elements": list(arm.params.n_elements),
                            "frequencies_hz": list(s.frequencies_hz),
                            "damping": list(s.damping), "duration_s": s.duration,
                            "times_s": s.times, "amplitudes": s.amplitudes}
    if args.to is not None:
        data.update(band_hz=s.metadata["band_hz"], worst_residual=s.metadata["worst_residual"])
    text = (f"{s.kind.upper()} shaper for {', '.join(f'{f:.4g} Hz' for f in s.frequencies_hz)} "
            f"(damping {', '.join(f'{z:.3g}' for z in s.damping)}): {len(s)} impulses over "
            f"{s.duration:.4g} s")
    if args.to is not None:
        lo, hi = s.metadata["band_hz"]
        text += (f"\nrobust over {lo:.4g} .. {hi:.4g} Hz (poses {pose} to {tuple(args.to)}): "
                 f"worst residual {100 * s.metadata['worst_residual']:.3g} %")
    if args.out is not None:
        from .io.shapers import save_shaper

        save_shaper(args.out, s, arm=arm)
        data["shaper_file"] = str(args.out)
        text += f"\nshaper written to {args.out}"
    _emit(args, data, text)
    return EXIT_OK


def _design_scheduled_lqr(args: argparse.Namespace, arm: FlexibleArm, weights) -> int:
    from .design.lqr import design_lqr

    if not 2 <= args.schedule <= MAX_SCHEDULE:
        raise ParameterError(f"--schedule must be from 2 to {MAX_SCHEDULE} grid angles; got "
                             f"{args.schedule}")
    if args.certify:
        raise ParameterError("--certify is not available with --schedule")
    if args.integral:
        raise ParameterError("--integral is not available with --schedule")
    lo, hi = args.schedule_range
    design = design_lqr(arm, weights, schedule=np.linspace(lo, hi, args.schedule),
                        sample_time=args.sample_time)
    ctrl = design.controller(feedforward=args.feedforward)
    check = design.stability_over(arm)
    data: dict[str, Any] = {"kind": "lqr_scheduled", "schedule_rad": design.points,
                            "n_elements": list(arm.params.n_elements),
                            "sample_time": args.sample_time, "stable_over_span": check.stable,
                            "unstable_ranges_rad": [list(r) for r in check.unstable],
                            "worst_pole": check.worst[1], "worst_theta2_rad": check.worst[0]}
    text = (f"LQR scheduled on theta2 = beta - phi at {args.schedule} angles from {lo:g} to "
            f"{hi:g} rad; {check}")
    if args.out is not None:
        from .io.gains import save_gains

        save_gains(args.out, ctrl, arm=arm, weights=weights)
        data["gains_file"] = str(args.out)
        text += f"\ngains written to {args.out}"
    _emit(args, data, text)
    return EXIT_OK


def cmd_design(args: argparse.Namespace) -> int:
    _check_output(args.out, (".json",))
    arm = load_arm(args)
    if args.kind == "shaper":
        return _design_shaper(args, arm)
    if args.kind == "mpc":
        return _design_mpc(args, arm)
    pose = tuple(args.pose)
    data: dict[str, Any] = {"kind": args.kind, "pose": list(pose),
                            "n_elements": list(arm.params.n_elements),
                            "sample_time": args.sample_time}
    weights = operating_point = None
    if args.kind == "pd":
        from .design.pd import analyze_pd, tune_pd

        omega = 2 * np.pi * check_positive("--omega-hz", args.omega_hz)
        if args.tune:  # --omega-hz is the bandwidth floor of the tuning
            tuning = tune_pd(arm, pose=pose, sample_time=args.sample_time, omega_min=omega,
                             joint2=args.joint2)
            ctrl = tuning.pd
            data.update(omega_n_hz=tuning.omega_n / (2 * np.pi), zeta=tuning.zeta)
        else:
            ctrl = PD.from_rigid_spec(arm, omega, args.zeta, pose=pose,
                                      sample_time=args.sample_time, joint2=args.joint2)
            data.update(omega_n_hz=args.omega_hz, zeta=args.zeta)
        analysis = analyze_pd(arm, ctrl, pose=pose)
        data.update(kp=list(ctrl.kp), kd=list(ctrl.kd), joint2=ctrl.joint2,
                    stable=bool(analysis.stable), min_damping=float(analysis.min_damping),
                    band_hz=float(analysis.f_max))
        poles = analysis.poles
    else:
        from .design.lqr import DESIGN_OUTPUTS, LQRWeights, design_lqr
        from .model.linearization import linearize

        if args.kind == "lqg":
            _lqg_preset(args)
        weights = LQRWeights(tip_error=args.tip_error, joint_angle=args.joint_angle,
                             deflection=args.deflection, joint_rate=args.joint_rate,
                             torque=args.torque)
        if getattr(args, "schedule", None) is not None:
            return _design_scheduled_lqr(args, arm, weights)
        sys = linearize(arm, *pose, outputs=DESIGN_OUTPUTS + ("gamma",))
        if args.kind == "lqr":
            design = design_lqr(sys, weights, sample_time=args.sample_time,
                                integral=args.integral, cost=args.cost)
            ctrl = design.controller(feedforward=args.feedforward,
                                     antiwindup=not args.no_antiwindup)
            operating_point = design.operating_point
            poles = design.poles
        else:
            from .design.lqg import design_lqg
            from .design.sensors import Sensors

            if args.sample_time is None:  # a digital estimator: the demo's 500 Hz by default
                from .demo import DEMO_SAMPLE_TIME

                args.sample_time = data["sample_time"] = DEMO_SAMPLE_TIME
            if not 1 <= args.encoder_bits <= 32:
                raise ParameterError(f"--encoder-bits must be from 1 to 32; got "
                                     f"{args.encoder_bits}")
            from .design.robust import damped_design_arm
            from .model.parameters import check_nonnegative

            floor = check_nonnegative("--design-damping", args.design_damping)
            design_arm = damped_design_arm(arm, floor)
            if design_arm is not arm:  # the design model only
                sys = linearize(design_arm, *pose, outputs=DESIGN_OUTPUTS + ("gamma",))
            design = design_lqr(sys, weights, sample_time=args.sample_time, cost=args.cost)
            sensors = Sensors(noise_std=args.noise_std,
                              quantization=2 * np.pi / 2**args.encoder_bits, seed=args.seed)
            ctrl = design_lqg(sys, design, sensors=sensors, sample_time=args.sample_time,
                              Qn=args.process_noise, feedforward=args.feedforward)
            data.update(preset=args.preset, process_noise=args.process_noise,
                        design_damping=floor, feedforward=args.feedforward)
            poles = np.concatenate((design.poles, ctrl.observer.poles))
            operating_point = sys.operating_point
        data["K"] = design.K
    data["poles"] = [[float(p.real), float(p.imag)] for p in np.asarray(poles)]
    # the stability gate: the linear closed loop at the design pose, in the report and the file
    loop = analysis.loop if args.kind == "pd" else _analyze(arm, ctrl, pose)
    data["stability"] = loop.summary()
    cert = None
    if args.certify:  # the design over the uncertainty set, printed and kept in the file
        from .design.certify import certify

        uncertainty, from_file = _load_uncertainty(args.uncertainty)
        delays = uncertainty.values()["delay_samples"]
        if max(delays) > 0 and ctrl.sample_time is None:
            raise ParameterError("--certify with a delay of samples needs a sampled design "
                                 "(--sample-time), or an --uncertainty file with "
                                 "delay_samples = [0]")
        cert = certify(arm, ctrl, uncertainty, _requirements(args, from_file))
        data["certificate"] = cert.to_dict()
    if args.out is not None:
        from .io.gains import save_gains

        if operating_point is None:  # a PD: record its design pose (the verdict is taken there)
            from .model.linearization import linearize

            operating_point = linearize(arm, *pose, outputs=("phi",)).operating_point
        save_gains(args.out, ctrl, arm=arm, weights=weights, operating_point=operating_point,
                   certificate=cert)
        data["gains_file"] = str(args.out)
    if args.kind == "pd":
        text = (f"PD at pose {pose}: kp = {ctrl.kp[0]:.4g}, {ctrl.kp[1]:.4g} N m/rad, "
                f"kd = {ctrl.kd[0]:.4g}, {ctrl.kd[1]:.4g} N m s/rad; smallest damping ratio "
                f"below {data['band_hz']:.1f} Hz {data['min_damping']:.3g}")
        if not data["stable"]:
            worst = _least_stable(np.asarray(poles), args.sample_time)
            text += (f"\nwarning: the linear closed loop is NOT stable: a mode at "
                     f"{worst[0]:.1f} Hz grows at {worst[1]:.3g} 1/s (add structural damping to "
                     f"the arm, or feed joint 2 back on the motor angle: --joint2 motor)")
        text += "".join(f"\n{_margins_line(m)}" for m in analysis.margins)
    else:
        text = (f"{args.kind.upper()} at pose {pose}: K is {np.shape(data['K'])}, "
                f"{len(data['poles'])} closed-loop poles")
    text += f"\n{_verdict_text(loop)}"
    if cert is not None:
        text += f"\n{cert}"
    elif args.kind == "lqg" and _is_preset(args, "certified"):
        text += ("\nnote: the certified LQG (flexctl.certified_lqg): robust over the default "
                 "uncertainty set on the Table I arm at 2 ms (worst disk margin 0.484); "
                 "--certify checks it on this arm")
        if min(arm.params.structural_damping) < 1e-4:
            text += ("; this arm has less structural damping than the set's 1e-4 s, and the "
                     "verdict above is on its nearly undamped high modes (the law barely acts "
                     "on them; the arm's own damping must outweigh its phase lag there): for "
                     "hardware, design on an arm file with the damping you measured (export-c "
                     "refuses a law that is not stable on its file's arm)")
    elif args.kind == "lqg":  # the law most often taken to hardware: say what it is not
        text += ("\nnote: not certified over any uncertainty set (--certify checks it over "
                 "the default set; the default --preset certified, or 'flexctl design "
                 "robust', gives a law certified over it)")
    if args.out is not None:
        text += f"\ngains written to {args.out}"
    _emit(args, data, text)
    return EXIT_OK


#: ``flexctl design lqg --preset`` choices (:func:`_lqg_presets` holds their values).
LQG_PRESETS = ("certified", "textbook")


def _lqg_presets() -> dict[str, dict[str, Any]]:
    """The defaults of the LQG's options per preset: ``certified`` is
    :data:`flexctl.design.robust.CERTIFIED_LQG`, ``textbook`` the LQR's presets, process
    noise 1e-3 and the arm as given, without feedforward."""
    from .design.robust import CERTIFIED_LQG as C

    return {"certified": {"tip_error": C["tip_error"], "torque": C["torque"],
                          "process_noise": C["Qn"], "design_damping": C["design_damping"],
                          "feedforward": C["feedforward"]},
            "textbook": {"tip_error": 0.01, "torque": 0.05, "process_noise": 1e-3,
                         "design_damping": 0.0, "feedforward": "none"}}


def _lqg_preset(args: argparse.Namespace) -> None:
    """Fill the LQG options not given from ``--preset``."""
    for key, value in _lqg_presets()[args.preset].items():
        if getattr(args, key) is None:
            setattr(args, key, value)


def _is_preset(args: argparse.Namespace, name: str) -> bool:
    """Whether the LQG's settings are the preset ``name``'s, at the pose, sample time and
    encoders it was certified with (whatever was typed to get there)."""
    preset = _lqg_presets()[name]
    return (all(getattr(args, k) == v for k, v in preset.items())
            and tuple(args.pose) == (0.768, 0.384) and args.sample_time == 2e-3
            and args.noise_std == 1e-4 and args.encoder_bits == 14 and args.seed == 1
            and args.joint_angle == 0.1 and args.deflection == 0.01
            and args.joint_rate == 1.0 and args.cost == "per-sample")


def _hold(text: str) -> Any:
    """``--hold``: "lookahead", one integer, or one integer per move (comma separated)."""
    if text == "lookahead":
        return text
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected 'lookahead', N or N1,N2,...; got {text!r}") from None
    return values[0] if len(values) == 1 else values


def _design_mpc(args: argparse.Namespace, arm) -> int:
    """``flexctl design mpc``: the MPC, its unconstrained law's verdict, the gains file."""
    from .design.lqr import LQRWeights
    from .design.mpc import LOOKAHEAD_HOLD, design_mpc

    pose = tuple(args.pose)
    weights = LQRWeights(tip_error=args.tip_error, joint_angle=args.joint_angle,
                         deflection=args.deflection, joint_rate=args.joint_rate,
                         torque=args.torque)
    hold = args.hold
    if hold == "lookahead":
        if args.horizon != len(LOOKAHEAD_HOLD):
            raise ParameterError(f"--hold lookahead has {len(LOOKAHEAD_HOLD)} moves; give "
                                 f"--horizon {len(LOOKAHEAD_HOLD)} or another --hold")
        hold = LOOKAHEAD_HOLD
    measured = None if args.measured is None else tuple(args.measured.split(","))
    ctrl = design_mpc(arm, pose, sample_time=args.sample_time, horizon=args.horizon,
                      weights=weights, torque_limit=args.torque_limit,
                      rate_limit=args.rate_limit, design_modes=args.design_modes,
                      measured=measured, hold=hold, solver=args.solver)
    loop = _analyze(arm, ctrl, pose)
    data: dict[str, Any] = {
        "kind": "mpc", "pose": list(pose), "n_elements": list(arm.params.n_elements),
        "sample_time": ctrl.sample_time, "horizon": ctrl.horizon, "hold": list(ctrl.hold),
        "prediction_s": sum(ctrl.hold) * ctrl.sample_time,
        "torque_limit": ctrl.torque_limit.tolist(),
        "rate_limit": None if ctrl.rate_limit is None else ctrl.rate_limit.tolist(),
        "design_states": len(ctrl.design_states), "solver": ctrl.solver,
        "measured": None if ctrl.estimator is None else list(ctrl.estimator.sensors.outputs),
        "K": ctrl.K_full, "stability_of": "the unconstrained law (no limit active)",
        "stability": loop.summary()}
    if args.out is not None:
        from .io.gains import save_gains

        save_gains(args.out, ctrl, arm=arm, weights=weights)
        data["gains_file"] = str(args.out)
    est = "full state" if ctrl.estimator is None else (
        "Kalman filter on " + ", ".join(ctrl.estimator.sensors.outputs))
    text = (f"MPC at pose {pose}: {ctrl.horizon} moves over {data['prediction_s']:.3g} s, "
            f"{len(ctrl.design_states)} design states, {est}, torque limit "
            f"{', '.join(f'{v:g}' for v in ctrl.torque_limit)} N m, solver {ctrl.solver}"
            f"\nunconstrained law (no limit active): {_verdict_text(loop)}")
    if args.out is not None:
        text += f"\ngains written to {args.out}"
    _emit(args, data, text)
    return EXIT_OK


def cmd_plan(args: argparse.Namespace) -> int:
    """``flexctl plan``: a minimum-time maneuver under the limit, optionally tracked."""
    from .design.planning import plan_maneuver

    _check_output(args.out, (".csv",))
    arm = load_arm(args)
    start, end = tuple(args.start), tuple(args.end)
    plan, tracker, report = plan_maneuver(
        arm, start, end, torque_limit=args.torque_limit, residual_tip=args.residual_tip,
        design_modes=args.design_modes, sample_time=args.sample_time, margin=args.margin)
    data: dict[str, Any] = {"kind": "plan", "start": list(start), "end": list(end),
                            "n_elements": list(arm.params.n_elements),
                            "torque_limit": plan.torque_limit.tolist(), **report}
    text = (f"plan from {start} to {end} under {', '.join(f'{v:g}' for v in plan.torque_limit)}"
            f" N m: {report['duration_s']:.3f} s (the rigid arm's minimum time "
            f"{report['rigid_minimum_time_s']:.3f} s, ratio {report['ratio_to_rigid']:.3f}), "
            f"{report['design_states']} design states, planned in "
            f"{report['planning_time_s']:.1f} s")
    if args.simulate:
        from .sim.simulation import simulate

        res = simulate(arm, tracker, plan, plan.t_end + args.settle, dt_out=args.sample_time,
                       torque_limit=plan.torque_limit)
        err = np.linalg.norm(res.tip - arm.rigid_tip_position(*end), axis=1)
        worst = float(err[res.t >= plan.t_end - 1e-9].max())
        data.update(tracked_tip_error_after_end_m=worst,
                    tracked_largest_torque_Nm=np.abs(res.tau).max(axis=0).tolist())
        text += (f"\ntracked by the LQR on the nonlinear arm: tip within {worst * 1e3:.3g} mm "
                 f"of the target from the planned end on ({args.settle:g} s simulated after it)")
    if args.out is not None:
        t = np.arange(plan.n_intervals) * plan.sample_time
        th = plan(t)[0]
        table = np.column_stack((t, plan.torque, th))
        rows = "".join(",".join(repr(float(v)) for v in row) + "\n" for row in table)
        atomic_write_text(args.out, "# flexctl plan: feedforward torque held from t on\n"
                          "t_s,tau1_Nm,tau2_Nm,phi_ref_rad,beta_ref_rad\n" + rows)
        data["csv"] = str(args.out)
        text += f"\nfeedforward written to {args.out}"
    _emit(args, data, text)
    return EXIT_OK


def _load_uncertainty(path: Path | None):
    """The uncertainty set of a TOML or JSON file (its items as in Uncertainty.to_dict, an
    optional ``[requirements]`` table), or the default set; returns (set, requirements)."""
    import dataclasses

    from .design.certify import DEFAULT_UNCERTAINTY, Requirements, Uncertainty

    if path is None:
        return DEFAULT_UNCERTAINTY, {}
    data = load_table(path, "uncertainty file")
    if not isinstance(data, dict):
        raise ParameterError(f"--uncertainty {path}: expected a table of items")
    req = data.pop("requirements", {})
    try:
        if not isinstance(req, dict):
            raise ParameterError("requirements must be a table")
        known = {f.name for f in dataclasses.fields(Requirements)}
        if set(req) - known:
            raise ParameterError(f"unknown requirement(s) {', '.join(sorted(set(req) - known))}"
                                 f"; known: {', '.join(sorted(known))}")
        Requirements(**req)
        return Uncertainty.from_dict(data), req
    except (TypeError, FlexctlError) as exc:
        raise ParameterError(f"--uncertainty {path}: {one_line(exc)}") from exc


def _requirements(args: argparse.Namespace, from_file: dict[str, Any]):
    from .design.certify import Requirements

    req = dict(from_file)
    if args.disk_margin is not None:
        req["disk_margin"] = args.disk_margin
    req.setdefault("disk_margin", 0.3)
    try:
        return Requirements(**req)
    except TypeError as exc:
        raise ParameterError(f"requirements: {one_line(exc)}") from exc


def cmd_design_robust(args: argparse.Namespace) -> int:
    from .design.robust import design_robust

    _check_output(args.out, (".json",))
    arm = load_arm(args)
    uncertainty, from_file = _load_uncertainty(args.uncertainty)
    req = _requirements(args, from_file)
    T = check_positive("--sample-time", args.sample_time)
    progress = None if args.quiet or args.json else (
        lambda m: print(f"  trying {m}", file=sys.stderr, flush=True))
    d = design_robust(arm, uncertainty, req, sample_time=T, pose=tuple(args.pose),
                      routes=args.routes.split(",") if args.routes else None,
                      mesh=args.mesh, feedforward=args.feedforward, progress=progress)
    data = d.to_dict()
    text = str(d) + "\n\n" + d.to_frame().to_string(index=False)
    if args.out is not None and d.certified:
        from .io.gains import save_gains

        meta: dict[str, Any] = {"robust_design": {"route": d.route, "knobs": d.knobs}}
        if d.mesh_certificate is not None:
            meta["mesh_certificate"] = d.mesh_certificate.to_dict()
        save_gains(args.out, d.controller, arm=arm, certificate=d.certificate, metadata=meta)
        data["gains_file"] = str(args.out)
        text += f"\ngains written to {args.out}"
    elif args.out is not None:
        text += f"\nnothing written to {args.out}: the design is not certified"
    _emit(args, data, text)
    return EXIT_OK if d.certified else EXIT_NOT_MET


def cmd_certify(args: argparse.Namespace) -> int:
    from .design.certify import certify
    from .io.gains import load_gains

    _check_output(args.table, (".csv",))
    gf = load_gains(args.gains)
    arm = load_arm(args, default=gf.params)
    uncertainty, from_file = _load_uncertainty(args.uncertainty)
    req = _requirements(args, from_file)
    ctrl = gf.controller
    if max(uncertainty.values()["delay_samples"]) > 0 and ctrl.sample_time is None:
        raise ParameterError(f"{args.gains} holds a continuous {gf.kind} controller; a delay "
                             "in samples needs a sampled one (give an --uncertainty file "
                             "with delay_samples = [0])")
    cert = certify(arm, ctrl, uncertainty, req, mesh=args.mesh, n_per_range=args.grid)
    data = cert.to_dict()
    text = str(cert)
    if args.table is not None:
        atomic_write_text(args.table, cert.to_frame().to_csv(index=False))
        text += f"\ntable written to {args.table}"
    if args.write:  # the gains file again, the same law, with its certificate
        from .io.gains import save_gains

        meta = {k: v for k, v in gf.metadata.items() if k != "certificate"}
        save_gains(args.gains, ctrl, arm=gf.params, operating_point=gf.operating_point,
                   weights=gf.weights, torque_limit=gf.torque_limit, metadata=meta,
                   certificate=cert)
        text += f"\ncertificate written into {args.gains}"
    _emit(args, data, text)
    return EXIT_OK if cert.verdict == "robust" else EXIT_NOT_MET


def cmd_export_c(args: argparse.Namespace) -> int:
    from .io.c_export import export_c
    from .io.gains import load_gains

    gf = load_gains(args.gains)
    limit = args.torque_limit if args.torque_limit is not None else gf.torque_limit
    if gf.sample_time is None:
        raise ParameterError(f"{args.gains} holds a continuous {gf.kind} controller; C code "
                             f"runs at a sample rate: design it with --sample-time")
    ctrl, reduced = gf.controller, None
    if args.reduce is not None:
        from .design.lqg import LQGController
        from .design.reduced import reduce_lqg

        if not isinstance(ctrl, LQGController):
            raise ParameterError(f"--reduce applies to an lqg controller; {args.gains} holds "
                                 f"a {gf.kind}")
        if gf.arm is None:
            raise ParameterError(f"--reduce needs the arm: {args.gains} stores none")
        reduced = reduce_lqg(ctrl, args.reduce, arm=gf.arm)
        ctrl = reduced.controller
    # an MPC is a folder OUT/NAME (its code and OSQP's); the other laws NAME.h and NAME.c
    outputs = ((args.name,) if gf.kind == "mpc" else (f"{args.name}.h", f"{args.name}.c"))
    existing = [str(args.out / f) for f in outputs if (args.out / f).exists()]
    if existing and not args.force:
        raise ParameterError(f"{', '.join(existing)} exist(s); --force replaces them")
    # code for hardware: refuse a law whose closed loop is known to be unstable
    if reduced is not None:
        verdict = reduced.stability.get("verdict", "")
        what = f"reduced to {reduced.order} states"
    elif gf.arm is not None:
        verdict = "stable" if _analyze(gf.arm, ctrl, gf.design_pose or (0.0, 0.0)).stable \
            else "unstable"
        what = f"at its design pose {tuple(gf.design_pose or (0.0, 0.0))}"
    else:
        verdict, what = "", ""
    if verdict.startswith("unstable") and not args.force:
        raise ParameterError(f"the closed loop of {args.gains} {what} is NOT stable: no code "
                             "written (--force writes it anyway)")
    ex = export_c(ctrl, args.out, name=args.name, real=args.real, arm=gf.arm,
                  torque_limit=limit, source=str(args.gains), force=args.force)
    ops = ex.operations
    data = {"kind": ex.kind, "header": str(ex.header), "source": str(ex.source),
            "name": ex.name, "real": ex.real, "sample_time": ex.sample_time,
            "measured": list(ex.measured), "state_size": ex.state_size,
            "torque_limit": None if ex.torque_limit is None else list(ex.torque_limit),
            "operations": ops}
    text = (f"{ex.kind} controller at {ex.sample_time:g} s ({ex.real}): {ex.header}, "
            f"{ex.source}\nmeasured: {', '.join(ex.measured)}\n"
            f"operations per sample: {ops['flops']} floating-point ({ops['mul']} mul, "
            f"{ops['add']} add, {ops['div']} div), {ops['cmp']} comparisons, "
            f"{ops['trig']} sin/cos")
    if ex.solver is not None:  # an MPC: the solver's record, measured at export
        data["folder"] = str(ex.folder)
        data["solver"] = ex.solver
        r = ex.solver.get("measured")
        text += f"\nfolder {ex.folder}: the controller and OSQP's generated solver"
        text += (f"\nnot measured: {ex.solver['why']}" if r is None else
                 f"\nmeasured in closed loop here ({r['samples']} samples): OSQP iterations "
                 f"worst {r['iterations_max']} (mean {r['iterations_mean']:.1f}), time per step "
                 f"worst {r['cpu_max'] * 1e3:.3g} ms CPU, {r['fallbacks']} fallback(s); torques "
                 f"within {r['max_abs']:.2g} N m of the Python MPC's")
    if reduced is not None:
        st, pk = reduced.stability, reduced.sensitivity_peak
        data["reduction"] = {"order": reduced.order, "full_order": reduced.full_order,
                             "stability": st, "sensitivity_peak": pk,
                             "full_sensitivity_peak": reduced.full_sensitivity_peak}
        text += (f"\nreduced from {reduced.full_order} to {reduced.order} states: closed loop "
                 f"{st['verdict']} (spectral radius {st['value']:.4g}), input sensitivity peak "
                 f"{pk['value']:.3g} (full order {reduced.full_sensitivity_peak['value']:.3g})")
    _emit(args, data, text)
    return EXIT_OK


def _analyze(arm, ctrl, pose):
    from .design.analysis import analyze

    return analyze(arm, ctrl, pose)


def _verdict_text(loop) -> str:
    """The verdict sentence, then each warning of the analysis on its own line."""
    lines = [loop.verdict[0].upper() + loop.verdict[1:]]
    lines += [f"  note: {w}" for w in loop.warnings]
    return "\n".join(lines)


def _margins_line(m) -> str:
    """One joint loop's margins: at the bandwidth crossover, and the worst over all."""
    hz = 1 / (2 * np.pi)
    if not m.classical:
        return (f"joint {m.joint} loop: with the other loop closed its loop transfer has "
                f"{m.unstable_poles} unstable pole(s), so classical margins do not apply")
    gm = "inf" if not np.isfinite(m.gain_margin) else (
        f"{m.gain_margin:.3g} at {m.phase_crossover * hz:.1f} Hz")
    return (f"joint {m.joint} loop: phase margin {m.bandwidth_phase_margin_deg:.1f} deg at the "
            f"{m.bandwidth_crossover * hz:.2f} Hz crossover (worst {m.phase_margin_deg:.1f} deg "
            f"at {m.gain_crossover * hz:.1f} Hz over {len(m.crossovers)} crossovers), gain "
            f"margin {gm}")


def _least_stable(poles: np.ndarray, sample_time: float | None) -> tuple[float, float]:
    """(frequency in Hz, growth rate in 1/s) of the least stable pole (s- or z-plane)."""
    s = poles if sample_time is None else np.log(poles.astype(complex)) / sample_time
    k = int(np.argmax(s.real))
    return abs(s[k].imag) / (2 * np.pi), float(s[k].real)


def cmd_compare(args: argparse.Namespace) -> int:
    from .sim.comparison import compare

    if args.shaping:
        if args.gains:
            raise ParameterError("--shaping builds its own designs; drop --gains")
        from .demo import shaping_comparison
        from .design.shaping import RINGING_DAMPING

        arm = load_arm(args)
        maneuver = maneuver_from(args)
        cmp = shaping_comparison(arm, maneuver, dt_out=args.dt_out,
                                 settle=check_positive("--t-final", args.t_final),
                                 progress=None if args.quiet else _say("compare"))
        from .sim.maneuver import ShapedManeuver

        # a shaped design whose shaper is the identity (nothing rings) ran the unshaped move
        notes = [f"{name}: no mode rings (damping ratio below {RINGING_DAMPING:g} in the "
                 "reference-to-tip response), so no shaper: the unshaped move"
                 for name in cmp.results if " + " in name
                 and not isinstance(cmp.results[name].maneuver, ShapedManeuver)]
        return _compare_output(args, cmp, _verdicts(arm, cmp), notes)
    if args.gains:
        arm, controllers = _load_gains(args.gains, args)
        designs = {}
        for path, ctrl in zip(args.gains, controllers):
            name = path.stem
            while name in designs:
                name += "_"
            designs[name] = ctrl
    else:
        from .demo import reference_designs

        arm = load_arm(args)
        designs = reference_designs(arm)
    _check_output_dir(args.out, ("comparison.csv", "comparison.png"))
    maneuver = maneuver_from(args)
    t_final = check_positive("--t-final", args.t_final)
    band = check_positive("--settle-band", args.settle_band)
    window = check_positive("--residual-window", args.residual_window)
    if t_final < maneuver.t_end + window - 1e-9:
        raise ParameterError(f"--t-final must cover the maneuver's end ({maneuver.t_end:g} s) "
                             f"plus the residual window ({window:g} s); got {t_final:g}")
    say = _say("compare")
    if not args.quiet:
        say(f"{len(designs)} controllers, {maneuver.profile} maneuver, {t_final:g} s")
    cmp = compare(arm, designs, maneuver, t_final, args.dt_out, torque_limit=args.torque_limit,
                  settle_band=band, residual_window=window,
                  progress=None if args.quiet else say)
    return _compare_output(args, cmp, _verdicts(arm, cmp), _certificate_notes(args))


def _certificate_notes(args: argparse.Namespace) -> list[str]:
    """One line per gains file that carries a certificate: its stored verdict, said as
    stored (``flexctl certify`` re-checks it)."""
    out = []
    for path, cert in getattr(args, "certificates", {}).items():
        n = cert.get("points", "?")
        head = (f"{path.stem}: certificate stored in {path} (not re-checked here; 'flexctl "
                f"certify {path}' re-checks it): {cert.get('verdict', '?')} over {n} point(s)")
        failures = cert.get("failures") or []
        out.append(head + (f"; {failures[0]}" if failures else ""))
    return out


def _verdicts(arm, cmp) -> dict[str, Any]:
    """The linear closed loop of each design at every pose its run's maneuver passes
    through (:func:`flexctl.design.maneuver_analysis.analyze_maneuver`); None for a kind
    analyze cannot model."""
    from .design.maneuver_analysis import analyze_maneuver

    out = {}
    for name, res in cmp.results.items():
        try:
            out[name] = analyze_maneuver(arm, res.controller, res.maneuver)
        except ParameterError:
            out[name] = None
    return out


def _compare_output(args: argparse.Namespace, cmp, loops: dict[str, Any],
                    notes: Sequence[str] = ()) -> int:
    doc = cmp.to_dict()
    data: dict[str, Any] = {"table": doc["table"], "metric_definitions": doc["definitions"],
                            "warnings": {k: list(r.warnings) for k, r in cmp.results.items()},
                            "unbounded": doc["unbounded"]}
    _warn("compare", cmp.results)
    data["stability"] = {name: None if lp is None else lp.summary()
                         for name, lp in loops.items()}
    if args.out is not None:
        from . import plots

        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / "comparison.csv", cmp.to_csv())
        plots.save_figure(cmp.figure(), args.out / "comparison.png")
        data["files"] = [str(args.out / "comparison.csv"), str(args.out / "comparison.png")]
    verdicts = "\n".join(f"{name}: {'no linear model for analyze' if lp is None else lp.verdict}"
                         for name, lp in loops.items())
    if notes:
        data["notes"] = list(notes)
    _emit(args, data, _table_text(cmp) + "".join(f"\n{n}" for n in notes) + "\n\n" + verdicts)
    return EXIT_OK


def _unbounded_text(cmp) -> str:
    """One line per design whose run does not stay bounded, with why (empty if none)."""
    end = float(cmp.options["t_final"])
    lost = set(cmp.table.index[cmp.table["diverged"].astype(bool)])
    return "".join(f"\n{name}: NOT bounded over the run (0 to {end:.4g} s): {'; '.join(why)}"
                   + (" -- the run diverges, so its metrics are left out (nan) and not ranked"
                      if name in lost else " -- its metrics lose accuracy and are not ranked")
                   for name, why in cmp.unbounded.items())


def _table_text(cmp) -> str:
    """The comparison for a terminal: rounded metrics, one column per controller, settings."""
    import pandas as pd

    from .sim.comparison import round_metrics

    o = cmp.options
    with pd.option_context("display.width", 120, "display.max_columns", 20):
        table = round_metrics(cmp.table).T.to_string()
    return (f"{table}\n(times from the end of the maneuver; tip band {o['settle_band']:g} m, "
            f"joint band {o['joint_band']:g} rad, residual window {o['residual_window']:g} s; "
            "bounded: finite and within the small-deflection range up to the end of the run; "
            "definitions: flexctl.sim.comparison.METRIC_INFO, or the header of comparison.csv)"
            + _unbounded_text(cmp))


def cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    arm = load_arm(args)
    res = run_demo(args.out, arm=arm, progress=None if args.quiet else _say("demo"))
    for w in res.paper_warnings:
        print(f"flexctl demo: warning: the paper's maneuver: {w}", file=sys.stderr)
    _warn("demo", res.comparison.results)
    if args.json:
        doc = res.comparison.to_dict()
        print(strict_json_dumps({"files": {k: str(v) for k, v in res.files.items()},
                                 "table": doc["table"], "metric_definitions": doc["definitions"],
                                 "stability": {k: v.summary() for k, v in res.stability.items()},
                                 "certificates": {k: c.to_dict()
                                                  for k, c in res.certificates.items()},
                                 "notes": list(res.notes)},
                                indent=2))
        return EXIT_OK
    print(f"The paper's maneuver with the reference PD: {res.paper_summary}\n")
    names = list(res.comparison.results)
    print(f"{', '.join(names[:-1])} and {names[-1]} on the nonlinear plant (quintic maneuver, "
          "1 s):")
    print(_table_text(res.comparison))
    print("\nLinear closed loop of each exported design at the design pose:")
    for name, loop in res.stability.items():
        print(f"  {name}: {loop.verdict}")
    if res.certificates:
        print("\nOutput-feedback designs over the default uncertainty set (the corners; "
              "'flexctl certify GAINS' checks the full grid):")
        for name, cert in res.certificates.items():
            print(f"  {name}: {cert}")
    for note in res.notes:
        print(f"\nnote: {note}")
    print(f"\nwritten to {Path(args.out).resolve()}:")
    for path in res.files.values():
        print(f"  {path.name}")
    return EXIT_OK

def cmd_modes(args: argparse.Namespace) -> int:
    if args.count < 1:
        raise ParameterError(f"--count must be >= 1; got {args.count}")
    if not 0 <= args.sweep <= MAX_SWEEP:
        raise ParameterError(f"--sweep must be from 0 to {MAX_SWEEP}; got {args.sweep}")
    arm = load_arm(args)
    phi, beta = args.pose
    free = arm.natural_frequencies(phi, beta, joints="free")
    locked = arm.natural_frequencies(phi, beta, joints="locked")
    k = min(args.count, free.size)
    data: dict[str, Any] = {"pose": [phi, beta], "n_elements": list(arm.params.n_elements),
                            "free_hz": free[:k], "locked_hz": locked[:k]}
    lines = [f"natural frequencies at phi = {phi:g} rad, beta = {beta:g} rad "
             f"({arm.n}+{arm.m} elements)", f"{'mode':>4} {'joints free [Hz]':>17} "
             f"{'joints locked [Hz]':>19}"]
    lines += [f"{i + 1:>4} {free[i]:>17.3f} {locked[i]:>19.3f}" for i in range(k)]
    # each link clamped, what lies beyond it a rigid tip mass and inertia (De Luca & Siciliano)
    clamped = [arm.clamped_link_frequencies(j, k=min(2, arm.params.n_elements[j - 1]))
               for j in (1, 2)]
    data["clamped_link_hz"] = clamped
    lines.append("each link clamped, the rest a rigid tip body [Hz]: "
                 + "; ".join(f"link {j} " + ", ".join(f"{f:.3f}" for f in fs)
                             for j, fs in zip((1, 2), clamped)))
    if args.sweep:
        theta2 = np.linspace(-np.pi, np.pi, args.sweep)
        from .sim.progress import progress_bar

        rows = []
        with progress_bar(theta2.size, "sweep", enabled=not args.quiet) as bar:
            for th in theta2:
                rows.append(arm.natural_frequencies(0.0, th, joints=args.joints)[:k])
                bar.update(1)
        data["sweep"] = {"theta2_rad": theta2, "joints": args.joints, "hz": np.array(rows)}
        lines.append(f"sweep over theta2 = beta - phi ({args.joints} joints): first mode "
                     f"{np.min(rows, axis=0)[0]:.3f} .. {np.max(rows, axis=0)[0]:.3f} Hz")
    _emit(args, data, "\n".join(lines))
    return EXIT_OK


def cmd_kernels(args: argparse.Namespace) -> int:
    from . import kernels, kernels_build

    if args.build is not None:
        target = args.build or kernels.SHIPPED
        if not args.quiet:
            print(f"[flexctl kernels] compiling into {target} (about a minute) ...",
                  file=sys.stderr)
        built = kernels_build.build(target, quiet=args.quiet)
        if not args.quiet:
            print(f"[flexctl kernels] {len(built)} kernels compiled", file=sys.stderr)
    state = kernels.status()
    _emit(args, {"directories": list(state.directories), "kernels": state.kernels,
                 "usable": state.usable}, str(state))
    return EXIT_OK


def cmd_calibrate(args: argparse.Namespace) -> int:
    from .identify.calibration import calibrate
    from .io.experiments import load_any_experiment
    from .io.files import save_arm_parameters

    _check_output(args.out, (".toml", ".json"))
    _check_output(args.plot, (".png", ".pdf", ".svg"))
    start = load_arm(args).params
    controller = None
    if args.gains is not None:
        from .io.gains import load_gains

        controller = load_gains(args.gains).controller
    outputs = None if args.outputs is None else [o.strip() for o in args.outputs.split(",")
                                                 if o.strip()]
    initial = None
    if args.initial_state is not None:
        initial = {}
        for item in (i.strip() for i in args.initial_state.split(",") if i.strip()):
            name, sep, value = item.partition("=")
            try:
                initial[name.strip()] = float(value)
            except ValueError:
                sep = ""
            if not sep:
                raise ParameterError(f"--initial-state takes NAME=VALUE pairs (dphi=0.2,"
                                     f"dU2_3=0.1); got {item!r}")
    exps = [load_any_experiment(path, outputs=outputs, controller=controller,
                                sample_time=args.sample_time,
                                pose=None if args.pose is None else tuple(args.pose),
                                initial_state=initial)
            for path in args.data]
    noise = None
    if args.noise is not None:
        noise = {}
        for item in (i.strip() for i in args.noise.split(",") if i.strip()):
            name, sep, value = item.partition("=")
            try:
                noise[name.strip()] = float(value)
            except ValueError:
                sep = ""
            if not sep:
                raise ParameterError(f"--noise takes NAME=STD pairs (phi=1e-4,tau1=1e-3); "
                                     f"got {item!r}")
    res = calibrate(start, exps, fit=args.fit, max_nfev=args.max_nfev, init=args.init,
                    noise=noise)
    data = res.to_dict()
    # a failed fit's arm is not written unless asked: it does not explain its data
    write = args.out is not None and (res.success or args.write_anyway)
    if write:
        save_arm_parameters(args.out, res.params)
        data["out"] = str(args.out)
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        from . import plots

        plots.save_figure(plots.plot_calibration(res), args.plot)
        data["plot"] = str(args.plot)
    text = res.report()
    if write:
        text += (f"\ncalibrated arm written to {args.out}" if res.success else
                 f"\narm of the FAILED fit written to {args.out} (--write-anyway)")
    elif args.out is not None:
        text += f"\nnothing written to {args.out}: the fit failed (--write-anyway writes it)"
    _emit(args, data, text)
    if not res.success:
        print(f"flexctl calibrate: the fit failed: {res.failure}", file=sys.stderr)
        return EXIT_NOT_MET
    return EXIT_OK


def _say(command: str):
    """Progress messages of ``command`` on stderr, so stdout stays machine readable."""
    return lambda msg: print(f"[flexctl {command}] {msg} ...", file=sys.stderr, flush=True)


def _design_args(p: argparse.ArgumentParser, kind: str) -> None:
    """The options of ``flexctl design KIND``: common ones, then that kind's own."""
    _arm_args(p)
    p.add_argument("--pose", type=_pose, default=DEFAULT_POSE, metavar="PHI,BETA",
                   help="design pose in rad (default: the paper's target 0.768,0.384)")
    if kind == "shaper":
        p.add_argument("--out", type=Path, metavar="FILE", help="write the shaper as JSON")
        g = p.add_argument_group("shaper")
        g.add_argument("--kind", dest="shaper_kind", choices=SHAPER_KINDS, default="zvd",
                       help="shaper kind (default zvd)")
        g.add_argument("--modes", type=int, default=1,
                       help="number of modes, lowest first (with --to: which mode; default 1)")
        g.add_argument("--tolerance", type=float, default=0.05,
                       help="EI vibration tolerance (default 0.05)")
        g.add_argument("--closed-loop", default="none", metavar="none|pd|FILE",
                       help="shape for the closed-loop modes of the paper's PD or of a gains "
                       "file's static controller (default: free-joint modes)")
        g.add_argument("--max-damping", type=float, default=None,
                       help="a mode rings, and is shaped, below this damping ratio (default: "
                       "flexctl.design.shaping.RINGING_DAMPING, 0.5); where none rings the "
                       "shaper is the identity and the command says so")
        g.add_argument("--to", type=_pose, metavar="PHI,BETA",
                       help="design robust over the poses from --pose to this pose")
        g.add_argument("--poses", type=int, default=9,
                       help="poses sampled from --pose to --to (default 9)")
        _json_arg(p)
        return
    ts_help = {"pd": "digital PD sample time in s (default: continuous)",
               "lqr": "sampled design's sample time in s (default: continuous)",
               "lqg": "sample time of the digital estimator and LQR in s (default 2e-3)",
               "mpc": "sample time in s (default 2e-3)"}
    p.add_argument("--sample-time", type=float, default=2e-3 if kind == "mpc" else None,
                   help=ts_help[kind])
    p.add_argument("--out", type=Path, metavar="FILE", help="write the gains as JSON")
    if kind == "mpc":
        _weight_args(p)
        g = p.add_argument_group("mpc")
        g.add_argument("--torque-limit", type=float, default=0.03,
                       help="|tau| limit of both joints in N m (default 0.03)")
        g.add_argument("--rate-limit", type=float, help="|dtau/dt| limit in N m/s (default none)")
        g.add_argument("--horizon", type=int, default=20, help="torque moves (default 20)")
        g.add_argument("--hold", type=_hold, default="lookahead", metavar="lookahead|N|N1,..",
                       help="samples each move is held over the prediction (default lookahead: "
                       "20 moves over 0.512 s at 2 ms)")
        g.add_argument("--design-modes", type=int,
                       help="design on a modal truncation keeping about this many flexible "
                       "modes per link (default: the full model)")
        g.add_argument("--measured", metavar="phi,gamma",
                       help="estimate the state with a Kalman filter on these encoders "
                       "(default: full state)")
        g.add_argument("--solver", choices=("daqp", "osqp"),
                       help="QP solver (default: daqp if installed)")
        _json_arg(p)
        return
    p.add_argument("--certify", action="store_true",
                   help="also certify the design over an uncertainty set (the default set, "
                   "or --uncertainty) and keep the certificate in the gains file")
    p.add_argument("--uncertainty", type=Path, metavar="FILE",
                   help="the set for --certify, as for 'flexctl certify'")
    p.add_argument("--disk-margin", type=float, metavar="ALPHA",
                   help="the disk margin --certify requires (default 0.3)")
    if kind == "pd":
        g = p.add_argument_group("pd")
        g.add_argument("--omega-hz", type=float, default=2.0,
                       help="rigid-spec natural frequency in Hz (default 2)")
        g.add_argument("--zeta", type=float, default=0.7, help="rigid-spec damping (default 0.7)")
        g.add_argument("--tune", action="store_true",
                       help="maximise the smallest closed-loop damping ratio, with --omega-hz "
                       "as the bandwidth floor")
        g.add_argument("--joint2", choices=("beta", "motor"), default="beta",
                       help="joint 2 feeds back beta (the paper, default) or the motor angle "
                       "gamma")
    else:
        g = _weight_args(p, lqg=kind == "lqg")
        g.add_argument("--cost", choices=("per-sample", "sampled"), default="per-sample",
                       help="sampled designs: weights applied per sample (default) or the "
                       "continuous cost integrated over each sample")
    if kind == "lqr":
        g.add_argument("--integral", action="store_true", help="integral action on the joints")
        g.add_argument("--no-antiwindup", action="store_true",
                       help="with --integral: no anti-windup (by default the integrator winds "
                       "back from the applied torque under a torque limit)")
        g.add_argument("--feedforward", choices=("none", "rigid"), default="rigid",
                       help="reference feedforward (default rigid: the rigid arm's computed "
                       "torque)")
        g = p.add_argument_group("gain schedule")
        g.add_argument("--schedule", type=int, metavar="N",
                       help="N designs on joint-2 angles over --schedule-range, gains "
                       "interpolated on the measured angle")
        g.add_argument("--schedule-range", type=_pair, default=(-np.pi, np.pi), metavar="A,B",
                       help="joint-2 angles beta - phi in rad spanned by --schedule (default "
                       "-pi,pi; a leading minus needs --schedule-range=-1,2)")
    if kind == "lqg":
        g = p.add_argument_group("sensors and estimator")
        g.add_argument("--noise-std", type=float, default=1e-4,
                       help="encoder noise in rad (default 1e-4)")
        g.add_argument("--encoder-bits", type=int, default=14,
                       help="encoder resolution in bits (default 14)")
        g.add_argument("--process-noise", type=float,
                       help="Kalman process noise intensity (default 3e-5; textbook 1e-3)")
        g.add_argument("--design-damping", type=float,
                       help="structural damping in s of the model the LQG is designed on, at "
                       "least (default 1e-4; textbook 0: the arm as given)")
        g.add_argument("--feedforward", choices=("none", "rigid"),
                       help="reference feedforward (default rigid: the rigid arm's computed "
                       "torque; textbook none)")
        g.add_argument("--preset", choices=LQG_PRESETS, default="certified",
                       help="defaults of the options above and of --tip-error, --torque: "
                       "'certified' (flexctl.certified_lqg, robust over the default "
                       "uncertainty set on the Table I arm at 2 ms) or 'textbook' (the LQR's "
                       "default weights, process noise 1e-3, the exact model)")
        g.add_argument("--seed", type=int, default=1, help="seed of the encoder noise (default 1)")
    _json_arg(p)


def _weight_args(p: argparse.ArgumentParser, lqg: bool = False) -> argparse._ArgumentGroup:
    g = p.add_argument_group("weights (Bryson: the acceptable size of each signal)")
    if lqg:  # the preset fills what is not given
        g.add_argument("--tip-error", type=float,
                       help="tip position error in m (default 0.05; textbook 0.01)")
    else:
        g.add_argument("--tip-error", type=float, default=0.01,
                       help="tip position error in m (default 0.01)")
    g.add_argument("--joint-angle", type=float, default=0.1,
                   help="joint angle error in rad (default 0.1)")
    g.add_argument("--deflection", type=float, default=0.01,
                   help="link deflection in m (default 0.01)")
    g.add_argument("--joint-rate", type=float, default=1.0,
                   help="joint rate in rad/s (default 1)")
    if lqg:
        g.add_argument("--torque", type=float,
                       help="torque in N m (default 0.02; textbook 0.05)")
    else:
        g.add_argument("--torque", type=float, default=0.05,
                       help="torque in N m (default 0.05)")
    return g


def _certify_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--uncertainty", type=Path, metavar="FILE",
                   help="the set as TOML or JSON: items as [lo, hi] or {values = [...]}, "
                   "delay_samples, poses, an optional [requirements] table (default: the "
                   "default set)")
    p.add_argument("--disk-margin", type=float, metavar="ALPHA",
                   help="required disk margin at the plant input (default 0.3, or the file's)")
    p.add_argument("--mesh", type=_elements, metavar="N[,M]",
                   help="also certify on arms of this finer mesh (output-feedback laws)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flexctl",
        description="Control design for the planar two-link flexible arm: simulate the "
        "paper's maneuver, design PD/LQR/LQG, compare them on the nonlinear plant.",
    )
    parser.add_argument("--version", action="version", version=f"flexctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    _add_demo(sub)
    _add_simulate(sub)
    _add_design(sub)
    _add_certify(sub)
    _add_compare(sub)
    _add_export_c(sub)
    _add_plan(sub)
    _add_modes(sub)
    _add_calibrate(sub)
    _add_kernels(sub)
    return parser


def _add_demo(sub) -> None:
    """The ``flexctl demo`` command."""
    p = sub.add_parser("demo", help="the main job: paper maneuver, PD vs LQR vs LQG, files",
                       description="Simulate the paper's maneuver with the reference PD, tune "
                       "a PD against the flexibility, design an LQR and an LQG (hub encoders "
                       "only), compare them on the nonlinear plant and write figures (PNG), "
                       "the table (CSV) and gains (JSON).")
    _arm_args(p)
    p.add_argument("--out", type=Path, default=Path("flexctl-out"),
                   help="output folder (default ./flexctl-out)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    _json_arg(p)
    p.set_defaults(func=cmd_demo)


def _add_simulate(sub) -> None:
    """The ``flexctl simulate`` command."""
    p = sub.add_parser("simulate", help="closed-loop simulation on the nonlinear arm",
                       description="Simulate a maneuver with the reference PD, your PD gains "
                       "or a controller from a gains file.")
    _arm_args(p)
    _maneuver_args(p)
    p.add_argument("--gains", type=Path, metavar="FILE", help="controller from a gains file")
    p.add_argument("--kp", type=_pair, metavar="KP1,KP2", help="PD gains in N m/rad")
    p.add_argument("--kd", type=_pair, metavar="KD1,KD2", help="PD gains in N m s/rad")
    p.add_argument("--sample-time", type=float, help="digital PD sample time in s")
    p.add_argument("--on-arm", action="store_true",
                   help="run the gains file's design on the arm of --arm / --elements even "
                   "though it was designed for another (the mismatch is printed); a "
                   "full-state law needs the same states")
    p.add_argument("--shaper", type=Path, metavar="FILE",
                   help="shape the reference with a shaper file (flexctl design shaper --out)")
    _sim_args(p)
    p.add_argument("--csv", type=Path, metavar="FILE", help="write the time history as CSV")
    p.add_argument("--plot", type=Path, metavar="FILE", help="write an overview figure (PNG)")
    _json_arg(p)
    p.set_defaults(func=cmd_simulate)


def _add_design(sub) -> None:
    """The ``flexctl design`` command."""
    p = sub.add_parser("design", help="design a PD, LQR or LQG and write its gains",
                       description="Design a controller on the linear model at a pose; "
                       "'flexctl design KIND --help' lists the options of that kind.")
    kinds = p.add_subparsers(dest="kind", metavar="KIND", required=True)
    for kind, help_, desc in (
        ("pd", "joint PD from a rigid-body spec, or tuned against the flexible modes",
         "Joint PD gains kp = I omega_n^2, kd = 2 zeta omega_n I on each rigid joint "
         "inertia, or (--tune) the rigid spec that maximises the smallest closed-loop "
         "damping ratio of the flexible linear model."),
        ("lqr", "LQR state feedback (Bryson weights), continuous or sampled",
         "LQR state feedback on the flexible linear model; weights by Bryson's rule "
         "(the acceptable size of each signal group)."),
        ("lqg", "LQR on a Kalman estimate from the hub encoders (sampled)",
         "LQR state feedback on a Kalman filter that reads the two motor encoders only; "
         "sampled (2 ms unless --sample-time is given)."),
        ("mpc", "model predictive control with torque (and rate) limits (sampled)",
         "Linear MPC on the arm's linearisation at --pose: torque limits as a design input, "
         "the LQR's Riccati solution as terminal cost, solved by DAQP or OSQP each sample "
         "(pip install 'flexctl[mpc]'); the verdict is that of its unconstrained law."),
        ("shaper", "input shaper (ZV, ZVD, ZVDD, EI) for the arm's modes at a pose",
         "An input shaper for the lowest modes at --pose (free joints, or the closed loop "
         "of --closed-loop), or robust over the poses from --pose to --to; --out writes a "
         "shaper file for 'flexctl simulate --shaper'."),
    ):
        k = kinds.add_parser(kind, help=help_, description=desc)
        _design_args(k, kind)
        k.set_defaults(func=cmd_design)

    k = kinds.add_parser("robust", help="the best certified output-feedback law over an "
                         "uncertainty set (exit 3 if none)",
                         description="Try the synthesis routes (collocated PD, H-infinity, "
                         "LQG on the encoders phi and gamma, LQG on a reduced model), certify "
                         "each over the uncertainty "
                         "set and write the best-performing certified one. Exit code 3 when no "
                         "candidate meets the requirements (the closest is reported, nothing "
                         "is written).")
    _arm_args(k)
    k.add_argument("--pose", type=_pose, default=DEFAULT_POSE, metavar="PHI,BETA",
                   help="design pose in rad (default: the paper's target 0.768,0.384)")
    k.add_argument("--sample-time", type=float, default=2e-3, help="sample time in s (2e-3)")
    _certify_args(k)
    k.add_argument("--routes", metavar="R1,R2",
                   help="restrict the routes (collocated_pd, hinf, lqg, lqg_reduced; default all)")
    k.add_argument("--feedforward", choices=("computed", "rigid", "none"), default="computed",
                   help="reference feedforward of the H-infinity route (default computed: the "
                   "rigid arm's computed torque along the reference; rigid: its inertia at "
                   "the design pose times the reference accelerations); outside the loop, so "
                   "the certificate is the same")
    k.add_argument("--out", type=Path, metavar="FILE",
                   help="write the certified law's gains (with its certificate) as JSON")
    k.add_argument("--quiet", action="store_true", help="no progress output")
    _json_arg(k)
    k.set_defaults(func=cmd_design_robust)


def _add_certify(sub) -> None:
    """The ``flexctl certify`` command."""
    p = sub.add_parser("certify", help="check a controller over an uncertainty set (exit 3 if "
                       "not robust)",
                       description="Check the controller of a gains file at every point of an "
                       "uncertainty set (payload, damping, stiffness, delay, poses; default: "
                       "payload 0-10 g, structural damping 1e-4 to 1e-3 s, EI x 0.9-1.1, a delay "
                       "of 0 or 1 sample, five poses) against the requirements: robust, fragile "
                       "or unstable, with the worst point of each. Exit code 3 unless robust.")
    p.add_argument("gains", type=Path, metavar="GAINS.json", help="gains file")
    _arm_args(p)
    _certify_args(p)
    p.add_argument("--grid", type=int, default=3, metavar="N",
                   help="values per range, ends included (default 3)")
    p.add_argument("--table", type=Path, metavar="FILE", help="write every point as CSV")
    p.add_argument("--write", action="store_true",
                   help="store the certificate in the gains file (metadata.certificate)")
    _json_arg(p)
    p.set_defaults(func=cmd_certify)


def _add_compare(sub) -> None:
    """The ``flexctl compare`` command."""
    p = sub.add_parser("compare", help="compare controllers on the same maneuver",
                       description="Run controllers from gains files (default: the reference "
                       "PD, the tuned PD, LQR and LQG) on one maneuver (default: the paper's "
                       "motion as a 1 s quintic, simulated for 2 s) and tabulate the metrics. "
                       "A run that does not stay bounded up to --t-final (a divergence, or a "
                       "link deflecting beyond the small-deflection range) is marked and its "
                       "metrics left out; each design's linear closed loop is checked at the "
                       "start, the end and the largest relative angle of the maneuver.")
    _arm_args(p)
    _maneuver_args(p, profile="quintic", t_final=2.0)
    p.add_argument("--gains", type=Path, nargs="+", metavar="FILE",
                   help="gains files, one per controller")
    p.add_argument("--torque-limit", type=_pair, metavar="T1,T2", help="torque limits in N m")
    p.add_argument("--settle-band", type=float, default=1e-3, metavar="M",
                   help="tip settling band in m (default 1e-3)")
    p.add_argument("--residual-window", type=float, default=1.0, metavar="S",
                   help="residual window after the maneuver in s (default 1; --t-final must "
                   "cover it)")
    p.add_argument("--on-arm", action="store_true",
                   help="run the gains files' designs on the arm of --arm / --elements even "
                   "though they were designed for another (the mismatch is printed)")
    p.add_argument("--shaping", action="store_true",
                   help="compare PD, PD + ZVD, fixed LQR, scheduled LQR and scheduled LQR + "
                   "ZVD (shapers robust over the poses crossed; e.g. --end 0,2.5); "
                   "--t-final is then the time simulated after the last move ends")
    p.add_argument("--out", type=Path, metavar="DIR", help="write comparison.csv and .png")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    _json_arg(p)
    p.set_defaults(func=cmd_compare)


def _add_export_c(sub) -> None:
    """The ``flexctl export-c`` command."""
    p = sub.add_parser("export-c", help="write C99 code of a sampled controller",
                       description="Write NAME.h and NAME.c (C99, no dynamic memory, only "
                       "<math.h> and <string.h>) of the controller in a gains file, and print "
                       "its operation count per sample. An MPC is written as the folder "
                       "DIR/NAME: its step around the QP solver OSQP generates (pip install "
                       "'flexctl[mpc]'), compiled and run in closed loop at export to measure "
                       "its worst-case solver iterations and time per step.")
    p.add_argument("gains", type=Path, metavar="GAINS.json", help="gains file")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--name", default="flexctl_ctrl",
                   help="prefix of the files and C symbols (default flexctl_ctrl)")
    p.add_argument("--real", choices=("double", "float"), default="double",
                   help="real type (default double)")
    p.add_argument("--torque-limit", type=_pair, metavar="T1,T2",
                   help="torque limits in N m (default: the gains file's)")
    p.add_argument("--reduce", type=int, metavar="K",
                   help="export an LQG reduced to K states (balanced truncation)")
    p.add_argument("--force", action="store_true",
                   help="replace existing files, and write the code of a law whose closed loop "
                   "is not stable")
    _json_arg(p)
    p.set_defaults(func=cmd_export_c)


def _add_plan(sub) -> None:
    """The ``flexctl plan`` command."""
    p = sub.add_parser("plan", help="minimum-time rest-to-rest maneuver under a torque limit",
                       description="Plan the minimum-time motion from --start to --end under "
                       "the torque limit that leaves the kept flexible modes at rest (linear "
                       "programs on the reduced sampled model), report the rigid arm's minimum "
                       "time beside it, optionally track it on the nonlinear arm.")
    _arm_args(p)
    p.add_argument("--start", type=_pair, default=(0.0, 0.0), metavar="PHI,BETA",
                   help="start pose in rad (default 0,0)")
    p.add_argument("--end", type=_pair, default=DEFAULT_POSE, metavar="PHI,BETA",
                   help="end pose in rad (default 0.768,0.384)")
    p.add_argument("--torque-limit", type=float, default=0.03,
                   help="|tau| limit of both joints in N m (default 0.03)")
    p.add_argument("--residual-tip", type=float, default=1e-3,
                   help="tip distance in m the plan may leave at its end (default 1e-3)")
    p.add_argument("--design-modes", type=int, default=2,
                   help="flexible modes kept per link (default 2)")
    p.add_argument("--sample-time", type=float, default=2e-3,
                   help="torque hold and tracker sample time in s (default 2e-3)")
    p.add_argument("--margin", type=float, default=0.9,
                   help="share of the limit the plan uses (default 0.9)")
    p.add_argument("--simulate", action="store_true",
                   help="track the plan with the LQR on the nonlinear arm and report the tip")
    p.add_argument("--settle", type=float, default=1.0,
                   help="with --simulate: seconds simulated after the planned end (default 1)")
    p.add_argument("--out", type=Path, metavar="FILE.csv", help="write the feedforward as CSV")
    _json_arg(p)
    p.set_defaults(func=cmd_plan)


def _add_modes(sub) -> None:
    """The ``flexctl modes`` command."""
    p = sub.add_parser("modes", help="natural frequencies at a pose (and across the workspace)",
                       description="Natural frequencies with the joints free and locked.")
    _arm_args(p)
    p.add_argument("--pose", type=_pose, default=DEFAULT_POSE, metavar="PHI,BETA",
                   help="pose in rad (default: the paper's target 0.768,0.384, as for design)")
    p.add_argument("--count", type=int, default=6, help="number of modes to list (default 6)")
    p.add_argument("--sweep", type=int, default=0, metavar="N",
                   help="also sweep N joint-2 angles over [-pi, pi]")
    p.add_argument("--joints", choices=("free", "locked"), default="free",
                   help="joint condition of the sweep (default free)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    _json_arg(p)
    p.set_defaults(func=cmd_modes)


def _add_calibrate(sub) -> None:
    """The ``flexctl calibrate`` command."""
    p = sub.add_parser("calibrate", help="fit arm parameters to measured experiments",
                       description="Fit parameters of the arm file to experiment CSV files "
                       "and write the calibrated arm (every field). A time series has columns "
                       "t, tau1, tau2, optional phi_ref, beta_ref, and measured outputs named "
                       "as in the output catalogue; a frequency response has a column f (Hz) "
                       "and OUTPUT_INPUT_re/_im or _mag/_phase (degrees) per channel, e.g. "
                       "tip_acceleration_tau1_mag, with a '# pose = phi, beta' line before the "
                       "header. Closed-loop records need the controller that ran them "
                       "(--gains). A fit whose RMS residual in any channel is more than 10 "
                       "times that channel's noise does not explain its data: it is reported "
                       "as failed, nothing is written (unless --write-anyway) and the exit "
                       "code is 3.")
    _arm_args(p)
    p.add_argument("--data", type=Path, action="append", required=True, metavar="CSV",
                   help="experiment CSV file, time series or frequency response (repeat for "
                   "several experiments)")
    p.add_argument("--fit", required=True, metavar="NAMES",
                   help="comma-separated parameters, e.g. flexural_rigidity,hub_inertia "
                   "(field[1] or field[2] for one link)")
    p.add_argument("--gains", type=Path, metavar="FILE",
                   help="gains file of the controller that ran the experiments (closed loop)")
    p.add_argument("--outputs", metavar="NAMES",
                   help="comma-separated measured columns of time series to fit (default: all "
                   "in the file)")
    p.add_argument("--pose", type=_pose, metavar="PHI,BETA",
                   help="pose in rad at the first sample (default: read from the data)")
    p.add_argument("--sample-time", type=float, help="sample time in s (checked against t)")
    p.add_argument("--initial-state", metavar="NAME=VALUE,...",
                   help="states at the first sample of a time series other than rest at the "
                   "pose, by state name, e.g. dphi=0.2,dU2_3=0.3 (rad/s, m/s)")
    p.add_argument("--max-nfev", type=int, default=50, help="most model evaluations (50)")
    p.add_argument("--init", choices=("auto", "start", "modes"), default="auto",
                   help="start of the fit: the arm file, or first a match of the model's "
                   "natural frequencies to the measured resonance peaks (auto: modes when a "
                   "frequency response or open-loop record shows peaks)")
    p.add_argument("--noise", metavar="NAME=STD,...",
                   help="noise standard deviation of channels in SI units, e.g. "
                   "phi=1e-4,tau1=1e-3 (default: estimated from each record, at least its "
                   "quantisation step over sqrt(12))")
    p.add_argument("--out", type=Path, metavar="FILE",
                   help="write the calibrated arm (.toml or .json); not written for a failed "
                   "fit")
    p.add_argument("--write-anyway", action="store_true",
                   help="write --out even when the fit fails")
    p.add_argument("--plot", type=Path, metavar="FILE",
                   help="write measured vs model before and after (PNG, PDF or SVG)")
    _json_arg(p)
    p.set_defaults(func=cmd_calibrate)


def _add_kernels(sub) -> None:
    """The ``flexctl kernels`` command."""
    p = sub.add_parser("kernels", help="the compiled kernels shipped with the package",
                       description="Say which kernels compiled at install this installation "
                       "uses (pip install . compiles them, so that a first run compiles "
                       "nothing), or compile them again, e.g. after numba was upgraded.")
    p.add_argument("--build", nargs="?", const="", type=str, metavar="DIR",
                   help="compile the kernels into DIR (default: the package's own folder; "
                   "elsewhere, point FLEXCTL_KERNELS at it)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    _json_arg(p)
    p.set_defaults(func=cmd_kernels)


def _option_names(parser: argparse.ArgumentParser) -> dict[str, str]:
    """``dest -> --option`` of every option of a parser and its subcommands."""
    out: dict[str, str] = {}
    for action in parser._actions:
        longs = [o for o in action.option_strings if o.startswith("--")]
        if longs and action.dest not in out:
            out[action.dest] = longs[0]
        if isinstance(action, argparse._SubParsersAction):  # the subcommands' options
            for sub in action.choices.values():
                for dest, option in _option_names(sub).items():
                    out.setdefault(dest, option)
    return out


def cli_message(text: str, args: argparse.Namespace,
                options: dict[str, str] | None = None) -> str:
    """``text`` with the Python keywords of this command's options named as options.

    A library error says ``t_final must be > 0`` or ``force=True replaces them``; on the
    command line that is ``--t-final must be > 0``, ``--force replaces them``. Keywords
    with an underscore are renamed wherever they stand alone, one-word ones only as
    ``name=True``; ``options`` maps a keyword to its option (default: the parser's).
    """
    import re

    options = _option_names(build_parser()) if options is None else options
    for dest, value in vars(args).items():
        option = options.get(dest)
        if option is None or value is None:
            continue
        text = re.sub(rf"(?<![\w.-]){dest}=True\b", option, text)
        if "_" in dest:
            text = re.sub(rf"(?<![\w./-]){dest}(?=[\s,;:)]|$)", option, text)
    return text


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush does not fail."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # pragma: no cover - no real stdout
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 on success)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed usage or help
        return int(exc.code or 0)
    try:
        # numerical warnings of extreme inputs would break the one-line contract; the
        # results they concern are checked (stability, solver status) and reported instead
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            code = int(args.func(args))
        sys.stdout.flush()  # a closed pipe shows here, not at the interpreter's exit
        return code
    except BrokenPipeError:  # `flexctl ... | head`: the reader is gone; end as cat does
        _silence_stdout()
        return EXIT_PIPE
    except ArithmeticError as exc:  # an overflow or a division by zero deep down
        what = exc.args[-1] if exc.args else type(exc).__name__
        print(f"flexctl {args.command}: error: a number went out of range in the computation "
              f"({type(exc).__name__}: {one_line(what)}); an input is beyond what the model "
              "computes", file=sys.stderr)
        return EXIT_ERROR
    except (FlexctlError, OSError, ValueError) as exc:
        print(f"flexctl {args.command}: error: {cli_message(one_line(exc), args)}",
              file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("flexctl: interrupted", file=sys.stderr)
        return 130
    except (Exception, MemoryError) as exc:  # a failure deeper down: still one line
        print(f"flexctl {args.command}: error: {type(exc).__name__}: "
              f"{cli_message(one_line(exc), args)}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
