"""teleop sweep plot: the heat map (SMC on / off side by side) and the seed-spread plot show the table's data."""

import io

import numpy as np
import pandas as pd
import pytest

from common.lab.report_plot import FIG_PIXELS, line_by_gid, png_size
from common.lab.sweep import plot
from common.lab.sweep.executors import LocalPool
from common.lab.sweep.expand import expand
from common.lab.sweep.runner import run_sweep
from common.lab.sweep.load import spec_from_dict
from common.lab.sweep.spec import SweepError
from sweep_util import teleop

METRIC = "model_following_error_max_m"
X, Y = "delay.forward.base_s", "environment.stiffness_n_per_m"


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "plotted"
    spec = spec_from_dict({"name": "plotted", "scenario": "paper-contact-sine-variable", "set": ["run.duration_s=1.5"],
                           "sweep": {"smc.enabled": [True, False], X: [0.05, 0.1, 0.15], Y: [1e3, 1e4],
                                     "repeat": {"count": 3}}})
    pool = LocalPool(2)
    try:
        s = run_sweep(expand(spec), out, pool, out=io.StringIO(), err=io.StringIO(), tty=False)
    finally:
        pool.close()
    assert s.ok == 36
    return out


def frame(sweep_dir):
    return pd.read_parquet(sweep_dir / "results.parquet")


def test_heat_map_cells_are_the_medians_over_the_seeds_side_by_side(sweep_dir):
    cols, meta = plot.load(sweep_dir)
    fig = plot.heatmap_figure(cols, meta, METRIC, X, Y)
    df = frame(sweep_dir)
    images = {im.get_gid(): im for ax in fig.axes for im in ax.images}
    assert set(images) == {"heatmap:smc=on", "heatmap:smc=off"}
    for name, smc in (("smc=on", True), ("smc=off", False)):
        want = df[df.smc == smc].pivot_table(index=Y, columns=X, values=METRIC, aggfunc="median").sort_index()
        got = images[f"heatmap:{name}"].get_array()
        assert got.shape == (2, 3) and not np.ma.is_masked(got)
        np.testing.assert_array_equal(np.asarray(got), want.to_numpy() * 1e6)  # um, rows = stiffness
    on, off = images["heatmap:smc=on"], images["heatmap:smc=off"]
    assert (on.norm.vmin, on.norm.vmax) == (off.norm.vmin, off.norm.vmax)  # one colour scale
    assert np.asarray(off.get_array()).min() > 10 * np.asarray(on.get_array()).max()  # the SMC's effect shows
    ax_on = next(ax for ax in fig.axes if ax.images and ax.images[0] is on)
    assert [t.get_text() for t in ax_on.get_xticklabels()] == ["50", "100", "150"]  # ms
    assert [t.get_text() for t in ax_on.get_yticklabels()] == ["1000", "10000"]  # N/m, no exponent for a paper
    cells = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert len(cells) == 12 and not [c for c in cells if "e+" in c or "e-" in c], cells  # µm, 3 digits


def test_heat_map_leaves_a_cell_without_ok_runs_blank(sweep_dir):
    cols, meta = plot.load(sweep_dir)
    cols = {k: list(v) for k, v in cols.items()}
    for i in range(len(cols["status"])):
        if cols[X][i] == 0.1 and cols[Y][i] == 1e4:
            cols["status"][i] = "error"
    fig = plot.heatmap_figure(cols, meta, METRIC, X, Y)
    for ax in fig.axes:
        for im in ax.images:
            mask = np.ma.getmaskarray(im.get_array())
            assert mask.sum() == 1 and mask[1, 1]


def test_seed_spread_is_median_and_band_over_the_repeats(sweep_dir):
    cols, meta = plot.load(sweep_dir)
    fig = plot.spread_figure(cols, meta, METRIC, X)
    df = frame(sweep_dir)
    for name, smc in (("smc=on", True), ("smc=off", False)):
        g = df[df.smc == smc].groupby(X)[METRIC]
        med = line_by_gid(fig, f"median:{name}")
        np.testing.assert_array_equal(med.get_xdata(), np.array([50.0, 100.0, 150.0]))
        np.testing.assert_allclose(med.get_ydata(), g.median().to_numpy() * 1e6, rtol=1e-12)
        np.testing.assert_allclose(line_by_gid(fig, f"band_low:{name}").get_ydata(), g.quantile(0.1).to_numpy() * 1e6,
                                   rtol=1e-12)
        np.testing.assert_allclose(line_by_gid(fig, f"band_high:{name}").get_ydata(),
                                   g.quantile(0.9).to_numpy() * 1e6, rtol=1e-12)
        assert (g.count() == 6).all()  # 3 seeds x 2 stiffnesses per delay
    # the seeds of the variable-delay profile do spread the result: the band is not a line
    assert (line_by_gid(fig, "band_high:smc=on").get_ydata() > line_by_gid(fig, "band_low:smc=on").get_ydata()).all()
    assert "spread over seeds (delay.forward.seed, delay.backward.seed)" in fig.axes[0].get_title()


