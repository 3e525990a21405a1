"""How numbers look in messages (no I/O, no math): one place for every layer.

:func:`num` (a scalar), :func:`vec` (a list), :func:`mat` (a matrix, ``diag(...)`` when
diagonal), :func:`one_line` (a message on one line) and :func:`field_path` (a spec field's
location). The core's exception messages, the spec loader, the plots and the terminal
tables (:mod:`homdisc_cli.output.tables`) all format through these.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = ["num", "vec", "mat", "one_line", "field_path"]


def num(x: Any, fmt: str = ".6g") -> str:
    """A scalar for display: ``-`` for None, ``yes``/``no`` for a bool, else ``format``.

    Parameters
    ----------
    x : Any
        The value (None, bool, int, float, or anything with a ``str``).
    fmt : str, optional
        Format spec for numbers (default ``".6g"``: 6 significant digits).

    Returns
    -------
    str
    """
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        return format(x, fmt)
    return str(x)


def vec(v: Iterable[Any], fmt: str = ".6g") -> str:
    """A list for display: ``[a, b, ...]`` with :func:`num` entries (strings pass through).

    Parameters
    ----------
    v : iterable
        The entries; a scalar is shown as by :func:`num`.
    fmt : str, optional
        Format spec for the numbers.

    Returns
    -------
    str
    """
    if isinstance(v, (int, float, str)) or v is None:
        return num(v, fmt)
    return "[" + ", ".join(num(e, fmt) for e in v) + "]"


def mat(M: Iterable[Iterable[Any]]) -> str:
    """A matrix for display: ``0 (r×c)``, ``diag(...)`` when diagonal, else ``[a, b; c, d]``.

    Parameters
    ----------
    M : sequence of sequences
        The rows.

    Returns
    -------
    str
    """
    rows = [list(r) for r in M]
    if all(e == 0 for r in rows for e in r):
        return f"0 ({len(rows)}×{len(rows[0]) if rows else 0})"
    k = len(rows)
    square = all(len(r) == k for r in rows)
    if square and all(rows[i][j] == 0 for i in range(k) for j in range(k) if i != j):
        return "diag(" + ", ".join(num(rows[i][i]) for i in range(len(rows))) + ")"
    return "[" + "; ".join(", ".join(num(e) for e in r) for r in rows) + "]"


def one_line(msg: Any) -> str:
    """``str(msg)`` with all whitespace runs collapsed to one space (``unknown error`` if
    empty): the form of every error line the CLI and the batch reports print.

    Parameters
    ----------
    msg : Any
        A message or an exception.

    Returns
    -------
    str
    """
    return " ".join(str(msg).split()) or "unknown error"


def field_path(parts: Iterable[str | int]) -> str:
    """A field's location for messages: ``("simulation", "x0", 0)`` -> ``simulation.x0[0]``.

    Parameters
    ----------
    parts : iterable of str or int
        Mapping keys (str) and list indices (int), outermost first.

    Returns
    -------
    str
        Empty for an empty path.
    """
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else ("." if out else "") + str(part)
    return out
