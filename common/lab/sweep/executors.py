"""Where the runs execute: a local process pool (default) or a Dask distributed cluster.

Both offer ``run(fn, tasks) -> iterator of (task, result or Lost)`` in completion order, with a
bounded number of tasks in flight (so a study of any size holds only a window of them, and a kill
loses only those). The results do not depend on the executor: ``fn`` is a pure function of its task.

LocalPool: ``concurrent.futures.ProcessPoolExecutor`` with the "forkserver" start method, its server
preloading :mod:`common.lab.sweep.worker` (so a worker starts fast, and never inherits threads or a
zenoh session from the parent, whatever the parent imported). A worker process that dies (killed,
out of memory) breaks the pool: the tasks in flight then are reported Lost (not run; ``--resume``
runs them again), a fresh pool is started, and the study goes on. Each worker ends itself soon
after the sweep process is gone (``worker.watch_parent``), so a killed sweep leaves no workers.

DaskCluster: ``distributed.Client(address)`` (the optional extra ``teleop-mfc[cluster]``); every
worker must have this package installed. Start workers with one thread each (``dask worker ADDRESS
--nthreads 1 --nworkers N``): the simulator holds the GIL, compiled or not. A task that the
cluster gives up on (a worker died too often) is reported Lost.
"""

from __future__ import annotations

import multiprocessing
import os
import re
import uuid
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator

from common.lab.sweep.spec import SweepError


@dataclass(frozen=True)
class Lost:
    """A task that did not run to an outcome because of the executor, not the task."""

    message: str


class LocalPool:
    def __init__(self, jobs: int | None = None):
        self.workers = jobs if jobs is not None else len(os.sched_getaffinity(0))
        if self.workers < 1:
            raise SweepError(f"--jobs: must be >= 1, got {jobs}")
        self.description = f"local process pool, {self.workers} worker{'s' if self.workers != 1 else ''}"
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self) -> ProcessPoolExecutor:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["common.lab.sweep.worker"])
        from common.lab.sweep.worker import watch_parent

        return ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=watch_parent,
                                   initargs=(os.getpid(),))

    def start(self) -> list[str]:
        """Start the workers and import the simulator in each; returns their host:pid."""
        from common.lab.sweep.worker import warm_up

        if self._pool is None:
            self._pool = self._new_pool()
        return sorted(set(self._pool.map(warm_up, range(self.workers))))

    def run(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        window = 2 * self.workers
        pending = iter(tasks)
        inflight: dict[Any, Any] = {}
        if self._pool is None:
            self._pool = self._new_pool()

        def fill() -> None:
            while len(inflight) < window:
                task = next(pending, None)
                if task is None:
                    return
                try:
                    fut = self._pool.submit(fn, task)
                except BrokenProcessPool:  # the pool broke after the last wait: the runs in flight are lost
                    self._pool.shutdown(wait=True, cancel_futures=True)  # there (reported below); go on afresh
                    self._pool = self._new_pool()
                    fut = self._pool.submit(fn, task)
                inflight[fut] = task

        try:
            fill()
            while inflight:
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                broken = False
                for fut in done:
                    task = inflight.pop(fut)
                    try:
                        result = fut.result()
                    except Exception as e:  # noqa: BLE001 - BrokenProcessPool, or a result that did not unpickle
                        broken = broken or isinstance(e, BrokenProcessPool)
                        result = Lost(f"{type(e).__name__}: {e}")
                    yield task, result
                if broken:
                    for task in inflight.values():
                        yield task, Lost("a worker process died while this run was in flight")
                    inflight.clear()
                    self._pool.shutdown(wait=True, cancel_futures=True)
                    self._pool = self._new_pool()
                fill()
        finally:
            for fut in inflight:
                fut.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskCluster:
    def __init__(self, address: str, connect_timeout_s: float = 10.0, workers_timeout_s: float = 30.0):
        try:
            from distributed import Client
        except ImportError:
            raise SweepError("--scheduler needs Dask distributed: pip install 'teleop-mfc[cluster]' "
                             "(or pip install -e '.[cluster]' in a clone)") from None
        if not re.fullmatch(r"([a-z]+://)?(\[[0-9a-fA-F:]+\]|[^/:\[\]]+):\d+", address):
            raise SweepError(f"--scheduler {address!r}: expected tcp://HOST:PORT (the scheduler's address)")
        try:
            self.client = Client(address, timeout=connect_timeout_s, set_as_default=False)
        except (OSError, ValueError) as e:
            raise SweepError(f"--scheduler {address}: cannot connect: {e}") from None
        try:
            self.client.wait_for_workers(1, timeout=workers_timeout_s)
        except Exception:  # noqa: BLE001 - distributed raises its own TimeoutError
            self.client.close()
            raise SweepError(f"--scheduler {address}: no worker joined within {workers_timeout_s:g} s") from None
        self.address = address
        self.workers = sum(self.client.nthreads().values())
        self.description = f"Dask cluster at {address}, {len(self.client.nthreads())} workers, {self.workers} threads"

    def start(self) -> list[str]:
        from common.lab.sweep.worker import warm_up

        return sorted(set(self.client.run(warm_up).values()))

    def run(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        from distributed import as_completed

        window = max(4 * self.workers, 16)
        pending = iter(tasks)
        inflight: dict[str, tuple[Any, Any]] = {}  # future key -> (task, future)
        ac = as_completed(loop=self.client.loop)
        tag = uuid.uuid4().hex[:12]
        counter = iter(range(1 << 62))

        def fill() -> None:
            while len(inflight) < window:
                task = next(pending, None)
                if task is None:
                    return
                fut = self.client.submit(fn, task, key=f"teleop-sweep-{tag}-{next(counter)}", pure=False)
                inflight[fut.key] = (task, fut)
                ac.add(fut)

        fill()
        try:
            for fut in ac:
                task, _ = inflight.pop(fut.key)
                try:
                    result = fut.result()
                except Exception as e:  # noqa: BLE001 - KilledWorker, CancelledError, a lost connection
                    result = Lost(f"{type(e).__name__}: {e}")
                fut.release()
                yield task, result
                fill()
        finally:
            for _, fut in inflight.values():
                fut.cancel()
            ac.clear()

    def close(self) -> None:
        self.client.close()
