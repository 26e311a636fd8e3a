"""teleop bench console_latency: a person's input, from the browser's event to the master's target, and what the
console costs, beside the machine's floor measured in the same run.

In one headless chromium (selenium; mouse events straight through the DevTools protocol at MOVE_PERIOD_S, a
mouse's rate, not paced by the page): the floor with nothing of ours running, two ways (benchmarks/console_floor.py:
each hop alone, the browser's own input path on a bare page, a bare WebSocket echo from the browser, a bare zenoh
round trip through a bare router, the tick's wait, summed as independent draws; benchmarks/console_chain.py: the
same hops as one chain that each sample crosses, a bare page to a bare server to a bare subscriber); one
``teleop console paper-free-sine`` with the pad dragged back and forth for the run; one ``teleop demo`` of the same
scenario and length with both floors measured again beside its loops (what the console's hops cannot beat while
the loops take their share of the cores):

    latency      the issue's definition: per sample the master took, from the browser's event (the Pointer
                 Event's timeStamp, on the page's clock) to the master's drain of it at the start of the tick that
                 computes the target from it (operator-trace.csv drained_ms, the master's wall clock). The page's
                 clock is put on the console's by the offset the console measured over the WebSocket (NTP's way,
                 the exchange of shortest round trip: common/console/timing.py), printed with its uncertainty;
                 the console and the master share the host's wall clock. Per hop, joined by the sample number:
                 page (event -> WebSocket send, the page's clock), WebSocket (send -> the server's arrival),
                 server (arrival -> zenoh put returned), zenoh and the tick (put -> the master's drain: the router,
                 the master's receive, and the wait for its next tick, up to one period); p50, p99, max
    the router   the floor's bare zenoh round trips also run during the drag (half as many): the zenoh hop's
                 floor under the same load at the same moment (they add their own small load to the console's)
    CPU          % of one core of each process (/proc, benchmarks/proc_cpu.py) between 2 s after tick 0 and 1 s
                 before the end: the loops, the relay, the router, and the console's own server and browser (the
                 demo's run carries the floor's bare hops instead)
    timing       the loops' skipped ticks and lateness p99 in each run (their JSON summaries)

On a machine shared with other work, p99 figures are those of the load at the time: the floor of the same run
says how much of it is the machine's.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

DESCRIPTION = ("the operator console in headless chromium: browser event to master target latency p50/p99 per hop "
               "beside the machine's floor (bare page input, bare WebSocket, bare zenoh, the tick; apart and as one chain), and CPU "
               "per process beside the demo's on the same scenario (target: p99 <= 5 ms)")
SCENARIO = "paper-free-sine"
WARMUP_S, TAIL_S = 2.0, 1.0
MOVE_PERIOD_S = 0.008  # the drag's mouse moves, about 125 Hz (a plain USB mouse)
PERIOD_S = 0.001  # the master's tick (the scenario's run.period_s)
BESIDE_S = 30.0  # the demo runs this much longer than the console: the floors' hops beside it, and their start-up
FLOOR_MESSAGES = 1200  # per hop of the floor (benchmarks/console_floor.py): 9.6 s each at MOVE_PERIOD_S


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return out


def _tree(pid: int) -> list[int]:
    seen, todo = [], [pid]
    while todo:
        p = todo.pop()
        seen.append(p)
        todo += _children(p)
    return seen


def _comm_role(pid: int) -> str:
    try:
        cmd = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
    except OSError:
        return "?"
    words = [w.decode(errors="replace") for w in cmd if w]
    if words and "chrom" in words[0].split(" ", 1)[0]:
        return "browser"  # chromium and its helpers (which rewrite their command line as one string)
    for role in ("console", "router", "netem", "slave", "master", "demo"):
        if role in words[:5]:
            return role
    return os.path.basename(words[0]) if words else "?"


def _cpu(pids: list[int], t0: float, t1: float) -> dict[str, float]:
    from benchmarks.proc_cpu import snapshot, usage

    time.sleep(max(0.0, t0 - time.time()))
    first = {}
    for p in pids:
        try:
            first[p] = snapshot(p)
        except OSError:
            pass
    time.sleep(max(0.0, t1 - time.time()))
    out: dict[str, float] = {}
    for p, a in first.items():
        try:
            pct = usage(a, snapshot(p))["process_percent"]
        except (OSError, ValueError):
            continue
        role = _comm_role(p)
        out[role] = out.get(role, 0.0) + pct
    return out


def _timing(out: Path) -> dict:
    t = {}
    for role in ("master", "slave"):
        s = json.loads((out / f"{role}.json").read_text())["timing"]
        t[role] = {"skipped": s.get("skipped"), "ticks": s.get("ticks"), "lateness_p99_s": s.get("lateness_p99_s")}
    return t


def hops(rows: list, record: dict) -> dict[str, np.ndarray]:
    """Per sample the master took (operator-trace.csv rows) joined by its number n with the console's times of it
    (console-input.json; one controlling tab): every hop in ms, the page's times moved onto the console's clock by
    the measured offset (common/console/timing.py)."""
    cols = record["columns"]
    tabs = set(cols["tab"])
    if len(tabs) != 1:
        raise SystemExit(f"console_latency: {len(tabs)} controlling tabs in the run, one expected")
    offset = record["clock"][str(tabs.pop())]["offset_ms"]
    if offset is None:
        raise SystemExit("console_latency: no clock exchange with the page: no offset, no latency")
    at = {n: i for i, n in enumerate(cols["n"])}
    out: dict[str, list] = {k: [] for k in ("page", "websocket", "server", "zenoh_and_tick", "total", "total_raw")}
    for r in rows:
        i = at.get(r[1])
        if i is None:
            continue
        ev, snd, arr, put, drained = cols["event_ms"][i], cols["send_ms"][i], cols["arrival_ms"][i], cols["put_ms"][i], r[5]
        out["page"].append(snd - ev)
        out["websocket"].append(arr - (snd - offset))
        out["server"].append(put - arr)
        out["zenoh_and_tick"].append(drained - put)
        out["total"].append(drained - (ev - offset))
        out["total_raw"].append(drained - r[3])  # the browser's time taken as the console's (no offset)
    return {k: np.asarray(v) for k, v in out.items()}


def console_run(duration_s: float, tmp: Path, driver, zenoh_messages: int = 0) -> dict:
    """The console, dragged for ``duration_s``; with ``zenoh_messages`` the floor's bare zenoh round trips run
    beside it during the drag (the router hop's floor under the same load at the same time)."""
    from benchmarks.console_floor import Mouse, zenoh_one_way_ms
    from common.lab.harness.processes import teleop_cmd
    from master.operator_trace import read_trace

    out, ready = tmp / "console", tmp / "console.url"
    # stopped by SIGINT once the drag has lasted duration_s from the page's "link: fine" (the start-up's length
    # varies with the machine's load); --duration only bounds it
    proc = subprocess.Popen(teleop_cmd("console", SCENARIO, "--duration", str(duration_s + 120), "--out", str(out),
                                       "--ready-file", str(ready)), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    cpu: dict = {}
    beside: dict = {}
    moves, dragged_s = 0, 0.0
    try:
        t_end = time.time() + 60
        while not ready.exists() and time.time() < t_end:
            time.sleep(0.05)
        driver.get(ready.read_text().strip())
        while "link: fine" not in driver.find_element("id", "status").text:
            if time.time() > t_end:
                raise SystemExit("console_latency: the page never said the link was fine")
            time.sleep(0.05)
        r = driver.execute_script("const r = document.getElementById('pad').getBoundingClientRect();"
                                  "return [r.left, r.top, r.width, r.height];")
        cx, cy, w = r[0] + r[2] / 2, r[1] + r[3] / 2, r[2]
        mouse = Mouse(driver)
        mouse.send("mouseMoved", cx, cy, pressed=False)  # over the pad first: the pointer is known there
        time.sleep(0.1)
        mouse.send("mousePressed", cx, cy)
        t_move = time.time()
        t_stop = t_move + duration_s
        pids = _tree(proc.pid) + _tree(driver.service.process.pid)
        sampler = threading.Thread(target=lambda: cpu.update(_cpu(pids, t_move + WARMUP_S, t_stop - TAIL_S)))
        sampler.start()
        if zenoh_messages:
            zf = threading.Thread(target=lambda: beside.update(zenoh=zenoh_one_way_ms(zenoh_messages, MOVE_PERIOD_S)))
            zf.start()
        while time.time() < t_stop:  # a mouse's rate: one move per MOVE_PERIOD_S, at once
            mouse.send("mouseMoved", cx + 0.2 * w * np.sin(2 * np.pi * 0.5 * (time.time() - t_move)), cy)
            time.sleep(MOVE_PERIOD_S)
        mouse.send("mouseReleased", cx, cy)
        moves, dragged_s = mouse._id - 3, time.time() - t_move
        mouse.close()
        sampler.join()
        if zenoh_messages:
            zf.join()
    finally:
        proc.send_signal(signal.SIGINT)
        log = proc.communicate(timeout=120)[0].decode(errors="replace")
    if dragged_s < 0.9 * duration_s:
        raise SystemExit(f"console_latency: the drag lasted {dragged_s:.1f} s of {duration_s:.0f}: a void run\n"
                         f"{log[-2000:]}")
    if not (out / "operator-trace.csv").exists():
        files = sorted(p.name for p in out.iterdir()) if out.exists() else []
        mlog = (out / "master.log").read_text()[-1500:] if (out / "master.log").exists() else ""
        raise SystemExit(f"console_latency: the master kept no operator trace ({files})\n{log[-3000:]}\n{mlog}")
    rows = read_trace(out / "operator-trace.csv")
    if len(rows) < 2:
        raise SystemExit(f"console_latency: the master took {len(rows)} input samples: a void run\n{log[-2000:]}")
    record = json.loads((out / "console-input.json").read_text())
    h = hops(rows, record)
    tab = str(record["columns"]["tab"][0])
    span = (rows[-1][3] - rows[0][3]) / 1e3
    page = next((ln for ln in log.splitlines() if ln.startswith("teleop console:") and "input samples sent" in ln), "")
    return {"console_line": page, "moves": moves, "dragged_s": dragged_s, "samples": len(rows), "joined": int(h["total"].size),
            "input_rate_hz": len(rows) / span if span > 0 else float("nan"),
            "clock_offset_ms": record["clock"][tab]["offset_ms"],
            "clock_uncertainty_ms": record["clock"][tab]["uncertainty_ms"],
            "clock_exchanges": len(record["clock_exchanges"]),
            "hops_ms": {k: _stats(v) for k, v in h.items()},
            "latency_p50_ms": _stats(h["total"])["p50"], "latency_p99_ms": _stats(h["total"])["p99"],
            "latency_max_ms": _stats(h["total"])["max"], "cpu_percent": cpu, "timing": _timing(out),
            "zenoh_floor_beside_ms": _stats(beside["zenoh"]) if "zenoh" in beside else None}


def _stats(x: np.ndarray) -> dict:
    if x.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)), "max": float(x.max())}


