"""common/console/server.py with a stand-in for the zenoh bridge: the page's input path is bounded (rate, size,
origin), a second tab is read-only until it takes control, and the e-stop goes through while input floods."""

from __future__ import annotations

import asyncio
import json
import time

import pytest

websockets = pytest.importorskip("websockets")

from common.console.server import INPUT_BURST, INPUT_RATE_HZ, MAX_MESSAGE_BYTES, ConsoleServer, TokenBucket  # noqa: E402


class FakeBridge:
    def __init__(self):
        self.inputs: list[tuple] = []
        self.engages: list[float] = []
        self.arms = 0

    def put_input(self, n, t, x):
        self.inputs.append((n, t, x))

    def engage(self):
        self.engages.append(time.monotonic())

    def arm(self):
        self.arms += 1

    def set_profile(self, spec):
        return True, f"both: {spec}"

    def view(self):
        return {"values": {"target": 0.0}, "ok": True, "estop": False, "latch": 0, "mode": 0, "status": "fine",
                "alive": []}


CONFIG = {"scenario": "x", "soft_min_m": -0.05, "soft_max_m": 0.05, "profiles": [{"name": "20 ms",
                                                                                   "spec": "constant base=20ms"}]}


async def _with_server(body):
    from websockets.asyncio.client import connect

    bridge = FakeBridge()
    server = ConsoleServer(bridge, CONFIG)
    ready = asyncio.get_running_loop().create_future()
    task = asyncio.create_task(server.serve(ready=ready.set_result))
    url = await ready
    port = int(url.rsplit(":", 1)[1].strip("/"))
    origin = f"http://127.0.0.1:{port}"

    def client(**kw):
        return connect(f"ws://127.0.0.1:{port}/ws", origin=kw.pop("origin", origin), **kw)

    try:
        await body(client, bridge, server)
    finally:
        server.stop()
        await task


async def _until(ws, kind: str, timeout_s: float = 5.0) -> dict:
    t_end = time.monotonic() + timeout_s
    while True:
        m = json.loads(await asyncio.wait_for(ws.recv(), max(0.01, t_end - time.monotonic())))
        if m.get("type") == kind or m.get("to") == kind:
            return m


def test_token_bucket():
    b = TokenBucket(10.0, 2.0)
    assert b.take(0.0) and b.take(0.0) and not b.take(0.0)
    assert not b.take(0.05) and b.take(0.1)


def test_a_second_tab_is_read_only_until_it_takes_control():
    async def body(client, bridge, server):
        async with client() as a, client() as b:
            assert json.loads(await a.recv())["control"] is True
            assert json.loads(await b.recv())["control"] is False
            await b.send(json.dumps({"type": "input", "n": 0, "t": 1e12, "s": 1e12, "x": 0.01}))
            await b.send(json.dumps({"type": "arm"}))
            assert (await _until(b, "arm"))["ok"] is False
            assert bridge.inputs == [] and bridge.arms == 0
            await b.send(json.dumps({"type": "take"}))
            assert (await _until(a, "control"))["control"] is False
            await b.send(json.dumps({"type": "input", "n": 1, "t": 1e12, "s": 1e12, "x": 0.01}))
            await a.send(json.dumps({"type": "input", "n": 2, "t": 1e12, "s": 1e12, "x": 0.02}))  # a is read-only now
            await b.send(json.dumps({"type": "profile", "name": "20 ms"}))
            assert (await _until(b, "profile"))["ok"] is True
            assert bridge.inputs == [(0, 1e12, 0.01)]

    asyncio.run(_with_server(body))


def test_the_master_stream_is_numbered_across_tabs_so_a_reloaded_page_is_not_stale():
    """A page numbers its samples from 0 again when reloaded (a new tab); the stream the master takes goes on
    from where the last tab left it (master/operator_input.py refuses a number not above the last one taken)."""
    async def body(client, bridge, server):
        async with client() as a:
            await a.recv()
            for n in range(3):
                await a.send(json.dumps({"type": "input", "n": n, "t": 1e12, "s": 1e12, "x": 0.001 * n}))
            await a.send(json.dumps({"type": "estop"}))
            await _until(a, "estop")
        async with client() as b:  # the reloaded page: the first to connect now, in control, from n = 0 again
            assert json.loads(await b.recv())["control"] is True
            for n in range(2):
                await b.send(json.dumps({"type": "input", "n": n, "t": 1e12, "s": 1e12, "x": 0.01 + 0.001 * n}))
            await b.send(json.dumps({"type": "estop"}))
            await _until(b, "estop")
        assert [i[0] for i in bridge.inputs] == [0, 1, 2, 3, 4]
        assert [i[2] for i in bridge.inputs] == [0.0, 0.001, 0.002, 0.01, 0.011]

    asyncio.run(_with_server(body))


