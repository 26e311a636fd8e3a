"""Verdicts on a run: is it void (no result at all) or doubtful (a result, but of something else than asked)?

Rules, each giving one warning text (a run is *void* if any void rule fires):

    void      no command was ever in force at the slave (metrics.in_force_ticks == 0)
    void      no metrics window: no command was in force from metrics_start_s after the first one on
    void      a forward delay (a profile's start: base_s, a schedule's first segment) at least as long as the run
    doubtful  an implausible scenario (common/lab/plausibility.py): a reference or a wall outside the soft limits, a
              delay above what the relay can apply
    doubtful  a backward delay at least as long as the run (the master never sees the slave)
    doubtful  a command in force on fewer than FEW_COMMANDS_FRACTION of the ticks between the first and the
              last command played (rests, holds)
    doubtful  the relay delivered fewer than half of the commands the master sent
    doubtful  a metrics window shorter than SHORT_WINDOW_S
    doubtful  a process skipped more than SKIPPED_LIMIT of its ticks (the machine did not run it on time)
    doubtful  the relay's departure error p99 above RELAY_ERROR_P99_LIMIT_S
    doubtful  a process that reached its loop more than LATE_START_LIMIT_S after its tick 0 (``--start-at``)
    doubtful  a whole-run peak force or speed above TRANSIENT_RATIO (1.5) times the window's
              (common.lab.metrics.hidden_transients: a start-up transient the window leaves out)
    doubtful  a process not run for more than STALL_LIMIT_S at once (the longest gap in its recorded ticks):
              its motor ran on under the held current meanwhile, and the errors' maxima are the stall's
              (in the simulator a 20 ms stall costs 0.26-0.96 mm of model-following error against ~34 um
              without; docs/safety.md). A process that computes the ticks it missed (a reference master)
              leaves no gap.

    doubtful  a receiver's stream gate counted conflicts (``supervisor.gate.conflict`` in a process's summary:
              messages with the epoch and tick of one accepted but another payload): someone else
              published on the master's or the slave's stream (common/stream_gate.py, docs/security.md)
    doubtful  the slave's supervision tripped, switched the torque off or rested (common/lab/supervision_warnings.py:
              the time, the measured value, the limit and the parameter to change; whether the slave resumed
              after it, else that the metrics window ends at the last command played); the master device's drive switched the torque off on its setpoint
              watchdog (the master not run for longer than drive.setpoint_watchdog_s)

The timing, relay, conflict and supervision rules' warnings also carry a cause (``Verdict.causes``:
``role.skipped_ticks``, ``role.late_start``, ``role.stall``, ``relay_late``, ``role.conflict``,
``slave.trip.force``, ``slave.rest.watchdog``, ...), so that a comparison that gives the simulator the run's
stalls or link tells them apart without reading the texts.

Pure: the inputs are the metrics, the resolved scenario (dict or None), the processes' JSON summaries
(the slave's ``supervisor`` with its events) and, per role, its own series (for the skipped ticks, a late
start and the values at a trip).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from common.lab.describe import nominal_delay_s
from common.lab.metrics import TRANSIENT_RATIO, Metrics, hidden_transients
from common.lab.plausibility import plausibility_warnings
from common.lab.supervision_warnings import device_warnings, supervision_warnings

FEW_COMMANDS_FRACTION = 0.9
SHORT_WINDOW_S = 1.0
SKIPPED_LIMIT = 0.01
RELAY_ERROR_P99_LIMIT_S = 1e-3
LATE_START_LIMIT_S = 0.1
STALL_LIMIT_S = 0.02
#: causes of the warnings a comparison with the simulator can replay (``Verdict.causes``): the ticks a role
#: did not run (``f"{role}.{SKIPPED_TICKS}"``, ``f"{role}.{STALL}"``) and the relay's lateness
SKIPPED_TICKS = "skipped_ticks"
STALL = "stall"
LATE_START = "late_start"
RELAY_LATE = "relay_late"
CONFLICT = "conflict"
WINDOW_TRANSIENT = "window_transient"  # a whole-run peak the metrics window leaves out (not a role's)


@dataclass(frozen=True)
class Verdict:
    void: bool
    warnings: tuple[str, ...]
    #: (warning, cause) for the warnings of a measured cause (the constants above; ``role.cause`` for a
    #: process's), so that a comparison tells them apart without reading the texts
    causes: tuple[tuple[str, str], ...] = ()

    def to_dict(self) -> dict:
        return {"void": self.void, "warnings": list(self.warnings), "warning_causes": dict(self.causes)}


def leading_late_ticks(series: Mapping[str, np.ndarray]) -> int:
    """Ticks a process had already missed when it reached its loop. Two ways a series shows it:

    - a gap before its first row (first tick > 0): the slave and a bilateral master run no row for a tick they
      missed, and the first row's ``skipped`` counts the gap; the process reached its loop at that row;
    - rows at the start computed late under the overrun policy (a reference master: a row for every tick,
      ``skipped`` = 1 on each computed late): the leading run of them.

    A gap before the first row that the row's ``skipped`` does not count is rows not recorded (a recorder that
    joined a running system), not a late start, as in :func:`longest_gap_ticks`."""
    if "tick" not in series or np.asarray(series["tick"]).size == 0:
        return 0
    first = int(np.asarray(series["tick"])[0])
    if "skipped" not in series:
        return first
    skipped = np.asarray(series["skipped"], dtype=np.float64)
    if first > 0:
        return first if abs(skipped[0] - first) < 0.5 else 0
    sk = skipped > 0.5
    return int(np.argmin(sk)) if not sk.all() else int(sk.size)


def longest_gap_ticks(series: Mapping[str, np.ndarray]) -> int:
    """Most consecutive ticks a process did not run: a gap in its tick column that the next row's ``skipped``
    counts (a gap it did not count is telemetry lost on the way to a recorder, not a stall)."""
    k = np.asarray(series.get("tick", ()), dtype=np.float64)
    ok = np.isfinite(k)
    k = k[ok]
    if k.size < 2:
        return 0
    missing = np.diff(k) - 1
    if "skipped" in series:
        counted = np.asarray(series["skipped"], dtype=np.float64)[ok][1:]
        missing = np.where(np.abs(counted - missing) < 0.5, missing, 0.0)
    return int(max(np.max(missing), 0.0))


def skipped_fraction(summary: Mapping[str, Any] | None, series: Mapping[str, np.ndarray] | None) -> float | None:
    """Skipped / all ticks, from a process's timing summary, else from its series: the rows' ``skipped`` (the
    ticks the loop did not run before each row) over the ticks the series spans with those before its first row.
    A gap in the tick column that no row's ``skipped`` counts is telemetry lost on the way to a recorder, not a
    skipped tick (as in :func:`longest_gap_ticks`); a series without the column counts every gap."""
    t = (summary or {}).get("timing") or {}
    if t.get("ticks") is not None and t.get("skipped") is not None:
        total = int(t["ticks"]) + int(t["skipped"])
        return int(t["skipped"]) / total if total else None
    if not series or "tick" not in series:
        return None
    k = np.asarray(series["tick"], dtype=np.float64)
    ok = np.isfinite(k)
    if not np.any(ok):
        return None
    k = k[ok]
    span = float(k.max() - k.min() + 1)
    if "skipped" not in series:
        return (span - np.unique(k).size) / span
    counted = np.nan_to_num(np.asarray(series["skipped"], dtype=np.float64)[ok])
    before_first = float(counted[int(np.argmin(k))])
    return float(np.sum(counted)) / (span + before_first)


def timing_doubts(processes: Mapping[str, Mapping[str, Any]] | None,
                  role_series: Mapping[str, Mapping[str, np.ndarray]] | None,
                  period_s: float | None) -> list[str]:
    """The rules on whether the master and the slave were run on time (skipped ticks, a late start, a stall):
    the doubts that make a run's errors the machine's rather than the controller's."""
    return [text for text, _cause in _timing_doubts(processes, role_series, period_s)]


