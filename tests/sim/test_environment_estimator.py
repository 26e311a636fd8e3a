"""Online wall estimate (slave/environment_estimator.py): exactness, random walls through the real slave
loop, the covariance safeguards, change detection, the free-space correction, and Hunt-Crossley."""

import dataclasses
import math

import numpy as np
import pytest

from common.lab.calibration import calibrate
from common.lab.bilateral_metrics import settled_after_s
from common.lab.lockstep import simulate
from common.params.motion import PlantParams
from common.params.bilateral import CalibrationParams, EstimatorParams
from conftest import scenario
from slave.environment_estimator import EnvironmentEstimator
from common.force_estimate import ReactionForceObserver

T = 1e-3
EST = EstimatorParams()


def _kv(k, c, xw, x, v):
    return k * (x - xw) + c * v


def _oscillate(n, centre_m, amp_m, hz=2.0, t0=0.0):
    t = t0 + np.arange(n) * T
    return centre_m + amp_m * np.sin(2 * np.pi * hz * t), amp_m * 2 * np.pi * hz * np.cos(2 * np.pi * hz * t)


def _feed(est, x, v, f, contact=True):
    for xi, vi, fi in zip(x, v, f):
        est.step(float(fi), float(xi), float(vi), contact)


def test_exact_data_gives_the_exact_wall():
    est = EnvironmentEstimator(EST, T)
    k, c, xw = 8000.0, 15.0, 0.006
    x, v = _oscillate(2000, xw + 0.5e-3, 0.3e-3)
    _feed(est, x, v, _kv(k, c, xw, x, v))
    e = est.estimate(1)
    assert e.valid and e.converged
    # exact up to the prior (theta_0 = 0 with covariance P_0), whose weight forgetting wears down
    assert e.stiffness_n_per_m == pytest.approx(k, rel=1e-4)
    assert e.damping_n_s_per_m == pytest.approx(c, rel=1e-3)
    assert e.wall_position_m == pytest.approx(xw, abs=1e-8)


def test_not_valid_before_enough_samples_and_boundaries_skipped():
    est = EnvironmentEstimator(dataclasses.replace(EST, min_speed_m_per_s=0.0), T)
    assert not est.estimate(0).valid and math.isnan(est.estimate(0).stiffness_n_per_m)
    b = est.boundary_ticks  # 20 at 200 rad/s: the first b ticks of a contact, and the last b, are not used
    assert b == 20
    x, v = _oscillate(EST.min_samples + 2 * b, 0.0065, 0.3e-3)
    f = _kv(5000, 20, 0.006, x, v)
    _feed(est, x[:-1], v[:-1], f[:-1])
    assert est.samples == EST.min_samples - 1 and not est.estimate(0).valid
    _feed(est, x[-1:], v[-1:], f[-1:])
    assert est.estimate(0).valid
    est.step(0.0, 0.005, 0.0, False)  # contact ends: the b samples still queued are dropped
    x, v = _oscillate(b, 0.0065, 0.3e-3)
    _feed(est, x, v, _kv(5000, 20, 0.006, x, v))
    assert est.samples == EST.min_samples


def test_uncertainty_shrinks_with_data_and_scales_with_noise():
    rng = np.random.default_rng(3)
    stds = {}
    for noise in (0.05, 0.2):
        est = EnvironmentEstimator(dataclasses.replace(EST, forgetting_factor=1.0), T)
        x, v = _oscillate(4000, 0.0065, 0.3e-3)
        f = _kv(5000, 20, 0.006, x, v) + noise * rng.standard_normal(x.size)
        _feed(est, x[:500], v[:500], f[:500])
        early = est.estimate(0).stiffness_std_n_per_m
        _feed(est, x[500:], v[500:], f[500:])
        late = est.estimate(0)
        assert late.stiffness_std_n_per_m < 0.5 * early
        assert late.residual_std_n == pytest.approx(noise, rel=0.1)
        assert abs(late.stiffness_n_per_m - 5000) < 4 * late.stiffness_std_n_per_m  # white noise: std is honest
        stds[noise] = late.stiffness_std_n_per_m
    assert stds[0.2] == pytest.approx(4 * stds[0.05], rel=0.2)


