"""Faults on the real processes over loopback: the integration tests behind the simulator's fault tests.

tests/sim/test_sim_faults.py covers the fault matrix in the lockstep simulator, which runs the same
supervisors; these run the real master, slave and relay (and a network-namespace link) for what only
they can show: a rogue master through the relay, a buggy master, a drive that cannot follow (the
following-error monitor), the e-stop latch surviving a kill of
the slave process, a slave frozen for 3 s (its drive's setpoint watchdog), a restarted master, a dead
link. Every process runs with a short zenoh transport lease (LEASE_MS, a --zenoh-config file), so
that a frozen peer or a dead link is noticed within it. The tests wait for the processes to be
running (their state messages) instead of sleeping for start-up.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from common.lab.harness.processes import launch, stop_all, teleop_cmd
from common.timeseries import read_series
from common.lab.verdict import SKIPPED_LIMIT
from conftest import missed_ticks
from retry import Doubtful, retry_if_doubtful
from state_probe import StateProbe

pytestmark = pytest.mark.realtime

LEASE_MS = 700  # zenoh checks the lease once per lease period: a silent peer goes within 0.7-1.4 s
EXIT_DETECT_S = 0.100  # a peer that exits: its token goes with its connection
FREEZE_DETECT_S = 1.5  # a dead link: within two lease periods (1.4 s)
REST_V = 1e-3  # m/s: "at rest"
SCEN = "paper-contact-sine"
SOFT, MARGIN, SPEED_LIMIT, FORCE_LIMIT = 0.05, 0.001, 0.30, 50.0  # the shipped [safety] defaults
ATTEMPTS = 3  # runs of a fault test, for one in which the slave was run on time (tests/retry.py)
MF_P95_M = 250e-6  # following again after a fault: see _following_again


def _retried(tmp_path, label: str, one_run):
    """``one_run(out)`` up to ATTEMPTS times, each in its own directory, by the shared rule (tests/retry.py): a run
    refused as not run on time (Doubtful: the slave missed ticks in the span judged, and the errors may be the
    machine's rather than the controller's) is run again; a run that fails otherwise fails the test at once, and
    no run on time in ATTEMPTS fails it too."""
    def one(attempt):
        out = tmp_path / str(attempt)
        out.mkdir()
        return one_run(out)

    return retry_if_doubtful(label, ATTEMPTS, one)


def _following_again(series, sel, label: str) -> float:
    """Model-following p95 over the rows ``sel``, held to MF_P95_M. A run in which the slave missed more than the
    verdict's share of the span's ticks (common.lab.verdict.SKIPPED_LIMIT: seen in CI, 245 and 331 of about 2000,
    p95 4.7 and 9.9 mm), or missed more than 0.1 % of them and misses the bound (a missed tick costs 25-114 um for
    a few ticks: the motor ran on under the held current, docs/safety.md), is refused (Doubtful) and run
    again; a run that misses the bound with fewer missed ticks fails."""
    mf = np.abs(series["x_virtual"] - series["x_slave"])[sel]
    assert mf.size > 500, f"{label}: {mf.size} rows"
    missed, span = missed_ticks(series, sel)
    p95 = float(np.percentile(mf, 95))
    said = f"{label}: model-following p95 {p95 * 1e6:.1f} um over {mf.size} ticks, {missed} of {span} missed"
    if missed > SKIPPED_LIMIT * span or (p95 >= MF_P95_M and missed > 0.001 * span):
        raise Doubtful(said)
    print(said)
    assert p95 < MF_P95_M, f"{said}: over {MF_P95_M * 1e6:.0f} um"
    return p95


def _zenoh_config(tmp_path) -> str:
    f = tmp_path / "lease.json5"
    f.write_text(json.dumps({"mode": "peer", "scouting": {"multicast": {"enabled": False}},
                             "listen": {"endpoints": ["tcp/127.0.0.1:0"]},
                             "transport": {"link": {"tx": {"lease": LEASE_MS, "keep_alive": 4}}},
                             # a client whose session dropped retries its router every 0.25-0.5 s (default 1-4 s)
                             "connect": {"retry": {"period_init_ms": 250, "period_max_ms": 500,
                                                   "period_increase_factor": 1.5}}}))
    return str(f)


def _extra(tmp_path, slave=(), master=()) -> dict:
    z = ["--zenoh-config", _zenoh_config(tmp_path)]
    return {"netem": z, "slave": ["--forever", *z, *slave], "master": ["--forever", *z, *master]}


def _report(path, role):
    return json.loads((path / f"{role}.json").read_text())


def _event(events, role, alive, after):
    for t, r, a in events:
        if r == role and a == alive and t >= after:
            return t
    return None


def _restart(run: dict, role: str, log_name: str):
    argv = list(run["procs"][role].args)
    for start in ("--start-at", "--start-file"):  # a restarted process starts now (on its role's tick grid)
        if start in argv:
            i = argv.index(start)
            argv = argv[:i] + argv[i + 2:]
    fh = open(run["out"] / log_name, "wb")
    run["logs"][log_name] = fh
    p = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    run["procs"][role] = p
    return p


def _latch(run, *args, timeout_s: float = 5.0) -> subprocess.CompletedProcess:
    return subprocess.run(teleop_cmd(*args, "--experiment", run["experiment"], "--connect", run["hub"],
                                     "--timeout", str(timeout_s), "--open"), capture_output=True, text=True, timeout=30)


def _check_safe_and_stopped(series, label: str) -> tuple[float, float, float, float]:
    x, v, f = series["x_slave"], series["v_slave"], series["f_env"]
    assert np.all(np.abs(x) <= SOFT + MARGIN), f"{label}: |x| {np.max(np.abs(x)) * 1e3:.2f} mm"
    assert np.max(np.abs(v)) <= SPEED_LIMIT, f"{label}: |v| {np.max(np.abs(v)):.3f} m/s"
    assert np.max(f) <= FORCE_LIMIT, f"{label}: force {np.max(f):.1f} N"
    assert np.max(np.abs(v[-300:])) < REST_V and series["resting"][-1] == 1.0, f"{label}: not at rest at the end"
    assert series["latch"][-1] == 2.0, f"{label}: not waiting for an arm"
    assert f[-1] <= 25.0, f"{label}: holding {f[-1]:.1f} N"
    return float(np.max(np.abs(x))), float(np.max(np.abs(v))), float(np.max(f)), float(f[-1])


def _rogue_master(run: dict, stop: threading.Event, sent: list, current_a: float, position_m: float) -> None:
    """A third party that plays master: its own liveliness token on alive/master and a schema-valid command
    stream of its own epoch on raw/command (through the relay), at the wall clock's 1 kHz."""
    import zenoh

    from common.codec import encode_command
    from common.messages import Command
    from common.transport.config import make_config
    from common.transport.keys import Keys

    keys = Keys(run["experiment"])
    session = zenoh.open(make_config("peer", None, [run["hub"]]))
    token = session.liveliness().declare_token(keys.alive("master"))
    pub = session.declare_publisher(keys.raw_command, express=True)
    epoch = 1 + secrets.randbelow(1 << 40)
    t0 = time.perf_counter()
    n, last = 0, -1
    try:
        while not stop.is_set():
            tick = int((time.perf_counter() - t0) * 1000)
            if tick > last:  # one message a tick, as a sender's stream is (a second one for a tick conflicts)
                pub.put(encode_command(n, Command(tick, tick * 1e-3, current_a, position_m, 0.0, position_m, 0.0),
                                       epoch=epoch))
                n += 1
                last = tick
            time.sleep(0.0002)
    finally:
        sent.append(n)
        pub.undeclare()
        token.undeclare()
        session.close()


