"""E-stop engage / release and arm requests as a supervisor receives them: queued, applied at its next tick.

A request is a :class:`LatchRequest`: its kind (:class:`LatchKind`: engage, release, arm) and the
station it came from (the last segment of the key it came on). A station (master/station.py,
slave/station.py) hands each request of its tick's inputs to its supervisor with
:func:`apply_latch_request`; the supervisor queues it and applies the queue, in order, at its update.
"""

from __future__ import annotations

from enum import IntEnum


class LatchKind(IntEnum):
    ENGAGE = 0
    RELEASE = 1
    ARM = 2

    @property
    def label(self) -> str:
        """The name on the wire and in events: ``engage``, ``release``, ``arm``."""
        return _LABELS[self]

    @classmethod
    def parse(cls, label: str) -> LatchKind:
        """The kind named ``label``; ValueError naming it if there is none."""
        for kind in cls:
            if _LABELS[kind] == label:
                return kind
        raise ValueError(f"latch request kind {label!r}: must be one of {', '.join(_LABELS.values())}")


_LABELS = {LatchKind.ENGAGE: "engage", LatchKind.RELEASE: "release", LatchKind.ARM: "arm"}


class LatchRequest:
    """One request: ``kind`` from ``station``."""

    __slots__ = ("kind", "station")

    def __init__(self, kind: LatchKind, station: str):
        self.kind = kind
        self.station = station

    def __eq__(self, other: object) -> bool:
        return isinstance(other, LatchRequest) and (self.kind, self.station) == (other.kind, other.station)

    def __hash__(self) -> int:
        return hash((self.kind, self.station))

    def __repr__(self) -> str:
        return f"LatchRequest({self.kind.label}, {self.station!r})"


class LatchRequests:
    """Mixin of the two supervisors: ``engage``, ``release``, ``arm`` (each from a station, the last segment of
    the key it came on) append to ``_requests``, which the supervisor's update applies in order."""

    _requests: list[LatchRequest]

    def engage(self, station: str) -> None:
        self._requests.append(LatchRequest(LatchKind.ENGAGE, station))

    def release(self, station: str) -> None:
        self._requests.append(LatchRequest(LatchKind.RELEASE, station))

    def arm(self, station: str) -> None:
        self._requests.append(LatchRequest(LatchKind.ARM, station))


def apply_latch_request(supervisor: LatchRequests, request: LatchRequest) -> None:
    """Queue ``request`` at ``supervisor`` (applied at its next update)."""
    supervisor._requests.append(request)
