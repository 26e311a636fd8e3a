"""The operator console's web server: the page over HTTP, its input and live view over one WebSocket.

    GET /              the page (static/index.html, console.js, console-draw.js: its drawing, in a worker where
                       the browser can, console.css; no build step, no CDN)
    GET /config.json   what the page maps and offers: the soft limits (the pad's edges), the arrow keys'
                       step, the wall, the delay profiles the selector switches to
    WS  /ws            page -> server (JSON, at most MAX_MESSAGE_BYTES each):
                         {"type": "input", "n": int, "t": event ms, "s": send ms, "x": target m}
                                                                   (controlling tab only; browser clock)
                         {"type": "estop"}                                              (any tab, never limited)
                         {"type": "arm"} | {"type": "profile", "name": str}             (controlling tab only)
                         {"type": "take"}                                               (take control)
                         {"type": "clock", "k": int, "b": browser ms}                   (the answer to a clock)
                       server -> page: {"type": "view", ...} at VIEW_HZ, {"type": "reply", ...} per request,
                         {"type": "clock", "k": int} at CLOCK_HZ to the controlling tab (timing.py: the page's
                         clock against ours, so that an input's times can be followed across the two)

The input stream the master takes (OperatorSample.n, master/operator_input.py: a sample not numbered above the
last one taken is stale) is numbered here, 0, 1, 2, ... for this console process across every tab: a page
numbers its own samples from 0 again when it is reloaded or another tab takes control, and the master would
otherwise refuse every sample of the new page until it had sent more than all earlier ones.

Bounds: the first tab to connect controls; another is read-only until it sends "take" (the previous one
is then told it lost control). Input above INPUT_RATE_HZ per tab (a token bucket, burst INPUT_BURST)
is dropped and counted, so a flood neither reaches the master nor delays the e-stop behind it; a
message over MAX_MESSAGE_BYTES closes the connection; at most MAX_CLIENTS tabs. Non-finite or
out-of-range values are refused (the master clamps the target to its soft limits again). The server
binds 127.0.0.1 and refuses a WebSocket whose Origin is not this server's (another site's page in the
same browser cannot drive the master); beyond loopback it serves only over TLS and asks for the token
printed with its URL.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import sys
import time
from importlib import resources
from pathlib import Path

from common.console.timing import ClockSync, InputTimes, percentile

MAX_MESSAGE_BYTES = 512
MAX_CLIENTS = 8
INPUT_RATE_HZ = 500.0
INPUT_BURST = 50.0
VIEW_HZ = 30.0
CLOCK_HZ = 5.0
STATIC = {"/": ("index.html", "text/html; charset=utf-8"), "/index.html": ("index.html", "text/html; charset=utf-8"),
          "/console.js": ("console.js", "text/javascript; charset=utf-8"),
          "/console-draw.js": ("console-draw.js", "text/javascript; charset=utf-8"),
          "/console.css": ("console.css", "text/css; charset=utf-8"),
          "/favicon.svg": ("favicon.svg", "image/svg+xml"), "/favicon.ico": ("favicon.svg", "image/svg+xml")}


def static_text(name: str) -> bytes:
    return resources.files("common.console").joinpath("static", name).read_bytes()


class TokenBucket:
    """At most ``rate`` per second, bursts of ``burst`` (times are given: no clock read here)."""

    def __init__(self, rate: float, burst: float):
        self.rate, self.burst = rate, burst
        self.tokens = burst
        self.t = None

    def take(self, now_s: float) -> bool:
        if self.t is not None:
            self.tokens = min(self.burst, self.tokens + (now_s - self.t) * self.rate)
        self.t = now_s
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class Client:
    def __init__(self, ws, cid: int):
        self.ws, self.id = ws, cid
        self.bucket = TokenBucket(INPUT_RATE_HZ, INPUT_BURST)
        self.dropped = 0
        self.refused = 0


class ConsoleServer:
    """``bridge``: a ConsoleBridge (or anything with its methods); ``config``: the /config.json dict."""

    def __init__(self, bridge, config: dict, host: str = "127.0.0.1", port: int = 0, ssl_context=None,
                 token: str | None = None):
        self.bridge, self.config = bridge, config
        self.host, self.port = host, port
        self.ssl_context, self.token = ssl_context, token
        self.clients: dict[int, Client] = {}
        self.controller: int | None = None
        self._next_id = 0
        self.inputs = 0
        self.inputs_dropped = 0
        self.refused = 0
        self.estops = 0
        self.handler_errors = 0  # tabs closed on an error of the server's (said on stderr)
        self.last_handler_error: str | None = None
        self.clock = ClockSync()
        self.times = InputTimes()  # per input: the page's event and send times, our arrival and put times
        self.url = ""
        self._server = None
        self._stop: asyncio.Event | None = None

    # ------------------------------------------------------------------ HTTP

    def _authorised(self, request) -> bool:
        if self.token is None:
            return True
        from urllib.parse import parse_qs, urlsplit

        given = parse_qs(urlsplit(request.path).query).get("token", [""])[0]
        return hmac.compare_digest(given.encode(), self.token.encode())

    def _process_request(self, connection, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        path = request.path.split("?", 1)[0]
        if not self._authorised(request):
            return connection.respond(403, "token required\n")
        if path == "/ws":
            origin = request.headers.get("Origin")
            host = request.headers.get("Host", "")
            if origin is None or origin.split("://", 1)[-1] != host:
                self.refused += 1
                return connection.respond(403, "origin refused\n")
            if len(self.clients) >= MAX_CLIENTS:
                return connection.respond(503, "too many consoles\n")
            return None
        if path == "/config.json":
            body, ctype = json.dumps(self.config).encode(), "application/json"
        elif path in STATIC:
            name, ctype = STATIC[path]
            body = static_text(name)
        else:
            return connection.respond(404, "not found\n")
        headers = Headers([("Content-Type", ctype), ("Content-Length", str(len(body))),
                           ("Cache-Control", "no-store"), ("X-Content-Type-Options", "nosniff"),
                           ("Content-Security-Policy", "default-src 'self'; connect-src 'self' ws: wss:")])
        return Response(200, "OK", headers, body)

    # ------------------------------------------------------------------ WebSocket

    async def _send(self, client: Client, message: dict) -> None:
        try:
            await client.ws.send(json.dumps(message))
        except Exception:  # a tab gone mid-send: its handler ends
            pass

    async def _handle(self, ws) -> None:
        cid = self._next_id
        self._next_id += 1
        client = Client(ws, cid)
        self.clients[cid] = client
        if self.controller is None:
            self.controller = cid
        await self._send(client, {"type": "hello", "id": cid, "control": self.controller == cid})
        from websockets.exceptions import ConnectionClosed

        try:
            async for raw in ws:
                await self._message(client, raw, time.time() * 1e3)
        except ConnectionClosed:  # the tab went, or broke the protocol (an oversized frame): its handler ends
            pass
        except Exception as e:  # a fault of ours: counted and said, the tab closed, the other tabs served on
            self.handler_errors += 1
            self.last_handler_error = f"{type(e).__name__}: {e}"
            print(f"teleop console: tab {cid} closed on an error: {self.last_handler_error}", file=sys.stderr,
                  flush=True)
            await ws.close(code=1011, reason="internal error")
        finally:
            del self.clients[cid]
            self.clock.forget(cid)
            if self.controller == cid:
                self.controller = None

    async def _message(self, client: Client, raw, arrival_ms: float) -> None:
        try:
            m = json.loads(raw)
        except (TypeError, ValueError):
            client.refused += 1
            return
        kind = m.get("type") if isinstance(m, dict) else None
        if kind == "estop":  # from any tab, never rate limited
            self.estops += 1
            self.bridge.engage()
            await self._send(client, {"type": "reply", "to": "estop", "ok": True, "text": "e-stop sent"})
            return
        in_control = self.controller == client.id
        if kind == "input":
            if not in_control:
                client.refused += 1
                return
            if not client.bucket.take(time.monotonic()):
                client.dropped += 1
                self.inputs_dropped += 1
                return
            n, t, sent, x = m.get("n"), m.get("t"), m.get("s"), m.get("x")
            if not (type(n) is int and 0 <= n < 1 << 53 and _time_ms(t) and _time_ms(sent)
                    and isinstance(x, (int, float)) and math.isfinite(x) and abs(x) <= 1.0):
                client.refused += 1
                return
            stream_n = self.inputs  # the console's own numbering, across tabs (the page's n restarts with it)
            self.inputs += 1
            self.bridge.put_input(stream_n, float(t), float(x))
            self.times.add(client.id, stream_n, float(t), float(sent), arrival_ms, time.time() * 1e3)
            return
        if kind == "clock":
            if not self.clock.answer(client.id, m.get("k"), m.get("b"), arrival_ms):
                client.refused += 1
            return
        if kind == "take":
            old = self.clients.get(self.controller) if self.controller is not None else None
            self.controller = client.id
            if old is not None and old is not client:
                await self._send(old, {"type": "control", "control": False})
            await self._send(client, {"type": "control", "control": True})
            return
        if kind in ("arm", "profile"):
            if not in_control:
                await self._send(client, {"type": "reply", "to": kind, "ok": False,
                                          "text": "read-only: take control first"})
                return
            if kind == "arm":
                await asyncio.to_thread(self.bridge.arm)
                await self._send(client, {"type": "reply", "to": "arm", "ok": True, "text": "release and arm sent"})
                return
            name = m.get("name")
            specs = {p["name"]: p["spec"] for p in self.config.get("profiles", [])}
            if name not in specs:
                await self._send(client, {"type": "reply", "to": "profile", "ok": False, "text": "unknown profile"})
                return
            ok, text = await asyncio.to_thread(self.bridge.set_profile, specs[name])
            await self._send(client, {"type": "reply", "to": "profile", "ok": ok, "text": text})
            return
        client.refused += 1

    async def _clock(self) -> None:
        """A clock exchange with the controlling tab at CLOCK_HZ (timing.ClockSync)."""
        while True:
            await asyncio.sleep(1.0 / CLOCK_HZ)
            c = self.clients.get(self.controller) if self.controller is not None else None
            if c is not None:
                await self._send(c, {"type": "clock", "k": self.clock.ask(c.id, time.time() * 1e3)})

    async def _broadcast(self) -> None:
        period = 1.0 / VIEW_HZ
        while True:
            await asyncio.sleep(period)
            if not self.clients:
                continue
            view = self.bridge.view()
            for c in list(self.clients.values()):
                await self._send(c, {"type": "view", "control": self.controller == c.id, **view})

    # ------------------------------------------------------------------ run

    async def serve(self, ready=None, duration_s: float | None = None) -> None:
        from websockets.asyncio.server import serve

        self._stop = asyncio.Event()
        async with serve(self._handle, self.host, self.port, process_request=self._process_request,
                         max_size=MAX_MESSAGE_BYTES, max_queue=64, ssl=self.ssl_context, compression=None) as server:
            self._server = server
            port = server.sockets[0].getsockname()[1]
            scheme = "https" if self.ssl_context is not None else "http"
            self.url = f"{scheme}://{self.host}:{port}/" + (f"?token={self.token}" if self.token else "")
            if ready is not None:
                ready(self.url)
            tasks = [asyncio.create_task(self._broadcast()), asyncio.create_task(self._clock())]
            try:
                if duration_s is None:
                    await self._stop.wait()
                else:
                    try:
                        await asyncio.wait_for(self._stop.wait(), duration_s)
                    except asyncio.TimeoutError:
                        pass
            finally:
                for task in tasks:
                    task.cancel()

    def stop(self) -> None:
        if self._stop is not None:
            self._stop.set()

    def counts(self) -> dict:
        """The counts, and per hop of an input (timing.InputTimes.hops) its p50 and p99 in ms."""
        hops = self.times.hops(self.clock)
        out = {"inputs": self.inputs, "inputs_dropped": self.inputs_dropped, "estops": self.estops,
               "handler_errors": self.handler_errors,
               "refused_origin": self.refused, "refused_messages": sum(c.refused for c in self.clients.values()),
               "refused_clock": self.clock.refused}
        for hop, xs in hops.items():
            out[f"{hop}_p50_ms"], out[f"{hop}_p99_ms"] = percentile(xs, 0.5), percentile(xs, 0.99)
        return out

    def record(self) -> dict:
        """What the run keeps of the console (console-input.json): the counts, per input its times, the clock."""
        return {"role": "console", **self.counts(), **self.times.to_dict(self.clock)}


def raise_priority() -> bool:
    """The console's threads under SCHED_FIFO at the loops' helper priority (common.rtloop.HELPER_RT_PRIORITY,
    below every loop's), where TELEOP_RT_PRIORITY asks for real-time loops and the process may: an input sample
    then waits for no ordinary process of the machine, on its way from the page's socket to its zenoh put.
    Called on the thread that will run the server's event loop before the console opens its zenoh session (its
    threads, and those the loop starts, inherit the policy) and after the system's processes were started (they
    set their own). Input is bounded before it costs anything (MAX_MESSAGE_BYTES, the token bucket), and the
    kernel's RT throttling bounds the rest. Returns the policy it replaced (for restore_priority, before the
    run's outputs are written), None if nothing changed."""
    from common.rtloop import HELPER_RT_PRIORITY, rt_priority_from_env, set_thread_fifo

    if rt_priority_from_env() <= HELPER_RT_PRIORITY:
        return None
    return set_thread_fifo(HELPER_RT_PRIORITY)


def restore_priority(policy) -> None:
    if policy is not None:
        from common.rtloop import restore_thread_policy

        restore_thread_policy(policy)


def _time_ms(t) -> bool:
    return isinstance(t, (int, float)) and not isinstance(t, bool) and 0 <= t <= 1e13


def ssl_context_from(cert: Path, key: Path):
    import ssl

    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    ctx.load_cert_chain(cert, key)
    return ctx