def _missed_before_peak_speed(series) -> int:
    """Slave ticks not run (the ``skipped`` column counts those missed before each row) up to the sample of the
    peak measured speed: the motor ran on under the held current meanwhile, at up to the setpoint's
    acceleration bound (25 m/s^2, 0.025 m/s a tick), so the speed limit is not what bounds that run's peak."""
    k = int(np.argmax(np.abs(series["v_slave"])))
    return int(np.sum(series["skipped"][:k + 1]))


def _limited_run(tmp_path, label: str, one_run):
    """``one_run(out)`` -> (series, slave report) up to ATTEMPTS times, by the shared rule (tests/retry.py): a run
    within the limits is accepted; one that fails the checks after slave ticks missed before its peak speed is
    doubtful and run again, one that fails them without is failed at once; every run doubtful fails."""
    def one(attempt):
        series, report = one_run(tmp_path / str(attempt))
        missed = _missed_before_peak_speed(series)
        try:
            checked = _check_safe_and_stopped(series, label)
        except AssertionError as e:
            if missed:
                raise Doubtful(f"{e} after {missed} slave ticks missed before the peak speed") from e
            raise AssertionError(f"{e} (no slave tick missed before the peak speed)") from e
        return checked, series, report

    return retry_if_doubtful(label, ATTEMPTS, one)


