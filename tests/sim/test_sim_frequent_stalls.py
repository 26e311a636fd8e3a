"""A slave that misses a third to a half of its ticks, for seconds: the SMC's proportional part held by the drive.

Containers without real-time scheduling on a loaded machine run the slave like this (the docker compose demo:
a sixth of its ticks missed over a run, a third to a half for seconds, gaps of tens of ms; tests/data holds one
such recorded pattern). The SMC's
proportional part is deadbeat for a current held one period; held m periods it overshoots m times, so under
gaps that keep coming the axis oscillates about the virtual slave until the speed monitor stops it. The SMC
scales that part by the hold it expects (slave/smc.py); these runs check that the axis is kept following:
no trip, no rest. Before that scaling, each of them tripped `speed`.
"""

from __future__ import annotations

import dataclasses
import json
import random
from pathlib import Path

import numpy as np

from common.lab.lockstep import simulate
from common.params.faults import FaultEvent, FaultsParams
from conftest import scenario

RECORDED = Path(__file__).resolve().parents[1] / "data" / "compose-slave-stalls-2026-12-22.json"


def _with_stalls(s, stalls_ticks):
    T = s.run.period_s
    events = tuple(FaultEvent(kind="slave_stall", start_s=round(k * T, 6), duration_s=n * T)
                   for k, n in stalls_ticks if (k + n) * T < s.run.duration_s - 0.1)
    return dataclasses.replace(s, faults=FaultsParams(events))


def _random_stalls(seed: int, gap_ticks: tuple[int, int], run_ticks: tuple[int, int], start_tick: int, end_tick: int):
    rng = random.Random(seed)
    k, out = start_tick, []
    while k < end_tick:
        n = rng.randint(*gap_ticks)
        out.append((k, n))
        k += n + rng.randint(*run_ticks)
    return out


def _check_followed(r, label: str) -> None:
    s = r.series
    ran = s["slave_ran"] == 1.0
    missed = 1.0 - ran.mean()
    m = r.metrics
    print(f"{label}: {missed * 100:.0f} % of the slave's ticks missed; trips {r.slave['trips']}; model-following "
          f"max {m.model_following_error_max_m * 1e6:.0f} rms {m.model_following_error_rms_m * 1e6:.0f} um; "
          f"speed max {np.nanmax(np.abs(s['v_slave'])):.3f} m/s")
    assert missed > 0.25, missed  # the run is the stressed one it claims to be
    assert r.slave["trips"] == {}, (label, r.slave["trips"], r.slave["events"][:5])
    assert r.slave["counters"]["rests"] == {}, r.slave["counters"]["rests"]
    assert np.all(s["resting"][1000:][ran[1000:]] == 0.0)  # following from 1 s on
    # on time 8 um; here 81 and 125 um; without the SMC 2.7 mm on time, and a position trip under these stalls
    assert m.model_following_error_rms_m < 200e-6, m.model_following_error_rms_m


def test_the_stall_pattern_recorded_in_a_compose_demo_is_followed_without_a_trip():
    doc = json.loads(RECORDED.read_text())
    s = scenario("paper-contact-sine", "run.duration_s=8.0")
    assert doc["period_s"] == s.run.period_s
    _check_followed(simulate(_with_stalls(s, doc["stalls"])), "recorded compose stalls")


def test_random_gaps_of_2_to_10_ticks_every_2_to_6_are_followed_without_a_trip():
    s = scenario("paper-contact-sine")
    stalls = _random_stalls(0, (2, 10), (2, 6), 1000, int(s.run.duration_s / s.run.period_s) - 500)
    _check_followed(simulate(_with_stalls(s, stalls)), "random 2-10 tick gaps")
