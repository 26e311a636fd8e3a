"""The operator console's zenoh side: what the page sends reaches the system, what the system does reaches the page.

Out (puts on the experiment's keys, common.transport.keys):

    input    OperatorSample(n, epoch, browser time, target) on P/operator/input (express, real-time, DROP)
    e-stop   an engage on P/estop/engage/<station> (station ``console`` by default), put three times
    arm      a release then an arm on P/estop/release/<station> and P/arm/<station> (refused by the slave
             unless the station is one of its release and arm stations)
    profile  a live change of the relay's delay profile (the ``teleop netem set`` query, netem/control.py)

In (rings of one sample, which zenoh keeps filled with the newest without running any Python per sample: the
server takes and decodes what they hold when it builds a view, at the page's rate; the telemetry batches cost the
console no callback, and no zenoh thread holds the GIL while the server has an input sample to pass on):

    telemetry/master, telemetry/slave   the newest batch; its last row (targets, positions, forces, delays; the
                                        slave as it reaches the master, its mode and latch, from the master's
                                        row: x_slave_played, slave_mode, slave_latch of the state it plays)
    alive/*                             the peers' liveliness tokens (a callback: they change rarely)

The console takes no 1 kHz stream: the master's row already says what the state it uses held, a batch at a time.
"""

from __future__ import annotations

import json
import math
import secrets
import threading
import time

from common.codec import Decoder, encode_latch, encode_operator
from common.messages import LATCH_NAMES, OperatorSample
from common.rest_causes import rest_text
from common.transport.keys import Keys

PEERS = ("master", "slave", "netem")
FRESH_S = 0.5  # telemetry older than this: the view says the role is silent
VIEW_COLUMNS = {
    "master": ("tick", "x_master", "x_model", "x_estimate", "delay_backward", "estop", "slave_mode", "slave_latch",
               "x_slave_played", "x_int", "x_device", "f_rendered", "linked", "target", "input_lost"),
    "slave": ("tick", "x_master_delayed", "x_slave", "x_virtual", "f_env", "delay_forward", "resting", "mode",
              "latch", "x_wall", "rest_cause"),
}
MODE_NAMES = {0: "following", 1: "stopping", 2: "holding", 3: "torque off"}


