"""Measured data the library reads at run time, shipped with the package (``results/`` is
output only).

- ``perception.json``: the perception benchmark's 40 trials per stone kind
  (``python benchmarks/perception.py --trials 40``, a copy of the ``results/perception.json``
  it wrote on 2026-12-12); ``drystack execute --detection empirical`` draws its pose errors from
  them.
- ``weighted_weights.json``: the weighted cost's weights, Bayesian-optimised on towers (the
  command is in the file); ``drystack tower --method weighted`` uses them unless ``--weights``
  names others.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def data_file(name: str) -> Path:
    """The path of the shipped data file ``name`` (e.g. ``perception.json``)."""
    return Path(str(resources.files(__package__).joinpath(name)))
