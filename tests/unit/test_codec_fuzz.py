"""Property-based fuzzing of every wire decoder (hypothesis, derandomized: the same examples every run).

Random bytes, random msgpack objects and valid messages with one field mutated (wrong type, NaN,
+-inf, out of range, removed, an extra field, another schema version or kind) go to
common.codec.Decoder (command, state, telemetry, latch): no exception escapes, and a mutated message
is refused and counted. Then the same invalid messages, plus duplicates and stale replays of valid
ones, are interleaved with a valid command stream fed through the slave's real input path (the
process's Decoder and SlaveSupervisor, with the simulated drive) and a valid state stream through
the master's (Decoder, MasterSupervisor): their state at the end is bit-identical to that of a run
that got no invalid message.
"""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.codec import (LATCH_KINDS, REASONS, Decoder, Limits, encode_command, encode_latch, encode_model, encode_state,
                          encode_telemetry)
from common.messages import Command, EnvironmentEstimate, SlaveState
from common.scenarios import load_scenario
from drives.simulated import slave_motor
from master.supervisor import MasterSupervisor
from slave.supervisor import SlaveSupervisor

FUZZ = settings(derandomize=True, max_examples=1000, deadline=None, database=None,
                suppress_health_check=list(HealthCheck))
FEED = settings(derandomize=True, max_examples=300, deadline=None, database=None,
                suppress_health_check=list(HealthCheck))

SCEN = load_scenario("paper-contact-sine")
LIMITS = Limits(current_a=SCEN.plant.current_limit_a * (1 + 1e-9))
M_EPOCH, S_EPOCH = 11, 22

CMD = msgpack.unpackb(encode_command(7, Command(7, 0.007, 1.5, 0.001, 0.02, 0.0011, 0.03), 12.5, M_EPOCH))
# a bilateral state (with the optional force "f": a state without it is the same minus one key)
STATE = msgpack.unpackb(encode_state(7, SlaveState(7, 0.007, 3, 0.001, 0.02, 1.5), 12.5, S_EPOCH, 0, 0))
MODEL = msgpack.unpackb(encode_model(4, EnvironmentEstimate(80, 5000.0, 20.0, 0.006, 12.0, 0.8, 1e-5, 0.05, 300, True,
                                                            True), 12.5, S_EPOCH))
TEL = msgpack.unpackb(encode_telemetry("slave", 3, 150, {"tick": [150.0, 151.0], "x": [0.0, float("nan")]}))
LATCH = msgpack.unpackb(encode_latch("engage"))
INT_FIELDS = {"n", "e", "tick", "cseq", "row0", "rows", "mode", "latch", "ns"}
OPTIONAL_FIELDS = {"f"}  # a state without its force estimate is valid (a scripted master's slave)
FLOAT_FIELDS = {"t", "ts", "i", "xn", "vn", "xr", "vr", "x", "xd", "f", "kw", "cw", "xw", "sk", "sc", "sx", "sr"}

msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20) | st.binary(max_size=40),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner, max_size=6),
    max_leaves=20)


def _wrong_type(field: str):
    base = [None, b"\x00", [1.0], {"a": 1}] + ([0, 1.0] if field == "cv" else [True, False])
    if field != "role":
        base.append("1.0")
    if field == "role":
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
    if field == "f":
        return st.sampled_from(nonfinite + [1.5e4, -1.5e4]) | st.floats(1e4 + 1, 1e300)
    if field == "kw":
        return st.sampled_from(nonfinite + [0.0, -1.0, 2e9]) | st.floats(1e9 + 1, 1e300)
    if field == "cw":
        return st.sampled_from(nonfinite + [2e7, -2e7]) | st.floats(1e7 + 1, 1e300)
    if field == "xw":
        return st.sampled_from(nonfinite + [10.5, -11.0]) | st.floats(10.001, 1e300)
    if field in ("sk", "sc", "sx", "sr"):
        return st.sampled_from(nonfinite + [-1e-9, -1.0, 2e12]) | st.floats(1e12 + 1, 1e300)
    if field == "mode":
        return st.sampled_from([-1, 4, 2**40])
    if field == "latch":
        return st.sampled_from([-1, 5, 2**40])
    if field == "e":
        return st.sampled_from([0, -1, 2**53, 2**63])
    return st.sampled_from([-2, -(2**40), 2**53, 2**63]) | st.integers(2**53, 2**64 - 1)


