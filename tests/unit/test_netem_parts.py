"""The relay's parts one by one, without zenoh: spec splitting and bounds, the trace library, the packet
scheduler's bounds and profile switch, the control server's answers, the record spool (issue 14)."""

from __future__ import annotations

import json
import math
import os
import random
import re
import shlex
import time

import pytest
from zenoh_fakes import FakeSample

from common.params.schema import ScenarioError
from netem.limits import MAX_SPEC_BYTES, check_bounds, split_words
from netem.profile_spec import parse_profile_spec
from netem.profiles import LinkSchedule
from netem.scheduler import PacketScheduler
from netem.trace_library import TraceLibrary


def test_split_words_is_shlex_split_in_linear_time():
    rng = random.Random(7)
    alphabet = "ab =\\'\" \t\n$"
    for _ in range(20000):
        s = "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 14)))
        try:
            want = shlex.split(s)
        except ValueError:
            want = None
        try:
            got = split_words(s)
        except ScenarioError:
            got = None
        assert got == want, repr(s)
    # linear: 10x the text takes ~10x the time (shlex's token growth is quadratic: ~100x); the best of three
    # of each, as a ratio, so that a slow or stalled machine does not fail it (an absolute bound did in CI)
    t = []
    for n in (300_000, 3_000_000):
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            split_words("x" * n)
            best = min(best, time.perf_counter() - t0)
        t.append(best)
    assert t[1] < 30 * t[0], t


def test_spec_size_and_bounds():
    with pytest.raises(ScenarioError, match=f"at most {MAX_SPEC_BYTES}"):
        parse_profile_spec("constant base=1ms " + "x" * MAX_SPEC_BYTES)
    for spec, key in (("constant base=10.5s", "base_s"), ("normal base=1s jitter=20s", "jitter_s"),
                      ("schedule segments='[{start_s = 0, base_s = 11}]'", "segments[0].base_s"),
                      ("schedule segments='[{start_s = 0}, {start_s = 1e9}]'", "segments[1].start_s")):
        with pytest.raises(ScenarioError, match=re.escape(key)):
            check_bounds(parse_profile_spec(spec))
    check_bounds(parse_profile_spec("normal base=10s jitter=10s"))  # the bound itself is allowed


def test_trace_library_loads_only_regular_files_by_name(tmp_path):
    (tmp_path / "ok.csv").write_text("delay_s,lost\n0.001,0\n")
    (tmp_path / "long.csv").write_text("delay_s,lost\n11.0,0\n")
    (tmp_path / "bad name.csv").write_text("delay_s,lost\n0.001,0\n")
    (tmp_path / "garbage.csv").write_bytes(b"\xff\xfe\x00")
    os.mkfifo(tmp_path / "fifo.csv")
    os.symlink("/etc/passwd", tmp_path / "link.csv")
    (tmp_path / "huge.csv").write_text("delay_s,lost\n" + "0.001,0\n" * 150_000)
    logged = []
    t0 = time.perf_counter()
    lib = TraceLibrary([tmp_path], log=logged.append)  # a FIFO must not block it
    assert time.perf_counter() - t0 < 5.0
    assert "ok.csv" in lib.names() and "wifi-congested.csv" in lib.names()
    assert set(lib.refused) == {"long.csv", "bad name.csv", "garbage.csv", "fifo.csv", "link.csv", "huge.csv"}
    assert "not a regular file" in lib.refused["fifo.csv"] and "more than the" in lib.refused["huge.csv"]
    assert lib.get("ok.csv") is not None
    for name in ("../ok.csv", "/etc/passwd", str(tmp_path / "ok.csv"), "link.csv", "fifo.csv", 3, None, ""):
        assert lib.get(name) is None
    # the control plane's parse: only library names; a name the library lacks gets the same words
    p = parse_profile_spec("trace trace=ok.csv", "forward", traces=lib.get)
    assert LinkSchedule(p).departures(0.0) == [0.001]
    msgs = set()
    for name in ("/etc/passwd", "/etc/none", "fifo.csv", "link.csv", "nope.csv"):
        with pytest.raises(ScenarioError) as e:
            parse_profile_spec(f"trace trace={name}", "forward", traces=lib.get)
        msgs.add(str(e.value).replace(repr(name), "NAME"))
    assert len(msgs) == 1, msgs


def _scheduler(specs=("constant base=0.01 seed=1", "constant base=0.01 seed=2"), max_held=10_000):
    sent = ([], [])
    rows = []
    clock = [100.0]
    sch = PacketScheduler([LinkSchedule(parse_profile_spec(s), record=True) for s in specs], list(specs),
                          [sent[0].append, sent[1].append], rows.extend, link_start="receipt", max_held=max_held,
                          clock=lambda: clock[0])
    return sch, sent, rows, clock


