"""The authenticated default mode (issue 22, item 2): the per-user credential store, the mode each set of
options gives, and (realtime) a default-mode router and slave that refuse a release, an arm and commands
from a session without the credentials, with wrong ones, from an authenticated identity the ACL does not
allow, and from another local uid (a forked child as ``nobody``)."""

from __future__ import annotations

import argparse
import json
import os
import pwd
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common import credentials
from common.credentials import CredentialError, ensure
from common.transport.args import OPEN_WARNING, add_zenoh_arguments, config_from_args


def _mode(path: Path) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


def test_store_made_at_first_use_private_and_stable(tmp_path):
    d = tmp_path / "cfg" / "teleop"
    s = ensure(d)
    assert _mode(d) == 0o700
    files = sorted(p.name for p in d.iterdir())
    assert files == sorted([".lock", "users.txt", *(f"{n}.password" for n in credentials.IDENTITIES)])
    for p in d.iterdir():
        assert _mode(p) == 0o600, p
        assert os.lstat(p).st_uid == os.geteuid()
    pws = {n: s.password(n) for n in credentials.IDENTITIES}
    assert len(set(pws.values())) == len(pws) and all(len(p) >= 40 for p in pws.values())
    dic = dict(ln.split(":", 1) for ln in (d / "users.txt").read_text().splitlines())
    assert dic == pws
    assert {n: ensure(d).password(n) for n in credentials.IDENTITIES} == pws  # a second use keeps them
    with pytest.raises(CredentialError, match="no credentials for identity 'mallory'"):
        s.password("mallory")


def test_store_location_follows_xdg(monkeypatch, tmp_path):
    assert credentials.store_dir({"XDG_CONFIG_HOME": str(tmp_path)}) == tmp_path / "teleop"
    home = Path(os.path.expanduser("~"))
    assert credentials.store_dir({"XDG_CONFIG_HOME": "relative/dir"}) == home / ".config" / "teleop"
    assert credentials.store_dir({}) == home / ".config" / "teleop"


def test_store_refuses_a_symlinked_open_or_foreign_directory(tmp_path):
    real = tmp_path / "real"
    real.mkdir(mode=0o700)
    link = tmp_path / "link"
    link.symlink_to(real)
    with pytest.raises(CredentialError, match="symbolic link"):
        ensure(link)
    assert list(real.iterdir()) == []  # nothing written through the link
    wide = tmp_path / "wide"
    wide.mkdir()
    wide.chmod(0o755)
    with pytest.raises(CredentialError, match="mode 0755"):
        ensure(wide)
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(CredentialError, match="not a directory"):
        ensure(f)
    if os.geteuid() == 0:
        foreign = tmp_path / "foreign"
        foreign.mkdir(mode=0o700)
        os.chown(foreign, 65534, 65534)
        with pytest.raises(CredentialError, match="owned by uid 65534"):
            ensure(foreign)


def test_store_refuses_planted_or_widened_files(tmp_path):
    d = tmp_path / "teleop"
    ensure(d)
    (d / "viz.password").chmod(0o644)
    with pytest.raises(CredentialError, match="mode 0644"):
        ensure(d).password("viz")
    target = tmp_path / "elsewhere"
    target.write_text("planted\n")
    target.chmod(0o600)
    (d / "master.password").unlink()
    (d / "master.password").symlink_to(target)
    with pytest.raises(CredentialError, match="cannot be opened"):
        ensure(d).password("master")
    assert target.read_text() == "planted\n"
    (d / "users.txt").unlink()
    (d / "users.txt").symlink_to(target)
    with pytest.raises(CredentialError, match="users.txt: cannot be opened"):
        ensure(d)


def _parser(default_mode: str = "peer", identity: str = "master") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_zenoh_arguments(p, default_mode, identity=identity)
    return p


def _get(conf, key):
    return json.loads(conf.get_json(key))


