"""A run of any kind, loaded for reports, comparisons and verdicts: what was asked and what happened.

Kinds of run directory (or a series file in one):

    sim         series.parquet|csv (+ metrics.json): ``teleop sim|compare --out``; metadata {"scenario", "summary"}
    processes   slave.parquet|csv (+ master.*, slave.json, master.json, netem.json): ``--out`` of
                ``teleop master|slave|netem`` on one host, or ``teleop demo --out``
    recording   series.parquet + recording.json (+ segments/): ``teleop record``

The resolved scenario is taken from, in this order: the metadata's "scenario" table, its summary's
"resolved_scenario", the slave's (then master's, relay's) JSON summary's "resolved_scenario". A run
without one has ``scenario = None``: its labels say "unknown" (a recording that stores only a name is
not taken for that name's defaults).

The series is the slave's, one row per tick, with the master's columns joined where the master's tick
equals the command tick the slave played (:func:`common.lab.metrics.command_ticks`, from ``cseq`` or
``tick - delay_forward / T``), so separately started processes line up whatever their tick origins;
a master column the slave also has is prefixed ``master_``. ``x_master`` of a joined series is thus
x_r(t - D_c(t)), the reference of the command in force (the simulator's ``x_master`` is x_r(t)).

Live profile switches (``teleop netem set``) are the relay's ``profile_history`` entries after its first
profile, each with its instant on the slave's time axis: the relay's CLOCK_MONOTONIC instant minus the
slave loop's tick-0 instant (one host, as in ``teleop demo``; ``t_s`` None where that cannot be told).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from common.lab.alignment import align_master
from common.lab.metrics import Metrics, command_ticks, compute_metrics, series_period_s
from common.lab.recorder import read_recording
from common.lab.series_check import check_series
from common.lab.supervision_warnings import events_from_rows
from common.lab.verdict import SKIPPED_TICKS, Verdict, assess, timing_doubts
from common.params.ticks import seconds_to_ticks

ROLES = ("master", "slave", "netem")
RECORDED_ORIGIN_SLACK_TICKS = 5  # a recorder's estimate of the tick origins (arrivals) is good to a few ticks


@dataclass
class Run:
    path: Path
    kind: str  # "sim" | "processes" | "recording" | "series"
    series: dict[str, np.ndarray]
    metadata: dict[str, Any]
    scenario: dict[str, Any] | None
    processes: dict[str, dict] = field(default_factory=dict)
    role_series: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    switches: list[dict] = field(default_factory=list)
    relay_profiles: dict[str, str] = field(default_factory=dict)  # direction -> spec the relay started with
    alignment: str = "lockstep"  # how master columns are on the slave's rows: "lockstep" | "cseq" | "none"
    load_warnings: list[str] = field(default_factory=list)  # what common.lab.series_check found in the files
    load_causes: list[tuple[str, str]] = field(default_factory=list)  # (warning, cause) of those with a cause
    #: the master's tick at the slave's tick 0, where the two loops did not share a tick 0 (processes started
    #: apart, each on its own): their delay columns (a tick number minus another's) are off by it. 0 when
    #: they shared it (the demo, one ``--start-at``) or it is not known
    origin_offset_ticks: int = 0

    def shown_delays(self) -> dict[str, np.ndarray]:
        """:attr:`series` with its delay columns as delays, for a report: delay_forward (the slave's tick minus the
        command's master tick) plus the offset of the tick origins, delay_backward minus it."""
        off = self.origin_offset_ticks
        if not off:
            return self.series
        out = dict(self.series)
        dt = off * self.period_s
        if "delay_forward" in out:
            out["delay_forward"] = np.asarray(out["delay_forward"], dtype=np.float64) + dt
        if "delay_backward" in out:
            out["delay_backward"] = np.asarray(out["delay_backward"], dtype=np.float64) - dt
        return out

    @property
    def period_s(self) -> float:
        run = (self.scenario or {}).get("run") or {}
        if run.get("rate_hz"):
            return 1.0 / float(run["rate_hz"])
        return series_period_s(self.series)

    @property
    def metrics_start_s(self) -> float:
        return float(((self.scenario or {}).get("run") or {}).get("metrics_start_s", 1.0))

    def metrics(self) -> Metrics:
        return compute_metrics(self.series, self.metrics_start_s, self.period_s)

    def verdict(self, metrics: Metrics | None = None) -> Verdict:
        """common.lab.verdict's, with what the files' check found (load_warnings) added to its warnings."""
        v = assess(metrics or self.metrics(), self.scenario, self.processes, self.role_series, self.period_s)
        if not self.load_warnings:
            return v
        return dataclasses.replace(v, warnings=v.warnings + tuple(self.load_warnings),
                                   causes=v.causes + tuple(self.load_causes))

    def bilateral_series(self) -> dict[str, np.ndarray]:
        """The series the force-feedback metrics and figure are computed on (common/lab/bilateral_metrics.py): the
        master's and the slave's columns at the same instant, as the lockstep simulator records them. A
        simulator series is that already; a real-time run's two recordings are put on the slave's tick grid
        (:func:`common.lab.bilateral_metrics.on_tick_grid`, the master's ticks moved by :func:`same_tick_offset`),
        not the joined :attr:`series`, whose master columns are those of the command in force (x_r(t - D_c)):
        e_F aligns f_rendered by the forward delay itself."""
        from common.lab.bilateral_metrics import on_tick_grid

        master, slave = self.role_series.get("master"), self.role_series.get("slave")
        if self.alignment == "lockstep" or not master or not slave or "tick" not in master or "tick" not in slave:
            return dict(self.series)
        offset = same_tick_offset(self.processes.get("slave"), self.processes.get("master"), self.period_s)
        shifted = {**master, "tick": np.asarray(master["tick"], dtype=np.float64) - offset}
        return on_tick_grid([shifted, slave], self.period_s)

    def bilateral_metrics(self) -> dict:
        """:func:`common.lab.bilateral_metrics.compute_bilateral_metrics` of :meth:`bilateral_series`: the figures
        ``teleop sim``, ``teleop demo`` and ``teleop report`` give for a run."""
        from common.lab.bilateral_metrics import compute_bilateral_metrics

        return compute_bilateral_metrics(self.bilateral_series(), self.metrics_start_s, self.period_s).to_dict()

    def timing_doubts(self) -> list[str]:
        """The verdict's rules on the master and the slave being run on time, alone (common.lab.verdict)."""
        return timing_doubts(self.processes, self.role_series, self.period_s)


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _first(d: Path, stem: str) -> Path | None:
    for suffix in (".parquet", ".csv"):
        if (d / f"{stem}{suffix}").is_file():
            return d / f"{stem}{suffix}"
    return None


def scenario_from_metadata(md: Mapping[str, Any] | None) -> dict | None:
    md = md or {}
    sc = md.get("scenario")
    if isinstance(sc, Mapping) and ("run" in sc or "delay" in sc):
        return dict(sc)
    for holder in (md.get("summary"), md):
        if isinstance(holder, Mapping) and isinstance(holder.get("resolved_scenario"), Mapping):
            return dict(holder["resolved_scenario"])
    return None


SAME_HOST_S = 0.01  # the two clocks' differences agree this well on one host (the wall clock's is sampled)


def tick_origins_s(slave: Mapping[str, Any] | None, master: Mapping[str, Any] | None) -> float | None:
    """t0_slave - t0_master, the loops' tick-0 instants. On CLOCK_MONOTONIC (``t0_monotonic_s``, exact) where the
    two ran on one host, which the wall clock's difference (``t0_unix_s``) agreeing with it within SAME_HOST_S
    shows (or where the summaries have no wall-clock instant: an older run); else on the wall clock (other hosts,
    whose clocks agree as NTP keeps them). None when unknown or implausible (more than a day apart)."""
    def diff(key: str) -> float | None:
        a, b = (slave or {}).get(key), (master or {}).get(key)
        if a is None or b is None:
            return None
        d = float(a) - float(b)
        return d if abs(d) <= 86400.0 else None

    mono, wall = diff("t0_monotonic_s"), diff("t0_unix_s")
    if mono is not None and (wall is None or abs(mono - wall) <= SAME_HOST_S):
        return mono
    return wall


def master_offset(slave: Mapping[str, Any] | None, master: Mapping[str, Any] | None, period_s: float) -> int | None:
    """Master tick minus slave tick at the same instant, from the loops' tick-0 instants (:func:`tick_origins_s`;
    None when unknown)."""
    d = tick_origins_s(slave, master)
    if d is None or not np.isfinite(period_s):
        return None
    return seconds_to_ticks(d, period_s)


def same_tick_offset(slave: Mapping[str, Any] | None, master: Mapping[str, Any] | None, period_s: float) -> int:
    """The master's tick at the slave's tick 0, the last one it ran before or with it: floor((t0_slave -
    t0_master) / T) from the loops' tick-0 instants (:func:`tick_origins_s`), as the simulator steps the master
    before the slave in a tick; 0 when unknown (processes given one ``--start-at`` share tick 0; the demo's slave
    runs half a tick after its master, within the same tick)."""
    d = tick_origins_s(slave, master)
    if d is None or not np.isfinite(period_s):
        return 0
    return int(np.floor(d / period_s + 1e-6))


def relay_switches(netem: Mapping[str, Any] | None, slave: Mapping[str, Any] | None,
                   duration_s: float | None = None) -> tuple[list[dict], dict[str, str]]:
    """(switches after the first profile, the relay's first profile per direction) from its summary."""
    hist = (netem or {}).get("profile_history") or {}
    t0 = (slave or {}).get("t0_monotonic_s")
    switches, first = [], {}
    for direction in ("forward", "backward"):
        for h in hist.get(direction) or []:
            if int(h.get("profile", 0)) == 0:
                first[direction] = h.get("spec", "")
                continue
            t = None
            if t0 is not None and h.get("applied_at_s") is not None:
                t = float(h["applied_at_s"]) - float(t0)
                if duration_s is not None and not (-1.0 <= t <= duration_s + 60.0):
                    t = None  # not the same clock (another host)
            switches.append({"direction": direction, "profile": int(h["profile"]), "spec": h.get("spec", ""),
                             "t_s": t, "first_index": h.get("first_index")})
    switches.sort(key=lambda s: (s["t_s"] is None, s["t_s"] or 0.0, s["direction"]))
    return switches, first


def _read_checked(file: Path, role: str, found: "Run | None" = None) -> tuple[dict[str, np.ndarray], dict]:
    """read_series, then sorted by tick and checked (common.lab.series_check); its findings, named by role, into
    ``found``'s load_warnings (missing ticks with the cause ``<role>.skipped_ticks``: the ticks a process did
    not run; a merged recording's rows are the slave's)."""
    from common.timeseries import read_series

    series, md = read_series(file)
    if "time_s" not in series:
        raise ValueError(f"{file}: no time_s column")
    series, check = check_series(series)
    if found is not None:
        who = role if role in ("slave", "master") else "slave"
        for text, kind in check.findings:
            w = f"{role} series ({file.name}): {text}"
            found.load_warnings.append(w)
            if kind == "missing":
                found.load_causes.append((w, f"{who}.{SKIPPED_TICKS}"))
    return series, md


def _load_processes(d: Path, slave_file: Path) -> Run:
    found = Run(slave_file, "processes", {}, {}, None)  # collects the files' findings
    slave, smd = _read_checked(slave_file, "slave", found)
    procs = {}
    for role in ROLES:
        doc = _read_json(d / f"{role}.json")
        if doc is not None:
            procs[role] = doc
    if "slave" not in procs and isinstance(smd.get("summary"), Mapping):
        procs["slave"] = dict(smd["summary"])
    role_series = {"slave": slave}
    mfile = _first(d, "master")
    if mfile is not None:
        role_series["master"], _ = _read_checked(mfile, "master", found)
    scenario = scenario_from_metadata(smd)
    for role in ("slave", "master", "netem"):
        if scenario is None and role in procs:
            scenario = scenario_from_metadata(procs[role])
    run = Run(slave_file, "processes", slave, smd, scenario, procs, role_series,
              load_warnings=found.load_warnings, load_causes=found.load_causes)
    run.series, run.alignment = align_master(slave, role_series.get("master"), run.period_s,
                                             master_offset(procs.get("slave"), procs.get("master"), run.period_s))
    if tick_origins_s(procs.get("slave"), procs.get("master")) is not None:
        run.origin_offset_ticks = same_tick_offset(procs.get("slave"), procs.get("master"), run.period_s)
    dur = float(np.asarray(slave["time_s"])[-1]) if np.asarray(slave["time_s"]).size else None
    run.switches, run.relay_profiles = relay_switches(procs.get("netem"), procs.get("slave"), dur)
    return run


def _load_recording(d: Path, file: Path) -> Run:
    found = Run(file, "recording", {}, {}, None)
    series, md = _read_checked(file, "recorded", found)
    run = Run(file, "recording", series, md, scenario_from_metadata(md), alignment=str(md.get("alignment", "none")),
              load_warnings=found.load_warnings, load_causes=found.load_causes)
    run.switches = list(md.get("profile_switches") or [])
    run.relay_profiles = dict(md.get("relay_profiles") or {})
    t0 = (_read_json(d / "recording.json") or {}).get("t0_recv_s") or {}
    if "slave" in t0 and "master" in t0 and run.period_s > 0:  # from the batches' arrivals, to a few ticks
        off = seconds_to_ticks(float(t0["slave"]) - float(t0["master"]), run.period_s)
        run.origin_offset_ticks = off if abs(off) > RECORDED_ORIGIN_SLACK_TICKS else 0
    if (d / "segments").is_dir():
        try:
            rec = read_recording(d)
        except Exception:  # a damaged segment: the merged series is still there
            rec = {}
        for role in ("master", "slave"):
            if role in rec:
                run.role_series[role] = rec[role][0]
        events = _without_the_masters_end(events_from_rows(run.role_series.get("slave")),
                                          run.role_series.get("master"), run.origin_offset_ticks, run.period_s)
        if events:  # no summary: the rows say why it rested
            run.processes["slave"] = {"supervisor": {"events": events, "derived_from": "telemetry"}}
        if "netem" in rec:
            cols = rec["netem"][0]
            err = np.asarray(cols.get("error_s", ()), dtype=np.float64)
            err = err[np.isfinite(err)]
            if err.size:
                run.processes["netem"] = {"delay_error_p99_s": float(np.percentile(err, 99)),
                                          "derived_from": "telemetry"}
    return run


MASTER_END_S = 2.0  # a link rest this soon after the master's last row is the master going away


def _without_the_masters_end(events: list[list], master: Mapping[str, np.ndarray] | None, offset_ticks: int,
                             period_s: float) -> list[list]:
    """``events`` without a last rest on ``link`` that only says the recording's master stopped first (its rows
    end before the rest, by at most MASTER_END_S): the end of a run stopped master first, not a lost link."""
    if not events or events[-1][1] != "rest" or events[-1][2] != "link" or not master or "tick" not in master:
        return events
    mt = np.asarray(master["tick"], dtype=np.float64)
    mt = mt[np.isfinite(mt)]
    if mt.size == 0 or not period_s > 0:
        return events
    end = float(mt[-1]) - offset_ticks  # the master's last row, in slave ticks
    if 0.0 <= events[-1][0] - end <= MASTER_END_S / period_s:
        return events[:-1]
    return events


def load_run(path: str | Path) -> Run:
    """A run directory (or a series file) of any kind; FileNotFoundError / ValueError if there is none."""

    p = Path(path)
    if p.is_dir():
        d, file = p, _first(p, "series")
        if file is None:
            slave = _first(p, "slave")
            if slave is None:
                raise FileNotFoundError(f"{p}: no series.parquet, series.csv or slave.parquet in this directory")
            return _load_processes(p, slave)
    elif p.is_file():
        d, file = p.parent, p
        if p.stem == "slave":
            return _load_processes(d, p)
    else:
        raise FileNotFoundError(f"{p}: no such run directory or series file")
    if (d / "recording.json").is_file() and file.stem == "series":
        return _load_recording(d, file)
    found = Run(file, "series", {}, {}, None)
    series, md = _read_checked(file, "the", found)
    if not md and (d / "metrics.json").is_file():  # CSV runs of old keep their summary beside
        summary = _read_json(d / "metrics.json")
        md = {"summary": summary} if summary else {}
    kind = "sim" if isinstance(md.get("scenario"), Mapping) else "series"
    run = Run(file, kind, series, md, scenario_from_metadata(md), load_warnings=found.load_warnings,
              load_causes=found.load_causes)
    safety = (md.get("summary") or {}).get("safety") if isinstance(md.get("summary"), Mapping) else None
    if isinstance(safety, Mapping) and "events" in safety:  # the slave's supervision, for the verdict's trips
        run.processes["slave"] = {"supervisor": {"events": safety["events"]}}
        run.role_series["slave"] = series
    return run
