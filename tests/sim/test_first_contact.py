"""No built-in starts with a transient, and none hides a first contact (issue 23, item 1).

Every built-in starts aligned, and its whole-run peak force and speed are within 1.5x of the window's. The bilateral
built-ins begin with an exploratory approach ([operator] approach, master/reference.ExploratoryApproach): the
operator moves to 1 mm short of where the wall may be and on at 1.5 mm/s until the arm feels the rendered wall,
backs off and joins the sine; the master renders the slave's reported contact at once (feedback.provisional_wall)
until the first model, which the slave forms from the approach. The metrics window opens after it. Without the
approach the first contact is the sine's first crest, which the device has pushed through before any news of the wall
can reach the master: no master can render it (docs/bilateral.md, "The first contact")."""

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


def _series(r):
    return {k: np.asarray(v, dtype=float) for k, v in r.series.items() if k in (
        "time_s", "f_env", "x_device", "x_slave", "x_wall", "v_device", "f_rendered", "k_rendered", "port_energy_j",
        "x_int", "f_estimate")}


def _first_contact(s):
    c = s["f_env"] > 0.0
    i0 = int(np.argmax(c))
    i1 = i0 + int(np.argmax(~c[i0:]))
    return i0, i1


@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_starts_aligned_and_its_whole_run_peaks_are_the_windows(runs, name):
    r = runs[name]
    m = r.metrics
    assert r.scenario.start.aligned
    assert m.run_speed_max_m_per_s <= TRANSIENT_RATIO * m.speed_max_m_per_s, (m.run_speed_max_m_per_s, m.speed_max_m_per_s)
    assert m.contact_force_max_n > 0.0 or m.run_contact_force_max_n == 0.0
    assert m.run_contact_force_max_n <= TRANSIENT_RATIO * m.contact_force_max_n or m.run_contact_force_max_n == 0.0, (
        m.run_contact_force_max_n, m.contact_force_max_n)


@pytest.mark.parametrize("name", BILATERAL)
def test_the_bilateral_first_contact_is_a_slow_approach_rendered_before_the_window(runs, name):
    r = runs[name]
    m, b, sc = r.metrics, r.bilateral, r.scenario
    s = _series(r)
    t = s["time_s"]
    i0, i1 = _first_contact(s)
    assert t[i1] < m.window_start_s  # the approach's contact ends before the window opens
    d_f = sc.delay.forward.base_s
    touch = t[i0] - d_f  # when the device, which the slave follows D_f later, reached the wall
    near = (t >= touch - 0.05) & (t <= touch + 0.05)
    assert np.max(s["v_device"][near]) <= 1.5 * sc.operator.approach_speed_m_per_s  # it arrives at the approach speed
    rendered = (t > t[i0]) & (t < t[i1]) & (s["k_rendered"] > 0.0)
    assert rendered.any()  # the master renders a wall during the first contact already
    reported = t[i0 + int(np.argmax(s["f_estimate"][i0:] >= sc.feedback.provisional_force_n))]
    back = sc.delay.backward
    news = reported + back.base_s + back.spread_s  # the slave's force estimate at the threshold, at the master
    first = int(np.argmax(rendered))
    assert s["k_rendered"][first] == sc.feedback.provisional_stiffness_n_per_m  # the provisional wall, not a model,
    assert t[first] <= news + 0.05  # rendered within the onset and the F^ noise's few ticks of the news
    assert b.port_energy_min_j >= -1e-3 and b.stable  # passive


@pytest.mark.parametrize("name", BILATERAL)
def test_the_approach_is_reported_as_a_phase_felt_at_the_wall_and_over_before_the_window(runs, name):
    from common.lab.commands.sim import summary_of

    r = runs[name]
    a = r.approach
    assert a is not None and a["ended_by"] == "wall felt"  # ended by the wall, not by exploring as far as it goes
    assert a["task_from_s"] <= r.metrics.window_start_s  # the window holds the task alone
    s = _series(r)
    i0, _ = _first_contact(s)
    assert a["start_s"] < s["time_s"][i0] < a["ended_s"] + r.scenario.delay.forward.base_s  # the contact is the approach's
    out = summary_of(r.scenario, r)
    assert out["approach"] == a and not any("exploratory approach" in w for w in out["warnings"])


@pytest.mark.parametrize("name", ["bilateral-contact-sine", "bilateral-stiff-wall"])
def test_without_the_approach_the_first_contact_is_one_no_master_could_render(name):
    """The sine's first crest into an unknown wall: the device is already as deep as the slave's peak before the
    earliest instant any news of the wall can reach the master (9.4 N on 5000 N/m, 37 N on 20 000 N/m)."""
    r = simulate(scenario(name, "operator.approach=false", "run.metrics_start_s=1.0"))
    m = r.metrics
    s = _series(r)
    t = s["time_s"]
    i0, i1 = _first_contact(s)
    ip = i0 + int(np.argmax(s["f_env"][i0:i1]))
    assert s["f_env"][ip] > TRANSIENT_RATIO * m.contact_force_max_n
    news = t[i0] + r.scenario.delay.backward.base_s
    before_news = t <= news
    assert np.all(s["f_rendered"][before_news] == 0.0)
    assert np.max(s["x_device"][before_news]) >= s["x_slave"][ip] - 10e-6
    assert s["x_slave"][ip] > s["x_wall"][ip] + 1e-3  # more than 1 mm into the wall: not a graze
