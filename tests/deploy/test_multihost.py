"""Three hosts in Linux network namespaces: the relay host (router + netem), the slave host, the master host.

    slave ns  10.77.1.2 --veth-- 10.77.1.1  relay ns  10.77.2.1 --veth-- 10.77.2.2  master ns

Each process runs in its own namespace (``ip netns exec NS ...``) with the command line that
``examples/three-hosts.toml`` resolves to, which is checked to be the docker-compose service's
(common.deploy.argv). Start order and readiness are the compose file's: each process is waited
for with its healthcheck (``teleop alive ROLE``, run from another namespace, i.e. across a link)
before the next starts. paper-contact-sine runs for a few seconds, then the slave is stopped
(SIGTERM: it writes its series), then the others. The fidelity bounds are checked on the slave's
series, from 1 s (run.metrics_start_s) after its first command, as the simulator counts from the
master's tick 0. Skipped where namespaces cannot be made (not root, no ``ip``, no permission), except under
TELEOP_REQUIRE_MULTIHOST=1 (.ci/run sets it), where that is a failure.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common import deploy
from common.experiment import load_experiment, scenario_text
from retry import Doubtful, retry_if_doubtful

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "three-hosts.toml"
RUN_S = 5.5  # from the master's loop start to the slave's stop: the delay, the 1 s transient, then ~4.4 s measured
MF_MAX_M, TRK_MAX_M = 50e-6, 200e-6
WIDE_MF_MAX_M, WIDE_TRK_MAX_M = 1e-3, 1.5e-3  # tests/realtime/test_realtime_demo.py's, for a run with missed slave ticks
# On a loaded machine a process is now and then held off for tens of ms (skipped ticks), which costs fidelity
# (see tests/realtime/test_realtime_demo.py; `teleop demo` on loopback misses by as much then). So a run whose misses the
# machine explains is run again, up to ATTEMPTS runs (about 8 s each), by the shared rule (tests/retry.py);
# every other check holds on every run.
ATTEMPTS = 3
HOSTS = {"relay": ("router", "netem"), "slave": ("slave",), "master": ("master",)}
HOSTS_ROLES = ("router", "netem", "slave", "master")
LINKS = (("relay", "10.77.1.1", "slave", "10.77.1.2"), ("relay", "10.77.2.1", "master", "10.77.2.2"))
# Where each role's health check runs from (another host, so that it crosses a link).
# docs/deployment.md ("Separate hosts") shows the netem check (slave host) and the slave check (master host).
CHECK_FROM = {"router": "slave", "netem": "slave", "slave": "master", "master": "slave"}
HEALTH_TIMEOUT_S = 8


def _skip(reason: str):
    """Skip, or fail where CI requires this test to run (TELEOP_REQUIRE_MULTIHOST=1, set by .ci/run)."""
    if os.environ.get("TELEOP_REQUIRE_MULTIHOST") == "1":
        pytest.fail(f"TELEOP_REQUIRE_MULTIHOST=1 but: {reason}")
    pytest.skip(reason)


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


@pytest.fixture
def hosts():
    if os.geteuid() != 0:
        _skip("network namespaces need root")
    if shutil.which("ip") is None:
        _skip("no `ip` command (apt-get install iproute2)")
    tag = f"tlp-{os.getpid()}"
    ns = {h: f"{tag}-{h[0]}" for h in HOSTS}
    made: list[str] = []

    def cleanup():
        for name in made:
            for pid in _ip("netns", "pids", name, check=False).stdout.split():
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            _ip("netns", "del", name, check=False)

    try:
        for h, name in ns.items():
            r = _ip("netns", "add", name, check=False)
            if r.returncode != 0:
                _skip(f"`ip netns add` failed: {r.stderr.strip()}")
            made.append(name)
            _ip("-n", name, "link", "set", "lo", "up")
        for i, (a, a_ip, b, b_ip) in enumerate(LINKS):
            va, vb = f"t{os.getpid()}{i}a", f"t{os.getpid()}{i}b"
            _ip("link", "add", va, "netns", ns[a], "type", "veth", "peer", "name", vb, "netns", ns[b])
            for host, dev, addr in ((a, va, a_ip), (b, vb, b_ip)):
                _ip("-n", ns[host], "addr", "add", f"{addr}/24", "dev", dev)
                _ip("-n", ns[host], "link", "set", dev, "up")
        yield ns
    finally:
        cleanup()


def _teleop() -> list[str]:
    exe = Path(sys.executable).parent / "teleop"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "common.lab.cli"]


def _local(argv: list[str]) -> list[str]:
    assert argv[0] == "teleop"
    return _teleop() + argv[1:]


def _tail(path: Path, n: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return "(no log)"


def _check_compose_parity(exp, scen: str) -> None:
    """The example's command lines are the compose services' (common.deploy.argv) with that host's endpoint,
    plus the example's TLS flags (common.deploy does not write them yet)."""
    from tests.unit.test_experiment import without_security_flags

    net = exp.network
    for role in ("router", "netem", "slave", "master"):
        r = net.roles[role]
        s = deploy.Settings(scenario=scen, experiment=net.experiment, out=net.out,
                            router_endpoint=r.connect[0] if r.connect else deploy.Settings().router_endpoint,
                            router_listen=r.listen[0] if r.listen else deploy.Settings().router_listen)
        assert without_security_flags(exp.argv(role, scen)) == deploy.argv(role, s), role


