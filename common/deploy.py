"""Per-role command lines of a deployment on separate hosts: one source of truth.

The network-namespace test (``tests/deploy/test_multihost.py``) runs exactly :func:`argv` / :func:`health_argv` of
:class:`Settings` (plain TCP, as ``examples/three-hosts.toml``); the secured docker compose demo has its own
command lines in ``common/compose.py``.

Topology: one Zenoh router; the relay (netem), the slave and the master are its clients, so each
host needs only to reach the router's endpoint (one TCP port, 7447 by default). No security option
is given, so each runs the authenticated default mode (common.transport.args): the router checks every
client's user/password against the per-user store (common.credentials) and enforces the ACL; hosts of
one deployment share that store (the namespaces of the test share the filesystem). Master and slave
run until SIGTERM (``--forever``) and write their series and JSON to ``--out`` when stopped.

Settings come from environment-like variables (the names the compose file uses):

    TELEOP_SCENARIO    built-in scenario name or scenario TOML path     (paper-contact-sine)
    TELEOP_EXPERIMENT  experiment id: keys under teleop/<id>/            (lab)
    ROUTER_ENDPOINT    where the clients connect                         (tcp/router:7447)
    ROUTER_LISTEN      where the router listens                          (tcp/0.0.0.0:7447)
    TELEOP_OUT         directory for series and JSON at exit             (/runs)
    VIEWER_PORT        teleop viz: rerun web viewer HTTP port            (9090)
    VIEWER_GRPC_PORT   teleop viz: rerun gRPC port (the viewer's data)   (9876)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Mapping

from common.env_settings import EnvSettings

ROLES = ("router", "netem", "slave", "master", "viewer")
HEALTH_ROLES = ("router", "netem", "slave", "master")

# env variable -> (Settings field, default)
ENV = {
    "TELEOP_SCENARIO": ("scenario", "paper-contact-sine"),
    "TELEOP_EXPERIMENT": ("experiment", "lab"),
    "ROUTER_ENDPOINT": ("router_endpoint", "tcp/router:7447"),
    "ROUTER_LISTEN": ("router_listen", "tcp/0.0.0.0:7447"),
    "TELEOP_OUT": ("out", "/runs"),
    "VIEWER_PORT": ("viewer_port", "9090"),
    "VIEWER_GRPC_PORT": ("viewer_grpc_port", "9876"),
}


@dataclass(frozen=True)
class Settings(EnvSettings):
    ENV: ClassVar[Mapping[str, tuple[str, str]]] = ENV

    scenario: str = ENV["TELEOP_SCENARIO"][1]
    experiment: str = ENV["TELEOP_EXPERIMENT"][1]
    router_endpoint: str = ENV["ROUTER_ENDPOINT"][1]
    router_listen: str = ENV["ROUTER_LISTEN"][1]
    out: str = ENV["TELEOP_OUT"][1]
    viewer_port: str = ENV["VIEWER_PORT"][1]
    viewer_grpc_port: str = ENV["VIEWER_GRPC_PORT"][1]


def command(role: str, scenario: str, net: list[str], out: str | None) -> list[str]:
    """A role's command line given its scenario argument and its zenoh flags (``--experiment``... ``--connect``)."""
    keep = ["--out", out] if out else []
    if role == "router":
        return ["teleop", "router", *net]
    if role == "netem":
        # Separate hosts: the senders' CLOCK_MONOTONIC stamps mean nothing here, so the link starts at receipt.
        return ["teleop", "netem", scenario, *net, "--link-start", "receipt", *keep]
    if role == "slave":  # the safety latch beside the recordings, so that it survives the container too
        latch = ["--latch-file", f"{out}/slave-latch.json"] if out else []
        return ["teleop", role, scenario, *net, "--forever", *keep, *latch]
    if role == "master":
        return ["teleop", role, scenario, *net, "--forever", *keep]
    raise ValueError(f"unknown role {role!r} (known: {', '.join(ROLES)})")


def argv(role: str, s: Settings) -> list[str]:
    """The command line (after the image's entry point) of one service."""
    if role == "router":
        return command(role, s.scenario, ["--experiment", s.experiment, "--listen", s.router_listen], None)
    net = ["--experiment", s.experiment, "--mode", "client", "--connect", s.router_endpoint]
    if role == "viewer":
        # `teleop viz` fed by the telemetry keys through the router: rerun's web viewer on all of the container's
        # interfaces (the published ports are the way in) and the whole recording saved beside the series.
        return ["teleop", "viz", *net, "--serve-web", "--bind", "0.0.0.0", "--web-port", s.viewer_port,
                "--grpc-port", s.viewer_grpc_port, "--save", f"{s.out}/{s.experiment}.rrd"]
    return command(role, s.scenario, net, s.out)


def health_argv(role: str, s: Settings, timeout_s: float = 3.0) -> list[str]:
    """Exit 0 iff the role's liveliness token teleop/<id>/alive/<role> is seen through the router."""
    if role not in HEALTH_ROLES:
        raise ValueError(f"no liveliness health check for {role!r}")
    return ["teleop", "alive", role, "--experiment", s.experiment, "--connect", s.router_endpoint,
            "--timeout", f"{timeout_s:g}"]

