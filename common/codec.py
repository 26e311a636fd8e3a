"""Wire codec of the real-time link: msgpack maps with a versioned, validated schema (version 2).

Pure functions: ``encode_*`` build bytes, ``decode_*`` return the decoded object or raise
:class:`DecodeError` whose ``reason`` is one of :data:`REASONS`. :class:`Decoder` wraps them for a
receiver: it never raises, returns None for a refused message and counts refusals by reason, so a
malformed, foreign-version or out-of-range message is counted and dropped, never applied.

Schema version 2 (every message is one msgpack map; keys are short strings). Version 1 had no
epochs, no slave mode and one e-stop key with a sender-filled "who"; a v1 message is refused
("version").

    command   (master -> slave, teleop/<id>/raw/command and teleop/<id>/command)
      v     int    schema version, 2
      k     str    "cmd"
      n     int    publish sequence number of the master (0, 1, 2, ...; gaps = skipped/paused ticks)
      e     int    the master process's epoch: a random 1 <= e < 2**53 drawn at its start (a restarted
                   master is recognised, common/stream_gate.py)
      tick  int    master tick (Command.seq; the slave's playout buffer orders on it)
      t     float  Command.send_time_s: master clock of the tick, tick * T, s
      ts    float  sender's CLOCK_MONOTONIC at encode, s (one-way latency on one host only)
      i     float  Command.current_a, the command current i_c, A (|i| <= limits.current_a)
      xn    float  Command.model_position_m, master nominal model q_n at the tick, m
      vn    float  Command.model_velocity_m_per_s, m/s
      xr    float  Command.reference_position_m, x_r(t_tick), m
      vr    float  Command.reference_velocity_m_per_s, v_r(t_tick), m/s

    state     (slave -> master, teleop/<id>/raw/state and teleop/<id>/state)
      v, k = "state", n, ts   as above
      e     int    the slave process's epoch
      tick  int    slave tick (SlaveState.seq)
      t     float  SlaveState.send_time_s, s
      cseq  int    SlaveState.command_seq: master tick of the command in force, -1 before the first
      x     float  SlaveState.position_m, encoder position, m
      xd    float  SlaveState.velocity_m_per_s, m/s
      mode  int    the slave's control mode: 0 follow, 1 controlled stop, 2 hold, 3 torque off
      latch int    0 armed, 1 e-stop engaged, 2 waiting to be re-armed, 3 e-stop engaged but NOT persisted,
                   4 not armed, NOT persisted (3, 4: the slave's latch store failed)
      f     float  optional (bilateral runs, master.kind = "device"): SlaveState.force_n, the slave's
                   environment force estimate F^ at the tick, N (|f| <= limits.force_n); absent: none

    model     (slave -> master, teleop/<id>/raw/model and teleop/<id>/model; the relay forwards it with
               the backward profile, in the backward packet stream; sent every estimator.model_period_s
               while the estimate is valid, common.messages.ModelMessage / EnvironmentEstimate)
      v, k = "model", n, ts   as above (n: the model stream's own publish number)
      e     int    the slave process's epoch (the same as its states')
      tick  int    EnvironmentEstimate.seq, the slave tick of the estimate
      kw    float  stiffness, N/m, 0 < kw <= limits.stiffness_n_per_m
      cw    float  damping, N s/m, |cw| <= limits.damping_n_s_per_m (an estimate may come out slightly
                   negative; the renderer clamps it to [0, feedback.damping_max_n_s_per_m])
      xw    float  wall position, m
      sk, sc, sx, sr  float  standard deviations of stiffness (N/m), damping (N s/m), wall position (m)
                   and the residual (N), each 0 <= s <= limits.deviation
      ns    int    samples used since the estimator's last restart
      cv    bool   converged (std(k)/k and std(x_w) within the estimator's bounds)

    engage / release / arm   (teleop/<id>/estop/engage/<station>, .../estop/release/<station>,
                              teleop/<id>/arm/<station>; the station is the key's last segment, which the
                              router's access control binds to the authenticated identity)
      v     int    2
      k     str    "engage" | "release" | "arm"

    operator  (operator console -> master, teleop/<id>/operator/input: a person's target, common/console/)
      v, k = "op", n   as above (n: the console's own sample number)
      e     int    the console process's epoch
      tb    float  the browser's event time, ms since the Unix epoch (latency only), 0 <= tb <= 1e13
      x     float  the target position, m (|x| <= limits.position_m; the master clamps it to its soft limits)

    telemetry (any role -> teleop/<id>/telemetry/<role>, batches of full-rate rows)
      v, k = "tel"
      role  str    "master" | "slave" | "netem"
      n     int    batch sequence number
      row0  int    index of the first row (the tick of the first row for master/slave)
      rows  int    number of rows, 1 .. 100000
      cols  map    column name (str) -> bin: rows little-endian float64 values (NaN allowed)

Ranges (defaults of :class:`Limits`): ints 0 <= n, tick < 2**53 (cseq >= -1), 1 <= e < 2**53; floats
finite; |positions| <= 10 m, |velocities| <= 100 m/s, |current| <= 1000 A, times in [0, 1e10] s,
|force| <= 1e4 N, stiffness <= 1e9 N/m, |damping| <= 1e7 N s/m, deviations <= 1e12; bool is a msgpack bool.
Sizes: a command, state, model or operator sample of more than 512 bytes, a latch message of more than 64, a telemetry batch
of more than 4 MiB is refused ("oversize") before it is unpacked.
A field of the wrong type (bool is not a number), a missing or unknown field, a non-finite or
out-of-range value refuses the whole message. A schema change that is not purely additive bumps v.

Layout of the hot messages: this encoder writes every command and state in one fixed layout
(:data:`CMD_LAYOUT`, :data:`STATE_LAYOUT`, :data:`STATE_F_LAYOUT`; common/codec_layout.py): the keys in the
order above, every int a msgpack int 64, every float a float 64, packed by one ``struct`` call, no map built.
It is plain msgpack of the schema above, not a new schema: any msgpack map of it is accepted as before. The
decoder reads a message of exactly that layout in one call and makes the same checks of its values; any
other message, and one of the layout that fails a check (then refused with its reason), takes the general
path. :func:`send_stamp` reads only the stamp ``ts`` (the relay's link entry).
"""

