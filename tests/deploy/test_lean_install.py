"""A lean host: ``pip install .`` without extras installs numpy, msgpack and zenoh only (no rerun-sdk, pyarrow,
matplotlib, cryptography), and ``teleop netem|slave|master`` run from it: a short run through the relay on
loopback, the processes' ``--out`` written as CSV (no pyarrow), read back by ``teleop report``.

The venv is made in a temp dir (about 10 s with a pip cache); the run takes about 8 s. Marker ``realtime``.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from retry import judge, retry_if_doubtful

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[2]
EXTRAS_ONLY = ("rerun-sdk", "pyarrow", "matplotlib", "cryptography")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lean(tmp_path_factory):
    venv = tmp_path_factory.mktemp("lean") / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    r = subprocess.run([str(venv / "bin" / "pip"), "install", "--quiet", "--disable-pip-version-check", str(ROOT)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return venv


def _site_packages_mb(venv: Path) -> float:
    (sp,) = (venv / "lib").glob("python3*/site-packages")
    return sum(f.stat().st_size for f in sp.rglob("*") if f.is_file()) / 2**20


def test_base_install_has_no_viewer_recording_or_security_packages(lean):
    r = subprocess.run([str(lean / "bin" / "pip"), "list", "--format=freeze", "--disable-pip-version-check"],
                       capture_output=True, text=True, check=True)
    names = {line.split("==")[0].lower() for line in r.stdout.splitlines()}
    assert {"numpy", "msgpack", "eclipse-zenoh", "teleop-mfc"} <= names, names
    assert not names & set(EXTRAS_ONLY), names & set(EXTRAS_ONLY)
    size = _site_packages_mb(lean)
    print(f"lean install: site-packages {size:.0f} MiB ({len(names)} distributions)")
    assert size < 300, size  # rerun-sdk alone is about 540 MB installed
    for cmd in ("master", "slave", "netem", "router", "sim", "alive", "estop"):
        h = subprocess.run([str(lean / "bin" / "teleop"), cmd, "--help"], capture_output=True, text=True)
        assert h.returncode == 0 and "Example:" in h.stdout, (cmd, h.stderr)
    # the wheel pip built is the compiled one (setup.py) where a C compiler is (CI: required), with no
    # compiler or mypy at run time (build requirements only)
    v = subprocess.run([str(lean / "bin" / "teleop"), "--version"], capture_output=True, text=True, cwd=lean)
    assert v.returncode == 0 and "stale" not in v.stderr, v.stderr
    print(f"lean install: {v.stdout.strip()}")
    assert "mypy" not in names, names
    if os.environ.get("TELEOP_REQUIRE_COMPILED") == "1":
        assert "(compiled build)" in v.stdout, v.stdout


def test_relay_out_is_refused_up_front_without_pyarrow(lean, tmp_path):
    r = subprocess.run([str(lean / "bin" / "teleop"), "netem", "paper-contact-sine", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "needs pyarrow" in r.stderr, r.stderr


ATTEMPTS = 3  # runs, for one whose master and slave were run on time (see the test)


def _lean_run(exe: str, tmp_path: Path):
    from common.lab.runs import load_run

    exp, port = f"lean-{os.getpid()}-{tmp_path.name}", _free_port()
    hub = f"tcp/127.0.0.1:{port}"
    logs = {r: open(tmp_path / f"{r}.log", "wb") for r in ("netem", "slave", "master")}
    procs = {}
    start_at = time.time() + 3.0
    try:
        procs["netem"] = subprocess.Popen([exe, "netem", "paper-contact-sine", "--experiment", exp, "--listen", hub, "--open"],
                                          stdout=logs["netem"], stderr=subprocess.STDOUT)
        for role in ("slave", "master"):
            procs[role] = subprocess.Popen(
                [exe, role, "paper-contact-sine", "--experiment", exp, "--connect", hub, "--open", "--duration", "4",
                 "--start-at", repr(start_at + (0.0005 if role == "slave" else 0.0)), "--out", str(tmp_path)],
                stdout=logs[role], stderr=subprocess.STDOUT)
        for role in ("slave", "master"):
            assert procs[role].wait(60) == 0, (tmp_path / f"{role}.log").read_text()
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
                p.wait(10)
        for fh in logs.values():
            fh.close()
    assert procs["netem"].returncode == 0, (tmp_path / "netem.log").read_text()
    assert (tmp_path / "slave.csv").is_file() and not (tmp_path / "slave.parquet").exists()
    assert "pyarrow is not installed" in (tmp_path / "slave.log").read_text()
    run = load_run(tmp_path)  # the CSV and its metadata sidecar, read by this (full) install
    assert run.scenario is not None and run.scenario["name"] == "paper-contact-sine"
    return run


def test_processes_run_from_the_lean_install(lean, tmp_path):
    """The model-following bound (the wide one of tests/realtime/test_realtime_demo.py) is checked on a run whose loops were
    run on time; a run that misses it with the verdict's timing doubts (common.lab.verdict.timing_doubts: a loop that
    skipped over 1 % of its ticks or was not run for over 20 ms) is said and run again, up to ATTEMPTS, by the
    shared rule (tests/retry.py)."""
    exe = str(lean / "bin" / "teleop")

    def one_run(attempt):
        out = tmp_path / str(attempt)
        out.mkdir()
        run = _lean_run(exe, out)
        # the report on the lean host itself: its tables, without the figures (no matplotlib), and says so
        rep = subprocess.run([exe, "report", str(out)], capture_output=True, text=True, timeout=300)
        assert rep.returncode == 0 and "without figures" in rep.stderr, rep.stdout[-400:] + rep.stderr[-1200:]
        assert (out / "report" / "report.md").is_file() and (out / "report" / "report.json").is_file()
        m = run.metrics()
        doubts = run.timing_doubts()
        said = (f"model-following max {m.model_following_error_max_m * 1e6:.1f} um, "
                f"tracking max {m.tracking_error_max_m * 1e6:.1f} um, window {m.window_start_s:.3f}-"
                f"{m.window_end_s:.3f} s; timing doubts {doubts}")
        print("lean run: " + said)
        assert not m.void and m.contact_force_max_n > 10.0
        judge(m.model_following_error_max_m < 1e-3, doubts, said)

    retry_if_doubtful("lean install run", ATTEMPTS, one_run)