def demo_run(duration_s: float, tmp: Path, beside=None) -> dict:
    """The demo of the same scenario; ``beside()`` (the floors' bare hops, a dict of them merged into the result)
    runs from tick 0 + WARMUP_S on, and must end before the demo does."""
    from common.lab.harness.demo_run import run_demo

    cpu: dict = {}
    got: dict = {}
    threads: list[threading.Thread] = []

    def during(launched: dict) -> None:
        pids = [p.pid for p in launched["procs"].values()]
        t0 = launched["start_at"]
        th = threading.Thread(target=lambda: cpu.update(_cpu(pids, t0 + WARMUP_S, t0 + duration_s - TAIL_S)))
        th.start()
        threads.append(th)
        if beside is not None:
            def run_beside() -> None:
                time.sleep(max(0.0, t0 + WARMUP_S - time.time()))
                got["beside"] = beside()
                got["beside_ended_before_the_demo"] = time.time() < t0 + duration_s
            threads.append(threading.Thread(target=run_beside))
            threads[-1].start()

    out = tmp / "demo"
    run_demo(SCENARIO, duration=duration_s, out=out, compare_sim=False, during=during)
    for th in threads:
        th.join(timeout=60.0)
    if beside is not None and not got.get("beside_ended_before_the_demo"):
        raise SystemExit("console_latency: the floor beside the demo did not end within the demo's run")
    return {"cpu_percent": cpu, "timing": _timing(out), **got.get("beside", {})}


