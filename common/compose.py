"""The docker compose demo as data: every service's command and health check (``docker-compose.yml`` runs
exactly these; ``tests/deploy/test_compose.py`` checks it, ``.ci/compose-demo.sh`` runs it on a real engine).

Services, one container each from ``./Dockerfile``:

    certs     init: a CA, one certificate per identity (CN = its name; SAN has ``router``) and a password
              each, into the volume ``certs`` (``teleop certs``, ``teleop security users``), then the CA's
              key is deleted; does nothing if the volume has them already
    router    TLS listener with mutual TLS, user/password authentication and the ACL (common/security.py)
    netem     the delay relay;  slave, master: ``--forever`` (the slave's safety latch file in the volume ``runs``)
    recorder  ``teleop record`` into ``/runs/<experiment>-<start>/`` (one directory per run, volume ``runs``),
              keeping the last TELEOP_KEEP_S seconds of segments (a run that goes on for ever stays bounded)
    viewer    ``teleop viz --serve-web`` (identity ``viz``, read-only by the ACL), its ports published on
              127.0.0.1 only, the backlog it keeps for a late viewer bounded by VIEWER_MEMORY_LIMIT

CPU: without real-time scheduling (docker-compose.rt.yml) the kernel shares the cores by each container's
``cpu_shares`` (CFS weight, 1024 by default) when they are all busy: :data:`CPU_SHARES` puts the 1 kHz loops
(master, slave, the relay) and the router they talk through ahead of the recorder and the viewer, which batch
their input and may fall behind for a while without harm to the run.

Every client connects to ``tls/router:7447`` with its own certificate and password; the health checks use
the read-only ``viz`` identity. No plaintext zenoh port exists; the router's TLS port is published on
127.0.0.1 only. Settings come from the environment (``${VAR:-default}`` in the file): :data:`ENV`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Mapping

from common.env_settings import EnvSettings

SERVICES = ("certs", "router", "netem", "recorder", "slave", "master", "viewer")
HEALTH_SERVICES = ("router", "netem", "slave", "master", "viewer")
IDENTITIES = ("router", "master", "slave", "netem", "viz", "recorder")
CLIENTS = tuple(i for i in IDENTITIES if i != "router")
CERTS = "/certs"
# CFS weights (cpu_shares) of the long-running services; certs runs once before them (the default, 1024)
CPU_SHARES = {"router": 4096, "netem": 4096, "slave": 4096, "master": 4096, "recorder": 512, "viewer": 256}

# env variable -> (field, default)
ENV = {
    "TELEOP_SCENARIO": ("scenario", "paper-contact-sine"),
    "TELEOP_EXPERIMENT": ("experiment", "lab"),
    "ROUTER_ENDPOINT": ("router_endpoint", "tls/router:7447"),
    "ROUTER_LISTEN": ("router_listen", "tls/0.0.0.0:7447"),
    "ROUTER_PORT": ("router_port", "7447"),
    "TELEOP_OUT": ("out", "/runs"),
    "TELEOP_KEEP_S": ("keep_s", "600"),
    "VIEWER_PORT": ("viewer_port", "9090"),
    "VIEWER_GRPC_PORT": ("viewer_grpc_port", "9876"),
    "VIEWER_MEMORY_LIMIT": ("viewer_memory_limit", "256MiB"),
}


@dataclass(frozen=True)
class Settings(EnvSettings):
    ENV: ClassVar[Mapping[str, tuple[str, str]]] = ENV

    scenario: str = ENV["TELEOP_SCENARIO"][1]
    experiment: str = ENV["TELEOP_EXPERIMENT"][1]
    router_endpoint: str = ENV["ROUTER_ENDPOINT"][1]
    router_listen: str = ENV["ROUTER_LISTEN"][1]
    router_port: str = ENV["ROUTER_PORT"][1]
    out: str = ENV["TELEOP_OUT"][1]
    keep_s: str = ENV["TELEOP_KEEP_S"][1]
    viewer_port: str = ENV["VIEWER_PORT"][1]
    viewer_grpc_port: str = ENV["VIEWER_GRPC_PORT"][1]
    viewer_memory_limit: str = ENV["VIEWER_MEMORY_LIMIT"][1]


def credentials(identity: str) -> list[str]:
    """An identity's TLS, mutual-TLS and user/password flags (the router has no password of its own)."""
    flags = ["--tls-ca", f"{CERTS}/ca.pem", "--tls-cert", f"{CERTS}/{identity}.pem",
             "--tls-key", f"{CERTS}/{identity}.key", "--mtls"]
    if identity != "router":
        flags += ["--user", identity, "--password-file", f"{CERTS}/{identity}.password"]
    return flags


