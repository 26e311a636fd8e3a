"""The bilateral run with the slave under frequent short stalls (one tick in two or in three not run, as a loaded
container does for a while): the reaction-force observer takes its differences over the uneven spans
(common/force_estimate.py) and the environment model is made on the first tick run after its due tick
(slave/environment_sensing.py), so that the operator goes on feeling the wall. Before, the observer restarted
after every gap and, one tick in three not run, never estimated again: nothing was rendered and the operator,
feeling no wall, pushed the slave into it with six times the force; one tick in two not run, no model was ever
made (its due ticks were all even)."""

from __future__ import annotations

import numpy as np
import pytest

from common.force_estimate import ContactDetector
from common.lab.lockstep import simulate
from conftest import scenario

SCENARIO = "bilateral-contact-sine"


def _stalls(every: int, t0_s: float = 1.0, t1_s: float = 9.0) -> str:
    """One tick in ``every`` not run from t0_s to t1_s."""
    ev = [f'{{kind="slave_stall", start_s={k / 1000:.3f}, duration_s=0.001}}'
          for k in range(int(round(t0_s * 1000)), int(round(t1_s * 1000)), every)]
    return "faults.events=[" + ", ".join(ev) + "]"


@pytest.fixture(scope="module")
def without_stalls():
    return simulate(scenario(SCENARIO))


def _window(r):
    s = r.series
    t = s["time_s"]
    return s, (t > 2.0) & (t < 9.0)


@pytest.mark.parametrize("every", [2, 3])
def test_the_operator_feels_the_wall_under_frequent_slave_stalls(without_stalls, every):
    r = simulate(scenario(SCENARIO, _stalls(every)))
    s, w = _window(r)
    s0, w0 = _window(without_stalls)
    assert r.slave["counters"]["stalls"] > 2000
    f_env, f_env0 = np.nanmax(s["f_env"][w]), np.nanmax(s0["f_env"][w0])
    rendered, rendered0 = np.nanmax(s["f_rendered"][w]), np.nanmax(s0["f_rendered"][w0])
    assert rendered == pytest.approx(rendered0, rel=0.1), (rendered, rendered0)
    assert f_env == pytest.approx(f_env0, rel=0.1), (f_env, f_env0)  # the slave presses no harder
    run = w & np.isfinite(s["f_estimate"])  # the ticks the slave ran
    err = s["f_estimate"][run] - s["f_env"][run]
    assert np.sqrt(np.mean(err ** 2)) < 0.3, np.sqrt(np.mean(err ** 2))
    assert r.master["counters"]["models"] > 0.3 * without_stalls.master["counters"]["models"]
    assert r.bilateral.port_energy_min_j >= -1e-5


def test_the_contact_detector_counts_the_periods_of_a_gap():
    """5 ms above the threshold declare contact: five samples one period apart, or three spanning five periods."""
    even, gaps = ContactDetector(0.6, 0.3, 5, 5), ContactDetector(0.6, 0.3, 5, 5)
    assert [even.step(1.0) for _ in range(5)] == [False] * 4 + [True]
    assert [gaps.step(1.0, p) for p in (1, 2, 2)] == [False, False, True]