def _timing_doubts(processes: Mapping[str, Mapping[str, Any]] | None,
                   role_series: Mapping[str, Mapping[str, np.ndarray]] | None,
                   period_s: float | None) -> list[tuple[str, str]]:
    """:func:`timing_doubts` as (text, ``role.cause``)."""
    processes = processes or {}
    role_series = role_series or {}
    doubt: list[tuple[str, str]] = []
    for role in ("master", "slave"):
        f = skipped_fraction(processes.get(role), role_series.get(role))
        if f is not None and f > SKIPPED_LIMIT:
            doubt.append((f"the {role} skipped {100 * f:.2f} % of its ticks (limit {100 * SKIPPED_LIMIT:g} %): "
                          "it was not run on time", f"{role}.{SKIPPED_TICKS}"))
        series = role_series.get(role)
        if series and period_s:
            late = leading_late_ticks(series) * period_s
            if late > LATE_START_LIMIT_S:
                doubt.append((f"the {role} reached its loop {late:.3f} s after its tick 0 (started late)",
                              f"{role}.{LATE_START}"))
            stall = longest_gap_ticks(series) * period_s
            if stall > STALL_LIMIT_S + 1e-9:
                doubt.append((f"the {role} was not run for {1e3 * stall:.0f} ms at once (limit "
                              f"{1e3 * STALL_LIMIT_S:g} ms): its motor ran on under the held current, and the "
                              "errors' maxima are the stall's", f"{role}.{STALL}"))
    return doubt


