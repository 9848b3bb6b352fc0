"""Plots of the arm's modes and linear frequency responses.

Each function returns its matplotlib Figure; matplotlib is imported only when
a plot is drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal

import control as ct
import numpy as np

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize
from ..model.modal import (
    FrequencyMap,
    frequency_map,
    modal_analysis,
    nonminimum_phase_zeros,
    transmission_zeros,
)

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["plot_mode_shapes", "plot_frequency_map", "plot_bode", "plot_pole_zero"]


def _figure(nrows: int = 1, ncols: int = 1, **kw):
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, squeeze=False, **kw)


def plot_mode_shapes(
    arm: FlexibleArm,
    phi: float = 0.0,
    beta: float = 0.0,
    *,
    joints: Literal["free", "locked"] = "free",
    n_modes: int = 4,
    scale: float = 0.1,
) -> Figure:
    """Mode shapes drawn on the arm, one panel per mode.

    Parameters
    ----------
    arm : FlexibleArm
    phi, beta : float
        Pose in rad.
    joints : {"free", "locked"}
        As in :func:`flexctl.model.modal.modal_analysis`.
    n_modes : int
        Lowest modes to draw (>= 1).
    scale : float
        Largest node displacement drawn (linearised), as a fraction of ``l1 + l2``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
        raise ParameterError(f"n_modes must be an integer >= 1; got {n_modes!r}")
    res = modal_analysis(arm, phi, beta, joints=joints)
    n_modes = min(n_modes, len(res))
    q0 = arm.pose_state(phi, beta)[: arm.n_q]
    rest = arm.node_positions(q0)
    ncols = min(n_modes, 2)
    nrows = -(-n_modes // ncols)
    fig, axes = _figure(nrows, ncols, figsize=(5 * ncols, 3.4 * nrows), layout="constrained")
    reach = arm.l1 + arm.l2
    for k, ax in enumerate(axes.flat):
        if k >= n_modes:
            ax.set_visible(False)
            continue
        shape, h = res.shapes[:, k].real, 1e-6
        # linearised node motion per unit modal amplitude (central difference)
        disp = (arm.node_positions(q0 + h * shape) - arm.node_positions(q0 - h * shape)) / (2 * h)
        amp = scale * reach / max(np.linalg.norm(disp, axis=1).max(), 1e-300)
        for sign, style, label in ((1.0, "-", "+ shape (one extreme)"),
                                   (-1.0, "--", "- shape (half a period later)")):
            p = rest + sign * amp * disp
            ax.plot(p[:, 0], p[:, 1], style, marker="o", ms=3, color="C0" if sign > 0 else "C1",
                    label=label)
        ax.plot(rest[:, 0], rest[:, 1], color="0.6", lw=3, zorder=0, label="at rest")
        ax.plot([0.0], [0.0], "ks", label="base")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        zeta = res.damping_ratios[k] if abs(res.damping_ratios[k]) > 1e-9 else 0.0
        ax.set_title(f"mode {k + 1}: {res.frequencies[k]:.1f} Hz, zeta = {zeta:.3g}")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize="small")
    fig.suptitle(f"Mode shapes, joints {joints}, phi = {phi:.2f} rad, beta = {beta:.2f} rad "
                 f"(largest node motion drawn {scale:g} of the reach)")
    return fig