from __future__ import annotations

import math
import struct
import time
from collections import Counter
from dataclasses import dataclass, fields
from typing import Any, Callable, Final, Mapping

import msgpack

from common.codec_layout import FLOAT, INT, Const, Layout
from common.messages import (Command, CommandMessage, EnvironmentEstimate, ModelMessage, OperatorSample, SlaveState,
                             StateMessage)

SCHEMA_VERSION = 2
MAX_MESSAGE_BYTES = 4 << 20  # telemetry batches included
MAX_CONTROL_BYTES = 512  # a command or a state (about 130 bytes)
MAX_LATCH_BYTES = 64
LATCH_KINDS = ("engage", "release", "arm")
MAX_INT = 1 << 53
MAX_ROWS = 100_000

REASONS = ("malformed", "oversize", "not_a_map", "version", "kind", "missing_field", "unknown_field", "bad_type",
           "out_of_range")


class DecodeError(ValueError):
    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class Limits:
    position_m: float = 10.0
    velocity_m_per_s: float = 100.0
    current_a: float = 1000.0
    time_s: float = 1e10
    force_n: float = 1e4
    stiffness_n_per_m: float = 1e9
    damping_n_s_per_m: float = 1e7
    deviation: float = 1e12

    def __post_init__(self) -> None:
        for f in fields(self):
            x = getattr(self, f.name)
            if type(x) not in (int, float) or not (math.isfinite(x) and x > 0):
                raise ValueError(f"Limits.{f.name} = {x!r}: a finite number > 0")


DEFAULT_LIMITS = Limits()

