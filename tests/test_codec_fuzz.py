"""Property-based fuzzing of every wire decoder (hypothesis, derandomized: the same examples every run).

Random bytes, random msgpack objects and valid messages with one field mutated (wrong type, NaN,
+-inf, out of range, removed, an extra field, another schema version or kind) go to
common.codec.Decoder (command, state, telemetry) and slave.safety's e-stop decoder: no exception
escapes, and a mutated message is refused and counted. Then the same invalid messages, plus
duplicates and stale replays of valid ones, are interleaved with a valid command stream fed through
the slave process's input path (decode, soft limits, sequence check, SlaveNode.receive/step) and a
valid state stream through the master's (decode, sequence check, MasterNode.receive/step): the
nodes' state at the end is bit-identical to that of a run that got no invalid message.
"""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.codec import REASONS, Decoder, Limits, encode_command, encode_state, encode_telemetry
from common.messages import Command, SlaveState
from common.scenarios import load_scenario
from master.node import MasterNode
from slave.node import SlaveNode
from slave.safety import EstopDecoder, SafetyConfig, SequenceCheck, encode_estop

FUZZ = settings(derandomize=True, max_examples=1000, deadline=None, database=None,
                suppress_health_check=list(HealthCheck))
FEED = settings(derandomize=True, max_examples=300, deadline=None, database=None,
                suppress_health_check=list(HealthCheck))

SCEN = load_scenario("paper-contact-sine")
SAFETY = SafetyConfig()
LIMITS = Limits(current_a=SCEN.plant.current_limit_a * (1 + 1e-9))

CMD = msgpack.unpackb(encode_command(7, Command(7, 0.007, 1.5, 0.001, 0.02, 0.0011, 0.03), 12.5))
STATE = msgpack.unpackb(encode_state(7, SlaveState(7, 0.007, 3, 0.001, 0.02), 12.5))
TEL = msgpack.unpackb(encode_telemetry("slave", 3, 150, {"tick": [150.0, 151.0], "x": [0.0, float("nan")]}))
ESTOP = msgpack.unpackb(encode_estop(True, "op"))
INT_FIELDS = {"n", "tick", "cseq", "row0", "rows"}
FLOAT_FIELDS = {"t", "ts", "i", "xn", "vn", "xr", "vr", "x", "xd"}

msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20) | st.binary(max_size=40),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner, max_size=6),
    max_leaves=20)


def _wrong_type(field: str):
    base = [None, b"\x00", [1.0], {"a": 1}]
    if field != "on":
        base += [True, False]
    if field not in ("role", "who"):
        base.append("1.0")
    if field in ("role", "who"):
        base.append(7)
    s = st.sampled_from(base)
    if field in INT_FIELDS:
        return s | st.floats(allow_nan=False, allow_infinity=False)
    return s  # an int is a valid float


def _bad_value(field: str):
    nonfinite = [math.nan, math.inf, -math.inf, 1e300, -1e300]
    if field in ("t", "ts"):
        return st.sampled_from(nonfinite + [2e10, -2e10] + ([-1.0] if field == "t" else [])) | st.floats(1e10 + 1, 1e300)
    if field in ("i",):
        return st.sampled_from(nonfinite + [16.0, -16.0, 1001.0]) | st.floats(15.01, 1e300)
    if field in ("xn", "xr", "x"):
        return st.sampled_from(nonfinite + [10.5, -11.0]) | st.floats(10.001, 1e300)
    if field in ("vn", "vr", "xd"):
        return st.sampled_from(nonfinite + [101.0, -101.0]) | st.floats(100.001, 1e300)
    return st.sampled_from([-2, -(2**40), 2**53, 2**63]) | st.integers(2**53, 2**64 - 1)


