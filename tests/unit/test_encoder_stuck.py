"""The encoder's plausibility (slave/encoder_plausibility.py): the range of the filtered applied force since the
encoder last counted, once it has stood for ``encoder_stuck_time_s``, above ``encoder_stuck_force_n`` is
``encoder_stuck``; a count or a reset starts the window again, a gap does not (the drive held its force)."""

from __future__ import annotations

import random

from common.params.safety import SafetyParams
from common.params.ticks import at_least_one_tick
from slave.encoder_plausibility import FORCE_FILTER_S, EncoderPlausibility
from slave.monitor import TORQUE_OFF_TRIPS, TRIP_ENCODER_STUCK

T = 1e-3
K_N = 20.0  # N/A
P = SafetyParams()  # 10 N, 3 ms
HELD = at_least_one_tick(P.encoder_stuck_time_s, T)


def _check() -> EncoderPlausibility:
    return EncoderPlausibility(K_N, T, P.encoder_stuck_force_n, HELD)


def _first_trip(check: EncoderPlausibility, readings, currents, gaps=None) -> int | None:
    for k, (x, i) in enumerate(zip(readings, currents)):
        if check.check(x, i, 1 if gaps is None else gaps[k]):
            return k
    return None


def _reference(readings, currents, gaps) -> int | None:
    """The same judgement, recomputed from its definition on a timeline of periods: each tick's filtered force
    is the force over the periods since the tick before (held over a gap); at each tick, the range of the
    forces of the periods from the last change of the reading up to ``HELD`` periods ago."""
    alpha = T / FORCE_FILTER_S
    ff = None
    per_period: list[float] = []  # the filtered force of each period, from the first tick's on
    start = 0  # the period of the last change of the reading
    for k, (x, i) in enumerate(zip(readings, currents)):
        f = K_N * i
        ff = f if ff is None else ff + (1.0 - (1.0 - alpha) ** gaps[k]) * (f - ff)
        per_period += [ff] * (gaps[k] if k else 1)
        now = len(per_period) - 1
        if k == 0 or x != readings[k - 1]:
            start = now
            continue
        if now - HELD < start:
            continue
        window = per_period[start:now - HELD + 1]
        if max(window) - min(window) > P.encoder_stuck_force_n:
            return k
    return None


def test_a_force_ramp_the_encoder_does_not_count_through_trips():
    """2 N a tick on a still reading: the filtered range passes 10 N at tick 6, stands 3 periods: trip at 9."""
    trip = _first_trip(_check(), [0.003] * 40, [0.1 * k for k in range(40)])
    assert trip == 9 and TRIP_ENCODER_STUCK in TORQUE_OFF_TRIPS


def test_chatter_within_a_count_and_an_encoder_that_counts_do_not_trip():
    check = _check()  # from rest, +-10 N alternating (a coarse encoder's chatter): filtered to +-3.3 N
    assert _first_trip(check, [0.003] * 400, [0.0] + [0.5 * (-1) ** k for k in range(399)]) is None
    assert 6.0 < check.peak_n < 9.0, check.peak_n
    moving = [0.003 + 1e-6 * (k // 5) for k in range(400)]  # a count every 5 ticks under a 2 N a tick ramp
    assert _first_trip(_check(), moving, [0.1 * k for k in range(400)]) is None


def test_a_gap_goes_on_with_the_force_held_and_a_reset_starts_anew():
    x = [0.003] * 40
    ramp = [0.1 * k for k in range(40)]
    gaps = [1] * 40
    gaps[7] = 5  # 4 ticks not run at 12-14 N of range: it stood through them
    assert _first_trip(_check(), x, ramp, gaps) == 7
    check = _check()
    for k in range(8):
        assert not check.check(0.003, 0.1 * k, 1)
    check.reset()
    assert _first_trip(check, x, [0.7 + 0.1 * k for k in range(40)]) == 9  # from the reset on


def test_the_judgement_is_its_definition_on_random_sequences():
    rng = random.Random(7)
    for _ in range(300):
        n = 60
        readings, x = [], 0.0
        for _k in range(n):
            if rng.random() < 0.1:
                x += 1e-6
            readings.append(x)
        currents = [rng.uniform(-1.0, 1.0) for _k in range(n)]
        gaps = [1 if rng.random() < 0.9 else rng.randint(2, 4) for _k in range(n)]
        gaps[0] = 1
        assert _first_trip(_check(), readings, currents, gaps) == _reference(readings, currents, gaps)
