"""Exception classes of flexctl.

Every error raised for bad user input is a subclass of :class:`FlexctlError`
and of the matching builtin, so ``except ValueError`` keeps working.
"""

from __future__ import annotations

import re

__all__ = [
    "FlexctlError",
    "ParameterError",
    "SimulationError",
    "DesignError",
    "GainsFileError",
    "FlexctlWarning",
    "ConditioningWarning",


    "FileWriteError",
    "MissingExtraError",
    "one_line",
    "StabilityWarning",
]


class FlexctlError(Exception):
    """Base class of all flexctl errors."""


class ParameterError(FlexctlError, ValueError):
    """A parameter is missing, of the wrong type or outside its allowed range."""


class SimulationError(FlexctlError, RuntimeError):
    """The ODE solver failed; the message carries the solver's own message."""


class DesignError(FlexctlError, ValueError):
    """A controller or estimator design is impossible (unstable, unobservable, ...)."""


class GainsFileError(FlexctlError, ValueError):
    """A gains file is unreadable, malformed, truncated or does not match."""


class FlexctlWarning(UserWarning):
    """Base class of flexctl's warnings."""


class ConditioningWarning(FlexctlWarning):
    """A matrix is too ill-conditioned for the result computed from it to be trusted."""


class FileWriteError(ParameterError, OSError):
    """A file cannot be written (missing or read-only folder, a folder in the way, ...).

    A :class:`ParameterError` (the path is a bad argument) and an :class:`OSError`.
    """


class MissingExtraError(FlexctlError, ImportError):
    """An optional dependency is not installed; the message names the extra to install."""


def one_line(text: object) -> str:
    """``text`` as one printable line: newlines and other control characters escaped.

    Error messages quote user input (file names, signal names); a name holding a
    newline or an escape sequence must not break the one-line error rule. A numpy
    scalar's repr (``np.float64(0.5)``) is printed as the number (``0.5``).
    """
    out = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                  for c in str(text))
    return _NUMPY_SCALAR.sub(r"\2", out)  # np.float64(0.5) -> 0.5: numbers as numbers


#: The repr of a numpy scalar (``np.float64(0.5)``, ``np.int64(3)``), as numpy 2 prints it.
_NUMPY_SCALAR = re.compile(r"\bnp\.(float|int|uint|complex|bool|longdouble|clongdouble)"
                           r"\d*_?\(([^()]*)\)")


class StabilityWarning(FlexctlWarning):
    """A design whose linear closed loop at its design pose is not (asymptotically) stable."""
