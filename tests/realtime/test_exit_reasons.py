"""Every non-zero exit leaves a line naming why (issue 22, item 7), also under `teleop demo`."""

from __future__ import annotations

import signal

import pytest

from common.lab.commands.demo import finish
from common.lab.harness.demo_run import run_demo
from common.exit_reasons import exit_reason, last_line


def test_exit_reason_names_the_signal_the_code_and_the_last_words(tmp_path):
    log = tmp_path / "slave.log"
    log.write_text("teleop slave: experiment x\nTraceback (most recent call last):\n  File ...\n"
                   "OSError: [Errno 30] Read-only file system: '/x'\n\n")
    assert exit_reason("slave", 0, log) is None
    assert exit_reason("slave", 1, log) == ("the slave exited with code 1: OSError: [Errno 30] Read-only file "
                                            f"system: '/x' (log {log})")
    assert exit_reason("master", -signal.SIGKILL) == "the master was killed by SIGKILL"
    assert exit_reason("netem", None).startswith("the netem had not exited")
    empty = tmp_path / "empty.log"
    empty.write_bytes(b"")
    assert "(its log says nothing)" in exit_reason("router", 2, empty)
    assert last_line(tmp_path / "missing.log") == ""
    big = tmp_path / "big.log"
    big.write_text("x" * 100_000 + "\nlast words\n")
    assert last_line(big) == "last words"


def test_finish_prints_the_reasons_and_an_error_on_stderr(capsys):
    summary = {"void": False, "exit_codes": {"slave": 1, "master": 0}, "error": "no slave series",
               "exit_reasons": {"slave": "the slave exited with code 1: boom"}, "scenario": "s", "topology": "peer",
               "experiment": "e"}
    assert finish(summary, as_json=True) == 1
    err = capsys.readouterr().err
    assert "teleop demo: the slave exited with code 1: boom" in err and "teleop demo: ERROR: no slave series" in err


@pytest.mark.realtime
def test_demo_names_why_a_child_failed(tmp_path, capsys):
    bad = tmp_path / "not-a-dir"
    bad.write_text("")
    s = run_demo("paper-contact-sine", duration=1.0, out=tmp_path / "out", compare_sim=False, startup_s=1.5,
                 extra={"slave": ["--out", str(bad / "out")]})  # cannot be made: a file is in the way
    assert s["exit_codes"]["slave"] not in (0, None), s["exit_codes"]
    why = s["exit_reasons"]["slave"]
    assert why.startswith(f"the slave exited with code {s['exit_codes']['slave']}: ") and "not-a-dir" in why, why
    finish(s, as_json=True)
    assert f"teleop demo: {why}" in capsys.readouterr().err
