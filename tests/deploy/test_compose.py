"""docker-compose.yml runs exactly common/compose.py's command lines and health checks, secured, and publishes
nothing plaintext beyond loopback.

The file is parsed with PyYAML (test extra) and its ``${VAR:-default}`` interpolated as compose does; where a
``docker-compose`` (1.29, Debian) or ``docker compose`` binary exists, the file is also validated by it and its
resolved output checked. No Docker engine is needed here: ``.ci/compose-demo.sh`` runs the demo on a real one.
"""

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from common import compose, deploy
from common.env_settings import interpolate

yaml = pytest.importorskip("yaml", reason="PyYAML is in the test extra: pip install -e '.[test]'")

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker-compose.yml"
RT = ROOT / "docker-compose.rt.yml"
RT_GROUP = ROOT / "docker-compose.rt-group.yml"
CUSTOM = {"TELEOP_SCENARIO": "paper-contact-sine-variable", "TELEOP_EXPERIMENT": "lab7",
          "ROUTER_ENDPOINT": "tls/10.1.2.3:7448", "ROUTER_LISTEN": "tls/0.0.0.0:7448", "ROUTER_PORT": "7448",
          "TELEOP_OUT": "/data", "TELEOP_KEEP_S": "120", "VIEWER_PORT": "9191", "VIEWER_GRPC_PORT": "9877",
          "VIEWER_MEMORY_LIMIT": "64MiB"}


def _raw():
    return yaml.safe_load(COMPOSE.read_text())


def _resolved(value, env):
    if isinstance(value, list):
        return [interpolate(str(v), env) for v in value]
    return interpolate(str(value), env)


def test_services_are_the_demos():
    assert set(_raw()["services"]) == set(compose.SERVICES)


def test_commands_are_composes_placeholders():
    services = _raw()["services"]
    ph = compose.Settings.placeholders()
    for name in compose.SERVICES:
        assert services[name]["command"] == compose.command(name, ph), name
    for name in compose.HEALTH_SERVICES:
        assert services[name]["healthcheck"]["test"] == ["CMD", *compose.health(name, ph)], name


@pytest.mark.parametrize("env", [{}, CUSTOM], ids=["defaults", "custom-env"])
def test_commands_resolve_to_compose_argv(env):
    services = _raw()["services"]
    s = compose.Settings.from_env(env)
    for name in compose.SERVICES:
        assert _resolved(services[name]["command"], env) == compose.command(name, s), name
    for name in compose.HEALTH_SERVICES:
        assert _resolved(services[name]["healthcheck"]["test"], env) == ["CMD", *compose.health(name, s)]
    viewer = services["viewer"]
    assert _resolved(viewer["ports"], env)[0] == f"127.0.0.1:{s.viewer_port}:{s.viewer_port}"


def test_settings_env_round_trip():
    s = compose.Settings.from_env(CUSTOM)
    assert s.to_env() == CUSTOM
    assert compose.Settings.from_env({}) == compose.Settings()


def test_every_client_is_authenticated_and_the_router_enforces_the_acl():
    s = compose.Settings()
    router = compose.command("router", s)
    assert router[router.index("--listen") + 1].startswith("tls/")
    assert {"--mtls", "--acl", "--users"} <= set(router)
    for name in ("netem", "slave", "master", "recorder", "viewer"):
        argv = compose.command(name, s)
        assert argv[argv.index("--connect") + 1].startswith("tls/"), name
        assert {"--mtls", "--tls-cert", "--tls-key", "--user", "--password-file"} <= set(argv), name
    for name in ("router", "netem", "slave", "master"):
        assert "--mtls" in compose.health(name, s) and "viz" in compose.health(name, s)


def test_one_directory_per_run_and_a_bounded_recording():
    s = compose.Settings()
    rec = compose.command("recorder", s)
    assert rec[rec.index("--out") + 1] == "/runs/{experiment}-{start}" and "--keep-s" in rec
    for name in ("netem", "slave", "master"):  # nothing of theirs grows in the volume with --forever
        assert "--out" not in compose.command(name, s)
    assert "--save" not in compose.command("viewer", s) and "--memory-limit" in compose.command("viewer", s)
    from common.lab.commands.record import out_dir

    assert out_dir(Path("/runs/{experiment}-{start}"), "lab", 0.0) == Path("/runs/lab-19700101T000000Z")


def test_default_file_needs_no_rlimit_or_capability_and_the_override_has_them():
    raw = yaml.safe_load(COMPOSE.read_text())
    anchor = raw["x-teleop"]
    assert "ulimits" not in anchor and "cap_add" not in anchor
    for svc in raw["services"].values():
        assert "ulimits" not in svc and "cap_add" not in svc
    rt = yaml.safe_load(RT.read_text())
    for name in ("netem", "slave", "master"):
        assert rt["services"][name]["ulimits"]["rtprio"] == 99


