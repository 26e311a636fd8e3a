"""teleop bench console_latency: a person's input, from the browser's event to the master's target, and what the
console costs.

One run of ``teleop console paper-free-sine`` with Debian's headless chromium (selenium) dragging the pad back
and forth for the whole run, then one ``teleop demo`` of the same scenario and length, both measured the same way:

    latency      per sample the master took: its wall clock when it drained the sample (operator-trace.csv
                 drained_ms) minus the browser's event time (browser_ms); p50, p99, max. The target of that tick
                 is computed in the same tick, so this is the event-to-target latency (one host: one clock)
    CPU          % of one core of each process (/proc, benchmarks/proc_cpu.py) between 2 s after tick 0 and 1 s
                 before the end: the loops, the relay, the router, and the console's own server and browser
    timing       the loops' skipped ticks and lateness p99 in each run (their JSON summaries)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

DESCRIPTION = ("the operator console in headless chromium: browser event to master target latency p50/p99, and "
               "CPU per process beside the demo's on the same scenario (target: p99 <= 5 ms)")
SCENARIO = "paper-free-sine"
WARMUP_S, TAIL_S = 2.0, 1.0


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


def console_run(duration_s: float, tmp: Path) -> dict:
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from console_browser import headless_chromium
    from selenium.webdriver.common.action_chains import ActionChains

    from common.lab.commands.demo import teleop_cmd
    from master.operator_trace import read_trace

    out, ready = tmp / "console", tmp / "console.url"
    proc = subprocess.Popen(teleop_cmd("console", SCENARIO, "--duration", str(duration_s), "--out", str(out),
                                       "--ready-file", str(ready)), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    t_end = time.time() + 60
    while not ready.exists() and time.time() < t_end:
        time.sleep(0.05)
    driver = headless_chromium(tmp / "profile")
    cpu: dict = {}
    try:
        driver.get(ready.read_text().strip())
        while "link: fine" not in driver.find_element("id", "status").text and time.time() < t_end:
            time.sleep(0.05)
        t0 = time.time()
        pids = _tree(proc.pid) + _tree(driver.service.process.pid)
        sampler = threading.Thread(target=lambda: cpu.update(_cpu(pids, t0 + WARMUP_S, t0 + duration_s - 4.0)))
        sampler.start()
        pad = driver.find_element("id", "pad")
        w = pad.rect["width"]
        chain = ActionChains(driver, duration=0)
        chain.move_to_element_with_offset(pad, 0, 0).click_and_hold().perform()
        t_move = time.time()
        while time.time() < t0 + duration_s - 3.0:  # one move per display frame, each dispatched at once
            x = 0.2 * w * np.sin(2 * np.pi * 0.5 * (time.time() - t_move))
            ActionChains(driver, duration=0).move_to_element_with_offset(pad, int(x), 0).perform()
            time.sleep(0.016)
        ActionChains(driver).release().perform()
        sampler.join()
    finally:
        driver.quit()
        log = proc.communicate(timeout=duration_s + 60)[0].decode(errors="replace")
    rows = read_trace(out / "operator-trace.csv")
    lat = np.array([r[5] - r[3] for r in rows])
    span = (rows[-1][3] - rows[0][3]) / 1e3 if len(rows) > 1 else float("nan")
    page = next((ln for ln in log.splitlines() if "the page's event to the server" in ln), "")
    return {"console_line": page, "samples": len(rows), "input_rate_hz": len(rows) / span if span > 0 else float("nan"),
            "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99)),
            "latency_max_ms": float(lat.max()), "cpu_percent": cpu, "timing": _timing(out)}


def demo_run(duration_s: float, tmp: Path) -> dict:
    from common.lab.commands.demo import run_demo

    cpu: dict = {}
    threads: list[threading.Thread] = []

    def during(launched: dict) -> None:
        pids = [p.pid for p in launched["procs"].values()]
        t0 = launched["start_at"]
        th = threading.Thread(target=lambda: cpu.update(_cpu(pids, t0 + WARMUP_S, t0 + duration_s - TAIL_S)))
        th.start()
        threads.append(th)

    out = tmp / "demo"
    run_demo(SCENARIO, duration=duration_s, out=out, compare_sim=False, during=during)
    for th in threads:
        th.join(timeout=10.0)
    return {"cpu_percent": cpu, "timing": _timing(out)}


def format_table(c: dict, d: dict) -> str:
    lines = [f"console input: {c['samples']} samples at {c['input_rate_hz']:.0f} Hz; browser event -> master target "
             f"p50 {c['latency_p50_ms']:.2f} ms, p99 {c['latency_p99_ms']:.2f} ms, max {c['latency_max_ms']:.2f} ms",
             c["console_line"], f"{'process':10s} {'demo CPU %':>11s} {'console CPU %':>14s}"]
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
    duration = 10.0 if quick else 20.0
    with tempfile.TemporaryDirectory(prefix="teleop-bench-console-") as tmp:
        c = console_run(duration, Path(tmp))
        d = demo_run(duration, Path(tmp))
    print(format_table(c, d), flush=True)
    return {"duration_s": duration, "console": c, "demo": d}