def _floor_line(name: str, f: dict) -> str:
    return (f"{name} ({f['messages']} messages per hop): bare page's input event -> handler p50 "
            f"{f['input']['p50']:.2f} p99 {f['input']['p99']:.2f} ms, bare WebSocket one way p50 {f['websocket']['p50']:.2f} "
            f"p99 {f['websocket']['p99']:.2f} ms, bare zenoh via a router one way p50 {f['zenoh']['p50']:.2f} p99 "
            f"{f['zenoh']['p99']:.2f} ms, tick wait p99 {f['tick']['p99']:.2f} ms; their sum p50 "
            f"{f['floor']['p50']:.2f} p99 {f['floor']['p99']:.2f} ms")


def _chain_line(name: str, ch: dict) -> str:
    prio = "SCHED_FIFO" if ch.get("sched_fifo") else "normal priority"
    return (f"{name} ({ch['samples']} of {ch['messages']} samples through, server and subscriber at {prio}): page "
            f"p50 {ch['page']['p50']:.2f} p99 "
            f"{ch['page']['p99']:.2f} ms, WebSocket p50 {ch['websocket']['p50']:.2f} p99 {ch['websocket']['p99']:.2f} "
            f"ms, zenoh p50 {ch['zenoh']['p50']:.2f} p99 {ch['zenoh']['p99']:.2f} ms, with the tick's wait p50 "
            f"{ch['total']['p50']:.2f} p99 {ch['total']['p99']:.2f} max {ch['total']['max']:.2f} ms")


