"""Every key expression of the project, its payload bound and its zenoh QoS: the one place they are spelled.

All keys are under ``teleop/<experiment-id>/`` (P below):

    P/raw/command              master -> relay: commands (``--direct``: P/command)
    P/command                  relay -> slave: commands after the forward delay
    P/raw/state                slave -> relay: states
    P/state                    relay -> master: states after the backward delay
    P/raw/model, P/model       the same for the slave's environment model in a bilateral run (backward profile)
    P/direct/command           master's ``--also-direct`` probe (relay-vs-direct latency)
    P/operator/input           operator console -> master: a person's target samples (common/console/)
    P/telemetry/<role>         batched full-rate telemetry of master, slave and netem
    P/alive/<role>             liveliness token of each process (master, slave, netem, router)
    P/estop/engage/<station>   e-stop engaged by a station (the key's last segment: in secure mode the
                               router lets an identity put only on the keys that end in its own name)
    P/estop/release/<station>  e-stop released by a station
    P/arm/<station>            arming by a station
    P/netem/control            queryable of the relay: a live change of the delay profile
    P/netem/status             queryable of the relay: its active profiles and statistics

Payload bound (bytes, payload + attachment, checked before any decoding): :func:`payload_limit`.
A larger sample is dropped and counted by the receiving inbox; zenoh's ``low_pass_filter``
(:func:`low_pass_rules`, in every session's config) drops it even earlier, on ingress.

    control  (raw/command, command, raw/state, state, raw/model, model,
              direct/command, operator/input)                             CONTROL_BYTES   = 1 kB
    safety   (estop/**, arm/**)                                            SAFETY_BYTES    = 1 kB
    telemetry/<role>                                                       TELEMETRY_BYTES = 256 kB
    netem/control and netem/status queries                                 QUERY_BYTES     = 16 kB

QoS (:func:`qos`): control and safety keys are express, ``Priority.REAL_TIME``, congestion control
DROP (a late command is worth nothing, and a congested link must never block the 1 kHz loop);
telemetry is ``Priority.DATA_LOW``, batched (not express), DROP too: with BLOCK a viewer or recorder
that cannot keep up makes the router wait on it, and everything behind on the same ingress link (the
master's commands) waits too (``teleop bench qos_latency`` shows the commands' latency and losses
both ways). A slow consumer loses telemetry batches instead (its batch gaps are counted);
the processes' own ``--out`` spools keep every row regardless.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

ROLES = ("master", "slave", "netem", "router")

CONTROL_BYTES = 1024
SAFETY_BYTES = 1024
TELEMETRY_BYTES = 256 * 1024
QUERY_BYTES = 16 * 1024
#: zenoh's transport/link/rx/max_message_size on every session (the telemetry bound: nothing legitimate is larger)
MAX_MESSAGE_BYTES = TELEMETRY_BYTES

CONTROL_SUFFIXES = ("raw/command", "command", "raw/state", "state", "raw/model", "model", "direct/command",
                    "operator/input")
LATCH_KINDS = ("engage", "release", "arm")


def check_experiment_id(text: str) -> str:
    if not text or any(c in text for c in "/*$?#") or text.strip() != text:
        raise argparse.ArgumentTypeError(f"experiment id {text!r}: must be non-empty, without / * $ ? # or spaces")
    return text


def check_station(name: str) -> str:
    if not name or any(c in name for c in "/*$?# \t") or len(name) > 64:
        raise ValueError(f"station name {name!r}: 1-64 characters, without / * $ ? # or spaces")
    return name


def engage_prefix(prefix: str) -> str:
    """What every e-stop engage key under ``prefix`` starts with (the latch inboxes keep these apart)."""
    return f"{prefix}/estop/engage/"


@dataclass(frozen=True)
class Keys:
    experiment: str

    @property
    def prefix(self) -> str:
        return f"teleop/{self.experiment}"

    @property
    def raw_command(self) -> str:
        return f"{self.prefix}/raw/command"

    @property
    def command(self) -> str:
        return f"{self.prefix}/command"

    @property
    def raw_state(self) -> str:
        return f"{self.prefix}/raw/state"

    @property
    def state(self) -> str:
        return f"{self.prefix}/state"

    @property
    def raw_model(self) -> str:
        """The slave's environment model (bilateral runs), into the relay (backward profile)."""
        return f"{self.prefix}/raw/model"

    @property
    def model(self) -> str:
        return f"{self.prefix}/model"

    @property
    def direct_command(self) -> str:
        return f"{self.prefix}/direct/command"

    @property
    def operator_input(self) -> str:
        """The operator console's target samples, to the master (common/console/)."""
        return f"{self.prefix}/operator/input"

    def telemetry(self, role: str) -> str:
        return f"{self.prefix}/telemetry/{role}"

    @property
    def telemetry_all(self) -> str:
        return f"{self.prefix}/telemetry/*"

    def alive(self, role: str) -> str:
        return f"{self.prefix}/alive/{role}"

    @property
    def alive_all(self) -> str:
        return f"{self.prefix}/alive/*"

    def estop_engage(self, station: str) -> str:
        return f"{engage_prefix(self.prefix)}{check_station(station)}"

    def estop_release(self, station: str) -> str:
        return f"{self.prefix}/estop/release/{check_station(station)}"

    @property
    def estop_all(self) -> str:
        return f"{self.prefix}/estop/**"

    def arm(self, station: str) -> str:
        return f"{self.prefix}/arm/{check_station(station)}"

    @property
    def arm_all(self) -> str:
        return f"{self.prefix}/arm/*"

    def latch(self, kind: str, station: str) -> str:
        """Where an e-stop engage / release or an arm from ``station`` is put (slave/latch.py)."""
        if kind == "engage":
            return self.estop_engage(station)
        if kind == "release":
            return self.estop_release(station)
        if kind == "arm":
            return self.arm(station)
        raise ValueError(f"latch kind {kind!r}: one of {', '.join(LATCH_KINDS)}")

    @property
    def latch_all(self) -> tuple[str, str]:
        """The two subscriptions that receive every latch message of this experiment."""
        return f"{self.prefix}/estop/*/*", self.arm_all

    def parse_latch(self, key: str) -> tuple[str, str] | None:
        """(kind, station) of a latch key of this experiment, or None."""
        rest = self.suffix(key)
        if rest is None:
            return None
        parts = rest.split("/")
        if len(parts) == 3 and parts[0] == "estop" and parts[1] in ("engage", "release") and parts[2]:
            return parts[1], parts[2]
        if len(parts) == 2 and parts[0] == "arm" and parts[1]:
            return "arm", parts[1]
        return None

    @property
    def netem_control(self) -> str:
        return f"{self.prefix}/netem/control"

    @property
    def netem_status(self) -> str:
        return f"{self.prefix}/netem/status"

    def suffix(self, key: str) -> str | None:
        """The part of ``key`` after ``teleop/<experiment>/``, or None if it is not under this experiment."""
        head = self.prefix + "/"
        return key[len(head):] if key.startswith(head) else None


