"""Receiver delay regulator (common.playout) and the simulated delay line (netem.delay_line)."""

import random

from common.params.link import DelayParams
from common.playout import NO_DUE, PlayoutBuffer
from netem.delay_line import DelayLine


def test_bounded_jitter_becomes_constant_delay():
    rng = random.Random(5)
    buf = PlayoutBuffer(window_ticks=5000)
    arrivals = {}
    for seq in range(3000):
        arrivals.setdefault(seq + 80 + rng.randint(0, 40), []).append(seq)
    played = []
    for tick in range(3200):
        for seq in arrivals.get(tick, []):
            buf.push(tick, seq, seq)
        p = buf.pop(tick)
        if p is not None:
            played.append((tick, p))
    late = [(t, s) for t, s in played if t > 1000]
    assert {t - s for t, s in late} == {buf.offset_ticks}
    assert buf.offset_ticks == 120
    assert len(late) == len({s for _, s in late})  # each once


def test_loss_gives_none_and_naive_mode_takes_newest():
    buf = PlayoutBuffer(window_ticks=100)
    assert buf.due_tick(10) == NO_DUE  # no offset yet
    buf.push(10, 0, "a")
    assert buf.pop(10) == "a"
    assert buf.due_tick(11) == 1  # the offset, 10 ticks
    assert buf.pop(11) is None  # seq 1 lost: hold
    naive = PlayoutBuffer(window_ticks=100, enabled=False)
    naive.push(5, 3, "old")
    naive.push(5, 4, "new")
    assert naive.pop(5) == "new"
    assert naive.due_tick(5) == NO_DUE  # disabled: no tick is due
    naive.push(6, 2, "stale")  # older than what was used: dropped
    assert naive.pop(6) is None and naive.late == 1


def test_delay_line_constant_and_fifo():
    line = DelayLine(DelayParams(kind="constant", base_s=0.1))
    line.send(0.0, "p0")
    assert line.deliver(0.099) == []
    assert line.deliver(0.1) == ["p0"]
    jitter = DelayLine(DelayParams(kind="uniform", base_s=0.05, spread_s=0.04, seed=3))
    out = []
    for k in range(2000):
        jitter.send(k * 1e-3, k)
        out += jitter.deliver(k * 1e-3)
    assert out == sorted(out)  # reorder off: never swapped


def test_delay_line_loss_rate():
    line = DelayLine(DelayParams(kind="constant", base_s=0.0, loss=0.1, seed=4))
    for k in range(20000):
        line.send(k * 1e-3, k)
    assert 0.09 < line.dropped / line.sent < 0.11


def test_sender_restart_and_sequence_gap():
    buf = PlayoutBuffer(window_ticks=100)
    for t in range(10, 400):
        buf.push(t, t - 10, t - 10)
        buf.pop(t)
    assert buf.offset_ticks == 10
    # The sender restarts at seq 0: more than a window behind, so the buffer starts over.
    buf.push(400, 0, "restarted")
    assert buf.pop(400) == "restarted" and buf.offset_ticks == 400
    # A jump far ahead is taken without walking every missing number.
    buf.push(401, 10**9, "far")
    assert buf.pop(401 + 10**9) == "far"


def test_quantile_playout_drops_the_tail_instead_of_waiting_for_it():
    rng = random.Random(8)
    arrivals = {}
    for seq in range(6000):
        # 99 % of packets within 80-100 ticks, 1 % far out at 300 ticks (reordered past the others)
        d = 300 if rng.random() < 0.01 else 80 + rng.randint(0, 20)
        arrivals.setdefault(seq + d, []).append(seq)
    results = {}
    for q in (1.0, 0.98):
        buf = PlayoutBuffer(window_ticks=2000, quantile=q)
        for tick in range(6400):
            for seq in arrivals.get(tick, []):
                buf.push(tick, seq, seq)
            buf.pop(tick)
        results[q] = (buf.offset_ticks, buf.late)
    offset, late = results[1.0]
    assert offset == 300 and late <= 5  # grows to the worst packet (after the first few): all 300 late
    offset, late = results[0.98]
    assert 95 <= offset <= 100  # the 98th percentile of the bulk
    assert 40 <= late <= 80  # the ~1 % outliers come too late and are dropped


def test_regulated_delay_grows_at_once_and_releases_slowly():
    buf = PlayoutBuffer(window_ticks=100, release_ticks=50)
    for t in range(20, 300):
        d = 60 if t == 150 else 20  # one packet held up by 40 extra ticks
        buf.push(t, t - d, t)
        buf.pop(t)
        if t == 151:
            assert buf.offset_ticks == 60  # at once
    # The window forgot the burst at t = 250; from there one tick per 50 ticks.
    assert buf.offset_ticks == 59
    for t in range(300, 400):
        buf.push(t, t - 20, t)
        buf.pop(t)
    assert buf.offset_ticks == 57


