"""The networked relay (teleop netem) delivers its profiles: per-packet records, distributions, loss, order, traces, set/status.

Each run is a real ``teleop netem`` process fed at 1 kHz each way by a loopback probe in this process
(benchmarks.relay_accuracy.relay_run): it publishes numbered, CLOCK_MONOTONIC-stamped commands and
states and records what comes back. The relay's own per-packet record (--out: netem-packets.csv)
gives each packet's drawn delay, intended and actual departure and fate.

What is exact: the relay's draws are the profile's. Its recorded delays and fates equal, packet by
packet, those of the lockstep simulator's delay line (netem.delay_line.DelayLine, whose LinkSchedule
is what ``teleop sim`` uses) fed the same number of packets, and its intended departures equal a
LinkSchedule fed the relay's recorded arrivals; so the statistics of the intended delays are
deterministic (fixed seeds, chosen before looking at results) and checked as tightly as in
tests/unit/test_profiles.py. What is measured: the actual departures, on a machine that may
deschedule processes for milliseconds now and then (more when other jobs run); those
bounds are wide (medians, p90 of the departure error < 2 ms) and the figures are printed
(pytest -s; benchmarks/relay_accuracy.py reports them as a benchmark).
"""

from __future__ import annotations

import json
import math
import subprocess
import threading
import time

import numpy as np
import pytest
from scipy import integrate, stats

from benchmarks.relay_accuracy import relay_run
from common.lab.harness.processes import teleop_cmd
from netem.delay_line import DelayLine
from common.trace_file import load_trace
from netem.profile_spec import format_profile_spec, parse_profile_spec
from netem.profiles import LinkSchedule, delay_moments, gilbert_elliott_stats
from tests.unit.test_profiles import BASE, CASES, SQRT3, _pn_quantile  # the reference CDFs, written from the definitions

pytestmark = pytest.mark.realtime

T = 1e-3
N_DIST = 4000  # packets per distribution (4 s at 1 kHz)
N_GE = 8000

# One line each; seeds fixed in advance, one per profile. Distribution parameters are tests/unit/test_profiles.py's CASES.
DIST = {
    "uniform": "uniform base=100ms spread=20ms reorder=on seed=1",
    "normal": "normal base=100ms jitter=10ms reorder=on seed=2",
    "pareto": "pareto base=100ms jitter=10ms reorder=on seed=3",
    "paretonormal": "paretonormal base=100ms jitter=10ms reorder=on seed=4",
}
GE = dict(p=0.1, r=0.5, loss_good=0.0, loss_bad=1.0)
GE_SPEC = "constant base=20ms model=ge p=0.1 r=0.5 loss_good=0 loss_bad=1 dup=2% reorder=on seed=5"
HEAVIEST_FIFO = "pareto base=10ms jitter=50ms reorder=off seed=6"  # tests/unit/test_profiles.py's HEAVIEST
TRACES = ("intercontinental-fibre.csv", "wifi-congested.csv")
TRACE_SPEC = "trace trace={} reorder=on"

RUNS = {
    "uniform-normal": (DIST["uniform"], DIST["normal"], N_DIST),
    "pareto-paretonormal": (DIST["pareto"], DIST["paretonormal"], N_DIST),
    "ge-fifo": (GE_SPEC, HEAVIEST_FIFO, N_GE),
    "traces": (TRACE_SPEC.format(TRACES[0]), TRACE_SPEC.format(TRACES[1]), 3000),
}
WHERE = {"uniform": ("uniform-normal", 0), "normal": ("uniform-normal", 1), "pareto": ("pareto-paretonormal", 0),
         "paretonormal": ("pareto-paretonormal", 1)}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    cache: dict = {}

    def get(name: str) -> dict:
        if name not in cache:
            fwd, bwd, n = RUNS[name]
            cache[name] = relay_run(fwd, bwd, n, tmp_path_factory.mktemp(name))
            cache[name]["n"] = n
        return cache[name]

    return get


def _direction(res: dict, d: int) -> dict:
    rec = res["records"]
    sel = rec["direction"] == d
    return {k: v[sel] for k, v in rec.items()}


def _fig(x) -> str:
    return f"{x * 1e3:.3f} ms"


