"""Certify a controller over a set of uncertain arms, delays and poses.

:class:`Uncertainty` says what may vary (any :class:`~flexctl.ArmParameters` field by name, a
scale of one, the computation delay in samples, the pose), :class:`Requirements` what every
closed loop must meet, and :func:`certify` checks every point of the set's grid with
:func:`flexctl.analyze`, refines between neighbouring points where a margin falls steeply,
and returns a :class:`Certificate`: ``"robust"``, ``"fragile"`` (stable everywhere, a
requirement fails somewhere: which, where) or ``"unstable"`` (where).

"Stable" carries a margin: a closed loop with a mode damped less than
``Requirements.damping_floor`` or (sampled) a pole within ``Requirements.stability_radius``
of the unit circle is not counted stable; round-off alone decides nothing.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FlexctlError, ParameterError
from ..model.arm import FlexibleArm
from ..model.parameters import ArmParameters
from ..sim.controllers import PD, Controller, Delayed
from .analysis import analyze, design_pose
from .lti import linear_law
from .margins import pole_damping

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["Uncertainty", "Requirements", "Certificate", "certify", "DEFAULT_UNCERTAINTY"]

_FIELDS = tuple(f.name for f in dataclasses.fields(ArmParameters))
_PAIRS = {"length", "flexural_rigidity", "mass_per_length", "area", "structural_damping",
          "joint_damping", "coulomb_friction"}


def _spec(name: str, v: Any, integer: bool = False) -> tuple | list:
    """A range ``(lo, hi)`` (tuple) or an explicit list of values, checked."""
    if isinstance(v, list):
        if not v:
            raise ParameterError(f"{name} needs at least one value")
        return [int(x) if integer else float(x) for x in v]
    if isinstance(v, tuple) and len(v) == 2:
        lo, hi = (float(x) for x in v)
        if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
            raise ParameterError(f"{name} range must be (lo, hi) with lo <= hi; got {v!r}")
        return (int(lo), int(hi)) if integer else (lo, hi)
    if isinstance(v, (int, float, np.number)) and not isinstance(v, bool):
        return [int(v) if integer else float(v)]
    raise ParameterError(f"{name} must be a range (lo, hi) or a list of values; got {v!r}")


@dataclass(frozen=True, init=False)
class Uncertainty:
    """What may vary over a certification: arm fields, scales, the delay and the pose.

    Each item is a range ``(lo, hi)`` (a tuple: gridded by :meth:`points`, corners and
    interior) or an explicit list of values.

    Parameters
    ----------
    delay_samples : (int, int) or list of int
        Samples of computation delay (a range is every integer in it). Default ``[0]``.
    poses : list of (float, float), optional
        (phi, beta) poses in rad; default the controller's design pose.
    **ranges
        Any :class:`~flexctl.ArmParameters` field by name in its SI unit (``payload_mass``
        in kg, ``structural_damping`` in s, ...; a pair field takes the value for both
        links), or ``<field>_scale``: a factor on the nominal arm's value
        (``flexural_rigidity_scale``, ``hub_inertia_scale``).

    Attributes
    ----------
    ranges : tuple of (str, range or list)
        The arm items, by name.
    delay_samples : range or list
    poses : tuple of (float, float) or None

    Examples
    --------
    The payload from 0 to 10 g and the links' stiffness within +-10 %, two values of each:

    >>> u = flexctl.Uncertainty(payload_mass=(0.0, 0.01), flexural_rigidity_scale=(0.9, 1.1))
    >>> points = u.points(2)                   # the corners of the box
    >>> len(points), sorted(points[0])
    (4, ['delay_samples', 'flexural_rigidity_scale', 'payload_mass', 'pose'])
    """

    ranges: tuple[tuple[str, Any], ...]
    delay_samples: Any
    poses: tuple[tuple[float, float], ...] | None

    def __init__(self, *, delay_samples: Any = (0, 0), poses: Sequence | None = None,
                 **ranges: Any) -> None:
        items = []
        for name, v in ranges.items():
            base = name[: -len("_scale")] if name.endswith("_scale") else name
            if base not in _FIELDS or base == "n_elements":
                raise ParameterError(f"unknown uncertainty {name!r}: give an ArmParameters "
                                     f"field or <field>_scale (fields: {', '.join(_FIELDS)})")
            items.append((name, _spec(name, v)))
        d = _spec("delay_samples", delay_samples, integer=True)
        if min(d) < 0:
            raise ParameterError(f"delay_samples must be >= 0; got {delay_samples!r}")
        pp = None
        if poses is not None:
            pp = []
            for p in poses:
                q = tuple(float(x) for x in np.asarray(p, dtype=float).reshape(-1))
                if len(q) != 2 or not np.all(np.isfinite(q)):
                    raise ParameterError(f"each pose must be a finite pair (phi, beta); got "
                                         f"{p!r}")
                pp.append(q)
            if not pp:
                raise ParameterError("poses needs at least one pose")
            pp = tuple(pp)
        object.__setattr__(self, "ranges", tuple(items))
        object.__setattr__(self, "delay_samples", d)
        object.__setattr__(self, "poses", pp)

    def __getattr__(self, name: str) -> Any:
        for k, v in object.__getattribute__(self, "ranges"):
            if k == name:
                return v
        raise AttributeError(f"Uncertainty has no item {name!r}")

    def values(self, n_per_range: int = 3) -> dict[str, list]:
        """The grid values of each arm item, the delay and (``"pose"``) the poses."""
        out: dict[str, list] = {}
        for name, v in self.ranges:
            out[name] = list(v) if isinstance(v, list) else (
                [v[0]] if v[0] == v[1] else list(np.linspace(v[0], v[1], n_per_range)))
        d = self.delay_samples
        out["delay_samples"] = list(d) if isinstance(d, list) else list(range(d[0], d[1] + 1))
        out["pose"] = list(self.poses) if self.poses is not None else [None]
        return out

    def points(self, n_per_range: int = 3) -> list[dict[str, Any]]:
        """Every grid point: a dict of item name -> value (``delay_samples``, ``pose`` too).

        Parameters
        ----------
        n_per_range : int
            Values per range, ends included (2: the corners only).
        """
        if isinstance(n_per_range, bool) or not isinstance(n_per_range, (int, np.integer)) \
                or n_per_range < 2:
            raise ParameterError(f"n_per_range must be an integer >= 2; got {n_per_range!r}")
        vals = self.values(int(n_per_range))
        names = list(vals)
        return [dict(zip(names, combo)) for combo in itertools.product(*vals.values())]

    def arm_parameters(self, base: ArmParameters, point: dict[str, Any]) -> ArmParameters:
        """The nominal parameters ``base`` with a point's arm items applied."""
        changes: dict[str, Any] = {}
        for name, _ in self.ranges:
            v = float(point[name])
            if name.endswith("_scale"):
                f = name[: -len("_scale")]
                nominal = getattr(base, f)
                changes[f] = tuple(v * x for x in nominal) if isinstance(nominal, tuple) \
                    else v * nominal
            else:
                changes[name] = (v, v) if name in _PAIRS else v
        return base.replace(**changes)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Uncertainty:
        """The inverse of :meth:`to_dict`: ``[lo, hi]`` a range, ``{"values": [...]}`` (or a
        plain number) explicit values; ``delay_samples`` and ``poses`` as there.

        Raises
        ------
        ParameterError
            Naming the item that is not a range, a list of values or a number.
        """
        if not isinstance(data, dict):
            raise ParameterError(f"an uncertainty must be a table of items; got "
                                 f"{type(data).__name__}")
        kw: dict[str, Any] = {}
        for name, v in data.items():
            if name == "poses":
                kw[name] = v
                continue
            if isinstance(v, dict):
                if set(v) != {"values"} or not isinstance(v["values"], list):
                    raise ParameterError(f"{name} must be [lo, hi] or {{values = [...]}}; got "
                                         f"{v!r}")
                kw[name] = list(v["values"])
            elif isinstance(v, list):
                if len(v) != 2:
                    raise ParameterError(f"{name} range must be [lo, hi]; got {v!r}")
                kw[name] = (v[0], v[1])
            else:
                kw[name] = v
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: each item as ``[lo, hi]`` (range) or ``{"values": [...]}``."""
        def one(v):
            return {"values": list(v)} if isinstance(v, list) else [v[0], v[1]]

        out = {k: one(v) for k, v in self.ranges}
        out["delay_samples"] = one(self.delay_samples)
        out["poses"] = None if self.poses is None else [list(p) for p in self.poses]
        return out


#: The default set: payload 0-10 g, structural damping 1e-4 to 1e-3 s, EI x 0.9-1.1, a delay of
#: 0 or 1 sample, poses across the workspace (rad).
#:
#: Damping 0 is left out on purpose: no linear law can be certified for an undamped arm with a
#: delay of 0 or 1 sample. A mode the controller barely moves shifts, to first order, along
#: ``r C(z) z^-d`` (its residue, the law's response, the delay), and one sample of delay turns
#: that direction by ``2 pi f T``; where a mode's frequency range over the set contains a
#: half-integer multiple of the sample rate, ``(k + 1/2) / T``, the two delays push it to
#: opposite sides of the unit circle, so one of them leaves it undamped or growing. A finite
#: element mesh fine enough to be trusted has such a mode (8+8 elements of the Table I arm
#: with EI x 0.9-1.1: two modes spanning 1163-1298 Hz, across 2.5 / 2 ms = 1250 Hz), and the
#: continuum has them at every sample time.
DEFAULT_UNCERTAINTY = Uncertainty(payload_mass=(0.0, 0.01), structural_damping=(1e-4, 1e-3),
                                  flexural_rigidity_scale=(0.9, 1.1), delay_samples=(0, 1),
                                  poses=[(0.0, 0.0), (0.768, 0.384), (0.0, 1.5), (1.2, -1.0),
                                         (0.3, 0.3)])


@dataclass(frozen=True)
class Requirements:
    """What every closed loop of the set must meet (``None``: not required).

    Parameters
    ----------
    disk_margin : float, optional
        Least balanced disk margin at the plant input (:meth:`LoopAnalysis.disk_margin`).
    min_damping : float, optional
        Least damping ratio of every closed-loop mode.
    sensitivity_peak : float, optional
        Largest input sensitivity peak ``max sigma(S_i)``.
    stability_radius : float
        A sampled closed loop with a pole with ``|z| >= 1 - stability_radius`` is not
        counted stable. Default 1e-4.
    damping_floor : float
        A closed loop with a mode damped less than this is not counted stable (continuous or
        sampled). Default 1e-4.

    Examples
    --------
    Every closed loop damped by at least 2 %, with a disk margin of at least 0.5:

    >>> req = flexctl.Requirements(min_damping=0.02, disk_margin=0.5)
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> u = flexctl.Uncertainty(payload_mass=[0.0, 0.01])           # kg
    >>> cert = flexctl.certify(arm, flexctl.PD(), u, req)
    >>> cert.verdict, cert.failures
    ('robust', ())
    """

    disk_margin: float | None = None
    min_damping: float | None = None
    sensitivity_peak: float | None = None
    stability_radius: float = 1e-4
    damping_floor: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("disk_margin", "min_damping", "sensitivity_peak"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (int, float)) or isinstance(v, bool)
                                  or not np.isfinite(v)):
                raise ParameterError(f"{name} must be a finite number or None; got {v!r}")
        for name in ("stability_radius", "damping_floor"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not 0 <= v < 1:
                raise ParameterError(f"{name} must be in [0, 1); got {v!r}")

    def failed(self, row: dict[str, Any]) -> list[str]:
        """The requirements a point's row misses (stability first)."""
        out = []
        if not row["stable"]:
            return ["stability"]
        if self.disk_margin is not None and not row["disk_margin"] >= self.disk_margin:
            out.append("disk_margin")
        if self.min_damping is not None and not row["min_damping"] >= self.min_damping:
            out.append("min_damping")
        if self.sensitivity_peak is not None and not (row["sensitivity_peak"]
                                                      <= self.sensitivity_peak):
            out.append("sensitivity_peak")
        return out


