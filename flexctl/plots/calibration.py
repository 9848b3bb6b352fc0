"""Figures of a calibration: measured responses beside the model before and after the fit."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..identify.calibration import CalibrationResult
from ..identify.frf import FrequencyExperiment

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["plot_calibration", "channel_unit"]


def channel_unit(name: str) -> str:
    """SI unit of a fitted channel (output catalogue name, tau1 / tau2, or ``output/input``
    of a frequency response)."""
    if "/" in name:
        out, inp = name.split("/", 1)
        return f"{channel_unit(out)} / {'rad' if inp.endswith('_ref') else 'N m'}"
    if name in ("tau1", "tau2"):
        return "N m"
    if name == "tip_acceleration":
        return "m/s^2"
    if name in ("tip_x", "tip_y", "tip_deflection", "joint2_deflection"):
        return "m"
    if name.startswith("dU"):
        return "m/s"
    if name.startswith("U"):
        return "m"
    return "rad/s" if name.startswith("d") else "rad"


def _is_frf(result: CalibrationResult, i: int) -> bool:
    return isinstance(result.experiments[i], FrequencyExperiment)


def plot_calibration(result: CalibrationResult, *, experiments: int | list[int] | None = None,
                     figsize: tuple[float, float] | None = None) -> Figure:
    """Measured vs model responses with the start and the fitted parameters.

    One row per fitted channel. A time series takes one column (measured outputs, then the
    torques of a closed-loop record, over time); a frequency response two, magnitude in dB
    and phase in degrees over a logarithmic frequency axis.

    Parameters
    ----------
    result : CalibrationResult
    experiments : int or list of int, optional
        Which experiments to draw (indices); all by default.
    figsize : (float, float), optional
        Figure size in inches.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    from .modal import plain_log_ticks

    idx = list(range(len(result.experiments))) if experiments is None else (
        [experiments] if isinstance(experiments, int) else list(experiments))
    # a time series takes one column, a frequency response two (magnitude, phase); one row
    # per channel, so a many-channel response grows downwards in rows of readable height
    first = np.cumsum([0] + [2 if _is_frf(result, i) else 1 for i in idx])
    rows = max(len(result.channels[i]) for i in idx)
    widths = [w for i in idx for w in ((4.2, 4.2) if _is_frf(result, i) else (5.0,))]
    fig, axes = plt.subplots(rows, int(first[-1]), squeeze=False, layout="constrained",
                             figsize=figsize or (sum(widths) + 1.0, 2.0 * rows + 0.9))
    # measured as a wide light band under the model's thin lines, so it stays visible
    # where the fit lies on it
    styles = (dict(color="0.75", lw=4.5, label="measured"),
              dict(ls="--", color="tab:orange", lw=1.0, label="model, start"),
              dict(color="tab:blue", lw=1.0, label="model, fitted"))
    for c0, i in zip(first, idx):
        exp = result.experiments[i]
        names = result.channels[i]
        span = 2 if _is_frf(result, i) else 1
        for r in range(len(names), rows):
            for c in range(c0, c0 + span):
                axes[r, c].set_visible(False)
        if _is_frf(result, i):
            f = exp.frequency
            for k, name in enumerate(names):
                ax_m, ax_p = axes[k, c0], axes[k, c0 + 1]
                G_meas = exp.G[:, k]
                # the model's phase on the branch nearest the measured (unwrapped) phase, so
                # a fitted curve lies on the measurement instead of 360 deg away from it
                phase = np.unwrap(np.angle(G_meas))
                curves = (G_meas, result.before[i][:, k], result.after[i][:, k])
                for j, (G, style) in enumerate(zip(curves, styles)):
                    if j == 0:  # measured at discrete frequencies: points, visible under the fit
                        style = dict(style, color="0.45", ls="none", marker="o", ms=3.0, lw=0)
                    ax_m.semilogx(f, 20 * np.log10(np.abs(G)), **style)
                    ax_p.semilogx(f, np.rad2deg(phase + (np.angle(G / G_meas) if j else 0.0)),
                                  **style)
                # the channel in the title, the unit in the label: both stay short
                where = f"{exp.source}: " if k == 0 else ""
                ax_m.set_title(f"{where}|{name}|", fontsize="medium")
                ax_p.set_title(f"{where}phase of {name}", fontsize="medium")
                ax_m.set_ylabel(f"magnitude (dB re 1 {channel_unit(name)})", fontsize="small")
                ax_p.set_ylabel("phase (deg)", fontsize="small")
                ax_p.sharex(ax_m)
                for ax in (ax_m, ax_p):
                    ax.grid(alpha=0.3, which="both")
                    plain_log_ticks(ax.xaxis)
                if k:
                    ax_m.sharex(axes[0, c0])
            for c in (c0, c0 + 1):
                axes[len(names) - 1, c].set_xlabel("frequency (Hz)")
        else:
            data = np.hstack((exp.y, exp.tau)) if exp.closed_loop else exp.y
            t = exp.t - exp.t[0]
            for r, name in enumerate(names):
                ax = axes[r, c0]
                curves = (data[:, r], result.before[i][:, r], result.after[i][:, r])
                for y, style in zip(curves, styles):
                    ax.plot(t, y, **style)
                ax.set_ylabel(f"{name} ({channel_unit(name)})")
                ax.grid(alpha=0.3)
                if r:
                    ax.sharex(axes[0, c0])
            axes[len(names) - 1, c0].set_xlabel("time (s)")
            axes[0, c0].set_title(exp.source, fontsize="medium")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, frameon=False)
    return fig