# ----------------------------------------------------------------------------- exact: the relay draws the profile


@pytest.mark.parametrize("name", list(RUNS))
def test_relay_records_equal_the_simulators_schedule_packet_by_packet(runs, name):
    res = runs(name)
    for d, spec in enumerate(RUNS[name][:2]):
        params = parse_profile_spec(spec)
        r = _direction(res, d)
        n = res["n"]
        sent_ts = np.array([ts for _n, ts in res["sent"][d]])
        assert res["summary"][("forward", "backward")[d]]["received"] == n  # nothing lost before the relay
        orig = r["fate"] != "duplicated"
        assert np.array_equal(r["index"][orig], np.arange(n))
        # link entry = the probe's stamp, exactly (unless a stall > 50 ms made the relay fall back to receipt time)
        fallbacks = res["summary"][("forward", "backward")[d]]["link_start_fallbacks"]
        assert np.count_nonzero(r["arrival_s"][orig] != sent_ts) == fallbacks
        assert set(r["profile"]) == {0}
        # the lockstep simulator's delay line, fed n packets one period apart: same draws, same fates
        line = DelayLine(params)
        line.schedule.records = []
        for k in range(n):
            line.send(k * T, k)
        sim = line.schedule.records
        assert [x.index for x in sim] == r["index"].tolist()
        assert [x.fate for x in sim] == r["fate"].tolist()
        assert np.array_equal(np.array([x.delay_s for x in sim]), r["delay_s"])  # bit for bit
        # a LinkSchedule fed the relay's own arrivals gives its intended departures (FIFO stretching included)
        sched = LinkSchedule(params, record=True)
        for a in r["arrival_s"][orig]:
            sched.departures(float(a))
        want = np.array([math.nan if x.departure_s is None else x.departure_s for x in sched.records])
        assert np.array_equal(want, r["intended_departure_s"], equal_nan=True)
        print(f"\n{name} {('forward', 'backward')[d]}: {n} packets, {len(sim)} records identical to the simulator's")


@pytest.mark.parametrize("kind", list(DIST))
def test_distribution_through_the_relay(runs, kind):
    name, d = WHERE[kind]
    res = runs(name)
    params = parse_profile_spec(DIST[kind])
    r = _direction(res, d)
    extra, cdf = CASES[kind]
    assert params == parse_profile_spec(DIST[kind]) and (params.spread_s or params.jitter_s) == (
        extra.get("spread_s") or extra.get("jitter_s")) and params.base_s == BASE
    delay = r["delay_s"]
    mean, std = delay_moments(params)
    ks = stats.kstest(delay, cdf())
    if kind in ("uniform", "normal"):
        std_got, std_want = delay.std(ddof=1), std
    else:  # shape-3 Pareto: compare the std below the 99 % quantile with the truncated distribution's
        q = 0.99
        shape = (lambda u: ((1 - u) ** (-1 / 3) - 1.5) / (SQRT3 / 2)) if kind == "pareto" else _pn_quantile
        m1 = integrate.quad(shape, 0, q, limit=500, points=[0.5])[0] / q
        m2 = integrate.quad(lambda u: shape(u) ** 2, 0, q, limit=500, points=[0.5])[0] / q
        kept = delay[delay <= BASE + std * shape(q)]
        assert len(kept) / len(delay) == pytest.approx(q, abs=0.005)
        std_got, std_want = kept.std(ddof=1), std * math.sqrt(m2 - m1 ** 2)
    # measured: actual departures
    sent = ~np.isnan(r["actual_departure_s"])
    held = r["actual_departure_s"][sent] - r["arrival_s"][sent]
    err = r["actual_departure_s"][sent] - r["intended_departure_s"][sent]
    print(f"\n{kind} through the relay ({len(delay)} packets): intended mean {_fig(delay.mean())} (profile "
          f"{_fig(mean)}), std {_fig(std_got)} (want {_fig(std_want)}), KS p = {ks.pvalue:.3f}; actual held mean "
          f"{_fig(held.mean())}, median {_fig(np.median(held))} vs intended median {_fig(np.median(delay))}; "
          f"departure error p50 {_fig(np.percentile(err, 50))} p90 {_fig(np.percentile(err, 90))} "
          f"p99 {_fig(np.percentile(err, 99))} max {_fig(err.max())}")
    assert abs(delay.mean() - mean) < 0.1 * std  # "within 5 % of the mean" is 0.5 std here: far inside
    assert std_got == pytest.approx(std_want, rel=0.05)
    assert ks.pvalue > 0.01, ks
    assert held.mean() == pytest.approx(mean, rel=0.05)
    assert abs(np.median(held) - np.median(delay)) < 2e-3
    assert np.all(err > -1e-6)  # never early
    assert np.percentile(err, 90) < 2e-3


