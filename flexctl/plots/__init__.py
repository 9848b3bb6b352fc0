"""Stage 6, figures: matplotlib views of results, modes and designs.

Owns time-response figures (:mod:`.responses`), modal and frequency-response plots
(:mod:`.modal`), design plots (:mod:`.design`) and calibration figures
(:mod:`.calibration`). matplotlib is imported only when a figure is drawn. It may import
every stage below it (model, sim, design, identify, io); only :mod:`flexctl.paper`,
:mod:`flexctl.demo`, :mod:`flexctl.cli` and methods that draw lazily import it.
"""

from .analysis import plot_loop_analysis, plot_robustness_map
from .calibration import plot_calibration
from .certify import plot_certificate
from .design import plot_root_locus
from .modal import plot_bode, plot_frequency_map, plot_mode_shapes, plot_pole_zero
from .responses import (
    plot_arm_shapes,
    plot_deflections,
    plot_joint_angles,
    plot_torques,
    save_figure,
)

__all__ = [
    "plot_arm_shapes",
    "plot_bode",
    "plot_calibration",
    "plot_certificate",
    "plot_deflections",
    "plot_frequency_map",
    "plot_joint_angles",
    "plot_loop_analysis",
    "plot_mode_shapes",
    "plot_pole_zero",
    "plot_robustness_map",
    "plot_root_locus",
    "plot_torques",
    "save_figure",
]
