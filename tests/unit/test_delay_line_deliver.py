"""DelayLine.deliver_over(t, out): True and out holds exactly the packets deliver(t) returns, whatever it held
before; False and out as it was when deliver(t) returns none."""

from __future__ import annotations

import random

import pytest

from common.params.link import DelayParams
from netem.delay_line import DelayLine

PROFILES = {
    "constant": DelayParams(kind="constant", base_s=0.01),
    "uniform, lossy (FIFO)": DelayParams(kind="uniform", base_s=0.01, spread_s=0.004, loss=0.05, seed=7),
    "normal, reordering (heap)": DelayParams(kind="normal", base_s=0.01, jitter_s=0.005, reorder=True, seed=8),
    "duplicating": DelayParams(kind="uniform", base_s=0.01, spread_s=0.004, duplicate=0.2, seed=9),
}


@pytest.mark.parametrize("name", list(PROFILES))
def test_deliver_over_replaces_the_list_with_what_deliver_returns(name):
    params = PROFILES[name]
    a, b = DelayLine(params), DelayLine(params)
    rng = random.Random(1)
    out: list[object] = ["stale"] * 3  # a list that held other packets: they all go
    sizes: set[int] = set()
    sent = 0
    for k in range(3000):
        t = k * 1e-3
        burst = rng.choice((0, 1, 1, 1, 3)) if k < 2500 else 0  # bursts and pauses, then the line drains
        for _ in range(burst):
            a.send(t, sent)
            b.send(t, sent)
            sent += 1
        want = a.deliver(t)
        before = list(out)
        if b.deliver_over(t, out):
            assert want and out == want, k
        else:
            assert not want and out == before, k
        sizes.add(len(want))
    assert {0, 1}.issubset(sizes) and max(sizes) >= 3  # none due, and refills shorter and longer than before
    assert b.sent == sent and b.dropped == a.dropped
