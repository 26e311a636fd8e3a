"""What the slave's supervision did in a run, as warnings (issue 26): every trip, torque off and rest; and the
master device's torque off.

The input is the supervisor's summary (slave/supervisor.py ``summary()``: ``events`` as [tick, kind, detail],
the same in ``teleop sim``'s result and in a slave process's JSON), the resolved scenario (dict) and the
slave's series. Each event of kind ``trip``, ``torque_off`` or ``rest`` gives one :class:`SupervisionEvent`:

    t_s        the event's tick k on the run's time axis: the series' time_s at the row of tick k (a
               ``tick`` column), else k T
    cause      the trip or rest reason (force, current, speed, position, position_hard, following,
               setpoint_limit, stop_failed; watchdog, link, estop, drive)
    value      the measured value the rule acts on, at tick k, from the series (:data:`RULES`; None where
               the series does not have it or the rule acts on no measured value)
    limit      the limit it crossed, from the scenario, with its parameter's name
    parameter  what to change for a run that does not trip (the limit, or what loads the axis)

    resumed    the first ``resume`` event after it (the slave followed commands again: after a watchdog or link
               rest on the next command played, after a trip or an e-stop once it was armed again), with the
               last ``arm`` between the two; None where the slave never left that rest

A rest or torque off the slave entered because of a trip at the same tick is part of that trip (one
warning); :func:`supervision_warnings` gives one warning per kind and cause, with the count. The metrics
window ends at the last command the slave played (common/lab/metrics.py), so the texts say, of the last
event of a kind and cause: that the window ends there where the slave never resumed (a run that tripped early
is measured over its start only), or when it resumed and that the window goes on past it where it did.

The master device (a bilateral run, master.kind = "device") has no supervisor of its own: its drive switches the
torque off when no new current came for drive.setpoint_watchdog_s (the master station was not run), and the
station resets the fault at its next tick (master/station.py). :func:`device_warnings` makes that one warning
from the master's summary (``bilateral.device_faults``, ``bilateral.device_fault_ticks`` as [tick found, ticks
not run before it]): the first fault's time (the tick it was found at, on the run's time axis), the time the
station was not run before it, the watchdog's limit and what to change; cause ``master.torque_off.drive``.

A recording (``teleop record``) has no slave summary: :func:`events_from_rows` rebuilds the events it needs
from the slave's telemetry rows, which say why the slave rests (``rest_cause``, common/rest_causes.py) and its
latch: a change of rest_cause from 0 (or from another cause) to a trip's is a ``trip`` (``torque_off`` for
position_hard and stop_failed), to another cause a ``rest``, back to 0 a ``resume``; the latch going from
waiting (2) to armed (0) an ``arm``. Events shorter than a telemetry row are not in it (a rest and resume within
one tick), and the tick is the first row that shows it.

Pure: nothing here reads a file, a clock or a logger.
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from common.rest_causes import REST_CAUSES
from slave.monitor import TORQUE_OFF_TRIPS, TRIP_REASONS

#: cause -> (what is measured, series column, factor to the printed unit, unit, limit parameter(s) in
#: [safety], what to change). Columns: common/sim_columns.py.
RULES: dict[str, tuple[str, str | None, float, str, tuple[str, ...], str]] = {
    "force": ("|DOB force estimate|", "dob_estimate", 1.0, "N", ("force_limit_n",),
              "safety.force_limit_n, or a softer wall (environment.stiffness_n_per_m) or a smaller motion into it"),
    "current": ("|motor current|", "current", 1.0, "A", ("current_monitor_a",),
                "safety.current_monitor_a, or a lighter load"),
    "speed": ("|slave velocity|", "v_slave", 1e3, "mm/s", ("speed_limit_m_per_s",),
              "safety.speed_limit_m_per_s, or a slower reference"),
    "position": ("slave's stopping position x + v|v| / (2 a_stop)", "x_encoder", 1e3, "mm",
                 ("soft_min_m", "soft_max_m", "position_margin_m"),
                 "safety.soft_min_m / safety.soft_max_m (the stop must end within them + half safety.position_margin_m), "
                 "or a reference inside them, slower near them"),
    "position_hard": ("slave position", "x_encoder", 1e3, "mm", ("soft_min_m", "soft_max_m"),
                      "safety.soft_min_m / safety.soft_max_m (+ safety.position_margin_m), or a reference inside them"),
    "following": ("|x_virtual - x_encoder|", None, 1e3, "mm", ("following_error_window_m",),
                  "safety.following_error_window_m, or the SMC's gains"),
    "setpoint_limit": ("setpoint limits acting", None, 1.0, "", ("setpoint_limit_time_s",),
                       "safety.setpoint_acceleration_max_m_per_s2 / setpoint_speed_max_m_per_s, or a gentler reference"),
    "stop_failed": ("controlled stop, or the current of a stop or hold", None, 1.0, "", ("stop_timeout_s",),
                    "safety.stop_deceleration_m_per_s2 / stop_timeout_s; a stop or hold above "
                    "safety.current_monitor_a points at the drive, or at an encoder that does not see the axis move"),
    "encoder": ("the encoder's reading (not a number)", None, 1.0, "", (), "the encoder and its cable, or the drive"),
    "encoder_stuck": ("the encoder's reading, not counting while the force changed", None, 1.0, "",
                      ("encoder_stuck_force_n", "encoder_stuck_time_s"),
                      "the encoder and its cable, or what blocks the axis"),
    "drive_fault": ("a drive fault a reset did not clear", None, 1.0, "", (), "the drive (its own diagnostics)"),
    "watchdog": ("time without a new command", None, 1.0, "", ("command_watchdog_s",),
                 "safety.command_watchdog_s, or a link with fewer losses and a steadier delay"),
    "link": ("the master and the relay alive", None, 1.0, "", (), "the link (the master or the relay was lost)"),
    "estop": ("an e-stop request", None, 1.0, "", (), "release the e-stop (teleop estop --release), then arm the "
              "slave (teleop arm)"),
    "drive": ("a drive fault", None, 1.0, "", (), "drive.setpoint_watchdog_s, or the drive"),
}
KINDS = ("trip", "torque_off", "rest")
TORQUE_OFFS = TORQUE_OFF_TRIPS | {"drive_fault"}  # (the supervisor's own: a drive fault that stays)
#: causes whose remedy is an action, not a parameter: "To resume: ..." instead of "Change ...".
ACTIONS = frozenset({"estop"})


@dataclass(frozen=True)
class Resumed:
    """The slave followed commands again after an event: when, and the arm that let it (None: none between)."""
    t_s: float | None
    tick: int
    arm_t_s: float | None
    arm_tick: int | None

    def text(self) -> str:
        arm = f", after teleop arm {at_text(self.arm_t_s, self.arm_tick)}" if self.arm_tick is not None else ""
        return f"resumed following commands {at_text(self.t_s, self.tick)}{arm}"


@dataclass(frozen=True)
class SupervisionEvent:
    t_s: float | None  # None where neither the series nor a period gives the tick's time
    tick: int
    kind: str  # trip | torque_off | rest
    cause: str
    value: float | None
    unit: str
    limit: str  # "safety.force_limit_n = 50"
    parameter: str
    resumed: Resumed | None = None

    @property
    def key(self) -> str:
        """The verdict's cause: ``slave.trip.force``, ``slave.rest.watchdog``, ..."""
        return f"slave.{self.kind}.{self.cause}"

    def at(self) -> str:
        return at_text(self.t_s, self.tick)

    def text(self, last: SupervisionEvent | None = None, count: int = 1) -> str:
        """The warning of this event, or of ``count`` events of its kind and cause, this the first and ``last``
        the last: the window's end is told from the last one (resumed or not)."""
        last = last or self
        what = RULES.get(self.cause, (self.cause,))[0]
        verb = {"trip": "tripped", "torque_off": "switched the torque off on", "rest": "stopped and rested on"}[self.kind]
        val = f" {what} {self.value:.4g} {self.unit}".rstrip() if self.value is not None else f" ({what})"
        lim = f", limit {self.limit}" if self.limit else ""
        when = f"{count} times, first {self.at()}" if count > 1 else self.at()
        head = f"the slave's supervision {verb} {self.cause} {when}:{val}{lim}; "
        if last.resumed is not None:
            after = "after the last one it" if count > 1 else "it"
            tail = "" if self.cause in ACTIONS else f". Change {self.parameter}"
            return f"{head}{after} {last.resumed.text()}, so the metrics window goes on to the last command played{tail}"
        ends = f"it did not resume after the last ({last.at()}): " if count > 1 else ""
        todo = f"To resume: {self.parameter}" if self.cause in ACTIONS else f"Change {self.parameter}"
        return f"{head}{ends}the metrics window ends at the last command it played. {todo}"


