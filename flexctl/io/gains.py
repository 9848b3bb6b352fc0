"""Controller designs as JSON gains files: save, load back exactly, refuse bad files.

A gains file is one JSON object (schema version 2; documented completely in
``docs/gains_schema.md``, which is enough to implement the controller from)::

    {
      "schema_version": 2, "flexctl_version": "0.1.0", "kind": "lqr", "sample_time": 0.002,
      "law": {"summary": "tau = u0 + tau_ff(t) - K (x - x_ref(t)) - Ki z",
              "state": [...], "measured": [...], "steps": [... in execution order ...]},
      "signals": {"U1_3": {"unit": "m", "meaning": "transverse deflection of link 1 ..."}},
      "measurements": {"signals": [...], "scaling": {...}, "noise_std": ...},
      "reference": {"signals": ["phi_ref", ...], "source": ..., "target": null},
      "feedforward": {"type": "none"} or {"type": "rigid", "formula": [...], "constants": {...}},
      "limits": {"torque": null or [l1, l2], "saturation": ..., "anti_windup": ...},
      "gains": {"K": {"rows": ["tau1", "tau2"], "cols": ["U1_1", ...], "data": [[...]]},
                "Ki": ...},
      "estimator": null or {...},
      "settings": {...kind-specific...},
      "design": {"pose": [0.0, 0.0], "pose_source": "operating_point",
                 "operating_point": {...}, "weights": {...}},
      "stability": {"verdict": "stable", "measure": "spectral_radius", "value": 0.98, ...},
      "arm": {...},
      "metadata": {}
    }

The controller is rebuilt from ``kind``, ``sample_time``, ``gains``,
``estimator`` and ``settings`` (the kind-specific section); the other
sections describe it for whoever implements it elsewhere and are written from
the controller, never edited by hand. Version 1 files (the same controller
sections, ``operating_point`` and ``weights`` at the top level, no
descriptions) keep loading. Gain matrices are named matrices (``rows`` and
``cols`` signal names, ``data`` a list of rows). Floats are written with
Python's shortest exact representation, so a file loads back to the same
numbers. Writes are atomic (:func:`flexctl.io.files.atomic_write_text`).

Controller kinds are dispatched through a small registry
(:func:`register_kind`); a kind is the controller's ``kind`` attribute and
its class provides ``to_dict`` / ``from_dict`` (``gains`` and ``estimator``
entries of ``to_dict`` go to the file's sections of the same names, the rest
to ``settings``).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..design.lqr import LQRDesign, LQRWeights, named_matrix, read_named_matrix
from ..errors import GainsFileError, ParameterError
from ..model.arm import FlexibleArm
from ..model.parameters import ArmParameters
from ..sim.controllers import PD, Controller
from .files import (
    GAINS_MAX_BYTES,
    atomic_write_text,
    read_json_file,
)
from .verdicts import VERDICT_CHOICES, check_stored_verdict, stability_section

__all__ = ["SCHEMA_VERSION", "GainsFile", "save_gains", "load_gains", "register_kind", "KINDS"]

#: Version of the file layout written by :func:`save_gains`.
SCHEMA_VERSION = 2
#: Top-level keys of a version 2 file, in the order they are written.
KEYS = ("schema_version", "flexctl_version", "kind", "sample_time", "law", "signals",
        "measurements", "reference", "feedforward", "limits", "gains", "estimator",
        "settings", "design", "stability", "arm", "metadata")
#: Top-level keys of a version 1 file.
KEYS_V1 = ("schema_version", "flexctl_version", "kind", "sample_time", "gains", "estimator",
           "settings", "operating_point", "weights", "arm", "metadata")
_DESCRIPTIONS = ("law", "signals", "measurements", "reference", "feedforward")
DESIGN_KEYS = ("pose", "pose_source", "operating_point", "weights")
LIMIT_KEYS = ("torque", "saturation", "anti_windup")
SATURATION = ("each torque is clipped to [-limit, limit] before it is applied; the clipped "
              "torque is the one the estimator and tau_prev see")
_STATE_LABEL = re.compile(r"^d?U[12]_\d+$")


@dataclass(frozen=True)
class _Codec:
    encode: Callable[[Controller], dict[str, Any]]
    decode: Callable[[dict[str, Any]], Controller]


#: Registered controller kinds.
KINDS: dict[str, _Codec] = {}


def _load_class(target: str) -> type:
    module, _, name = target.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise GainsFileError(f"controller class {target} is not available: {exc}") from exc


def register_kind(kind: str, target: str | type) -> None:
    """Register a controller kind by its class (or ``"module:Class"``, imported lazily).

    The class must provide ``to_dict()`` and the classmethod ``from_dict()``.
    """
    def cls() -> type:
        return _load_class(target) if isinstance(target, str) else target

    def encode(c: Controller) -> dict[str, Any]:
        d = _jsonable(c.to_dict())
        d.pop("kind", None)
        st = d.pop("sample_time", c.sample_time)
        return {"sample_time": st, "gains": d.pop("gains", {}),
                "estimator": d.pop("estimator", None), "settings": d}

    def decode(doc: dict[str, Any]) -> Controller:
        d = {"kind": kind, "sample_time": doc["sample_time"], **doc["settings"]}
        if doc["gains"]:
            d["gains"] = doc["gains"]
        if doc["estimator"] is not None:
            d["estimator"] = doc["estimator"]
        return cls().from_dict(d)

    KINDS[kind] = _Codec(encode, decode)


#: Joint-2 signal of a PD (``PD.joint2``) -> the signals its gains act on.
_PD_SIGNALS = {"beta": (("phi", "beta"), ("dphi", "dbeta")),
               "motor": (("phi", "gamma"), ("dphi", "dgamma"))}


def _pd_encode(c: PD) -> dict[str, Any]:
    angles, rates = _PD_SIGNALS[c.joint2]
    return {"sample_time": c.sample_time, "estimator": None, "settings": {}, "gains": {
        "Kp": named_matrix(np.diag(c.kp), ("tau1", "tau2"), angles),
        "Kd": named_matrix(np.diag(c.kd), ("tau1", "tau2"), rates)}}


def _pd_decode(doc: dict[str, Any]) -> PD:
    gains, out = doc["gains"], {}
    if set(gains) != {"Kp", "Kd"} or doc["settings"]:
        raise ParameterError("a pd file has exactly the gains Kp and Kd and no settings")
    cols_kp = read_named_matrix("gains.Kp", gains["Kp"])[2]
    joint2 = next((j for j, (a, _) in _PD_SIGNALS.items() if a == cols_kp), None)
    if joint2 is None:
        raise ParameterError(f"gains.Kp must map ('phi', 'beta') or ('phi', 'gamma') to "
                             f"('tau1', 'tau2'); got columns {cols_kp}")
    for name, cols in zip(("Kp", "Kd"), _PD_SIGNALS[joint2]):
        M, rows, c = read_named_matrix(f"gains.{name}", gains[name])
        if rows != ("tau1", "tau2") or c != cols:
            raise ParameterError(f"gains.{name} must map {cols} to ('tau1', 'tau2')")
        if M[0, 1] != 0.0 or M[1, 0] != 0.0:
            raise ParameterError(f"gains.{name} of a joint PD must be diagonal")
        out[name] = (M[0, 0], M[1, 1])
    return PD(kp=out["Kp"], kd=out["Kd"], sample_time=doc["sample_time"], joint2=joint2)


KINDS["pd"] = _Codec(_pd_encode, _pd_decode)
register_kind("lqr", "flexctl.design.lqr:LQRController")
register_kind("lqg", "flexctl.design.lqg:LQGController")
register_kind("reduced_lqg", "flexctl.design.reduced:ReducedLQG")
register_kind("lti", "flexctl.design.lti:LTIController")
register_kind("lqr_scheduled", "flexctl.design.scheduling:ScheduledLQRController")
register_kind("lqg_scheduled", "flexctl.design.scheduling:ScheduledLQGController")
register_kind("mpc", "flexctl.design.mpc:MPCController")


# ------------------------------------------------------------------ helpers
def _jsonable(v: Any) -> Any:
    """Plain JSON types: arrays and tuples to lists, numpy scalars to Python numbers."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_jsonable(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def _check_finite(v: Any, where: str) -> None:
    if isinstance(v, float) and not math.isfinite(v):
        raise GainsFileError(f"{where} is {v!r}; every number must be finite")
    if isinstance(v, dict):
        for k, x in v.items():
            _check_finite(x, f"{where}.{k}")
    elif isinstance(v, list):
        for k, x in enumerate(v):
            _check_finite(x, f"{where}[{k}]")


