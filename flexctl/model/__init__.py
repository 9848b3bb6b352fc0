"""Stage 1, the model: what the arm is.

Owns the arm's parameters (:class:`ArmParameters`), the finite-element matrices of
the links (:mod:`.fem`), the nonlinear equations of motion (:class:`FlexibleArm` in
:mod:`.arm`, on the small base :mod:`.base` that the modules it builds on check
against), static equilibria (:mod:`.statics`), linearisation into named
``control.StateSpace`` models (:mod:`.linearization`), open-loop modal analysis and
model reduction (:mod:`.modal`, :mod:`.reduction`). It may import only
:mod:`flexctl.errors`; nothing from the simulation, design, io or plotting stages, so
the physics can be read and tested alone.
"""

_EXPORTS = {
    "FlexibleArm": ".arm",
    "ArmParameters": ".parameters",
}

__all__ = ["ArmParameters", "FlexibleArm"]


def __getattr__(name: str):
    """Import the defining module on first use (keeps ``import flexctl.model.x`` light)."""
    import importlib.util

    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    if importlib.util.find_spec(f"{__name__}.{name}") is not None:  # a module of the stage
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
