"""The console's input path built of nothing but its hops, end to end: the machine's floor under the console's
latency, taken as one chain rather than as a sum of hops measured apart.

benchmarks/console_floor.py measures each hop alone and adds independent draws of them. A stall of the machine
delays every hop a sample crosses at once, so the hops of one sample are not independent, and a sum of
independent draws can understate the chain's tail. Here one sample crosses them all, as the console's does:

    page       the same headless chromium, on a bare page with one full-page element: DevTools mouse moves (the
               console benchmark's drag), the pad's listener (pointerrawupdate where the browser has it, the
               coalesced events' last) sending {n, event time, send time} as JSON over a WebSocket at once
    websocket  to a bare server (a separate Python process: asyncio, the websockets package and the zenoh
               package only, as the console's server), stamped on arrival
    zenoh      put at once (express, REAL_TIME, as the console's publisher) through a bare router (open mode) to
               a bare subscriber process, stamped in its callback
    tick       the master takes a sample at the start of its next 1 kHz tick: a uniform wait in [0, T) drawn per
               sample (the bare subscriber does not tick)

The bare server and subscriber run at the console's priorities: under SCHED_FIFO at the loops' helper priority
where the console's server and the master's zenoh session are (common/console/server.raise_priority), at normal
priority otherwise; the browser and the router at normal priority, as on the console's path.

The page's clock is put on the server's by the exchange of shortest round trip of the server's clock exchanges
(common/console/timing.py's method: offset = b - (s0 + s1) / 2), so one sample's total is the subscriber's
arrival plus its tick wait minus the event time moved onto the host's wall clock.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from benchmarks.console_floor import _ZENOH, BARE_PAGE, _free_port, drag

CLOCK_PERIOD_S = 0.2  # the bare server's clock exchanges, as the console's (timing.ClockSync)
_FIFO = r"""
import os, sys
FIFO = False  # whether the policy asked for was obtained (said in the output)
if int(sys.argv[-1]) > 0:  # before the session opens: its threads inherit the policy
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(sys.argv[-1])))
        FIFO = True
    except OSError:
        pass
"""
_SERVER = _FIFO + r"""
import asyncio, json, os, sys, time, zenoh
from websockets.asyncio.server import serve
endpoint = sys.argv[1]
conf = zenoh.Config()
conf.insert_json5("mode", json.dumps("client"))
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
s = zenoh.open(conf)
pub = s.declare_publisher("chain/input", congestion_control=zenoh.CongestionControl.DROP,
                          priority=zenoh.Priority.REAL_TIME, express=True)
arrivals, asked, exchanges = {}, {}, []
async def clock(ws):
    k = 0
    while True:
        await asyncio.sleep(float(sys.argv[2]))
        k += 1
        asked[k] = time.time() * 1e3
        await ws.send(json.dumps({"type": "clock", "k": k}))
async def handle(ws):
    task = asyncio.create_task(clock(ws))
    try:
        async for raw in ws:
            arrival = time.time() * 1e3
            m = json.loads(raw)
            if m.get("type") == "clock":
                s0 = asked.pop(m["k"], None)
                if s0 is not None:
                    exchanges.append((s0, m["b"], arrival))
                continue
            arrivals[m["n"]] = (m["t"], m["s"], arrival)
            pub.put(str(m["n"]))
    finally:
        task.cancel()
""" + BARE_PAGE + r"""
async def main():
    async with serve(handle, "127.0.0.1", 0, compression=None, process_request=page) as srv:
        print(srv.sockets[0].getsockname()[1], flush=True)
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)
    print(json.dumps({"arrivals": arrivals, "exchanges": exchanges, "fifo": FIFO}), flush=True)
    os._exit(0)
asyncio.run(main())
"""
_SINK = _FIFO + r"""
import json, os, sys, time, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", json.dumps("client"))
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
s = zenoh.open(conf)
got = {}
sub = s.declare_subscriber("chain/input", lambda m: got.__setitem__(m.payload.to_string(), time.time() * 1e3))
print("ready", flush=True)
sys.stdin.read()
print(json.dumps({"got": got, "fifo": FIFO}), flush=True)
os._exit(0)
"""
_PAGE = """
    const [port, done] = arguments;
    const pad = document.createElement("div");
    pad.style.cssText = "position:fixed;left:0;top:0;width:100vw;height:100vh;touch-action:none";
    document.body.appendChild(pad);
    const ws = new WebSocket(`ws://127.0.0.1:${port}/ws`);
    const now = () => performance.timeOrigin + performance.now();
    let n = 0;
    ws.onmessage = (e) => { const m = JSON.parse(e.data);
      if (m.type === "clock") ws.send(JSON.stringify({ type: "clock", k: m.k, b: now() })); };
    const MOVE = "onpointerrawupdate" in window ? "pointerrawupdate" : "pointermove";
    pad.addEventListener(MOVE, (e) => {
      const events = e.getCoalescedEvents ? e.getCoalescedEvents() : [e];
      const last = events.length ? events[events.length - 1] : e;
      if (ws.readyState === WebSocket.OPEN)
        ws.send(`{"type":"input","n":${n++},"t":${performance.timeOrigin + last.timeStamp},"s":${now()},"x":${last.clientX}}`);
    });
    ws.onopen = () => done(true);"""


def _priority() -> int:
    """The SCHED_FIFO priority of the console's server threads (0: normal scheduling), as raise_priority sets it."""
    from common.rtloop import HELPER_RT_PRIORITY, rt_priority_from_env

    return HELPER_RT_PRIORITY if rt_priority_from_env() > HELPER_RT_PRIORITY else 0


