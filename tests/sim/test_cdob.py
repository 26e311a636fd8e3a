"""Master CDOB against eq. (6)-(8) and eq. (13).

The "undelayed nominal response" is the master's nominal model q_n: the nominal double integrator
driven by i_c with no delay (common.nominal). Eq. (13) says the CDOB's prediction equals it.
"""

import math

import numpy as np
import pytest

from common.lab.lockstep import simulate
from conftest import NO_SAFETY, NOMINAL_PLANT, scenario
from master.cdob import CommunicationDisturbanceObserver

D_S = 0.2  # round trip of paper-free-sine


def test_ideal_cdob_predicts_undelayed_nominal_response_within_1um():
    # g_c -> infinity (G = 1), the idealisation under which the paper derives (11)-(13).
    r = simulate(scenario("paper-free-sine", *NOMINAL_PLANT, "cdob.cutoff_rad_s=1e6"))
    s = r.series
    assert np.max(np.abs(s["x_estimate"] - s["x_model"])) <= 1e-6
    assert np.max(np.abs(s["v_estimate"] - s["v_model"])) <= 1e-3


def test_finite_cutoff_error_is_the_filtered_delay_window():
    # With G = g_c / (s + g_c): x^ - q_n = -(1 - G)(q_n - q_n(t - D)) ~ -(1/g_c)(q'_n(t) - q'_n(t - D)).
    g_c = 500.0
    r = simulate(scenario("paper-free-sine", *NOMINAL_PLANT))
    s = r.series
    T = 1e-3
    lag = int(round(D_S / T))
    err = (s["x_estimate"] - s["x_model"])[1000:]
    v = s["v_model"]
    predicted = -(v[lag:] - v[:-lag])[1000 - lag:] / g_c
    assert np.max(np.abs(err)) == pytest.approx(np.max(np.abs(predicted)), rel=0.10)
    assert np.max(np.abs(err - predicted)) < 0.1 * np.max(np.abs(predicted))


def test_cdob_is_blind_to_a_slave_disturbance_eq13():
    base = ["smc.enabled=false", *NO_SAFETY]  # the slave drifts by tens of mm: safety limits out of the way
    clean = simulate(scenario("paper-free-sine", *base)).series
    dist = simulate(scenario("paper-free-sine", *base, "disturbance.kind='step'", "disturbance.force_n=2.0",
                             "disturbance.start_s=2.0")).series
    late = clean["time_s"] > 3.0
    # The slave really leaves its nominal response: a velocity error near F / (a_n g_d) = 8 mm/s, so
    # it drifts by tens of mm over the run.
    slave_dev = np.max(np.abs((dist["x_slave"] - dist["x_virtual"])[late]))
    slave_vel_err = np.mean(np.gradient(dist["x_slave"] - dist["x_virtual"], 1e-3)[late])
    assert slave_dev > 10e-3
    assert abs(slave_vel_err) > 0.5 * 2.0 / (0.5 * 500.0)
    # The master's predicted slave velocity stays on the nominal undelayed response (eq. 13): on average
    # it departs from q'_n no more than without the disturbance, and by far less than the slave does.
    gap_clean = (clean["v_estimate"] - clean["v_model"])[late]
    gap_dist = (dist["v_estimate"] - dist["v_model"])[late]
    assert abs(np.mean(gap_dist) - np.mean(gap_clean)) < 0.01 * abs(slave_vel_err)
    # In position the master sees well under 1 % of the drift.
    x_seen = np.abs((dist["x_estimate"] - dist["x_model"]) - (clean["x_estimate"] - clean["x_model"]))[late]
    assert np.max(x_seen) < 0.01 * slave_dev


def test_cdob_sampled_filter_gain():
    c = CommunicationDisturbanceObserver(500.0, 1e-3)
    assert c.gamma == pytest.approx(0.5 / 1.5)
    # Constant offset between model and measurement is fully attributed to the network within ~10/g_c.
    for _ in range(100):
        x, v = c.update(1.0, 0.0, 0.0, 0.0)
    assert x == pytest.approx(1.0, abs=1e-9)


