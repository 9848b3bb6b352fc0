"""flexctl: control design for flexible-link robot manipulators.

The pipeline, one module per concern:
parameters -> fem -> model -> linearisation -> design -> simulation ->
comparison, plots, gains files -> CLI.
"""

from __future__ import annotations

from .controllers import PD, Controller
from .errors import (
    DesignError,
    FlexctlError,
    GainsFileError,
    ParameterError,
    SimulationError,
)
from .maneuver import Maneuver
from .model import FlexibleArm
from .parameters import ArmParameters
from .simulation import SimulationResult, simulate

__version__ = "0.1.0"

__all__ = [
    "ArmParameters",
    "FlexibleArm",
    "Maneuver",
    "Controller",
    "PD",
    "simulate",
    "SimulationResult",
    "FlexctlError",
    "ParameterError",
    "SimulationError",
    "DesignError",
    "GainsFileError",
    "__version__",
]
