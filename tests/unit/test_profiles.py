"""Link impairment profiles (netem.profiles): the delivered delays, losses and copies are the profile's.

Every test is deterministic (fixed seeds chosen before looking at the results: seed 1, or one
seed per case where independent samples are wanted). Packets arrive at 1 kHz; reorder is on wherever the delay distribution
itself is measured, so FIFO stretching does not alter it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, stats

from common.params.link import DelayParams, DelaySegment
from common.params.schema import ScenarioError
from common.params import Scenario, from_dict, load_toml
from netem.delay_line import DelayLine
from common.trace_file import load_trace
from netem.profile_spec import format_profile_spec, parse_profile_spec
from netem.profiles import PARETONORMAL_STD, LinkSchedule, delay_moments, gilbert_elliott_stats, write_records_csv

N = 20_000  # packets per distribution test (20 s at 1 kHz)
T = 1e-3
SQRT3 = math.sqrt(3.0)


def delays(params: DelayParams, n: int = N) -> np.ndarray:
    s = LinkSchedule(params)
    return np.array([s.depart(k * T) - k * T for k in range(n)])


# ----------------------------------------------------------------------------- reference shapes,
# written from the definitions with scipy (independent of the implementation's own arithmetic)


def _pn_quantile(u):
    """netem paretonormal, standardised: (Z(u)/4 + 3/4 * 4/3 ((1-u)^(-1/3) - 1.5)) / c."""
    return (0.25 * stats.norm.ppf(u) + ((1.0 - u) ** (-1.0 / 3.0) - 1.5)) / PARETONORMAL_STD


def _pn_cdf_factory():
    # dense quantile grid, finer in both tails; the quantile is increasing, so its inverse is the CDF
    u = np.unique(np.concatenate([np.linspace(1e-9, 1 - 1e-9, 400_001), 1 - np.logspace(-12, -3, 2000),
                                  np.logspace(-12, -3, 2000)]))
    x = _pn_quantile(u)
    return lambda v: np.interp(v, x, u, left=0.0, right=1.0)


BASE = 0.1
CASES = {
    "uniform": (dict(spread_s=0.02), lambda: stats.uniform(loc=BASE - 0.02, scale=0.04).cdf),
    "normal": (dict(jitter_s=0.01), lambda: stats.norm(loc=BASE, scale=0.01).cdf),
    # P = X - 1.5 scaled by 1/(sqrt3/2), X ~ Pareto(b=3, scale 1): delay = BASE - sqrt3 j + (2 j/sqrt3) X
    "pareto": (dict(jitter_s=0.01), lambda: stats.pareto(b=3, loc=BASE - SQRT3 * 0.01, scale=2 * 0.01 / SQRT3).cdf),
    "paretonormal": (dict(jitter_s=0.01), lambda: (lambda f: (lambda x: f((np.asarray(x) - BASE) / 0.01)))(_pn_cdf_factory())),
}


def test_paretonormal_constant_is_the_std_of_netems_shape():
    g = lambda u: 0.25 * stats.norm.ppf(u) + 0.75 * (4 / 3) * ((1 - u) ** (-1 / 3) - 1.5)  # noqa: E731
    pts = [0.5, 0.99, 0.999]
    mean = integrate.quad(g, 0, 1, limit=500, points=pts)[0]
    var = integrate.quad(lambda u: g(u) ** 2, 0, 1, limit=500, points=pts)[0]
    assert abs(mean) < 1e-8
    assert math.sqrt(var) == pytest.approx(PARETONORMAL_STD, rel=1e-8)


@pytest.mark.parametrize("kind", list(CASES))
def test_distribution_mean_std_and_ks(kind):
    extra, cdf = CASES[kind]
    # one seed per kind (1, 2, 3, 4 in CASES order): with a common seed the four KS statistics would
    # be the same number, since every kind is a monotone map of the same uniform draws
    p = DelayParams(kind=kind, base_s=BASE, reorder=True, seed=1 + list(CASES).index(kind), **extra)
    d = delays(p)
    mean, std = delay_moments(p)
    assert abs(d.mean() - mean) < 0.05 * std  # far inside "5 % of the mean"
    ks = stats.kstest(d, cdf())
    assert ks.pvalue > 0.01, ks
    if kind in ("uniform", "normal"):
        assert d.std(ddof=1) == pytest.approx(std, rel=0.05)
    else:
        # Shape-3 Pareto tails have no 4th moment: the plain sample std of 20 000 draws wanders by
        # tens of % from seed to seed. Compare the std of the draws below the 99.9 % quantile with
        # the exact std of the distribution truncated there (and check that quantile is right).
        q = 0.999
        if kind == "pareto":
            shape = lambda u: ((1 - u) ** (-1 / 3) - 1.5) / (SQRT3 / 2)  # noqa: E731
        else:
            shape = _pn_quantile
        m1 = integrate.quad(shape, 0, q, limit=500, points=[0.5, 0.99])[0] / q
        m2 = integrate.quad(lambda u: shape(u) ** 2, 0, q, limit=500, points=[0.5, 0.99])[0] / q
        cut = BASE + std * shape(q)
        kept = d[d <= cut]
        assert len(kept) / len(d) == pytest.approx(q, abs=0.0005)
        assert kept.std(ddof=1) == pytest.approx(std * math.sqrt(m2 - m1 ** 2), rel=0.05)
        assert kept.mean() == pytest.approx(BASE + std * m1, abs=0.05 * std)


def test_constant_is_constant():
    s = LinkSchedule(DelayParams(kind="constant", base_s=0.05, reorder=True), record=True)
    assert all(s.depart(k * T) == k * T + 0.05 for k in range(1000))
    assert {r.delay_s for r in s.records} == {0.05}


@pytest.mark.parametrize("kind", ["normal", "pareto", "uniform"])
def test_correlation_keeps_the_marginal(kind):
    rho = 0.8
    extra = dict(spread_s=0.02) if kind == "uniform" else dict(jitter_s=0.01)
    p = DelayParams(kind=kind, base_s=BASE, reorder=True, seed=1, correlation=rho, **extra)
    d = delays(p, 60_000)
    z = d - d.mean()
    lag1 = float(np.dot(z[1:], z[:-1]) / np.dot(z, z))
    if kind == "normal":
        assert lag1 == pytest.approx(rho, abs=0.02)
    elif kind == "uniform":  # Pearson correlation of Phi(z) for Gaussian correlation rho
        assert lag1 == pytest.approx(6 / math.pi * math.asin(rho / 2), abs=0.02)
    else:
        assert 0.3 < lag1 < rho
    # every 40th packet is ~independent (rho^40 ~ 1e-4): its distribution is the uncorrelated one
    cdf = CASES[kind][1]()
    assert stats.kstest(d[::40], cdf).pvalue > 0.01
    assert d.mean() == pytest.approx(BASE, abs=0.05 * delay_moments(p)[1])
    if kind != "pareto":
        assert d.std(ddof=1) == pytest.approx(delay_moments(p)[1], rel=0.05)


def _loss_runs(lost: np.ndarray) -> np.ndarray:
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


@pytest.mark.parametrize("p_gb, r_bg, loss_good, loss_bad", [(0.01, 0.25, 0.0, 1.0), (0.02, 0.2, 0.005, 0.6)])
def test_gilbert_elliott_loss_rate_and_burst_length(p_gb, r_bg, loss_good, loss_bad):
    params = DelayParams(kind="constant", base_s=0.01, loss_model="gilbert-elliott", ge_p=p_gb, ge_r=r_bg,
                         ge_loss_good=loss_good, ge_loss_bad=loss_bad, seed=1)
    s = LinkSchedule(params)
    lost = np.array([s.depart(k * T) is None for k in range(200_000)])
    rate, burst = gilbert_elliott_stats(p_gb, r_bg, loss_good, loss_bad)
    if loss_good == 0.0 and loss_bad == 1.0:
        assert rate == pytest.approx(p_gb / (p_gb + r_bg)) and burst == pytest.approx(1 / r_bg)
    assert lost.mean() == pytest.approx(rate, rel=0.10)
    assert _loss_runs(lost).mean() == pytest.approx(burst, rel=0.10)


def test_bernoulli_loss_rate_and_isolated_bursts():
    s = LinkSchedule(DelayParams(kind="uniform", base_s=0.1, spread_s=0.02, loss=0.05, seed=1))
    lost = np.array([s.depart(k * T) is None for k in range(100_000)])
    assert lost.mean() == pytest.approx(0.05, rel=0.10)
    assert _loss_runs(lost).mean() == pytest.approx(1 / 0.95, rel=0.10)


HEAVIEST = dict(kind="pareto", base_s=0.01, jitter_s=0.05, correlation=0.0)


def test_no_reordering_when_off_under_heaviest_jitter():
    for dup in (0.0, 0.2):
        s = LinkSchedule(DelayParams(**HEAVIEST, duplicate=dup, seed=1))
        out = [t for k in range(N) for t in s.departures(k * T)]
        assert all(b >= a for a, b in zip(out, out[1:]))
    # the same draws with reorder on do swap packets (so the check above is not vacuous)
    s = LinkSchedule(DelayParams(**HEAVIEST, reorder=True, seed=1))
    out = [s.depart(k * T) for k in range(N)]
    assert any(b < a for a, b in zip(out, out[1:]))
    # and through the simulator's delay line, packets come out in sending order
    line = DelayLine(DelayParams(**HEAVIEST, seed=1))
    got = []
    for k in range(N):
        line.send(k * T, k)
        got += line.deliver(k * T)
    got += line.deliver(1e9)
    assert got == list(range(N))


def test_fifo_departure_is_max_of_own_and_previous():
    p = DelayParams(kind="normal", base_s=0.05, jitter_s=0.02, seed=1)
    fifo, free = LinkSchedule(p), LinkSchedule(DelayParams(**{**p.__dict__, "reorder": True}))
    last = -math.inf
    for k in range(5000):
        a, b = fifo.depart(k * T), free.depart(k * T)
        assert a == max(b, last)
        last = a


def test_duplication_rate_and_records():
    p = DelayParams(kind="normal", base_s=0.05, jitter_s=0.005, loss=0.1, duplicate=0.05, reorder=True, seed=1)
    s = LinkSchedule(p, record=True)
    n = 50_000
    counts = [len(s.departures(k * T)) for k in range(n)]
    fates = [r.fate for r in s.records]
    assert fates.count("dropped") == counts.count(0)
    assert fates.count("duplicated") == counts.count(2)
    assert fates.count("delivered") == n - counts.count(0)
    assert counts.count(2) / (n - counts.count(0)) == pytest.approx(0.05, rel=0.1)
    for r in s.records:
        assert r.departure_s is None if r.fate == "dropped" else r.departure_s == r.arrival_s + r.delay_s
    with pytest.raises(ValueError, match="departures"):
        LinkSchedule(p).depart(0.0)


def test_records_csv(tmp_path):
    s = LinkSchedule(DelayParams(kind="uniform", base_s=0.1, spread_s=0.02, loss=0.3, seed=1), record=True)
    for k in range(100):
        s.depart(k * T)
    write_records_csv(s.records, tmp_path / "r.csv")
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert lines[0] == "index,arrival_s,delay_s,departure_s,fate" and len(lines) == 101


def test_same_seed_same_delays_and_seeds_differ():
    p = DelayParams(kind="paretonormal", base_s=0.1, jitter_s=0.01, correlation=0.5, loss_model="gilbert-elliott",
                    ge_p=0.01, ge_r=0.3, duplicate=0.01, seed=7)
    runs = []
    for seed in (7, 7, 8):
        s = LinkSchedule(DelayParams(**{**p.__dict__, "seed": seed}))
        runs.append([tuple(s.departures(k * T)) for k in range(5000)])
    assert runs[0] == runs[1] and runs[0] != runs[2]


def test_existing_profiles_keep_their_random_stream():
    # paper-contact-sine-variable: 10 000 packets each way; the drop counts of the original code
    for seed, dropped in ((11, 78), (12, 104)):
        s = LinkSchedule(DelayParams(kind="uniform", base_s=0.1, spread_s=0.02, loss=0.01, seed=seed))
        out = [s.depart(k * T) for k in range(10_000)]
        assert out.count(None) == dropped
    s = LinkSchedule(DelayParams(kind="uniform", base_s=0.1, spread_s=0.02, loss=0.01, seed=11, reorder=True))
    first = [s.depart(k * T) for k in range(3)]
    # values of the implementation before profiles gained kinds (loss u, then delay u, per packet)
    assert first == [0.10239089544321985, 0.09962600280399093, 0.10549539315399589]


# ----------------------------------------------------------------------------- time-varying kinds


def test_schedule_steps_and_ramps():
    segs = (DelaySegment(start_s=0.0, base_s=0.05),
            DelaySegment(start_s=1.0, base_s=0.05, ramp=True),
            DelaySegment(start_s=2.0, base_s=0.15, loss=0.5),
            DelaySegment(start_s=3.0, kind="normal", base_s=0.1, jitter_s=0.01))
    s = LinkSchedule(DelayParams(kind="schedule", segments=segs, reorder=True, seed=1), record=True)
    t0 = 5.0  # time counts from the first packet
    for k in range(4000):
        s.depart(t0 + k * T)
    rec = s.records
    assert {r.delay_s for r in rec[:1000]} == {0.05}
    for k in (1000, 1250, 1500, 1999):
        assert rec[k].delay_s == pytest.approx(0.05 + 0.1 * (k - 1000) / 1000, abs=1e-12)
    step = rec[2000:3000]
    assert {r.delay_s for r in step} == {0.15}
    assert sum(r.fate == "dropped" for r in step) / 1000 == pytest.approx(0.5, abs=0.06)
    tail = np.array([r.delay_s for r in rec[3000:]])
    assert tail.std() == pytest.approx(0.01, rel=0.1) and len(set(tail)) == 1000


def _write_trace(path: Path, delays_s, lost) -> None:
    path.write_text("delay_s,lost\n" + "".join(f"{float(d)!r},{int(x)}\n" for d, x in zip(delays_s, lost)))


def test_trace_replay_reproduces_the_trace(tmp_path):
    rng = np.random.default_rng(1)
    d = np.round(0.02 + 0.01 * rng.pareto(3.0, 3000), 6)
    lost = rng.random(3000) < 0.02
    _write_trace(tmp_path / "t.csv", d, lost)
    for loop in (True, False):
        s = LinkSchedule(DelayParams(kind="trace", trace_path=str(tmp_path / "t.csv"), trace_loop=loop,
                                     reorder=True), record=True)
        for k in range(4500):
            s.depart(k * T)
        rec = s.records
        for k, r in enumerate(rec):
            row = k % 3000 if loop else min(k, 2999)
            is_lost = bool(lost[row]) and (loop or k < 3000)
            assert r.delay_s == d[row]  # exactly the trace's value
            assert (r.fate == "dropped") == is_lost
            if not is_lost:
                assert abs(r.departure_s - r.arrival_s - d[row]) < 1e-12  # <= 300 us asked; float rounding only


@pytest.mark.parametrize("name", ["intercontinental-fibre.csv", "wifi-congested.csv"])
def test_shipped_traces_load_replay_and_are_what_the_generator_makes(name):
    from netem.trace_gen import generate

    tr = load_trace(name)
    assert len(tr.delays_s) == 30_000
    p = from_dict({"delay": {"forward": {"kind": "trace", "trace_path": name, "reorder": True}}}).delay.forward
    s = LinkSchedule(p)
    out = [s.depart(k * T) for k in range(30_000)]
    for k in range(0, 30_000, 7):
        if tr.lost[k]:
            assert out[k] is None
        else:
            assert out[k] - k * T == pytest.approx(tr.delays_s[k], abs=1e-12)
    assert generate(name) == (Path(__file__).resolve().parents[2] / "netem" / "traces" / name).read_text()


# ----------------------------------------------------------------------------- parameters


def test_segments_load_from_toml_and_round_trip(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("""
[delay.forward]
kind = "schedule"
loss_model = "gilbert-elliott"
ge_p = 0.01
ge_r = 0.5
[[delay.forward.segments]]
start_s = 0.0
base_s = 0.05
ramp = true
[[delay.forward.segments]]
start_s = 5.0
base_s = 0.2
""")
    s = load_toml(f)
    segs = s.delay.forward.segments
    assert segs == (DelaySegment(start_s=0.0, base_s=0.05, ramp=True), DelaySegment(start_s=5.0, base_s=0.2))
    assert from_dict(s.to_dict()) == s


@pytest.mark.parametrize(
    "table, message",
    [
        ({"kind": "constant", "spread_s": 0.01}, "delay.forward.spread_s: must be 0 for kind 'constant'"),
        ({"kind": "uniform", "spread_s": 0.2}, "delay.forward.spread_s: must not exceed base_s"),
        ({"kind": "uniform", "jitter_s": 0.01}, "delay.forward.jitter_s"),
        ({"kind": "normal", "spread_s": 0.01}, "delay.forward.spread_s: must be 0 for kind 'normal'"),
        ({"kind": "pareto", "correlation": 1.0}, "delay.forward.correlation: must be in [0, 1)"),
        ({"kind": "constant", "correlation": 0.5}, "delay.forward.correlation"),
        ({"kind": "normal", "loss_model": "gilbert"}, "delay.forward.loss_model: must be one of"),
        ({"loss_model": "gilbert-elliott", "loss": 0.1}, "delay.forward.loss: must be 0 with loss_model"),
        ({"loss_model": "gilbert-elliott", "ge_r": 0.0}, "delay.forward.ge_r: must be > 0"),
        ({"ge_p": 0.1}, "delay.forward.ge_p: only used with loss_model"),
        ({"ge_loss_bad": 1.5, "loss_model": "gilbert-elliott"}, "delay.forward.ge_loss_bad: must be in [0, 1]"),
        ({"duplicate": -0.1}, "delay.forward.duplicate: must be in [0, 1)"),
        ({"kind": "schedule"}, "delay.forward.segments: kind 'schedule' needs at least one segment"),
        ({"kind": "schedule", "segments": [{"start_s": 1.0}]}, "delay.forward.segments[0].start_s: the first"),
        ({"kind": "schedule", "segments": [{}, {"start_s": 0.0}]}, "delay.forward.segments[1].start_s: must be later"),
        ({"kind": "schedule", "segments": [{"ramp": True}]}, "delay.forward.segments[0].ramp"),
        ({"kind": "schedule", "segments": [{"ramp": True}, {"start_s": 1.0, "kind": "normal"}]},
         "delay.forward.segments[0].ramp: a ramp needs the next segment to have the same kind"),
        ({"kind": "schedule", "segments": [{"base_s": -1.0}]}, "delay.forward.segments[0].base_s: must be >= 0"),
        ({"kind": "schedule", "segments": [{"bse_s": 1.0}]}, "unknown key delay.forward.segments[0].bse_s"),
        ({"kind": "schedule", "segments": [3]}, "delay.forward.segments[0]: must be a table"),
        ({"kind": "schedule", "segments": [{}], "loss": 0.1}, "delay.forward.loss: must be 0 for kind 'schedule'"),
        ({"segments": [{}]}, "delay.forward.segments: only used with kind 'schedule'"),
        ({"kind": "trace"}, "delay.forward.trace_path: required"),
        ({"kind": "trace", "trace_path": "/nonexistent/t.csv"}, "delay.forward.trace_path: cannot read"),
        ({"trace_path": "x.csv"}, "delay.forward.trace_path: only used with kind 'trace'"),
    ],
)
def test_bad_profiles_are_refused_by_name(table, message):
    with pytest.raises(ScenarioError) as e:
        from_dict({"delay": {"forward": table}})
    assert message in str(e.value)


def test_bad_trace_files_are_refused(tmp_path):
    bad = {"a.csv": "delay,lost\n0.1,0\n", "b.csv": "delay_s,lost\n0.1,2\n", "c.csv": "delay_s,lost\n-0.1,0\n",
           "d.csv": "delay_s,lost\n", "e.csv": "delay_s,lost\nabc,0\n"}
    for name, text in bad.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ScenarioError, match=r"delay\.forward\.trace_path: "):
            from_dict({"delay": {"forward": {"kind": "trace", "trace_path": str(tmp_path / name)}}})
    (tmp_path / "ok.csv").write_text("# comment\ndelay_s,lost\n0.1,0\n,1\n")
    assert load_trace(tmp_path / "ok.csv").lost == (False, True)


def test_directly_built_bad_params_are_refused_by_the_schedule():
    with pytest.raises(ScenarioError, match="spread_s"):
        LinkSchedule(DelayParams(kind="uniform", base_s=0.01, spread_s=0.02))


def test_profile_spec_one_line():
    assert parse_profile_spec("uniform base=0.1 spread=0.02 loss=0.01 seed=3") == DelayParams(
        kind="uniform", base_s=0.1, spread_s=0.02, loss=0.01, seed=3)
    p = parse_profile_spec("pareto base=5ms jitter=3000us corr=50% model=ge p=0.01 r=0.3 loss_bad=0.9 dup=0.1% reorder=on")
    assert p == DelayParams(kind="pareto", base_s=0.005, jitter_s=0.003, correlation=0.5, loss_model="gilbert-elliott",
                            ge_p=0.01, ge_r=0.3, ge_loss_bad=0.9, duplicate=0.001, reorder=True)
    s = parse_profile_spec("schedule segments='[{start_s = 0, base_s = 0.05, ramp = true}, {start_s = 5, base_s = 0.2}]'")
    assert s.segments[1] == DelaySegment(start_s=5.0, base_s=0.2)
    t = parse_profile_spec("trace trace=wifi-congested.csv loop=off")
    assert (t.trace_path, t.trace_loop) == ("wifi-congested.csv", False)
    for q in (p, s, t, DelayParams()):
        assert parse_profile_spec(format_profile_spec(q)) == q
    for text, msg in (("uniform base=0.1 spread=0.2", "profile.spread_s: must not exceed"),
                      ("normal jiter=1ms", "unknown key profile.jiter"),
                      ("gamma base=1", "profile.kind: must be one of"),
                      ("normal base", "expected key=value"),
                      ("normal base=1 base=2", "profile.base_s: given twice"),
                      ("normal loss=abc", "profile.loss: must be a number")):
        with pytest.raises(ScenarioError, match=msg.replace("[", r"\[").replace(".", r"\.")):
            parse_profile_spec(text)


def test_default_scenario_is_unchanged():
    s = Scenario()
    assert (s.delay.forward.kind, s.delay.forward.loss_model, s.delay.forward.reorder) == ("constant", "bernoulli", False)
