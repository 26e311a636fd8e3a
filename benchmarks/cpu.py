"""teleop bench cpu: each role's CPU per tick in the loopback demo, beside two floors measured in the same run.

Four phases, one after the other, each ``duration`` long (20 s; ``--quick`` 4 s):

1. the bare floor: a 1 kHz :class:`common.rtloop.RealTimeLoop` with an empty body (benchmarks.cpu_floor);
2. the zenoh floor: the same loop plus one 200-byte put and one 200-byte subscriber per tick, two processes on
   loopback with the project's config and QoS, each a client of a router as the demo's processes are
   (benchmarks.cpu_floor);
3. the relay floor: the same loop forwarding at once, per tick, what its two polled rings hold (raw/command,
   raw/state, republished on command and state with the relay's QoS), between two processes of 2., one
   putting raw states and subscribing commands: the relay's traffic (two streams in, two out) without its
   delays (benchmarks.cpu_floor ``relay``);
4. ``teleop demo paper-contact-sine`` (relay, slave, master, each a client of the demo's router, authenticated:
   the default): each role's and the router's process and per-thread
   CPU from /proc/<pid>/stat and /proc/<pid>/task/*/stat (benchmarks.proc_cpu) over the run from 1 s after
   tick 0 to 0.5 s before its end, and compute p50 / p99 per tick from the processes' telemetry ``compute_s``
   (master.parquet, slave.parquet; the ticks run on time, not those computed late under the skip
   policy), with each loop's lateness p99 and skipped ticks from its summary;
5. the same demo again with the slave half a period after the master instead of in phase with it (the default,
   common/lab/harness/processes.py DEFAULT_SLAVE_PHASE_S): each role's CPU and their sum, the loops' lateness
   p99 and skipped ticks, the relay's departure error p99, one line per phase: what the default's phase buys
   (the relay's and the router's one burst a period) and what it costs (the loops' wake-ups at one instant).

Printed as a table: CPU % of one core, its ratio to each floor (master and slave against the zenoh floor, the
relay against a bare loop and the relay floor too), compute p50 / p99, lateness p99, skipped ticks; then the
busiest threads of each role. The floors and the roles run on the same machine in the same minute, so a loaded machine moves both;
their ratio is the figure to compare across runs. A phase that ran no ticks (a void floor, a demo that did not
run) fails the benchmark instead of printing ratios of nothing.

Before and after in one run: with ``TELEOP_BASELINE_TREE=/path/to/old/checkout`` (a ``git archive`` of an earlier
commit unpacked somewhere; built in place, ``python setup.py build_ext --inplace``, for its compiled build) the
demo phase runs a second time from that tree (its own ``benchmarks.cpu.demo``, in a process whose working
directory and path are that tree), right after this tree's, against the same floors: a second table.

Then :data:`ROUNDS` rounds in all (``--quick``: one): each further round measures the floors again and runs the
demo (and the baseline's, the two in alternating order) right after them. The host's load moves the floors by
tens of percent from one minute to the next, so each round's ratios are taken against its own floors, printed
one line a round, with each figure's median over the rounds (``median`` in the JSON).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from benchmarks.cpu_tables import format_phases, format_rounds, format_table, medians

NAME = "cpu"
DESCRIPTION = ("CPU % per role (process and threads) and compute p50/p99 per tick in the loopback demo, as "
               "ratios to a bare 1 kHz loop and to the loop plus one zenoh put and subscriber per tick")
SCENARIO = "paper-contact-sine"
ROLES = ("master", "slave", "netem", "router")
ROUNDS = 3  # rounds of floors and demo (--quick: one)
HALF_PERIOD_S = 0.5e-3  # the slave's other place on the tick grid (at 1 kHz), for the phase comparison
WARMUP_S = 1.0  # CPU sampled from tick 0 + WARMUP_S ...
TAIL_S = 0.5  # ... to the run's end - TAIL_S (start-up and writing the outputs are not the loop)
ROOT = Path(__file__).resolve().parents[1]
START_WAIT_S = 60.0  # for every floor process to be set up (a loaded machine starts them slowly)
BASELINE_ENV = "TELEOP_BASELINE_TREE"
_BASELINE_CODE = "import json, sys; from benchmarks.cpu import demo; print(json.dumps(demo(float(sys.argv[1]))))"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _floor_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "benchmarks.cpu_floor", *args]


def _run_floors(argvs: list[list[str]], duration_s: float) -> list[dict]:
    """The floor processes, started together at one tick 0 once every one is set up (its ready marker)."""
    from common.transport.args import ready_marker

    ticks = str(int(round(duration_s * 1000)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    with tempfile.TemporaryDirectory(prefix="teleop-bench-cpu-start-") as tmp:
        start_file = Path(tmp) / "floors.start"
        roles = [f"floor{i}" for i in range(len(argvs))]
        procs = [subprocess.Popen(_floor_cmd(*a, "--ticks", ticks, "--start-file", str(start_file), "--role", r),
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
                 for a, r in zip(argvs, roles)]
        try:
            t_end = time.monotonic() + START_WAIT_S
            while not all(ready_marker(start_file, r).exists() for r in roles):
                gone = [p.args[3:5] for p in procs if p.poll() is not None]
                if gone or time.monotonic() > t_end:
                    raise RuntimeError(f"cpu floor {gone or argvs} not ready within {START_WAIT_S:g} s")
                time.sleep(0.02)
            t0 = time.time() + 0.5  # the sessions' links settle (each process has opened its own)
            start_file.with_suffix(".tmp").write_text(json.dumps({r: t0 for r in roles}))
            start_file.with_suffix(".tmp").replace(start_file)
            out = []
            for p in procs:
                stdout, stderr = p.communicate(timeout=duration_s + 60.0)
                if p.returncode != 0:
                    raise RuntimeError(f"cpu floor {p.args[3:5]} exited {p.returncode}: {stderr.strip()[-400:]}")
                out.append(json.loads(stdout.strip().splitlines()[-1]))
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
    return out


@contextlib.contextmanager
def _router(out: Path):
    """A ``teleop router`` on a free loopback port (open: the floors' processes are not authenticated, which
    costs nothing per message), as the demo's processes meet through one; yields its endpoint."""
    from common.lab.harness.processes import router_listening, stop_process, teleop_cmd

    hub = f"tcp/127.0.0.1:{_free_port()}"
    log = out / "floor-router.log"
    with open(log, "wb") as f:
        proc = subprocess.Popen(teleop_cmd("router", "--open", "--listen", hub), stdout=f, stderr=subprocess.STDOUT,
                                cwd=ROOT)
    try:
        if not router_listening(proc, log):
            raise RuntimeError(f"cpu: the floors' router did not start: {log.read_text(errors='replace')[-400:]}")
        yield hub
    finally:
        stop_process(proc)


