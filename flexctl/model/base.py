"""What the model's functions below the arm take: the base of :class:`FlexibleArm`.

:mod:`.statics` and :mod:`.linearization` work on a
:class:`~flexctl.model.arm.FlexibleArm`, and the arm offers them back as methods
(``arm.equilibrium()``, ``arm.linearize()``). So that the imports point one way
(``arm`` -> ``linearization`` -> ``statics`` -> ``base``), those modules check
their argument against this base, which :class:`FlexibleArm` inherits, rather
than against the arm itself.
"""

from __future__ import annotations

from ..errors import ParameterError

__all__ = ["ArmBase", "check_arm"]


class ArmBase:
    """Base of :class:`~flexctl.model.arm.FlexibleArm`; it has no state or behaviour
    of its own and exists for the type checks of the modules the arm builds on."""

    __slots__ = ()


def check_arm(arm: object) -> None:
    """Raise :class:`~flexctl.errors.ParameterError` unless ``arm`` is a ``FlexibleArm``."""
    if not isinstance(arm, ArmBase):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