def test_default_mode_is_an_authenticated_client_and_refuses_peers():
    conf = config_from_args(_parser().parse_args([]))
    assert _get(conf, "mode") == "client"
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(conf, "transport/auth/usrpwd/user") == "master"
    store = ensure()  # the run's own store (conftest: XDG_CONFIG_HOME)
    assert _get(conf, "transport/auth/usrpwd/password") == store.password("master")
    conf = config_from_args(_parser(identity="slave").parse_args(["--user", "viz", "--connect", "tcp/127.0.0.1:9"]))
    assert _get(conf, "transport/auth/usrpwd/user") == "viz"
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:9"]
    with pytest.raises(SystemExit, match="--mode peer in the authenticated default mode"):
        config_from_args(_parser().parse_args(["--mode", "peer"]))
    with pytest.raises(SystemExit, match="--mode router in the authenticated default mode"):
        config_from_args(_parser().parse_args(["--mode", "router"]))  # a router without the dictionary: refused
    with pytest.raises(SystemExit, match="--mode peer in the authenticated default mode"):
        config_from_args(_parser("router").parse_args(["--mode", "peer"]))
    conf = config_from_args(_parser("router").parse_args([]))  # teleop router: its dictionary and ACL in router.py
    assert _get(conf, "mode") == "router" and _get(conf, "transport/auth/usrpwd/user") is None
    with pytest.raises(SystemExit, match="no credentials for identity 'mallory'"):
        config_from_args(_parser().parse_args(["--user", "mallory"]))