# ----------------------------------------------------------------------------- loss, duplication, order


def _runs_of(lost: np.ndarray) -> np.ndarray:
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def test_gilbert_elliott_loss_and_duplication_seen_by_the_receiver(runs):
    res = runs("ge-fifo")
    n = res["n"]
    got = [k for k, _t in res["received"][0]]
    seen = np.zeros(n, dtype=bool)
    seen[got] = True
    lost = ~seen
    rate, burst = gilbert_elliott_stats(GE["p"], GE["r"], GE["loss_good"], GE["loss_bad"])
    copies = len(got) - int(seen.sum())
    print(f"\nGilbert-Elliott through the relay ({n} packets): loss {lost.mean():.4f} (model {rate:.4f}), "
          f"mean burst {_runs_of(lost).mean():.3f} (model {burst:.3f}); duplicates {copies} "
          f"({copies / seen.sum():.4f} of delivered, profile 0.02)")
    assert lost.mean() == pytest.approx(rate, rel=0.10)
    assert _runs_of(lost).mean() == pytest.approx(burst, rel=0.10)
    r = _direction(res, 0)
    assert copies == int(np.count_nonzero(r["fate"] == "duplicated"))  # every copy the profile made arrived
    assert np.array_equal(np.flatnonzero(lost), r["index"][r["fate"] == "dropped"])


def test_no_reordering_when_off_under_the_heaviest_jitter(runs):
    res = runs("ge-fifo")
    got = np.array([k for k, _t in res["received"][1]])
    r = _direction(res, 1)
    params = parse_profile_spec(HEAVIEST_FIFO)
    # not vacuous: the same draws with reorder on would swap packets
    free = LinkSchedule(parse_profile_spec(HEAVIEST_FIFO.replace("reorder=off", "reorder=on")))
    swapped = np.diff([free.depart(float(a)) for a in r["arrival_s"]]) < 0
    print(f"\nheaviest jitter ({format_profile_spec(params)}), reorder off: {got.size} received in order; "
          f"with reorder on {int(swapped.sum())} of them would have swapped")
    assert got.size == res["n"]
    assert np.all(np.diff(got) > 0)  # the receiver sees strictly increasing sequence numbers
    assert swapped.sum() > 100
    assert np.all(np.diff(r["actual_departure_s"]) >= 0)


def test_trace_replay_through_the_relay(runs):
    res = runs("traces")
    n = res["n"]
    for d, name in enumerate(TRACES):
        tr = load_trace(name)
        r = _direction(res, d)
        assert np.array_equal(r["delay_s"], np.array(tr.delays_s[:n]))  # the trace's delays, exactly
        assert np.array_equal(r["fate"] == "dropped", np.array(tr.lost[:n]))
        ok = r["fate"] != "dropped"
        assert np.array_equal(r["intended_departure_s"][ok], r["arrival_s"][ok] + r["delay_s"][ok])
        err = r["actual_departure_s"][ok] - r["intended_departure_s"][ok]
        p99 = float(np.percentile(err, 99))
        print(f"\ntrace {name} ({n} packets, {int((~ok).sum())} lost): actual - intended departure p50 "
              f"{_fig(np.percentile(err, 50))} p99 {_fig(p99)} (target 0.300 ms) max {_fig(err.max())}")
        assert np.all(err > -1e-6)
        assert np.percentile(err, 50) < 1e-3
        # wide: one 100 ms stall of the machine delays ~4 % of these packets; the target (p99 <= 300 us) is printed above
        assert np.percentile(err, 90) < 2e-3