def _evaluate(task) -> dict[str, Any]:
    """One point (in a worker): the closed loop's stability with margin and its numbers."""
    params, controller, pose, delay, req, remesh = task
    arm = FlexibleArm(params)
    if remesh:  # an output-feedback law rebuilt on the finer arm's signals
        controller = controller.on_arm(arm)
    ctrl = Delayed(controller, delay) if delay else controller
    out = {"stable": False, "min_damping": np.nan, "spectral_radius": np.nan,
           "least_damped_hz": np.nan, "disk_margin": np.nan, "sensitivity_peak": np.nan,
           "error": ""}
    try:
        an = analyze(arm, ctrl, pose)
        dt = an.sample_time
        keep = np.abs(an.poles) > 1e-9 if dt is not None else np.ones(an.poles.size, bool)
        wn, zeta = pole_damping(an.poles[keep], dt)
        k = int(np.argmin(zeta))
        radius = float(np.max(np.abs(an.poles))) if dt is not None else np.nan
        stable = bool(zeta[k] > req.damping_floor and (dt is None or radius < 1.0 -
                                                       req.stability_radius))
        out.update(stable=stable, min_damping=float(zeta[k]), spectral_radius=radius,
                   least_damped_hz=float(wn[k] / (2 * np.pi)))
        if stable and req.disk_margin is not None:
            out["disk_margin"] = an.disk_margin("input").alpha
        if stable and req.sensitivity_peak is not None:
            out["sensitivity_peak"] = an.sensitivity_peak("input").value
    except (FlexctlError, np.linalg.LinAlgError) as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
    return out