def _rogue_run(out):
    out.mkdir(parents=True)
    run = launch(SCEN, [], out, startup_s=2.0, extra=_extra(out), roles=("netem", "slave"), open_mode=True)
    probe = StateProbe(run)
    stop, sent = threading.Event(), []
    rogue = threading.Thread(target=_rogue_master, args=(run, stop, sent, 15.0, 0.049), daemon=True)
    try:
        probe.wait(lambda m: m.state.seq > 500, 20.0, "the slave running")
        rogue.start()
        probe.wait(lambda m: m.latch == 2, 10.0, "a latched safety trip")
        time.sleep(1.5)  # the stop, the hold, and the rogue going on
    finally:
        stop.set()
        rogue.join(5)
        probe.close()
        stop_all(run)
    series, _ = read_series(out / "slave.parquet")
    return series, {**_report(out, "slave"), "rogue_sent": sent}


def test_rogue_master_with_a_fake_token_and_a_current_bomb_through_the_relay(tmp_path):
    """No master: a rogue one (its own alive/master token, 15 A of feed-forward toward +49 mm) through the
    relay. The slave follows the stream it is given (plain mode: anyone may command) but its limits hold."""
    (xm, vm, fm, fend), _series, s = _limited_run(tmp_path, "rogue master", _rogue_run)
    sv, sent = s["supervisor"], s["rogue_sent"]
    # the stream did reach the control law (until the trip, after the setpoint limits had acted for 50 ms)
    assert sent and sent[0] > 1000 and sv["gate"]["accepted"] > 40 and sv["counters"]["discarded_blocked"] > 500
    assert sv["setpoint"]["feedforward_clipped"] > 0 and sum(sv["trips"].values()) >= 1
    print(f"rogue master: |x| max {xm * 1e3:.2f} mm, |v| max {vm:.3f} m/s, force max {fm:.1f} N, holding "
          f"{fend:.1f} N, trips {sv['trips']}, commands accepted {sv['gate']['accepted']} of {sent[0]}")


def _kp_run(out):
    out.mkdir(parents=True)
    run = launch(SCEN, [], out, startup_s=2.0, extra=_extra(out, master=["--set", "controller.kp=40000"]), open_mode=True)
    probe = StateProbe(run)
    try:
        probe.wait(lambda m: m.latch == 2, 25.0, "a latched safety trip")
        time.sleep(1.5)
    finally:
        probe.close()
        stop_all(run)
    series, _ = read_series(out / "slave.parquet")
    return series, _report(out, "slave")


def test_buggy_master_kp_times_100(tmp_path):
    (xm, vm, fm, fend), _series, s = _limited_run(tmp_path, "kp x100", _kp_run)
    print(f"kp x100: |x| max {xm * 1e3:.2f} mm, |v| max {vm:.3f} m/s, force max {fm:.1f} N, trips "
          f"{s['supervisor']['trips']}")


