"""Reference trajectories x_r(t), v_r(t) for the master (the operator's stand-in).

    sines:    x = x0 + sum_i A_i sin(2 pi f_i t + phi_i)
    triangle: low -> high in P/2, back in P/2 (velocity +-2 (high - low) / P)
    step:     x = x_i for t < t_s, x_f after (v = 0)
    chirp:    x = x0 + A sin(phi(t)), phi = 2 pi (f0 t + (f1 - f0) t^2 / (2 D)), frequency held at f1 after D
    csv:      piecewise-linear through (time_s, position_m) rows, held at the ends

aligned:  AlignedStart(r) starts r at the measured position x0 at t0 and blends into it (common/params/start.py):
          x = r(t) + g (1 - s(u)), v = r'(t) - g s'(u) / T_b, u = (t - t0) / T_b, g = x0 - r(t0),
          s(u) = 10 u^3 - 15 u^4 + 6 u^5, T_b = max(15/8 |g| / v_b, sqrt(10/sqrt(3) |g| / a_b)); r(t) from t0 + T_b

approach: ExploratoryApproach(r) (``[operator] approach``, the hand's intention on a master device), an exploratory
          approach before the task: from x0 to x_a along the blend above (same v_b, a_b), then on at v_a,
          x = x_a + v_a (t - t0 - T_b), until release(t_f) (the hand felt the wall, master/operator.py), back to x_a
          along a blend of x_f - x_a, then into r along x = x_a + s(u) (r(t) - x_a) over T_j, the blend time of
          x_a - r(t_j) (a blend of the two trajectories: it never passes beyond either), and r itself from
          t_j + T_j. An operator who approaches an unknown wall at v_a from 1 mm short of it.

The master's feed-forward uses (v_r(t + T) - v_r(t)) / T: the constant acceleration that carries the
nominal model from v_r(t) to v_r(t + T) over one hold period, exact at the triangle's corners too.
"""

from __future__ import annotations

import bisect
import csv
import math
from pathlib import Path
from typing import Final

from common.params.motion import ReferenceParams
from common.params.schema import ScenarioError
from common.params.start import StartParams


class Reference:
    """x_r(t) and v_r(t) of one trajectory (a base, so that the compiled build calls them natively)."""

    def position(self, t: float) -> float:
        raise NotImplementedError

    def velocity(self, t: float) -> float:
        raise NotImplementedError

    def align(self, t: float, position_m: float) -> None:
        """Start at ``position_m`` at time t (the measured position); only AlignedStart blends, others ignore it."""
        return None


class Sine:
    """One component a sin(w t + phi) of :class:`Sines` (its three numbers in one object: read unboxed)."""

    __slots__ = ("amplitude_m", "omega_rad_s", "phase_rad")

    def __init__(self, amplitude_m: float, omega_rad_s: float, phase_rad: float):
        self.amplitude_m = amplitude_m
        self.omega_rad_s = omega_rad_s
        self.phase_rad = phase_rad


class Sines(Reference):
    """The sum of sines. ``velocity`` keeps its last instant and value: the master asks for v_r(t + T) at one
    tick and for v_r(t) at the next, the same instant whenever k T + T and (k + 1) T round alike, and then the
    value is the one computed (to the bit), without its cosines."""

    def __init__(self, p: ReferenceParams):
        self.x0 = p.offset_m
        self.components: list[Sine] = [Sine(float(p.amplitudes_m[i]), 2.0 * math.pi * p.frequencies_hz[i],
                                            float(p.phases_rad[i])) for i in range(len(p.amplitudes_m))]
        self._velocity_t = math.nan  # the instant of the last velocity (NaN, equal to no instant: none yet)
        self._velocity = 0.0

    def position(self, t: float) -> float:
        x = self.x0
        for c in self.components:
            x += c.amplitude_m * math.sin(c.omega_rad_s * t + c.phase_rad)
        return x

    def velocity(self, t: float) -> float:
        if t == self._velocity_t:
            return self._velocity
        v = 0.0
        for c in self.components:
            a, w = c.amplitude_m, c.omega_rad_s
            v += a * w * math.cos(w * t + c.phase_rad)
        self._velocity_t = t
        self._velocity = v
        return v


class Triangle(Reference):
    def __init__(self, p: ReferenceParams):
        self.low, self.high, self.period = p.low_m, p.high_m, p.period_s
        self.speed = 2.0 * (p.high_m - p.low_m) / p.period_s

    def position(self, t: float) -> float:
        ph = t % self.period
        half = 0.5 * self.period
        return self.low + self.speed * (ph if ph < half else self.period - ph)

    def velocity(self, t: float) -> float:
        return self.speed if (t % self.period) < 0.5 * self.period else -self.speed


class Step(Reference):
    def __init__(self, p: ReferenceParams):
        self.xi, self.xf, self.ts = p.initial_m, p.final_m, p.step_time_s

    def position(self, t: float) -> float:
        return self.xf if t >= self.ts else self.xi

    def velocity(self, t: float) -> float:
        return 0.0


