"""teleop bench cpu runs (its 4 s form) and prints its table: floors, roles, ratios, and the phase comparison
(starts real processes)."""

import pytest

from benchmarks import cpu

pytestmark = pytest.mark.realtime


def test_bench_cpu_quick_prints_the_table(capsys):
    fig = cpu.run(quick=True)
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ")]
    assert [r.split(" | ")[0] for r in rows[1:9]] == [
        "| floor: bare 1 kHz loop", "| floor: loop + put + subscriber (a)", "| floor: loop + put + subscriber (b)",
        "| floor: relay, forwarding at once", "| master", "| slave", "| relay", "| router (the demo's)"]
    # the rounds (one in the quick form) and their medians, against each round's own floors
    assert [r.split(" | ")[0] for r in rows[9:]] == ["| round", "| 1", "| median"]
    assert len(fig["rounds"]) == 1 and fig["median"]["master_ratio"] == pytest.approx(
        fig["master"]["cpu_percent"] / fig["floor_put_subscribe_percent"])
    assert fig["floor_bare_percent"] > 0 and fig["floor_put_subscribe_percent"] > 0
    for role in ("master", "slave", "relay"):
        r = fig[role]
        assert r["cpu_percent"] > 0 and r["threads"]
        assert r["ratio_to_put_subscribe"] == pytest.approx(r["cpu_percent"] / fig["floor_put_subscribe_percent"])
    assert fig["router"]["cpu_percent"] > 0
    assert fig["floor_relay_percent"] > 0
    assert fig["relay"]["ratio_to_relay_floor"] == pytest.approx(fig["relay"]["cpu_percent"] / fig["floor_relay_percent"])
    for role in ("master", "slave"):
        assert 0 < fig[role]["compute_p50_s"] <= fig[role]["compute_p99_s"]
        assert fig[role]["rows"] > 0
    # the phase comparison: the default (in phase) is the demo above, the other runs beside it
    phases = fig["phases"]
    assert phases["in_phase"]["master_percent"] == fig["master"]["cpu_percent"]
    for p in phases.values():
        assert p["sum_percent"] == pytest.approx(sum(p[f"{r}_percent"] for r in ("master", "slave", "relay", "router")))
        assert p["relay_percent"] > 0 and p["master_lateness_p99_s"] > 0
    assert "half a period later" in out and "in phase (the default)" in out
