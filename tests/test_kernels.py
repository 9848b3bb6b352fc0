"""The kernels shipped with the package: a fresh process with an empty numba cache loads
them instead of compiling, and only when they were built from the same sources.

The mechanism is checked on one small kernel (``loop.rms``) built by a one-line
workload, so the test compiles for a second, not a minute; the package's own kernels
are checked when the suite runs on a regular (non-editable) installation.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from flexctl import kernels
from flexctl.cli import main
from flexctl.errors import FlexctlError, ParameterError

ROOT = Path(__file__).resolve().parents[1]

# one call of the kernel; prints where its machine code came from
PROBE = textwrap.dedent("""
    import json, numpy as np
    from numba.core import event
    from flexctl.sim import loop
    with event.install_recorder("numba:compile") as rec:
        value = loop.rms(np.array([3.0, 4.0]), np.array([1.0, 1.0]))
    print(json.dumps({"value": value, "hits": sum(loop.rms.stats.cache_hits.values()),
                      "compiled": sum(1 for _, ev in rec.buffer if ev.is_start)}))
""")


def _probe(tmp_path: Path, **env: str) -> dict:
    """Run PROBE in a fresh interpreter whose numba cache is a new empty folder."""
    cache = tmp_path / f"numba-cache-{len(list(tmp_path.glob('numba-cache-*')))}"
    full = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT), **env)
    out = subprocess.run([sys.executable, "-c", PROBE], env=full, capture_output=True,
                         text=True, check=True, timeout=300)
    return json.loads(out.stdout.splitlines()[-1])


@pytest.fixture(scope="module")
def shipped(tmp_path_factory) -> Path:
    """A folder of shipped kernels holding ``loop.rms`` (and what its module needs)."""
    tmp = tmp_path_factory.mktemp("shipped")
    (tmp / "tiny_workload.py").write_text(
        "import numpy as np\nfrom flexctl.sim import loop\n\n\ndef run():\n"
        "    loop.rms(np.array([3.0, 4.0]), np.array([1.0, 1.0]))\n")
    os.environ["PYTHONPATH"] = str(tmp)  # where the build's interpreter finds the workload
    try:
        built = kernels.build(tmp / "kernels", quiet=True, workload="tiny_workload:run")
    finally:
        del os.environ["PYTHONPATH"]
    assert built == ["flexctl.sim.loop.rms"]
    return tmp / "kernels"


def test_a_fresh_process_loads_the_shipped_kernel_instead_of_compiling(shipped, tmp_path):
    got = _probe(tmp_path, FLEXCTL_KERNELS=str(shipped))
    assert got == {"value": pytest.approx(12.5 ** 0.5), "hits": 1, "compiled": 0}
    # without them, the same process compiles: the probe sees a compile happen
    alone = _probe(tmp_path, FLEXCTL_KERNELS="")
    assert alone["hits"] == 0 and alone["compiled"] >= 1
    assert alone["value"] == got["value"]


def test_kernels_built_from_other_sources_are_not_used(shipped, tmp_path):
    # the stamp covers every kernel source: a copy of the package with one kernel file
    # changed must compile rather than load machine code of the old source
    index = next((shipped / "flexctl.sim.loop").glob("*.nbi"))
    stale = tmp_path / "stale" / "flexctl.sim.loop"
    stale.mkdir(parents=True)
    for path in index.parent.iterdir():
        (stale / path.name).write_bytes(path.read_bytes())
    raw = (stale / index.name).read_bytes()
    stamp = kernels.source_stamp()
    assert raw.count(stamp) == 1
    (stale / index.name).write_bytes(raw.replace(stamp, bytes(32)))
    got = _probe(tmp_path, FLEXCTL_KERNELS=str(stale.parent))
    assert got["hits"] == 0 and got["compiled"] >= 1
    assert kernels.KernelStatus((str(stale.parent),), 1, 0).usable == 0


def test_the_stamp_follows_every_kernel_source(tmp_path, monkeypatch):
    package = tmp_path / "flexctl"
    for sub in ("sim", "model", "design"):
        (package / sub).mkdir(parents=True)
    (package / "sim" / "a.py").write_text("x = 1\n")
    (package / "design" / "k.py").write_text("from numba import njit\n@njit\ndef f(): pass\n")
    (package / "design" / "plain.py").write_text("y = 2\n")
    (package / "sim" / ".#a.py").symlink_to(tmp_path / "gone")  # an editor's lock file
    monkeypatch.setattr(kernels, "_PACKAGE", package)
    stamps = []
    for path, text in [(None, None), ("design/plain.py", "y = 3\n"),
                       ("design/k.py", "from numba import njit\n@njit\ndef f(): return 1\n"),
                       ("sim/a.py", "x = 2\n")]:
        if path:
            (package / path).write_text(text)
        kernels.source_stamp.cache_clear()
        stamps.append(kernels.source_stamp())
    kernels.source_stamp.cache_clear()
    assert stamps[1] == stamps[0]  # a file without kernels outside sim and model: same
    assert len({stamps[0], stamps[2], stamps[3]}) == 3


def test_a_build_replaces_the_previous_one_whole(shipped, tmp_path, monkeypatch):
    target = tmp_path / "kernels"
    (target / "flexctl.sim.fast").mkdir(parents=True)
    stale = target / "flexctl.sim.fast" / "fast._run-1.py311.nbi"
    stale.write_bytes(b"an older build's index")
    monkeypatch.setenv("PYTHONPATH", str(shipped.parent))  # tiny_workload.py is there
    assert kernels.build(target, quiet=True, workload="tiny_workload:run") == [
        "flexctl.sim.loop.rms"]
    assert not stale.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kernels"]  # nothing left aside


def test_bad_builds_say_what_is_wrong(tmp_path):
    with pytest.raises(ParameterError, match="workload must be 'module:function'"):
        kernels.build(tmp_path, workload="no colon here")
    (tmp_path / "file").write_text("")
    with pytest.raises(ParameterError, match="exists and is not a directory"):
        kernels.build(tmp_path / "file")
    with pytest.raises(FlexctlError, match="No module named 'no_such_module'"):
        kernels.build(tmp_path / "out", quiet=True, workload="no_such_module:run")


def test_the_command_line_reports_the_kernels(shipped, capsys, monkeypatch):
    monkeypatch.setenv("FLEXCTL_KERNELS", str(shipped))
    assert main(["kernels", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data == {"directories": [str(shipped)], "kernels": 1, "usable": 1}
    monkeypatch.setenv("FLEXCTL_KERNELS", "")
    assert main(["kernels"]) == 0
    assert "no shipped kernels" in capsys.readouterr().out


def _regular_installation() -> Path | None:
    """The installed package's folder, if flexctl is installed from a wheel (pip install .)."""
    import importlib.metadata

    for dist in importlib.metadata.distributions(name="flexctl"):
        url = dist.read_text("direct_url.json")  # written by pip; none for a tree's egg-info
        if url is None or '"editable": true' in url:
            continue
        package = Path(dist.locate_file("flexctl")).resolve()
        if (package / "__init__.py").exists() and package != ROOT / "flexctl":
            return package
    return None


