"""teleop report's force figure and teleop compare --feedback (common/lab/report_force.py), on short bilateral runs."""

import json

import numpy as np
import pytest

from common.lab import cli, report, report_plot
from common.lab.report_plot import line_by_gid, png_size
from common.lab.report_force import compare_modes_figure as report_force_figure
from common.lab.report_force import delayed, force_figure

# 4 s: the sine as the approach (the exploratory approach and the window after it would take 4.1 s)
SHORT = ["--set", "run.duration_s=4", "--set", "operator.approach=false", "--set", "run.metrics_start_s=1.0"]


@pytest.fixture(scope="module")
def bilateral_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("bilateral")
    assert cli.main(["sim", "bilateral-contact-sine", *SHORT, "--out", str(run_dir), "--json"]) == 0
    assert cli.main(["report", str(run_dir)]) == 0
    return run_dir


def test_report_adds_the_force_figure_and_the_bilateral_metrics(bilateral_run):
    out = bilateral_run / "report"
    assert png_size(out / "force.png") == report_plot.FIG_PIXELS
    doc = json.loads((out / "report.json").read_text())
    sim = json.loads((bilateral_run / "metrics.json").read_text())
    for key in ("force_feedback_error_rms_n", "stiffness_estimate_n_per_m", "master_penetration_max_m", "stable"):
        assert doc["bilateral"][key] == sim[key]
    assert "## Force feedback" in (out / "report.md").read_text() and "force.png" in (out / "report.md").read_text()


def test_force_figure_plots_rendered_true_and_delayed_estimate(bilateral_run):
    series, md, _ = report.load_run(bilateral_run)
    fig = force_figure(series, md)
    t = series["time_s"]
    for gid, col in (("f_rendered", "f_rendered"), ("f_env", "f_env")):
        np.testing.assert_array_equal(line_by_gid(fig, gid).get_ydata(), series[col])
    est = line_by_gid(fig, "f_estimate_delayed").get_ydata()
    j = 2500  # 100 ms of backward delay: the estimate of tick j - 100 arrives at tick j
    assert series["delay_backward"][j] == pytest.approx(0.1)
    assert est[j] == series["f_estimate"][j - 100]
    np.testing.assert_array_equal(line_by_gid(fig, "k_estimate").get_ydata(), series["k_estimate"] * 1e-3)
    np.testing.assert_array_equal(line_by_gid(fig, "x_wall").get_ydata(), series["x_wall"] * 1e3)
    assert line_by_gid(fig, "k_rendered") is not None and line_by_gid(fig, "xw_rendered") is not None
    assert np.all(np.isnan(delayed(np.ones(5), np.full(5, np.nan), 1e-3)))
    assert t.size == 4000


def test_a_scripted_run_has_no_force_figure(tmp_path):
    assert cli.main(["sim", "paper-contact-sine", "--set", "run.duration_s=2", "--out", str(tmp_path)]) == 0
    assert cli.main(["report", str(tmp_path), "--json"]) == 0
    assert not (tmp_path / "report" / "force.png").exists()
    assert "bilateral" not in json.loads((tmp_path / "report" / "report.json").read_text())