def _start(script: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", script, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)


def _end(p: subprocess.Popen) -> dict:
    out = p.communicate(input="", timeout=30)[0].strip().splitlines()
    return json.loads(out[-1]) if out else {}


def chain_ms(driver, n: int, period_s: float, tick_s: float, seed: int = 2) -> dict[str, np.ndarray]:
    """``n`` DevTools mouse moves at ``period_s`` through the bare chain (module docstring): per sample that
    reached the subscriber, each hop and the total in ms."""
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = _start(_ZENOH, "router", endpoint)
    procs = [router]
    try:
        if router.stdout.readline().strip() != "ready":
            raise SystemExit("console_chain: the bare zenoh router did not start")
        prio = str(_priority())
        sink = _start(_SINK, endpoint, prio)
        procs.append(sink)
        if sink.stdout.readline().strip() != "ready":
            raise SystemExit("console_chain: the bare subscriber did not start")
        server = _start(_SERVER, endpoint, repr(CLOCK_PERIOD_S), prio)
        procs.append(server)
        port = int(server.stdout.readline())
        driver.get(f"http://127.0.0.1:{port}/")
        driver.set_script_timeout(30.0)
        driver.execute_async_script(_PAGE, port)
        drag(driver, n, period_s)
        served = _end(server)
        sunk = _end(sink)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    h = chain_hops(served.get("arrivals", {}), sunk.get("got", {}), served.get("exchanges", []),
                   np.random.default_rng(seed).uniform(0.0, tick_s * 1e3, n + 1))
    if h["total"].size < n // 4:
        raise SystemExit(f"console_chain: {h['total'].size} samples of {n} mouse moves crossed the bare chain")
    h["fifo"] = np.asarray([bool(served.get("fifo")) and bool(sunk.get("fifo"))])
    return h


def chain_hops(arrivals: dict, got: dict, exchanges: list, tick_ms: np.ndarray) -> dict[str, np.ndarray]:
    """Per sample the server stamped (``arrivals``: n -> (event, send) on the page's clock and its arrival) and
    the subscriber received (``got``: n -> its arrival), in the server's order, each hop in ms, the page's times
    moved onto the host's clock by the clock exchange (s0, b, s1) of shortest round trip, plus the next draw of
    ``tick_ms`` (the wait for the master's tick) per sample."""
    if not exchanges:
        raise SystemExit("console_chain: no clock exchange with the bare page: no offset, no latency")
    s0, b, s1 = min(exchanges, key=lambda e: e[2] - e[0])
    offset = b - 0.5 * (s0 + s1)
    rows = [(*arrivals[k], got[k]) for k in arrivals if k in got]
    if not rows:
        raise SystemExit("console_chain: no sample crossed the bare chain")
    ev, snd, arr, sub = (np.asarray(c, dtype=float) for c in zip(*rows))
    tick = np.asarray(tick_ms[:ev.size], dtype=float)
    return {"page": snd - ev, "websocket": arr - (snd - offset), "zenoh": sub - arr, "tick": tick,
            "total": sub + tick - (ev - offset), "offset_ms": np.asarray([offset]),
            "uncertainty_ms": np.asarray([0.5 * (s1 - s0)])}


def chain(driver, n: int, period_s: float, tick_s: float) -> dict:
    """The chain's hops and total as p50/p99/max in ms, with the sample count and the clock offset used."""
    h = chain_ms(driver, n, period_s, tick_s)

    def st(x):
        return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)), "max": float(x.max())}

    return {**{k: st(h[k]) for k in ("page", "websocket", "zenoh", "tick", "total")}, "samples": int(h["total"].size),
            "messages": n, "offset_ms": float(h["offset_ms"][0]), "uncertainty_ms": float(h["uncertainty_ms"][0]),
            "sched_fifo": bool(h["fifo"][0])}