def assess(metrics: Metrics, scenario: Mapping[str, Any] | None = None,
           processes: Mapping[str, Mapping[str, Any]] | None = None,
           role_series: Mapping[str, Mapping[str, np.ndarray]] | None = None,
           period_s: float | None = None) -> Verdict:
    processes = processes or {}
    role_series = role_series or {}
    void: list[str] = []
    doubt: list[str] = []
    transients: list[tuple[str, str]] = []
    master, relay = processes.get("master") or {}, processes.get("netem") or {}
    sc = scenario if isinstance(scenario, Mapping) else {}
    run = sc.get("run") or {}
    duration = metrics.duration_s if metrics.duration_s > 0 else float(run.get("duration_s", 0.0) or 0.0)
    start_s = float(run.get("metrics_start_s", 1.0))
    delay = sc.get("delay") or {}
    for name in ("forward", "backward"):
        d = nominal_delay_s(delay.get(name))
        if d is not None and duration > 0 and d >= duration:
            text = (f"delay.{name} ({d:g} s) is at least as long as the run ({duration:g} s): "
                    + ("no command can reach the slave" if name == "forward" else "the master never sees the slave"))
            (void if name == "forward" else doubt).append(text)

    doubt.extend(plausibility_warnings(sc))
    if metrics.in_force_ticks == 0:
        why = ""
        if master.get("commands_sent") == 0:
            why = ": the master sent no command (it never saw the slave and the relay alive)"
        elif relay.get("forward", {}).get("delivered") == 0:
            why = f": the relay delivered none of the {relay['forward'].get('received')} commands it received"
        void.append("no command was ever in force at the slave" + why)
    elif metrics.window_ticks == 0:
        void.append(f"no metrics window: the first command was played at {metrics.first_command_s:.3f} s and the "
                    f"last at {metrics.window_end_s:.3f} s, the window starts {start_s:g} s after the first")
    else:
        if metrics.span_ticks and metrics.in_force_ticks < FEW_COMMANDS_FRACTION * metrics.span_ticks:
            doubt.append(f"a command was in force on only {100 * metrics.in_force_ticks / metrics.span_ticks:.1f} % "
                         f"of the ticks between the first and the last command played (the slave rested or held)")
        width = metrics.window_end_s - metrics.window_start_s
        if width < SHORT_WINDOW_S:
            doubt.append(f"the metrics window is only {max(width, 0.0):.3f} s long")
        transients = [(text, WINDOW_TRANSIENT) for text in hidden_transients(metrics)]
    sent = master.get("commands_sent")
    delivered = relay.get("forward", {}).get("delivered")
    if sent and delivered is not None and delivered < 0.5 * sent:
        doubt.append(f"the relay delivered {delivered} of the {sent} commands the master sent")
    caused = _timing_doubts(processes, role_series, period_s)
    p99 = relay.get("delay_error_p99_s")
    if p99 is not None and np.isfinite(p99) and p99 > RELAY_ERROR_P99_LIMIT_S:
        caused.append((f"the relay's departure error p99 is {1e3 * p99:.2f} ms (limit "
                       f"{1e3 * RELAY_ERROR_P99_LIMIT_S:g} ms): the link did not apply the profile's delays",
                       RELAY_LATE))
    for role, what in (("slave", "commands"), ("master", "slave states")):
        n = int((((processes.get(role) or {}).get("supervisor") or {}).get("gate") or {}).get("conflict", 0) or 0)
        if n:
            caused.append((f"the {role} received {n} conflicting {what} (the epoch and tick of one accepted, "
                           "another payload): someone else published on that stream", f"{role}.{CONFLICT}"))
    slave = processes.get("slave") or {}
    caused.extend(supervision_warnings(slave.get("supervisor"), sc, role_series.get("slave"), period_s))
    caused.extend(device_warnings(master, sc, role_series.get("master"), period_s))
    caused = transients + caused
    doubt.extend(text for text, _cause in caused)
    return Verdict(bool(void), tuple(f"void run: {w}" for w in void) + tuple(f"doubtful run: {w}" for w in doubt),
                   tuple((f"doubtful run: {text}", cause) for text, cause in caused))


