"""Whole-run figures beside the window's (issue 23, item 2): the peaks over the whole run, a warning when one is
more than 1.5x the window's (a transient the window leaves out), and the report's table of both."""

import numpy as np
import pytest

from common.lab.lockstep import simulate
from common.lab.metrics import TRANSIENT_RATIO, compute_metrics, hidden_transients
from common.lab.report import metrics_markdown, run_info
from common.lab.verdict import WINDOW_TRANSIENT, assess
from conftest import scenario


def _peak(x, sel):
    x = np.abs(np.asarray(x, dtype=float)[sel])
    return float(np.max(x[np.isfinite(x)]))


@pytest.fixture(scope="module")
def runs():
    return {a: simulate(scenario("paper-contact-sine", f"start.aligned={a}")) for a in ("false", "true")}  # true: shipped


def test_whole_run_peaks_are_the_maxima_from_the_first_to_the_last_command(runs):
    r = runs["false"]
    m, s = r.metrics, r.series
    t = s["time_s"]
    whole = (t >= m.first_command_s) & (t <= m.window_end_s)
    window = (t >= m.window_start_s) & (t <= m.window_end_s)
    assert m.run_speed_max_m_per_s == _peak(s["v_slave"], whole)
    assert m.speed_max_m_per_s == _peak(s["v_slave"], window)
    assert m.run_contact_force_max_n == _peak(s["f_env"], whole)
    assert m.run_tracking_error_max_m == _peak(s["x_slave"] - s["x_master_delayed"], whole)
    assert m.run_model_following_error_max_m == _peak(s["x_virtual"] - s["x_slave"], whole)
    for w, a in ((m.speed_max_m_per_s, m.run_speed_max_m_per_s), (m.contact_force_max_n, m.run_contact_force_max_n),
                 (m.tracking_error_max_m, m.run_tracking_error_max_m)):
        assert a >= w


def test_a_start_up_transient_is_warned_about_and_an_aligned_start_has_none(runs):
    m = runs["false"].metrics
    assert m.run_speed_max_m_per_s > TRANSIENT_RATIO * m.speed_max_m_per_s  # 0.060 against 0.038 m/s
    v = assess(m, runs["false"].scenario.to_dict())
    texts = [w for w, cause in v.causes if cause == WINDOW_TRANSIENT]
    assert len(texts) == 1 and "slave speed" in texts[0] and texts[0] in v.warnings and not v.void
    aligned = runs["true"].metrics
    assert hidden_transients(aligned) == []
    assert aligned.run_speed_max_m_per_s <= 1.1 * aligned.speed_max_m_per_s
    assert aligned.run_contact_force_max_n <= 1.1 * aligned.contact_force_max_n
    assert assess(aligned, runs["true"].scenario.to_dict()).warnings == ()


def test_the_rule_fires_on_force_too_and_not_on_equal_peaks():
    t = np.arange(3000) * 1e-3
    f = np.where((t > 0.2) & (t < 0.25), 12.0, 3.0)
    s = {"time_s": t, "f_env": f, "v_slave": np.full(t.size, 0.01), "x_slave": np.zeros(t.size),
         "x_virtual": np.zeros(t.size), "x_master_delayed": np.zeros(t.size)}
    m = compute_metrics(s, 1.0, 1e-3)
    assert m.contact_force_max_n == 3.0 and m.run_contact_force_max_n == 12.0
    (text,) = hidden_transients(m)
    assert "contact force (12 N) is 4.0x" in text
    s["f_env"] = np.full(t.size, 3.0)
    assert hidden_transients(compute_metrics(s, 1.0, 1e-3)) == []


def test_a_peak_outside_a_window_without_contact_says_so_in_words():
    """A window with no contact (0 N) and a whole-run peak before it: no "infx" ratio."""
    t = np.arange(3000) * 1e-3
    s = {"time_s": t, "f_env": np.where((t > 0.2) & (t < 0.25), 10.9, 0.0), "v_slave": np.full(t.size, 0.01),
         "x_slave": np.zeros(t.size), "x_virtual": np.zeros(t.size), "x_master_delayed": np.zeros(t.size)}
    (text,) = hidden_transients(compute_metrics(s, 1.0, 1e-3))
    assert text == ("the whole run's peak contact force (10.9 N) lies outside the metrics window, which has none "
                    "(0 N): a transient the window leaves out")


def test_the_report_tables_the_window_beside_the_whole_run(runs):
    r = runs["false"]
    md = metrics_markdown(r.metrics.to_dict(), run_info({"scenario": r.scenario.to_dict()}))
    row = next(line for line in md.splitlines() if line.startswith("| slave speed max"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert float(cells[1]) == pytest.approx(1e3 * r.metrics.speed_max_m_per_s, rel=0.01)  # 38.2 mm/s
    assert float(cells[2]) == pytest.approx(1e3 * r.metrics.run_speed_max_m_per_s, rel=0.01)  # 60.2 mm/s
    assert "| peak | window | whole run | unit |" in md
