"""tests/retry.py, the real-time tests' one retry rule: a clean result accepted, a doubtful run run again up to N
times, a clean run out of its bounds failed at once, every run doubtful failed loudly."""

from __future__ import annotations

import pytest

from retry import Doubtful, judge, retry_if_doubtful


def _trials(*outcomes):
    """A trial that plays ``outcomes`` in turn: a value is returned, an exception raised; it records the calls."""
    calls = []

    def trial(attempt):
        calls.append(attempt)
        o = outcomes[attempt]
        if isinstance(o, BaseException):
            raise o
        return o

    return trial, calls


def test_a_clean_result_is_accepted_at_once():
    trial, calls = _trials("ok", "never")
    assert retry_if_doubtful("t", 3, trial) == "ok" and calls == [0]


def test_a_doubtful_run_is_run_again_until_one_is_judged(capsys):
    trial, calls = _trials(Doubtful("skipped 3 % of its ticks"), Doubtful("relay late"), "ok")
    assert retry_if_doubtful("t", 3, trial) == "ok" and calls == [0, 1, 2]
    out = capsys.readouterr().out
    assert "attempt 0: skipped 3 % of its ticks (run again)" in out and "attempt 1: relay late" in out


def test_a_clean_run_out_of_its_bounds_fails_at_once_naming_the_doubtful_ones():
    trial, calls = _trials(Doubtful("stalled 40 ms"), AssertionError("model-following 2 mm"), "ok")
    with pytest.raises(AssertionError, match=r"(?s)model-following 2 mm.*attempt 0: stalled 40 ms"):
        retry_if_doubtful("t", 3, trial)
    assert calls == [0, 1]


def test_every_run_doubtful_fails_loudly():
    trial, calls = _trials(Doubtful("a"), Doubtful("b"))
    with pytest.raises(pytest.fail.Exception, match=r"(?s)t: every one of 2 runs was doubtful.*attempt 0: a.*attempt 1: b"):
        retry_if_doubtful("t", 2, trial)
    assert calls == [0, 1]


def test_other_errors_are_not_retried():
    trial, calls = _trials(KeyError("error"), "ok")
    with pytest.raises(KeyError):
        retry_if_doubtful("t", 3, trial)
    assert calls == [0]


def test_no_attempt_is_refused():
    with pytest.raises(ValueError, match="at least 1"):
        retry_if_doubtful("t", 0, lambda a: "ok")


def test_judge():
    judge(True, ["skipped"], "within")  # within its bounds: accepted whatever its doubts
    with pytest.raises(Doubtful, match="max 2 mm; doubtful: skipped 3 %; late relay"):
        judge(False, ["skipped 3 %", "late relay"], "max 2 mm")
    with pytest.raises(Doubtful, match="doubtful: 4 slave ticks missed"):
        judge(False, "4 slave ticks missed", "max 2 mm")
    with pytest.raises(AssertionError, match="max 2 mm: out of its bounds on a clean run"):
        judge(False, [], "max 2 mm")
