"""Sphinx configuration of the flexctl documentation.

Build: ``pip install '.[docs]' && sphinx-build -W -b html docs docs/_build/html``.
The notebooks are executed at build time at their full settings, so the pages show the
numbers and figures their prose describes (``FLEXCTL_FAST=1`` runs them with the test
suite's small settings instead); ``FLEXCTL_DOCS_EXECUTE=off`` renders them without
running them (the test suite does, since it executes them on its own).
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import re
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
# the notebooks run in copies under _generated/: they find the example arms through this
os.environ.setdefault("FLEXCTL_EXAMPLES", str(ROOT / "examples"))
# the kernels that execute the notebooks inherit this environment: a non-interactive backend
# (Agg, as a test run or CI sets) would leave the rendered pages without their figures
if os.environ.get("MPLBACKEND", "").lower() in ("", "agg"):
    os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"

import flexctl  # noqa: E402

project = "flexctl"
author = "flexctl developers"
release = version = flexctl.__version__
extensions = [
    "myst_nb",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
]
exclude_patterns = ["_build", "**.ipynb_checkpoints"]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
html_theme = "alabaster"
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
numpydoc_show_class_members = False
numpydoc_validation_checks: set[str] = set()
numpydoc_xref_param_type = False
autodoc_member_order = "bysource"
# a type alias, not a class: autodoc cannot format it
autodoc_default_options = {"exclude-members": "Reference"}
autodoc_typehints = "none"  # the numpydoc sections carry the types
nb_execution_mode = os.environ.get("FLEXCTL_DOCS_EXECUTE", "force")
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_merge_streams = True
suppress_warnings = ["mystnb.unknown_mime_type", "misc.highlighting_failure"]

# ------------------------------------------------ generated pages (never committed)
GENERATED = HERE / "_generated"
STAGES = ("model", "sim", "design", "identify", "io", "plots")


def _modules() -> dict[str, list[str]]:
    """Every public module of each stage, plus the top-level front ends."""
    out: dict[str, list[str]] = {}
    for stage in STAGES:
        pkg = importlib.import_module(f"flexctl.{stage}")
        out[stage] = [f"flexctl.{stage}.{m.name}" for m in pkgutil.iter_modules(pkg.__path__)
                      if not m.name.startswith("_")]
    out["front ends"] = ["flexctl.paper", "flexctl.demo", "flexctl.interactive",
                         "flexctl.cli", "flexctl.errors", "flexctl.kernels",
                         "flexctl.kernels_build"]
    return out


def _write_generated() -> None:
    if GENERATED.exists():
        shutil.rmtree(GENERATED)
    (GENERATED / "notebooks").mkdir(parents=True)
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        shutil.copy2(nb, GENERATED / "notebooks" / nb.name)
    lines = ["API reference", "=============", "",
             "Every public name is also reachable as ``flexctl.NAME``; the pages below "
             "follow the package's stages.", "", ".. toctree::", "   :maxdepth: 1", ""]
    for stage, mods in _modules().items():
        slug = stage.replace(" ", "_")
        lines.append(f"   api_{slug}")
        page = [f"{stage}", "=" * len(stage), ""]
        for mod in mods:
            page += [f"``{mod}``", "-" * (len(mod) + 4), "", f".. automodule:: {mod}",
                     "   :members:", ""]
        (GENERATED / f"api_{slug}.rst").write_text("\n".join(page) + "\n")
    (GENERATED / "api.rst").write_text("\n".join(lines) + "\n")
    # the README's sections, one page each, in its order
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    parts = re.split(r"^## ", readme, flags=re.M)[1:]
    toc = []
    for k, part in enumerate(parts):
        title, _, body = part.partition("\n")
        body = body.replace("](docs/", "](../").replace("](notebooks/", "](notebooks/")
        name = f"readme_{k:02d}_" + re.sub(r"[^a-z0-9]+", "_", title.lower()).strip("_")
        (GENERATED / f"{name}.md").write_text(f"# {title}\n{body}", encoding="utf-8")
        toc.append(name)
    (GENERATED / "guide.md").write_text(
        "# Guide\n\nThe README, section by section.\n\n```{toctree}\n:maxdepth: 1\n\n"
        + "\n".join(toc) + "\n```\n", encoding="utf-8")
    (GENERATED / "notebooks.md").write_text(
        "# Notebooks\n\nExecuted when the documentation is built"
        + (", with the small settings of the test suite" if os.environ.get("FLEXCTL_FAST") == "1"
           else ", at their full settings") + ".\n\n```{toctree}\n:maxdepth: 1\n\n"
        + "\n".join(f"notebooks/{nb.stem}" for nb in
                     sorted((ROOT / "notebooks").glob("*.ipynb"))) + "\n```\n",
        encoding="utf-8")


_write_generated()

# ``|x|`` in a docstring (an absolute value, a norm) is a substitution reference to
# docutils; outside literals and math it is escaped so that it reads as written
_PIPES = re.compile(r"(?<![\\|])\|([^|\s][^|\n]*?)\|(?!\|)")


def _escape_pipes(app, what, name, obj, options, lines) -> None:
    in_math, indent = False, 0
    for k, line in enumerate(lines):
        stripped = line.lstrip()
        depth = len(line) - len(stripped)
        if in_math and stripped and depth <= indent:
            in_math = False
        if stripped.startswith(".. math::"):
            in_math, indent = True, depth
            continue
        if in_math or "|" not in line:
            continue
        parts = re.split(r"(``.*?``|`[^`]*`)", line)  # literals and roles (:math:) kept
        lines[k] = "".join(p if p.startswith("`") else _PIPES.sub(r"\\|\1\\|", p)
                           for p in parts)


def setup(app):
    app.connect("autodoc-process-docstring", _escape_pipes)
