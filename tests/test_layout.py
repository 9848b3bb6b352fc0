"""The package's stages and the direction of their imports."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "flexctl"
STAGES = ("model", "sim", "design", "io", "plots")
# What each stage may import (besides itself, flexctl.errors and flexctl.kernels, the
# errors and the compiled-kernel store every stage shares).
ALLOWED = {
    "model": set(),
    "sim": {"model"},
    "design": {"model", "sim"},
    "io": {"model", "sim", "design"},
    "plots": {"model", "sim", "design", "io"},
}
TOP = {"errors", "kernels", "kernels_build", "paper", "demo", "interactive", "cli", "__init__",
       "__main__"}


def _imports(path: Path, root: Path = PACKAGE) -> list[tuple[str, int]]:
    """Targets of every flexctl import in a module, as a flexctl-relative dotted path."""
    parts = path.relative_to(root).with_suffix("").parts
    pkg = list(parts[:-1])  # the module's package inside flexctl
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = pkg[: len(pkg) - (node.level - 1)] if node.level > 1 else pkg
            mod = base + (node.module.split(".") if node.module else [])
            if node.module is None:  # from . import name: the names are modules or attributes
                for alias in node.names:
                    out.append((".".join(mod + [alias.name]), node.lineno))
            else:
                out.append((".".join(mod), node.lineno))
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
            for name in names:
                if name and name.split(".")[0] == "flexctl":
                    out.append((".".join(name.split(".")[1:]), node.lineno))
    return out


def _indented(path: Path, line: int) -> bool:
    """True for an import inside a function (a method that draws imports plots lazily)."""
    return path.read_text().splitlines()[line - 1].startswith((" ", "\t"))


def _stage(target: str) -> str:
    return target.split(".")[0] if target else "__init__"


@pytest.mark.parametrize("stage", STAGES)
def test_stage_imports_point_one_way(stage):
    bad = []
    for path in sorted((PACKAGE / stage).rglob("*.py")):
        for target, line in _imports(path):
            dest = _stage(target)
            if dest in (stage, "errors", "kernels", "__version__") or dest in ALLOWED[stage] or (
                    dest == "plots" and _indented(path, line)):  # a method that draws lazily
                continue
            if dest == "plots" and path.read_text().splitlines()[line - 1].startswith(" "):
                continue  # a drawing method (result.animate) imports plots lazily
            bad.append(f"{path.relative_to(PACKAGE)}:{line} imports flexctl.{target}")
    assert not bad, "imports against the stage order:\n" + "\n".join(bad)


def test_every_module_is_in_a_stage_or_at_the_top():
    for path in PACKAGE.glob("*.py"):
        assert path.stem in TOP, f"{path.name} belongs in one of {STAGES}"
    for sub in PACKAGE.iterdir():
        if sub.is_dir() and not sub.name.startswith("_"):  # _kernels: compiled, no code
            assert sub.name in STAGES, f"unknown stage folder {sub.name}"


def test_the_shared_modules_import_no_stage():
    # every stage imports errors and kernels, so they may import only each other, at the
    # top or inside a function (the build workload, which reaches every stage, is
    # kernels_build's, at the top beside the front ends)
    for name in ("errors", "kernels"):
        path = PACKAGE / f"{name}.py"
        assert all(_stage(t) in ("errors", "kernels") for t, _ in _imports(path)), (
            name, _imports(path))


def test_nothing_imports_the_cli_and_plots_only_from_the_top():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        for target, line in _imports(path):
            assert _stage(target) != "cli" or rel.name == "__main__.py", f"{rel}:{line}"
            if _stage(target) == "plots" and rel.parts[0] != "plots":
                # only the top-level front ends, or a method that draws lazily (indented import)
                src = path.read_text().splitlines()[line - 1]
                top = {"paper", "demo", "interactive", "cli"}
                assert rel.stem in top or src.startswith((" ", "\t")), (
                    f"{rel}:{line} imports plots at module level")


@pytest.mark.parametrize("stage", STAGES)
def test_each_stage_imports_alone_and_says_what_it_owns(stage):
    mod = importlib.import_module(f"flexctl.{stage}")
    doc = mod.__doc__ or ""
    assert "may import" in doc and len(doc.split()) > 30


def test_checker_sees_a_forbidden_import(tmp_path):
    # The checker must be able to fail: a model module importing the simulation stage.
    probe = tmp_path / "flexctl" / "model" / "probe.py"
    probe.parent.mkdir(parents=True)
    probe.write_text("from ..sim.controllers import PD\n"
                     "from . import arm\n"
                     "import flexctl.io.gains\n")
    assert _imports(probe, tmp_path / "flexctl") == [
        ("sim.controllers", 1), ("model.arm", 2), ("io.gains", 3)]


def test_public_api_is_flat():
    import flexctl

    for name in flexctl.__all__:
        assert hasattr(flexctl, name), name
