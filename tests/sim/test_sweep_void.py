"""A sweep flags its void and tripped runs (issue 26): status "void", columns void, warnings, trips in the
results table, the counts in its summary line, exit code 3 with the cause named, hatched cells in the heat map."""

import pyarrow.parquet as pq

from common.lab.report_plot import line_by_gid
from common.lab.sweep import plot
from sweep_util import teleop, write

# A 30 kN/m wall trips the SMC runs on force before their metrics window opens (about 0.8 s into the run);
# without the SMC, and at 5 kN/m, the runs have metrics.
STIFF = """\
    name = "stiff-walls"
    description = "the 30 kN/m wall voids the SMC runs"
    scenario = "paper-contact-sine"
    set = ["run.duration_s=2.5"]

    [sweep]
    "smc.enabled" = [true, false]
    "environment.stiffness_n_per_m" = [5e3, 3e4]
    "delay.forward.base_s" = [0.1, 0.15]
"""


def test_a_sweep_of_the_30_kn_per_m_case_counts_its_void_runs(tmp_path):
    out = tmp_path / "stiff"
    r = teleop("sweep", write(tmp_path / "stiff.toml", STIFF), "--out", out, "--jobs", "1")
    assert r.returncode == 3, r.stderr
    assert "6 ok" in r.stdout and "2 void" in r.stdout and "2 tripped" in r.stdout, r.stdout
    assert "teleop sweep: void run (run 2: smc.enabled=True, environment.stiffness_n_per_m=30000.0" in r.stderr
    assert "after the slave's supervision tripped force at 0." in r.stderr
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert len(rows) == 8
    for row in rows:
        void = row["smc"] and row["environment.stiffness_n_per_m"] == 3e4
        assert row["void"] is void and row["status"] == ("void" if void else "ok"), row
        assert row["error"] is None
        assert (row["trips"] > 0) is void
        if void:
            assert row["model_following_error_max_m"] != row["model_following_error_max_m"]  # NaN
            assert "tripped force" in row["warnings"] and "safety.force_limit_n = 50" in row["warnings"]
        else:
            assert "tripped" not in row["warnings"]
    cols, meta = plot.load(out)
    fig = plot.heatmap_figure(cols, meta, "model_following_error_max_m", "delay.forward.base_s",
                              "environment.stiffness_n_per_m")
    hatched = sorted(p.get_gid() for ax in fig.axes for p in ax.patches if (p.get_gid() or "").startswith("void:"))
    assert hatched == ["void:smc=on:1:0", "void:smc=on:1:1"]
    labels = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert labels.count("1 void") == 2
    # the spread plot over the stiffness marks the void runs where the line has no point: a cross at 30 kN/m with
    # SMC, counted, in the legend (outside the data, right of the axes); none without SMC
    fig = plot.spread_figure(cols, meta, "model_following_error_max_m", "environment.stiffness_n_per_m")
    (ax,) = fig.axes
    crosses = {ln.get_gid(): ln for ln in ax.lines if (ln.get_gid() or "").startswith("void:")}
    assert list(crosses) == ["void:smc=on:1"], list(crosses)
    assert list(crosses["void:smc=on:1"].get_xdata()) == [3e4]
    assert [t.get_text().strip() for t in ax.texts if (t.get_gid() or "").startswith("void_label:")] == ["2 void"]
    assert list(line_by_gid(fig, "median:smc=on").get_xdata()) == [5e3]  # no point where every run is void
    legend = ax.get_legend()
    assert "with SMC: void runs, no metrics\n(a trip, or no command played)" in [t.get_text() for t in
                                                                                       legend.get_texts()]
    fig.canvas.draw()
    box, axes_box = legend.get_window_extent(), ax.get_window_extent()
    assert box.x0 >= axes_box.x1, (box, axes_box)  # the legend covers no data
