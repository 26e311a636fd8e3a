"""Slave DOB against eq. (9) and eq. (5): residual of a ramp r/g_d, velocity error of a step F/(a_n g_d).

No position loop acts: the slave gets no command (i_c = 0), SMC off, the plant is nominal, so the
only force left on it is the DOB residual delta tau = tau_dis - tau^_dis, and a_n x'' = -delta tau.
"""

import numpy as np
import pytest

from conftest import NOMINAL_PLANT, scenario
from drives.simulated import slave_motor
from slave.node import SlaveNode

A_N = 0.5
G_D = 500.0


def _run_slave(*overrides, seconds=1.0):
    s = scenario("paper-free-sine", *NOMINAL_PLANT, "smc.enabled=false", *overrides)
    node, drive = SlaveNode(s.run.period_s, s.plant, s.nominal, s.dob, s.smc, s.link, s.safety), slave_motor(s)
    T = s.run.period_s
    n = int(seconds / T)
    x = np.empty(n + 1)
    v = np.empty(n + 1)
    x[0], v[0] = drive.position_m, drive.velocity_m_per_s
    for k in range(n):
        node.sense(drive.read(k * T).position_m)
        drive.write(k * T, node.control(k))
        x[k + 1], v[k + 1] = drive.position_m, drive.velocity_m_per_s
    return s, x, v


def test_ramp_leaves_residual_r_over_gd():
    r = 200.0  # N/s
    s, x, v = _run_slave("disturbance.kind='ramp'", f"disturbance.rate_n_per_s={r}", "disturbance.start_s=0.05")
    T = s.run.period_s
    # Mean force on the plant over each period: a_n (v[k+1] - v[k]) / T = -delta tau.
    residual = -A_N * np.diff(v) / T
    steady = residual[int(0.5 / T):]
    assert np.ptp(steady) < 1e-6 * r  # settled
    assert steady.mean() == pytest.approx(r / G_D, rel=1e-3)  # issue bar: 5 %; the sampled loop is exact


@pytest.mark.parametrize("force_n", [2.0, -5.0])
def test_step_leaves_velocity_error_f_over_an_gd(force_n):
    s, x, v = _run_slave("disturbance.kind='step'", f"disturbance.force_n={force_n}", "disturbance.start_s=0.1")
    T = s.run.period_s
    v_final = v[-1]
    expected = -force_n / (A_N * G_D)  # the force opposes +x
    assert v_final == pytest.approx(expected, rel=1e-3)
    # Eq. (5): the position then ramps with that velocity error (double integration of delta tau).
    slope = (x[-1] - x[-101]) / (100 * T)
    assert slope == pytest.approx(expected, rel=0.05)


def test_dob_off_leaves_the_whole_disturbance():
    s, x, v = _run_slave("disturbance.kind='step'", "disturbance.force_n=1.0", "dob.enabled=false", seconds=0.2)
    # a = -F / m for the whole run
    assert np.diff(v)[-1] / s.run.period_s == pytest.approx(-1.0 / A_N, rel=1e-9)


def test_dob_with_quantised_encoder_still_settles():
    s, x, v = _run_slave("plant.encoder_resolution_m=1e-6", "disturbance.kind='step'", "disturbance.force_n=2.0",
                         "disturbance.start_s=0.1")
    assert v[-1] == pytest.approx(-2.0 / (A_N * G_D), rel=0.10)


def _estimates_under_gaps(gap_every: int, seconds: float = 0.6, force_n: float = 5.0) -> np.ndarray:
    """The DOB alone on an exact double integrator (a_n, K_n nominal) under a constant disturbance, the current
    held at 0.1 A, the controller run only on ticks k with k % gap_every != 0 (every gap one period long)."""
    from slave.dob import DisturbanceObserver

    T, k_n = 1e-3, 20.0
    dob = DisturbanceObserver(A_N, k_n, G_D, T)
    x, v, i_a = 0.0, 0.0, 0.1
    acc = (k_n * i_a - force_n) / A_N  # the disturbance opposes the motor
    out, last = [], -1
    for k in range(int(seconds / T)):
        if k > 0:
            x += v * T + 0.5 * acc * T * T
            v += acc * T
        if gap_every and k % gap_every == 0 and k > 0:
            continue
        est = dob.estimate(x, k - last if last >= 0 else 1)
        dob.record_current(i_a)
        last = k
        out.append(est)
    return np.asarray(out)


@pytest.mark.parametrize("gap_every", [0, 3, 2])
def test_the_estimate_goes_on_across_frequent_one_period_gaps(gap_every):
    """Run two ticks in three, or one in two: the estimate still converges on the disturbance, as without gaps
    (a DOB that waited for two even periods after each gap would never update under these)."""
    est = _estimates_under_gaps(gap_every)
    assert abs(est[-1] - 5.0) < 1e-6 * 5.0, est[-1]


def test_reset_drops_the_estimate_until_two_new_periods():
    from slave.dob import DisturbanceObserver

    dob = DisturbanceObserver(A_N, 20.0, G_D, 1e-3)
    dob.estimate_n = 12.0
    dob.reset()
    assert dob.estimate(0.0, 60) == 0.0 and dob.estimate(0.0) == 0.0
