"""The console benchmark's hops: a sample's times joined across the page, the console and the master, the page's
clock moved onto the console's by the measured offset (benchmarks/console_latency.hops, common/console/timing)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.console_latency import hops
from common.console.timing import ClockSync, InputTimes


def _record(offset_ms: float) -> tuple[dict, ClockSync]:
    sync = ClockSync()
    k = sync.ask(0, 1000.0)
    assert not sync.answer(0, k + 1, 1000.0, 1001.0)  # not the exchange asked
    assert sync.answer(0, k, 1000.5 + offset_ms, 1001.0)  # a symmetric 1 ms round trip
    k = sync.ask(0, 2000.0)
    assert sync.answer(0, k, 2001.0 + offset_ms, 2010.0)  # a wide one (the page busy): not the one used
    times = InputTimes()
    # page event at 5000 (page clock), sent 0.5 ms later, arrives 0.7 ms after that, put 0.1 ms later
    times.add(0, 7, 5000.0 + offset_ms, 5000.5 + offset_ms, 5001.2, 5001.3)
    times.add(0, 8, 6000.0 + offset_ms, 6000.2 + offset_ms, 6000.4, 6000.5)  # never taken by the master
    return times.to_dict(sync), sync


@pytest.mark.parametrize("offset_ms", [0.0, -37.25, 12_345.0])
def test_hops_follow_one_sample_across_the_three_clocks(offset_ms):
    record, sync = _record(offset_ms)
    assert sync.offset(0) == pytest.approx((offset_ms, 0.5))
    assert sync.refused == 1
    rows = [(12, 7, 1, 5000.0 + offset_ms, 0.01, 5003.0)]  # the master drained n = 7 at 5003 (console clock)
    h = hops(rows, record)
    assert h["page"].tolist() == pytest.approx([0.5])
    assert h["websocket"].tolist() == pytest.approx([0.7])
    assert h["server"].tolist() == pytest.approx([0.1])
    assert h["zenoh_and_tick"].tolist() == pytest.approx([1.7])
    assert h["total"].tolist() == pytest.approx([3.0])
    assert h["total_raw"].tolist() == pytest.approx([3.0 - offset_ms])


def test_no_clock_exchange_is_no_latency():
    times = InputTimes()
    times.add(0, 1, 1.0, 2.0, 3.0, 4.0)
    sync = ClockSync()
    assert all(math.isnan(x) for x in sync.offset(0))
    assert times.hops(sync) == {"page": [], "websocket": [], "server": [], "console": []}
    with pytest.raises(SystemExit, match="no clock exchange"):
        hops([(0, 1, 1, 1.0, 0.0, 5.0)], times.to_dict(sync))


@pytest.mark.parametrize("offset_ms", [0.0, -37.25, 12_345.0])
def test_the_bare_chain_follows_each_sample_across_the_page_and_host_clocks(offset_ms):
    from benchmarks.console_chain import chain_hops

    # exchanges (s0, b, s1): a symmetric 1 ms round trip, and a wide one (not the one used)
    exchanges = [(2000.0, 2001.0 + offset_ms, 2010.0), (1000.0, 1000.5 + offset_ms, 1001.0)]
    # n -> (event, send) on the page's clock, the server's arrival; "9" never reached the subscriber
    arrivals = {"7": (5000.0 + offset_ms, 5000.5 + offset_ms, 5001.2),
                "8": (6000.0 + offset_ms, 6000.2 + offset_ms, 6000.4),
                "9": (7000.0 + offset_ms, 7000.1 + offset_ms, 7000.3)}
    got = {"7": 5001.6, "8": 6001.4}
    h = chain_hops(arrivals, got, exchanges, np.asarray([0.25, 0.75, 0.5]))
    assert h["offset_ms"].tolist() == pytest.approx([offset_ms])
    assert h["uncertainty_ms"].tolist() == pytest.approx([0.5])
    assert h["page"].tolist() == pytest.approx([0.5, 0.2])
    assert h["websocket"].tolist() == pytest.approx([0.7, 0.2])
    assert h["zenoh"].tolist() == pytest.approx([0.4, 1.0])
    assert h["total"].tolist() == pytest.approx([1.6 + 0.25, 1.4 + 0.75])
    with pytest.raises(SystemExit, match="no clock exchange"):
        chain_hops(arrivals, got, [], np.zeros(3))
    with pytest.raises(SystemExit, match="no sample"):
        chain_hops(arrivals, {}, exchanges, np.zeros(3))