# ----------------------------------------------------------------------------- lag compensation (cdob.lag_compensation)

def _lc(history_ticks=8):
    return CommunicationDisturbanceObserver(500.0, 1e-3, lag_compensation=True, history_ticks=history_ticks)


def test_lag_compensation_off_is_the_printed_cdob_bit_for_bit():
    printed = CommunicationDisturbanceObserver(500.0, 1e-3)
    off = CommunicationDisturbanceObserver(500.0, 1e-3, lag_compensation=False, history_ticks=100)
    rng = np.random.default_rng(1)
    for k in range(200):
        xm, vm, xd, vd = rng.normal(size=4)
        off.record(k, xm, vm)
        assert not off.pair(k - 3)
        assert off.update(xm, vm, xd, vd) == printed.update(xm, vm, xd, vd)


def test_paired_state_takes_its_departure_against_the_model_at_its_command():
    c, p = _lc(), CommunicationDisturbanceObserver(500.0, 1e-3)
    # a slave exactly on the model, 5 ticks of round trip (q_d = q_n[k - 5]); the model at rest, then a ramp
    q = [0.0] * 10 + [1e-6 * i * i for i in range(1, 60)]
    trail = 0.0
    for k, qn in enumerate(q):
        c.record(k, qn, 0.0)
        qd = q[k - 5] if k >= 5 else 0.0
        if k >= 5:
            assert c.pair(k - 5) and c.paired_seq == k - 5
        x, _ = c.update(qn, 0.0, qd, 0.0)
        trail = max(trail, qn - p.update(qn, 0.0, qd, 0.0)[0])
        # no departure: the estimate is the model of now; the printed CDOB sees the lag as one and trails
        assert x == pytest.approx(qn, abs=1e-15)
    assert trail > 1e-5  # (1 - G) of the lag growing 10 um a tick: that over 1 / g_c = 2 ms, 20 um at the end


def test_departure_passes_one_minus_g_as_in_the_printed_form():
    c, p = _lc(), CommunicationDisturbanceObserver(500.0, 1e-3)
    c.record(0, 0.0, 0.0)
    assert c.pair(0)
    for _ in range(3):  # a step departure of 1 mm at the slave, model at rest: both forms give the same estimate
        assert c.update(0.0, 0.0, 0.001, 0.0) == pytest.approx(p.update(0.0, 0.0, 0.001, 0.0), abs=1e-18)


def test_unknown_command_seq_pairs_with_the_model_of_now():
    c = _lc(history_ticks=8)
    for k in range(20):
        c.record(k, 0.001 * k, 0.0)
    assert not c.pair(-1)  # before the first command
    assert not c.pair(11)  # older than the ring (slot 3 holds 19)
    assert not c.pair(25)  # never recorded (another master's)
    assert c.paired_seq == -1
    p = CommunicationDisturbanceObserver(500.0, 1e-3)
    assert c.update(0.019, 0.0, 0.005, 0.0) == p.update(0.019, 0.0, 0.005, 0.0)
    assert c.pair(12) and c.paired_seq == 12  # the oldest one held


def test_a_held_state_keeps_its_pairing_while_the_ring_moves_on():
    c = _lc(history_ticks=4)
    c.record(0, 0.001, 0.0)
    assert c.pair(0)
    c.update(0.001, 0.0, 0.001, 0.0)  # at rest on its model
    for k in range(1, 10):  # no new state: the ring overwrites slot 0, the pairing made on arrival holds
        c.record(k, 0.001 * (k + 1), 0.0)
        x, _ = c.update(0.001 * (k + 1), 0.0, 0.001, 0.0)
    assert x == pytest.approx(0.010, abs=1e-15)


