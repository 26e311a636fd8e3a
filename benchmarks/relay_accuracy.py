"""Relay departure accuracy at 1 kHz in both directions, on a dedicated loopback publisher/subscriber.

A real ``teleop netem`` process (its own profiles given with --forward / --backward) and, in this
process, a probe that publishes a command on raw/command and a state on raw/state every 1 ms
(stamped with CLOCK_MONOTONIC, which the relay takes as the link entry) and subscribes to the
delivered keys. The relay's per-packet record (``--out``, netem-packets.csv) gives, for every
packet, the intended departure (the profile's) and the actual one (the relay's clock after the
republishing put): figures are actual minus intended departure, p50 / p99 / max, per direction
(target p99 <= 300 us), plus the probe's receipt minus the intended departure (what a subscriber
sees, Zenoh's delivery included).

:func:`relay_run` is also the harness of tests/realtime/test_relay_profiles.py.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

NAME = "relay_accuracy"
DESCRIPTION = "relay actual minus intended departure at 1 kHz both ways (loopback probe, per-packet records)"

DEFAULT_FORWARD = "normal base=100ms jitter=10ms reorder=on seed=1"
DEFAULT_BACKWARD = "uniform base=50ms spread=20ms loss=1% seed=2"
TRACE_FORWARD = "trace trace=intercontinental-fibre.csv reorder=on"
TRACE_BACKWARD = "trace trace=wifi-congested.csv reorder=on"


class Probe:
    """Publisher of raw/command + raw/state at a fixed rate, subscriber of command + state (receipt times)."""

    def __init__(self, hub: str, experiment: str):
        import msgpack

        from common.transport.config import make_config
        from common.transport.endpoint import Endpoint
        from common.transport.keys import Keys

        self.keys = Keys(experiment)
        self.ep = Endpoint("probe", self.keys, make_config("peer", None, [hub]), watch=False)
        # BLOCK, not the control keys' DROP: a probe that lost packets under a stall of the machine would make the
        # relay's records differ from the simulator's draws for a reason that is not the relay's
        self.pubs = (self.ep.publisher(self.keys.raw_command, congestion="BLOCK"),
                     self.ep.publisher(self.keys.raw_state, congestion="BLOCK"))
        self.sent: tuple[list, list] = ([], [])  # (n, ts) per direction
        self.received: tuple[list, list] = ([], [])  # (n, t_recv) per direction, in receipt order
        self.last_receipt = time.perf_counter()
        unpack = msgpack.unpackb

        def cb(d):
            store = self.received[d]

            def on(sample):
                t = time.perf_counter()
                store.append((unpack(sample.payload.to_bytes())["n"], t))
                self.last_receipt = t

            return on

        self.ep.subscribe_callback(self.keys.command, cb(0))
        self.ep.subscribe_callback(self.keys.state, cb(1))

    def wait_ready(self, timeout: float = 15.0) -> None:
        t_end = time.monotonic() + timeout
        while not all(p.matching_status.matching for p in self.pubs):
            if time.monotonic() > t_end:
                raise TimeoutError("the relay's subscribers did not appear")
            time.sleep(0.02)
        time.sleep(0.3)  # and our subscribers to the relay's publishers

    def run(self, n: int, rate_hz: float = 1000.0, on_tick=None, stop=None) -> None:
        """Publish n packets each way, one per period; ``on_tick(k)`` is called (in this thread) before tick k;
        ``stop()`` true ends it early."""
        from common.codec import encode_command, encode_state
        from common.messages import Command, SlaveState
        from common.rtloop import wait_until

        period = 1.0 / rate_hz
        put_c, put_s = self.pubs[0].put, self.pubs[1].put
        sent_c, sent_s = self.sent
        t0 = time.perf_counter() + 0.01
        for k in range(n):
            if stop is not None and stop():
                break
            if on_tick is not None:
                on_tick(k)
            wait_until(t0 + k * period, 0.0)  # sleep only: the stamp is taken at the put, the exact phase does not matter
            ts = time.perf_counter()
            put_c(encode_command(k, Command(k, k * period, 0.0, 0.0, 0.0, 0.0, 0.0), mono_s=ts))
            sent_c.append((k, ts))
            ts = time.perf_counter()
            put_s(encode_state(k, SlaveState(k, k * period, k, 0.0, 0.0), mono_s=ts))
            sent_s.append((k, ts))

    def drain(self, quiet_s: float = 0.5, max_s: float = 5.0) -> None:
        t_end = time.perf_counter() + max_s
        while time.perf_counter() < t_end and time.perf_counter() - self.last_receipt < quiet_s:
            time.sleep(0.05)

    def close(self) -> None:
        self.ep.close()


def start_relay(forward: str, backward: str, out: Path, experiment: str | None = None, extra: list[str] = (),
                cwd: Path | None = None) -> dict:
    from common.lab.harness.processes import free_port, teleop_cmd

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    exp = experiment or f"relayacc{os.getpid()}x{time.monotonic_ns() % 10**9}"
    hub = f"tcp/127.0.0.1:{free_port()}"
    log = open(out / "netem.log", "w")
    proc = subprocess.Popen(teleop_cmd("netem", "paper-contact-sine", "--open", "--forward", forward, "--backward", backward,
                                       "--experiment", exp, "--listen", hub, "--out", str(out), *extra),
                            stdout=log, stderr=subprocess.STDOUT,
                            cwd=str(cwd if cwd is not None else Path(__file__).resolve().parents[1]))
    return {"proc": proc, "hub": hub, "experiment": exp, "out": out, "log": log}


def stop_relay(r: dict, timeout: float = 10.0) -> int:
    from common.lab.harness.processes import stop_process

    p = r["proc"]
    stop_process(p, timeout)
    r["log"].close()
    return p.returncode


def relay_run(forward: str, backward: str, n: int, out: Path, during=None, before_stop=None) -> dict:
    """Start a relay, feed it n packets each way at 1 kHz, stop it; returns its records and the probe's data.

    ``during(k, relay)`` is called before tick k of the probe (keep it short, or start a thread);
    ``before_stop()`` after the last packet, before the relay is stopped (a thread started by ``during`` joined:
    on a loaded machine its clients may still be talking to the relay)."""
    import json

    from netem.records import read_records

    r = start_relay(forward, backward, out)
    probe = None
    try:
        probe = Probe(r["hub"], r["experiment"])
        probe.wait_ready()
        probe.run(n, on_tick=(lambda k: during(k, r)) if during else None)
        probe.drain()
        if before_stop is not None:
            before_stop()
    finally:
        if probe is not None:
            probe.close()
        code = stop_relay(r)
    log = (Path(out) / "netem.log").read_text()
    if code != 0:
        raise RuntimeError(f"teleop netem exited with {code}:\n{log}")
    return {"records": read_records(out), "summary": json.loads((Path(out) / "netem.json").read_text()),
            "sent": probe.sent, "received": probe.received, "relay": r, "log": log}


def departure_figures(res: dict) -> dict:
    """Per direction: actual minus intended departure p50 / p99 / max (relay clock) and receipt minus intended."""
    import numpy as np

    rec = res["records"]
    out = {}
    for d, name in enumerate(("forward", "backward")):
        sel = (rec["direction"] == d) & ~np.isnan(rec["actual_departure_s"])
        err = rec["actual_departure_s"][sel] - rec["intended_departure_s"][sel]
        # the probe's receipt of packet n vs its intended departure (originals only: the first receipt of each n)
        first = {}
        for n_, t in res["received"][d]:
            first.setdefault(n_, t)
        ts_to_n = {ts: n_ for n_, ts in res["sent"][d]}
        orig = sel & (rec["fate"] == "delivered")
        rx = [first[ts_to_n[a]] - i for a, i in zip(rec["arrival_s"][orig], rec["intended_departure_s"][orig])
              if a in ts_to_n and ts_to_n[a] in first]
        rx = np.asarray(rx)
        pct = lambda x, q: float(np.percentile(x, q)) if x.size else float("nan")  # noqa: E731
        out[name] = {"packets": int(err.size), "error_p50_s": pct(err, 50), "error_p99_s": pct(err, 99),
                     "error_max_s": float(err.max()) if err.size else float("nan"),
                     "error_min_s": float(err.min()) if err.size else float("nan"),
                     "receipt_minus_intended_p50_s": pct(rx, 50), "receipt_minus_intended_p99_s": pct(rx, 99),
                     "meets_p99_300us": pct(err, 99) <= 300e-6}
    return out


def run(quick: bool = False) -> dict:
    import tempfile

    n = 5000 if quick else 20000
    with tempfile.TemporaryDirectory(prefix="teleop-bench-relayacc-") as tmp:
        res = relay_run(DEFAULT_FORWARD, DEFAULT_BACKWARD, n, Path(tmp))
    fig = departure_figures(res)
    s = res["summary"]
    out = {"packets_each_way": n, "rate_hz": 1000.0, "forward_profile": DEFAULT_FORWARD,
           "backward_profile": DEFAULT_BACKWARD, **fig, "netem_cpu_percent": s.get("cpu_percent")}
    # Trace replay: the two shipped traces, one per direction (their rows are the per-packet delays and losses).
    n_tr = 3000 if quick else 10000
    with tempfile.TemporaryDirectory(prefix="teleop-bench-relayacc-") as tmp:
        res = relay_run(TRACE_FORWARD, TRACE_BACKWARD, n_tr, Path(tmp))
    out["trace_replay"] = {"packets_each_way": n_tr, "forward_profile": TRACE_FORWARD,
                           "backward_profile": TRACE_BACKWARD, **departure_figures(res)}
    return out


if __name__ == "__main__":  # python -m benchmarks.relay_accuracy [--quick]
    import json
    import sys

    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
