"""Stage 3, design: controllers and estimators computed from the linear model.

Owns PD tuning (:mod:`.pd`), LQR (:mod:`.lqr`), the sensor model (:mod:`.sensors`),
observers and Kalman gains (:mod:`.observers`), LQG (:mod:`.lqg`), filterpy estimation on
the nonlinear arm (:mod:`.estimation`, the only module that imports filterpy), linear
closed loops (:mod:`.closed_loop`) and their robustness (:mod:`.analysis`, on the laws
as linear systems of :mod:`.laws`, the frequency-response margin reader of :mod:`.margins`
and the grids of :mod:`.robustness`);
input shaping, gain scheduling, H-infinity and robust synthesis, MPC and planned
maneuvers, and certification over an uncertainty set join it (identification and calibration
are the next stage, :mod:`flexctl.identify`). It may import
:mod:`flexctl.model`, :mod:`flexctl.sim` and :mod:`flexctl.errors`; design code sees the
linear model, not the model's internals.
"""


def __getattr__(name: str):
    """The stage's modules load on first use (``flexctl.design.<module>``)."""
    import importlib.util

    if importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
