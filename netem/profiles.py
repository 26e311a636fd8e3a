"""Per-packet delay, loss and duplication for one direction of the link: the one place this is decided.

Both the lockstep simulator (``netem.delay_line``) and the networked relay call
:meth:`LinkSchedule.depart` (or :meth:`LinkSchedule.departures` when the profile duplicates)
once per packet, in arrival order, so that the same profile and seed give the same per-packet
fates in simulation and on the wire. The parameters are :class:`common.params.DelayParams`
(``[delay.forward]`` / ``[delay.backward]``); :func:`netem.profile_spec.parse_profile_spec` reads the same
parameters from one command line.

Delay of packet n (``kind``), always clipped at 0 (d_n = max(0, ...))
---------------------------------------------------------------------

    kind           d_n                                        mean     std            support
    constant       base_s                                     base_s   0              {base_s}
    uniform        base_s + spread_s * U(-1, 1)               base_s   spread_s/sqrt3 base_s +- spread_s
    normal         base_s + jitter_s * Z                      base_s   jitter_s       all reals
    pareto         base_s + jitter_s * P                      base_s   jitter_s       >= base_s - 0.577 jitter_s
    paretonormal   base_s + jitter_s * (Z/4 + 3 Pn/4) / c     base_s   jitter_s       all reals (right tail heavy)

(mean and std before the clip at 0; the clip only matters when base_s is within a few jitter_s
of 0: pareto never clips if base_s >= 0.577 jitter_s.) The Pareto tails are not truncated: with
pareto, 0.8 % of packets are later than base_s + 4 jitter_s and 1.5e-6 later than base_s + 100
jitter_s, and since shape 3 has no fourth moment the sample std of even 10^4-10^5 packets can
miss jitter_s by tens of % (tests/unit/test_profiles.py checks the std below the 99.9 % quantile). ``uniform`` is the paper's "constant plus
variation within a range" and netem's default ``delay BASE SPREAD`` (spread = half-width).
For the other kinds, as in netem (``delay BASE JITTER distribution normal|pareto|paretonormal``),
the jitter is the standard deviation. The shapes are netem's (iproute2 ``netem/normal.c``,
``pareto.c``, ``paretonormal.c``, from NIST Net):

    Z  = Phi^-1(u)                                   standard normal
    Pn = (4/3) ((1 - u)^(-1/3) - 1.5)                netem's Pareto table: shape a = 3, scale 1,
                                                     shifted to mean 0 (its std is 2/sqrt3 = 1.155)
    P  = ((1 - u)^(-1/3) - 1.5) / (sqrt(3)/2)       the same Pareto standardised to std 1
    paretonormal = (Z(u)/4 + 3 Pn(u)/4) / c          netem's "0.25 normal + 0.75 pareto": the two
                                                     quantile functions are added at the SAME u
                                                     (a comonotone sum, not a 25/75 mixture);
                                                     c = 1.0517772107534793 makes its std 1.

Difference from netem, on purpose: netem's tables are 16-bit integers in units of jitter/8192 and
saturate at +4 jitter, so ``netem delay 100ms 10ms distribution pareto`` really has a std of
about 0.82 x 10 ms and a mean of about 100 - 0.33 ms (paretonormal: std ~0.67 jitter). Here
jitter_s is exactly the standard deviation and base_s exactly the mean: to reproduce a netem
command, use jitter_s ~ 0.82 x netem's jitter (pareto) or ~0.67 x (paretonormal).

Correlation (``correlation`` = rho in [0, 1))
--------------------------------------------
netem correlates its uniform numbers as ``next = (1 - rho) * random + rho * last``; that keeps the
mean but shrinks the variance (for uniform u, by (1 - rho)/(1 + rho)) and changes the shape, so the
delivered jitter is not the one asked for. Here the correlation is an AR(1) Gaussian copula:

    e_n = Phi^-1(u_n),   z_0 = e_0,   z_n = rho z_{n-1} + sqrt(1 - rho^2) e_n,   v_n = Phi(z_n)

and d_n is computed from v_n instead of u_n. Every z_n is exactly N(0, 1), so every packet's delay
has exactly the distribution of the table above; rho is the lag-1 correlation of z (and of the
delays for kind normal; for the other kinds the delays' Pearson lag-1 correlation is somewhat
lower, e.g. (6/pi) asin(rho/2) for uniform, while their rank correlation follows rho).

Loss (``loss_model``)
---------------------
    bernoulli:        lost_n = u < loss
    gilbert-elliott:  two-state Markov chain, as netem's "loss gemodel p r 1-h 1-k": packet n is
                      lost with probability ge_loss_bad (1-h) in the bad state and ge_loss_good
                      (1-k) in the good one; then the state moves good->bad with ge_p, bad->good
                      with ge_r. It starts good. Stationary loss rate
                      pi_B (1-h) + pi_G (1-k), pi_B = p/(p+r); with 1-k = 0, 1-h = 1 the losses
                      come in bursts of mean length 1/r (see :func:`gilbert_elliott_stats`).

A lost packet is dropped even if it was to be duplicated (unlike netem, where a duplicate can
outlive a loss).

Duplication, reordering, departures
-----------------------------------
With probability ``duplicate`` a delivered packet leaves twice; the copy gets its own delay drawn
from the same distribution at the same time (the trace kind: the same delay), independent of the
correlated sequence. The departure is

    reorder = true:   t_n = a_n + d_n
    reorder = false:  t_n = max(a_n + d_n, t_{n-1})          (FIFO: jitter stretches, never swaps)

where t_{n-1} is the latest departure so far (the copy of a duplicated packet counts, and leaves
after its original when reorder is off).

Time-varying kinds
------------------
schedule: ``segments``, by time since the link's first packet, each a distribution above with its
own base_s, spread_s / jitter_s and Bernoulli loss; a step, or a linear ramp to the next segment.
trace: row n of a CSV (header ``delay_s,lost``; one row per packet, lost = 0 or 1) is packet n's
delay and fate; after the last row it starts again if ``trace_loop``, else every later packet gets
the last row's delay and is delivered. ``netem/traces/`` holds example traces (``netem.trace_gen``).

Random draws and determinism
----------------------------
One ``random.Random(seed)`` stream per link. Every packet, lost or not, takes the same number of
draws, in this order: the loss draw(s) (bernoulli: 1; gilbert-elliott: 2, loss then transition;
trace: 0), the delay draw (0 for constant and trace, else 1), and, only if duplicate > 0, the
duplicate draw and (kinds that draw a delay) the copy's delay draw. So one packet's fate never shifts the random stream of
the next, and kinds constant and uniform with Bernoulli loss, no correlation and no duplication
give the same per-packet fates as before these kinds existed.

Recording
---------
``LinkSchedule(params, record=True)`` appends a :class:`PacketRecord` (index, arrival_s, delay_s
as drawn, departure_s or None, fate "delivered" | "dropped" | "duplicated") per packet, plus one
"duplicated" record per copy, to ``.records``; :func:`write_records_csv` saves them, so a run can be
checked against its profile.
"""