_CMD_KEYS = frozenset(("v", "k", "n", "e", "tick", "t", "ts", "i", "xn", "vn", "xr", "vr"))
_STATE_KEYS = frozenset(("v", "k", "n", "e", "tick", "t", "ts", "cseq", "x", "xd", "mode", "latch"))
_STATE_F_KEYS = _STATE_KEYS | {"f"}
_MODEL_KEYS = frozenset(("v", "k", "n", "e", "ts", "tick", "kw", "cw", "xw", "sk", "sc", "sx", "sr", "ns", "cv"))
_LATCH_KEYS = frozenset(("v", "k"))
_OP_KEYS = frozenset(("v", "k", "n", "e", "tb", "x"))
MAX_BROWSER_TIME_MS = 1e13
_TEL_KEYS = frozenset(("v", "k", "role", "n", "row0", "rows", "cols"))

# The layouts every command and state of this encoder has (common/codec_layout.py): packed and read in one call
_CMD_FIELDS = (("v", Const(SCHEMA_VERSION)), ("k", Const("cmd")), ("n", INT), ("e", INT), ("tick", INT), ("t", FLOAT),
               ("ts", FLOAT), ("i", FLOAT), ("xn", FLOAT), ("vn", FLOAT), ("xr", FLOAT), ("vr", FLOAT))
_STATE_FIELDS = (("v", Const(SCHEMA_VERSION)), ("k", Const("state")), ("n", INT), ("e", INT), ("tick", INT),
                 ("t", FLOAT), ("ts", FLOAT), ("cseq", INT), ("x", FLOAT), ("xd", FLOAT), ("mode", INT), ("latch", INT))
CMD_LAYOUT: Final = Layout(_CMD_FIELDS)
STATE_LAYOUT: Final = Layout(_STATE_FIELDS)
STATE_F_LAYOUT: Final = Layout((*_STATE_FIELDS, ("f", FLOAT)))
_CMD_PACK = CMD_LAYOUT.struct.pack
_C0, _C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9 = CMD_LAYOUT.consts
_STATE_PACK = STATE_LAYOUT.struct.pack
_STATE_F_PACK = STATE_F_LAYOUT.struct.pack
_S0, _S1, _S2, _S3, _S4, _S5, _S6, _S7, _S8, _S9 = STATE_LAYOUT.consts
_F0, _S10 = STATE_F_LAYOUT.consts[0], STATE_F_LAYOUT.consts[10]  # the map header (one more key), the force's key
assert STATE_F_LAYOUT.consts[1:10] == STATE_LAYOUT.consts[1:]
_TS_KEY = b"\xa2ts\xcb"  # the stamp's key and float 64 marker, just before its 8 bytes
_STAMP_AT = tuple((lay.size, lay.offset("ts")) for lay in (CMD_LAYOUT, STATE_LAYOUT, STATE_F_LAYOUT))
_READ_F64 = struct.Struct(">d").unpack_from


# ----------------------------------------------------------------------------- encode


def encode_command(n: int, cmd: Command, mono_s: float | None = None, epoch: int = 1) -> bytes:
    """The command in :data:`CMD_LAYOUT` (a value that does not fit it: the general msgpack map, which the
    decoder then judges)."""
    ts = time.perf_counter() if mono_s is None else mono_s
    try:
        return _CMD_PACK(_C0, n, _C1, epoch, _C2, cmd.seq, _C3, cmd.send_time_s, _C4, ts, _C5, cmd.current_a,
                         _C6, cmd.model_position_m, _C7, cmd.model_velocity_m_per_s, _C8, cmd.reference_position_m,
                         _C9, cmd.reference_velocity_m_per_s)
    except struct.error:
        pass
    return msgpack.packb({
        "v": SCHEMA_VERSION, "k": "cmd", "n": n, "e": epoch, "tick": cmd.seq, "t": float(cmd.send_time_s),
        "ts": float(ts), "i": float(cmd.current_a), "xn": float(cmd.model_position_m),
        "vn": float(cmd.model_velocity_m_per_s), "xr": float(cmd.reference_position_m),
        "vr": float(cmd.reference_velocity_m_per_s),
    })


