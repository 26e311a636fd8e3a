"""The processes' ticks (master/process_tick.py, slave/process_tick.py) back to back without a network: each one's
put is the other's inbox. What a process records and sends: its rows (the loop's columns around the station's), the
skip policy's late tick, the slave's gap, the refusals counted into the row, the arrivals logged, the send stamps."""

from __future__ import annotations


import pytest

from common.codec import Decoder, Limits, send_stamp
from common.params import apply_overrides
from common.scenarios import load_scenario
from common.transport.arrivals import ArrivalLog
from common.transport.inbox import ChannelInbox, KeyedInbox
from common.transport.keys import Keys
from common.transport.telemetry import TelemetryBatcher
from master.process_tick import MasterTick
from master.station import ROW as MASTER_ROW, master_station
from master.supervisor import MasterSupervisor
from slave.process_tick import SlaveTick
from slave.station import ROW as SLAVE_ROW, slave_station
from slave.supervisor import SlaveSupervisor
from zenoh_fakes import FakeSample

LOOP = ("tick", "time_s", "lateness_s", "compute_s", "skipped")


class Ring:
    """A zenoh ring channel's ``try_recv``: what the other side put, oldest first."""

    def __init__(self) -> None:
        self.items: list[FakeSample] = []
        self.sent: list[bytes] = []  # everything ever put

    def put(self, data: bytes) -> None:
        self.items.append(FakeSample(data))
        self.sent.append(data)

    def try_recv(self):
        return self.items.pop(0) if self.items else None


class Loop:
    """What a tick reads of its real-time loop: the clock, tick 0, the period, the last tick's timing."""

    def __init__(self, period_s: float) -> None:
        self.t0_s = 100.0
        self.period_s = period_s
        self.now = 100.0
        self.last_lateness_s = 2e-6
        self.last_compute_s = 3e-5

    def clock(self) -> float:
        return self.now


class Peers:
    value = True


def test_master_and_slave_ticks_back_to_back():
    s = apply_overrides(load_scenario("paper-contact-sine"), ["run.duration_s=1.0", "run.metrics_start_s=0"])
    T = s.run.period_s
    keys = Keys("tick-test")
    to_slave, to_master = Ring(), Ring()
    m_loop, s_loop = Loop(T), Loop(T)
    m_tel = TelemetryBatcher("master", (*LOOP, *MASTER_ROW), None, 50, keep=True)
    s_tel = TelemetryBatcher("slave", (*LOOP, *SLAVE_ROW), None, 50, keep=True)
    m_dec, s_dec = Decoder(Limits(current_a=1000.0)), Decoder(Limits(current_a=s.plant.current_limit_a * (1 + 1e-9)))
    m_arr, s_arr = ArrivalLog(), ArrivalLog()
    master = MasterTick(master_station(s, MasterSupervisor(s, 7), None), m_dec, keys,
                        ChannelInbox(to_master, 512), None, KeyedInbox(64, 8), None, Peers(), m_loop, to_slave.put, None,
                        m_tel, m_arr, 7)
    slave = SlaveTick(slave_station(s, SlaveSupervisor(s, None, 9), None), s_dec, keys, ChannelInbox(to_slave, 512),
                      KeyedInbox(64, 8), Peers(), s_loop, to_master.put, None, s_tel, s_arr, 9)
    late, gap, garbage = 150, 151, 200
    for k in range(300):
        m_loop.now = s_loop.now = 100.0 + k * T + 1e-5
        if k == late:  # the master's tick computed late under the skip policy: stamped with its deadline
            m_loop.now += 0.5 * T
            master.late(k)
        else:
            master.tick(k)
        if k == garbage:
            to_master.put(b"\x81\xa1v\x01")  # a foreign schema version: refused and counted
        if k != gap:  # the slave does not run this tick: its next row counts the gap
            slave.tick(k)
    stamps = [send_stamp(data) for data in to_slave.sent]
    m_rows, s_rows = m_tel.series(), s_tel.series()
    m_tel.close()
    s_tel.close()

    assert len(m_rows["tick"]) == 300 and len(s_rows["tick"]) == 299
    skipped = m_rows["skipped"]
    assert skipped[late] == 1.0 and skipped.sum() == 1.0  # a reference master: 1 on the late tick's row only
    assert s_rows["skipped"][gap] == 1.0 and s_rows["skipped"].sum() == 1.0  # the row after the gap counts it
    assert m_rows["time_s"][late] == pytest.approx(late * T) and m_rows["lateness_s"][0] == 2e-6
    # every command put reached the slave's arrivals, every state the master's but the last (put after the master's
    # last tick; the slave's tick 151 did not run)
    assert len(s_arr) == len(stamps) == 300 and slave.sent == 299 and len(m_arr) == 298
    assert stamps == sorted(stamps)  # a link's entry times never go back
    i_late = [i for i, t in enumerate(stamps) if t == pytest.approx(100.0 + late * T, rel=0, abs=1e-9)]
    assert i_late, "the late tick's command carries its deadline"
    # the refusal is counted once, by reason, and shows in the master's rows from that tick on
    assert m_dec.counts()["dropped"] == {"version": 1}
    rejected = m_rows["rejected"]
    assert rejected[garbage] == 0.0 and rejected[-1] == 1.0
    assert s_rows["rejected"].max() == 0.0 and s_dec.refused == 0
    # the link works both ways: the master commands and plays the slave's states
    assert m_rows["linked"][-1] == 1.0 and m_rows["slave_latch"][-1] >= 0