def test_compare_feedback_modes(tmp_path, capsys):
    assert cli.main(["compare", "bilateral-contact-sine", "--feedback", *SHORT, "--out", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    modes = doc["modes"]
    assert list(modes) == ["none", "direct", "model"]
    assert [m["feedback_mode"] for m in modes.values()] == ["none", "direct", "model"]
    assert modes["direct"]["force_feedback_error_rms_n"] > 3 * modes["model"]["force_feedback_error_rms_n"]
    assert png_size(tmp_path / "compare_feedback.png") == report_plot.FIG_PIXELS
    for m in modes:
        assert (tmp_path / m / "series.parquet").is_file()
    text = (tmp_path / "compare_feedback.md").read_text()
    assert "| force-feedback error RMS |" in text and "compare_feedback.png" in text
    assert cli.main(["compare", "paper-contact-sine", "--feedback"]) == 2  # not a bilateral scenario


def test_report_of_a_process_run_gives_the_run_force_error(bilateral_run, tmp_path, capsys):
    """A real-time run's two recordings (master.parquet, slave.parquet, each with its tick column, the slave's
    ``cseq``), here cut out of the simulator's series: ``teleop report`` gives the force-feedback error the
    run's own summary gives (the simulator's), not that of the master's columns joined at the command in
    force, which shifts f_rendered by one forward delay more."""
    from common.sim_columns import BILATERAL_MASTER_COLUMNS, BILATERAL_SLAVE_COLUMNS, MASTER_COLUMNS, SLAVE_COLUMNS
    from common.timeseries import read_series, write_series

    series, md = read_series(bilateral_run / "series.parquet")
    sim = json.loads((bilateral_run / "metrics.json").read_text())
    tick = np.arange(series["time_s"].size, dtype=np.float64)
    for role, names, ran in (("master", MASTER_COLUMNS + BILATERAL_MASTER_COLUMNS, "master_ran"),
                             ("slave", SLAVE_COLUMNS + BILATERAL_SLAVE_COLUMNS, "slave_ran")):
        rows = np.asarray(series[ran]) > 0.5
        cols = {"tick": tick[rows], "time_s": series["time_s"][rows],
                **{c: np.asarray(series[c])[rows] for c in names}}
        if role == "slave":
            cols["cseq"] = cols.pop("command_seq")
        write_series(tmp_path / f"{role}.parquet", cols)
        (tmp_path / f"{role}.json").write_text(json.dumps({"resolved_scenario": sim["resolved_scenario"],
                                                           "t0_monotonic_s": 100.0}))
    capsys.readouterr()
    assert cli.main(["report", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "processes"
    md = (tmp_path / "report" / "report.md").read_text()
    assert "## Timing health" in md and "| skipped ticks | 0.00 % | 0.00 % |" in md, md
    for key in ("force_feedback_error_rms_n", "force_feedback_error_max_n", "master_penetration_max_m"):
        assert doc["bilateral"][key] == pytest.approx(sim[key], rel=0.05), key


def test_compare_feedback_notes_a_tripped_and_a_void_column(tmp_path, capsys):
    """Issue 26: a 12 kN/m wall at 4 mm trips the "none" run on force and voids the "direct" one; the table
    marks both columns and notes why, and the comparison exits 3 naming the void run and its cause."""
    args = ["compare", "bilateral-contact-sine", "--feedback", "--modes", "none,direct", "--set", "run.duration_s=3", "--set", "operator.approach=false", "--set", "run.metrics_start_s=1.0",
            "--set", "environment.stiffness_n_per_m=12000", "--set", "environment.wall_position_m=0.004"]
    capsys.readouterr()
    assert cli.main(args) == 3
    out = capsys.readouterr()
    # the trip (aligned, the start has no transient the window hides: issue 23; the yank of the unaligned start was the
    # second warning)
    assert "| metric | none (1 warning) | direct (void) | unit |" in out.out
    assert "- none: doubtful run: the slave's supervision tripped force at 2." in out.out
    assert "- direct: void run: no metrics window" in out.out
    assert "teleop compare: void run (direct), no metrics: no metrics window" in out.err
    # the figure too: each stopped mode's stop drawn and named with its instant, the void mode called void
    out_dir = tmp_path / "cmp"
    assert cli.main([*args, "--out", str(out_dir)]) == 3
    by_mode = {m: report.load_run(out_dir / m)[0] for m in ("none", "direct")}
    fig = report_force_figure(by_mode, report.load_run(out_dir / "direct")[1])
    ax_f = fig.axes[0]
    stops = {ln.get_gid(): ln.get_xdata()[0] for ln in ax_f.lines if (ln.get_gid() or "").startswith("stop:")}
    assert set(stops) == {"stop:none:0", "stop:direct:0"}, stops
    assert 2.0 < stops["stop:none:0"] < 2.8 and stops["stop:direct:0"] < 1.5, stops
    labels = [t.get_text() for t in ax_f.get_legend().get_texts()]
    assert f"none: slave stopped by its supervision at {stops['stop:none:0']:.2f} s (see the notes)" in labels, labels
    assert "direct (void run: no metrics window): wall force on the slave" in labels
    assert "none: wall force on the slave" in labels
