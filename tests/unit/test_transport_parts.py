"""common.transport's parts without a network: keys and bounds, inboxes, the telemetry writer thread, the row
spool after a crash (issue 14)."""

from __future__ import annotations

import os
import threading

import numpy as np

from zenoh_fakes import FakeSample

from common.transport.inbox import ChannelInbox, Inbox
from common.transport.keys import Keys, payload_limit, qos
from common.transport.telemetry import TelemetryBatcher
from common.transport.spool import RowSpool, read_rows


def test_every_key_has_a_class_a_bound_and_a_qos():
    k = Keys("lab1")
    assert k.estop_engage("desk") == "teleop/lab1/estop/engage/desk" and k.arm("desk") == "teleop/lab1/arm/desk"
    assert k.estop_all == "teleop/lab1/estop/**" and k.netem_control == "teleop/lab1/netem/control"
    for key, limit, prio, cc, express in ((k.raw_command, 1024, "REAL_TIME", "DROP", True),
                                         (k.state, 1024, "REAL_TIME", "DROP", True),
                                         (k.estop_release("desk"), 1024, "REAL_TIME", "DROP", True),
                                         (k.telemetry("slave"), 256 * 1024, "DATA_LOW", "DROP", False),
                                         (k.netem_status, 16 * 1024, "DATA", "BLOCK", False)):
        q = qos(key)
        assert payload_limit(key) == limit and (q.priority, q.congestion, q.express) == (prio, cc, express), key
    import pytest

    with pytest.raises(ValueError):
        k.arm("a/b")


def _Sample(n, key="test/key"):
    return FakeSample(b"x" * n, key)


def test_inboxes_drop_oversize_before_copying():
    box = Inbox(max_payload=100)
    big = _Sample(101)
    box.push(_Sample(100))
    box.push(big)
    assert [len(d) for _t, d in box.drain()] == [100] and box.counts() == {"received": 1, "oversize": 1}
    assert not big.payload.copied

    class Sub:
        def __init__(self, items):
            self.items = list(items)

        def try_recv(self):
            return self.items.pop(0) if self.items else None

    ch = ChannelInbox(Sub([_Sample(10), _Sample(5000), _Sample(20)]), max_payload=1024)
    assert [len(d) for _t, d in ch.drain()] == [10, 20] and ch.oversize == 1


def test_telemetry_batcher_never_waits_and_counts_drops_and_failures(tmp_path):
    gate = threading.Event()
    published = []

    def publish(data):
        gate.wait(5)  # a stuck link: the writer waits, the loop must not
        if len(published) == 1:
            published.append(None)
            raise RuntimeError("put failed")
        published.append(data)

    b = TelemetryBatcher("slave", ("tick", "x"), publish, batch=2, keep=True, spool_dir=tmp_path, queue_batches=3)
    import time

    t0 = time.perf_counter()
    for k in range(20):  # 10 batches: 1 in the writer, 3 queued, 6 dropped
        b.add((float(k), 1.0))
    assert time.perf_counter() - t0 < 0.5
    gate.set()
    s = b.series()
    c = b.counts()
    assert c["batches"] == 10 and c["dropped_batches"] + c["published"] + c["publish_failed"] == 10
    assert c["dropped_batches"] >= 5 and c["publish_failed"] == 1 and "put failed" in c["last_error"]
    assert s["tick"].size == 2 * (10 - c["dropped_batches"])  # the spool has what was not dropped


def test_row_spool_survives_a_partial_last_row(tmp_path):
    sp = RowSpool(("a", "b", "c"), tmp_path, "slave", {"experiment": "x"})
    sp.append(np.arange(12.0).reshape(4, 3))
    path = sp.path
    os.write(os.open(path, os.O_WRONLY | os.O_APPEND), b"\x00" * 13)  # a kill in the middle of a write
    cols, meta = read_rows(path)
    assert cols["a"].tolist() == [0.0, 3.0, 6.0, 9.0] and meta == {"experiment": "x"}
    assert sp.read().shape == (4, 3)


