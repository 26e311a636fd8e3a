"""What authentication costs per message: a put and its echo through a ``teleop router`` on loopback at 1 kHz.

Three set-ups, alternated ``repeats`` times so that the machine's load falls on each alike:

- ``open``: the router and both clients unauthenticated (``--open``);
- ``usrpwd``: the authenticated default mode (the router checks user/password against a store of this
  benchmark's own and enforces the ACL; the clients are ``master`` and ``netem``);
- ``mtls``: TLS with mutual authentication (a throw-away CA of ``common.certs``; needs ``cryptography``).

A "master" client puts an 80-byte payload on ``raw/command`` at 1 kHz; a "netem" client echoes each on
``command`` (both allowed by the ACL); the master waits for the echo. Reported per set-up: round-trip
p50 / p99 / max, lost echoes, the CPU time of the two clients (this process) and of the router per round trip.
"""

from __future__ import annotations

import os
import resource
import subprocess
import tempfile
import threading
import time
from pathlib import Path

NAME = "auth_cost"
DESCRIPTION = "put + echo through a router at 1 kHz: unauthenticated, user/password (the default), mutual TLS"
SETUPS = ("open", "usrpwd", "mtls")


def _proc_cpu_s(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def _one(kind: str, n: int, work: Path, certs: dict | None) -> dict:
    import zenoh

    from common.lab.harness.processes import free_port, router_listening, stop_process, teleop_cmd
    from common.credentials import ensure
    from common.transport.config import make_config

    port, exp = free_port(), "authcost"
    store = ensure()
    if kind == "mtls":
        ep = f"tls/127.0.0.1:{port}"
        router_args = ["--tls-ca", str(certs["ca"]["cert"]), "--tls-cert", str(certs["router"]["cert"]),
                       "--tls-key", str(certs["router"]["key"]), "--mtls"]
        kw = {r: dict(tls_ca=certs["ca"]["cert"], tls_cert=certs[r]["cert"], tls_key=certs[r]["key"], mtls=True)
              for r in ("master", "netem")}
    else:
        ep = f"tcp/127.0.0.1:{port}"
        router_args = ["--open"] if kind == "open" else []
        kw = {r: ({} if kind == "open" else dict(user=r, password=store.password(r))) for r in ("master", "netem")}
    log = work / f"router-{kind}.log"
    router = subprocess.Popen(teleop_cmd("router", "--experiment", exp, "--listen", ep, *router_args),
                              stdout=open(log, "wb"), stderr=subprocess.STDOUT)
    sessions = []
    try:
        if not router_listening(router, log):
            raise RuntimeError(f"router ({kind}) did not start: {log.read_text()}")
        a = zenoh.open(make_config("client", None, [ep], warn=False, **kw["master"]))
        b = zenoh.open(make_config("client", None, [ep], warn=False, **kw["netem"]))
        sessions += [a, b]
        k_in, k_out = f"teleop/{exp}/raw/command", f"teleop/{exp}/command"
        echo = b.declare_publisher(k_out, express=True)
        b.declare_subscriber(k_in, lambda s: echo.put(s.payload.to_bytes()))
        got: dict = {}
        ev = threading.Event()

        def on_echo(s) -> None:
            got["t"] = time.perf_counter()
            ev.set()

        a.declare_subscriber(k_out, on_echo)
        pub = a.declare_publisher(k_in, express=True)
        t_ready = time.monotonic() + 10.0
        while not got and time.monotonic() < t_ready:  # routes up: the first echo comes back
            pub.put(b"x")
            ev.wait(0.05)
        if not got:
            raise RuntimeError(f"{kind}: no echo within 10 s")
        rtts: list[float] = []
        ru0, c0 = resource.getrusage(resource.RUSAGE_SELF), _proc_cpu_s(router.pid)
        payload = b"x" * 80
        for _ in range(n):
            ev.clear()
            t0 = time.perf_counter()
            pub.put(payload)
            if ev.wait(0.5):
                rtts.append(got["t"] - t0)
            time.sleep(max(0.0, t0 + 1e-3 - time.perf_counter()))
        ru1, c1 = resource.getrusage(resource.RUSAGE_SELF), _proc_cpu_s(router.pid)
    finally:
        for s in sessions:
            s.close()
        stop_process(router)
    rtts.sort()

    def q(f: float) -> float:
        return rtts[min(len(rtts) - 1, int(f * len(rtts)))] if rtts else float("nan")

    cpu = (ru1.ru_utime + ru1.ru_stime) - (ru0.ru_utime + ru0.ru_stime)
    return {"round_trips": n, "lost": n - len(rtts), "rtt_p50_s": q(0.5), "rtt_p99_s": q(0.99),
            "rtt_max_s": rtts[-1] if rtts else float("nan"), "clients_cpu_s_per_round_trip": cpu / n,
            "router_cpu_s_per_round_trip": (c1 - c0) / n}


def run(quick: bool = False) -> dict:
    n, repeats = (1000, 1) if quick else (3000, 3)
    tmp = tempfile.TemporaryDirectory(prefix="teleop-bench-auth-")
    work = Path(tmp.name)
    old = os.environ.get("XDG_CONFIG_HOME")
    os.environ["XDG_CONFIG_HOME"] = str(work / "xdg")  # a store of the benchmark's own (the router inherits it)
    try:
        try:
            from common.certs import make_certs

            certs = make_certs(work / "certs", ("router", "master", "netem"))
            setups = SETUPS
        except ImportError:  # no cryptography: no mutual TLS
            certs, setups = None, SETUPS[:2]
        runs: dict[str, list[dict]] = {k: [] for k in setups}
        for _ in range(repeats):
            for kind in setups:
                runs[kind].append(_one(kind, n, work, certs))
    finally:
        if old is None:
            os.environ.pop("XDG_CONFIG_HOME", None)
        else:
            os.environ["XDG_CONFIG_HOME"] = old
        tmp.cleanup()
    out: dict = {"load_average": os.getloadavg()[0]}
    for kind, rs in runs.items():
        med = {k: sorted(r[k] for r in rs)[len(rs) // 2] for k in rs[0]}
        out[kind] = {"median_of_repeats": med, "repeats": rs}
    return out


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
