"""The provisional wall of master/feedback.py (R-1): the slave's reported first contact rendered before any model,
met where the device is, passive, replaced by the first model, dropped when the slave contradicts it, deaf to a
spike and off unless asked for."""

import dataclasses
import math

import numpy as np

from common.params.bilateral import FeedbackParams
from master.feedback import FeedbackRenderer
from slave.environment_estimator import EnvironmentEstimate

T = 1e-3
ON = FeedbackParams(mode="model", provisional_wall=True, provisional_stiffness_n_per_m=5000.0,
                    provisional_damping_n_s_per_m=0.0)


def _report(r, seq, f, x, v=0.01):
    r.receive_force(seq, f, x, v)


def test_a_reported_contact_becomes_a_wall_met_where_the_device_is_after_the_onset():
    r = FeedbackRenderer(ON, T)
    for seq in range(5):  # 0..4: 4 ticks above the threshold, less than the 5 ms onset
        _report(r, seq, 1.0, 0.0061 + seq * 1e-5)
    assert r.step(0.0063, 0.01) == 0.0 and not r.provisional
    _report(r, 5, 1.2, 0.00615)
    assert r.provisional and r.provisional_walls == 1
    assert r.step(0.0063, 0.01) == 0.0  # met where the device is: no force step
    assert r.wall_position_m == 0.0063 and r.stiffness_n_per_m == 5000.0
    f = r.step(0.0064, 0.0)  # (at rest: the passivity controller's damping, for the sampling leak, adds nothing)
    assert math.isclose(f, 5000.0 * 1e-4, rel_tol=1e-9)  # deeper: the provisional spring pushes back
    for _ in range(200):  # the device leaves: in free space the wall goes to the slave's contact position
        r.step(0.005, 0.0)
    assert r.wall_position_m == 0.0061


def test_a_spike_below_the_onset_makes_no_wall_and_the_off_switch_is_off():
    r = FeedbackRenderer(ON, T)
    for seq, f in enumerate([0.0, 2.0, 2.0, 0.1, 2.0, 2.0, 2.0, 0.0]):
        _report(r, seq, f, 0.0062)
    assert not r.provisional and r.step(0.007, 0.0) == 0.0
    off = FeedbackRenderer(dataclasses.replace(ON, provisional_wall=False), T)
    for seq in range(50):
        _report(off, seq, 3.0, 0.0062)
    assert not off.provisional and off.step(0.007, 0.0) == 0.0
    direct = FeedbackRenderer(dataclasses.replace(ON, mode="direct"), T)
    for seq in range(50):
        _report(direct, seq, 3.0, 0.0062)
    assert not direct.provisional


def test_the_first_model_replaces_it_and_no_later_contact_makes_one():
    r = FeedbackRenderer(ON, T)
    for seq in range(10):
        _report(r, seq, 1.0, 0.0061)
    r.step(0.005, 0.0)
    r.receive_model(EnvironmentEstimate(20, 8000.0, 10.0, 0.006, 1.0, 0.1, 1e-6, 0.1, 100, True, True))
    assert not r.provisional
    r.step(0.005, 0.0)  # free space: the model at once (R1)
    assert (r.stiffness_n_per_m, r.wall_position_m) == (8000.0, 0.006)
    for seq in range(30, 60):
        _report(r, seq, 1.0, 0.0065)
    assert not r.provisional and r.provisional_walls == 1


def test_a_contradicted_wall_is_dropped():
    r = FeedbackRenderer(ON, T)
    for seq in range(10):
        _report(r, seq, 1.0, 0.0061)
    r.step(0.0062, 0.01)
    r.step(0.0063, 0.01)
    assert r.force_n > 0.0
    _report(r, 11, 0.1, 0.0070, v=-0.01)  # past it but moving out (a fast retreat's damper): not a contradiction
    assert r.provisional
    _report(r, 12, 0.1, 0.0070, v=0.01)  # past it, moving in, with no force: there is no wall there
    assert not r.provisional and r.provisional_dropped == 1
    assert r.step(0.0064, 0.01) == 0.0


def test_the_provisional_wall_injects_no_energy_along_random_motion():
    rng = np.random.default_rng(3)
    r = FeedbackRenderer(ON, T)
    xs = 0.006 + np.cumsum(rng.normal(0.0, 2e-5, 3000))
    f = np.zeros(xs.size)
    prev = xs[0]
    for k, x in enumerate(xs):
        if k < 100:
            _report(r, k, 1.0, 0.0061)
        f[k] = r.step(x, (x - prev) / T)
        prev = x
    assert r.provisional_walls == 1 and np.max(f) > 0.0
    e = np.cumsum(f[:-1] * np.diff(xs))
    assert np.min(e) >= -ON.energy_budget_max_j  # the port's energy never below what the budget may lend