@dataclass(frozen=True, eq=False)
class Certificate:
    """Result of :func:`certify`.

    Attributes
    ----------
    verdict : {"robust", "fragile", "unstable"}
    table : pandas.DataFrame
        One row per point: the items, ``delay_samples``, ``phi_rad``, ``beta_rad``,
        ``refined`` (a point added between neighbours), ``stable`` (with margin),
        ``min_damping``, ``least_damped_hz``, ``spectral_radius`` (sampled), ``disk_margin``,
        ``sensitivity_peak`` (when required), ``failed`` (the requirements missed, comma
        separated) and ``error``.
    worst : dict
        Requirement name (``"stability"``, ``"disk_margin"``, ...) -> the worst point's row.
    failures : tuple of str
        One sentence per requirement that fails, naming where.
    uncertainty : Uncertainty
    requirements : Requirements
    elapsed_s : float
        Wall time in s.
    mesh : (int, int) or None
        Elements per link of the arms checked (None: the design arm's mesh).
    """

    verdict: str
    table: pd.DataFrame
    worst: dict[str, dict[str, Any]]
    failures: tuple[str, ...]
    uncertainty: Uncertainty
    requirements: Requirements
    elapsed_s: float = field(default=0.0)
    mesh: tuple[int, int] | None = None

    def to_frame(self) -> pd.DataFrame:
        """The table of every point (a copy)."""
        return self.table.copy()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: verdict, failures, worst points, requirements, set, counts."""
        def clean(row):
            return {k: (None if isinstance(v, float) and not np.isfinite(v) else
                        (v.item() if isinstance(v, np.generic) else v)) for k, v in row.items()}

        return {"verdict": self.verdict, "failures": list(self.failures),
                "worst": {k: clean(v) for k, v in self.worst.items()},
                "requirements": dataclasses.asdict(self.requirements),
                "uncertainty": self.uncertainty.to_dict(), "points": int(len(self.table)),
                "refined_points": int(self.table.refined.sum()), "elapsed_s": self.elapsed_s,
                "mesh": None if self.mesh is None else list(self.mesh)}

    def figure(self):
        """Least damping ratio (and the required margins) at every point, failures marked.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from ..plots.certify import plot_certificate

        return plot_certificate(self)

    def __str__(self) -> str:
        n = len(self.table)
        head = {"robust": "The controller is robust", "fragile": "The controller is fragile",
                "unstable": "The controller is NOT robustly stable"}[self.verdict]
        req = self.requirements
        text = (f"{head} over {n} points ({int(self.table.refined.sum())} refined between "
                f"neighbours) of {_describe(self.uncertainty)}"
                + ("" if self.mesh is None else f", on arms of {self.mesh[0]}+{self.mesh[1]} "
                   "elements") + f"; stable means every mode damped "
                f"more than {req.damping_floor:g}" + (
                    f" and every sampled pole inside |z| < 1 - {req.stability_radius:g}"))
        if self.failures:
            return text + ". " + " ".join(self.failures)
        w = self.worst.get("stability")
        if w is not None:
            text += f"; least damping ratio {w['min_damping']:.3g} at {w['where']}"
        for name in ("disk_margin", "sensitivity_peak"):
            if name in self.worst:
                text += f"; worst {name.replace('_', ' ')} {self.worst[name][name]:.3g} at " \
                        f"{self.worst[name]['where']}"
        return text + "."


