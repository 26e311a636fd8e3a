"""netem.replay.received_link: the link as the receivers had it (their arrival logs), replayed in the simulator.

The relay's record ends at its departure; what happens after it (the router, the receiving process's transport)
shows only in the receivers' own arrivals, which the processes log (common/transport/arrivals.py: each message
drained, at which tick, with its sender tick).
"""

from __future__ import annotations

import numpy as np
import pytest

from common.params.link import DelayPair, DelayParams
from common.timeseries import write_series
from common.transport.arrivals import ArrivalLog, read_arrivals
from netem.delay_line import DelayLine
from netem.replay import arrival_schedule, received_link

T = 1e-3
N = 1000


def _log(arrive_at: dict[int, int], n_rx: int = N) -> tuple[np.ndarray, np.ndarray]:
    """A receiver's arrivals: sender tick s drained at tick arrive_at[s] (those before n_rx)."""
    pairs = sorted((j, s) for s, j in arrive_at.items() if j < n_rx)
    return np.array([j for j, _ in pairs], dtype=np.int64), np.array([s for _, s in pairs], dtype=np.int64)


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
    # 300 held 6 ms after the relay let it go, 301-305 behind it: all six arrive together at tick 406; of a
    # burst at 600 (a stalled relay's backlog) only 580 and 600 got through, 581-599 were lost on the way
    want = _link(100, held={300: 406, 580: 700}, lost={500, 501, *range(581, 600)})
    tick, seq = _log(want)
    params, lost = arrival_schedule(np.arange(N), np.ones(N, bool), tick, seq, T, 5, "forward")
    assert lost == 21 and params.seed == 5 and params.kind == "schedule"
    got = _received_at(params, range(N), N + 200)
    assert {s: j for s, j in got.items() if j < N} == {s: j for s, j in want.items() if j < N}
    assert len(params.segments) < 60  # the steps only, not one segment per tick


def test_the_half_period_of_the_backward_link_and_a_late_sender_are_kept(tmp_path):
    """The slave ticks half a period after the master: its state of tick k reaches the master's tick
    k + 101 through a 100 ms relay. A master that started at tick 40 (the simulator's link starts there too)
    and commanded from tick 60 on (it waited for the slave's token): ticks 40-59 are lost in the replay, as
    the simulated master commands from its first tick."""
    fwd, bwd = _link(100, first=60), _link(101, held={700: 812})  # 700 held 11 ms, 701-711 behind it
    m_tick = np.arange(40, N)
    write_series(tmp_path / "master.parquet", {"tick": m_tick.astype(float), "linked": (m_tick >= 60).astype(float)})
    write_series(tmp_path / "slave.parquet", {"tick": np.arange(N, dtype=float)})
    for role, link in (("slave", fwd), ("master", bwd)):
        log = ArrivalLog()
        tick, seq = _log(link)
        for j, q in zip(tick.tolist(), seq.tolist()):
            log.add(j, q)
        log.save(tmp_path / f"{role}-arrivals.npy")
        assert [a.tolist() for a in read_arrivals(tmp_path / f"{role}-arrivals.npy")] == [tick.tolist(), seq.tolist()]
    delay, segments, lost = received_link(tmp_path, DelayPair(DelayParams(seed=3), DelayParams(seed=4)), T)
    assert lost == (0, 0) and delay.forward.seed == 3 and delay.backward.seed == 4
    got_f = _received_at(delay.forward, range(40, N), N + 200)
    assert all(got_f[s] == j for s, j in fwd.items() if j < N) and not set(got_f) & set(range(40, 60))
    got_b = _received_at(delay.backward, range(N), N + 200)
    assert all(got_b[s] == j for s, j in bwd.items() if j < N)
    assert got_b[700] == 812 and got_b[711] == 812 and got_b[712] == 813
    assert segments == (2, 13)  # backward: 101 ms, then 700-711 one each (112 ms down to 101), then 101 ms again


def test_no_arrivals_a_foreign_file_or_a_reordering_profile_are_errors_not_a_silent_link(tmp_path):
    empty = np.zeros(0, np.int64)
    with pytest.raises(ValueError, match="no arrival"):
        arrival_schedule(np.arange(N), np.ones(N, bool), empty, empty, T, 1, "forward")
    write_series(tmp_path / "master.parquet", {"tick": np.arange(N, dtype=float), "linked": np.ones(N)})
    write_series(tmp_path / "slave.parquet", {"tick": np.arange(N, dtype=float)})
    with pytest.raises(OSError):  # a recording made before the processes logged their arrivals
        received_link(tmp_path, DelayPair(), T)
    (tmp_path / "slave-arrivals.npy").write_text("tick,seq\n1,2\n")
    with pytest.raises(ValueError, match="not an arrivals file"):
        received_link(tmp_path, DelayPair(), T)
    np.save(tmp_path / "slave-arrivals.npy", np.array([1.5, 2.5]))
    with pytest.raises(ValueError, match="not an arrivals file"):
        read_arrivals(tmp_path / "slave-arrivals.npy")
    np.save(tmp_path / "slave-arrivals.npy", np.array([[5, 1], [4, 2]]))
    with pytest.raises(ValueError, match=r"row 2 \(from 1\): tick 4 after 5"):
        read_arrivals(tmp_path / "slave-arrivals.npy")
    with pytest.raises(ValueError, match="reordering"):
        received_link(tmp_path, DelayPair(DelayParams(reorder=True), DelayParams()), T)
