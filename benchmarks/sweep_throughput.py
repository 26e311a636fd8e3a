"""teleop sweep throughput: runs per second with 1 worker and with the local pool on every core, side by side.

The same small study (paper-contact-sine, 10 s at 1 kHz per run, SMC on and off over 24 delays
0-350 ms: 48 runs, a few seconds a sweep with one worker in the compiled build; --quick: 16) runs through the real path (``run_sweep``: local process pool, a
Parquet row written per run) with 1 worker and with os.cpu_count() workers, alternately,
``repeats`` times each. Throughput = runs / (first submission to the last row written); the
workers' start is timed separately (``startup_s``). ``speedup`` is the median over the repeats of
(pool runs/s / the 1-worker runs/s measured just before it), which follows a load that comes and
goes better than the ratio of the two medians (also printed). Target: the pool on both
cores at least 1.7 times one worker. The 1-minute load average before and after says whether
other jobs shared the machine, and so does ``run_wall_time_s_median``, simulate()'s own time per
run: when it is longer with the pool than with one worker, the workers did not each have a core
(another busy process took one).
"""

from __future__ import annotations

import io
import os
import statistics
import tempfile
from pathlib import Path

NAME = "sweep_throughput"
DESCRIPTION = "teleop sweep runs/s: 1 worker vs the local pool on every core (target >= 1.7x on two cores)"
TARGET_SPEEDUP = 1.7


def _plan(runs: int):
    from common.lab.sweep.expand import expand
    from common.lab.sweep.load import spec_from_dict

    per_smc = runs // 2
    step = 0.35 / (per_smc - 1)
    data = {"name": "sweep-throughput", "scenario": "paper-contact-sine", "set": ["run.duration_s=10.0"],
            "sweep": {"smc.enabled": [True, False],
                      "zip": [{"delay.forward.base_s": {"lin": [0.0, step * (per_smc - 1)], "num": per_smc},
                               "delay.backward.base_s": {"lin": [0.0, step * (per_smc - 1)], "num": per_smc}}]}}
    return expand(spec_from_dict(data))


def _once(plan, cal, jobs: int) -> dict:
    from common.lab.sweep.executors import LocalPool
    from common.lab.sweep.runner import run_sweep
    from common.lab.sweep.table import read_table

    pool = LocalPool(jobs)
    try:
        with tempfile.TemporaryDirectory(prefix="teleop-sweep-bench-") as d:
            s = run_sweep(plan, Path(d), pool, out=io.StringIO(), err=io.StringIO(), tty=False, cal=cal)
            per_run = statistics.median(read_table(Path(d)).column("wall_time_s").to_pylist())
    finally:
        pool.close()
    if s.ok != len(plan.points):
        raise RuntimeError(f"sweep benchmark: {s.ok} of {len(plan.points)} runs ok ({s.first_errors or s.lost})")
    return {"runs_per_s": s.ok / s.elapsed_s, "elapsed_s": s.elapsed_s, "startup_s": s.startup_s,
            "run_wall_time_s": per_run}


def run(quick: bool = False) -> dict:
    from common.lab.sweep.runner import calibrate

    runs, repeats = (16, 2) if quick else (48, 3)
    cores = os.cpu_count() or 1
    plan = _plan(runs)
    cal = calibrate(plan)
    load_before = os.getloadavg()[0]
    one, pool = [], []
    for _ in range(repeats):
        one.append(_once(plan, cal, 1))
        pool.append(_once(plan, cal, cores))
    load_after = os.getloadavg()[0]

    def med(xs, k):
        return statistics.median(x[k] for x in xs)

    r1, rn = med(one, "runs_per_s"), med(pool, "runs_per_s")
    pairs = [p["runs_per_s"] / o["runs_per_s"] for o, p in zip(one, pool)]  # each pool run against the 1-worker run just before it
    return {
        "runs_per_sweep": runs, "repeats": repeats, "sim_duration_s": 10.0, "cpu_count": cores,
        "workers_1": {"runs_per_s_median": r1, "elapsed_s_median": med(one, "elapsed_s"),
                      "startup_s_median": med(one, "startup_s"),
                      "run_wall_time_s_median": med(one, "run_wall_time_s"), "runs_per_s_all": [x["runs_per_s"] for x in one]},
        f"workers_{cores}": {"runs_per_s_median": rn, "elapsed_s_median": med(pool, "elapsed_s"),
                             "startup_s_median": med(pool, "startup_s"),
                             "run_wall_time_s_median": med(pool, "run_wall_time_s"), "runs_per_s_all": [x["runs_per_s"] for x in pool]},
        "speedup_of_medians": rn / r1, "speedup_pairs": pairs, "speedup": statistics.median(pairs),
        "target_speedup": TARGET_SPEEDUP if cores >= 2 else 1.0,
        "meets_target": statistics.median(pairs) >= (TARGET_SPEEDUP if cores >= 2 else 1.0),
        "loadavg_1min_before": load_before, "loadavg_1min_after": load_after,
    }
