"""No built-in starts with a transient (issue 23, item 1), and the one peak no master can render: the first contact
of a bilateral run with a wall the master knows nothing of yet.

Every built-in starts aligned. Its whole-run peak speed is within 1.5x of the window's; so is its peak force, except
for the bilateral built-ins' first contact, which is physical, not a start-up: the slave's contact reaches the master
no sooner than the backward delay after it touched (the news time), and by then the device had already been
pushed as deep as the slave's first-contact peak. Nothing the master renders from the news time on can undo a
penetration commanded before it (docs/bilateral.md, Limitations)."""

import numpy as np
import pytest

from common.lab.lockstep import simulate
from common.lab.metrics import TRANSIENT_RATIO
from common.scenarios import builtin_names
from conftest import scenario

BILATERAL = [n for n in builtin_names() if n.startswith("bilateral-")]


@pytest.fixture(scope="module")
def runs():
    return {n: simulate(scenario(n)) for n in builtin_names()}


@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_starts_aligned_and_its_whole_run_speed_is_the_windows(runs, name):
    r = runs[name]
    m = r.metrics
    assert r.scenario.start.aligned
    assert m.run_speed_max_m_per_s <= TRANSIENT_RATIO * m.speed_max_m_per_s, (m.run_speed_max_m_per_s, m.speed_max_m_per_s)
    if name not in BILATERAL:
        assert m.run_contact_force_max_n <= TRANSIENT_RATIO * m.contact_force_max_n or m.run_contact_force_max_n == 0.0


def _first_contact(r):
    s = {k: np.asarray(v, dtype=float) for k, v in r.series.items()}
    c = s["f_env"] > 0.0
    i0 = int(np.argmax(c))
    i1 = i0 + int(np.argmax(~c[i0:]))
    return s, i0, i1


@pytest.mark.parametrize("name", BILATERAL)
def test_the_bilateral_force_peak_above_the_window_is_the_first_contact_and_no_master_could_render_it(runs, name):
    r = runs[name]
    m = r.metrics
    s, i0, i1 = _first_contact(r)
    t = s["time_s"]
    assert i1 > i0 and t[i0] < m.window_start_s  # the first contact: the sine's first crest, before the window
    later = (s["f_env"] > 0.0) & (t >= t[i1])
    assert np.max(s["f_env"][later]) <= TRANSIENT_RATIO * m.contact_force_max_n  # every later contact: the window's
    ip = i0 + int(np.argmax(s["f_env"][i0:i1]))
    assert s["f_env"][ip] > TRANSIENT_RATIO * m.contact_force_max_n  # the first one is not (9.4 N against 3.0 N)
    news = t[i0] + r.scenario.delay.backward.base_s  # the earliest the slave's contact can be known at the master
    assert np.all(s["f_rendered"][t <= news] == 0.0)
    before_news = t <= news
    # the device was already as deep as the slave at its peak (within 10 um) before any news could reach it
    assert np.max(s["x_device"][before_news]) >= s["x_slave"][ip] - 10e-6
    assert s["x_slave"][ip] > s["x_wall"][ip] + 1e-3  # more than 1 mm into the wall: not a graze


def test_on_the_stiff_wall_the_window_opens_on_the_release_of_the_first_contact(runs):
    """bilateral-stiff-wall: the first contact (37 N on 20 000 N/m) ends 40 ms before the window; the slave's release
    from it is the window's largest model-following error, and every later contact's is within the 50 um bound."""
    r = runs["bilateral-stiff-wall"]
    m = r.metrics
    s, i0, i1 = _first_contact(r)
    t = s["time_s"]
    assert m.window_start_s - 0.1 < t[i1] < m.window_start_s
    e = np.abs(s["x_virtual"] - s["x_slave"])
    window = (t >= m.window_start_s) & (t <= m.window_end_s)
    release = window & (t < t[i1] + 0.25)
    assert np.max(e[release]) == m.model_following_error_max_m > 50e-6
    assert np.max(e[window & ~release]) <= 50e-6
