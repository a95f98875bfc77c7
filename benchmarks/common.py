"""Shared pieces of the benchmarks: structures of K stones, tables, result files."""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from drystack import __version__
from drystack.feasible import FeasibleConfig, sample_flat
from drystack.fileio import atomic_write_json
from drystack.geometry import Pose
from drystack.physics import World

RESULTS = Path(__file__).resolve().parent.parent / "results"


def build_pile(
    world: World,
    stones,
    k: int,
    rng: np.random.Generator,
    length_m: float = 0.32,
    width_m: float = 0.07,
) -> list[int]:
    """Drop ``k`` stones flat, course by course along a wall-like footprint, letting each
    settle for 1 s: a realistic dynamic structure to evaluate candidates on."""
    bodies = []
    per_course = max(1, int(length_m / 0.08))
    config = FeasibleConfig()
    for i in range(k):
        stone = stones[i]
        slot = i % per_course
        x = -0.5 * length_m + (slot + 0.5 + 0.5 * ((i // per_course) % 2)) * length_m / (
            per_course + 0.5
        )
        y = rng.uniform(-0.25, 0.25) * width_m
        rot = sample_flat(rng, stone, 1, config)[0]
        local = rot.apply(np.vstack(stone.parts))
        probe = np.array([x, y]) + local[::4, :2]
        z = float(world.heights(probe).max()) - local[:, 2].min() + 0.003
        b = world.add_stone(stone, Pose.from_rotation([x, y, z], rot))
        world.step(240)
        bodies.append(b)
    return bodies


def settings_digest(settings: dict) -> str:
    """A short hash of JSON-ready settings, naming the folder where runs made with them are
    kept, so that runs under changed settings (a new default) are never taken for them."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:10]


def print_table(title: str, header: list[str], rows: list[list]) -> str:
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(header)]
    line = "| " + " | ".join(str(h).ljust(w) for h, w in zip(header, widths)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = ["| " + " | ".join(str(c).rjust(w) for c, w in zip(r, widths)) + " |" for r in rows]
    text = "\n".join([f"### {title}", "", line, sep, *body])
    print(text)
    return text


def write_result(name: str, payload: dict, table: str) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    meta = {
        "drystack": __version__,
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "processor": platform.processor(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "command": " ".join(["python", *sys.argv]),
    }
    path = atomic_write_json(RESULTS / f"{name}.json", {"meta": meta, **payload})
    (RESULTS / f"{name}.md").write_text(table + "\n\nCommand: `" + meta["command"] + "`\n")
    return path
