"""Command-line entries of the perception subsystem (``drystack detect``, ``drystack bench perception``)."""

from __future__ import annotations


def register(subparsers) -> None:
    """Add this subsystem's commands to the ``drystack`` parser."""
