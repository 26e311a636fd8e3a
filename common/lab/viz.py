"""Live traces of a run in rerun, fed from the processes' telemetry (``teleop viz``).

:class:`common.lab.telemetry_tap.TelemetryTap` receives the processes' telemetry and hands the decoded
batches to its consumers, :class:`RerunFeeder` here; the sinks (an .rrd file, a viewer) are
common/lab/rerun_sinks.py. No control loop logs anything: the processes only publish their 50-tick batches.

:class:`RerunFeeder` logs one recording per experiment (application id ``teleop``, recording id =
experiment id) with ``rr.send_columns``: per wake-up and role, one call per entity for all rows
that arrived. Timelines: ``time`` (run time, s: ``time_s`` = tick * T for master and slave) and
``tick`` (master and slave only). Entities (:data:`ENTITY_PATHS`), units in the view titles:

    /positions/{x_master, x_master_delayed, x_slave, x_virtual}      mm
    /errors/{model_following (x_virtual - x_slave), tracking (x_slave - x_master_delayed)}   um
    /control/{i_command, u_smc}                                      A    (slave: command in force, SMC term)
    /force/{dob_estimate, f_env}                                     N    (DOB estimate, contact force)
    /delays/{forward (slave), backward (master)}                     ms   (delay of the sample in force)
    /delays/{relay_forward, relay_backward}                          ms   (relay: held delay per packet)
    /loss/{forward, backward}                                        %    (relay: lost packets since start)
    /timing/{master_lateness, slave_lateness}                        us   (loop lateness per tick)

and in a bilateral run (master.kind = "device", :data:`BILATERAL_SERIES`; absent columns are skipped):

    /positions/x_device                                              mm   (master device)
    /force/{f_rendered (master), f_estimate (slave)}                 N    (rendered to the operator; the slave's
                                                                           estimate of the true f_env)
    /stiffness/{estimate, upper, lower (slave: +-2 std), rendered (master), true (slave)}     N/m
    /wall/{estimate, upper, lower (slave: +-2 std), rendered (master), true (slave)}          mm

Relay rows carry the relay's CLOCK_MONOTONIC arrival instants, not ticks: they are put on the
``time`` timeline with a clock offset estimated from the telemetry itself (the earliest
``t_recv - (time_s_last + T)`` of master/slave batches gives the receiver's instant of tick 0, the
earliest ``t_recv - departure of the last packet`` of relay batches the relay-to-receiver offset),
so it is right to within the telemetry latency (~1 ms) on one host or across hosts.
"""

from __future__ import annotations

import math
import time

import numpy as np

from common.lab.telemetry_tap import ROLES
MM, UM, MS, US = 1e3, 1e6, 1e3, 1e6
APPLICATION_ID = "teleop"

