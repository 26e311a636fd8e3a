"""Nothing silently ignored (issue 22, item 6): every time, list and count has an upper bound with its reason,
and a real-time run refuses a scenario's [faults] table instead of running without it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from common.lab.harness.demo_run import run_demo
from common.params.schema import ScenarioError
from conftest import scenario

ROOT = Path(__file__).resolve().parents[2]

FAULTS = """
name = "with-faults"
[[faults.events]]
kind = "slave_stall"
start_s = 2.0
duration_s = 0.5
"""


@pytest.mark.parametrize("override, names, reason", [
    ("link.playout_window_s=1e12", "link.playout_window_s", "the window is their bound"),
    ("link.playout_window_s=61", "link.playout_window_s", "(0, 60] s"),
    ("link.playout_release_s=1e9", "link.playout_release_s", "longest playout window"),
    ("link.playout_headroom_s=100", "link.playout_headroom_s", "longest playout window"),
    ("safety.command_watchdog_s=1e6", "safety.command_watchdog_s", "at most 86400 s (a day)"),
    ("delay.forward.base_s=1e7", "delay.forward.base_s", "at most 86400 s (a day)"),
    ("drive.setpoint_watchdog_s=1e30", "drive.setpoint_watchdog_s", "at most 86400 s"),
    ("delay.forward.seed=18014398509481984", "delay.forward.seed", "2**53"),
    ("estimator.min_samples=10000000000", "estimator.min_samples", "no run reaches"),
    ("reference.amplitudes_m=[" + ",".join(["0.0"] * 10_001) + "]", "reference.amplitudes_m",
     "at most 10000 entries"),
])
def test_every_time_list_and_count_has_an_upper_bound_with_its_reason(override, names, reason):
    with pytest.raises(ScenarioError) as e:
        scenario("paper-contact-sine", override)
    assert str(e.value).startswith(names) and reason in str(e.value), str(e.value)


def test_playout_window_in_ticks_is_bounded_at_high_rates():
    scenario("paper-contact-sine", "link.playout_window_s=60")  # 60 000 ticks at 1 kHz: the limit
    with pytest.raises(ScenarioError, match=r"link.playout_window_s: 10 s at run.rate_hz 10000 is 100000 ticks"):
        scenario("paper-contact-sine", "run.rate_hz=10000", "run.duration_s=2", "link.playout_window_s=10")


def test_bounds_leave_the_built_in_values_alone():
    s = scenario("paper-contact-sine", "link.playout_window_s=30", "safety.command_watchdog_s=0.2")
    assert s.link.playout_window_s == 30.0


@pytest.mark.parametrize("role", ["slave", "master", "netem"])
def test_real_time_roles_refuse_a_faults_table_naming_it(tmp_path, role):
    f = tmp_path / "f.toml"
    f.write_text(FAULTS)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TELEOP_PURE_PYTHON": "1"}
    r = subprocess.run([sys.executable, "-m", "common.lab.cli", role, str(f), "--experiment", "bounds-test",
                        "--duration", "1"], capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "faults.events" in r.stderr and "[faults]" in r.stderr and "teleop sim" in r.stderr, r.stderr
    assert "experiment bounds-test, epoch" not in r.stderr  # refused before the loop


def test_demo_refuses_a_faults_table_before_starting_anything(tmp_path):
    f = tmp_path / "f.toml"
    f.write_text(FAULTS)
    with pytest.raises(ScenarioError, match=r"faults.events: .*slave_stall.*`teleop demo`.*teleop sim"):
        run_demo(str(f), out=tmp_path / "out", compare_sim=False)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    # the same scenario without its table runs in a real-time role: --set removes it
    s = scenario(str(f), "faults.events=[]")
    assert s.faults.events == ()


@pytest.mark.parametrize("role, args, reason", [
    ("slave", ["--spin-us", "1e9"], "keeps the loop's core busy"),
    ("master", ["--batch", "0"], "telemetry writer"),
    ("slave", ["--duration", "1e12"], "use --forever"),
    ("netem", ["--status-window", "1e9"], "not an integer"),
    ("netem", ["--status-window", "2000000"], "in memory"),
])
def test_run_options_have_upper_bounds_with_their_reason(role, args, reason, capsys):
    from common.lab import cli

    with pytest.raises(SystemExit) as e:
        cli.main([role, "paper-contact-sine", "--experiment", "bounds-test", *args])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert args[0] in err and reason in err, err
