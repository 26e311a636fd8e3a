"""Reference trajectories x_r(t), v_r(t) for the master (the operator's stand-in).

    sines:    x = x0 + sum_i A_i sin(2 pi f_i t + phi_i)
    triangle: low -> high in P/2, back in P/2 (velocity +-2 (high - low) / P)
    step:     x = x_i for t < t_s, x_f after (v = 0)
    chirp:    x = x0 + A sin(phi(t)), phi = 2 pi (f0 t + (f1 - f0) t^2 / (2 D)), frequency held at f1 after D
    csv:      piecewise-linear through (time_s, position_m) rows, held at the ends

The master's feed-forward uses (v_r(t + T) - v_r(t)) / T: the constant acceleration that carries the
nominal model from v_r(t) to v_r(t + T) over one hold period, exact at the triangle's corners too.
"""

from __future__ import annotations

import bisect
import csv
import math
from pathlib import Path

from common.params import ReferenceParams, ScenarioError


class Reference:
    """x_r(t) and v_r(t) of one trajectory (a base, so that the compiled build calls them natively)."""

    def position(self, t: float) -> float:
        raise NotImplementedError

    def velocity(self, t: float) -> float:
        raise NotImplementedError


class Sines(Reference):
    def __init__(self, p: ReferenceParams):
        self.x0 = p.offset_m
        self.amplitudes_m: list[float] = [float(a) for a in p.amplitudes_m]
        self.omegas_rad_s: list[float] = [2.0 * math.pi * f for f in p.frequencies_hz]
        self.phases_rad: list[float] = [float(ph) for ph in p.phases_rad]

    def position(self, t: float) -> float:
        x = self.x0
        for i in range(len(self.amplitudes_m)):
            x += self.amplitudes_m[i] * math.sin(self.omegas_rad_s[i] * t + self.phases_rad[i])
        return x

    def velocity(self, t: float) -> float:
        v = 0.0
        for i in range(len(self.amplitudes_m)):
            a, w = self.amplitudes_m[i], self.omegas_rad_s[i]
            v += a * w * math.cos(w * t + self.phases_rad[i])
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


def make_reference(p: ReferenceParams) -> Reference:
    return {"sines": Sines, "triangle": Triangle, "step": Step, "chirp": Chirp, "csv": CsvTrace}[p.kind](p)
