"""Safety of the real-time runtime: sequence checks, soft position limits, rest ramp, emergency stop.

Nothing here reads a clock or a socket; the processes (slave/process.py, master/process.py) call it.

* :class:`SequenceCheck`: per sender, the publish number ``n`` of every decoded message. ``n`` equal
  to the last accepted one is a *duplicate*, smaller is *stale* (both dropped); larger by more than
  ``jump`` (or a tick that far ahead) is a *jump*, dropped too (a rest resets the check, so a real
  gap cannot lock the link out). ``reset()`` also when the sender's liveliness token goes (a
  restarted sender counts from 0 again).
* :class:`SafetyConfig`: the slave's bounds (process options, not scenario keys: the lockstep simulator
  never rests, so its results cannot depend on them): watchdog (``--stale-ms``: no new command played
  for this long once commands flowed), rest deceleration, soft position limits.
* Emergency stop: key ``teleop/<id>/estop``, one msgpack map ``{"v": 1, "k": "estop", "on": bool,
  "who": str}``; :func:`encode_estop` / :func:`decode_estop` (DecodeError with the codec's reasons).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgpack

from common.codec import SCHEMA_VERSION, DecodeError, unpack_message

ESTOP_KEYS = frozenset(("v", "k", "on", "who"))
MAX_WHO = 200


def estop_key(experiment: str) -> str:
    return f"teleop/{experiment}/estop"


def encode_estop(on: bool, who: str) -> bytes:
    return msgpack.packb({"v": SCHEMA_VERSION, "k": "estop", "on": bool(on), "who": str(who)[:MAX_WHO]})


def decode_estop(data: bytes) -> tuple[bool, str]:
    m = unpack_message(data, ESTOP_KEYS, "estop", max_bytes=4096)
    on, who = m["on"], m["who"]
    if type(on) is not bool or type(who) is not str:
        raise DecodeError("bad_type", "on/who")
    if len(who) > MAX_WHO:
        raise DecodeError("out_of_range", "who")
    return on, who


class EstopDecoder:
    """Never raises; counts refusals by reason like common.codec.Decoder."""

    def __init__(self):
        self.accepted = 0
        self.dropped: dict[str, int] = {}

    def __call__(self, data: bytes):
        try:
            r = decode_estop(data)
        except DecodeError as e:
            self.dropped[e.reason] = self.dropped.get(e.reason, 0) + 1
            return None
        except Exception:
            self.dropped["malformed"] = self.dropped.get("malformed", 0) + 1
            return None
        self.accepted += 1
        return r

    def counts(self) -> dict:
        return {"accepted": self.accepted, "dropped": dict(self.dropped), "dropped_total": sum(self.dropped.values())}


def drain_estop(inbox, decoder: EstopDecoder, st: dict, tick: int) -> bool:
    """Apply the e-stop messages that arrived since the last tick to the latch ``st["estop"]``
    (counting ``estops`` / ``estop_releases`` and logging ``estop_events``); True if it engaged during
    this drain (even if released again in it)."""
    engaged = False
    for t, data in inbox.drain():
        e = decoder(data)
        if e is None:
            continue
        on, who = e
        st["estop_events"].append([t, tick, on, who])
        if on != st["estop"]:
            st["estop"] = on
            st["estops" if on else "estop_releases"] += 1
            engaged = engaged or on
    return engaged


class SequenceCheck:
    """Duplicate / stale / jump classification of one sender's messages.

    ``accept(n, tick)``: ``n`` is the codec's publish number, ``tick`` the sender's tick (what the
    playout buffer orders on). Dropped and counted: a *duplicate* (``n`` seen already: the newest
    accepted or one of the WINDOW before it),
    a *stale* message (``tick`` not newer than the tick last played, :meth:`played`) and a *jump*
    (``n`` or ``tick`` more than ``jump`` past the newest accepted: one forged or corrupted message
    would otherwise move the playout buffer's clock). Counted and accepted: a *reordered* one (``n``
    older than the newest but its tick still to be played: the playout buffer orders it).
    ``reset()`` when the sender may have restarted (its liveliness token went) and whenever the slave
    rests. A real jump (a long loss burst, a sender frozen for less than the lease) is followed by
    more of the same: after ``resync`` jumps in a row the check takes the sender's new numbering, so
    it never locks the link out (the slave's watchdog has rested it meanwhile).
    """

    __slots__ = ("jump", "last", "last_tick", "played_tick", "duplicate", "stale", "jumps", "reordered", "resets",
                 "resync", "_run", "resyncs", "_seen")

    WINDOW = 256

    def __init__(self, jump: int = 1000, resync: int = 50):
        self.jump = int(jump)
        self.resync = int(resync)
        self._run = 0
        self.resyncs = 0
        self._seen = 0  # bit i: n = last - i was accepted
        self.last = -1
        self.last_tick = -1
        self.played_tick = -1
        self.duplicate = 0
        self.stale = 0
        self.jumps = 0
        self.reordered = 0
        self.resets = 0

    def accept(self, n: int, tick: int) -> bool:
        last = self.last
        if last >= 0 and n <= last and last - n < self.WINDOW and (self._seen >> (last - n)) & 1:
            self.duplicate += 1
            return False
        if tick <= self.played_tick:
            self.stale += 1
            return False
        if last >= 0 and (n - last > self.jump or tick - self.last_tick > self.jump):
            self.jumps += 1
            self._run += 1
            if self._run <= self.resync:
                return False
            self.resyncs += 1
            self.last, self.last_tick, self._run, self._seen = n, tick, 0, 1
            return True
        self._run = 0
        if n < last:
            self.reordered += 1
            if last - n < self.WINDOW:
                self._seen |= 1 << (last - n)
            return True
        self._seen = 1 if last < 0 else ((self._seen << (n - last)) | 1) & ((1 << self.WINDOW) - 1)
        self.last = n
        if tick > self.last_tick:
            self.last_tick = tick
        return True

    def played(self, tick: int) -> None:
        if tick > self.played_tick:
            self.played_tick = tick

    def reset(self) -> None:
        if self.last >= 0 or self.played_tick >= 0:
            self.resets += 1
        self.last = -1
        self.last_tick = -1
        self.played_tick = -1
        self._seen = 0

    def counts(self) -> dict:
        return {"duplicate": self.duplicate, "stale": self.stale, "jump": self.jumps, "reordered": self.reordered,
                "resets": self.resets, "resyncs": self.resyncs}


@dataclass(frozen=True)
class SafetyConfig:
    """Slave-side bounds. ``soft_min_m``/``soft_max_m``: a command whose model state (xn) or reference
    (xr) is outside is refused (counted ``soft_limit``) and the virtual slave is clamped inside, so the
    motor is never commanded beyond. ``rest_deceleration_m_per_s2``: on a rest the virtual slave's
    velocity ramps to 0 at this deceleration (0 or inf: at once, the former policy)."""

    watchdog_s: float = 0.050
    rest_deceleration_m_per_s2: float = 2.0
    soft_min_m: float = -0.05
    soft_max_m: float = 0.05
    seq_jump: int = 1000

    def __post_init__(self):
        if not self.soft_min_m < self.soft_max_m:
            raise ValueError("soft_min_m must be < soft_max_m")
        if not self.watchdog_s > 0 or math.isnan(self.rest_deceleration_m_per_s2) or self.rest_deceleration_m_per_s2 < 0:
            raise ValueError("watchdog_s must be > 0 and rest_deceleration_m_per_s2 >= 0")

    def command_inside(self, cmd) -> bool:
        lo, hi = self.soft_min_m, self.soft_max_m
        return lo <= cmd.model_position_m <= hi and lo <= cmd.reference_position_m <= hi


def add_safety_arguments(p) -> None:
    g = p.add_argument_group("safety")
    d = SafetyConfig()
    g.add_argument("--rest-decel", type=float, default=d.rest_deceleration_m_per_s2, metavar="M_PER_S2",
                   help=f"rest: ramp the virtual slave's velocity to 0 at this deceleration (default "
                        f"{d.rest_deceleration_m_per_s2}; 0 = at once)")
    g.add_argument("--soft-min-m", type=float, default=d.soft_min_m, help=f"soft position limit (default {d.soft_min_m})")
    g.add_argument("--soft-max-m", type=float, default=d.soft_max_m, help=f"soft position limit (default {d.soft_max_m})")
    g.add_argument("--seq-jump", type=int, default=d.seq_jump,
                   help=f"drop a command whose publish number or tick jumps by more than this (default {d.seq_jump})")


def safety_from_args(args) -> SafetyConfig:
    return SafetyConfig(watchdog_s=args.stale_ms * 1e-3, rest_deceleration_m_per_s2=args.rest_decel,
                        soft_min_m=args.soft_min_m, soft_max_m=args.soft_max_m, seq_jump=args.seq_jump)


__all__ = ["SafetyConfig", "SequenceCheck", "EstopDecoder", "encode_estop", "decode_estop", "estop_key",
           "add_safety_arguments", "safety_from_args"]
