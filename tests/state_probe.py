"""A test's view of a running system: the slave's state messages on the demo's hub, and waits on them (readiness,
never a fixed sleep): ``probe.wait(lambda m: m.mode == 2, 5.0, "the slave holding")``."""

from __future__ import annotations

import time


class StateProbe:
    """A zenoh session that watches the slave's state messages (raw/state) on the demo's hub."""

    def __init__(self, run: dict):
        import zenoh

        from common.codec import Decoder
        from common.transport.config import make_config
        from common.transport.keys import Keys

        self.keys = Keys(run["experiment"])
        self.session = zenoh.open(make_config("peer", None, [run["hub"]]))
        self.dec = Decoder()
        self.latest = None
        self.count = 0
        self.sub = self.session.declare_subscriber(self.keys.raw_state, self._on)

    def _on(self, sample) -> None:
        m = self.dec.state(sample.payload.to_bytes())
        if m is not None:
            self.latest = m
            self.count += 1

    def wait(self, cond, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.latest is not None and cond(self.latest):
                return
            time.sleep(0.01)
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}; last state {self.latest}")

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()
