"""master/operator_input.py: a person's irregular input as a bounded, step-free, deterministic 1 kHz target."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from common.messages import OperatorSample
from master.operator_input import LiveTarget, OperatorInputFilter

T = 1e-3
V, A = 0.15, 3.0


def _filter(x0: float = 0.0, timeout_s: float = 0.25) -> OperatorInputFilter:
    return OperatorInputFilter(T, V, A, timeout_s, -0.05, 0.05, x0)


def _run(f: OperatorInputFilter, samples: dict[int, list[float]], ticks: int) -> np.ndarray:
    out, n = [], 0
    for k in range(ticks):
        for x in samples.get(k, ()):
            f.offer(OperatorSample(n, 1, 1e12 + k, x))
            n += 1
        out.append(f.update(k))
    return np.asarray(out)


def _irregular(ticks: int, rate_hz: tuple[float, float], signal, seed: int) -> dict[int, list[float]]:
    rng = random.Random(seed)
    s: dict[int, list[float]] = {}
    t = 0.0
    while t < ticks * T:
        s.setdefault(int(t / T), []).append(signal(t))
        t += 1.0 / rng.uniform(*rate_hz)
    return s


def test_bounded_speed_and_acceleration_no_step_and_it_reaches_the_goal():
    f = _filter()
    x = _run(f, {k: [0.04] for k in range(0, 2000, 16)}, 2000)  # the page repeats its target at 60 Hz
    v = np.diff(x) / T
    a = np.diff(v) / T
    assert np.max(np.abs(v)) <= V * (1 + 1e-12)
    assert np.max(np.abs(a)) <= A * (1 + 1e-9)
    assert np.max(np.abs(np.diff(x))) <= V * T * (1 + 1e-12)  # never a jump
    assert abs(x[-1] - 0.04) < 1e-9 and x.max() <= 0.04 + 1e-6  # there, without overshoot


def test_follows_an_irregular_60_to_240_hz_drag_closely():
    sig = lambda t: 0.03 * math.sin(2 * math.pi * 0.5 * t)  # noqa: E731  (30 mm, 0.5 Hz: a hand's drag)
    f = _filter()
    x = _run(f, _irregular(4000, (60.0, 240.0), sig, 1), 4000)
    truth = np.array([sig(k * T) for k in range(4000)])
    err = np.abs(x - truth)[500:]
    assert err.max() < 2e-3, err.max()  # lag of the browser's rate and the filter, no more
    v = np.diff(x) / T
    assert np.max(np.abs(np.diff(v) / T)) <= A * (1 + 1e-9)


def test_deterministic_in_the_samples_and_their_ticks():
    s = _irregular(3000, (60.0, 240.0), lambda t: 0.02 * math.sin(7 * t), 2)
    a, b = _run(_filter(), s, 3000), _run(_filter(), s, 3000)
    assert a.tobytes() == b.tobytes()


def test_held_on_loss_then_a_soft_stop_after_the_timeout():
    f = _filter(timeout_s=0.1)
    x = _run(f, {k: [0.04] for k in range(0, 20, 5)}, 1500)  # a far goal, then the browser gone (tick 15)
    assert f.losses == 1 and f.lost
    v = np.diff(x) / T
    k_lost = 15 + 100
    assert abs(v[k_lost - 2]) > 0.1  # still on its way to the last goal at the timeout
    assert np.max(np.abs(np.diff(v) / T)) <= A * (1 + 1e-9)  # the stop is soft
    assert x[-1] < 0.04 - 1e-3  # stopped short of it, at the braking distance
    assert np.all(np.abs(v[-200:]) < 1e-9)  # at rest
    assert x[-1] == pytest.approx(x[-200], abs=1e-12)  # and held there
    for k in range(1500, 2500):  # input back: it follows again
        if k % 16 == 0:
            f.offer(OperatorSample(k, 1, 5e12 + k, 0.0))
        f.update(k)
    assert f.position_m == pytest.approx(0.0, abs=1e-9) and not f.lost


def test_a_pointer_held_still_holds_the_target_and_a_steady_drag_is_followed_at_the_browsers_rate():
    f = _filter()
    # 30 mm/s, a sample every 16 or 17 ms with its browser time, then held still (repeated samples)
    samples: dict[int, list[float]] = {}
    tb: dict[int, float] = {}
    k = 0
    while k < 3000:
        x = 0.03 * min(k, 1000) * T
        samples[k] = [x]
        tb[k] = 1e12 + k
        k += 16 + (k // 16) % 2
    out = []
    n = 0
    for k in range(3000):
        for x in samples.get(k, ()):
            f.offer(OperatorSample(n, 1, tb[k], x))
            n += 1
        out.append(f.update(k))
    out = np.asarray(out)
    drag = np.array([0.03 * min(k, 1000) * T for k in range(3000)])
    # behind the continuous pointer by at most what it moves between two samples (30 mm/s x 17 ms), and on the
    # newest sample before the next one arrives: carried at the pointer's speed, not braking to rest between
    assert np.max(np.abs(out - drag)[200:950]) < 0.03 * 0.017
    v = np.diff(out) / T
    assert np.min(v[200:950]) > 0.3 * 0.03  # it does not brake to rest between two samples
    assert np.max(out) < 0.03 + 0.3e-3  # past the stop by less than the drag's travel in 10 ms
    assert abs(out[-1] - 0.03) < 1e-9  # then on it, held


def test_clamped_to_the_soft_limits_and_stale_samples_refused():
    f = _filter()
    assert f.offer(OperatorSample(0, 1, 1e12, 0.2)) and f.clamped == 1 and f.goal_m == 0.05
    assert not f.offer(OperatorSample(0, 1, 1e12, 0.01)) and f.stale == 1
    for k in range(3000):
        if k % 16 == 0:
            f.offer(OperatorSample(k + 1, 1, 1e12 + k, 0.2))
        f.update(k)
    assert f.position_m == pytest.approx(0.05, abs=1e-9) and f.position_m <= 0.05


def test_live_target_extrapolates_within_the_period():
    f = _filter()
    live = LiveTarget(f)
    f.offer(OperatorSample(0, 1, 0.0, 0.01))
    for k in range(50):
        live.tick(k)
    t = 49 * T
    assert live.position(t) == f.position_m
    assert live.position(t + 0.5 * T) == pytest.approx(f.position_m + 0.5 * T * f.velocity_m_per_s)
    assert (live.velocity(t + T) - live.velocity(t)) / T == pytest.approx(f.acceleration_m_per_s2)


def test_another_console_is_refused_while_this_ones_input_is_live_and_taken_once_it_is_lost():
    """Console A (epoch 7) sends; console B (epoch 9, numbering from 0) is refused while A is live; A stops (its
    tab closed), its input is lost after the timeout, and B is taken from its first sample on, numbers from 0."""
    f = _filter(timeout_s=0.05)
    for k in range(100):
        if k % 10 == 0:
            assert f.offer(OperatorSample(k, 7, 1e12 + k, 0.01))
        if k % 10 == 5:
            assert not f.offer(OperatorSample(k, 9, 1e12 + k, -0.02))
        f.update(k)
    assert f.foreign == 10 and f.consoles == 1 and abs(f.goal_m - 0.01) < 1e-12
    k = 100
    while not f.lost:  # A is silent from tick 91 on
        f.update(k)
        k += 1
    assert k - 91 > 50
    assert f.offer(OperatorSample(0, 9, 1e12 + k, -0.02)) and f.consoles == 2 and f.goal_m == -0.02
    f.update(k)
    assert not f.lost and f.offer(OperatorSample(1, 9, 1e12 + k + 1, -0.021))
    assert not f.offer(OperatorSample(500, 7, 1e12 + k + 1, 0.03)) and f.foreign == 11  # A again: B is live now