class ConsoleBridge:
    def __init__(self, experiment: str, zenoh_config, station: str = "console"):
        import zenoh

        self.keys = Keys(experiment)
        self.station = station
        self.epoch = 1 + secrets.randbelow((1 << 53) - 2)
        self._lock = threading.Lock()
        self._latest: dict[str, dict[str, float]] = {"master": {}, "slave": {}}  # decoded, on the server's thread
        self._seen_s: dict[str, float] = {}
        self._alive: set[str] = set()
        self._view_dec = Decoder()  # the server thread's (telemetry)
        self.sent = 0
        self.session = zenoh.open(zenoh_config)
        k = self.keys
        s = self.session
        self._pub_input = s.declare_publisher(k.operator_input, congestion_control=zenoh.CongestionControl.DROP,
                                              priority=zenoh.Priority.REAL_TIME, express=True)
        self._pub_engage = s.declare_publisher(k.latch("engage", station),
                                               congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        self._pub_release = s.declare_publisher(k.latch("release", station),
                                                congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        self._pub_arm = s.declare_publisher(k.latch("arm", station), congestion_control=zenoh.CongestionControl.BLOCK,
                                            express=True)
        self._telemetry = {role: s.declare_subscriber(k.telemetry(role), zenoh.handlers.RingChannel(1))
                           for role in VIEW_COLUMNS}
        self._subs = [*self._telemetry.values(),
                      s.liveliness().declare_subscriber(k.alive_all, self._on_alive, history=True)]

    # ------------------------------------------------------------------ out

    def put_input(self, n: int, browser_time_ms: float, target_m: float) -> None:
        self._pub_input.put(encode_operator(OperatorSample(n, self.epoch, browser_time_ms, target_m)))
        self.sent += 1

    def engage(self) -> None:
        data = encode_latch("engage")
        for _ in range(3):
            self._pub_engage.put(data)

    def arm(self) -> None:
        self._pub_release.put(encode_latch("release"))
        time.sleep(0.05)  # the release first, in its own slave tick
        self._pub_arm.put(encode_latch("arm"))

    def set_profile(self, spec: str, timeout_s: float = 3.0) -> tuple[bool, str]:
        """Both directions to ``spec`` at the relay (its netem/control queryable, as ``teleop netem set``)."""
        payload = json.dumps({"direction": "both", "spec": spec})
        for reply in self.session.get(self.keys.netem_control, payload=payload, timeout=timeout_s):
            if reply.ok is not None:
                applied = json.loads(reply.ok.payload.to_string()).get("applied", [])
                return True, "; ".join(f"{a['direction']}: profile {a['profile']} ({a['spec']})" for a in applied)
            return False, reply.err.payload.to_string()
        return False, "no relay answered"

    # ------------------------------------------------------------------ in (the server thread, per view)

    def _decode_latest(self) -> None:
        """The newest batch of each role, if one came since the last view."""
        for role, ring in self._telemetry.items():
            sample = ring.try_recv()
            if sample is None:
                continue
            b = self._view_dec.telemetry(sample.payload.to_bytes())
            if b is None or b.rows == 0 or b.role != role:
                continue
            self._latest[role] = {c: float(b.columns[c][-1]) for c in VIEW_COLUMNS[role] if c in b.columns}
            self._seen_s[role] = time.monotonic()

    # ------------------------------------------------------------------ in (a zenoh thread)

    def _on_alive(self, sample) -> None:
        import zenoh

        role = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(role)
            else:
                self._alive.discard(role)

    # ------------------------------------------------------------------ the view

    def view(self) -> dict:
        self._decode_latest()
        now = time.monotonic()
        fresh = {r: now - self._seen_s.get(r, -1e9) < FRESH_S for r in ("master", "slave")}
        with self._lock:
            alive = set(self._alive)
        return view_of(dict(self._latest["master"]), dict(self._latest["slave"]), fresh, alive)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        for p in (self._pub_input, self._pub_engage, self._pub_release, self._pub_arm):
            p.undeclare()
        self.session.close()


def view_of(m: dict[str, float], s: dict[str, float], fresh: dict[str, bool], alive: set[str]) -> dict:
    """The page's view from the last rows of the master's (``m``) and the slave's (``s``) telemetry (VIEW_COLUMNS),
    whether each is fresh, and the peers whose liveliness tokens are up: the values drawn (None where unknown)
    and the status line. The slave as it reaches the master, its mode and its latch are those of the state the
    master plays (its row's x_slave_played, slave_mode, slave_latch; -1: none played yet); why it rests is the
    slave's own row's (rest_cause, common/rest_causes.py)."""
    nan = math.nan
    latch, mode = int(m.get("slave_latch", -1.0)), int(m.get("slave_mode", -1.0))
    device = "x_device" in m
    target = m.get("target", m.get("x_int", m.get("x_master", nan)) if device else m.get("x_master", nan))
    v = {
        "target": target,
        "master": m.get("x_device", nan) if device else m.get("x_model", nan),
        "slave_arrived": m.get("x_slave_played", nan) if latch >= 0 else nan,
        "slave": s.get("x_slave", nan),
        "virtual": s.get("x_virtual", nan),
        "wall": s.get("x_wall", nan),
        "force_env": s.get("f_env", nan),
        "force_rendered": m.get("f_rendered", nan),
        "delay_forward": s.get("delay_forward", nan),
        "delay_backward": m.get("delay_backward", nan),
        "model_following_error": s.get("x_virtual", nan) - s.get("x_slave", nan),
        "tracking_error": s.get("x_master_delayed", nan) - s.get("x_slave", nan),
        "input_lost": bool(m.get("input_lost", 0.0)),
    }
    status, ok = [], True
    missing = [r for r in PEERS if r not in alive]
    if missing:
        ok = False
        status.append(f"link: {', '.join(missing)} not seen")
    elif not all(fresh.values()):
        ok = False
        status.append("link: " + ", ".join(r for r, f in fresh.items() if not f) + " silent")
    else:
        status.append("link: fine")
    if latch < 0:
        ok = False
        status.append("slave: no state yet")
    else:
        why = rest_text(int(s.get("rest_cause", 0.0)))  # the slave's own row: why it rests now
        status.append(f"slave: {MODE_NAMES.get(mode, mode)}, {LATCH_NAMES.get(latch, latch)}"
                      + (f" ({why})" if why else ""))
        ok = ok and latch == 0 and mode == 0
    estop = latch in (1, 3) or bool(m.get("estop", 0.0))
    status.append("e-stop: ENGAGED" if estop else "e-stop: released")
    if v["input_lost"]:
        # the master takes no input while it does not command (e-stop, lost link): its filter then counts the
        # input as lost, though the page is there; the target is held either way
        held = estop or m.get("linked", 1.0) == 0.0
        status.append("input: not taken, target held" if held else "input: lost, target stopped")
    return {"values": {k: (None if isinstance(x, float) and not math.isfinite(x) else x) for k, x in v.items()},
            "ok": ok and not estop, "estop": estop, "latch": latch, "mode": mode, "status": "; ".join(status),
            "alive": sorted(alive)}
