r"""Run several controllers on the same maneuver and tabulate how they did.

Every controller goes through :func:`flexctl.simulate` with the same arm,
maneuver, solver settings and torque limit, so the comparison is fair.

Every metric has a definition that does not depend on how long the run is:
times count from the end of the maneuver ``t_end``, and everything that is
summed or maximised is taken over the *evaluation horizon* ``[0, t_end + W]``
with ``W`` the residual window (``residual_window``, 1 s by default), so a
longer ``t_final`` changes none of them. The definitions, units and rounding
are in :data:`METRIC_INFO` (the same text goes into every file the command
line writes, see :func:`metric_header`).

Every run is also checked over the whole simulated time ``[0, t_final]``, not only over
the evaluation horizon. It is *bounded* when the solver reaches ``t_final``, the state stays
finite and no link deflects beyond the small-deflection range anywhere
(:func:`unbounded_reasons`); a row that is not has ``bounded`` False, its reasons in
:attr:`Comparison.unbounded`, and no place in :meth:`Comparison.ranking`. It *diverges*
when the trouble is where the metrics do not look (:func:`diverges`): the solver stops, the
state is not finite, or a link is beyond the range after the evaluation horizon or at the
end of the run. Its metrics over the horizon may look good (the window closed before the
divergence) and describe nothing, so they are ``nan`` in the table. Both depend on
``t_final`` by design: a longer run can reveal a divergence a shorter one ends before.

Under gravity the target is the static equilibrium of the end pose: the tip's
settling band is centred on its (sagging) tip, and the residual vibration is
measured from its static tip deflection, so a controller that holds the arm at
rest there has none.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.parameters import check_positive
from .controllers import Controller
from .maneuver import Maneuver, maneuver_text
from .progress import progress_bar
from .results import SMALL_DEFLECTION_LIMIT, SimulationResult, validity_warnings
from .simulation import simulate

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = [
    "Comparison", "compare", "metrics", "METRICS", "METRIC_INFO", "MetricInfo",
    "SETTLE_BAND", "JOINT_BAND", "RESIDUAL_WINDOW", "metric_header", "metric_definitions",
    "round_metrics", "unbounded_reasons", "diverges", "FLAG_INFO", "clip_runs",
]

#: Default settling band of the tip, in m (absolute distance to the target tip position).
SETTLE_BAND = 1e-3
#: Default settling band of each joint angle, in rad.
JOINT_BAND = 1e-3
#: Default residual window after the end of the maneuver, in s.
RESIDUAL_WINDOW = 1.0


@dataclass(frozen=True)
class MetricInfo:
    """What one metric means: its unit and definition, and how it is rounded in files.

    ``digits`` is the number of significant digits written to files (``None``:
    written as computed, the settling times, which already are multiples of
    the output spacing).
    """

    unit: str
    definition: str
    digits: int | None = 4


_SETTLE = ("first time after t_end from which {what} stays within {band} of its end value "
           "{target} up to t_final (a multiple of the output spacing; 0 if it is already "
           "there at t_end; nan if it is outside the band at t_final)")

_OVER = ("largest excursion of {q} beyond {q}_end in the direction of travel over the "
         "evaluation horizon, in percent of the travel (0 if none; nan if {q} does not travel)")

#: Definition, unit and rounding of every metric, in table order.
METRIC_INFO: dict[str, MetricInfo] = {
    "settling_time_s": MetricInfo("s", _SETTLE.format(
        what="the tip", band="settle_band (m, Euclidean distance)",
        target="(the rigid arm's tip at the end pose)"), None),
    "phi_settling_time_s": MetricInfo("s", _SETTLE.format(
        what="phi", band="joint_band (rad)", target="phi_end"), None),
    "beta_settling_time_s": MetricInfo("s", _SETTLE.format(
        what="beta", band="joint_band (rad)", target="beta_end"), None),
    "phi_overshoot_pct": MetricInfo("%", _OVER.format(q="phi"), 3),
    "beta_overshoot_pct": MetricInfo("%", _OVER.format(q="beta"), 3),
    "tip_overshoot_pct": MetricInfo("%", "largest excursion of the tip beyond the target tip "
                                    "position along the straight line from the start tip "
                                    "position to the target, over the evaluation horizon, in "
                                    "percent of that distance (0 if none; nan if the tip "
                                    "does not travel)", 3),
    "peak_tip_deflection_m": MetricInfo("m", "largest |tip deflection| (tip offset from the "
                                        "rigid arm at the same joint angles) over the "
                                        "evaluation horizon"),
    "rms_tip_deflection_m": MetricInfo("m", "RMS of the tip deflection over the evaluation "
                                       "horizon (trapezoidal time average)"),
    "residual_tip_rms_m": MetricInfo("m", "RMS of the tip deflection over the residual window "
                                     "[t_end, t_end + residual_window] (trapezoidal time "
                                     "average)"),
    "residual_tip_peak_m": MetricInfo("m", "largest |tip deflection| over the residual "
                                      "window"),
    "peak_tau1_Nm": MetricInfo("N m", "largest |tau1| applied over the evaluation horizon"),
    "peak_tau2_Nm": MetricInfo("N m", "largest |tau2| applied over the evaluation horizon"),
    "control_energy_J": MetricInfo("J", "absolute mechanical work of the two motors over the "
                                   "evaluation horizon, integral of |tau1 dphi/dt| + |tau2 "
                                   "dgamma/dt| dt (dgamma/dt: motor-2 rate at constant "
                                   "torque)"),
    "control_effort_N2m2s": MetricInfo("N^2 m^2 s", "integral of tau1^2 + tau2^2 dt over "
                                       "the evaluation horizon"),
}
#: Names of the metrics, the columns of :attr:`Comparison.table`.
METRICS = tuple(METRIC_INFO)

_HORIZON = ("evaluation horizon: [0, t_end + residual_window], t_end the end of the "
            "maneuver; samples are the simulation's output grid")


#: The two columns of :attr:`Comparison.table` after the metrics: what the whole run did.
FLAG_INFO: dict[str, MetricInfo] = {
    "bounded": MetricInfo("bool", "the run stays finite and within the small-deflection range "
                          "of the model over the whole simulated time [0, t_final], not only "
                          "over the evaluation horizon", None),
    "diverged": MetricInfo("bool", "the run is lost where the metrics do not look: the solver "
                           "stopped, the state is not finite, or a link is beyond the "
                           "small-deflection range after the evaluation horizon or at the end "
                           "of the run; its metrics are left out (nan)", None),
}


def metric_header(*, settle_band: float = SETTLE_BAND, joint_band: float = JOINT_BAND,
                  residual_window: float = RESIDUAL_WINDOW, prefix: str = "# ") -> str:
    """The definitions of :data:`METRICS` and :data:`FLAG_INFO` as comment lines (for a CSV
    header).

    Parameters
    ----------
    settle_band, joint_band, residual_window : float
        The settings the metrics were computed with (m, rad, s).
    prefix : str
        Put before every line.

    Returns
    -------
    str
        One line per column plus the settings, each ending in a newline.
    """
    lines = [f"metrics of flexctl.compare; settle_band = {settle_band:g} m, joint_band = "
             f"{joint_band:g} rad, residual_window = {residual_window:g} s; {_HORIZON}"]
    lines += [f"{name} [{info.unit}]: {info.definition}"
              for name, info in {**METRIC_INFO, **FLAG_INFO}.items()]
    return "".join(f"{prefix}{line}\n" for line in lines)


def metric_definitions(*, settle_band: float = SETTLE_BAND, joint_band: float = JOINT_BAND,
                       residual_window: float = RESIDUAL_WINDOW) -> dict[str, Any]:
    """JSON-ready definitions: the settings and ``{name: {"unit", "definition"}}`` of every
    column of the table (the metrics, then ``bounded`` and ``diverged``)."""
    return {"settle_band_m": settle_band, "joint_band_rad": joint_band,
            "residual_window_s": residual_window, "horizon": _HORIZON,
            "metrics": {name: {"unit": i.unit, "definition": i.definition}
                        for name, i in {**METRIC_INFO, **FLAG_INFO}.items()}}


def _round(value: float, digits: int | None) -> float:
    if digits is None or not np.isfinite(value) or value == 0.0:
        return float(value)
    return float(round(value, digits - 1 - int(math.floor(math.log10(abs(value))))))


def round_metrics(values: Mapping[str, float] | pd.DataFrame) -> Any:
    """Metrics rounded to what they mean (:attr:`MetricInfo.digits` significant digits).

    Accepts one row (a mapping, as :func:`metrics` returns) or a table with the
    metrics as columns; other entries pass through unchanged.
    """
    if isinstance(values, Mapping):
        return {k: _round(v, METRIC_INFO[k].digits) if k in METRIC_INFO else v
                for k, v in values.items()}
    out = values.copy()
    for k in out.columns:
        if k in METRIC_INFO:
            out[k] = [_round(float(v), METRIC_INFO[k].digits) for v in out[k]]
    return out


def _trapz(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.trapezoid(y, t)) if t.size > 1 else 0.0


def _settling(t: np.ndarray, err: np.ndarray, band: float, t_end: float) -> float:
    """First sample time after t_end from which err <= band up to the end, minus t_end."""
    after = t >= t_end - 1e-9
    ta, ea = t[after], err[after]
    if ta.size == 0 or ea[-1] > band:
        return float("nan")
    outside = np.nonzero(ea > band)[0]
    value = max(0.0, (ta[0] if outside.size == 0 else ta[outside[-1] + 1]) - t_end)
    return round(float(value), 9)  # a sample time less t_end: drop the round-off of the sum


def _overshoot(y: np.ndarray, start: float, end: float) -> float:
    travel = end - start
    if travel == 0:
        return float("nan")
    return 100.0 * max(0.0, float(np.max(np.sign(travel) * (y - end)))) / abs(travel)


def metrics(
    result: SimulationResult,
    *,
    settle_band: float = SETTLE_BAND,
    joint_band: float = JOINT_BAND,
    residual_window: float = RESIDUAL_WINDOW,
) -> dict[str, float]:
    r"""The metrics of one simulation, in SI units, independent of ``t_final``.

    With ``t_end`` the end of the maneuver and ``W = residual_window``:

    * settling times (``settling_time_s`` for the tip, ``phi_settling_time_s``
      and ``beta_settling_time_s`` for the joints) count from ``t_end``: the
      first output time after ``t_end`` from which the tip stays within
      ``settle_band`` m (Euclidean distance) of the rigid arm's tip at the end
      pose, or the joint angle within ``joint_band`` rad of its end value, up
      to ``t_final``. 0 if already settled at ``t_end``, ``nan`` if outside
      the band at ``t_final`` (a longer run may then give a number; it never
      changes a number it gives);
    * ``residual_tip_rms_m`` and ``residual_tip_peak_m``: RMS (trapezoidal time
      average) and peak of the tip deflection over ``[t_end, t_end + W]``;
      ``nan`` if the run ends before ``t_end + W``;
    * everything else over the evaluation horizon ``[0, t_end + W]`` (or the
      whole run if it is shorter): overshoot of each joint and of the tip in
      percent of its travel (the tip's along the straight line from its start
      to its target), peak and RMS tip deflection, peak applied torques, the
      motors' absolute work

      .. math:: E = \int |\tau_1 \dot\phi| + |\tau_2 \dot\gamma| \, dt

      (:math:`\dot\gamma` the motor-2 rate at constant torque) and the effort
      :math:`\int \tau_1^2 + \tau_2^2 \, dt`.

    :data:`METRIC_INFO` has every definition in one sentence.

    Parameters
    ----------
    result : SimulationResult
    settle_band : float
        Settling band of the tip in m (1 mm by default).
    joint_band : float
        Settling band of each joint angle in rad (1 mrad by default).
    residual_window : float
        Length of the residual window after the maneuver in s (1 s by default).

    Returns
    -------
    dict of str to float
        The keys of :data:`METRICS`, in order.

    Examples
    --------
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> ref = flexctl.Maneuver(end=(0.3, 0.2), duration=0.5)
    >>> res = flexctl.simulate(arm, flexctl.PD(), ref, t_final=1.0, dt_out=1e-2)
    >>> m = flexctl.metrics(res, residual_window=0.5)
    >>> print(f"residual tip RMS {1e3 * m['residual_tip_rms_m']:.1f} mm, "
    ...       f"phi overshoot {m['phi_overshoot_pct']:.1f} %")
    residual tip RMS 6.1 mm, phi overshoot 18.5 %
    """
    settle_band = check_positive("settle_band", settle_band)
    joint_band = check_positive("joint_band", joint_band)
    residual_window = check_positive("residual_window", residual_window)
    arm, man, t = result.arm, result.maneuver, result.t
    t_end = man.t_end
    start, end = np.asarray(man.start), np.asarray(man.end)
    tip_start, tip_target = arm.rigid_tip_position(*start), arm.rigid_tip_position(*end)
    static = 0.0  # static tip deflection at the end pose (the sag under gravity)
    if arm.g != 0.0:
        q_end = arm.equilibrium(end).x0[: arm.n_q]
        tip_target, static = arm.tip_position(q_end), float(arm.tip_deflection(q_end))
        tip_start = arm.tip_position(arm.equilibrium(start).x0[: arm.n_q])
    tip = result.tip
    theta = np.column_stack((result.phi, result.beta))

    settling = [_settling(t, np.linalg.norm(tip - tip_target, axis=1), settle_band, t_end)]
    settling += [_settling(t, np.abs(theta[:, k] - end[k]), joint_band, t_end) for k in range(2)]

    tol = 1e-9 * max(1.0, t_end + residual_window)
    h = t <= t_end + residual_window + tol  # the evaluation horizon
    th, defl, tau = t[h], result.tip_deflection[h], result.tau[h]
    over = [_overshoot(theta[h, k], start[k], end[k]) for k in range(2)]
    chord = tip_target - tip_start
    travel = float(np.linalg.norm(chord))
    over.append(_overshoot((tip[h] - tip_start) @ (chord / travel), 0.0, travel)
                if travel > 0 else float("nan"))

    window = h & (t >= t_end - tol)
    covered = t[-1] >= t_end + residual_window - tol and window.sum() > 1
    if covered:
        tw, dw = t[window], result.tip_deflection[window] - static
        residual_rms = math.sqrt(_trapz(dw**2, tw) / (tw[-1] - tw[0]))
        residual_peak = float(np.max(np.abs(dw)))
    else:
        residual_rms = residual_peak = float("nan")
    span = th[-1] - th[0]
    motor_rate = result.dq[h] @ arm.input_matrix  # (dphi, dgamma at constant torque)
    values = [
        *settling, *over,
        float(np.max(np.abs(defl))),
        math.sqrt(_trapz(defl**2, th) / span) if span > 0 else float(abs(defl[0])),
        residual_rms, residual_peak,
        float(np.max(np.abs(tau[:, 0]))), float(np.max(np.abs(tau[:, 1]))),
        _trapz(np.sum(np.abs(tau * motor_rate), axis=1), th),
        _trapz(np.sum(tau**2, axis=1), th),
    ]
    return dict(zip(METRICS, values))


def unbounded_reasons(result: SimulationResult) -> tuple[str, ...]:
    """Why a run does not stay bounded over its whole length (empty when it does).

    A run is bounded when the solver reached ``t_final``, the state is finite everywhere
    and no link deflects beyond :data:`flexctl.sim.results.SMALL_DEFLECTION_LIMIT` of its
    length at any time (:func:`flexctl.sim.results.validity_warnings` over every sample):
    beyond it the model describes no real arm, and a controller that gets there has lost
    the arm, whatever its metrics over the evaluation horizon say.

    Parameters
    ----------
    result : SimulationResult

    Returns
    -------
    tuple of str
        Plain sentences, the time of each event in them.
    """
    out = []
    if not result.success:
        out.append(f"the simulation stopped at t = {float(result.t[-1]):.4g} s: "
                   f"{result.message or 'the solver failed'}")
    out += list(validity_warnings(result.arm, result.x, result.t))
    return tuple(out)


def diverges(result: SimulationResult, *, residual_window: float = RESIDUAL_WINDOW) -> bool:
    """Whether a run is lost where its metrics do not look.

    True when the solver stopped before ``t_final``, the state is not finite somewhere, or
    a link deflects beyond :data:`~flexctl.sim.results.SMALL_DEFLECTION_LIMIT` of its
    length after the evaluation horizon ``[0, t_end + residual_window]`` or at the last
    sample. A run that bends beyond the range during a fast move and comes back does not
    diverge (it is only not bounded, see :func:`unbounded_reasons`).

    Parameters
    ----------
    result : SimulationResult
    residual_window : float
        In s; the horizon ends ``residual_window`` after the run's maneuver ends.
    """
    if not result.success or not np.all(np.isfinite(result.x)):
        return True
    arm, t = result.arm, result.t
    after = t > result.maneuver.t_end + residual_window + 1e-9 * max(1.0, float(t[-1]))
    after[-1] = True
    x = result.x[after]
    return bool(np.any(np.abs(x[:, : arm.n]) > SMALL_DEFLECTION_LIMIT * arm.l1)
                or np.any(np.abs(x[:, arm.n: arm.n + arm.m]) > SMALL_DEFLECTION_LIMIT * arm.l2))



def clip_runs(ax, lost: Sequence[str], unit: str, *, pad: float = 0.15) -> list[str]:
    """Limit an axis to the curves of the runs that stay bounded; clip and note the others.

    A run that diverges would set the scale and flatten every other curve. The axis is
    limited to the range of the other data lines (padded by ``pad`` of it); each line of a
    ``lost`` run (label ``name`` or ``"name: ..."``) is drawn up to where it leaves that
    range, marked there with an x, and a note in the axis gives the time and its peak.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    lost : sequence of str
        Names of the runs to clip (for :meth:`Comparison.figure`, those not bounded).
    unit : str
        Unit of the axis's data, for the note.
    pad : float
        Margin above and below the kept range, as a fraction of it.

    Returns
    -------
    list of str
        The notes written (empty when nothing left the range; the axis is then unchanged).
    """
    def owner(line):
        label = line.get_label()
        return next((n for n in lost if label == n or label.startswith(f"{n}: ")), None)

    data = [ln for ln in ax.get_lines() if ln.get_transform() == ax.transData]
    keep = [np.asarray(ln.get_ydata(), dtype=float) for ln in data if owner(ln) is None]
    keep = np.concatenate(keep) if keep else np.zeros(0)
    keep = keep[np.isfinite(keep)]
    if not keep.size:
        return []
    lo, hi = float(keep.min()), float(keep.max())
    margin = pad * max(hi - lo, 1e-12)
    lo, hi = lo - margin, hi + margin
    first: dict[str, float] = {}
    peaks: dict[str, float] = {}
    for line in data:
        name = owner(line)
        if name is None:
            continue
        t, v = (np.asarray(a, dtype=float) for a in line.get_data())
        finite = v[np.isfinite(v)]
        if finite.size:
            p = float(finite[np.argmax(np.abs(finite))])
            peaks[name] = p if abs(p) > abs(peaks.get(name, 0.0)) else peaks[name]
        out = np.nonzero(~np.isfinite(v) | (v < lo) | (v > hi))[0]
        if out.size:  # drawn up to where it leaves the axis, an x there
            k = int(out[0])
            first[name] = min(first.get(name, np.inf), float(t[k]))
            v = v.copy()
            v[k + 1:] = np.nan
            line.set_ydata(v)
            ax.plot(t[k], np.clip(v[k], lo, hi) if np.isfinite(v[k]) else hi, "x",
                    color=line.get_color(), ms=7, mew=2, zorder=6)
    notes = [f"{n} leaves the axis at {first[n]:.3g} s (x; peak {peaks.get(n, np.nan):.3g} "
             f"{unit})" for n in lost if n in first]
    if notes:
        ax.set_ylim(lo, hi)
        ax.text(0.01, 0.97, "clipped, not bounded: " + "; ".join(notes),
                transform=ax.transAxes, va="top", ha="left", fontsize="x-small",
                color="0.25", bbox=dict(boxstyle="round", fc="w", ec="0.7", alpha=0.85))
    return notes

@dataclass(frozen=True, eq=False)
class Comparison:
    """Result of :func:`compare`.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per controller (indexed by name), the columns :data:`METRICS` then
        ``bounded`` (the run stays bounded over the whole simulated time,
        :func:`unbounded_reasons`) and ``diverged`` (:func:`diverges`). The metrics of a
        run that diverged are ``nan``: they describe a run that is lost
        (``metrics(cmp.results[name])`` still gives them).
    results : dict of str to SimulationResult
        The simulations, by controller name.
    unbounded : dict of str to tuple of str
        For every controller whose run is not bounded, why (sentences with times).
    maneuver : Maneuver
    torque_limit : float or (float, float) or None
    options : dict
        The run settings: ``t_final``, ``dt_out``, ``residual_window`` (s),
        ``settle_band`` (m), ``joint_band`` (rad) and solver options.
    """

    table: pd.DataFrame
    results: dict[str, SimulationResult]
    maneuver: Maneuver
    torque_limit: Any = None
    options: dict[str, Any] = field(default_factory=dict)
    unbounded: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def ranking(self, metric: str = "residual_tip_rms_m") -> pd.Series:
        """The bounded runs by one metric, best (smallest) first.

        Rows that are not bounded (a diverging run, or one that leaves the model's
        small-deflection range), and rows where the metric is ``nan``, are left out.

        Parameters
        ----------
        metric : str
            A column of :attr:`table` (one of :data:`METRICS`, or one a caller added).

        Returns
        -------
        pandas.Series
            The metric's values, indexed by controller.
        """
        flags = ("bounded", "diverged")
        if metric not in self.table.columns or metric in flags:
            names = ", ".join(c for c in self.table.columns if c not in flags)
            raise ParameterError(f"metric must be a metric column of the table ({names}); "
                                 f"got {metric!r}")
        ok = self.table[self.table["bounded"].astype(bool)]
        return ok[metric].astype(float).dropna().sort_values(kind="stable")

    def _settings(self) -> dict[str, float]:
        o = self.options
        return dict(settle_band=o.get("settle_band", SETTLE_BAND),
                    joint_band=o.get("joint_band", JOINT_BAND),
                    residual_window=o.get("residual_window", RESIDUAL_WINDOW))

    def to_csv(self) -> str:
        """The table as CSV text: ``#`` comment lines with every definition, then the
        rows rounded to what they mean (:func:`round_metrics`).

        ``pandas.read_csv(path, comment="#", index_col=0)`` reads it back.
        """
        head = metric_header(**self._settings())
        head += "".join(f"# {name} is not bounded: {why}\n"
                        for name, reasons in self.unbounded.items() for why in reasons)
        return head + round_metrics(self.table).to_csv()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"definitions": ..., "table": {controller: {metric: value}},
        "unbounded": {controller: [reason, ...]}}``, values rounded as in :meth:`to_csv`
        (``nan`` becomes ``None``)."""
        rows = round_metrics(self.table).to_dict(orient="index")
        table = {name: {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                        for k, v in row.items()} for name, row in rows.items()}
        return {"definitions": metric_definitions(**self._settings()), "table": table,
                "unbounded": {k: list(v) for k, v in self.unbounded.items()}}

    def animate(self, **kwargs: Any):
        """The controllers' runs animated side by side on one time base.

        See :func:`flexctl.plots.animation.animate_comparison` for the options.

        Returns
        -------
        flexctl.plots.animation.ArmAnimation
        """
        from ..plots.animation import animate_comparison

        return animate_comparison(self.results, **kwargs)

    def _clip_unbounded(self, axes) -> None:
        """Keep the bounded runs readable: see :func:`clip_runs`."""
        lost = [n for n in self.results if not bool(self.table.loc[n, "bounded"])]
        if lost and len(lost) < len(self.results):
            for ax, unit in zip(axes, ("rad", "mm", "N m", "N m")):
                clip_runs(ax, lost, unit)

    def figure(self, *, figsize: tuple[float, float] = (9.5, 9.0)):
        """Overlay of the joint angles (with references), tip deflections and torques.

        Each controller has its colour; its curves get thinner from the first
        to the last and, after the first, carry a marker of their own at staggered
        places, so a curve lying on another one still shows (an LQG on the LQR it
        approximates). Joint angles: phi solid, beta dashed, the
        references in black. The legends sit to the right of the axes, off
        the data; the grey line marks the end of the maneuver. A run that is not bounded
        (``table["bounded"]`` False) does not set the scale: an axis it would stretch is
        limited to the other runs' range, with a note giving its peak.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt
        from matplotlib.lines import Line2D

        fig, axes = plt.subplots(4, 1, sharex=True, figsize=figsize, layout="constrained")
        n = len(self.results)
        # 0.8 pt apart from the last (0.9 pt) up: a curve on another one still shows
        widths = 0.9 + 0.8 * (n - 1 - np.arange(n)) if n > 1 else np.array([1.5])
        first = next(iter(self.results.values()))
        axes[0].plot(first.t, first.theta_ref[:, 0], color="k", ls=":", lw=1.2,
                     label="phi reference", zorder=5)
        axes[0].plot(first.t, first.theta_ref[:, 1], color="k", ls=(0, (6, 2, 1, 2, 1, 2)), lw=1.2,
                     label="beta reference", zorder=5)
        markers = ("", "o", "s", "^", "v", "D", "P", "X")
        for k, (name, r) in enumerate(self.results.items()):
            style = dict(color=f"C{k % 10}", lw=widths[k], zorder=2 + k / n)
            if k:  # and a marker of its own, staggered: it shows where the lines coincide
                every = max(1, r.t.size // 10)  # ten per run, evenly in time
                style.update(marker=markers[k % len(markers)], ms=5, mfc="white",
                             mec=f"C{k % 10}", mew=1.2, markevery=(k * every // n, every))
            axes[0].plot(r.t, r.phi, ls="-", label=f"{name}: phi", **style)
            axes[0].plot(r.t, r.beta, ls="--", label=f"{name}: beta", **style)
            axes[1].plot(r.t, 1e3 * r.tip_deflection, label=name, **style)
            axes[2].plot(r.t, r.tau[:, 0], label=name, **style)
            axes[3].plot(r.t, r.tau[:, 1], label=name, **style)
        axes[0].set_ylabel("joint angle (rad)")
        axes[1].set_ylabel("tip deflection (mm)")
        axes[2].set_ylabel("tau1 (N m)")
        axes[3].set_ylabel("tau2 (N m)")
        axes[3].set_xlabel("time (s)")
        t_end = float(self.maneuver.t_end)
        for ax in axes:
            ax.axvline(t_end, color="0.6", lw=0.9, zorder=1)
            ax.grid(True, alpha=0.3)
        self._clip_unbounded(axes)
        end_line = Line2D([], [], color="0.6", lw=0.9,
                          label=f"end of maneuver ({t_end:g} s)")
        joints = [Line2D([], [], color="0.3", ls="-", label="phi"),
                  Line2D([], [], color="0.3", ls="--", label="beta"),
                  *axes[0].get_lines()[:2], end_line]
        axes[0].legend(handles=joints, fontsize="small", loc="upper left",
                       bbox_to_anchor=(1.01, 1.0), title="joint angles")
        named = [ln for ln in axes[1].get_lines() if not ln.get_label().startswith("_")]
        axes[1].legend(handles=named, fontsize="small", loc="upper left",
                       bbox_to_anchor=(1.01, 1.0), title="controller")
        t_final = float(self.options.get("t_final", max(float(r.t[-1])
                                                         for r in self.results.values())))
        stopped = [f"{name} stopped at {float(r.t[-1]):.3g} s"
                   for name, r in self.results.items() if float(r.t[-1]) < t_final - 1e-9]
        fig.suptitle(f"{', '.join(self.results)} on {maneuver_text(self.maneuver)}, "
                     f"simulated to {t_final:.3g} s" + "".join(f"; {s}" for s in stopped),
                     fontsize="medium")
        return fig


def compare(
    arm: FlexibleArm,
    controllers: Mapping[str, Controller] | Sequence[Controller],
    maneuver: Maneuver,
    t_final: float,
    dt_out: float = 1e-3,
    *,
    torque_limit: float | tuple[float, float] | None = None,
    settle_band: float = SETTLE_BAND,
    joint_band: float = JOINT_BAND,
    residual_window: float = RESIDUAL_WINDOW,
    progress: Callable[[str], None] | bool | None = None,
    maneuvers: Mapping[str, Maneuver] | None = None,
    **sim_options: Any,
) -> Comparison:
    """Simulate each controller on the same maneuver and tabulate the metrics.

    Parameters
    ----------
    arm : FlexibleArm
        The nonlinear plant.
    controllers : dict of str to Controller, or sequence of Controller
        Named controllers; a sequence is named ``"<kind>"``, ``"<kind>_2"``, ...
    maneuver : Maneuver
    t_final : float
        End time of every simulation in s; at least ``maneuver.t_end +
        residual_window``, so that the residual window is covered.
    dt_out : float
        Output spacing in s.
    torque_limit : float or (float, float), optional
        Actuator limits in N m, the same for every controller.
    settle_band, joint_band, residual_window : float
        Tip settling band in m, joint settling band in rad, residual window in
        s (see :func:`metrics`).
    progress : callable or bool, optional
        A callable is called with a short message before each simulation;
        ``True`` shows a progress bar (tqdm if installed, a widget in Jupyter;
        plain text on standard error otherwise).
    maneuvers : dict of str to Maneuver, optional
        Per-controller maneuvers that replace ``maneuver`` for the named
        controllers, e.g. the same move shaped (:meth:`flexctl.Shaper.shape`).
        They must share its start and end poses; the metrics of each run use
        its own maneuver: the residual window and the settling times start
        when the shaped move ends (``ShapedManeuver.shaper_delay`` after the
        unshaped one), and ``t_final`` must cover the latest end plus the
        residual window.
    **sim_options
        Passed to :func:`flexctl.simulate` (``method``, ``rtol``, ``atol``, ``max_step``).

    Returns
    -------
    Comparison
        A run that does not stay bounded to ``t_final`` (:func:`unbounded_reasons`) has
        ``bounded`` False and its reasons in :attr:`Comparison.unbounded`; one that
        diverges (:func:`diverges`) also ``diverged`` True and ``nan`` metrics.

    Examples
    --------
    The default PD against a softer one, on the same 0.5 s move:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> ref = flexctl.Maneuver(end=(0.3, 0.2), duration=0.5)
    >>> soft = flexctl.PD(kp=(1.3, 0.15), kd=(0.28, 0.033))
    >>> cmp = flexctl.compare(arm, {"PD": flexctl.PD(), "soft": soft}, ref, t_final=1.0,
    ...                       dt_out=1e-2, residual_window=0.5)
    >>> {name: round(1e3 * v, 1) for name, v in cmp.table["residual_tip_rms_m"].items()}  # mm
    {'PD': 6.1, 'soft': 4.4}
    >>> cmp.ranking().index.tolist()
    ['soft', 'PD']
    """
    import pandas as pd

    if isinstance(controllers, Mapping):
        named = dict(controllers)
    elif isinstance(controllers, Sequence) and not isinstance(controllers, str):
        named = {}
        for c in controllers:
            base = getattr(c, "kind", "controller")
            name, k = base, 1
            while name in named:
                k += 1
                name = f"{base}_{k}"
            named[name] = c
    else:
        raise ParameterError("controllers must be a dict of name to Controller or a list")
    if not named:
        raise ParameterError("controllers must not be empty")
    for name, c in named.items():
        if not isinstance(name, str) or not isinstance(c, Controller):
            raise ParameterError(f"controllers[{name!r}] must be a flexctl Controller named by a "
                                 f"str; got {type(c).__name__}")
    if not isinstance(maneuver, Maneuver):
        raise ParameterError(f"maneuver must be a Maneuver; got {type(maneuver).__name__}")
    own = {} if maneuvers is None else dict(maneuvers)
    for name, m in own.items():
        if name not in named:
            raise ParameterError(f"maneuvers[{name!r}] names no controller")
        if not isinstance(m, Maneuver):
            raise ParameterError(f"maneuvers[{name!r}] must be a Maneuver; got "
                                 f"{type(m).__name__}")
        if m.start != maneuver.start or m.end != maneuver.end:
            raise ParameterError(f"maneuvers[{name!r}] must go from {maneuver.start} to "
                                 f"{maneuver.end} like the others")
    t_final = check_positive("t_final", t_final)
    settle_band = check_positive("settle_band", settle_band)
    joint_band = check_positive("joint_band", joint_band)
    residual_window = check_positive("residual_window", residual_window)
    latest = max([maneuver.t_end, *(m.t_end for m in own.values())])
    horizon = latest + residual_window
    if t_final < horizon - 1e-9 * max(1.0, horizon):
        which = "latest (shaped) maneuver's" if latest > maneuver.t_end else "maneuver's"
        raise ParameterError(f"t_final must cover the {which} end {latest:g} s plus "
                             f"the residual window {residual_window:g} s ({horizon:g} s); got "
                             f"{t_final:g}")
    results = {}
    bar = progress_bar(len(named), "compare", enabled=progress is True, notebook=True)
    with bar:
        for k, (name, c) in enumerate(named.items()):
            if callable(progress):
                progress(f"simulating {name} ({k + 1}/{len(named)})")
            bar.set_postfix_str(name)
            results[name] = simulate(arm, c, own.get(name, maneuver), t_final, dt_out,
                                     torque_limit=torque_limit, **sim_options)
            bar.update(1)
    settings = dict(settle_band=settle_band, joint_band=joint_band,
                    residual_window=residual_window)
    unbounded = {name: why for name, r in results.items() if (why := unbounded_reasons(r))}
    lost = {name for name in unbounded
            if diverges(results[name], residual_window=residual_window)}
    rows = {}
    for name, r in results.items():
        # a diverging run's metrics over the horizon describe nothing: they are not ranked
        rows[name] = (dict.fromkeys(METRICS, float("nan")) if name in lost
                      else metrics(r, **settings))
    table = pd.DataFrame.from_dict(rows, orient="index", columns=list(METRICS))
    table["bounded"] = [name not in unbounded for name in table.index]
    table["diverged"] = [name in lost for name in table.index]
    table.index.name = "controller"
    return Comparison(table=table, results=results, maneuver=maneuver,
                      torque_limit=torque_limit,
                      options=dict(t_final=t_final, dt_out=dt_out, **settings,
                                   **sim_options), unbounded=unbounded)
