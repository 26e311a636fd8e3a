"""examples/estop_client.py against a running system: a demo's relay, slave and master on loopback (the demo
harness, common.lab.harness.processes.launch), the example connected to the relay's endpoint as a user would. It must
print the slave's state (decoded by the codec), engage the e-stop and see the slave confirm it; the slave's own
summary and recording then show the latch engaged once and the axis stopped and holding. The example waits for
the slave's states itself (its --timeout), so the test starts it without waiting for the processes.

Marker ``realtime``: real processes on 1 kHz loops; about 10 s.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.lab.harness.processes import launch, stop_all
from common.timeseries import read_series

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "estop_client.py"
STATE_LINE = re.compile(r"^slave tick +(\d+) +x +(-?[\d.]+) mm +v +(-?[\d.]+) mm/s +(\w[\w ]*), (.+)$")


def _example(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, str(EXAMPLE), *args], capture_output=True, text=True, timeout=90,
                          env=env, cwd=ROOT)


def test_example_prints_the_slaves_state_and_engages_the_estop(tmp_path):
    run = launch("paper-contact-sine", [], tmp_path, startup_s=2.0,
                 extra={"slave": ["--forever"], "master": ["--forever"]})
    try:
        # --every 500: a state every 0.5 s, so the engage comes once the slave has followed for ~2 s
        r = _example("--experiment", run["experiment"], "--connect", run["hub"], "--count", "4", "--every", "500",
                     "--timeout", "60")  # the default mode: as station viz
    finally:
        stop_all(run)
    print(r.stdout, r.stderr, sep="\n")
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    states = [STATE_LINE.match(line) for line in lines]
    first_put = next(i for i, line in enumerate(lines) if line.startswith("Putting an engage on"))
    before = [m for m in states[:first_put] if m]
    assert len(before) == 4, lines  # --count states printed before the engage
    assert all(m.group(5) == "armed" for m in before) and before[-1].group(4) == "follow", lines
    assert any(abs(float(m.group(2))) > 0.05 for m in before), lines  # the axis was moving (the sine), in mm
    assert "/estop/engage/viz" in lines[first_put], lines
    assert re.search(r"^E-stop engaged on '.*/estop/engage/viz': confirmed by the slave at tick \d+$",
                     r.stdout, re.MULTILINE), lines
    # What the slave itself says: one engage, from that station's key, and the axis brought to rest and held.
    s = json.loads((tmp_path / "slave.json").read_text())
    latch = s["supervisor"]["latch"]
    assert latch["engages"] == 1 and latch["estop"] and latch["by"] == "viz", latch
    series, _ = read_series(tmp_path / "slave.parquet")
    assert series["latch"][-1] == 1.0 and series["resting"][-1] == 1.0, (series["latch"][-5:], series["resting"][-5:])
    engaged = np.flatnonzero(series["latch"] == 1.0)
    assert engaged.size > 100 and np.all(series["latch"][engaged[0]:] == 1.0)  # latched for good, not a blip


def test_example_without_a_slave_says_so_and_fails():
    r = _example("--experiment", f"nobody-{os.getpid()}", "--timeout", "1", "--open")  # a peer: no router needed
    assert r.returncode == 1 and "No confirmation within 1.0 s (0 states decoded)" in r.stdout, r.stdout + r.stderr
    assert "Putting an engage" not in r.stdout  # nothing is engaged blind
