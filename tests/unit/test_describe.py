"""Labels come from what a run stored: every delay profile kind in words, and "unknown" (never a default) where
a run does not say."""

from __future__ import annotations

import numpy as np

from common.lab import cli, report, report_figures, report_plot
from common.lab.describe import describe_delay, describe_environment, describe_smc, describe_spec


def test_every_profile_kind_in_words():
    assert describe_delay({"kind": "constant", "base_s": 0.1}) == "constant 100 ms"
    assert describe_delay({"kind": "uniform", "base_s": 0.1, "spread_s": 0.02, "loss": 0.01}) == \
        "uniform 100 ms ± 20 ms, 1 % loss"
    assert describe_delay({"kind": "pareto", "base_s": 0.005, "jitter_s": 0.003, "loss_model": "gilbert-elliott",
                           "ge_p": 0.01, "ge_r": 0.3, "duplicate": 0.001, "reorder": True}) == \
        ("pareto 5 ms, std 3 ms, Gilbert-Elliott loss p=0.01 r=0.3 loss_good=0 loss_bad=1, 0.1 % duplicated, "
         "reordering")
    sched = {"kind": "schedule", "segments": [{"start_s": 0.0, "kind": "constant", "base_s": 0.05, "ramp": True},
                                              {"start_s": 5.0, "kind": "constant", "base_s": 0.2}]}
    assert describe_delay(sched) == "schedule: from 0 s constant 50 ms, ramping to; from 5 s constant 200 ms"
    assert describe_delay({"kind": "trace", "trace_path": "wifi-congested.csv", "trace_loop": False}) == \
        "trace wifi-congested.csv"
    assert describe_delay(None) == "unknown" and describe_environment(None) == "unknown" and describe_smc({}) == "unknown"
    assert describe_spec("uniform base=100ms spread=20ms loss=1%") == "uniform 100 ms ± 20 ms, 1 % loss"


def test_sim_report_names_a_schedule_profile(tmp_path, capsys):
    run = tmp_path / "sched"
    assert cli.main(["sim", "paper-contact-triangle", "--set", "run.duration_s=3", "--set", "delay.forward.kind='schedule'",
                     "--set", "delay.forward.segments=[{start_s=0, base_s=0.05, ramp=true}, {start_s=2, base_s=0.2}]",
                     "--out", str(run)]) == 0
    capsys.readouterr()
    assert cli.main(["report", str(run)]) == 0
    md = capsys.readouterr().out
    assert "delay forward: schedule: from 0 s constant 50 ms, ramping to; from 2 s constant 200 ms" in md
    assert "delay backward: constant 100 ms" in md and "wall at 6 mm" in md


def test_a_run_that_stored_no_scenario_is_labelled_unknown():
    t = np.arange(3000) * 1e-3
    series = {"time_s": t, "x_master_delayed": np.zeros_like(t), "x_slave": np.zeros_like(t),
              "x_virtual": np.zeros_like(t), "f_env": np.zeros_like(t)}
    for md in ({}, {"summary": {"scenario": "paper-contact-sine"}}):  # a name alone is not the scenario
        info = report.run_info(md)
        assert info.smc_text == "unknown" and info.environment_text == "unknown"
        assert info.delay_forward == "unknown" and info.wall_position_m is None
        fig = report_figures.positions_figure(series, md)
        assert "free motion" not in report_plot.caption(fig) and "environment unknown" in report_plot.caption(fig)
        text = report.metrics_markdown(report.run_metrics(series, md), info)
        assert "- SMC: unknown" in text and "- environment: unknown" in text