def at_text(t_s: float | None, tick: int) -> str:
    """``at 3.080 s``, or ``at tick 3080`` where the time is not known (never a period assumed)."""
    return f"at {t_s:.3f} s" if t_s is not None else f"at tick {tick}"


def tick_time(series: Mapping[str, np.ndarray] | None, tick: int, period_s: float | None) -> float | None:
    """A tick's time: the series' ``time_s`` at its row, else ``tick * period_s``, else None."""
    row = _row(series, tick)
    if row is not None and series and "time_s" in series:
        return float(series["time_s"][row])
    return tick * float(period_s) if period_s else None


def _row(series: Mapping[str, np.ndarray] | None, tick: int) -> int | None:
    if not series:
        return None
    if "tick" in series:
        k = np.asarray(series["tick"], dtype=np.float64)
        hit = np.flatnonzero(k == tick)
        return int(hit[0]) if hit.size else None
    n = np.asarray(series.get("time_s", ())).size
    return tick if 0 <= tick < n else None


def _encoder_velocity(series: Mapping[str, np.ndarray], row: int) -> float:
    x, t = series["x_encoder"], series["time_s"]
    dt = float(t[row]) - float(t[row - 1])
    return (float(x[row]) - float(x[row - 1])) / dt if dt > 0 else math.nan