# entity path -> (role, column or callable(columns) -> array, factor)
SERIES = {
    "/positions/x_master": ("master", "x_master", MM),
    "/positions/x_master_delayed": ("slave", "x_master_delayed", MM),
    "/positions/x_slave": ("slave", "x_slave", MM),
    "/positions/x_virtual": ("slave", "x_virtual", MM),
    "/errors/model_following": ("slave", lambda c: c["x_virtual"] - c["x_slave"], UM),
    "/errors/tracking": ("slave", lambda c: c["x_slave"] - c["x_master_delayed"], UM),
    "/control/i_command": ("slave", "i_command", 1.0),
    "/control/u_smc": ("slave", "u_smc", 1.0),
    "/force/dob_estimate": ("slave", "dob_estimate", 1.0),
    "/force/f_env": ("slave", "f_env", 1.0),
    "/delays/forward": ("slave", "delay_forward", MS),
    "/delays/backward": ("master", "delay_backward", MS),
    "/timing/master_lateness": ("master", "lateness_s", US),
    "/timing/slave_lateness": ("slave", "lateness_s", US),
}
RELAY_SERIES = ("/delays/relay_forward", "/delays/relay_backward", "/loss/forward", "/loss/backward")
ENTITY_PATHS = tuple(SERIES) + RELAY_SERIES
BILATERAL_SERIES = {  # the same form as SERIES; logged when the columns are there (master.kind = "device")
    "/positions/x_device": ("master", "x_device", MM),
    "/force/f_rendered": ("master", "f_rendered", 1.0),
    "/force/f_estimate": ("slave", "f_estimate", 1.0),
    "/stiffness/estimate": ("slave", "k_estimate", 1.0),
    "/stiffness/upper": ("slave", lambda c: c["k_estimate"] + 2.0 * c["k_std"], 1.0),
    "/stiffness/lower": ("slave", lambda c: c["k_estimate"] - 2.0 * c["k_std"], 1.0),
    "/stiffness/rendered": ("master", "k_rendered", 1.0),
    "/stiffness/true": ("slave", "k_env", 1.0),
    "/wall/estimate": ("slave", "xw_estimate", MM),
    "/wall/upper": ("slave", lambda c: c["xw_estimate"] + 2.0 * c["xw_std"], MM),
    "/wall/lower": ("slave", lambda c: c["xw_estimate"] - 2.0 * c["xw_std"], MM),
    "/wall/rendered": ("master", lambda c: np.where(np.isfinite(c["xw_rendered"]), c["xw_rendered"], np.nan), MM),
    "/wall/true": ("slave", "x_wall", MM),
}
BILATERAL_PATHS = tuple(BILATERAL_SERIES)
SERIES_ALL = {**SERIES, **BILATERAL_SERIES}

VIEWS = (  # origin, title
    ("/positions", "positions (mm)"),
    ("/errors", "errors (µm): model-following x_virtual - x_slave, tracking x_slave - x_master_delayed"),
    ("/control", "current (A): command in force, SMC term"),
    ("/force", "force (N): DOB estimate, contact force"),
    ("/delays", "delays (ms): in force at slave/master, held by the relay"),
    ("/loss", "relay loss since start (%)"),
    ("/timing", "loop lateness (µs)"),
)
BILATERAL_VIEWS = (
    ("/stiffness", "bilateral: wall stiffness (N/m), slave's estimate +- 2 std, rendered on the master, true"),
    ("/wall", "bilateral: wall position (mm), slave's estimate +- 2 std, rendered on the master, true"),
)


def blueprint():
    import rerun.blueprint as rrb

    v = {origin: rrb.TimeSeriesView(origin=origin, name=name) for origin, name in VIEWS + BILATERAL_VIEWS}
    return rrb.Blueprint(
        rrb.Vertical(
            v["/positions"],
            v["/errors"],
            rrb.Horizontal(v["/control"], v["/force"]),
            rrb.Horizontal(v["/stiffness"], v["/wall"]),
            rrb.Horizontal(v["/delays"], v["/loss"]),
            v["/timing"],
            row_shares=[3, 3, 2, 2, 2, 2],
        ),
        collapse_panels=True,
    )


class ClockMap:
    """Maps the relay's CLOCK_MONOTONIC instants to run time (see the module docstring)."""

    def __init__(self):
        self.t0_recv = math.inf  # receiver instant of tick 0 (upper bound, tightened by each batch)
        self.relay_offset = math.inf  # receiver clock - relay clock (upper bound)

    def see_ticks(self, t_recv: float, time_s: np.ndarray) -> None:
        if time_s.size == 0:
            return
        period = float(time_s[1] - time_s[0]) if time_s.size > 1 else 0.0
        self.t0_recv = min(self.t0_recv, t_recv - (float(time_s[-1]) + period))

    def see_relay(self, t_recv: float, cols: dict) -> None:
        held = cols["held_delay_s"]
        ok = np.flatnonzero(np.isfinite(held))
        if ok.size:
            i = ok[-1]
            self.relay_offset = min(self.relay_offset, t_recv - float(cols["arrival_s"][i] + held[i]))

    @property
    def ready(self) -> bool:
        return math.isfinite(self.t0_recv) and math.isfinite(self.relay_offset)

    def run_time(self, arrival_s: np.ndarray) -> np.ndarray:
        return arrival_s + self.relay_offset - self.t0_recv


