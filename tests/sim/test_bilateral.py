"""Issue 12's must-shows in the lockstep simulator: an operator's hand on the master device, the paper's
slave following the device through the delay, force fed back three ways (``feedback.mode``).

The built-in scenarios bilateral-contact-sine, -stiff-wall, -changing-wall and -contact-sine-variable
are run as they are or with ``--set``-style overrides; the figures are in docs/bilateral.md.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from common.build_info import PURE_ENV
from common.lab.bilateral_metrics import first_contact_s, port_energy_j, settled_after_s
from common.lab.lockstep import simulate
from common.params.schema import ScenarioError
from common.params.bilateral import EstimatorParams, FeedbackParams
from conftest import NO_SAFETY, scenario

K_TOL, XW_TOL = 0.05, 0.2e-3  # the bounds: stiffness within 5 %, wall within 0.2 mm


def _run(name="bilateral-contact-sine", *overrides):
    return simulate(scenario(name, *overrides))


def _mode(m):
    return f"feedback.mode='{m}'"


def _change(time_s, parameter, value):
    return f"environment.schedule=[{{time_s={time_s}, parameter='{parameter}', value={value}}}]"


def _settled(r, k_true, xw_true, from_s):
    """Time from ``from_s`` after which stiffness and wall estimates stay within the issue's bounds."""
    o = r.series
    ok = (np.abs(o["k_estimate"] / k_true - 1) <= K_TOL) & (np.abs(o["xw_estimate"] - xw_true) <= XW_TOL)
    return settled_after_s(o["time_s"], ok, from_s)


def _spring_steps(o):
    """Per tick, the change of the rendered spring force k_r (x - x_r)_+ at the device's current position
    caused by the model update of that tick."""
    x = o["x_device_encoder"][1:]
    k0, x0 = o["k_rendered"][:-1], o["xw_rendered"][:-1]
    k1, x1 = o["k_rendered"][1:], o["xw_rendered"][1:]
    with np.errstate(invalid="ignore"):
        s = np.abs(k1 * np.maximum(x - x1, 0.0) - k0 * np.maximum(x - x0, 0.0))
    return np.nan_to_num(s)


@pytest.fixture(scope="module")
def contact_sine():
    return {mode: _run("bilateral-contact-sine", _mode(mode)) for mode in ("model", "direct", "none")}


def test_contact_sine_model_mode(contact_sine):
    r = contact_sine["model"]
    m, pos = r.bilateral, r.metrics
    assert r.scenario.feedback.mode == "model"  # the built-in's default
    assert m.stiffness_estimate_n_per_m == pytest.approx(5000.0, rel=K_TOL)
    assert m.wall_position_estimate_m == pytest.approx(0.006, abs=XW_TOL)
    assert _settled(r, 5000.0, 0.006, first_contact_s(r.series["time_s"], r.series["f_env"])) <= 1.0
    assert m.estimate_converged_s <= 1.0 and m.wall_estimate_converged_s <= 1.0
    assert m.force_feedback_error_rms_n <= 0.10 * m.environment_force_max_n
    assert m.stable and m.port_energy_min_j >= 0.0
    assert m.energy_burst_j <= FeedbackParams().energy_budget_max_j
    # the paper scenarios' position bounds, with the feedback on
    assert pos.model_following_error_max_m <= 50e-6
    assert pos.tracking_error_max_m <= 200e-6
    assert r.slave["counters"]["rests"] == {} and r.link_stats["models_sent"] > 100


def test_direct_reflection_is_three_times_worse_or_unstable(contact_sine):
    model, direct = contact_sine["model"].bilateral, contact_sine["direct"].bilateral
    worse = direct.force_feedback_error_rms_n >= 3.0 * model.force_feedback_error_rms_n
    assert worse or not direct.stable
    # measured: both (about 100 times the error, and the feedback hands back over a joule)
    assert worse and not direct.stable and direct.port_energy_min_j < -0.1


