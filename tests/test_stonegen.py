import hashlib
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drystack.stonegen import KINDS, PAPER_EXTENTS_M, PAPER_MASS_KG, generate_mesh, write_stone_set
from drystack.stones import load_stone_set, stone_from_mesh


def _digests(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_generator_is_byte_for_byte_deterministic(tmp_path):
    a = write_stone_set(tmp_path / "a", "shale", 4, seed=5)
    b = write_stone_set(tmp_path / "b", "shale", 4, seed=5)
    c = write_stone_set(tmp_path / "c", "shale", 4, seed=6)
    assert _digests(a) == _digests(b)
    da, dc = _digests(a), _digests(c)
    assert da["shale-000.obj"] != dc["shale-000.obj"]


def test_stone_i_does_not_depend_on_the_count(tmp_path):
    a = write_stone_set(tmp_path / "a", "block", 2, seed=1)
    b = write_stone_set(tmp_path / "b", "block", 3, seed=1)
    assert (a / "block-001.obj").read_bytes() == (b / "block-001.obj").read_bytes()


def test_written_set_loads_with_its_manifest(tmp_path):
    out = write_stone_set(tmp_path / "s", "cobble", 3, seed=2, friction=0.5)
    stones = load_stone_set(out)
    assert [s.id for s in stones] == ["cobble-000", "cobble-001", "cobble-002"]
    assert all(s.friction == 0.5 and s.watertight for s in stones)


def test_shale_statistics_match_the_paper():
    """Over 200 stones, every mean lies within the paper's mean +- 1 s.d. and the spreads are
    of the paper's size (within a factor of two)."""
    stones = [stone_from_mesh(generate_mesh("shale", 2019, i), f"s{i}") for i in range(200)]
    ext = np.array([s.extents_m for s in stones])
    mass = np.array([s.mass_kg for s in stones])
    for k, (mean, sd) in enumerate(PAPER_EXTENTS_M):
        assert abs(ext[:, k].mean() - mean) < sd, (k, ext[:, k].mean())
        assert 0.5 * sd < ext[:, k].std() < 2 * sd
    assert abs(mass.mean() - PAPER_MASS_KG[0]) < PAPER_MASS_KG[1]
    assert 0.5 * PAPER_MASS_KG[1] < mass.std() < 2 * PAPER_MASS_KG[1]
    # mostly flat-bedded slabs: thickness clearly below width
    assert np.median(ext[:, 2] / ext[:, 1]) < 0.8


def test_every_kind_gives_closed_stones_of_stone_size():
    for kind in KINDS:
        for i in range(3):
            m = generate_mesh(kind, 0, i)
            assert m.is_watertight
            assert 0.02 < max(m.extents) < 0.15


_HASHES = """
import warnings
warnings.simplefilter("ignore")
from drystack.stonegen import generate_mesh
from drystack.stones import stone_from_mesh
for kind in ("shale", "block", "cobble"):
    for i in range(12):
        print(stone_from_mesh(generate_mesh(kind, 2, i), kind).content_hash)
"""


@pytest.mark.skipif(platform.machine() != "x86_64", reason="the kernels named are x86's")
def test_stones_are_the_same_bits_under_another_blas_kernel_or_simd_level():
    # The resumable benchmarks refuse a run folder whose stones hash differently; a stone's bits
    # must depend neither on OpenBLAS's kernel nor on the SIMD level NumPy dispatches to (both
    # chosen by the processor). -W error: NumPy only warns about a feature name it ignores.
    def hashes(env):
        done = subprocess.run(
            [sys.executable, "-W", "error::ImportWarning", "-c", _HASHES],
            env={**os.environ, **env},
            capture_output=True,
            text=True,
            check=True,
        )
        return done.stdout.split()

    variants = [
        {"OPENBLAS_CORETYPE": "Prescott"},  # SSE3 only, no FMA: runs on any x86-64
        {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"},  # NumPy at SSE4.2
    ]
    flags = Path("/proc/cpuinfo").read_text()
    if " avx2 " in flags and " fma " in flags:
        variants.append({"OPENBLAS_CORETYPE": "Haswell"})
    if " avx512f " in flags:
        variants.append({"OPENBLAS_CORETYPE": "SkylakeX"})  # AVX-512: LAPACK rounds otherwise
    here = hashes({})
    assert len(here) == 36
    for env in variants:
        assert hashes(env) == here, env
