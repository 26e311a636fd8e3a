"""The wall study (issue 23 item 3), reduced: a few walls of the built-in ``bilateral-walls`` family run as the
sweep runs them (common.lab.sweep.worker), with its bounds (common.lab.sweep.wall_bounds) asserted."""

import dataclasses

import numpy as np
import pytest

from common.lab.bilateral_metrics import aligned_force_error

from common.params import apply_overrides
from common.lab.sweep import wall_bounds
from common.lab.sweep.expand import expand
from common.lab.sweep.load import load_sweep
from common.lab.sweep.worker import Task, run_task

WALLS = [  # (k N/m, c N s/m, wall m): soft to the stiffest, near and far
    (3000.0, 40.0, 0.004), (15000.0, 40.0, 0.006), (20000.0, 80.0, 0.006), (1000.0, 10.0, 0.008)]


@pytest.fixture(scope="module")
def study():
    plan = expand(load_sweep("bilateral-walls"))
    by = {(p.scenario.feedback.mode, p.scenario.environment.stiffness_n_per_m, p.scenario.environment.damping_n_s_per_m,
           p.scenario.environment.wall_position_m): p.scenario for p in plan.points}
    return plan, by


def _run(s, *overrides, void_ok: bool = False, series: bool = False):
    s = apply_overrides(s, ["run.duration_s=6.0", *overrides])
    out = run_task(Task(0, "t", s, series))
    assert out.status == "ok" or (void_ok and out.status == "void"), (out.status, out.error, out.warnings)
    row = dict(out.metrics)
    row.update({"environment.stiffness_n_per_m": s.environment.stiffness_n_per_m,
                "environment.wall_position_m": s.environment.wall_position_m})
    return (row, out.series) if series else row


def test_the_study_is_the_family_of_the_issue_with_the_shipped_defaults_and_the_aligned_start(study):
    plan, by = study
    assert len(plan.points) == 2 * 6 * 3 * 4
    ks = sorted({k for _m, k, _c, _x in by})
    assert ks[0] == 1000.0 and ks[-1] == 20000.0
    assert {x for *_r, x in by} == {0.002, 0.004, 0.006, 0.008} and {c for _m, _k, c, _x in by} == {10.0, 40.0, 80.0}
    for s in by.values():
        assert s.start.aligned and s.safety == type(s.safety)() and s.feedback.mode in ("model", "direct")
        assert dataclasses.replace(s.feedback, mode="none") == type(s.feedback)()  # the shipped feedback but its mode


@pytest.mark.parametrize("k,c,xw", WALLS)
def test_model_mediated_feedback_meets_the_bounds(study, k, c, xw):
    row = _run(study[1][("model", k, c, xw)])
    assert wall_bounds.problems(row) == [], row
    if xw <= 0.006:
        assert wall_bounds.long_enough(row)  # the estimates were checked, not skipped
        assert not wall_bounds.blind_in_window(row)  # the force bound held over the whole window


SINE_FIRST = ("operator.approach=false", "run.metrics_start_s=1.0")  # the sine as the approach, the former window


def test_at_8_mm_the_first_contact_is_the_approachs_before_the_window(study):
    """As shipped, the walls at 8 mm are approached from 7 mm at 1.5 mm/s: the first contact ends before the window and
    the force bound holds over the whole window."""
    row = _run(study[1][("model", 10000.0, 40.0, 0.008)], "run.duration_s=7.0")
    assert not wall_bounds.blind_in_window(row) and wall_bounds.problems(row) == [], row


def test_at_8_mm_with_the_sine_as_the_approach_the_windows_error_is_the_first_contact_no_master_could_render(study):
    """With the sine as the approach, the first crest that reaches a wall at 8 mm (2.4 s) lies in the window. The
    master hears of the wall no sooner than D_b after the slave's contact, and the rendered force e_F compares for a
    slave tick j is the one of master tick j - D_f: the slave's contact ticks before onset + D_f + D_b can be rendered
    by nothing. The first contact is shorter than that plus 70 ms, and it holds nearly all of the window's squared
    error."""
    s = study[1][("model", 10000.0, 40.0, 0.008)]
    row, se = _run(s, *SINE_FIRST, series=True)
    assert wall_bounds.blind_in_window(row) and wall_bounds.problems(row) == []  # after the first: 7.9 %
    t, f_env = np.asarray(se["time_s"]), np.asarray(se["f_env"])
    e = aligned_force_error(np.asarray(se["f_rendered"]), f_env, np.asarray(se["delay_forward"]), s.run.period_s)
    c = f_env > 0.0
    i0 = int(np.argmax(c))
    i1 = i0 + int(np.argmax(~c[i0:]))
    blind_until = t[i0] + s.delay.forward.base_s + s.delay.backward.base_s
    assert row["first_contact_blind_end_s"] == pytest.approx(blind_until, abs=1e-9)
    assert row["window_start_s"] < t[i0] and t[i1] < blind_until + 0.07
    window = c & (t >= row["window_start_s"]) & np.isfinite(e)
    first = window & (t < t[i1])
    assert np.sum(e[first] ** 2) >= 0.95 * np.sum(e[window] ** 2)
    blind = first & (t < blind_until)
    assert np.all(np.abs(e[blind] + f_env[blind]) < 1e-9)  # nothing was rendered for the blind ticks: e_F = -f_env
    whole = row["bilateral.force_feedback_error_rms_n"] / row["bilateral.environment_force_max_n"]
    assert whole > 0.3  # 44.7 %: the bound is unreachable over this window


def test_direct_reflection_over_the_same_walls_is_unstable(study):
    row = _run(study[1][("direct", 3000.0, 40.0, 0.004)])
    assert not row["bilateral.stable"] and row["bilateral.port_energy_min_j"] < 0.0


def test_a_legitimate_contact_over_the_force_limit_names_the_limit_to_raise(study):
    # the wall 2 mm out met as before the exploratory approach (the sine as the approach, no provisional wall, samples
    # from 3 mm/s): the hand presses about 55 N into it. As shipped no wall of the study rests the slave (15.8 N here
    # with the sine as the approach: the provisional wall and the model from slower samples come sooner).
    former = [*SINE_FIRST, "feedback.provisional_wall=false", "estimator.min_speed_m_per_s=0.003"]
    s = apply_overrides(study[1][("model", 20000.0, 80.0, 0.002)], former)
    row = _run(s, void_ok=True)  # rested at the first contact: no metrics window, void (its warnings say why)
    assert "force" in row["slave_rest_causes"] and row["limits_to_raise"] == "safety.force_limit_n"
    assert any("raise safety.force_limit_n" in p for p in wall_bounds.problems(row))
    # raised, the same contact draws more than the 3 A current monitor: the next limit named; both raised, none
    raised = _run(s, "safety.force_limit_n=100.0", void_ok=True)
    assert "current" in raised["slave_rest_causes"] and raised["limits_to_raise"] == "safety.current_monitor_a"
    both = _run(s, "safety.force_limit_n=100.0", "safety.current_monitor_a=6.0")
    assert both["slave_rests"] == 0 and both["bilateral.environment_force_max_n"] > 50.0 and both["bilateral.stable"]