from __future__ import annotations

import bisect
import csv
import math
import random
from pathlib import Path
from statistics import NormalDist
from typing import Callable, Final, NamedTuple, Sequence

from common.params.link import DelayParams, validate_delay
from common.params.schema import ScenarioError
from common.trace_file import load_trace


#: std of netem's comonotone 0.25 Z + 0.75 Pn (scipy.integrate.quad; checked in tests/unit/test_profiles.py)
PARETONORMAL_STD: Final = 1.0517772107534793
_PARETO_STD: Final = math.sqrt(3.0) / 2.0  # std of Pareto(shape 3, scale 1)
_U_MIN: Final = 2.0 ** -60  # keeps Phi^-1 and the Pareto power finite at u = 0 (random() can return 0.0)

_nd = NormalDist()
_inv_cdf = _nd.inv_cdf
_cdf = _nd.cdf


# ----------------------------------------------------------------------------- shapes
# Each shape maps (u, s = 1 - u) to a zero-mean, unit-scale value; s is passed separately so the
# Pareto tail stays accurate when u comes from the copula (s = Phi(-z) there, not 1 - Phi(z)).


def _shape_uniform(u: float, s: float) -> float:
    return 2.0 * u - 1.0  # half-width 1 (scale = spread_s)


def _shape_normal(u: float, s: float) -> float:
    return _inv_cdf(u if u > _U_MIN else _U_MIN) if u <= 0.5 else -_inv_cdf(s if s > _U_MIN else _U_MIN)


def _shape_pareto(u: float, s: float) -> float:
    return ((s if s > _U_MIN else _U_MIN) ** (-1.0 / 3.0) - 1.5) / _PARETO_STD