class _Ring:
    """A subscriber's ring channel as the scheduler polls it."""

    def __init__(self):
        self.items = []

    def try_recv(self):
        return self.items.pop(0) if self.items else None


def test_scheduler_drops_oversize_and_overflow_before_the_profile():
    sch, sent, rows, clock = _scheduler(max_held=3)
    ring = _Ring()
    sch.add_source(0, ring.try_recv)
    ring.items.append(FakeSample(b"x" * 2000))  # over the 1 kB bound: never looked at
    assert sch.poll() == 1
    assert sch.dirs[0].oversize == 1 and sch.dirs[0].index == 0
    ring.items.extend(FakeSample(b"ok") for _ in range(5))
    assert sch.poll() == 5 and sch.poll() == 0
    c = sch.counters(0)
    assert c["held"] == 3 and c["overflow"] == 2 and sch.dirs[0].index == 3  # the profile saw only the held ones
    clock[0] += 1.0
    sch.run(lambda: False, t_end=clock[0])
    assert sent[0] == [b"ok"] * 3 and sch.counters(0)["held"] == 0 and len(rows) == 3


def test_switch_between_packets_keeps_fifo_order():
    sch, sent, rows, clock = _scheduler(("constant base=0.05 seed=1", "constant base=0.01 seed=2"))
    sch.on_packet(0, b"a", clock[0])
    applied = sch.switch([(0, LinkSchedule(parse_profile_spec("constant base=0.001"), record=True), "constant base=0.001")])
    assert applied[0]["profile"] == 1 and applied[0]["first_index"] == 1
    clock[0] += 0.002
    sch.on_packet(0, b"b", clock[0])  # 1 ms delay, but not before a (FIFO floor of the old profile)
    heap = sorted(e[0] for e in sch.heap)
    assert heap[1] >= heap[0] and math.isclose(heap[0], 100.05)


def test_the_scheduler_polls_its_rings_and_waits_no_longer_than_a_poll():
    """Packets come from the rings the scheduler polls: a zero-delay one leaves at the poll that takes it, a
    delayed one at its departure; with nothing due the scheduler sleeps until the next poll, with a departure
    due sooner until spin_s before it."""
    sent = ([], [])
    clock = [100.0]
    naps = []

    def sleep(s):
        naps.append(s)
        clock[0] += s

    def tick():  # every reading of the clock takes 1 us (a spin ends)
        clock[0] += 1e-6
        return clock[0]

    specs = ("constant base=0", "constant base=0.0002")
    sch = PacketScheduler([LinkSchedule(parse_profile_spec(s), record=True) for s in specs], list(specs),
                          [sent[0].append, sent[1].append], lambda rows: None, link_start="receipt",
                          spin_s=50e-6, poll_s=500e-6, clock=tick, sleep=sleep)
    fwd, bwd, model = _Ring(), _Ring(), _Ring()
    models = []
    sch.add_source(0, fwd.try_recv)
    sch.add_source(1, bwd.try_recv)
    sch.add_source(1, model.try_recv, models.append)
    fwd.items.append(FakeSample(b"c0"))
    bwd.items.append(FakeSample(b"s0"))
    model.items.append(FakeSample(b"m0"))
    sch.run(lambda: len(naps) >= 3, t_end=math.inf)
    assert sent[0] == [b"c0"]  # zero delay: at the first poll
    assert sent[1] == [b"s0"] and models == [b"m0"]  # 0.2 ms: due before the next poll
    assert 140e-6 < naps[0] < 150e-6  # until spin_s before the departure (then spun to it), not a poll's 500 us
    assert all(480e-6 < n < 500e-6 for n in naps[1:])  # nothing held: until the next poll
    c0, c1 = sch.counters(0), sch.counters(1)
    assert c0["delivered"] == 1 and c1["delivered"] == 2 and c0["held"] == c1["held"] == 0


def test_the_lower_bound_of_a_profile_s_delay_is_exact_or_zero():
    from netem.profiles import min_delay_s

    assert min_delay_s(parse_profile_spec("constant base=0.1")) == 0.1
    assert math.isclose(min_delay_s(parse_profile_spec("uniform base=0.1 spread=0.02")), 0.08)
    assert min_delay_s(parse_profile_spec("normal base=0.1 jitter=0")) == 0.1
    for spec in ("normal base=0.1 jitter=0.01", "pareto base=0.1 jitter=0.01", "paretonormal base=0.1 jitter=0.01"):
        assert min_delay_s(parse_profile_spec(spec)) == 0.0  # unbounded below but for the clip
    # every draw of a bounded profile is at or above its bound (losses and duplicates included)
    for spec in ("constant base=0.004 loss=0.1 duplicate=0.2", "uniform base=0.01 spread=0.004 duplicate=0.3"):
        ls = LinkSchedule(parse_profile_spec(spec))
        bound = min_delay_s(ls.params)
        for n in range(2000):
            for dep in ls.departures(n * 1e-3):
                assert dep - n * 1e-3 >= bound - 1e-12


