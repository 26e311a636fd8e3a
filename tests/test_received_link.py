"""netem.replay.received_link: the link as the receivers had it (their arrival columns), replayed in the simulator.

The relay's record ends at its departure; what happens after it (the router, the receiving process's transport)
shows only in the receivers' own arrivals, which the processes record per tick (``arrived_oldest``,
``arrived_newest``: the oldest and newest sender tick of what arrived for the tick).
"""

from __future__ import annotations

import numpy as np
import pytest

from common.params import DelayPair, DelayParams
from common.timeseries import write_series
from netem.delay_line import DelayLine
from netem.replay import arrival_schedule, received_link

T = 1e-3
N = 1000
NAN = float("nan")


def _arrivals(n_rx: int, arrive_at: dict[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A receiver's rows 0 .. n_rx - 1 whose arrival columns say sender tick s arrived at tick arrive_at[s]."""
    tick = np.arange(n_rx)
    lo, hi = np.full(n_rx, NAN), np.full(n_rx, NAN)
    for s, j in sorted(arrive_at.items()):
        if j < n_rx:
            lo[j] = s if np.isnan(lo[j]) else min(lo[j], s)
            hi[j] = s if np.isnan(hi[j]) else max(hi[j], s)
    return tick, lo, hi


def _received_at(params: DelayParams, sent: range, horizon: int) -> dict[int, int]:
    """The tick at which the simulator's link hands each sent tick's packet to the receiver (lockstep.py: a
    packet sent at k T is delivered at the first receiver tick j with j T >= its departure)."""
    line = DelayLine(params)
    got: dict[int, int] = {}
    for k in range(horizon):
        if k in sent:
            line.send(k * T, k)
        for p in line.deliver(k * T):
            got[p] = k
    return got


def _link(lag: int, held: dict[int, int] | None = None, lost=(), first: int = 0) -> dict[int, int]:
    """Sender tick -> receiver tick: ``lag`` ticks, those in ``held`` (tick: receiver tick) later, the ones
    behind a held packet waiting for it (the order is kept), ``lost`` never arriving."""
    out, floor = {}, -1
    for s in range(first, N):
        j = max((held or {}).get(s, s + lag), floor)
        floor = j
        if s not in lost:
            out[s] = j
    return out


def test_each_packet_reaches_the_simulated_receiver_at_the_tick_it_reached_the_real_one():
    # 300 held 6 ms after the relay let it go, 301-305 behind it: all six arrive together at tick 406
    want = _link(100, held={300: 406}, lost={500, 501})
    tick, lo, hi = _arrivals(N, want)
    params, lost = arrival_schedule(np.arange(N), np.ones(N, bool), tick, lo, hi, T, 5, "forward")
    assert lost == 2 and params.seed == 5 and params.kind == "schedule"
    got = _received_at(params, range(N), N + 200)
    assert {s: j for s, j in got.items() if j < N} == {s: j for s, j in want.items() if j < N}
    assert len(params.segments) < 20  # the steps only, not one segment per tick


def test_the_half_period_of_the_backward_link_and_a_late_sender_are_kept(tmp_path):
    """The slave ticks half a period after the master: its state of tick k reaches the master's tick
    k + 101 through a 100 ms relay. A master that started at tick 40 (the simulator's link starts there too)
    and commanded from tick 60 on (it waited for the slave's token): ticks 40-59 are lost in the replay, as
    the simulated master commands from its first tick."""
    fwd, bwd = _link(100, first=60), _link(101, held={700: 812})  # 700 held 11 ms, 701-711 behind it
    tick_rx, lo, hi = _arrivals(N, fwd)
    m_tick = np.arange(40, N)
    linked = (m_tick >= 60).astype(float)
    _t, blo, bhi = _arrivals(N, bwd)
    write_series(tmp_path / "master.parquet", {"tick": m_tick.astype(float), "linked": linked,
                                               "arrived_oldest": blo[40:], "arrived_newest": bhi[40:]})
    write_series(tmp_path / "slave.parquet", {"tick": tick_rx.astype(float), "arrived_oldest": lo,
                                              "arrived_newest": hi})
    delay, segments, lost = received_link(tmp_path, DelayPair(DelayParams(seed=3), DelayParams(seed=4)), T)
    assert lost == (0, 0) and delay.forward.seed == 3 and delay.backward.seed == 4
    got_f = _received_at(delay.forward, range(40, N), N + 200)
    assert all(got_f[s] == j for s, j in fwd.items() if j < N) and not set(got_f) & set(range(40, 60))
    got_b = _received_at(delay.backward, range(N), N + 200)
    assert all(got_b[s] == j for s, j in bwd.items() if j < N)
    assert got_b[700] == 812 and got_b[711] == 812 and got_b[712] == 813
    assert segments == (2, 13)  # backward: 101 ms, then 700-711 one each (112 ms down to 101), then 101 ms again


def test_arrivals_not_in_the_senders_order_or_no_columns_are_errors_not_a_silent_link(tmp_path):
    tick, lo, hi = _arrivals(N, _link(100))
    lo[300], hi[300] = 150.0, 150.0  # an older tick after newer ones: reordered, or a restarted sender
    with pytest.raises(ValueError, match="not in the sender's order"):
        arrival_schedule(np.arange(N), np.ones(N, bool), tick, lo, hi, T, 1, "forward")
    with pytest.raises(ValueError, match="no arrival"):
        arrival_schedule(np.arange(N), np.ones(N, bool), tick, np.full(N, NAN), np.full(N, NAN), T, 1, "forward")
    write_series(tmp_path / "master.parquet", {"tick": np.arange(N, dtype=float), "linked": np.ones(N)})
    write_series(tmp_path / "slave.parquet", {"tick": np.arange(N, dtype=float)})
    with pytest.raises(KeyError):  # a recording made before the processes recorded their arrivals
        received_link(tmp_path, DelayPair(), T)
    with pytest.raises(ValueError, match="reordering"):
        received_link(tmp_path, DelayPair(DelayParams(reorder=True), DelayParams()), T)
