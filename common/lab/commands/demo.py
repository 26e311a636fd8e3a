"""teleop demo: relay, slave and master (and optionally a router) as real processes on loopback.

It starts ``teleop netem``, ``teleop slave`` and ``teleop master`` (and ``teleop router`` with
--router) as subprocesses (no zenoh session exists in this process, so nothing is forked with one),
gives master and slave a shared start instant (--start-at; the slave's is --slave-phase-ms, 0.5 ms by default,
later) so that their tick counters line up as in the lockstep simulator, waits for the run to end, stops the
relay (SIGTERM), and prints a summary: the control metrics and the verdict of ``teleop report OUT`` (the same
common.lab.runs.load_run, common.lab.metrics and common.lab.verdict: same keys as ``teleop sim --json``), per-process loop
timing, the relay's figures and live profile switches, and the simulator's metrics on the same scenario for
comparison. Warnings go to stderr; a void run (no command played, no metrics) exits with code 3. It prints
the relay's endpoint at the start, for ``teleop netem set``.

Security (docs/security.md): by default the run is authenticated. A ``teleop router`` is started on a free
loopback port, authenticating every session by user/password (the per-user store of common.credentials, made
at first use) and enforcing the ACL for the run's experiment; relay, slave, master and viewer are its clients,
each as its own identity. ``--open`` runs them unauthenticated (every process gets --open and warns).

Topology: in open mode without --router the three are peers in an explicit full mesh on free loopback ports
(the relay listens on one, the slave on another and connects to the relay, the master connects to both).
With a router (always in the default mode) every process is a client of the router. With --direct there is
no relay: master and slave publish straight to the delivered keys (the router's ACL then allows that wiring).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common.scenario_args import add_scenario_arguments
from common.lab.verdict import EXIT_VOID, void_message

HELP = "run master, slave and relay as real-time processes on loopback and print the run's metrics"
EXAMPLE = "teleop demo paper-contact-sine --duration 10 --json"

# The slave's ticks half a period after the master's. The relay's departures follow the senders' ticks (a
# constant delay puts a packet's departure on its sender's tick), so with both loops in phase all three FIFO
# threads wake at the same instant on two cores and one waits, which shows in the relay's departure error; half
# a period apart they do not, and the control errors are the same (``teleop bench realtime_timing``).
DEFAULT_SLAVE_PHASE_S = 0.5e-3  # at 1 kHz the slave's place on the tick grid (common/transport/args.py ROLE_PHASE)

BILATERAL_STARTUP_S = 2.0  # added to the startup of a bilateral run (its processes calibrate first)
START_FILE = "start.json"  # the loops' tick-0 instants, written once every process is set up (--start-file)
READY_TIMEOUT_S = 120.0  # the longest the demo waits for its processes to be set up before it starts them anyway
READY_MARGIN_S = 1.0  # tick 0 at least this long after the last process said it was ready (to see the file)
# the bilateral metrics compared with the simulator's (ratio demo / sim)
BILATERAL_RATIO_KEYS = ("force_feedback_error_rms_n", "force_feedback_error_max_n", "environment_force_max_n",
                        "stiffness_estimate_n_per_m", "damping_estimate_n_s_per_m", "wall_position_estimate_m",
                        "estimate_converged_s", "master_penetration_max_m")

METRIC_KEYS = ("model_following_error_max_m", "model_following_error_rms_m", "tracking_error_max_m",
               "tracking_error_rms_m", "contact_force_max_n", "duration_s", "ticks")


def configure(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    for a in p._actions:  # the positional scenario is optional here
        if a.dest == "scenario":
            a.nargs, a.default = "?", "paper-contact-sine"
    p.add_argument("--duration", type=float, metavar="S", help="run length in s (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--router", action="store_true",
                   help="also start a router; all processes are its clients (always so unless --open)")
    p.add_argument("--open", action="store_true",
                   help="open mode: no authentication and no access control (any local user can command, release and "
                        "arm); prints a warning. Default: authenticated, through a router that enforces the ACL")
    p.add_argument("--direct", action="store_true", help="no relay: master and slave wired directly (no added delay)")
    p.add_argument("--out", type=Path, metavar="DIR", help="keep the processes' series and JSON here")
    p.add_argument("--startup", type=float, default=2.5, metavar="S",
                   help="time given to the processes to start and connect before tick 0 (default 2.5)")
    p.add_argument("--experiment", default=None, help="experiment id (default: a fresh one)")
    p.add_argument("--slave-phase-ms", type=float, default=DEFAULT_SLAVE_PHASE_S * 1e3, metavar="MS",
                   help="slave ticks this long after the master's (default 0.5: half a period, so that the two loops and "
                        "the relay's departures, which follow the senders' ticks, do not all wake at the same instant "
                        "on two cores)")
    p.add_argument("--viz", choices=("spawn", "web", "none"), default=None,
                   help="show the run live in rerun: spawn = a local viewer, web = the web viewer on 127.0.0.1, "
                        "none = no viewer; with --out the run is also saved as OUT/demo.rrd by a teleop viz process "
                        "(default: spawn if a display and the viewer exist, else none)")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stall_events(out: Path, s) -> tuple:
    """The run's own stalls as the simulator's faults: each gap in a process's recorded ticks that its next
    row's ``skipped`` counts (the slave's, and a device master's: they do not compute the ticks they missed)
    becomes a ``slave_stall`` / ``master_stall`` over those ticks, and so does a late start (ticks before the
    first row, which its ``skipped`` counts), so that the simulator is compared on the run that happened (a
    single missed tick moves the force-feedback error measurably)."""
    import numpy as np

    from common.params.faults import FaultEvent
    from common.timeseries import read_series

    T, events = s.run.period_s, []
    roles = ("slave", "master") if s.master.kind == "device" else ("slave",)
    for role in roles:
        try:
            series, _md = read_series(out / f"{role}.parquet")
        except Exception:
            continue
        k = np.asarray(series["tick"], dtype=np.float64)
        sk = np.asarray(series["skipped"], dtype=np.float64) if "skipped" in series else None
        if k.size and k[0] > 0 and sk is not None and abs(sk[0] - k[0]) <= 0.5:  # a late start: ticks 0..k0-1
            events.append(FaultEvent(kind=f"{role}_stall", start_s=0.0, duration_s=int(k[0]) * T))
        for i in np.flatnonzero(np.diff(k) > 1):
            n = int(k[i + 1] - k[i] - 1)
            if sk is not None and abs(sk[i + 1] - n) > 0.5:
                continue  # lost telemetry, not a stall
            events.append(FaultEvent(kind=f"{role}_stall", start_s=(k[i] + 1) * T, duration_s=n * T))
    return tuple(events)


def _replay_link(out: Path, s_sim, summary: dict):
    """The simulator's scenario with the link this run had, and summary["sim_link"] saying which: as its
    receivers recorded their arrivals (netem.replay.received_link: the relay's lateness and the way from the
    relay to the receiver both in it), else as the relay's record has it (netem.replay.replayed_link: its
    departure errors and live profile switches), else the scenario's profiles."""
    import dataclasses

    from netem.replay import ON_TIME_S, received_link, replayed_link

    try:
        link = replayed_link(out, s_sim.delay, s_sim.run.period_s)
    except Exception as e:  # a missing, truncated or foreign record: the profiles, and why
        summary["sim_link"] = (f"the scenario's profiles (no relay record to replay: {e})"
                               + ("; without the live switches of this run (teleop netem set): not the same link"
                                  if summary.get("profile_switches") else ""))
        return s_sim
    summary["sim_link_replayed"] = {"segments": list(link.segments), "late_packets": list(link.late_packets),
                                    "dropped": list(link.dropped), "on_time_s": ON_TIME_S}
    relay = (f"{link.late_packets[0]} + {link.late_packets[1]} packets left the relay more than "
             f"{ON_TIME_S * 1e3:g} ms after their intended departure")
    try:
        delay, segments, lost = received_link(out, s_sim.delay, s_sim.run.period_s)
    except Exception as e:  # no arrival logs (an older recording), a reordering link: the relay's record
        summary["sim_link"] = (f"the link this run's relay applied, replayed from its record ({link.segments[0]} + "
                               f"{link.segments[1]} segments; {relay}; the way from the relay to the receivers "
                               f"not in it: {e})")
        return dataclasses.replace(s_sim, delay=link.delay)
    summary["sim_link"] = (f"the link as this run's receivers had it, replayed from their arrivals ({segments[0]} + "
                           f"{segments[1]} segments, {lost[0]} + {lost[1]} packets lost; {relay})")
    summary["sim_link_replayed"].update(received=True, received_segments=list(segments), received_lost=list(lost))
    return dataclasses.replace(s_sim, delay=delay)