def test_bad_values_are_refused_and_an_oversize_message_closes_the_tab():
    async def body(client, bridge, server):
        async with client() as a:
            await a.recv()
            for bad in ({"type": "input", "n": -1, "t": 1e12, "s": 1e12, "x": 0.0}, {"type": "input", "n": 1, "t": 1e12, "s": 1e12, "x": 2.0},
                        {"type": "input", "n": 1, "t": 1e12, "s": 1e12, "x": "0.1"},
                        {"type": "input", "n": 1, "t": 1e12, "x": 0.0}, {"type": "input", "n": 1, "t": 1e12, "s": True,
                                                                        "x": 0.0}, {"type": "nonsense"}):
                await a.send(json.dumps(bad))
            await a.send("not json")
            await a.send(json.dumps({"type": "input", "n": 5, "t": 1e12, "s": 1e12, "x": 0.001}))
            await asyncio.sleep(0.2)
            assert bridge.inputs == [(0, 1e12, 0.001)]
            await a.send("x" * (MAX_MESSAGE_BYTES + 1))
            with pytest.raises(websockets.ConnectionClosed):
                for _ in range(100):
                    await asyncio.wait_for(a.recv(), 5.0)

    asyncio.run(_with_server(body))


def test_the_clock_exchange_gives_the_pages_offset_and_each_input_its_times():
    from common.console.server import CLOCK_HZ

    async def body(client, bridge, server):
        async with client() as a:
            await a.recv()
            skew_ms = 12_345.0  # the page's clock runs this far ahead of ours
            for _ in range(3):
                m = await _until(a, "clock", 5.0 / CLOCK_HZ)
                await a.send(json.dumps({"type": "clock", "k": m["k"], "b": time.time() * 1e3 + skew_ms}))
            await a.send(json.dumps({"type": "clock", "k": 10**6, "b": 1e12}))  # nothing asked: refused
            now = time.time() * 1e3 + skew_ms
            await a.send(json.dumps({"type": "input", "n": 1, "t": now - 2.0, "s": now, "x": 0.0}))
            for _ in range(100):
                if server.inputs:
                    break
                await asyncio.sleep(0.01)
            offset, within = server.clock.offset(0)
            assert abs(offset - skew_ms) <= within + 0.5 and within < 50.0
            c = server.counts()
            assert c["refused_clock"] == 1 and c["inputs"] == 1
            assert 2.0 - within - 0.5 <= c["console_p50_ms"] < 2.0 + within + 50.0  # event -> put: 2 ms ago
            assert abs(c["page_p50_ms"] - 2.0) < 1e-6
            rec = server.record()
            assert rec["columns"]["n"] == [0] and len(rec["clock_exchanges"]) == 3

    asyncio.run(_with_server(body))


def test_another_origin_is_refused():
    async def body(client, bridge, server):
        with pytest.raises(websockets.InvalidStatus):
            async with client(origin="http://evil.example"):
                pass
        assert server.refused == 1

    asyncio.run(_with_server(body))


def test_the_estop_goes_through_while_input_floods_and_the_flood_is_bounded():
    async def body(client, bridge, server):
        async with client() as a:
            await a.recv()
            t0 = time.monotonic()
            flood = [json.dumps({"type": "input", "n": i, "t": 1e12, "s": 1e12, "x": 0.0}) for i in range(5000)]
            for i, m in enumerate(flood):
                await a.send(m)
                if i == 2500:
                    t_estop = time.monotonic()
                    await a.send(json.dumps({"type": "estop"}))
            await _until(a, "estop", 10.0)
            elapsed = time.monotonic() - t0
            assert len(bridge.engages) == 1
            # the flood reached the master at most at the bucket's rate
            assert len(bridge.inputs) <= INPUT_BURST + INPUT_RATE_HZ * elapsed + 1
            assert server.inputs_dropped >= 5000 - len(bridge.inputs)
            assert bridge.engages[0] - t_estop < 2.0

    asyncio.run(_with_server(body))


def test_an_error_of_the_server_closes_that_tab_loudly_and_the_others_are_served_on(capsys):
    """A fault in the server's own handling (here the bridge's e-stop raising) is not swallowed: the tab is closed
    with 1011, the error counted and said on stderr; another tab's input still goes through."""

    async def body(client, bridge, server):
        def broken():
            raise RuntimeError("bridge down")

        async with client() as a, client() as b:
            await _until(a, "hello")
            await _until(b, "hello")
            bridge.engage = broken
            await a.send(json.dumps({"type": "estop"}))
            with pytest.raises(websockets.ConnectionClosed) as closed:
                for _ in range(100):
                    await asyncio.wait_for(a.recv(), 5.0)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1011
            assert server.counts()["handler_errors"] == 1
            assert server.last_handler_error == "RuntimeError: bridge down"
            await b.send(json.dumps({"type": "take"}))
            await _until(b, "control")
            await b.send(json.dumps({"type": "input", "n": 1, "t": 1e12, "s": 1e12, "x": 0.002}))
            t_end = time.monotonic() + 5.0
            while not bridge.inputs and time.monotonic() < t_end:
                await asyncio.sleep(0.01)
            assert bridge.inputs == [(0, 1e12, 0.002)]

    asyncio.run(_with_server(body))
    assert "tab 0 closed on an error: RuntimeError: bridge down" in capsys.readouterr().err


def test_the_page_and_its_icon_are_served():
    import urllib.request

    async def body(client, bridge, server):
        async with client() as a:
            await a.recv()
            port = a.remote_address[1]
            for path, ctype in (("/", "text/html"), ("/favicon.ico", "image/svg+xml"), ("/favicon.svg", "image/svg+xml")):
                r = await asyncio.to_thread(urllib.request.urlopen, f"http://127.0.0.1:{port}{path}", timeout=5)
                assert r.status == 200 and r.headers["Content-Type"].startswith(ctype), (path, r.headers)
                assert len(r.read()) > 100

    asyncio.run(_with_server(body))
