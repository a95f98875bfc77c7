"""Command-line entries of the perception subsystem (``drystack detect``, ``drystack bench perception``)."""

from __future__ import annotations


def register(subparsers, bench_subparsers) -> None:
    """Add this subsystem's commands to the ``drystack`` parser: top-level ones to
    ``subparsers``, experiments to ``bench_subparsers`` (``drystack bench ...``)."""