def key_class(suffix: str) -> str:
    """control | safety | telemetry | query | alive | other, from the key's part after teleop/<id>/."""
    if suffix in CONTROL_SUFFIXES:
        return "control"
    if suffix.startswith("estop/") or suffix.startswith("arm/"):
        return "safety"
    if suffix.startswith("telemetry/"):
        return "telemetry"
    if suffix in ("netem/control", "netem/status"):
        return "query"
    if suffix.startswith("alive/"):
        return "alive"
    return "other"


_LIMITS = {"control": CONTROL_BYTES, "safety": SAFETY_BYTES, "telemetry": TELEMETRY_BYTES, "query": QUERY_BYTES,
           "alive": 0, "other": MAX_MESSAGE_BYTES}


def payload_limit(key: str) -> int:
    """The largest payload (bytes) a sample on ``key`` may carry (``teleop/<id>/...``; other keys: the session's
    maximum message size)."""
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != "teleop":
        return MAX_MESSAGE_BYTES
    return _LIMITS[key_class(parts[2])]


def low_pass_rules() -> list[dict]:
    """zenoh ``low_pass_filter`` items (both flows, every experiment id): payload bounds enforced by zenoh itself."""
    ctl = [f"teleop/*/{s}" for s in CONTROL_SUFFIXES]
    return [
        {"id": "teleop-control", "messages": ["put", "delete"], "key_exprs": ctl, "size_limit": CONTROL_BYTES},
        {"id": "teleop-safety", "messages": ["put", "delete"],
         "key_exprs": ["teleop/*/estop/**", "teleop/*/arm/**"], "size_limit": SAFETY_BYTES},
        {"id": "teleop-telemetry", "messages": ["put", "delete"], "key_exprs": ["teleop/*/telemetry/**"],
         "size_limit": TELEMETRY_BYTES},
        {"id": "teleop-netem", "messages": ["query", "reply"], "key_exprs": ["teleop/*/netem/**"],
         "size_limit": QUERY_BYTES},
    ]


@dataclass(frozen=True)
class QoS:
    priority: str  # zenoh.Priority member name
    congestion: str  # zenoh.CongestionControl member name
    express: bool


QOS = {"control": QoS("REAL_TIME", "DROP", True), "safety": QoS("REAL_TIME", "DROP", True),
       "telemetry": QoS("DATA_LOW", "DROP", False), "query": QoS("DATA", "BLOCK", False),
       "alive": QoS("DATA", "BLOCK", False), "other": QoS("DATA", "DROP", False)}


def qos(key: str) -> QoS:
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != "teleop":
        return QOS["other"]
    return QOS[key_class(parts[2])]


#: per-transport rate bound (Hz) of each of the relay's two queryables: zenoh ``downsampling`` drops a query that
#: comes sooner than 1/QUERY_RATE_HZ after the previous one on the same key passed, on a session's ingress, per
#: transport: in the router per connected client (i.e. per identity), in a peer per connected peer. Not in client
#: mode, where the one transport to the router carries everyone's queries (common.transport.config).
QUERY_RATE_HZ = 20.0


def downsampling_rules() -> list[dict]:
    return [{"id": "teleop-netem-queries", "flows": ["ingress"], "messages": ["query"],
             "rules": [{"key_expr": "teleop/*/netem/control", "freq": QUERY_RATE_HZ},
                       {"key_expr": "teleop/*/netem/status", "freq": QUERY_RATE_HZ}]}]
