"""An experiment file: one TOML with the scenario tables and a ``[network]`` table (where each process runs).

    name = "three-hosts"                     # scenario keys and tables, as in any scenario file
    [reference] ...
    [delay.forward] ...

    [network]
    experiment = "three-hosts"               # keys under teleop/<experiment>/ (default: the file's stem)
    mode = "client"                          # "client": every process is a client of one router
                                             # "peer": explicit listen/connect per role, no router
    router_endpoint = "tls/10.77.0.1:7447"   # client mode: where the clients connect (default of each
                                             # role's connect) and whose protocol and port the router listens on
    multicast = false                        # zenoh multicast scouting (off: explicit endpoints only)
    out = "runs/three-hosts"                 # each process's --out directory (on its own host)
    plaintext = false                        # true: accept tcp/udp/ws endpoints beyond loopback (no TLS)

    [network.tls]                            # needed by tls/ and quic/ endpoints (paths on each host):
    ca = "certs/ca.pem"                      #   --tls-ca of every role (default certs/ca.pem)
    cert = "certs/{role}.pem"                #   --tls-cert, {role} = router, netem, slave, master
    key = "certs/{role}.key"                 #   --tls-key
    mtls = true                              #   --mtls: every client presents its certificate (default true)
    acl = true                               #   the router's --acl by certificate common name (needs mtls;
                                             #   default true): only the master commands, ...

    [network.router]                         # per role (router, netem, slave, master), both optional:
    listen = ["tls/0.0.0.0:7447"]            #   default router: <router_endpoint's proto>/0.0.0.0:<its port>
                                             #   (127.0.0.1 if router_endpoint is a loopback address)
    [network.slave]
    connect = ["tls/10.77.1.1:7447"]         #   default client: [router_endpoint]

Secure by default beyond loopback: an endpoint on a non-loopback address (or a host name) must be tls/
or quic/, with a [network.tls] table, unless ``plaintext = true`` says that an unencrypted,
unauthenticated link (anyone on the network can command the slave) is what is wanted. Loopback
endpoints (127.0.0.0/8, ::1, localhost) may stay plain TCP. Without [network.tls], mode "client" runs the
authenticated default mode (user/password from the per-user store: the same store on every host, and the
router's ACL) and mode "peer" runs with ``--open`` (no authentication; each process warns at start).

The scenario loader (common.params.from_dict) refuses unknown top-level tables, so
:func:`split_network` takes ``[network]`` off before the rest goes to it. Everything is validated on
load; a bad key or value raises :class:`common.params.ScenarioError` naming it
(``network.slave.conect: unknown key (known in network.slave: connect, listen)``).

:func:`scenario_text` gives the scenario part alone as TOML (the file's own lines, comments kept,
the ``[network]`` tables removed), which ``teleop master|slave|netem`` accept as their scenario.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping

from common.params import Scenario, from_dict
from common.params.schema import ScenarioError

NETWORK_ROLES = ("router", "netem", "slave", "master")
NETWORK_KEYS = ("experiment", "mode", "router_endpoint", "multicast", "out", "plaintext", "tls") + NETWORK_ROLES
ROLE_KEYS = ("connect", "listen")
TLS_KEYS = ("ca", "cert", "key", "mtls", "acl")
SECURE_PROTOCOLS = ("tls", "quic")
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
_ENDPOINT = re.compile(r"^(?P<proto>[a-z-]+)/(?P<addr>[^#]+?)(#.*)?$")


@dataclass(frozen=True)
class RoleNetwork:
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()


@dataclass(frozen=True)
class TlsConfig:
    ca: str = "certs/ca.pem"
    cert: str = "certs/{role}.pem"
    key: str = "certs/{role}.key"
    mtls: bool = True
    acl: bool = True

    def flags(self, role: str) -> list[str]:
        out = ["--tls-ca", self.ca, "--tls-cert", self.cert.format(role=role), "--tls-key", self.key.format(role=role)]
        if self.mtls:
            out.append("--mtls")
        if self.acl and role == "router":
            out.append("--acl")
        return out


@dataclass(frozen=True)
class NetworkConfig:
    experiment: str
    mode: Literal["client", "peer"] = "client"
    router_endpoint: str | None = None
    multicast: bool = False
    out: str | None = None
    roles: Mapping[str, RoleNetwork] = field(default_factory=dict)
    tls: TlsConfig | None = None
    plaintext: bool = False

    def active_roles(self) -> tuple[str, ...]:
        """The roles this network runs (client mode: router, netem, slave, master)."""
        return NETWORK_ROLES if self.mode == "client" else tuple(r for r in NETWORK_ROLES if r != "router")

    def flags(self, role: str) -> list[str]:
        """The zenoh flags of one role (``--experiment ID [--mode M] [--listen E]... [--connect E]...``)."""
        if role not in self.active_roles():
            raise ScenarioError(f"network: no role {role!r} in mode {self.mode!r}")
        r = self.roles[role]
        out = ["--experiment", self.experiment]
        if role != "router":
            out += ["--mode", self.mode]
        for e in r.listen:
            out += ["--listen", e]
        for e in r.connect:
            out += ["--connect", e]
        if self.multicast:
            out.append("--multicast")
        return out + self.security_flags(role)

    def security_flags(self, role: str) -> list[str]:
        """The --tls-* (and the router's --acl) flags of a role: also what its health check needs. Without a
        [network.tls] table: none in mode "client" (the authenticated default mode: user/password of the per-user
        store, the router's ACL), ``--open`` in mode "peer" (a peer mesh has no router to enforce an ACL: it runs
        unauthenticated, and every process says so at start)."""
        if self.tls is not None:
            return self.tls.flags(role)
        return ["--open"] if self.mode == "peer" else []

    def to_dict(self) -> dict[str, Any]:
        return {"experiment": self.experiment, "mode": self.mode, "router_endpoint": self.router_endpoint,
                "multicast": self.multicast, "out": self.out, "plaintext": self.plaintext,
                "tls": None if self.tls is None else dataclasses.asdict(self.tls),
                **{role: {"listen": list(r.listen), "connect": list(r.connect)} for role, r in self.roles.items()}}


@dataclass(frozen=True)
class Experiment:
    scenario: Scenario
    network: NetworkConfig | None
    path: Path | None = None

    def argv(self, role: str, scenario_arg: str) -> list[str]:
        """The command line of ``role`` on its host; ``scenario_arg`` is where that host finds the scenario
        part (:func:`scenario_text` written to a file)."""
        from common.deploy import command

        if self.network is None:
            raise ScenarioError(f"{self.path or 'experiment'}: no [network] table")
        return command(role, scenario_arg, self.network.flags(role), self.network.out)

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario.to_dict(),
                "network": None if self.network is None else self.network.to_dict()}


def check_endpoint(text: Any, where: str) -> str:
    if not isinstance(text, str):
        raise ScenarioError(f"{where}: must be a string like 'tcp/10.0.0.1:7447', got {text!r}")
    m = _ENDPOINT.match(text)
    if not m or m.group("proto") not in PROTOCOLS:
        raise ScenarioError(f"{where}: {text!r} is not a zenoh endpoint PROTO/ADDRESS (PROTO one of "
                            f"{', '.join(PROTOCOLS)}), e.g. 'tcp/10.0.0.1:7447'")
    if m.group("proto") in ("tcp", "udp", "tls", "quic", "ws"):
        host, sep, port = m.group("addr").rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ScenarioError(f"{where}: {text!r} needs HOST:PORT with a port in 0..65535")
    return text


def _endpoints(value: Any, where: str) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list):
        raise ScenarioError(f"{where}: must be a list of endpoints, got {value!r}")
    return tuple(check_endpoint(v, f"{where}[{i}]") for i, v in enumerate(value))


def _port(endpoint: str) -> str:
    return endpoint.rsplit(":", 1)[1]


def _proto(endpoint: str) -> str:
    return endpoint.split("/", 1)[0]


def _loopback(endpoint: str) -> bool:
    proto, _, addr = endpoint.partition("/")
    if proto == "unixsock-stream":
        return True
    host = addr.split("#", 1)[0].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse_tls(table: Any) -> TlsConfig:
    if not isinstance(table, Mapping):
        raise ScenarioError(f"network.tls: must be a table, got {table!r}")
    bad = sorted(set(table) - set(TLS_KEYS))
    if bad:
        raise ScenarioError(f"network.tls.{bad[0]}: unknown key (known in network.tls: {', '.join(TLS_KEYS)})")
    for k in ("ca", "cert", "key"):
        v = table.get(k, getattr(TlsConfig, k))
        if not isinstance(v, str) or not v:
            raise ScenarioError(f"network.tls.{k}: must be a non-empty path, got {v!r}")
    for k in ("mtls", "acl"):
        if not isinstance(table.get(k, True), bool):
            raise ScenarioError(f"network.tls.{k}: must be true or false, got {table[k]!r}")
    tls = TlsConfig(**{k: table[k] for k in TLS_KEYS if k in table})
    if tls.acl and not tls.mtls:
        raise ScenarioError("network.tls.acl: the router's ACL matches identities by certificate: it needs mtls = true")
    return tls


def parse_network(table: Any, default_experiment: str = "default") -> NetworkConfig:
    from common.transport.keys import check_experiment_id

    if not isinstance(table, Mapping):
        raise ScenarioError(f"network: must be a table, got {table!r}")
    unknown = sorted(set(table) - set(NETWORK_KEYS))
    if unknown:
        raise ScenarioError(f"network.{unknown[0]}: unknown key (known in network: {', '.join(NETWORK_KEYS)})")
    exp = table.get("experiment", default_experiment)
    try:
        exp = check_experiment_id(exp) if isinstance(exp, str) else check_experiment_id("")
    except Exception:
        raise ScenarioError(f"network.experiment: {exp!r} must be a non-empty string without / * $ ? # "
                            "or spaces") from None
    plaintext = table.get("plaintext", False)
    if not isinstance(plaintext, bool):
        raise ScenarioError(f"network.plaintext: must be true or false, got {plaintext!r}")
    tls = parse_tls(table["tls"]) if "tls" in table else None
    mode = table.get("mode", "client")
    if mode not in ("client", "peer"):
        raise ScenarioError(f"network.mode: must be one of 'client', 'peer', got {mode!r}")
    multicast = table.get("multicast", False)
    if not isinstance(multicast, bool):
        raise ScenarioError(f"network.multicast: must be true or false, got {multicast!r}")
    out = table.get("out")
    if out is not None and (not isinstance(out, str) or not out):
        raise ScenarioError(f"network.out: must be a non-empty string (a directory), got {out!r}")
    router = table.get("router_endpoint")
    if router is not None:
        router = check_endpoint(router, "network.router_endpoint")
    if mode == "client" and router is None:
        raise ScenarioError("network.router_endpoint: required in mode 'client' (e.g. 'tcp/10.0.0.1:7447')")
    if mode == "peer" and "router" in table:
        raise ScenarioError("network.router: there is no router in mode 'peer' (use mode = 'client')")
    roles = {}
    for role in (NETWORK_ROLES if mode == "client" else NETWORK_ROLES[1:]):
        sub = table.get(role, {})
        where = f"network.{role}"
        if not isinstance(sub, Mapping):
            raise ScenarioError(f"{where}: must be a table, got {sub!r}")
        bad = sorted(set(sub) - set(ROLE_KEYS))
        if bad:
            raise ScenarioError(f"{where}.{bad[0]}: unknown key (known in {where}: {', '.join(ROLE_KEYS)})")
        listen = _endpoints(sub.get("listen", []), f"{where}.listen")
        connect = _endpoints(sub.get("connect", []), f"{where}.connect")
        if mode == "client":
            if role == "router":
                host = "127.0.0.1" if _loopback(router) else "0.0.0.0"
                listen = listen or (f"{_proto(router)}/{host}:{_port(router)}",)
                if connect:
                    raise ScenarioError(f"{where}.connect: the router only listens in mode 'client'")
            else:
                connect = connect or (router,)
        elif not listen and not connect:
            raise ScenarioError(f"{where}: mode 'peer' needs listen or connect endpoints for every role")
        roles[role] = RoleNetwork(listen, connect)
    _check_secure(router, roles, tls, plaintext)
    return NetworkConfig(exp, mode, router, multicast, out, roles, tls, plaintext)


def _check_secure(router: str | None, roles: Mapping[str, RoleNetwork], tls: TlsConfig | None, plaintext: bool) -> None:
    """Beyond loopback only TLS, unless plaintext = true; TLS endpoints need the [network.tls] table."""
    named = ([("network.router_endpoint", router)] if router else []) + [
        (f"network.{role}.{kind}", e) for role, r in roles.items() for kind in ROLE_KEYS for e in getattr(r, kind)]
    for where, e in named:
        if _proto(e) in SECURE_PROTOCOLS:
            if tls is None:
                raise ScenarioError(f"{where}: {e!r} needs a [network.tls] table (ca, cert, key: see "
                                    "docs/security.md; teleop certs makes them)")
        elif not _loopback(e) and not plaintext:
            raise ScenarioError(f"{where}: {e!r} is unencrypted and unauthenticated beyond this host (anyone who can "
                                f"reach it can command the slave): use tls/{e.split('/', 1)[1]} with a [network.tls] "
                                "table, or set network.plaintext = true to accept that")


def split_network(data: Mapping[str, Any]) -> tuple[dict[str, Any], Any]:
    """(the scenario part, the [network] table or None)."""
    rest = dict(data)
    return rest, rest.pop("network", None)


def _read(path: Path) -> tuple[str, dict]:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such experiment file") from None
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None


def load_experiment(path: str | Path) -> Experiment:
    path = Path(path)
    _text, data = _read(path)
    rest, net = split_network(data)
    rest.setdefault("name", path.stem)
    try:
        scenario = from_dict(rest)
        network = None if net is None else parse_network(net, default_experiment=path.stem)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
    return Experiment(scenario, network, path)


_HEADER = re.compile(r"^\s*\[\[?\s*([A-Za-z0-9_\-\".]+?)\s*\]\]?\s*(#.*)?$")


def scenario_text(path: str | Path) -> str:
    """The scenario part of an experiment file as TOML: its own lines without the [network] tables."""
    path = Path(path)
    text, data = _read(path)
    rest, _net = split_network(data)
    kept, skipping = [], False
    for line in text.splitlines():
        m = _HEADER.match(line)
        if m:
            name = m.group(1).strip('"')
            skipping = name == "network" or name.startswith("network.")
        if not skipping:
            kept.append(line)
    out = "\n".join(kept) + "\n"
    if "name" not in rest:
        out = f"name = {json.dumps(path.stem)}\n" + out
        rest["name"] = path.stem
    if tomllib.loads(out) != rest:  # e.g. network = { ... } written inline
        raise ScenarioError(f"{path}: write [network] as its own table(s), after the scenario's top-level keys")
    return out
