"""The package's stages and the direction of their imports."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path
from typing import NamedTuple

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "flexctl"
STAGES = ("model", "sim", "design", "identify", "io", "plots")
# What each stage may import (besides itself, flexctl.errors and flexctl.kernels, the
# errors and the compiled-kernel store every stage shares).
ALLOWED = {
    "model": set(),
    "sim": {"model"},
    "design": {"model", "sim"},
    "identify": {"model", "sim", "design"},
    "io": {"model", "sim", "design", "identify"},
    "plots": {"model", "sim", "design", "identify", "io"},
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


# A result's or an analysis's own figure method (``result.animate()``,
# ``analysis.figure()``) imports its plots module when it is called: the one import
# allowed to point back up, so the only one the circle check leaves out.
FIGURE_METHODS = ("figure", "animate")


class Link(NamedTuple):
    """One name a module imports from another flexctl module."""

    source: str  # the importing module, flexctl-relative ("sim.fast"; "sim" for its __init__)
    target: str  # the module imported from
    name: str | None  # the attribute taken from it; None when the module itself is imported
    line: int
    figure: bool  # inside a class's figure method, importing from plots


def _module(path: Path, root: Path = PACKAGE) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(dotted: str, root: Path) -> bool:
    where = root.joinpath(*dotted.split("."))
    return where.with_suffix(".py").is_file() or (where / "__init__.py").is_file()


def _links(path: Path, root: Path = PACKAGE) -> list[Link]:
    """Every flexctl import of a module, at its top and inside its functions alike."""
    source = _module(path, root)
    pkg = source.split(".") if path.name == "__init__.py" else source.split(".")[:-1]
    pkg = [p for p in pkg if p]
    out: list[Link] = []

    def visit(node: ast.AST, figure: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = figure
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                inner = isinstance(node, ast.ClassDef) and child.name in FIGURE_METHODS
            if isinstance(child, ast.Import):
                for alias in child.names:
                    if alias.name.split(".")[0] == "flexctl":
                        out.append(Link(source, ".".join(alias.name.split(".")[1:]), None,
                                        child.lineno, False))
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = pkg[: len(pkg) - (child.level - 1)]
                    mod = base + (child.module.split(".") if child.module else [])
                elif child.module and child.module.split(".")[0] == "flexctl":
                    mod = child.module.split(".")[1:]
                else:
                    mod = None
                if mod is not None:
                    for alias in child.names:
                        sub = ".".join(mod + [alias.name])
                        target, name = ((sub, None) if _is_module(sub, root)
                                        else (".".join(mod), alias.name))
                        lazy = figure and _stage(target) == "plots" and _stage(source) != "plots"
                        out.append(Link(source, target, name, child.lineno, lazy))
            visit(child, inner)

    visit(ast.parse(path.read_text()), False)
    return out


def _circles(root: Path = PACKAGE) -> list[list[Link]]:
    """The import circles among the package's modules (strongly connected components of
    more than one module), each as the imports that tie it, figure methods left out."""
    links = [link for path in sorted(root.rglob("*.py")) for link in _links(path, root)
             if not link.figure and link.target != link.source]
    graph: dict[str, set[str]] = {}
    for link in links:
        graph.setdefault(link.source, set()).add(link.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components: list[set[str]] = []

    def connect(node: str) -> None:  # Tarjan's algorithm
        index[node] = low[node] = len(index)
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                connect(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = set()
            while True:
                member = stack.pop()
                component.add(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(component)

    for node in sorted(graph):
        if node not in index:
            connect(node)
    return [[link for link in links if link.source in c and link.target in c]
            for c in components]


def _describe(circle: list[Link]) -> str:
    members = sorted({link.source for link in circle})
    ties = "\n".join(f"    {link.source}:{link.line} imports "
                     f"{link.target}{'.' + link.name if link.name else ''}" for link in circle)
    return f"  {len(members)} modules: {', '.join(members)}\n{ties}"


def test_no_import_circles():
    # imports inside functions count: a lazy import still ties the two modules together
    circles = _circles()
    assert not circles, "import circles:\n" + "\n".join(_describe(c) for c in circles)


def _private(name: str | None) -> bool:
    return bool(name) and name.startswith("_") and not name.startswith("__")


def _private_uses(path: Path, root: Path = PACKAGE) -> list[str]:
    """Underscore names a module takes from another flexctl module: imported by name, or
    read as an attribute of an imported flexctl module (``fast._rhs``)."""
    rel = path.relative_to(root)
    links = [link for link in _links(path, root) if link.target != link.source]
    out = [f"{rel}:{link.line} imports {link.target}.{link.name}" for link in links
           if _private(link.name) or _private(link.target.rpartition(".")[2])]
    modules = {}  # local name -> the flexctl module it is bound to
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom | ast.Import):
            for alias, link in zip(node.names, [lk for lk in links if lk.line == node.lineno],
                                   strict=False):
                if link.name is None and isinstance(node, ast.ImportFrom):
                    modules[alias.asname or alias.name] = link.target
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in modules and _private(node.attr)):
            out.append(f"{rel}:{node.lineno} uses {modules[node.value.id]}.{node.attr}")
    return out


def test_no_underscore_names_across_modules():
    # a name with a leading underscore belongs to its module; what several modules share
    # gets a public name in a module of its own
    bad = [use for path in sorted(PACKAGE.rglob("*.py")) for use in _private_uses(path)]
    assert not bad, "underscore names used across modules:\n" + "\n".join(bad)


def test_checkers_see_a_circle_and_a_private_import(tmp_path):
    root = tmp_path / "flexctl"
    (root / "sim").mkdir(parents=True)
    (root / "plots").mkdir()
    for name in ("__init__", "sim/__init__", "plots/__init__"):
        (root / f"{name}.py").write_text("")
    (root / "kernels.py").write_text("def build():\n    from .sim import a\n")
    (root / "sim" / "a.py").write_text("from .. import kernels\nfrom .b import _helper\n")
    (root / "sim" / "b.py").write_text(
        "def _helper():\n    pass\n\n\nclass Result:\n"
        "    def animate(self):\n        from ..plots.c import draw\n")
    (root / "sim" / "c.py").write_text("from . import b\nb._helper()\n")
    (root / "plots" / "c.py").write_text("from ..sim.b import Result\n")
    def members(root):
        return sorted(sorted({link.source for link in c}) for c in _circles(root))

    assert members(root) == [["kernels", "sim.a"]]
    assert _private_uses(root / "sim" / "a.py", root) == ["sim/a.py:2 imports sim.b._helper"]
    assert _private_uses(root / "sim" / "c.py", root) == ["sim/c.py:2 uses sim.b._helper"]
    # a figure method's lazy plots import is left out; anywhere else it closes a circle
    (root / "sim" / "b.py").write_text("def draw():\n    from ..plots.c import draw\n")
    assert members(root) == [["kernels", "sim.a"], ["plots.c", "sim.b"]]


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
