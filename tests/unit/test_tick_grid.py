"""A process started without --start-at takes its role's place on the wall clock's tick grid (issue 22, item 7):
a master restarted next to a running slave keeps the phase the demo gave the pair."""

from __future__ import annotations

import time

import pytest

from common.lab.harness.processes import DEFAULT_SLAVE_PHASE_S
from common.transport.args import ROLE_PHASE, grid_instant, start_time_from_args

T = 1e-3


def _phase_ms(a: float, b: float) -> float:
    return ((a - b) % T) * 1e3


def _off_ms(a: float, b: float, phase_s: float) -> float:
    """How far b's place on the grid is from a's plus ``phase_s``, in ms, around the period (0 when exact)."""
    d = (a - b - phase_s) % T
    return min(d, T - d) * 1e3


def test_grid_instant():
    assert grid_instant(10.0, T) == pytest.approx(10.0)
    assert grid_instant(10.0000001, T) == pytest.approx(10.001)
    assert grid_instant(10.0002, T, 0.5e-3) == pytest.approx(10.0005)
    assert grid_instant(10.0007, T, 0.5e-3) == pytest.approx(10.0015)


def test_a_restarted_master_keeps_the_phase_the_demo_gave_master_and_slave():
    assert ROLE_PHASE["slave"] * T == DEFAULT_SLAVE_PHASE_S  # the demo's default is the slave's place at 1 kHz
    start_at = grid_instant(time.time() + 0.3, T)  # as common.lab.harness.processes.launch fixes tick 0
    slave_t0 = start_time_from_args(start_at + DEFAULT_SLAVE_PHASE_S, T, "slave")
    first_master_t0 = start_time_from_args(start_at, T, "master")
    restarted = [start_time_from_args(None, T, "master") for _ in range(20)]
    restarted_slave = start_time_from_args(None, T, "slave")
    now = time.perf_counter()
    assert all(now - 0.01 < t < now + 3 * T for t in restarted)  # within two periods of now
    for t in [first_master_t0] + restarted:  # the clocks' conversion costs microseconds, not the phase
        assert _off_ms(slave_t0, t, DEFAULT_SLAVE_PHASE_S) < 0.05, _phase_ms(slave_t0, t)
    assert _off_ms(restarted_slave, first_master_t0, DEFAULT_SLAVE_PHASE_S) < 0.05
    assert start_time_from_args(None, T, "netem") is None and start_time_from_args(None) is None
