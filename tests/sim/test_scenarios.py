"""The built-in scenarios at their defaults meet the bars of the control-core issue."""

import numpy as np
import pytest

from common.lab.lockstep import simulate
from conftest import NO_SAFETY, scenario

BOUNDS = {  # scenario: (model-following max, tracking max), m
    "paper-free-sine": (50e-6, 200e-6),
    "paper-contact-sine": (50e-6, 200e-6),
    "paper-contact-triangle": (50e-6, 400e-6),
    "paper-contact-sine-variable": (100e-6, 400e-6),
}


@pytest.mark.parametrize("name", sorted(BOUNDS))
def test_builtin_meets_bounds_with_smc(name):
    m = simulate(scenario(name)).metrics
    mf, trk = BOUNDS[name]
    assert m.model_following_error_max_m <= mf
    assert m.tracking_error_max_m <= trk
    assert m.ticks == 10000 and m.duration_s == pytest.approx(10.0)


def test_contact_scenarios_really_touch_the_wall():
    for name in ("paper-contact-sine", "paper-contact-triangle", "paper-contact-sine-variable"):
        assert simulate(scenario(name)).metrics.contact_force_max_n > 10.0
    assert simulate(scenario("paper-free-sine")).metrics.contact_force_max_n == 0.0


def test_no_smc_is_at_least_20_times_worse_in_contact():
    with_smc = simulate(scenario("paper-contact-sine")).metrics.model_following_error_max_m
    without = simulate(scenario("paper-contact-sine", "smc.enabled=false")).metrics.model_following_error_max_m
    assert without >= 20 * with_smc
    assert without > 1e-3  # NOTES finding 1: millimetres of drift without the SMC


def test_naive_receiver_breaks_under_variable_delay():
    # NOTES finding 3: newest-packet receivers with no re-anchoring degrade to tens of millimetres.
    # (safety limits out of the way: the slave's own limits would stop a slave that far off)
    naive = simulate(scenario("paper-contact-sine-variable", "link.playout=false", "link.reanchor=false",
                              *NO_SAFETY)).metrics
    assert naive.tracking_error_max_m > 10e-3
    # Each remedy alone is not enough; together they meet the bounds (test above). Re-anchoring alone keeps the
    # virtual slave on the master's model (model-following 40 um), but the newest-packet receiver plays the
    # jittered stream, so the slave tracks the master's reference far worse (411 um against 119 um).
    only_reanchor = simulate(scenario("paper-contact-sine-variable", "link.playout=false")).metrics
    both = simulate(scenario("paper-contact-sine-variable")).metrics
    assert only_reanchor.tracking_error_max_m > 3 * both.tracking_error_max_m


def test_playout_makes_the_variable_delay_constant():
    r = simulate(scenario("paper-contact-sine-variable"))
    after = r.series["time_s"] > 2.0
    df = r.series["delay_forward"][after]
    db = r.series["delay_backward"][after]
    # 100 ms +- 20 ms per packet becomes one constant delay, base + spread; the command (state) in force
    # is older than that only while a lost packet is bridged by holding the previous one.
    for d in (df, db):
        mode = np.median(d)
        assert mode == pytest.approx(0.120, abs=0.5e-3)
        assert np.mean(np.abs(d - mode) < 0.5e-3) > 0.97
        assert d.min() >= mode - 0.5e-3 and d.max() <= mode + 3.5e-3
    assert r.link_stats["forward_dropped"] > 0 and r.link_stats["backward_dropped"] > 0


def test_same_scenario_same_seed_bit_identical():
    a = simulate(scenario("paper-contact-sine-variable")).series
    b = simulate(scenario("paper-contact-sine-variable")).series
    for col in a:
        assert np.array_equal(a[col], b[col], equal_nan=True), col
    c = simulate(scenario("paper-contact-sine-variable", "delay.forward.seed=99")).series
    assert not np.array_equal(a["delay_forward"], c["delay_forward"], equal_nan=True)


