"""The following-error monitor (slave/monitor.py): the axis not where its controller takes it.

|e| = |x_vir - x_enc| above safety.following_error_window_m for longer than safety.following_error_time_s,
while the SMC closes the slave's position loop, trips ``following``: a controlled stop by the stop law (not
the SMC), latched. The monitor on its own, then the lockstep simulator with a drive that cannot deliver the
current the motion needs, where no other monitor sees anything wrong.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.lab.lockstep import simulate
from conftest import scenario
from slave.monitor import SafetyMonitor

WINDOW_M, TIME_TICKS = 0.020, 50  # the shipped defaults (common/params/safety.py), at 1 kHz
# A stage whose current limit is set 500 times too low (plant.current_limit_a = 0.03 A of 15: a mis-set drive
# parameter, which the master's and the slave's current clips read too), on a free sine of +-40 mm: the
# motor's friction (0.5 N Coulomb, 3 N s/m) takes nearly all of the 0.6 N it gives, while the frictionless
# nominal model that the master and the virtual slave run does not. The axis crawls; its current and force
# stay small, it never reaches the speed limit nor the soft limits.
WEAK = ("reference.amplitudes_m=[0.03, 0.01]", "plant.current_limit_a=0.03")
OUT_OF_THE_WAY = "safety.following_error_window_m=90.0"


def _monitor(*overrides: str) -> SafetyMonitor:
    s = scenario("paper-free-sine", *overrides)
    return SafetyMonitor(s.safety, s.run.period_s, s.smc.enabled)


def _check(m: SafetyMonitor, e: float, periods: int = 1) -> str | None:
    return m.check(0.0, 0.0, 0.0, 0.0, periods, e)


def test_the_window_must_be_exceeded_for_longer_than_the_time():
    m = _monitor()
    assert m.e_win == WINDOW_M and m.fe_ticks == TIME_TICKS
    assert all(_check(m, 0.999 * WINDOW_M) is None for _ in range(1000))  # inside the window: never
    assert all(_check(m, -1.001 * WINDOW_M) is None for _ in range(TIME_TICKS))  # either sign, up to the time
    assert _check(m, -1.001 * WINDOW_M) == "following"
    assert m.counts() == {"following": 1}
    # one sample back inside the window starts the time again
    for _ in range(TIME_TICKS):
        assert _check(m, 2 * WINDOW_M) is None
    assert _check(m, 0.0) is None
    assert all(_check(m, 2 * WINDOW_M) is None for _ in range(TIME_TICKS))
    assert _check(m, 2 * WINDOW_M) == "following"


def test_the_monitor_keeps_the_peak_following_error_it_checked():
    m = _monitor()
    for e in (1e-3, -3e-3, 2e-3):
        _check(m, e)
    assert m.following_checks == 3 and m.following_error_peak_m == 3e-3


def test_a_gap_counts_the_periods_it_spans_and_a_stop_resets_the_time():
    m = _monitor()
    assert _check(m, 2 * WINDOW_M, periods=TIME_TICKS) is None
    assert _check(m, 2 * WINDOW_M) == "following"  # TIME_TICKS + 1 periods beyond the window
    for _ in range(TIME_TICKS):
        _check(m, 2 * WINDOW_M)
    m.stop_started(5, 0.0)  # a stop for another reason: the time starts again when following resumes
    assert _check(m, 2 * WINDOW_M) is None
    for _ in range(TIME_TICKS - 1):
        _check(m, 2 * WINDOW_M)
    m.stop_ended()  # a torque off (no stop started) then an arm: nothing carried over either
    assert all(_check(m, 2 * WINDOW_M) is None for _ in range(TIME_TICKS))
    assert _check(m, 2 * WINDOW_M) == "following"


def test_not_monitored_without_the_smc():
    """smc.enabled = false is the paper's uncompensated comparison: no position loop on the slave, its drift is the
    experiment's result (12 mm on paper-contact-sine-variable), and a drive in torque mode has no such monitor.
    Shown with a 5 mm window, which that drift exceeds for seconds."""
    m = _monitor("smc.enabled=false")
    assert all(_check(m, 1.0) is None for _ in range(1000))
    # on the unaligned start (start.aligned = false), the series this was written on: the drift the sine's start-up
    # yank leaves is what stays beyond 5 mm for seconds (aligned, the drift peaks at 9.2 mm, beyond 5 mm for 0.51 s)
    r = simulate(scenario("paper-contact-sine-variable", "smc.enabled=false", "safety.following_error_window_m=0.005",
                          "start.aligned=false"))
    beyond = np.abs(r.series["x_virtual"] - r.series["x_slave"]) > 0.005
    edges = np.flatnonzero(np.diff(np.concatenate(([0], beyond.astype(np.int8), [0]))))
    longest = int(np.max(edges[1::2] - edges[::2])) if edges.size else 0
    assert longest > 1000 and r.slave["trips"] == {}, longest  # beyond 5 mm for over a second at once


def test_a_drive_that_cannot_follow_is_stopped():
    """Without the monitor the axis ends tens of mm behind its setpoint and nothing trips; with it, ``following``
    within a few hundred ms, a controlled stop, latched: the slave at rest, waiting for an arm."""
    blind = simulate(scenario("paper-free-sine", *WEAK, OUT_OF_THE_WAY))
    s = blind.series
    ran = s["slave_ran"] == 1.0
    lag = np.abs(s["x_virtual"] - s["x_slave"])[ran]
    assert blind.slave["trips"] == {} and float(np.max(lag)) > 1.5 * WINDOW_M
    assert np.nanmax(np.abs(s["v_slave"])) < 0.1 and np.max(np.abs(s["current"])) <= 0.03  # nothing else to see

    r = simulate(scenario("paper-free-sine", *WEAK))
    s = r.series
    trips = [e for e in r.slave["events"] if e[1] in ("trip", "torque_off")]
    assert r.slave["trips"] == {"following": 1} and r.slave["counters"]["torque_offs"] == 0, trips
    k = trips[0][0]
    assert k < 1000, trips  # ticks of 1 ms
    assert r.slave["latch"]["fault"] == "following"
    assert s["resting"][-1] == 1.0 and s["latch"][-1] == 2.0  # stopped, waiting for an arm
    assert np.max(np.abs(s["v_slave"][-500:])) < 1e-3
    # until the trip the slave had followed as blind did: the same series up to the tick before it
    for c in ("x_slave", "x_virtual", "current"):
        assert np.array_equal(s[c][:k], blind.series[c][:k]), c
    print(f"weak drive: blind lag max {np.max(lag) * 1e3:.1f} mm, no trip; monitored: following at tick {k}, "
          f"lag then {abs(s['x_virtual'][k - 1] - s['x_slave'][k - 1]) * 1e3:.2f} mm")


@pytest.mark.parametrize("name", ["paper-contact-sine", "paper-contact-triangle", "bilateral-stiff-wall"])
def test_the_builtins_stay_far_inside_the_window(name):
    """The SMC on: the largest |e| the monitor sees on the built-ins is under 0.2 mm, 1 % of the window."""
    r = simulate(scenario(name))
    seen = r.slave["following"]
    assert seen["checks"] > 5000 and 0.0 < seen["peak_error_m"] < 0.01 * WINDOW_M
    assert "following" not in r.slave["trips"]
