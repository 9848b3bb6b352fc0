"""Stage 5, files: what leaves and enters the toolbox on disk.

Owns gains files (:mod:`.gains`: schema, save and strict load), arm files and atomic
writes (:mod:`.files`), experiment records (:mod:`.experiments`) and C export
(:mod:`.c_export`). It may import the model, sim, design and identify stages and
:mod:`flexctl.errors`, never :mod:`flexctl.plots` or the command line.
"""


def __getattr__(name: str):
    """The stage's modules load on first use (``flexctl.io.<module>``)."""
    import importlib.util

    if importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
