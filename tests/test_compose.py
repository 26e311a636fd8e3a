"""docker-compose.yml runs exactly common/deploy.py's command lines (the ones tests/test_multihost.py runs).

The file is parsed with PyYAML (test extra) and its ``${VAR:-default}`` interpolated as compose does;
where a ``docker-compose`` (1.29, Debian) or ``docker compose`` binary exists, the file is also
validated by it and its resolved output compared. No Docker engine is needed.
"""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from common import deploy

yaml = pytest.importorskip("yaml", reason="PyYAML is in the test extra: pip install -e '.[test]'")

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker-compose.yml"
CUSTOM = {"TELEOP_SCENARIO": "paper-contact-sine-variable", "TELEOP_EXPERIMENT": "lab7",
          "ROUTER_ENDPOINT": "tcp/10.1.2.3:7448", "ROUTER_LISTEN": "tcp/0.0.0.0:7448", "TELEOP_OUT": "/data",
          "VIEWER_PORT": "9191", "VIEWER_GRPC_PORT": "9877"}


def _raw():
    return yaml.safe_load(COMPOSE.read_text())


def _resolved(value, env):
    if isinstance(value, list):
        return [deploy.interpolate(str(v), env) for v in value]
    return deploy.interpolate(str(value), env)


def test_services_are_the_roles():
    assert set(_raw()["services"]) == set(deploy.ROLES)


def test_commands_are_deploys_placeholders():
    services = _raw()["services"]
    ph = deploy.placeholders()
    for role in deploy.ROLES:
        assert services[role]["command"] == deploy.argv(role, ph), role
    for role in deploy.HEALTH_ROLES:
        assert services[role]["healthcheck"]["test"] == ["CMD", *deploy.health_argv(role, ph)], role


@pytest.mark.parametrize("env", [{}, CUSTOM], ids=["defaults", "custom-env"])
def test_commands_resolve_to_deploy_argv(env):
    services = _raw()["services"]
    s = deploy.Settings.from_env(env)
    for role in deploy.ROLES:
        assert _resolved(services[role]["command"], env) == deploy.argv(role, s), role
    for role in deploy.HEALTH_ROLES:
        assert _resolved(services[role]["healthcheck"]["test"], env) == ["CMD", *deploy.health_argv(role, s)]
    viewer = services["viewer"]
    assert _resolved(viewer["ports"], env)[0] == f"{s.viewer_port}:{s.viewer_port}"


def test_settings_env_round_trip():
    s = deploy.Settings.from_env(CUSTOM)
    assert s.to_env() == CUSTOM
    assert deploy.Settings.from_env({}) == deploy.Settings()


def test_dockerfile_slim_non_root_installs_checkout():
    text = (ROOT / "Dockerfile").read_text()
    assert "FROM python:3.11-slim" in text
    assert "USER teleop" in text and "useradd" in text
    assert "pip install ." in text
    assert (ROOT / ".dockerignore").exists()


def _compose_env(extra):
    env = {k: v for k, v in os.environ.items() if k not in deploy.ENV}
    env.update(extra)
    return env


def _compose_binaries():
    out = []
    if shutil.which("docker-compose"):
        out.append(["docker-compose"])
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        out.append(["docker", "compose"])
    return out


def test_compose_config_validates():
    bins = _compose_binaries()
    if not bins:
        reason = "no docker-compose or docker compose binary (.ci/run installs Debian's docker-compose)"
        if os.environ.get("TELEOP_REQUIRE_COMPOSE") == "1":
            pytest.fail(f"TELEOP_REQUIRE_COMPOSE=1 but {reason}")
        pytest.skip(reason)
    for b in bins:
        r = subprocess.run([*b, "-f", str(COMPOSE), "config", "-q"], cwd=ROOT, capture_output=True, text=True,
                           env=_compose_env({}))
        assert r.returncode == 0, f"{' '.join(b)} config -q: {r.stderr}"
        r = subprocess.run([*b, "-f", str(COMPOSE), "config"], cwd=ROOT, capture_output=True, text=True,
                           env=_compose_env(CUSTOM))
        assert r.returncode == 0, r.stderr
        services = yaml.safe_load(r.stdout)["services"]
        s = deploy.Settings.from_env(CUSTOM)
        for role in deploy.ROLES:
            assert [str(a) for a in services[role]["command"]] == deploy.argv(role, s), (b, role)
        for role in deploy.HEALTH_ROLES:
            assert [str(a) for a in services[role]["healthcheck"]["test"]] == ["CMD", *deploy.health_argv(role, s)]


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _teleop():
    import sys

    exe = Path(sys.executable).parent / "teleop"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "common.cli"]


@pytest.mark.realtime
def test_health_check_exit_codes(tmp_path):
    """The services' health check on loopback: 0 token present, 1 router up but no such token, 2 no router."""
    port = _free_port()
    s = deploy.Settings(experiment=f"hc-{os.getpid()}", router_endpoint=f"tcp/127.0.0.1:{port}",
                        router_listen=f"tcp/127.0.0.1:{port}")
    local = lambda argv: _teleop() + argv[1:]  # noqa: E731
    router = subprocess.Popen(local(deploy.argv("router", s)), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert subprocess.run(local(deploy.health_argv("router", s, timeout_s=10)), capture_output=True).returncode == 0
        assert subprocess.run(local(deploy.health_argv("slave", s, timeout_s=0.5)), capture_output=True).returncode == 1
    finally:
        router.terminate()
        assert router.wait(10) == 0
    r = subprocess.run(local(deploy.health_argv("router", s, timeout_s=0.5)), capture_output=True, text=True)
    assert r.returncode == 2, r.stderr


@pytest.mark.realtime
def test_viewer_command_serves_the_web_viewer(tmp_path):
    """The viewer service's command (teleop viz, through the router) answers on its HTTP port, as its health check
    asks, and saves the recording where the service says when stopped."""
    import time
    import urllib.request

    port = _free_port()
    s = deploy.Settings(experiment=f"vw-{os.getpid()}", router_endpoint=f"tcp/127.0.0.1:{port}",
                        router_listen=f"tcp/127.0.0.1:{port}", out=str(tmp_path), viewer_port=str(_free_port()),
                        viewer_grpc_port=str(_free_port()))
    local = lambda argv: _teleop() + argv[1:]  # noqa: E731
    router = subprocess.Popen(local(deploy.argv("router", s)), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    viewer = None
    try:
        assert subprocess.run(local(deploy.health_argv("router", s, timeout_s=10)), capture_output=True).returncode == 0
        viewer = subprocess.Popen(local(deploy.argv("viewer", s)), stdout=subprocess.DEVNULL,
                                  stderr=open(tmp_path / "viz.log", "w"))
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{s.viewer_port}", timeout=2) as r:
                    assert r.status == 200
                    break
            except OSError:
                assert viewer.poll() is None, (tmp_path / "viz.log").read_text()
                assert time.monotonic() < deadline, "web viewer not up within 30 s"
                time.sleep(0.2)
        viewer.terminate()
        assert viewer.wait(15) == 0, (tmp_path / "viz.log").read_text()
        assert (tmp_path / f"{s.experiment}.rrd").is_file()
    finally:
        for p in (viewer, router):
            if p is not None and p.poll() is None:
                p.terminate()
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)
