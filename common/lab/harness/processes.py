"""The process harness: relay, slave and master (a router, a viewer) as real processes on loopback.

:func:`launch` starts ``teleop netem``, ``teleop slave`` and ``teleop master`` (``teleop router`` with a router,
``teleop viz`` with a viewer) as subprocesses of this one (no zenoh session exists here, so nothing is forked
with one) and fixes their tick 0 once each is set up: the master's on the wall clock's tick grid, the slave's
``slave_phase_s`` after it, written to the run's start file that the loops wait on (--start-file), so that the
tick counters line up as in the lockstep simulator. :func:`stop_all` stops them (SIGTERM, then SIGKILL after
the time a process needs to write its outputs, :func:`stop_timeout_s`). ``teleop demo``
(common/lab/commands/demo.py), ``teleop console``, the real-time tests and the benchmarks start their
processes through it; :mod:`common.lab.harness.demo_run` runs one whole demo and summarizes it.

Security (docs/security.md): by default the run is authenticated. A ``teleop router`` is started on a free
loopback port, authenticating every session by user/password (the per-user store of common.credentials, made
at first use) and enforcing the ACL for the run's experiment; relay, slave, master and viewer are its clients,
each as its own identity. ``open_mode`` runs them unauthenticated (every process gets --open and warns).

Topology: in open mode without a router the three are peers in an explicit full mesh on free loopback ports
(the relay listens on one, the slave on another and connects to the relay, the master connects to both).
With a router (always in the default mode) every process is a client of the router. With ``direct`` there is
no relay: master and slave publish straight to the delivered keys (the router's ACL then allows that wiring).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

# The slave ticks in phase with the master. The relay's departures follow the senders' ticks (a constant delay
# puts a packet's departure on its sender's tick), so with the two loops in phase the commands and the states
# cross the relay and the router in one burst a period: one departure instant, one batch per link and one wake of
# each of their threads, not two. Every packet then reaches its receiver mid-period, well before the receiver's
# next tick (the slack a late departure needs not to move the tick it is used at). The loops' wake-ups coincide,
# which costs them some lateness; the control errors are the same (``teleop bench cpu`` and
# ``teleop demo --slave-phase-ms 0.5`` show both sides).
DEFAULT_SLAVE_PHASE_S = 0.0  # at 1 kHz the slave's place on the tick grid (common/transport/args.py ROLE_PHASE)

BILATERAL_STARTUP_S = 2.0  # added to the startup of a bilateral run (its processes calibrate first)
START_FILE = "start.json"  # the loops' tick-0 instants, written once every process is set up (--start-file)
READY_TIMEOUT_S = 120.0  # the longest the demo waits for its processes to be set up before it starts them anyway
READY_MARGIN_S = 1.0  # tick 0 at least this long after the last process said it was ready (to see the file)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def teleop_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "common.lab.cli", *args]


ROUTER_READY = b"teleop router: zid"  # its first line, printed once its session is open (common.lab.commands.router)


def router_listening(proc: subprocess.Popen, log: Path, timeout_s: float = 30.0) -> bool:
    """Wait until the ``teleop router`` ``proc``, logging to ``log``, says it listens; False if it exits first
    or does not say so within ``timeout_s``."""
    t_end = time.monotonic() + timeout_s
    while ROUTER_READY not in log.read_bytes():
        if proc.poll() is not None or time.monotonic() > t_end:
            return False
        time.sleep(0.02)
    return True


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
    relay, slave or master are not set up by then (calibrated, connected: :func:`start_when_ready`), so a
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
        if not router_listening(procs["router"], out / "router.log"):
            stop_all({"procs": procs, "logs": logs})
            raise RuntimeError(f"teleop router did not start listening on {hub}: "
                               f"{(out / 'router.log').read_text(errors='replace').strip()[-500:]}")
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
    start_at = start_when_ready(procs, out, start_file, start_at, _period_s(scenario, overrides), slave_phase_s)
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


def start_when_ready(procs: dict, out: Path, start_file: Path, earliest: float, period_s: float,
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
    """PIDs of the processes a run launches (teleop master, slave, netem, router, viz) whose command line names
    this experiment (Linux /proc): should be none. Others that name it (a ``teleop record`` a user attached) are
    not the run's."""
    pids = []
    roles = (b"master", b"slave", b"netem", b"router", b"viz")
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if experiment.encode() in cmd and any(r in cmd for r in roles):
            pids.append(int(d.name))
    return pids