def test_no_feedback_renders_nothing_and_still_estimates(contact_sine):
    r = contact_sine["none"]
    assert np.all(r.series["f_rendered"] == 0.0)
    assert r.bilateral.stiffness_estimate_n_per_m == pytest.approx(5000.0, rel=K_TOL)
    # the operator feels no wall: it pushes the device through it as far as its intention goes
    assert r.bilateral.master_penetration_max_m > 5 * contact_sine["model"].bilateral.master_penetration_max_m


# The stiff walls on the unaligned start (start.aligned = false), the series these were written on: shipped (aligned),
# their first contact is the sine's first crest, unrenderable (tests/sim/test_first_contact.py), 37 N on 20 000 N/m, and
# it ends 40 ms before the metrics window, whose start then holds its release: 53-93 um of model-following error at
# 1.100 s, within 50 um from 1.3 s on (docs/bilateral.md, Limitations). These tests hold the estimator, the renderer
# and the slave to their bounds on the contacts a model can render.
UNALIGNED = "start.aligned=false"


def test_stiff_wall():
    r = _run("bilateral-stiff-wall", UNALIGNED)
    m, pos = r.bilateral, r.metrics
    assert m.stable and m.port_energy_min_j >= 0.0
    assert m.stiffness_estimate_n_per_m == pytest.approx(20000.0, rel=K_TOL)
    assert m.wall_position_estimate_m == pytest.approx(0.006, abs=XW_TOL)
    assert m.estimate_converged_s <= 1.0
    assert pos.model_following_error_max_m <= 50e-6 and pos.tracking_error_max_m <= 200e-6
    # Direct reflection at 100 ms each way on 20 000 N/m: the device is thrown off the wall, the slave meets it
    # harder each time and its supervision stops it (latched: the run is over) on the force limit, from the
    # exploratory approach's contact on (with the unaligned start of earlier versions it was the setpoint limits).
    # With the limits out of the way the slave strikes the wall at hundreds of newtons, again and again (the
    # classical expectation: unstable).
    d = _run("bilateral-stiff-wall", _mode("direct"))
    assert not d.bilateral.stable and d.bilateral.port_energy_min_j < -0.1
    assert "force" in d.slave["counters"]["rests"]
    free = _run("bilateral-stiff-wall", _mode("direct"), *NO_SAFETY)
    assert not free.bilateral.stable and free.bilateral.environment_force_max_n > 20 * m.environment_force_max_n


CHANGES = {  # the wall after the change, and the override making it
    "stiffer-in-contact": (10000.0, 0.006, None),  # the built-in bilateral-changing-wall
    "closer-in-contact": (5000.0, 0.0055, _change(4.7, "wall_position_m", 0.0055)),  # in a contact of the task
    "retreats-in-free-space": (5000.0, 0.0065, _change(4.0, "wall_position_m", 0.0065)),
}


@pytest.mark.parametrize("name", list(CHANGES))
def test_changing_wall(name):
    k_new, xw_new, override = CHANGES[name]
    r = _run("bilateral-changing-wall", *([override] if override else []))
    o, m = r.series, r.bilateral
    (change_s,) = [c.time_s for c in r.scenario.environment.schedule]
    assert _settled(r, k_new, xw_new, change_s) <= 1.0
    assert m.stable
    # No energy burst: the rendered wall is passive from the start (E >= 0), never hands back more than
    # its budget cap beyond what it took and stores, and no update steps its spring force by more than
    # the rate bounds allow (<= 0.1 N per tick here).
    e = port_energy_j(o["f_rendered"], o["x_device"])
    assert e.min() >= -1e-5
    assert m.energy_burst_j <= FeedbackParams().energy_budget_max_j + 1e-5
    assert _spring_steps(o).max() <= 0.1


