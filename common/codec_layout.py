"""Fixed byte layouts of the two hot wire messages (command, state): msgpack maps packed and read in one call.

A :class:`Layout` is a msgpack map of fixed keys, in a fixed order, each value of one fixed msgpack type:

    int    0xd3 + 8 bytes big-endian signed  (msgpack int 64)
    float  0xcb + 8 bytes big-endian IEEE 754 (msgpack float 64)
    const  a fixed value (the schema version, the kind), its msgpack bytes

so that the whole message is the constant bytes (map header, keys, type markers, constants) interleaved with
the values' 8-byte fields, and one ``struct.Struct`` packs or reads it:

    pack(values)   bytes, or None if a value does not fit its field (an int outside int 64, a non-number):
                   the caller then encodes the general way
    unpack(data)   the values, if ``data`` is exactly this layout (its length and every constant byte), else
                   None: the caller decodes the general way. An accepted message is the very map
                   msgpack.unpackb would give (the same keys, ints as int, floats as float), so every check the
                   caller makes of the values holds as for any other message.
    offset(key)    where the 8-byte field of ``key`` starts (the relay reads the stamp ``ts`` there)

The bytes are valid msgpack: any msgpack decoder reads them as the same map, and this layout's reader is a fast
path only, never the sole way a message is accepted.
"""

from __future__ import annotations

import struct
from typing import Any, Sequence

import msgpack

INT = "int"
FLOAT = "float"
_MARK = {INT: (b"\xd3", "q"), FLOAT: (b"\xcb", "d")}


class Const:
    """A field of fixed value (packed with msgpack: the schema version, the kind)."""

    __slots__ = ("value",)

    def __init__(self, value: Any):
        self.value = value


class Layout:
    """One message's layout: ``fields`` is ((key, INT | FLOAT | Const(value)), ...), in wire order."""

    __slots__ = ("keys", "size", "struct", "consts", "_offsets")

    def __init__(self, fields: Sequence[tuple[str, Any]]):
        if not 0 < len(fields) < 16:
            raise ValueError("a layout is a fixmap: 1 to 15 fields")
        fmt = [">"]
        consts: list[bytes] = []
        pending = bytes([0x80 | len(fields)])
        offsets: dict[str, int] = {}
        pos = len(pending)
        for key, kind in fields:
            kb = msgpack.packb(key)
            if isinstance(kind, Const):
                pending += kb + msgpack.packb(kind.value)
                pos += len(kb) + len(msgpack.packb(kind.value))
                continue
            mark, code = _MARK[kind]
            pending += kb + mark
            pos += len(kb) + 1
            fmt.append(f"{len(pending)}s{code}")
            consts.append(pending)
            offsets[key] = pos
            pos += 8
            pending = b""
        if pending:
            fmt.append(f"{len(pending)}s")
            consts.append(pending)
        self.keys = tuple(k for k, _ in fields)
        self.struct = struct.Struct("".join(fmt))  # its arguments: consts[0], value 0, consts[1], value 1, ...
        self.consts = tuple(consts)
        self._offsets = offsets
        self.size = self.struct.size

    def pack(self, values: Sequence[Any]) -> bytes | None:
        args: list[Any] = []
        for c, v in zip(self.consts, values):
            args.append(c)
            args.append(v)
        if len(self.consts) > len(values):
            args.append(self.consts[-1])
        try:
            return self.struct.pack(*args)
        except struct.error:
            return None

    def unpack(self, data: bytes) -> tuple | None:
        if len(data) != self.size:
            return None
        vals = self.struct.unpack(data)
        if vals[0::2] != self.consts:
            return None
        return vals[1::2]

    def offset(self, key: str) -> int:
        return self._offsets[key]