def init_script() -> str:
    """The certs service's shell script: once per volume (an existing ca.pem means done)."""
    return (f"set -e; if [ -f {CERTS}/ca.pem ]; then echo 'certs: already made'; exit 0; fi; "
            f"teleop certs {CERTS} --hosts {','.join(IDENTITIES)} --days 365; "
            f"teleop security users {CERTS} --names {','.join(CLIENTS)}; "
            f"rm -f {CERTS}/ca.key; echo 'certs: made, CA key removed'")


def command(service: str, s: Settings) -> list[str]:
    if service == "certs":
        return ["sh", "-c", init_script()]
    exp = ["--experiment", s.experiment]
    client = [*exp, "--mode", "client", "--connect", s.router_endpoint]
    if service == "router":
        return ["teleop", "router", *exp, "--listen", s.router_listen, *credentials("router"),
                "--users", f"{CERTS}/users.txt", "--acl"]
    if service == "netem":
        return ["teleop", "netem", s.scenario, *client, *credentials("netem"), "--link-start", "receipt"]
    if service == "slave":  # its safety latch in the volume runs: an e-stop survives the container (docs/safety.md)
        return ["teleop", "slave", s.scenario, *client, *credentials("slave"), "--forever",
                "--latch-file", f"{s.out}/slave-latch.json"]
    if service == "master":
        return ["teleop", "master", s.scenario, *client, *credentials("master"), "--forever"]
    if service == "recorder":
        return ["teleop", "record", *client, *credentials("recorder"), "--scenario", s.scenario,
                "--out", f"{s.out}/{{experiment}}-{{start}}", "--keep-s", s.keep_s]
    if service == "viewer":
        return ["teleop", "viz", *client, *credentials("viz"), "--serve-web", "--bind", "0.0.0.0",
                "--web-port", s.viewer_port, "--grpc-port", s.viewer_grpc_port,
                "--memory-limit", s.viewer_memory_limit]
    raise ValueError(f"unknown service {service!r} (known: {', '.join(SERVICES)})")


def health(service: str, s: Settings, timeout_s: float = 3.0) -> list[str]:
    """The health check (after compose's ``CMD``): the role's liveliness token through the router, seen by the
    read-only viz identity; for the viewer, its web page answering."""
    if service == "viewer":
        return ["python", "-c", f"import urllib.request; urllib.request.urlopen('http://127.0.0.1:{s.viewer_port}', "
                "timeout=5)"]
    if service not in HEALTH_SERVICES:
        raise ValueError(f"no health check for {service!r}")
    return ["teleop", "alive", service, "--experiment", s.experiment, "--connect", s.router_endpoint,
            *credentials("viz"), "--timeout", f"{timeout_s:g}"]


def viewer_url(s: Settings, host: str = "127.0.0.1") -> str:
    """The web viewer's address with its data source (without ``?url=`` it opens empty)."""
    from urllib.parse import quote

    return f"http://{host}:{s.viewer_port}/?url={quote(f'rerun+http://{host}:{s.viewer_grpc_port}/proxy', safe='')}"

