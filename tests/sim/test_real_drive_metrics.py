"""A real drive's run has no ground truth: its rows carry NaN for x_slave, v_slave and f_env (slave/station.py, a
station without ``truth``). Its errors are then taken on the encoder, the position the slave measured
(common/lab/metrics.py ``position_column``), and the truth columns wholly NaN are not a finding of the series check;
a true position that goes NaN part of the way still is."""

from __future__ import annotations

import numpy as np

from common.lab.lockstep import simulate
from common.lab.metrics import compute_metrics
from common.lab.series_check import check_series
from conftest import scenario


def _without_truth(series: dict) -> dict:
    out = dict(series)
    for c in ("x_slave", "v_slave", "f_env"):
        out[c] = np.full(len(series["time_s"]), np.nan)
    return out


def test_a_run_without_ground_truth_is_measured_on_the_encoder():
    s = scenario("paper-contact-sine")
    r = simulate(s)
    truth = r.metrics
    assert truth.position_source == "x_slave"
    series, found = check_series(_without_truth(r.series), s.run.period_s)
    assert found.warnings == []
    m = compute_metrics(series, s.run.metrics_start_s, s.run.period_s)
    assert m.position_source == "x_encoder" and not m.void
    res = s.plant.encoder_resolution_m
    for key in ("model_following_error_max_m", "tracking_error_max_m", "run_tracking_error_max_m"):
        a, b = getattr(m, key), getattr(truth, key)
        assert np.isfinite(a) and abs(a - b) <= res, (key, a, b)  # the encoder's rounding, at most a count
    assert np.isnan(m.contact_force_max_n)  # not measured


def test_a_true_position_that_goes_missing_part_of_the_way_is_still_a_finding():
    s = scenario("paper-contact-sine")
    series = dict(simulate(s).series)
    series["x_slave"] = series["x_slave"].copy()
    series["x_slave"][5000:5010] = np.nan
    _, found = check_series(series, s.run.period_s)
    assert any("x_slave 10" in w for w in found.warnings), found.warnings
    assert compute_metrics(series, s.run.metrics_start_s, s.run.period_s).position_source == "x_slave"


def test_the_report_says_the_errors_are_the_encoders():
    from common.lab.report import RunInfo, metrics_markdown

    s = scenario("paper-contact-sine")
    series = _without_truth(simulate(s).series)
    m = compute_metrics(series, s.run.metrics_start_s, s.run.period_s).to_dict()
    assert "errors taken on the encoder (x_encoder)" in metrics_markdown(m, RunInfo())
    truth = compute_metrics(simulate(s).series, s.run.metrics_start_s, s.run.period_s).to_dict()
    assert "errors taken on the encoder" not in metrics_markdown(truth, RunInfo())
