"""Text that goes into generated C: identifiers, comments and number literals, checked.

Nothing a user typed reaches the code of :func:`flexctl.export_c` unchecked:

- a name is a C identifier matched in full, not a keyword, not reserved for the
  implementation (a leading underscore, a double underscore, the prefixes the C
  library reserves: ``is``/``to``/``str``/``mem``/``wcs`` + a lowercase letter,
  ``E`` + a digit or an uppercase letter);
- text quoted in a comment (a gains file's path, signal names) is one printable
  line in which neither ``/*`` nor ``*/`` nor a trigraph (``??``) survives;
- a number is a finite literal of the chosen real type: a value beyond its range,
  or a value that is not negligible and would round to zero in it, is refused with
  the value named.
"""

from __future__ import annotations

import hashlib
import re
from typing import Any

import numpy as np

from ..errors import ParameterError, one_line

__all__ = ["C_KEYWORDS", "check_name", "comment_text", "literal", "check_literals", "stamp"]

#: C99 and C11 keywords (and names the generated code defines itself), refused as names.
C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto "
    "if inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while _Bool _Complex _Imaginary _Alignas _Alignof "
    "_Atomic _Generic _Noreturn _Static_assert _Thread_local main asm typeof".split())
#: Headers the generated source includes: a file of the same name would shadow them.
_HEADERS = frozenset({"math", "string"})
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,30}")
_RESERVED = re.compile(r"(is|to|str|mem|wcs)[a-z].*|E[0-9A-Z].*|.*__.*")


def check_name(name: Any) -> str:
    """``name`` if it can prefix every symbol of the generated code, else ParameterError.

    Raises
    ------
    ParameterError
        One line naming the rule broken and the name (newlines escaped).
    """
    rule = ("name must be a C identifier (letters, digits, '_', starting with a letter, at "
            "most 31 characters)")
    if not isinstance(name, str) or not _IDENT.fullmatch(name):
        raise ParameterError(f"{rule}; got {one_line(repr(name))}")
    if name in C_KEYWORDS:
        raise ParameterError(f"name must be a C identifier that is not a C keyword (or "
                             f"'main'); got {name!r}")
    if _RESERVED.fullmatch(name) or name in _HEADERS:
        raise ParameterError(f"name must be a C identifier not reserved for the C "
                             f"implementation or its library (no '__', no is/to/str/mem/wcs "
                             f"+ a lowercase letter, no E + a digit or capital, not math or "
                             f"string); got {name!r}")
    return name


def comment_text(text: Any) -> str:
    """``text`` as it may stand inside a ``/* ... */`` comment of generated code.

    One printable line (control characters escaped, see :func:`flexctl.errors.one_line`),
    with ``*/`` and ``/*`` broken by a space and ``??`` (which starts a trigraph) as
    ``? ?``: the comment cannot be closed, nested or spliced by what it quotes.
    """
    out = one_line(text)
    while "*/" in out or "/*" in out or "??" in out:
        out = out.replace("*/", "* /").replace("/*", "/ *").replace("??", "? ?")
    return out


def literal(v: Any, real: str, what: str = "a constant") -> str:
    """The C literal of ``v`` in the real type ``real``, or ParameterError naming it.

    Parameters
    ----------
    v : float
    real : {"double", "float"}
    what : str
        What the value is, for the message (``"torque_limit"``, ``"K[1][3]"``).

    Raises
    ------
    ParameterError
        If ``v`` is not finite, or beyond the range of ``real``, or not zero but
        rounds to zero in it.
    """
    x = float(v)
    if not np.isfinite(x):
        raise ParameterError(f"{what} is {x!r}: C code holds finite numbers only")
    if real == "float":
        info = np.finfo(np.float32)
        with np.errstate(over="ignore", under="ignore"):
            f = float(np.float32(x))
        if not np.isfinite(f):
            raise ParameterError(f"{what} = {x!r} is beyond the range of float (largest "
                                 f"{float(info.max)!r}); export with real='double'")
        if f == 0.0 and x != 0.0:
            raise ParameterError(f"{what} = {x!r} rounds to 0 in float (smallest "
                                 f"{float(info.smallest_subnormal)!r}); export with "
                                 f"real='double'")
        return repr(f) + "f"
    return repr(x)


def check_literals(M: np.ndarray, real: str, what: str) -> None:
    """Refuse a matrix whose entries cannot be literals of ``real``.

    An entry that rounds to zero is refused only where it is not negligible: above
    ``real``'s machine epsilon times the largest entry (such an entry would not
    change a product of the matrix either).
    """
    M = np.asarray(M, dtype=float)
    if M.size == 0:
        return
    bad = ~np.isfinite(M)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ParameterError(f"{what}{list(idx)} is {float(M[idx])!r}: C code holds finite "
                             f"numbers only")
    if real != "float":
        return
    info = np.finfo(np.float32)
    with np.errstate(over="ignore", under="ignore"):
        F = M.astype(np.float32)
    scale = float(np.max(np.abs(M)))
    over = ~np.isfinite(F)
    under = (F == 0) & (M != 0) & (np.abs(M) > float(info.eps) * scale)
    for mask, why in ((over, f"is beyond the range of float (largest {float(info.max)!r})"),
                      (under, "rounds to 0 in float")):
        if mask.any():
            idx = tuple(int(i) for i in np.argwhere(mask)[0])
            raise ParameterError(f"{what}{list(idx)} = {float(M[idx])!r} {why}; export with "
                                 f"real='double'")


def stamp(*texts: str) -> str:
    """A 48-bit hexadecimal stamp (``0x...``) of the texts: SHA-256, first 12 digits."""
    h = hashlib.sha256()
    for t in texts:
        h.update(t.encode("utf-8"))
        h.update(b"\0")
    return "0x" + h.hexdigest()[:12].upper()
