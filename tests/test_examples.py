"""The Examples sections of the public docstrings run and print what they show.

Every name in ``flexctl.__all__`` whose docstring has a numpydoc ``Examples`` section is
collected (a new section is picked up without editing this file) and run with
:mod:`doctest` in a fresh namespace holding ``flexctl`` and ``np``.
"""

from __future__ import annotations

import doctest
import inspect
import re

import numpy as np
import pytest

import flexctl

_SECTION = re.compile(r"^\s*Examples\s*\n\s*-{3,}\s*$", re.MULTILINE)
_OPTIONS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _documented() -> list[str]:
    """The public classes and functions whose docstring has an Examples section."""
    names = []
    for name in flexctl.__all__:
        obj = getattr(flexctl, name)
        # a constant (DEFAULT_UNCERTAINTY, METRIC_INFO) would bring its type's docstring
        if not (inspect.isclass(obj) or inspect.isroutine(obj)):
            continue
        if _SECTION.search(inspect.getdoc(obj) or ""):
            names.append(name)
    return names


NAMES = _documented()


def test_examples_are_collected():
    # the first names a new user meets carry an example
    for name in ("ArmParameters", "FlexibleArm", "Maneuver", "simulate", "design_lqr"):
        assert name in NAMES


@pytest.mark.parametrize("name", NAMES)
def test_example(name):
    obj = getattr(flexctl, name)
    doc = inspect.getdoc(obj) or ""
    globs = {"flexctl": flexctl, "np": np}
    test = doctest.DocTestParser().get_doctest(doc, globs, f"flexctl.{name}", None, 0)
    assert test.examples, f"flexctl.{name}: an Examples section without examples"
    runner = doctest.DocTestRunner(optionflags=_OPTIONS)
    report: list[str] = []
    result = runner.run(test, out=report.append)
    assert result.failed == 0, f"the example of flexctl.{name} fails:\n" + "".join(report)
