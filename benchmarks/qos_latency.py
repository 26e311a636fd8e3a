"""Command latency with and without a telemetry flood from the same process, side by side in one run (zenoh QoS).

Four processes on loopback, wired as a master host would be: a ``teleop router``; a *source* (the master's
role) that publishes a command every 1 ms on teleop/<id>/raw/command and, in the flood phases, telemetry on
teleop/<id>/telemetry/master from a second thread of the same process (FLOOD_BYTES at FLOOD_HZ: 40 MB/s,
~100 times the project's own telemetry); a *sink* (the relay's role) that stamps each command's receipt; a
*recorder* (teleop record's or viz's role) subscribed to the telemetry, so that the router forwards the flood.
Latency = receipt (sink's CLOCK_MONOTONIC) - the command's send stamp (source's, same host).

Phases, PHASE_S each, alternating over the set-ups, REPEATS times (env QOS_REPEATS, default 3; env QOS_SETUPS
picks set-ups, comma-separated):

    off         no flood
    flood       the flood, the recorder keeps up
    slow        the flood, the recorder takes SLOW_S per message (a viewer that cannot keep up)

Four set-ups of the source's publishers (sessions otherwise the project's, common.transport.config):

    project     the project: commands express, Priority.REAL_TIME, DROP; telemetry Priority.DATA_LOW, DROP,
                batched, on a second session of the same config (Endpoint.telemetry_publisher: a client
                session has one link to its router, and this gives the telemetry its own)
    one_session the same QoS with the telemetry on the commands' session (the project before the second
                session)
    previous    every publisher BLOCK at the default priority (commands express, telemetry batched): the
                project before issue 14
    isolated    the floor: the same flood, same bytes, same process and thread, but from a second session
                through a second router to a second recorder, so that the commands share no zenoh link,
                queue or router with it. What is left of the flood's effect here is the machine's (CPU,
                memory bandwidth, the GIL of the source process), which no QoS setting can remove.

Figures per set-up and phase over all its repeats: p50 / p99 / max latency and commands lost, and each
repeat's p99 (with their median: a hypervisor pause of tens of ms in one 4 s repeat moves that repeat's p99). Target: with
the project's QoS, p99 in each flood phase within 20 % of p99 without the flood (``meets``); and, where the
floor itself is above that (the flood's CPU load alone moves p99 by more than 20 % on a small machine), within
20 % of the floor's p99 in the same phase (``meets_p99_within_20_percent_of_floor``). The command
thread of the source runs as the master's loop does (common.rtloop.tune_process, SCHED_FIFO if allowed).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

NAME = "qos_latency"
DESCRIPTION = "command latency p99 with and without a telemetry flood on the same session (project QoS vs previous)"

PHASE_S = 4.0
FLOOD_BYTES = 200_000
FLOOD_HZ = 200.0
SLOW_S = 0.02
SETUPS = tuple(os.environ.get("QOS_SETUPS", "project,one_session,previous,isolated").split(","))
PHASES = ("off", "flood", "slow")


def _endpoint(role: str, keys, hub: str):
    """An Endpoint of the project's config, as a client of the router (retried while the router starts)."""
    from common.transport.config import make_config
    from common.transport.endpoint import Endpoint

    t_end = time.monotonic() + 15
    while True:
        try:
            return Endpoint(role, keys, make_config("client", None, [hub], warn=False), watch=False)
        except Exception:
            if time.monotonic() > t_end:
                raise
            time.sleep(0.1)


def _publishers(ep, keys, setup: str):
    import zenoh

    if setup == "project":
        return ep.publisher(keys.raw_command), ep.telemetry_publisher(keys.telemetry("master"))
    if setup == "isolated":  # the telemetry publisher is on the flood's own session (source())
        return ep.publisher(keys.raw_command), None
    if setup == "one_session":
        return ep.publisher(keys.raw_command), ep.publisher(keys.telemetry("master"))
    blk = zenoh.CongestionControl.BLOCK
    cmd = ep.session.declare_publisher(keys.raw_command, congestion_control=blk, express=True)
    tel = ep.session.declare_publisher(keys.telemetry("master"), congestion_control=blk, express=False)
    return cmd, tel