# The metrics of every built-in scenario, with and without SMC, as the simulator gives them (model-following
# max, tracking max, contact force max). A change to the simulator that moves any of them must say why here.
# paper-contact-sine-variable with SMC moved once, with the re-join fix (slave/node.py: the offset's velocity
# was counted twice while a re-join ran; the variable scenario re-joins during its first 0.2 s): 34.58 ->
# 34.13 um, 117.28 -> 117.72 um, 19.614 -> 19.601 N.
# The metrics window moved once (common/lab/metrics.py, issue 15: from 1 s after the first command played, t >= 1.1 s
# at 100 ms delay, instead of t >= 1 s): only the uncompensated triangle's peak force changed, 2.140 -> 1.741 N
# (its largest contact is at t = 1.0-1.1 s).
# The aligned start moved the sines (issue 23, [start]: the reference starts at the slave's position, 0, and
# blends into the sine, which begins at 5.5 mm, instead of stepping there): with the SMC 34.80 -> 35.02 um
# (contact), 34.13 -> 33.30 um (variable), 6.22 -> 5.42 um (free); without it the drift, which depends on the
# whole history, 0.79 -> 1.72 mm (free), 11.97 -> 9.16 mm (variable). The triangle starts at 0: unchanged.
PINNED = {
    ("paper-contact-sine", True): (3.501936140225519e-05, 0.00010382089748826482, 19.584376911029),
    ("paper-contact-sine", False): (0.003720171013969935, 0.0037978506102764285, 3.167731434285743),
    ("paper-contact-sine-variable", True): (3.330267874929963e-05, 0.00011859124362769606, 19.60300818605036),
    ("paper-contact-sine-variable", False): (0.009158519823291801, 0.009224035467518803, 12.044185804574292),
    ("paper-contact-triangle", True): (2.009225327865953e-05, 5.7839941345706205e-05, 20.163584699962534),
    ("paper-contact-triangle", False): (0.00391161565756494, 0.003917626743973078, 1.740725889519557),
    ("paper-free-sine", True): (5.422306795253417e-06, 0.00010448795085738795, 0.0),
    ("paper-free-sine", False): (0.0017230755397381267, 0.0017864277966992206, 0.0),
}


@pytest.mark.parametrize("name,smc", sorted(PINNED))
def test_builtin_metrics_are_pinned(name, smc):
    m = simulate(scenario(name, f"smc.enabled={'true' if smc else 'false'}")).metrics
    got = (m.model_following_error_max_m, m.tracking_error_max_m, m.contact_force_max_n)
    assert got == pytest.approx(PINNED[(name, smc)], rel=1e-12, abs=1e-15)


# Bit-identity of the series with the bilateral code in (issue 12): the scripted master (master.kind =
# "reference", feedback.mode = "none", the defaults) must give exactly the series it gave before. These are
# SHA-256 digests (first 20 hex digits) of every column of every built-in paper scenario's series, with and
# without the SMC, and of one run through the fault schedule, computed on main at a27563b (before the
# bilateral code was wired in) with series_digest below. A change that moves them must say why, as for the
# pinned metrics above. The aligned start (issue 23) moved the six sine digests (the sine reference begins 5.5 mm
# from the slave and now blends there from it) and the fault run's (a sine scenario); the triangle's did not
# move (its reference begins at the slave's position: no blend). (They pin bits: a platform whose libm rounds a sine differently would change them
# all at once, where test_builtin_metrics_are_pinned, to 1e-12, would still pass.)
SERIES_DIGESTS = {
    ("paper-contact-sine", True): "9a69599f8f803841fd72",
    ("paper-contact-sine", False): "aa17d6aa00da63ce1ae2",
    ("paper-contact-sine-variable", True): "83e3ef9ba2b95c2868e5",
    ("paper-contact-sine-variable", False): "c580e8dab3168a0a60c6",
    ("paper-contact-triangle", True): "1d6887590550f6fe0be8",
    ("paper-contact-triangle", False): "247b1d9b8311b491d00c",
    ("paper-free-sine", True): "2ad5934dde0c4e77200f",
    ("paper-free-sine", False): "428c758e999e1f264a15",
}
FAULTS = ('faults.events=[{kind="master_stall", start_s=2.0, duration_s=0.05}, {kind="slave_stall", start_s=3.0, '
          'duration_s=0.06}, {kind="link_outage", start_s=4.0, duration_s=0.1, direction="both"}, {kind="estop", '
          'start_s=5.0, duration_s=0.5, station="viz"}, {kind="arm", start_s=6.0, station="master"}, '
          '{kind="burst_loss", start_s=7.0, duration_s=1.0, direction="backward", loss=0.3, seed=5}]')
