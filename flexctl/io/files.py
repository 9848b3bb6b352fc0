"""Reading arm parameter files (JSON or TOML) and writing files atomically."""

from __future__ import annotations

import glob
import json
import math
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from ..errors import FileWriteError, ParameterError
from ..model.parameters import ArmParameters

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "load_arm_parameters",
    "save_arm_parameters",
    "read_capped",
    "read_json_file",
    "TABLE_MAX_BYTES",
    "GAINS_MAX_BYTES",
    "DATA_MAX_BYTES",
    "atomic_write",
    "atomic_write_text",
    "atomic_write_texts",
    "atomic_write_folder",
    "check_writable",
    "check_output_folder",
    "strict_json_dumps",
    "strict_json_loads",
]


#: Most bytes read from an arm, uncertainty or shaper file (they are kilobytes).
TABLE_MAX_BYTES = 1 << 20
#: Most bytes read from a gains file (an LQG of a 40-element arm is about a megabyte).
GAINS_MAX_BYTES = 32 << 20
#: Most bytes read from an experiment (CSV) file (a million samples of a few channels).
DATA_MAX_BYTES = 128 << 20


def read_capped(path: str | os.PathLike, limit: int, what: str,
                error: type[Exception] = ParameterError) -> bytes:
    """The bytes of ``path``, refused beyond ``limit`` bytes before they are all read.

    At most ``limit + 1`` bytes are read, so an endless source (``/dev/zero``, a pipe)
    costs no more memory than a file at the cap.

    Parameters
    ----------
    path : path-like
    limit : int
        In bytes.
    what : str
        How the message names the file (``"gains file"``).
    error : type
        The exception class raised (a :class:`~flexctl.FlexctlError` subclass).

    Raises
    ------
    error
        One line naming the file: unreadable, a folder, or larger than ``limit``.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(limit + 1)
    except IsADirectoryError:
        raise error(f"cannot read {what} {path}: it is a folder") from None
    except FileNotFoundError:
        raise error(f"cannot read {what} {path}: no such file") from None
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if len(raw) > limit:
        raise error(f"{what} {path} is larger than {limit // (1 << 20)} MiB, the most a "
                    f"{what} may hold")
    return raw


def load_arm_parameters(path: str | os.PathLike) -> ArmParameters:
    """Read :class:`ArmParameters` from a JSON (``.json``) or TOML (``.toml``) file.

    The file holds the fields of :meth:`ArmParameters.to_dict` (any subset;
    the rest keep the paper's defaults), at the top level or under an ``arm``
    table/key (so a gains file is accepted too).

    Raises
    ------
    ParameterError
        If the file cannot be read or parsed, holds more than
        :data:`TABLE_MAX_BYTES` (1 MiB), or a field is invalid; the message names
        the file and the problem.
    """
    path = Path(path)
    data = load_table(path, "arm file")
    if isinstance(data, dict) and isinstance(data.get("arm"), dict):
        data = data["arm"]
    try:
        return ArmParameters.from_dict(data)
    except (ParameterError, TypeError) as exc:
        raise ParameterError(f"arm file {path}: {exc}") from exc


def load_table(path: str | os.PathLike, what: str) -> Any:
    """The contents of a TOML (``.toml``) or strict JSON file, with one-line errors.

    Parameters
    ----------
    path : path-like
    what : str
        How the messages name the file (``"arm file"``, ``"uncertainty file"``).

    Raises
    ------
    ParameterError
        If the file cannot be read or parsed; the message names it.
    """
    path = Path(path)
    raw = read_capped(path, TABLE_MAX_BYTES, what)
    kind = "TOML" if path.suffix.lower() == ".toml" else "JSON"
    try:
        text = raw.decode("utf-8")
        if kind == "TOML":
            return tomllib.loads(text)
        return strict_json_loads(text, f"{what} {path}")
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError(f"{what} {path} is not valid {kind}: {exc}") from None
    except RecursionError:
        raise ParameterError(f"{what} {path}: {kind} nested too deeply") from None


def check_writable(path: str | os.PathLike, *, overwrite: bool = True) -> Path:
    """Check, before any work, that ``path`` can be written; returns the path written.

    A symbolic link is followed: the file it points to is the one written (see
    :func:`atomic_write`).

    Raises
    ------
    FileWriteError
        If the folder does not exist or is not writable, ``path`` is a folder, a
        named pipe, a device or a socket, a symbolic link that loops, a name too
        long for the folder once the temporary suffix of the atomic write is added,
        or it exists and ``overwrite`` is false. The message names ``path``.
    """
    path = Path(path)
    try:
        target = Path(os.path.realpath(path, strict=path.is_symlink())) if path.is_symlink() \
            else path
    except (OSError, RuntimeError) as exc:  # a symbolic link loop
        if not path.exists() and not isinstance(exc, FileNotFoundError):
            raise FileWriteError(f"cannot write {path}: symbolic link loop") from None
        target = Path(os.path.realpath(path))
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise FileWriteError(f"cannot write {path}: folder {folder} does not exist")
    if target.is_dir():
        raise FileWriteError(f"cannot write {path}: it is a folder")
    if target.exists() and not target.is_file():
        raise FileWriteError(f"cannot write {path}: not a regular file (a named pipe, a "
                             f"device or a socket is not replaced by a file)")
    try:
        name_max = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    longest = len(os.fsencode(_temporary_prefix(target))) + len(_TEMPORARY_TAIL)
    if longest > name_max:
        raise FileWriteError(f"cannot write {path}: its name is too long ({len(target.name)} "
                             f"characters; at most {name_max - longest + len(target.name)} "
                             f"here, leaving room for the temporary name of the atomic "
                             f"write)")
    if not overwrite and (target.exists() or path.is_symlink()):
        raise FileWriteError(f"{path} exists; refusing to overwrite it")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise FileWriteError(f"cannot write {path}: folder {folder} is not writable")
    if target.exists() and not os.access(target, os.W_OK):
        raise FileWriteError(f"cannot write {path}: the file is read-only")
    return target


def check_output_folder(folder: str | os.PathLike, names: list[str] | tuple[str, ...] = (),
                        *, what: str = "--out") -> Path:
    """Check, before any work, that files ``names`` can be written into ``folder``.

    The folder must be a folder or not exist yet (its first existing parent must then
    be writable); each name must be writable in it (:func:`check_writable`).

    Raises
    ------
    FileWriteError
        One line naming ``what`` and the folder.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise FileWriteError(f"{what} {folder}: exists and is not a folder")
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent  # the folder is created later: its first existing parent
    if not existing.is_dir():
        raise FileWriteError(f"{what} {folder}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise FileWriteError(f"{what} {folder}: folder {existing} is not writable")
    if folder.is_dir():
        for name in names:
            check_writable(folder / name)
    return folder


def _temporary_prefix(target: Path) -> str:
    return f".{target.name}-{os.getpid()}-"


#: Longest tail of a temporary name after :func:`_temporary_prefix` (mkstemp's 8
#: random characters and ``.tmp``).
_TEMPORARY_TAIL = "xxxxxxxx.tmp"


def _remove_stale_temporaries(target: Path) -> None:
    """Remove our temporary files for ``target`` left by writers that no longer run.

    Each temporary file carries its writer's process id; a write killed before its
    rename leaves one behind, and the next write to the same target removes it.
    """
    folder = target.parent if str(target.parent) else Path(".")
    for tmp in folder.glob(f".{glob.escape(target.name)}-*-*.tmp"):
        pid_text = tmp.name[len(target.name) + 2:].split("-", 1)[0]
        if not pid_text.isdigit() or int(pid_text) == os.getpid():
            continue
        try:
            os.kill(int(pid_text), 0)
        except ProcessLookupError:
            tmp.unlink(missing_ok=True)  # its writer is gone
        except (PermissionError, OSError):
            pass  # alive (another user's process) or unknowable: leave it


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Create ``path`` through ``write(temporary_path)`` and an atomic rename.

    The temporary file sits in the destination folder. A new file gets the
    permissions the umask gives; a file that is replaced keeps its mode (a private
    0600 file stays private). A symbolic link is written through: the file it
    points to is replaced and the link stays. On any error the temporary file is
    removed and an existing ``path`` is left untouched: no half-written file is
    ever seen. Temporary files of earlier writers that were killed mid-write are
    cleaned up.

    Returns
    -------
    Path
        ``path`` as given.

    Raises
    ------
    FileWriteError
        If the destination cannot be written (see :func:`check_writable`); the
        message names ``path``, not the temporary file.
    """
    path = Path(path)
    target = check_writable(path)
    folder = target.parent if str(target.parent) else Path(".")
    _remove_stale_temporaries(target)
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=_temporary_prefix(target), suffix=".tmp")
    except OSError as exc:
        raise FileWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        try:
            mode = stat.S_IMODE(os.stat(target).st_mode)
        except FileNotFoundError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask  # mkstemp makes 0600; give a new file the usual mode
        os.chmod(tmp, mode)
        write(tmp)
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise FileWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; see :func:`atomic_write`."""
    if not isinstance(text, str):
        raise TypeError(f"text must be a str; got {type(text).__name__}")

    def write(tmp: Path) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    return atomic_write(path, write)


def atomic_write_texts(files: dict[str | os.PathLike, str]) -> list[Path]:
    """Write several text files (UTF-8) as one: all are replaced, or none is.

    Every text is first written and synced to a temporary file beside its
    destination; only when all are on disk are they renamed over their
    destinations, one after the other. Should a rename fail, the files already
    renamed are put back as they were (the previous versions, or no file), so a
    failure leaves the previous set or none, never a mix. A crash between two
    renames can still leave a mix: files that must match (a C header and its
    source) should also carry a shared stamp they check.

    Parameters
    ----------
    files : dict of path-like to str
        Destination -> text.

    Returns
    -------
    list of Path
        The destinations, in the order given.

    Raises
    ------
    FileWriteError
        If a destination cannot be written; the message names it. Nothing is
        changed then.
    """
    plan = []
    for path, text in files.items():
        if not isinstance(text, str):
            raise TypeError(f"text must be a str; got {type(text).__name__}")
        path = Path(path)
        target = check_writable(path)
        plan.append((path, target, text))
    temporaries: list[Path] = []
    backups: list[tuple[Path, Path | None]] = []  # (target, hard link to the old file)
    done: list[tuple[Path, Path | None]] = []
    try:
        for path, target, text in plan:
            folder = target.parent if str(target.parent) else Path(".")
            _remove_stale_temporaries(target)
            try:
                fd, name = tempfile.mkstemp(dir=folder, prefix=_temporary_prefix(target),
                                            suffix=".tmp")
            except OSError as exc:
                raise FileWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
            tmp = Path(name)
            temporaries.append(tmp)
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as fh:
                    fh.write(text)
                    fh.flush()
                    os.fsync(fh.fileno())
                try:
                    mode = stat.S_IMODE(os.stat(target).st_mode)
                except FileNotFoundError:
                    umask = os.umask(0)
                    os.umask(umask)
                    mode = 0o666 & ~umask
                os.chmod(tmp, mode)
            except OSError as exc:
                raise FileWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
        for path, target, _ in plan:  # keep each old file reachable until all are renamed
            old = None
            if target.exists():
                old = target.with_name(f"{_temporary_prefix(target)}old.tmp")
                old.unlink(missing_ok=True)
                try:
                    os.link(target, old)
                except OSError:  # no hard links here: a copy keeps it as well
                    try:
                        shutil.copy2(target, old)
                    except OSError as exc:
                        raise FileWriteError(f"cannot write {path}: cannot keep the previous "
                                             f"file while replacing it: "
                                             f"{exc.strerror or exc}") from None
            backups.append((target, old))
        for (path, target, _), tmp, backup in zip(plan, temporaries, backups):
            try:
                os.replace(tmp, target)
            except OSError as exc:
                raise FileWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
            done.append(backup)
    except BaseException:
        for target, old in reversed(done):  # put back what was replaced
            try:
                if old is not None:
                    os.replace(old, target)
                else:
                    target.unlink(missing_ok=True)
            except OSError:  # pragma: no cover - the stamp check still refuses the mix
                pass
        for tmp in temporaries:
            tmp.unlink(missing_ok=True)
        for _, old in backups:
            if old is not None:
                old.unlink(missing_ok=True)
        raise
    for _, old in backups:
        if old is not None:
            old.unlink(missing_ok=True)
    return [p for p, _, _ in plan]


_T = TypeVar("_T")


def atomic_write_folder(path: str | os.PathLike, fill: Callable[[Path], _T], *,
                        overwrite: bool = False) -> _T:
    """Create the folder ``path`` through ``fill(temporary_folder)`` and a rename.

    The temporary folder sits beside ``path`` (so the rename stays on one file
    system) and ``fill`` writes everything into it; only when ``fill`` returns is it
    renamed to ``path``. On any error (in ``fill`` or the rename) it is removed and
    ``path`` is left as it was: nothing half-written is ever seen under ``path``. An
    existing folder is replaced (with ``overwrite``) by renaming it aside first and
    removing it once the new one is in place; should the second rename fail, the old
    folder is put back. A crash between the two renames leaves the old folder beside
    ``path`` as ``.NAME-PID-*.old``; a temporary folder of a writer that no longer runs
    is removed by the next write (one of a writer still running is left alone).

    Returns
    -------
    What ``fill`` returns.

    Raises
    ------
    FileWriteError
        If the parent folder does not exist, ``path`` exists and is not a folder,
        exists without ``overwrite``, or a rename fails; the message names ``path``.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise FileWriteError(f"cannot write {path}: folder {parent} does not exist")
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        raise FileWriteError(f"cannot write {path}: it exists and is not a folder")
    if path.exists() and not overwrite:
        raise FileWriteError(f"cannot write {path}: it exists")
    prefix = _temporary_prefix(path)  # carries our process id, as atomic_write's files
    for stale in parent.glob(f".{glob.escape(path.name)}-*-*.tmp"):
        pid_text = stale.name[len(path.name) + 2:].split("-", 1)[0]
        if not pid_text.isdigit() or int(pid_text) == os.getpid():
            continue
        try:
            os.kill(int(pid_text), 0)
        except ProcessLookupError:  # left by a writer killed mid-write
            shutil.rmtree(stale, ignore_errors=True)
        except OSError:
            pass  # alive (another user's process) or unknowable: leave it
    try:
        tmp = Path(tempfile.mkdtemp(dir=parent, prefix=prefix, suffix=".tmp"))
    except OSError as exc:
        raise FileWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
    old, done = None, False
    try:
        out = fill(tmp)
        if path.exists():
            old = Path(tempfile.mkdtemp(dir=parent, prefix=prefix, suffix=".old"))
            os.rename(path, old / path.name)
        try:
            os.rename(tmp, path)
            done = True
        except OSError:
            if old is not None:
                os.rename(old / path.name, path)
            raise
    except FileWriteError:
        raise
    except OSError as exc:
        raise FileWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # gone already after a successful rename
        if old is not None and (done or not (old / path.name).exists()):
            shutil.rmtree(old, ignore_errors=True)  # never the old folder not put back
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if isinstance(v, (int, float)) else json.dumps(v)


def save_arm_parameters(path: str | os.PathLike, params: ArmParameters) -> Path:
    """Write every field of ``params`` to a TOML (``.toml``) or JSON (``.json``) arm file.

    The file is written atomically and reads back with :func:`load_arm_parameters` to the
    same parameters (floats in full precision).
    """
    if not isinstance(params, ArmParameters):
        raise ParameterError(f"params must be ArmParameters; got {type(params).__name__}")
    path = Path(path)
    data = params.to_dict()
    suffix = path.suffix.lower()
    if suffix == ".toml":
        text = "".join(f"{k} = {_toml_value(v)}\n" for k, v in data.items())
    elif suffix == ".json":
        text = strict_json_dumps(data, indent=2) + "\n"
    else:
        raise ParameterError(f"{path}: an arm file name ends in .toml or .json")
    return atomic_write_text(path, text)


def _finite_or_none(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    return obj


def strict_json_dumps(obj: Any, **kwargs: Any) -> str:
    """JSON text that every parser reads: a non-finite number (NaN, inf) becomes ``null``.

    Python's ``json`` writes ``NaN`` and ``Infinity`` by default, which are not JSON.
    ``kwargs`` go to :func:`json.dumps` (``default=`` converts other objects first).
    """
    default = kwargs.pop("default", None)
    if default is not None:  # convert everything first, so that floats it returns are checked
        obj = json.loads(json.dumps(obj, default=default))
    return json.dumps(_finite_or_none(obj), allow_nan=False, **kwargs)


class _JSONRefused(ValueError):
    pass


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _JSONRefused(f"duplicate key {key!r}")
        out[key] = value
    return out


def _no_constant(name: str) -> Any:
    raise _JSONRefused(f"contains {name}; every number must be finite")


def strict_json_loads(text: str, source: str, error: type[Exception] = ParameterError) -> Any:
    """Parse JSON strictly: duplicate keys, NaN/Infinity and absurd nesting are refused.

    Parameters
    ----------
    text : str
        The JSON text.
    source : str
        What it came from (a file name), named in every error.
    error : type
        Exception class to raise (a :class:`~flexctl.FlexctlError` subclass).

    Raises
    ------
    error
        One line naming ``source`` and the problem (line and column for syntax errors).
    """
    try:
        return json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_no_constant)
    except _JSONRefused as exc:
        raise error(f"{source}: {exc}") from None
    except RecursionError:
        raise error(f"{source}: JSON nested too deeply") from None
    except json.JSONDecodeError as exc:
        if exc.pos >= len(text.rstrip()) or exc.msg.startswith("Unterminated string"):
            raise error(f"{source} is truncated (JSON ends unexpectedly at line "
                        f"{exc.lineno} column {exc.colno})") from None
        raise error(f"{source} is not valid JSON at line {exc.lineno} column {exc.colno}: "
                    f"{exc.msg}") from None
    except ValueError as exc:  # e.g. an integer literal too long to convert
        raise error(f"{source}: not valid JSON: {exc}") from None


def read_json_file(path: str | os.PathLike, limit: int, what: str,
                   error: type[Exception] = ParameterError) -> Any:
    """A JSON file read as gains and shaper files are: at most ``limit`` bytes, UTF-8, not
    empty, parsed by :func:`strict_json_loads`; every failure is ``error`` naming the file."""
    where = os.fspath(path)
    raw = read_capped(path, limit, what, error)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{where}: cannot read {what}: not UTF-8 text ({exc.reason} "
                    f"at byte {exc.start})") from None
    if not text.strip():
        raise error(f"{where}: file is empty")
    return strict_json_loads(text, where, error)
