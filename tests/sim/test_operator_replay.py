"""A console run's operator trace replayed in the simulator: the master's target series is a pure function of the
samples and the ticks they were taken at (master/operator_input.py, master/operator_trace.py)."""

from __future__ import annotations

import math

import numpy as np

from common.lab.lockstep import simulate
from common.messages import OperatorSample
from common.scenarios import load_scenario
from master.operator_input import live_target
from master.operator_trace import read_trace, samples_by_tick, write_trace


def _trace(ticks: int, every: int = 16) -> list[tuple]:
    rows, n = [], 0
    for k in range(0, ticks, every):
        x = 0.01 * math.sin(2 * math.pi * 0.5 * k * 1e-3) + 0.004 * (k > 2000)
        rows.append((k, n, 7, 1.7e12 + k + 0.25, x, 1.7e12 + k + 1.0))
        n += 1
    return rows


def test_the_trace_round_trips_bit_for_bit(tmp_path):
    rows = _trace(3000)
    write_trace(tmp_path / "t.csv", rows)
    back = read_trace(tmp_path / "t.csv")
    assert back == [tuple(r) for r in rows]


def test_the_simulator_follows_the_trace_and_its_target_is_the_filter_of_the_samples(tmp_path):
    s = load_scenario("paper-free-sine")
    rows = _trace(s.run.ticks)
    write_trace(tmp_path / "t.csv", rows)
    by = samples_by_tick(read_trace(tmp_path / "t.csv"))
    r = simulate(s, by)
    target = np.asarray(r.series["target"])
    live = live_target(s)  # the same filter stepped alone over the same samples
    alone = []
    for k in range(s.run.ticks):
        for smp in by.get(k, ()):
            live.filter.offer(smp)
        live.tick(k)
        alone.append(live.filter.position_m)
    assert target.tobytes() == np.asarray(alone).tobytes()
    assert np.array_equal(np.asarray(r.series["x_master"]), target)  # the master's reference is the target
    again = simulate(s, by)
    assert np.asarray(again.series["target"]).tobytes() == target.tobytes()
    # the slave followed the person's target through the delayed link
    assert r.metrics.tracking_error_max_m < 1.5e-3 and not r.metrics.void


def test_a_bilateral_master_takes_the_trace_as_the_hands_intention():
    s = load_scenario("bilateral-contact-sine")
    rows = _trace(s.run.ticks)
    r = simulate(s, samples_by_tick(rows))
    assert np.array_equal(np.asarray(r.series["x_int"]), np.asarray(r.series["target"]))
    dev, target = np.asarray(r.series["x_device"])[1000:], np.asarray(r.series["target"])[1000:]
    free = target < s.environment.wall_position_m - 2e-3
    # the hand (a 1000 N/m spring) pulls the device along, a couple of millimetres behind at 31 mm/s
    assert free.sum() > 1000 and np.corrcoef(dev[free], target[free])[0, 1] > 0.95
    assert np.max(np.abs(dev - target)[free]) < 2.5e-3
    beyond = target > s.environment.wall_position_m + 2e-3
    assert beyond.sum() > 500 and np.all(dev[beyond] < target[beyond])  # past the wall the rendered force resists


def test_a_sample_is_an_operator_sample():
    assert OperatorSample(1, 2, 3.0, 0.004).target_m == 0.004
