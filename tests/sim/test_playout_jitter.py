"""The receiver under a link's own jitter (common/playout.py): on a FIFO link a late packet brings those behind it
in one bunch (tens of them at 20 ms of jitter); their oldest waited no longer than the link's worst delay, so they
are measured and a normal profile of 100 +- 20 ms plays at about base + 3.8 jitter with hardly a command
superseded. A stall of the relay longer than the command watchdog is a backlog and leaves the delay alone."""

from __future__ import annotations

import numpy as np
import pytest

from common.lab.lockstep import simulate
from conftest import scenario

NORMAL = ("delay.forward.kind='normal'", "delay.forward.base_s=0.1", "delay.forward.jitter_s=0.02",
          "run.duration_s=30")


def test_a_jittery_link_is_played_at_its_worst_delay():
    r = simulate(scenario("paper-contact-sine", *NORMAL))
    played = np.nanmedian(r.series["delay_forward"])
    lost = r.slave["playout"]["late"] + r.slave["playout"]["superseded"]
    print(f"played p50 {played * 1e3:.0f} ms, late {r.slave['playout']['late']}, superseded "
          f"{r.slave['playout']['superseded']}")
    assert played >= 0.170 and lost < 50  # (with every bunch of more than 16 unmeasured: 157 ms, 443 superseded)


@pytest.mark.parametrize("stall_s, raised_s", [(0.08, 0.0), (0.5, 0.0), (0.03, 0.03)])
def test_a_relay_stall_longer_than_the_watchdog_leaves_the_delay_alone(stall_s, raised_s):
    """The relay held still for ``stall_s`` at 3 s (every packet then leaves together): beyond the command
    watchdog (50 ms) it is a backlog and the delay played stays at 100 ms; a shorter one is a jitter bunch to the
    receiver, and raises the delay by its length."""
    segments = (f"delay.forward.segments=[{{start_s=0.0, kind='constant', base_s=0.1}}, {{start_s=3.0, "
                f"kind='constant', base_s={0.1 + stall_s}}}, {{start_s=3.0005, kind='constant', base_s=0.1}}]")
    r = simulate(scenario("paper-contact-sine", "delay.forward.kind='schedule'", segments))
    late = r.series["delay_forward"][6000:]  # (a raised delay comes down 1 ms a second once out of the 5 s window)
    assert abs(np.nanmax(late) - (0.1 + raised_s)) < 1.5e-3 and np.nanmin(late) > 0.1 + raised_s - 3.5e-3, \
        (np.nanmin(late), np.nanmax(late))
