"""The delay regulator in a report (issue 26, item 7): the raw delay of the link, the effective (played)
delay, and why they differ.

    raw        per packet, the delay the link gave it: a real-time run's relay record (netem.parquet,
               ``held_delay_s`` per direction: its departure minus its link entry), else a recording's relay
               telemetry (``teleop record``: segments/netem-*.parquet, the same per-packet columns; live profile
               switches included); a simulator run's profile (the simulated delay line's per-packet delays are not
               recorded: the profile's text)
    effective  per tick, the delay of the command (or state) in force: ``delay_forward`` at the slave,
               ``delay_backward`` at the master, over the metrics window
    why        each receiver plays packet seq at local tick seq + O, O the largest arrival offset of the last
               ``link.playout_window_s`` (its ``playout_quantile`` quantile when below 1) plus
               ``playout_headroom_s``; O comes down by one tick per ``playout_release_s`` (common/playout.py).
               The effective delay is thus the raw delay's recent maximum: constant under bounded jitter,
               the tail's worst value under a heavy-tailed one; every growth of O holds the last command and
               re-anchors the virtual slave (a step in the tracking error where the delay jumps).

Also how often the effective delay changed and its largest step, with the instant. The delays figure
(common/lab/report_figures.py) draws the raw per-packet delays of a relay record (:func:`raw_delay_points`) under
the effective ones.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np


def _ms(x: float) -> str:
    return f"{1e3 * x:.1f} ms"


def _relay_record(run_dir: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(direction, held delay, actual departure) of the relay record's departed packets (None: no record)."""
    path = run_dir / "netem.parquet"
    if not path.is_file():
        return None
    from common.timeseries import read_series

    rec, _ = read_series(path)
    held = np.asarray(rec["held_delay_s"], dtype=np.float64)
    dep = np.asarray(rec["actual_departure_s"], dtype=np.float64)
    return np.asarray(rec["direction"]), held, dep


