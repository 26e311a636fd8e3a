"""Running a sweep: plan, estimate, execute on an executor, write each row as it completes.

    plan = expand(spec)                 every point validated before anything runs
    calibrate(plan)                     one short run here: us per tick (the estimate) and the metric
                                        and link keys (the table's columns)
    run_sweep(plan, out_dir, executor)  skips the runs already in the table (resume), runs the rest
                                        on the executor, writes each outcome as a row (and its
                                        series, if kept) at once, then compacts the table

estimated time = ticks of the runs to do * us per tick / executor workers (the calibration ran on
this machine; a cluster's workers may be faster or slower).
"""

from __future__ import annotations

import fcntl
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from common.params import apply_overrides
from common.lab.sweep.expand import Plan, Point
from common.lab.sweep.keep import KeepSeries
from common.lab.sweep.progress import Progress, fmt_duration
from common.lab.sweep.spec import SweepError, Zip, Sample
from common.lab.sweep.table import TableWriter, build_schema, read_table
from common.lab.sweep.executors import Lost
from common.lab.sweep.worker import Outcome, Task, run_metrics, run_task

SPEC_FILE = "sweep.json"
SERIES_DIR = "series"


@dataclass(frozen=True)
class Calibration:
    us_per_tick: float
    metric_types: dict[str, type]
    link_keys: list[str]


def calibrate(plan: Plan) -> Calibration:
    """Simulate up to 1 s of the first point (or of the base scenario, if that one fails)."""
    from common.lab.lockstep import simulate

    last_error = None
    for s in (plan.points[0].scenario if plan.points else plan.base, plan.base):
        short = min(s.run.duration_s, 1.0)
        try:
            s = apply_overrides(s, [f"run.duration_s={short!r}", "run.metrics_start_s=0.0"])
            r = simulate(s)
        except Exception as e:  # noqa: BLE001
            last_error = e
            continue
        return Calibration(r.wall_time_s / max(1, s.run.ticks) * 1e6,
                           {k: type(v) for k, v in run_metrics(r).items()}, list(r.link_stats))
    raise SweepError(f"the base scenario does not run: {type(last_error).__name__}: {last_error}")


def sweep_metadata(plan: Plan, cal: Calibration) -> dict[str, Any]:
    spec = plan.spec
    dims = []
    for d in spec.dimensions:
        dims.append([a.key for a in d.axes] if isinstance(d, Zip) else [r.key for r in d.ranges]
                    if isinstance(d, Sample) else [d.key])
    return {"name": spec.name, "description": spec.description, "source": spec.source, "scenario": plan.base.name,
            "runs": len(plan.points), "shape": spec.shape(), "dimensions": dims, "param_keys": spec.keys(),
            "repeat": spec.repeat is not None, "seed_keys": list(spec.repeat.seed_keys) if spec.repeat else [],
            "metric_keys": list(cal.metric_types), "link_keys": cal.link_keys, "spec": spec.to_dict()}


def make_row(point: Point, outcome: Outcome, plan: Plan, cal: Calibration, series_rel: str | None) -> dict[str, Any]:
    row: dict[str, Any] = {"run_index": point.index, "run_id": point.run_id}
    for k, v in point.params:
        row[k] = list(v) if isinstance(v, tuple) else v
    if plan.spec.repeat is not None:
        row["repeat"] = point.repeat
    row.update(scenario=plan.base.name, smc=point.scenario.smc.enabled, status=outcome.status, error=outcome.error)
    ran = outcome.status != "error"
    row.update(void=outcome.status == "void" if ran else None, warnings="\n".join(outcome.warnings) if ran else None,
               trips=outcome.trips if ran else None)
    for k in cal.metric_types:
        row[k] = outcome.metrics.get(k) if outcome.metrics else None
    for k in cal.link_keys:
        row[f"link_stats.{k}"] = outcome.link.get(k) if outcome.link else None
    row.update(wall_time_s=outcome.wall_time_s, worker=outcome.worker, series=series_rel)
    return row


@dataclass
class SweepSummary:
    planned: int
    skipped: int
    ok: int = 0  # runs with metrics (warned ones included)
    void: int = 0  # runs without a metrics window (status "void")
    warned: int = 0  # runs with metrics and at least one warning
    tripped: int = 0  # runs in which the slave's supervision tripped
    errors: int = 0
    lost: list[tuple[int, str]] = field(default_factory=list)  # (run_index, message)
    elapsed_s: float = 0.0  # from the first submission to the last row written
    startup_s: float = 0.0  # starting the executor's workers
    table: Path | None = None
    first_errors: list[str] = field(default_factory=list)
    first_void: list[tuple[str, tuple[str, ...]]] = field(default_factory=list)  # (run label, its warnings)


def _lock(out_dir: Path):
    fh = open(out_dir / ".lock", "w")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.close()
        raise SweepError(f"{out_dir}: another teleop sweep is writing there") from None
    return fh


