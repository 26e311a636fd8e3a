"""Bilateral metrics (common/lab/bilateral_metrics.py) on synthetic series with known answers."""

import math

import numpy as np
import pytest

from common.lab.bilateral_metrics import (
    aligned_force_error,
    compute_bilateral_metrics,
    energy_burst_j,
    estimate_converged_s,
    force_feedback_error,
    is_stable,
    port_energy_j,
    settled_after_s,
)

T = 1e-3


def test_alignment_uses_the_delay_each_command_experienced():
    n = 50
    f_r = np.arange(n, dtype=float)  # rendered force = master tick number
    f_env = np.zeros(n)
    delay = np.full(n, np.nan)
    delay[10:30] = 10 * T  # constant 10 ticks ...
    delay[30:] = 12 * T  # ... then 12 (variable delay, regulated)
    e = aligned_force_error(f_r, f_env, delay, T)
    assert np.isnan(e[:10]).all()
    np.testing.assert_array_equal(e[10:30], np.arange(0, 20))
    np.testing.assert_array_equal(e[30:], np.arange(18, 18 + n - 30))


def test_force_error_counts_contact_ticks_after_the_start():
    n = 3000
    t = np.arange(n) * T
    f_env = np.where((t > 0.5) & (t < 2.5), 2.0, 0.0)
    delay = np.full(n, 0.1)
    f_r = np.roll(f_env, -100)  # what the master rendered 100 ms before the slave felt it: perfect
    f_r[-100:] = 0.0
    assert force_feedback_error(t, f_r, f_env, delay, 1.0) == (0.0, 0.0)
    rms, mx = force_feedback_error(t, f_r + 0.5, f_env, delay, 1.0)
    assert rms == pytest.approx(0.5) and mx == pytest.approx(0.5)
    # free-motion ticks do not count, whatever is rendered there
    f_r2 = f_r.copy()
    f_r2[(t > 2.6) & (t < 2.8)] = 7.0
    assert force_feedback_error(t, f_r2, f_env, delay, 1.0) == (0.0, 0.0)


def test_settling_and_convergence_times():
    t = np.arange(1000) * T
    ok = np.ones(1000, bool)
    ok[:300] = False
    ok[500] = False  # a relapse: settled only after it
    assert settled_after_s(t, ok, 0.1) == pytest.approx(0.401)
    ok[-1] = False
    assert math.isnan(settled_after_s(t, ok, 0.1))  # not converged at the end
    # stiffness estimate: first contact at 0.2 s, within 5 % from 0.35 s
    f_env = np.where(t >= 0.2, 1.0, 0.0)
    k_env = np.full(1000, 5000.0)
    k_est = np.where(t < 0.35, 4000.0, 5100.0)
    assert estimate_converged_s(t, k_est, k_env, f_env) == pytest.approx(0.15)
    # a wall that changes at 0.6 s: measured from the change
    k_env[600:] = 10000.0
    k_est = np.where(t < 0.9, 5100.0, 9800.0)
    assert estimate_converged_s(t, k_est, k_env, f_env) == pytest.approx(0.3)


def test_port_energy_of_a_spring_and_of_a_delayed_spring():
    t = np.arange(4000) * T
    x = 0.001 * np.sin(2 * np.pi * 2 * t)
    k = 5000.0
    e = port_energy_j(k * x, x)
    # a spring force held over each tick leaks k dx^2 / 2 per tick (exactly): active by that much
    stored = 0.5 * k * (x[-1] ** 2 - x[0] ** 2)
    assert e[-1] == pytest.approx(stored - 0.5 * k * np.sum(np.diff(x) ** 2), rel=1e-9)
    assert e.max() == pytest.approx(0.5 * k * 0.001**2, rel=0.01)
    delayed = np.roll(k * x, 100)
    delayed[:100] = 0.0
    ed = port_energy_j(delayed, x)
    # a spring 100 ms late returns energy: per period pi k A^2 sin(w D)
    per_period = math.pi * k * 0.001**2 * math.sin(2 * math.pi * 2 * 0.1)
    assert ed[-1] == pytest.approx(-per_period * 7.8, rel=0.05)
    assert energy_burst_j(delayed, x) > 7 * per_period
    # a spring seen without its stored energy: giving back what it stored looks like a burst of k A^2 / 2
    assert energy_burst_j(k * x, x) > 0.5 * k * 0.001**2
    # with the rendered wall's stored energy taken out, a rendered spring is burst-free too
    kr = np.full(x.size, k)
    xw = np.full(x.size, -1.0)  # wall far out: the spring k (x - x_w) is always engaged
    f = k * (x - xw)
    leak = 0.5 * k * np.sum(np.diff(x) ** 2)
    assert energy_burst_j(f, x, kr, xw) == pytest.approx(leak, rel=1e-6)  # only the sampling leak