def _describe(u: Uncertainty) -> str:
    def one(v):
        return f"{v[0]:g} to {v[1]:g}" if isinstance(v, tuple) else ", ".join(
            f"{x:g}" for x in v)

    parts = [f"{k} {one(v)}" for k, v in u.ranges]
    parts.append(f"delay {one(u.delay_samples)} sample(s)")
    if u.poses is not None:
        parts.append(f"{len(u.poses)} pose(s)")
    return ", ".join(parts)


def _where(row: dict[str, Any], names: list[str]) -> str:
    parts = [f"{k} {row[k]:g}" for k in names]
    parts.append(f"delay {int(row['delay_samples'])}")
    parts.append(f"pose ({row['phi_rad']:g}, {row['beta_rad']:g})")
    return ", ".join(parts)


def _check_mesh(arm: FlexibleArm, controller: Controller, mesh) -> tuple[int, int] | None:
    if mesh is None:
        return None
    mesh = tuple(int(m) for m in np.broadcast_to(np.asarray(mesh), (2,)))
    inner = controller
    while isinstance(inner, Delayed):
        inner = inner.controller
    if linear_law(arm, inner, getattr(inner, "design_pose", None) or (0.0, 0.0)).full_state:
        raise ParameterError(f"a state-feedback controller reads every state of the "
                             f"{arm.params.n_elements} mesh it was designed for; it cannot run "
                             f"on the {mesh} mesh: certify it on its own mesh, or give an "
                             "output-feedback law that reads named signals")
    if not (isinstance(inner, PD) or callable(getattr(controller, "on_arm", None))):
        raise ParameterError(f"a {type(controller).__name__} is tied to its design model's "
                             f"states; to run on the {mesh} mesh it needs on_arm(arm), a form "
                             "that reads named signals (flexctl.LTIController)")
    return mesh


