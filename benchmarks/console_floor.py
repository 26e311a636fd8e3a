"""The machine's floor under the console's input latency: the same hops with none of our code in them.

Measured in the console benchmark's own run, before the console starts, at the drag's rate (one message per
MOVE_PERIOD_S of benchmarks/console_latency.py):

    input       the same headless chromium, on an empty page with one full-page element: DevTools mouse moves
                (a drag, as the console's benchmark sends them), the listener the console's pad uses
                (pointerrawupdate where the browser has it, the coalesced events' last) sending a JSON message
                over a WebSocket as the console's page does; from the event's timeStamp to its handler, on the
                page's clock (the browser's own input path: its compositor and main thread)
    websocket   the same headless chromium, on an empty page of a bare echo server (a separate Python process
                with the websockets package only, asyncio, as the console's server), sends a timestamp over a
                WebSocket to it;
                one way = round trip / 2, on the page's own clock (no offset involved)
    zenoh       a bare zenoh router and two bare client sessions (separate processes, the zenoh package
                only, express, REAL_TIME as the console's publisher): ping puts its time, pong puts it back
                at once; one way = round trip / 2 (one clock)
    tick        the master takes a sample at the start of its next 1 kHz tick: a uniform wait in [0, T)

    floor       the sum of the four drawn independently (N_DRAWS draws): the latency a console made of
                nothing but these hops would have here; its p99 is what the benchmark sets the console's p99
                beside

A one-way figure taken as half a round trip hides any asymmetry; on loopback both halves cross the same
kernel and processes. The bare router runs in open mode (no TLS, no access control): the authenticated
default's TLS adds its own microseconds on top, part of the console's excess.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time

import numpy as np

N_DRAWS = 200_000
# the bare servers' HTTP answer: an empty page of the same origin (the browser refuses a blank page's local socket)
BARE_PAGE = r"""
from websockets.datastructures import Headers
from websockets.http11 import Response
def page(connection, request):
    if request.path != "/ws":
        body = b"<!doctype html><title>bare</title>"
        return Response(200, "OK", Headers([("Content-Type", "text/html"), ("Content-Length", str(len(body)))]), body)
"""
_ECHO = r"""
import asyncio, sys
from websockets.asyncio.server import serve
async def echo(ws):
    async for m in ws:
        await ws.send(m)
""" + BARE_PAGE + r"""
async def main():
    async with serve(echo, "127.0.0.1", 0, compression=None, process_request=page) as s:
        print(s.sockets[0].getsockname()[1], flush=True)
        await asyncio.Future()
asyncio.run(main())
"""
_ZENOH = r"""
import json, os, sys, threading, time, zenoh
role, endpoint = sys.argv[1], sys.argv[2]
conf = zenoh.Config()
conf.insert_json5("mode", json.dumps("router" if role == "router" else "client"))
conf.insert_json5("scouting/multicast/enabled", "false")
if role == "router":
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
else:
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
s = zenoh.open(conf)
rt = dict(congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.REAL_TIME, express=True)
if role == "router":
    print("ready", flush=True); sys.stdin.read()
elif role == "pong":
    back = s.declare_publisher("floor/pong", **rt)
    sub = s.declare_subscriber("floor/ping", lambda m: back.put(m.payload.to_bytes()))
    print("ready", flush=True); sys.stdin.read()
else:
    n, period = int(sys.argv[3]), float(sys.argv[4])
    rtt, got = [], threading.Event()
    def on(m):
        rtt.append(time.time() - float(m.payload.to_string())); got.set()
    sub = s.declare_subscriber("floor/pong", on)
    pub = s.declare_publisher("floor/ping", **rt)
    t_end = time.time() + 10.0
    while not got.is_set() and time.time() < t_end:  # until the route through the router stands
        pub.put(repr(time.time())); got.wait(0.05)
    rtt.clear()
    for _ in range(n):
        pub.put(repr(time.time())); time.sleep(period)
    time.sleep(0.2)
    print(json.dumps(rtt), flush=True)
    os._exit(0)  # without waiting for the session's threads