def _shape_paretonormal(u: float, s: float) -> float:
    return (0.25 * _shape_normal(u, s) + ((s if s > _U_MIN else _U_MIN) ** (-1.0 / 3.0) - 1.5)) / PARETONORMAL_STD


_SHAPES = {"uniform": _shape_uniform, "normal": _shape_normal, "pareto": _shape_pareto,
           "paretonormal": _shape_paretonormal}


def shape_value(kind: str, u: float) -> float:
    """The zero-mean, unit-std (uniform: unit half-width) value of ``kind`` at quantile u in [0, 1)."""
    if kind == "constant":
        return 0.0
    return _SHAPES[kind](u, 1.0 - u)


def _scale(kind: str, spread_s: float, jitter_s: float) -> float:
    return spread_s if kind == "uniform" else (0.0 if kind == "constant" else jitter_s)


def delay_moments(params: DelayParams) -> tuple[float, float]:
    """(mean_s, std_s) of the delay a stationary profile asks for, before the clip at 0."""
    k = params.kind
    if k == "constant":
        return params.base_s, 0.0
    if k == "uniform":
        return params.base_s, params.spread_s / math.sqrt(3.0)
    if k in ("normal", "pareto", "paretonormal"):
        return params.base_s, params.jitter_s
    raise ValueError(f"kind {k!r} has no single delay distribution")


def min_delay_s(params: DelayParams) -> float:
    """A lower bound on every packet's delay d_n under ``params`` (0 where the kind has none): base_s for a kind
    without variation (constant, or a jittered kind with jitter_s 0), base_s - spread_s for uniform; 0 with jitter
    (normal, pareto, paretonormal: unbounded below but for the clip at 0), for a schedule or a trace (no bound is
    read from them). A duplicate's copy draws from the same profile; the FIFO floor only delays."""
    k = params.kind
    if k in ("schedule", "trace"):
        return 0.0
    if k == "uniform":
        return max(0.0, params.base_s - params.spread_s)
    return params.base_s if _scale(k, params.spread_s, params.jitter_s) == 0.0 else 0.0


def gilbert_elliott_stats(p: float, r: float, loss_good: float, loss_bad: float) -> tuple[float, float]:
    """(stationary loss rate, mean length of a run of consecutive losses) of the netem GE model.

    With state s_n, loss probability l(s) and transitions T: P(loss) = sum_s pi_s l(s), and the mean
    burst length is P(loss) / P(loss at n and not at n+1), stationary.
    """
    if p + r <= 0.0:
        return loss_good, math.inf if loss_good == 1.0 else 1.0 / (1.0 - loss_good)
    pi_b = p / (p + r)
    pi_g = 1.0 - pi_b
    rate = pi_g * loss_good + pi_b * loss_bad
    # P(lost at n, delivered at n+1): state at n, its loss, then the next state and its delivery
    end_g = pi_g * loss_good * ((1 - p) * (1 - loss_good) + p * (1 - loss_bad))
    end_b = pi_b * loss_bad * (r * (1 - loss_good) + (1 - r) * (1 - loss_bad))
    ends = end_g + end_b
    return rate, (rate / ends if ends > 0 else math.inf)


# ----------------------------------------------------------------------------- schedule


class PacketRecord(NamedTuple):
    index: int  # type: ignore[assignment]  # (shadows tuple.index) packet number in arrival order, from 0 (a copy has its original's index)
    arrival_s: float
    delay_s: float  # the delay the profile drew (clipped at 0), before FIFO stretching
    departure_s: float | None  # None if dropped
    fate: str  # "delivered" | "dropped" | "duplicated" (the extra copy of a duplicated packet)


RECORD_COLUMNS = PacketRecord._fields


