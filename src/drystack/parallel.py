"""Candidates evaluated in parallel: worker processes that each hold a copy of the structure.

A placement's candidates are independent once every evaluation starts from a world rebuilt
from the stones' state (:meth:`~drystack.physics.World.refresh`): a worker builds its copy from
a :class:`~drystack.physics.Snapshot` of the planner's world and evaluates a share of the
release poses, and the poses it keeps are those the planner's own process would have kept,
bit for bit. The shares are handed out a few at a time, so a worker that draws fast
candidates (early exits) takes more of them.
"""

from __future__ import annotations

import hashlib
import math
import os
import pickle
import signal
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from multiprocessing.connection import Connection, wait

from drystack.errors import DrystackError
from drystack.feasible import FeasibleConfig, FeasibleRun, evaluate_starts
from drystack.geometry import Pose
from drystack.physics import Snapshot, World
from drystack.stones import Stone

CHUNKS_PER_WORKER = 4


def _stone_key(stone: Stone) -> tuple:
    return (stone.id, stone.content_hash, stone.friction, stone.mass_kg)


class CandidatePool:
    """``workers`` processes that evaluate release poses for :func:`evaluate_starts`.

    Use it as a context manager (or call :meth:`close`); one pool serves a whole planning run.
    """

    def __init__(self, workers: int):
        if workers < 1:
            raise DrystackError(f"--workers must be at least 1, got {workers}")
        # Workers are fresh interpreters running this module (not multiprocessing's spawn,
        # which re-imports the caller's main script), talking over their stdin and stdout, in
        # a session of their own so that Ctrl-C reaches the planner only.
        self._procs: list[subprocess.Popen] = []
        self._send: list[Connection] = []
        self._recv: list[Connection] = []
        self._known: list[set] = []
        self._busy = False
        try:
            for _ in range(workers):
                proc = subprocess.Popen(
                    [sys.executable, "-c", "from drystack.parallel import _main; _main()"],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    start_new_session=True,
                )
                self._procs.append(proc)
                self._send.append(Connection(os.dup(proc.stdin.fileno()), readable=False))
                self._recv.append(Connection(os.dup(proc.stdout.fileno()), writable=False))
                proc.stdin.close()
                proc.stdout.close()
                self._known.append(set())
        except OSError as err:
            self.close()
            raise DrystackError(f"could not start a candidate worker: {err}") from None

    @property
    def workers(self) -> int:
        return len(self._procs)

    def evaluate(
        self,
        world: World,
        snapshot: Snapshot,
        stone: Stone,
        starts: list[Pose],
        config: FeasibleConfig,
        progress: Callable[[int, int], None] | None = None,
    ) -> FeasibleRun:
        """What :func:`evaluate_starts` finds in ``world`` just refreshed from ``snapshot``,
        with the candidates spread over the workers. (The snapshot must be the one the world
        was refreshed from, not one taken after: the engine may round what it is given.)

        If a worker fails or stops, the pool is closed (its other workers may be half-way
        through a chunk) and a :class:`~drystack.errors.DrystackError` says so."""
        if not self._procs:
            raise DrystackError("this pool of candidate workers is closed")
        self._busy = True
        try:
            run = self._evaluate(world, snapshot, stone, starts, config, progress)
        except BaseException:
            self.close()
            raise
        self._busy = False
        return run

    def _evaluate(self, world, snapshot, stone, starts, config, progress) -> FeasibleRun:
        stones = list(world.stone_bodies.values())
        keys = [_stone_key(s) for s in stones]
        key = hashlib.sha256(pickle.dumps((snapshot, keys, world.config))).hexdigest()
        size = max(1, math.ceil(len(starts) / (self.workers * CHUNKS_PER_WORKER)))
        chunks = [list(range(i, min(i + size, len(starts)))) for i in range(0, len(starts), size)]
        pending = iter(enumerate(chunks))
        busy: dict[int, int] = {}  # worker -> chunk number
        answers: dict[int, tuple] = {}

        def send(w: int) -> None:
            item = next(pending, None)
            if item is None:
                return
            c, chunk = item
            new = [s for s in stones if _stone_key(s) not in self._known[w]]
            job = (key, snapshot, keys, new, world.config, stone.id, [starts[i] for i in chunk])
            try:
                self._send[w].send((*job, config))
            except OSError:
                raise DrystackError(f"candidate worker {w + 1} stopped") from None
            self._known[w].update(_stone_key(s) for s in new)
            busy[w] = c

        for w in range(self.workers):
            send(w)
        done = 0
        by_conn = {id(c): w for w, c in enumerate(self._recv)}
        while busy:
            for conn in wait([self._recv[w] for w in busy]):
                w = by_conn[id(conn)]
                c = busy.pop(w)
                try:
                    status, *payload = conn.recv()
                except (EOFError, OSError):
                    raise DrystackError(f"candidate worker {w + 1} stopped") from None
                if status != "ok":
                    raise DrystackError(f"candidate worker {w + 1} failed: {payload[0]}")
                answers[c] = tuple(payload)
                done += len(chunks[c])
                if progress is not None:
                    progress(done, len(starts))
                send(w)
        # Merged in chunk order, not in the order the answers came: the same run, bit for bit
        # (the outcome counts' order included) as in one process.
        run = FeasibleRun(stone.id, [], list(starts), Counter())
        for c, chunk in enumerate(chunks):
            poses, reasons, steps, settled = answers[c]
            run.poses.extend(replace(p, index=chunk[p.index]) for p in poses)
            run.settled.extend((chunk[i], p) for i, p in settled)
            run.reasons.update(reasons)
            run.steps += steps
        return run

    def close(self) -> None:
        """Stop the workers: at once if they are in the middle of a run, else when they have
        read the stop message."""
        for conn in self._send:
            try:
                if not self._busy:
                    conn.send(None)
                conn.close()
            except OSError:
                pass
        for conn in self._recv:
            conn.close()
        for proc in self._procs:
            if self._busy:
                proc.kill()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self._send, self._recv, self._procs = [], [], []
        self._busy = False

    def __enter__(self) -> CandidatePool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _main() -> None:
    """A worker process: messages on stdin, answers on what was stdout; anything the engine
    prints goes to stderr."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the planner's to handle
    out = os.dup(1)
    os.dup2(2, 1)
    _serve(Connection(0, writable=False), Connection(out, readable=False))


def _serve(conn: Connection, answer: Connection) -> None:
    """Keeps the stones it was sent and one world per structure state."""
    stones: dict[tuple, Stone] = {}
    world: World | None = None
    current = None
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            break
        if msg is None:
            break
        try:
            key, snapshot, keys, new, physics, stone_id, starts, config = msg
            for s in new:
                stones[_stone_key(s)] = s
            if key != current:
                if world is not None:
                    world.close()
                world, current = None, None
                world = World.from_snapshot(snapshot, {k[0]: stones[k] for k in keys}, physics)
                current = key
            stone = world.stone_of(world.body_of(stone_id))
            run = evaluate_starts(world, stone, starts, config, refresh=False)
            reply = ("ok", run.poses, dict(run.reasons), run.steps, run.settled)
        except Exception as err:  # reported to the planner, which raises it
            reply = ("error", f"{type(err).__name__}: {err}")
        try:
            answer.send(reply)
        except OSError:  # the planner has gone
            break
    if world is not None:
        world.close()