"""


class Mouse:
    """Mouse events straight into the page through the DevTools protocol, as a device's arrive: sent at once, not
    waiting for the browser's acknowledgement (chromedriver's own commands wait for it, which would pace the
    drag by the page's load instead of a mouse's rate)."""

    def __init__(self, driver):
        import urllib.request

        from websockets.sync.client import connect

        addr = driver.capabilities["goog:chromeOptions"]["debuggerAddress"]
        with urllib.request.urlopen(f"http://{addr}/json") as f:
            page = next(t for t in json.load(f) if t["type"] == "page")
        self.ws = connect(page["webSocketDebuggerUrl"], max_size=None)
        self.acks = 0
        self._id = 0
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for _ in self.ws:
                self.acks += 1
        except Exception:  # the browser closed its end
            pass

    def send(self, kind: str, x: float, y: float, pressed: bool = True) -> None:
        """``kind`` mouseMoved/mousePressed/mouseReleased; ``pressed``: the left button is down (during the drag)."""
        self._id += 1
        down = pressed and kind != "mouseReleased"
        self.ws.send(json.dumps({"id": self._id, "method": "Input.dispatchMouseEvent", "params": {
            "type": kind, "x": x, "y": y, "button": "left" if pressed else "none", "buttons": 1 if down else 0,
            "clickCount": 0 if kind == "mouseMoved" else 1}}))

    def close(self) -> None:
        self.ws.close()


def drag(driver, n: int, period_s: float) -> None:
    """``n`` DevTools mouse moves at ``period_s`` (paced on the clock, not by the page) across a full-page bare
    page, left button down: between 20 % and 80 % of its width and back, 100 moves each way; then 0.3 s for the
    last events' way."""
    mouse = Mouse(driver)
    try:
        w = driver.execute_script("return window.innerWidth")
        x0, x1 = 0.2 * w, 0.8 * w
        mouse.send("mousePressed", x0, 100.0)
        t_next = time.perf_counter()
        for i in range(n):
            u = (i % 100) / 100.0
            mouse.send("mouseMoved", x0 + (x1 - x0) * (u if (i // 100) % 2 == 0 else 1.0 - u), 100.0)
            t_next += period_s
            time.sleep(max(0.0, t_next - time.perf_counter()))
        mouse.send("mouseReleased", x0, 100.0, pressed=False)
        time.sleep(0.3)
    finally:
        mouse.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def input_event_ms(driver, n: int, period_s: float) -> np.ndarray:
    """From a mouse event's timeStamp to its handler on a bare page (the event the console listens to, the
    coalesced events' last, a JSON message sent over a WebSocket from the handler as the console's page does),
    for ``n`` DevTools mouse moves at ``period_s``, ms on the page's own clock."""
    echo = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    try:
        port = int(echo.stdout.readline())
        driver.get(f"http://127.0.0.1:{port}/")
        driver.set_script_timeout(30.0)
        driver.execute_async_script("""
            const [port, done] = arguments;
            const pad = document.createElement("div");
            pad.style.cssText = "position:fixed;left:0;top:0;width:100vw;height:100vh;touch-action:none";
            document.body.appendChild(pad);
            window.__delays = [];
            const ws = new WebSocket(`ws://127.0.0.1:${port}/ws`);
            const MOVE = "onpointerrawupdate" in window ? "pointerrawupdate" : "pointermove";
            pad.addEventListener(MOVE, (e) => {
              const events = e.getCoalescedEvents ? e.getCoalescedEvents() : [e];
              const last = events.length ? events[events.length - 1] : e;
              const t = performance.timeOrigin + last.timeStamp;
              if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: "input", t: t, x: last.clientX }));
              window.__delays.push(performance.now() - last.timeStamp);
            });
            ws.onopen = () => done(true);""", port)
        drag(driver, n, period_s)
        delays = driver.execute_script("return window.__delays")
    finally:
        echo.kill()
        echo.wait()
    if len(delays) < n // 4:
        raise SystemExit(f"console_floor: {len(delays)} input events of {n} mouse moves reached the bare page")
    return np.asarray(delays, dtype=float)


def websocket_one_way_ms(driver, n: int, period_s: float) -> np.ndarray:
    """Half the round trips of ``n`` messages from the browser to a bare echo server, ms."""
    echo = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    try:
        port = int(echo.stdout.readline())
        driver.get(f"http://127.0.0.1:{port}/")
        driver.set_script_timeout(60.0 + 3 * n * period_s)
        rtt = driver.execute_async_script("""
            const [port, n, period, done] = arguments;
            const ws = new WebSocket(`ws://127.0.0.1:${port}/ws`), out = [];
            ws.onmessage = (e) => { out.push(performance.now() - Number(e.data)); if (out.length === n) done(out); };
            ws.onopen = () => { let i = 0; const t = setInterval(() => {
                ws.send(String(performance.now())); if (++i === n) clearInterval(t); }, period); };
            setTimeout(() => done(out), 5000 + 3 * n * period);""", port, n, period_s * 1e3)
    finally:
        echo.kill()
        echo.wait()
    if len(rtt) < n // 2:
        raise SystemExit(f"console_floor: {len(rtt)} of {n} WebSocket echoes came back")
    return 0.5 * np.asarray(rtt, dtype=float)


def zenoh_one_way_ms(n: int, period_s: float) -> np.ndarray:
    """Half the round trips of ``n`` puts between two bare zenoh clients through a bare router, ms."""
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    procs = []
    try:
        for role in ("router", "pong"):
            p = subprocess.Popen([sys.executable, "-c", _ZENOH, role, endpoint], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, text=True)
            procs.append(p)
            if p.stdout.readline().strip() != "ready":
                raise SystemExit(f"console_floor: the bare zenoh {role} did not start")
        ping = subprocess.run([sys.executable, "-c", _ZENOH, "ping", endpoint, str(n), str(period_s)],
                              capture_output=True, text=True, timeout=60 + 2 * n * period_s)
    finally:
        for p in procs:
            p.kill()
            p.wait()
    rtt = json.loads(ping.stdout.strip().splitlines()[-1]) if ping.stdout.strip() else []
    if len(rtt) < n // 2:
        raise SystemExit(f"console_floor: {len(rtt)} of {n} zenoh round trips came back\n{ping.stderr[-1000:]}")
    return 500.0 * np.asarray(rtt, dtype=float)


def floor(driver, n: int, period_s: float, tick_s: float, seed: int = 1) -> dict:
    """The four hops alone and their sum (module docstring), each as p50/p99/max in ms."""
    inp = input_event_ms(driver, n, period_s)
    ws = websocket_one_way_ms(driver, n, period_s)
    zn = zenoh_one_way_ms(n, period_s)
    rng = np.random.default_rng(seed)
    total = (rng.choice(inp, N_DRAWS) + rng.choice(ws, N_DRAWS) + rng.choice(zn, N_DRAWS)
             + rng.uniform(0.0, tick_s * 1e3, N_DRAWS))

    def st(x):
        return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)), "max": float(x.max())}

    return {"input": st(inp), "websocket": st(ws), "zenoh": st(zn), "tick": st(rng.uniform(0.0, tick_s * 1e3, N_DRAWS)),
            "floor": st(total), "messages": n}
