"""[run]: the run's length and rate, and what a run may take of this machine.

    T = 1 / rate_hz (``period_s``), ticks = round(duration_s x rate_hz); the metrics window starts at
    metrics_start_s. A run whose series would not fit in half this machine's memory is refused at load.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.params.schema import ScenarioError, _f, _non_negative, _positive

MAX_RATE_HZ = 100_000.0  # a tick of 10 us: below it neither the Python loops nor the simulator's plant substeps keep up
SIM_BYTES_PER_TICK = 2000  # a bound on the lockstep simulator's peak memory per tick: each station's row of a tick is
# kept packed (8 B a value, in one bytes object) until the run ends, then joined into the columns' arrays, and the
# metrics come after: within 1 kB a tick for a scripted run (25 columns), 2 kB for a bilateral run (52)


def _rate(v: float) -> str | None:
    return None if 0 < v <= MAX_RATE_HZ else f"must be in (0, {MAX_RATE_HZ:g}] Hz (the paper's rate is 1000)"


def memory_limit_bytes() -> int:
    """What a run may take: half of this machine's physical memory."""
    import os

    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")) // 2
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def check_run_size(run: "RunParams") -> None:
    """Refuse, before anything is allocated, a run whose series would not fit: duration_s x rate_hz ticks of
    SIM_BYTES_PER_TICK each against :func:`memory_limit_bytes`."""
    need = run.duration_s * run.rate_hz * SIM_BYTES_PER_TICK
    limit = memory_limit_bytes()
    if need > limit:
        raise ScenarioError(
            f"run.duration_s: {run.duration_s:g} s at run.rate_hz {run.rate_hz:g} is {run.duration_s * run.rate_hz:.3g} "
            f"ticks, about {need / 1e9:.3g} GB in the simulator ({SIM_BYTES_PER_TICK} B a tick), more than the "
            f"{limit / 1e9:.3g} GB allowed here (half the machine's memory); shorten the run or lower the rate")


@dataclass(frozen=True)
class RunParams:
    duration_s: float = _f(10.0, _positive, own_bound=True)  # check_run_size: by memory
    rate_hz: float = _f(1000.0, _rate)
    metrics_start_s: float = _f(1.0, _non_negative)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def ticks(self) -> int:
        return int(round(self.duration_s * self.rate_hz))