def _is_named(v: Any) -> bool:
    return isinstance(v, dict) and {"rows", "cols", "data"} <= set(v)


def _vector(where: str, v: Any, n: int | None = None) -> np.ndarray:
    if not isinstance(v, list) or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise GainsFileError(f"{where} must be a list of numbers")
    if n is not None and len(v) != n:
        raise GainsFileError(f"{where} must have {n} entries; got {len(v)}")
    return np.array(v, dtype=float)


def _operating_point_doc(op: Any) -> dict[str, Any] | None:
    if op is None:
        return None
    try:
        return {"pose": [float(p) for p in op.pose], "x0": _jsonable(np.asarray(op.x0, float)),
                "u0": _jsonable(np.asarray(op.u0, float)),
                "y0": None if getattr(op, "y0", None) is None else _jsonable(op.y0),
                "dx0": None if getattr(op, "dx0", None) is None else _jsonable(op.dx0)}
    except (AttributeError, TypeError, ValueError) as exc:
        raise GainsFileError(f"operating_point must have pose, x0 and u0: {exc}") from exc


def _read_operating_point(d: Any, params: ArmParameters | None):
    if d is None:
        return None
    keys = {"pose", "x0", "u0", "y0", "dx0"}
    if not isinstance(d, dict) or set(d) != keys:
        raise GainsFileError(f"operating_point must be null or a mapping with keys "
                             f"{', '.join(sorted(keys))}")
    n_x = None if params is None else FlexibleArm(params).n_x
    pose = _vector("operating_point.pose", d["pose"], 2)
    x0 = _vector("operating_point.x0", d["x0"], n_x)
    u0 = _vector("operating_point.u0", d["u0"], 2)
    y0 = None if d["y0"] is None else _vector("operating_point.y0", d["y0"])
    dx0 = None if d["dx0"] is None else _vector("operating_point.dx0", d["dx0"], x0.size)
    if params is not None:
        arm = FlexibleArm(params)
        angles = (x0[arm.i_phi], x0[arm.i_beta])
        if not np.allclose(angles, pose, rtol=0.0, atol=1e-12):
            raise GainsFileError(f"operating_point.pose {tuple(pose)} contradicts x0, whose "
                                 f"(phi, beta) are {angles}")
    from ..model.linearization import OperatingPoint

    return OperatingPoint(x0=x0, u0=u0, pose=(float(pose[0]), float(pose[1])), y0=y0, dx0=dx0)