def _series(n=3000, **over):
    t = np.arange(n) * T
    s = {
        "time_s": t,
        "f_rendered": np.zeros(n),
        "f_env": np.zeros(n),
        "delay_forward": np.full(n, 0.1),
        "x_device": np.zeros(n),
        "x_wall": np.full(n, 0.006),
        "k_env": np.full(n, 5000.0),
        "k_estimate": np.full(n, 5000.0),
        "c_estimate": np.full(n, 20.0),
        "xw_estimate": np.full(n, 0.006),
        "x_slave": np.zeros(n),
        "x_master_delayed": np.zeros(n),
    }
    s.update(over)
    return s


def test_stability_flag():
    assert is_stable(_series(), 1.0) == (True, 0.0)
    n = 3000
    x = 0.001 * np.sin(2 * np.pi * 2 * np.arange(n) * T)
    late = np.roll(5000 * x, 100)
    stable, e_min = is_stable(_series(f_rendered=late, x_device=x), 1.0)
    assert not stable and e_min < -1e-3  # active feedback: more than 1 mJ handed back
    drift = np.linspace(0, 0.01, n)
    assert not is_stable(_series(x_slave=drift), 1.0)[0]  # a runaway slave
    warm = np.zeros(n)
    warm[:500] = 0.005  # a large error during the warm-up only
    assert is_stable(_series(x_slave=warm), 1.0)[0]
    nan = np.zeros(n)
    nan[2000] = np.nan
    assert not is_stable(_series(x_device=nan), 1.0)[0]


def test_compute_bilateral_metrics_end_to_end():
    n = 3000
    t = np.arange(n) * T
    x = 0.006 + 0.0005 * np.sin(2 * np.pi * t)
    f_env = np.where(x > 0.006, 5000 * (x - 0.006), 0.0)
    m = compute_bilateral_metrics(_series(f_env=f_env, x_device=x, f_rendered=np.roll(f_env, -100)), 1.0)
    assert m.force_feedback_error_rms_n < 1e-9 and m.environment_force_max_n == pytest.approx(2.5, rel=1e-3)
    assert m.master_penetration_max_m == pytest.approx(0.0005, rel=1e-3)
    assert m.stiffness_estimate_n_per_m == 5000.0 and m.estimate_converged_s == 0.0
    assert m.stable and set(m.to_dict()) >= {"force_feedback_error_rms_n", "stable", "energy_burst_j"}


def test_the_window_is_the_runs_from_the_first_command_played_and_a_master_that_ran_only_at_the_end_gives_nan():
    n = 3000
    t = np.arange(n) * T
    delay = np.full(n, np.nan)
    delay[500:] = 0.1  # the first command played at 0.5 s: the window opens at 1.5 s, not at 1 s
    f_env = np.where((t > 1.2) & (t < 1.4), 2.0, 0.0) + np.where((t > 2.0) & (t < 2.2), 1.0, 0.0)
    m = compute_bilateral_metrics(_series(f_env=f_env, delay_forward=delay), 1.0, T)
    assert m.environment_force_max_n == 1.0 and m.force_feedback_error_max_n == pytest.approx(1.0)
    late = np.full(n, np.nan)
    late[-1] = 0.0  # the master's columns only on the last tick
    m = compute_bilateral_metrics(_series(f_rendered=late, x_device=late.copy()), 1.0, T)
    assert math.isnan(m.force_feedback_error_rms_n) and math.isnan(m.force_feedback_error_max_n)  # one tick: no e_F


def test_a_run_where_both_processes_shared_one_tick_has_no_force_error_and_does_not_crash():
    """Master and slave started so late that they ran together on the last tick only (a loaded machine): the
    trimmed series has one row; the force error is NaN (the run is void for the window), not an IndexError."""
    n = 100
    one = np.full(n, np.nan)
    one[-1] = 1.0
    m = compute_bilateral_metrics(_series(n, f_env=one, x_device=one, f_rendered=one), 1.0)
    assert math.isnan(m.force_feedback_error_rms_n) and math.isnan(m.force_feedback_error_max_n)