def _health_argv(exp, role: str, frm: str) -> list[str]:
    """The health check of ``role`` run from ``frm``'s host: common.deploy's, with that host's TLS identity."""
    s = deploy.Settings(experiment=exp.network.experiment, router_endpoint=exp.network.roles[frm].connect[0])
    return deploy.health_argv(role, s, timeout_s=HEALTH_TIMEOUT_S) + exp.network.security_flags(frm)


def _run_once(ns: dict, work: Path) -> dict:
    from common.lab.metrics import compute_metrics
    from common.timeseries import read_series

    work.mkdir(parents=True)
    scen = "three-hosts.scenario.toml"  # relative to the processes' working directory, as in docs/deployment.md
    (work / scen).write_text(scenario_text(EXAMPLE))
    exp = load_experiment(EXAMPLE)
    from common.certs import make_certs

    # The example's TLS identities (CN = role), valid for both of the relay host's addresses, as its comment says.
    make_certs(work / "certs", HOSTS_ROLES, ips=["10.77.1.1", "10.77.2.1"])
    _check_compose_parity(exp, scen)
    host_of = {role: h for h, roles in HOSTS.items() for role in roles}
    procs: dict[str, subprocess.Popen] = {}
    logs = {}
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    t_start = time.monotonic()

    def check(role: str) -> None:
        frm = CHECK_FROM[role]
        argv = _health_argv(exp, role, frm)
        r = subprocess.run(["ip", "netns", "exec", ns[frm], *_local(argv)], capture_output=True, text=True,
                           cwd=work, env=env, timeout=20, preexec_fn=lambda: os.nice(10))  # not ahead of the loops
        assert r.returncode == 0, (f"{role} not alive seen from the {frm} host ({r.stdout}{r.stderr}); "
                                   f"log:\n{_tail(logs[role])}")
        assert procs[role].poll() is None, f"{role} exited: {_tail(logs[role])}"

    try:
        for role in ("router", "netem", "slave", "master"):
            logs[role] = work / f"{role}.log"
            with open(logs[role], "wb") as fh:
                procs[role] = subprocess.Popen(["ip", "netns", "exec", ns[host_of[role]], *_local(exp.argv(role, scen))],
                                               stdout=fh, stderr=subprocess.STDOUT, cwd=work, env=env)
            # Readiness as in docker-compose.yml: the role's healthcheck, from another host. The master's is
            # run once the slave has stopped, so that no process start competes with the measured run.
            if role != "master":
                check(role)
        # The run is timed from the master's loop start (it says so on stderr just before), not from its
        # process start: its start-up (imports, the session through the router) varies with the machine's load.
        deadline = time.monotonic() + 30.0
        while b"teleop master: experiment" not in logs["master"].read_bytes():
            assert procs["master"].poll() is None, f"master exited: {_tail(logs['master'])}"
            assert time.monotonic() < deadline, f"master not started in 30 s: {_tail(logs['master'])}"
            time.sleep(0.02)
        t_ready = time.monotonic()
        time.sleep(RUN_S)
        for role in ("slave", "master", "netem", "router"):  # slave first: its series ends with the link up
            if role == "master":
                check("master")
            procs[role].send_signal(signal.SIGTERM)
            try:
                procs[role].wait(10)
            except subprocess.TimeoutExpired:
                procs[role].kill()
                procs[role].wait(5)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(5)
    codes = {role: p.returncode for role, p in procs.items()}
    assert codes == {"router": 0, "netem": 0, "slave": 0, "master": 0}, (
        f"exit codes {codes}\n" + "\n".join(f"--- {r}\n{_tail(logs[r])}" for r in logs))
    out = work / exp.network.out
    series, _md = read_series(out / "slave.parquet")
    import numpy as np

    commanded = np.isfinite(series["delay_forward"])
    assert commanded.any(), "the slave never played a command"
    t_first = float(series["time_s"][np.argmax(commanded)])
    m = compute_metrics(series, t_first + exp.scenario.run.metrics_start_s)
    reports = {role: json.loads((out / f"{role}.json").read_text()) for role in ("slave", "master", "netem")}
    window = float(series["time_s"][-1]) - (t_first + exp.scenario.run.metrics_start_s)
    from common.lab.runs import load_run

    # The verdict's rules on the master and the slave being run on time (`teleop report OUT` applies them too).
    # Its rule on the relay's departure error is not one of them: here the relay shares its host's cores with a
    # separate router and is late by 1.2-1.7 ms at p99 (three quiet-machine runs), a jitter the link adds, not
    # a stall of the control loops.
    doubts = load_run(out).timing_doubts()
    return {"metrics": m, "reports": reports, "t_first_command_s": t_first, "window_s": window,
            "warnings": doubts, "relay_error_p99_s": reports["netem"].get("delay_error_p99_s"),
            "startup_s": t_ready - t_start,
            "wall_s": time.monotonic() - t_start}


