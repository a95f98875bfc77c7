"""What the CLI's commands share: the console and progress bars (:mod:`drystack.console`),
the stone-source and engine-rate options, the candidate pool, ``--out`` and a plan's outputs
(:mod:`drystack.commands`; the subsystems' own commands use those two modules, never the CLI),
and how a command's failure reaches the user (:func:`run`)."""

from __future__ import annotations

import warnings

from drystack.commands import (
    add_physics_rate,
    add_stone_source,
    candidate_pool,
    load_stones,
    out_folder,
    parse_generate,
    write_outputs,
)
from drystack.console import console, err_console, progress_bar
from drystack.errors import DrystackError, DrystackWarning

__all__ = [
    "add_physics_rate",
    "add_stone_source",
    "candidate_pool",
    "console",
    "err_console",
    "load_stones",
    "out_folder",
    "parse_generate",
    "progress_bar",
    "run",
    "write_outputs",
]


def _show_warning(message, category, filename, lineno, file=None, line=None):
    if issubclass(category, DrystackWarning):
        err_console.print(f"[yellow]warning:[/yellow] {message}", highlight=False)
    else:  # third-party warnings stay out of the user's way unless asked for
        pass


def run(args) -> int:
    """Run the parsed command ``args.func(args)``: its exit status, or a one-line ``error:``
    and 2 for a :class:`~drystack.errors.DrystackError` (130 when interrupted, 0 for a closed
    pipe), never a traceback; drystack's warnings are one yellow line each."""
    warnings.showwarning = _show_warning
    try:
        return int(args.func(args) or 0)
    except DrystackError as e:
        from rich.markup import escape  # a message may hold brackets: pip install 'drystack[x]'

        err_console.print(f"[red]error:[/red] {escape(str(e))}", highlight=False, soft_wrap=True)
        return 2
    except KeyboardInterrupt:
        err_console.print("interrupted")
        return 130
    except BrokenPipeError:
        return 0