def _relay_telemetry(run_dir: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(direction, held delay) of a recording's relay rows (``teleop record``'s segments; None: none)."""
    if not any((run_dir / "segments").glob("netem-*.parquet")):
        return None
    from common.lab.recorder import read_recording

    rows = read_recording(run_dir, ("netem",)).get("netem")  # (not the master's and slave's segments again)
    if rows is None or "held_delay_s" not in rows[0] or "direction" not in rows[0]:
        return None
    cols = rows[0]
    return np.asarray(cols["direction"], dtype=np.float64), np.asarray(cols["held_delay_s"], dtype=np.float64)


def raw_delays(run_dir: Path) -> tuple[dict[str, np.ndarray], str] | None:
    """Per direction, the delays the relay held its delivered packets for, and where they come from (None: no
    relay record or recording)."""
    rec = _relay_record(run_dir)
    if rec is not None:
        d, held, _dep = rec
        source = "relay record"
    else:
        tel = _relay_telemetry(run_dir)
        if tel is None:
            return None
        (d, held), source = tel, "relay telemetry, recorded"
    return {name: held[(d == i) & np.isfinite(held)] for i, name in enumerate(("forward", "backward"))}, source


def raw_delay_points(run_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """Per direction, (departure on the run's time axis, held delay) of each packet the relay delivered, for the
    delays figure; the time axis is the slave's (its ``t0_monotonic_s``, as the report's switches), one host's
    CLOCK_MONOTONIC. None: no relay record, or no slave summary to place it."""
    slave = run_dir / "slave.json"
    if not slave.is_file():
        return None
    import json

    t0 = json.loads(slave.read_text()).get("t0_monotonic_s")
    rec = _relay_record(run_dir) if t0 is not None else None
    if rec is None:
        return None
    d, held, dep = rec
    dep = dep - float(t0)
    ok = np.isfinite(held) & np.isfinite(dep)
    return {name: (dep[ok & (d == i)], held[ok & (d == i)]) for i, name in enumerate(("forward", "backward"))}


def _effective(series: Mapping[str, np.ndarray], column: str, window: tuple[float, float]):
    if column not in series:
        return None
    t = np.asarray(series["time_s"], dtype=np.float64)
    d = np.asarray(series[column], dtype=np.float64)
    sel = np.isfinite(d) & (t >= window[0] - 1e-12) & (t <= window[1] + 1e-12)
    if not sel.any():
        return None
    d, t = d[sel], t[sel]
    steps = np.diff(d)
    moved = np.flatnonzero(np.abs(steps) > 0.5e-3)
    big = int(moved[np.argmax(np.abs(steps[moved]))]) if moved.size else None
    return d, moved.size, (None if big is None else (float(t[big + 1]), float(steps[big])))


def regulator_markdown(series: Mapping[str, np.ndarray], scenario: Mapping[str, Any] | None, delay_text: dict,
                       window: tuple[float, float], run_dir: Path | None) -> str:
    """The "Delay regulator" section. ``delay_text``: direction -> the profile as the report describes it."""
    link = (scenario or {}).get("link") or {}
    got = raw_delays(run_dir) if run_dir is not None else None
    raw, source = got if got is not None else (None, "")
    lines = ["## Delay regulator", "", "| direction | raw (the link's) | effective (played) | changes |",
             "|---|---|---|---|"]
    for direction, column in (("forward", "delay_forward"), ("backward", "delay_backward")):
        r = raw.get(direction) if raw else None
        if r is not None and r.size:
            raw_txt = (f"p50 {_ms(float(np.median(r)))}, p99 {_ms(float(np.percentile(r, 99)))}, "
                       f"max {_ms(float(r.max()))} ({source})")
        else:
            raw_txt = f"{delay_text.get(direction) or 'unknown'} (profile)"
        eff = _effective(series, column, window)
        if eff is None:
            eff_txt, chg = "-", "-"
        else:
            d, n, big = eff
            eff_txt = f"p50 {_ms(float(np.median(d)))}, min {_ms(float(d.min()))}, max {_ms(float(d.max()))}"
            chg = "none" if big is None else f"{n}, largest {1e3 * big[1]:+.1f} ms at {big[0]:.3f} s"
        lines.append(f"| {direction} | {raw_txt} | {eff_txt} | {chg} |")
    if link.get("playout", True) is False:
        why = ("link.playout = false: each receiver uses the newest packet that has arrived, so the effective "
               "delay is the raw one, jitter and reordering included.")
    else:
        q = float(link.get("playout_quantile", 1.0))
        which = "largest" if q >= 1.0 else f"{q:g}-quantile of the"
        why = (f"Why they differ: each receiver plays a packet at the {which} arrival offset of the last "
               f"{float(link.get('playout_window_s', 5.0)):g} s (link.playout_window_s"
               + (f", link.playout_quantile = {q:g}" if q < 1.0 else "")
               + f") plus {1e3 * float(link.get('playout_headroom_s', 0.0)):g} ms of headroom, coming down by one "
               f"tick per {float(link.get('playout_release_s', 1.0)):g} s (link.playout_release_s; "
               "common/playout.py). So the played delay is the raw delay's recent maximum: constant under "
               "bounded jitter (100 ± 20 ms plays at about 120 ms), the tail's worst under a heavy-tailed profile; "
               "each growth holds the last command and re-anchors the virtual slave, a step in the tracking "
               "error at that instant.")
    note = ("Changes: steps of the effective delay of a tick or more in the metrics window (the age of the value in "
            "use also steps while a lost packet is bridged).")
    return "\n".join(lines + ["", note, "", why]) + "\n"


def played_delays(series: Mapping[str, np.ndarray], window: tuple[float, float]) -> dict[str, dict[str, float]]:
    """Per direction, p50 and max of the effective (played) delay over the metrics window, in s ({} for none)."""
    out = {}
    for direction, column in (("forward", "delay_forward"), ("backward", "delay_backward")):
        eff = _effective(series, column, window)
        if eff is not None:
            out[direction] = {"p50_s": float(np.median(eff[0])), "max_s": float(eff[0].max())}
    return out


def played_line(played: Mapping[str, Mapping[str, float]], scenario: Mapping[str, Any] | None) -> str | None:
    """:func:`played_delays` in one line, for a run's printed summary (``teleop sim``, ``teleop demo``), with why
    they are not the profile's: ``played delay  forward p50 121.0 ms (max 121.0 ms), backward ...: ...``."""
    if not played:
        return None
    link = (scenario or {}).get("link") or {}
    parts = [f"{d} p50 {_ms(v['p50_s'])} (max {_ms(v['max_s'])})" for d, v in played.items()]
    w = link.get("playout_window_s")
    recent = f"of the last {float(w):g} s (link.playout_window_s)" if isinstance(w, (int, float)) else "recently seen"
    return (f"  played delay           {', '.join(parts)}: each receiver plays at the largest delay {recent}, "
            f"not the profile's mean; {_release_text(link, (scenario or {}).get('run') or {})} "
            "(docs/relay.md#delay-kinds)")


def _release_text(link: Mapping[str, Any], run: Mapping[str, Any]) -> str:
    """How the played delay comes down after a drop of the link's (a switch to a shorter delay): at once once the
    window has passed, or one tick per link.playout_release_s (in ms per s where the rate is known), and how to
    make it faster."""
    r = link.get("playout_release_s")
    if not isinstance(r, (int, float)):
        return "after a switch to a shorter delay it comes down at the rate link.playout_release_s sets"
    if r <= 0:
        return ("after a switch to a shorter delay it drops at once when the longer one has left the window "
                "(link.playout_release_s = 0)")
    rate = run.get("rate_hz")
    step = f"{1e3 / float(rate):g} ms" if isinstance(rate, (int, float)) and rate > 0 else "one tick"
    return (f"after a switch to a shorter delay it comes down by {step} per {float(r):g} s once the longer one "
            "has left the window (faster: --set link.playout_release_s=0.05)")