class Chirp(Reference):
    def __init__(self, p: ReferenceParams):
        self.x0, self.a, self.f0, self.f1, self.d = p.offset_m, p.amplitude_m, p.f0_hz, p.f1_hz, p.chirp_duration_s

    def _phase_rate(self, t: float) -> tuple[float, float]:
        if t <= self.d:
            phase = 2.0 * math.pi * (self.f0 * t + (self.f1 - self.f0) * t * t / (2.0 * self.d))
            rate = 2.0 * math.pi * (self.f0 + (self.f1 - self.f0) * t / self.d)
        else:
            phase = 2.0 * math.pi * (self.f0 * self.d + (self.f1 - self.f0) * self.d / 2.0 + self.f1 * (t - self.d))
            rate = 2.0 * math.pi * self.f1
        return phase, rate

    def position(self, t: float) -> float:
        return self.x0 + self.a * math.sin(self._phase_rate(t)[0])

    def velocity(self, t: float) -> float:
        phase, rate = self._phase_rate(t)
        return self.a * rate * math.cos(phase)


class CsvTrace(Reference):
    def __init__(self, p: ReferenceParams):
        path = Path(p.csv_path)
        try:
            with path.open(newline="") as fh:
                rows = list(csv.DictReader(fh))
        except OSError as e:
            raise ScenarioError(f"reference.csv_path: cannot read {path}: {e.strerror}") from None
        try:
            pts = sorted((float(r["time_s"]), float(r["position_m"])) for r in rows)
        except (KeyError, TypeError, ValueError):
            raise ScenarioError(f"reference.csv_path: {path} needs numeric columns time_s, position_m") from None
        if len(pts) < 2:
            raise ScenarioError(f"reference.csv_path: {path} needs at least two rows")
        self.t = [a for a, _ in pts]
        self.x = [b for _, b in pts]

    def _segment(self, t: float) -> int:
        return min(max(bisect.bisect_right(self.t, t) - 1, 0), len(self.t) - 2)

    def position(self, t: float) -> float:
        if t <= self.t[0]:
            return self.x[0]
        if t >= self.t[-1]:
            return self.x[-1]
        i = self._segment(t)
        t0, t1 = self.t[i], self.t[i + 1]
        return self.x[i] + (self.x[i + 1] - self.x[i]) * (t - t0) / (t1 - t0) if t1 > t0 else self.x[i + 1]

    def velocity(self, t: float) -> float:
        if t < self.t[0] or t >= self.t[-1]:
            return 0.0
        i = self._segment(t)
        dt = self.t[i + 1] - self.t[i]
        return (self.x[i + 1] - self.x[i]) / dt if dt > 0 else 0.0


S1_PEAK: Final = 15.0 / 8.0  # max of s'(u) for the quintic s(u) = 10 u^3 - 15 u^4 + 6 u^5, at u = 1/2
S2_PEAK: Final = 10.0 / math.sqrt(3.0)  # max of |s''(u)|, at u = (3 -+ sqrt 3) / 6


def blend_duration_s(gap_m: float, speed_m_per_s: float, acceleration_m_per_s2: float) -> float:
    """T_b: the shortest blend of a gap g whose offset moves at most at v_b and accelerates at most at a_b."""
    g = abs(gap_m)
    return max(S1_PEAK * g / speed_m_per_s, math.sqrt(S2_PEAK * g / acceleration_m_per_s2))


class AlignedStart(Reference):
    """The intended trajectory ``intended`` started at a measured position (the module docstring).

    ``align(t0, x0)`` (re)starts the blend; before the first align it is ``intended`` itself."""

    def __init__(self, intended: Reference, speed_m_per_s: float, acceleration_m_per_s2: float):
        self.intended = intended
        self.speed_m_per_s = speed_m_per_s
        self.acceleration_m_per_s2 = acceleration_m_per_s2
        self.t0 = 0.0
        self.gap_m = 0.0
        self.blend_s = 0.0
        self.end_s = -math.inf  # t0 + T_b: the intended trajectory itself from here on

    def align(self, t: float, position_m: float) -> None:
        g = position_m - self.intended.position(t)
        self.t0 = t
        self.gap_m = g
        self.blend_s = blend_duration_s(g, self.speed_m_per_s, self.acceleration_m_per_s2)
        self.end_s = t + self.blend_s if g != 0.0 else -math.inf

    def position(self, t: float) -> float:
        x = self.intended.position(t)
        if t >= self.end_s:
            return x
        u = max(0.0, (t - self.t0) / self.blend_s)
        return x + self.gap_m * (1.0 - u * u * u * (10.0 + u * (-15.0 + 6.0 * u)))

    def velocity(self, t: float) -> float:
        v = self.intended.velocity(t)
        if t >= self.end_s or t < self.t0:
            return v
        u = (t - self.t0) / self.blend_s
        w = 1.0 - u
        return v - self.gap_m * 30.0 * u * u * w * w / self.blend_s


