"""Bounds on what a delay profile may ask for, and a linear-time word splitter for the one-line syntax.

A relay holds every packet for its delay, so an unbounded delay is an unbounded queue; these bounds
are applied to every profile the relay runs (its start-up profiles and every ``teleop netem set``):

    base_s, spread_s, jitter_s (and a segment's)     finite, 0 <= x <= MAX_DELAY_S (10 s)
    a trace's delays                                 finite, 0 <= d <= MAX_DELAY_S
    correlation, loss, duplicate, ge_* (segments' loss)   in [0, 1] (common.params already checks it)
    a schedule's segment start_s                     finite, <= MAX_SEGMENT_START_S (1 day)
    a spec (the one-line text)                       at most MAX_SPEC_BYTES (4096) bytes of UTF-8

:func:`split_words` splits a spec as POSIX ``shlex.split`` does (whitespace between words; '...' literal;
"..." with backslash escapes of \\ and " only; a backslash outside quotes escapes the next character) in one
pass over the characters, appending to lists (``shlex`` grows each token by string concatenation, which
is quadratic in a long token: 300 kB took 1.1 s).
"""

from __future__ import annotations

import math

from common.params.link import DelayParams
from common.params.schema import ScenarioError
from common.trace_file import load_trace

MAX_DELAY_S = 10.0
MAX_SEGMENT_START_S = 86400.0
MAX_SPEC_BYTES = 4096
_DQ_ESCAPES = frozenset('\\"')


def check_spec_size(text: str, where: str = "profile") -> None:
    n = len(text.encode("utf-8", "surrogatepass"))
    if n > MAX_SPEC_BYTES:
        raise ScenarioError(f"{where}: the profile spec is {n} bytes, at most {MAX_SPEC_BYTES} are accepted")


def split_words(text: str, where: str = "profile") -> list[str]:
    """shlex.split(text) (POSIX mode, no comments), in linear time; ScenarioError on an unclosed quote."""
    words: list[str] = []
    cur: list[str] = []
    in_word = False
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            if in_word:
                words.append("".join(cur))
                cur, in_word = [], False
            i += 1
        elif c == "'":
            j = text.find("'", i + 1)
            if j < 0:
                raise ScenarioError(f"{where}: no closing quotation (')")
            cur.append(text[i + 1:j])
            in_word = True
            i = j + 1
        elif c == '"':
            i += 1
            while True:
                if i >= n:
                    raise ScenarioError(f'{where}: no closing quotation (")')
                c = text[i]
                if c == '"':
                    i += 1
                    break
                if c == "\\" and i + 1 < n and text[i + 1] in _DQ_ESCAPES:
                    cur.append(text[i + 1])
                    i += 2
                else:
                    cur.append(c)
                    i += 1
            in_word = True
        elif c == "\\":
            if i + 1 >= n:
                raise ScenarioError(f"{where}: no escaped character after the final backslash")
            cur.append(text[i + 1])
            in_word = True
            i += 2
        else:
            cur.append(c)
            in_word = True
            i += 1
    if in_word:
        words.append("".join(cur))
    return words


def _delay(value: float, key: str) -> None:
    if not (math.isfinite(value) and 0.0 <= value <= MAX_DELAY_S):
        raise ScenarioError(f"{key}: must be between 0 and {MAX_DELAY_S:g} s, got {value!r}")


def check_bounds(params: DelayParams, where: str = "profile") -> DelayParams:
    """ScenarioError naming the key if a delay is outside [0, MAX_DELAY_S] or a probability outside [0, 1]."""
    for key in ("base_s", "spread_s", "jitter_s"):
        _delay(getattr(params, key), f"{where}.{key}")
    for key in ("correlation", "loss", "duplicate", "ge_p", "ge_r", "ge_loss_good", "ge_loss_bad"):
        v = getattr(params, key)
        if not (0.0 <= v <= 1.0):
            raise ScenarioError(f"{where}.{key}: must be in [0, 1], got {v!r}")
    for i, seg in enumerate(params.segments):
        w = f"{where}.segments[{i}]"
        for key in ("base_s", "spread_s", "jitter_s"):
            _delay(getattr(seg, key), f"{w}.{key}")
        if not (0.0 <= seg.loss <= 1.0):
            raise ScenarioError(f"{w}.loss: must be in [0, 1], got {seg.loss!r}")
        if not (math.isfinite(seg.start_s) and seg.start_s <= MAX_SEGMENT_START_S):
            raise ScenarioError(f"{w}.start_s: must be at most {MAX_SEGMENT_START_S:g} s, got {seg.start_s!r}")
    if params.kind == "trace":
        tr = load_trace(params.trace_path)
        worst = max(tr.delays_s) if tr.delays_s else 0.0
        if worst > MAX_DELAY_S:
            raise ScenarioError(f"{where}.trace_path: the trace has a delay of {worst:g} s, more than "
                                f"{MAX_DELAY_S:g} s")
    return params
