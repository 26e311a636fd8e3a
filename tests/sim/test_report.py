"""teleop report / teleop compare: the PNGs exist at the fixed pixel size, the plotted lines are the
run's columns (checked on the Figure objects common.lab.report_figures builds), the metric tables agree with
``teleop sim``, and the comparison shows the uncompensated drift (docs/paper-notes.md, finding 1)."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from common.lab import cli, report, report_figures, report_plot
from common.lab.report import MM, MS, UM
from common.lab.report_plot import FIG_PIXELS, line_by_gid

SHORT = ["--set", "run.duration_s=3"]
METRIC_KEYS = ("model_following_error_max_m", "model_following_error_rms_m", "tracking_error_max_m",
               "tracking_error_rms_m", "contact_force_max_n", "duration_s", "ticks")


def _png_size(path) -> tuple[int, int]:
    with open(path, "rb") as fh:
        head = fh.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    """A 3 s paper-contact-sine run from ``teleop sim --out`` and its ``teleop report``."""
    base = tmp_path_factory.mktemp("report")
    run_dir = base / "run"
    assert cli.main(["sim", "paper-contact-sine", *SHORT, "--out", str(run_dir), "--json"]) == 0
    assert cli.main(["report", str(run_dir)]) == 0  # default output: RUN/report
    series, metadata, path = report.load_run(run_dir)
    return run_dir, run_dir / "report", series, metadata


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare") / "cmp"
    assert cli.main(["compare", "paper-contact-sine", "--out", str(out)]) == 0
    return out, json.loads((out / "compare.json").read_text())


def test_subcommands_registered():
    assert cli.SUBCOMMANDS["report"] == "common.lab.commands.report"
    assert cli.SUBCOMMANDS["compare"] == "common.lab.commands.compare"
    cli.build_parser()


def test_report_writes_pngs_of_the_fixed_size(sim_run):
    _, out, _, _ = sim_run
    assert FIG_PIXELS == (1200, 780)
    for name in report_figures.REPORT_FIGURES:
        png = out / f"{name}.png"
        assert png.is_file(), png
        assert _png_size(png) == FIG_PIXELS
        assert report_plot.png_size(png) == FIG_PIXELS
    import matplotlib.image as mpimg

    assert mpimg.imread(out / "positions.png").shape[:2] == (FIG_PIXELS[1], FIG_PIXELS[0])


def test_report_metrics_match_sim(sim_run):
    run_dir, out, series, metadata = sim_run
    stored = json.loads((run_dir / "metrics.json").read_text())
    doc = json.loads((out / "report.json").read_text())
    for k in ("scenario", "smc", *METRIC_KEYS, "wall_time_s", "link"):
        assert doc[k] == stored[k], k  # recomputed from the series: the same numbers, bit for bit
    assert doc["ticks"] == 3000 and doc["duration_s"] == pytest.approx(3.0)
    assert set(doc["figures"]) == set(report_figures.REPORT_FIGURES)
    md = (out / "report.md").read_text()
    assert f"| model-following error max \\|e_mf\\| | {stored['model_following_error_max_m'] * 1e6:.1f} | µm |" in md
    assert "![positions](positions.png)" in md


def test_position_figure_plots_the_run(sim_run):
    _, _, series, metadata = sim_run
    t = series["time_s"]
    fig = report_figures.positions_figure(series, metadata)
    ax = fig.axes[0]
    assert "cf. paper Fig. 7" in fig.get_suptitle()
    assert ax.get_ylabel() == "position [mm]"
    cols = ("x_master", "x_master_delayed", "x_slave", "x_virtual")
    for i, col in enumerate(cols):
        line = ax.lines[i]
        assert line.get_gid() == col
        np.testing.assert_array_equal(line.get_xdata(), t)
        np.testing.assert_array_equal(line.get_ydata(), series[col] * MM)
    wall = line_by_gid(fig, "wall")
    assert metadata["scenario"]["environment"]["enabled"]
    assert np.all(np.asarray(wall.get_ydata()) == metadata["scenario"]["environment"]["wall_position_m"] * MM)
    lim = ax.dataLim
    ys = np.concatenate([series[c] for c in cols]) * MM
    assert lim.y0 <= ys.min() and lim.y1 >= ys.max()
    assert lim.x0 <= t[0] and lim.x1 >= t[-1]


def test_error_figure_plots_the_errors_of_the_run(sim_run):
    _, _, series, metadata = sim_run
    fig = report_figures.errors_figure(series, metadata)
    assert "cf. paper Fig. 8" in fig.get_suptitle()
    e_trk = (series["x_slave"] - series["x_master_delayed"]) * UM
    e_mf = (series["x_virtual"] - series["x_slave"]) * UM
    for ax, gid, e, unit in zip(fig.axes, ("e_trk", "e_mf"), (e_trk, e_mf), ("[µm]", "[µm]")):
        line = line_by_gid(fig, gid)
        assert line.axes is ax and ax.get_ylabel().endswith(unit)
        np.testing.assert_array_equal(line.get_ydata(), e)
        # dataLim holds all the data even where the view is zoomed past the start-up transient
        assert ax.dataLim.y0 <= e.min() and ax.dataLim.y1 >= e.max()
        sel = series["time_s"] >= 1.0
        lo, hi = ax.get_ylim()
        assert lo <= e[sel].min() and hi >= e[sel].max()  # the metrics window is always in view


def test_control_and_delay_figures_plot_the_run(sim_run):
    _, _, series, metadata = sim_run
    fig = report_figures.control_figure(series, metadata)
    ax_i, ax_f = fig.axes
    assert ax_i.get_ylabel() == "current [A]" and ax_f.get_ylabel() == "force [N]"
    for col, ax in (("i_command", ax_i), ("u_smc", ax_i), ("current", ax_i), ("dob_estimate", ax_f), ("f_env", ax_f)):
        line = line_by_gid(fig, col)
        assert line.axes is ax
        np.testing.assert_array_equal(line.get_ydata(), series[col])
        assert ax.dataLim.y0 <= series[col].min() and ax.dataLim.y1 >= series[col].max()
    assert series["f_env"].max() > 1.0  # the run does touch the wall

    fig = report_figures.delays_figure(series, metadata)
    (ax,) = fig.axes
    assert ax.get_ylabel() == "delay [ms]"
    for col in ("delay_forward", "delay_backward"):
        np.testing.assert_array_equal(line_by_gid(fig, col).get_ydata(), series[col] * MS)  # NaN before the first packet
        d = series[col][np.isfinite(series[col])] * MS
        assert ax.dataLim.y0 <= d.min() and ax.dataLim.y1 >= d.max()
        assert d.max() == pytest.approx(100.0)


def test_figures_render_deterministically(sim_run, tmp_path):
    _, out, series, metadata = sim_run
    with report_plot.style():  # as teleop report draws it
        paths = report_plot.save_figures({"positions": report_figures.positions_figure(series, metadata)}, tmp_path)
    assert paths["positions"].read_bytes() == (out / "positions.png").read_bytes()


def test_recording_without_metadata_or_some_columns(tmp_path):
    """A real-time recording may lack metadata and columns: no wall, no crash, lines for what is there."""
    from common.timeseries import write_series

    t = np.arange(2000) * 1e-3
    x = 0.004 * np.sin(2 * np.pi * t)
    series = {"time_s": t, "x_master": x, "x_master_delayed": np.roll(x, 100), "x_slave": np.roll(x, 101),
              "x_virtual": np.roll(x, 101) + 1e-6, "f_env": np.zeros_like(t), "delay_forward": np.full_like(t, 0.1)}
    write_series(tmp_path / "rec" / "series.parquet", series)
    assert cli.main(["report", str(tmp_path / "rec"), "--out", str(tmp_path / "out")]) == 0
    figs = report_figures.report_figures(series, {})
    with pytest.raises(KeyError):
        line_by_gid(figs["positions"], "wall")
    with pytest.raises(KeyError):
        line_by_gid(figs["control"], "u_smc")
    np.testing.assert_array_equal(line_by_gid(figs["positions"], "x_slave").get_ydata(), series["x_slave"] * MM)
    for name in report_figures.REPORT_FIGURES:
        assert report_plot.png_size(tmp_path / "out" / f"{name}.png") == FIG_PIXELS
    doc = json.loads((tmp_path / "out" / "report.json").read_text())
    assert doc["model_following_error_max_m"] == pytest.approx(1e-6)


def test_report_of_a_missing_run_fails_cleanly(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path / "nothing")]) == 2
    assert "no such run" in capsys.readouterr().err


def test_compare_metric_sets_and_ratio(compared, capsys):
    out, doc = compared
    on, off = doc["compensated"], doc["uncompensated"]
    assert on["smc"] is True and off["smc"] is False
    for k in METRIC_KEYS:
        assert k in on and k in off
    # docs/paper-notes.md finding 1: without the SMC the slave drifts away from the virtual slave (mm vs tens of um)
    assert off["model_following_error_max_m"] >= 20 * on["model_following_error_max_m"]
    assert off["model_following_error_max_m"] > 1e-3 and on["model_following_error_max_m"] < 1e-4
    assert doc["ratio"]["model_following_error_max_m"] == pytest.approx(
        off["model_following_error_max_m"] / on["model_following_error_max_m"])
    # the compensated half is exactly what teleop sim reports for the scenario
    capsys.readouterr()
    assert cli.main(["sim", "paper-contact-sine", "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    for k in METRIC_KEYS:
        assert on[k] == sim[k], k
    md = (out / "compare.md").read_text()
    assert "| compensated | uncompensated |" in md and "ratio uncomp/comp" in md


def test_compare_figures(compared):
    out, doc = compared
    for name in report_figures.COMPARE_FIGURES:
        assert report_plot.png_size(out / f"{name}.png") == FIG_PIXELS
    s_on, md_on, _ = report.load_run(out / "compensated")
    s_off, md_off, _ = report.load_run(out / "uncompensated")
    assert md_on["summary"]["smc"] is True
    figs = report_figures.compare_figures(s_on, s_off, md_on)
    fig = figs["compare_errors"]
    assert "cf. paper Fig. 8" in fig.get_suptitle()
    for which, s in (("compensated", s_on), ("uncompensated", s_off)):
        line = line_by_gid(fig, f"e_mf:{which}")
        np.testing.assert_array_equal(line.get_ydata(), (s["x_virtual"] - s["x_slave"]) * UM)
        line = line_by_gid(fig, f"e_trk:{which}")
        np.testing.assert_array_equal(line.get_ydata(), (s["x_slave"] - s["x_master_delayed"]) * UM)
        pos = line_by_gid(figs["compare_positions"], f"x_slave:{which}")
        np.testing.assert_array_equal(pos.get_ydata(), s["x_slave"] * MM)
    titles = [ax.get_title(loc="right") for ax in figs["compare_positions"].axes]
    assert "cf. paper Fig. 7" in titles[0] and "cf. paper Fig. 4" in titles[1]
    # the reported metrics are those of the stored series
    assert report.run_metrics(s_off, md_off)["model_following_error_max_m"] == doc["uncompensated"]["model_following_error_max_m"]


def test_a_simulator_report_says_no_warnings_and_explains_the_regulator(tmp_path, capsys):
    """Issue 26: an explicit "no warnings" line with the verdict's rules; the raw and the played delay (100 +-
    20 ms plays at 120 ms) and why; no timing table for a simulator run (it has no timing)."""
    from common.lab import cli

    run = tmp_path / "var"
    assert cli.main(["sim", "paper-contact-sine-variable", "--set", "run.duration_s=3", "--out", str(run)]) == 0
    assert cli.main(["report", str(run)]) == 0
    md = (run / "report" / "report.md").read_text()
    assert "- no warnings: none of the verdict's rules fired" in md
    assert "doubtful: a process skipped more than 1 % of its ticks" in md
    assert "| forward | uniform 100 ms ± 20 ms, 1 % loss (profile) | p50 120.0 ms, min 120.0 ms, max 120.0 ms |" in md
    assert "largest arrival offset of the last 5 s (link.playout_window_s)" in md
    assert "## Timing health" not in md


@pytest.mark.parametrize("fmt, magic", [("pdf", b"%PDF"), ("svg", b"<?xml")])
def test_report_writes_vector_figures_reproducibly(sim_run, tmp_path, fmt, magic):
    """--format pdf|svg: every figure in that format, the same bytes twice (no date, no software stamp)."""
    from common.lab import cli

    run_dir = sim_run[0]
    for out in ("a", "b"):
        assert cli.main(["report", str(run_dir), "--out", str(tmp_path / out), "--format", fmt]) == 0
    for name in ("positions", "errors", "control", "delays"):
        data = (tmp_path / "a" / f"{name}.{fmt}").read_bytes()
        assert data.startswith(magic) and data == (tmp_path / "b" / f"{name}.{fmt}").read_bytes(), name
    assert f"![errors](errors.{fmt})" in (tmp_path / "a" / "report.md").read_text()


def test_a_report_flags_a_trip_in_its_text_and_shades_it(tmp_path):
    """Issue 26: a 12 kN/m wall at 4 mm trips on force at about 2.4 s: the report's warnings say so, and the
    figures shade the span the slave was stopped, from the trip to the end."""
    from common.lab import cli

    run = tmp_path / "trip"
    assert cli.main(["sim", "paper-contact-sine", "--set", "environment.wall_position_m=0.004", "--set",
                     "environment.stiffness_n_per_m=12000.0", "--set", "run.duration_s=4", "--out", str(run)]) == 0
    assert cli.main(["report", str(run)]) == 0
    md = (run / "report" / "report.md").read_text()
    assert "- doubtful run: the slave's supervision tripped force at 2." in md
    series, metadata, _ = report.load_run(run)
    fig = report_figures.errors_figure(series, metadata)
    spans = [p for ax in fig.axes for p in ax.patches if (p.get_gid() or "").startswith("supervision:")]
    assert len(spans) == 2  # one per panel
    x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()
    assert 2.0 < x0 < 2.8 and x1 == pytest.approx(series["time_s"][-1])


def test_compare_figures_of_a_run_that_trips_shade_its_stop_and_give_the_tables_maxima(tmp_path):
    """Issue 26: the 12 kN/m wall at 4 mm trips the SMC run on force at about 2.4 s, the run without the SMC goes on.
    The compare figure shades the stopped span as the SMC run's and gives each run's maximum over its own metrics
    window, the numbers of the compare table (over the SMC run's window, the uncompensated maxima were smaller)."""
    out = tmp_path / "cmp"
    assert cli.main(["compare", "paper-contact-sine", "--set", "environment.wall_position_m=0.004", "--set",
                     "environment.stiffness_n_per_m=12000", "--set", "run.duration_s=4", "--out", str(out)]) == 0
    doc = json.loads((out / "compare.json").read_text())
    s_on, md_on, _ = report.load_run(out / "compensated")
    s_off, _md_off, _ = report.load_run(out / "uncompensated")
    fig = report_figures.compare_figures(s_on, s_off, md_on)["compare_errors"]
    for ax in fig.axes:
        spans = [p for p in ax.patches if (p.get_gid() or "").startswith("supervision:")]
        assert [p.get_gid() for p in spans] == ["supervision:with SMC:0"], [p.get_gid() for p in ax.patches]
        assert 2.0 < spans[0].get_x() < 2.8  # the trip
        assert "with SMC: slave stopped by its supervision (see the warnings)" in [t.get_text() for t in
                                                                                  ax.get_legend().get_texts()]
    for gid, key in (("e_trk", "tracking_error_max_m"), ("e_mf", "model_following_error_max_m")):
        for which, word in (("compensated", "with"), ("uncompensated", "without")):
            label = line_by_gid(fig, f"{gid}:{which}").get_label()
            assert label == f"{word} SMC, max {doc[which][key] * UM:.1f} µm", (label, doc[which][key])


def test_the_delays_figure_draws_a_relay_records_raw_delays_under_the_played_ones(sim_run, tmp_path):
    """Issue 26 item 7: the report shows the raw and the effective delay. A relay record (netem.parquet) beside a
    process run's slave.json: each delivered packet's held delay at its departure on the slave's time axis."""
    from common.lab.report_delay import raw_delay_points
    from common.timeseries import write_series

    dep = np.array([100.5, 100.6, 100.7, 100.8])
    write_series(tmp_path / "netem.parquet", {
        "direction": np.array([0.0, 1.0, 0.0, 0.0]), "held_delay_s": np.array([0.11, 0.09, np.nan, 0.12]),
        "actual_departure_s": dep})
    assert raw_delay_points(tmp_path) is None  # no slave summary: no time axis to put the packets on
    (tmp_path / "slave.json").write_text(json.dumps({"t0_monotonic_s": 100.0}))
    raw = raw_delay_points(tmp_path)
    np.testing.assert_allclose(raw["forward"][0], [0.5, 0.8])  # the lost packet (NaN) left out
    np.testing.assert_allclose(raw["forward"][1], [0.11, 0.12])
    np.testing.assert_allclose(raw["backward"][0], [0.6])
    _run_dir, _out, series, md = sim_run
    fig = report_figures.delays_figure(series, md, raw)
    np.testing.assert_allclose(line_by_gid(fig, "raw:forward").get_ydata(), [110.0, 120.0])  # ms
    np.testing.assert_allclose(line_by_gid(fig, "raw:backward").get_xdata(), [0.6])
    assert line_by_gid(fig, "delay_forward") is not None and "Raw and effective delays" in fig.get_suptitle()
    assert "Effective delays" in report_figures.delays_figure(series, md).get_suptitle()  # a simulator run: no record


def test_a_recordings_delay_regulator_takes_the_raw_delays_from_its_relay_telemetry(tmp_path):
    """A `teleop record` directory has no netem.parquet, but its segments hold the relay's per-packet rows, live
    profile switches included: the raw column is theirs, not the scenario's profile text (a compose run switched
    to 200 +- 20 ms said "constant 100 ms (profile)" beside a played delay of 419 ms)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from common.lab.report_delay import regulator_markdown

    seg = tmp_path / "segments"
    seg.mkdir()
    held = np.r_[np.full(500, 0.1), np.full(500, 0.2)]  # switched from 100 to 200 ms
    d = np.tile([0.0, 1.0], 500)
    pq.write_table(pa.table({"direction": d, "arrival_s": np.arange(1000) * 1e-3, "held_delay_s": held,
                             "intended_delay_s": held, "error_s": np.zeros(1000)}), seg / "netem-00000.parquet")
    series = {"time_s": np.arange(2000) * 1e-3, "delay_forward": np.full(2000, 0.2), "delay_backward": np.full(2000, 0.2)}
    text = regulator_markdown(series, {}, {"forward": "constant 100 ms", "backward": "constant 100 ms"}, (0.0, 2.0),
                              tmp_path)
    assert "max 200.0 ms (relay telemetry, recorded)" in text and "(profile)" not in text
    assert "(profile)" in regulator_markdown(series, {}, {"forward": "constant 100 ms"}, (0.0, 2.0), tmp_path / "no")
