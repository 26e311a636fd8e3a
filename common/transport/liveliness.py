"""Liveliness: which roles hold a token under teleop/<id>/alive/* (:class:`PeerWatch`, fed by zenoh).

A loop asks whether all its peers are alive every tick; it reads an :class:`AliveFlag` (``watch.flag(roles)``):
``flag.value`` is ``all(alive(r) for r in roles)``, recomputed by the watch whenever a role's state changes
(zenoh's liveliness callback, the re-check's query), so that the tick reads one attribute instead of asking.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

from common.transport.keys import Keys


class AliveFlag:
    """``value``: every one of ``roles`` holds a token (set by its :class:`PeerWatch`; read by the loop)."""

    __slots__ = ("roles", "value")

    def __init__(self, roles: tuple[str, ...], value: bool):
        self.roles = roles
        self.value = value


class PeerWatch:
    """Tracks which roles hold a liveliness token under teleop/<id>/alive/*.

    ``alive(role)``: current state; ``events``: deque of (monotonic s, role, alive) for the loop;
    ``flag(roles)``: an :class:`AliveFlag` kept up to date.
    """

    def __init__(self, keys: Keys):
        self.keys = keys
        self._alive: dict[str, bool] = {}
        self.changed_at: dict[str, float] = {}
        self.events: deque = deque()
        self._flags: list[AliveFlag] = []
        self._lock = threading.Lock()

    def _set(self, role: str, alive: bool, t: float) -> None:
        """Under the lock: ``role`` is now ``alive``; every flag that names it recomputed."""
        self._alive[role] = alive
        self.changed_at[role] = t
        for f in self._flags:
            if role in f.roles:
                f.value = self.all_alive(f.roles)

    def on_sample(self, sample) -> None:
        import zenoh

        role = str(sample.key_expr).rsplit("/", 1)[-1]
        alive = sample.kind == zenoh.SampleKind.PUT
        t = time.perf_counter()
        with self._lock:
            self._set(role, alive, t)
        self.events.append((t, role, alive))

    def flag(self, roles) -> AliveFlag:
        """A flag of ``roles`` (all alive), from now on updated with every change."""
        with self._lock:
            f = AliveFlag(tuple(roles), False)
            f.value = self.all_alive(f.roles)
            self._flags.append(f)
        return f

    def alive(self, role: str) -> bool:
        return self._alive.get(role, False)

    def all_alive(self, roles) -> bool:
        return all(self._alive.get(r, False) for r in roles)

    def missing(self) -> bool:
        """Some role seen before holds no token now."""
        return not all(self._alive.values())

    def on_present(self, roles, asked_at: float) -> None:
        """Tokens a liveliness query (sent at ``asked_at``) found: a role marked gone is back, unless an event
        newer than the query says otherwise."""
        t = time.perf_counter()
        for role in roles:
            with self._lock:
                if self._alive.get(role, True) or self.changed_at.get(role, -math.inf) >= asked_at:
                    continue
                self._set(role, True, t)
            self.events.append((t, role, True))