def test_headroom_keeps_small_extra_lateness_from_moving_the_delay():
    buf = PlayoutBuffer(window_ticks=1000, release_ticks=1000, headroom_ticks=5)
    offsets = []
    for t in range(20, 2000):
        d = 20 + (3 if t % 97 == 0 else 0)  # now and then a packet 3 ticks later than the rest
        buf.push(t, t - d, t)
        buf.pop(t)
        offsets.append(buf.offset_ticks)
    assert set(offsets[100:]) == {25}  # max 20 + headroom 5, never moved by the 3-tick stragglers
    buf.push(2000, 2000 - 40, "very late")  # later than the headroom: grows at once
    buf.pop(2000)
    assert buf.offset_ticks == 45


def test_arrivals_explained_by_a_local_stall_do_not_grow_the_delay():
    """A receiver stalled for 10 ticks drains a burst of late packets: unmeasured, they are played but the
    regulated offset stays where the link put it; measured (the lockstep default) the offset grows by the stall."""
    from common.playout import PlayoutBuffer, StallMask

    def run(mask: bool) -> list:
        buf = PlayoutBuffer(window_ticks=5000, release_ticks=1000)
        stall = StallMask()
        offsets, played = [], []
        for j in range(300):
            live = not (200 <= j < 210)  # ticks 200-209 computed late: nothing drained in them
            measure = stall.measure(j, live) if mask else True
            if live:
                for seq in ([j - 100] if j != 210 else range(100, 111)):  # the backlog arrives at tick 210
                    buf.push(j, seq, seq, measure)
            got = buf.pop(j)
            if got is not None:
                played.append(got)
            offsets.append(buf.offset_ticks)
        return offsets, played

    off_masked, played_masked = run(True)
    off_measured, _ = run(False)
    assert off_masked[150] == 100 and off_masked[-1] == 100  # the stall left the delay alone
    assert max(o for o in off_measured if o is not None) == 110  # counted, the backlog grew it by the stall
    assert played_masked[-1] == 199  # and play went on at the link's delay


def test_stall_mask_covers_the_stall_and_as_long_again_after_it():
    from common.playout import StallMask

    m = StallMask(margin_ticks=2)
    flags = [m.measure(k, live=not (10 <= k < 13)) for k in range(25)]
    assert flags[:10] == [True] * 10
    assert flags[10:13] == [False] * 3  # the stall
    assert flags[13:19] == [False] * 6  # 3 + 2 ticks after it, the first live tick included
    assert all(flags[19:])
    assert m.masked == 9