def teleop_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "common.lab.cli", *args]


def stop_process(proc: subprocess.Popen, timeout: float = 3.0) -> None:
    """SIGTERM, then SIGKILL after ``timeout`` s; waits for the exit."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(2.0)


def _period_s(scenario: str, overrides: list[str]) -> float:
    from common.params import apply_overrides
    from common.scenarios import load_scenario

    return apply_overrides(load_scenario(scenario), list(overrides)).run.period_s


def launch(scenario: str, overrides: list[str], out: Path, duration: float | None = None, router: bool = False,
           direct: bool = False, startup_s: float = 2.5, experiment: str | None = None, no_smc: bool = False,
           extra: dict[str, list[str]] | None = None, roles=("netem", "slave", "master"),
           slave_phase_s: float = DEFAULT_SLAVE_PHASE_S, viz: list[str] | None = None,
           startup_extra_s: float = 0.0, before_start=None, open_mode: bool = False) -> dict:
    """Start the processes and fix tick 0 once they are set up (waiting for that, not for the run): the
    earliest tick 0 is ``startup_s`` after the last of the router, the viewer and ``before_start``, later if
    relay, slave or master are not set up by then (calibrated, connected: :func:`_start_when_ready`), so a
    loaded machine's slow start-up is not a late start of the loops. Returns a dict with procs, start_at,
    experiment, port.

    ``open_mode``: every process gets --open (no authentication, no ACL; the topology as asked). Otherwise
    (the default) the per-user credentials are made if missing and every process is a client of a router
    that authenticates them and enforces the ACL (``router`` is then implied).

    ``viz``: arguments of a ``teleop viz`` process started (and waited for) before the others, e.g.
    ``["--save", "demo.rrd"]``; it listens on its own loopback port and the others connect to it.
    ``before_start(experiment, hub)`` (with ``router`` only): called once the router and the viewer are up
    and before tick 0 is fixed; it starts what must be there at tick 0 (a test's recorders) and returns when that is ready, however
    long it took: the loops get their whole startup time after it."""
    out.mkdir(parents=True, exist_ok=True)
    if not open_mode:
        from common.credentials import ensure

        ensure()  # before any process starts: an unusable store is said once, here (CredentialError)
        router = True
    port = free_port()
    exp = experiment or f"demo-{os.getpid()}-{time.time_ns() % 10**9}"
    hub = f"tcp/127.0.0.1:{port}"
    scen = [scenario] + [a for o in overrides for a in ("--set", o)] + (["--no-smc"] if no_smc else [])
    base = ["--experiment", exp]
    peers = [hub]  # where a further session reaches every loop's session directly
    if router:
        net = {r: ["--mode", "client", "--connect", hub] for r in ("netem", "slave", "master")}
    elif direct:
        net = {"slave": ["--listen", hub], "master": ["--connect", hub], "netem": ["--connect", hub]}
    else:
        # An explicit full mesh of peers (relay at the hub port, slave and master on their own ports),
        # so that every link exists before tick 0 instead of being discovered by gossip mid-run.
        p_slave, p_master = free_port(), free_port()
        ep_slave, ep_master = f"tcp/127.0.0.1:{p_slave}", f"tcp/127.0.0.1:{p_master}"
        net = {"netem": ["--listen", hub],
               "slave": ["--listen", ep_slave, "--connect", hub],
               "master": ["--listen", ep_master, "--connect", hub, "--connect", ep_slave]}
        peers = [hub, ep_slave, ep_master]
    viz_ep = f"tcp/127.0.0.1:{free_port()}" if viz is not None else None
    if viz_ep and not router:
        for r in net:
            net[r] = net[r] + ["--connect", viz_ep]
    from common.transport.args import grid_instant

    start_at = time.time() + startup_s + startup_extra_s
    dur_args = ["--duration", repr(duration)] if duration else []
    procs: dict[str, subprocess.Popen] = {}
    extra = extra or {}
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    logs = {}

    def spawn(role: str, argv: list[str], stderr=subprocess.STDOUT) -> None:
        if open_mode:
            argv = [*argv, "--open"]
        logs[role] = open(out / f"{role}.log", "wb")
        procs[role] = subprocess.Popen(teleop_cmd(*argv), stdout=logs[role], stderr=stderr, env=env,
                                       cwd=os.getcwd())

    if router:
        spawn("router", ["router", "--listen", hub, *base, *(["--acl-direct"] if direct and not open_mode else []),
                         *extra.get("router", [])])
        # its clients cannot open a session before it listens: wait for its line (printed once its session is open)
        t_wait = time.time() + 30.0
        while b"teleop router: zid" not in (out / "router.log").read_bytes():
            if procs["router"].poll() is not None or time.time() > t_wait:
                stop_all({"procs": procs, "logs": logs})
                raise RuntimeError(f"teleop router did not start listening on {hub}: "
                                   f"{(out / 'router.log').read_text(errors='replace').strip()[-500:]}")
            time.sleep(0.02)
        start_at = max(start_at, time.time() + startup_s + startup_extra_s)  # the others' whole startup time
    if viz is not None:  # started and subscribed before the others, stopped after them (stop_all)
        ready = out / "viz.ready"
        ready.unlink(missing_ok=True)
        vnet = ["--mode", "client", "--connect", hub] if router else ["--listen", viz_ep]
        spawn("viz", ["viz", *base, *vnet, "--ready-file", str(ready), "--summary", str(out / "viz.json"), *viz],
              stderr=None if "--status" in viz else subprocess.STDOUT)  # the status line on the terminal
        t_wait = time.time() + 15.0
        while not ready.exists() and procs["viz"].poll() is None and time.time() < t_wait:
            time.sleep(0.02)
        if ready.exists() and "--serve-web" in viz:
            print(f"teleop demo: web viewer at {json.loads(ready.read_text())['sinks'].get('serve_web')}",
                  file=sys.stderr, flush=True)
        start_at = max(start_at, time.time() + 1.5 + startup_extra_s)  # keep the others' startup time
    if before_start is not None:
        if not router:  # without a router, hub is the relay's own endpoint, and the relay starts after the hook
            stop_all({"procs": procs, "logs": logs})
            raise ValueError("launch(before_start=...) needs router=True: its processes connect to the router")
        try:
            before_start(exp, hub)
        except BaseException:  # what was started here stops with it
            stop_all({"procs": procs, "logs": logs})
            raise
        start_at = max(start_at, time.time() + startup_s + startup_extra_s)
    # the master's tick 0 on the wall clock's tick grid, where a master restarted without --start-at starts too
    # (common/transport/args.py ROLE_PHASE): it keeps the slave's phase
    start_at = grid_instant(start_at, _period_s(scenario, overrides))
    # tick 0 no earlier than the whole startup time from here, later if a process is not ready by then: the loops
    # wait for their instant in start_file (--start-file), written once each has said it is set up
    from common.transport.args import ready_marker

    start_file = out / START_FILE
    for f in (start_file, *(ready_marker(start_file, r) for r in ("slave", "master"))):
        f.unlink(missing_ok=True)
    run = run_slave = ["--start-file", str(start_file)] + dur_args
    if "netem" in roles and not direct:
        spawn("netem", ["netem", *scen, *base, *net["netem"], "--out", str(out), *extra.get("netem", [])])
    if "slave" in roles:
        # the slave's safety latch in the run's own directory (a demo's experiment id is fresh each time)
        latch = [] if "--latch-file" in extra.get("slave", []) else ["--latch-file", str(out / "slave-latch.json")]
        spawn("slave", ["slave", *scen, *base, *net["slave"], *run_slave, "--out", str(out), *latch,
                        *(["--direct"] if direct else []), *extra.get("slave", [])])
    if "master" in roles:
        spawn("master", ["master", *scen, *base, *net["master"], *run, "--out", str(out),
                         *(["--direct"] if direct else []), *extra.get("master", [])])
    start_at = _start_when_ready(procs, out, start_file, start_at, _period_s(scenario, overrides), slave_phase_s)
    return {"procs": procs, "start_at": start_at, "experiment": exp, "port": port, "hub": hub, "peers": peers,
            "logs": logs, "out": out, "open": open_mode, "router": router}


def _ready(role: str, proc: subprocess.Popen, out: Path, start_file: Path) -> bool:
    """Whether ``role`` is set up: a loop's marker (common/transport/args.py), the relay's line once it
    subscribed; a process that exited is not waited for (its exit code says why)."""
    if proc.poll() is not None:
        return True
    if role == "netem":
        return b"teleop netem: experiment" in (out / "netem.log").read_bytes()
    from common.transport.args import ready_marker

    return ready_marker(start_file, role).exists()


def _start_when_ready(procs: dict, out: Path, start_file: Path, earliest: float, period_s: float,
                      slave_phase_s: float) -> float:
    """Wait until relay, slave and master (those started) are set up, at most READY_TIMEOUT_S, then fix tick 0:
    the master's at ``earliest`` or READY_MARGIN_S from now if later, on the tick grid (where a master
    restarted without --start-at starts too: common/transport/args.py ROLE_PHASE), the slave's
    ``slave_phase_s`` after it; written to ``start_file`` at once (a temporary file renamed). Returns the
    master's."""
    waiting = [r for r in ("netem", "slave", "master") if r in procs]
    give_up = time.monotonic() + READY_TIMEOUT_S
    while waiting and time.monotonic() < give_up:
        waiting = [r for r in waiting if not _ready(r, procs[r], out, start_file)]
        if waiting:
            time.sleep(0.01)
    if waiting:
        print(f"teleop demo: {', '.join(waiting)} not set up after {READY_TIMEOUT_S:g} s; starting anyway",
              file=sys.stderr, flush=True)
    from common.transport.args import grid_instant

    start_at = grid_instant(max(earliest, time.time() + READY_MARGIN_S), period_s)
    tmp = start_file.with_name(start_file.name + ".tmp")
    tmp.write_text(json.dumps({"master": start_at, "slave": start_at + slave_phase_s}))
    os.replace(tmp, start_file)
    from common.transport.args import ready_marker

    for role in ("slave", "master"):
        ready_marker(start_file, role).unlink(missing_ok=True)
    return start_at


