"""One sweep run, as a worker process executes it: ``simulate(scenario)`` and its outcome as plain data.

This is the only code that runs in the workers (process pool or Dask). It imports the simulator and
nothing that opens threads or sessions (no zenoh, no rerun, no matplotlib). An exception of the
simulation becomes an outcome with status "error" and its message, so one failing point never
aborts the study; the outcome of a given scenario does not depend on the process, the host or the
order of the runs (the simulator is deterministic and keeps no state between runs).

A local pool's workers also run :func:`watch_parent`, a daemon thread that ends the worker when the
sweep process is gone: a ``ProcessPoolExecutor`` worker would otherwise wait for ever after its
parent is killed (each worker holds the write end of its own task queue, so it never sees EOF).
"""

from __future__ import annotations

import os
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.params import Scenario


@dataclass(frozen=True)
class Task:
    index: int
    run_id: str
    scenario: Scenario
    keep_series: bool


@dataclass(frozen=True)
class Outcome:
    index: int
    run_id: str
    status: str  # "ok", "void" (no metrics window: common.verdict) or "error"
    error: str | None
    metrics: dict[str, Any] | None  # Metrics.to_dict()
    link: dict[str, int] | None  # SimResult.link_stats
    wall_time_s: float  # simulate()'s own figure when ok, else the time until the error
    worker: str  # host:pid
    series: dict[str, np.ndarray] | None  # only when the task asked for it
    warnings: tuple[str, ...] = ()  # the verdict's (common.verdict.assess, as teleop sim's summary)
    trips: int = 0  # trips and torque offs of the slave's supervision (common.supervision_warnings)


def run_task(task: Task) -> Outcome:
    from common.lockstep import simulate
    from common.supervision_warnings import trip_count
    from common.verdict import assess

    worker = f"{socket.gethostname()}:{os.getpid()}"
    t0 = time.perf_counter()
    try:
        r = simulate(task.scenario)
    except Exception as e:  # noqa: BLE001 - any failure of a point is that point's result
        return Outcome(task.index, task.run_id, "error", f"{type(e).__name__}: {e}", None, None,
                       time.perf_counter() - t0, worker, None)
    sc = task.scenario
    verdict = assess(r.metrics, sc.to_dict(), {"slave": {"supervisor": r.slave}}, {"slave": r.series}, sc.run.period_s)
    return Outcome(task.index, task.run_id, "void" if verdict.void else "ok", None, r.metrics.to_dict(),
                   dict(r.link_stats), r.wall_time_s, worker, r.series if task.keep_series else None,
                   verdict.warnings, trip_count(r.slave))


def warm_up(_: int = 0) -> str:
    """Imports the simulator (so that timing excludes a worker's start-up); returns host:pid."""
    import common.lockstep  # noqa: F401

    return f"{socket.gethostname()}:{os.getpid()}"


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    try:  # killed but not yet reaped by its own parent: a zombie still answers kill(pid, 0)
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (OSError, IndexError):
        return False


def watch_parent(pid: int, interval_s: float = 0.5) -> None:
    """Pool initializer: exit this worker within ``interval_s`` of process ``pid`` ending."""

    def loop() -> None:
        while not _gone(pid):
            time.sleep(interval_s)
        os._exit(0)

    threading.Thread(target=loop, name="teleop-sweep-watch-parent", daemon=True).start()
