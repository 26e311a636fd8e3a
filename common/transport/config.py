"""zenoh.Config of every session the project opens: safe defaults underneath, the user's file, then the flags.

Order of precedence (highest first):

    1. the command line: --mode, --listen, --connect, --multicast, --tls-*, --mtls, --user/--password-file
    2. what the --zenoh-config FILE sets explicitly
    3. the project's defaults (:data:`DEFAULTS`), which a file that does not mention them cannot drop:
         listen/endpoints                  tcp/127.0.0.1:7447 (router) or tcp/127.0.0.1:0: loopback only
         scouting/multicast/enabled        false (explicit endpoints only)
         transport/shared_memory/enabled   false: a local peer's shared-memory segments would be mapped into
                                           this process for every large sample (memory grew ~20 MB per 4 s
                                           flood of >= 3 kB samples, even for puts the ACL denied)
         transport/link/rx/max_message_size  MAX_MESSAGE_BYTES (256 kB; zenoh's default is 1 GiB)
         transport/link/tx/queue/size/real_time  16 batches (zenoh's default 2): commands and states are
                                           express and DROP (common.transport.keys.qos)
         .../congestion_control/drop/wait_before_drop (and _fragments)  100 us (1000 us): how long a DROP
                                           sample may hold up its link before it is dropped
         low_pass_filter                   the per-key payload bounds of common.transport.keys
         downsampling                      the rate bound of the relay's queries, per transport (router and
                                           peer mode; none in client mode)
    4. zenoh's own defaults

"The file sets it" means: its value differs from zenoh's default, or (for a value that equals zenoh's
default, e.g. ``shared_memory: {enabled: true}``) the file's text names the setting's last component.

After the config is built, :func:`exposure` lists the listen endpoints that are neither loopback nor
TLS (tls/, quic/); :func:`make_config` prints one warning per process for them (and for multicast
scouting): anyone who can reach such an address can publish commands.
"""

from __future__ import annotations

import ipaddress
import json
import sys
from pathlib import Path

from common.transport.keys import MAX_MESSAGE_BYTES, downsampling_rules, low_pass_rules

SECURE_PROTOCOLS = ("tls", "quic")
#: batches of the REAL_TIME transmit queue (zenoh's default 2, at most 16): an express sample takes a batch of
#: its own, so with congestion control DROP a transmit thread held off for 2 ms dropped commands; 16 rides out
#: ~16 ms at 1 kHz (memory: at most 16 x batch_size per link, allocated lazily)
REAL_TIME_QUEUE_BATCHES = 16
#: congestion control DROP waits this long for a free batch before dropping (zenoh: 1000 us, and 50 000 us for a
#: fragmented message). A router forwarding telemetry to a slow viewer waits that long per message on the way,
#: holding up what follows on the same ingress link (the master's commands): with zenoh's values a viewer
#: consuming 50 messages/s under a 200 Hz telemetry burst delays commands by tens of milliseconds at the 99th
#: percentile; with these, by less than one (``teleop bench qos_latency``, docs/security.md)
DROP_WAIT_US = 100
DROP_WAIT_FRAGMENTS_US = 1000
_warned: set[str] = set()


def _defaults(mode: str) -> dict:
    return {
        "listen/endpoints": ["tcp/127.0.0.1:7447" if mode == "router" else "tcp/127.0.0.1:0"],
        "scouting/multicast/enabled": False,
        "transport/shared_memory/enabled": False,
        "transport/link/rx/max_message_size": MAX_MESSAGE_BYTES,
        "transport/link/tx/queue/size/real_time": REAL_TIME_QUEUE_BATCHES,
        "transport/link/tx/queue/congestion_control/drop/wait_before_drop": DROP_WAIT_US,
        "transport/link/tx/queue/congestion_control/drop/max_wait_before_drop_fragments": DROP_WAIT_FRAGMENTS_US,
        "low_pass_filter": low_pass_rules(),
        # per transport: in client mode the one link to the router carries every identity's queries
        "downsampling": downsampling_rules() if mode != "client" else [],
    }


DEFAULTS = tuple(_defaults("peer"))


def _get(conf, key: str):
    try:
        return json.loads(conf.get_json(key))
    except Exception:
        return None


#: a default whose zenoh value a file may set explicitly (so that it cannot be told from "not set" by value):
#: the file owns it if its text names this word
_MARKERS = {"transport/shared_memory/enabled": "shared_memory", "transport/link/rx/max_message_size": "max_message_size",
            "transport/link/tx/queue/size/real_time": "real_time",
            "transport/link/tx/queue/congestion_control/drop/wait_before_drop": "wait_before_drop",
            "transport/link/tx/queue/congestion_control/drop/max_wait_before_drop_fragments": "wait_before_drop",
            "low_pass_filter": "low_pass_filter", "downsampling": "downsampling"}


def explicit_keys(conf, text: str) -> set[str]:
    """The keys of :data:`DEFAULTS` that a config loaded from a file (``conf``, its ``text``) sets."""
    import zenoh

    fresh = zenoh.Config()
    return {key for key in DEFAULTS
            if _get(conf, key) != _get(fresh, key) or (key in _MARKERS and _MARKERS[key] in text)}