def write_records_csv(records: Sequence[PacketRecord], path: str | Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(RECORD_COLUMNS)
        for r in records:
            w.writerow((r.index, repr(r.arrival_s), repr(r.delay_s),
                        "" if r.departure_s is None else repr(r.departure_s), r.fate))


class LinkSchedule:
    """Stateful departure scheduler for one direction (see the module docstring).

    ``LinkSchedule(params, record=False)``; call :meth:`depart` (profiles without duplication) or
    :meth:`departures` (any profile) once per packet, in arrival order.
    """

    __slots__ = ("_params", "_rng", "_last_departure_s", "_base", "_loss", "_reorder", "_kind", "_shape",
                 "_scale", "_random", "_uniform_fast", "_plain", "_rho", "_rho_c", "_z", "_ge", "_ge_bad", "_dup", "_dup_draw",
                 "_segments", "_seg_starts", "_trace", "_trace_loop", "_first_arrival_s", "_index", "records",
                 "_delay_draw")

    def __init__(self, params: DelayParams, record: bool = False):
        validate_delay(params, "delay")
        self._params = params
        self._rng = random.Random(params.seed)
        self._random: Callable[[], float] = self._rng.random  # bound once: one call per draw, no lookup
        self._last_departure_s = float("-inf")
        self._kind = params.kind
        self._base = params.base_s
        self._loss = params.loss
        self._reorder = params.reorder
        self._shape = _SHAPES.get(params.kind)
        self._scale = _scale(params.kind, params.spread_s, params.jitter_s)
        self._rho = params.correlation
        self._rho_c = math.sqrt(1.0 - params.correlation ** 2)
        self._z: float | None = None
        # the pre-existing arithmetic, bit for bit: base + spread * (2u - 1)
        self._uniform_fast = params.kind == "uniform" and params.correlation == 0.0
        self._ge = ((params.ge_p, params.ge_r, params.ge_loss_good, params.ge_loss_bad)
                    if params.loss_model == "gilbert-elliott" else None)
        self._ge_bad = False
        self._dup = params.duplicate
        self._delay_draw = params.kind not in ("constant", "trace")
        self._dup_draw = params.duplicate > 0.0
        # the plain uniform profile (Bernoulli loss, no correlation, no duplication: the paper's variable delay) takes
        # its loss and delay draws first thing in _draw, past the checks of the other kinds
        self._plain = self._uniform_fast and self._ge is None and not self._dup_draw
        self._segments = None
        self._seg_starts: list[float] = []
        if params.kind == "schedule":
            segs = params.segments
            self._segments = []
            for i, s in enumerate(segs):
                nxt = segs[i + 1] if s.ramp else s
                end = segs[i + 1].start_s if i + 1 < len(segs) else math.inf
                self._segments.append((s.start_s, end, s.ramp, _SHAPES.get(s.kind),
                                       s.base_s, _scale(s.kind, s.spread_s, s.jitter_s), s.loss,
                                       nxt.base_s, _scale(nxt.kind, nxt.spread_s, nxt.jitter_s), nxt.loss))
            self._seg_starts = [s.start_s for s in segs]
        self._trace = load_trace(params.trace_path) if params.kind == "trace" else None
        self._trace_loop = params.trace_loop
        self._first_arrival_s: float | None = None
        self._index = 0
        self.records: list[PacketRecord] | None = [] if record else None

    @property
    def params(self) -> DelayParams:
        return self._params

    @property
    def packets(self) -> int:
        """Packets scheduled so far (copies not counted)."""
        return self._index

    # ------------------------------------------------------------------ draws

    def _unit(self, u: float, shape) -> float:
        """Shape value of the delay draw u, through the AR(1) copula when correlated."""
        if self._rho == 0.0:
            return shape(u, 1.0 - u)
        e = _inv_cdf(u if u > _U_MIN else _U_MIN)
        z = e if self._z is None else self._rho * self._z + self._rho_c * e
        self._z = z
        if shape is _shape_normal:
            return z
        s = _cdf(-z)
        if shape is _shape_paretonormal:  # Phi^-1(Phi(z)) = z: skip the round trip
            return (0.25 * z + ((s if s > _U_MIN else _U_MIN) ** (-1.0 / 3.0) - 1.5)) / PARETONORMAL_STD
        return shape(_cdf(z), s)

    def _draw(self, arrival_s: float) -> tuple[bool, float, float]:
        """(lost, delay, copy's delay or NaN: no copy) for the next packet; advances the random stream."""
        rnd = self._random
        n = self._index
        self._index = n + 1
        if self._first_arrival_s is None:
            self._first_arrival_s = arrival_s
        if self._plain:  # steps 1 (bernoulli) and 2 (uniform) below, and no copy
            lost = rnd() < self._loss
            delay = self._base + self._scale * (2.0 * rnd() - 1.0)
            if delay < 0.0:
                delay = 0.0
            return lost, delay, math.nan
        shape = self._shape
        base = self._base
        scale = self._scale
        loss = self._loss
        if self._segments is not None:
            t = arrival_s - self._first_arrival_s
            i = bisect.bisect_right(self._seg_starts, t) - 1
            start, end, ramp, shape, base, scale, loss, base1, scale1, loss1 = self._segments[max(i, 0)]
            if ramp:
                f = min(max((t - start) / (end - start), 0.0), 1.0)
                base += f * (base1 - base)
                scale += f * (scale1 - scale)
                loss += f * (loss1 - loss)
        # 1. loss
        trace = self._trace
        if trace is not None:
            m = len(trace.delays_s)
            row = n % m if self._trace_loop else min(n, m - 1)
            lost = trace.lost[row] if (self._trace_loop or n < m) else False
            delay = trace.delays_s[row]
        else:
            ge = self._ge
            if ge is None:
                lost = rnd() < loss
            else:
                u_loss = rnd()
                u_move = rnd()
                p, r, loss_good, loss_bad = ge
                if self._ge_bad:
                    lost = u_loss < loss_bad
                    if u_move < r:
                        self._ge_bad = False
                else:
                    lost = u_loss < loss_good
                    if u_move < p:
                        self._ge_bad = True
            # 2. delay
            if self._uniform_fast:
                delay = base + scale * (2.0 * rnd() - 1.0)
            elif self._delay_draw:
                u = rnd()
                delay = base + scale * self._unit(u, shape) if shape is not None else base
            else:
                delay = base
            if delay < 0.0:
                delay = 0.0
        # 3. duplication
        copy = math.nan
        if self._dup_draw:
            dup = rnd() < self._dup
            if self._delay_draw:
                u = rnd()
                d2 = base + scale * shape(u, 1.0 - u) if shape is not None else base
                if d2 < 0.0:
                    d2 = 0.0
            else:
                d2 = delay
            if dup and not lost:
                copy = d2
        return lost, delay, copy

    def draw(self, arrival_s: float = 0.0) -> tuple[bool, float]:
        """(lost, intended delay in s) for the next packet (a copy, if any, is not reported)."""
        lost, delay, _copy = self._draw(arrival_s)
        return lost, delay

    # ------------------------------------------------------------------ departures

    def _leave(self, t: float) -> float:
        if not self._reorder:
            if t < self._last_departure_s:
                t = self._last_departure_s
            self._last_departure_s = t
        return t

    def departures(self, arrival_s: float) -> list[float]:
        """Departure times of the packet that arrived at ``arrival_s``: [] if dropped, two if duplicated."""
        n = self._index
        lost, delay, copy = self._draw(arrival_s)
        rec = self.records
        if lost:
            if rec is not None:
                rec.append(PacketRecord(n, arrival_s, delay, None, "dropped"))
            return []
        t = self._leave(arrival_s + delay)
        if rec is not None:
            rec.append(PacketRecord(n, arrival_s, delay, t, "delivered"))
        if copy != copy:  # NaN: no copy
            return [t]
        t2 = self._leave(arrival_s + copy)
        if rec is not None:
            rec.append(PacketRecord(n, arrival_s, copy, t2, "duplicated"))
        return [t, t2]

    def departure_s(self, arrival_s: float) -> float:
        """:meth:`depart`, with NaN for a lost packet (nothing to box: the lockstep delay line's path)."""
        if self._dup_draw or self.records is not None:
            d = self.depart(arrival_s)  # (raises for a duplicating profile, as depart does)
            return math.nan if d is None else d
        lost, delay, _copy = self._draw(arrival_s)
        return math.nan if lost else self._leave(arrival_s + delay)

    def depart(self, arrival_s: float) -> float | None:
        """Departure time of a packet that arrived at ``arrival_s``, or None if it is dropped.

        For profiles without duplication; with ``duplicate > 0`` it raises ScenarioError (use
        :meth:`departures`), so that a caller that cannot send copies does not silently ignore them.
        """
        if self._dup_draw:
            raise ScenarioError("delay.duplicate: this profile duplicates packets, which LinkSchedule.depart() cannot "
                                "return; the caller must use LinkSchedule.departures()")
        if self.records is not None:
            out = self.departures(arrival_s)
            return out[0] if out else None
        lost, delay, _copy = self._draw(arrival_s)
        if lost:
            return None
        return self._leave(arrival_s + delay)
