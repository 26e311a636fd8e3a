"""One retry rule for the real-time tests: run a doubtful trial again, never a clean one that misses its bounds.

A trial is one real-time run and its test's checks of it. :func:`retry_if_doubtful` runs ``trial(attempt)`` up to
``attempts`` times:

- it returns: the run is accepted and its result returned;
- it raises :class:`Doubtful`: the run missed a bound (or could not be compared) and the run itself says why
  its numbers may be the machine's rather than the code's (the verdict's warnings: skipped ticks, a process not
  run for over 20 ms, a late relay; or ticks the slave missed, whose held current moves the errors). It is said
  and run again;
- it raises anything else (an AssertionError: a clean run out of its bounds, or a check that holds on every
  run): the test fails at once, the earlier doubtful runs named in the message;
- every run was doubtful: the test fails, each run's reason listed. A test never passes on doubtful runs alone.

:func:`judge` is the usual last step of a trial: within its bounds it returns; out of them it raises
:class:`Doubtful` if the run had doubts, else AssertionError. The bounds are each test's own.
"""

from __future__ import annotations

from typing import Callable, Sequence, TypeVar

import pytest

T = TypeVar("T")


class Doubtful(Exception):
    """A run whose numbers may be the machine's, not the code's: the message says why (run it again)."""


def judge(within: bool, doubts: Sequence[str] | str | None, said: str) -> None:
    """Accept a run within its bounds; out of them, a run with ``doubts`` is Doubtful and a clean one fails."""
    if within:
        return
    if doubts:
        raise Doubtful(f"{said}; doubtful: {doubts if isinstance(doubts, str) else '; '.join(doubts)}")
    raise AssertionError(f"{said}: out of its bounds on a clean run")


def retry_if_doubtful(label: str, attempts: int, trial: Callable[[int], T]) -> T:
    """``trial(attempt)`` for attempt 0, 1, ... until one is not Doubtful (module docstring)."""
    if attempts < 1:
        raise ValueError(f"{label}: attempts must be at least 1, not {attempts}")
    seen: list[str] = []
    for attempt in range(attempts):
        try:
            return trial(attempt)
        except Doubtful as e:
            seen.append(f"attempt {attempt}: {e}")
            print(f"{label}: {seen[-1]} (run again)" if attempt + 1 < attempts else f"{label}: {seen[-1]}")
        except AssertionError as e:
            if seen:
                raise AssertionError(f"{e}\n(earlier doubtful runs of {label}:\n" + "\n".join(seen) + ")") from e
            raise
    pytest.fail(f"{label}: every one of {attempts} runs was doubtful, none judged:\n" + "\n".join(seen))