def _value(cause: str, series: Mapping[str, np.ndarray] | None, row: int | None, factor: float,
           safety: Mapping[str, Any]) -> float | None:
    if row is None or not series:
        return None
    # the monitors judge measured values: the encoder's position and its backward difference (slave/monitor.py)
    pos = "x_encoder" if "x_encoder" in series else "x_slave"
    if cause == "following":
        if "x_virtual" in series and pos in series:
            v = abs(float(series["x_virtual"][row]) - float(series[pos][row]))
            return v * factor if np.isfinite(v) else None
        return None
    if cause == "speed" and "x_encoder" in series and "time_s" in series and row >= 1:
        v = _encoder_velocity(series, row)
        return abs(v) * factor if np.isfinite(v) else None
    a_stop = safety.get("stop_deceleration_m_per_s2")
    if (cause == "position" and "x_encoder" in series and "time_s" in series and row >= 1
            and isinstance(a_stop, (int, float)) and a_stop > 0):  # the monitor's braking curve (slave/monitor.py)
        v = _encoder_velocity(series, row)
        x_stop = float(series["x_encoder"][row]) + v * abs(v) / (2.0 * a_stop)
        return x_stop * factor if np.isfinite(x_stop) else None
    if cause == "position":  # not what the monitor judged without the velocity and a_stop: no value, not x
        return None
    col = RULES[cause][1]
    if col is None or col not in series:
        return None
    v = float(series[col][row])
    if not np.isfinite(v):
        return None
    return (v if cause in ("position", "position_hard") else abs(v)) * factor


def _limit(cause: str, safety: Mapping[str, Any]) -> str:
    """``safety.NAME = value`` in the parameter's own unit, and in the printed value's where they differ
    (``safety.speed_limit_m_per_s = 0.3 (300 mm/s)``, beside a velocity printed in mm/s)."""
    _what, _col, factor, unit, names, _todo = RULES[cause]
    parts = []
    for n in names:
        v = safety.get(n)
        if isinstance(v, (int, float)):
            parts.append(f"safety.{n} = {v:g}" + (f" ({v * factor:g} {unit})" if factor != 1.0 and unit else ""))
    return ", ".join(parts)


def supervision_events(supervisor: Mapping[str, Any] | None, scenario: Mapping[str, Any] | None,
                       series: Mapping[str, np.ndarray] | None, period_s: float | None) -> list[SupervisionEvent]:
    events = list((supervisor or {}).get("events") or [])
    safety = ((scenario or {}).get("safety") or {}) if isinstance(scenario, Mapping) else {}
    seen: set[tuple[int, str]] = set()
    out: list[SupervisionEvent] = []
    for i, e in enumerate(events):
        if len(e) < 2 or e[1] not in KINDS:
            continue
        tick, kind, cause = int(e[0]), str(e[1]), str(e[2]) if len(e) > 2 else ""
        if (tick, cause) in seen:
            continue  # the torque off or the stop of a trip at the same tick
        seen.add((tick, cause))
        rule = RULES.get(cause, (cause, None, 1.0, "", (), "the slave's safety parameters ([safety])"))
        row = _row(series, tick)
        value = _value(cause, series, row, rule[2], safety) if cause in RULES else None
        out.append(SupervisionEvent(tick_time(series, tick, period_s), tick, kind, cause, value, rule[3],
                                    _limit(cause, safety) if cause in RULES else "", rule[5],
                                    _resumed(events, i, series, period_s)))
    return out