def plot_frequency_map(
    arm_or_map: FlexibleArm | FrequencyMap,
    theta2_values: Sequence[float] | np.ndarray | None = None,
    *,
    joints: Literal["free", "locked"] = "free",
    n_modes: int | None = None,
) -> Figure:
    """Natural frequencies against the joint-2 angle.

    Parameters
    ----------
    arm_or_map : FlexibleArm or FrequencyMap
        An arm (then the map is computed) or a map from :func:`flexctl.model.modal.frequency_map`.
    theta2_values : array_like, optional
        Joint-2 angles in rad; default 0 to pi in 37 steps (arm only).
    joints : {"free", "locked"}
        Arm only.
    n_modes : int, optional
        Lowest modes to draw; all by default.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if isinstance(arm_or_map, FrequencyMap):
        fmap = arm_or_map
    elif isinstance(arm_or_map, FlexibleArm):
        th = np.linspace(0.0, np.pi, 37) if theta2_values is None else theta2_values
        fmap = frequency_map(arm_or_map, th, joints=joints)
    else:
        raise ParameterError(f"expected a FlexibleArm or FrequencyMap; got "
                             f"{type(arm_or_map).__name__}")
    f = fmap.frequencies if n_modes is None else fmap.frequencies[:, :n_modes]
    fig, axes = _figure(figsize=(7, 4), layout="constrained")
    ax = axes[0, 0]
    for k in range(f.shape[1]):
        ax.plot(np.degrees(fmap.theta2), f[:, k], label=f"mode {k + 1}")
    ax.set_xlabel("joint-2 angle beta - phi (deg)")
    ax.set_ylabel("natural frequency (Hz)")
    ax.set_yscale("log")
    plain_log_ticks(ax.yaxis)
    ax.set_title(f"Natural frequencies across the workspace ({fmap.joints})")
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(True, which="both", alpha=0.3)
    return fig


def plain_log_ticks(axis) -> None:
    """Log-axis tick labels as plain numbers (30, 40, 60), not ``3x10^1``, and enough of them.

    Over less than a decade every minor tick is labelled; up to about two and a half
    decades the 2 and 5 of each decade too (a span of 20 to 300 Hz would otherwise show
    one label, 100); wider spans label the decades only.
    """
    import math

    from matplotlib.ticker import FuncFormatter, LogLocator

    fmt = FuncFormatter(lambda v, _: f"{v:g}")
    axis.set_major_formatter(fmt)
    lo, hi = sorted(axis.get_view_interval())
    decades = math.log10(hi / lo) if lo > 0 else math.inf
    if decades < 1:  # less than a decade: label the minor ticks too
        axis.set_minor_locator(LogLocator(subs=(1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)))
        axis.set_minor_formatter(fmt)
    elif decades < 2.5:
        axis.set_minor_locator(LogLocator(subs=tuple(float(k) for k in range(2, 10))))

        def two_and_five(v, _):
            mantissa = v / 10 ** math.floor(math.log10(v) + 1e-9)
            whole = abs(mantissa - round(mantissa)) < 1e-6
            return f"{v:g}" if whole and round(mantissa) in (2, 5) else ""
        axis.set_minor_formatter(FuncFormatter(two_and_five))
    else:
        axis.set_minor_formatter(FuncFormatter(lambda v, _: ""))


def _phase_deg(h: np.ndarray) -> np.ndarray:
    """Phase in degrees, unwrapped, with a gap (NaN) at each jump of an undamped mode.

    An undamped mode (or zero) turns the phase by 180 degrees between two
    frequency samples. Unwrapping such a jump is a coin toss, and a line
    drawn across it is a vertical stroke that looks like a resonance peak;
    the gap shows the jump for what it is.
    """
    ph = np.degrees(np.unwrap(np.angle(h)))
    jump = np.abs(np.diff(ph)) > 90.0
    out = ph.astype(float).copy()
    if np.any(jump):
        idx = np.nonzero(jump)[0] + 1
        out = np.insert(out, idx, np.nan)
    return out


def _with_gaps(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    ph = np.degrees(np.unwrap(np.angle(h)))
    idx = np.nonzero(np.abs(np.diff(ph)) > 90.0)[0] + 1
    return np.insert(x.astype(float), idx, np.nan)


def _system(sys_or_arm, phi, beta, outputs) -> ct.StateSpace:
    if isinstance(sys_or_arm, FlexibleArm):
        return linearize(sys_or_arm, phi, beta, outputs=outputs)
    if isinstance(sys_or_arm, ct.StateSpace):
        return sys_or_arm
    raise ParameterError(f"expected a FlexibleArm or control.StateSpace; got "
                         f"{type(sys_or_arm).__name__}")


_UNITS = {"tip_x": "m", "tip_y": "m", "tip_deflection": "m", "joint2_deflection": "m"}


def plot_bode(
    sys_or_arm: ct.StateSpace | FlexibleArm,
    phi: float = 0.0,
    beta: float = 0.0,
    *,
    outputs: Sequence[str] = ("tip_deflection", "phi", "beta"),
    inputs: Sequence[str] = ("tau1", "tau2"),
    omega: np.ndarray | None = None,
) -> Figure:
    """Bode plots from the joint torques to the tip deflection and the hub angles.

    Parameters
    ----------
    sys_or_arm : control.StateSpace or FlexibleArm
        A linear model with these outputs, or an arm linearised at (phi, beta).
    phi, beta : float
        Pose in rad (arm only).
    outputs, inputs : sequence of str
        Channels to draw; one column per input, magnitude and phase rows per output.
    omega : ndarray, optional
        Frequencies in rad/s; by default 1 to 10^4 rad/s.

    Returns
    -------
    matplotlib.figure.Figure
    """
    sys = _system(sys_or_arm, phi, beta, tuple(outputs))
    for o in outputs:
        if o not in sys.output_labels:
            raise ParameterError(f"output {o!r} not in the system's {sys.output_labels}")
    for i in inputs:
        if i not in sys.input_labels:
            raise ParameterError(f"input {i!r} not in the system's {sys.input_labels}")
    omega = np.logspace(0, 4, 800) if omega is None else np.asarray(omega, dtype=float)
    resp = ct.frequency_response(sys, omega)
    g = resp.frdata  # (n_out, n_in, n_w)
    fhz = omega / (2 * np.pi)
    fig, axes = _figure(2 * len(outputs), len(inputs), sharex=True,
                        figsize=(5 * len(inputs), 2.2 * 2 * len(outputs)))
    for c, i in enumerate(inputs):
        ii = sys.input_labels.index(i)
        for r, o in enumerate(outputs):
            oo = sys.output_labels.index(o)
            h = g[oo, ii]
            unit = _UNITS.get(o, "rad")
            ax_m, ax_p = axes[2 * r, c], axes[2 * r + 1, c]
            ax_m.semilogx(fhz, 20 * np.log10(np.abs(h) + 1e-300))
            ax_m.set_ylabel(f"|{o}/{i}| (dB re 1 {unit}/(N m))", fontsize="small")
            ax_p.semilogx(_with_gaps(fhz, h), _phase_deg(h))
            ax_p.set_ylabel("phase (deg)")
            ax_p.set_yticks(np.arange(-720, 721, 90))
            lo, hi = np.nanmin(_phase_deg(h)), np.nanmax(_phase_deg(h))
            ax_p.set_ylim(90 * np.floor(lo / 90) - 10, 90 * np.ceil(hi / 90) + 10)
            for ax in (ax_m, ax_p):
                ax.grid(True, which="both", alpha=0.3)
        axes[-1, c].set_xlabel("frequency (Hz)")
        axes[0, c].set_title(f"from {i}")
    undamped = np.any(np.abs(np.linalg.eigvals(np.asarray(sys.A)).real) < 1e-9
                      * np.abs(np.linalg.eigvals(np.asarray(sys.A))).max())
    if undamped:
        fig.suptitle("undamped modes: the phase jumps by 180 deg at each resonance and "
                     "antiresonance (gaps)", fontsize="small")
    fig.tight_layout()
    return fig


def plot_pole_zero(
    sys_or_arm: ct.StateSpace | FlexibleArm,
    phi: float = 0.0,
    beta: float = 0.0,
    *,
    output: str = "tip_y",
    input: str = "tau1",
    compare: str | None = "phi",
    zoom_hz: float | None = None,
) -> Figure:
    """Pole-zero map of one channel, non-minimum-phase zeros marked, with a zoom.

    The high FEM modes set the scale of the full map, where the low poles and
    zeros crowd at the origin; the right panel zooms on them.

    Parameters
    ----------
    sys_or_arm : control.StateSpace or FlexibleArm
        A linear model or an arm linearised at (phi, beta).
    phi, beta : float
        Pose in rad (arm only).
    output, input : str
        The channel, e.g. ``tip_y`` from ``tau1`` (non-collocated).
    compare : str or None
        A second output whose zeros are drawn for contrast (the collocated hub
        angle ``phi`` by default), or ``None``.
    zoom_hz : float, optional
        Half-width of the zoomed square in Hz (times 2 pi in rad/s); by default
        2.5 times the lowest flexible pole (at most a quarter of the largest).

    Returns
    -------
    matplotlib.figure.Figure
    """
    outs = (output,) if compare is None or compare == output else (output, compare)
    sys = _system(sys_or_arm, phi, beta, outs)
    poles = sys.poles()
    z = transmission_zeros(sys, output, input)
    nmp = nonminimum_phase_zeros(sys, output, input)
    zc = transmission_zeros(sys, compare, input) if len(outs) > 1 else None
    if zoom_hz is None:  # around the lowest flexible poles
        w = np.abs(poles)
        flexible = w[w > 1e-6 * max(w.max(), 1.0)]
        zoom_hz = (min(2.5 * flexible.min(), 0.25 * w.max()) / (2 * np.pi) if flexible.size
                   else 1.0)
    wz = 2 * np.pi * float(zoom_hz)
    fig, axes = _figure(1, 2, figsize=(11, 4.8), layout="constrained")
    for ax, zoomed in ((axes[0, 0], False), (axes[0, 1], True)):
        ax.plot(poles.real, poles.imag, "kx", ms=8, label="poles")
        ax.plot(z.real, z.imag, "o", mfc="none", color="C0", ms=8,
                label=f"zeros {input} -> {output}")
        if nmp.size:
            ax.plot(nmp.real, nmp.imag, "o", color="C3", ms=9,
                    label=f"non-minimum-phase zeros ({nmp.size})")
        if zc is not None:
            ax.plot(zc.real, zc.imag, "s", mfc="none", color="C2", ms=7,
                    label=f"zeros {input} -> {compare}")
        ax.axvline(0.0, color="0.5", lw=0.8)
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_xlabel("real part (rad/s)")
        ax.set_ylabel("imaginary part (rad/s)")
        ax.grid(True, alpha=0.3)
        if zoomed:
            ax.set_xlim(-wz, wz)
            ax.set_ylim(-wz, wz)
            ax.set_title(f"zoom: |Re|, |Im| <= {wz:.3g} rad/s ({zoom_hz:.3g} Hz)")
        else:
            ax.set_title(f"Pole-zero map, {input} -> {output} (all)")
            ax.indicate_inset(bounds=(-wz, -wz, 2 * wz, 2 * wz), inset_ax=None,
                              edgecolor="C1", alpha=0.8)
    axes[0, 1].legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig
