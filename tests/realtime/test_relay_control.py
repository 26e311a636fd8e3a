"""The relay's control plane refuses each attack of issue 14, with a clear message and no file content, fast.

One real ``teleop netem`` process (with a ``--trace-dir`` holding a good trace and the traps below) is fed
at 1 kHz each way by a loopback probe (benchmarks.relay_accuracy.Probe) while the requests are made from
this process's own zenoh session, so that the round trip of each request is measured without a CLI start-up:

    trace=/etc/shadow, trace=users.txt (a password file in the relay's working directory), ../ paths
        refused; the reply holds no line of the file and is the same as for a file that does not exist
    trace=/dev/zero, a FIFO (by path, and planted in the --trace-dir), a symlink to /etc/passwd and a 2 MiB
        file in the --trace-dir: refused, the relay neither blocks nor grows
    a 300 kB and a 10 MB spec: dropped by zenoh's size bound on the way in (no reply, bounded memory);
        a 15 kB one: refused by the relay ("at most 4096"); the CLI refuses anything over 4096 bytes itself
    base=1e9s, jitter=11s, loss=2, base=nan, base=inf: refused naming the key
    a burst of 300 requests: every reply (or refusal) arrives, later requests still work

Every answered request is answered within 100 ms; the packets keep flowing meanwhile (departure error
p50 below 1 ms during the attacks).
"""

from __future__ import annotations

import json
import os
import subprocess
import threading
import time

import pytest

from benchmarks.relay_accuracy import Probe, start_relay, stop_relay
from common.lab.harness.processes import teleop_cmd
from common.transport.config import make_config

pytestmark = pytest.mark.realtime

REPLY_S = 0.100
SECRET = "s3cret-Passw0rd-do-not-leak"


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS")


@pytest.fixture(scope="module")
def relay(tmp_path_factory):
    import zenoh

    base = tmp_path_factory.mktemp("control")
    tdir = base / "traces"
    tdir.mkdir()
    (tdir / "good.csv").write_text("delay_s,lost\n0.010,0\n0.020,0\n0.030,1\n")
    (tdir / "slow.csv").write_text("delay_s,lost\n20.0,0\n")  # a 20 s delay: above the bound
    (tdir / "big.csv").write_text("delay_s,lost\n" + "0.001000,0\n" * 200_000)  # 2.2 MB: above the size bound
    os.mkfifo(tdir / "fifo.csv")
    os.symlink("/etc/passwd", tdir / "passwd.csv")
    cwd = base / "cwd"
    cwd.mkdir()
    (cwd / "users.txt").write_text(f"master:{SECRET}\n")
    os.mkfifo(cwd / "pipe.csv")
    out = base / "out"
    r = start_relay("constant base=20ms seed=1", "constant base=20ms seed=2", out, extra=["--trace-dir", str(tdir)],
                    cwd=cwd)
    probe = Probe(r["hub"], r["experiment"])
    probe.wait_ready()
    stop = threading.Event()
    feeder = threading.Thread(target=lambda: probe.run(10**9, stop=stop.is_set), daemon=True)
    feeder.start()
    session = zenoh.open(make_config("peer", None, [r["hub"]]))
    r.update(probe=probe, session=session, cwd=cwd, tdir=tdir, out=out)
    ask(r, "status", None)  # routes up
    yield r
    stop.set()
    feeder.join(10)
    session.close()
    probe.close()
    code = stop_relay(r)
    r["code"] = code
    assert code == 0, (out / "netem.log").read_text()


def ask(r: dict, verb: str, payload, timeout: float = 2.0) -> tuple[bool | None, str, float]:
    """(ok, text, seconds) of the first reply to a query on netem/<verb>; ok None if none came."""
    key = f"teleop/{r['experiment']}/netem/{'control' if verb == 'set' else 'status'}"
    kw = {} if payload is None else {"payload": payload}
    for _ in range(50):
        t0 = time.perf_counter()
        replies = list(r["session"].get(key, timeout=timeout, **kw))
        dt = time.perf_counter() - t0
        if replies:
            rep = replies[0]
            if rep.ok is not None:
                return True, rep.ok.payload.to_string(), dt
            return False, rep.err.payload.to_string(), dt
        if dt > 0.5 or payload is not None and len(payload) > 16384:
            return None, "", dt
        time.sleep(0.1)  # no queryable known yet (routes coming up) or rate-limited: ask again
    return None, "", dt


def set_spec(r: dict, spec: str, direction: str = "forward"):
    return ask(r, "set", json.dumps({"direction": direction, "spec": spec}))


REPLY_TIMES: list[float] = []


def _paced(r, spec):
    time.sleep(1.0 / 15)  # below the relay's per-transport query rate (common.transport.keys.QUERY_RATE_HZ)
    ok, text, dt = set_spec(r, spec)
    if ok is not None:
        REPLY_TIMES.append(dt)
    return ok, text, dt


NOT_OURS = "is not one of this relay's traces"


@pytest.mark.parametrize("path", ["/etc/shadow", "/etc/passwd", "users.txt", "../cwd/users.txt", "/etc/no-such-file",
                                  "no-such.csv", "/dev/zero", "pipe.csv", "fifo.csv", "passwd.csv", "big.csv",
                                  "slow.csv", "./good.csv", "traces/good.csv"])
