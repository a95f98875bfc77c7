"""Shared fixtures: a private cache folder, a few generated stones, hand-made test shapes."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Keep the tests' CoACD and collision caches out of the user's ~/.cache."""
    mp = pytest.MonkeyPatch()
    mp.setenv("DRYSTACK_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
    yield
    mp.undo()


@pytest.fixture(scope="session")
def shale_stones():
    from drystack.stonegen import generate_mesh
    from drystack.stones import stone_from_mesh

    return [stone_from_mesh(generate_mesh("shale", 11, i), f"shale-{i:03d}") for i in range(8)]