def encode_state(n: int, st: SlaveState, mono_s: float | None = None, epoch: int = 1, mode: int = 0,
                 latch: int = 0) -> bytes:
    """The state in :data:`STATE_LAYOUT`, or :data:`STATE_F_LAYOUT` with a force estimate (a value that does
    not fit: the general msgpack map)."""
    ts = time.perf_counter() if mono_s is None else mono_s
    f = st.force_n
    try:
        if f != f:  # NaN: no force estimate (a scripted master's slave)
            return _STATE_PACK(_S0, n, _S1, epoch, _S2, st.seq, _S3, st.send_time_s, _S4, ts, _S5, st.command_seq,
                               _S6, st.position_m, _S7, st.velocity_m_per_s, _S8, mode, _S9, latch)
        return _STATE_F_PACK(_F0, n, _S1, epoch, _S2, st.seq, _S3, st.send_time_s, _S4, ts, _S5, st.command_seq,
                             _S6, st.position_m, _S7, st.velocity_m_per_s, _S8, mode, _S9, latch, _S10, f)
    except struct.error:
        pass
    m = {
        "v": SCHEMA_VERSION, "k": "state", "n": n, "e": epoch, "tick": st.seq, "t": float(st.send_time_s),
        "ts": float(ts), "cseq": st.command_seq, "x": float(st.position_m), "xd": float(st.velocity_m_per_s),
        "mode": int(mode), "latch": int(latch),
    }
    if f == f:
        m["f"] = float(f)
    return msgpack.packb(m)


def encode_model(n: int, est: EnvironmentEstimate, mono_s: float | None = None, epoch: int = 1) -> bytes:
    """A valid environment estimate (an invalid one is not sent: ValueError)."""
    if not est.valid:
        raise ValueError("only a valid environment estimate is sent")
    return msgpack.packb({
        "v": SCHEMA_VERSION, "k": "model", "n": n, "e": epoch,
        "ts": time.perf_counter() if mono_s is None else float(mono_s), "tick": est.seq,
        "kw": float(est.stiffness_n_per_m), "cw": float(est.damping_n_s_per_m), "xw": float(est.wall_position_m),
        "sk": float(est.stiffness_std_n_per_m), "sc": float(est.damping_std_n_s_per_m),
        "sx": float(est.wall_position_std_m), "sr": float(est.residual_std_n), "ns": int(est.samples),
        "cv": bool(est.converged),
    })


def encode_latch(kind: str) -> bytes:
    """An e-stop engage or release, or an arm: the station is the key it is put on."""
    if kind not in LATCH_KINDS:
        raise ValueError(f"latch message kind {kind!r}: one of {', '.join(LATCH_KINDS)}")
    return msgpack.packb({"v": SCHEMA_VERSION, "k": kind})


def encode_operator(sample: OperatorSample) -> bytes:
    """An operator console's input sample."""
    return msgpack.packb({"v": SCHEMA_VERSION, "k": "op", "n": int(sample.n), "e": int(sample.epoch),
                          "tb": float(sample.browser_time_ms), "x": float(sample.target_m)})


def encode_telemetry(role: str, n: int, row0: int, columns: Mapping[str, Any]) -> bytes:
    """``columns``: name -> sequence or numpy array of floats, all the same length."""
    import numpy as np

    cols = {}
    rows = None
    for name, values in columns.items():
        a = np.ascontiguousarray(values, dtype="<f8")
        if rows is None:
            rows = a.size
        elif a.size != rows:
            raise ValueError(f"telemetry column {name!r} has {a.size} rows, expected {rows}")
        cols[name] = a.tobytes()
    return msgpack.packb({"v": SCHEMA_VERSION, "k": "tel", "role": role, "n": n, "row0": row0, "rows": rows or 0,
                          "cols": cols})


# ----------------------------------------------------------------------------- decode
# ``data: Any``: a payload from the network is judged, whatever its type (not bytes: refused as malformed).