# paper-contact-sine-variable with FAULTS: computed at a27563b, moved twice since, by the slave's gap handling
# (slave/node.py: after a stall the setpoint is advanced over the missed periods before the command due now
# re-anchors it, instead of re-anchoring first and then stepping it the whole gap ahead; then: a stop begun on
# the sample after the gap, here the drive fault the 60 ms slave_stall causes, is set at the measured state of
# now and not advanced over the gap, so the command played on that tick re-joins from there); the slave_stall
# is what moved it both times; then the aligned start of issue 23 (the sine's start blended from the slave); then
# the DOB across gaps (slave/dob.py: its estimate of before a gap in which the drive switched itself off is dropped,
# not fed forward): the same rests, no trip, model-following max 1518.4 um both, tracking max 1273.7 -> 1272.2 um;
# then the master's latch as the slave's (master/supervisor.py: a release only from its release stations, an arm
# only once released): the e-stop's release from viz at 5.5 s, refused by the slave all along, is refused by the
# master too, so the master no longer re-links at the arm of 6.0 s (which the still e-stopped slave refuses): only
# the master's columns differ, from 6.004 s (x_master, x_estimate, v_estimate, x_model, v_model, delay_backward,
# master_linked); the slave's series are the same; then the standstill hold (slave/node.py: in a stop or hold the
# DOB's estimate is held once the reading has stood for safety.standstill_hold_s): from 4.193 s, 20 ms into the
# watchdog's hold of the link outage, the slave's current and DOB estimate differ (at most 0.11 A, 1.0 N), its
# position by at most 15.7 um; the e-stopped hold from 5.1 s stands still (0.0 against 4.1 um of motion) 20.3 um
# from its setpoint (against 4.2 um: no integral action pulls it closer); the same rests and no trip; with
# safety.standstill_hold_s=1000 the old digest (739d3dc0e997f20e1e33) comes back; then the re-join's bound
# (slave/node.py _rejoin_within: a re-join begun at a rest's end goes no further than where it began and the model):
# from 3.061 s, the re-join after the 60 ms slave_stall's drive rest, the slave's series differ (position by at most
# 1.25 mm), the master's from 3.182 s; the same rests, no trip; tracking max 1272.2 -> 978.4 um, model-following
# max 1518.4 um both, contact force max 18.39 N both (0758e27e969c0fd50f49 before).
FAULTS_DIGEST = "9a5473171423900a5c7a"


def series_digest(series) -> str:
    import hashlib

    h = hashlib.sha256()
    for name in sorted(series):
        a = np.ascontiguousarray(series[name], dtype="<f8")
        a = np.where(np.isnan(a), np.nan, a)  # one NaN bit pattern
        h.update(name.encode())
        h.update(b"\0")
        h.update(a.tobytes())
    return h.hexdigest()[:20]


@pytest.mark.parametrize("name,smc", sorted(SERIES_DIGESTS))
def test_builtin_series_are_bit_identical_to_before_the_bilateral_code(name, smc):
    s = scenario(name, f"smc.enabled={'true' if smc else 'false'}")
    assert s.master.kind == "reference" and s.feedback.mode == "none" and not s.bilateral
    r = simulate(s)
    assert r.bilateral is None and len(r.series) == 25
    assert series_digest(r.series) == SERIES_DIGESTS[(name, smc)]
    if not smc:
        return
    # stating the defaults explicitly changes nothing
    explicit = simulate(scenario(name, f"smc.enabled={'true' if smc else 'false'}", "master.kind='reference'",
                                 "feedback.mode='none'"))
    assert series_digest(explicit.series) == SERIES_DIGESTS[(name, smc)]


def test_fault_schedule_series_are_bit_identical_to_before_the_bilateral_code():
    r = simulate(scenario("paper-contact-sine-variable", FAULTS))
    assert series_digest(r.series) == FAULTS_DIGEST


# The bilateral built-ins' series as shipped (model-mediated feedback, the device master), pinned since issue 23
# made them start aligned: the operator's intention starts at the device and blends into the sine instead of the
# hand yanking the device 5.5 mm onto it. Their unaligned series (start.aligned = false, the shipped start before)
# were: changing-wall 60a85e4304b3534cbc6c, contact-sine cfc14e0cb9d7f82c2b7d, contact-sine-variable
# 041be963efc5afb5a2c8, stiff-wall b62f3187bedb23cd91d0. A change that moves these must say why here.
# Issue 23's first contact moved them again: the built-ins make an exploratory approach before the sine
# ([operator] approach, the slave's model formed from 1 mm/s), the master renders the slave's reported contact
# until the first model (feedback.provisional_wall) and a softer model's stiffness is no longer held back by its
# wall's move. Aligned with the sine as the approach they were: changing-wall 2b199ce786320c0649d8, contact-sine
# 40cef9dca8a834062410, contact-sine-variable b99d044b7553ba3748b8, stiff-wall 86f8aeafd3974f37ce4a.
BILATERAL_DIGESTS = {
    "bilateral-changing-wall": "fde73790194217c7e49b",
    "bilateral-contact-sine": "838e0b63e3e6f76ed73a",
    "bilateral-contact-sine-variable": "cbf6df85db27775557a1",
    "bilateral-stiff-wall": "b5272d77cce17ce6085b",
}


@pytest.mark.parametrize("name", sorted(BILATERAL_DIGESTS))
def test_bilateral_builtin_series_are_pinned(name):
    r = simulate(scenario(name))
    assert r.scenario.start.aligned and r.scenario.feedback.mode == "model" and r.bilateral is not None
    assert series_digest(r.series) == BILATERAL_DIGESTS[name]