def test_changing_wall_is_a_checked_schedule():
    s = scenario("bilateral-changing-wall")
    assert [(c.time_s, c.parameter, c.value) for c in s.environment.schedule] == [(4.65, "stiffness_n_per_m", 10000.0)]
    r = simulate(scenario("bilateral-changing-wall", "run.duration_s=5.0"))
    k = r.series["k_env"]
    assert k[4649] == 5000.0 and k[4650] == 10000.0
    for bad, message in ((_change(12.0, "stiffness_n_per_m", 1.0), "environment.schedule\\[0\\].time_s"),
                         (_change(1.0, "stiffness_n_per_m", -1.0), "environment.schedule\\[0\\].value"),
                         (_change(1.0, "mass_kg", 1.0), "environment.schedule\\[0\\].parameter")):
        with pytest.raises(ScenarioError, match=message):
            scenario("bilateral-changing-wall", bad)
    with pytest.raises(ScenarioError, match="environment.enabled"):
        scenario("bilateral-changing-wall", "environment.enabled=false")


# The renderer swapped for one without the update rules, in a pure-Python process (a test double cannot subclass
# the compiled renderer, nor replace it inside the compiled haptic side).
NAIVE_RUN = r"""
import json, sys
import numpy as np
import master.feedback as fb
import master.haptic
from common import build_info
from common.lab.lockstep import simulate
from common.params import apply_overrides
from common.scenarios import load_scenario

class Naive(fb.FeedbackRenderer):
    def _update_model(self, x):
        if self._target is not None:
            self.have_model = True
            self.stiffness_n_per_m, self.damping_n_s_per_m, self.wall_position_m = self._target

assert build_info.build() == "pure", build_info.describe()
master.haptic.FeedbackRenderer = Naive
r = simulate(apply_overrides(load_scenario("bilateral-changing-wall"), json.loads(sys.argv[1])))
np.savez(sys.argv[2], **{c: r.series[c] for c in ("x_device_encoder", "k_rendered", "xw_rendered")})
"""


def test_naive_model_switching_steps_the_force(tmp_path):
    """The same retreating wall with the received model rendered at once: the spring force jumps."""
    out = tmp_path / "naive.npz"
    run = subprocess.run([sys.executable, "-c", NAIVE_RUN, json.dumps([CHANGES["retreats-in-free-space"][2]]),
                          str(out)], capture_output=True, text=True, timeout=600, env={**os.environ, PURE_ENV: "1"})
    assert run.returncode == 0, run.stderr
    with np.load(out) as o:
        assert _spring_steps(o).max() > 1.0


RANDOM = [(float(np.exp(np.log(1e3) + u[0] * np.log(50.0))), 50.0 * u[1], 0.005 + 0.002 * u[2])
          for u in np.random.default_rng(77).random((4, 3))]


@pytest.mark.parametrize("k, c, xw", RANDOM)
def test_random_walls_closed_loop(k, c, xw):
    """Walls drawn from seeded ranges (k log-uniform 1e3-5e4 N/m, c 0-50 N s/m, x_w 5-7 mm), model feedback.

    The first contact is not rendered (no model exists before it): the operator pushes on as the
    intention goes, and on the stiffest walls here the slave then presses harder than the stage's 50 N
    force monitor allows (a trip, then the slave holds: the run is over). The force limit is raised to
    200 N for these walls; docs/bilateral.md has the figures of the first contact."""
    r = _run("bilateral-contact-sine", f"environment.stiffness_n_per_m={k}", f"environment.damping_n_s_per_m={c}",
             f"environment.wall_position_m={xw}", "safety.force_limit_n=200", UNALIGNED)
    m, pos = r.bilateral, r.metrics
    assert r.slave["counters"]["rests"] == {}
    assert _settled(r, k, xw, first_contact_s(r.series["time_s"], r.series["f_env"])) <= 1.0
    assert m.stable and m.port_energy_min_j >= 0.0
    assert m.force_feedback_error_rms_n <= 0.10 * m.environment_force_max_n
    assert pos.model_following_error_max_m <= 50e-6 and pos.tracking_error_max_m <= 200e-6


@pytest.mark.parametrize("hand", ["hand_stiffness_n_per_m=300.0", "hand_stiffness_n_per_m=3000.0",
                                  "hand_mass_kg=1.0", "hand_damping_n_s_per_m=5.0"])
