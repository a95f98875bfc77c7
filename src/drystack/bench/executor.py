"""Where an experiment's independent jobs run: in this process, in a pool of local processes, or
on a Ray cluster (``pip install 'drystack[ray]'``).

Every job carries its own seed, so its result does not depend on where or in which order it
runs: the same jobs give the same results on every executor.
"""

from __future__ import annotations

import multiprocessing
import pickle
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

from drystack.errors import DrystackError

EXECUTORS = ("local", "ray")


@dataclass(frozen=True)
class Executor:
    """``kind`` is ``local`` (``workers`` processes; 1: this process) or ``ray`` (a running
    cluster at ``address``, else a Ray instance started here with ``workers`` CPUs)."""

    kind: str = "local"
    workers: int = 1
    address: str | None = None

    def __post_init__(self):
        if self.kind not in EXECUTORS:
            raise DrystackError(
                f"unknown executor '{self.kind}' (choose from {', '.join(EXECUTORS)})"
            )
        if self.address is not None and self.kind != "ray":
            raise DrystackError("--address needs --executor ray")

    def map(
        self,
        fn: Callable[[Any], Any],
        jobs: Sequence[Any],
        on_result: Callable[[Any], None] | None = None,
    ) -> list[Any]:
        """``fn`` of every job, in the order of ``jobs``; ``on_result`` as each finishes."""
        if self.kind == "ray":
            return _ray_map(fn, jobs, on_result, self.workers, self.address)
        results: dict[int, Any] = {}
        if self.workers <= 1 or len(jobs) <= 1:
            for k, job in enumerate(jobs):
                results[k] = fn(job)
                if on_result is not None:
                    on_result(results[k])
        else:
            pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn")
            )
            try:
                futures = {pool.submit(fn, job): k for k, job in enumerate(jobs)}
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    if on_result is not None:
                        on_result(results[futures[fut]])
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
        return [results[k] for k in range(len(jobs))]


def _unpickled_call(fn, payload: bytes):
    return fn(pickle.loads(payload))


def _ray_map(fn, jobs, on_result, workers: int, address: str | None) -> list[Any]:
    try:
        import ray
    except ImportError:
        raise DrystackError(
            "--executor ray needs Ray: pip install 'drystack[ray]' (or pip install ray)"
        ) from None
    started = False
    if not ray.is_initialized():
        kwargs = {"include_dashboard": False, "log_to_driver": False}
        if address is None:
            kwargs["num_cpus"] = max(1, workers)
        try:
            ray.init(address=address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise DrystackError(
                f"cannot start or reach Ray at {address or 'this machine'}: {e}"
            ) from None
        started = True
    try:
        remote = ray.remote(_unpickled_call)
        # Jobs travel pickled: Ray hands numpy arrays to tasks read-only, and SciPy's and
        # trimesh's compiled code refuses those.
        refs = {remote.remote(fn, pickle.dumps(job)): k for k, job in enumerate(jobs)}
        results: dict[int, Any] = {}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            k = refs[done[0]]
            results[k] = ray.get(done[0])
            if on_result is not None:
                on_result(results[k])
        return [results[k] for k in range(len(jobs))]
    finally:
        if started:
            ray.shutdown()