def _resumed(events: list, i: int, series: Mapping[str, np.ndarray] | None,
             period_s: float | None) -> Resumed | None:
    """The first ``resume`` after events[i] (the log is in tick order), with the last ``arm`` before it."""
    arm: int | None = None
    for e in events[i + 1:]:
        if len(e) < 2:
            continue
        if e[1] == "arm":
            arm = int(e[0])
        elif e[1] == "resume":
            tick = int(e[0])
            return Resumed(tick_time(series, tick, period_s), tick,
                           tick_time(series, arm, period_s) if arm is not None else None, arm)
    return None


def supervision_warnings(supervisor: Mapping[str, Any] | None, scenario: Mapping[str, Any] | None,
                         series: Mapping[str, np.ndarray] | None, period_s: float | None) -> list[tuple[str, str]]:
    """(text, cause) per kind and cause of :func:`supervision_events`: the first one's time and value, and how
    many there were (a lossy link can rest the slave on its watchdog again and again)."""
    groups: dict[str, list[SupervisionEvent]] = {}
    for ev in supervision_events(supervisor, scenario, series, period_s):
        groups.setdefault(ev.key, []).append(ev)
    return [(evs[0].text(evs[-1], len(evs)), key) for key, evs in groups.items()]


def trip_count(supervisor: Mapping[str, Any] | None) -> int:
    """Trips and torque offs of a run (each counted once)."""
    return sum(1 for e in (supervisor or {}).get("events") or [] if len(e) >= 2 and e[1] in ("trip", "torque_off"))


def device_warnings(master: Mapping[str, Any] | None, scenario: Mapping[str, Any] | None,
                    series: Mapping[str, np.ndarray] | None, period_s: float | None) -> list[tuple[str, str]]:
    """(text, cause) for the master device's drive faults (its setpoint watchdog switched the torque off), or []."""
    b = (master or {}).get("bilateral") or {}
    n = int(b.get("device_faults") or 0)
    if n <= 0:
        return []
    drive = ((scenario or {}).get("drive") or {}) if isinstance(scenario, Mapping) else {}
    wd = drive.get("setpoint_watchdog_s")
    first = list((b.get("device_fault_ticks") or [[None, None]])[0])
    when = ""
    if first[0] is not None:
        at = at_text(tick_time(series, int(first[0]), period_s), int(first[0]))
        when = f", first found {at}" if n > 1 else f" {at}"
    gap = ""
    if first[1]:
        gap = (f": the master station was not run for {1e3 * int(first[1]) * float(period_s):.0f} ms" if period_s
               else f": the master station was not run for {int(first[1])} ticks")
    lim = f", limit drive.setpoint_watchdog_s = {float(wd):g} s" if isinstance(wd, (int, float)) else ""
    times = f" {n} times" if n > 1 else ""
    return [(f"the master device's drive switched the torque off on its setpoint watchdog{times}{when}{gap}{lim}; "
             "the operator felt no rendered force until the master ran again. Change drive.setpoint_watchdog_s, "
             "or run the master on time (docs/realtime.md)", "master.torque_off.drive")]


def events_from_rows(series: Mapping[str, np.ndarray] | None) -> list[list]:
    """[tick, kind, detail] events rebuilt from the slave's rows (``tick``, ``rest_cause``, ``latch``), in tick
    order (an arm before a resume on the same row); [] where the rows do not carry rest_cause (a simulator's
    series, a slave before it had the column). Only the rows where a value changes are visited."""
    if not series or "rest_cause" not in series or "tick" not in series:
        return []
    ticks = np.asarray(series["tick"], dtype=np.float64)
    cause = np.asarray(series["rest_cause"], dtype=np.float64)
    ok = np.isfinite(ticks) & np.isfinite(cause)
    ticks, cause = ticks[ok], cause[ok].astype(np.int64)
    out: list[tuple[int, int, list]] = []  # (row, order within the row, event)
    if "latch" in series:
        latch = np.asarray(series["latch"], dtype=np.float64)[ok]
        known = np.flatnonzero(np.isfinite(latch))
        lv = latch[known]
        for j in known[1:][(lv[:-1] == 2.0) & (lv[1:] == 0.0)]:  # waiting to be re-armed -> armed
            out.append((int(j), 0, [int(ticks[j]), "arm", ""]))
    changed = np.flatnonzero(np.diff(cause, prepend=0) != 0)
    for j in changed:
        c = int(cause[j])
        if c == 0:
            ev = [int(ticks[j]), "resume", ""]
        else:
            name = REST_CAUSES[c] if 0 < c < len(REST_CAUSES) else "other"
            kind = "torque_off" if name in TORQUE_OFFS else ("trip" if name in TRIP_REASONS else "rest")
            ev = [int(ticks[j]), kind, name]
        out.append((int(j), 1, ev))
    out.sort(key=lambda e: (e[0], e[1]))
    return [e for _, _, e in out]
