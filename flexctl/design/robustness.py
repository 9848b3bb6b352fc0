"""Robustness of one design over a grid of payloads, poses and other arm parameters.

:func:`robustness_map` runs :func:`flexctl.analyze` of the same controller on every arm of a
grid (payload masses x poses, and any other :class:`~flexctl.ArmParameters` field swept the
same way) through the executor machinery of :func:`flexctl.simulate_many`
(:func:`flexctl.sim.batch.map_tasks`), and says over which payload range the design stays
stable at every pose.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.parameters import ArmParameters
from ..sim.batch import DEFAULT_TIME_LIMIT, CaseFailure, map_tasks
from ..sim.controllers import Controller
from .analysis import analyze

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["RobustnessMap", "robustness_map"]

COLUMNS = ("stable", "least_damping", "least_damped_hz", "disk_margin", "sensitivity_peak",
           "sensitivity_peak_hz")


def _point(task: tuple[ArmParameters, Controller, tuple[float, float]]) -> dict[str, Any]:
    """One grid point (run in a worker): the analysis's verdict as numbers."""
    params, controller, pose = task
    an = analyze(FlexibleArm(params), controller, pose)
    f, z = an.least_damped
    pk = an.sensitivity_peak("input")
    return {"stable": an.stable, "least_damping": z, "least_damped_hz": f,
            "disk_margin": an.disk_margin("input").alpha, "sensitivity_peak": pk.value,
            "sensitivity_peak_hz": pk.frequency_hz}


