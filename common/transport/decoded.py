"""A station's tick inputs from the process's inboxes: each inbox drained once per tick, its payloads decoded.

    decoded_states(inbox, dec)          [dec.state(payload) for each payload drained], refusals (None) left out
    decoded_commands(inbox, dec)        the same for commands (dec.command), models (dec.model) and a
    decoded_models(inbox, dec)          person's target samples (dec.operator); the decoder counts the
    decoded_operator(inbox, dec)        refusals by reason
    latch_requests(keys, inbox, dec)    a LatchRequest (common/latch_requests.py) for each latch message whose
                                        payload names the kind its key does (teleop/<id>/estop/engage|release/
                                        <station>, teleop/<id>/arm/<station>); others are left out, but for
                                        the engage key: whatever arrives there engages (an e-stop that acts
                                        only on a well-formed message is not fail-safe; a release or an arm
                                        must say what it is)

The inboxes are bounded (common/transport/inbox.py); these lists are what the loop hands to its station
(master/station.py, slave/station.py) in the tick's inputs. Compiled with the processes' ticks
(master/process_tick.py, slave/process_tick.py): one function a message kind, so that each decode is a
direct call.
"""

from __future__ import annotations

from typing import Any

from common.codec import Decoder
from common.latch_requests import LatchKind, LatchRequest
from common.messages import CommandMessage, ModelMessage, OperatorSample, StateMessage
from common.transport.inbox import ChannelInbox, KeyedInbox


def decoded_states(inbox: ChannelInbox, dec: Decoder) -> list[StateMessage]:
    return [m for _t, data in inbox.drain() if (m := dec.state(data)) is not None]


def decoded_commands(inbox: ChannelInbox, dec: Decoder) -> list[CommandMessage]:
    return [m for _t, data in inbox.drain() if (m := dec.command(data)) is not None]


def decoded_models(inbox: ChannelInbox, dec: Decoder) -> list[ModelMessage]:
    return [m for _t, data in inbox.drain() if (m := dec.model(data)) is not None]


def decoded_operator(inbox: ChannelInbox, dec: Decoder) -> list[OperatorSample]:
    return [m for _t, data in inbox.drain() if (m := dec.operator(data)) is not None]


def latch_requests(keys: Any, inbox: KeyedInbox, dec: Decoder) -> list[LatchRequest]:
    """The latch requests in ``inbox`` (a KeyedInbox of the keys of ``keys.latch_all``), in arrival order."""
    out: list[LatchRequest] = []
    for key, data in inbox.drain_keyed():
        parsed = keys.parse_latch(key)
        if parsed is None:
            continue
        kind, station = parsed
        if dec.latch(data) == kind or kind == "engage":
            out.append(LatchRequest(LatchKind.parse(kind), station))
    return out
