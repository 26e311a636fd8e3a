"""common.codec: round trips, and every refusal reason counted, never raised by Decoder."""

import math

import msgpack
import pytest
from hypothesis import given, settings, strategies as st

from common.codec import (SCHEMA_VERSION, Decoder, DecodeError, Limits, decode_command, decode_latch, decode_state,
                          decode_telemetry, encode_command, encode_latch, encode_state, encode_telemetry)
from common.messages import Command, CommandMessage, SlaveState, StateMessage

CMD = Command(1234, 1.234, -0.5, 0.003, 0.01, 0.004, -0.02)
STATE = SlaveState(77, 0.077, 1200, 0.0021, -0.03)


def _cmd_map(**changes):
    m = msgpack.unpackb(encode_command(5, CMD, 1.0))
    m.update(changes)
    return m


def test_command_round_trip():
    assert decode_command(encode_command(5, CMD, 12.5, epoch=77)) == CommandMessage(5, 77, 12.5, CMD)


def test_state_round_trip():
    m = decode_state(encode_state(9, STATE, 3.0, epoch=(1 << 53) - 1, mode=2, latch=1))
    assert m == StateMessage(9, (1 << 53) - 1, 3.0, 2, 1, STATE)


def test_state_before_first_command():
    st0 = STATE._replace(command_seq=-1)
    assert decode_state(encode_state(0, st0)).state.command_seq == -1


@pytest.mark.parametrize("kind", ["engage", "release", "arm"])
def test_latch_round_trip(kind):
    assert decode_latch(encode_latch(kind)) == kind
    assert len(encode_latch(kind)) < 20


@pytest.mark.parametrize("data,reason", [
    (msgpack.packb({"v": 1, "k": "estop", "on": True, "who": "op"}), "version"),  # the v1 e-stop
    (msgpack.packb({"v": SCHEMA_VERSION, "k": "fire"}), "kind"),
    (msgpack.packb({"v": SCHEMA_VERSION, "k": "arm", "who": "me"}), "unknown_field"),
    (msgpack.packb({"v": SCHEMA_VERSION, "k": "arm", "x": "y" * 80}), "oversize"),
])
def test_latch_refusals(data, reason):
    with pytest.raises(DecodeError) as e:
        decode_latch(data)
    assert e.value.reason == reason


def test_v1_command_is_refused_as_version():
    m = _cmd_map(v=1)
    del m["e"]
    with pytest.raises(DecodeError) as e:
        decode_command(msgpack.packb(m))
    assert e.value.reason == "version"


def test_telemetry_round_trip():
    cols = {"tick": [10, 11, 12], "x": [0.1, float("nan"), 0.3]}
    b = decode_telemetry(encode_telemetry("slave", 3, 10, cols))
    assert (b.role, b.n, b.row0, b.rows) == ("slave", 3, 10, 3)
    assert list(b.columns["tick"]) == [10.0, 11.0, 12.0]
    assert math.isnan(b.columns["x"][1])


@pytest.mark.parametrize("data,reason", [
    (b"\xc1", "malformed"),
    (b"", "malformed"),
    (msgpack.packb([1, 2, 3]), "not_a_map"),
    (msgpack.packb(_cmd_map(v=SCHEMA_VERSION + 1)), "version"),
    (msgpack.packb(_cmd_map(v=True)), "version"),
    (msgpack.packb(_cmd_map(k="state")), "kind"),
    (msgpack.packb({k: v for k, v in _cmd_map().items() if k != "xr"}), "missing_field"),
    (msgpack.packb(_cmd_map(extra=1)), "unknown_field"),
    (msgpack.packb(_cmd_map(i="1.0")), "bad_type"),
    (msgpack.packb(_cmd_map(i=True)), "bad_type"),
    (msgpack.packb(_cmd_map(tick=1.5)), "bad_type"),
    (msgpack.packb(_cmd_map(i=float("nan"))), "out_of_range"),
    (msgpack.packb(_cmd_map(xn=float("inf"))), "out_of_range"),
    (msgpack.packb(_cmd_map(xr=11.0)), "out_of_range"),
    (msgpack.packb(_cmd_map(tick=-1)), "out_of_range"),
    (msgpack.packb(_cmd_map(n=1 << 60)), "out_of_range"),
    (msgpack.packb(_cmd_map(t=-1.0)), "out_of_range"),
    (msgpack.packb(_cmd_map(e=0)), "out_of_range"),
    (msgpack.packb(_cmd_map(e=1 << 53)), "out_of_range"),
    (msgpack.packb(_cmd_map(e=1.0)), "bad_type"),
    (msgpack.packb(_cmd_map(pad="x" * 600)), "oversize"),
])
def test_command_refusals(data, reason):
    with pytest.raises(DecodeError) as e:
        decode_command(data)
    assert e.value.reason == reason
    d = Decoder()
    assert d.command(data) is None
    assert d.dropped[reason] == 1 and d.accepted == 0


def test_current_limit_is_a_range():
    d = Decoder(Limits(current_a=15.0))
    assert d.command(encode_command(0, CMD._replace(current_a=15.0))) is not None
    assert d.command(encode_command(0, CMD._replace(current_a=15.5))) is None
    assert d.dropped["out_of_range"] == 1


def test_state_is_not_a_command():
    d = Decoder()
    assert d.command(encode_state(0, STATE)) is None
    assert d.dropped["missing_field"] + d.dropped["kind"] + d.dropped["unknown_field"] == 1


