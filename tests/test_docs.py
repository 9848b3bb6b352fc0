"""The documentation site builds with warnings as errors (API reference, notebooks, README pages).

The notebooks are executed by the build, as the README's command does, with the test suite's
small settings (``FLEXCTL_FAST=1``) to keep it short, and their pages must show figures. Needs the
``docs`` extra; skipped without it.
"""

from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"


def test_documentation_builds_without_warnings(tmp_path, monkeypatch):
    for module in ("sphinx", "numpydoc", "myst_nb"):
        pytest.importorskip(module, reason="the docs build needs pip install '.[docs]'")
    if not (DOCS / "conf.py").exists():
        pytest.skip("no docs/ folder beside the tests (installed package only)")
    from sphinx.cmd.build import build_main

    monkeypatch.delenv("FLEXCTL_DOCS_EXECUTE", raising=False)
    monkeypatch.setenv("FLEXCTL_FAST", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")  # as a test run sets it: the build must override it
    out = tmp_path / "html"
    code = build_main(["-W", "--keep-going", "-q", "-b", "html", "-d", str(tmp_path / "doctrees"),
                       str(DOCS), str(out)])
    assert code == 0
    api = (out / "_generated" / "api_sim.html").read_text(encoding="utf-8")
    assert "OpenLoop" in api and "simulate" in api           # generated from the code
    page = (out / "_generated" / "notebooks" / "04_digital_control.html").read_text(
        encoding="utf-8")
    assert "<img" in page and "Traceback" not in page  # executed, with its figures
    assert (out / "_generated" / "notebooks" / "05_your_arm.html").exists()  # reads examples/
    assert (out / "gains_schema.html").exists()
    pages = sorted((out / "_generated").glob("readme_*.html"))
    assert len(pages) >= 8                                    # the README's sections