def floors(duration_s: float) -> dict:
    """The floors, their processes clients of a router as the demo's are (each one link, to the router)."""
    bare = _run_floors([["bare"]], duration_s)[0]
    with tempfile.TemporaryDirectory(prefix="teleop-bench-cpu-floor-") as tmp, _router(Path(tmp)) as hub:
        via = ["--mode", "client", "--connect", hub]
        exp = f"cpu-floor-{os.getpid()}-{time.time_ns() % 10**9}"
        a, b = _run_floors([["zenoh", "--side", "a", *via, "--experiment", exp],
                            ["zenoh", "--side", "b", *via, "--experiment", exp]], duration_s)
        exp = f"cpu-floor-relay-{os.getpid()}-{time.time_ns() % 10**9}"
        relay, _ra, _rb = _run_floors(
            [["relay", *via, "--experiment", exp], ["zenoh", "--side", "a", *via, "--experiment", exp],
             ["zenoh", "--side", "b", "--through-relay", *via, "--experiment", exp]], duration_s)
    for f in (bare, a, b, relay):
        if f["ticks"] < 0.5 * duration_s * 1000:
            raise RuntimeError(f"cpu floor {f['kind']} ran {f['ticks']} ticks of {duration_s * 1000:.0f}")
    if relay["received"] < 0.5 * 2 * duration_s * 1000:
        raise RuntimeError(f"cpu floor relay forwarded {relay['received']} samples of {2 * duration_s * 1000:.0f}")
    return {"bare": bare, "zenoh": [a, b], "relay": relay,
            "bare_percent": bare["cpu"]["process_percent"],
            "zenoh_percent": 0.5 * (a["cpu"]["process_percent"] + b["cpu"]["process_percent"]),
            "relay_percent": relay["cpu"]["process_percent"]}