def test_model_mode_is_stable_for_other_hands(hand):
    r = _run("bilateral-contact-sine", f"operator.{hand}")
    m = r.bilateral
    assert m.stable and m.port_energy_min_j >= 0.0
    assert m.stiffness_estimate_n_per_m == pytest.approx(5000.0, rel=K_TOL)


def test_variable_delay():
    r = _run("bilateral-contact-sine-variable")
    m, pos = r.bilateral, r.metrics
    assert r.link_stats["backward_dropped"] > 0 and r.link_stats["forward_dropped"] > 0
    assert m.stable
    assert m.stiffness_estimate_n_per_m == pytest.approx(5000.0, rel=K_TOL)
    assert m.estimate_converged_s <= 1.0
    assert m.force_feedback_error_rms_n <= 0.10 * m.environment_force_max_n
    assert pos.model_following_error_max_m <= 50e-6 and pos.tracking_error_max_m <= 200e-6


def test_hunt_crossley_wall():
    """F = k d^1.5 + c d^1.5 x': the linear model converges to a secant of the contact range, its wall
    inside the true one; rendering it is still stable, the force error grows."""
    r = _run("bilateral-contact-sine", "environment.model='hunt-crossley'", "environment.stiffness_n_per_m=200000",
             "environment.damping_n_s_per_m=50000")
    o, m = r.series, r.bilateral
    assert m.stable
    d = (o["x_slave"] - 0.006)[o["f_env"] > EstimatorParams().contact_force_on_n]
    n, k = 1.5, 200000.0
    assert n * k * d.min() ** (n - 1) < m.stiffness_estimate_n_per_m < n * k * d.max() ** (n - 1)
    assert 0.006 < m.wall_position_estimate_m < 0.006 + d.max() * (1 - 1 / n)
    assert m.force_feedback_error_rms_n <= 0.15 * m.environment_force_max_n


def test_with_the_papers_cdob_cutoff_the_tracking_lag_dominates(contact_sine):
    """At the paper's g_c = 500 rad/s the CDOB lags the nominal model by (1/g_c)(q'_n(t) - q'_n(t - D)):
    the slave trails the device, and the operator feels k times that. The rendering itself is as good
    as at 5000 rad/s; the force error is not."""
    r5 = _run("bilateral-contact-sine", "cdob.cutoff_rad_s=500")
    r50 = contact_sine["model"]
    assert r5.bilateral.force_feedback_error_rms_n > 2.0 * r50.bilateral.force_feedback_error_rms_n
    for r in (r5, r50):
        o = r.series
        x, v = o["x_device_encoder"], o["v_device"]
        at_device = np.where(x > 0.006, np.maximum(5000.0 * (x - 0.006) + 20.0 * v, 0.0), 0.0)
        sel = (at_device > 0) & (o["time_s"] >= r.metrics.window_start_s)  # the task's (not the approach's wall)
        rendering = np.sqrt(np.mean((o["f_commanded"] - at_device)[sel] ** 2))
        assert rendering < 0.02 * r.bilateral.environment_force_max_n


def test_operator_force_estimate_from_the_device(contact_sine):
    """The device's observer (master/haptic.py) reads the operator's force on the handle: in contact the
    hand holds the rendered wall, F_h ~ f_rendered (up to the device's own inertia and friction)."""
    o = contact_sine["model"].series
    sel = (o["time_s"] >= 1.0) & (o["f_rendered"] > 1.0)
    err = o["f_hand_estimate"][sel] - o["f_rendered"][sel]
    assert np.sqrt(np.mean(err ** 2)) < 0.2 * o["f_rendered"][sel].max()


# ----------------------------------------------------------------------------- supervision and faults
# After a rest the slave re-joins the master's model through a decaying offset (10 rad/s, slave/node.py),
# so the tracking error passes 1 mm for a while and ``stable`` (whose bound is 1 mm) is False for these
# runs; what they check is that the feedback stays passive and the run comes back.


def _fault(**e):
    body = ", ".join(f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in e.items())
    return "faults.events=[{" + body.replace("'", '"') + "}]"


