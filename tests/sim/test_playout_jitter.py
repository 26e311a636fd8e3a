"""The receiver under a link's own jitter (common/playout.py): on a FIFO link a late packet brings those behind it
in one bunch, as many as its delay exceeds theirs; those are the link's delays and are measured, so a normal
profile of 100 +- 20 ms plays at about base + 3.8 jitter with hardly a command superseded; on a reordering link
the packets that come behind their successors are measured as late ones (counted, never played) instead of
being dropped unseen by the stream gate."""

from __future__ import annotations

import numpy as np
import pytest

from common.lab.lockstep import simulate
from conftest import scenario

NORMAL = ("delay.forward.kind='normal'", "delay.forward.base_s=0.1", "delay.forward.jitter_s=0.02",
          "run.duration_s=30")


@pytest.mark.parametrize("reorder", [False, True])
def test_a_jittery_link_is_played_at_its_worst_delay(reorder):
    r = simulate(scenario("paper-contact-sine", *NORMAL, f"delay.forward.reorder={'true' if reorder else 'false'}"))
    played = np.nanmedian(r.series["delay_forward"])
    lost = r.slave["playout"]["late"] + r.slave["playout"]["superseded"]
    print(f"reorder={reorder}: played p50 {played * 1e3:.0f} ms, late {r.slave['playout']['late']}, superseded "
          f"{r.slave['playout']['superseded']}, stale {r.slave['gate']['stale']}")
    assert played >= 0.170 and lost < 50  # (before: 156-157 ms, 443 superseded or 592 dropped as stale)
    assert r.slave["gate"]["stale"] == r.slave["playout"]["late"]  # each stale one measured and counted late
