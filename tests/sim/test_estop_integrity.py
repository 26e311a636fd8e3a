"""An e-stop engaged while the slave rests is never bypassed by commands already waiting to be played
(slave/supervisor.py): the engage drops them, and nothing is played while the latch holds the axis."""

from __future__ import annotations

import numpy as np
import pytest

from common.lab.lockstep import simulate
from conftest import scenario


def _faults(*events: str) -> str:
    return "faults.events=[" + ", ".join("{" + e + "}" for e in events) + "]"


# A forward outage rests the slave (the command watchdog); when the link comes back, the first commands are
# buffered for their playout delay while the slave still holds. An engage in that window found them waiting.
@pytest.mark.parametrize("outage_s, estop_s", [(0.5, 2.611), (0.5, 2.615), (1.25, 3.364)])
def test_an_estop_engaged_while_resting_holds_against_the_commands_already_waiting(outage_s, estop_s):
    r = simulate(scenario("paper-contact-sine-variable", "run.duration_s=5", _faults(
        f'kind="link_outage", direction="forward", start_s=2.0, duration_s={outage_s}',
        f'kind="estop", start_s={estop_s}, duration_s=0')))
    s = r.series
    t = s["time_s"]
    after = t >= estop_s + 0.002
    assert np.any(s["latch"][after] == 1.0)  # engaged (and never armed again in this run)
    following = (s["mode"] == 0.0) & after
    assert not np.any(following), f"followed for {int(following.sum())} ticks under the e-stop"
    assert np.all(s["resting"][after] == 1.0)
    events = [e[1] for e in r.slave["events"]]
    assert "engage" in events and "resume" not in events[events.index("engage"):], r.slave["events"]
    x = s["x_slave"][after]
    assert np.ptp(x[np.isfinite(x)]) < 0.1e-3  # held where it was