def format_table(f: dict, c: dict, d: dict, ch: dict | None = None) -> str:
    fb, cb = d.get("floor_beside"), d.get("chain_beside")
    lines = [_floor_line("floor, nothing of ours running", f),
             *([_floor_line("floor beside the demo's loops", fb)] if fb else []),
             *([_chain_line("bare chain, nothing of ours running", ch)] if ch else []),
             *([_chain_line("bare chain beside the demo's loops", cb)] if cb else []),
             f"console drag: {c['moves']} mouse moves over {c['dragged_s']:.1f} s; the master took {c['samples']} samples at {c['input_rate_hz']:.0f} Hz ({c['joined']} followed through the "
             f"console); the page's clock minus ours {c['clock_offset_ms']:+.3f} ms +- {c['clock_uncertainty_ms']:.3f} ms "
             f"({c['clock_exchanges']} exchanges)",
             f"{'browser event -> master target':36s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s}"]
    for k, label in (("page", "  page: event -> WebSocket send"), ("websocket", "  WebSocket: send -> server"),
                     ("server", "  server: arrival -> zenoh put"), ("zenoh_and_tick", "  zenoh -> the master's tick"),
                     ("total", "total (target p99 <= 5 ms)"), ("total_raw", "total, browser clock taken as ours")):
        st = c["hops_ms"][k]
        lines.append(f"{label:36s} {st['p50']:8.2f} {st['p99']:8.2f} {st['max']:8.2f}")
    zb = c.get("zenoh_floor_beside_ms")
    if zb:
        lines.append(f"{'  bare zenoh beside the console':36s} {zb['p50']:8.2f} {zb['p99']:8.2f} {zb['max']:8.2f}   "
                     f"(the same router hop's floor, during the drag)")
    for name, fl in (("idle", f), ("beside the demo", fb)):
        if fl:
            excess = c["hops_ms"]["total"]["p99"] - fl["floor"]["p99"]
            lines.append(f"{'p99 over the floor ' + name:36s} {excess:17.2f}   (the console's p99 minus the floor's)")
    for name, fl in (("idle", ch), ("beside the demo", cb)):
        if fl:
            excess = c["hops_ms"]["total"]["p99"] - fl["total"]["p99"]
            lines.append(f"{'p99 over the bare chain ' + name:36s} {excess:17.2f}   (the console's p99 minus the chain's)")
    lines += [c["console_line"], f"{'process':10s} {'demo CPU %':>11s} {'console CPU %':>14s}"]
    for role in sorted(set(c["cpu_percent"]) | set(d["cpu_percent"])):
        a, b = d["cpu_percent"].get(role), c["cpu_percent"].get(role)
        lines.append(f"{role:10s} {('%.1f' % a) if a is not None else '-':>11s} {('%.1f' % b) if b is not None else '-':>14s}")
    for role in ("master", "slave"):
        td, tc = d["timing"][role], c["timing"][role]
        lines.append(f"{role:10s} skipped {td['skipped']} of {td['ticks']} (demo) vs {tc['skipped']} of {tc['ticks']} "
                     f"(console); lateness p99 {1e6 * (td['lateness_p99_s'] or 0):.0f} vs "
                     f"{1e6 * (tc['lateness_p99_s'] or 0):.0f} us")
    return "\n".join(lines)


def run(quick: bool = False) -> dict:
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from console_browser import headless_chromium

    from benchmarks.console_chain import chain
    from benchmarks.console_floor import floor

    duration = 15.0 if quick else 40.0
    n = 500 if quick else FLOOR_MESSAGES

    def floors() -> dict:
        return {"floor_beside": floor(driver, n, MOVE_PERIOD_S, PERIOD_S),
                "chain_beside": chain(driver, n, MOVE_PERIOD_S, PERIOD_S)}

    with tempfile.TemporaryDirectory(prefix="teleop-bench-console-") as tmp:
        driver = headless_chromium(Path(tmp) / "profile")
        try:  # the floors with nothing of ours running; the console, in the same browser; the floors beside the demo
            f = floor(driver, n, MOVE_PERIOD_S, PERIOD_S)
            ch = chain(driver, n, MOVE_PERIOD_S, PERIOD_S)
            c = console_run(duration, Path(tmp), driver, zenoh_messages=n // 2)
            d = demo_run(duration + BESIDE_S, Path(tmp), beside=floors)
        finally:
            driver.quit()
    print(format_table(f, c, d, ch), flush=True)
    return {"duration_s": duration, "floor": f, "chain": ch, "console": c, "demo": d}