def source(hub: str, experiment: str, setup: str, flood: bool, seconds: float, out: Path,
           flood_hub: str = "") -> None:
    from common.codec import encode_command
    from common.messages import Command
    from common.rtloop import wait_until
    from common.transport.keys import Keys

    keys = Keys(experiment)
    ep = _endpoint("master", keys, hub)
    cmd, tel = _publishers(ep, keys, setup)
    ep_flood = None
    if setup == "isolated":  # the flood from its own session through its own router: the floor
        ep_flood = _endpoint("master", keys, flood_hub)
        tel = ep_flood.publisher(keys.telemetry("master"))
    t_wait = time.monotonic() + 10
    while not (cmd.matching_status.matching and tel.matching_status.matching) and time.monotonic() < t_wait:
        time.sleep(0.02)
    time.sleep(0.3)
    stop = threading.Event()
    flooded = [0]

    def flood_loop():
        data = os.urandom(FLOOD_BYTES)
        period = 1.0 / FLOOD_HZ
        t = time.perf_counter()
        while not stop.is_set():
            tel.put(data)
            flooded[0] += 1
            t += period
            rem = t - time.perf_counter()
            if rem > 0:
                time.sleep(rem)

    th = threading.Thread(target=flood_loop, daemon=True) if flood else None
    if th is not None:
        th.start()
        time.sleep(0.2)
    from common.rtloop import rt_priority_from_env, set_thread_fifo, tune_process

    tune_process()  # as the master's loop runs: SCHED_FIFO for this (the command) thread only, if allowed
    set_thread_fifo(rt_priority_from_env())
    n = int(seconds * 1000)
    t0 = time.perf_counter() + 0.01
    for k in range(n):
        wait_until(t0 + k * 1e-3, 50e-6)
        cmd.put(encode_command(k, Command(k, k * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0), mono_s=time.perf_counter()))
    time.sleep(0.3)
    stop.set()
    if th is not None:
        th.join(5)
    out.write_text(json.dumps({"sent": n, "flood_messages": flooded[0]}))
    if ep_flood is not None:
        ep_flood.close()
    ep.close()


def sink(hub: str, experiment: str, out: Path, ready: Path, role: str = "netem") -> None:
    """``role`` netem: stamps the commands' receipt and, when ``out``.dump appears, writes those since the last
    dump to ``out``; recorder: subscribes to the telemetry, SLOW_S per message while ``out``.slow exists."""
    import msgpack

    from common.transport.endpoint import StopFlag
    from common.transport.keys import Keys

    keys = Keys(experiment)
    stop = StopFlag().install()
    ep = _endpoint(role, keys, hub)
    got: list = []
    slow = [False]
    clock, unpack = time.perf_counter, msgpack.unpackb

    def on_cmd(sample):
        t = clock()
        m = unpack(sample.payload.to_bytes())
        got.append(t - m["ts"])

    def on_tel(sample):
        if slow[0]:
            time.sleep(SLOW_S)

    ep.subscribe_callback(keys.telemetry("master") if role == "recorder" else keys.raw_command,
                          on_tel if role == "recorder" else on_cmd)
    ready.write_text("ok")
    mark = 0
    dump, slow_flag = out.with_suffix(".dump"), out.with_suffix(".slow")
    while not stop.set:
        time.sleep(0.02)
        slow[0] = slow_flag.exists()
        if dump.exists():
            dump.unlink()
            chunk, mark = got[mark:], len(got)
            out.write_text(json.dumps({"latency_s": chunk}))
    ep.close()


def _stats(lat: list[float], sent: int) -> dict:
    import numpy as np

    a = np.asarray(lat)
    pct = lambda q: float(np.percentile(a, q)) if a.size else float("nan")  # noqa: E731
    return {"commands": int(sent), "lost": int(sent - a.size), "p50_s": pct(50), "p99_s": pct(99),
            "max_s": float(a.max()) if a.size else float("nan")}


def _start(argv: list[str], ready: Path, procs: list) -> None:
    p = subprocess.Popen(argv, stderr=subprocess.DEVNULL)
    procs.append(p)
    t_end = time.monotonic() + 20
    while not ready.exists():
        if time.monotonic() > t_end or p.poll() is not None:
            raise RuntimeError(f"{argv[3:5]} did not start")
        time.sleep(0.05)


