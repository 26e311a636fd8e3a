"""A process's zenoh sessions (:class:`Endpoint`): publishers with the keys' QoS, bounded inboxes, liveliness,
and a clean close (a declared callback subscriber on an open session keeps a process from exiting).

Telemetry gets a session of its own when the process is a client of a router (``telemetry_publisher``):

    commands, states, models, latch, liveliness   session 1   link 1 to the router
    telemetry (bulk, DATA_LOW, batched)           session 2   link 2 to the router

Priorities order what waits in one link's transmit queues, but once a large telemetry batch is being
written to the socket, or the router holds up that link's ingress forwarding it to a slow subscriber
(congestion control DROP waits up to wait_before_drop per message), a command behind it on the same TCP
link waits too. A client session opens exactly one link, so the commands get their own session
(benchmarks/qos_latency.py measures the difference: docs/security.md). A peer session's links depend on
its listen/connect endpoints and on gossip, so in peer mode telemetry stays on the one session.

No session is ever opened before a fork: processes are started with ``subprocess``.
"""

from __future__ import annotations

import json
import threading
import time

from common.transport.inbox import ChannelInbox, Inbox, KeyedInbox
from common.transport.keys import Keys, payload_limit, qos
from common.transport.liveliness import PeerWatch
from common.rtloop import helper_thread_priority  # at module level: no import in a running thread

#: samples a ChannelInbox holds before its ring drops the oldest (1 s of a 1 kHz stream)
CHANNEL_CAPACITY = 1024


class Publisher:
    """A zenoh publisher whose ``put`` never raises: a failed put is counted (``failed``, ``last_error``)."""

    __slots__ = ("_pub", "key", "puts", "failed", "last_error")

    def __init__(self, pub, key: str):
        self._pub = pub
        self.key = key
        self.puts = 0
        self.failed = 0
        self.last_error: str | None = None

    def put(self, data) -> None:
        try:
            self._pub.put(data)
            self.puts += 1
        except Exception as e:
            self.failed += 1
            self.last_error = repr(e)[:200]

    @property
    def matching_status(self):
        return self._pub.matching_status

    def undeclare(self) -> None:
        self._pub.undeclare()

    def counts(self) -> dict:
        return {"puts": self.puts, "failed": self.failed, "last_error": self.last_error}