@pytest.mark.realtime
def test_three_hosts_paper_contact_sine(hosts, tmp_path):
    def one_run(attempt):
        r = _run_once(hosts, tmp_path / str(attempt))
        m, rep = r["metrics"], r["reports"]
        # These hold on every run.
        assert r["window_s"] > RUN_S - 2.0, r["window_s"]
        assert rep["slave"]["link"]["rests_link"] == 0, rep["slave"]["link"]
        # The slave is stopped first, so the master sees it go once, at the end; it never came back.
        assert rep["master"]["link"]["links_lost"] <= 1 and rep["master"]["link"]["links_regained"] == 0
        assert rep["slave"]["decode"]["dropped_total"] == 0 and rep["master"]["decode"]["dropped_total"] == 0
        assert rep["netem"]["forward"]["received"] > 3000 and rep["netem"]["forward"]["dropped"] == 0
        assert rep["netem"]["backward"]["received"] > 3000
        missed = int(rep["slave"]["timing"].get("skipped") or 0)
        said = (f"model-following max {m.model_following_error_max_m * 1e6:.1f} um, "
                f"tracking max {m.tracking_error_max_m * 1e6:.1f} um (rms {m.tracking_error_rms_m * 1e6:.1f} um), "
                f"over {r['window_s']:.2f} s from t = {r['t_first_command_s'] + 1:.2f} s of slave time; "
                f"startup {r['startup_s']:.1f} s, wall {r['wall_s']:.1f} s; skipped ticks slave {missed}, "
                f"master {rep['master']['timing'].get('skipped')}; relay departure error p99 "
                f"{1e3 * (r['relay_error_p99_s'] or float('nan')):.2f} ms; timing doubts {r['warnings']}")
        print(f"attempt {attempt}: {said}")
        targets = []
        if m.model_following_error_max_m > MF_MAX_M:
            targets.append(f"model-following max over {MF_MAX_M * 1e6:.0f} um")
        if m.tracking_error_max_m > TRK_MAX_M:
            targets.append(f"tracking max over {TRK_MAX_M * 1e6:.0f} um")
        if not targets:
            return
        # A run in which the verdict finds a process not run on time (over 1 % of its ticks skipped, or not run
        # for over 20 ms at once) has the stall's errors, not the controller's: it is run again.
        if r["warnings"]:
            raise Doubtful(f"{said}; {', '.join(targets)}")
        # A tick the slave did not run costs tens of um of model-following error (its motor ran on under the held
        # current: docs/safety.md), so the simulator's targets hold on a clean run without one; a clean run with
        # missed ticks is held to the wide bounds of tests/realtime/test_realtime_demo.py (the SMC still works over the
        # link: 3.7 mm without it) at once, and run again for the targets.
        if missed:
            assert m.model_following_error_max_m <= WIDE_MF_MAX_M and m.tracking_error_max_m <= WIDE_TRK_MAX_M, \
                f"{said}: over the wide bounds ({WIDE_MF_MAX_M * 1e6:.0f} / {WIDE_TRK_MAX_M * 1e6:.0f} um)"
            raise Doubtful(f"{said}; {', '.join(targets)} after {missed} missed slave ticks")
        raise AssertionError(f"{said}: {', '.join(targets)} on a clean run without a missed tick")

    retry_if_doubtful("three hosts", ATTEMPTS, one_run)


def _health_commands(exp) -> set[str]:
    return {shlex.join(_health_argv(exp, role, frm)) for role, frm in CHECK_FROM.items()}


def test_readme_separate_hosts_commands_are_the_tested_ones(tmp_path, monkeypatch, capsys):
    """Every command of docs/deployment.md's "Separate hosts" is one this test file runs, or is run here."""
    from common.lab.cli import main

    text = (ROOT / "docs" / "deployment.md").read_text()
    section = text.split("## Separate hosts", 1)[1].split("\n## ", 1)[0]
    lines = [ln.strip() for block in section.split("```bash")[1:] for ln in block.split("```", 1)[0].splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    exp = load_experiment(EXAMPLE)
    run_here = {shlex.join(exp.argv(role, "three-hosts.scenario.toml")) for role in HOSTS_ROLES} | _health_commands(exp)
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    seen_config = 0
    for ln in lines:
        assert ln.startswith("teleop "), ln
        if ln.startswith("teleop config check "):
            assert main(shlex.split(ln)[1:]) == 0, ln
            seen_config += 1
        elif ln.startswith("teleop certs "):  # the example's TLS identities: made here as the README says
            assert main(shlex.split(ln)[1:]) == 0, ln
        else:
            assert ln in run_here, f"docs/deployment.md command not run by tests/deploy/test_multihost.py: {ln}"
    assert seen_config == 2
    assert (tmp_path / "three-hosts.scenario.toml").read_text() == scenario_text(EXAMPLE)
    shown = capsys.readouterr().out
    for role in HOSTS_ROLES:  # --commands prints exactly the command lines docs/deployment.md lists
        assert shlex.join(exp.argv(role, "three-hosts.scenario.toml")) in shown
