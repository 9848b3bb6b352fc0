"""Figure of a :class:`~flexctl.design.certify.Certificate`: the margins at every point."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_certificate"]


def plot_certificate(cert, *, figsize=(9.0, 5.5)):
    """Least damping ratio (and the disk margin or sensitivity peak, if required) per point.

    Points that are not stable (with margin) are red crosses, those that miss a requirement
    orange, the rest green; the floors and limits are dashed lines.

    Parameters
    ----------
    cert : Certificate
    figsize : (float, float)
        Figure size in inches.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    t = cert.table
    req = cert.requirements
    panels = ["min_damping"] + [n for n in ("disk_margin", "sensitivity_peak")
                                if getattr(req, n) is not None]
    fig, axes = plt.subplots(len(panels), 1, figsize=figsize, sharex=True, squeeze=False)
    x = np.arange(len(t))
    bad = ~t.stable.to_numpy()
    miss = (t.failed != "").to_numpy() & ~bad
    good = ~bad & ~miss
    labels = {"min_damping": "least damping ratio", "disk_margin": "disk margin (input)",
              "sensitivity_peak": "max sigma(S_i)"}
    for ax, name in zip(axes[:, 0], panels):
        y = t[name].to_numpy(dtype=float)
        ax.plot(x[good], y[good], "o", color="tab:green", ms=4, label="meets all")
        ax.plot(x[miss], y[miss], "o", color="tab:orange", ms=5, label="misses a requirement")
        ax.plot(x[bad], np.where(np.isfinite(y[bad]), y[bad], 0.0), "x", color="tab:red", ms=6,
                label="not stable (with margin)")
        if name == "min_damping":
            ax.set_yscale("symlog", linthresh=max(req.damping_floor, 1e-6))
            ax.axhline(req.damping_floor, ls="--", color="k", lw=0.8,
                       label=f"damping floor {req.damping_floor:g}")
        limit = getattr(req, name)
        if limit is not None:
            line = ax.axhline(limit, ls="--", color="tab:blue", lw=0.8,
                              label=f"required {limit:g}")
            if ax is not axes[0, 0]:  # the first panel's legend names the markers
                ax.legend(handles=[line], fontsize=7, loc="best")
        ax.set_ylabel(labels[name])
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best")
    axes[0, 0].set_title(f"certificate: {cert.verdict} ({len(t)} points)")
    axes[-1, 0].set_xlabel("point of the uncertainty grid")
    fig.tight_layout()
    return fig
