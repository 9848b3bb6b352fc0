"""Stage 2, simulation: the arm in closed loop over time.

Owns maneuvers (reference profiles, :mod:`.maneuver`), the one :class:`Controller`
interface and the joint :class:`PD` (:mod:`.controllers`), the closed-loop simulation on
the nonlinear plant (:mod:`.simulation`, with the scipy path and the compiled path of
:mod:`.fast`; its Radau IIA integrator for stiff models in :mod:`.implicit`, and the
default method's choice in :mod:`.methods`), the compiled one-sample motion the estimators
use (:mod:`.propagation`), prescribed joint motion (a kinematic drive,
:mod:`.prescribed`), batch runs (:mod:`.batch`), results (:mod:`.results`) and
comparisons with their metrics (:mod:`.comparison`). It may import :mod:`flexctl.model` and
:mod:`flexctl.errors` only.
"""

_EXPORTS = {
    "PD": ".controllers",
    "Controller": ".controllers",
    "Delayed": ".controllers",
    "Maneuver": ".maneuver",
    "simulate": ".simulation",
    "Prescribed": ".prescribed",
    "simulate_prescribed": ".prescribed",
}

__all__ = ["Controller", "Delayed", "Maneuver", "PD", "Prescribed", "simulate",
           "simulate_prescribed"]


def __getattr__(name: str):
    """Import the defining module on first use (keeps ``import flexctl.sim.x`` light)."""
    import importlib.util

    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    if importlib.util.find_spec(f"{__name__}.{name}") is not None:  # a module of the stage
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