# ----------------------------------------------------------------- the file
@dataclass(frozen=True, eq=False)
class GainsFile:
    """Contents of a gains file.

    Attributes
    ----------
    controller : Controller
        The controller, ready to simulate.
    kind : str
    sample_time : float or None
        Sample time in s (``None``: continuous).
    gains : dict of str to ndarray
        The gain matrices by name (read-only copies; labels in ``labels``).
    labels : dict of str to (tuple of str, tuple of str)
        (rows, cols) signal names of each gain matrix.
    estimator : dict or None
        The estimator section as stored (LQG).
    params : ArmParameters or None
        The arm the design was made for.
    operating_point : OperatingPoint or None
    weights : LQRWeights or dict or None
    metadata : dict
    schema_version : int
        Schema version of the file as read (1 or 2).
    flexctl_version : str
        Version of flexctl that wrote the file.
    design_pose : (float, float) or None
        (phi, beta) in rad the design is for (version 1 files: the operating
        point's, if any).
    torque_limit : ndarray, shape (2,), or None
        Torque limits in N m the controller saturates at.
    stability : dict or None
        Stability verdict stored with the file (``verdict``, ``measure``,
        ``value``, ``pose``, ``method``).
    sections : dict
        The descriptive sections as stored (``law``, ``signals``,
        ``measurements``, ``reference``, ``feedforward``, ``limits``,
        ``design``); empty for a version 1 file.
    """

    controller: Controller
    kind: str
    sample_time: float | None
    gains: dict[str, np.ndarray]
    labels: dict[str, tuple[tuple[str, ...], tuple[str, ...]]]
    estimator: dict[str, Any] | None
    params: ArmParameters | None
    operating_point: Any
    weights: LQRWeights | dict[str, Any] | None
    metadata: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION
    flexctl_version: str = ""
    design_pose: tuple[float, float] | None = None
    torque_limit: np.ndarray | None = None
    stability: dict[str, Any] | None = None
    sections: dict[str, Any] = field(default_factory=dict)

    @property
    def arm(self) -> FlexibleArm | None:
        """The arm of :attr:`params`, or ``None``."""
        return None if self.params is None else FlexibleArm(self.params)

    @property
    def certificate(self) -> dict[str, Any] | None:
        """The stored :func:`flexctl.certify` verdict (``metadata["certificate"]``), or None."""
        cert = self.metadata.get("certificate")
        return cert if isinstance(cert, dict) else None