# ----------------------------------------------------------------------------- control while running


def _cli(*argv: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(teleop_cmd("netem", *argv), capture_output=True, text=True, timeout=timeout)


def test_set_switches_a_running_relay_and_status_reports_it(tmp_path):
    before = "constant base=20ms seed=1"
    after = "normal base=50ms jitter=5ms reorder=on seed=9"
    bad = "uniform base=10ms spread=20ms"
    n = 5000  # the four client calls start at packet 500; the set must be applied before packet n - 1000
    out: dict = {"set_done": threading.Event()}

    def control(k: int, relay: dict) -> None:  # runs in the probe's loop: start the clients from a thread
        net = ["--experiment", relay["experiment"], "--connect", relay["hub"], "--open"]

        def clients():
            out["t_set_sent"] = time.perf_counter()
            out["set"] = _cli("set", "forward", *after.split(), *net, "--json")
            out["set_done"].set()
            out["bad"] = _cli("set", "backward", bad, *net)
            time.sleep(0.3)
            out["status"] = _cli("status", *net)
            out["status_json"] = _cli("status", *net, "--json")

        if k == 500:
            out["thread"] = threading.Thread(target=clients)
            out["thread"].start()
        elif k == n - 1000:  # a loaded machine starts the CLI slowly: the probe waits for the set (then catches up)
            out["set_done"].wait(120.0)

    res = relay_run(before, "uniform base=30ms spread=10ms seed=2", n, tmp_path, during=control,
                    before_stop=lambda: out["thread"].join(120.0))  # the clients done before the relay stops
    assert not out["thread"].is_alive()
    assert out["set"].returncode == 0, out["set"].stderr
    reply = json.loads(out["set"].stdout)
    (applied,) = reply["applied"]
    want = parse_profile_spec(after, "forward")
    assert applied["direction"] == "forward" and applied["profile"] == 1
    assert applied["spec"] == format_profile_spec(want)
    # a bad spec is refused with the validation error, and changes nothing
    assert out["bad"].returncode == 2 and "backward.spread_s: must not exceed base_s" in out["bad"].stderr
    # the record switches profile once, at the packet and instant the relay reported
    r = _direction(res, 0)
    first, t_set = applied["first_index"], applied["applied_at_s"]
    assert 500 < first < n - 500
    assert np.array_equal(r["profile"], (r["index"] >= first).astype(int))
    assert np.all(r["arrival_s"][r["profile"] == 0] <= t_set)  # packets entering after the switch: the new profile
    assert np.all(r["arrival_s"][r["profile"] == 1] >= t_set - 0.05)  # (allowing for the transit to the relay)
    old = r["profile"] == 0
    assert set(r["delay_s"][old]) == {0.02}
    new = LinkSchedule(want, record=True)  # the new profile starts its own stream at its first packet
    for a in r["arrival_s"][~old]:
        new.departures(float(a))
    assert np.array_equal(np.array([x.delay_s for x in new.records]), r["delay_s"][~old])
    assert np.array_equal(np.array([x.departure_s for x in new.records]), r["intended_departure_s"][~old])
    assert set(_direction(res, 1)["profile"]) == {0}
    hist = res["summary"]["profile_history"]["forward"]
    assert [h["profile"] for h in hist] == [0, 1] and hist[1]["first_index"] == first
    # status printed the active profiles and live counters
    st = out["status"]
    assert st.returncode == 0, st.stderr
    assert format_profile_spec(want) in st.stdout and "uniform base_s=0.03 spread_s=0.01 seed=2" in st.stdout
    assert "received" in st.stdout and "departure error p50" in st.stdout
    assert out["status_json"].returncode == 0, out["status_json"].stderr
    js = json.loads(out["status_json"].stdout)
    assert js["forward"]["profile"] == 1 and js["forward"]["first_index"] == first
    assert 0 < js["forward"]["received"] <= n and js["backward"]["dropped"] == 0
    print(f"\nset at packet {first} (request sent {1e3 * (t_set - out['t_set_sent']):.0f} ms before the relay applied "
          f"it, CLI start-up included)\n{out['set'].stdout}\n{st.stdout}")
