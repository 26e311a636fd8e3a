"""Shared by ``teleop estop`` and ``teleop arm``: put one latch message and confirm what holds from the slave's states.

The message goes on the key of its kind and station (common.transport.keys.Keys.latch): an engage or a
release on ``teleop/<id>/estop/<engage|release>/<station>``, an arm on ``teleop/<id>/arm/<station>``.
The station is ``--station``, else the ``--user`` name, else ``master``; in secure mode the router
lets an identity put only on the keys that end in its own name (in the default mode the station is the
identity the command authenticates as, with the per-user store's password). The command waits (up to --timeout)
for the slave's token so that the message has a route, puts it --repeat times (idempotent), then
watches the slave's state messages (:class:`LatchWatch`):

    confirm   a state after the puts shows the expected latch: 1 (e-stop engaged) after an engage, 2
              (released, waiting to be re-armed) or 0 after a release, 0 (armed) after an arm;
              a latch of 3 or 4 (the slave's latch store failed: NOT persisted) is a failure at once
    hold      after an engage, every state for --hold seconds (default 1) must still say 1: a release or
              re-arm in that time (by whoever: the stations seen putting on the latch keys are named) or
              the states stopping is a failure, as is "not persisted"

Exit 0 when confirmed (and held), 1 when not seen within the timeout (the slave absent, the station
refused, or the router's access control dropped the message), 2 when the slave said the opposite
(not persisted, released or re-armed during the hold, the states stopped during the hold). A request that
changes nothing (an engage of an engaged slave, an arm of an armed one) cannot be told from one that never
arrived: it exits 0, saying the slave was already so and that the request's arrival is not confirmed.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

from common.messages import LATCH_DISARMED, LATCH_ESTOP, LATCH_ESTOP_UNSTORED, LATCH_NAMES, LATCH_UNSTORED
from common.transport.args import add_zenoh_arguments

EXPECTED_LATCH = {"engage": (1,), "release": (2, 0), "arm": (0,)}
UNSTORED = (LATCH_ESTOP_UNSTORED, LATCH_UNSTORED)
CONFIRMED, NOT_SEEN, CONTRADICTED = 0, 1, 2


def configure_common(p: argparse.ArgumentParser, hold: bool = False) -> None:
    add_zenoh_arguments(p, default_mode="peer")
    p.add_argument("--station", default=None, metavar="NAME",
                   help="the station this request comes from (default: --user, else master)")
    p.add_argument("--timeout", type=float, default=3.0, metavar="S",
                   help="wait this long for the slave and for its confirmation (default 3)")
    p.add_argument("--repeat", type=int, default=3, help="put the message this many times, 20 ms apart (default 3)")
    if hold:
        p.add_argument("--hold", type=float, default=1.0, metavar="S",
                       help="after an engage, watch the slave's states this long: a release or re-arm meanwhile "
                            "is a failure (default 1; 0: confirm the first state only)")


def station_of(args: argparse.Namespace) -> str:
    from common.transport.keys import check_experiment_id

    name = args.station or getattr(args, "user", None) or "master"
    try:
        return check_experiment_id(name)  # the same rules as a key segment
    except argparse.ArgumentTypeError:
        raise SystemExit(f"teleop: station {name!r}: must be non-empty, without / * $ ? # or spaces") from None


class LatchWatch:
    """What the slave's states and the latch keys said after the puts, judged (pure: times are given).

    ``state(t, latch, epoch, n)`` and ``latch_put(t, kind, station)`` record (a state older than the newest
    seen of its epoch is ignored: the tool hears the slave's raw states and the relay's delayed copy); ``verdict(now)`` is None while
    undecided, else (exit code, message)."""

    def __init__(self, kind: str, t_put_s: float, hold_s: float, t_listen_s: float | None = None):
        self.kind, self.t_put_s = kind, t_put_s  # states count from the end of the puts
        self.t_listen_s = t_put_s if t_listen_s is None else t_listen_s  # latch puts count from the first put
        self.hold_s = hold_s if kind == "engage" else 0.0
        self.expected = EXPECTED_LATCH[kind]
        self.t_confirmed: float | None = None
        self.last_state_s: float | None = None
        self.last_latch: int | None = None
        self.outcome: tuple[int, str] | None = None
        self.undone_by: list[str] = []  # "release from <station>", "arm from <station>" seen after the puts
        self.before_latch: int | None = None  # the latch of the newest state before the puts ended
        self._newest: tuple[int, int] = (0, -1)  # (epoch, n) of the newest state seen

    def latch_put(self, t_s: float, kind: str, station: str) -> None:
        if t_s >= self.t_listen_s and kind in ("release", "arm"):
            what = f"{kind} from {station}"
            if what not in self.undone_by:
                self.undone_by.append(what)

    def state(self, t_s: float, latch: int, epoch: int, n: int) -> None:
        """A state message's latch; one the slave sent before the newest seen (the relay's delayed copy of the
        raw stream, on the other key) is not news."""
        if (epoch, n) <= self._newest and epoch == self._newest[0]:
            return
        self._newest = (epoch, n)
        if t_s < self.t_put_s:
            self.before_latch = latch  # what the slave said before the request
            return
        if self.outcome is not None:
            return
        self.last_state_s, self.last_latch = t_s, latch
        if latch in UNSTORED:
            self.outcome = (CONTRADICTED, f"the slave says {LATCH_NAMES[latch]}")
        elif self.t_confirmed is None:
            if latch in self.expected:
                self.t_confirmed = t_s
        elif self.kind == "engage" and latch != LATCH_ESTOP:  # in the hold of an engage: undone
            who = ", ".join(self.undone_by) or "a station not seen on the latch keys"
            self.outcome = (CONTRADICTED, f"engaged, then {LATCH_NAMES.get(latch, latch)} "
                                          f"{t_s - self.t_confirmed:.3f} s later ({who})")

    def verdict(self, now_s: float) -> tuple[int, str] | None:
        if self.outcome is not None:
            return self.outcome
        if self.t_confirmed is None:
            return None
        if now_s < self.t_confirmed + self.hold_s:
            return None
        if self.hold_s > 0 and (self.last_state_s is None or self.last_state_s < now_s - max(0.25, self.hold_s / 2)):
            return CONTRADICTED, f"engaged, but the slave's states stopped during the {self.hold_s:g} s hold"
        held = f", held {self.hold_s:g} s" if self.hold_s > 0 else ""
        before = self.before_latch
        if before is not None and before in self.expected:  # it changed nothing: no sign it arrived
            return CONFIRMED, (f"the slave was already {LATCH_NAMES.get(before, before)} before this request: it "
                               f"holds{held}, but that the request arrived is not confirmed")
        return CONFIRMED, f"confirmed by the slave{held}"


def request(args: argparse.Namespace, kind: str, label: str) -> int:
    import zenoh

    from common.codec import Decoder, encode_latch
    from common.lab.commands.alive import token_present
    from common.transport.args import config_from_args
    from common.transport.keys import Keys

    station = station_of(args)
    args._identity = station  # the default mode authenticates as the station (the ACL: its own keys only)
    keys = Keys(args.experiment)
    key = keys.latch(kind, station)
    hold_s = max(0.0, float(getattr(args, "hold", 0.0) or 0.0))
    session = zenoh.open(config_from_args(args))
    lock = threading.Lock()
    dec = Decoder()
    watch = LatchWatch(kind, float("inf"), hold_s)  # the times are set around the puts

    def on_state(sample) -> None:
        m = dec.state(sample.payload.to_bytes())
        if m is not None:
            with lock:
                watch.state(time.monotonic(), m.latch, m.epoch, m.n)

    def on_latch(sample) -> None:
        parsed = keys.parse_latch(str(sample.key_expr))
        if parsed is not None:
            with lock:
                watch.latch_put(time.monotonic(), parsed[0], parsed[1])

    subs = []
    result: tuple[int, str] | None = None
    try:
        deadline = time.monotonic() + max(0.05, args.timeout)
        present = token_present(session, keys.alive("slave"), max(0.05, args.timeout))
        for k in (keys.state, keys.raw_state):
            subs.append(session.declare_subscriber(k, on_state))
        for k in keys.latch_all:
            subs.append(session.declare_subscriber(k, on_latch))
        time.sleep(0.1)  # let the subscribers' declarations reach this session
        pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        data = encode_latch(kind)
        with lock:
            watch.t_listen_s = time.monotonic()
        for _ in range(max(1, args.repeat)):
            pub.put(data)
            time.sleep(0.02)
        with lock:
            watch.t_put_s = time.monotonic()
        while True:
            now = time.monotonic()
            with lock:
                result = watch.verdict(now)
                confirmed_at = watch.t_confirmed
            if result is not None:
                break
            if confirmed_at is None and now > deadline + 1.0:
                break
            time.sleep(0.01)
        pub.undeclare()
    finally:
        for sub in subs:
            sub.undeclare()
        session.close()
    if result is not None:
        code, message = result
        print(f"teleop {args.command}: {label} on {key}; {message}", file=sys.stderr)
        return code
    last = watch.last_latch
    state = f"latch {last}: {LATCH_NAMES.get(last, last)}" if last is not None else "no slave state seen"
    why = "slave not seen" if not present else f"not confirmed by the slave ({state})"
    if present and args.command == "arm" and last == LATCH_DISARMED:
        why += ("; an arm from a station the slave does not take is refused, and one taken is undone at once by a "
                "trip whose cause is still there (an axis outside its travel, a force, a drive fault): the slave's "
                "log and the console's status line name it")
    print(f"teleop {args.command}: {label} put on {key}, {why}", file=sys.stderr)
    return NOT_SEEN
