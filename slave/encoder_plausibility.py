"""The encoder's plausibility: does the reading move when the force the drive applies changes?

Once per tick the drive is enabled without a fault, with this tick's reading x and the current I applied over
the period before it (held over a gap of n periods). The force is the nominal one, low-passed against the
controller's chatter within a count (a coarse encoder's):

    F[k]  = K_n I[k-1]                                  (the force the drive applied)
    Ff[k] = Ff[k-1] + a (F[k] - Ff[k-1]),  a = 1 - (1 - T / tau)^n    (tau = FORCE_FILTER_S; F held over the gap)

Since the encoder last counted (its reading last changed), the range of Ff:

    R[k] = max Ff - min Ff over the ticks since then
    encoder_stuck   R reached more than dF t_s ago (dF = safety.encoder_stuck_force_n,
                    t_s = safety.encoder_stuck_time_s), with no count since      -> torque off

A force that changes by dF moves any axis free to move: a free one of mass m by a count r within
sqrt(2 m r / dF) (0.3 ms for 0.5 kg, 1 um, 10 N), one resting on an environment of stiffness k by dF / k (a
count of 1 um per 0.2 N on 200 kN/m); Coulomb friction holds it only while the change stays within twice its
force. A reading that does not count through it is not the axis's position: the encoder is stuck, or the axis
is blocked. A gap (the slave not run) goes on with the force the drive held; a drive that dropped the current
reports a fault, and the supervisor then resets the window.

What it cannot catch: a force that changes by less than dF while the reading stands (in a stop or a hold, the
DOB's integral action on a stuck reading would wind the force on slowly: slave/node.py holds the DOB's estimate
once the reading has stood for ``safety.standstill_hold_s``), and a reading that toggles between two counts (a
lost quadrature channel: a drive's own encoder diagnostics catch that).
"""

from __future__ import annotations

from typing import Final

FORCE_FILTER_S: Final = 0.002  # tau: a controller's chatter within a count, at 500 Hz, down to a third (1 kHz)


class EncoderPlausibility:
    __slots__ = ("k_n", "alpha", "band_n", "held_ticks", "_x0", "_ff", "_lo", "_hi", "_age", "_ranges",
                 "_fresh", "peak_n")

    def __init__(self, force_constant_n_per_a: float, period_s: float, band_n: float, held_ticks: int):
        """``force_constant_n_per_a``: the nominal K_n; ``band_n``: dF; ``held_ticks``: t_s in periods (>= 1)."""
        self.k_n = force_constant_n_per_a
        self.alpha = min(1.0, period_s / FORCE_FILTER_S)
        self.band_n = band_n
        self.held_ticks = held_ticks
        self._x0 = 0.0  # the reading counted to
        self._ff = 0.0  # Ff
        self._lo = self._hi = 0.0  # its range since the count
        self._age = 0  # periods since the count
        self._ranges = [0.0] * (held_ticks + 1)  # R at each of the last ages (a ring)
        self._fresh = True  # the next reading starts anew (the first one, or after a reset)
        self.peak_n = 0.0  # the largest R that stood t_s without a count (the margin to dF, for the summary)

    def check(self, x_m: float, current_a: float, periods: int) -> bool:
        """True when the reading is not plausible (``encoder_stuck``); the window then starts anew."""
        f = self.k_n * current_a
        if self._fresh:
            self._fresh = False
            self._ff = f
            self._count(x_m)
            return False
        a = self.alpha if periods == 1 else 1.0 - (1.0 - self.alpha) ** periods  # (a gap: the force held over it)
        ff = self._ff + a * (f - self._ff)
        self._ff = ff
        if x_m != self._x0:
            self._count(x_m)
            return False
        if ff < self._lo:
            self._lo = ff
        elif ff > self._hi:
            self._hi = ff
        r = self._hi - self._lo
        ranges, n = self._ranges, len(self._ranges)
        age = self._age
        for _ in range(periods):  # (a gap: its ticks stood at this range)
            age += 1
            ranges[age % n] = r
        self._age = age
        if age < self.held_ticks:
            return False
        held = ranges[(age - self.held_ticks) % n]
        if held > self.peak_n:
            self.peak_n = held
        if held <= self.band_n:
            return False
        self._fresh = True
        return True

    def _count(self, x_m: float) -> None:
        self._x0 = x_m
        self._lo = self._hi = self._ff
        self._age = 0
        self._ranges[0] = 0.0

    def reset(self) -> None:
        """The drive applies no commanded force (torque off, or a drive fault): the next reading starts anew."""
        self._fresh = True
