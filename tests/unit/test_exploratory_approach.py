"""The operator's exploratory approach (master/reference.ExploratoryApproach, master/operator.py): to 1 mm short of
the wall, on at the approach speed until the arm feels the wall, back, and into the task along a blend that never
passes beyond either trajectory."""

import math

import numpy as np
import pytest

from common.params.bilateral import OperatorParams
from master.operator import Operator
from common.params.motion import ReferenceParams
from master.reference import ExploratoryApproach, Reference, Sines

V_B, A_B = 0.02, 0.1


def Sine() -> Reference:
    """0.003 + 0.004 sin(3 t): one of the shipped generators (an interpreted class cannot subclass the compiled
    Reference, and the compiled ExploratoryApproach takes a Reference only)."""
    return Sines(ReferenceParams(offset_m=0.003, amplitudes_m=(0.004,), frequencies_hz=(3.0 / (2.0 * math.pi),),
                                 phases_rad=(0.0,)))


def _approach():
    a = ExploratoryApproach(Sine(), 0.005, 0.0015, V_B, A_B)
    a.align(0.0, 0.0)
    return a


def test_it_blends_to_the_start_of_the_approach_and_goes_on_at_the_approach_speed():
    a = _approach()
    t = np.arange(0.0, 3.0, 1e-3)
    x = np.array([a.position(u) for u in t])
    v = np.array([a.velocity(u) for u in t])
    assert x[0] == 0.0 and np.all(np.diff(x) >= 0.0)
    assert np.max(v) <= V_B + 1e-12
    on = t >= a.blend_s
    assert np.allclose(v[on], 0.0015) and np.allclose(x[on], 0.005 + 0.0015 * (t[on] - a.blend_s))
    smooth = np.abs(t - a.blend_s) > 2e-3  # but at the blend's end, where the speed steps from 0 to the approach's
    assert np.allclose(np.gradient(x, t)[smooth], v[smooth], atol=2e-5)


def test_after_the_release_it_backs_off_and_joins_the_task_without_passing_either():
    a = _approach()
    for u in np.arange(0.0, 1.2, 1e-3):
        a.position(u)
    a.release(1.2)
    x_f = a.released_m
    assert not a.exploring and x_f > 0.005
    t = np.arange(1.2, 4.0, 1e-3)
    x = np.array([a.position(u) for u in t])
    v = np.array([a.velocity(u) for u in t])
    back = t < a.join_from_s
    assert np.all(np.diff(x[back]) <= 0.0) and math.isclose(a.position(a.join_from_s), 0.005, abs_tol=1e-12)
    joining = (t >= a.join_from_s) & (t < a.join_from_s + a.join_s)
    r = np.array([Sine().position(u) for u in t])
    assert np.all(x[joining] <= np.maximum(r[joining], 0.005) + 1e-12)
    assert np.all(x[joining] >= np.minimum(r[joining], 0.005) - 1e-12)
    after = t >= a.join_from_s + a.join_s
    assert np.array_equal(x[after], r[after])
    assert np.allclose(np.gradient(x, t)[1:-1], v[1:-1], atol=2e-5)  # velocity is the position's derivative
    a.release(3.0)  # a second release changes nothing
    assert a.released_s == 1.2


def test_the_arm_releases_it_when_it_feels_a_force_and_not_in_free_motion():
    p = OperatorParams(approach=True, approach_from_m=0.005, approach_speed_m_per_s=0.0015, approach_feel_force_n=1.5)
    a = _approach()
    op = Operator(p, a)
    for k in range(1000):  # the device follows the intention 0.5 mm behind (Coulomb friction): 0.5 N, no wall
        t = k * 1e-3
        op.force_n(a.position(t) - 0.0005, a.velocity(t))
        op.at(t)
    assert a.exploring
    op.force_n(0.0050, 0.0)  # held at 5 mm while the intention is at 6.6 mm: 1.6 N
    op.at(1.6)
    assert not a.exploring and a.released_s == 1.6


def test_with_no_wall_felt_the_approach_ends_at_its_depth():
    """Without force feedback (or with no wall) the arm never feels one: the operator gives up exploring
    approach_depth_m past the approach's start."""
    p = OperatorParams(approach=True, approach_from_m=0.005, approach_speed_m_per_s=0.0015, approach_feel_force_n=1.5,
                       approach_depth_m=0.002)
    a = _approach()
    op = Operator(p, a)
    t = 0.0
    while a.exploring and t < 5.0:
        op.force_n(a.position(t) - 0.0005, a.velocity(t))  # free motion: 0.5 N
        op.at(t)
        t += 1e-3
    assert not a.exploring and a.released_m == pytest.approx(0.007, abs=2e-6)
    assert a.released_s == pytest.approx(a.blend_s + 0.002 / 0.0015, abs=2e-3)


def test_its_phase_says_how_and_when_it_ended_and_when_the_task_is_alone():
    a = _approach()
    assert a.phase()["ended_by"] is None and a.phase()["task_from_s"] is None  # still exploring
    a.release(2.0)
    p = a.phase()
    assert p["ended_by"] == "wall felt" and p["ended_s"] == 2.0 and p["start_s"] == 0.0
    assert p["ended_at_m"] == pytest.approx(a.released_m)
    assert p["task_from_s"] == pytest.approx(a.join_from_s + a.join_s) and p["task_from_s"] > 2.0
    t = np.arange(p["task_from_s"], p["task_from_s"] + 1.0, 1e-3)
    assert np.allclose([a.position(u) for u in t], [Sine().position(u) for u in t])  # the task alone from then
    b = _approach()
    b.release(3.0, felt=False)
    assert b.phase()["ended_by"] == "depth explored"


def test_the_sim_warns_where_the_window_holds_part_of_the_approach():
    from types import SimpleNamespace

    from common.lab.commands.sim import approach_warning

    a = _approach()
    m = SimpleNamespace(void=False, window_start_s=2.5)
    assert "never ended" in approach_warning(a.phase(), m)
    a.release(2.0)
    assert "before the exploratory approach" in approach_warning(a.phase(), m)
    assert approach_warning(a.phase(), SimpleNamespace(void=False, window_start_s=a.phase()["task_from_s"])) is None
    assert approach_warning(None, m) is None