def _check_labels(where: str, labels: tuple[str, ...], arm: FlexibleArm | None) -> None:
    """Signals over the arm's states must be the arm's state names, in order."""
    if arm is None:
        return
    names = tuple(arm.state_names)
    if len(labels) != len(names) and not any(_STATE_LABEL.match(s) for s in labels):
        return  # joint signals (a PD's phi, beta) or outputs: not a state vector
    if labels and all(s.startswith("xi_") for s in labels):
        return  # a law's own states (an LTIController's xi_1, ...)
    if tuple(labels) == names:
        return
    if len(labels) != len(names):
        raise GainsFileError(f"{where} name {len(labels)} signals ({', '.join(labels[:3])}, "
                             f"...) but the arm has {arm.n_x} states ({arm.n} + {arm.m} "
                             "elements per link)")
    k = next(i for i, (a, b) in enumerate(zip(labels, names)) if a != b)
    how = "in another order than" if sorted(labels) == sorted(names) else "not as"
    raise GainsFileError(f"{where} name the arm's states {how} arm.state_names: "
                         f"{labels[k]!r} at position {k}, expected {names[k]!r}")


def _check_keys(doc: dict[str, Any], keys: tuple[str, ...], where: str) -> None:
    missing = [k for k in keys if k not in doc]
    if missing:
        raise GainsFileError(f"{where}: missing key(s) {', '.join(missing)}")
    unknown = sorted(set(doc) - set(keys))
    if unknown:
        raise GainsFileError(f"{where}: unknown key(s) {', '.join(unknown)}")


def _read_v2_sections(doc: dict[str, Any], where: str) -> dict[str, Any]:
    """Check the version 2 sections' shapes; return them as stored."""
    for key in _DESCRIPTIONS + ("limits", "design"):
        if not isinstance(doc[key], dict):
            raise GainsFileError(f"{where}: {key} must be a mapping; got "
                                 f"{type(doc[key]).__name__}")
    law = doc["law"]
    if not isinstance(law.get("steps"), list) or not all(isinstance(x, str)
                                                         for x in law["steps"]):
        raise GainsFileError(f"{where}: law.steps must be a list of equations (strings)")
    if not isinstance(law.get("measured"), list):
        raise GainsFileError(f"{where}: law.measured must be a list of signal names")
    for name, d in doc["signals"].items():
        if not isinstance(d, dict) or not {"unit", "meaning"} <= set(d):
            raise GainsFileError(f"{where}: signals.{name} must have a unit and a meaning")
    _check_keys(doc["design"], DESIGN_KEYS, f"{where}: design")
    _check_keys(doc["limits"], LIMIT_KEYS, f"{where}: limits")
    if doc["stability"] is not None and not isinstance(doc["stability"], dict):
        raise GainsFileError(f"{where}: stability must be null or a mapping")
    return {k: doc[k] for k in _DESCRIPTIONS + ("limits", "design")}


