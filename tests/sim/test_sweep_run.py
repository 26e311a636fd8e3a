"""teleop sweep on the local process pool: the table against direct simulation, errors as rows, series kept,
a kill part-way and --resume, a dead worker, the progress display."""

import io
import time

import pyarrow.parquet as pq
import pytest

from common.lab.lockstep import simulate
from common.lab.sweep.executors import LocalPool, Lost
from common.lab.sweep.expand import expand
from common.lab.sweep.keep import parse_keep
from common.lab.sweep.progress import Progress
from common.lab.sweep.runner import run_sweep
from common.lab.sweep.load import load_sweep, spec_from_dict
from common.lab.sweep.spec import SweepError
from common.lab.sweep.table import read_table
from common.lab.sweep.worker import Task, run_task
from common.timeseries import read_series
from sweep_util import bits, comparable, pid_alive, teleop, teleop_popen, write

SMALL = {"scenario": "paper-contact-sine-variable", "set": ["run.duration_s=1.5"],
         "sweep": {"smc.enabled": [True, False], "delay.forward.base_s": [0.05, 0.1], "repeat": {"count": 2}}}


def quiet_run(plan, out, jobs, **kw):
    pool = LocalPool(jobs)
    try:
        return run_sweep(plan, out, pool, out=io.StringIO(), err=io.StringIO(), tty=False, **kw)
    finally:
        pool.close()


def test_pool_table_is_bit_identical_to_direct_simulation(tmp_path):
    plan = expand(spec_from_dict(SMALL))
    keep = parse_keep(["1", "smc.enabled=false,delay.forward.base_s=0.1"])
    s = quiet_run(plan, tmp_path / "two", 2, keep=keep)
    assert (s.ok, s.errors, s.lost, s.skipped) == (8, 0, [], 0)
    table = pq.read_table(tmp_path / "two" / "results.parquet")
    rows = table.to_pylist()
    assert [r["run_index"] for r in rows] == list(range(8))
    assert len({r["worker"] for r in rows}) == 2  # both workers ran some
    for p, row in zip(plan.points, rows):
        direct = simulate(p.scenario)
        assert row["run_id"] == p.run_id and row["status"] == "ok" and row["error"] is None
        assert row["smc"] is p.scenario.smc.enabled and row["repeat"] == p.repeat
        assert row["delay.forward.base_s"] == p.scenario.delay.forward.base_s
        assert row["delay.backward.seed"] == p.scenario.delay.backward.seed
        for k, v in direct.metrics.to_dict().items():
            assert bits(row[k]) == bits(v), k
        for k, v in direct.link_stats.items():
            assert row[f"link_stats.{k}"] == v
        kept = p.index < 1 or (not p.scenario.smc.enabled and p.scenario.delay.forward.base_s == 0.1)
        assert (row["series"] is not None) == kept
        if kept:
            series, md = read_series(tmp_path / "two" / row["series"])
            assert md["summary"]["run_id"] == p.run_id and md["scenario"]["delay"]["forward"]["base_s"] == \
                p.scenario.delay.forward.base_s
            for c, v in direct.series.items():
                assert series[c].tobytes() == v.tobytes(), c
    # one worker, another directory: the same table but for where and how fast each run went
    quiet_run(plan, tmp_path / "one", 1, keep=keep)
    assert comparable(read_table(tmp_path / "one")) == comparable(table)


def test_outcome_does_not_depend_on_the_order_of_runs_in_a_process():
    plan = expand(spec_from_dict(SMALL))
    pts = plan.points[:4]
    forward = [run_task(Task(p.index, p.run_id, p.scenario, False)) for p in pts]
    backward = [run_task(Task(p.index, p.run_id, p.scenario, False)) for p in reversed(pts)][::-1]
    assert [bits(list(o.metrics.values())) for o in forward] == [bits(list(o.metrics.values())) for o in backward]


def test_a_failing_point_is_a_row_and_the_study_goes_on(tmp_path):
    good = tmp_path / "ref.csv"
    good.write_text("time_s,position_m\n0,0\n1,0.002\n2,0\n")
    f = write(tmp_path / "csv.toml", f"""
        scenario = "paper-contact-sine"
        set = ["run.duration_s=1.5", "reference.kind=\\"csv\\""]
        [sweep]
        "reference.csv_path" = ["{good}", "{tmp_path / 'missing.csv'}"]
        "smc.enabled" = [true, false]
        """)
    r = teleop("sweep", f, "--out", tmp_path / "out", "--jobs", "2")
    assert r.returncode == 0, r.stderr
    assert "4 runs (2 x 2)" in r.stdout and "2 ok (" in r.stdout and ", 2 errors" in r.stdout, r.stdout
    rows = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert [r["status"] for r in rows] == ["ok", "ok", "error", "error"]
    assert all(r["model_following_error_max_m"] > 0 for r in rows[:2])
    for row in rows[2:]:
        assert "ScenarioError: reference.csv_path: cannot read" in row["error"] and "missing.csv" in row["error"]
        assert row["model_following_error_max_m"] is None and row["link_stats.forward_sent"] is None


