"""Figures of closed-loop time responses (matplotlib, imported lazily).

Each function returns the :class:`matplotlib.figure.Figure`; pass ``ax`` to
draw into existing axes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..sim.maneuver import maneuver_text
from ..sim.results import SimulationResult

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["plot_deflections", "plot_joint_angles", "plot_torques", "plot_arm_shapes",
           "save_figure", "maneuver_text", "run_text"]


def run_text(res: SimulationResult) -> str:
    """What a run was, for a title: ``"PD, step (0, 0) -> (0.768, 0.384) rad"``.

    Parameters
    ----------
    res : SimulationResult
        Its controller's kind (``"open loop"`` without one) and its maneuver
        (:func:`flexctl.sim.maneuver.maneuver_text`).

    Returns
    -------
    str
    """
    c = res.controller
    kind = "open loop" if c is None else str(getattr(c, "kind", type(c).__name__)).upper()
    if getattr(res, "maneuver", None) is None:
        return kind
    return f"{kind}, {maneuver_text(res.maneuver)}"


def _axes(ax: Axes | None, figsize=(7.0, 3.8)) -> tuple[Figure, Axes]:
    import matplotlib.pyplot as plt

    if ax is not None:
        return ax.figure, ax
    fig, ax = plt.subplots(figsize=figsize, layout="constrained")
    return fig, ax


def plot_deflections(res: SimulationResult, ax: Axes | None = None, *, label: str = "") -> Figure:
    """The paper's Figure 3: tip deflection (dashed, on top) and joint-2 deflection (wide,
    under it) vs time, in mm; the title names the controller and the maneuver."""
    fig, ax = _axes(ax)
    pre = f"{label}: " if label else ""
    # joint 2 wide and under, the tip dashed and on top: where they coincide both show
    ax.plot(res.t, 1e3 * res.joint2_deflection, color="C1", lw=2.6, alpha=0.8,
            label=f"{pre}joint 2 (link 1 free end)", zorder=2)
    ax.plot(res.t, 1e3 * res.tip_deflection, "--", color="C0", lw=1.4,
            label=f"{pre}tip (end point)", zorder=3)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("deflection (mm)")
    ax.set_title(f"Tip vibrations: {run_text(res)}", fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return fig


def plot_joint_angles(res: SimulationResult, ax: Axes | None = None, *, label: str = "") -> Figure:
    """The paper's Figure 4: joint angles phi and beta with their references, in rad."""
    fig, ax = _axes(ax)
    pre = f"{label}: " if label else ""
    for k, name in enumerate(("phi", "beta")):
        (line,) = ax.plot(res.t, res.x[:, (res.arm.i_phi, res.arm.i_beta)[k]],
                          label=f"{pre}{name}")
        ax.plot(res.t, res.theta_ref[:, k], ":", color=line.get_color(),
                label=f"{name} reference")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (rad)")
    ax.set_title(f"Joint angles: {run_text(res)}", fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return fig


def plot_torques(res: SimulationResult, ax: Axes | None = None, *, label: str = "") -> Figure:
    """Joint torques tau1, tau2 vs time, in N m."""
    fig, ax = _axes(ax)
    pre = f"{label}: " if label else ""
    ax.plot(res.t, res.tau[:, 0], label=f"{pre}tau1")
    ax.plot(res.t, res.tau[:, 1], label=f"{pre}tau2")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("torque (N m)")
    ax.set_title(f"Joint torques: {run_text(res)}", fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return fig


def plot_arm_shapes(
    res: SimulationResult,
    times: Sequence[float] | None = None,
    ax: Axes | None = None,
    *,
    exaggeration: float = 1.0,
) -> Figure:
    """The arm's deformed shape at a few instants, drawn in the base frame (m).

    Parameters
    ----------
    res : SimulationResult
    times : sequence of float, optional
        Instants in s; by default five spread over the run.
    exaggeration : float
        Factor applied to the deflections to make them visible (1 = true scale).
    """
    from matplotlib.lines import Line2D

    fig, ax = _axes(ax, figsize=(7.0, 5.0))
    if times is None:
        times = np.linspace(0.0, res.t[-1], 5)
    # qualitative colours, far apart (a sequential map puts neighbouring snapshots close)
    colors = [f"C{k % 10}" for k in range(len(times))]
    n = res.arm.n
    for t, c in zip(times, colors):
        k = int(np.argmin(np.abs(res.t - t)))
        q = res.q[k].copy()
        q[: res.arm.n + res.arm.m] *= exaggeration
        pts = res.arm.node_positions(q)
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=c, ms=3, label=f"t = {res.t[k]:.2f} s")
        ax.plot(*pts[n], "s", color=c, ms=6)  # joint 2
    ax.plot(0.0, 0.0, "k^", ms=10)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    title = f"Deformed arm: {run_text(res)}"
    if exaggeration != 1.0:
        title += f"\n(deflections x{exaggeration:g})"
    ax.set_title(title, fontsize="medium")
    ax.grid(True, alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()
    handles += [Line2D([], [], ls="", marker="o", color="0.4", ms=3, label="FEM node"),
                Line2D([], [], ls="", marker="s", color="0.4", ms=6, label="joint 2"),
                Line2D([], [], ls="", marker="^", color="k", ms=10, label="base (joint 1)")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return fig


def save_figure(fig: Figure, path, *, dpi: int = 120) -> None:
    """Save ``fig`` to ``path`` atomically (temporary file, then rename) and close it."""
    import matplotlib.pyplot as plt

    from ..io.files import atomic_write

    fmt = str(path).rsplit(".", 1)[-1] if "." in str(path) else "png"
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt))
    finally:
        plt.close(fig)
