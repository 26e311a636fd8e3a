"""Every command in the README's code blocks is run here, as written (a longer run shortened where said), so the
README cannot rot: a command added to it without a runner here fails ``test_every_readme_command_has_a_runner``.

The offline commands (sim, report, compare, the custom TOML) run in a temp directory with this checkout's
``teleop``; the install line, the demos and ``teleop netem set`` (marker ``realtime``) run from a fresh venv made
by the README's own install line, so it is also shown to install what the demo needs.
"""

from __future__ import annotations

import json
import os
import re
import queue
import shlex
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"


def blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README.read_text(), flags=re.S)


def commands() -> list[str]:
    out = []
    for block in blocks("bash"):
        for line in block.splitlines():
            line = re.sub(r"\s+#\s.*$", "", line).strip()
            if line and not line.startswith("#"):
                out.append(line)
    return out


FRESH_DEMO = "python3 -m venv .venv && .venv/bin/pip install -e '.[demo]' && .venv/bin/teleop demo paper-contact-sine"
FRESH_TESTS = "python3 -m venv .venv && .venv/bin/pip install -e '.[test,cluster]' && .venv/bin/python -m pytest"
INSTALL = "python3 -m venv .venv && .venv/bin/pip install -e '.[demo]' && . .venv/bin/activate"
OFFLINE = (
    "teleop scenarios",
    "teleop sim paper-contact-sine",
    "teleop sim paper-contact-sine --out runs/sine",
    "teleop report runs/sine",
    "teleop compare paper-contact-sine --out runs/cmp",
    "teleop sim my-run.toml --json",
    "teleop sim my-run.toml --set delay.backward.base_s=0.2 --out runs/my-run",
)
DEMO = "teleop demo paper-contact-sine --duration 10 --out runs/demo"
DEMO_REPORT = "teleop report runs/demo"
DEMO_REPLAY = "teleop replay runs/demo"
DEMO_WEB = "teleop demo paper-contact-sine --viz web"
NETEM_SET = ("teleop netem set forward 'uniform base=100ms spread=20ms loss=1%' --experiment ID "
             "--connect tcp/127.0.0.1:PORT")
REALTIME = (FRESH_DEMO, INSTALL, DEMO, DEMO_REPORT, DEMO_REPLAY, DEMO_WEB, NETEM_SET)


def test_every_readme_command_has_a_runner():
    assert sorted(commands()) == sorted(OFFLINE + REALTIME + (FRESH_TESTS,))


def test_readme_test_command_is_what_ci_runs():
    """CI (.ci/run) makes the venv, installs the same extras and runs the same pytest (this file is part of it)."""
    ci = (ROOT / ".ci" / "run").read_text()
    venv, pip, pytest_cmd = FRESH_TESTS.split(" && ")
    assert venv in ci and ".venv/bin/pip install --quiet -e '.[test,cluster]'" in ci
    assert pip == ".venv/bin/pip install -e '.[test,cluster]'"
    assert re.search(r"^\.venv/bin/python -m pytest( \|\| rc=\$\?)?$", ci, flags=re.M), ci
    assert pytest_cmd == ".venv/bin/python -m pytest"


def test_readme_fresh_demo_is_the_install_and_the_demo():
    """The first command is the install line's venv and pip, then the demo of the quick start at its full length."""
    venv, pip, demo = FRESH_DEMO.split(" && ")
    assert INSTALL.startswith(f"{venv} && {pip} && ") and demo == ".venv/bin/teleop demo paper-contact-sine"
    assert DEMO.startswith(demo.removeprefix(".venv/bin/"))


