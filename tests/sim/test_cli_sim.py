"""teleop sim as a user runs it: a real subprocess, JSON out, files written."""

import json
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

KEYS = {"model_following_error_max_m", "model_following_error_rms_m", "tracking_error_max_m",
        "tracking_error_rms_m", "contact_force_max_n", "duration_s", "ticks", "wall_time_s"}


def teleop(*args):
    return subprocess.run([sys.executable, "-m", "common.lab.cli", *args], capture_output=True, text=True, timeout=120)


def test_sim_json_and_outputs(tmp_path):
    r = teleop("sim", "paper-contact-sine", "--set", "run.duration_s=3", "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert KEYS <= set(out)
    assert out["ticks"] == 3000 and out["model_following_error_max_m"] < 50e-6
    table = pq.read_table(tmp_path / "series.parquet")
    assert table.num_rows == 3000
    for col in ("time_s", "x_master", "x_slave", "x_virtual", "i_command", "u_smc", "dob_estimate", "f_env",
                "delay_forward", "delay_backward"):
        assert col in table.column_names
    assert json.loads((tmp_path / "metrics.json").read_text())["ticks"] == 3000


def test_sim_no_smc_csv(tmp_path):
    r = teleop("sim", "paper-contact-sine", "--no-smc", "--set", "run.duration_s=3", "--out", str(tmp_path),
               "--format", "csv", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["smc"] is False
    assert (tmp_path / "series.csv").read_text().splitlines()[0].startswith("time_s,")


def test_bad_key_is_refused_with_its_name():
    r = teleop("sim", "paper-contact-sine", "--set", "plant.mas_kg=1")
    assert r.returncode == 2
    assert "unknown key plant.mas_kg" in r.stderr


def test_help_shows_an_example():
    r = teleop("sim", "--help")
    assert r.returncode == 0 and "Example:" in r.stdout


BILATERAL_KEYS = {"force_feedback_error_rms_n", "force_feedback_error_max_n", "environment_force_max_n",
                  "stiffness_estimate_n_per_m", "damping_estimate_n_s_per_m", "wall_position_estimate_m",
                  "estimate_converged_s", "master_penetration_max_m", "stable", "feedback_mode"}


def test_sim_bilateral_json_in_every_feedback_mode(tmp_path):
    """The bilateral built-ins run with the model feedback by default; --set feedback.mode selects the others."""
    for mode in ("model", "direct", "none"):
        # 3 s: the sine as the approach (the exploratory approach and the window after it would take 4.1 s)
        args = ["sim", "bilateral-contact-sine", "--set", "run.duration_s=3", "--set", "operator.approach=false", "--set", "run.metrics_start_s=1.0", "--json"]
        if mode != "model":
            args += ["--set", f"feedback.mode={mode}"]
        if mode == "none":
            args += ["--out", str(tmp_path)]
        r = teleop(*args)
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert KEYS | BILATERAL_KEYS <= set(out) and out["feedback_mode"] == mode
        assert out["stiffness_estimate_n_per_m"] == pytest.approx(5000.0, rel=0.05)
        assert out["stable"] is (mode != "direct")
    table = pq.read_table(tmp_path / "series.parquet")
    for col in ("x_device", "f_rendered", "f_estimate", "k_estimate", "k_std", "xw_estimate", "xw_std", "k_rendered",
                "xw_rendered", "k_env", "x_wall"):
        assert col in table.column_names
    assert not (set(BILATERAL_KEYS) & set(json.loads(teleop("sim", "paper-contact-sine", "--set", "run.duration_s=2",
                                                            "--json").stdout)))


def test_sim_says_which_delays_were_played_and_why():
    """Issue 26 item 7: a 100 +- 20 ms profile plays at about 120 ms; the summary says so and why, not only the
    report. A constant 100 ms plays at 100 ms."""
    r = teleop("sim", "paper-contact-sine-variable", "--set", "run.duration_s=3")
    assert r.returncode == 0, r.stderr
    (line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("  played delay")]
    p50 = float(line.split("forward p50 ")[1].split(" ms")[0])
    assert 115.0 <= p50 <= 121.0, line
    assert "each receiver plays at the largest delay of the last 5 s (link.playout_window_s)" in line
    assert ("after a switch to a shorter delay it comes down by 1 ms per 1 s once the longer one has left the "
            "window (faster: --set link.playout_release_s=0.05)") in line
    r = teleop("sim", "paper-contact-sine", "--set", "run.duration_s=3")
    assert "played delay           forward p50 100.0 ms (max 100.0 ms), backward p50 100.0 ms" in r.stdout, r.stdout


def test_replay_takes_only_a_processes_run(tmp_path):
    """teleop replay runs the simulator on a real-time run's directory; a simulator's own run is refused (exit 2,
    saying what it is), and so is a directory that holds no run (tests/realtime/test_realtime_demo.py replays a
    demo's)."""
    assert teleop("sim", "paper-free-sine", "--set", "run.duration_s=2", "--out", str(tmp_path / "sim")).returncode == 0
    r = teleop("replay", str(tmp_path / "sim"))
    assert r.returncode == 2 and "a sim run" in r.stderr, r.stderr
    r = teleop("replay", str(tmp_path / "none"))
    assert r.returncode == 2 and "no such run" in r.stderr, r.stderr