def unpack_message(data: Any, keys: frozenset, kind: str | None, max_bytes: int = MAX_MESSAGE_BYTES) -> dict:
    """The map of a message of ``kind`` (None: any, the caller checks) with exactly ``keys`` and this
    schema version, or DecodeError."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError("malformed", "payload is not bytes")
    if len(data) > max_bytes:
        raise DecodeError("oversize", f"{len(data)} bytes")
    try:
        m = msgpack.unpackb(data, raw=False, strict_map_key=True, max_bin_len=max_bytes)
    except Exception as e:  # msgpack raises several types (ExtraData, ValueError, UnicodeDecodeError, ...)
        raise DecodeError("malformed", type(e).__name__) from None
    if not isinstance(m, dict):
        raise DecodeError("not_a_map", type(m).__name__)
    v = m.get("v")
    if type(v) is not int or v != SCHEMA_VERSION:
        raise DecodeError("version", repr(v))
    if kind is not None and m.get("k") != kind:
        raise DecodeError("kind", repr(m.get("k")))
    present = m.keys()
    if present != keys and not (keys is _STATE_KEYS and present == _STATE_F_KEYS):  # state: "f" optional
        missing = [str(k) for k in keys if k not in m]
        if missing:
            raise DecodeError("missing_field", ",".join(sorted(missing)))
        raise DecodeError("unknown_field", ",".join(sorted(str(k) for k in present if k not in keys)))
    return m


def _int(m: dict, key: str, lo: int = 0) -> int:
    x = m[key]
    if type(x) is not int:
        raise DecodeError("bad_type", key)
    if not lo <= x < MAX_INT:
        raise DecodeError("out_of_range", f"{key}={x}")
    return x


def _float(m: dict, key: str, bound: float, lo: float | None = None) -> float:
    x = m[key]
    tx = type(x)
    if tx is not float:
        if tx is not int:
            raise DecodeError("bad_type", key)
        x = float(x)
    if not math.isfinite(x) or abs(x) > bound or (lo is not None and x < lo):
        raise DecodeError("out_of_range", f"{key}={x}")
    return x


def _small_int(m: dict, key: str, hi: int) -> int:
    x = m[key]
    if type(x) is not int:
        raise DecodeError("bad_type", key)
    if not 0 <= x <= hi:
        raise DecodeError("out_of_range", f"{key}={x}")
    return x


def decode_command(data: Any, limits: Limits = DEFAULT_LIMITS) -> CommandMessage:
    """CommandMessage(n, epoch, sender monotonic ts, Command) or DecodeError."""
    if type(data) is bytes:  # this encoder's layout: the same checks, made on the values read in one call
        vals = CMD_LAYOUT.unpack(data)
        if vals is not None:
            n, e, tick, t, ts, i, xn, vn, xr, vr = vals
            lim_t, lim_x, lim_v = limits.time_s, limits.position_m, limits.velocity_m_per_s
            if (0 <= n < MAX_INT and 1 <= e < MAX_INT and 0 <= tick < MAX_INT and -lim_t <= ts <= lim_t
                    and 0.0 <= t <= lim_t and abs(i) <= limits.current_a and abs(xn) <= lim_x and abs(vn) <= lim_v
                    and abs(xr) <= lim_x and abs(vr) <= lim_v):  # a NaN fails every comparison, +-inf the bounds
                return CommandMessage(n, e, ts, Command(tick, t, i, xn, vn, xr, vr))
            # refused: the general path says why
    m = unpack_message(data, _CMD_KEYS, "cmd", max_bytes=MAX_CONTROL_BYTES)
    n = _int(m, "n")
    epoch = _int(m, "e", 1)
    tick = _int(m, "tick")
    ts = _float(m, "ts", limits.time_s)
    cmd = Command(tick, _float(m, "t", limits.time_s, 0.0), _float(m, "i", limits.current_a),
                  _float(m, "xn", limits.position_m), _float(m, "vn", limits.velocity_m_per_s),
                  _float(m, "xr", limits.position_m), _float(m, "vr", limits.velocity_m_per_s))
    return CommandMessage(n, epoch, ts, cmd)


def _state_fast(data: bytes, limits: Limits) -> StateMessage | None:
    """A state in this encoder's layout whose every value passes the checks, else None."""
    vals = STATE_LAYOUT.unpack(data)
    f = math.nan
    if vals is None:
        vals = STATE_F_LAYOUT.unpack(data)
        if vals is None:
            return None
        f = vals[10]
        if not abs(f) <= limits.force_n:
            return None
    n, e, tick, t, ts, cseq, x, xd, mode, latch = vals[:10]
    lim_t, lim_x = limits.time_s, limits.position_m
    if (0 <= n < MAX_INT and 1 <= e < MAX_INT and 0 <= tick < MAX_INT and -1 <= cseq < MAX_INT
            and -lim_t <= ts <= lim_t and 0.0 <= t <= lim_t and abs(x) <= lim_x and abs(xd) <= limits.velocity_m_per_s
            and 0 <= mode <= 3 and 0 <= latch <= 4):
        return StateMessage(n, e, ts, mode, latch, SlaveState(tick, t, cseq, x, xd, f))
    return None