def _parse(doc: Any, where: str) -> GainsFile:
    if not isinstance(doc, dict):
        raise GainsFileError(f"{where}: top level must be a JSON object; got "
                             f"{type(doc).__name__}")
    sv = doc.get("schema_version")
    if isinstance(sv, bool) or not isinstance(sv, int):
        raise GainsFileError(f"{where}: schema_version must be an integer; got {sv!r}")
    if sv > SCHEMA_VERSION:
        raise GainsFileError(f"{where}: written with gains schema version {sv}, newer than "
                             f"this flexctl reads (1 to {SCHEMA_VERSION}); upgrade flexctl")
    if sv not in (1, SCHEMA_VERSION):
        raise GainsFileError(f"{where}: unsupported schema_version {sv} (this flexctl reads "
                             f"1 to {SCHEMA_VERSION})")
    _check_keys(doc, KEYS if sv == 2 else KEYS_V1, where)
    if not isinstance(doc["flexctl_version"], str):
        raise GainsFileError(f"{where}: flexctl_version must be a string")
    _check_finite(doc, "file")
    sections: dict[str, Any] = {}
    if sv == 2:
        sections = _read_v2_sections(doc, where)
        design = doc["design"]
        op_doc, weights_doc = design["operating_point"], design["weights"]
        limit = doc["limits"]["torque"]
        stability = doc["stability"]
    else:
        op_doc, weights_doc, limit, stability = doc["operating_point"], doc["weights"], None, None
    kind = doc["kind"]
    if not isinstance(kind, str) or kind not in KINDS:
        raise GainsFileError(f"{where}: unknown controller kind {kind!r}; known: "
                             f"{', '.join(sorted(KINDS))}")
    st = doc["sample_time"]
    if st is not None and (isinstance(st, bool) or not isinstance(st, (int, float)) or st <= 0):
        raise GainsFileError(f"{where}: sample_time must be null or a number > 0; got {st!r}")
    for key, value, types in (("gains", doc["gains"], dict), ("settings", doc["settings"], dict),
                              ("metadata", doc["metadata"], dict),
                              ("estimator", doc["estimator"], (dict, type(None))),
                              ("weights", weights_doc, (dict, type(None))),
                              ("arm", doc["arm"], (dict, type(None)))):
        if not isinstance(value, types):
            raise GainsFileError(f"{where}: {key} has the wrong type {type(value).__name__}")
    torque_limit = None
    if limit is not None:
        torque_limit = _vector("limits.torque", limit, 2)
        if np.any(torque_limit <= 0):
            raise GainsFileError(f"{where}: limits.torque must be positive; got {limit}")
    try:
        params = None if doc["arm"] is None else ArmParameters.from_dict(doc["arm"])
    except (ParameterError, TypeError) as exc:
        raise GainsFileError(f"{where}: invalid arm parameters: {exc}") from exc
    arm = None if params is None else FlexibleArm(params)
    gains, labels = {}, {}
    for section in ("gains", "estimator"):
        for name, m in (doc[section] or {}).items():
            if section == "gains" or _is_named(m):
                try:
                    M, rows, cols = read_named_matrix(f"{section}.{name}", m)
                except ParameterError as exc:
                    raise GainsFileError(f"{where}: {exc}") from exc
                _check_labels(f"{where}: {section}.{name} rows", rows, arm)
                _check_labels(f"{where}: {section}.{name} cols", cols, arm)
                if section == "gains":
                    M.flags.writeable = False
                    gains[name], labels[name] = M, (rows, cols)
    try:
        op = _read_operating_point(op_doc, params)
    except ParameterError as exc:
        raise GainsFileError(f"{where}: invalid operating_point: {exc}") from exc
    weights = weights_doc
    if weights is not None and weights.get("type") == "LQRWeights":
        try:
            weights = LQRWeights.from_dict(weights)
        except (ParameterError, TypeError) as exc:
            raise GainsFileError(f"{where}: invalid weights: {exc}") from exc
    try:
        controller = KINDS[kind].decode(doc)
    except GainsFileError as exc:
        raise GainsFileError(f"{where}: {exc}") from exc
    except (ParameterError, TypeError, KeyError, ValueError) as exc:
        raise GainsFileError(f"{where}: invalid {kind} controller: {exc}") from exc
    controller = _attach_design(controller, op, weights)
    pose = sections.get("design", {}).get("pose") if sv == 2 else (
        None if op is None else list(op.pose))
    if pose is not None:
        pose = tuple(float(p) for p in _vector("design.pose", pose, 2))
    return GainsFile(controller=controller, kind=kind, sample_time=controller.sample_time,
                     gains=gains, labels=labels, estimator=doc["estimator"], params=params,
                     operating_point=op, weights=weights, metadata=doc["metadata"],
                     schema_version=sv, flexctl_version=doc["flexctl_version"],
                     design_pose=pose, torque_limit=torque_limit, stability=stability,
                     sections=sections)


