"""Live traces of a run in rerun, fed from the processes' telemetry (``teleop viz``).

:class:`TelemetryTap` opens one zenoh session, subscribes to teleop/<id>/telemetry/{master,slave,netem}
with callbacks that only append ``(CLOCK_MONOTONIC arrival, role, payload bytes)`` to a deque; its
loop thread wakes every ``period_s`` (0.1 s), decodes what arrived (``common.codec.Decoder``:
refusals counted, dropped) and hands the list of ``(t_recv, TelemetryBatch)`` to its consumers
(:class:`RerunFeeder` here, :class:`common.lab.recorder.Recorder`, :class:`common.status.StatusTracker`).
No control loop logs anything: the processes only publish their 50-tick batches.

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
import threading
import time
from collections import deque

import numpy as np

ROLES = ("master", "slave", "netem")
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


# ----------------------------------------------------------------------------- receiving


class TelemetryTap:
    """Subscribes to the telemetry of ``roles``; callbacks only enqueue bytes; a loop thread decodes
    and feeds ``consumers`` (objects with ``consume(items)`` and ``close()``; items = [(t_recv, batch)])."""

    def __init__(self, keys, config, consumers, roles=ROLES, period_s: float = 0.1, role_name: str = "viz"):
        from common.codec import Decoder
        from common.transport.endpoint import Endpoint

        self.consumers = list(consumers)
        self.period_s = period_s
        self.decoder = Decoder()
        self._q: deque = deque()
        self.received = {r: 0 for r in roles}
        self.ticks = {r: 0 for r in roles}
        self.batches = {r: 0 for r in roles}
        self.batch_gaps = {r: 0 for r in roles}
        self._last_n: dict[str, int] = {}
        self.errors: list[str] = []
        self._stop = threading.Event()
        self.ep = Endpoint(role_name, keys, config, watch=False)
        for r in roles:
            self.ep.subscribe_callback(keys.telemetry(r), self._callback(r))
        self._thread = threading.Thread(target=self._loop, name="telemetry-tap", daemon=True)
        self._thread.start()

    def _callback(self, role: str):
        q, clock = self._q, time.perf_counter

        def cb(sample) -> None:  # zenoh's thread: enqueue only
            q.append((clock(), role, sample.payload.to_bytes()))

        return cb

    def _drain(self) -> None:
        q = self._q
        items = []
        while q:
            t, role, data = q.popleft()
            self.received[role] = self.received.get(role, 0) + 1
            b = self.decoder.telemetry(data)
            if b is None:
                continue
            if b.role != role:  # a batch must name the key it came on
                self.decoder.refuse("role_mismatch")
                continue
            last = self._last_n.get(role)
            if last is not None and b.n > last + 1:
                self.batch_gaps[role] += b.n - last - 1
            self._last_n[role] = b.n if last is None else max(last, b.n)
            self.batches[role] += 1
            self.ticks[role] += b.rows
            items.append((t, b))
        if items:
            for c in self.consumers:
                try:
                    c.consume(items)
                except Exception as e:  # a consumer bug must not stop the others
                    if len(self.errors) < 10:
                        self.errors.append(f"{type(c).__name__}: {type(e).__name__}: {e}")

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            self._drain()

    def close(self) -> None:
        """Undeclare the subscribers and close the session, then drain what arrived and close the consumers."""
        self.ep.close()
        self._stop.set()
        self._thread.join(5.0)
        self._drain()
        for c in self.consumers:
            try:
                c.close()
            except Exception as e:
                self.errors.append(f"{type(c).__name__}.close: {type(e).__name__}: {e}")

    def stats(self) -> dict:
        return {"received": dict(self.received), "batches": dict(self.batches), "ticks": dict(self.ticks),
                "batch_gaps": dict(self.batch_gaps), "decode": self.decoder.counts(), "errors": list(self.errors)}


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


# ----------------------------------------------------------------------------- sinks


def viewer_binary() -> str | None:
    """Path of the rerun viewer executable (the rerun-sdk wheel installs ``rerun`` next to python), or None."""
    import shutil
    import sys
    from pathlib import Path

    try:  # the binary itself: venv/bin/rerun is a Python wrapper that runs it as a child
        import rerun_cli

        cand = Path(rerun_cli.__file__).parent / "rerun"
        if cand.is_file():
            return str(cand)
    except ImportError:
        pass
    cand = Path(sys.executable).parent / "rerun"
    if cand.is_file():
        return str(cand)
    return shutil.which("rerun")


def can_spawn_viewer() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) and viewer_binary() is not None


def free_port(host: str = "127.0.0.1") -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class Sinks:
    """Builds the rerun sinks of one recording and owns what it started (a web viewer server)."""

    def __init__(self):
        self.sinks: list = []
        self.procs: list = []
        self.info: dict = {}

    def save(self, path) -> None:
        import rerun as rr
        from pathlib import Path

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.sinks.append(rr.FileSink(str(path)))
        self.info["save"] = str(path)

    def connect(self, url: str) -> None:
        import rerun as rr

        self.sinks.append(rr.GrpcSink(url))
        self.info["connect"] = url

    def spawn(self, bind: str = "127.0.0.1") -> None:
        """A local native viewer (detached: it stays open after the run) fed over gRPC; its gRPC server listens on
        ``bind`` only (127.0.0.1 by default: rr.spawn cannot say so, and the viewer's own default is 0.0.0.0)."""
        import os
        import subprocess

        import rerun as rr

        exe = viewer_binary()
        if exe is None:
            raise RuntimeError("no rerun viewer executable found (pip install rerun-sdk installs one)")
        probe = _probe_host(bind)
        port = free_port(probe)
        p = subprocess.Popen(viewer_argv(exe, port, bind), env={**os.environ, "RERUN_APP_ONLY": "true"},
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
        _wait_port(probe, port, 10.0, p)
        host = probe if ":" not in probe else f"[{probe}]"
        url = f"rerun+http://{host}:{port}/proxy"
        self.sinks.append(rr.GrpcSink(url))
        self.info["spawn"] = url

    def serve_web(self, bind: str = "127.0.0.1", web_port: int = 0, grpc_port: int = 0,
                  memory_limit: str | None = None) -> str:
        """Starts ``rerun --serve-web --bind ADDR`` (the rerun CLI can bind to one address; the SDK's
        ``rr.serve_grpc``/``rr.serve_web_viewer`` cannot and listen on all interfaces) and feeds it."""
        import subprocess

        import rerun as rr

        exe = viewer_binary()
        if exe is None:
            raise RuntimeError("no rerun executable found for --serve-web")
        probe = _probe_host(bind)
        grpc_port = grpc_port or free_port(probe)
        web_port = web_port or free_port(probe)
        limit = ["--server-memory-limit", memory_limit] if memory_limit else []  # the backlog a late viewer replays
        p = subprocess.Popen([exe, "--serve-web", "--bind", bind, "--port", str(grpc_port),
                              "--web-viewer-port", str(web_port), *limit], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        self.procs.append(p)
        host = probe if ":" not in probe else f"[{probe}]"
        _wait_port(probe, grpc_port, 10.0)
        url = f"rerun+http://{host}:{grpc_port}/proxy"
        self.sinks.append(rr.GrpcSink(url))
        from urllib.parse import quote

        view = f"http://{host}:{web_port}/?url={quote(url, safe='')}"
        self.info["serve_web"] = view
        return view

    def close(self) -> None:
        """Stops the servers this process started (each in its own process group, with any children)."""
        import os
        import signal

        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                    p.wait(3.0)
                except Exception:
                    try:
                        os.killpg(p.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    p.wait(2.0)


def viewer_argv(exe: str, port: int, bind: str = "127.0.0.1", headless: bool = False) -> list[str]:
    """The native viewer's command line: its gRPC server on ``bind``:``port`` only."""
    return [exe, "--port", str(port), "--bind", bind, "--memory-limit", "75%", "--server-memory-limit", "1GiB",
            *(["--headless"] if headless else [])]


def _probe_host(bind: str) -> str:
    return "127.0.0.1" if bind in ("0.0.0.0", "::") else bind


def _wait_port(host: str, port: int, timeout: float, proc=None) -> None:
    import socket

    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"the rerun viewer exited ({proc.returncode}) before listening on {host}:{port}")
        try:
            with socket.create_connection((host, port), 0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"rerun web viewer did not listen on {host}:{port} within {timeout} s")


def open_recording(experiment: str, sinks: Sinks):
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION_ID, recording_id=experiment)
    rec.set_sinks(*sinks.sinks, default_blueprint=blueprint())
    return rec


def close_recording(rec, timeout_s: float = 5.0) -> None:
    try:
        rec.flush(timeout_sec=timeout_s)
    except TypeError:
        rec.flush()
    rec.disconnect()


# ----------------------------------------------------------------------------- reading back (tests, tools)


def rrd_ticks(path) -> dict[str, np.ndarray]:
    """Entity path -> sorted unique ``tick`` values (or ``time`` in ns for relay entities) in an .rrd."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    for ch in RrdReader(str(path)).stream().to_chunks():
        if ch.is_static or ch.num_rows == 0:
            continue
        rb = ch.to_record_batch()
        names = rb.schema.names
        col = "tick" if "tick" in names else ("time" if "time" in names else None)
        if col is None:
            continue
        v = rb.column(col).to_numpy(zero_copy_only=False)
        out.setdefault(str(ch.entity_path), []).append(np.asarray(v).astype(np.int64))
    return {k: np.unique(np.concatenate(v)) for k, v in out.items()}