@st.composite
def mutated(draw, base: dict):
    """``base`` with exactly one thing wrong; returns (bytes, description)."""
    m = dict(base)
    kind = draw(st.sampled_from(["type", "value", "remove", "extra", "version", "kind"]))
    fields = [k for k in m if k not in ("v", "k")]
    if kind == "value":
        fields = [f for f in fields if f in FLOAT_FIELDS or f in INT_FIELDS]
        if not fields:  # the e-stop has no numbers
            kind, fields = "type", [k for k in m if k not in ("v", "k")]
    f = draw(st.sampled_from(fields))
    if kind == "type":
        m[f] = draw(_wrong_type(f))
    elif kind == "value":
        m[f] = draw(_bad_value(f))
    elif kind == "remove":
        del m[f]
    elif kind == "extra":
        m[draw(st.text(min_size=1, max_size=5).filter(lambda k: k not in base))] = draw(msgpack_values)
    elif kind == "version":
        m["v"] = draw(st.sampled_from([0, 2, 99, -1, "1", 1.0, None, True]))
    else:
        m["k"] = draw(st.sampled_from(["cmd", "state", "tel", "estop", "", 1, None]).filter(lambda k: k != base["k"]))
    return msgpack.packb(m, use_bin_type=True), f"{kind}:{f}"


def _decoders():
    d = Decoder(LIMITS)
    e = EstopDecoder()
    return d, (d.command, d.state, d.telemetry, e)


# ----------------------------------------------------------------------------- no exception escapes


@FUZZ
@given(st.binary(max_size=300))
def test_random_bytes_never_raise(data):
    d, fns = _decoders()
    for fn in fns:
        fn(data)  # raises nothing
    assert set(d.dropped) <= set(REASONS)


@FUZZ
@given(msgpack_values)
def test_random_msgpack_objects_never_raise_and_are_refused(obj):
    data = msgpack.packb(obj, use_bin_type=True)
    d, (cmd, state, tel, estop) = _decoders()
    assert cmd(data) is None and state(data) is None and tel(data) is None and estop(data) is None
    assert d.dropped_total == 3 and sum(estop.dropped.values()) == 1


@FUZZ
@given(st.binary(min_size=1, max_size=120), st.integers(0, 200), st.integers(0, 255))
def test_valid_messages_with_flipped_or_truncated_bytes_never_raise(noise, pos, byte):
    for base in (CMD, STATE, TEL, ESTOP):
        raw = bytearray(msgpack.packb(base, use_bin_type=True))
        raw[pos % len(raw)] = byte
        for data in (bytes(raw), bytes(raw[: pos % len(raw)]), bytes(raw) + noise):
            d, fns = _decoders()
            for fn in fns:
                fn(data)


@pytest.mark.parametrize("name,base,which", [("command", CMD, 0), ("state", STATE, 1), ("telemetry", TEL, 2),
                                             ("estop", ESTOP, 3)])
@FUZZ
@given(data=st.data())
def test_one_mutated_field_is_refused_and_counted(name, base, which, data):
    msg, what = data.draw(mutated(base))
    d, fns = _decoders()
    fn = fns[which]
    assert fn(msg) is None, f"{name}: accepted a message with {what}"
    counted = d.dropped_total if which < 3 else sum(fn.dropped.values())
    assert counted == 1


def test_the_valid_bases_decode():
    d, (cmd, state, tel, estop) = _decoders()
    assert cmd(msgpack.packb(CMD)) and state(msgpack.packb(STATE)) and tel(msgpack.packb(TEL, use_bin_type=True))
    assert estop(msgpack.packb(ESTOP)) == (True, "op")


# ----------------------------------------------------------------------------- controller state untouched

N_TICKS = 160
DELAY = 4


def _streams():
    """A clean closed loop (delay DELAY ticks each way), recording every encoded command and state."""
    m, s = MasterNode(SCEN), SlaveNode(SCEN)
    cmds, states = [], []
    for k in range(N_TICKS):
        if k >= DELAY:
            m.receive(k, decode_state_ok(states[k - DELAY]))
        c = m.step(k)
        cmds.append(encode_command(k, c, 1.0 + k * 1e-3))
        if k >= DELAY:
            s.receive(k, decode_command_ok(cmds[k - DELAY]))
        states.append(encode_state(k, s.step(k), 1.0 + k * 1e-3))
    return cmds, states


def decode_command_ok(b):
    return Decoder(LIMITS).command(b)[2]


def decode_state_ok(b):
    return Decoder(LIMITS).state(b)[2]


CMDS, STATES = _streams()


