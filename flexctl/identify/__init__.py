"""Stage 4, identification: what the arm is, read back from records of it.

Owns the time-series record and its sampled replay (:mod:`.experiment`), frequency-response
records and the model's responses (:mod:`.frf`), excitation design, Welch estimates and
measured modes (:mod:`.identification`), fitting arm parameters to records
(:mod:`.calibration`) and the check that a fit explains its data (:mod:`.fit_check`).
It may import :mod:`flexctl.model`, :mod:`flexctl.sim` and :mod:`flexctl.design` (the
sensor model), and :mod:`flexctl.errors`; :mod:`flexctl.io` reads and writes its records.
"""


def __getattr__(name: str):
    """The stage's modules load on first use (``flexctl.identify.<module>``)."""
    import importlib.util

    if importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