def make_config(mode: str | None = "peer", listen: list[str] | None = None, connect: list[str] | None = None,
                config_file: Path | None = None, multicast: bool = False, *, tls_ca: Path | None = None,
                tls_cert: Path | None = None, tls_key: Path | None = None, mtls: bool = False,
                user: str | None = None, password: str | None = None, default_mode: str = "peer",
                warn: bool = True):
    """A zenoh.Config (see the module docstring for what wins). The keyword-only security options (all off
    by default) set transport/link/tls (``tls_ca`` -> root_ca_certificate; ``tls_cert``/``tls_key`` ->
    listen_certificate / listen_private_key, and with ``mtls`` also connect_certificate /
    connect_private_key and enable_mtls) and transport/auth/usrpwd (user, password); docs/security.md."""
    import zenoh

    if config_file:
        text = Path(config_file).read_text()
        conf = zenoh.Config.from_file(str(config_file))
        explicit = explicit_keys(conf, text)
        file_mode = _get(conf, "mode")
    else:
        conf, explicit, file_mode = zenoh.Config(), set(), None
    mode = mode or file_mode or default_mode
    conf.insert_json5("mode", json.dumps(mode))
    for key, value in _defaults(mode).items():
        if key not in explicit:
            conf.insert_json5(key, json.dumps(value))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if multicast:
        conf.insert_json5("scouting/multicast/enabled", "true")
    _insert_security(conf, tls_ca, tls_cert, tls_key, mtls, user, password)
    if warn:
        warn_exposure(conf)
    return conf


def listen_endpoints(conf) -> list[str]:
    """The endpoints this config listens on (zenoh's per-mode form resolved)."""
    eps = _get(conf, "listen/endpoints")
    if isinstance(eps, dict):
        eps = eps.get(_get(conf, "mode") or "peer") or []
    return [e if isinstance(e, str) else json.dumps(e) for e in (eps or [])]


def is_loopback_endpoint(endpoint: str) -> bool:
    proto, _, addr = endpoint.partition("/")
    if proto in ("unixsock-stream", "unixpipe", "vsock"):
        return True
    host = addr.split("#", 1)[0].split("?", 1)[0].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to any interface


def exposure(conf) -> list[str]:
    """Listen endpoints that are reachable beyond this host without TLS."""
    return [e for e in listen_endpoints(conf)
            if e.partition("/")[0] not in SECURE_PROTOCOLS and not is_loopback_endpoint(e)]


def warn_exposure(conf, stream=None) -> list[str]:
    plain = exposure(conf)
    msgs = []
    if plain:
        msgs.append(f"teleop: WARNING: listening on {', '.join(plain)} without TLS: anyone who can reach "
                    f"{'these addresses' if len(plain) > 1 else 'this address'} can publish commands and read "
                    f"everything (use tls/ endpoints with --tls-ca/--tls-cert/--tls-key, and --mtls and the router's "
                    f"--acl; docs/security.md), or listen on 127.0.0.1")
    if _get(conf, "scouting/multicast/enabled"):
        msgs.append("teleop: WARNING: zenoh multicast scouting is on: this process announces itself to, and connects "
                    "to, anything that answers on the local network")
    for m in msgs:
        if m not in _warned:
            _warned.add(m)
            print(m, file=stream or sys.stderr, flush=True)
    return msgs


def check_security(tls_ca=None, tls_cert=None, tls_key=None, mtls=False, user=None, password=None) -> None:
    """ValueError if the security options do not go together (or a file is missing)."""
    if (tls_cert is None) != (tls_key is None):
        raise ValueError("--tls-cert and --tls-key go together")
    if mtls and (tls_ca is None or tls_cert is None):
        raise ValueError("--mtls needs --tls-ca, --tls-cert and --tls-key")
    if (user is None) != (password is None):
        raise ValueError("--user and --password-file go together")
    for f in (tls_ca, tls_cert, tls_key):
        if f is not None and not Path(f).is_file():
            raise ValueError(f"{f}: no such file")


def _insert_security(conf, tls_ca, tls_cert, tls_key, mtls, user, password) -> None:
    check_security(tls_ca, tls_cert, tls_key, mtls, user, password)
    tls = "transport/link/tls/"
    if tls_ca is not None:
        conf.insert_json5(tls + "root_ca_certificate", json.dumps(str(Path(tls_ca).resolve())))
    if tls_cert is not None:
        cert, key = json.dumps(str(Path(tls_cert).resolve())), json.dumps(str(Path(tls_key).resolve()))
        conf.insert_json5(tls + "listen_certificate", cert)
        conf.insert_json5(tls + "listen_private_key", key)
        if mtls:
            conf.insert_json5(tls + "connect_certificate", cert)
            conf.insert_json5(tls + "connect_private_key", key)
    if mtls:
        conf.insert_json5(tls + "enable_mtls", "true")
    if user is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))


def read_password(path: Path, user: str | None) -> str:
    """The password in ``path``: the ``user:password`` line of ``user`` (a dictionary file), else its only line."""
    lines = [ln.strip() for ln in Path(path).read_text().splitlines() if ln.strip()]
    for ln in lines:
        if user is not None and ln.startswith(f"{user}:"):
            return ln[len(user) + 1:]
    if len(lines) == 1:
        return lines[0]
    raise ValueError(f"{path}: no password for user {user!r}")
