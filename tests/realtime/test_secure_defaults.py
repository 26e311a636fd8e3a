"""Defaults that stay safe: under --zenoh-config, for key files, for viewer ports (issue 14).

* a --zenoh-config file that only sets the lease keeps loopback listening and no multicast scouting: checked
  on the built config and, with ``ss``, on a real ``teleop slave`` (its sockets: TCP listening on 127.0.0.1
  only, no UDP socket at all); the file can still set those explicitly
* a config that listens beyond loopback without TLS warns; TLS or loopback does not
* ``teleop certs`` refuses to write a key through a symbolic link (and leaves the link's target alone); keys
  are new files created O_CREAT | O_EXCL | O_NOFOLLOW with mode 0600, renamed into place
* ``teleop viz --spawn``'s viewer listens on 127.0.0.1 (its gRPC server says so on start-up)
"""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import time

import pytest

from common.lab.harness.processes import stop_process, teleop_cmd
from common.transport.config import exposure, listen_endpoints, make_config

LEASE_ONLY = '{ transport: { link: { tx: { lease: 700, keep_alive: 4 } } } }\n'


def _get(conf, key):
    return json.loads(conf.get_json(key))


def test_lease_only_file_keeps_the_safe_defaults(tmp_path):
    f = tmp_path / "lease.json5"
    f.write_text(LEASE_ONLY)
    for mode, want in (("peer", "tcp/127.0.0.1:0"), ("client", "tcp/127.0.0.1:0"), ("router", "tcp/127.0.0.1:7447")):
        conf = make_config(mode, config_file=f, warn=False)
        assert listen_endpoints(conf) == [want], mode
        assert _get(conf, "scouting/multicast/enabled") is False
        assert _get(conf, "transport/shared_memory/enabled") is False
        assert _get(conf, "transport/link/rx/max_message_size") == 256 * 1024
        assert _get(conf, "transport/link/tx/lease") == 700  # and the file's own setting is kept
        assert [r["id"] for r in _get(conf, "low_pass_filter")][0] == "teleop-control"
    # no --mode: the file's mode, else the command's default (teleop router: router)
    assert _get(make_config(None, config_file=f, default_mode="router", warn=False), "mode") == "router"


def test_the_file_can_still_override_the_defaults_explicitly(tmp_path):
    f = tmp_path / "open.json5"
    f.write_text('{ mode: "peer", listen: { endpoints: ["tcp/0.0.0.0:0"] }, scouting: { multicast: { enabled: true } },'
                 ' transport: { shared_memory: { enabled: true }, link: { rx: { max_message_size: 1000000 } } } }\n')
    conf = make_config(None, config_file=f, warn=False)
    assert listen_endpoints(conf) == ["tcp/0.0.0.0:0"]
    assert _get(conf, "scouting/multicast/enabled") is True
    assert _get(conf, "transport/shared_memory/enabled") is True  # equal to zenoh's default, but named: the file's
    assert _get(conf, "transport/link/rx/max_message_size") == 1000000
    assert exposure(conf) == ["tcp/0.0.0.0:0"]
    # the command line still wins over the file
    assert listen_endpoints(make_config(None, ["tcp/127.0.0.1:7000"], config_file=f, warn=False)) == ["tcp/127.0.0.1:7000"]


def test_non_loopback_listening_without_tls_warns(capsys):
    from common.transport.config import _warned

    _warned.clear()
    make_config("router", ["tcp/0.0.0.0:7447"])
    err = capsys.readouterr().err
    assert "WARNING: listening on tcp/0.0.0.0:7447 without TLS" in err and "docs/security.md" in err
    for quiet in (["tcp/127.0.0.1:7447"], ["tcp/[::1]:7447"], ["tcp/localhost:7447"]):
        make_config("router", quiet)
        assert capsys.readouterr().err == "", quiet
    conf = make_config("router", ["tls/0.0.0.0:7447"], warn=False)
    assert exposure(conf) == []
    make_config("peer", None, multicast=True)
    assert "multicast scouting is on" in capsys.readouterr().err


def _sockets(pid: int) -> tuple[list[str], list[str]]:
    """(local addresses of the TCP listening sockets, of the UDP sockets) of a process, from ss."""
    def rows(flags):
        out = subprocess.run(["ss", flags, "-H", "-p"], capture_output=True, text=True, check=True).stdout
        return [ln.split()[3] for ln in out.splitlines() if f"pid={pid}," in ln]
    return rows("-ltn"), rows("-lun") + rows("-un")


