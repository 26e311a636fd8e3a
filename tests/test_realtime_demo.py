"""Real processes over loopback: a short paper-contact-sine run through the relay.

The simulator's bounds (model-following 50 um, tracking 200 um) are performance targets, reported by
``teleop bench realtime_fidelity``. On a shared 2-vCPU VM a process is now and then held off for
several ms (skipped ticks in the loop's counters), so this test checks bounds that hold with a wide
margin: 5x and 4x the simulator's, still far below the millimetres the slave drifts without the
SMC (3.7 mm), so it fails if the model-following control does not work over the real link.
"""

import pytest

from common.commands.demo import run_demo

pytestmark = pytest.mark.realtime


def test_demo_through_relay_works(tmp_path):
    s = run_demo("paper-contact-sine", duration=5.0, out=tmp_path)
    assert "error" not in s, s
    assert s["exit_codes"] == {"netem": 0, "slave": 0, "master": 0}
    assert s["ticks"] == 5000  # skipped ticks are computed late, so the series has every tick
    for role in ("master", "slave"):
        assert s["processes"][role]["decode_dropped"] == 0
        assert s["processes"][role]["ticks"] + s["processes"][role]["skipped"] == 5000
    assert s["relay"]["forward"]["received"] > 4000 and s["relay"]["forward"]["dropped"] == 0
    assert s["leftover_processes"] == 0
    assert s["exit_after_run_end_s"] < 6.0  # must-show is 3 s; wide margin against a loaded machine
    assert s["model_following_error_max_m"] < 250e-6, s["model_following_error_max_m"]
    assert s["tracking_error_max_m"] < 800e-6, s["tracking_error_max_m"]
    assert s["contact_force_max_n"] > 10.0  # it really pushed into the wall
