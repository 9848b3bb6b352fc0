"""The linear closed loop at every pose a maneuver passes through, not at one pose.

A controller that is stable at its design pose may not be at the other end of the move:
the arm's inertia, and so its modes, change with the relative angle ``beta - phi``.
:func:`analyze_maneuver` runs :func:`flexctl.analyze` at the poses of
:func:`maneuver_poses` (the start, the end and the pose of the largest relative angle on
the way) and gives one verdict over all of them: stable only if every pose is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..sim.controllers import Controller
from ..sim.maneuver import Maneuver
from .analysis import LoopAnalysis, analyze

__all__ = ["maneuver_poses", "analyze_maneuver", "ManeuverAnalysis"]

#: Samples of the reference searched for the largest relative angle.
PATH_SAMPLES = 201


def maneuver_poses(maneuver: Maneuver, *, samples: int = PATH_SAMPLES
                   ) -> dict[str, tuple[float, float]]:
    """The poses (phi, beta) in rad a maneuver's reference passes through, by label.

    ``"start"`` and ``"end"``, and ``"largest relative angle"``: the pose on the
    reference (sampled at ``samples`` times over the move) where ``|beta - phi|`` is
    largest, when that is neither end. A straight move in joint space has it at an end;
    a shaped one (:class:`flexctl.ShapedManeuver`) may not.

    Parameters
    ----------
    maneuver : Maneuver
    samples : int
        Times sampled over ``[t_start, t_end]`` (at least 2).

    Returns
    -------
    dict of str to (float, float)
    """
    if not isinstance(maneuver, Maneuver):
        raise ParameterError(f"maneuver must be a Maneuver; got {type(maneuver).__name__}")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
        raise ParameterError(f"samples must be an integer >= 2; got {samples!r}")
    poses = {"start": tuple(map(float, maneuver.start)), "end": tuple(map(float, maneuver.end))}
    t = np.linspace(maneuver.t_start, maneuver.t_end, int(samples))
    theta = np.atleast_2d(maneuver(t)[0])
    rel = np.abs(theta[:, 1] - theta[:, 0])
    k = int(np.argmax(rel))
    pose = (float(theta[k, 0]), float(theta[k, 1]))
    ends = max(abs(poses["start"][1] - poses["start"][0]), abs(poses["end"][1] - poses["end"][0]))
    if rel[k] > ends + 1e-9 * max(1.0, ends):
        poses["largest relative angle"] = pose
    return poses


def _at(controller: Controller, pose: tuple[float, float]) -> Controller:
    """The controller's law at a pose: a gain-scheduled one frozen there."""
    frozen = getattr(controller, "frozen", None)
    return frozen(pose[1] - pose[0]) if callable(frozen) else controller


@dataclass(frozen=True, eq=False)
class ManeuverAnalysis:
    """:func:`flexctl.analyze` at each pose a maneuver passes through, and one verdict.

    Attributes
    ----------
    analyses : dict of str to LoopAnalysis
        By pose label (see :func:`maneuver_poses`).
    """

    analyses: dict[str, LoopAnalysis]

    @property
    def stable(self) -> bool:
        """True when the linear closed loop is stable at every pose."""
        return all(a.stable for a in self.analyses.values())

    @property
    def worst(self) -> str:
        """Label of the least stable pose: an unstable one first, else the least damped."""
        def key(label):
            a = self.analyses[label]
            return (a.stable, a.least_damped[1])

        return min(self.analyses, key=key)

    def _where(self) -> str:
        return ", ".join(f"{k} ({a.pose[0]:g}, {a.pose[1]:g})" for k, a in self.analyses.items())

    @property
    def verdict(self) -> str:
        """One sentence over every pose: stable or where not, the least damped mode there."""
        n = len(self.analyses)
        worst = self.analyses[self.worst]
        if not self.stable:
            bad = [k for k, a in self.analyses.items() if not a.stable]
            return (f"NOT stable at {len(bad)} of the {n} poses the maneuver passes through "
                    f"({', '.join(bad)}); at the {self.worst}: {worst.verdict}")
        f, z = worst.least_damped
        peak = max(self.analyses.values(), key=lambda a: a.sensitivity_peak("input").value)
        return (f"linear closed loop stable at all {n} poses the maneuver passes through "
                f"({self._where()} rad): least damped mode {f:.1f} Hz, damping ratio {z:.3g} "
                f"at the {self.worst}; largest input sensitivity peak {peak.peak_text()} at "
                f"pose ({peak.pose[0]:g}, {peak.pose[1]:g})")

    def summary(self) -> dict[str, Any]:
        """JSON-ready: ``stable`` (every pose), ``worst`` and each pose's
        :meth:`LoopAnalysis.summary` under ``poses``, by label."""
        return {"stable": self.stable, "worst": self.worst, "verdict": self.verdict,
                "poses": {k: a.summary() for k, a in self.analyses.items()}}


def analyze_maneuver(arm: FlexibleArm, controller: Controller, maneuver: Maneuver,
                     **options: Any) -> ManeuverAnalysis:
    """:func:`flexctl.analyze` of a controller at every pose of :func:`maneuver_poses`.

    A gain-scheduled controller (one with a ``frozen(theta2)`` method, e.g.
    :class:`flexctl.design.scheduling.ScheduledLQRController`) is analysed with its gain
    at each pose's relative angle; any other with its one law.

    Parameters
    ----------
    arm : FlexibleArm
    controller : Controller
    maneuver : Maneuver
    **options
        Passed to :func:`flexctl.analyze` (``sample_time``, ``delay``).

    Returns
    -------
    ManeuverAnalysis

    Raises
    ------
    ParameterError
        When :func:`flexctl.analyze` has no linear model of the controller.
    """
    poses = maneuver_poses(maneuver)
    return ManeuverAnalysis({k: analyze(arm, _at(controller, p), p, **options)
                             for k, p in poses.items()})
