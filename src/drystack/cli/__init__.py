"""The ``drystack`` command: parse, call the library, print tables and progress bars.

Every failure a user can cause ends in a one-line ``error:`` message and exit status 2, never a
traceback.

One module per command group: :mod:`~drystack.cli.stones`, :mod:`~drystack.cli.feasible`,
:mod:`~drystack.cli.wall`, :mod:`~drystack.cli.verify`, :mod:`~drystack.cli.tower`; what they
share is in :mod:`~drystack.cli.common`. The commands that live with their subsystem
(``drystack detect``, ``execute``, ``export``, ``view`` and the ``bench`` experiments) register
themselves from that subsystem's ``commands`` module; no subsystem imports this package.
"""

from __future__ import annotations

import argparse
import sys

from drystack import __version__
from drystack.cli.common import (
    add_physics_rate,
    add_stone_source,
    candidate_pool,
    console,
    err_console,
    load_stones,
    out_folder,
    parse_generate,
    progress_bar,
    run,
    write_outputs,
)

__all__ = [
    "add_physics_rate",
    "add_stone_source",
    "build_parser",
    "candidate_pool",
    "console",
    "err_console",
    "load_stones",
    "main",
    "out_folder",
    "parse_generate",
    "progress_bar",
    "write_outputs",
]


def build_parser() -> argparse.ArgumentParser:
    """The ``drystack`` parser: each command group's module adds its subcommands, in the order
    ``drystack --help`` lists them."""
    from drystack.bench.commands import register as register_experiments
    from drystack.bench.execution import register as register_execution
    from drystack.bench.wall_commands import register as register_wall_experiments
    from drystack.cli import feasible, stones, tower, verify, wall
    from drystack.exports.commands import register as register_export
    from drystack.perception.commands import register as register_perception
    from drystack.view.commands import register as register_view

    parser = argparse.ArgumentParser(
        prog="drystack", description=__doc__.splitlines()[0] if __doc__ else None
    )
    parser.add_argument("--version", action="version", version=f"drystack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    stones.register(sub)
    feasible.register(sub)
    wall.register(sub)
    verify.register(sub)

    bench = sub.add_parser("bench", help="experiments: write tables, CSV files and plots")
    bench_sub = bench.add_subparsers(dest="bench_command", metavar="EXPERIMENT")
    bench_sub.required = True

    # Commands that live with their subsystem register themselves.
    register_perception(sub, bench_sub)
    tower.register(sub)
    register_experiments(bench_sub)
    register_wall_experiments(bench_sub)
    register_execution(sub, bench_sub)
    register_export(sub)
    register_view(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