def _sampler(launched: dict, duration_s: float, result: dict) -> threading.Thread:
    from benchmarks.proc_cpu import snapshot, usage

    def sample() -> None:
        procs = {r: launched["procs"][r].pid for r in ROLES if r in launched["procs"]}
        t0 = launched["start_at"] + WARMUP_S  # the slave starts a phase later: well inside the warm-up
        t1 = launched["start_at"] + duration_s - TAIL_S
        time.sleep(max(0.0, t0 - time.time()))
        first = {}
        for role, pid in procs.items():
            try:
                first[role] = snapshot(pid)
            except OSError:
                result.setdefault("errors", []).append(f"{role}: gone before the first sample")
        time.sleep(max(0.0, t1 - time.time()))
        for role, a in first.items():
            try:
                result[role] = usage(a, snapshot(a.pid))
            except OSError:
                result.setdefault("errors", []).append(f"{role}: gone before the last sample")

    th = threading.Thread(target=sample, name="cpu-sampler", daemon=True)
    return th


def _compute(path: Path) -> dict:
    from common.timeseries import read_series

    series, _md = read_series(path)
    c = np.asarray(series["compute_s"], dtype=float)
    live = np.asarray(series["skipped"], dtype=float) == 0.0  # a skipped tick's row holds the last one's figure
    c = c[live & np.isfinite(c)]
    if c.size == 0:
        raise RuntimeError(f"{path.name}: no compute_s recorded")
    return {"compute_p50_s": float(np.percentile(c, 50)), "compute_p99_s": float(np.percentile(c, 99)),
            "rows": int(c.size)}


def demo(duration_s: float, slave_phase_s: float | None = None) -> dict:
    """The demo's roles (``slave_phase_s``: the slave's place on the tick grid, the demo's default if None)."""
    from common.lab.harness.demo_run import run_demo
    from common.lab.harness.processes import DEFAULT_SLAVE_PHASE_S

    cpu: dict = {}
    threads: list[threading.Thread] = []

    def during(launched: dict) -> None:
        th = _sampler(launched, duration_s, cpu)
        th.start()
        threads.append(th)

    with tempfile.TemporaryDirectory(prefix="teleop-bench-cpu-") as tmp:
        out = Path(tmp)
        s = run_demo(SCENARIO, duration=duration_s, out=out, compare_sim=False, during=during,
                     slave_phase_s=DEFAULT_SLAVE_PHASE_S if slave_phase_s is None else slave_phase_s)
        for th in threads:
            th.join(timeout=10.0)
        roles = {}
        for role in ROLES:
            if role not in cpu:
                why = "; ".join(cpu.get("errors", [])) or "none taken"
                raise RuntimeError(f"cpu: no CPU sample of the {role} ({why})")
            r: dict = {"cpu_percent": cpu[role]["process_percent"], "threads": cpu[role]["threads"]}
            if role in ("master", "slave"):
                t = s["processes"][role]
                r.update(_compute(out / f"{role}.parquet"))
                r.update(lateness_p99_s=t["lateness_p99_s"], skipped=t["skipped"], ticks=t["ticks"])
            roles[role] = r
    return {"exit_codes": s.get("exit_codes"), "roles": roles,
            "relay_departure_error_p99_s": s.get("relay_delay_error_p99_s")}


def phase_summary(dm: dict) -> dict:
    """One demo's figures for the phase comparison: each role's CPU and their sum, the loops' lateness and skips."""
    r = dm["roles"]
    out: dict = {f"{'relay' if k == 'netem' else k}_percent": r[k]["cpu_percent"] for k in ROLES}
    out["sum_percent"] = sum(r[k]["cpu_percent"] for k in ROLES)
    for k in ("master", "slave"):
        out[f"{k}_lateness_p99_s"], out[f"{k}_skipped"] = r[k]["lateness_p99_s"], r[k]["skipped"]
    out["relay_departure_error_p99_s"] = dm.get("relay_departure_error_p99_s")
    return out


