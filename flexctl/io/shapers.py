"""Input shapers as JSON files: save, load back exactly, refuse bad files.

A shaper file is one JSON object (schema version 1)::

    {
      "schema_version": 1,
      "flexctl_version": "0.1.0",
      "kind": "shaper",
      "shaper": {"type": "Shaper", "kind": "zvd", "times": [0.0, ...],
                 "amplitudes": [...], "frequencies_hz": [...], "damping": [...],
                 "vibration_tolerance": null, "metadata": {"pose": [...], ...}},
      "arm": {...} or null
    }

``times`` are in s (the first 0, ascending), ``amplitudes`` sum to 1, the
design frequencies are in Hz. ``flexctl simulate --shaper FILE`` convolves the
maneuver's reference with it. Writes are atomic and read back before the file
is replaced.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from ..design.shaping import Shaper
from ..errors import GainsFileError, ParameterError, one_line
from ..model.arm import FlexibleArm
from ..model.parameters import ArmParameters
from .files import (
    TABLE_MAX_BYTES,
    atomic_write_text,
    read_json_file,
)

__all__ = ["SHAPER_SCHEMA_VERSION", "MAX_IMPULSES", "save_shaper", "load_shaper"]

#: Version of the layout written by :func:`save_shaper`.
SHAPER_SCHEMA_VERSION = 1
#: Most impulses a shaper file may hold (a shaper of every mode up to 1 kHz has tens; each
#: impulse is a copy of the reference the simulation evaluates at every step).
MAX_IMPULSES = 1000
_KEYS = ("schema_version", "flexctl_version", "kind", "shaper", "arm")
_NUMBER_LISTS = ("times", "amplitudes", "frequencies_hz", "damping")


def _check_shaper_section(d: Any, where: str) -> None:
    """Types, lengths and values of the ``shaper`` section, before :meth:`Shaper.from_dict`."""
    if not isinstance(d, dict):
        raise GainsFileError(f"{where}: shaper must be a JSON object; got "
                             f"{type(d).__name__}")
    for key in _NUMBER_LISTS:
        if key not in d:
            continue
        v = d[key]
        if not isinstance(v, list) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise GainsFileError(f"{where}: shaper.{key} must be a list of numbers")
        if len(v) > MAX_IMPULSES:
            raise GainsFileError(f"{where}: shaper.{key} has {len(v)} entries; at most "
                                 f"{MAX_IMPULSES}")
    for key in ("kind", "type"):
        if key in d and not isinstance(d[key], str):
            raise GainsFileError(f"{where}: shaper.{key} must be a string")
    vt = d.get("vibration_tolerance")
    if vt is not None and (isinstance(vt, bool) or not isinstance(vt, (int, float))):
        raise GainsFileError(f"{where}: shaper.vibration_tolerance must be null or a number")
    if d.get("metadata") is not None and not isinstance(d["metadata"], dict):
        raise GainsFileError(f"{where}: shaper.metadata must be null or a JSON object")


def _parse(doc: Any, where: str) -> tuple[Shaper, ArmParameters | None]:
    if not isinstance(doc, dict):
        raise GainsFileError(f"{where}: top level must be a JSON object")
    missing = [k for k in _KEYS if k not in doc]
    unknown = sorted(set(doc) - set(_KEYS))
    if missing or unknown:
        raise GainsFileError(f"{where}: " + "; ".join(
            part for part in (f"missing key(s) {', '.join(missing)}" if missing else "",
                              f"unknown key(s) {', '.join(unknown)}" if unknown else "")
            if part))
    if doc["kind"] != "shaper":
        raise GainsFileError(f"{where}: kind must be 'shaper'; got "
                             f"{one_line(repr(doc['kind']))[:60]} (a gains file goes to "
                             "--gains)")
    sv = doc["schema_version"]
    if isinstance(sv, bool) or not isinstance(sv, int):
        raise GainsFileError(f"{where}: schema_version must be an integer; got "
                             f"{one_line(repr(sv))[:60]}")
    if sv != SHAPER_SCHEMA_VERSION:
        raise GainsFileError(f"{where}: unsupported schema_version {sv} (this flexctl reads "
                             f"{SHAPER_SCHEMA_VERSION})")
    if not isinstance(doc["flexctl_version"], str):
        raise GainsFileError(f"{where}: flexctl_version must be a string")
    if doc["arm"] is not None and not isinstance(doc["arm"], dict):
        raise GainsFileError(f"{where}: arm must be null or a JSON object")
    _check_shaper_section(doc["shaper"], where)
    try:
        shaper = Shaper.from_dict(doc["shaper"])
        params = None if doc["arm"] is None else ArmParameters.from_dict(doc["arm"])
    except (ParameterError, TypeError, ValueError, KeyError, AttributeError,
            ArithmeticError) as exc:  # whatever a validator let through still names the file
        raise GainsFileError(f"{where}: invalid shaper file: {one_line(exc)}") from None
    return shaper, params


def save_shaper(path: str | os.PathLike, shaper: Shaper, *,
                arm: FlexibleArm | ArmParameters | None = None) -> Path:
    """Write a shaper to a JSON file, atomically.

    Parameters
    ----------
    path : path-like
    shaper : Shaper
    arm : FlexibleArm or ArmParameters, optional
        The arm it was designed for (stored for reference).

    Returns
    -------
    pathlib.Path
    """
    from .. import __version__

    if not isinstance(shaper, Shaper):
        raise GainsFileError(f"shaper must be a Shaper; got {type(shaper).__name__}")
    if isinstance(arm, FlexibleArm):
        arm = arm.params
    doc = {"schema_version": SHAPER_SCHEMA_VERSION, "flexctl_version": __version__,
           "kind": "shaper", "shaper": shaper.to_dict(),
           "arm": None if arm is None else arm.to_dict()}
    try:
        text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise GainsFileError(f"cannot write {os.fspath(path)}: {exc}") from exc
    _parse(json.loads(text), os.fspath(path))
    return atomic_write_text(path, text)


def load_shaper(path: str | os.PathLike) -> Shaper:
    """Read a shaper file written by :func:`save_shaper`.

    The file is read as strictly as a gains file: duplicate keys, NaN or infinite
    numbers, a ``schema_version`` that is not an integer, mistyped sections and more
    than :data:`MAX_IMPULSES` impulses are refused, and so is a file larger than
    :data:`~flexctl.io.files.TABLE_MAX_BYTES` (1 MiB).

    Raises
    ------
    GainsFileError
        If the file is unreadable, not JSON or not a valid shaper file; one line
        naming the file. No other exception class leaves this function.
    """
    where = os.fspath(path)
    doc = read_json_file(path, TABLE_MAX_BYTES, "shaper file", GainsFileError)
    return _parse(doc, where)[0]
