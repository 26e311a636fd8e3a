"""teleop record: write every tick of every process to Parquet, from the telemetry (see common/lab/recorder.py).

Subscribes to teleop/<id>/telemetry/{master,slave,netem} (callbacks only enqueue bytes; a loop
thread decodes every 0.1 s) and writes DIR/segments/<role>-NNNNN.parquet, one complete file per
role and --segment-s (1 s) of rows, so a SIGKILL loses at most about the last second. On
SIGINT/SIGTERM or after --duration it writes the last segments, undeclares its subscribers, closes
the zenoh session and writes DIR/series.parquet (slave rows joined with the master's on tick) for
``teleop report DIR``. ``teleop record --merge DIR`` writes series.parquet from the segments of a
killed recording. The resolved scenario (--scenario/--set: the telemetry does not carry it; without
--scenario it is unknown, and reports say so), experiment id, host name, start time and package versions
are in every file's schema metadata. Once a second it asks the relay's teleop/<id>/netem/status (a
query any authenticated identity may make) for its profiles, so that live switches (``teleop netem
set``) are in recording.json and series.parquet with their instants on the slave's time axis.

--out may hold ``{experiment}`` and ``{start}`` (UTC, YYYYmmddTHHMMSSZ), e.g. ``--out
'/runs/{experiment}-{start}'``: one new directory per run. --keep-s S keeps only the segments of the
last S seconds (a recording that runs for ever stays bounded; series.parquet then holds those).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from common.transport.args import add_zenoh_arguments

HELP = "record every tick of master, slave and relay to crash-safe Parquet segments (and series.parquet)"
EXAMPLE = "teleop record --experiment lab1 --mode client --connect tcp/127.0.0.1:7447 --scenario paper-contact-sine --out runs/lab1-rec"


def configure(p: argparse.ArgumentParser) -> None:
    from common.scenario_args import add_scenario_arguments

    add_zenoh_arguments(p)
    p.add_argument("--out", type=Path, metavar="DIR", help="recording directory (required unless --merge)")
    p.add_argument("--merge", type=Path, metavar="DIR",
                   help="do not record: write DIR/series.parquet from DIR's segments (e.g. after a SIGKILL) and exit")
    add_scenario_arguments(p, positional=False)
    for a in p._actions:  # the scenario is optional: None = not stored
        if a.dest == "scenario":
            a.default = None
            a.help = "the run's scenario (built-in name or TOML file; --set applies) to store in the metadata"
    p.add_argument("--segment-s", type=float, default=1.0, metavar="S", help="one segment file per role per S seconds (default 1)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after this long (default: until SIGINT/SIGTERM)")
    p.add_argument("--keep-s", type=float, metavar="S",
                   help="keep only the segments of the last S seconds (rotation, for a recording that runs for ever)")
    p.add_argument("--status", action="store_true", help="a live status line on stderr (default: when stderr is a terminal)")
    p.add_argument("--quiet", action="store_true", help="no summary on stderr at exit")


def run(args: argparse.Namespace) -> int:
    from common.lab import recorder
    from common.status import StatusLine, StatusTracker
    from common.transport.args import config_from_args
    from common.transport.endpoint import StopFlag
    from common.transport.keys import Keys
    from common.transport.outputs import write_json
    from common.lab.telemetry_tap import TelemetryTap

    if args.merge is not None:
        path = recorder.merge_recording(args.merge)
        if path is None:
            print(f"teleop record: {args.merge}: no slave segments", file=sys.stderr)
            return 1
        print(path)
        return 0
    if args.out is None:
        print("teleop record: --out DIR is required", file=sys.stderr)
        return 2
    if args.keep_s is not None and args.keep_s <= 0:
        print("teleop record: --keep-s must be > 0", file=sys.stderr)
        return 2
    args.out = out_dir(args.out, args.experiment, time.time())
    scen = None
    if args.scenario is not None:
        from common.scenario_args import scenario_from_args

        scen = scenario_from_args(args).to_dict()
    stop = StopFlag().install()
    rec = recorder.Recorder(args.out, recorder.run_metadata(args.experiment, scen), args.segment_s,
                            keep_s=args.keep_s)
    tracker = StatusTracker()
    line = StatusLine(enabled=True if args.status else None)
    tap = TelemetryTap(Keys(args.experiment), config_from_args(args), [rec, tracker], role_name="recorder")
    print(f"teleop record: experiment {args.experiment} -> {args.out}", file=sys.stderr, flush=True)
    poller = RelayStatusPoller(tap.ep.session, args.experiment, rec)
    try:
        t_end = time.monotonic() + args.duration if args.duration else float("inf")
        while not stop() and time.monotonic() < t_end:
            time.sleep(0.05)
            line.update(tracker)
    finally:
        poller.stop()
        tap.close()  # closes the session, drains, then Recorder.close(): last segments + series.parquet
        line.close()
    stats = tap.stats()
    doc = json.loads((args.out / "recording.json").read_text())
    doc["stats"] = stats
    write_json(args.out / "recording.json", doc)
    if not args.quiet:
        print(json.dumps({"record": {"rows_written": rec.rows_written, "segments": rec.segments,
                                     "ticks": stats["ticks"], "batch_gaps": stats["batch_gaps"],
                                     "errors": stats["errors"], "stopped_by_signal": stop.set}}), file=sys.stderr)
    return 0 if not stats["errors"] else 1


def out_dir(template: Path, experiment: str, now: float) -> Path:
    """--out with ``{experiment}`` and ``{start}`` (UTC YYYYmmddTHHMMSSZ) filled in."""
    text = str(template)
    if "{" not in text:
        return Path(text)
    start = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(now))
    try:
        return Path(text.format(experiment=experiment, start=start))
    except (KeyError, IndexError, ValueError):
        raise SystemExit(f"teleop record: --out {text!r}: only {{experiment}} and {{start}} can be filled in") from None


class RelayStatusPoller:
    """Asks teleop/<id>/netem/status once a second on its own thread and hands each reply to the recorder
    (the profile switches); a relay that does not answer is simply asked again."""

    def __init__(self, session, experiment: str, rec, period_s: float = 1.0):
        import threading

        from common.transport.keys import Keys

        self.session, self.key, self.rec, self.period_s = session, Keys(experiment).netem_status, rec, period_s
        self._stop = threading.Event()
        self.replies = 0
        self._thread = threading.Thread(target=self._loop, name="relay-status", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                for reply in self.session.get(self.key, timeout=0.8):
                    if reply.ok is not None:
                        self.rec.note_relay_status(json.loads(reply.ok.payload.to_string()))
                        self.replies += 1
            except Exception:  # session closing, a bad reply: ask again later
                pass
            self._stop.wait(self.period_s)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(3.0)