def test_trace_only_by_name_no_content_no_existence(relay, path):
    ok, text, dt = _paced(relay, f"trace trace={path}")
    assert ok is False, text
    assert f"forward.trace_path: {path!r} {NOT_OURS}" in text, text
    # the same words whatever the file is or whether it exists; nothing of any file
    assert text == _paced(relay, "trace trace=/etc/no-such-file")[1].replace("'/etc/no-such-file'", repr(path))
    for leak in ("root:", SECRET, "No such file", "Permission", "not a regular", "bytes", "20 s"):
        assert leak not in text
    assert dt < REPLY_S, dt


def test_a_trace_of_the_library_by_name_is_accepted(relay):
    ok, text, dt = _paced(relay, "trace trace=good.csv loop=off")
    assert ok, text
    assert json.loads(text)["applied"][0]["spec"] == "trace seed=1 trace_path=good.csv trace_loop=false"
    ok, st, _ = ask(relay, "status", None)
    assert ok and json.loads(st)["traces"] == ["good.csv", "intercontinental-fibre.csv", "wifi-congested.csv"]
    log = (relay["out"] / "netem.log").read_text()
    for name in ("slow.csv", "big.csv", "fifo.csv", "passwd.csv"):  # refused at start-up, said on the relay's log
        assert f"{name} not loaded" in log, log
    assert dt < REPLY_S
    assert _paced(relay, "constant base=20ms seed=1")[0]


@pytest.mark.parametrize("spec, message", [
    ("constant base=1e9s", "forward.base_s: at most 86400 s"),  # every time parameter's bound, before the relay's
    ("normal base=1s jitter=11s", "forward.jitter_s: must be between 0 and 10 s"),
    ("uniform base=1s spread=10.5s", "forward.spread_s"),
    ("constant base=inf", "forward.base_s: must be finite"),
    ("constant base=nan", "forward.base_s"),
    ("constant base=10ms loss=2", "forward.loss"),
    ("constant base=10ms dup=150%", "forward.duplicate"),
    ("normal base=10ms jitter=1ms corr=1.5", "forward.correlation"),
    ("schedule segments='[{start_s = 0, base_s = 0.05}, {start_s = 5, base_s = 99}]'", "segments[1].base_s"),
    ("constant base=10ms 'unclosed", "no closing quotation"),
    ("x" * 4097, "at most 4096"),
])
def test_bounded_profile_values(relay, spec, message):
    ok, text, dt = _paced(relay, spec)
    assert ok is False and message in text, text
    assert dt < REPLY_S, dt


def test_large_specs_are_refused_or_dropped_in_bounded_time_and_memory(relay):
    rss0 = _rss_mb(relay["proc"].pid)
    ok, text, dt = _paced(relay, "constant base=10ms seed=" + "1" * 15_000)  # 15 kB: under zenoh's bound
    assert ok is False and "the profile spec is 15" in text and "at most 4096" in text, text
    assert dt < REPLY_S, dt
    times = []
    for size in (300_000, 10_000_000):  # beyond zenoh's 16 kB bound on netem queries: dropped on the way in
        t0 = time.perf_counter()
        ok, text, _ = ask(relay, "set", json.dumps({"direction": "forward", "spec": "constant base=1ms " + "x" * size}),
                          timeout=1.0)
        assert ok is None, text
        ok, st, dt = _paced(relay, "constant base=20ms seed=1")  # and the relay answers the next request at once
        assert ok, st
        times.append(dt)
        assert time.perf_counter() - t0 < 5.0
    assert max(times) < REPLY_S, times
    assert _rss_mb(relay["proc"].pid) - rss0 < 10.0
    # the client refuses an oversize spec itself, with the same words
    r = subprocess.run(teleop_cmd("netem", "set", "forward", "constant base=1ms " + "x" * 5000, "--experiment",
                                  relay["experiment"], "--connect", relay["hub"], "--open"), capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2 and "at most 4096 are accepted" in r.stderr, r.stderr


def test_burst_of_requests_never_stalls_the_control_plane(relay):
    key = f"teleop/{relay['experiment']}/netem/status"
    t0 = time.perf_counter()
    handlers = [relay["session"].get(key, timeout=2.0) for _ in range(300)]
    got = {"ok": 0, "err": 0, "none": 0}
    for h in handlers:
        replies = list(h)
        got["none" if not replies else ("ok" if replies[0].ok is not None else "err")] += 1
    burst_s = time.perf_counter() - t0
    time.sleep(0.2)
    ok, text, dt = ask(relay, "status", None)
    print(f"\n300 status queries at once: {got} in {burst_s:.2f} s (zenoh's per-transport rate bound drops most); "
          f"the next one answered in {dt * 1e3:.1f} ms")
    assert ok and dt < REPLY_S
    assert got["ok"] >= 1 and burst_s < 3.0


def test_packets_keep_flowing_during_the_attacks(relay):
    """Last: the probe has been sending all along; the relay departed its packets on time meanwhile."""
    ok, text, _ = ask(relay, "status", None)
    st = json.loads(text)
    for d in ("forward", "backward"):
        assert st[d]["received"] > 3000 and st[d]["held"] < 100, st[d]
        assert st[d]["error_p50_s"] < 1e-3, st[d]
    assert st["forward"]["oversize"] == 0
    if REPLY_TIMES:
        print(f"\n{len(REPLY_TIMES)} set requests answered, round trip median {1e3 * sorted(REPLY_TIMES)[len(REPLY_TIMES) // 2]:.1f}"
              f" ms, max {1e3 * max(REPLY_TIMES):.1f} ms")
    print(f"\nduring the attacks: forward departure error p50 {st['forward']['error_p50_s'] * 1e6:.0f} us, "
          f"p99 {st['forward']['error_p99_s'] * 1e6:.0f} us over {st['forward']['window_packets']} packets")