@st.composite
def mutated(draw, base: dict):
    """``base`` with exactly one thing wrong; returns (bytes, description)."""
    m = dict(base)
    kind = draw(st.sampled_from(["type", "value", "remove", "extra", "version", "kind"]))
    fields = [k for k in m if k not in ("v", "k")]
    if kind == "value":
        fields = [f for f in fields if f in FLOAT_FIELDS or f in INT_FIELDS]
        if not fields:  # the latch message has no numbers
            kind = "version"
    if kind == "remove":
        fields = [f for f in fields if f not in OPTIONAL_FIELDS]
    f = draw(st.sampled_from(fields)) if fields else "k"
    if kind == "type":
        m[f] = draw(_wrong_type(f))
    elif kind == "value":
        m[f] = draw(_bad_value(f))
    elif kind == "remove":
        del m[f]
    elif kind == "extra":
        m[draw(st.text(min_size=1, max_size=5).filter(lambda k: k not in base))] = draw(msgpack_values)
    elif kind == "version":
        m["v"] = draw(st.sampled_from([0, 1, 3, 99, -1, "2", 2.0, None, True]))
    else:
        # another kind; for a latch message another latch kind would be valid, so only non-latch kinds
        m["k"] = draw(st.sampled_from(["cmd", "state", "tel", "model", "engage", "arm", "", 1, None]).filter(
            lambda k: k != base["k"] and not (base["k"] in LATCH_KINDS and k in LATCH_KINDS)))
    return msgpack.packb(m, use_bin_type=True), f"{kind}:{f}"


def _decoders():
    d = Decoder(LIMITS)
    return d, (d.command, d.state, d.telemetry, d.latch, d.model)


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
    d, (cmd, state, tel, latch, model) = _decoders()
    assert cmd(data) is None and state(data) is None and tel(data) is None and latch(data) is None
    assert model(data) is None
    assert d.dropped_total == 5


@FUZZ
@given(st.binary(min_size=1, max_size=120), st.integers(0, 200), st.integers(0, 255))
def test_valid_messages_with_flipped_or_truncated_bytes_never_raise(noise, pos, byte):
    for base in (CMD, STATE, TEL, LATCH, MODEL):
        raw = bytearray(msgpack.packb(base, use_bin_type=True))
        raw[pos % len(raw)] = byte
        for data in (bytes(raw), bytes(raw[: pos % len(raw)]), bytes(raw) + noise):
            d, fns = _decoders()
            for fn in fns:
                fn(data)


@pytest.mark.parametrize("name,base,which", [("command", CMD, 0), ("state", STATE, 1), ("telemetry", TEL, 2),
                                             ("latch", LATCH, 3), ("model", MODEL, 4)])
@FUZZ
@given(data=st.data())
def test_one_mutated_field_is_refused_and_counted(name, base, which, data):
    msg, what = data.draw(mutated(base))
    d, fns = _decoders()
    fn = fns[which]
    assert fn(msg) is None, f"{name}: accepted a message with {what}"
    assert d.dropped_total == 1


def test_the_valid_bases_decode():
    d, (cmd, state, tel, latch, model) = _decoders()
    assert cmd(msgpack.packb(CMD)) and state(msgpack.packb(STATE)) and tel(msgpack.packb(TEL, use_bin_type=True))
    assert latch(msgpack.packb(LATCH)) == "engage"
    assert model(msgpack.packb(MODEL)).model.stiffness_n_per_m == 5000.0
    without_f = {k: v for k, v in STATE.items() if k != "f"}
    assert math.isnan(state(msgpack.packb(without_f)).state.force_n)


# ----------------------------------------------------------------------------- controller state untouched

N_TICKS = 160
DELAY = 4
T = SCEN.run.period_s