def test_a_drive_that_cannot_follow_trips_the_following_error_monitor(tmp_path):
    """tests/sim/test_following_error.py on the real processes: a stage whose current limit is set to 0.03 A (of 15)
    on a +-40 mm sine falls behind its setpoint; the slave trips ``following`` (nothing else), stops, latched.
    The axis crawls (under 0.1 m/s), so a tick the slave was not run cannot make another monitor trip first."""
    overrides = ["reference.amplitudes_m=[0.03, 0.01]", "plant.current_limit_a=0.03"]
    run = launch("paper-free-sine", overrides, tmp_path, startup_s=2.0, extra=_extra(tmp_path), open_mode=True)
    probe = StateProbe(run)
    try:
        probe.wait(lambda m: m.latch == 2, 20.0, "a latched safety trip")
        time.sleep(0.5)  # the stop and the hold
    finally:
        probe.close()
        stop_all(run)
    sup = _report(tmp_path, "slave")["supervisor"]
    trips = [e for e in sup["events"] if e[1] in ("trip", "torque_off")]
    print(f"weak drive: trips {sup['trips']}, events {trips}")
    assert sup["trips"] == {"following": 1} and sup["counters"]["torque_offs"] == 0, trips
    assert sup["latch"]["fault"] == "following"
    series, _ = read_series(tmp_path / "slave.parquet")
    assert np.nanmax(np.abs(series["v_slave"])) < 0.1  # the motor's true speed, recorded on every tick run
    assert series["resting"][-1] == 1.0 and series["latch"][-1] == 2.0  # stopped, waiting for an arm
    assert np.max(np.abs(series["v_slave"][-300:])) < REST_V


def test_estop_latches_survives_a_slave_restart_release_does_not_move_arm_does(tmp_path):
    _retried(tmp_path, "e-stop", _estop_run)


def _estop_run(tmp_path):
    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra=_extra(tmp_path), open_mode=True)
    probe = StateProbe(run)
    try:
        probe.wait(lambda m: m.state.seq > 1500 and m.state.command_seq > 0, 20.0, "the slave following")
        r = _latch(run, "estop", "--station", "viz")  # any station may engage
        assert r.returncode == 0, r.stderr
        probe.wait(lambda m: m.latch == 1 and m.mode == 2, 5.0, "the slave stopped and holding")
        old = probe.latest.epoch
        run["procs"]["slave"].send_signal(signal.SIGKILL)  # the slave process dies while latched
        run["procs"]["slave"].wait(5)
        _restart(run, "slave", "slave2.log")
        probe.wait(lambda m: m.epoch != old and m.state.seq > 300, 20.0, "the restarted slave running")
        assert probe.latest.latch == 1, "the restarted slave came up without its e-stop"
        r = _latch(run, "estop", "--release", "--station", "viz", timeout_s=1.5)  # viz may not release
        assert r.returncode == 1 and probe.latest.latch == 1, r.stderr
        r = _latch(run, "estop", "--release")  # the master's station may
        assert r.returncode == 0, r.stderr
        probe.wait(lambda m: m.latch == 2, 5.0, "released, waiting to be re-armed")
        t_released = probe.latest.state.seq
        time.sleep(1.0)  # released: no motion
        t_arm = probe.latest.state.seq
        r = _latch(run, "arm")
        assert r.returncode == 0, r.stderr
        probe.wait(lambda m: m.latch == 0 and m.mode == 0, 10.0, "re-armed and following")
        time.sleep(2.5)
    finally:
        probe.close()
        stop_all(run)
    s, m = _report(tmp_path, "slave"), _report(tmp_path, "master")  # the restarted slave's report
    lt = s["supervisor"]["latch"]
    assert lt["restored"] and lt["releases"] == 1 and lt["arms"] == 1 and lt["refused"] >= 1, lt
    assert m["link"]["engages"] >= 1 and m["link"]["arms"] >= 1, m["link"]
    series, _ = read_series(tmp_path / "slave.parquet")
    tick = series["tick"]
    released = (tick >= t_released) & (tick <= t_arm)
    assert released.sum() > 500 and np.ptp(series["x_slave"][released]) < 5e-6  # released, not moving
    # Armed: following the master again. Judged by _following_again first, which refuses a run whose slave was
    # not run on time (seen in CI: 3954 of 4974 ticks missed, and the following-error monitor stopped the slave
    # 0.2 s after the resume: the machine's doing, not the controller's), then the motion itself.
    after = tick > t_arm + 1500
    p95 = _following_again(series, after, "after the arm")
    assert np.ptp(series["x_slave"][after]) > 3e-3, s["supervisor"]["trips"]
    print(f"e-stop: restarted slave latched; released {int(released.sum())} ticks without motion "
          f"(ptp {np.ptp(series['x_slave'][released]) * 1e6:.2f} um); after the arm model-following p95 "
          f"{p95 * 1e6:.1f} um")


