"""The fixed layouts of command and state (common/codec_layout.py): the fast path accepts exactly what the general
path accepts, with the same values, and refuses with the same reason.

The general path alone is reached with a ``bytearray`` of the same bytes (the fast path takes ``bytes`` only).
Hypothesis (derandomized) draws values in and out of range, and single-byte changes and truncations of valid
messages: decoding them both ways gives equal messages or equal refusals.
"""

from __future__ import annotations

import math
import struct

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.codec import (CMD_LAYOUT, STATE_F_LAYOUT, STATE_LAYOUT, DecodeError, Limits, decode_command,
                          decode_state, encode_command, encode_state, send_stamp)
from common.codec_layout import FLOAT, INT, Const, Layout
from common.messages import Command, SlaveState

PROPS = settings(derandomize=True, max_examples=600, deadline=None, database=None,
                 suppress_health_check=list(HealthCheck))
LIMITS = Limits(current_a=15.0)

ints = st.integers(-(2**63), 2**63 - 1) | st.integers(-3, 5) | st.sampled_from([2**53 - 1, 2**53, 2**63])
floats = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-20.0, 20.0) | st.sampled_from([-0.0, 1e10, 1e11])


def _both(decode, data: bytes):
    """(fast-or-general result, general result): each a message or ('refused', reason)."""
    out = []
    for d in (data, bytearray(data)):
        try:
            out.append(decode(d, LIMITS))
        except DecodeError as e:
            out.append(("refused", e.reason))
    return out


def _same(a, b) -> bool:
    if isinstance(a, tuple) and a and a[0] == "refused":
        return a == b
    return repr(a) == repr(b)  # NaN force: repr compares it as equal


def test_layout_is_the_msgpack_map_of_the_schema():
    data = encode_command(5, Command(7, 0.007, 1.5, 0.001, 0.02, 0.0011, 0.03), 12.5, 9)
    assert len(data) == CMD_LAYOUT.size
    assert msgpack.unpackb(data) == {"v": 2, "k": "cmd", "n": 5, "e": 9, "tick": 7, "t": 0.007, "ts": 12.5, "i": 1.5,
                                     "xn": 0.001, "vn": 0.02, "xr": 0.0011, "vr": 0.03}
    s = encode_state(3, SlaveState(4, 0.004, -1, 0.002, -0.1), 1.25, 8, 2, 4)
    assert len(s) == STATE_LAYOUT.size
    assert msgpack.unpackb(s) == {"v": 2, "k": "state", "n": 3, "e": 8, "tick": 4, "t": 0.004, "ts": 1.25, "cseq": -1,
                                  "x": 0.002, "xd": -0.1, "mode": 2, "latch": 4}
    sf = encode_state(3, SlaveState(4, 0.004, 2, 0.002, -0.1, 7.5), 1.25, 8)
    assert len(sf) == STATE_F_LAYOUT.size and msgpack.unpackb(sf)["f"] == 7.5


def test_a_value_that_does_not_fit_takes_the_general_encoding():
    data = encode_command(2**63, Command(1, 0.001, 0.0, 0.0, 0.0, 0.0, 0.0), 1.0)  # beyond int 64
    assert len(data) != CMD_LAYOUT.size and msgpack.unpackb(data)["n"] == 2**63
    with pytest.raises(DecodeError) as e:
        decode_command(data, LIMITS)
    assert e.value.reason == "out_of_range"


@PROPS
@given(n=ints, e=ints, tick=ints, t=floats, ts=floats, i=floats, xn=floats, vn=floats, xr=floats, vr=floats)
def test_command_fast_path_agrees_with_the_general_one(n, e, tick, t, ts, i, xn, vn, xr, vr):
    data = encode_command(n, Command(tick, t, i, xn, vn, xr, vr), ts, e)
    fast, general = _both(decode_command, data)
    assert _same(fast, general)


@PROPS
@given(n=ints, e=ints, tick=ints, t=floats, ts=floats, cseq=ints, x=floats, xd=floats, mode=ints, latch=ints,
       f=floats)
def test_state_fast_path_agrees_with_the_general_one(n, e, tick, t, ts, cseq, x, xd, mode, latch, f):
    data = encode_state(n, SlaveState(tick, t, cseq, x, xd, f), ts, e, mode, latch)
    fast, general = _both(decode_state, data)
    assert _same(fast, general)


VALID_CMD = encode_command(5, Command(7, 0.007, 1.5, 0.001, 0.02, 0.0011, 0.03), 12.5, 9)
VALID_STATE = encode_state(3, SlaveState(4, 0.004, 2, 0.002, -0.1, 7.5), 1.25, 8, 1, 0)


@PROPS
@given(which=st.sampled_from(["cmd", "state"]), pos=st.integers(0, 200), byte=st.integers(0, 255),
       cut=st.integers(0, 3))
def test_changed_bytes_are_judged_alike(which, pos, byte, cut):
    valid, decode = (VALID_CMD, decode_command) if which == "cmd" else (VALID_STATE, decode_state)
    b = bytearray(valid)
    b[pos % len(b)] = byte
    data = bytes(b[: len(b) - cut]) if cut < 3 else bytes(b) + b"\x00"
    fast, general = _both(decode, data)
    assert _same(fast, general)


def test_the_stamp_is_read_where_it_lies_and_found_otherwise():
    assert send_stamp(VALID_CMD) == 12.5 and send_stamp(VALID_STATE) == 1.25
    assert send_stamp(encode_state(3, SlaveState(4, 0.004, 2, 0.0, 0.0), 2.5)) == 2.5
    general = msgpack.packb({**msgpack.unpackb(VALID_CMD), "ts": 3.5})  # minimal ints: another length
    assert len(general) != CMD_LAYOUT.size and send_stamp(general) == 3.5
    b = bytearray(VALID_CMD)
    at = CMD_LAYOUT.offset("ts")
    b[at - 2] = ord("x")  # the key is no longer "ts": the whole message is looked at, and has no stamp
    assert send_stamp(bytes(b)) is None
    assert send_stamp(b"\xc1" * len(VALID_CMD)) is None and send_stamp(b"") is None
    assert send_stamp(msgpack.packb({"ts": 1})) is None  # an int is no stamp


def test_layout_offsets_and_refusals():
    lay = Layout((("v", Const(2)), ("a", INT), ("b", FLOAT)))
    data = lay.pack((-5, 2.5))
    assert msgpack.unpackb(data) == {"v": 2, "a": -5, "b": 2.5}
    assert struct.unpack_from(">d", data, lay.offset("b"))[0] == 2.5
    assert lay.unpack(data) == (-5, 2.5)
    assert lay.pack((1.5, 2.5)) is None and lay.pack((1,)) is None and lay.pack((2**63, 0.0)) is None
    assert lay.unpack(data[:-1]) is None and lay.unpack(data.replace(b"\xa1a", b"\xa1c")) is None
    with pytest.raises(ValueError):
        Layout(tuple((f"k{i}", INT) for i in range(16)))


@pytest.mark.parametrize("bad", [math.inf, math.nan, 0.0, -1.0])
def test_limits_are_finite_and_positive(bad):
    with pytest.raises(ValueError, match="current_a"):
        Limits(current_a=bad)
