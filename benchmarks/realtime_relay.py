"""Relay accuracy, and the latency it adds with a zero-delay profile, side by side with a direct path.

1. paper-contact-sine-variable through the relay: actual minus intended departure per packet
   (target p99 <= 300 us).
2. Zero-delay profile (delay.*.base_s = 0): the master publishes every command both to the relay
   (raw/command -> command) and straight to teleop/<id>/direct/command; a probe in this process
   subscribes to both and pairs them by publish sequence number. Added latency = arrival through
   the relay minus direct arrival of the same command (target p50 <= 0.5 ms). One-way latencies
   (arrival - sender's CLOCK_MONOTONIC stamp) are also given.
"""

from __future__ import annotations

NAME = "realtime_relay"
DESCRIPTION = "relay departure error (variable profile) and added latency vs a direct path (zero-delay profile)"


def _zero_delay_probe(duration: float) -> dict:
    import tempfile
    import time
    from pathlib import Path

    import numpy as np

    from common.codec import Decoder
    from common.lab.harness.processes import launch, stop_all
    from common.transport.config import make_config
    from common.transport.endpoint import Endpoint
    from common.transport.keys import Keys

    tmp = tempfile.TemporaryDirectory(prefix="teleop-bench-relay-")
    over = ["delay.forward.base_s=0.0", "delay.backward.base_s=0.0"]
    r = launch("paper-contact-sine", over, Path(tmp.name), duration=duration, startup_s=2.5,
               extra={"master": ["--also-direct"]}, open_mode=True)  # the probe below is an unauthenticated peer
    keys = Keys(r["experiment"])
    arrivals = {"relay": {}, "direct": {}}
    dec = Decoder()

    def on(which):
        store = arrivals[which]

        def cb(sample):
            t = time.perf_counter()
            got = dec.command(sample.payload.to_bytes())
            if got is not None:
                store[got[0]] = (t, got[1])
        return cb

    # Opened only after the children were spawned: no fork happens with a live session.
    ep = Endpoint("probe", keys, make_config("peer", None, [r["hub"]]), watch=False)
    try:
        ep.subscribe_callback(keys.command, on("relay"))
        ep.subscribe_callback(f"{keys.prefix}/direct/command", on("direct"))
        time.sleep(max(0.0, r["start_at"] + duration - time.time()) + 0.5)
    finally:
        ep.close()
        stop_all(r)
    tmp.cleanup()
    both = sorted(set(arrivals["relay"]) & set(arrivals["direct"]))
    if not both:
        return {"error": "no command seen on both paths"}
    rel = np.array([arrivals["relay"][n][0] for n in both])
    dirc = np.array([arrivals["direct"][n][0] for n in both])
    ts = np.array([arrivals["direct"][n][1] for n in both])
    added = rel - dirc
    pct = lambda a, q: float(np.percentile(a, q))  # noqa: E731
    return {"commands_paired": len(both), "added_latency_p50_s": pct(added, 50), "added_latency_p99_s": pct(added, 99),
            "direct_latency_p50_s": pct(dirc - ts, 50), "direct_latency_p99_s": pct(dirc - ts, 99),
            "relay_latency_p50_s": pct(rel - ts, 50), "relay_latency_p99_s": pct(rel - ts, 99),
            "meets_added_p50_0_5ms": pct(added, 50) <= 0.5e-3}


def run(quick: bool = False) -> dict:
    from common.lab.harness.demo_run import run_demo

    d = 8.0 if quick else 20.0
    s = run_demo("paper-contact-sine-variable", duration=d, compare_sim=False)
    acc = {"duration_s": d, "delay_error_p99_s": s["relay_delay_error_p99_s"],
           "forward": s["relay"]["forward"], "backward": s["relay"]["backward"],
           "netem_cpu_percent": s["processes"]["netem"]["cpu_percent"],
           "meets_p99_300us": s["relay_delay_error_p99_s"] <= 300e-6}
    return {"accuracy_variable_profile": acc, "zero_delay_vs_direct": _zero_delay_probe(5.0 if quick else 10.0)}
