"""The link a relay run applied, as a profile the lockstep simulator replays.

The relay records every packet it departed or dropped (``--out DIR``: netem.parquet). Each row has the
packet's link entry a_n (the sender's CLOCK_MONOTONIC stamp at encode), the delay the profile intended
d_n (the schedule's departure, FIFO floor included, minus a_n) and the delay it held h_n (its actual
departure minus a_n). In a busy spell h_n exceeds d_n by the relay's departure error e_n = h_n - d_n,
which on a loaded machine reaches milliseconds. A simulator run on the scenario's profile then
models a link other than the one the run had. This module turns the record into a ``kind = "schedule"``
profile per direction.

The schedule kind measures time from the link's first packet. In the simulator that packet is the sender's
first tick k_0, the first row of the sender's own series. So each packet gets its sender tick from the
sender's tick-0 instant t_0 (``t0_monotonic_s`` in its summary):

    k_n = round((a_n - t_0) / T - phi),   phi = median of the fractional part of (a_n - t_0) / T

(phi: where within its tick a sender publishes). Then, over the ticks k that reached the relay:

    delay(t) = max over tick k's packets of  d_n + max(0, e_n - ON_TIME_S)
               for t in [(k - k_0 - 1/2) T, next such tick's start),   the first from t = 0,
    loss(t)  = 1 where every packet of tick k was dropped, else 0.

Departure errors up to ON_TIME_S count as on time: a packet reaches its receiver mid-period (its sender
publishes after its tick's computation, the receiver takes it at its next tick), so such an error does not move
the tick at which it is used. Ticks that share a delay (to 1 ns) and a fate share a segment. A constant
profile run on time is then a single segment, the profile itself. The replay reorders packets if the
scenario's profile does, or if the relay departed any packet before an earlier one (a live switch to a
reordering profile).

What the relay's record does not have: the way from the relay to the receiver (through the router in the
authenticated default mode, the receiving process's Zenoh thread, its inbox), which on a loaded machine can
hold a packet for milliseconds after the relay let it go, or lose it in a burst: the receiver's delay
regulator grows as for a late departure (a hold and a jump of the re-anchored virtual slave). So the
receivers record their own arrivals (``<role>-arrivals.npy``, common/transport/arrivals.py: for each
command or state drained, the tick that drained it and the sender tick it carries), and
:func:`received_link` replays the link as received: the packet of sender tick k, first drained at receiver
tick j, gets the delay

    delay(k) = (j - k) T

(forward: master tick k to slave tick j; backward: slave tick k to master tick j, the half period the slave
ticks after the master included), which the lockstep simulator delivers at exactly tick j (the master runs
before the slave at each tick). A tick whose packet never arrived is lost, and so is a tick the sender sent
nothing on (a master not commanding yet: the simulated one commands from its first tick); the ticks in
flight at the end keep the delay before them. A tick's environment model rides with its state in the
simulator: its own arrival, when apart from the state's, is not replayed. For a reordering profile the
relay's record is what there is.

Not replayed from the relay's record (the received link has it as a longer delay): the sender's own
lateness within its tick or beyond. A reference master computes the ticks
it missed when it runs again and sends them late; the replay gives them the delay of the tick they were
sent in, and the simulator sends them on time. Packets lost before the relay (never recorded) are not
replayed as lost either. Copies of duplicated packets are left out: the simulator's link gets each packet
once.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from common.params.link import DelayPair, DelayParams, DelaySegment, validate_delay

#: a departure error at most this counts as on time (s)
ON_TIME_S = 0.25e-3
#: delays within this share a segment (s): float rounding only
SAME_S = 1e-9


class ReplayedLink(NamedTuple):
    delay: DelayPair
    segments: tuple[int, int]  # forward, backward
    late_packets: tuple[int, int]  # packets whose departure error exceeded ON_TIME_S
    dropped: tuple[int, int]


def sender_ticks(arrival_s: np.ndarray, t0_s: float, period_s: float) -> np.ndarray:
    """k_n: each packet's sender tick, from its link entry and the sender's tick-0 instant."""
    x = (arrival_s - t0_s) / period_s
    phi = float(np.median(x - np.floor(x))) if x.size else 0.0
    return np.rint(x - phi).astype(np.int64)


def schedule_from_record(tick: np.ndarray, intended_s: np.ndarray, held_s: np.ndarray, first_tick: int,
                         period_s: float, seed: int, reorder: bool, where: str) -> tuple[DelayParams, int]:
    """One direction's schedule profile from its packets in arrival order (sender tick, intended and held
    delay; held NaN: dropped) and the sender's first tick; also how many packets left late (error above
    ON_TIME_S)."""
    keep = tick >= first_tick
    tick, intended_s, held_s = tick[keep], intended_s[keep], held_s[keep]
    if tick.size == 0:
        raise ValueError(f"{where}: the relay recorded no packet of the sender's ticks")
    dropped = ~np.isfinite(held_s)
    error = np.where(dropped, 0.0, held_s - intended_s)
    late = error > ON_TIME_S
    delay = np.where(dropped, -np.inf, np.where(late, intended_s + error - ON_TIME_S, intended_s))
    # per tick: the latest of its delivered packets (FIFO anyway), lost if none was delivered
    ticks, inverse = np.unique(tick, return_inverse=True)
    per_tick = np.full(ticks.size, -np.inf)
    np.maximum.at(per_tick, inverse, delay)
    lost = ~np.isfinite(per_tick)
    per_tick[lost] = 0.0
    change = np.ones(ticks.size, dtype=bool)
    change[1:] = (lost[1:] != lost[:-1]) | (~lost[1:] & (np.abs(per_tick[1:] - per_tick[:-1]) > SAME_S))
    idx = np.flatnonzero(change)
    starts = np.maximum(0.0, (ticks[idx] - first_tick - 0.5) * period_s)
    starts[0] = 0.0
    segments = tuple(DelaySegment(start_s=float(s), kind="constant", base_s=max(0.0, float(d)),
                                  loss=1.0 if x else 0.0)
                     for s, d, x in zip(starts.tolist(), per_tick[idx].tolist(), lost[idx].tolist()))
    # every other field at its default (no jitter, loss or duplicates of its own): the segments are the link
    params = DelayParams(kind="schedule", base_s=0.0, segments=segments, seed=seed, reorder=reorder)
    return validate_delay(params, where), int(np.count_nonzero(late))


def _reordered(arrival_s: np.ndarray, departure_s: np.ndarray) -> bool:
    """Whether the relay departed a packet before one that entered the link earlier."""
    order = np.argsort(arrival_s, kind="stable")
    dep = departure_s[order]
    dep = dep[np.isfinite(dep)]
    return bool(dep.size > 1 and np.any(dep[1:] < np.maximum.accumulate(dep)[:-1] - SAME_S))


def replayed_link(out: str | Path, scenario_delay: DelayPair, period_s: float) -> ReplayedLink:
    """Both directions of the run in ``out`` (the relay's netem.parquet; master.json / slave.json for the
    senders' tick-0 instants; master.parquet / slave.parquet for their first ticks) as schedule profiles,
    each keeping the scenario's seed. Raises OSError / ValueError / KeyError without a usable record."""
    from common.timeseries import read_series

    out = Path(out)
    rec, _md = read_series(out / "netem.parquet")
    fate = np.asarray(rec["fate"], dtype=object)
    dirs, segs, late, dropped = [], [], [], []
    for d, (name, sender, template) in enumerate((("forward", "master", scenario_delay.forward),
                                                  ("backward", "slave", scenario_delay.backward))):
        t0 = float(json.loads((out / f"{sender}.json").read_text())["t0_monotonic_s"])
        first_tick = int(read_series(out / f"{sender}.parquet")[0]["tick"][0])
        keep = (rec["direction"] == d) & (fate != "duplicated")
        order = np.argsort(rec["arrival_s"][keep], kind="stable")
        arrival = rec["arrival_s"][keep][order]
        intended = rec["intended_delay_s"][keep][order]
        is_dropped = fate[keep][order] == "dropped"
        held = np.where(is_dropped, np.nan, rec["held_delay_s"][keep][order])
        reorder = template.reorder or _reordered(arrival, arrival + held)
        params, n_late = schedule_from_record(sender_ticks(arrival, t0, period_s), intended, held, first_tick,
                                              period_s, template.seed, reorder, f"replayed {name} link")
        dirs.append(params)
        segs.append(len(params.segments))
        late.append(n_late)
        dropped.append(int(np.count_nonzero(is_dropped)))
    return ReplayedLink(DelayPair(dirs[0], dirs[1]), (segs[0], segs[1]), (late[0], late[1]), (dropped[0], dropped[1]))


def arrival_schedule(rows: np.ndarray, sent: np.ndarray, rx_tick: np.ndarray, rx_seq: np.ndarray, period_s: float,
                     seed: int, where: str) -> tuple[DelayParams, int]:
    """One direction as received, and how many of its sent packets never arrived: ``rows`` the sender's ticks
    (its series' rows; the simulator's link starts at the first), ``sent`` whether each sent a packet,
    ``rx_tick`` / ``rx_seq`` the receiver's arrivals (the tick that drained each message, its sender tick;
    module docstring). ValueError without an arrival."""
    order = np.argsort(np.asarray(rows, dtype=np.int64), kind="stable")
    rows, sent = np.asarray(rows, dtype=np.int64)[order], np.asarray(sent, dtype=bool)[order]
    rx_tick, rx_seq = np.asarray(rx_tick, dtype=np.int64), np.asarray(rx_seq, dtype=np.int64)
    if rx_tick.size == 0 or rows.size == 0:
        raise ValueError(f"{where}: the receiver recorded no arrival")
    first = int(rows[0])
    inflight = rows > rx_seq.max()  # still in flight at the end (the delay before them holds)
    rows, sent = rows[~inflight], sent[~inflight]
    # each sender tick's first arrival (a copy arriving again later changes nothing)
    o = np.lexsort((rx_tick, rx_seq))  # by sender tick, then by the tick that drained it
    seqs, idx = np.unique(rx_seq[o], return_index=True)
    first_rx = rx_tick[o][idx]
    pos = np.clip(np.searchsorted(seqs, rows), 0, max(seqs.size - 1, 0))
    got = sent & (seqs[pos] == rows)
    delay = np.where(got, (first_rx[pos] - rows) * period_s, np.nan)
    params, _late = schedule_from_record(rows, np.nan_to_num(delay), delay, first, period_s, seed, False, where)
    return params, int(np.count_nonzero(sent & ~got))


def received_link(out: str | Path, scenario_delay: DelayPair, period_s: float) -> tuple[DelayPair, tuple[int, int],
                                                                                        tuple[int, int]]:
    """Both directions of the run in ``out`` as its receivers had them (master-arrivals.npy, slave-arrivals.npy;
    the senders' rows from master.parquet and slave.parquet, the master's ``linked`` saying which of its ticks
    sent a command), each keeping the scenario's seed: (delays, segments, packets lost). Raises OSError /
    ValueError / KeyError without usable files, or for a profile that reorders (the relay's record then:
    :func:`replayed_link`)."""
    from common.timeseries import read_series
    from common.transport.arrivals import read_arrivals

    out = Path(out)
    if scenario_delay.forward.reorder or scenario_delay.backward.reorder:
        raise ValueError("a reordering profile: the relay's record replays its order")
    master, _ = read_series(out / "master.parquet")
    slave, _ = read_series(out / "slave.parquet")
    dirs, lost = [], []
    for name, tx, rx, template in (("forward", master, "slave", scenario_delay.forward),
                                   ("backward", slave, "master", scenario_delay.backward)):
        rows = np.asarray(tx["tick"], dtype=np.int64)
        sent = np.asarray(tx["linked"], dtype=np.float64) == 1.0 if name == "forward" else np.ones(rows.size, bool)
        rx_tick, rx_seq = read_arrivals(out / f"{rx}-arrivals.npy")
        params, n_lost = arrival_schedule(rows, sent, rx_tick, rx_seq, period_s, template.seed,
                                          f"received {name} link")
        dirs.append(params)
        lost.append(n_lost)
    return DelayPair(dirs[0], dirs[1]), (len(dirs[0].segments), len(dirs[1].segments)), (lost[0], lost[1])