def _attach_design(controller: Controller, op: Any, weights: Any) -> Controller:
    """The controller carrying its operating point and weights, where its class has room."""
    names = {f.name for f in dataclasses.fields(controller)} if dataclasses.is_dataclass(
        controller) else set()
    change = {}
    if "operating_point" in names and op is not None:
        change["operating_point"] = op
    if "weights" in names and isinstance(weights, LQRWeights):
        change["weights"] = weights
    return dataclasses.replace(controller, **change) if change else controller


def save_gains(
    path: str | os.PathLike,
    design: Controller | LQRDesign,
    *,
    arm: FlexibleArm | ArmParameters | None = None,
    operating_point: Any = None,
    weights: LQRWeights | dict[str, Any] | None = None,
    torque_limit: float | tuple[float, float] | None = None,
    metadata: dict[str, Any] | None = None,
    certificate: Any = None,
) -> Path:
    """Write a design to a JSON gains file (schema version 2), atomically.

    Parameters
    ----------
    path : str or PathLike
        Destination; replaced atomically if it exists.
    design : Controller or LQRDesign
        A controller of a registered kind; an :class:`~flexctl.design.lqr.LQRDesign`
        gives its controller (no feedforward). A controller built from a
        design carries its operating point and weights, which are written too.
    arm : FlexibleArm or ArmParameters, optional
        The arm the design is for; stored, checked against the gains, and used
        for the stability verdict and the signals' node positions.
    operating_point : OperatingPoint, optional
        Where the design model was linearised (``pose``, ``x0``, ``u0``); the
        controller's own by default.
    weights : LQRWeights or dict, optional
        Design weights; the controller's own by default.
    torque_limit : float or (float, float), optional
        Torque limits in N m the controller saturates at (``limits.torque``).
    metadata : dict, optional
        Any JSON-ready notes.
    certificate : Certificate, optional
        A :func:`flexctl.certify` verdict over an uncertainty set, kept as
        ``metadata["certificate"]`` (:meth:`Certificate.to_dict`; :attr:`GainsFile.certificate`).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    GainsFileError
        If the design cannot be serialised or does not match ``arm``; no file
        is written then.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> lqr = flexctl.design_lqr(arm, pose=(0.3, 0.2)).controller()
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = flexctl.save_gains(pathlib.Path(tmp) / "lqr.json", lqr, arm=arm)
    ...     print(path.name, flexctl.load_gains(path).controller == lqr)
    lqr.json True
    """
    from .. import __version__
    from ..sim.controllers import as_pair
    from .schema import describe, pose_of

    if isinstance(design, LQRDesign):
        operating_point = design.operating_point if operating_point is None else operating_point
        weights = design.weights if weights is None else weights
        design = design.controller()
    if not isinstance(design, Controller):
        raise GainsFileError(f"design must be a flexctl Controller or LQRDesign; got "
                             f"{type(design).__name__}")
    kind = getattr(design, "kind", None)
    if kind not in KINDS:
        raise GainsFileError(f"no gains file format for controller kind {kind!r}; known: "
                             f"{', '.join(sorted(KINDS))}")
    if operating_point is None:
        operating_point = getattr(design, "operating_point", None)
    if weights is None:
        weights = getattr(design, "weights", None)
    if isinstance(arm, FlexibleArm):
        arm = arm.params
    if arm is not None and not isinstance(arm, ArmParameters):
        raise GainsFileError(f"arm must be a FlexibleArm or ArmParameters; got "
                             f"{type(arm).__name__}")
    if torque_limit is None:
        torque_limit = getattr(design, "torque_limit", None)
    try:
        limit = None if torque_limit is None else as_pair("torque_limit", torque_limit)
    except ParameterError as exc:
        raise GainsFileError(f"cannot write {os.fspath(path)}: {exc}") from exc
    if limit is not None and np.any(limit <= 0):
        raise GainsFileError(f"cannot write {os.fspath(path)}: torque_limit must be > 0")
    if isinstance(weights, LQRWeights):
        weights = weights.to_dict()
    if certificate is not None:
        if not callable(getattr(certificate, "to_dict", None)) or not hasattr(certificate,
                                                                              "verdict"):
            raise GainsFileError(f"certificate must be a flexctl Certificate; got "
                                 f"{type(certificate).__name__}")
        metadata = {**(metadata or {}), "certificate": certificate.to_dict()}
    fa = None if arm is None else FlexibleArm(arm)
    pose = pose_of(design, operating_point)
    pose_source = "operating_point" if operating_point is not None else "controller"
    if pose is None:
        pose, pose_source = [0.0, 0.0], "default"
    doc = {"schema_version": SCHEMA_VERSION, "flexctl_version": __version__, "kind": kind,
           **KINDS[kind].encode(design), **describe(design, fa),
           "limits": {"torque": None if limit is None else [float(v) for v in limit],
                      "saturation": SATURATION if limit is not None else "none",
                      "anti_windup": str(getattr(design, "anti_windup", "none"))},
           "design": {"pose": pose, "pose_source": pose_source,
                      "operating_point": _operating_point_doc(operating_point),
                      "weights": _jsonable(weights)},
           "stability": None,
           "arm": None if arm is None else arm.to_dict(),
           "metadata": _jsonable({} if metadata is None else metadata)}
    doc = {k: _jsonable(doc[k]) for k in KEYS}
    try:
        text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
        _parse(json.loads(text), os.fspath(path))  # refuse to write what cannot be read back
        # after the arm is checked
        doc["stability"] = _jsonable(stability_section(design, fa, pose))
        text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise GainsFileError(f"cannot write {os.fspath(path)}: {exc}") from exc
    return atomic_write_text(path, text)


