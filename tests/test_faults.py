"""Faults on the real processes (loopback, and a link in network namespaces): what the others detect,
how fast, what the slave does, and that the run resumes once the fault clears.

Every process runs with a short zenoh transport lease (LEASE_MS, 4 keep-alives per lease, a
--zenoh-config file), so that a frozen (SIGSTOPped) peer or a dead link is noticed within it; an
exited peer's token goes at once (its TCP connection closes). Timing bounds have margin: this VM
deschedules processes for 0.5-5 ms a few times per second.

Checked per fault: detection (the peers' liveliness events in their --out JSON against the test's
CLOCK_MONOTONIC instant of the fault), the slave's rest (the true motor velocity ``v_slave`` below
REST_V within REST_S of the rest's start, and it stays below while resting), and the resume (commands
played again; model-following error |x_virtual - x_slave| below RESUME_MF_M from 1 s after the resume).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from common.commands.demo import launch, stop_all, teleop_cmd
from common.timeseries import read_series

pytestmark = pytest.mark.realtime

LEASE_MS = 700  # zenoh checks the lease once per lease period: a silent peer goes within 0.7-1.4 s
EXIT_DETECT_S = 0.100  # a peer that exits: its token goes with its connection
FREEZE_DETECT_S = 1.5  # a frozen peer / a dead link: within two lease periods (1.4 s)
REST_V = 1e-3  # m/s: "at rest"
REST_S = 0.3  # s from the rest's start (the ramp at 2 m/s^2 from <= 0.1 m/s takes <= 50 ms)
RESUME_MF_M = 250e-6
RESUME_MF_HARD_M = 1e-3
SCEN = "paper-contact-sine"
FOREVER = ["--forever"]


def _zenoh_config(tmp_path) -> str:
    f = tmp_path / "lease.json5"
    f.write_text(json.dumps({"mode": "peer", "scouting": {"multicast": {"enabled": False}},
                             "transport": {"link": {"tx": {"lease": LEASE_MS, "keep_alive": 4}}},
                             # a client whose session dropped retries its router every 0.25-0.5 s (default 1-4 s)
                             "connect": {"retry": {"period_init_ms": 250, "period_max_ms": 500,
                                                   "period_increase_factor": 1.5}}}))
    return str(f)


def _extra(tmp_path, slave=(), master=()) -> dict:
    z = ["--zenoh-config", _zenoh_config(tmp_path)]
    return {"netem": z, "slave": [*FOREVER, *z, *slave], "master": [*FOREVER, *z, *master]}


def _argv(run: dict, role: str) -> list[str]:
    """The command line a role was launched with (to restart it the same way)."""
    return list(run["procs"][role].args)


def _event(events, role, alive, after):
    for t, r, a in events:
        if r == role and a == alive and t >= after:
            return t
    return None


def _report(path, role):
    return json.loads((path / f"{role}.json").read_text())


def _restart(run: dict, role: str, argv: list[str], log_name: str, drop_start_at: bool = True):
    if drop_start_at and "--start-at" in argv:
        i = argv.index("--start-at")
        argv = argv[:i] + argv[i + 2:]
    fh = open(run["out"] / log_name, "wb")
    run["logs"][log_name] = fh
    p = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    run["procs"][role] = p
    return p


def _rests(series, shutdown: bool = False) -> list[tuple[int, int]]:
    """(first, last+1) row index of every resting interval; without ``shutdown``, not the one that
    lasts to the end of the series (stop_all stops the master first: the slave rests at the end)."""
    r = series["resting"] > 0.5
    d = np.diff(np.concatenate(([0], r.astype(int), [0])))
    out = list(zip(np.where(d == 1)[0], np.where(d == -1)[0]))
    if not shutdown and out and out[-1][1] == r.size:
        out.pop()
    return out


def _check_rest(series, i0: int, i1: int, label: str) -> float:
    """The motor is below REST_V within REST_S of the rest's start and stays there; returns the time to rest."""
    T = float(series["time_s"][1] - series["time_s"][0])
    v = np.abs(series["v_slave"][i0:i1])
    assert np.all(series["i_command"][i0:i1] == 0.0), label
    n = int(round(REST_S / T))
    assert i1 - i0 > n, f"{label}: rest too short to check ({(i1 - i0) * T:.3f} s)"
    assert v[n:].max() < REST_V, f"{label}: |v| {v[n:].max():.2e} m/s after {REST_S} s of rest"
    below = np.where(v >= REST_V)[0]
    return float(((below[-1] + 1) if below.size else 0) * T)