def test_estop_switches_the_device_off_and_the_run_resumes_after_the_arm():
    r = _run("bilateral-contact-sine", 'faults.events=[{kind="estop", start_s=4.5, duration_s=0.5, station="master"}, '
             '{kind="arm", start_s=5.5, station="master"}]')
    o = r.series
    off = (o["time_s"] >= 4.52) & (o["time_s"] < 5.5)
    assert np.all(o["device_enabled"][off] == 0.0) and np.all(o["f_rendered"][off] == 0.0)
    assert np.all(o["device_enabled"][o["time_s"] >= 5.6] == 1.0)
    assert r.slave["counters"]["rests"].get("estop") == 1 and r.slave["counters"]["resumes"] >= 1
    assert r.bilateral.port_energy_min_j >= -1e-5  # switching off and back on hands the operator nothing
    later = o["time_s"] >= 7.0
    assert np.abs(o["x_slave"] - o["x_master_delayed"])[later].max() < 200e-6


def test_master_stall_runs_the_device_on_and_trips_its_watchdog():
    """A device master stalled 80 ms: it cannot compute the ticks it missed; the device ran on under the
    held current until its drive's watchdog (50 ms) switched it off; the master resets it and goes on."""
    r = _run("bilateral-contact-sine", _fault(kind="master_stall", start_s=3.0, duration_s=0.08))
    o = r.series
    assert r.link_stats["device_setpoint_timeouts"] == 1 and r.master["counters"]["gaps"] == 1
    assert np.isnan(o["f_rendered"][3001:3079]).all() and np.isfinite(o["f_rendered"][3081:]).all()
    assert r.bilateral.port_energy_min_j >= -1e-5
    assert np.abs(o["x_slave"] - o["x_master_delayed"])[o["time_s"] >= 4.0].max() < 200e-6


def test_slave_stall_does_not_read_as_a_contact():
    r = _run("bilateral-contact-sine", _fault(kind="slave_stall", start_s=3.8, duration_s=0.03))  # in free space
    o = r.series
    assert r.slave["counters"]["stalls"] == 1
    near = (o["time_s"] > 3.8) & (o["time_s"] < 3.9) & (o["f_env"] == 0.0)
    assert near.sum() >= 60  # 100 ticks, less the 30 the stalled slave did not run
    assert np.nanmax(np.abs(o["f_estimate"][near])) < EstimatorParams().contact_force_on_n
    assert r.bilateral.port_energy_min_j >= -1e-5
    assert r.bilateral.stiffness_estimate_n_per_m == pytest.approx(5000.0, rel=K_TOL)
    assert np.abs(o["x_slave"] - o["x_master_delayed"])[o["time_s"] >= 5.0].max() < 200e-6


def test_master_crash_and_restart_meets_the_wall_again():
    r = _run("bilateral-contact-sine", _fault(kind="master_crash", start_s=3.0, duration_s=0.3))
    o = r.series
    assert r.master["counters"]["models"] > 0  # the new master's renderer got the slave's model again
    assert r.bilateral.port_energy_min_j >= -1e-5
    late = o["time_s"] >= 6.0
    assert np.all(o["k_rendered"][late] == pytest.approx(5000.0, rel=K_TOL))
    assert np.abs(o["x_slave"] - o["x_master_delayed"])[late].max() < 200e-6


def test_the_bilateral_builtins():
    from common.params import from_dict
    from common.scenarios import builtin_names, load_scenario

    names = [n for n in builtin_names() if n.startswith("bilateral-")]
    assert names == ["bilateral-changing-wall", "bilateral-contact-sine", "bilateral-contact-sine-variable",
                     "bilateral-stiff-wall"]
    for n in names:
        s = load_scenario(n)
        assert s.bilateral and s.feedback.mode == "model" and s.cdob.cutoff_rad_s == 5000.0
        assert s.environment.enabled and from_dict(s.to_dict()) == s
    with pytest.raises(ScenarioError, match="feedback.mode: 'direct' needs master.kind = 'device'"):
        scenario("paper-contact-sine", "feedback.mode=direct")