def decode_state(data: Any, limits: Limits = DEFAULT_LIMITS) -> StateMessage:
    if type(data) is bytes:
        msg = _state_fast(data, limits)
        if msg is not None:
            return msg
    m = unpack_message(data, _STATE_KEYS, "state", max_bytes=MAX_CONTROL_BYTES)
    n = _int(m, "n")
    epoch = _int(m, "e", 1)
    ts = _float(m, "ts", limits.time_s)
    st = SlaveState(_int(m, "tick"), _float(m, "t", limits.time_s, 0.0), _int(m, "cseq", -1),
                    _float(m, "x", limits.position_m), _float(m, "xd", limits.velocity_m_per_s))
    if "f" in m:
        st = st._replace(force_n=_float(m, "f", limits.force_n))
    return StateMessage(n, epoch, ts, _small_int(m, "mode", 3), _small_int(m, "latch", 4), st)


def send_stamp(data: Any) -> float | None:
    """The sender's stamp ``ts`` of a command, state or model (any message with a float ``ts``), or None.

    For the relay, which needs nothing else of a packet: in this encoder's layouts the stamp is read where it
    lies (its key checked); any other message is unpacked. A stamp is only a claim of the sender's: the caller
    bounds it."""
    n = len(data)
    for size, at in _STAMP_AT:
        if n == size and data[at - 4:at] == _TS_KEY:
            return _READ_F64(data, at)[0]
    try:
        m = msgpack.unpackb(data, raw=False, strict_map_key=True, max_bin_len=MAX_CONTROL_BYTES)
    except Exception:  # msgpack raises several types
        return None
    ts = m.get("ts") if isinstance(m, dict) else None
    return ts if type(ts) is float else None


def _bool(m: dict, key: str) -> bool:
    x = m[key]
    if type(x) is not bool:
        raise DecodeError("bad_type", key)
    return x


def decode_model(data: Any, limits: Limits = DEFAULT_LIMITS) -> ModelMessage:
    """ModelMessage(n, epoch, ts, EnvironmentEstimate(valid=True)) or DecodeError."""
    m = unpack_message(data, _MODEL_KEYS, "model", max_bytes=MAX_CONTROL_BYTES)
    n = _int(m, "n")
    epoch = _int(m, "e", 1)
    ts = _float(m, "ts", limits.time_s)
    k = _float(m, "kw", limits.stiffness_n_per_m)
    if k <= 0.0:
        raise DecodeError("out_of_range", f"kw={k}")
    dev = limits.deviation
    est = EnvironmentEstimate(_int(m, "tick"), k, _float(m, "cw", limits.damping_n_s_per_m),
                              _float(m, "xw", limits.position_m), _float(m, "sk", dev, 0.0), _float(m, "sc", dev, 0.0),
                              _float(m, "sx", dev, 0.0), _float(m, "sr", dev, 0.0), _int(m, "ns"), True,
                              _bool(m, "cv"))
    return ModelMessage(n, epoch, ts, est)