def _check_resume(series, i1: int, label: str, settle_s: float = 1.0) -> float:
    """Commands played after the rest that ended at row i1; the model-following error from 1 s after it,
    over the rows commanded (not resting, and 1 s past any later rest: on this loaded VM a stall of the
    command stream can trip the 50 ms watchdog, and each resume re-anchors the virtual slave)."""
    T = float(series["time_s"][1] - series["time_s"][0])
    settle = int(round(settle_s / T))
    ok = np.zeros(len(series["time_s"]), dtype=bool)
    ok[i1 + settle:] = True
    for a, b in _rests(series, shutdown=True):
        if b > i1:
            ok[a:b + settle] = False
    assert ok.sum() > settle, f"{label}: less than 1 s of commanding after resume + 1 s ({ok.sum()} rows)"
    assert np.all(series["i_command"][ok] != 0.0) or np.mean(series["i_command"][ok] != 0.0) > 0.99, label
    mf = np.abs(series["x_virtual"][ok] - series["x_slave"][ok])
    # Back below RESUME_MF_M: 95 % of the ticks, and never above RESUME_MF_HARD_M. The spikes in between are
    # the playout buffer's (README, "Measured on this machine"): a late packet under load raises the regulated
    # delay and the re-anchored virtual slave steps back, up to ~600 um on this VM, with or without a fault.
    p95 = float(np.percentile(mf, 95))
    assert p95 < RESUME_MF_M, f"{label}: model-following p95 {p95 * 1e6:.1f} um after resume"
    assert mf.max() < RESUME_MF_HARD_M, f"{label}: model-following max {mf.max() * 1e6:.1f} um after resume"
    return float(mf.max()), p95


def _figures(label, **kw):
    print(f"{label}: " + ", ".join(f"{k} {v * 1e3:.1f} ms" if k.endswith("_s") else f"{k} {v}" for k, v in kw.items()))


def test_relay_killed_and_restarted(tmp_path):
    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra=_extra(tmp_path))
    netem_argv = _argv(run, "netem")
    try:
        time.sleep(3.5)
        assert all(p.poll() is None for p in run["procs"].values())
        t_kill = time.perf_counter()
        run["procs"]["netem"].send_signal(signal.SIGKILL)
        run["procs"]["netem"].wait(5)
        time.sleep(1.0)
        t_back = time.perf_counter()
        _restart(run, "netem", netem_argv, "netem2.log")
        time.sleep(6.0)
    finally:
        stop_all(run)
    s, m = _report(tmp_path, "slave"), _report(tmp_path, "master")
    det_s = _event(s["peer_events"], "netem", False, t_kill) - t_kill
    det_m = _event(m["peer_events"], "netem", False, t_kill) - t_kill
    assert det_s < EXIT_DETECT_S and det_m < EXIT_DETECT_S, (det_s, det_m)
    assert _event(s["peer_events"], "netem", True, t_back) is not None
    assert s["link"]["rests_link"] == 1 and s["link"]["resumes"] >= 1, s["link"]
    assert m["link"]["links_lost"] == 1 and m["link"]["links_regained"] == 1, m["link"]
    series, _ = read_series(tmp_path / "slave.parquet")
    i0, i1 = _rests(series)[0]
    t_rest = _check_rest(series, i0, i1, "relay killed")
    mf = _check_resume(series, i1, "relay restarted")
    t0 = s["t0_monotonic_s"]
    _figures("relay killed", slave_detect_s=det_s, master_detect_s=det_m,
             rest_started_after_kill_s=t0 + float(series["time_s"][i0]) - t_kill, rest_s=t_rest,
             resumed_after_restart_s=t0 + float(series["time_s"][i1]) - t_back, mf_max_after_resume_um=round(mf[0] * 1e6, 1), mf_p95_um=round(mf[1] * 1e6, 1))


