"""docs/paper-notes.md, finding 2: the SMC of eq. (19)-(20) as printed vs the equivalent-control form."""

import numpy as np
import pytest

from common.lab.lockstep import simulate
from conftest import NO_SAFETY, scenario
from slave.smc import SlidingModeController

T = 1e-3
ALPHA, BETA, LAM = 5.0, 1.0, 10.0


def test_printed_form_characteristic_polynomial_is_unstable():
    # Inside the DOB loop: dx''' = -(lambda / T)(alpha dx + beta dx') / beta
    # -> s^3 + (lambda / T) s + lambda alpha / (beta T): no s^2 term, Routh-Hurwitz fails.
    roots = np.roots([1.0, 0.0, LAM / T, LAM * ALPHA / (BETA * T)])
    assert max(r.real for r in roots) > 0
    real = sorted(roots, key=lambda r: r.real)
    assert real[0].real == pytest.approx(-5.0, rel=0.02)
    assert real[-1].real == pytest.approx(2.5, rel=0.05)
    assert abs(real[-1].imag) == pytest.approx(100.0, rel=0.02)


def test_equivalent_form_characteristic_polynomial_is_stable():
    # Summed, u[k] = (GB)^-1 (sigma[k] / T + lambda sum_j sigma[j]), i.e. an acceleration
    # (1 / beta)(sigma / T + (lambda / T) int sigma dt). With dx'' = -that:
    # dx''' = -(alpha dx' + beta dx'' + lambda alpha dx + lambda beta dx') / (beta T)
    # -> s^3 + (1/T) s^2 + ((alpha + lambda beta) / (beta T)) s + lambda alpha / (beta T): Hurwitz.
    a2 = 1.0 / T
    a1 = (ALPHA + LAM * BETA) / (BETA * T)
    a0 = LAM * ALPHA / (BETA * T)
    assert max(r.real for r in np.roots([1.0, a2, a1, a0])) < 0


def test_recursions_match_the_equations():
    a_n, k_n = 0.5, 20.0
    paper = SlidingModeController(ALPHA, BETA, LAM, 0.001, "paper", a_n, k_n, T, 15.0)
    equiv = SlidingModeController(ALPHA, BETA, LAM, 0.001, "equivalent", a_n, k_n, T, 15.0)
    dx, dv = 2e-6, -1e-4
    sigma = ALPHA * dx + BETA * dv
    theta = a_n / k_n * (LAM / BETA * sigma + 0.001 / BETA * np.sign(sigma))  # eq. (20)
    assert paper.step(dx, dv) == pytest.approx(theta, rel=1e-12)
    assert paper.step(dx, dv) == pytest.approx(2 * theta, rel=1e-12)
    u1 = equiv.step(dx, dv)
    assert u1 == pytest.approx(theta + a_n / (BETA * k_n) * sigma / T, rel=1e-12)
    assert equiv.step(dx, dv) == pytest.approx(u1 + theta, rel=1e-12)  # sigma' = 0 the second time


def _mf(name, *sets):
    return simulate(scenario(name, *sets)).metrics.model_following_error_max_m


def test_printed_form_inside_dob_runs_away_in_free_motion():
    # the control law alone (safety limits out of the way) runs away ...
    assert _mf("paper-free-sine", "smc.form='paper'", "smc.injection='inside_dob'", *NO_SAFETY) > 10e-3
    # ... and with the shipped limits the slave's safety stops it: the motor stays within the soft limits
    # plus the margin, and the trip is latched (the slave waits to be re-armed)
    r = simulate(scenario("paper-free-sine", "smc.form='paper'", "smc.injection='inside_dob'"))
    assert sum(r.slave["trips"].values()) >= 1 and r.slave["latch"]["fault"]
    assert np.nanmax(np.abs(r.series["x_slave"])) <= 0.051


def test_equivalent_form_is_stable_and_is_the_default():
    s = scenario("paper-free-sine")
    assert s.smc.form == "equivalent" and s.smc.injection == "inside_dob"
    assert _mf("paper-free-sine") < 20e-6
    assert _mf("paper-contact-sine") < 50e-6


def test_printed_form_outside_dob_is_stable_free_but_leaks_in_contact():
    free = _mf("paper-free-sine", "smc.form='paper'", "smc.injection='outside_dob'")
    contact = _mf("paper-contact-sine", "smc.form='paper'", "smc.injection='outside_dob'")
    assert free < 0.5e-3
    assert contact > 1e-3


def test_a_reset_starts_without_a_kick():
    # after a reset (torque off, a fresh hold) the first sigma is not taken as an increment: no deadbeat kick
    a_n, k_n = 0.5, 20.0
    smc = SlidingModeController(ALPHA, BETA, LAM, 0.0, "equivalent", a_n, k_n, T, 15.0)
    smc.step(1e-6, 1e-3)
    smc.reset()
    dx, dv = 50e-6, 5e-3
    assert smc.step(dx, dv) == pytest.approx(a_n / (BETA * k_n) * LAM * (ALPHA * dx + BETA * dv), rel=1e-12)


def test_the_proportional_part_is_scaled_by_the_expected_hold_after_gaps():
    # h[k] = 1 + (1 - w)(h[k-1] - 1) + w (n[k] - 1); P[k] = gain sigma[k] / (h[k] T); lambda and mu act once
    from slave.smc import HOLD_WEIGHT as w

    a_n, k_n = 0.5, 20.0
    gain = a_n / (BETA * k_n)
    smc = SlidingModeController(ALPHA, BETA, LAM, 0.0, "equivalent", a_n, k_n, T, 15.0)
    hold, p_prev, u = 1.0, 0.0, 0.0
    for k, (n, dx, dv) in enumerate([(1, 1e-6, 1e-4), (3, 4e-6, 2e-4), (1, 2e-6, -1e-4), (5, 1e-6, 3e-4),
                                     (1, 0.0, 1e-4)]):
        sigma = ALPHA * dx + BETA * dv
        hold = 1.0 + (1.0 - w) * (hold - 1.0) + w * (n - 1)
        p = sigma / hold
        u += gain * ((p - p_prev) / T + LAM * sigma)
        p_prev = p
        assert smc.step(dx, dv, n) == pytest.approx(u, rel=1e-12), k
    assert smc.hold_periods == pytest.approx(hold) and hold > 1.0
    # and on time from the start: h stays exactly 1 and the law is the equivalent form's
    on_time = SlidingModeController(ALPHA, BETA, LAM, 0.0, "equivalent", a_n, k_n, T, 15.0)
    for _ in range(100):
        on_time.step(3e-6, -2e-4)
    assert on_time.hold_periods == 1.0