class Endpoint:
    """One zenoh session of one role, with everything declared through it; ``close()`` undoes it all."""

    def __init__(self, role: str, keys: Keys, config, watch: bool = True):
        import zenoh

        self.role = role
        self.keys = keys
        self.session = zenoh.open(config)
        self._config = config
        self._bulk = None  # the telemetry session (client mode), opened by the first telemetry_publisher
        self._bulk_declared: list = []
        self._declared: list = []
        self._publishers: list[Publisher] = []
        self._inboxes: dict[str, object] = {}
        self.watch = PeerWatch(keys) if watch else None
        self._token = self.session.liveliness().declare_token(keys.alive(role))
        self._recheck_stop = threading.Event()
        self._recheck = None
        if self.watch is not None:
            self._declared.append(self.session.liveliness().declare_subscriber(
                keys.alive_all, self.watch.on_sample, history=True))
            self._recheck = threading.Thread(target=self._recheck_liveliness, name=f"{role}-liveliness", daemon=True)
            self._recheck.start()
        self._closed = False

    def _recheck_liveliness(self, period_s: float = 0.5) -> None:
        """While a peer is marked gone, ask the router every ``period_s`` which tokens exist.

        A token that comes back after its owner was frozen past the lease is announced by one event, which a
        subscriber can miss (the master would then wait forever for a relay that is there); the query finds
        it. Off the loop's path: this thread only updates the PeerWatch."""
        helper_thread_priority()  # it takes the GIL beside the loop, while a peer is gone (common/rtloop.py)
        watch, key = self.watch, self.keys.alive_all
        while not self._recheck_stop.wait(period_s):
            if not watch.missing():
                continue
            asked = time.perf_counter()
            try:
                replies = self.session.liveliness().get(key, timeout=period_s)
                roles = [str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None]
            except Exception:
                continue
            watch.on_present(roles, asked)

    def publisher(self, key: str, express: bool | None = None, priority: str | None = None,
                  congestion: str | None = None) -> Publisher:
        """A publisher with the QoS of its key (common.transport.keys.qos); any of the three can be overridden
        (the relay republishes commands and states not express: see netem.scheduler)."""
        import zenoh

        q = qos(key)
        pub = self.session.declare_publisher(
            key, congestion_control=getattr(zenoh.CongestionControl, congestion or q.congestion),
            priority=getattr(zenoh.Priority, priority or q.priority),
            express=q.express if express is None else express)
        self._declared.append(pub)
        wrapped = Publisher(pub, key)
        self._publishers.append(wrapped)
        return wrapped

    def telemetry_publisher(self, key: str) -> Publisher:
        """A publisher of bulk data (telemetry) with its key's QoS, on a session of its own in client mode."""
        import zenoh

        session, declared = self.session, self._declared
        if self.separate_telemetry:
            if self._bulk is None:
                self._bulk = zenoh.open(self._config)
            session, declared = self._bulk, self._bulk_declared
        q = qos(key)
        pub = session.declare_publisher(key, congestion_control=getattr(zenoh.CongestionControl, q.congestion),
                                        priority=getattr(zenoh.Priority, q.priority), express=q.express)
        declared.append(pub)
        wrapped = Publisher(pub, key)
        self._publishers.append(wrapped)
        return wrapped

    @property
    def separate_telemetry(self) -> bool:
        """Telemetry on its own session: the config is a client's (one link to its router)."""
        try:
            return json.loads(self._config.get_json("mode")) == "client"
        except Exception:
            return False

    def subscribe(self, key: str, inbox: Inbox):
        if inbox.max_payload is None:
            inbox.max_payload = payload_limit(key)
        sub = self.session.declare_subscriber(key, inbox.push)
        self._declared.append(sub)
        self._inboxes[key] = inbox
        return sub

    def ring_subscriber(self, key: str, capacity: int = CHANNEL_CAPACITY):
        """A subscriber on a zenoh ring channel of at most ``capacity`` samples (its ``try_recv`` polls it; when
        full the ring drops the oldest)."""
        import zenoh

        sub = self.session.declare_subscriber(key, zenoh.handlers.RingChannel(min(capacity, CHANNEL_CAPACITY)))
        self._declared.append(sub)
        return sub

    def channel_inbox(self, key: str, capacity: int = CHANNEL_CAPACITY, max_payload: int | None = None) -> ChannelInbox:
        sub = self.ring_subscriber(key, capacity)
        inbox = ChannelInbox(sub, payload_limit(key) if max_payload is None else max_payload)
        self._inboxes[key] = inbox
        return inbox

    def keyed_inbox(self, keys: tuple[str, ...], capacity: int, keep: str | None = None) -> KeyedInbox:
        """One inbox fed by a subscriber on each of ``keys`` (their payload bound: the largest of the keys'); the
        samples whose key holds ``keep`` are never pushed out by the others (KeyedInbox)."""
        inbox = KeyedInbox(max(payload_limit(k) for k in keys), capacity, keep)
        for key in keys:
            self._declared.append(self.session.declare_subscriber(key, inbox.push))
        self._inboxes[", ".join(keys)] = inbox
        return inbox

    def subscribe_callback(self, key: str, callback):
        sub = self.session.declare_subscriber(key, callback)
        self._declared.append(sub)
        return sub

    def counts(self) -> dict:
        """Per key: the inboxes' received / oversize, the publishers' puts / failed."""
        return {"inboxes": {k: i.counts() for k, i in self._inboxes.items()},
                "publishers": {p.key: p.counts() for p in self._publishers}}

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._recheck_stop.set()
        if self._recheck is not None:
            self._recheck.join(2.0)
        for obj in reversed(self._declared):
            try:
                obj.undeclare()
            except Exception:
                pass
        try:
            self._token.undeclare()
        except Exception:
            pass
        for session, declared in ((self._bulk, self._bulk_declared), (self.session, [])):
            for obj in reversed(declared):
                try:
                    obj.undeclare()
                except Exception:
                    pass
            try:
                if session is not None:
                    session.close()
            except Exception:
                pass

    def __enter__(self) -> "Endpoint":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class StopFlag:
    """Set by SIGINT/SIGTERM (installed in the main thread); the loop polls it once per tick."""

    def __init__(self):
        self.set = False

    def install(self) -> "StopFlag":
        import signal

        def handler(signum, frame):
            self.set = True

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
        return self

    def __call__(self) -> bool:
        return self.set