def test_kill_part_way_then_resume_runs_only_the_missing(tmp_path):
    f = write(tmp_path / "k.toml", """
        scenario = "paper-contact-sine"
        set = ["run.duration_s=2.0"]
        [sweep]
        "smc.enabled" = [true, false]
        "environment.stiffness_n_per_m" = { log = [1e3, 1e5], num = 5 }
        [[sweep.zip]]
        "delay.forward.base_s" = { lin = [0.0, 0.4], num = 6 }
        "delay.backward.base_s" = { lin = [0.0, 0.4], num = 6 }
        """)
    total, out = 60, tmp_path / "out"
    proc = teleop_popen("sweep", f, "--out", out, "--jobs", "2")
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:  # wait for rows to appear, then kill part-way
            parts = out / "parts"
            if parts.is_dir() and len(list(parts.glob("*.parquet"))) >= 6:
                break
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.01)
        else:
            pytest.fail("no rows appeared within 120 s")
        proc.kill()
    finally:
        proc.kill()
        proc.wait()
    before = read_table(out)
    assert 6 <= before.num_rows < total, f"the kill came after {before.num_rows} of {total} runs"
    workers = {int(w.rsplit(":", 1)[1]) for w in before.column("worker").to_pylist()}
    deadline = time.monotonic() + 20
    while any(pid_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(pid_alive(w) for w in workers), "pool workers outlived the killed sweep"

    refused = teleop("sweep", f, "--out", out)
    assert refused.returncode == 2 and "pass --resume" in refused.stderr, refused

    r = teleop("sweep", f, "--out", out, "--resume", "--jobs", "2")
    # every run has its row; the SMC runs into the stiffest walls are void: exit code 3 if this part ran one
    ran_now = set(read_table(out).column("run_id").to_pylist()) - set(before.column("run_id").to_pylist())
    void_now = [row for row in read_table(out).to_pylist() if row["run_id"] in ran_now and row["void"]]
    assert r.returncode == (3 if void_now else 0), r.stderr
    todo = total - before.num_rows
    assert f"{before.num_rows} already in the table, {todo} to run" in r.stdout, r.stdout
    assert f"done: {todo} runs" in r.stdout and f"{before.num_rows} were already done" in r.stdout, r.stdout
    after = read_table(out)
    assert after.num_rows == total and len(set(after.column("run_id").to_pylist())) == total
    assert not list((out / "parts").glob("*.parquet"))  # compacted into results.parquet
    old = {row["run_id"]: row for row in before.to_pylist()}
    for row in after.to_pylist():  # the rows written before the kill were kept, not run again
        if row["run_id"] in old:
            assert bits(list(row.values())) == bits(list(old[row["run_id"]].values()))
    quiet_run(expand(load_sweep(f)), tmp_path / "ref", 2)
    assert comparable(after) == comparable(read_table(tmp_path / "ref"))


def test_resume_refuses_a_directory_of_another_sweep(tmp_path):
    quiet_run(expand(spec_from_dict(SMALL)), tmp_path / "d", 1)
    other = {**SMALL, "sweep": {**SMALL["sweep"], "delay.forward.base_s": [0.05, 0.07]}}
    with pytest.raises(SweepError, match="4 of its runs are not in this sweep"):
        quiet_run(expand(spec_from_dict(other)), tmp_path / "d", 1, resume=True)
    with pytest.raises(SweepError, match=r"the table there has other columns \(delay.backward.seed, "):
        quiet_run(expand(spec_from_dict({**SMALL, "sweep": {"smc.enabled": [True]}})), tmp_path / "d", 1, resume=True)


def test_local_pool_goes_on_after_a_worker_dies():
    pool = LocalPool(2)
    tasks = [f"{i} * 7" for i in range(12)]
    tasks[2] = "__import__('os')._exit(3)"
    try:
        got = dict(pool.run(eval, tasks))
    finally:
        pool.close()
    assert isinstance(got[tasks[2]], Lost)
    lost = [t for t, v in got.items() if isinstance(v, Lost)]
    assert len(got) == 12 and len(lost) <= 4, lost  # at most the window in flight at the crash
    for t, v in got.items():
        assert isinstance(v, Lost) or v == eval(t)


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_progress_bar_on_a_terminal_and_lines_otherwise():
    clock, tty = FakeClock(), io.StringIO()
    p = Progress(10, tty, tty=True, clock=clock)
    for i in range(4):
        clock.t += 0.5
        p.advance("ok" if i else "error")
    text = tty.getvalue()
    assert text.startswith("\r[") and "4/10 runs (40%), 2.00 runs/s, ETA 3 s, 1 errors" in text, text
    assert "\n" not in text
    clock, plain = FakeClock(), io.StringIO()
    p = Progress(20, plain, tty=False, clock=clock)
    for _ in range(20):
        clock.t += 0.25
        p.advance("ok")
    lines = plain.getvalue().splitlines()
    assert len(lines) == 10 and lines[-1] == "sweep: 20/20 runs (100%), 4.00 runs/s, ETA 0 s", lines
    assert "\r" not in plain.getvalue()


def test_base_install_needs_no_dask(monkeypatch):
    import subprocess
    import sys

    code = ("import sys, common.lab.commands.sweep, common.lab.sweep.runner, common.lab.sweep.executors, common.lab.sweep.plot; "
            "assert not [m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')]")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    from common.lab.sweep.executors import DaskCluster

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if the extra were not installed
    with pytest.raises(SweepError, match=r"--scheduler needs Dask distributed: pip install 'teleop-mfc\[cluster\]'"):
        DaskCluster("tcp://127.0.0.1:1")