def header(plan: Plan, cal: Calibration, todo: list[Point], workers: int, where: str) -> str:
    spec = plan.spec
    ticks = sum(p.scenario.run.ticks for p in todo)
    est = ticks * cal.us_per_tick * 1e-6 / max(1, workers)
    shape = " x ".join(str(n) for n in spec.shape())
    lines = [f"sweep {spec.name}: {len(plan.points)} runs ({shape}) of {plan.base.name}: {spec.describe()}"]
    if len(todo) < len(plan.points):
        lines.append(f"  {len(plan.points) - len(todo)} already in the table, {len(todo)} to run")
    lines.append(f"  estimated {fmt_duration(est)} on {where} ({ticks} ticks at {cal.us_per_tick:.1f} us/tick "
                 "measured on this machine)")
    return "\n".join(lines)


def _provenance(out_dir: Path, err) -> list[dict]:
    """The code each stretch of this sweep's runs ran (common/build_info.py provenance): the earlier stretches of a
    resumed sweep kept, a new one added (and said) when the code is not the one before."""
    from common.build_info import provenance

    now = provenance()
    try:
        before = json.loads((out_dir / SPEC_FILE).read_text()).get("provenance") or []
    except (OSError, ValueError, AttributeError):
        before = []
    if not isinstance(before, list):
        before = []
    if before and before[-1] != now:
        print(f"teleop sweep: WARNING: this sweep's earlier runs ran {before[-1].get('build')} code "
              f"{before[-1].get('code')}; these run {now['build']} code {now['code']} (kept in {SPEC_FILE})",
              file=err, flush=True)
        return before + [now]
    return before or [now]


def run_sweep(plan: Plan, out_dir: Path, executor, resume: bool = False, keep: KeepSeries = KeepSeries(),
              out: TextIO = sys.stdout, err: TextIO = sys.stderr, tty: bool | None = None,
              cal: Calibration | None = None) -> SweepSummary:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lock = _lock(out_dir)
    try:
        cal = cal or calibrate(plan)
        meta = sweep_metadata(plan, cal)
        schema = build_schema(meta["param_keys"], meta["repeat"], cal.metric_types, cal.link_keys, meta)
        existing = read_table(out_dir)
        if existing is not None and existing.num_rows and not resume:
            raise SweepError(f"{out_dir}: holds {existing.num_rows} runs already; pass --resume to finish that sweep, "
                             "or choose another --out")
        writer = TableWriter(out_dir, schema)
        writer.check_existing(existing)
        done = set(existing.column("run_id").to_pylist()) if existing is not None else set()
        planned = {p.run_id for p in plan.points}
        foreign = done - planned
        if foreign:
            raise SweepError(f"{out_dir}: {len(foreign)} of its runs are not in this sweep (another sweep, or this "
                             "one changed); use another --out")
        todo = [p for p in plan.points if p.run_id not in done]
        (out_dir / SPEC_FILE).write_text(json.dumps({**meta, "provenance": _provenance(out_dir, err)}, indent=2)
                                         + "\n")
        print(header(plan, cal, todo, executor.workers, executor.description), file=out, flush=True)
        summary = SweepSummary(len(plan.points), len(plan.points) - len(todo))
        if todo:
            t0 = time.perf_counter()
            executor.start()
            summary.startup_s = time.perf_counter() - t0
            _execute(plan, cal, todo, out_dir, executor, writer, keep, summary, Progress(len(todo), err, tty))
        summary.table = writer.compact()
        return summary
    finally:
        lock.close()


def _execute(plan, cal, todo, out_dir, executor, writer, keep, summary, progress) -> None:
    from common.timeseries import write_series

    by_index = {p.index: p for p in todo}
    tasks = (Task(p.index, p.run_id, p.scenario, keep.wants(p.index, p.scenario)) for p in todo)
    t0 = time.perf_counter()
    try:
        for task, res in executor.run(run_task, tasks):
            point = by_index[task.index]
            if isinstance(res, Lost):
                summary.lost.append((task.index, res.message))
                progress.advance("lost")
                continue
            series_rel = None
            if res.series is not None:
                series_rel = f"{SERIES_DIR}/{point.run_id}.parquet"
                summ = {"scenario": plan.base.name, "smc": point.scenario.smc.enabled, **(res.metrics or {}),
                        "wall_time_s": res.wall_time_s, "link": res.link, "run_id": point.run_id,
                        "sweep": plan.spec.name, "params": {k: v for k, v in point.params}}
                write_series(out_dir / series_rel, res.series, {"scenario": point.scenario.to_dict(), "summary": summ})
            writer.append(make_row(point, res, plan, cal, series_rel))
            if res.status in ("ok", "void"):
                summary.ok += res.status == "ok"
                summary.void += res.status == "void"
                summary.warned += res.status == "ok" and bool(res.warnings)
                summary.tripped += res.trips > 0
                if res.status == "void" and len(summary.first_void) < 3:
                    summary.first_void.append((f"run {point.index}: {point.label()}", res.warnings))
            else:
                summary.errors += 1
                if len(summary.first_errors) < 3:
                    summary.first_errors.append(f"run {point.index} ({point.label()}): {res.error}")
            progress.advance(res.status)
    finally:
        summary.elapsed_s = time.perf_counter() - t0
        progress.close()
