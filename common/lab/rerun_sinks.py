"""Where a rerun recording goes (``teleop viz``): an .rrd file, a viewer at a gRPC URL, a native viewer spawned on
this host, a web viewer served on one address; and reading an .rrd back (tests, tools).

The viewers this process starts listen on ``bind`` only (127.0.0.1 by default): the rerun CLI is started with
``--bind`` because the SDK's own servers listen on every interface.
"""

from __future__ import annotations

import time

import numpy as np

from common.lab.viz import APPLICATION_ID, blueprint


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
