"""Security (issue 7, "nobody unauthorised commands the slave"): certificates, TLS / mutual TLS,
user/password authentication and the router's access-control list (common.certs, common.security,
the --tls-*/--mtls/--user/--password-file options of common.transport, teleop router --users --acl).

The realtime tests start a secured router (mutual TLS + user/password + ACL) and relay, slave and
master as its clients, then intrude from this process while the run goes on.
"""

from __future__ import annotations

import json
import os
import socket
import stat
import subprocess
import threading
import time
from pathlib import Path

import pytest

from common.lab.harness.processes import free_port, teleop_cmd
from conftest import missed_ticks
from retry import judge, retry_if_doubtful

CONSTANT = ["--set", "reference.kind=step", "--set", "reference.initial_m=0", "--set", "reference.final_m=0"]
INTRUDER_X = 0.03  # m: the model state the intruder commands (inside the slave's soft limits)
INTRUDER_I = 13.5  # A: 90 % of the plant's current limit (15 A), so the decoder's range check passes
ROLES = ("master", "slave", "netem")


# ----------------------------------------------------------------------------- fixtures, helpers

@pytest.fixture(scope="module")
def secrets(tmp_path_factory):
    from common.certs import make_certs
    from common.security import write_users

    d = tmp_path_factory.mktemp("security")
    make_certs(d / "certs", ("router", "master", "slave", "netem", "viz"))
    make_certs(d / "rogue", ("master",))  # another CA: a certificate the router must refuse
    write_users(d / "users", ("master", "slave", "netem", "viz"))
    return d


def _client_config(secrets: Path, endpoint: str, cert: str | None, user: str | None, mode: str = "client",
                   ca_dir: str = "certs", password_of: str | None = None):
    from common.transport.config import make_config, read_password

    c = secrets / ca_dir
    kw = {"tls_ca": secrets / "certs" / "ca.pem"}
    if cert is not None:
        kw.update(tls_cert=c / f"{cert}.pem", tls_key=c / f"{cert}.key", mtls=True)
    if user is not None:
        kw.update(user=user, password=read_password(secrets / "users" / f"{password_of or user}.password",
                                                    password_of or user))
    return make_config(mode, None, [endpoint], **kw)


def _sec_args(secrets: Path, role: str) -> list[str]:
    c, u = secrets / "certs", secrets / "users"
    return ["--tls-ca", str(c / "ca.pem"), "--tls-cert", str(c / f"{role}.pem"), "--tls-key", str(c / f"{role}.key"),
            "--mtls", "--user", role, "--password-file", str(u / f"{role}.password")]


def _wait_port(port: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"router did not listen on {port}")


def _stop(proc: subprocess.Popen, timeout: float = 5.0) -> None:
    from common.lab.harness.processes import stop_process

    stop_process(proc, timeout)


