"""The aligned start (issue 23, item 1): a run's trajectory starts at the measured position and blends into the
intended one with the blend's speed and acceleration within [start]'s bounds; the simulator starts both kinds of
master that way, and no built-in scenario's speed peak lies in its start-up."""

import math

import numpy as np
import pytest

from common.lab.lockstep import simulate
from common.params.motion import ReferenceParams
from common.params.schema import ScenarioError
from common.params import from_dict
from common.params.start import StartParams
from conftest import scenario
from master.reference import AlignedStart, blend_duration_s, make_aligned, make_reference


def _blend(x0=0.0, v=0.02, a=0.1):
    r = AlignedStart(make_reference(ReferenceParams()), v, a)
    r.align(0.0, x0)
    return r


def test_starts_at_the_measured_position_and_ends_on_the_intended_trajectory():
    intended = make_reference(ReferenceParams())
    r = _blend(x0=-0.002)
    gap = -0.002 - intended.position(0.0)
    assert r.position(0.0) == -0.002
    assert r.velocity(0.0) == intended.velocity(0.0)  # the blend's own speed starts at 0
    tb = blend_duration_s(gap, 0.02, 0.1)
    assert tb == pytest.approx(max(15 / 8 * abs(gap) / 0.02, math.sqrt(10 / math.sqrt(3) * abs(gap) / 0.1)))
    for t in (tb, tb + 0.3, 5.0):
        assert r.position(t) == intended.position(t) and r.velocity(t) == intended.velocity(t)


@pytest.mark.parametrize("v,a", [(0.02, 0.1), (0.005, 1.0), (1.0, 0.01)])
def test_the_blend_keeps_its_speed_and_acceleration_bounds(v, a):
    intended = make_reference(ReferenceParams())
    r = _blend(x0=0.0, v=v, a=a)
    tb = r.blend_s
    t = np.linspace(0.0, tb, 4001)
    off = np.array([r.position(x) - intended.position(x) for x in t])
    dv = np.array([r.velocity(x) - intended.velocity(x) for x in t])
    h = t[1] - t[0]
    assert np.max(np.abs(np.gradient(off, h) - dv)) < 1e-3 * v  # velocity is the derivative of position
    assert np.max(np.abs(dv)) <= v * (1 + 1e-9)
    assert np.max(np.abs(np.gradient(dv, h))) <= a * (1 + 1e-3)
    # one of the two bounds is reached: the shortest such blend
    assert max(np.max(np.abs(dv)) / v, np.max(np.abs(np.gradient(dv, h))) / a) > 0.99


def test_no_gap_is_the_intended_trajectory_itself_and_aligned_false_ignores_align():
    p = ReferenceParams(kind="triangle")
    r = make_aligned(p, StartParams(aligned=True))
    r.align(0.0, 0.0)  # the triangle starts at low_m = 0
    plain = make_reference(p)
    assert all(r.position(t) == plain.position(t) and r.velocity(t) == plain.velocity(t) for t in (0.0, 0.3, 1.7))
    off = make_aligned(ReferenceParams(), StartParams(aligned=False))
    off.align(0.0, 0.0)
    assert off.position(0.0) == make_reference(ReferenceParams()).position(0.0)


def test_start_params_are_validated_with_the_key_named():
    with pytest.raises(ScenarioError, match=r"start\.blend_speed_m_per_s: must be > 0"):
        from_dict({"start": {"blend_speed_m_per_s": 0.0}})
    with pytest.raises(ScenarioError, match=r"start\.blend_acceleration_m_per_s2: must be > 0"):
        from_dict({"start": {"blend_acceleration_m_per_s2": -1.0}})
    with pytest.raises(ScenarioError, match=r"unknown key start\.blend_s"):
        from_dict({"start": {"blend_s": 1.0}})
    with pytest.raises(ScenarioError, match=r"start\.aligned: must be true or false"):
        from_dict({"start": {"aligned": 1}})


def _peak(x, sel=None):
    x = np.abs(np.asarray(x, dtype=float))
    x = x[sel] if sel is not None else x
    return float(np.max(x[np.isfinite(x)]))


@pytest.mark.parametrize("name", ["paper-contact-sine", "paper-free-sine", "bilateral-contact-sine"])
def test_the_simulator_starts_aligned_and_the_start_is_not_the_runs_fastest_part(name):
    r = simulate(scenario(name, "start.aligned=true"))
    se, m = r.series, r.metrics
    t = se["time_s"]
    window = (t >= m.window_start_s) & (t <= m.window_end_s)
    start = se["x_int"][0] if r.bilateral is not None else se["x_master"][0]
    assert start == pytest.approx(se["x_slave"][0], abs=1e-6)  # the trajectory begins where the slave is
    assert _peak(se["v_slave"]) <= 1.1 * _peak(se["v_slave"], window)
    unaligned = ("start.aligned=false",) + (("operator.approach=false",) if r.bilateral is not None else ())
    before = simulate(scenario(name, *unaligned)).series  # (the exploratory approach starts at the device, always)
    assert _peak(before["v_slave"]) > 1.5 * _peak(se["v_slave"], window)  # the yank an unaligned start gives


def test_the_bilateral_start_yank_is_gone_and_the_first_contact_is_the_approachs():
    """bilateral-contact-sine: unaligned with the sine as the approach, the hand yanks the device 5.5 mm at once and
    the slave strikes the wall at 0.2 s; as shipped (aligned, the exploratory approach), nothing touches the wall in
    the first 0.5 s, the first touch is the approach's, before the window, and not above the window's peak force
    (tests/sim/test_first_contact.py)."""
    aligned = simulate(scenario("bilateral-contact-sine"))
    assert aligned.scenario.start.aligned and aligned.scenario.operator.approach
    yank = simulate(scenario("bilateral-contact-sine", "start.aligned=false", "operator.approach=false"))
    t = aligned.series["time_s"]
    early = t < 0.5
    assert _peak(yank.series["f_env"], early) > 5.0
    assert _peak(aligned.series["f_env"], early) == 0.0
    m = aligned.metrics
    window = (t >= m.window_start_s) & (t <= m.window_end_s)
    first = np.flatnonzero(aligned.series["f_env"] > 0.0)[0]
    assert 0.6 < t[first] < m.window_start_s
    assert aligned.series["f_rendered"][first] == 0.0  # no news yet at the first touch: nothing rendered
    assert _peak(aligned.series["f_env"]) <= 1.5 * _peak(aligned.series["f_env"], window)