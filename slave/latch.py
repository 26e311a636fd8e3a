"""The slave's safety latch: emergency stop, latched faults and arming (ISO 13850 / IEC 60204-1 behaviour).

State (persisted through a store, so that a restarted slave process comes up as it went down):

    estop   engaged by any permitted station (key teleop/<id>/estop/engage/<station>); latched
    fault   a safety trip that needs acknowledging ("" when none)
    armed   the slave may follow commands

    engage(station)   estop = True, armed = False                          (from any engage station)
    release(station)  estop = False; armed stays False: releasing never restarts motion
    arm(station)      armed = True, fault = "" if not estop                  (from an arm station: the master)
    trip(reason)      fault = reason, armed = False
    blocked           estop or not armed

The station is the last segment of the key the message came on. In secure mode the router's access
control lets an identity put only on the keys that end in its own name, so the station is the
authenticated identity; it is never a field the sender fills in. A station outside the allowed
lists is refused and counted. The store is injected: the slave process writes a file
(slave/latch_file.py), the lockstep simulator keeps it in memory. A store that cannot be read makes
the latch come up engaged (fail safe). A change acts at once; it is reported to the other stations
(``reported``) once the store holds it, so that an e-stop seen engaged survives a crash of the slave.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class LatchState:
    estop: bool = False
    armed: bool = True
    fault: str = ""
    by: str = ""  # the station of the last change


class LatchStore(Protocol):
    def load(self) -> LatchState | None: ...

    def save(self, state: LatchState) -> None: ...

    def stored(self) -> LatchState | None:
        """The last state the store holds for certain (None: none, or its last write failed)."""
        ...


class MemoryLatchStore:
    def __init__(self, state: LatchState | None = None):
        self.state = state

    def load(self) -> LatchState | None:
        return self.state

    def save(self, state: LatchState) -> None:
        self.state = state

    def stored(self) -> LatchState | None:
        return self.state


UNREADABLE = LatchState(estop=True, armed=False, fault="latch_store_unreadable", by="")


class SafetyLatch:
    def __init__(self, store: LatchStore | None = None, engage_stations=None, release_stations=("master",),
                 arm_stations=("master",)):
        self.store = store if store is not None else MemoryLatchStore()
        try:
            loaded = self.store.load()
        except Exception:
            loaded = UNREADABLE
        self.state = loaded if loaded is not None else LatchState()
        self.restored = loaded is not None  # the state came from the store (a restart)
        self.engage_stations = None if engage_stations is None else frozenset(engage_stations)  # None: any
        self.release_stations = frozenset(release_stations)
        self.arm_stations = frozenset(arm_stations)
        self.engages = self.releases = self.arms = 0  # changes of state (a repeated request counts once)
        self.refused = 0  # requests from stations without the right, or an arm while the e-stop holds

    @property
    def blocked(self) -> bool:
        s = self.state
        return s.estop or not s.armed

    @property
    def reported(self) -> LatchState:
        """The state to tell the other stations: the stored one while a change is being written, so that a
        station that saw an e-stop engaged knows it survives a crash of this process. ``blocked`` acts on
        the change at once. A store whose last write failed reports nothing certain: the state itself."""
        stored = self.store.stored()
        return self.state if stored is None else stored

    def _set(self, state: LatchState) -> None:
        if state != self.state:
            self.state = state
            self.store.save(state)

    def engage(self, station: str) -> bool:
        if self.engage_stations is not None and station not in self.engage_stations:
            self.refused += 1
            return False
        s = self.state
        if not s.estop:
            self.engages += 1
        self._set(LatchState(estop=True, armed=False, fault=s.fault, by=station))
        return True

    def release(self, station: str) -> bool:
        if station not in self.release_stations:
            self.refused += 1
            return False
        s = self.state
        if s.estop:
            self.releases += 1
        self._set(LatchState(estop=False, armed=s.armed and not s.estop, fault=s.fault, by=station))
        return True

    def arm(self, station: str) -> bool:
        if station not in self.arm_stations or self.state.estop:
            self.refused += 1
            return False
        if not self.state.armed:
            self.arms += 1
        self._set(LatchState(estop=False, armed=True, fault="", by=station))
        return True

    def trip(self, reason: str) -> None:
        s = self.state
        self._set(LatchState(estop=s.estop, armed=False, fault=reason, by=s.by))

    def counts(self) -> dict:
        s = self.state
        return {"estop": s.estop, "armed": s.armed, "fault": s.fault, "by": s.by, "restored": self.restored,
                "engages": self.engages, "releases": self.releases, "arms": self.arms, "refused": self.refused}
