"""The link a relay run applied, as a profile the lockstep simulator replays.

The relay records every packet (``--out DIR``: netem-packets.csv): its arrival a_n, the delay the profile
intended d_n (the schedule's departure minus a_n) and the delay it held h_n (its actual departure minus a_n).
In a busy spell h_n exceeds d_n by the relay's departure error e_n = h_n - d_n, a few ms at the 99th
percentile on a loaded 2-vCPU VM. A simulator run on the scenario's profile then models a link other than
the one the run had. This module turns the record into a ``kind = "schedule"`` profile, one direction at a
time, with time measured from the direction's first packet, as the schedule kind measures it:

    delay(t) = d_n + max(0, e_n - ON_TIME_S)     for t in [(t_{n-1} + t_n) / 2, (t_n + t_{n+1}) / 2),
    t_n = a_n - a_0,

    loss(t)  = 1 where packet n was dropped, else 0.

Departure errors under ON_TIME_S count as on time. On a quiet machine the relay's departure error p99 is
0.07-0.34 ms; the slave's tick is 0.5 ms behind the master's, so such an error does not move the tick at which
a command is used. Successive packets whose delays are within RESOLUTION_S of the open segment's share it.
A constant profile run on time is then a single segment, the profile itself. Copies of duplicated packets
are left out: the simulator's link gets each packet once, FIFO, or reordering as the scenario's profile
says.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import NamedTuple

import numpy as np

from common.params import DelayPair, DelayParams, DelaySegment, validate_delay

#: a departure error at most this counts as on time (s)
ON_TIME_S = 0.25e-3
#: delays within this of the open segment's share it (s)
RESOLUTION_S = 0.05e-3


class ReplayedLink(NamedTuple):
    delay: DelayPair
    segments: tuple[int, int]  # forward, backward
    late_packets: tuple[int, int]  # packets whose departure error exceeded ON_TIME_S
    dropped: tuple[int, int]


def schedule_from_record(arrival_s: np.ndarray, intended_s: np.ndarray, held_s: np.ndarray,
                         template: DelayParams, where: str) -> tuple[DelayParams, int]:
    """One direction's schedule profile from its packets in arrival order (held NaN: dropped) and how many
    were late (departure error above ON_TIME_S)."""
    if arrival_s.size == 0:
        raise ValueError(f"{where}: the relay recorded no packet")
    t = arrival_s - arrival_s[0]
    dropped = ~np.isfinite(held_s)
    error = np.where(dropped, 0.0, held_s - intended_s)
    late = error > ON_TIME_S
    delay = np.where(dropped, 0.0, np.where(late, intended_s + error - ON_TIME_S, intended_s))
    starts = np.concatenate(([0.0], 0.5 * (t[1:] + t[:-1])))
    segments: list[DelaySegment] = []
    open_delay, open_lost = np.nan, None
    for start, d, lost in zip(starts.tolist(), delay.tolist(), dropped.tolist()):
        if lost == open_lost and (lost or abs(d - open_delay) <= RESOLUTION_S):
            continue
        if segments and start <= segments[-1].start_s:  # two arrivals at one instant: the later one wins
            segments.pop()
        segments.append(DelaySegment(start_s=start, kind="constant", base_s=max(0.0, d), loss=1.0 if lost else 0.0))
        open_delay, open_lost = d, lost
    params = dataclasses.replace(template, kind="schedule", base_s=0.0, spread_s=0.0, jitter_s=0.0, correlation=0.0,
                                 loss=0.0, loss_model="bernoulli", ge_p=0.0, ge_r=1.0, ge_loss_good=0.0,
                                 ge_loss_bad=1.0, duplicate=0.0, segments=tuple(segments), trace_path="",
                                 trace_loop=True)
    return validate_delay(params, where), int(np.count_nonzero(late))


def replayed_link(out: str | Path, scenario_delay: DelayPair) -> ReplayedLink:
    """Both directions of the relay run recorded in ``out`` (its netem-packets.csv) as schedule profiles,
    each keeping the scenario's seed and reordering. Raises OSError / ValueError if there is no usable record."""
    from netem.relay import read_records

    rec = read_records(out)
    dirs, segs, late, dropped = [], [], [], []
    for d, (name, template) in enumerate((("forward", scenario_delay.forward), ("backward", scenario_delay.backward))):
        keep = (rec["direction"] == d) & (rec["fate"] != "duplicated")
        order = np.argsort(rec["arrival_s"][keep], kind="stable")
        arrival = rec["arrival_s"][keep][order]
        intended = (rec["intended_departure_s"][keep] - rec["arrival_s"][keep])[order]
        held = (rec["actual_departure_s"][keep] - rec["arrival_s"][keep])[order]
        held[rec["fate"][keep][order] == "dropped"] = np.nan
        params, n_late = schedule_from_record(arrival, intended, held, template, f"replayed {name} link")
        dirs.append(params)
        segs.append(len(params.segments))
        late.append(n_late)
        dropped.append(int(np.count_nonzero(~np.isfinite(held))))
    return ReplayedLink(DelayPair(dirs[0], dirs[1]), (segs[0], segs[1]), (late[0], late[1]), (dropped[0], dropped[1]))