def run(quick: bool = False) -> dict:
    from common.lab.harness.processes import free_port, stop_process, teleop_cmd

    repeats = 1 if quick else int(os.environ.get("QOS_REPEATS", "3"))
    seconds = 2.5 if quick else PHASE_S
    exp = f"qos{os.getpid()}"
    hub = f"tcp/127.0.0.1:{free_port()}"
    flood_hub = f"tcp/127.0.0.1:{free_port()}"
    here = [sys.executable, "-m", "benchmarks.qos_latency"]
    results: dict = {s: {p: [] for p in PHASES} for s in SETUPS}
    procs: list = []
    with tempfile.TemporaryDirectory(prefix="teleop-bench-qos-") as tmp:
        tmp = Path(tmp)
        sink_out, rec_out, rec2_out = tmp / "sink.json", tmp / "recorder.json", tmp / "recorder2.json"
        try:
            for h in (hub, flood_hub):
                procs.append(subprocess.Popen(teleop_cmd("router", "--listen", h, "--experiment", exp, "--open"),
                                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            _start(here + ["sink", hub, exp, str(sink_out), str(tmp / "sink.ready")], tmp / "sink.ready", procs)
            _start(here + ["sink", hub, exp, str(rec_out), str(tmp / "rec.ready"), "recorder"], tmp / "rec.ready",
                   procs)
            _start(here + ["sink", flood_hub, exp, str(rec2_out), str(tmp / "rec2.ready"), "recorder"],
                   tmp / "rec2.ready", procs)
            for _rep in range(repeats):
                for setup in SETUPS:
                    for phase in PHASES:
                        slow_flags = (rec_out.with_suffix(".slow"), rec2_out.with_suffix(".slow"))
                        for slow_flag in slow_flags if phase == "slow" else ():
                            slow_flag.write_text("")
                        src_out = tmp / "source.json"
                        subprocess.run(here + ["source", hub, exp, setup, "off" if phase == "off" else "on",
                                               repr(seconds), str(src_out), flood_hub], check=True,
                                       timeout=120, stderr=subprocess.DEVNULL)
                        for slow_flag in slow_flags:
                            slow_flag.unlink(missing_ok=True)
                        time.sleep(0.5)  # the recorder catches up, what the router held drains
                        sink_out.unlink(missing_ok=True)
                        sink_out.with_suffix(".dump").write_text("")
                        t_wait = time.monotonic() + 10
                        while not sink_out.exists() and time.monotonic() < t_wait:
                            time.sleep(0.02)
                        time.sleep(0.05)
                        src = json.loads(src_out.read_text())
                        results[setup][phase].append((json.loads(sink_out.read_text())["latency_s"], src["sent"],
                                                      src["flood_messages"]))
        finally:
            for p in reversed(procs):
                stop_process(p, 5)
    out: dict = {"phase_s": seconds, "repeats": repeats,
                 "flood": f"{FLOOD_BYTES} B at {FLOOD_HZ:g} Hz ({FLOOD_BYTES * FLOOD_HZ / 1e6:.0f} MB/s) on "
                          f"telemetry/master from the commands' process; slow: the recorder takes {SLOW_S} s a message"}
    meets = meets_floor = True
    for setup in SETUPS:
        out[setup] = {}
        for phase in PHASES:
            runs = results[setup][phase]
            out[setup][phase] = {**_stats([x for r in runs for x in r[0]], sum(r[1] for r in runs)),
                                 "p99_per_repeat_s": [_stats(r[0], r[1])["p99_s"] for r in runs],
                                 "p99_median_of_repeats_s": float(statistics.median(
                                     _stats(r[0], r[1])["p99_s"] for r in runs)) if runs else float("nan"),
                                 "flood_messages": sum(r[2] for r in runs)}
        off = out[setup]["off"]["p99_s"]
        for phase in PHASES[1:]:
            ratio = out[setup][phase]["p99_s"] / off if off > 0 else float("nan")
            out[setup][f"p99_{phase}_over_off"] = ratio
            if setup == "project":
                meets &= ratio <= 1.2
    for phase in PHASES[1:] if "isolated" in out and "project" in out else ():
        floor = out["isolated"][phase]["p99_s"]
        ratio = out["project"][phase]["p99_s"] / floor if floor > 0 else float("nan")
        out["project"][f"p99_{phase}_over_floor"] = ratio
        meets_floor &= ratio <= 1.2
    out["meets_p99_within_20_percent"] = meets
    out["meets_p99_within_20_percent_of_floor"] = meets_floor if "isolated" in out else None
    return out


if __name__ == "__main__":  # python -m benchmarks.qos_latency [--quick] | source ... | sink ...
    if len(sys.argv) > 1 and sys.argv[1] == "source":
        hub, exp, setup, flood, seconds, out, flood_hub = sys.argv[2:9]
        source(hub, exp, setup, flood == "on", float(seconds), Path(out), flood_hub)
    elif len(sys.argv) > 1 and sys.argv[1] == "sink":
        sink(sys.argv[2], sys.argv[3], Path(sys.argv[4]), Path(sys.argv[5]), *sys.argv[6:7])
    else:
        print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