def _slave_run(injections: dict[int, list[bytes]]):
    """The slave process's input path (slave/process.py): decode, soft limits, sequence check, receive."""
    node = SlaveNode(SCEN)
    node.soft_limits = (SAFETY.soft_min_m, SAFETY.soft_max_m)
    dec, seq = Decoder(LIMITS), SequenceCheck(SAFETY.seq_jump)
    last = -1
    for k in range(N_TICKS):
        arrived = ([CMDS[k - DELAY]] if k >= DELAY else []) + injections.get(k, [])
        for data in arrived:
            r = dec.command(data)
            if r is None or not SAFETY.command_inside(r[2]) or not seq.accept(r[0], r[2].seq):
                continue
            node.receive(k, r[2])
        node.step(k)
        if node.command_seq != last:
            last = node.command_seq
            seq.played(last)
    v = node.virtual
    return (node.plant.x, node.plant.v, v.position_m, v.velocity_m_per_s, node.command_seq, node.command_current_a,
            node.u_smc_a, node.dob_estimate_n, node.current_a, node.playout.late, node.playout.superseded,
            node.commands_received), dec, seq


def _master_run(injections: dict[int, list[bytes]]):
    node = MasterNode(SCEN)
    dec, seq = Decoder(Limits(current_a=1000.0)), SequenceCheck(1000)
    last = -1
    for k in range(N_TICKS):
        arrived = ([STATES[k - DELAY]] if k >= DELAY else []) + injections.get(k, [])
        for data in arrived:
            r = dec.state(data)
            if r is None or not seq.accept(r[0], r[2].seq):
                continue
            node.receive(k, r[2])
        node.step(k)
        if node.slave_seq != last:
            last = node.slave_seq
            seq.played(last)
    mo = node.model
    return (mo.position_m, mo.velocity_m_per_s, node.current_a, node.estimate_m, node.estimate_m_per_s,
            node.slave_seq, node.playout.late, node.playout.superseded, node.states_received), dec, seq


SLAVE_CLEAN = _slave_run({})[0]
MASTER_CLEAN = _master_run({})[0]


@st.composite
def injections(draw, base: dict, stream: list[bytes]):
    """Invalid messages at random ticks: mutated, random bytes/objects, duplicates, stale replays."""
    out: dict[int, list[bytes]] = {}
    for _ in range(draw(st.integers(1, 12))):
        k = draw(st.integers(0, N_TICKS - 1))
        kind = draw(st.sampled_from(["mutated", "bytes", "object", "duplicate", "stale"]))
        if kind == "mutated":
            data = draw(mutated(base))[0]
        elif kind == "bytes":
            data = draw(st.binary(max_size=100))
        elif kind == "object":
            data = msgpack.packb(draw(msgpack_values), use_bin_type=True)
        elif kind == "duplicate":  # the message that arrives at this tick, once more, right after it
            if k < DELAY:
                continue
            data = stream[k - DELAY]
        else:  # a message already played (at least 2 ticks older than the one arriving now)
            if k < DELAY + 2:
                continue
            data = stream[draw(st.integers(0, k - DELAY - 2))]
        out.setdefault(k, []).append(data)
    return out


@FEED
@given(injections(CMD, CMDS))
def test_invalid_commands_do_not_change_the_slave(inj):
    state, dec, seq = _slave_run(inj)
    assert state == SLAVE_CLEAN
    assert dec.accepted + dec.dropped_total == N_TICKS - DELAY + sum(map(len, inj.values()))


@FEED
@given(injections(STATE, STATES))
def test_invalid_states_do_not_change_the_master(inj):
    state, dec, seq = _master_run(inj)
    assert state == MASTER_CLEAN


def test_control_a_valid_foreign_command_does_change_the_slave():
    """The comparison above can see a difference: one valid command (a fresh n and tick) does change it."""
    forged = encode_command(N_TICKS // 2 + 1, Command(N_TICKS // 2 - DELAY + 1, 0.0, 5.0, 0.002, 0.0, 0.002, 0.0), 1.0)
    assert _slave_run({N_TICKS // 2: [forged]})[0] != SLAVE_CLEAN
