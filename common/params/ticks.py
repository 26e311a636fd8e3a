"""Seconds to ticks: the one rounding of a duration onto the tick grid.

    n = round(t / T)                    seconds_to_ticks(t, T)
    n = max(1, round(t / T))            at_least_one_tick(t, T): a time a monitor waits, never zero ticks
    n = max(0, ceil(t / T - 1e-9))      first_tick_at(t, T): the first tick at or after the instant t (an event
                                        due at t, a change of the wall, a fault's window; 1e-9 of a period
                                        forgives the rounding of t = n T)

Python's round (half to even), as every component has used it: the series are bit-identical to the ones before
this helper existed.
"""

import math


def seconds_to_ticks(duration_s: float, period_s: float) -> int:
    return int(round(duration_s / period_s))


def at_least_one_tick(duration_s: float, period_s: float) -> int:
    return max(1, int(round(duration_s / period_s)))


def first_tick_at(time_s: float, period_s: float) -> int:
    return max(0, math.ceil(time_s / period_s - 1e-9))
