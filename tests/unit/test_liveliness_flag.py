"""PeerWatch.flag: the loop's per-tick "all peers alive" is kept by the watch's updates, equal to all_alive."""

from __future__ import annotations

import time

import zenoh

from common.transport.keys import Keys
from common.transport.liveliness import PeerWatch


class Sample:
    def __init__(self, role: str, kind):
        self.key_expr = f"teleop/x/alive/{role}"
        self.kind = kind


def test_flag_follows_every_change_of_its_roles():
    w = PeerWatch(Keys("x"))
    w.on_sample(Sample("master", zenoh.SampleKind.PUT))  # before the flag: its first value sees it
    f = w.flag(("master", "netem"))
    lone = w.flag(("master",))
    assert not f.value and lone.value
    w.on_sample(Sample("netem", zenoh.SampleKind.PUT))
    assert f.value and lone.value
    w.on_sample(Sample("viewer", zenoh.SampleKind.DELETE))  # a role it does not name changes nothing
    assert f.value
    w.on_sample(Sample("netem", zenoh.SampleKind.DELETE))
    assert not f.value and lone.value
    w.on_present(["netem"], asked_at=time.perf_counter())  # the re-check's query finds it back
    assert f.value
    w.on_sample(Sample("master", zenoh.SampleKind.DELETE))
    assert not f.value and not lone.value
    for roles, flag in ((("master", "netem"), f), (("master",), lone)):
        assert flag.value == w.all_alive(roles)
