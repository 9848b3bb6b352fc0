"""Exception classes of flexctl.

Every error raised for bad user input is a subclass of :class:`FlexctlError`
and of the matching builtin, so ``except ValueError`` keeps working.
"""

from __future__ import annotations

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
    newline or an escape sequence must not break the one-line error rule.
    """
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in str(text))


class StabilityWarning(FlexctlWarning):
    """A design whose linear closed loop at its design pose is not (asymptotically) stable."""
