"""Real processes over loopback: the relay's per-packet fates and delays are the profile's."""

import math

import numpy as np
import pytest

from common.lab.harness.demo_run import run_demo
from common.scenario_args import scenario_from_args
from common.timeseries import read_series
from netem.profiles import LinkSchedule
from netem.relay import departures

pytestmark = pytest.mark.realtime


def test_relay_delays_match_profile(tmp_path):
    import argparse

    s = run_demo("paper-contact-sine-variable", duration=3.0, out=tmp_path, compare_sim=False)
    assert s["exit_codes"]["netem"] == 0
    rows, _ = read_series(tmp_path / "netem.parquet")
    scen = scenario_from_args(argparse.Namespace(scenario="paper-contact-sine-variable", overrides=[], no_smc=False))
    for d, params in ((0, scen.delay.forward), (1, scen.delay.backward)):
        sel = rows["direction"] == d
        arr = rows["arrival_s"][sel]
        order = np.argsort(rows["index"][sel], kind="stable")  # the order the relay drew the profile in
        arr, intended, held = arr[order], rows["intended_delay_s"][sel][order], rows["held_delay_s"][sel][order]
        assert arr.size > 2000
        sched = LinkSchedule(params)  # replay the profile on the arrivals the relay saw
        replay = [departures(sched, a) for a in arr]
        lost = np.array([not r for r in replay])
        assert np.array_equal(lost, np.isnan(intended))
        want = np.array([r[0] - a if r else math.nan for r, a in zip(replay, arr)])
        ok = ~lost
        assert np.allclose(intended[ok], want[ok], atol=1e-9)
        # Within the profile's range, and each packet held about its intended delay, never early.
        assert np.all(intended[ok] >= params.base_s - params.spread_s - 1e-9)
        err = held[ok] - intended[ok]
        assert np.all(err >= -1e-6)
        assert np.median(err) < 1e-3
        assert np.percentile(err, 90) < 5e-3  # wide: a loaded 2-core machine