def test_open_mode_needs_the_flag_and_warns():
    code = ("import sys; from common.lab.cli import build_parser; from common.transport.args import config_from_args;"
            "a = build_parser('slave').parse_args(['slave', 'paper-contact-sine', {}]); c = config_from_args(a);"
            "print(c.get_json('mode'), c.get_json('transport/auth/usrpwd/user'))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    r = subprocess.run([sys.executable, "-c", code.format("'--open'")], capture_output=True, text=True, env=env,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ['"peer"', "null"]
    assert OPEN_WARNING in r.stderr
    r = subprocess.run([sys.executable, "-c", code.format("'--experiment', 'x'")], capture_output=True, text=True,
                       env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ['"client"', '"slave"'] and "WARNING" not in r.stderr


def test_an_engage_is_never_rate_limited_or_too_large():
    from common.codec import encode_latch
    from common.security import ENGAGE_STATIONS, build_acl
    from common.transport.keys import Keys
    from common.transport.config import _defaults
    from common.transport.keys import SAFETY_BYTES

    k = Keys("lab")
    for mode in ("router", "peer", "client"):
        rules = _defaults(mode)["downsampling"]
        ds = [r["key_expr"] for item in rules for r in item["rules"]]
        assert all(e.endswith(("/netem/control", "/netem/status")) for e in ds), ds
    assert len(encode_latch("engage")) < SAFETY_BYTES
    acl = build_acl("lab")
    allowed = {e for r in acl["rules"] if r["id"].startswith("latch-") for e in r["key_exprs"]}
    assert {k.estop_engage(s) for s in ENGAGE_STATIONS} <= allowed


def test_experiment_files_say_their_mode():
    from common.experiment import parse_network

    peer = parse_network({"mode": "peer", "netem": {"listen": ["tcp/127.0.0.1:7000"]},
                          "slave": {"connect": ["tcp/127.0.0.1:7000"]}, "master": {"connect": ["tcp/127.0.0.1:7000"]}})
    assert peer.flags("slave")[-1] == "--open"
    client = parse_network({"mode": "client", "router_endpoint": "tcp/127.0.0.1:7000"})
    assert "--open" not in client.flags("slave")


# ----------------------------------------------------------------------------- realtime: the attacks


def _wait(pred, what: str, timeout_s: float = 30.0, log: Path | None = None) -> None:
    t_end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out waiting for {what}" + (f"\n{log.read_text()}" if log else ""))
        time.sleep(0.05)


def _attack(conf_fn, keys, report: dict, label: str) -> None:
    """Open a session with ``conf_fn()`` and put a release, an arm and commands on every key they could go to."""
    import zenoh

    from common.codec import encode_command, encode_latch
    from common.messages import Command

    try:
        s = zenoh.open(conf_fn())
    except Exception as e:  # the router refused the session: nothing can be put
        report[label] = f"no session: {e}"
        return
    try:
        for n in range(200):
            for st in ("master", "viz", "observer"):
                s.put(keys.estop_release(st), encode_latch("release"))
                s.put(keys.arm(st), encode_latch("arm"))
            cmd = encode_command(n, Command(n, 0.0, 5.0, 0.001, 0.0, 0.001, 0.0), epoch=77)
            for k in (keys.command, keys.raw_command, keys.direct_command):
                s.put(k, cmd)
            time.sleep(0.002)
        report[label] = "session opened, puts sent"
    finally:
        s.close()


def _client(hub: str, user=None, password=None):
    from common.transport.config import make_config

    return make_config("client", None, [hub], user=user, password=password, warn=False)


def _uid_exists(uid: int) -> bool:
    try:
        pwd.getpwuid(uid)
    except KeyError:
        return False
    return True


def _other_uid_attack(hub: str, keys, store: Path, own: Path, go_r: int, out_w: int) -> None:
    """Runs in a forked child as uid/gid nobody: read the store, then attack with what it could get."""
    report: dict = {}
    try:
        os.setgroups([])
        os.setgid(65534)
        os.setuid(65534)
        os.read(go_r, 1)  # the parent's observer is subscribed
        try:
            os.listdir(store)
            report["list store"] = "LISTED"
        except OSError as e:
            report["list store"] = type(e).__name__
        for f in ["users.txt", *(f"{n}.password" for n in credentials.IDENTITIES)]:
            try:
                (store / f).read_text()
                report[f"read {f}"] = "READ"
            except OSError as e:
                report[f"read {f}"] = type(e).__name__
        try:
            ensure(store).password("master")
            report["store"] = "USED"
        except (CredentialError, OSError) as e:
            report["store"] = type(e).__name__
        mine = ensure(own)  # a store of its own: other passwords
        _attack(lambda: _client(hub, "master", mine.password("master")), keys, report, "own store as master")
        _attack(lambda: _client(hub), keys, report, "no credentials")
    except BaseException as e:  # noqa: BLE001 - reported to the parent
        report["error"] = repr(e)
    finally:
        os.write(out_w, json.dumps(report).encode())
        os._exit(0)


@pytest.mark.realtime
def test_default_mode_refuses_release_arm_and_commands_without_the_credentials(tmp_path, credential_store):
    import zenoh

    from common.codec import Decoder
    from common.lab.harness.processes import free_port, stop_process, teleop_cmd
    from common.transport.keys import Keys

    exp = f"auth-{os.getpid()}"
    keys = Keys(exp)
    hub = f"tcp/127.0.0.1:{free_port()}"
    store = ensure()  # the run's store, made before the router starts
    assert store.directory == credential_store
    other_uid = os.geteuid() == 0 and _uid_exists(65534)  # root here and in CI: said as a skip otherwise (end)
    child = None
    if other_uid:  # forked before this process opens any zenoh session
        import tempfile

        own = Path(tempfile.mkdtemp(prefix="teleop-nobody-"))  # where uid 65534 may make a store of its own
        os.chown(own, 65534, 65534)
        go_r, go_w = os.pipe()
        out_r, out_w = os.pipe()
        child = os.fork()
        if child == 0:
            _other_uid_attack(hub, keys, credential_store, own / "teleop", go_r, out_w)
        os.close(out_w)
    procs, logs = {}, {}

    def spawn(role, argv):
        logs[role] = tmp_path / f"{role}.log"
        procs[role] = subprocess.Popen(teleop_cmd(*argv), stdout=open(logs[role], "wb"), stderr=subprocess.STDOUT)

    seen: dict[str, list] = {"latch": [], "delivered": []}
    dec = Decoder()
    observer = None
    try:
        spawn("router", ["router", "--experiment", exp, "--listen", hub, "--acl-direct"])
        _wait(lambda: b"listening" in logs["router"].read_bytes(), "the router", log=logs["router"])
        assert b"usrpwd, acl for" in logs["router"].read_bytes()
        spawn("slave", ["slave", "paper-contact-sine", "--experiment", exp, "--connect", hub, "--direct", "--forever",
                        "--latch-file", str(tmp_path / "latch.json"), "--out", str(tmp_path / "out")])
        observer = zenoh.open(_client(hub, "observer", store.password("observer")))
        subs = [observer.declare_subscriber(keys.state, lambda s: seen["latch"].append(
            getattr(dec.state(s.payload.to_bytes()), "latch", None)))]
        for k in (f"{keys.prefix}/estop/release/*", keys.arm_all, keys.command, keys.raw_command):
            subs.append(observer.declare_subscriber(k, lambda s: seen["delivered"].append(str(s.key_expr))))
        _wait(lambda: len(seen["latch"]) > 10, "the slave's states", log=logs["slave"])
        r = subprocess.run(teleop_cmd("estop", "--experiment", exp, "--connect", hub), capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 0, r.stderr  # the master station (default mode) engages
        n0 = len(seen["latch"])
        report: dict = {}
        _attack(lambda: _client(hub), keys, report, "no credentials")
        _attack(lambda: _client(hub, "master", "guessed"), keys, report, "wrong password")
        _attack(lambda: _client(hub, "viz", store.password("viz")), keys, report, "viz (authenticated)")
        _attack(lambda: _client(hub, "observer", store.password("observer")), keys, report, "observer")
        if child is not None:
            os.write(go_w, b"g")
            data = b""
            while chunk := os.read(out_r, 65536):
                data += chunk
            os.waitpid(child, 0)
            child = None
            nobody = json.loads(data)
            assert "error" not in nobody, nobody
            assert all(v == "PermissionError" for k, v in nobody.items() if k.startswith(("read ", "list "))), nobody
            assert nobody["store"] in ("PermissionError", "CredentialError"), nobody
            assert all(nobody[k].startswith("no session") for k in ("own store as master", "no credentials")), nobody
            report.update({f"uid 65534: {k}": v for k, v in nobody.items()})
        for cli in (["estop", "--release", "--station", "viz"], ["arm", "--station", "viz"],
                    ["estop", "--release", "--user", "observer"]):
            r = subprocess.run(teleop_cmd(*cli, "--experiment", exp, "--connect", hub, "--timeout", "1.5"),
                               capture_output=True, text=True, timeout=60)
            assert r.returncode != 0, (cli, r.stderr)
        time.sleep(0.5)
        after = [x for x in seen["latch"][n0:] if x is not None]
        assert report["no credentials"].startswith("no session") and report["wrong password"].startswith("no session")
        assert len(after) > 200 and set(after) == {1}, (report, sorted(set(after)))  # engaged throughout
        assert seen["delivered"] == [], (report, seen["delivered"][:5])  # the router delivered none of them
        # the same path delivers and obeys the allowed identity: the master releases and re-arms
        for cli, want in ((["estop", "--release"], 2), (["arm"], 0)):
            r = subprocess.run(teleop_cmd(*cli, "--experiment", exp, "--connect", hub), capture_output=True,
                               text=True, timeout=60)
            assert r.returncode == 0, r.stderr
            _wait(lambda: seen["latch"][-1] == want, f"latch {want} in the slave's states", 10.0)
        assert set(seen["delivered"]) == {keys.estop_release("master"), keys.arm("master")}
        if not other_uid:  # everything else held; the second local user's part did not run: not a silent pass
            pytest.skip("the attacks from a second local user (uid 65534) need root to switch uid (CI runs as root)")
        assert any(k.startswith("uid 65534: ") for k in report), report  # it ran, and was judged above
    finally:
        if child is not None:
            os.kill(child, 9)
            os.waitpid(child, 0)
        if other_uid:
            import shutil

            shutil.rmtree(own, ignore_errors=True)
        if observer is not None:
            observer.close()
        for role in ("slave", "router"):
            if role in procs:
                stop_process(procs[role])


def test_no_router_is_said_in_one_line_not_a_traceback():
    from common.lab.harness.processes import free_port, teleop_cmd

    r = subprocess.run(teleop_cmd("estop", "--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "1"),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "teleop estop: no zenoh session: Unable to connect" in r.stderr and "Traceback" not in r.stderr, r.stderr
