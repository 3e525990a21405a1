"""Progress bars (rich, on stderr, only when stderr is a terminal) for the commands.

:func:`progress_bar` is a context manager yielding a callback ``cb(done, total, desc=None)``
(or None when disabled): certify, simulate and design all report through it.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any

__all__ = ["progress_bar", "given"]


@contextlib.contextmanager
def _noop() -> Iterator[None]:
    yield None


def progress_bar(enabled: bool = True, label: str = "certify", first: str = "design, radii, Δ(δ)",
                 default: str = "Θ_k trajectories"):
    """A rich progress bar on stderr labelled ``label`` (starting as an indeterminate bar
    described by ``first``) when ``enabled`` and stderr is a terminal, else a no-op.

    Parameters
    ----------
    enabled : bool, optional
        False: a no-op callback.
    label : str, optional
        Label of the bar.
    first : str, optional
        Text of the first phase.
    default : str, optional
        Text of the later phases.
    """
    if not enabled or not sys.stderr.isatty():
        return _noop()

    @contextlib.contextmanager
    def _bar() -> Iterator[Any]:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(
            TextColumn(f"[bold]{label}[/bold] " + "{task.description}"),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(),
            console=Console(stderr=True),
            transient=True,
        ) as prog:
            task = prog.add_task(first, total=None)

            def cb(done: int, total: int, desc: str | None = None) -> None:
                prog.update(task, completed=done, total=total, description=desc or default)

            yield cb

    return _bar()


def given(cb: Any):
    """A context manager yielding ``cb`` itself (a caller-supplied callback).

    Parameters
    ----------
    cb : callable
        The callback to yield.
    """

    @contextlib.contextmanager
    def _ctx() -> Iterator[Any]:
        yield cb

    return _ctx()
