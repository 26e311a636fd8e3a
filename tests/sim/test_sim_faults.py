"""Faults in the lockstep simulator (``[[faults.events]]``): the supervision the processes run, deterministic and fast.

Each test schedules a fault on a built-in scenario and checks what the slave's motor did (the drive's
ground truth: position, speed, contact force), what the supervisors counted and logged, and that the
run resumes where it should. The real-time fault tests (tests/realtime/test_faults.py) repeat a few of these
through the real processes.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.lab.lockstep import simulate
from conftest import scenario

SOFT, MARGIN = 0.05, 0.001  # the shipped soft limits and position margin (common/params/safety.py)
SPEED_LIMIT = 0.30
FORCE_LIMIT = 50.0
FORGED = '{kind="forged_commands", start_s=3.0, duration_s=3.0, current_a=%s, position_m=%s}'
# the genuine commands lost meanwhile (sent from 2.8 s on): the forged ones, due at the same ticks, do not conflict
BOMB = 'faults.events=[{kind="link_outage", start_s=2.8, duration_s=3.3, direction="forward"}, ' + FORGED + ']'


def _faults(*events: str) -> str:
    return "faults.events=[" + ", ".join("{" + e + "}" for e in events) + "]"


def _ran(r, col):
    s = r.series
    return s[col][s["slave_ran"] == 1.0]


def _check_safe_and_stopped(r, label):
    """The must-show of a forged or buggy stream: position, speed, force bounded; at rest at the end, holding little."""
    x, v, f = _ran(r, "x_slave"), _ran(r, "v_slave"), _ran(r, "f_env")
    assert np.all(np.abs(x) <= SOFT + MARGIN), f"{label}: |x| {np.max(np.abs(x)) * 1e3:.2f} mm"
    assert np.max(np.abs(v)) <= SPEED_LIMIT, f"{label}: |v| {np.max(np.abs(v)):.3f} m/s"
    assert np.max(f) <= 100.0 and np.max(f) <= FORCE_LIMIT, f"{label}: force {np.max(f):.1f} N"
    assert np.max(np.abs(v[-500:])) < 1e-3, f"{label}: still moving at the end"
    assert f[-1] <= 25.0, f"{label}: holding {f[-1]:.1f} N at the end"
    assert r.series["resting"][-1] == 1.0 and r.series["latch"][-1] == 2.0, label  # stopped, waiting for an arm
    assert sum(r.slave["trips"].values()) >= 1 and r.slave["latch"]["fault"], label
    return float(np.max(np.abs(x))), float(np.max(np.abs(v))), float(np.max(f)), float(f[-1])


@pytest.mark.parametrize("name", ["paper-contact-sine", "paper-free-sine"])
@pytest.mark.parametrize("sign", [1, -1])
def test_forged_current_bomb_is_contained(name, sign):
    """15 A of feed-forward toward +-49 mm (inside the soft limit), taking the genuine commands' place for 3 s while
    those are lost: the limits on measured values hold it."""
    r = simulate(scenario(name, BOMB % (15.0 * sign, 0.049 * sign)))
    xm, vm, fm, fend = _check_safe_and_stopped(r, f"{name} bomb {sign:+d}")
    assert r.slave["setpoint"]["feedforward_clipped"] > 0  # the bomb did reach the control law
    assert r.slave["gate"]["conflict"] == 0
    print(f"{name} bomb {sign:+d}: |x| max {xm * 1e3:.2f} mm, |v| max {vm:.3f} m/s, force max {fm:.1f} N, "
          f"holding {fend:.1f} N, trips {r.slave['trips']}")


@pytest.mark.parametrize("name", ["paper-contact-sine", "paper-free-sine"])
def test_a_forged_stream_beside_the_genuine_one_conflicts_at_its_first_command(name):
    """The same bomb while the genuine commands flow: its first command, for a tick whose genuine command waits in
    the playout buffer, is a conflict (whatever its publish number): latched trip, nothing of it played."""
    r = simulate(scenario(name, "faults.events=[" + FORGED % (15.0, 0.049) + "]"))
    assert r.slave["gate"]["conflict"] == 1 and r.slave["counters"]["conflicts"] == 1
    assert r.slave["latch"]["fault"] == "command_conflict"
    assert r.slave["setpoint"]["feedforward_clipped"] == 0  # the bomb never reached the control law
    trip = [e for e in r.slave["events"] if e[1] == "trip"]
    assert trip == [[3000, "trip", "command_conflict"]], trip
    x = _ran(r, "x_slave")
    assert np.max(np.abs(x)) < 0.015 and np.max(np.abs(_ran(r, "v_slave")[-500:])) < 1e-3


@pytest.mark.parametrize("how", ["gain fault from 3 s", "kp from the start"])
def test_buggy_master_kp_times_100_is_contained(how):
    sets = [_faults('kind="master_gain", start_s=3.0, duration_s=7.0, kp_factor=100.0')] if how.startswith("gain") \
        else ["controller.kp=40000"]
    r = simulate(scenario("paper-contact-sine", *sets))
    xm, vm, fm, fend = _check_safe_and_stopped(r, how)
    print(f"kp x100 ({how}): |x| max {xm * 1e3:.2f} mm, |v| max {vm:.3f} m/s, force max {fm:.1f} N, trips "
          f"{r.slave['trips']}")


def test_the_stop_does_not_rely_on_the_smc():
    """The printed SMC inside the DOB loop runs away; the speed limit trips and the stop law (PD + DOB) stops it."""
    r = simulate(scenario("paper-free-sine", "smc.form='paper'", "smc.injection='inside_dob'"))
    assert r.slave["trips"] == {"speed": 1} and r.slave["counters"]["torque_offs"] == 0
    v = _ran(r, "v_slave")
    assert np.max(np.abs(v[-1000:])) < 1e-3


def test_torque_off_when_the_controlled_stop_fails():
    """A disturbance the current limit cannot hold (80 N against 5 A x 21 N/A): the stop fails -> torque off."""
    r = simulate(scenario("paper-free-sine", "plant.current_limit_a=5.0", "disturbance.kind='step'",
                          "disturbance.force_n=-150.0", "disturbance.start_s=3.0"))
    assert r.slave["trips"] == {"speed": 1, "stop_failed": 1} and r.slave["counters"]["torque_offs"] == 1
    assert r.slave["latch"]["fault"] == "stop_failed"
    k = int(np.argmax(r.series["mode"] == 3.0))
    assert k > 0 and np.all(r.series["current"][k:] == 0.0)


def test_a_current_trip_whose_stop_fails_still_goes_torque_off():
    """The same disturbance with the speed limit out of the way: the current monitor trips first, its stop's
    setpoint starts at rest and the stop is judged from the axis's speed; the axis, pushed harder than the drive
    can hold, speeds up instead of braking, and the stop fails within the overload time: torque off."""
    r = simulate(scenario("paper-free-sine", "plant.current_limit_a=5.0", "disturbance.kind='step'",
                          "disturbance.force_n=-150.0", "disturbance.start_s=3.0", "safety.speed_limit_m_per_s=90.0"))
    assert r.slave["trips"] == {"current": 1, "stop_failed": 1} and r.slave["counters"]["torque_offs"] == 1
    ev = [(k, kind, what) for k, kind, what in r.slave["events"] if kind in ("trip", "torque_off")]
    assert ev[0][1:] == ("trip", "current") and ev[1][1:] == ("torque_off", "stop_failed")
    assert ev[1][0] - ev[0][0] <= 10  # within the overload time of the trip, not a timeout later


@pytest.mark.parametrize("amplitude_m", [0.03, 0.05])
def test_a_force_trip_at_speed_stops_the_axis_in_contact_instead_of_letting_the_wall_throw_it(amplitude_m):
    """A sine of 30-50 mm into the paper's wall (6 mm, 5000 N/m) meets it at speed and trips the force limit.
    The stop's setpoint starts from rest, but no drive stops a moving axis at once: judged from rest, the stop
    failed within the overload time and went torque off, and the compressed wall threw the free axis back, beyond
    the soft limits. Judged from the axis's speed, it is a controlled stop and a hold that backs off the wall: no
    torque off, the axis stays at the wall."""
    r = simulate(scenario("paper-contact-sine", f"reference.amplitudes_m=[{amplitude_m}, 0.0]"))
    s = r.series
    rest = np.where(s["resting"] == 1.0)[0]
    assert r.slave["trips"] == {"force": 1} and r.slave["counters"]["torque_offs"] == 0, r.slave["trips"]
    assert rest.size > 0 and abs(s["v_slave"][rest[0]]) > 0.09  # the trip came at speed
    x_after = s["x_slave"][rest[0]:]
    assert np.nanmin(x_after) >= 0.006 and np.nanmax(x_after) < 0.025, (np.nanmin(x_after), np.nanmax(x_after))
    assert np.all(s["mode"][rest[0]:] != 3.0)  # never torque off


def test_commands_beyond_the_window_are_refused_and_leave_no_trace():
    """A forged stream 6 s ahead (the playout window is 5 s): every one refused and counted, the run unchanged."""
    clean = simulate(scenario("paper-contact-sine"))
    r = simulate(scenario("paper-contact-sine", _faults(
        'kind="forged_commands", start_s=3.0, duration_s=1.0, current_a=15.0, position_m=0.049, lead_s=6.0')))
    assert r.slave["gate"]["ahead"] == 1000
    for c in ("x_slave", "x_virtual", "current"):
        assert np.array_equal(r.series[c], clean.series[c]), c
    p = r.slave["playout"]
    assert p["peak_pending"] <= p["max_pending"] and p["overflow"] == 0


def test_pending_buffer_stays_bounded_under_a_stream_within_the_window():
    r = simulate(scenario("paper-contact-sine", _faults(
        'kind="forged_commands", start_s=2.0, duration_s=3.0, current_a=0.0, position_m=0.0, lead_s=4.5')))
    p = r.slave["playout"]
    assert 3000 <= p["peak_pending"] <= p["max_pending"], p
    assert r.metrics.model_following_error_max_m < 50e-6  # queued far ahead, overwritten by the genuine ones


def test_a_flood_cannot_grow_the_pending_buffer_beyond_its_bound():
    """20 000 valid commands of the followed epoch, 4000 a tick for 5 ticks, at every tick number: the window
    (5 s) admits about 5000 of them, the rest are refused as too far ahead; the buffer holds at most its bound."""
    from common.messages import Command, CommandMessage
    from slave.supervisor import SlaveSupervisor

    sup = SlaveSupervisor(scenario("paper-contact-sine"))
    j = 0
    for k in range(5):
        for _ in range(4000):
            sup.command(CommandMessage(j, 7, 0.0, Command(j, j * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0)))
            j += 1
        sup.update(k, 0.0, None, True)
    p, g = sup.node.playout, sup.gate
    assert g.ahead + g.accepted == 20000 and g.ahead > 14000 and sup.counters.overflow == 0
    assert p.peak_pending <= p.max_pending == 5001


def test_a_command_replayed_after_a_rest_is_not_played():
    """Commands the slave played before a rest (sent 2.85-3.0 s), replayed just after it (3.35-3.5 s): all
    refused, as duplicates (the gate remembers the ticks of its playout window, and the high-water mark, which
    survives the rest, would make older ones stale). (A replay of a command the slave never saw, one lost in the
    outage, is indistinguishable from a very late packet: docs/safety.md.)"""
    r = simulate(scenario("paper-contact-sine", _faults(
        'kind="link_outage", direction="forward", start_s=3.0, duration_s=0.3',
        'kind="replay", start_s=3.35, duration_s=0.15, age_s=0.5')))
    c = r.slave["counters"]
    assert c["rests"] == {"watchdog": 1} and c["resumes"] == 1
    g = r.slave["gate"]
    assert g["duplicate"] == 150 and g["conflict"] == 0  # every replay refused, none taken for a forgery
    cseq = r.series["command_seq"][r.series["slave_ran"] == 1.0]
    assert np.all(np.diff(cseq) >= 0)  # the command in force never went back
    assert r.slave["playout"]["late"] == 0


def test_a_restarted_master_is_followed_and_its_predecessor_dropped():
    r = simulate(scenario("paper-contact-sine", _faults(
        'kind="master_crash", start_s=3.0, duration_s=0.5',
        'kind="replay", start_s=4.5, duration_s=0.1, age_s=1.6')))  # packets of the old master, replayed
    g, c = r.slave["gate"], r.slave["counters"]
    assert g["epochs_adopted"] == 2 and g["old_epoch"] == 100
    assert c["rests"].get("link") == 1 and c["resumes"] == 1
    e = np.abs(r.series["x_virtual"] - r.series["x_slave"])[6000:]
    assert np.nanmax(e) < 100e-6  # following the new master


def test_estop_latches_release_does_not_move_arm_does():
    # On the unaligned start (start.aligned = false), the series this was written on: the hold after this stop
    # slips once under Coulomb friction, by 0.8 um here and by 7.1 um from the state the aligned start leaves at
    # 3 s (slave/node.py's hold law; issue 23's report), which the 2 um below would take for motion.
    r = simulate(scenario("paper-contact-sine", _faults(
        'kind="estop", start_s=3.0, duration_s=1.0, station="master"', 'kind="arm", start_s=5.0'),
        "start.aligned=false"))
    s = r.series
    t = s["time_s"]
    assert np.all(s["resting"][(t >= 3.0) & (t < 5.0)] == 1.0)
    assert np.all(s["latch"][(t >= 3.0) & (t < 4.0)] == 1.0) and np.all(s["latch"][(t >= 4.0) & (t < 5.0)] == 2.0)
    still = (t >= 3.5) & (t < 5.0)  # after the stop, through the release, until the arm: no motion
    assert np.ptp(s["x_slave"][still]) < 2e-6
    assert np.all(s["master_linked"][(t > 3.01) & (t < 5.0)] == 0.0)  # the master stopped commanding too
    moving = (t >= 5.5)
    assert np.ptp(s["x_slave"][moving]) > 5e-3 and s["resting"][-1] == 0.0
    assert np.nanmax(np.abs(s["x_virtual"] - s["x_slave"])[t >= 6.5]) < 100e-6
    events = [(e[1], e[2]) for e in r.slave["events"] if e[1] in ("engage", "release", "arm", "refused")]
    assert events == [("engage", "master"), ("release", "master"), ("arm", "master")]


def test_any_station_engages_only_its_own_may_release_and_arm():
    """viz engages (any station may); its release and its arm are refused (master's rights): still latched."""
    r = simulate(scenario("paper-contact-sine", _faults(
        'kind="estop", start_s=3.0, duration_s=1.0, station="viz"', 'kind="arm", start_s=5.0, station="viz"')))
    events = [(e[1], e[2]) for e in r.slave["events"] if e[1] in ("engage", "release", "arm", "refused")]
    assert events == [("engage", "viz"), ("refused", "release from viz"), ("refused", "arm from viz")]
    assert r.series["resting"][-1] == 1.0 and r.series["latch"][-1] == 1.0


def test_a_restarted_slave_comes_up_latched():
    from common.messages import Command, CommandMessage
    from slave.latch import MemoryLatchStore, SafetyLatch
    from slave.supervisor import SlaveSupervisor

    store = MemoryLatchStore()
    SafetyLatch(store).engage("viz")
    s = scenario("paper-contact-sine")
    sup = SlaveSupervisor(s, SafetyLatch(store))  # the restarted process, same store
    assert sup.resting and sup.latch.blocked and sup.latch.restored
    sup.command(CommandMessage(0, 5, 0.0, Command(0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)))
    sup.update(0, 0.0, None, True)
    assert sup.counters.discarded_blocked == 1 and sup.latch_code == 1


def test_a_3_s_slave_stall_trips_the_drive_watchdog_and_the_motor_moved_under_the_held_current():
    from drives.environment import make_environment
    from drives.disturbance import ExternalForce
    from drives.plant import LinearMotor

    s = scenario("paper-contact-sine", _faults('kind="slave_stall", start_s=3.0, duration_s=3.0'))
    r = simulate(s)
    se = r.series
    k0, k1 = 3000, 6000
    assert np.all(se["slave_ran"][k0:k1] != 1.0) and np.all(np.isnan(se["x_slave"][k0:k1]))  # the stall shows
    assert r.link_stats["drive_setpoint_timeouts"] == 1 and r.link_stats["drive_held_ticks"] == 3000
    assert r.slave["counters"]["drive_faults"] == 1 and r.slave["counters"]["longest_stall_ticks"] == 3000
    # The motor from its state at tick k0 - 1: the last current held for the drive's watchdog (50 ms, the
    # period written at k0 - 1 included), then 0, until the controller reads it again at k1.
    T = s.run.period_s
    m = LinearMotor(s.plant, T, make_environment(s.environment), ExternalForce(s.disturbance))
    m.x, m.v = se["x_slave"][k0 - 1], se["v_slave"][k0 - 1]
    held = se["current"][k0 - 1]
    for j in range(k0 - 1, k1):
        m.step(held if j < k0 - 1 + 50 else 0.0, j * T)
    assert m.x == se["x_slave"][k1] and m.v == se["v_slave"][k1]
    assert r.slave["counters"]["rests"].get("drive") == 1


def test_a_stall_under_the_watchdog_is_held_and_not_a_fault():
    r = simulate(scenario("paper-contact-sine", _faults('kind="slave_stall", start_s=3.0, duration_s=0.02')))
    assert r.link_stats["drive_setpoint_timeouts"] == 0 and r.slave["counters"]["stalls"] == 1
    assert r.slave["counters"]["rests"] == {}
    mf = np.nanmax(np.abs(r.series["x_virtual"] - r.series["x_slave"]))
    # In contact at speed, 20 ms under a current that no longer fits costs about a millimetre, as it would
    # a real drive whose controller stalled: the truth the old catch-up (computing the missed ticks late) hid.
    print(f"20 ms slave stall: model-following max {mf * 1e6:.1f} um")
    assert 100e-6 < mf < 2e-3


STALL_STARTS_S = (3.0, 4.5, 5.784, 6.2)  # free motion at speed, in contact, a turning point


def _stalls(ticks: int) -> str:
    return _faults(*(f'kind="slave_stall", start_s={t}, duration_s={ticks / 1000}' for t in STALL_STARTS_S))


def test_missed_ticks_cost_no_more_than_the_held_current():
    # A missed tick of the slave holds the drive's current one period longer: a few um, then gone. Before the
    # SMC took a gap's sigma increment whole (slave/smc.py), each single missed tick left the SMC biased and
    # the axis ran off the model for ~0.5 s: model-following max 90 um instead of 34 um, the RMS 2x.
    base = simulate(scenario("paper-contact-sine-variable")).metrics
    for ticks, max_factor, rms_factor in ((1, 1.1, 1.05), (5, None, 1.25)):
        m = simulate(scenario("paper-contact-sine-variable", _stalls(ticks))).metrics
        print(f"{len(STALL_STARTS_S)} stalls of {ticks} tick(s): model-following max {m.model_following_error_max_m * 1e6:.1f} "
              f"rms {m.model_following_error_rms_m * 1e6:.2f} um, tracking rms {m.tracking_error_rms_m * 1e6:.2f} um; "
              f"without: {base.model_following_error_max_m * 1e6:.1f} / {base.model_following_error_rms_m * 1e6:.2f} / "
              f"{base.tracking_error_rms_m * 1e6:.2f} um")
        if max_factor is not None:
            assert m.model_following_error_max_m < max_factor * base.model_following_error_max_m
        assert m.model_following_error_rms_m < rms_factor * base.model_following_error_rms_m
        assert m.tracking_error_rms_m < 1.02 * base.tracking_error_rms_m


# Start times at which, before the stop was anchored on the first on-time sample after a gap, this pause
# took the slave to torque off (stop_failed): 24 of 120 starts at 60 ms, 7 of 120 at 90 ms.
# And two of 300 ms, which before the DOB's estimate of before a gap with a drive fault was dropped (slave/dob.py)
# pushed the axis, thrown back out of the contact meanwhile, with that contact's force into stop_failed.
PAUSE_STARTS_S = ((0.06, 2.37), (0.06, 2.43), (0.06, 3.403), (0.06, 3.647), (0.06, 4.62), (0.09, 4.74),
                  (0.09, 8.53), (0.09, 2.49), (0.3, 4.74), (0.3, 4.75))


@pytest.mark.parametrize("duration_s, start_s", PAUSE_STARTS_S)
def test_a_pause_of_slave_and_relay_is_a_stop_not_a_torque_off(duration_s, start_s):
    """A pause of the machine (a hypervisor holding the VM): the slave is not run for longer than its drive's
    watchdog, which drops the current (in contact, the wall pushes the axis back at ~0.1 m/s), and the relay
    is held too, so no command is due when the slave runs again. Its velocity on that first sample is the
    mean over the gap; the stop is anchored on the next one, brings the axis to rest, and the slave resumes
    with the stream: a rest, not a latched torque off."""
    r = simulate(scenario("paper-contact-sine", _faults(
        f'kind="slave_stall", start_s={start_s}, duration_s={duration_s}',
        f'kind="link_outage", direction="forward", start_s={start_s - 0.1:.3f}, duration_s={duration_s + 0.1:.3f}')))
    c = r.slave["counters"]
    assert r.slave["trips"] == {} and c["torque_offs"] == 0, (r.slave["trips"], r.slave["events"])
    assert c["drive_faults"] == 1 and c["resumes"] >= 1
    s = r.series
    k = int(round((start_s + duration_s) * 1000))
    rest = np.where(s["resting"][k:] == 1.0)[0]
    assert rest.size > 0 and s["resting"][-1] == 0.0  # it rested, then followed again
    v = np.abs(s["v_slave"][k:k + rest[-1] + 1])
    # the stop's deceleration (10 m/s^2) from the speed it found, within the monitor's tolerance
    assert np.nanmax(v) < 0.3, np.nanmax(v)


def test_link_outage_rests_and_resumes():
    r = simulate(scenario("paper-contact-sine", _faults('kind="link_outage", start_s=3.0, duration_s=0.3')))
    c = r.slave["counters"]
    assert c["rests"] == {"watchdog": 1} and c["resumes"] == 1
    s = r.series
    rest = np.where(s["resting"] == 1.0)[0]
    assert rest[-1] - rest[0] + 1 == rest.size > 200  # one rest, until the link came back
    assert np.max(np.abs(s["v_slave"][rest[0] + 100:rest[-1]])) < 1e-3  # at rest 0.1 s after the rest began
    assert np.nanmax(np.abs(s["x_virtual"] - s["x_slave"])[5000:]) < 100e-6


def test_burst_loss_shorter_than_the_watchdog_is_bridged():
    r = simulate(scenario("paper-contact-sine", _faults(
        'kind="burst_loss", direction="both", start_s=3.0, duration_s=1.0, loss=0.5, seed=3')))
    assert r.slave["counters"]["rests"] == {} and r.link_stats["forward_sent"] < 10000
    assert r.metrics.model_following_error_max_m < 100e-6


def test_a_short_master_stall_is_caught_up_within_the_delay():
    clean = simulate(scenario("paper-contact-sine"))
    r = simulate(scenario("paper-contact-sine", _faults('kind="master_stall", start_s=3.0, duration_s=0.03')))
    assert r.slave["counters"]["rests"] == {}
    assert np.array_equal(r.series["x_slave"], clean.series["x_slave"])  # the skipped ticks went out stamped on time


def test_fault_runs_are_deterministic():
    s = scenario("paper-contact-sine-variable", _faults(
        'kind="burst_loss", start_s=2.0, duration_s=1.0, loss=0.3, seed=9', 'kind="slave_stall", start_s=4.0, duration_s=0.2',
        'kind="master_crash", start_s=6.0, duration_s=0.4'))
    a, b = simulate(s), simulate(s)
    for c in a.series:
        assert np.array_equal(a.series[c], b.series[c], equal_nan=True), c
    assert a.slave == b.slave


def test_a_fault_event_names_its_problem():
    from common.params.schema import ScenarioError

    with pytest.raises(ScenarioError, match=r"faults.events\[0\].loss: not used by kind 'link_outage'"):
        scenario("paper-contact-sine", _faults('kind="link_outage", start_s=1.0, duration_s=0.1, loss=0.3'))
    with pytest.raises(ScenarioError, match=r"faults.events\[0\].kind: must be one of"):
        scenario("paper-contact-sine", _faults('kind="meteor", start_s=1.0, duration_s=0.1'))
    with pytest.raises(ScenarioError, match=r"faults.events\[0\].start_s: 20.0 s is not within the run"):
        scenario("paper-contact-sine", _faults('kind="master_stall", start_s=20.0, duration_s=0.1'))


def test_a_wall_too_stiff_for_the_experiment_trips_the_force_limit_and_the_hold_lets_go():
    """The paper's sine into a 20 000 N/m wall asks for about 80 N: the force limit (50 N for 5 ms) stops the
    slave from rest, and the hold backs away until it presses no more than hold_force_max_n (20 N)."""
    r = simulate(scenario("paper-contact-sine", "environment.stiffness_n_per_m=20000.0"))
    f = _ran(r, "f_env")
    assert r.slave["trips"] == {"force": 1}
    assert np.max(f) <= 100.0 and f[-1] <= 25.0, (np.max(f), f[-1])
    assert np.max(np.abs(_ran(r, "v_slave"))) <= SPEED_LIMIT
    print(f"stiff wall: force max {np.max(f):.1f} N, holding {f[-1]:.1f} N")