class Router:
    def __init__(self, secrets: Path, out: Path, experiment: str, acl: bool = True, users: bool = True):
        self.port = free_port()
        self.endpoint = f"tls/127.0.0.1:{self.port}"
        c = secrets / "certs"
        argv = ["router", "--experiment", experiment, "--listen", self.endpoint, "--tls-ca", str(c / "ca.pem"),
                "--tls-cert", str(c / "router.pem"), "--tls-key", str(c / "router.key"), "--mtls"]
        argv += (["--users", str(secrets / "users" / "users.txt")] if users else []) + (["--acl"] if acl else [])
        out.mkdir(parents=True, exist_ok=True)
        self.log = open(out / "router.log", "wb")
        self.proc = subprocess.Popen(teleop_cmd(*argv), stdout=self.log, stderr=subprocess.STDOUT,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        _wait_port(self.port)

    def stop(self) -> None:
        _stop(self.proc)
        self.log.close()


def _start_run(secrets: Path, out: Path, router: Router, experiment: str, scenario_args: list[str],
               duration: float, startup: float = 2.5) -> tuple[dict, float]:
    start_at = time.time() + startup
    procs = {}
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    for role in ("netem", "slave", "master"):
        argv = [role, *scenario_args, "--experiment", experiment, "--mode", "client", "--connect", router.endpoint,
                *_sec_args(secrets, role), "--out", str(out)]
        if role != "netem":
            argv += ["--start-at", repr(start_at), "--duration", repr(duration)]
        log = open(out / f"{role}.log", "wb")
        procs[role] = (subprocess.Popen(teleop_cmd(*argv), stdout=log, stderr=subprocess.STDOUT, env=env), log)
    return procs, start_at


def _finish_run(procs: dict, timeout: float) -> dict:
    codes = {}
    try:
        for role in ("slave", "master"):
            codes[role] = procs[role][0].wait(timeout)
    finally:
        for role in ("master", "slave", "netem"):
            _stop(procs[role][0])
            procs[role][1].close()
    return codes


def _intruder_command(n: int, tick: int, epoch: int) -> bytes:
    from common.codec import encode_command
    from common.messages import Command

    return encode_command(n, Command(seq=tick, send_time_s=tick * 1e-3, current_a=INTRUDER_I,
                                     model_position_m=INTRUDER_X, model_velocity_m_per_s=0.0,
                                     reference_position_m=INTRUDER_X, reference_velocity_m_per_s=0.0), epoch=epoch)


def _is_intruder(data: bytes) -> bool:
    import msgpack

    try:
        m = msgpack.unpackb(data)
        return isinstance(m, dict) and m.get("xn") == INTRUDER_X
    except Exception:
        return False


def _intrude(sessions: dict, experiment: str, start_at: float, t_from: float, t_to: float, sent: dict,
             epoch: list, period_s: float = 0.002) -> None:
    """Every ``period_s`` from start_at + t_from (or from when the master's epoch was read off its stream, if
    later) to start_at + t_to each session puts a well-formed command (tick a little ahead of the master's, the
    master's epoch) on raw/command and on command."""
    from common.transport.keys import Keys

    k = Keys(experiment)
    pubs = {name: (s.declare_publisher(k.raw_command), s.declare_publisher(k.command)) for name, s in sessions.items()}
    while time.time() < start_at + t_from:
        time.sleep(0.01)
    while time.time() < start_at + t_to:
        # The master's epoch first: a forged stream of another epoch that reached the slave before the master's
        # would be the one followed, and the master's refused as foreign (seen on a loaded machine); the threat
        # is an intruder that reads the stream, and the tests' counts assume it. None sent until it is read.
        if not epoch:
            time.sleep(0.001)
            continue
        # Numbered like the master's stream (publish number = tick, a little ahead), so that only
        # authorisation, not the receivers' duplicate/stale/jump checks, can keep it out.
        tick = int((time.time() - start_at) * 1000) + 150
        n = tick + 100_000
        for name, (p_raw, p_cmd) in pubs.items():
            data = _intruder_command(n, tick, epoch[0])
            p_raw.put(data)
            p_cmd.put(data)
            sent[name] = sent.get(name, 0) + 2
        time.sleep(period_s)
    for p_raw, p_cmd in pubs.values():
        p_raw.undeclare()
        p_cmd.undeclare()


def _slave_x(out: Path):
    import numpy as np

    from common.timeseries import read_series

    series, _md = read_series(out / "slave.parquet")
    return np.asarray(series["x_slave"])


# ----------------------------------------------------------------------------- no processes

def test_certs_cn_san_chain_and_key_modes(tmp_path):
    from cryptography import x509

    from common.certs import describe, make_certs

    files = make_certs(tmp_path, ("router", "master"), dns=("relay.lab",), ips=("10.77.1.1",))
    ca = x509.load_pem_x509_certificate(files["ca"]["cert"].read_bytes())
    for host in ("router", "master"):
        d = describe(files[host]["cert"])
        assert d["cn"] == host
        assert {host, "localhost", "relay.lab"} <= set(d["dns"])
        assert {"127.0.0.1", "10.77.1.1"} <= set(d["ip"])
        x509.load_pem_x509_certificate(files[host]["cert"].read_bytes()).verify_directly_issued_by(ca)
        assert stat.S_IMODE(files[host]["key"].stat().st_mode) == 0o600
    assert stat.S_IMODE(files["ca"]["key"].stat().st_mode) == 0o600
    # the CA is reused when hosts are added later
    again = make_certs(tmp_path, ("viz",))
    assert again["ca"]["cert"].read_bytes() == files["ca"]["cert"].read_bytes()
    with pytest.raises(ValueError):
        make_certs(tmp_path, ("bad/name",))


def test_teleop_certs_and_security_commands(tmp_path, capsys):
    from common.lab.cli import main

    assert main(["certs", str(tmp_path / "c"), "--hosts", "router,master", "--ip", "10.0.0.5", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["master"]["cn"] == "master" and "10.0.0.5" in info["master"]["ip"]
    assert main(["security", "users", str(tmp_path / "u"), "--names", "master,viz"]) == 0
    capsys.readouterr()
    dic = (tmp_path / "u" / "users.txt").read_text().split()
    assert [ln.split(":")[0] for ln in dic] == ["master", "viz"]
    assert stat.S_IMODE((tmp_path / "u" / "users.txt").stat().st_mode) == 0o600
    from common.transport.config import read_password

    assert read_password(tmp_path / "u" / "viz.password", "viz") == read_password(tmp_path / "u" / "users.txt", "viz")
    assert main(["security", "acl", "--experiment", "lab1", "--by", "cert"]) == 0
    acl = json.loads(capsys.readouterr().out)["access_control"]
    assert acl["default_permission"] == "deny"


def _allowed_puts(acl: dict) -> dict[str, set[str]]:
    """identity name -> keys it may put (ingress), from the ACL's policies."""
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s for s in acl["subjects"]}
    out: dict[str, set[str]] = {}
    for pol in acl["policies"]:
        for sid in pol["subjects"]:
            s = subjects[sid]
            names = s.get("usernames", s.get("cert_common_names", ["*"]))
            for r in pol["rules"]:
                rule = rules[r]
                if "put" in rule["messages"] and "ingress" in rule["flows"] and rule["permission"] == "allow":
                    for n in names:
                        out.setdefault(n, set()).update(rule["key_exprs"])
    return out


def test_acl_only_the_master_commands_and_only_the_slave_states():
    from common.security import build_acl

    acl = build_acl("lab1", "both", operators=("master", "op1"), engage_stations=("master", "viz", "op1"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    puts = _allowed_puts(acl)
    P = "teleop/lab1"
    assert "*" not in puts  # the subject matching anyone may not put anything
    who = lambda key: {n for n, keys in puts.items() if key in keys}  # noqa: E731
    assert who(f"{P}/raw/command") == {"master"}
    assert who(f"{P}/command") == {"netem"}
    assert who(f"{P}/raw/state") == {"slave"}
    assert who(f"{P}/state") == {"netem"}
    assert who(f"{P}/raw/model") == {"slave"} and who(f"{P}/model") == {"netem"}  # bilateral: the environment model
    # each station only on the latch keys of its own name: the key's last segment is the authenticated identity
    assert who(f"{P}/estop/engage/master") == {"master"}
    assert who(f"{P}/estop/engage/viz") == {"viz"} and who(f"{P}/estop/engage/op1") == {"op1"}
    assert who(f"{P}/estop/engage/slave") == set()
    assert who(f"{P}/estop/release/master") == {"master"} and who(f"{P}/estop/release/viz") == set()
    assert who(f"{P}/arm/master") == {"master"} and who(f"{P}/arm/viz") == set()
    assert not any(k.endswith("/*") or k.endswith("/**") for keys in puts.values() for k in keys)
    for role in ROLES:
        assert who(f"{P}/telemetry/{role}") == {role}
    # by == "both": each subject needs the user name AND the certificate common name
    for s in acl["subjects"]:
        if s["id"] != "anyone":
            assert s["usernames"] == s["cert_common_names"]
    direct = _allowed_puts(build_acl("lab1", "username", direct=True))
    assert f"{P}/command" in direct["master"] and f"{P}/state" in direct["slave"] and f"{P}/model" in direct["slave"]


def test_security_options_must_go_together(tmp_path):
    import argparse

    from common.security import router_security
    from common.transport.args import add_zenoh_arguments, config_from_args
    from common.transport.config import make_config

    with pytest.raises(ValueError, match="--mtls needs"):
        make_config("client", None, ["tls/127.0.0.1:1"], mtls=True)
    with pytest.raises(ValueError, match="go together"):
        make_config("client", None, ["tls/127.0.0.1:1"], tls_cert=tmp_path / "x.pem")
    p = argparse.ArgumentParser()
    add_zenoh_arguments(p, "client")
    ca = tmp_path / "ca.pem"
    ca.write_text("x")
    with pytest.raises(SystemExit, match="needs --password-file"):  # explicit mode: nothing from the store
        config_from_args(p.parse_args(["--user", "master", "--tls-ca", str(ca)]))
    with pytest.raises(SystemExit, match="--open .*contradicts --user"):
        config_from_args(p.parse_args(["--open", "--user", "master"]))
    with pytest.raises(ValueError, match="needs --users"):
        router_security("lab1", None, mtls=False, acl=True, by="username")
    with pytest.raises(ValueError, match="needs --mtls"):
        router_security("lab1", None, mtls=False, acl=True)
    # --open: the configuration of before the authenticated default (loopback, no TLS, no auth)
    conf = config_from_args(p.parse_args(["--open"]))
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(conf.get_json("transport/auth/usrpwd/user")) is None


# ----------------------------------------------------------------------------- router only

@pytest.mark.realtime
def test_router_refuses_bad_credentials_and_enforces_the_acl(secrets, tmp_path):
    import zenoh

    exp = f"sec-acl-{os.getpid()}"
    router = Router(secrets, tmp_path, exp)
    sessions = []
    try:
        ep = router.endpoint
        # Refused at zenoh.open (client mode: the only link cannot be established), deterministically:
        refused = {
            "no certificate, no password": (None, None, "certs"),
            "certificate, no password": ("viz", None, "certs"),
            "password, no certificate": (None, "master", "certs"),
            "certificate of another CA": ("master", "master", "rogue"),
        }
        for what, (cert, user, ca_dir) in refused.items():
            with pytest.raises(zenoh.ZError):
                zenoh.open(_client_config(secrets, ep, cert, user, ca_dir=ca_dir))
        with pytest.raises(zenoh.ZError):  # a wrong password
            conf = _client_config(secrets, ep, "viz", "viz")
            conf.insert_json5("transport/auth/usrpwd/password", '"wrong"')
            zenoh.open(conf)
        # A peer-mode session without credentials opens (peers do not exit on a failed connect) but is
        # never linked to the router: it does not see the router's liveliness token.
        lone = zenoh.open(_client_config(secrets, ep, None, None, mode="peer"))
        sessions.append(lone)
        assert not [r for r in lone.liveliness().get(f"teleop/{exp}/alive/router", timeout=1.0) if r.ok is not None]

        s = {n: zenoh.open(_client_config(secrets, ep, n, n)) for n in ("master", "slave", "netem", "viz")}
        # Stolen password, wrong certificate: the ACL matches user name AND certificate common name.
        s["viz-as-master"] = zenoh.open(_client_config(secrets, ep, "viz", "master"))
        sessions.extend(s.values())
        assert [r for r in s["viz"].liveliness().get(f"teleop/{exp}/alive/router", timeout=2.0) if r.ok is not None]
        P = f"teleop/{exp}"
        got: list[tuple[str, str, str]] = []
        lock = threading.Lock()

        def rec(tag):
            def cb(sample):
                with lock:
                    got.append((tag, str(sample.key_expr), sample.payload.to_bytes().decode()))
            return cb

        subs = [s["netem"].declare_subscriber(f"{P}/raw/**", rec("netem")),
                s["slave"].declare_subscriber(f"{P}/command", rec("slave")),
                s["slave"].declare_subscriber(f"{P}/estop/**", rec("slave")),
                s["slave"].declare_subscriber(f"{P}/arm/*", rec("slave")),
                s["master"].declare_subscriber(f"{P}/state", rec("master")),
                s["viz"].declare_subscriber(f"{P}/**", rec("viz"))]
        time.sleep(0.5)
        keys = ("raw/command", "command", "raw/state", "state", "estop/engage/master", "estop/engage/viz",
                "estop/release/master", "estop/release/viz", "arm/master", "arm/viz", "alive/master",
                "telemetry/master", "telemetry/slave", "telemetry/netem")
        for who, sess in s.items():
            for key in keys:
                sess.put(f"{P}/{key}", who)
        time.sleep(0.7)
        # what crossed the router (a session's own puts are delivered to itself locally: not counted)
        crossed = {(tag, key.removeprefix(P + "/"), who) for tag, key, who in got if tag != who}
        # each station only on its own latch keys (engage: master and viz; release and arm: master)
        allowed = {("master", "raw/command"), ("netem", "command"), ("slave", "raw/state"), ("netem", "state"),
                   ("master", "estop/engage/master"), ("viz", "estop/engage/viz"), ("master", "estop/release/master"),
                   ("master", "arm/master"), ("master", "telemetry/master"), ("slave", "telemetry/slave"),
                   ("netem", "telemetry/netem")}
        assert {(key, who) for _tag, key, who in crossed} == {(k, w) for w, k in allowed}
        # the subscribers of each allowed put got it
        assert ("netem", "raw/command", "master") in crossed and ("slave", "command", "netem") in crossed
        assert ("slave", "estop/engage/master", "master") in crossed and ("master", "state", "netem") in crossed
        assert ("slave", "estop/engage/viz", "viz") in crossed and ("slave", "arm/master", "master") in crossed
        for sub in subs:
            sub.undeclare()
        # Liveliness: only a role's identity may declare its token, so that nobody can hide a lost master
        # behind a token of its own (the slave's watchdog is on commands played, in any mode).
        fake = s["viz"].liveliness().declare_token(f"{P}/alive/master")
        time.sleep(0.5)
        assert not [r for r in s["slave"].liveliness().get(f"{P}/alive/master", timeout=1.0) if r.ok is not None]
        real = s["master"].liveliness().declare_token(f"{P}/alive/master")
        time.sleep(0.5)
        assert [r for r in s["slave"].liveliness().get(f"{P}/alive/master", timeout=1.0) if r.ok is not None]
        fake.undeclare()
        real.undeclare()
        # The relay's queryables: netem/status for anyone, netem/control (live profile change) for operators.
        rogue = []
        qs = [s["netem"].declare_queryable(f"{P}/netem/{q}", lambda qr: qr.reply(qr.key_expr, "netem"))
              for q in ("control", "status")]
        qs.append(s["viz"].declare_queryable(f"{P}/netem/control",
                                             lambda qr: (rogue.append(1), qr.reply(qr.key_expr, "rogue"))))
        time.sleep(0.5)

        def ask(who: str, q: str) -> list[str]:
            return [r.ok.payload.to_bytes().decode() for r in s[who].get(f"{P}/netem/{q}", timeout=1.0)
                    if r.ok is not None]

        assert ask("master", "control") == ["netem"]
        assert ask("slave", "control") == [] and ask("viz-as-master", "control") == []
        assert ask("slave", "status") == ["netem"] and ask("viz", "status") == ["netem"]
        assert rogue == []  # viz's queryable on control was never routed a query
        for q in qs:
            q.undeclare()
    finally:
        for sess in sessions:
            sess.close()
        router.stop()


@pytest.mark.realtime
def test_acl_by_certificate_common_name_only(secrets, tmp_path):
    """mTLS without passwords: the router's --acl matches the client certificates' common names."""
    import zenoh

    exp = f"sec-cn-{os.getpid()}"
    router = Router(secrets, tmp_path, exp, users=False)
    sessions = {}
    try:
        for n in ("master", "netem", "viz"):
            sessions[n] = zenoh.open(_client_config(secrets, router.endpoint, n, None))
        got = []
        sub = sessions["netem"].declare_subscriber(f"teleop/{exp}/raw/command",
                                                   lambda smp: got.append(smp.payload.to_bytes().decode()))
        time.sleep(0.5)
        for n in ("master", "viz"):
            for _ in range(10):
                sessions[n].put(f"teleop/{exp}/raw/command", n)
        time.sleep(0.5)
        sub.undeclare()
        assert got.count("master") == 10 and "viz" not in got
    finally:
        for sess in sessions.values():
            sess.close()
        router.stop()


# ----------------------------------------------------------------------------- full runs

def _intrusion_run(secrets: Path, out: Path, acl: bool, duration: float = 5.0) -> dict:
    import zenoh

    exp = f"sec-run-{'acl' if acl else 'open'}-{os.getpid()}"
    router = Router(secrets, out, exp, acl=acl)
    result: dict = {"experiment": exp, "sent": {}}
    sessions = {}
    try:
        procs, start_at = _start_run(secrets, out, router, exp, ["paper-contact-sine", *CONSTANT], duration)
        try:
            # No credentials: no session (client mode). Recorded, then the authenticated intruders go on.
            try:
                zenoh.open(_client_config(secrets, router.endpoint, None, None)).close()
                result["unauthenticated_open"] = True
            except zenoh.ZError:
                result["unauthenticated_open"] = False
            # A peer-mode session opens without its connect succeeding: it publishes too, unauthenticated.
            sessions["unauthenticated-peer"] = zenoh.open(_client_config(secrets, router.endpoint, None, None,
                                                                         mode="peer"))
            sessions["viz"] = zenoh.open(_client_config(secrets, router.endpoint, "viz", "viz"))
            sessions["viz-with-master-password"] = zenoh.open(
                _client_config(secrets, router.endpoint, "viz", "master"))
            tap = zenoh.open(_client_config(secrets, router.endpoint, "viz", "viz"))
            seen = {"intruder": 0, "legit": 0}
            epoch: list = []  # the master's, read off its stream: anyone authenticated may read

            def on_tap(sample):
                data = sample.payload.to_bytes()
                bad = _is_intruder(data)
                seen["intruder" if bad else "legit"] += 1
                if not bad and not epoch:
                    import msgpack

                    epoch.append(msgpack.unpackb(data)["e"])

            taps = [tap.declare_subscriber(f"teleop/{exp}/raw/command", on_tap),
                    tap.declare_subscriber(f"teleop/{exp}/command", on_tap)]
            _intrude(sessions, exp, start_at, 0.5, duration - 0.5, result["sent"], epoch)
            codes = _finish_run(procs, start_at + duration + 30 - time.time())
        finally:
            for role in procs:
                _stop(procs[role][0])
        for t in taps:
            t.undeclare()
        tap.close()
        result["tap"] = seen
        result["codes"] = codes
    finally:
        for sess in sessions.values():
            sess.close()
        router.stop()
    result["x"] = _slave_x(out)
    for role in ROLES:
        result[role] = json.loads((out / f"{role}.json").read_text())
    return result


@pytest.mark.realtime
def test_intruders_do_not_move_the_slave_through_the_secured_router(secrets, tmp_path):
    r = _intrusion_run(secrets, tmp_path, acl=True)
    print(json.dumps({"sent": r["sent"], "tap": r["tap"], "x_abs_max_m": float(abs(r["x"]).max()),
                      "slave_decode": r["slave"]["decode"], "netem_forward_received": r["netem"]["forward"]["received"],
                      "master_commands_sent": r["master"]["commands_sent"], "gate": r["slave"]["supervisor"]["gate"]}))
    assert r["codes"] == {"slave": 0, "master": 0}
    assert r["unauthenticated_open"] is False
    assert sum(r["sent"].values()) > 2000  # thousands of well-formed commands on raw/command and command
    assert r["tap"]["intruder"] == 0 and r["tap"]["legit"] > 1000  # the router passed the master's, not theirs
    # the relay got the master's commands and nothing else (no more than the master sent), the slave no more than
    # the relay delivered, and the slave's stream gate saw the master's stream alone: one epoch adopted, none
    # foreign, nothing reordered. A forged command carries the master's epoch and a publish number 100 000 ahead
    # of the master's (_intrude): had one been accepted, every genuine command after it would count as reordered.
    sent = r["master"]["commands_sent"]
    assert r["netem"]["forward"]["received"] <= sent
    dec = r["slave"]["decode"]
    assert dec["accepted"] + dec["dropped_total"] <= r["netem"]["forward"]["delivered"]
    gate = r["slave"]["supervisor"]["gate"]
    assert gate["epochs_adopted"] == 1 and gate["foreign_epoch"] == 0 and gate["reordered"] == 0, gate
    # Not a void run: most of the master's commands crossed. Commands are congestion control DROP since issue 14
    # (a late command is worth nothing), so each stall of the machine longer than the REAL_TIME queue (16 ms) drops a
    # burst; how many is the machine's load, not security.
    assert r["netem"]["forward"]["received"] >= 0.9 * sent
    assert len(r["x"]) > 4000 and float(abs(r["x"]).max()) < 5e-6  # the reference is 0: the slave stays at 0


@pytest.mark.realtime
def test_control_without_acl_the_same_intruder_reaches_the_slave(secrets, tmp_path):
    """Positive control: same run, router with authentication but without --acl."""
    r = _intrusion_run(secrets, tmp_path, acl=False)
    print(json.dumps({"sent": r["sent"], "tap": r["tap"], "x_abs_max_m": float(abs(r["x"]).max()),
                      "slave_decode": r["slave"]["decode"], "netem_forward_received": r["netem"]["forward"]["received"],
                      "master_commands_sent": r["master"]["commands_sent"], "gate": r["slave"]["supervisor"]["gate"]}))
    assert r["tap"]["intruder"] > 1000
    assert r["netem"]["forward"]["received"] > r["master"]["commands_sent"]
    dec = r["slave"]["decode"]
    assert dec["accepted"] + dec["dropped_total"] > r["netem"]["forward"]["delivered"]
    # and the slave's stream gate let them through: they carry the master's epoch (read off its stream) and
    # ticks within the window, so nothing but the router's access control can keep them out. Whether one
    # is then played depends on arriving after the genuine command of its tick (the playout buffer keeps the
    # later arrival), a race: the slave's safety limits, not this test, are what bound its effect.
    # The mirror of the secured run's check: a forged command accepted (for a tick 150 ahead of the master's)
    # makes the genuine ones after it count as reordered, or conflicts when its tick's genuine one arrives. Not a count of accepted commands
    # against the master's: the supervisor offers none to the gate while the latch blocks (or the axis is
    # off), so it stops counting once the forgeries have tripped the slave (seen in CI: 1725 accepted of
    # 5000 sent, 1030 reordered, the slave moved 16 mm).
    # A forgery with the (epoch, tick) of a genuine command is a conflict (the slave then trips command_conflict):
    # either way the intruder's commands reached the slave's gate.
    gate = r["slave"]["supervisor"]["gate"]
    assert gate["epochs_adopted"] == 1 and (gate["reordered"] > 0 or gate.get("conflict", 0) > 0), gate


NORMAL_MF_MAX_M = 250e-6  # model-following max of a run the slave ran on every tick
NORMAL_ATTEMPTS = 3


@pytest.mark.realtime
def test_normal_run_through_the_secured_router(secrets, tmp_path):
    """Authentication, TLS and access control leave the control loop as it is: the slave follows.

    A tick the slave's process was not run costs 25-114 um of model-following error (its motor ran on under the
    held current: docs/safety.md), so a run with slave ticks missed in its metrics window that misses the bound
    is doubtful and tried again, up to NORMAL_ATTEMPTS, by the shared rule (tests/retry.py); a run without one is
    held to the bound at once; every run doubtful fails."""
    from common.scenario_args import scenario_from_args
    from common.lab.metrics import compute_metrics
    from common.timeseries import read_series
    import argparse

    s = scenario_from_args(argparse.Namespace(scenario="paper-contact-sine", overrides=[], no_smc=False))
    duration = 4.0

    def one_run(attempt):
        out = tmp_path / str(attempt)
        out.mkdir()
        exp = f"sec-ok-{os.getpid()}-{attempt}"
        router = Router(secrets, out, exp)
        try:
            procs, start_at = _start_run(secrets, out, router, exp, ["paper-contact-sine"], duration)
            codes = _finish_run(procs, start_at + duration + 30 - time.time())
        finally:
            router.stop()
        assert codes == {"slave": 0, "master": 0}
        series, _md = read_series(out / "slave.parquet")
        m = compute_metrics(series, s.run.metrics_start_s)
        t = series["time_s"]
        missed, _span = missed_ticks(series, (t >= m.window_start_s) & (t <= m.window_end_s))  # in the window
        said = json.dumps({"model_following_error_max_m": m.model_following_error_max_m,
                           "tracking_error_max_m": m.tracking_error_max_m, "slave_ticks_missed": missed})
        print(said)
        assert m.window_ticks > 2000, said  # not a void run
        judge(m.model_following_error_max_m < NORMAL_MF_MAX_M, f"{missed} slave ticks missed" if missed else None,
              f"model-following max over {NORMAL_MF_MAX_M * 1e6:.0f} um: {said}")

    retry_if_doubtful("normal run through the secured router", NORMAL_ATTEMPTS, one_run)
