"""Compiled kernels shipped with the package, and numba's cache behind them.

numba compiles a kernel the first time it is called with a new signature and keeps the
machine code in its on-disk cache. With an empty cache, the first closed-loop run in a
fresh environment spends 10-15 s in that compile, five times the run itself. So ``pip install .``
compiles the kernels of the common runs while it builds the package (``setup.py`` calls
:func:`flexctl.kernels_build.build`, which runs :func:`build` on the workload of
:mod:`flexctl.kernels_build`) and installs them in ``flexctl/_kernels``. Each kernel
looks in numba's cache first (``NUMBA_CACHE_DIR``, ``__pycache__`` or the user-wide cache, as numba
chooses), then in the shipped kernels; what it compiles is saved in numba's cache, never
among the shipped ones.

The kernels are machine code for the CPU, Python and numba of the build, and each is
checked before use: numba rejects another numba version or CPU, and every index is
stamped with a hash of all the package's kernel sources (:func:`source_stamp`), not only
of the kernel's own file as numba does. Editing a kernel anywhere, in this tree or in
the installed copy, therefore makes every kernel compile again rather than run stale
code. Nothing is reported when the shipped kernels do not apply: the run compiles, as
it would without them. :func:`status` says which kernels are shipped and usable, and
``flexctl kernels`` prints it or builds them (for example after numba was upgraded).

The build imports the kernels with the runtime dependencies, which pip installs into
its isolated build environment (newest versions, from the same index). Installing into
an environment that pins another numba leaves kernels built with a numba it does not
use: they are skipped, and ``flexctl kernels --build`` (after the install) or
``pip install --no-build-isolation .`` builds them with its own. The kernels are machine
code for the build machine's CPU and Python: for a wheel to distribute, build with
``FLEXCTL_BUILD_KERNELS=0``.

Environment
-----------
``FLEXCTL_KERNELS``
    A directory of shipped kernels to use instead of the package's; empty to use none.
``FLEXCTL_BUILD_KERNELS``
    ``0``: ``pip install .`` builds no kernels.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .errors import FlexctlError, ParameterError

#: where ``pip install .`` puts the kernels, inside the installed package
SHIPPED = Path(__file__).resolve().parent / "_kernels"
_BUILD_ENV = "FLEXCTL_KERNELS_BUILD"  # set only in the process that build() starts
_PACKAGE = Path(__file__).resolve().parent


@functools.cache
def source_stamp() -> bytes:
    """SHA-256 of the package's kernel sources: ``sim``, ``model`` and every file with a kernel.

    A kernel compiled into another function's machine code (``_run`` holds the whole
    integrator, model and control law) goes stale when any of those files changes, not
    only its own; numba's own stamp covers the one file, so this one covers them all.
    """
    digest = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*.py")):
        if path.name.startswith((".", "#")) or not path.is_file():
            continue  # an editor's lock or backup file, a dangling link: no source
        try:
            text = path.read_bytes()
        except OSError:
            continue
        if path.parent.name in ("sim", "model") or b"@njit" in text:
            digest.update(str(path.relative_to(_PACKAGE)).encode())
            digest.update(hashlib.sha256(text).digest())
    return digest.digest()


def shipped_directories() -> list[Path]:
    """The directories searched for shipped kernels, in order.

    ``FLEXCTL_KERNELS`` if it is set (an empty value: none); else the package's own
    ``_kernels`` and, when the package is imported from a source tree, the installed
    distribution's (its kernels apply only if its sources are the same, which the
    stamp checks).
    """
    if _BUILD_ENV in os.environ:
        return []
    return list(_shipped(os.environ.get("FLEXCTL_KERNELS")))


@functools.cache
def _shipped(env: str | None) -> tuple[Path, ...]:
    """:func:`shipped_directories` for one value of ``FLEXCTL_KERNELS`` (looked up once)."""
    if env is not None:
        return (Path(env),) if env else ()
    import importlib.metadata

    dirs = [SHIPPED] if SHIPPED.is_dir() else []
    # every installed copy (a source tree's own egg-info is found first on its path)
    for dist in importlib.metadata.distributions(name="flexctl"):
        try:
            other = Path(dist.locate_file("flexctl/_kernels")).resolve()
        except (TypeError, OSError):
            continue
        if other.is_dir() and other not in dirs:
            dirs.append(other)
    return tuple(dirs)


def _cache_class():
    """numba's function cache, reading the shipped kernels after numba's own files."""
    from numba.core.caching import FunctionCache, IndexDataCacheFile

    class KernelCache(FunctionCache):
        def __init__(self, py_func):
            super().__init__(py_func)
            stamp = source_stamp()
            base = self._impl.filename_base
            build = os.environ.get(_BUILD_ENV)
            if build:  # compile everything afresh, into the directory being built
                self._cache_path = os.path.join(build, py_func.__module__)
            self._cache_file = IndexDataCacheFile(self._cache_path, base, stamp)
            self._shipped = [IndexDataCacheFile(str(d / py_func.__module__), base, stamp)
                             for d in shipped_directories()]

        def _load_overload(self, sig, target_context):
            data = super()._load_overload(sig, target_context)
            if data is not None or not self._enabled or not self._shipped:
                return data
            key = self._index_key(sig, target_context.codegen())
            for shipped in self._shipped:
                payload = shipped.load(key)
                if payload is not None:
                    return self._impl.rebuild(target_context, payload)
            return None

        def _save_overload(self, sig, data):
            os.makedirs(self._cache_path, exist_ok=True)
            super()._save_overload(sig, data)

    return KernelCache


def install(namespace: dict) -> None:
    """Give every cached numba kernel defined in a module's ``namespace`` the shipped
    kernels (call at the end of a module that defines ``@njit(cache=True)`` kernels)."""
    from numba.core.caching import FunctionCache
    from numba.core.dispatcher import Dispatcher

    cls = _cache_class()
    module = namespace["__name__"]
    for obj in list(namespace.values()):
        if (isinstance(obj, Dispatcher) and type(obj._cache) is FunctionCache
                and obj.py_func.__module__ == module):
            obj._cache = cls(obj.py_func)


# --- building -------------------------------------------------------------------------


def build(directory: str | os.PathLike, *, quiet: bool = False,
          workload: str = "flexctl.kernels_build:workloads") -> list[str]:
    """Compile the common kernels into ``directory`` (made if missing).

    Runs ``workload`` in a fresh interpreter that compiles every kernel it calls
    (nothing is read from any cache) and saves it there, each in a folder named after
    its module. ``pip install .`` calls it for ``flexctl/_kernels``; it takes about a
    minute on one core.

    Parameters
    ----------
    directory : path-like
        Where the kernels go; a previous build there is replaced whole.
    quiet : bool
        Hide the compiler's output (its last line is in the error if the build fails).
    workload : str
        ``"module:function"`` whose calls compile the kernels (default: the common runs,
        :func:`flexctl.kernels_build.workloads`).

    Returns
    -------
    list of str
        The kernels built, as ``module.function``.

    Raises
    ------
    FlexctlError
        If the build fails; the message ends with the interpreter's last error line.
    """
    module, _, function = workload.partition(":")
    if not all(part.isidentifier() for part in module.split(".")) or not function.isidentifier():
        raise ParameterError(f"workload must be 'module:function'; got {workload!r}")
    target = Path(directory).resolve()
    if target.exists() and not target.is_dir():
        raise ParameterError(f"directory: {target} exists and is not a directory")
    target.parent.mkdir(parents=True, exist_ok=True)
    # built aside and swapped in whole: no stale files of an older build stay, and a
    # process reading the kernels never sees a half-written set
    work = Path(tempfile.mkdtemp(prefix=f".{target.name}-", dir=target.parent))
    try:
        try:
            _compile_into(work, quiet, f"import {module} as m; m.{function}()")
        except FlexctlError as exc:
            raise FlexctlError(f"building the kernels into {target} failed: {exc}") from None
        old = target.with_name(f".{target.name}-old-{os.getpid()}")
        if target.exists():
            target.rename(old)
        work.rename(target)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    _shipped.cache_clear()  # the package's folder may exist now
    return kernel_names(target)


def kernel_names(directory: str | os.PathLike) -> list[str]:
    """The kernels of a build folder, as ``module.function`` (from their numba index files)."""
    return sorted(f"{d.name}.{p.name.split('-')[0].split('.', 1)[1]}"
                  for d in Path(directory).iterdir() if d.is_dir() for p in d.glob("*.nbi"))


def _compile_into(target: Path, quiet: bool, code: str) -> None:
    """Run ``code`` in a fresh interpreter that saves every kernel it compiles into
    ``target``; raises FlexctlError with its last error line if it fails."""
    env = dict(os.environ, **{_BUILD_ENV: str(target)})
    env["PYTHONPATH"] = os.pathsep.join([str(_PACKAGE.parent), env.get("PYTHONPATH", "")])
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=quiet,
                         text=True, cwd=target)
    if run.returncode != 0:
        last = (run.stderr or "").strip().splitlines()[-1:] or ["see the output above"]
        raise FlexctlError(last[0])


@dataclass(frozen=True)
class KernelStatus:
    """Which shipped kernels a process finds, and whether they match its sources."""

    directories: tuple[str, ...]
    kernels: int
    usable: int

    def __str__(self) -> str:
        if not self.directories:
            return ("no shipped kernels: the first run of each kind compiles its kernels "
                    "(10-15 s), then numba's cache keeps them")
        where = ", ".join(self.directories)
        if self.usable == 0:
            return (f"shipped kernels in {where} do not match this installation (other "
                    "sources, Python or numba): runs compile as without them; "
                    "`flexctl kernels --build` rebuilds them")
        return f"{self.usable} of {self.kernels} shipped kernels usable, from {where}"


def status() -> KernelStatus:
    """Report the shipped kernels this process would use (it compiles nothing)."""
    import pickle

    import numba

    dirs = shipped_directories()
    kernels = usable = 0
    for d in dirs:
        for index in d.glob("*/*.nbi"):
            kernels += 1
            try:
                with open(index, "rb") as f:
                    version = pickle.load(f)
                    stamp, _ = pickle.loads(f.read())
            except Exception:  # unreadable: counted as not usable
                continue
            usable += version == numba.__version__ and stamp == source_stamp()
    return KernelStatus(tuple(str(d) for d in dirs), kernels, usable)
