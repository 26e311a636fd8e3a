"""Floods of large messages do not grow the router, the relay or the slave (issue 14): RSS flat within 10 MB.

A real ``teleop router``, ``teleop netem`` and ``teleop slave`` (clients of the router, loopback) run while a
hostile client (tests/flood_client.py, with zenoh's defaults: shared memory on, no message bound) floods
them for 7 rounds of FLOOD_S each with 4 kB to 1 MB puts on the keys they subscribe to (raw/command: the
relay, command and estop: the slave). After each round the RSS of the three is read from /proc: its spread
over the baseline and the 7 rounds stays within 10 MB. Two set-ups:

    open      no authentication: the attacker may put on those keys (what the project's limits must stop:
              zenoh's low_pass_filter drops samples above each key's payload bound on every session's
              ingress, no shared memory is negotiated, and the defragmentation buffer is 256 kB)
    secure    mutual TLS and the router's ACL; the attacker is the read-only ``viz`` identity, whose puts the
              router denies (issue 14 saw the router grow 41 -> 121 MB in 4 rounds like this)

Without the project's defaults (shared memory on) the same flood grew router and subscriber by ~20 MB a
round (docs/security.md). Afterwards the slave and relay still stop cleanly and write their outputs.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.lab.harness.processes import free_port, stop_process, teleop_cmd

pytestmark = pytest.mark.realtime

SIZES = (4096, 16384, 65536, 262144, 1048576, 4096, 1048576)
FLOOD_S = 1.5
FLAT_MB = 10.0
HERE = Path(__file__).resolve().parents[1]  # tests/


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS")


def _wait_alive(exp: str, role: str, connect: list[str]) -> None:
    r = subprocess.run(teleop_cmd("alive", role, "--experiment", exp, *connect, "--timeout", "20"),
                       capture_output=True, text=True, timeout=40)
    assert r.returncode == 0, f"{role} not alive: {r.stdout}{r.stderr}"


def _setup(tmp_path: Path, secure: bool):
    exp = f"flood{free_port()}"
    port = free_port()
    proto = "tls" if secure else "tcp"
    hub = f"{proto}/127.0.0.1:{port}"
    sec: dict = {}
    attacker = {"mode": "client", "connect/endpoints": [hub], "scouting/multicast/enabled": False}
    if secure:
        from common.certs import make_certs

        certs = make_certs(tmp_path / "certs", ("router", "netem", "slave", "master", "viz"))
        sec = {role: ["--tls-ca", str(certs["ca"]["cert"]), "--tls-cert", str(certs[role]["cert"]), "--tls-key",
                      str(certs[role]["key"]), "--mtls"] for role in ("router", "netem", "slave", "viz")}
        tls = "transport/link/tls/"
        attacker.update({tls + "root_ca_certificate": str(certs["ca"]["cert"]),
                         tls + "connect_certificate": str(certs["viz"]["cert"]),
                         tls + "connect_private_key": str(certs["viz"]["key"]), tls + "enable_mtls": True})
    procs, logs = {}, {}
    client = ["--experiment", exp, "--mode", "client", "--connect", hub]

    opened = [] if secure else ["--open"]  # the unsecured case: explicitly open (no auth, no ACL)

    def spawn(role, argv):
        logs[role] = open(tmp_path / f"{role}.log", "wb")
        procs[role] = subprocess.Popen(teleop_cmd(*argv, *opened), stdout=logs[role], stderr=subprocess.STDOUT)

    spawn("router", ["router", "--experiment", exp, "--listen", hub, *sec.get("router", []),
                     *(["--acl"] if secure else [])])
    check = ["--mode", "client", "--connect", hub, *sec.get("viz", []), *opened]  # the health checks: as the viz identity
    _wait_alive(exp, "router", check)
    spawn("netem", ["netem", "paper-contact-sine", *client, *sec.get("netem", []), "--out", str(tmp_path / "out")])
    spawn("slave", ["slave", "paper-contact-sine", *client, *sec.get("slave", []), "--forever", "--out",
                    str(tmp_path / "out")])
    for role in ("netem", "slave"):
        _wait_alive(exp, role, check)
    keys = [f"teleop/{exp}/raw/command", f"teleop/{exp}/command", f"teleop/{exp}/estop"]
    return procs, logs, attacker, keys


@pytest.mark.parametrize("mode", ["open", "secure"])
def test_rss_flat_under_large_message_floods(tmp_path, mode):
    procs, logs, attacker, keys = _setup(tmp_path, mode == "secure")
    roles = ("router", "netem", "slave")
    try:
        time.sleep(1.0)  # let the processes finish their start-up allocations
        rss = {r: [_rss_mb(procs[r].pid)] for r in roles}
        sent = []
        for size in SIZES:
            r = subprocess.run([sys.executable, str(HERE / "flood_client.py"), json.dumps(attacker), str(FLOOD_S),
                                str(size), *keys], capture_output=True, text=True, timeout=60)
            assert r.returncode == 0, r.stderr
            sent.append(json.loads(r.stdout)["bytes"])
            time.sleep(0.5)
            for role in roles:
                assert procs[role].poll() is None, f"{role} died: {(tmp_path / f'{role}.log').read_text()[-2000:]}"
                rss[role].append(_rss_mb(procs[role].pid))
        for role in ("slave", "netem"):
            procs[role].send_signal(signal.SIGTERM)
            procs[role].wait(20)
            assert procs[role].returncode == 0, (tmp_path / f"{role}.log").read_text()[-2000:]
    finally:
        for role in ("slave", "netem", "router"):
            if role in procs:
                stop_process(procs[role], 10)
        for fh in logs.values():
            fh.close()
    print(f"\n{mode}: flooded {sum(sent) / 1e9:.2f} GB in {len(SIZES)} rounds of {FLOOD_S} s ({SIZES})")
    for role in roles:
        print(f"  {role:6s} RSS MB: " + " ".join(f"{x:.1f}" for x in rss[role])
              + f"   spread {max(rss[role]) - min(rss[role]):.1f}")
    assert sum(sent) > 1e8, "the flood did not flood"  # not a void run
    for role in roles:
        assert max(rss[role]) - min(rss[role]) <= FLAT_MB, (role, rss[role])
    out = tmp_path / "out"
    assert json.loads((out / "slave.json").read_text())["role"] == "slave"
    summary = json.loads((out / "netem.json").read_text())
    assert summary["forward"]["oversize"] == 0  # zenoh dropped them before the relay saw them
    if mode == "open":  # the relay received the flood's small enough samples, if any, never a large one
        assert summary["forward"]["received"] == 0