def decode_latch(data: Any) -> str:
    """The kind of an engage / release / arm message, or DecodeError."""
    m = unpack_message(data, _LATCH_KEYS, None, max_bytes=MAX_LATCH_BYTES)
    kind = m["k"]
    if kind not in LATCH_KINDS:
        raise DecodeError("kind", repr(kind))
    return kind


def decode_operator(data: Any, limits: Limits = DEFAULT_LIMITS) -> OperatorSample:
    m = unpack_message(data, _OP_KEYS, "op", max_bytes=MAX_CONTROL_BYTES)
    return OperatorSample(_int(m, "n"), _int(m, "e", 1), _float(m, "tb", MAX_BROWSER_TIME_MS, 0.0),
                          _float(m, "x", limits.position_m))


@dataclass(frozen=True)
class TelemetryBatch:
    role: str
    n: int
    row0: int
    rows: int
    columns: dict  # name -> numpy float64 array


def decode_telemetry(data: Any) -> TelemetryBatch:
    import numpy as np

    m = unpack_message(data, _TEL_KEYS, "tel")
    role = m["role"]
    if type(role) is not str or not role:
        raise DecodeError("bad_type", "role")
    n, row0 = _int(m, "n"), _int(m, "row0")
    rows = _int(m, "rows")
    if rows > MAX_ROWS:
        raise DecodeError("out_of_range", f"rows={rows}")
    cols = m["cols"]
    if not isinstance(cols, dict):
        raise DecodeError("bad_type", "cols")
    out = {}
    for name, raw in cols.items():
        if type(name) is not str or type(raw) is not bytes:
            raise DecodeError("bad_type", f"cols.{name}")
        if len(raw) != 8 * rows:
            raise DecodeError("out_of_range", f"cols.{name}: {len(raw)} bytes for {rows} rows")
        out[name] = np.frombuffer(raw, dtype="<f8")
    return TelemetryBatch(role, n, row0, rows, out)


# ----------------------------------------------------------------------------- receiver helper


class Decoder:
    """Never raises: returns the decoded tuple or None, counting refusals in ``dropped`` by reason."""

    __slots__ = ("limits", "accepted", "dropped", "refused")

    def __init__(self, limits: Limits = DEFAULT_LIMITS):
        self.limits = limits
        self.accepted = 0
        self.refused = 0  # the sum of ``dropped`` (read every tick)
        self.dropped: Counter[str] = Counter()

    def refuse(self, reason: str) -> None:
        """Count a message refused after its decode (a check of the receiver's own: e.g. the viz's role_mismatch)."""
        self.dropped[reason] += 1
        self.refused += 1

    def _refuse(self, e: Exception) -> None:
        self.refuse(e.reason if isinstance(e, DecodeError) else "malformed")  # a bug-shaped input must not crash

    def _run(self, fn: Callable[..., Any], data: Any, *extra: Any) -> Any:
        try:
            out = fn(data, *extra)
        except Exception as e:
            self._refuse(e)
            return None
        self.accepted += 1
        return out

    # the two messages of every tick: direct calls (the compiled build's), not through _run
    def command(self, data: Any) -> CommandMessage | None:
        try:
            out = decode_command(data, self.limits)
        except Exception as e:
            self._refuse(e)
            return None
        self.accepted += 1
        return out

    def state(self, data: Any) -> StateMessage | None:
        try:
            out = decode_state(data, self.limits)
        except Exception as e:
            self._refuse(e)
            return None
        self.accepted += 1
        return out

    def model(self, data: Any) -> ModelMessage | None:
        return self._run(decode_model, data, self.limits)

    def telemetry(self, data: Any) -> TelemetryBatch | None:
        return self._run(decode_telemetry, data)

    def latch(self, data: Any) -> str | None:
        return self._run(decode_latch, data)

    def operator(self, data: Any) -> OperatorSample | None:
        return self._run(decode_operator, data, self.limits)

    @property
    def dropped_total(self) -> int:
        return self.refused

    def counts(self) -> dict:
        return {"accepted": self.accepted, "dropped": dict(self.dropped), "dropped_total": self.dropped_total}