def certify(
    arm: FlexibleArm,
    controller: Controller,
    uncertainty: Uncertainty = DEFAULT_UNCERTAINTY,
    requirements: Requirements | None = None,
    *,
    mesh: tuple[int, int] | None = None,
    executor: Executor | None = None,
    n_per_range: int = 3,
    refine: bool = True,
) -> Certificate:
    """Check ``controller`` at every point of ``uncertainty`` against ``requirements``.

    Parameters
    ----------
    arm : FlexibleArm
        The nominal arm; each point replaces some of its parameters.
    controller : Controller
        Any kind :func:`flexctl.analyze` takes; a delay above 0 needs a sampled one.
    uncertainty : Uncertainty
        The set (:data:`DEFAULT_UNCERTAINTY` by default).
    requirements : Requirements, optional
        Default: stability with the default margins only.
    mesh : (int, int), optional
        Elements per link of the arms checked (a finer FEM mesh than the design's, e.g.
        ``(8, 8)``): a PD as it is, an output-feedback law through its ``on_arm(arm)``; a
        state-feedback law is refused.
    executor : concurrent.futures.Executor, optional
        Runs the points in parallel (``executor.map``); serial by default.
    n_per_range : int
        Grid values per range, ends included.
    refine : bool
        Add the midpoint between neighbouring points (one range step apart) where the
        verdict changes or the least damping ratio or disk margin falls by more than half.

    Returns
    -------
    Certificate

    Raises
    ------
    ParameterError
        For a delay with a continuous controller, a mesh a controller cannot run on, or
        arguments of the wrong type.

    Examples
    --------
    The default PD over 0 to 10 g of payload and +-10 % of stiffness, at the corners only:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> u = flexctl.Uncertainty(payload_mass=(0.0, 0.01), flexural_rigidity_scale=(0.9, 1.1))
    >>> req = flexctl.Requirements(min_damping=0.02, disk_margin=0.5)
    >>> cert = flexctl.certify(arm, flexctl.PD(), u, req, n_per_range=2)
    >>> cert.verdict, len(cert.table)
    ('robust', 4)
    >>> print(f"least damping ratio {cert.table['min_damping'].min():.4f}, "
    ...       f"worst disk margin {cert.table['disk_margin'].min():.3f}")
    least damping ratio 0.0481, worst disk margin 0.753
    """
    import pandas as pd

    t0 = time.perf_counter()
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    if not isinstance(controller, Controller):
        raise ParameterError(f"controller must be a flexctl Controller; got "
                             f"{type(controller).__name__}")
    if not isinstance(uncertainty, Uncertainty):
        raise ParameterError(f"uncertainty must be an Uncertainty; got "
                             f"{type(uncertainty).__name__}")
    req = Requirements() if requirements is None else requirements
    if not isinstance(req, Requirements):
        raise ParameterError(f"requirements must be a Requirements; got {type(req).__name__}")
    delays = uncertainty.values()["delay_samples"]
    if max(delays) > 0 and controller.sample_time is None:
        raise ParameterError("delay_samples above 0 needs a sampled controller; this one is "
                             "continuous (give delay_samples [0] in the uncertainty set)")
    mesh = _check_mesh(arm, controller, mesh)
    base = arm.params if mesh is None else arm.params.replace(n_elements=mesh)
    names = [k for k, _ in uncertainty.ranges]
    remesh = mesh is not None and callable(getattr(controller, "on_arm", None))

    def task(p):
        pose = p["pose"]
        return (uncertainty.arm_parameters(base, p), controller, pose, int(p["delay_samples"]),
                req, remesh)

    def run(points):
        tasks = [task(p) for p in points]
        res = list(executor.map(_evaluate, tasks)) if executor is not None else [
            _evaluate(t) for t in tasks]
        rows = []
        for p, r in zip(points, res):
            pose = p["pose"] if p["pose"] is not None else _pose_of(arm, controller)
            row = {k: float(p[k]) for k in names}
            row.update(delay_samples=int(p["delay_samples"]), phi_rad=pose[0],
                       beta_rad=pose[1], **r)
            rows.append(row)
        return rows

    vals = uncertainty.values(n_per_range)
    points = uncertainty.points(n_per_range)
    rows = run(points)
    for r in rows:
        r["refined"] = False
    if refine:
        extra = _midpoints(points, rows, vals, names)
        more = run(extra)
        for r in more:
            r["refined"] = True
        rows += more
    for r in rows:
        r["failed"] = ", ".join(req.failed(r))
        r["where"] = _where(r, names)
    table = pd.DataFrame(rows)
    worst, failures = _worst(table, req, names)
    verdict = "unstable" if not table.stable.all() else ("fragile" if failures else "robust")
    cols = [*names, "delay_samples", "phi_rad", "beta_rad", "refined", "stable", "min_damping",
            "least_damped_hz", "spectral_radius", "disk_margin", "sensitivity_peak", "failed",
            "where", "error"]
    return Certificate(verdict=verdict, table=table[cols], worst=worst,
                       failures=tuple(failures), uncertainty=uncertainty, requirements=req,
                       elapsed_s=time.perf_counter() - t0, mesh=mesh)