def test_slave_frozen_3_s_trips_its_drive_watchdog_and_the_motor_ran_on_under_the_held_current(tmp_path):
    from drives.disturbance import ExternalForce
    from drives.environment import make_environment
    from drives.plant import LinearMotor
    from common.scenarios import load_scenario

    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra=_extra(tmp_path), open_mode=True)
    probe = StateProbe(run)
    try:
        probe.wait(lambda m: m.state.seq > 2000 and m.state.command_seq > 0, 20.0, "the slave following")
        run["procs"]["slave"].send_signal(signal.SIGSTOP)
        time.sleep(3.0)
        run["procs"]["slave"].send_signal(signal.SIGCONT)
        n0 = probe.count
        probe.wait(lambda m: probe.count > n0 + 2000, 20.0, "the slave running again")
    finally:
        for p in run["procs"].values():
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
        probe.close()
        stop_all(run)
    s = _report(tmp_path, "slave")
    assert s["link"]["longest_stall_ticks"] >= 2900
    series, _ = read_series(tmp_path / "slave.parquet")
    tick = series["tick"]
    gaps = np.diff(tick)
    i = int(np.argmax(gaps))
    assert gaps[i] >= 2900 and series["skipped"][i + 1] == gaps[i] - 1  # the stall shows: no rows for it
    # The freeze trips the watchdog; so may a pause of the machine (a VM's hypervisor, tens of ms) elsewhere in the
    # run: every trip must be one of the stalls the series shows (a gap longer than the watchdog's 50 ms).
    sc = load_scenario(SCEN)
    T = sc.run.period_s
    wd_ticks = round(s["drive"]["setpoint_watchdog_s"] / T)
    stalls = int((gaps > wd_ticks).sum())
    trips = s["drive"]["setpoint_timeouts"]
    assert 1 <= trips <= stalls and s["link"]["drive_faults"] >= 1, (s["drive"], stalls)
    # The motor from the last row before the stall: that row's current held for the drive's 50 ms watchdog
    # (the period it was written for included), then none, up to the first row after it.
    mot = LinearMotor(sc.plant, T, make_environment(sc.environment), ExternalForce(sc.disturbance))
    mot.x, mot.v = series["x_slave"][i], series["v_slave"][i]
    k0, k1 = int(tick[i]), int(tick[i + 1])
    for j in range(k0, k1):
        mot.step(series["current"][i] if j < k0 + wd_ticks else 0.0, j * T)
    assert mot.x == pytest.approx(series["x_slave"][i + 1], abs=1e-12)
    assert 1 <= s["supervisor"]["counters"]["rests"].get("drive", 0) <= trips
    print(f"slave frozen: {int(gaps[i]) - 1} ticks not run, drive watchdog tripped, motor moved "
          f"{(series['x_slave'][i + 1] - series['x_slave'][i]) * 1e3:.3f} mm meanwhile (as computed)")


def test_master_killed_and_restarted_is_a_new_epoch(tmp_path):
    _retried(tmp_path, "master killed", _master_killed_run)