def _random_walls(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (float(np.exp(rng.uniform(np.log(1e3), np.log(5e4)))), float(rng.uniform(0.0, 50.0)),
               float(rng.uniform(0.004, 0.008)))


@pytest.mark.parametrize("k, c, xw", list(_random_walls(8, seed=2024)))
def test_random_walls_through_the_slave_loop(k, c, xw):
    """The paper's slave (DOB, SMC) follows the paper's sine into a wall drawn from 1e3-5e4 N/m,
    0-50 N s/m, 4-8 mm; the calibrated observer and the estimator see only encoder and current."""
    s = scenario("paper-contact-sine", f"environment.stiffness_n_per_m={k}", f"environment.damping_n_s_per_m={c}",
                 f"environment.wall_position_m={xw}")
    se = simulate(s).series
    rf = ReactionForceObserver.from_params(calibrate(PlantParams(), CalibrationParams(), EST.coulomb_smoothing_m_per_s, 1e-3, 20.0), EST, T,
                                           se["x_encoder"][0])
    est = EnvironmentEstimator(EST, T)
    n = se["time_s"].size
    kk, xx, conv = np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, bool)
    for j in range(n):
        fe = rf.step(se["x_encoder"][j], se["current"][j])
        est.step(fe.force_n, fe.position_m, fe.velocity_m_per_s, fe.in_contact)
        e = est.estimate(j)
        kk[j], xx[j], conv[j] = e.stiffness_n_per_m, e.wall_position_m, e.converged
    t = se["time_s"]
    within = (np.abs(kk / k - 1) <= 0.05) & (np.abs(xx - xw) <= 0.2e-3)
    # From the first contact the observer can see (f_env above the detection threshold): a graze
    # below it carries no usable information.
    seen = t[np.argmax(se["f_env"] > EST.contact_force_on_n)]
    assert settled_after_s(t, within, seen) <= 1.0
    assert abs(kk[-1] / k - 1) <= 0.02 and abs(xx[-1] - xw) <= 0.05e-3
    assert conv[-1]
    assert within[conv].all()  # the convergence flag is never raised on a wrong estimate


def test_covariance_stays_bounded_without_excitation():
    """A push at constant speed excites only (x - x_r): forgetting would wind P up along the rest."""
    p = dataclasses.replace(EST, forgetting_factor=0.99)
    traces = {}
    for bounded in (True, False):
        est = EnvironmentEstimator(p, T)
        if not bounded:
            est.trace_max = math.inf
        x, v = _oscillate(1000, 0.0065, 0.3e-3)
        _feed(est, x, v, _kv(5000, 20, 0.006, x, v))
        ramp_x = 0.0062 + 0.005 * np.arange(2000) * T
        ramp_v = np.full(2000, 0.005)
        top = 0.0
        for xi, vi in zip(ramp_x, ramp_v):
            est.step(_kv(5000, 20, 0.006, xi, vi), xi, vi, True)
            top = max(top, est.P[0][0] + est.P[1][1] + est.P[2][2])
        traces[bounded] = top
        if bounded:
            e = est.estimate(0)
            assert e.stiffness_n_per_m == pytest.approx(5000, rel=1e-3)
    assert traces[True] <= 3 * EST.initial_covariance * (1 + 1e-12)
    assert traces[False] > 100 * traces[True]


