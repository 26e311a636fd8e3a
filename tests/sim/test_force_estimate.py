"""Reaction force from the DOB (common/force_estimate.py): identity with the DOB, calibration, accuracy
against the true wall force, contact detection, and what the paper's identifiers carry."""

import numpy as np
import pytest
from scipy.signal import butter, filtfilt

from common.lab.calibration import calibrate
from common.lab.lockstep import simulate
from common.params.motion import PlantParams
from common.params.bilateral import CalibrationParams, EstimatorParams
from conftest import scenario
from common.force_estimate import ContactDetector, ForceModel, ReactionForceObserver

T = 1e-3
EST = EstimatorParams()
TRUE = ForceModel(0.55, 21.0, 3.0, 0.5)  # the simulated slave (common.params.PlantParams defaults)


@pytest.fixture(scope="module")
def contact_run():
    return simulate(scenario("paper-contact-sine")).series


def _observe(series, model, cutoff_rad_s=EST.force_cutoff_rad_s):
    rf = ReactionForceObserver(model, cutoff_rad_s, T, series["x_encoder"][0], EST.coulomb_smoothing_m_per_s,
                               ContactDetector(EST.contact_force_on_n, EST.contact_force_off_n, 5, 5))
    out = [rf.step(x, i) for x, i in zip(series["x_encoder"], series["current"])]
    return np.array([o.force_n for o in out]), np.array([o.in_contact for o in out])


def _aligned_truth(f_env, cutoff_rad_s):
    """Q[F(t_{k-1})]: the lockstep's f_env[j] is the force at the last sub-step of [t_j, t_j+1), ~F(t_{j+1})."""
    gt = cutoff_rad_s * T
    gamma = 2 * gt / (2 - gt)
    y, out = 0.0, np.empty_like(f_env)
    for k in range(f_env.size):
        y += gamma * ((f_env[k - 2] if k >= 2 else 0.0) - y)
        out[k] = y
    return out


def test_nominal_model_at_the_dob_cutoff_is_the_dob_estimate(contact_run):
    # F^ = tau^ - Q[(m - a_n) a + (K_n - K_t) I + b v + F_c s(v)]: with the nominal model all terms vanish.
    f, _ = _observe(contact_run, ForceModel(0.5, 20.0, 0.0, 0.0), cutoff_rad_s=500.0)
    np.testing.assert_allclose(f, contact_run["dob_estimate"], rtol=0, atol=1e-9)


def test_calibration_with_a_payload_identifies_all_four():
    m = calibrate(PlantParams(), CalibrationParams(), EST.coulomb_smoothing_m_per_s, 1e-3, 20.0)
    assert m.force_constant_n_per_a == pytest.approx(21.0, rel=0.01)
    assert m.mass_kg == pytest.approx(0.55, rel=0.01)
    assert m.viscous_n_s_per_m == pytest.approx(3.0, rel=0.02)
    assert m.coulomb_n == pytest.approx(0.5, rel=0.02)


def test_without_a_payload_the_force_scale_is_the_assumed_force_constant():
    # Free motion fixes the parameters only up to a common scale: with K_t assumed 20 N/A (true 21),
    # m, b and F_c come out scaled by 20/21, and so will every force estimated with them.
    m = calibrate(PlantParams(), CalibrationParams(payload_kg=0.0), EST.coulomb_smoothing_m_per_s, 1e-3, 20.0)
    assert m.force_constant_n_per_a == 20.0
    scale = 20.0 / 21.0
    assert m.mass_kg == pytest.approx(0.55 * scale, rel=0.01)
    assert m.viscous_n_s_per_m == pytest.approx(3.0 * scale, rel=0.02)
    assert m.coulomb_n == pytest.approx(0.5 * scale, rel=0.02)


def test_calibration_refuses_to_identify_the_force_constant_from_one_run():
    from common.force_estimate import FreeMotionCalibration

    cal = FreeMotionCalibration(T, 60.0, 0.002, 0.5, 0.001)
    cal.start_run(0.0, 0.0)
    for k in range(3000):
        cal.step(0.004 * np.sin(2 * np.pi * 2 * k * T), 0.5 * np.cos(2 * np.pi * 2 * k * T))
    with pytest.raises(ValueError, match="payload"):
        cal.solve()


def test_calibrated_estimate_follows_the_wall_force(contact_run):
    s = contact_run
    t, fe = s["time_s"], s["f_env"]
    truth = _aligned_truth(fe, EST.force_cutoff_rad_s)
    contact, free = (fe > 1.0) & (t > 1.0), (fe == 0.0) & (truth < 1e-6) & (t > 1.0)
    cal = calibrate(PlantParams(), CalibrationParams(), EST.coulomb_smoothing_m_per_s, 1e-3, 20.0)
    f_cal, _ = _observe(s, cal)
    f_nom, _ = _observe(s, ForceModel(0.5, 20.0, 0.0, 0.0))
    f_true, _ = _observe(s, TRUE)
    rms = lambda e: float(np.sqrt(np.mean(e * e)))  # noqa: E731
    peak = fe.max()
    # With the true parameters only quantisation and stiction remain; calibrated is close to it.
    assert rms((f_true - truth)[contact]) < 0.005 * peak
    assert rms((f_cal - truth)[contact]) < 0.01 * peak
    # The uncalibrated (nominal) model reads friction and the mass/force-constant mismatch as force.
    assert rms(f_nom[free]) > 5 * rms(f_cal[free])
    assert rms(f_cal[free]) < 0.1


def test_contact_detector_hysteresis_and_duration():
    d = ContactDetector(1.0, 0.5, 3, 2)
    seq = [0.0, 1.2, 1.2, 0.9, 1.2, 1.2, 1.2, 0.8, 0.4, 0.8, 0.4, 0.4, 0.4]
    got = [d.step(f) for f in seq]
    # on after three consecutive ticks above 1.0 (the dip to 0.9 restarts the count); 0.8 is inside the
    # hysteresis band and keeps contact; off after two consecutive ticks below 0.5.
    assert got == [False, False, False, False, False, False, True, True, True, True, True, False, False]


def test_no_false_contact_in_free_motion():
    s = simulate(scenario("paper-free-sine", "run.duration_s=20")).series
    cal = calibrate(PlantParams(), CalibrationParams(), EST.coulomb_smoothing_m_per_s, 1e-3, 20.0)
    f, c = _observe(s, cal)
    assert not c.any()
    assert np.std(f[2000:]) < 0.1  # free-motion noise, about 0.06 N at 200 rad/s


def test_identifiers_carry_the_rate_of_the_contact_force(contact_run):
    # Eq. (9): the DOB leaves delta tau = s / (s + g_d) F_env ~ F'_env / g_d, which the SMC takes over,
    # so K_n u_smc (low-passed) is F'_env / g_d: the paper's identifier is the force *rate*; the
    # model-following error, which drives it, correlates with the rate too, hardly with the force.
    s = contact_run
    sel = s["time_s"] > 1.0
    b, a = butter(2, 20.0 / 500.0)
    u = filtfilt(b, a, 20.0 * s["u_smc"])[sel]
    rate = filtfilt(b, a, np.gradient(s["f_env"], T) / 500.0)[sel]
    emf = filtfilt(b, a, s["x_virtual"] - s["x_encoder"])[sel]
    assert np.corrcoef(u, rate)[0, 1] > 0.95
    assert np.polyfit(rate, u, 1)[0] == pytest.approx(1.0, abs=0.1)
    assert np.corrcoef(emf, rate)[0, 1] > 0.7
    assert abs(np.corrcoef(emf, s["f_env"][sel])[0, 1]) < 0.2