@pytest.mark.realtime
@pytest.mark.skipif(shutil.which("ss") is None, reason="no ss (apt-get install iproute2)")
def test_lease_only_file_a_real_process_listens_on_loopback_only(tmp_path):
    f = tmp_path / "lease.json5"
    f.write_text(LEASE_ONLY)
    log = open(tmp_path / "slave.log", "wb")
    p = subprocess.Popen(teleop_cmd("slave", "paper-contact-sine", "--experiment", f"lease{os.getpid()}",
                                    "--zenoh-config", str(f), "--forever", "--open"), stdout=log, stderr=subprocess.STDOUT)
    try:
        t_end = time.monotonic() + 30
        while b"ticks" not in (tmp_path / "slave.log").read_bytes():  # the loop started: the session is open
            assert p.poll() is None and time.monotonic() < t_end, (tmp_path / "slave.log").read_text()
            time.sleep(0.05)
        time.sleep(0.5)  # multicast scouting, were it on, would have opened its sockets by now
        tcp, udp = _sockets(p.pid)
    finally:
        stop_process(p, 10)
        log.close()
    print(f"\nteleop slave --zenoh-config (lease only): TCP listening {tcp}, UDP {udp}")
    assert tcp and all(a.startswith("127.0.0.1:") for a in tcp), tcp
    assert udp == [], udp  # no multicast scouting socket (0.0.0.0:7446, 224.0.0.224)


def test_certs_refuse_to_write_through_a_symlink(tmp_path):
    from common.lab.cli import main

    d = tmp_path / "certs"
    assert main(["certs", str(d), "--hosts", "slave"]) == 0
    target = tmp_path / "victim.txt"
    target.write_text("precious\n")
    (d / "slave.key").unlink()
    os.symlink(target, d / "slave.key")
    r = subprocess.run(teleop_cmd("certs", str(d), "--hosts", "slave"), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "slave.key is a symbolic link: refusing to write through it" in r.stderr, r.stderr
    assert target.read_text() == "precious\n" and (d / "slave.key").is_symlink()
    (d / "slave.key").unlink()
    (d / "slave.pem").unlink()
    os.symlink(target, d / "slave.pem")  # certificates too
    r = subprocess.run(teleop_cmd("certs", str(d), "--hosts", "slave"), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "slave.pem is a symbolic link" in r.stderr
    assert target.read_text() == "precious\n"


def test_keys_are_new_0600_files_from_the_first_byte(tmp_path, monkeypatch):
    from common import safe_write
    from common.certs import make_certs
    from common.security import write_users

    key = tmp_path / "slave.key"
    key.write_text("old\n")
    os.chmod(key, 0o644)  # a pre-existing world-readable file: never written into
    inode = key.stat().st_ino
    opened = []
    real_open = os.open

    def spy(path, flags, mode=0o777, *a, **kw):
        opened.append((os.fspath(path), flags, mode))
        return real_open(path, flags, mode, *a, **kw)

    monkeypatch.setattr(safe_write.os, "open", spy)
    old_umask = os.umask(0)  # even with a permissive umask
    try:
        make_certs(tmp_path, ["slave"])
        write_users(tmp_path / "users", ["master"])
    finally:
        os.umask(old_umask)
    want = os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
    def target(p: str) -> str:  # .<name>.<hex>.tmp -> <name>
        return os.path.basename(p)[1:].rsplit(".", 2)[0]

    keys = [(p, fl, m) for p, fl, m in opened if target(p).endswith((".key", ".txt", ".password"))]
    assert sorted(target(p) for p, _f, _m in keys) == ["ca.key", "master.password", "slave.key", "users.txt"], opened
    for p, flags, mode in keys:
        assert flags & want == want and mode == 0o600, (p, oct(flags), oct(mode))
    for f in (key, tmp_path / "ca.key", tmp_path / "users" / "users.txt", tmp_path / "users" / "master.password"):
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    assert key.stat().st_ino != inode and key.read_text().startswith("-----BEGIN PRIVATE KEY-----")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_spawned_viewer_binds_loopback(tmp_path):
    from common.lab.rerun_sinks import free_port, viewer_argv, viewer_binary

    exe = viewer_binary()
    if exe is None:
        pytest.skip("no rerun viewer executable")
    port = free_port()
    argv = viewer_argv(exe, port)
    assert argv[argv.index("--bind") + 1] == "127.0.0.1"
    # Without a display the viewer exits once its window fails, after its gRPC server has said where it listens.
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run(argv, capture_output=True, text=True, timeout=60, env=env)
    said = [a.rstrip(".") for a in re.findall(r"Listening for gRPC connections on (\S+)", r.stdout + r.stderr)]
    assert said == [f"127.0.0.1:{port}"], r.stdout + r.stderr
