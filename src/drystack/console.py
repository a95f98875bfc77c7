"""The terminal every command writes to: ``console`` (standard output), ``err_console``
(standard error: progress bars, warnings, errors) and :func:`progress_bar`.

Used by :mod:`drystack.cli` and by the commands that live with their subsystem
(``drystack.bench.commands``, ``drystack.perception.commands``, ...); it imports nothing of
drystack's, so that no subsystem has to import the CLI for it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

console = Console()
err_console = Console(stderr=True)


@contextlib.contextmanager
def progress_bar(description: str, total: int, enabled: bool = True) -> Iterator:
    """A rich progress bar; yields a ``(done, total)`` callback."""
    if not enabled or not err_console.is_terminal:
        yield lambda done, total: None
        return
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err_console,
        transient=True,
    ) as prog:
        task = prog.add_task(description, total=total)

        def update(done: int, total: int) -> None:
            prog.update(task, completed=done, total=total)

        yield update
