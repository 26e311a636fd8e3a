"""Readers that do not trust the file (issue 23, item 4): a recording is sorted by tick, repeated and missing ticks
and non-finite values are counted and warned about, and a shuffled file gives the metrics of the ordered one."""

import numpy as np
import pytest

from common.lab.lockstep import simulate
from common.lab.runs import load_run
from common.lab.series_check import check_series
from common.timeseries import write_series
from conftest import scenario


@pytest.fixture(scope="module")
def recorded():
    """A slave series as the real-time slave writes it (a tick column, one row per tick it ran)."""
    r = simulate(scenario("paper-contact-sine-variable", "run.duration_s=4.0"))
    s = {k: np.asarray(v, dtype=np.float64) for k, v in r.series.items()}
    s["tick"] = np.arange(s["time_s"].size, dtype=np.float64)
    s["cseq"] = s.pop("command_seq")
    return s, r.scenario


def _write(tmp_path, name, series, sc):
    d = tmp_path / name
    d.mkdir()
    write_series(d / "series.csv", series, {"scenario": sc.to_dict()})
    return load_run(d)


def test_a_shuffled_recording_gives_the_metrics_of_the_ordered_one(tmp_path, recorded):
    s, sc = recorded
    ordered = _write(tmp_path, "ordered", s, sc)
    assert ordered.load_warnings == []
    rng = np.random.default_rng(7)
    perm = rng.permutation(s["time_s"].size)
    shuffled = _write(tmp_path, "shuffled", {k: v[perm] for k, v in s.items()}, sc)
    moved = np.r_[np.arange(2000, s["time_s"].size), np.arange(2000)]  # 2000 rows moved to the end
    rolled = _write(tmp_path, "rolled", {k: v[moved] for k, v in s.items()}, sc)
    m0 = ordered.metrics()
    assert m0.window_ticks > 2000 and np.isfinite(m0.model_following_error_max_m)
    for run in (shuffled, rolled):
        assert run.metrics() == m0
        assert any("not in tick order" in w for w in run.load_warnings)
        assert any("not in tick order" in w for w in run.verdict().warnings)


def test_nan_rows_are_counted_per_column_and_warned_about(tmp_path, recorded):
    s, sc = recorded
    bad = {k: v.copy() for k, v in s.items()}
    rows = np.arange(1500, 1601)  # 101 rows
    bad["x_slave"][rows] = np.nan
    bad["f_env"][rows[:40]] = np.inf
    run = _write(tmp_path, "nan", bad, sc)
    text = " ".join(run.verdict().warnings)
    assert "f_env 40" in text and "x_slave 101" in text
    _, check = check_series(bad)
    assert check.non_finite == {"x_slave": 101, "f_env": 40}


def test_repeated_and_missing_ticks_are_counted_the_first_row_of_a_tick_kept(recorded):
    s, _ = recorded
    n = s["time_s"].size
    idx = np.r_[np.arange(0, 500), np.arange(600, n), np.arange(1000, 1010)]  # 100 ticks gone, 10 repeated
    t = {k: v[idx].copy() for k, v in s.items()}
    t["x_slave"][-10:] = 99.0  # the repeats differ: the first row of their tick stands
    out, check = check_series(t)
    assert check.missing_ticks == 100 and check.duplicate_ticks == 10 and check.reordered
    assert np.all(np.diff(out["tick"]) > 0) and out["tick"].size == n - 100
    assert np.array_equal(out["x_slave"], s["x_slave"][np.r_[np.arange(0, 500), np.arange(600, n)]])
    assert len(check.warnings) == 3


def test_ticks_the_slave_did_not_run_are_not_counted():
    s = {"time_s": np.arange(5) * 1e-3, "x_slave": np.array([0.0, np.nan, np.nan, 1.0, 2.0]),
         "slave_ran": np.array([1.0, 0.0, 0.0, 1.0, 1.0])}
    _, check = check_series(s)
    assert check.non_finite == {} and check.warnings == []
    s["slave_ran"][1] = 1.0
    assert check_series(s)[1].non_finite == {"x_slave": 1}


def test_the_simulators_own_not_run_ticks_are_not_counted():
    """The lockstep simulator's series says NaN (not 0) in slave_ran on a tick the slave did not run (a
    slave_stall), 0.5 on one computed late: its NaN there are the stall's, not a defect of the series."""
    from common.lab.lockstep import simulate
    from common.scenarios import load_scenario
    from common.params import apply_overrides

    sc = apply_overrides(load_scenario("paper-contact-sine"), [
        "run.duration_s=1.5", 'faults.events=[{kind="slave_stall", start_s=1.0, duration_s=0.03}]'])
    series = simulate(sc).series
    assert np.isnan(series["slave_ran"]).sum() == 30
    _, check = check_series(series, sc.run.period_s)
    assert check.non_finite == {}, check.non_finite


def test_missing_ticks_carry_the_skipped_ticks_cause(tmp_path, recorded):
    """Missing rows of a process's series are the ticks it skipped (the verdict's skipped-ticks rule, from its
    summary): a comparison that gives the simulator the run's stalls reads the cause, not the text."""
    s, sc = recorded
    keep = np.r_[np.arange(0, 1000), np.arange(1050, s["time_s"].size)]
    run = _write(tmp_path, "gaps", {k: v[keep] for k, v in s.items()}, sc)
    v = run.verdict()
    (text,) = [w for w in v.warnings if "ticks missing" in w]
    assert "50 ticks missing" in text and dict(v.causes)[text] == "slave.skipped_ticks"