def _pose_of(arm, controller) -> tuple[float, float]:

    inner = controller
    while isinstance(inner, Delayed):
        inner = inner.controller
    return design_pose(tuple(arm.state_names), inner)


def _midpoints(points, rows, vals, names) -> list[dict[str, Any]]:
    """Midpoints between grid neighbours (one range step apart) where a margin falls steeply."""
    index = {}
    for p, r in zip(points, rows):
        index[_key(p)] = r
    out, seen = [], set()
    for p, r in zip(points, rows):
        for name in names:
            grid = vals[name]
            i = grid.index(p[name])
            if i + 1 >= len(grid):
                continue
            q = dict(p)
            q[name] = grid[i + 1]
            s = index.get(_key(q))
            if s is None or not _steep(r, s):
                continue
            m = dict(p)
            m[name] = 0.5 * (p[name] + q[name])
            if _key(m) not in seen:
                seen.add(_key(m))
                out.append(m)
    return out


def _key(p: dict[str, Any]) -> tuple:
    return tuple((k, v if not isinstance(v, float) else round(v, 15)) for k, v in p.items())


def _steep(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if a["stable"] != b["stable"]:
        return True
    for k in ("min_damping", "disk_margin"):
        x, y = a[k], b[k]
        if np.isfinite(x) and np.isfinite(y) and abs(x - y) > 0.5 * max(abs(x), abs(y)):
            return True
    return False


def _pattern(table, mask, cols) -> str:
    """Which values of which item fail at every point that has them: ', every point with ...'."""
    table = table.assign(pose=list(zip(table.phi_rad, table.beta_rad)))
    if len(table) and bool(mask[table.index].all()):
        return ", at every point of the grid"
    parts = []
    for c in [*cols, "delay_samples", "pose"]:
        if table[c].nunique() < 2:
            continue
        allbad = [v for v, g in table.groupby(c, sort=True) if bool(mask[g.index].all())]
        if allbad and len(allbad) < table[c].nunique():
            vals = ", ".join(f"({v[0]:g}, {v[1]:g})" if isinstance(v, tuple) else f"{v:g}"
                             for v in allbad)
            parts.append(f"{c} {vals}")
    return f", including every point with {'; or '.join(parts)}" if parts else ""


def _worst(table, req: Requirements, names: list[str]) -> tuple[dict[str, dict], list[str]]:
    worst: dict[str, dict] = {}
    failures: list[str] = []
    ok = table[table.error == ""]
    if len(ok):
        worst["stability"] = ok.loc[ok.min_damping.idxmin()].to_dict()
    bad = table[~table.stable]
    grid = table[~table.refined]  # the pattern on the grid: midpoints sit only where it changes
    if len(bad):
        failures.append(f"Not stable (with margin) at {len(bad)} of {len(table)} point(s)"
                        f"{_pattern(grid, ~grid.stable, names)}; least damping ratio "
                        f"{table.min_damping.min():.3g} at {worst['stability']['where']}.")
    stable = table[table.stable]
    for name, sign, limit in (("disk_margin", 1, req.disk_margin),
                              ("min_damping", 1, req.min_damping),
                              ("sensitivity_peak", -1, req.sensitivity_peak)):
        if limit is None or not len(stable):
            continue
        col = stable[name]
        k = col.idxmin() if sign > 0 else col.idxmax()
        worst[name] = stable.loc[k].to_dict()
        miss = stable[stable.failed.str.contains(name)]
        if len(miss):
            failures.append(f"The {name.replace('_', ' ')} requirement "
                            f"({'>=' if sign > 0 else '<='} {limit:g}) fails at {len(miss)} "
                            f"point(s); worst {col[k]:.3g} at {worst[name]['where']}.")
    return worst, failures