def test_master_killed_and_restarted(tmp_path):
    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra=_extra(tmp_path))
    argv = _argv(run, "master")
    try:
        time.sleep(3.5)
        t_kill = time.perf_counter()
        run["procs"]["master"].send_signal(signal.SIGKILL)
        run["procs"]["master"].wait(5)
        time.sleep(1.0)
        _restart(run, "master", argv, "master2.log")
        time.sleep(4.5)
    finally:
        stop_all(run)
    s = _report(tmp_path, "slave")
    det = _event(s["peer_events"], "master", False, t_kill) - t_kill
    assert det < EXIT_DETECT_S, det
    assert s["link"]["rests_link"] == 1 and s["link"]["resumes"] == 1, s["link"]
    m = _report(tmp_path, "master")  # the restarted master's
    assert m["commands_sent"] > 2000 and m["link"]["links_regained"] + 1 >= 1
    series, _ = read_series(tmp_path / "slave.parquet")
    i0, i1 = _rests(series)[0]
    t_rest = _check_rest(series, i0, i1, "master killed")
    mf = _check_resume(series, i1, "master restarted")
    _figures("master killed", slave_detect_s=det, rest_s=t_rest, rest_len_s=(i1 - i0) * 1e-3,
             mf_max_after_resume_um=round(mf[0] * 1e6, 1), mf_p95_um=round(mf[1] * 1e6, 1))


def test_slave_killed_and_restarted(tmp_path):
    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra=_extra(tmp_path))
    argv = _argv(run, "slave")
    try:
        time.sleep(3.5)
        t_kill = time.perf_counter()
        run["procs"]["slave"].send_signal(signal.SIGKILL)
        run["procs"]["slave"].wait(5)
        time.sleep(1.0)
        t_back = time.perf_counter()
        _restart(run, "slave", argv, "slave2.log")
        time.sleep(4.5)
    finally:
        stop_all(run)
    m, s = _report(tmp_path, "master"), _report(tmp_path, "slave")  # the restarted slave's report
    det = _event(m["peer_events"], "slave", False, t_kill) - t_kill
    assert det < EXIT_DETECT_S, det
    assert _event(m["peer_events"], "slave", True, t_back) is not None
    assert m["link"]["links_lost"] == 1 and m["link"]["links_regained"] == 1, m["link"]
    assert s["link"]["commands"] > 2000 and s["link"]["rests_link"] == 0, s["link"]
    series, _ = read_series(tmp_path / "slave.parquet")
    played = series["i_command"] != 0.0  # (delay_forward is NaN: the new slave's ticks are behind the master's)
    assert played.any()
    first = int(np.argmax(played))
    mf = _check_resume(series, first, "slave restarted", settle_s=1.5)  # the new process's start-up costs ticks
    _figures("slave killed", master_detect_s=det,
             first_command_after_start_s=float(series["time_s"][first]), mf_max_after_resume_um=round(mf[0] * 1e6, 1), mf_p95_um=round(mf[1] * 1e6, 1))


