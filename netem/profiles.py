"""Per-packet delay and loss for one direction of the link: the one place this is decided.

Both the lockstep simulator (``netem.delay_line``) and the networked relay call
:meth:`LinkSchedule.depart` once per packet, in arrival order, so that the same profile and seed
give the same per-packet fates in simulation and on the wire.

For packet n arriving at a_n the profile draws a loss flag and a delay d_n:

    constant:  d_n = base_s
    uniform:   d_n = base_s + spread_s * U(-1, 1)          (the paper's "constant plus variation")

and the departure is

    reorder = true:   t_n = a_n + d_n
    reorder = false:  t_n = max(a_n + d_n, t_{n-1})          (FIFO: jitter stretches, never swaps)

Draws are made for every packet, lost or not, in a fixed order (loss, then delay), so one
packet's fate never shifts the random stream of the next.
"""

from __future__ import annotations

import random

from common.params import DelayParams


class LinkSchedule:
    """Stateful departure scheduler for one direction."""

    __slots__ = ("_params", "_rng", "_last_departure_s", "_uniform_half_width", "_base", "_loss", "_reorder",
                 "_kind_uniform")

    def __init__(self, params: DelayParams):
        self._params = params
        self._rng = random.Random(params.seed)
        self._last_departure_s = float("-inf")
        self._base = params.base_s
        self._loss = params.loss
        self._reorder = params.reorder
        self._kind_uniform = params.kind == "uniform"
        self._uniform_half_width = params.spread_s

    @property
    def params(self) -> DelayParams:
        return self._params

    def draw(self) -> tuple[bool, float]:
        """(lost, intended delay in s) for the next packet."""
        rng = self._rng
        lost = rng.random() < self._loss
        if self._kind_uniform:
            delay = self._base + self._uniform_half_width * (2.0 * rng.random() - 1.0)
        else:
            delay = self._base
        return lost, delay

    def depart(self, arrival_s: float) -> float | None:
        """Departure time of a packet that arrived at ``arrival_s``, or None if it is dropped."""
        lost, delay = self.draw()
        if lost:
            return None
        t = arrival_s + delay
        if not self._reorder:
            if t < self._last_departure_s:
                t = self._last_departure_s
            self._last_departure_s = t
        return t