def test_the_offset_is_the_largest_arrival_offset_within_the_window():
    """O[j] = max of the offsets that arrived in (j - window, j], the newest arrival's when none did (it is never
    given up): steady stretches, a jitter that rises and falls, a pause, arrivals unmeasured but the first."""
    rng = random.Random(11)
    window = 50
    buf = PlayoutBuffer(window_ticks=window)
    seen: list[tuple[int, int, bool]] = []  # (arrival tick, offset, measured)
    checked = 0
    seq = 0
    for tick in range(6000):
        phase = (tick // 400) % 4
        if phase == 2 and tick % 400 > 200:  # a pause: nothing arrives
            continue
        delay = {0: 30, 1: 30 + rng.randint(0, 25), 2: 60 - (tick % 400) // 8, 3: 20 + rng.randint(0, 60)}[phase]
        measure = rng.random() > 0.05 or not seen
        seq = max(seq + 1, tick - delay)
        buf.push(tick, seq, seq, measure)
        if measure:
            seen.append((tick, tick - seq, True))
        buf.pop(tick)
        recent = [o for t, o, _m in seen[-window:] if t > tick - window]
        assert buf.offset_ticks == (max(recent) if recent else seen[-1][1]), tick
        checked += 1
    assert checked > 5000


def test_the_offset_under_a_jitter_drawn_packet_by_packet():
    """The windowed maximum as above with every packet's delay drawn anew (the paper's variable delay: the running
    maximum's candidates join and leave nearly every packet), after pauses longer than the window, unmeasured arrivals."""
    rng = random.Random(29)
    window = 60
    buf = PlayoutBuffer(window_ticks=window)
    arrivals: dict[int, list[int]] = {}
    for seq in range(20000):
        if seq % 2000 < 1700:  # then a pause of 300 ticks
            arrivals.setdefault(seq + rng.randint(10, 50), []).append(seq)
    seen: list[tuple[int, int]] = []  # (arrival tick, offset) of the measured arrivals
    checked = 0
    for tick in range(20100):
        for seq in arrivals.get(tick, []):
            measure = rng.random() > 0.05 or not seen
            buf.push(tick, seq, seq, measure)
            if measure:
                seen.append((tick, tick - seq))
        if not seen:
            continue
        buf.pop(tick)
        if not 60 <= tick % 2000 < 1700 or tick > 19700:  # the pauses and a window after each: pop leaves the
            continue  # offset as it is while nothing waits
        recent = [o for t, o in seen[-2 * window:] if t > tick - window]
        assert buf.offset_ticks == max(recent), tick
        checked += 1
    assert checked > 16000


def test_the_packet_played_is_the_newest_due_of_those_waiting():
    """pop(j) plays the newest waiting packet with last played < seq <= j - O and counts the others due as
    superseded; a packet not newer than the last played is late, the same number again replaces the waiting one,
    one beyond max_pending is refused: checked against a dict of the waiting packets, through jittered (reordered)
    arrivals, losses, duplicates, pauses longer than the window, early numbers and a restarted sender."""
    rng = random.Random(23)
    window = 40
    buf = PlayoutBuffer(window_ticks=window, release_ticks=5, max_pending=14)
    waiting: dict[int, tuple[int, int]] = {}  # seq -> packet
    last = -(1 << 62)
    late = superseded = overflow = played = 0
    shift = 0  # the sender's numbers: tick - shift (a restart changes it)
    for tick in range(20000):
        if tick % 1000 > 700:  # a pause of 300 ticks: nothing arrives (a gap no small int spans)
            continue
        if rng.random() < 0.0005:
            shift = tick - rng.randint(0, 20)  # the sender restarts its numbers
        arrivals = [(tick - shift - rng.randint(5, 25), True) for _ in range(rng.choice((0, 1, 1, 1, 2)))]
        if rng.random() < 0.05:
            arrivals.append((tick - shift + rng.randint(0, 10), True))  # early
        if rng.random() < 0.1 and arrivals:
            arrivals.append(arrivals[0])  # the same number twice
        if rng.random() < 0.1:  # long after its time (mostly late; not measured, so that the offset stays)
            arrivals.append((tick - shift - rng.randint(25, 45), False))
        for s, measure in arrivals:
            packet = (s, tick)
            if s < last - window:  # a restart: the buffer starts over
                waiting.clear()
                last = -(1 << 62)
            buf.push(tick, s, packet, measure)
            if s <= last:
                late += 1
            elif s in waiting:
                waiting[s] = packet
            elif len(waiting) >= 14:
                overflow += 1
            else:
                waiting[s] = packet
        got = buf.pop(tick)
        due = [s for s in waiting if s <= tick - buf.offset_ticks] if buf.offset_ticks is not None else []
        if due:
            newest = max(due)
            assert got == waiting[newest], tick
            superseded += len(due) - 1
            for s in due:
                del waiting[s]
            last = newest
            played += 1
        else:
            assert got is None, tick
        assert (buf.late, buf.superseded, buf.overflow) == (late, superseded, overflow), tick
    assert played > 5000 and late > 1000 and superseded > 100 and overflow > 10


def test_a_backlog_delivered_at_once_does_not_raise_the_played_delay():
    """A relay not run for 2 s (the slave runs on time): the commands sent meanwhile arrive 100 ms after it runs
    again, 200 a tick over 10 ticks (the relay's republishing loop), with the stream after them on time. A tick
    with more than BURST_PACKETS arrivals whose oldest waited longer than the delay played by more than the command
    watchdog is not measured (common/playout.py is_backlog), so the slave plays at the link's 100 ms again once it
    resumes, not at the 2.1 s of the backlog's oldest (which the slow release would keep for
    half an hour)."""
    from common.messages import Command, CommandMessage
    from conftest import scenario
    from slave.supervisor import SlaveSupervisor

    s = scenario("paper-contact-sine")
    x0 = s.plant.initial_position_m
    sup = SlaveSupervisor(s)
    D = 100

    def cmd(n):
        return CommandMessage(n, 7, n * 1e-3, Command(n, n * 1e-3, 0.0, x0, 0.0, x0, 0.0))

    for k in range(4500):
        if k < 1000 + D:
            seqs = [k - D] if k >= D else []
        elif k < 3000 + D:
            seqs = []  # the relay stopped at 1000 (the last it sent arrives at 1100), runs again at 3000
        elif k < 3011 + D:  # what queued in it, departed at once 100 ms after it ran again, 200 a tick
            j = k - 3000 - D
            seqs = list(range(1000 + 200 * j, min(3001, 1200 + 200 * j))) + ([k - D] if k - D > 3000 else [])
        else:
            seqs = [k - D]
        for n in seqs:
            sup.command(cmd(n))
        sup.update(k, x0, None, True)
    assert sup.node.playout.offset_ticks is not None and sup.node.playout.offset_ticks <= D + 1, \
        sup.node.playout.offset_ticks
    assert sup.node.command_seq >= 4500 - D - 2 and not sup.resting