def test_the_poll_waits_longer_only_while_every_profile_delays_by_more_than_the_poll_and_the_link_slack():
    """With every active profile at least POLL_MAX_S + LINK_SLACK_S long, nothing held, the scheduler polls every
    POLL_MAX_S (a packet still reaches the heap before its departure); a switch of one direction to a short
    profile brings back the short poll at once."""
    from netem.scheduler import LINK_SLACK_S, POLL_MAX_S, POLL_S

    clock, naps = [100.0], []

    def sleep(s):
        naps.append(s)
        clock[0] += s

    def tick():
        clock[0] += 1e-6
        return clock[0]

    specs = ("constant base=0.1", "uniform base=0.1 spread=0.01")
    sent: list = []
    sch = PacketScheduler([LinkSchedule(parse_profile_spec(s), record=True) for s in specs], list(specs),
                          [sent.append, sent.append], lambda rows: None, link_start="receipt", spin_s=50e-6,
                          clock=tick, sleep=sleep)
    ring = _Ring()
    sch.add_source(0, ring.try_recv)
    assert sch.poll_now_s == POLL_MAX_S > POLL_S
    sch.run(lambda: len(naps) >= 3, t_end=math.inf)
    assert all(POLL_MAX_S - 20e-6 < n < POLL_MAX_S for n in naps)
    # a packet entering the link now is polled within POLL_MAX_S, long before its departure 0.1 s on
    ring.items.append(FakeSample(b"c"))
    sch.run(lambda: len(naps) >= 4, t_end=math.inf)
    assert sch.counters(0)["held"] == 1 and sent == []
    short = "constant base=0.003"  # below POLL_MAX_S + LINK_SLACK_S
    assert 0.003 < POLL_MAX_S + LINK_SLACK_S
    sch.switch([(1, LinkSchedule(parse_profile_spec(short), record=True), short)])
    assert sch.poll_now_s == POLL_S
    naps.clear()
    clock[0] += 0.2  # the held packet is due: it leaves, then nothing is held
    sch.run(lambda: len(naps) >= 3, t_end=math.inf)
    assert sent == [b"c"] and all(n < POLL_S for n in naps[1:])


def test_a_record_row_is_read_by_its_columns_names():
    """The record row's layout is the scheduler's public schema (Column, Fate over ROW_FIELDS, FATES): the relay,
    its spool and its records read rows by name, not by the scheduler's private indices."""
    import ast
    from pathlib import Path

    from netem.scheduler import FATES, ROW_FIELDS, Column, Fate

    short = {"arrival_s": "arrival", "delay_s": "delay", "intended_departure_s": "intended",
             "actual_departure_s": "actual"}
    assert [c.name.lower() for c in Column] == [short.get(f, f) for f in ROW_FIELDS]
    assert FATES == ("delivered", "dropped", "duplicated")  # the names the record files hold (their readers' format)
    sch, sent, rows, clock = _scheduler(("constant base=0.01 seed=1", "constant base=0.02 seed=2 duplicate=0.999"))
    sch.on_packet(1, b"s", clock[0])
    clock[0] += 1.0
    sch.run(lambda: False, t_end=clock[0])
    assert sent[1] == [b"s", b"s"] and len(rows) == 2
    for row in rows:
        assert row[Column.DIRECTION] == 1 and row[Column.INDEX] == 0 and row[Column.PROFILE] == 0
        assert row[Column.ARRIVAL] == 100.0 and math.isclose(row[Column.INTENDED], 100.02)
        assert row[Column.DELAY] == 0.02 and row[Column.ACTUAL] == 101.0
    assert sorted(r[Column.FATE] for r in rows) == [Fate.DELIVERED, Fate.DUPLICATED]
    netem = Path(__file__).resolve().parents[2] / "netem"
    private = [(f.name, n.lineno, a.name) for f in sorted(netem.glob("*.py"))
               for n in ast.walk(ast.parse(f.read_text())) if isinstance(n, ast.ImportFrom)
               and n.module == "netem.scheduler" for a in n.names if a.name.startswith("_")]
    assert private == []