@pytest.mark.parametrize("field,value", [("mode", 4), ("mode", -1), ("latch", 5), ("latch", -1), ("mode", True), ("latch", 1.0)])
def test_state_mode_and_latch_ranges(field, value):
    m = msgpack.unpackb(encode_state(0, STATE))
    m[field] = value
    with pytest.raises(DecodeError):
        decode_state(msgpack.packb(m))


def test_telemetry_length_mismatch():
    m = msgpack.unpackb(encode_telemetry("master", 0, 0, {"a": [1.0, 2.0]}))
    m["rows"] = 3
    with pytest.raises(DecodeError) as e:
        decode_telemetry(msgpack.packb(m))
    assert e.value.reason == "out_of_range"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_decoder_never_raises_on_random_bytes(data):
    d = Decoder()
    for fn in (d.command, d.state, d.telemetry, d.latch):
        fn(data)
    assert d.accepted + d.dropped_total == 4


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(["v", "k", "n", "e", "tick", "t", "ts", "i", "xn", "vn", "xr", "zz"]),
                       st.one_of(st.integers(-2**63, 2**63 - 1), st.floats(), st.booleans(), st.text(max_size=5),
                                 st.none())))
def test_decoder_never_raises_on_random_maps(m):
    d = Decoder()
    r = d.command(msgpack.packb(m))
    if r is not None:  # anything accepted is finite and in range
        assert all(math.isfinite(x) for x in r.command[1:])


def test_telemetry_batcher_spools_the_whole_run_to_disk(tmp_path):
    """--out keeps every row, not in memory but in a spool file (named in the directory: crash-safe, see
    tests/realtime/test_crash_safe_out.py); series() reads it back."""
    from common.transport.telemetry import TelemetryBatcher

    sent = []
    b = TelemetryBatcher("slave", ("tick", "x"), sent.append, batch=7, keep=True, spool_dir=tmp_path)
    for k in range(100):
        b.add((float(k), 0.5 * k))
    b.flush()
    s = b.series()
    assert s["tick"].tolist() == [float(k) for k in range(100)]
    assert s["x"][-1] == 49.5
    assert len(sent) == 15  # 14 full batches of 7 and the last 2
    assert [p.name for p in tmp_path.iterdir()] == ["slave.rows"]
    b.add((100.0, 50.0))
    b.flush()
    assert b.series()["tick"].size == 101  # appending after a read continues at the end


# ----------------------------------------------------------------------------- bilateral (issue 12)

from common.codec import decode_model, encode_model  # noqa: E402
from common.messages import EnvironmentEstimate, ModelMessage  # noqa: E402

EST = EnvironmentEstimate(480, 4963.2, 19.4, 0.0059999, 11.5, 0.9, 2.1e-6, 0.061, 412, True, True)


def test_state_carries_the_force_estimate_when_there_is_one():
    with_f = STATE._replace(force_n=2.75)
    m = decode_state(encode_state(9, with_f, 3.0, epoch=5))
    assert m.state == with_f and m.state.force_n == 2.75
    plain = decode_state(encode_state(9, STATE, 3.0, epoch=5)).state  # a scripted master's slave: no "f"
    assert "f" not in msgpack.unpackb(encode_state(9, STATE, 3.0)) and math.isnan(plain.force_n)
    for bad in (math.inf, 2e4, "1.0", True):
        mm = msgpack.unpackb(encode_state(9, with_f, 3.0))
        mm["f"] = bad
        with pytest.raises(DecodeError) as e:
            decode_state(msgpack.packb(mm))
        assert e.value.reason in ("out_of_range", "bad_type")


def test_model_round_trip_and_size():
    data = encode_model(3, EST, 4.5, epoch=77)
    assert decode_model(data) == ModelMessage(3, 77, 4.5, EST)
    assert len(data) < 200
    with pytest.raises(ValueError):
        encode_model(0, EST._replace(valid=False))


@pytest.mark.parametrize("key,value,reason", [
    ("kw", 0.0, "out_of_range"), ("kw", -5.0, "out_of_range"), ("kw", 2e9, "out_of_range"), ("kw", math.nan, "out_of_range"),
    ("cw", 3e7, "out_of_range"), ("xw", 11.0, "out_of_range"), ("sk", -1.0, "out_of_range"), ("sx", math.inf, "out_of_range"),
    ("cv", 1, "bad_type"), ("ns", 1.5, "bad_type"), ("ns", -1, "out_of_range"), ("e", 0, "out_of_range"),
    ("kw", "5000", "bad_type"), ("valid", True, "unknown_field"),
])
def test_model_refusals(key, value, reason):
    m = msgpack.unpackb(encode_model(3, EST, 4.5, epoch=77))
    m[key] = value
    with pytest.raises(DecodeError) as e:
        decode_model(msgpack.packb(m))
    assert e.value.reason == reason
    d = Decoder()
    assert d.model(msgpack.packb(m)) is None and d.dropped[reason] == 1


def test_a_model_is_not_a_state_nor_a_state_a_model():
    with pytest.raises(DecodeError) as e:
        decode_state(encode_model(3, EST, 4.5))
    assert e.value.reason == "kind"
    with pytest.raises(DecodeError) as e:
        decode_model(encode_state(9, STATE, 3.0))
    assert e.value.reason == "kind"