def test_keyed_inbox_bounds_payload_and_count_and_keeps_the_keys():
    from common.transport.inbox import KeyedInbox

    Keyed = _Sample

    box = KeyedInbox(max_payload=64, capacity=3)
    assert box.drain_keyed() == []
    big = Keyed(65, "teleop/x/arm/a")
    box.push(big)
    for i in range(5):
        box.push(Keyed(10 + i, f"teleop/x/estop/engage/s{i}"))
    assert not big.payload.copied
    assert [(k, len(d)) for k, d in box.drain_keyed()] == [("teleop/x/estop/engage/s2", 12),
                                                           ("teleop/x/estop/engage/s3", 13),
                                                           ("teleop/x/estop/engage/s4", 14)]
    assert box.counts() == {"received": 5, "oversize": 1, "overflow": 2} and box.drain_keyed() == []


def test_keyed_inbox_a_flood_of_releases_and_arms_never_pushes_out_an_engage():
    """An e-stop engage is never refused for load: 12 000 releases and arms pushed between two drains (open mode:
    anyone can put them) push out only their own kind; the engages put among them are all drained, in arrival
    order with what was kept of the rest; and the slave's latch, handed the drained requests, ends engaged."""
    from common.codec import Decoder, encode_latch
    from common.transport.decoded import latch_requests
    from common.transport.inbox import KeyedInbox
    from common.transport.keys import Keys, engage_prefix
    from slave.latch import SafetyLatch

    def Latch(key, kind):
        return FakeSample(encode_latch(kind), key)

    keys = Keys("lab")
    box = KeyedInbox(max_payload=1024, capacity=256, keep=engage_prefix(keys.prefix))
    plain = KeyedInbox(max_payload=1024, capacity=256)  # without keep: the engage is pushed out
    for i in range(12_000):
        sample = Latch(keys.estop_release("master"), "release") if i % 2 else Latch(keys.arm("master"), "arm")
        if i == 6000:
            sample = Latch(keys.estop_engage("viz"), "engage")
        box.push(sample)
        plain.push(sample)
    got = box.drain_keyed()
    assert len(got) == 257 and box.counts()["overflow"] == 12_000 - 257
    assert got[0][0] == keys.estop_engage("viz")  # arrived before every one of the 256 kept others
    assert keys.estop_engage("viz") not in [k for k, _ in plain.drain_keyed()]
    box.push(Latch(keys.arm("master"), "arm"))
    box.push(Latch(keys.estop_engage("viz"), "engage"))
    box.push(Latch(keys.estop_release("master"), "release"))
    assert [k for k, _ in box.drain_keyed()] == [keys.arm("master"), keys.estop_engage("viz"),
                                                 keys.estop_release("master")]  # arrival order across both
    for i in range(12_000):  # then a flood ending in an engage: the slave's latch takes it and ends engaged
        box.push(Latch(keys.arm("intruder"), "arm") if i < 11_999 else Latch(keys.estop_engage("viz"), "engage"))
    latch = SafetyLatch(None, None, ("master",), ("master",))
    for request in latch_requests(keys, box, Decoder()):
        getattr(latch, request.kind.label)(request.station)
    assert latch.blocked and latch.state.estop and latch.state.by == "viz"
    # what arrives on an engage key engages, whatever its payload (fail-safe); a release or an arm must say so
    box.push(FakeSample(b"\xc1 not a latch message", keys.estop_engage("panel")))
    box.push(Latch(keys.estop_engage("panel2"), "release"))
    box.push(Latch(keys.estop_release("master"), "arm"))
    box.push(FakeSample(b"junk", keys.arm("master")))
    got = [(r.kind.label, r.station) for r in latch_requests(keys, box, Decoder())]
    assert got == [("engage", "panel"), ("engage", "panel2")], got
