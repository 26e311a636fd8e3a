"""A station's row values that repeat from tick to tick, as float objects made once.

A station's row hands its values to its emitter (master/station.py, slave/station.py ``row(emit)``) as
Python floats: in the compiled build every float value is a new float object, made for the call and freed
after it. Some of them are codes that take a few values and rarely change (a mode, a latch state, a 0/1
flag), or a value computed from an int that rarely changes (a regulated delay of d ticks, d T). These are
handed over as float objects kept for the purpose, of the same value:

    code_float(i) = float(i)          the float object of i made once, for 0 <= i < CODES
    kept_zero(x) = x                  the object of +0.0 made once (a contact force off contact), else a new one
    HeldFloat.of(key, value)          the object of ``value`` kept while ``key`` stays the same

Nothing here changes a value: the emitter gets the same floats, in objects that are not made anew each tick.
"""

from __future__ import annotations

import math
from typing import Final

CODES: Final = 16  # codes 0 .. CODES - 1 (a mode, a latch state, a flag, a rest cause) have their float made once
_CODE_FLOATS: Final[tuple[object, ...]] = tuple([float(i) for i in range(CODES)])
_ZERO: Final[object] = _CODE_FLOATS[0]  # (the usual codes as objects of their own: no tuple read)
_ONE: Final[object] = _CODE_FLOATS[1]


def code_float(i: int) -> object:
    """float(i), as the object made once for a small code."""
    if i == 0:
        return _ZERO
    if i == 1:
        return _ONE
    if 0 <= i < CODES:
        return _CODE_FLOATS[i]
    return float(i)


def kept_zero(x: float) -> object:
    """``x``, as the object made once if it is +0.0 (not -0.0: the series keeps the sign)."""
    if x == 0.0 and math.copysign(1.0, x) > 0.0:
        return _ZERO
    return x


class HeldFloat:
    """A float computed from an int key (a delay from its ticks), its object kept while the key stays."""

    __slots__ = ("held", "key", "value")

    def __init__(self) -> None:
        self.held = False  # nothing held yet
        self.key = 0
        self.value: object = 0.0

    def of(self, key: int, value: float) -> object:
        """``value`` (the caller's value for ``key``: the same whenever the key is), as the object held for
        ``key``, made anew when the key is another."""
        if key != self.key or not self.held:
            self.held = True
            self.key = key
            self.value = value
        return self.value