def test_cli_writes_both_figures(sweep_dir, tmp_path):
    r = teleop("sweep", "plot", sweep_dir, "--out", tmp_path, "--x", X, "--y", Y)
    assert r.returncode == 0, r.stderr
    for name in (f"heatmap-{METRIC}", f"spread-{METRIC}"):
        assert png_size(tmp_path / f"{name}.png") == FIG_PIXELS
    bad = teleop("sweep", "plot", sweep_dir, "--metric", "model_following_max")
    assert bad.returncode == 2 and "--metric model_following_max: not a metric of this table" in bad.stderr, bad
    with pytest.raises(SweepError, match="axis smc.mu: not a swept key"):
        plot.plot_sweep(sweep_dir, tmp_path, x="smc.mu")


def test_where_selects_the_rows_of_a_value_and_names_a_bad_condition(sweep_dir):
    cols, _meta = plot.load(sweep_dir)
    on = plot.where_rows(cols, ["smc.enabled=1", f"{X}=0.1"])
    assert len(on["status"]) == 6 and set(on["smc"]) == {True} and set(on[X]) == {0.1}
    assert plot.where_rows(cols, ["scenario=paper-contact-sine-variable"])["status"] == cols["status"]
    with pytest.raises(SweepError, match="--where nokey=1"):
        plot.where_rows(cols, ["nokey=1"])
    with pytest.raises(SweepError, match="no row"):
        plot.where_rows(cols, [f"{X}=0.7"])


def test_an_axis_of_words_or_booleans_is_an_axis_of_categories(tmp_path):
    """A sweep over the control law's forms (text) and the CDOB's lag compensation (true/false): the heat map and
    the spread plot draw one place per value, named by it, not a number axis."""
    out = tmp_path / "forms"
    spec = spec_from_dict({"name": "forms", "scenario": "paper-contact-sine", "set": ["run.duration_s=1.5"],
                           "sweep": {"smc.form": ["paper", "equivalent"], "cdob.lag_compensation": [False, True]}})
    pool = LocalPool(2)
    try:
        s = run_sweep(expand(spec), out, pool, out=io.StringIO(), err=io.StringIO(), tty=False)
    finally:
        pool.close()
    assert s.ok + s.void == 4
    paths = plot.plot_sweep(out)
    assert set(paths) == {f"spread-{METRIC}", f"heatmap-{METRIC}"} and all(p.is_file() for p in paths.values())
    cols, meta = plot.load(out)
    fig = plot.heatmap_figure(cols, meta, METRIC, "smc.form", "cdob.lag_compensation")
    ax = next(a for a in fig.axes if a.images)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["equivalent", "paper"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["false", "true"]
    fig = plot.spread_figure(cols, meta, METRIC, "cdob.lag_compensation")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["false", "true"]
    assert "median (median)" not in [t.get_text() for t in ax.get_legend().get_texts()]


def test_a_cell_with_doubtful_runs_is_framed_and_says_how_many():
    """Runs with metrics and warnings (here a trip that cut the window short) are in the cell's median, and the
    cell is framed and counts them: a 1.3 s window is not drawn as if it were the whole run."""
    cols = {"status": ["ok"] * 4, "smc": [True] * 4, METRIC: [30e-6, 31e-6, 34e-6, 35e-6],
            X: [0.05, 0.1, 0.05, 0.1], Y: [1e3, 1e3, 2e4, 2e4],
            "warnings": ["", "", "the slave's supervision tripped force at 2.44 s", ""]}
    meta = {"param_keys": [X, Y], "dimensions": [[X], [Y]]}
    fig = plot.heatmap_figure(cols, meta, METRIC, X, Y)
    ax = fig.axes[0]
    assert [p.get_gid() for p in ax.patches] == ["doubtful:all:1:0"]  # row 2e4, column 0.05
    assert "34\n(1 doubtful)" in [t.get_text() for t in ax.texts]
    assert "doubtful runs" in ax.get_legend().get_texts()[0].get_text()
