"""Candidates evaluated in parallel: worker processes that each hold a copy of the structure.

A placement's candidates are independent once every evaluation starts from a world rebuilt
from the stones' state (:meth:`~drystack.physics.World.refresh`): a worker builds its copy from
a :class:`~drystack.physics.Snapshot` of the planner's world and evaluates a share of the
release poses, and the poses it keeps are those the planner's own process would have kept,
bit for bit. The shares are handed out a few at a time, so a worker that draws fast
candidates (early exits) takes more of them.

Between runs of candidates the workers also take the planner's commit work that does not need
its world, each job in a world built afresh from a snapshot so that it moves as a copy built in
the planner's process would (:meth:`CandidatePool.start_stand`: the fresh stand;
:meth:`CandidatePool.start_bare_motion`: the structure's own motion of the commit baseline),
while the planner runs the tests that do; a run of candidates first waits for their answers.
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
from drystack.physics import Snapshot, World, rebuilt_moves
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
        self._jobs: dict[int, _Job] = {}  # worker -> the job it is running for the planner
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
        for job in list(self._jobs.values()):  # their answers first: a worker's line is its job's
            job.wait()
        self._busy = True
        try:
            run = self._evaluate(world, snapshot, stone, starts, config, progress)
        except BaseException:
            self.close()
            raise
        self._busy = False
        return run

    def start_bare_motion(self, world: World, bodies: list[int], config) -> BareMotionJob:
        """Start :func:`drystack.motion.bare_motion` of ``bodies`` in a copy of ``world``
        built from its snapshot (``config``: the planner's settings) on a worker, and return
        at once; the job's :meth:`~BareMotionJob.stand` and :meth:`~BareMotionJob.all` wait
        for what they need. A copy built in the planner's own process from the same snapshot
        moves the same, bit for bit (:meth:`~drystack.physics.World.from_snapshot`)."""
        return self._start(BareMotionJob, world, (list(bodies), config))

    def start_stand(self, world: World, bodies: list[int], seconds: float) -> StandJob:
        """Start :func:`drystack.physics.rebuilt_moves` of ``bodies`` standing ``seconds`` in a
        copy of ``world`` built from its snapshot on a worker, and return at once; the job's
        :meth:`~StandJob.moves` waits for the answer. A job whose answer is not wanted (a
        commit that failed a test before) still runs to its end: the next run of candidates,
        or a job started when every worker has one, waits for it."""
        return self._start(StandJob, world, (list(bodies), seconds))

    def _start(self, kind: type[_Job], world: World, args: tuple):
        if not self._procs:
            raise DrystackError("this pool of candidate workers is closed")
        w = next((w for w in range(self.workers) if w not in self._jobs), None)
        if w is None:  # every worker has a job: the oldest's answers first
            w = next(iter(self._jobs))
            self._jobs[w].wait()
        snapshot = world.snapshot()
        stones = list(world.stone_bodies.values())
        try:
            self._post(
                w,
                stones,
                lambda keys, new: ("job", kind.name, snapshot, keys, new, world.config, *args),
            )
        except DrystackError:
            self.close()
            raise
        job = kind(self, w, snapshot)
        self._jobs[w] = job
        return job

    def _post(self, w: int, stones: list[Stone], message) -> None:
        """Send worker ``w`` ``message(keys, new)``: the keys of ``stones`` and those of them it
        has not been sent yet, which it then keeps."""
        new = [s for s in stones if _stone_key(s) not in self._known[w]]
        try:
            self._send[w].send(message([_stone_key(s) for s in stones], new))
        except OSError:
            raise DrystackError(f"candidate worker {w + 1} stopped") from None
        self._known[w].update(_stone_key(s) for s in new)

    def _receive(self, w: int) -> tuple:
        """Worker ``w``'s next answer, (status, *payload), status ``ok`` or another a job's
        part way; a worker that stopped or failed raises a DrystackError."""
        try:
            status, *payload = self._recv[w].recv()
        except (EOFError, OSError):
            raise DrystackError(f"candidate worker {w + 1} stopped") from None
        if status == "error":
            raise DrystackError(f"candidate worker {w + 1} failed: {payload[0]}")
        return status, *payload

    def _answer(self, w: int) -> tuple:
        """The next answer of worker ``w``'s job, (status, payload); the pool is closed if it
        failed (or was closed before)."""
        if not self._procs:
            raise DrystackError("this pool of candidate workers is closed")
        try:
            status, payload = self._receive(w)
        except DrystackError:
            self.close()
            raise
        if status == "ok":
            del self._jobs[w]
        return status, payload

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
            share = [starts[i] for i in chunk]
            self._post(
                w,
                stones,
                lambda keys, new: (key, snapshot, keys, new, world.config, stone.id, share, config),
            )
            busy[w] = c

        for w in range(self.workers):
            send(w)
        done = 0
        by_conn = {id(c): w for w, c in enumerate(self._recv)}
        while busy:
            for conn in wait([self._recv[w] for w in busy]):
                w = by_conn[id(conn)]
                c = busy.pop(w)
                _, *payload = self._receive(w)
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
        """Stop the workers: at once if they are in the middle of a run or of a job, else when
        they have read the stop message."""
        self._busy = self._busy or bool(self._jobs)
        self._jobs = {}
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


class _Job:
    """Work a pool's worker does for the planner while it goes on (:meth:`CandidatePool._start`):
    ``snapshot`` is the state of the world it was started from."""

    name = ""

    def __init__(self, pool: CandidatePool, worker: int, snapshot: Snapshot):
        self._pool, self._worker, self.snapshot = pool, worker, snapshot
        self._done = False

    def wait(self) -> None:
        """Until the job is done."""
        while not self._done:
            self._receive()

    def _receive(self) -> None:
        status, payload = self._pool._answer(self._worker)
        self._done = status == "ok"
        self._take(status, payload)

    def _take(self, status: str, payload) -> None:
        raise NotImplementedError


class BareMotionJob(_Job):
    """A structure's own motion being measured by a pool's worker
    (:meth:`CandidatePool.start_bare_motion`): a :class:`drystack.motion.BareMotion`."""

    name = "bare"
    _stand: dict[int, float] | None = None
    _all: list[dict[int, float]] | None = None

    def stand(self) -> dict[int, float]:
        """The stand test's motion, {body: m}, waiting for it if need be."""
        while self._stand is None:
            self._receive()
        return self._stand

    def all(self) -> list[dict[int, float]]:
        """The stand's and then each tilt's motion, waiting for them if need be."""
        self.wait()
        return self._all

    def _take(self, status: str, payload) -> None:
        if status == "stand":
            self._stand = payload
        else:
            self._stand, self._all = payload[0], payload


class StandJob(_Job):
    """Stones standing in a copy of the world on a pool's worker
    (:meth:`CandidatePool.start_stand`)."""

    name = "stand"
    _moves: dict[int, float] | None = None

    def moves(self) -> dict[int, float]:
        """How far (m) each body moved, waiting for it if need be."""
        self.wait()
        return self._moves

    def _take(self, status: str, payload) -> None:
        self._moves = payload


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
        if msg[0] == "job":
            if not _serve_job(msg, stones, answer):
                break
            continue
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


def _serve_job(msg: tuple, stones: dict[tuple, Stone], answer: Connection) -> bool:
    """A job of :meth:`CandidatePool._start`, in a world built afresh from its snapshot: a
    ``bare`` job answers ("stand", {body: m}) as soon as the stand is measured, then ("ok",
    [stand, tilts...]); a ``stand`` job ("ok", {body: m}); either ("error", message) if it
    fails. False if the planner has gone."""
    from drystack.motion import bare_motion

    _, kind, snapshot, keys, new, physics, *args = msg
    gone = []  # the planner, when an answer could not be sent

    def send(reply: tuple) -> None:
        try:
            answer.send(reply)
        except OSError:
            gone.append(True)

    try:
        for s in new:
            stones[_stone_key(s)] = s
        by_id = {k[0]: stones[k] for k in keys}
        if kind == "bare":
            bodies, config = args
            with World.from_snapshot(snapshot, by_id, physics) as world:
                out = bare_motion(world, bodies, config, lambda m: send(("stand", m)))
        else:
            bodies, seconds = args
            out = rebuilt_moves(snapshot, by_id, physics, bodies, seconds)
        reply = ("ok", out)
    except Exception as err:  # reported to the planner, which raises it
        reply = ("error", f"{type(err).__name__}: {err}")
    if not gone:
        send(reply)
    return not gone
