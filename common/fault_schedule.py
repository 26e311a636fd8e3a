"""The lockstep simulator's fault schedule, per tick: the ``[[faults.events]]`` of a scenario made into lookups.

Windows are whole ticks: an event covers ticks ceil(start_s / T) up to (not including) ceil(end_s / T).
Built once per run; every lookup is a list index or a set membership, so a run without faults pays a
few list reads per tick.
"""

from __future__ import annotations

import random

from common.params.run import RunParams
from common.params.faults import FaultEvent, FaultsParams
from common.params.ticks import at_least_one_tick, first_tick_at


def _ticks(t_s: float, period_s: float, n: int) -> int:
    return min(n, first_tick_at(t_s, period_s))


class FaultSchedule:
    def __init__(self, faults: FaultsParams, run: RunParams):
        T = run.period_s
        n = run.ticks
        self.ticks = n
        self.any = bool(faults.events)
        self.master_runs = [True] * n  # the master process runs at this tick on time
        self.master_alive = [True] * n  # the master process exists (its token is there)
        self.slave_runs = [True] * n
        self.forward_lost = [False] * n  # a packet sent now on this link is lost (outage)
        self.backward_lost = [False] * n
        self.burst: list[tuple[int, int, str, float, random.Random]] = []  # (k0, k1, direction, p, rng)
        self.master_restarts: set[int] = set()  # ticks at which a new master process starts
        self.latch: dict[int, list[tuple[str, str]]] = {}  # tick -> [(engage|release|arm, station)]
        self.gain: dict[int, tuple[float, float]] = {}  # tick -> (kp factor, kd factor) from then on
        self.forged: list[tuple[int, int, FaultEvent]] = []  # (k0, k1, event)
        self.replay: list[tuple[int, int, int]] = []  # (k0, k1, age in ticks)
        for e in faults.events:
            k0, k1 = _ticks(e.start_s, T, n), _ticks(e.end_s, T, n)
            rng = range(k0, k1)
            if e.kind == "link_outage":
                for k in rng:
                    if e.direction in ("forward", "both"):
                        self.forward_lost[k] = True
                    if e.direction in ("backward", "both"):
                        self.backward_lost[k] = True
            elif e.kind == "burst_loss":
                self.burst.append((k0, k1, e.direction, e.loss, random.Random(e.seed)))
            elif e.kind == "master_crash":
                end = k1 if e.restart else n
                for k in range(k0, end):
                    self.master_runs[k] = False
                    self.master_alive[k] = False
                if e.restart and k1 < n:
                    self.master_restarts.add(k1)
            elif e.kind == "master_stall":
                for k in rng:
                    self.master_runs[k] = False
            elif e.kind == "slave_stall":
                for k in rng:
                    self.slave_runs[k] = False
            elif e.kind == "estop":
                self.latch.setdefault(k0, []).append(("engage", e.station))
                if e.duration_s > 0 and k1 < n:
                    self.latch.setdefault(k1, []).append(("release", e.station))
            elif e.kind == "arm":
                self.latch.setdefault(k0, []).append(("arm", e.station))
            elif e.kind == "forged_commands":
                self.forged.append((k0, k1, e))
            elif e.kind == "master_gain":
                self.gain[k0] = (e.kp_factor, e.kd_factor)
                if k1 < n:
                    self.gain[k1] = (1.0, 1.0)
            elif e.kind == "replay":
                self.replay.append((k0, k1, at_least_one_tick(e.age_s, T)))

    def lost(self, tick: int, forward: bool) -> bool:
        """Is a packet sent at ``tick`` on the forward (else backward) link lost?"""
        if (self.forward_lost if forward else self.backward_lost)[tick]:
            return True
        for k0, k1, direction, p, rng in self.burst:
            if k0 <= tick < k1 and (direction == "both" or (direction == "forward") == forward):
                if rng.random() < p:
                    return True
        return False

    @property
    def replay_depth(self) -> int:
        return max((age for _k0, _k1, age in self.replay), default=0)