def test_a_changed_wall_is_detected_and_relearnt():
    rng = np.random.default_rng(5)
    samples = {}
    for detect in (True, False):
        p = EST if detect else dataclasses.replace(EST, change_threshold=1e9)
        est = EnvironmentEstimator(p, T)
        x, v = _oscillate(3000, 0.0065, 0.3e-3)
        _feed(est, x, v, _kv(5000, 20, 0.006, x, v) + 0.1 * rng.standard_normal(x.size))
        x, v = _oscillate(3000, 0.0065, 0.3e-3, t0=3.0)
        f = _kv(10000, 20, 0.0062, x, v) + 0.1 * rng.standard_normal(x.size)
        for i in range(x.size):
            est.step(float(f[i]), float(x[i]), float(v[i]), True)
            e = est.estimate(i)
            if e.valid and abs(e.stiffness_n_per_m / 10000 - 1) <= 0.05 and abs(e.wall_position_m - 0.0062) <= 0.2e-3:
                samples[detect] = i
                break
        if detect:
            assert est.resets == 1
    assert samples[True] <= 300
    assert samples.get(False, 10**9) > 3 * samples[True]


def test_free_space_where_the_wall_was_moves_the_wall():
    """The wall retreated: the slave is free where the model says contact. Without the correction
    nothing would update (no contact, no samples) and the master would keep rendering the old wall."""
    est = EnvironmentEstimator(EST, T)
    x, v = _oscillate(1000, 0.0065, 0.3e-3)
    _feed(est, x, v, _kv(5000, 20, 0.006, x, v))
    for xi in np.linspace(0.0060, 0.0064, 200):
        est.step(0.0, float(xi), 0.002, False)
    e = est.estimate(0)
    assert est.free_space_corrections > 0
    assert e.valid and not e.converged  # the wall is known to be further, not yet where
    assert e.wall_position_m > 0.0064 - EST.contact_force_on_n / 5000
    assert e.stiffness_n_per_m == pytest.approx(5000, rel=1e-3)  # what is known of k stays
    x, v = _oscillate(1000, 0.0070, 0.3e-3)
    _feed(est, x, v, _kv(5000, 20, 0.0065, x, v))
    e = est.estimate(0)
    assert e.wall_position_m == pytest.approx(0.0065, abs=1e-6) and e.converged


def test_free_motion_outside_the_wall_changes_nothing():
    est = EnvironmentEstimator(EST, T)
    x, v = _oscillate(1000, 0.0065, 0.3e-3)
    _feed(est, x, v, _kv(5000, 20, 0.006, x, v))
    before = est.estimate(0)
    for xi, vi in zip(*_oscillate(2000, 0.003, 0.0029)):  # up to 5.9 mm, never past the wall
        est.step(0.0, float(xi), float(vi), False)
    after = est.estimate(0)
    assert est.free_space_corrections == 0 and after == before


@pytest.mark.parametrize("delta0_m", [0.5e-3, 1.0e-3])
def test_hunt_crossley_converges_to_the_tangent(delta0_m):
    """F = k d^n + c d^n x' near d0: the linear estimate is the tangent there."""
    k, c, n, xw = 2e5, 5e4, 1.5, 0.006
    est = EnvironmentEstimator(dataclasses.replace(EST, forgetting_factor=1.0, change_threshold=1e9, min_speed_m_per_s=0.0), T)
    amp = 0.05 * delta0_m
    x, v = _oscillate(4000 + 2 * 20, xw + delta0_m, amp)  # 8 whole periods used (boundaries skipped)
    d = x - xw
    f = k * d**n + c * d**n * v
    _feed(est, x, v, f)
    e = est.estimate(0)
    assert e.stiffness_n_per_m == pytest.approx(n * k * delta0_m ** (n - 1), rel=0.01)
    assert e.damping_n_s_per_m == pytest.approx(c * delta0_m**n, rel=0.05)
    assert e.wall_position_m - xw == pytest.approx(delta0_m * (1 - 1 / n), rel=0.02)  # inside the true wall
    # the residual grows with the curvature: nothing like this on a Kelvin-Voigt wall
    assert e.residual_std_n > 1e-4