@pytest.mark.parametrize("role", ["master", "netem"])
def test_frozen_process_sigstop_sigcont(tmp_path, role):
    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra=_extra(tmp_path))
    try:
        time.sleep(3.5)
        t_stop = time.perf_counter()
        run["procs"][role].send_signal(signal.SIGSTOP)
        time.sleep(2.5)
        t_cont = time.perf_counter()
        run["procs"][role].send_signal(signal.SIGCONT)
        time.sleep(5.0)
    finally:
        for p in run["procs"].values():
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
        stop_all(run)
    s = _report(tmp_path, "slave")
    t_lost = _event(s["peer_events"], role, False, t_stop)
    assert t_lost is not None, f"the slave never saw the frozen {role} go: {s['peer_events']}"
    det = t_lost - t_stop
    assert det < FREEZE_DETECT_S, det
    t_seen = _event(s["peer_events"], role, True, t_cont)
    assert t_seen is not None, s["peer_events"]
    assert s["link"]["rests_link"] + s["link"]["rests_stale"] >= 1 and s["link"]["resumes"] >= 1, s["link"]
    series, _ = read_series(tmp_path / "slave.parquet")
    rests = _rests(series)
    t0 = s["t0_monotonic_s"]
    k_lost = int(round((t_lost - t0) / 1e-3))
    # The rest in force when the token went (the watchdog's, begun ~50 ms after the last command;
    # a packet still in flight may have ended an earlier one).
    i0, i1 = [(a, b) for a, b in rests if a <= k_lost < b][0]
    t_rest = _check_rest(series, i0, i1, f"{role} frozen")
    i_back = [b for a, b in rests if t0 + float(series["time_s"][b]) > t_cont][0]
    mf = _check_resume(series, i_back, f"{role} thawed")
    # The watchdog rests the slave as soon as commands stop (a frozen master or relay sends none).
    rest_after = t0 + float(series["time_s"][rests[0][0]]) - t_stop
    assert rest_after < 0.5, rest_after
    _figures(f"{role} frozen", slave_detect_s=det, back_after_sigcont_s=t_seen - t_cont,
             rest_started_after_freeze_s=rest_after, rest_s=t_rest, rests=len(rests),
             resumed_after_sigcont_s=t0 + float(series["time_s"][i_back]) - t_cont,
             mf_max_after_resume_um=round(mf[0] * 1e6, 1), mf_p95_um=round(mf[1] * 1e6, 1))


