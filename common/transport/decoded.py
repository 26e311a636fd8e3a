"""A station's tick inputs from the process's inboxes: each inbox drained once per tick, its payloads decoded.

    decoded(inbox, decode)              [decode(payload) for each payload drained], refusals (None) left out
                                        (the decoder counts them)
    latch_requests(keys, inbox, dec)    a LatchRequest (common/latch_requests.py) for each latch message whose
                                        payload names the kind its key does (teleop/<id>/estop/engage|release/
                                        <station>, teleop/<id>/arm/<station>); others are left out

The inboxes are bounded (common/transport/inbox.py); these lists are what the loop hands to its station
(master/station.py, slave/station.py) in the tick's inputs.
"""

from __future__ import annotations

from typing import Any, Callable, TypeVar

from common.latch_requests import LatchKind, LatchRequest

M = TypeVar("M")


def decoded(inbox: Any, decode: Callable[[bytes], M | None]) -> list[M]:
    """The messages ``decode`` accepts of what ``inbox`` holds (none for no inbox)."""
    out: list[M] = []
    if inbox is None:
        return out
    for _t, data in inbox.drain():
        msg = decode(data)
        if msg is not None:
            out.append(msg)
    return out


def latch_requests(keys: Any, inbox: Any, decode_latch: Callable[[bytes], str | None]) -> list[LatchRequest]:
    """The latch requests in ``inbox`` (a KeyedInbox of the keys of ``keys.latch_all``), in arrival order."""
    out: list[LatchRequest] = []
    for key, data in inbox.drain_keyed():
        parsed = keys.parse_latch(key)
        if parsed is None:
            continue
        kind, station = parsed
        if decode_latch(data) == kind:
            out.append(LatchRequest(LatchKind.parse(kind), station))
    return out