def _concat(batches) -> dict:
    names = set(batches[0].columns)
    for b in batches[1:]:
        names &= set(b.columns)
    return {n: np.concatenate([b.columns[n] for b in batches]) for n in names}


class RerunFeeder:
    """Consumer of :class:`TelemetryTap`: logs each wake-up's rows with ``send_columns``."""

    def __init__(self, rec):
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.clock = ClockMap()
        self._relay_pending: list = []
        self._relay_first_t = None
        self.lost = [0, 0]
        self.packets = [0, 0]
        self.logged_rows = {"master": 0, "slave": 0, "netem": 0}
        for path in ENTITY_PATHS + BILATERAL_PATHS:
            rr.log(path, rr.SeriesLines(names=path.rsplit("/", 1)[-1]), static=True, recording=rec)

    def _send(self, path: str, index, values: np.ndarray) -> None:
        rr = self.rr
        rr.send_columns(path, indexes=index, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
                        recording=self.rec)

    def consume(self, items) -> None:
        rr = self.rr
        by_role: dict[str, list] = {}
        for t, b in items:
            if b.rows == 0:
                continue
            by_role.setdefault(b.role, []).append(b)
            if b.role in ("master", "slave") and "time_s" in b.columns:
                self.clock.see_ticks(t, b.columns["time_s"])
            elif b.role == "netem" and "held_delay_s" in b.columns and "arrival_s" in b.columns:
                self.clock.see_relay(t, b.columns)
                if self._relay_first_t is None:
                    self._relay_first_t = t
        for role in ("master", "slave"):
            if role not in by_role:
                continue
            c = _concat(by_role[role])
            if "time_s" not in c or "tick" not in c:
                continue
            index = [rr.TimeColumn("time", duration=c["time_s"]), rr.TimeColumn("tick", sequence=c["tick"].astype(np.int64))]
            for path, (r, src, factor) in SERIES_ALL.items():
                if r != role:
                    continue
                try:
                    y = src(c) if callable(src) else c[src]
                except KeyError:
                    continue
                self._send(path, index, y * factor)
            self.logged_rows[role] += c["tick"].size
        if "netem" in by_role:
            self._relay_pending.extend(by_role["netem"])
        if self._relay_pending and (self.clock.ready or (self._relay_first_t is not None
                                                         and time.perf_counter() - self._relay_first_t > 5.0)):
            self._flush_relay()

    def _flush_relay(self) -> None:
        rr = self.rr
        need = ("direction", "arrival_s", "held_delay_s")
        batches = [b for b in self._relay_pending if all(k in b.columns for k in need)]
        self._relay_pending = []
        if not batches:
            return
        c = _concat(batches)
        if self.clock.ready:
            t = self.clock.run_time(c["arrival_s"])
        else:  # no master/slave telemetry: run time from the relay's first packet
            t = c["arrival_s"] - float(np.min(c["arrival_s"]))
        for k, name in ((0, "forward"), (1, "backward")):
            sel = c["direction"] == k
            if not sel.any():
                continue
            held, tk = c["held_delay_s"][sel], t[sel]
            ok = np.isfinite(held)
            if ok.any():
                self._send(f"/delays/relay_{name}", [rr.TimeColumn("time", duration=tk[ok])], held[ok] * MS)
            n = int(sel.sum())
            self.packets[k] += n
            self.lost[k] += int(n - ok.sum())
            self._send(f"/loss/{name}", [rr.TimeColumn("time", duration=tk[-1:])],
                       np.array([100.0 * self.lost[k] / self.packets[k]]))
        self.logged_rows["netem"] += c["arrival_s"].size

    def close(self) -> None:
        if self._relay_pending:
            self._flush_relay()