#: the exit code of ``teleop sim``, ``demo``, ``compare`` and ``sweep`` when a run (any run of a comparison or
#: a sweep) is void
EXIT_VOID = 3


def void_message(program: str, warnings: list[str] | tuple[str, ...], which: str = "") -> str:
    """The one line every command prints for a void run: its first void rule's text (the cause) and the first
    trip of the slave's supervision if there was one (what ended its commands), the exit code."""
    causes = [w[len("void run: "):] for w in warnings if w.startswith("void run: ")]
    cause = causes[0] if causes else "no metrics window"
    trips = [w.split(": ", 1)[1].split(";")[0] for w in warnings if "the slave's supervision" in w]
    if trips:  # what ended the run's commands
        cause += f", after {trips[0]}"
    return f"{program}: void run{f' ({which})' if which else ''}, no metrics: {cause} (exit code {EXIT_VOID})"


def rules_text() -> str:
    """The verdict's rules and thresholds in one sentence, for reports."""
    return ("void: no command played, or no metrics window, or a forward delay at least as long as the run; "
            f"doubtful: a process skipped more than {100 * SKIPPED_LIMIT:g} % of its ticks, was not run for more than "
            f"{1e3 * STALL_LIMIT_S:g} ms at once or reached its loop more than {LATE_START_LIMIT_S:g} s late, the "
            f"relay's departure error p99 above {1e3 * RELAY_ERROR_P99_LIMIT_S:g} ms, a command in force on fewer "
            f"than {100 * FEW_COMMANDS_FRACTION:g} % of the ticks, a metrics window shorter than {SHORT_WINDOW_S:g} s, "
            f"a whole-run peak force or speed above {TRANSIENT_RATIO:g} times the window's (a start-up transient the "
            "window hides), a backward delay at least as long as the run, the relay delivering fewer than half the "
            "commands the master sent, a conflicting message on the master's or the slave's stream, a trip, torque "
            "off or rest of the slave's supervision, the master device's torque off on its drive's setpoint "
            "watchdog, an implausible scenario (common/lab/verdict.py)")