@dataclass(frozen=True, eq=False)
class RobustnessMap:
    """Result of :func:`robustness_map`.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per grid point: the swept parameters (``payload_mass_kg``, any other field
        by its name), the pose ``phi_rad``, ``beta_rad``, then ``stable``,
        ``least_damping`` (damping ratio of the least damped closed-loop mode) and its
        frequency ``least_damped_hz``, ``disk_margin`` (input, balanced), and
        ``sensitivity_peak`` (input, ``max sigma(S_i)``) with ``sensitivity_peak_hz``.
        A point whose analysis failed has ``stable`` False and the error in ``error``.
    verdict : str
        One sentence: the payload range over which the design is stable at every pose.
    payload_masses : ndarray
        The payload grid in kg.
    poses : tuple of (float, float)
    """

    table: pd.DataFrame
    verdict: str
    payload_masses: np.ndarray
    poses: tuple[tuple[float, float], ...]

    def figure(self, value: str = "least_damping"):
        """Heat map of ``value`` (a column of :attr:`table`) over payload and pose.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from ..plots.analysis import plot_robustness_map

        return plot_robustness_map(self, value=value)


def _values(name: str, v: Any) -> list:
    vals = list(np.atleast_1d(np.asarray(v, dtype=object))) if not isinstance(v, list) else v
    if not vals:
        raise ParameterError(f"{name} needs at least one value")
    return vals


def _verdict(table, masses: np.ndarray) -> str:
    stable_at = {m: bool(table.loc[table.payload_mass_kg == m, "stable"].all()) for m in masses}
    ok = [m for m in masses if stable_at[m]]
    if not ok:
        return "the design is not stable at every pose of the grid for any payload mass tried"
    if len(ok) == len(masses):
        return (f"the design is stable at every pose of the grid over the whole payload range "
                f"tried, {masses.min():g} to {masses.max():g} kg")
    order = np.sort(masses)
    runs, run = [], []
    for m in order:  # contiguous stretches of stable payloads
        if stable_at[m]:
            run.append(m)
        elif run:
            runs.append(run)
            run = []
    if run:
        runs.append(run)
    best = max(runs, key=len)
    bad = [m for m in order if not stable_at[m]]
    span = f"{best[0]:g} kg" if len(best) == 1 else f"{best[0]:g} to {best[-1]:g} kg"
    return (f"the design is stable at every pose of the grid for payload masses {span}; it is "
            f"not at {', '.join(f'{m:g}' for m in bad)} kg")


def robustness_map(
    arm: FlexibleArm,
    controller: Controller,
    *,
    payload_mass: Sequence[float] | float | None = None,
    poses: Sequence[tuple[float, float]] = ((0.0, 0.0),),
    executor: Executor | None = None,
    max_workers: int | None = None,
    progress: bool = False,
    time_limit: float | None = DEFAULT_TIME_LIMIT,
    **fields: Any,
) -> RobustnessMap:
    """Analyse ``controller`` over a grid of arms and poses (see :class:`RobustnessMap`).

    Parameters
    ----------
    arm : FlexibleArm
        The nominal arm; every grid point replaces some of its parameters.
    controller : Controller
        Any kind :func:`flexctl.analyze` takes. The state count must not change over the
        grid (sweep masses, stiffness, damping; not ``n_elements`` for an LQR or LQG).
    payload_mass : float or sequence of float, optional
        Payload masses in kg; default the arm's own.
    poses : sequence of (phi, beta)
        Poses in rad.
    executor : concurrent.futures.Executor, optional
        Where to run (as in :func:`flexctl.simulate_many`); ``None`` starts a process pool.
    max_workers : int, optional
        Workers of the default pool.
    progress : bool
        Show a progress bar (tqdm if installed, a widget in Jupyter; plain text otherwise),
        with the count of failed grid points.
    time_limit : float or None
        Most wall time in s of one grid point (600 s by default, ``None``: no limit), as in
        :func:`flexctl.simulate_many`; a point past it fails with ``TimeoutError``.
    **fields
        Any other :class:`~flexctl.ArmParameters` field and its values, swept the same way
        (e.g. ``structural_damping=[0.0, 2e-4]``).

    Returns
    -------
    RobustnessMap

    Raises
    ------
    ParameterError
        For an unknown field, an empty grid or a pose that is not a pair.

    Examples
    --------
    The default PD over two payloads and two poses (four linear closed loops, run here in
    this process):

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> rmap = flexctl.robustness_map(arm, flexctl.PD(), payload_mass=[0.0, 0.01],
    ...                               poses=[(0.0, 0.0), (0.3, 0.2)], max_workers=1)
    >>> print(rmap.verdict)
    the design is stable at every pose of the grid over the whole payload range tried, 0 to 0.01 kg
    >>> rmap.table.shape, bool(rmap.table["stable"].all())
    ((4, 10), True)
    """
    import pandas as pd

    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    base = arm.params
    known = set(ArmParameters.__dataclass_fields__)
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ParameterError(f"unknown ArmParameters field(s) {', '.join(unknown)}")
    masses = np.asarray(_values("payload_mass", base.payload_mass if payload_mass is None
                                else payload_mass), dtype=float)
    pose_list = []
    for p in poses:
        pp = tuple(float(v) for v in np.asarray(p, dtype=float).reshape(-1))
        if len(pp) != 2 or not np.all(np.isfinite(pp)):
            raise ParameterError(f"each pose must be a finite pair (phi, beta); got {p!r}")
        pose_list.append(pp)
    if not pose_list:
        raise ParameterError("poses needs at least one pose")
    names = sorted(fields)
    swept = [_values(n, fields[n]) for n in names]
    points, tasks, labels = [], [], []
    for m, combo, pose in itertools.product(masses, itertools.product(*swept), pose_list):
        params = base.replace(payload_mass=float(m), **dict(zip(names, combo)))
        row = {"payload_mass_kg": float(m), **dict(zip(names, combo)),
               "phi_rad": pose[0], "beta_rad": pose[1]}
        points.append(row)
        tasks.append((params, controller, pose))
        labels.append(", ".join([f"payload {m:g} kg", *(f"{n} {v:g}" if isinstance(v, float)
                                                         else f"{n} {v}" for n, v in
                                                         zip(names, combo)),
                                 f"pose ({pose[0]:g}, {pose[1]:g}) rad"]))

    out = map_tasks(_point, tasks, executor=executor, max_workers=max_workers,
                    progress=bool(progress), desc="robustness map", time_limit=time_limit,
                    labels=labels)
    rows = []
    for row, res in zip(points, out):
        if isinstance(res, CaseFailure):
            rows.append({**row, **{c: np.nan for c in COLUMNS}, "stable": False,
                         "error": f"{res.error_type}: {res.message}"})
        else:
            rows.append({**row, **res, "error": ""})
    table = pd.DataFrame(rows)
    verdict = _verdict(table, masses)
    failed = [f for f in out if isinstance(f, CaseFailure)]
    if failed:  # counted as unstable above; say so rather than hide it
        verdict += (f" ({len(failed)} of {len(out)} grid points failed and count as not "
                    f"stable, e.g. {failed[0].label}: {failed[0].error_type}; see table.error)")
    return RobustnessMap(table=table, verdict=verdict, payload_masses=masses,
                         poses=tuple(pose_list))