def load_gains(path: str | os.PathLike, *, verdict: str = "check") -> GainsFile:
    """Read a gains file written by :func:`save_gains`.

    The stored stability verdict is not trusted: with an arm stored, the closed-loop
    eigenvalues are recomputed from the file's matrices and arm at the design pose
    (:func:`flexctl.io.verdicts.check_stored_verdict`).

    Parameters
    ----------
    path : path-like
        The JSON file.
    verdict : {"check", "recompute"}
        ``"check"`` refuses a file whose stored verdict the recomputed eigenvalues
        contradict (a file edited after it was written); ``"recompute"`` loads it
        anyway, :attr:`GainsFile.stability` then being the recomputed section with
        the stored one under ``"stored"``.

    Returns
    -------
    GainsFile
        The controller (equal to the one saved), its kind, sample time in s,
        gain matrices with their signal names, estimator, arm parameters,
        operating point, weights, metadata and the writer's versions.

    Raises
    ------
    GainsFileError
        If the file is unreadable, not JSON, truncated, has missing, unknown or
        mistyped keys, non-finite numbers, matrices whose shape does not
        match their signal names, gains that do not match the stored arm, an
        unknown kind, an unsupported schema version, a stored stability verdict
        that its matrices contradict, or more than
        :data:`~flexctl.io.files.GAINS_MAX_BYTES` (32 MiB). The message names the
        file and what is wrong.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> lqr = flexctl.design_lqr(arm, pose=(0.3, 0.2)).controller()
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = flexctl.save_gains(pathlib.Path(tmp) / "lqr.json", lqr, arm=arm)
    ...     gains = flexctl.load_gains(path)
    >>> gains.kind, gains.controller == lqr, gains.params.n_elements
    ('lqr', True, (2, 2))
    """
    if verdict not in VERDICT_CHOICES:
        raise ParameterError(f"verdict must be one of {VERDICT_CHOICES}; got {verdict!r}")
    where = os.fspath(path)
    doc = read_json_file(path, GAINS_MAX_BYTES, "gains file", GainsFileError)
    try:
        gf = _parse(doc, where)
        stability = check_stored_verdict(gf.controller, gf.arm, gf.stability, gf.design_pose,
                                         where, verdict)
        return dataclasses.replace(gf, stability=stability)
    except GainsFileError as exc:
        if str(exc).startswith(where):
            raise
        raise GainsFileError(f"{where}: {exc}") from exc
    except (ParameterError, TypeError, ValueError, ArithmeticError) as exc:
        # anything a validator below let through still names the file
        raise GainsFileError(f"{where}: {exc}") from exc
