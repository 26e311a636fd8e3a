"""benchmarks.spin_choice's model: a wake-up latency L gives lateness max(0, L - s) and spin max(0, s - L)."""

from __future__ import annotations

import math

from benchmarks.spin_choice import predicted


def test_lateness_and_spin_cpu_from_wake_latencies():
    L = [0.0, 10e-6, 40e-6, 40e-6, 2e-3]  # the last: more than a period, no spin changes it (left out)
    p = predicted(L, 20e-6)
    assert math.isclose(p["spin_cpu_percent"], 100.0 * (20e-6 + 10e-6) / 4 / 1e-3)
    assert math.isclose(p["lateness_p50_us"], 10.0) and math.isclose(p["lateness_p999_us"], 20.0, rel_tol=1e-9)
    none = predicted(L, 0.0)
    assert none["spin_cpu_percent"] == 0.0 and math.isclose(none["lateness_p99_us"], 40.0)
    assert predicted(L, 100e-6)["lateness_p99_us"] == 0.0
