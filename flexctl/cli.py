"""The ``flexctl`` command line: demo, simulate, design, compare, modes.

Every command takes ``--help``. Errors in the input (unknown option,
unreadable or invalid file, impossible parameter) print one line on stderr
and return a non-zero exit code; nothing is left half-written.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .errors import FlexctlError
from .files import load_arm_parameters
from .maneuver import PROFILES, Maneuver
from .model import FlexibleArm
from .parameters import ArmParameters

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_ERROR, EXIT_USAGE = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr (exit code 2)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def _pair(text: str) -> tuple[float, float]:
    parts = text.replace(",", " ").split()
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected two numbers 'PHI,BETA'; got {text!r}")
    try:
        return float(parts[0]), float(parts[1])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected two numbers; got {text!r}") from exc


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


def _maneuver_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--start", type=_pair, default=(0.0, 0.0), metavar="PHI,BETA",
                   help="start pose in rad (default 0,0)")
    p.add_argument("--end", type=_pair, default=(0.768, 0.384), metavar="PHI,BETA",
                   help="target pose in rad (default: the paper's 0.768,0.384)")
    p.add_argument("--profile", choices=PROFILES, default="step",
                   help="reference profile (default: step, as in the paper)")
    p.add_argument("--duration", type=float, default=1.0,
                   help="duration of a smooth profile in s (default 1.0)")
    p.add_argument("--t-final", type=float, default=1.5, help="simulated time in s (default 1.5)")
    p.add_argument("--dt-out", type=float, default=1e-3, help="output spacing in s (default 1e-3)")


def _json_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true",
                   help="print machine-readable JSON on stdout instead of text")


def load_arm(args: argparse.Namespace) -> FlexibleArm:
    """The arm of ``--arm`` / ``--elements`` (the paper's arm by default)."""
    params = load_arm_parameters(args.arm) if args.arm is not None else ArmParameters()
    if getattr(args, "elements", None) is not None:
        params = params.replace(n_elements=args.elements)
    return FlexibleArm(params)


def maneuver_from(args: argparse.Namespace) -> Maneuver:
    duration = 0.0 if args.profile == "step" else args.duration
    return Maneuver(start=args.start, end=args.end, duration=duration, profile=args.profile)


def _emit(args: argparse.Namespace, data: dict[str, Any], text: str) -> None:
    if args.json:
        print(json.dumps(data, indent=2, default=_jsonable))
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
def cmd_modes(args: argparse.Namespace) -> int:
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
    if args.sweep:
        theta2 = np.linspace(-np.pi, np.pi, args.sweep)
        rows = []
        for i, th in enumerate(theta2):
            rows.append(arm.natural_frequencies(0.0, th, joints=args.joints)[:k])
            _progress(args, i + 1, theta2.size, "sweep")
        data["sweep"] = {"theta2_rad": theta2, "joints": args.joints, "hz": np.array(rows)}
        lines.append(f"sweep over theta2 = beta - phi ({args.joints} joints): first mode "
                     f"{np.min(rows, axis=0)[0]:.3f} .. {np.max(rows, axis=0)[0]:.3f} Hz")
    _emit(args, data, "\n".join(lines))
    return EXIT_OK


def _progress(args: argparse.Namespace, i: int, n: int, what: str) -> None:
    """Progress on stderr, so stdout stays machine readable."""
    if not getattr(args, "quiet", False):
        end = "\n" if i == n else ""
        print(f"\r{what}: {i}/{n}", end=end, file=sys.stderr, flush=True)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flexctl",
        description="Control design for the planar two-link flexible arm: simulate the "
        "paper's maneuver, design PD/LQR/LQG, compare them on the nonlinear plant.",
    )
    parser.add_argument("--version", action="version", version=f"flexctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("modes", help="natural frequencies at a pose (and across the workspace)",
                       description="Natural frequencies with the joints free and locked.")
    _arm_args(p)
    p.add_argument("--pose", type=_pair, default=(0.0, 0.0), metavar="PHI,BETA",
                   help="pose in rad (default 0,0)")
    p.add_argument("--count", type=int, default=6, help="number of modes to list (default 6)")
    p.add_argument("--sweep", type=int, default=0, metavar="N",
                   help="also sweep N joint-2 angles over [-pi, pi]")
    p.add_argument("--joints", choices=("free", "locked"), default="free",
                   help="joint condition of the sweep (default free)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    _json_arg(p)
    p.set_defaults(func=cmd_modes)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 on success)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed usage or help
        return int(exc.code or 0)
    try:
        return int(args.func(args))
    except (FlexctlError, OSError, ValueError) as exc:
        print(f"flexctl {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("flexctl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