def _master_killed_run(tmp_path):
    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra=_extra(tmp_path), open_mode=True)
    probe = StateProbe(run)
    try:
        probe.wait(lambda m: m.state.seq > 1500 and m.state.command_seq > 0, 20.0, "the slave following")
        t_kill = time.perf_counter()
        run["procs"]["master"].send_signal(signal.SIGKILL)
        run["procs"]["master"].wait(5)
        probe.wait(lambda m: m.mode == 2, 5.0, "the slave holding")
        _restart(run, "master", "master2.log")
        probe.wait(lambda m: m.mode == 0, 20.0, "the slave following the new master")
        time.sleep(2.5)
    finally:
        probe.close()
        t_stop = time.perf_counter()  # CLOCK_MONOTONIC, as the slave's t0_monotonic_s
        stop_all(run)
    s = _report(tmp_path, "slave")
    det = _event(s["peer_events"], "master", False, t_kill) - t_kill
    assert det < EXIT_DETECT_S, det
    sv = s["supervisor"]
    assert sv["gate"]["epochs_adopted"] == 2 and s["link"]["rests_link"] == 1 and s["link"]["resumes"] >= 1
    series, _ = read_series(tmp_path / "slave.parquet")
    # the 2000 ticks before the processes were stopped: stop_all stops the master first, and the slave rests
    # (by its watchdog) while the master writes its outputs, a second or more on a loaded machine (CI: 1066 and
    # 1112 rows resting in the slave's last 2000)
    k_stop = (t_stop - s["t0_monotonic_s"]) / 1e-3
    last = (series["tick"] > k_stop - 2000) & (series["tick"] <= k_stop)
    follow = np.where((series["resting"] == 0) & last)[0]
    if follow.size <= 1000:  # few rows: a slave not run on time (seen in CI: 725 and 837) is run again
        missed, span = missed_ticks(series, np.where(last)[0])
        said = (f"after the new master: {follow.size} rows following in the last {span} ticks, {missed} ticks "
                f"missed, {int(np.count_nonzero(last)) - follow.size} rows resting")
        if missed > SKIPPED_LIMIT * span:
            raise Doubtful(said)
        pytest.fail(said)
    p95 = _following_again(series, follow, "after the new master")
    print(f"master killed: slave saw it after {det * 1e3:.1f} ms; new epoch adopted; model-following p95 "
          f"{p95 * 1e6:.1f} um after the resume")


# ----------------------------------------------------------------------------- a link down, in namespaces

from tests.deploy.test_multihost import LINKS, hosts  # noqa: E402,F401  (the namespace harness; hosts: the fixture)


def test_link_down_and_up_namespaces(hosts, tmp_path):
    """Three namespaces (tests/deploy/test_multihost.py): router + relay on the relay host, slave and master on
    theirs, all clients of the router. The slave's link is taken down for 3 s (`ip link set DEV down`
    in the slave's namespace), then brought back up: nothing closes the TCP connection, so each side
    notices by its lease. The slave rests; the master stops commanding; both resume once the client
    session has reconnected."""
    _retried(tmp_path, "link down", lambda out: _link_down_run(hosts, out))


def _link_down_run(hosts, tmp_path):
    ns = hosts
    z = ["--zenoh-config", _zenoh_config(tmp_path)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    exe = teleop_cmd()
    scen = [SCEN, "--experiment", "faults-ns"]
    client = lambda ip: ["--mode", "client", "--connect", f"tcp/{ip}:7447", *z]  # noqa: E731
    argv = {"router": ("r", ["router", "--experiment", "faults-ns", "--mode", "router", "--listen", "tcp/0.0.0.0:7447", *z]),
            "netem": ("r", ["netem", *scen, *client("127.0.0.1"), "--link-start", "receipt", "--out", str(tmp_path)]),
            "slave": ("s", ["slave", *scen, *client("10.77.1.1"), "--forever", "--out", str(tmp_path),
                            "--latch-file", str(tmp_path / "latch.json")]),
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
    assert _event(s["peer_events"], "master", True, t_up) is not None, "no reconnection after the link came back"
    assert s["link"]["resumes"] >= 1 and m["link"]["links_regained"] >= 1, (s["link"], m["link"])
    series, _ = read_series(tmp_path / "slave.parquet")
    rest = series["resting"] == 1.0
    t0 = s["t0_monotonic_s"]
    during = (t0 + series["time_s"] > t_down + FREEZE_DETECT_S) & (t0 + series["time_s"] < t_up)
    assert np.all(rest[during]), "the slave did not rest while its link was down"
    assert np.max(np.abs(series["v_slave"][during])) < REST_V
    late = (t0 + series["time_s"] > t_up + 5.0) & ~rest
    p95 = _following_again(series, late, "after the link came back")
    print(f"link down: slave saw it after {det_s * 1e3:.0f} ms, master after {det_m * 1e3:.0f} ms; model-following "
          f"p95 {p95 * 1e6:.1f} um after the resume")