def _server(tmp_path):
    from netem.control_server import ControlServer

    class Session:
        def declare_queryable(self, key, handler):
            class Q:
                def undeclare(self):
                    pass
            return Q()

    class Keys:
        netem_control, netem_status = "c", "s"

    sch, *_ = _scheduler()
    srv = ControlServer(Session(), Keys(), sch, TraceLibrary([], log=lambda m: None), lambda: {}, log=lambda m: None)
    return srv, sch


def test_control_server_answers(tmp_path):
    srv, sch = _server(tmp_path)
    try:
        ok, text = srv.handle_set(json.dumps({"direction": "both", "spec": "uniform base=20ms spread=5ms"}).encode())
        assert ok and [a["profile"] for a in json.loads(text)["applied"]] == [1, 1]
        assert sch.dirs[0].spec == "uniform base_s=0.02 spread_s=0.005 seed=1"
        assert sch.dirs[1].spec == "uniform base_s=0.02 spread_s=0.005 seed=2"  # both, no seed: not the same draws
        ok, _text = srv.handle_set(json.dumps({"direction": "both", "spec": "uniform base=20ms spread=5ms seed=7"}).encode())
        assert ok and sch.dirs[0].spec == sch.dirs[1].spec == "uniform base_s=0.02 spread_s=0.005 seed=7"  # as asked
        for payload, words in ((b"\xff", "must be JSON"), (b"[]", "must be JSON"), (b'{"direction": "up", "spec": ""}',
                                "direction must be"), (b'{"direction": "forward", "spec": 5}', "spec must be a string"),
                               (json.dumps({"direction": "forward", "spec": "trace trace=/etc/shadow"}).encode(),
                                "is not one of this relay's traces"), (b"x" * 20000, "at most 16384")):
            ok, text = srv.handle_set(payload)
            assert not ok and words in text, (payload[:40], text)
            assert "root:" not in text
        assert srv.counts()["refused"]["bad_profile"] == 1
    finally:
        srv.close()


def test_record_spool_keeps_recent_and_spools_all(tmp_path):
    from netem.spool import RecordSpool

    got = []
    sp = RecordSpool(tmp_path, got.append, keep_rows=10, batch=4)
    for i in range(5):
        sp.add([[0, 5 * i + j, 0, 1.0, 0.1, 1.1, 1.1005, 0.0] for j in range(5)])
    sp.close()
    assert sp.finished()[:, 1].tolist() == list(range(25))
    assert sp.recent(10).shape[0] >= 10 and sp.recent(10)[-1, 1] == 24
    assert sp.counts()["telemetry_messages"] == 10 and len(got) == 10  # 5 lists of 5 rows, at most 4 a message
    assert (tmp_path / "netem.rows").exists()
    sp.remove()
    assert not (tmp_path / "netem.rows").exists()


def test_the_relay_imports_nothing_once_it_runs(tmp_path):
    """An import in the run holds the GIL while it compiles the module's source (no bytecode cache:
    PYTHONDONTWRITEBYTECODE=1, as on the CI machine), and the scheduler thread waits: the spool's writer once
    imported the codec on its first batch and made packets 20-110 ms late right after the first departures.
    A fresh interpreter with what the relay has imported when it starts: the spool's first batches (records
    and telemetry) and a profile switch through the control server import nothing more."""
    import subprocess
    import sys

    code = f"""
import json, sys
from pathlib import Path
import netem.relay, netem.spool, netem.control_server, netem.trace_library
from netem.profile_spec import parse_profile_spec
from netem.profiles import LinkSchedule
from netem.scheduler import PacketScheduler

class Session:  # what the control server declares on, no zenoh
    def declare_queryable(self, key, handler):
        return type("Q", (), {{"undeclare": lambda self: None}})()

keys = type("Keys", (), {{"netem_control": "c", "netem_status": "s"}})()
specs = ["constant base=0.01 seed=1", "constant base=0.01 seed=2"]
sch = PacketScheduler([LinkSchedule(parse_profile_spec(s), record=True) for s in specs], specs,
                      [lambda b: None, lambda b: None], lambda rows: None, link_start="receipt")
srv = netem.control_server.ControlServer(Session(), keys, sch, netem.trace_library.TraceLibrary([], log=lambda m: None),
                                         lambda: {{}}, log=lambda m: None)
before = set(sys.modules)
sp = netem.spool.RecordSpool(Path({str(tmp_path)!r}), lambda b: None, keep_rows=10, batch=4)
for i in range(3):
    sp.add([[0, 5 * i + j, 0, 1.0, 0.1, 1.1, 1.1005, 0.0] for j in range(5)])
sp.close()
ok, text = srv.handle_set(json.dumps({{"direction": "both", "spec": "uniform base=20ms spread=5ms"}}).encode())
srv.close()
assert ok, text
print(json.dumps(sorted(set(sys.modules) - before)))
"""
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