#: the least time a process gets to write its outputs after SIGTERM before it is killed (s): a quiet machine's
#: processes are done in well under a second, a loaded one's (a run's Parquet files, the relay's records) in
#: several, and a kill then loses the run's files
STOP_TIMEOUT_S = 15.0


def stop_timeout_s(duration_s: float) -> float:
    """How long a process gets to write its outputs after SIGTERM: STOP_TIMEOUT_S, plus 1 s per 100 s of run
    (the relay writes ~2 s of records after a 10-minute run on a quiet machine)."""
    return STOP_TIMEOUT_S + 0.01 * max(0.0, duration_s)


def stop_all(run: dict, timeout: float = STOP_TIMEOUT_S) -> None:
    for role in ("master", "slave", "netem", "viz", "router"):
        if role in run["procs"]:
            stop_process(run["procs"][role], timeout)
    for fh in run["logs"].values():
        fh.close()


def leftover_processes(experiment: str) -> list[int]:
    """PIDs of processes whose command line names this experiment (Linux /proc): should be none."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if experiment.encode() in cmd:
            pids.append(int(d.name))
    return pids


def _timing(summary: dict) -> dict:
    t = summary.get("timing", {})
    return {"lateness_p99_s": t.get("lateness_p99_s"), "lateness_max_s": t.get("lateness_max_s"),
            "overruns": t.get("overruns"), "skipped": t.get("skipped"), "ticks": t.get("ticks"),
            "cpu_percent": t.get("cpu_percent"), "compute_p99_s": t.get("compute_p99_s"),
            "drift_max_s": t.get("drift_max_s"), "drift_last_s": t.get("drift_last_s"),
            "on_slot_percent": t.get("on_slot_percent"), "skip_events": t.get("skip_events"),
            "longest_skip": t.get("longest_skip"), "sched_fifo": t.get("sched_fifo"),
            "cpu_latency_held": t.get("cpu_latency_held")}


def run_demo(scenario: str, overrides: list[str] | None = None, duration: float | None = None, router: bool = False,
             direct: bool = False, out: Path | None = None, startup_s: float = 2.5, experiment: str | None = None,
             no_smc: bool = False, extra: dict | None = None, compare_sim: bool = True,
             slave_phase_s: float = DEFAULT_SLAVE_PHASE_S, viz: str | None = None, announce: bool = False,
             during=None, open_mode: bool = False) -> dict:
    """``viz``: None = no teleop viz process; "spawn" | "web" = one that shows the run (and, with ``out``,
    saves OUT/demo.rrd); "none" = one that only saves OUT/demo.rrd (nothing without ``out``: a temp dir is
    removed at the end). ``announce``: print the relay's endpoint (for ``teleop netem set``) on stderr.
    ``during(launched)``: called once the processes are started (a test's live ``netem set``).
    ``open_mode``: see :func:`launch` (default: authenticated, through a router)."""
    from common.scenario_args import scenario_from_args

    overrides = list(overrides or [])
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="teleop-demo-")
        out = Path(tmp.name)
    s = scenario_from_args(argparse.Namespace(scenario=scenario, overrides=overrides, no_smc=no_smc))
    from common.params.faults import refuse_in_real_time

    refuse_in_real_time(s.faults, "demo")  # before anything is started
    from netem.limits import check_bounds

    for name, d in (("forward", s.delay.forward), ("backward", s.delay.backward)):  # what the relay would refuse
        check_bounds(d, f"delay.{name}")
    dur = duration if duration else s.run.duration_s
    viz_args = rrd = None
    if viz is not None and not (tmp is not None and viz == "none"):
        rrd = None if tmp is not None else out / "demo.rrd"
        viz_args = [*(["--save", str(rrd)] if rrd else []), *{"spawn": ["--spawn"], "web": ["--serve-web"], "none": []}[viz],
                    *(["--status", "--quiet"] if sys.stderr.isatty() else [])]
    # A bilateral run's master and slave calibrate their motors before their loops (common/lab/calibration.py:
    # a fraction of a second each, several times that on a loaded machine): they get that much more time.
    r = launch(scenario, overrides, out, duration, router, direct, startup_s, experiment, no_smc, extra,
               slave_phase_s=slave_phase_s, viz=viz_args, startup_extra_s=BILATERAL_STARTUP_S if s.bilateral else 0.0,
               open_mode=open_mode)
    if announce and not direct:
        time.sleep(max(0.0, r["start_at"] - time.time()))  # at tick 0 every process has had its start-up time
        print(f"teleop demo: experiment {r['experiment']}, relay reachable at {r['hub']}; change its profile live with\n"
              f"  teleop netem set forward 'uniform base=100ms spread=20ms' --experiment {r['experiment']} "
              f"--connect {r['hub']}{' --open' if open_mode else ''}", file=sys.stderr, flush=True)
    codes = {}
    try:
        if during is not None:
            during(r)
        deadline = r["start_at"] + dur + 30.0
        for role in ("slave", "master"):
            p = r["procs"][role]
            try:
                codes[role] = p.wait(max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                codes[role] = None
    finally:
        stop_all(r, stop_timeout_s(dur))
    for role, p in r["procs"].items():
        codes.setdefault(role, p.returncode)
    t_done = time.time()
    topology = "router" if r["router"] else ("direct" if direct else "peer")
    if r["router"] and direct:
        topology = "direct via router"
    summary = summarize(out, s, r["experiment"], codes, topology)
    summary["authenticated"] = not open_mode
    from common.exit_reasons import exit_reason

    # read before a temporary out directory (with the logs) goes; printed by finish()
    summary["exit_reasons"] = {role: why for role, code in codes.items()
                               if (why := exit_reason(role, code, out / f"{role}.log")) is not None}
    if s.bilateral and "error" not in summary:  # force feedback: master and slave recordings on one tick grid
        from common.lab.runs import load_run

        try:  # the same function on the same series as ``teleop report OUT`` (common/lab/runs.py)
            summary["feedback_mode"] = s.feedback.mode
            summary.update(load_run(out).bilateral_metrics())
        except Exception as e:
            summary["error"] = f"no bilateral metrics: {e}"
    if rrd is not None:
        summary["rrd"] = str(rrd)
    if viz_args is not None:
        try:
            summary["viz"] = json.loads((out / "viz.json").read_text())
        except (OSError, ValueError) as e:
            summary["viz"] = {"error": f"no viz summary: {e}"}
    summary["processes_stopped_after_run_end_s"] = t_done - (r["start_at"] + dur)
    summary["leftover_processes"] = len(leftover_processes(r["experiment"]))
    if compare_sim:
        from common.lab.lockstep import simulate
        from common.params import apply_overrides

        s_sim = apply_overrides(s, [f"run.duration_s={dur!r}"]) if duration else s
        if direct:  # no relay: compare with the simulator on a zero-delay link
            import dataclasses

            from common.params.link import DelayPair, DelayParams

            s_sim = dataclasses.replace(s_sim, delay=DelayPair(DelayParams(base_s=0.0), DelayParams(base_s=0.0, seed=2)))
            summary["sim_link"] = "zero delay (direct run)"
        else:
            s_sim = _replay_link(out, s_sim, summary)
        stalls = _stall_events(out, s_sim)
        if stalls:  # the ticks the processes did not run, not run in the simulator either (ZOH, watchdogs)
            import dataclasses

            from common.params.faults import FaultsParams

            s_sim = dataclasses.replace(s_sim, faults=FaultsParams(s_sim.faults.events + stalls))
        summary["sim_stalls"] = {"events": len(stalls), "ticks": int(round(sum(e.duration_s for e in stalls)
                                                                                / s.run.period_s))}
        res = simulate(s_sim)
        sm = res.metrics.to_dict()
        summary["sim"] = {k: sm[k] for k in METRIC_KEYS}
        summary["vs_sim"] = {k: (summary[k] / sm[k] if sm[k] else float("nan"))
                             for k in ("model_following_error_max_m", "model_following_error_rms_m",
                                       "tracking_error_max_m", "tracking_error_rms_m")}
        if res.bilateral is not None:
            bm = res.bilateral.to_dict()
            summary["sim"].update(bm)
            summary["vs_sim"].update({k: (summary[k] / v if v and k in summary else float("nan"))
                                      for k, v in bm.items() if k in BILATERAL_RATIO_KEYS})
    summary["out"] = None if tmp else str(out)
    if tmp is not None:
        tmp.cleanup()
    summary["exit_after_run_end_s"] = time.time() - (r["start_at"] + dur)  # all done but printing
    return summary


def summarize(out: Path, s, experiment: str, codes: dict, topology: str) -> dict:
    """The demo's summary of a finished run in ``out``: the metrics and verdict of common.lab.runs.load_run (the
    same as ``teleop report OUT``), the processes' timing and the relay's figures."""
    from common.lab.runs import load_run

    summary: dict = {"scenario": s.name, "experiment": experiment, "smc": s.smc.enabled, "topology": topology,
                     "exit_codes": codes, "resolved_scenario": s.to_dict()}
    procs: dict = {}
    try:
        run = load_run(out)
        procs = run.processes
        m = run.metrics()
        summary.update(m.to_dict())
        verdict = run.verdict(m)
        summary.update(verdict.to_dict())
        summary["profile_switches"] = run.switches
        if not m.void:  # the delays each receiver played, over the window (the report's "Delay regulator")
            from common.lab.report_delay import played_delays

            summary["played_delay"] = played_delays(run.series, (m.window_start_s, m.window_end_s))
        if run.relay_profiles:
            summary["relay_profiles"] = run.relay_profiles
    except Exception as e:  # a process failed: report it, do not hide it
        summary["error"] = f"no slave series: {e}"
        summary.update({"void": True, "warnings": [f"void run: no slave series ({e})"]})
        for k in METRIC_KEYS:
            summary.setdefault(k, float("nan"))
    bad = {role: c for role, c in codes.items() if c != 0}
    if bad:
        summary["warnings"] = list(summary.get("warnings", [])) + [f"doubtful run: exit codes {bad}"]
    summary["wall_time_s"] = procs.get("slave", {}).get("timing", {}).get("wall_s", float("nan"))
    summary["processes"] = {role: _timing(v) for role, v in procs.items() if role != "netem"}
    if "netem" in procs:
        n = procs["netem"]
        summary["processes"]["netem"] = {"cpu_percent": n.get("cpu_percent")}
        summary["relay_delay_error_p99_s"] = n.get("delay_error_p99_s")
        summary["relay"] = {d: {k: n[d].get(k) for k in ("received", "delivered", "dropped", "error_p99_s",
                                                         "held_delay_p50_s", "intended_delay_mean_s")}
                            for d in ("forward", "backward")}
    for role in ("master", "slave"):
        if role in procs:
            summary["processes"][role]["link"] = procs[role].get("link")
            summary["processes"][role]["decode_dropped"] = procs[role].get("decode", {}).get("dropped_total")
    if "slave" in procs:  # what the slave's supervision did: stops and their reasons, trips, stalls, the latch
        sv = procs["slave"].get("supervisor", {})
        c = sv.get("counters", {})
        summary["safety"] = {"rests": c.get("rests", {}), "trips": sv.get("trips", {}),
                             "torque_offs": c.get("torque_offs"), "drive_faults": c.get("drive_faults"),
                             "stalls": c.get("stalls"), "stalled_ticks": c.get("stalled_ticks"),
                             "longest_stall_ticks": c.get("longest_stall_ticks"), "latch": sv.get("latch", {})}
    return summary


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except KeyboardInterrupt:  # the children got the SIGINT too and stopped; run_demo reaped them
        print("teleop demo: interrupted", file=sys.stderr)
        return 130


def _run(args: argparse.Namespace) -> int:
    viz = args.viz
    if viz is None:
        from common.lab.viz import can_spawn_viewer

        viz = "spawn" if can_spawn_viewer() else "none"
    from common.credentials import CredentialError
    from common.transport.args import OPEN_WARNING

    if args.open:
        print(OPEN_WARNING, file=sys.stderr, flush=True)
    try:
        summary = run_demo(args.scenario, args.overrides, args.duration, args.router, args.direct, args.out,
                           args.startup, args.experiment, args.no_smc, slave_phase_s=args.slave_phase_ms * 1e-3,
                           viz=viz, announce=not args.json, open_mode=args.open)
    except CredentialError as e:
        print(f"teleop demo: credentials of the authenticated default mode: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # the router did not come up
        print(f"teleop demo: {e}", file=sys.stderr)
        return 1
    return finish(summary, args.json)


def exit_code(summary: dict) -> int:
    """0 a run with results; 3 a void run (no metrics: nothing was controlled); 1 a process failed."""
    if summary.get("void"):
        return EXIT_VOID
    ok = all(c == 0 for c in summary["exit_codes"].values()) and "error" not in summary
    return 0 if ok else 1


def finish(summary: dict, as_json: bool = False) -> int:
    """Print the summary (text or JSON) and the warnings (stderr); the exit code of :func:`exit_code`."""
    for w in summary.get("warnings", []):
        print(f"teleop demo: WARNING: {w}", file=sys.stderr)
    for why in summary.get("exit_reasons", {}).values():
        print(f"teleop demo: {why}", file=sys.stderr)
    if "error" in summary:
        print(f"teleop demo: ERROR: {summary['error']}", file=sys.stderr)
    code = exit_code(summary)
    if code == EXIT_VOID:
        print(void_message("teleop demo", summary.get("warnings", [])), file=sys.stderr)
    if as_json:
        json.dump(summary, sys.stdout, default=float)
        sys.stdout.write("\n")
        return code
    print(f"scenario {summary['scenario']}  ({summary['topology']}, experiment {summary['experiment']})")
    if "error" in summary:
        print(f"  ERROR: {summary['error']}")
    um = 1e6
    sim = summary.get("sim", {})
    if summary.get("sim_link"):
        print(f"  (sim: {summary['sim_link']})")
    if summary.get("window_ticks"):
        print(f"  metrics window         {summary['window_start_s']:.3f} s to {summary['window_end_s']:.3f} s "
              f"(first command played at {summary['first_command_s']:.3f} s)")
    for key, label in (("model_following_error_max_m", "model-following max"),
                       ("model_following_error_rms_m", "model-following rms"),
                       ("tracking_error_max_m", "tracking max"), ("tracking_error_rms_m", "tracking rms")):
        print(f"  {label:22s} {summary[key] * um:9.1f} µm   (sim {sim.get(key, float('nan')) * um:9.1f} µm)")
    print(f"  contact force max      {summary['contact_force_max_n']:9.2f} N")
    from common.lab.report_delay import played_line

    played = played_line(summary.get("played_delay") or {}, summary.get("resolved_scenario"))
    if played:
        print(played)
    if "force_feedback_error_rms_n" in summary:
        print(f"  feedback {summary['feedback_mode']}: force error rms {summary['force_feedback_error_rms_n']:.3f} N "
              f"(sim {sim.get('force_feedback_error_rms_n', float('nan')):.3f} N), peak environment force "
              f"{summary['environment_force_max_n']:.2f} N, stiffness estimate "
              f"{summary['stiffness_estimate_n_per_m']:.0f} N/m, stable {summary['stable']}")
    for w in summary.get("profile_switches") or []:
        at = f"{w['t_s']:.2f} s" if w.get("t_s") is not None else "?"
        print(f"  profile switch at {at}: {w['direction']} {w['spec']}")
    for role, t in summary["processes"].items():
        if "lateness_p99_s" in t:
            print(f"  {role:7s} ticks {t['ticks']}  lateness p99 {t['lateness_p99_s'] * 1e6:7.1f} µs  "
                  f"overruns {t['overruns']}  skipped {t['skipped']}  cpu {t['cpu_percent']:5.1f} %")
        else:
            print(f"  {role:7s} cpu {t['cpu_percent']:5.1f} %")
    sf = summary.get("safety")
    if sf:
        print(f"  slave   stalls {sf['stalls']} ({sf['stalled_ticks']} ticks not run, longest {sf['longest_stall_ticks']})"
              f"  rests {sf['rests'] or 'none'}  trips {sf['trips'] or 'none'}"
              + (f"  latched: {sf['latch'].get('fault') or 'e-stop'}" if sf["latch"].get("fault")
                 or sf["latch"].get("estop") else ""))
    if summary.get("relay_delay_error_p99_s") is not None:
        print(f"  relay departure error p99 {summary['relay_delay_error_p99_s'] * 1e6:.1f} µs")
    if summary.get("rrd"):
        print(f"  recording {summary['rrd']}  (rerun {summary['rrd']})")
    if summary.get("out"):
        print(f"  outputs in {summary['out']}  (teleop report {summary['out']})")
    print(f"  exit {summary['exit_after_run_end_s']:.2f} s after the run's end; exit codes {summary['exit_codes']}; "
          f"{summary['leftover_processes']} processes left behind")
    return code
