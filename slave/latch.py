"""The slave's safety latch: emergency stop, latched faults and arming (ISO 13850 / IEC 60204-1 behaviour).

State (persisted through a store, so that a restarted slave process comes up as it went down):

    estop   engaged by any permitted station (key teleop/<id>/estop/engage/<station>); latched
    fault   the reason of a safety trip that needs acknowledging (None: none)
    armed   the slave may follow commands

    engage(station)   estop = True, armed = False                          (from any engage station)
    release(station)  estop = False; armed stays False: releasing never restarts motion
    arm(station)      armed = True, fault = None if not estop and the store is sound (from an arm station)
    trip(reason)      fault = reason, armed = False
    blocked           estop or not armed or the store failed

The station is the last segment of the key the message came on. In secure mode the router's access
control lets an identity put only on the keys that end in its own name, so the station is the
authenticated identity; it is never a field the sender fills in. A station outside the allowed
lists is refused and counted. The store is injected: the slave process writes a file
(slave/latch_file.py), the lockstep simulator keeps it in memory.

The latch keeps its word: a change acts at once, and is reported to the other stations (``reported``)
only once the store holds it, so that an e-stop seen engaged survives a crash of the slave. A store
that cannot be read, is not safe to use, or whose last write failed (``store.error``) blocks the
slave: it stays stopped, an arm is refused (and asks the store to write again, so that a store that
recovers can be armed at the next request), and ``persisted`` is False, which the states report as
"not persisted" (common/messages.py LATCH_ESTOP_UNSTORED, LATCH_UNSTORED).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class LatchState:
    estop: bool = False
    armed: bool = True
    fault: str | None = None  # the trip reason latched (None: none)
    by: str | None = None  # the station of the last change (None: none yet)


class LatchStore(Protocol):
    def load(self) -> LatchState | None: ...

    def save(self, state: LatchState) -> None: ...

    def stored(self) -> LatchState | None:
        """The last state the store holds for certain (None: none, or its last write failed)."""
        ...

    @property
    def error(self) -> str | None:
        """Why the store cannot be trusted to keep the state (None: it can)."""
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

    @property
    def error(self) -> str | None:
        return None


UNREADABLE = LatchState(estop=True, armed=False, fault="latch_store_unreadable", by=None)


class SafetyLatch:
    def __init__(self, store: LatchStore | None = None, engage_stations=None, release_stations=("master",),
                 arm_stations=("master",)):
        self.store = store if store is not None else MemoryLatchStore()
        # The store where it is the in-memory one (the simulator's): asked natively in the compiled build rather
        # than through the LatchStore protocol (its state, error and stored state are read every tick).
        self._memory: MemoryLatchStore | None = self.store if type(self.store) is MemoryLatchStore else None
        self.load_error: str | None = None  # why the store could not be read
        try:
            loaded = self.store.load()
        except Exception as e:  # unreadable, unsafe or not a latch state: engaged (fail safe)
            loaded = UNREADABLE
            self.load_error = str(e)
        self.state = loaded if loaded is not None else LatchState()
        self.restored = loaded is not None  # the state came from the store (a restart)
        self.engage_stations = None if engage_stations is None else frozenset(engage_stations)  # None: any
        self.release_stations = frozenset(release_stations)
        self.arm_stations = frozenset(arm_stations)
        self.engages = self.releases = self.arms = 0  # changes of state (a repeated request counts once)
        self.refused = 0  # requests from stations without the right, or an arm while the e-stop holds
        self.refused_unstored = 0  # arms refused because the store cannot keep the state

    @property
    def store_error(self) -> str | None:
        mem = self._memory
        return mem.error if mem is not None else self.store.error

    def _stored(self) -> LatchState | None:
        mem = self._memory
        return mem.stored() if mem is not None else self.store.stored()

    @property
    def persisted(self) -> bool:
        """The store holds the state the latch acts on (False while a change is being written, or after a
        failed write)."""
        return self.store_error is None and self._stored() == self.state

    @property
    def blocked(self) -> bool:
        s = self.state
        return s.estop or not s.armed or self.store_error is not None

    @property
    def reported(self) -> LatchState:
        """The state to tell the other stations: the stored one while a change is being written, so that a
        station that saw an e-stop engaged knows it survives a crash of this process. ``blocked`` acts on
        the change at once. A store that failed holds nothing certain: the state itself, which the
        caller reports together with ``store_error`` ("not persisted")."""
        stored = self._stored()
        return self.state if stored is None or self.store_error is not None else stored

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
        if self.store.error is not None:  # the arm could not be kept: refused; the store is asked to try again
            self.refused += 1
            self.refused_unstored += 1
            self.store.save(self.state)
            return False
        if not self.state.armed:
            self.arms += 1
        self._set(LatchState(estop=False, armed=True, fault=None, by=station))
        return True

    def trip(self, reason: str) -> None:
        s = self.state
        self._set(LatchState(estop=s.estop, armed=False, fault=reason, by=s.by))

    def counts(self) -> dict:
        s = self.state
        return {"estop": s.estop, "armed": s.armed, "fault": s.fault, "by": s.by, "restored": self.restored,
                "engages": self.engages, "releases": self.releases, "arms": self.arms, "refused": self.refused,
                "refused_unstored": self.refused_unstored, "persisted": self.persisted,
                "store_error": self.store.error, "load_error": self.load_error,
                "store_restores": int(getattr(self.store, "restores", 0))}  # the file written again (latch_file.py)
