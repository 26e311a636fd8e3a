"""A router's client sends its telemetry on a zenoh session of its own (common.transport.endpoint), so that no
command waits behind a telemetry batch on the one link a client session has; a peer keeps one session.
Over loopback against a router in this process; both sessions' samples arrive, and close() ends both."""

from __future__ import annotations

import queue
import time

from common.lab.harness.processes import free_port
from common.transport.config import make_config
from common.transport.endpoint import Endpoint
from common.transport.keys import Keys


def _router(port: int):
    import zenoh

    return zenoh.open(make_config("router", [f"tcp/127.0.0.1:{port}"], warn=False))


def _received(q: queue.Queue, n: int, timeout_s: float = 10.0) -> list[str]:
    got, t_end = [], time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < t_end:
        try:
            got.append(q.get(timeout=0.05))
        except queue.Empty:
            pass
    return got


def test_a_client_publishes_telemetry_on_a_second_session_and_closes_both():
    port = free_port()
    router = _router(port)
    keys = Keys("telsession")
    q: queue.Queue = queue.Queue()
    eps: list = []
    try:
        sink = Endpoint("viz", keys, make_config("client", None, [f"tcp/127.0.0.1:{port}"], warn=False), watch=False)
        eps.append(sink)
        sink.subscribe_callback(f"{keys.prefix}/**", lambda s: q.put(str(s.key_expr)))
        ep = Endpoint("master", keys, make_config("client", None, [f"tcp/127.0.0.1:{port}"], warn=False),
                      watch=False)
        eps.append(ep)
        assert ep.separate_telemetry
        cmd = ep.publisher(keys.raw_command)
        tel = ep.telemetry_publisher(keys.telemetry("master"))
        assert ep._bulk is not None and str(ep._bulk.zid()) != str(ep.session.zid())
        t_end = time.monotonic() + 10
        while not (cmd.matching_status.matching and tel.matching_status.matching):
            assert time.monotonic() < t_end, "the sink's subscriber never matched"
            time.sleep(0.02)
        for _ in range(5):
            cmd.put(b"c")
            tel.put(b"t" * 1000)
        got = _received(q, 10)
        assert got.count(keys.raw_command) == 5 and got.count(keys.telemetry("master")) == 5, got
        assert ep.counts()["publishers"][keys.telemetry("master")]["puts"] == 5
        bulk = ep._bulk
        ep.close()
        assert bulk.is_closed() and ep.session.is_closed()
    finally:
        for e in reversed(eps):
            e.close()
        router.close()


def test_a_peer_keeps_its_telemetry_on_its_one_session():
    ep = Endpoint("master", Keys("telsession2"), make_config("peer", None, None, warn=False), watch=False)
    try:
        assert not ep.separate_telemetry
        ep.telemetry_publisher(ep.keys.telemetry("master"))
        assert ep._bulk is None
    finally:
        ep.close()
