"""A one-line live status of a run, computed from telemetry batches (never in a control loop).

:class:`StatusTracker` is fed decoded telemetry batches (``feed(batch, t_recv)``, the receiver's
CLOCK_MONOTONIC at arrival) by ``teleop viz`` / ``teleop record``; ``snapshot()`` returns a dict of
figures over the last ``window_s`` seconds (wall clock of arrival):

    elapsed_s         run time of the newest slave (else master) row, time_s
    rate_hz           {role: ticks received per second} for master and slave
    lateness_p99_s    {role: p99 of lateness_s} over the window
    skipped           {role: skipped ticks since the start}
    delay_forward_s   newest slave delay_forward; delay_backward_s newest master delay_backward
    relay_held_s      {forward|backward: mean held delay}, relay_loss {direction: lost fraction since start}
    e_mf_max_m        max |x_virtual - x_slave| and e_trk_max_m max |x_slave - x_master_delayed| over the window

:func:`format_status` turns a snapshot into one line (pure, unit-tested); :class:`StatusLine`
rewrites it in place on a terminal (``\\r`` + erase-to-end) at most ``hz`` times per second.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque

import numpy as np

NAN = float("nan")


class StatusTracker:
    def __init__(self, window_s: float = 1.0):
        self.window_s = window_s
        self._w: dict[str, deque] = {"master": deque(), "slave": deque()}  # (t_recv, rows, lateness array)
        self._err: deque = deque()  # (t_recv, e_mf max, e_trk max)
        self.elapsed_s = NAN
        self.delay_forward_s = NAN
        self.delay_backward_s = NAN
        self.skipped = {"master": 0, "slave": 0}
        self.ticks = {"master": 0, "slave": 0, "netem": 0}
        self._relay_held = {0: deque(), 1: deque()}  # (t_recv, mean held)
        self._relay_n = [0, 0]
        self._relay_lost = [0, 0]

    def feed(self, batch, t_recv: float) -> None:
        role, c = batch.role, batch.columns
        self.ticks[role] = self.ticks.get(role, 0) + batch.rows
        if batch.rows == 0:
            return
        if role in ("master", "slave"):
            lat = c.get("lateness_s")
            self._w[role].append((t_recv, batch.rows, np.asarray(lat) if lat is not None else np.zeros(0)))
            if "skipped" in c:
                self.skipped[role] += int(np.nansum(c["skipped"]))
            if "time_s" in c and (role == "slave" or self.ticks.get("slave", 0) == 0):
                t_last = float(c["time_s"][-1])
                self.elapsed_s = t_last if math.isnan(self.elapsed_s) else max(self.elapsed_s, t_last)
            if role == "slave":
                if "delay_forward" in c:
                    self.delay_forward_s = float(c["delay_forward"][-1])
                if all(k in c for k in ("x_virtual", "x_slave", "x_master_delayed")):
                    e_mf = np.nanmax(np.abs(c["x_virtual"] - c["x_slave"]), initial=0.0)
                    e_trk = np.nanmax(np.abs(c["x_slave"] - c["x_master_delayed"]), initial=0.0)
                    self._err.append((t_recv, float(e_mf), float(e_trk)))
            elif "delay_backward" in c:
                self.delay_backward_s = float(c["delay_backward"][-1])
        elif role == "netem" and "direction" in c and "held_delay_s" in c:
            d, held = c["direction"], c["held_delay_s"]
            for k in (0, 1):
                sel = held[d == k]
                if sel.size:
                    lost = int(np.isnan(sel).sum())
                    self._relay_n[k] += sel.size
                    self._relay_lost[k] += lost
                    if lost < sel.size:
                        self._relay_held[k].append((t_recv, float(np.nanmean(sel))))
        self._trim(t_recv)

    def consume(self, items) -> None:  # common.lab.telemetry_tap.TelemetryTap consumer interface
        for t, b in items:
            self.feed(b, t)

    def close(self) -> None:
        pass

    def _trim(self, now: float) -> None:
        lim = now - self.window_s
        for q in (*self._w.values(), self._err, *self._relay_held.values()):
            while q and q[0][0] < lim:
                q.popleft()

    def snapshot(self, now: float | None = None) -> dict:
        now = time.perf_counter() if now is None else now
        self._trim(now)
        rate, p99 = {}, {}
        for role, q in self._w.items():
            if not q:
                continue
            if len(q) > 1:  # rows that arrived after the first batch of the window, over the time they took
                rate[role] = (sum(r for _, r, _ in q) - q[0][1]) / max(q[-1][0] - q[0][0], 1e-3)
            else:
                rate[role] = q[0][1] / self.window_s
            lat = np.concatenate([a for _, _, a in q]) if q else np.zeros(0)
            lat = lat[np.isfinite(lat)]
            p99[role] = float(np.percentile(lat, 99)) if lat.size else NAN
        held = {}
        for k, name in ((0, "forward"), (1, "backward")):
            if self._relay_held[k]:
                held[name] = float(np.mean([h for _, h in self._relay_held[k]]))
        loss = {name: self._relay_lost[k] / self._relay_n[k] for k, name in ((0, "forward"), (1, "backward"))
                if self._relay_n[k]}
        e_mf = max((e for _, e, _ in self._err), default=NAN)
        e_trk = max((e for _, _, e in self._err), default=NAN)
        return {"elapsed_s": self.elapsed_s, "rate_hz": rate, "lateness_p99_s": p99, "skipped": dict(self.skipped),
                "delay_forward_s": self.delay_forward_s, "delay_backward_s": self.delay_backward_s,
                "relay_held_s": held, "relay_loss": loss, "e_mf_max_m": e_mf, "e_trk_max_m": e_trk}


def _num(x, factor: float, fmt: str) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return format(x * factor, fmt)


def format_status(s: dict, width: int | None = None) -> str:
    """One line, e.g. ``t 12.3 s | rate m 1000 s 999 Hz | late p99 m 0.41 s 0.52 ms | skip m 0 s 3 |
    delay fwd 120.0 bwd 100.0 ms | relay 120.1/100.0 ms loss 1.0/0.9 % | e_mf 35 µm e_trk 104 µm``."""
    r, p, sk = s.get("rate_hz", {}), s.get("lateness_p99_s", {}), s.get("skipped", {})
    parts = [f"t {_num(s.get('elapsed_s'), 1, '.1f')} s",
             f"rate m {_num(r.get('master'), 1, '.0f')} s {_num(r.get('slave'), 1, '.0f')} Hz",
             f"late p99 m {_num(p.get('master'), 1e3, '.2f')} s {_num(p.get('slave'), 1e3, '.2f')} ms",
             f"skip m {sk.get('master', '-')} s {sk.get('slave', '-')}",
             f"delay fwd {_num(s.get('delay_forward_s'), 1e3, '.1f')} bwd {_num(s.get('delay_backward_s'), 1e3, '.1f')} ms"]
    held, loss = s.get("relay_held_s") or {}, s.get("relay_loss") or {}
    if held or loss:
        parts.append(f"relay {_num(held.get('forward'), 1e3, '.1f')}/{_num(held.get('backward'), 1e3, '.1f')} ms "
                     f"loss {_num(loss.get('forward'), 100, '.1f')}/{_num(loss.get('backward'), 100, '.1f')} %")
    parts.append(f"e_mf {_num(s.get('e_mf_max_m'), 1e6, '.0f')} µm e_trk {_num(s.get('e_trk_max_m'), 1e6, '.0f')} µm")
    line = " | ".join(parts)
    if width is not None and len(line) > width:
        line = line[:max(0, width - 1)] + ">"
    return line


class StatusLine:
    """Rewrites one terminal line in place, at most ``hz`` times per second (``\\r`` + ESC[K)."""

    def __init__(self, stream=None, hz: float = 3.0, enabled: bool | None = None):
        self.stream = stream if stream is not None else sys.stderr
        self.period = 1.0 / hz
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self._last = -1e9
        self._shown = False

    def update(self, tracker: StatusTracker, force: bool = False) -> bool:
        if not self.enabled:
            return False
        now = time.perf_counter()
        if not force and now - self._last < self.period:
            return False
        self._last = now
        width = None
        try:
            import shutil

            width = shutil.get_terminal_size((160, 24)).columns - 1
        except Exception:
            pass
        self.stream.write("\r" + format_status(tracker.snapshot(now), width) + "\x1b[K")
        self.stream.flush()
        self._shown = True
        return True

    def close(self) -> None:
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False
