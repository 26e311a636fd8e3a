"""The relay's control plane: ``teleop netem set`` / ``status`` answered apart from the packet path, in bounded time.

The relay declares the queryables teleop/<id>/netem/control and teleop/<id>/netem/status. Their zenoh
handlers only put the query on a bounded queue (:data:`QUEUE`; full: refused at once, "busy"); one control
thread answers them in order. A query that waited longer than :data:`STALE_S` is refused ("busy") without
being looked at, so a burst cannot build a backlog; zenoh's ``downsampling`` (common.transport.keys) already
limits each key to QUERY_RATE_HZ queries per transport in routers and peers.

A ``set`` request is the JSON ``{"direction": "forward"|"backward"|"both", "spec": PROFILE_SPEC}``:

    payload      at most common.transport.keys.QUERY_BYTES (zenoh's low_pass_filter drops larger ones)
    spec         a string of at most netem.limits.MAX_SPEC_BYTES, split in linear time, validated like a
                 scenario table (netem.profile_spec.parse_profile_spec), bounded (netem.limits.check_bounds:
                 delays <= 10 s, probabilities in [0, 1])
    trace        only by the name of a trace of the relay's library (netem.trace_library): no path, no file
                 is opened, and an unknown name gets the same reply whatever is on disk

then the new LinkSchedule is built and swapped in between two packets (PacketScheduler.switch). Nothing of
this reads a file or waits on the packet path, so every request is answered within milliseconds
(tests/realtime/test_relay_control.py: < 100 ms whatever the spec). Every reply is either the new active profile /
the status, or an error naming what was wrong with the request; no reply carries file content, and none
depends on whether a file exists.
"""

from __future__ import annotations

import dataclasses
import json
import queue
import re
import sys
import threading
import time

from common.params.schema import ScenarioError
from common.transport.keys import QUERY_BYTES
# what a set request needs, imported here rather than on the first request, in the run: an import holds the
# GIL while it compiles (no bytecode cache), and the relay's scheduler thread would wait for it
from netem.limits import check_bounds
from netem.profile_spec import format_profile_spec, parse_profile_spec
from netem.profiles import LinkSchedule
from netem.scheduler import DIRECTIONS

QUEUE = 16
STALE_S = 0.5
DIRECTION_WORDS = ("forward", "backward", "both")


class ControlServer:
    def __init__(self, session, keys, scheduler, library, status, log=None, clock=time.perf_counter):
        """``status()`` -> dict: the status reply (built by the relay)."""
        self.scheduler = scheduler
        self.library = library
        self.status = status
        self.clock = clock
        self._log = log if log is not None else (lambda m: print(m, file=sys.stderr, flush=True))
        self._q: queue.Queue = queue.Queue(maxsize=QUEUE)
        self._stop = threading.Event()
        self.answered = {"set": 0, "status": 0}
        self.refused = {"busy": 0, "bad_request": 0, "bad_profile": 0, "internal": 0}
        self._queryables = [session.declare_queryable(keys.netem_control, lambda q: self._enqueue("set", q)),
                            session.declare_queryable(keys.netem_status, lambda q: self._enqueue("status", q))]
        self._thread = threading.Thread(target=self._serve, name="netem-control", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ zenoh threads: enqueue only

    def _enqueue(self, kind: str, query) -> None:
        try:
            self._q.put_nowait((kind, query, self.clock()))
        except queue.Full:
            self.refused["busy"] += 1
            _reply_err(query, f"teleop netem {kind}: the relay is busy answering other requests; try again")

    # ------------------------------------------------------------------ control thread

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                kind, query, t_in = self._q.get(timeout=0.05)
            except queue.Empty:
                continue
            if self.clock() - t_in > STALE_S:
                self.refused["busy"] += 1
                _reply_err(query, f"teleop netem {kind}: the relay is busy answering other requests; try again")
                continue
            try:
                ok, text = (True, json.dumps(self.status(), default=float)) if kind == "status" else self.handle_set(
                    query.payload.to_bytes() if query.payload is not None else b"")
            except Exception as e:  # never let a control request kill the relay (and tell nothing of its internals)
                self.refused["internal"] += 1
                self._log(f"teleop netem: control request failed: {e!r}")
                ok, text = False, f"teleop netem {kind}: internal error (see the relay's log)"
            if ok:
                self.answered[kind] += 1
                try:
                    query.reply(query.key_expr, text)
                except Exception:
                    pass
            else:
                _reply_err(query, text)
            try:
                query.drop()
            except Exception:
                pass

    def handle_set(self, payload: bytes) -> tuple[bool, str]:
        """(ok, reply text) of a set request's payload: the applied profiles, or the error."""
        where = "teleop netem set"
        if len(payload) > QUERY_BYTES:
            self.refused["bad_request"] += 1
            return False, f"{where}: the request is {len(payload)} bytes, at most {QUERY_BYTES}"
        try:
            req = json.loads(payload.decode("utf-8"))
            direction, spec = req["direction"], req["spec"]
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            self.refused["bad_request"] += 1
            return False, f'{where}: the request must be JSON {{"direction": ..., "spec": ...}}'
        if direction not in DIRECTION_WORDS:
            self.refused["bad_request"] += 1
            return False, f"{where}: direction must be forward, backward or both, got {str(direction)[:40]!r}"
        if not isinstance(spec, str):
            self.refused["bad_request"] += 1
            return False, f"{where}: spec must be a string"
        dirs = (0, 1) if direction == "both" else (DIRECTIONS.index(direction),)
        try:
            changes = []
            own_seed = re.search(r"(^|\s)seed\s*=", spec) is not None
            for d in dirs:
                params = check_bounds(parse_profile_spec(spec, DIRECTIONS[d], traces=self.library.get), DIRECTIONS[d])
                if d == 1 and len(dirs) == 2 and not own_seed:  # both: not the same draws each way (seeds 1, 2)
                    params = dataclasses.replace(params, seed=params.seed + 1)
                changes.append((d, LinkSchedule(params, record=True), format_profile_spec(params)))
        except ScenarioError as e:
            self.refused["bad_profile"] += 1
            return False, f"{where}: {e}"
        applied = self.scheduler.switch(changes)
        for a in applied:
            self._log(f"teleop netem: {a['direction']} profile {a['profile']} from packet {a['first_index']}: "
                      f"{a['spec']}")
        return True, json.dumps({"ok": True, "applied": applied}, default=float)

    def close(self) -> None:
        self._stop.set()
        for q in self._queryables:
            try:
                q.undeclare()
            except Exception:
                pass
        self._thread.join(1.0)

    def counts(self) -> dict:
        return {"answered": dict(self.answered), "refused": dict(self.refused)}


def _reply_err(query, text: str) -> None:
    try:
        query.reply_err(text)
    except Exception:
        pass
    try:
        query.drop()
    except Exception:
        pass
