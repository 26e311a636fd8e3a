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

NAN = float("nan")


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
    status: str  # "ok", "void" (no metrics window: common.lab.verdict) or "error"
    error: str | None
    metrics: dict[str, Any] | None  # run_metrics(): Metrics.to_dict() and the figures beside it
    link: dict[str, int] | None  # SimResult.link_stats
    wall_time_s: float  # simulate()'s own figure when ok, else the time until the error
    worker: str  # host:pid
    series: dict[str, np.ndarray] | None  # only when the task asked for it
    warnings: tuple[str, ...] = ()  # the verdict's (common.lab.verdict.assess, as teleop sim's summary)
    trips: int = 0  # trips and torque offs of the slave's supervision (common.lab.supervision_warnings)


#: the [safety] key to raise when the slave rested on that trip for a contact the experiment means (docs/safety.md)
LIMIT_OF_TRIP = {"force": "safety.force_limit_n", "current": "safety.current_monitor_a",
                 "speed": "safety.speed_limit_m_per_s", "following": "safety.following_error_window_m",
                 "setpoint_limit": "safety.setpoint_acceleration_max_m_per_s2",
                 "position": "safety.soft_max_m", "position_hard": "safety.soft_max_m"}


def _contact_s(f_env: np.ndarray, period_s: float) -> tuple[float, float]:
    """(total, longest unbroken) time with f_env > 0, s."""
    c = np.asarray(f_env, dtype=np.float64) > 0.0
    if not c.any():
        return 0.0, 0.0
    edges = np.flatnonzero(np.diff(np.r_[0, c.astype(np.int8), 0]))
    return float(c.sum() * period_s), float(np.max(edges[1::2] - edges[::2]) * period_s)


def _after_first_contact(r) -> dict[str, float]:
    """The force-feedback error over the contacts after the first one (which no model can render: the slave
    has to touch the wall before it can send one), from the end of the first contact on; the first contact's
    onset and the end of its blind span, ``first_contact_blind_end_s`` = onset + the forward delay of the command
    played then + the backward profile's least delay: before it no news of the wall can have reached the master
    and been rendered for the position the slave is at (common/sweep/wall_bounds.py)."""
    from common.lab.bilateral_metrics import force_feedback_error

    se = r.series
    t = np.asarray(se["time_s"], dtype=np.float64)
    c = np.asarray(se["f_env"], dtype=np.float64) > 0.0
    out = {"first_contact_s": NAN, "first_contact_blind_end_s": NAN, "first_contact_end_s": NAN,
           "after_first_contact.force_feedback_error_rms_n": NAN, "after_first_contact.environment_force_max_n": NAN}
    if not c.any():
        return out
    i0 = int(np.argmax(c))
    out["first_contact_s"] = float(t[i0])
    out["first_contact_blind_end_s"] = float(t[i0] + float(np.asarray(se["delay_forward"])[i0])
                                             + r.scenario.delay.backward.base_s)
    rest = np.flatnonzero(~c[i0:])
    if not rest.size:
        return out
    end = float(t[i0 + int(rest[0])])
    out["first_contact_end_s"] = end
    later = (t >= end) & c
    if later.any():
        out["after_first_contact.force_feedback_error_rms_n"] = force_feedback_error(
            t, se["f_rendered"], se["f_env"], se["delay_forward"], end)[0]
        out["after_first_contact.environment_force_max_n"] = float(np.max(np.asarray(se["f_env"])[later]))
    return out


def run_metrics(r) -> dict[str, Any]:
    """A SimResult's figures for the table: its Metrics; the slave's rests, their causes and the [safety] keys
    those trips name (``limits_to_raise``); the time in contact (total and longest, from the first command); and,
    for a bilateral run, its BilateralMetrics as ``bilateral.<key>`` and the force-feedback error after its first
    contact (:func:`_after_first_contact`)."""
    m = r.metrics.to_dict()
    rests = dict((r.slave.get("counters") or {}).get("rests") or {})
    m["slave_rests"] = int(sum(rests.values()))
    m["slave_rest_causes"] = ",".join(f"{k}:{v}" for k, v in sorted(rests.items()))
    m["limits_to_raise"] = ",".join(LIMIT_OF_TRIP[k] for k in sorted(rests) if k in LIMIT_OF_TRIP)
    t = np.asarray(r.series["time_s"], dtype=np.float64)
    after = t >= m["first_command_s"] if np.isfinite(m["first_command_s"]) else np.zeros(t.size, dtype=bool)
    m["contact_time_s"], m["contact_longest_s"] = _contact_s(r.series["f_env"][after], r.scenario.run.period_s)
    if r.bilateral is not None:
        m.update({f"bilateral.{k}": v for k, v in r.bilateral.to_dict().items()})
        m.update(_after_first_contact(r))
    return m


def run_task(task: Task) -> Outcome:
    from common.lab.lockstep import simulate
    from common.lab.supervision_warnings import trip_count
    from common.lab.verdict import assess

    worker = f"{socket.gethostname()}:{os.getpid()}"
    t0 = time.perf_counter()
    try:
        r = simulate(task.scenario)
    except Exception as e:  # noqa: BLE001 - any failure of a point is that point's result
        return Outcome(task.index, task.run_id, "error", f"{type(e).__name__}: {e}", None, None,
                       time.perf_counter() - t0, worker, None)
    sc = task.scenario
    verdict = assess(r.metrics, sc.to_dict(), {"slave": {"supervisor": r.slave}, "master": {"bilateral": r.master.get("bilateral")}},
                     {"slave": r.series}, sc.run.period_s)
    return Outcome(task.index, task.run_id, "void" if verdict.void else "ok", None, run_metrics(r),
                   dict(r.link_stats), r.wall_time_s, worker, r.series if task.keep_series else None,
                   verdict.warnings, trip_count(r.slave))


def warm_up(_: int = 0) -> str:
    """Imports the simulator (so that timing excludes a worker's start-up); returns host:pid."""
    import common.lab.lockstep  # noqa: F401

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