def test_rt_group_override_runs_the_loops_and_the_router_as_root_with_sys_nice_within_the_engines_budget():
    rt = yaml.safe_load(RT_GROUP.read_text())
    services = rt["services"]
    assert set(services) == {"router", "netem", "slave", "master"}  # not the recorder, the viewer, certs
    for name, svc in services.items():
        assert svc["user"] == "root" and svc["cap_add"] == ["SYS_NICE"], name
        assert "ulimits" not in svc, name  # an engine that may not raise rlimits runs it
        assert 0 < int(svc["cpu_rt_runtime"]) < 1_000_000, name
    script = (ROOT / ".ci" / "compose-demo.sh").read_text()
    m = re.search(r"--cpu-rt-runtime=(\d+)", script)
    assert m, "the CI engine gives the containers a real-time budget"
    # the containers' budgets fit in the engine's (the kernel refuses a child above its parent's)
    assert sum(int(svc["cpu_rt_runtime"]) for svc in services.values()) <= int(m.group(1))
    assert "docker-compose.rt-group.yml" in script


def test_viewer_url_carries_its_data_source():
    url = compose.viewer_url(compose.Settings())
    assert url == "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"


def test_dockerfile_non_root_venv_installs_checkout_with_extras():
    text = (ROOT / "Dockerfile").read_text()
    assert "FROM python:3.11-slim" in text
    assert "USER teleop" in text and "useradd" in text
    assert "python3 -m venv /opt/venv" in text and "pip install '.[all]'" in text
    assert "chown teleop:teleop /runs /certs" in text
    assert (ROOT / ".dockerignore").exists()


def _compose_env(extra):
    env = {k: v for k, v in os.environ.items() if k not in compose.ENV}
    env.update(extra)
    return env


def _compose_binaries():
    out = []
    if shutil.which("docker-compose"):
        out.append(["docker-compose"])
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        out.append(["docker", "compose"])
    return out


def _binaries_or_skip():
    bins = _compose_binaries()
    if not bins:
        reason = "no docker-compose or docker compose binary (.ci/run installs Debian's docker-compose)"
        if os.environ.get("TELEOP_REQUIRE_COMPOSE") == "1":
            pytest.fail(f"TELEOP_REQUIRE_COMPOSE=1 but {reason}")
        pytest.skip(reason)
    return bins


def _config(b, env, *files):
    args = [a for f in (files or (COMPOSE,)) for a in ("-f", str(f))]
    r = subprocess.run([*b, *args, "config"], cwd=ROOT, capture_output=True, text=True, env=_compose_env(env))
    assert r.returncode == 0, f"{' '.join(b)} config: {r.stderr}"
    return yaml.safe_load(r.stdout)


def test_the_loops_and_their_router_outweigh_the_recorder_and_the_viewer_for_cpu():
    services = _raw()["services"]
    assert {n: services[n].get("cpu_shares") for n in compose.CPU_SHARES} == compose.CPU_SHARES
    loops = [compose.CPU_SHARES[n] for n in ("router", "netem", "slave", "master")]
    assert min(loops) >= 4 * max(compose.CPU_SHARES[n] for n in ("recorder", "viewer"))


def test_compose_config_validates():
    for b in _binaries_or_skip():
        for files in ((COMPOSE,), (COMPOSE, RT)):
            _config(b, {}, *files)
        services = _config(b, CUSTOM)["services"]
        s = compose.Settings.from_env(CUSTOM)
        for name in compose.SERVICES:
            assert [str(a) for a in services[name]["command"]] == compose.command(name, s), (b, name)
        for name in compose.HEALTH_SERVICES:
            assert [str(a) for a in services[name]["healthcheck"]["test"]] == ["CMD", *compose.health(name, s)]
        for name, shares in compose.CPU_SHARES.items():  # understood by the binary, not dropped
            assert int(services[name]["cpu_shares"]) == shares, (b, name)


def _published(port) -> tuple[str, str]:
    """(host ip, container port) of one `ports` entry of `config` output (short or long syntax)."""
    if isinstance(port, dict):
        return str(port.get("host_ip", "0.0.0.0")), str(port["target"])
    parts = str(port).split(":")
    if len(parts) == 3:
        return parts[0], parts[2].split("/")[0]
    return "0.0.0.0", parts[-1].split("/")[0]


def test_no_plaintext_zenoh_port_beyond_loopback():
    """`docker-compose config` of the shipped file: every published port is on 127.0.0.1, and no zenoh endpoint
    of any service (listen or connect) is plaintext tcp/udp."""
    for b in _binaries_or_skip():
        services = _config(b, {})["services"]
        for name, svc in services.items():
            for port in svc.get("ports", []):
                host_ip, target = _published(port)
                assert host_ip == "127.0.0.1", (name, port)
            argv = [str(a) for a in svc.get("command", [])]
            for flag in ("--listen", "--connect"):
                for i, a in enumerate(argv[:-1]):
                    if a == flag:
                        assert argv[i + 1].startswith("tls/"), (name, flag, argv[i + 1])


# The plain (multi-host) deployment's health check and viewer command (common/deploy.py), on loopback.

def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _teleop():
    import sys

    exe = Path(sys.executable).parent / "teleop"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "common.lab.cli"]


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