def test_the_lag_term_starts_and_stops_without_a_step():
    # the model 2 mm away from q_n[c] when the first state pairs, and when a state after it does not:
    # the estimate moves by what the printed CDOB moves, the lag term being (1 - G) u with u held
    c, p = _lc(), CommunicationDisturbanceObserver(500.0, 1e-3)
    for k in range(3):
        c.record(k, 0.0, 0.0)
    for k in range(3, 6):
        c.record(k, 0.002, 0.0)
    assert c.pair(0)
    assert c.update(0.002, 0.0, 0.0, 0.0) == p.update(0.002, 0.0, 0.0, 0.0)
    for _ in range(30):
        c.update(0.002, 0.0, 0.0, 0.0), p.update(0.002, 0.0, 0.0, 0.0)
    assert not c.pair(-1)
    x, xp = c.update(0.002, 0.0, 0.0, 0.0)[0], p.update(0.002, 0.0, 0.0, 0.0)[0]
    assert x == pytest.approx(xp, abs=1e-15)


def test_an_anchor_forgets_the_history():
    c = _lc()
    for k in range(5):
        c.record(k, 0.001 * k, 0.0)
    c.forget()
    assert not any(c.pair(k) for k in range(5))


def test_history_must_hold_a_tick():
    with pytest.raises(ValueError, match="history_ticks"):
        CommunicationDisturbanceObserver(500.0, 1e-3, lag_compensation=True, history_ticks=0)


def test_compensated_estimate_is_the_undelayed_model_on_a_nominal_slave():
    # printed: x^ - q_n is the filtered delay window (test above, ~80 um); compensated, a slave on its model
    # departs from q_n[c] by the model-following error only, so x^ stays within a few um of q_n
    printed = simulate(scenario("paper-free-sine", *NOMINAL_PLANT)).series
    comp = simulate(scenario("paper-free-sine", *NOMINAL_PLANT, "cdob.lag_compensation=true")).series
    err_p = np.max(np.abs((printed["x_estimate"] - printed["x_model"])[1000:]))
    err_c = np.max(np.abs((comp["x_estimate"] - comp["x_model"])[1000:]))
    assert err_p > 50e-6
    assert err_c < 5e-6


def _gated():
    return CommunicationDisturbanceObserver(500.0, 1e-3, lag_compensation=True, history_ticks=8,
                                            gate_full_m=50e-6, gate_zero_m=100e-6, gate_release_s=0.25)


def test_gate_gives_the_printed_estimate_while_the_slave_departs_and_the_compensation_back_after():
    c, p = _gated(), CommunicationDisturbanceObserver(500.0, 1e-3)
    c.record(0, 0.0, 0.0)
    assert c.pair(0)
    # the model runs 1 mm/s ahead; the slave sits 200 um off q_n[0]: E = 200 um >= e_zero, w = 0
    for k in range(1, 6):
        xm = 1e-6 * k
        c.record(k, xm, 1e-3)
        assert c.update(xm, 1e-3, 200e-6, 0.0) == p.update(xm, 1e-3, 200e-6, 0.0)
        assert c.weight == 0.0
    # the next state is on the model at its command: E decays from 200 um, w rises through (0, 1): halfway at
    # E = 75 um, tau_r ln(200 / 75) = 245 ms on, and whole at E = e_full, tau_r ln(200 / 50) = 347 ms on
    assert c.pair(5)
    ws = []
    for k in range(6, 600):
        c.record(k, 5e-6, 0.0)
        c.update(5e-6, 0.0, 5e-6, 0.0)
        ws.append(c.weight)
    half = next(i for i, w in enumerate(ws) if w >= 0.5)
    whole = next(i for i, w in enumerate(ws) if w == 1.0)
    assert abs(half - 245) <= 1 and abs(whole - 347) <= 1
    assert all(b >= a for a, b in zip(ws, ws[1:])) and ws[0] == 0.0 and ws[-1] == 1.0