def baseline_demo(tree: Path, duration_s: float) -> dict:
    """:func:`demo` as the tree at ``tree`` runs it (its own code, build and defaults)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    r = subprocess.run([sys.executable, "-c", _BASELINE_CODE, repr(duration_s)], cwd=tree, env=env,
                       capture_output=True, text=True, timeout=duration_s + 300.0)
    if r.returncode != 0 or not r.stdout.strip():
        raise RuntimeError(f"cpu: the baseline tree {tree}'s demo failed ({r.returncode}): {r.stderr.strip()[-600:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def round_figures(fl: dict, dm: dict) -> dict:
    """One round's ratios: each role's CPU over the zenoh floor of the same round (the relay's over the relay
    floor), the loops' lateness p99 and skipped ticks beside the floors'."""
    zen, rel = fl["zenoh_percent"], fl["relay_percent"]
    r = dm["roles"]
    out = {"floor_put_subscribe_percent": zen, "floor_relay_percent": rel,
           "floor_lateness_p99_s": max(z["lateness_p99_s"] for z in fl["zenoh"]),
           "floor_skipped": max(z["skipped"] for z in fl["zenoh"])}
    for role in ("master", "slave"):
        out[f"{role}_percent"] = r[role]["cpu_percent"]
        out[f"{role}_ratio"] = r[role]["cpu_percent"] / zen
        out[f"{role}_lateness_p99_s"] = r[role]["lateness_p99_s"]
        out[f"{role}_skipped"] = r[role]["skipped"]
    out["relay_percent"] = r["netem"]["cpu_percent"]
    out["relay_ratio_to_relay_floor"] = r["netem"]["cpu_percent"] / rel
    return out


def run(quick: bool = False) -> dict:
    duration = 4.0 if quick else 20.0
    fl = floors(duration)
    dm = demo(duration)
    print(format_table(fl, dm), flush=True)
    half = demo(duration, slave_phase_s=HALF_PERIOD_S)  # the other side of the default's trade
    phases = {"in_phase": phase_summary(dm), "half_period": phase_summary(half)}
    print("\n" + format_phases(phases), flush=True)
    base_tree = os.environ.get(BASELINE_ENV)
    base = baseline_demo(Path(base_tree), duration) if base_tree else None
    if base is not None:
        print(f"\nthe baseline tree {base_tree}, against the same floors:", flush=True)
        print(format_table(fl, base), flush=True)
    # More rounds (floors, then the demo, and the baseline's, in alternating order): the host's load moves the
    # floors by tens of percent from one minute to the next, so one round's ratio is one sample of it.
    rounds, base_rounds = [round_figures(fl, dm)], ([round_figures(fl, base)] if base is not None else [])
    for i in range(1, 1 if quick else ROUNDS):
        fl_i = floors(duration)
        order = ("this", "base") if i % 2 == 0 else ("base", "this")
        for which in order:
            if which == "this":
                rounds.append(round_figures(fl_i, demo(duration)))
            elif base_tree:
                base_rounds.append(round_figures(fl_i, baseline_demo(Path(base_tree), duration)))
    print("\n" + format_rounds(rounds, "this tree"), flush=True)
    if base_rounds:
        print("\n" + format_rounds(base_rounds, f"the baseline tree {base_tree}"), flush=True)
    zen, bare = fl["zenoh_percent"], fl["bare_percent"]
    out: dict = {"duration_s": duration, "floor_bare_percent": bare, "floor_put_subscribe_percent": zen,
                 "floor_relay_percent": fl["relay_percent"],
                 "floor_bare_lateness_p99_s": fl["bare"]["lateness_p99_s"],
                 "floor_put_subscribe_lateness_p99_s": max(z["lateness_p99_s"] for z in fl["zenoh"]),
                 "exit_codes": dm["exit_codes"], "phases": phases, "rounds": rounds,
                 "median": medians(rounds)}
    for role, r in dm["roles"].items():
        o = {k: v for k, v in r.items() if k != "threads"}
        o["ratio_to_bare"] = r["cpu_percent"] / bare
        o["ratio_to_put_subscribe"] = r["cpu_percent"] / zen
        if role == "netem":
            o["ratio_to_relay_floor"] = r["cpu_percent"] / fl["relay_percent"]
        o["threads"] = r["threads"]
        out["relay" if role == "netem" else role] = o
    if base is not None:
        out["baseline"] = {"tree": base_tree, "exit_codes": base.get("exit_codes"), "rounds": base_rounds,
                           "median": medians(base_rounds)}
        for role, r in base["roles"].items():
            o = {k: v for k, v in r.items() if k != "threads"}
            o["ratio_to_put_subscribe"] = r["cpu_percent"] / zen
            out["baseline"]["relay" if role == "netem" else role] = o
    return out