def _s(u: float) -> float:
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def _ds(u: float) -> float:
    w = 1.0 - u
    return 30.0 * u * u * w * w


class ExploratoryApproach(Reference):
    """An exploratory approach before the task (the module docstring's ``approach``): to ``from_m`` along a blend,
    on at ``speed_m_per_s`` until :meth:`release` (the operator felt a wall), back to ``from_m`` along a blend,
    and into ``inner`` along a blend of the two trajectories; ``inner`` itself from there on."""

    def __init__(self, inner: Reference, from_m: float, speed_m_per_s: float, blend_speed_m_per_s: float,
                 blend_acceleration_m_per_s2: float):
        self.inner = inner
        self.from_m = from_m
        self.speed_m_per_s = speed_m_per_s
        self.blend_speed_m_per_s = blend_speed_m_per_s
        self.blend_acceleration_m_per_s2 = blend_acceleration_m_per_s2
        self.t0 = 0.0
        self.x0 = from_m
        self.blend_s = 0.0
        self.exploring = True
        self.released_s = math.nan
        self.released_m = math.nan
        self.retract_s = 0.0
        self.join_from_s = math.inf
        self.join_s = 0.0
        self.felt = False
        self.align(0.0, from_m)

    def _blend_s(self, gap_m: float) -> float:
        return blend_duration_s(gap_m, self.blend_speed_m_per_s, self.blend_acceleration_m_per_s2)

    def align(self, t: float, position_m: float) -> None:
        self.t0 = t
        self.x0 = position_m
        self.blend_s = self._blend_s(self.from_m - position_m)
        self.exploring = True
        self.released_s = math.nan  # the instant the wall was felt
        self.released_m = math.nan  # and where the intention was then
        self.retract_s = 0.0  # back to from_m over this long
        self.join_from_s = math.inf  # then into inner from here
        self.join_s = 0.0  # over this long
        self.felt = False  # released on the wall felt (else: explored as far as it goes)

    def release(self, t: float, felt: bool = True) -> None:
        """The approach ends at t (``felt``: the operator felt the wall; else it went as far as it explores):
        back to from_m, then the task."""
        if self.exploring:
            self.released_m = self.position(t)
            self.exploring = False
            self.felt = felt
            self.released_s = t
            self.retract_s = self._blend_s(self.released_m - self.from_m)
            self.join_from_s = t + self.retract_s
            self.join_s = self._blend_s(self.from_m - self.inner.position(self.join_from_s))

    def phase(self) -> dict:
        """The approach as the run's outputs report it: when it began (the align), whether and how it ended
        (``ended_by`` "wall felt" or "depth explored", None while exploring), the intention then, and when the
        intention is the task's alone (the end of the blend into ``inner``; None while exploring)."""
        ended = not self.exploring
        return {"start_s": self.t0, "ended_by": ("wall felt" if self.felt else "depth explored") if ended else None,
                "ended_s": self.released_s if ended else None, "ended_at_m": self.released_m if ended else None,
                "task_from_s": self.join_from_s + self.join_s if ended else None}

    def _state(self, t: float) -> tuple[float, float]:
        if self.exploring:
            d = t - self.t0
            if d >= self.blend_s:
                return self.from_m + self.speed_m_per_s * (d - self.blend_s), self.speed_m_per_s
            if d <= 0.0:
                return self.x0, 0.0
            u = d / self.blend_s
            g = self.from_m - self.x0
            return self.x0 + g * _s(u), g * _ds(u) / self.blend_s
        if t < self.join_from_s:
            u = (t - self.released_s) / self.retract_s if self.retract_s > 0.0 else 1.0
            g = self.from_m - self.released_m
            return self.released_m + g * _s(u), g * _ds(u) / self.retract_s if self.retract_s > 0.0 else 0.0
        r, v = self.inner.position(t), self.inner.velocity(t)
        u = (t - self.join_from_s) / self.join_s if self.join_s > 0.0 else 1.0
        if u >= 1.0:
            return r, v
        return self.from_m + _s(u) * (r - self.from_m), _s(u) * v + (r - self.from_m) * _ds(u) / self.join_s

    def position(self, t: float) -> float:
        return self._state(t)[0]

    def velocity(self, t: float) -> float:
        return self._state(t)[1]


def make_reference(p: ReferenceParams) -> Reference:
    return {"sines": Sines, "triangle": Triangle, "step": Step, "chirp": Chirp, "csv": CsvTrace}[p.kind](p)


def make_aligned(p: ReferenceParams, start: StartParams) -> Reference:
    """The [reference] generator, wrapped in AlignedStart when ``start.aligned`` (its align() a no-op otherwise)."""
    r = make_reference(p)
    if not start.aligned:
        return r
    return AlignedStart(r, start.blend_speed_m_per_s, start.blend_acceleration_m_per_s2)
