"""The stability section of a gains file: computed on save, recomputed on load.

A gains file stores a stability verdict of its closed loop (the linear loop on the
stored arm at the design pose). The verdict is derived data: a file whose gains,
sample time or estimator were edited after it was written would carry a verdict
about another controller. :func:`check_stored_verdict` recomputes the closed-loop
eigenvalues from the file's own matrices and arm, and refuses a file whose stored
verdict or spectral radius (or largest real part) they contradict, naming both.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import GainsFileError, ParameterError
from ..model.arm import FlexibleArm
from ..sim.controllers import Controller

__all__ = ["VERDICT_CHOICES", "stability_section", "check_stored_verdict"]

#: What :func:`flexctl.load_gains` does with the stored verdict: ``"check"`` refuses a
#: file it contradicts, ``"recompute"`` loads it with the recomputed section.
VERDICT_CHOICES = ("check", "recompute")
#: Relative difference of the stored and the recomputed spectral radius (or largest real
#: part) above which they are about different loops; eigenvalues of the same matrices
#: agree to round-off (1e-15 relative) on every platform.
VALUE_RTOL = 1e-6


def stability_section(controller: Controller, arm: FlexibleArm | None,
                      pose: list[float] | tuple[float, float]) -> dict[str, Any]:
    """The stability section: closed-loop eigenvalues, and :func:`flexctl.analyze`'s summary.

    Parameters
    ----------
    controller : Controller
    arm : FlexibleArm or None
        Without an arm the verdict is ``"unknown"``.
    pose : (float, float)
        (phi, beta) in rad.
    """
    if arm is None:
        return {"verdict": "unknown", "reason": "no arm stored with the gains"}
    from ..design.analysis import analyze
    from ..design.closed_loop import stability_verdict

    try:
        out = stability_verdict(arm, controller, tuple(pose))
    except (ParameterError, ValueError, np.linalg.LinAlgError) as exc:
        raise GainsFileError(f"cannot check the closed loop on the given arm: {exc}") from exc
    try:
        summary = analyze(arm, controller, tuple(pose)).summary()
    except ParameterError:  # a kind analyze does not model: the eigenvalues alone
        return out
    out["verdict"] = "stable" if summary["stable"] else (
        "marginal" if out["verdict"] == "marginal" else "unstable")
    out.update({k: summary[k] for k in ("delay", "least_damped", "sensitivity_peak",
                                        "disk_margin", "warnings")})
    return out


def _describe(section: dict[str, Any]) -> str:
    value = section.get("value")
    measure = str(section.get("measure", "value")).replace("_", " ")
    number = f" ({measure} {value:.6g})" if isinstance(value, (int, float)) and not \
        isinstance(value, bool) else ""
    return f"{section.get('verdict')!r}{number}"


def check_stored_verdict(controller: Controller, arm: FlexibleArm | None,
                         stored: dict[str, Any] | None, pose: tuple[float, float] | None,
                         where: str, mode: str = "check") -> dict[str, Any] | None:
    """The stability section to trust: the stored one if the matrices agree with it.

    Parameters
    ----------
    controller : Controller
        As rebuilt from the file.
    arm : FlexibleArm or None
        The stored arm; without one there is nothing to recompute.
    stored : dict or None
        The file's stability section.
    pose : (float, float) or None
        The design pose in rad (the stored section's own pose first).
    where : str
        The file, for the message.
    mode : {"check", "recompute"}
        ``"check"``: refuse a contradicted verdict; ``"recompute"``: return the
        recomputed section, the stored one under ``"stored"``.

    Raises
    ------
    GainsFileError
        In ``"check"`` mode, if the recomputed eigenvalues contradict the stored
        verdict; the message names the file and both verdicts.
    """
    if mode not in VERDICT_CHOICES:
        raise ParameterError(f"verdict must be one of {VERDICT_CHOICES}; got {mode!r}")
    if arm is None or not isinstance(stored, dict):
        return stored
    from ..design.closed_loop import stability_verdict

    at = stored.get("pose") if isinstance(stored.get("pose"), list) else None
    at = tuple(float(p) for p in (at or pose or (0.0, 0.0)))
    if mode == "recompute":
        return {**stability_section(controller, arm, at), "stored": stored}
    try:
        now = stability_verdict(arm, controller, at)
    except (ParameterError, ValueError, np.linalg.LinAlgError) as exc:
        raise GainsFileError(f"{where}: cannot recompute the stored stability verdict from "
                             f"the file's matrices and arm: {exc}") from None
    value = stored.get("value")
    agrees = stored.get("measure") == now["measure"] and isinstance(value, (int, float)) \
        and not isinstance(value, bool) and \
        abs(float(value) - now["value"]) <= VALUE_RTOL * max(1.0, abs(now["value"]))
    if stored.get("verdict") == "stable":  # analyze may call a stable-by-eigenvalues loop
        agrees = agrees and now["verdict"] != "unstable"  # undamped, never the other way
    elif stored.get("verdict") not in ("unstable", "marginal"):
        agrees = False
    if agrees:
        return stored
    full = stability_section(controller, arm, at)
    raise GainsFileError(f"{where}: the stored stability verdict {_describe(stored)} is not "
                         f"the one of the file's matrices and arm, {_describe(full)}: the "
                         f"file was edited after it was written; design it again (or load "
                         f"it with verdict='recompute')")