def _streams():
    """A clean closed loop (delay DELAY ticks each way) of the production supervisors, recording every
    encoded command and state."""
    m, s, drive = MasterSupervisor(SCEN, M_EPOCH), SlaveSupervisor(SCEN, epoch=S_EPOCH), slave_motor(SCEN)
    dec = Decoder(LIMITS)
    cmds, states = [], []
    for k in range(N_TICKS):
        if k >= DELAY:
            m.state(dec.state(states[k - DELAY]))
        msg = m.update(k, True)
        cmds.append(encode_command(msg.n, msg.command, 1.0 + k * 1e-3, M_EPOCH))
        fb = drive.read(k * T)
        if k >= DELAY:
            s.command(dec.command(cmds[k - DELAY]))
        st_ = s.update(k, fb.position_m, fb.fault, True)
        drive.write(k * T, s.current_a, s.drive_enabled)
        states.append(encode_state(k, st_, 1.0 + k * 1e-3, S_EPOCH, s.node.mode, s.latch_code))
    return cmds, states


CMDS, STATES = _streams()


def _slave_run(injections: dict[int, list[bytes]]):
    """The slave process's input path: its Decoder and SlaveSupervisor (slave/process.py does exactly this)."""
    sup, drive = SlaveSupervisor(SCEN, epoch=S_EPOCH), slave_motor(SCEN)
    dec = Decoder(LIMITS)
    for k in range(N_TICKS):
        fb = drive.read(k * T)
        for data in ([CMDS[k - DELAY]] if k >= DELAY else []) + injections.get(k, []):
            msg = dec.command(data)
            if msg is not None:
                sup.command(msg)
        sup.update(k, fb.position_m, fb.fault, True)
        drive.write(k * T, sup.current_a, sup.drive_enabled)
    node, v = sup.node, sup.node.virtual
    return (drive.position_m, drive.velocity_m_per_s, v.position_m, v.velocity_m_per_s, node.command_seq,
            node.command_current_a, node.u_smc_a, node.dob_estimate_n, node.current_a, node.playout.late,
            node.playout.superseded, sup.counters.commands, sup.resting, node.mode), dec, sup


def _master_run(injections: dict[int, list[bytes]]):
    sup = MasterSupervisor(SCEN, M_EPOCH)
    dec = Decoder(Limits(current_a=1000.0))
    for k in range(N_TICKS):
        for data in ([STATES[k - DELAY]] if k >= DELAY else []) + injections.get(k, []):
            msg = dec.state(data)
            if msg is not None:
                sup.state(msg)
        sup.update(k, True)
    node, mo = sup.node, sup.node.model
    return (mo.position_m, mo.velocity_m_per_s, node.current_a, node.estimate_m, node.estimate_m_per_s,
            node.slave_seq, node.playout.late, node.playout.superseded, sup.counters.states, sup.n), dec, sup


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
    state, dec, sup = _slave_run(inj)
    assert state == SLAVE_CLEAN
    assert dec.accepted + dec.dropped_total == N_TICKS - DELAY + sum(map(len, inj.values()))


@FEED
@given(injections(STATE, STATES))
def test_invalid_states_do_not_change_the_master(inj):
    state, dec, sup = _master_run(inj)
    assert state == MASTER_CLEAN


def test_control_a_valid_foreign_command_does_change_the_slave():
    """The comparison above can see a difference: one valid command of the same epoch (a fresh n, the tick
    about to be played) does change it."""
    k = N_TICKS // 2
    forged = encode_command(N_TICKS + 7, Command(k - DELAY + 1, 0.0, 1.0, 0.002, 0.0, 0.002, 0.0), 1.0, M_EPOCH)
    assert _slave_run({k: [forged]})[0] != SLAVE_CLEAN


def test_control_a_foreign_epoch_is_refused_while_the_stream_is_live():
    k = N_TICKS // 2
    forged = encode_command(3, Command(k - DELAY + 1, 0.0, 1.0, 0.002, 0.0, 0.002, 0.0), 1.0, M_EPOCH + 1)
    state, dec, sup = _slave_run({k: [forged]})
    assert state == SLAVE_CLEAN and sup.gate.foreign_epoch == 1