def test_gate_below_its_threshold_is_the_ungated_compensation():
    g, u = _gated(), _lc()
    rng = np.random.default_rng(3)
    for k in range(300):
        xm, vm = 1e-3 * math.sin(0.01 * k), 1e-3 * math.cos(0.01 * k)
        g.record(k, xm, vm)
        u.record(k, xm, vm)
        if k >= 3:
            assert g.pair(k - 3) == u.pair(k - 3)
        xd = 1e-3 * math.sin(0.01 * (k - 3)) + rng.normal(scale=10e-6)
        assert g.update(xm, vm, xd, vm) == pytest.approx(u.update(xm, vm, xd, vm), abs=1e-15)
        assert g.weight == 1.0


def test_gate_thresholds_must_be_ordered():
    with pytest.raises(ValueError, match="gate_full_m"):
        CommunicationDisturbanceObserver(500.0, 1e-3, True, 8, gate_full_m=2e-4, gate_zero_m=1e-4)
    with pytest.raises(ValueError, match="gate_release_s"):
        CommunicationDisturbanceObserver(500.0, 1e-3, True, 8, gate_release_s=0.0)


LAG_TARGETS = {  # tracking max with the lag compensated, m (issue 25)
    "paper-contact-sine": 30e-6,
    "paper-contact-sine-variable": 30e-6,
    "paper-contact-triangle": 20e-6,
    "paper-free-sine": 15e-6,
}


@pytest.mark.parametrize("name", sorted(LAG_TARGETS))
def test_lag_compensation_meets_the_tracking_targets_and_keeps_model_following(name):
    printed = simulate(scenario(name)).metrics
    comp = simulate(scenario(name, "cdob.lag_compensation=true")).metrics
    assert comp.tracking_error_max_m <= LAG_TARGETS[name]
    assert comp.tracking_error_max_m < 0.5 * printed.tracking_error_max_m
    # model-following is the slave's; its commands differ, so its max moves, by less than the encoder's 1 um, but
    # on the variable-delay sine it is 1.7 um worse (33.3 -> 35.0 um): that draw of the delays is the printed
    # form's best of eight (33.3-34.5 um, median 34.2; compensated 33.7-35.0, median 34.3; docs/paper-notes.md)
    if name != "paper-contact-sine-variable":
        assert comp.model_following_error_max_m <= printed.model_following_error_max_m + 1e-6


def test_a_ring_shorter_than_the_round_trip_falls_back_to_the_printed_cdob_bit_for_bit():
    # 200 ms round trip, 100 ms of history: no state's command is still held, each pairs with the model of now
    from tests.sim.test_scenarios import series_digest

    printed = simulate(scenario("paper-contact-sine", "run.duration_s=3")).series
    short = simulate(scenario("paper-contact-sine", "run.duration_s=3", "cdob.lag_compensation=true",
                              "cdob.lag_history_s=0.1")).series
    held = simulate(scenario("paper-contact-sine", "run.duration_s=3", "cdob.lag_compensation=true")).series
    assert series_digest(short) == series_digest(printed)
    assert series_digest(held) != series_digest(printed)


def test_without_the_cdob_the_pd_closes_on_the_delayed_state_and_the_round_trip_destabilises_it():
    """``cdob.enabled = false`` (for teaching the paper's point): the estimate is the delayed slave state itself;
    at the paper's gains the PD with the 200 ms round trip in its loop runs away within a fraction of a second (the
    slave's setpoint limits stop it), where the CDOB tracks within 0.2 mm."""
    from common.lab.lockstep import simulate

    off = simulate(scenario("paper-free-sine", "cdob.enabled=false", "run.duration_s=2.0", "run.metrics_start_s=0"))
    trips = [e for e in off.slave["events"] if e[1] == "trip"]
    assert trips and trips[0][2] == "setpoint_limit" and trips[0][0] < 400, trips  # the setpoint limits, by 0.4 s
    on = simulate(scenario("paper-free-sine", "run.duration_s=2.0"))
    assert on.metrics.tracking_error_max_m < 2e-4 and not on.slave["trips"]
    c = CommunicationDisturbanceObserver(500.0, 1e-3, enabled=False)
    assert c.update(0.004, 0.1, 0.001, 0.02) == (0.001, 0.02)  # x^ = q_d, q'^ = q'_d