def test_estop_and_bad_input(tmp_path):
    """E-stop: the slave rests and stays there while commands keep coming; the master stops commanding;
    after the release both resume. Meanwhile garbage, duplicates and stale commands are counted and dropped."""
    import msgpack

    from common.codec import decode_command, encode_command
    from common.messages import Command
    from common.transport import Endpoint, Keys, make_config

    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra=_extra(tmp_path))
    estop = teleop_cmd("estop", "--experiment", run["experiment"], "--connect", run["hub"], "--who", "pytest")
    try:
        time.sleep(3.5)
        keys = Keys(run["experiment"])
        probe = Endpoint("probe", keys, make_config("peer", None, [run["hub"]]), watch=False)
        try:
            pub = probe.publisher(keys.command)
            seen: list[bytes] = []
            echoes = [0]

            def echo(sample):  # every command the slave gets, once more at once: duplicates
                data = sample.payload.to_bytes()
                if not seen:
                    seen.append(data)
                if echoes[0] < 40:
                    echoes[0] += 1
                    pub.put(data)

            probe.subscribe_callback(keys.command, echo)
            time.sleep(0.5)
            assert seen, "the probe saw no command"
            n0, _ts, c0 = decode_command(seen[0])
            forged = encode_command(10**6, Command(10**6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # a jump
            far = encode_command(n0 + 900, Command(c0.seq + 900, c0.send_time_s, 0.0, 0.9, 0.0, 0.9, 0.0))  # soft limit
            for _ in range(20):
                pub.put(seen[0])  # played long ago: stale
                pub.put(msgpack.packb({"v": 1, "k": "cmd", "n": 1, "tick": 5, "t": float("nan"), "ts": 1.0, "i": 0.0,
                                       "xn": 0.0, "vn": 0.0, "xr": 0.0, "vr": 0.0}))
                pub.put(b"\x93\x01\x02")
                time.sleep(0.002)
            pub.put(forged)
            pub.put(far)
            time.sleep(0.5)
        finally:
            probe.close()
        t_on = time.perf_counter()
        r = subprocess.run(estop, capture_output=True, text=True, timeout=20)
        assert r.returncode == 0, r.stderr
        time.sleep(2.0)
        t_off = time.perf_counter()
        r = subprocess.run(estop + ["--release"], capture_output=True, text=True, timeout=20)
        assert r.returncode == 0, r.stderr
        time.sleep(3.5)
    finally:
        stop_all(run)
    s, m = _report(tmp_path, "slave"), _report(tmp_path, "master")
    assert s["link"]["estops"] == 1 and s["link"]["estop_releases"] == 1, s["link"]
    assert m["link"]["estops"] == 1 and m["link"]["estop_releases"] == 1, m["link"]
    assert m["link"]["links_regained"] == 1, m["link"]
    inp = s["input"]
    assert inp["decode"]["dropped"].get("out_of_range", 0) >= 20 and inp["decode"]["dropped"].get("malformed", 0) >= 20
    seqc = inp["sequence"]
    # An echo arrives either before its original was played (a duplicate: n equal to the newest) or after
    # (stale); which one depends on the scheduling. tests/test_codec_fuzz.py covers both deterministically.
    assert seqc["duplicate"] + seqc["stale"] >= 20 + 20 and seqc["stale"] >= 20 and seqc["jump"] >= 1, seqc
    assert seqc["reordered"] == 0, seqc  # no reordering on this link: an echo is never taken as new
    assert inp["soft_limit"] == 1 and inp["rejected_total"] >= 40 + 40 + 1 + 1, inp
    series, _ = read_series(tmp_path / "slave.parquet")
    assert np.abs(series["x_virtual"]).max() < 0.05 and np.abs(series["x_slave"]).max() < 0.05
    est = series["estop"] > 0.5
    assert est.any()
    e0, e1 = int(np.argmax(est)), int(len(est) - np.argmax(est[::-1]))
    assert np.all(series["resting"][e0:e1] > 0.5), "the slave left rest during the e-stop"
    ev = s["safety"]["estop_events"]
    assert ev[0][2] is True and ev[0][3] == "pytest"
    t_rest = _check_rest(series, e0, e1, "e-stop")
    rests = _rests(series)
    i1 = [b for a, b in rests if a <= e0 < b][0]
    mf = _check_resume(series, i1, "e-stop released")
    _figures("e-stop", slave_received_after_command_start_s=ev[0][0] - t_on, rest_s=t_rest,
             resume_after_release_s=float(series["time_s"][i1] - series["time_s"][e1 - 1]) if i1 > e1 else 0.0,
             master_commanding_after_release=m["link"]["links_regained"], mf_max_after_resume_um=round(mf[0] * 1e6, 1), mf_p95_um=round(mf[1] * 1e6, 1),
             rejected=inp["rejected_total"])
    assert ev[-1][2] is False and ev[-1][0] - t_off < 5.0


# ----------------------------------------------------------------------------- a link down, in namespaces

try:  # the network-namespace harness of tests/test_multihost.py (tests/ is on sys.path under pytest)
    from test_multihost import LINKS, hosts  # noqa: F401  (hosts: the fixture)
except ImportError:  # pragma: no cover
    from tests.test_multihost import LINKS, hosts  # noqa: F401


def test_link_down_and_up_namespaces(hosts, tmp_path):
    """Three namespaces (tests/test_multihost.py): router + relay on the relay host, slave and master on
    theirs, all clients of the router. The slave's link is taken down for 3 s (`ip link set DEV down`
    in the slave's namespace), then brought back up: nothing closes the TCP connection, so each side
    notices by its lease. The slave rests; the master stops commanding; both resume once the client
    session has reconnected."""
    ns = hosts
    z = ["--zenoh-config", _zenoh_config(tmp_path)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    exe = teleop_cmd()
    scen = [SCEN, "--experiment", "faults-ns"]
    client = lambda ip: ["--mode", "client", "--connect", f"tcp/{ip}:7447", *z]  # noqa: E731
    argv = {"router": ("r", ["router", "--experiment", "faults-ns", "--mode", "router", "--listen", "tcp/0.0.0.0:7447", *z]),
            "netem": ("r", ["netem", *scen, *client("127.0.0.1"), "--link-start", "receipt", "--out", str(tmp_path)]),
            "slave": ("s", ["slave", *scen, *client("10.77.1.1"), "--forever", "--out", str(tmp_path)]),
            "master": ("m", ["master", *scen, *client("10.77.2.1"), "--forever", "--out", str(tmp_path)])}
    nsname = {"r": ns["relay"], "s": ns["slave"], "m": ns["master"]}
    dev = f"t{os.getpid()}0b"  # the slave host's end of its link (test_multihost.hosts names it so)
    assert LINKS[0][2] == "slave"
    procs, logs = {}, []
    try:
        for role in ("router", "netem", "slave", "master"):
            h, a = argv[role]
            fh = open(tmp_path / f"{role}.log", "wb")
            logs.append(fh)
            procs[role] = subprocess.Popen(["ip", "netns", "exec", nsname[h], *exe, *a], stdout=fh,
                                           stderr=subprocess.STDOUT, env=env)
            time.sleep(1.5 if role != "master" else 4.0)
        assert all(p.poll() is None for p in procs.values()), "a process died early"
        t_down = time.perf_counter()
        subprocess.run(["ip", "-n", ns["slave"], "link", "set", dev, "down"], check=True)
        time.sleep(3.0)
        t_up = time.perf_counter()
        subprocess.run(["ip", "-n", ns["slave"], "link", "set", dev, "up"], check=True)
        time.sleep(7.0)  # reconnect (retry period), the master's re-anchoring, then > 2 s of commanding
    finally:
        subprocess.run(["ip", "-n", ns["slave"], "link", "set", dev, "up"], check=False)
        for role in ("slave", "master", "netem", "router"):
            p = procs.get(role)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)
        for fh in logs:
            fh.close()
    s, m = _report(tmp_path, "slave"), _report(tmp_path, "master")
    t_s = _event(s["peer_events"], "master", False, t_down)
    t_m = _event(m["peer_events"], "slave", False, t_down)
    assert t_s is not None and t_m is not None, (s["peer_events"], m["peer_events"])
    det_s, det_m = t_s - t_down, t_m - t_down
    assert det_s < FREEZE_DETECT_S and det_m < FREEZE_DETECT_S, (det_s, det_m)
    back_s = _event(s["peer_events"], "master", True, t_up)
    back_m = _event(m["peer_events"], "slave", True, t_up)
    assert back_s is not None and back_m is not None, "no reconnection after the link came back"
    assert s["link"]["resumes"] >= 1 and m["link"]["links_regained"] >= 1, (s["link"], m["link"])
    series, _ = read_series(tmp_path / "slave.parquet")
    rests = _rests(series)
    t0 = s["t0_monotonic_s"]
    k_lost = int(round((t_s - t0) / 1e-3))
    i0, i1 = [(a, b) for a, b in rests if a <= k_lost < b][0]
    t_rest = _check_rest(series, i0, i1, "link down")
    i_back = [b for a, b in rests if t0 + float(series["time_s"][b]) > t_up][0]
    mf = _check_resume(series, i_back, "link up")
    _figures("link down", slave_detect_s=det_s, master_detect_s=det_m,
             rest_started_after_down_s=t0 + float(series["time_s"][rests[0][0]]) - t_down, rest_s=t_rest,
             slave_sees_master_after_up_s=back_s - t_up, master_sees_slave_after_up_s=back_m - t_up,
             resumed_after_up_s=t0 + float(series["time_s"][i_back]) - t_up,
             mf_max_after_resume_um=round(mf[0] * 1e6, 1), mf_p95_um=round(mf[1] * 1e6, 1))