def _teleop(cmd: str, cwd: Path, exe: list[str] | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    argv = shlex.split(cmd)
    assert argv[0] == "teleop"
    exe = exe or [sys.executable, "-m", "common.lab.cli"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([*exe, *argv[1:]], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def test_readme_offline_commands(tmp_path):
    (toml,) = blocks("toml")
    (tmp_path / "my-run.toml").write_text(toml)
    out = {}
    for cmd in OFFLINE:
        r = _teleop(cmd, tmp_path)
        assert r.returncode == 0, (cmd, r.stderr)
        assert "WARNING" not in r.stderr, (cmd, r.stderr)
        out[cmd] = r
    assert "paper-contact-sine" in out["teleop scenarios"].stdout
    assert "model-following error" in out["teleop sim paper-contact-sine"].stdout
    assert (tmp_path / "runs/sine/series.parquet").is_file() and (tmp_path / "runs/sine/report/positions.png").is_file()
    rep = out["teleop report runs/sine"].stdout
    assert "wall at 6 mm" in rep and "SMC: on (equivalent form" in rep
    assert (tmp_path / "runs/cmp/compare_errors.png").is_file()
    doc = json.loads(out["teleop sim my-run.toml --json"].stdout)
    sc = doc["resolved_scenario"]
    assert sc["name"] == "my-run" and sc["environment"]["wall_position_m"] == 0.004 and sc["smc"]["lambda"] == 20.0
    assert doc["warnings"] == [] and doc["contact_force_max_n"] > 1.0
    assert json.loads((tmp_path / "runs/my-run/metrics.json").read_text())["resolved_scenario"]["delay"]["backward"][
        "base_s"] == 0.2


@pytest.mark.realtime
def test_readme_install_demo_and_live_switch(tmp_path):
    # The install line as written, with the clone at ROOT (the venv is made in tmp_path).
    line = INSTALL.replace("'.[demo]'", shlex.quote(f"{ROOT}[demo]"))
    r = subprocess.run(["bash", "-c", f"{line} && command -v teleop && command -v rerun"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    exe = [str(tmp_path / ".venv" / "bin" / "teleop")]

    r = _teleop(FRESH_DEMO.split(" && ")[-1].removeprefix(".venv/bin/") + " --duration 4", tmp_path, exe)
    assert r.returncode == 0, r.stdout + r.stderr  # the README's first command, shortened
    r = _teleop(DEMO.replace("--duration 10", "--duration 4"), tmp_path, exe)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "runs/demo/slave.parquet").is_file() and (tmp_path / "runs/demo/demo.rrd").is_file()
    r = _teleop(DEMO_REPORT, tmp_path, exe)
    assert r.returncode == 0 and "wall at 6 mm" in r.stdout, r.stdout + r.stderr
    r = _teleop(DEMO_REPLAY, tmp_path, exe)  # the simulator on the demo's run, beside it
    assert r.returncode == 0 and "| tracking_error_max_m |" in r.stdout and "replayed from" in r.stdout, \
        r.stdout + r.stderr

    r = _teleop(DEMO_WEB + " --duration 3", tmp_path, exe)  # the README's runs the scenario's 10 s
    assert r.returncode == 0, r.stdout + r.stderr
    assert "web viewer at http://127.0.0.1:" in r.stderr and "?url=rerun%2Bhttp" in r.stderr, r.stderr

    # teleop netem set on a running demo, with the experiment and endpoint the demo prints
    demo = subprocess.Popen([*exe, "demo", "paper-contact-sine", "--duration", "8", "--viz", "none"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(x) for x in demo.stderr], daemon=True)
    reader.start()
    try:
        err, deadline, m = "", time.monotonic() + 60, None
        while m is None and time.monotonic() < deadline and demo.poll() is None:
            try:
                err += lines.get(timeout=1.0)
            except queue.Empty:
                continue
            m = re.search(r"--experiment (\S+) --connect (tcp/127\.0\.0\.1:(\d+))", err)
        assert m, err
        set_cmd = NETEM_SET.replace("ID", m.group(1)).replace("tcp/127.0.0.1:PORT", m.group(2))
        r = _teleop(set_cmd, tmp_path, exe, timeout=60)
        assert r.returncode == 0 and "forward: profile 1 active" in r.stdout, (set_cmd, r.stdout + r.stderr)
        stdout = demo.stdout.read()
        demo.wait(120)
        reader.join(10)
        rest = "".join(lines.queue)
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait(10)
    assert demo.returncode == 0, stdout + err + rest
    assert "profile switch at" in stdout and "uniform base_s=0.1 spread_s=0.02 loss=0.01" in stdout, stdout
