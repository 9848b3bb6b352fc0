"""Figures of a calibration: measured responses beside the model before and after the fit."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..design.calibration import CalibrationResult
from ..design.frf import FrequencyExperiment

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


def _panels(result: CalibrationResult, i: int) -> int:
    n = len(result.channels[i])
    return 2 * n if isinstance(result.experiments[i], FrequencyExperiment) else n


def plot_calibration(result: CalibrationResult, *, experiments: int | list[int] | None = None,
                     figsize: tuple[float, float] | None = None) -> Figure:
    """Measured vs model responses with the start and the fitted parameters.

    One column per experiment: for a time series one row per fitted channel (measured
    outputs, then the torques of a closed-loop record) over time; for a frequency response
    two rows per channel, magnitude in dB and phase in degrees over a logarithmic frequency
    axis.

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

    idx = list(range(len(result.experiments))) if experiments is None else (
        [experiments] if isinstance(experiments, int) else list(experiments))
    rows = max(_panels(result, i) for i in idx)
    # a frequency response's labels (|output/input| (dB re 1 unit)) need taller rows, but
    # the whole figure stays within a screen (about 10 in): many channels get lower rows
    height = 2.3 if any(isinstance(result.experiments[i], FrequencyExperiment)
                        for i in idx) else 1.9
    height = min(height, 9.4 / rows)
    fig, axes = plt.subplots(rows, len(idx), squeeze=False, layout="constrained",
                             figsize=figsize or (5.0 * len(idx) + 1.5, height * rows + 0.6))
    # measured as a wide light band under the model's thin lines, so it stays visible
    # where the fit lies on it
    styles = (dict(color="0.75", lw=4.5, label="measured"),
              dict(ls="--", color="tab:orange", lw=1.0, label="model, start"),
              dict(color="tab:blue", lw=1.0, label="model, fitted"))
    for c, i in enumerate(idx):
        exp = result.experiments[i]
        n_used = _panels(result, i)
        for r in range(n_used, rows):
            axes[r, c].set_visible(False)
        if isinstance(exp, FrequencyExperiment):
            f = exp.frequency
            for k, name in enumerate(result.channels[i]):
                ax_m, ax_p = axes[2 * k, c], axes[2 * k + 1, c]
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
                ax_m.set_ylabel(f"|{name}| (dB re 1 {channel_unit(name)})", fontsize="small")
                ax_p.set_ylabel(f"phase {name} (deg)", fontsize="small")
                ax_p.sharex(ax_m)
                for ax in (ax_m, ax_p):
                    ax.grid(alpha=0.3, which="both")
            axes[n_used - 1, c].set_xlabel("frequency (Hz)")
        else:
            data = np.hstack((exp.y, exp.tau)) if exp.closed_loop else exp.y
            t = exp.t - exp.t[0]
            for r, name in enumerate(result.channels[i]):
                ax = axes[r, c]
                curves = (data[:, r], result.before[i][:, r], result.after[i][:, r])
                for y, style in zip(curves, styles):
                    ax.plot(t, y, **style)
                ax.set_ylabel(f"{name} ({channel_unit(name)})")
                ax.grid(alpha=0.3)
                if r:
                    ax.sharex(axes[0, c])
            axes[n_used - 1, c].set_xlabel("time (s)")
        axes[0, c].set_title(exp.source, fontsize="medium")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, frameon=False)
    return fig