@pytest.mark.skipif(_regular_installation() is None, reason="flexctl is not installed "
                    "from a wheel here (the kernels are built by pip install .)")
def test_the_installation_ships_usable_kernels(tmp_path):
    # pip install . compiled the common kernels into the installed package, and they match
    # its sources; asked of the installed package itself (not this tree, which may differ)
    package = _regular_installation()
    assert (package / "_kernels" / "flexctl.sim.fast").is_dir(), (
        "pip install . built no kernels: see its output for the warning")
    probe = ("import json, flexctl, flexctl.kernels as k; s = k.status(); "
             "print(json.dumps([flexctl.__file__, s.kernels, s.usable]))")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "FLEXCTL_KERNELS")}
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                         capture_output=True, text=True, check=True)
    where, total, usable = json.loads(out.stdout.splitlines()[-1])
    assert Path(where).resolve().parent == package.resolve()
    assert total >= 30 and usable == total, (total, usable)


def test_a_second_build_of_the_same_sources_copies_the_first(shipped, tmp_path, monkeypatch):
    from flexctl import kernels_build

    monkeypatch.setenv("FLEXCTL_KERNEL_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("PYTHONPATH", str(shipped.parent))  # where tiny_workload lives
    first, how = kernels_build.build_cached(tmp_path / "a", quiet=True,
                                            workload="tiny_workload:run")
    assert how == "compiled" and first == ["flexctl.sim.loop.rms"]
    again, how = kernels_build.build_cached(tmp_path / "b", quiet=True,
                                            workload="tiny_workload:run")
    assert how == "cached" and again == first
    names = sorted(p.name for p in (tmp_path / "b").rglob("*") if p.is_file())
    assert names == sorted(p.name for p in (tmp_path / "a").rglob("*") if p.is_file())
    # the copy is what a fresh process loads
    got = _probe(tmp_path, FLEXCTL_KERNELS=str(tmp_path / "b"))
    assert got["hits"] == 1 and got["compiled"] == 0
    # another key (here: no cache at all) compiles
    monkeypatch.setenv("FLEXCTL_KERNEL_CACHE", "")
    assert kernels_build.build_cached(tmp_path / "c", quiet=True,
                                      workload="tiny_workload:run")[1] == "compiled"
