"""flexctl: control design for flexible-link robot manipulators.

The pipeline, one module per concern:
parameters -> fem -> model -> linearisation -> design -> simulation ->
comparison, plots, gains files -> CLI.
"""

from __future__ import annotations

from .batch import Case, simulate_many
from .comparison import Comparison, compare
from .controllers import PD, Controller
from .errors import (
    DesignError,
    FlexctlError,
    GainsFileError,
    ParameterError,
    SimulationError,
)
from .estimation import estimate
from .gains import GainsFile, load_gains, save_gains
from .linearization import (
    OperatingPoint,
    linearize,
    linearize_numeric,
    operating_point,
    output_function,
    output_matrices,
    to_iosystem,
)
from .lqg import LinearObserver, LQGController, design_lqg, design_observer
from .lqr import LQRController, LQRDesign, LQRWeights, design_lqr
from .maneuver import Maneuver
from .modal import (
    balanced_reduction,
    frequency_map,
    modal_analysis,
    modal_truncation,
    system_modes,
)
from .model import FlexibleArm
from .observers import check_observability
from .parameters import ArmParameters
from .pd_tuning import analyze_pd, root_locus, stability_margins, tune_pd
from .reduction import ReducedArm
from .results import SimulationResult
from .sensors import Sensors
from .simulation import simulate

__version__ = "0.1.0"

__all__ = [
    "ArmParameters",
    "FlexibleArm",
    "Maneuver",
    "OperatingPoint",
    "linearize",
    "linearize_numeric",
    "operating_point",
    "output_function",
    "output_matrices",
    "to_iosystem",
    "modal_analysis",
    "system_modes",
    "frequency_map",
    "modal_truncation",
    "balanced_reduction",
    "Controller",
    "PD",
    "simulate",
    "SimulationResult",
    "compare",
    "Comparison",
    "analyze_pd",
    "tune_pd",
    "root_locus",
    "stability_margins",
    "LQRWeights",
    "LQRDesign",
    "LQRController",
    "design_lqr",
    "Sensors",
    "check_observability",
    "estimate",
    "LinearObserver",
    "LQGController",
    "design_lqg",
    "design_observer",
    "save_gains",
    "load_gains",
    "GainsFile",
    "Case",
    "simulate_many",
    "ReducedArm",
    "FlexctlError",
    "ParameterError",
    "SimulationError",
    "DesignError",
    "GainsFileError",
    "__version__",
]
