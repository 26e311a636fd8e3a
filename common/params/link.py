"""[delay.forward], [delay.backward], [link]: each direction's delay profile and the receivers' design against
jitter and loss (the playout delay regulator). The profiles' definitions, draw order and moments are in
``netem.profiles``; the validation here is what a profile must satisfy to be loaded at all.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from common.params.schema import ScenarioError, _f, _non_negative, _positive, _probability, _unit_interval
from common.trace_file import load_trace

MAX_PLAYOUT_WINDOW_S = 60.0
MAX_PLAYOUT_WINDOW_TICKS = 60_000  # playout_window_s x rate_hz


def _playout_window(v: float) -> str | None:
    if not 0 < v <= MAX_PLAYOUT_WINDOW_S:
        return (f"must be in (0, {MAX_PLAYOUT_WINDOW_S:g}] s: the receivers' stream gate lets packets up to the "
                "window ahead and the playout buffer holds as many, so the window is their bound")
    return None


def _playout_delay(v: float) -> str | None:
    if not 0 <= v <= MAX_PLAYOUT_WINDOW_S:
        return (f"must be in [0, {MAX_PLAYOUT_WINDOW_S:g}] s: no longer than the longest playout window, "
                "within which the regulated delay is measured")
    return None


DELAY_KINDS = ("constant", "uniform", "normal", "pareto", "paretonormal", "schedule", "trace")
SEGMENT_KINDS = ("constant", "uniform", "normal", "pareto", "paretonormal")
LOSS_MODELS = ("bernoulli", "gilbert-elliott")


def _correlation(v: float) -> str | None:
    return None if 0.0 <= v < 1.0 else "must be in [0, 1)"


@dataclass(frozen=True)
class DelaySegment:
    """One piece of a ``kind = "schedule"`` profile (see ``netem.profiles``).

    Holds from ``start_s`` (time since the link's first packet) to the next segment's start_s (the
    last one holds for ever). kind, base_s, spread_s, jitter_s mean what they mean in
    :class:`DelayParams`; loss is this segment's Bernoulli loss probability. ramp = true: base_s,
    spread_s, jitter_s and loss move linearly from this segment's values to the next segment's
    over the segment (a ramp needs a next segment of the same kind); false: a step.
    """

    start_s: float = _f(0.0, _non_negative)
    kind: Literal["constant", "uniform", "normal", "pareto", "paretonormal"] = _f("constant")
    base_s: float = _f(0.1, _non_negative)
    spread_s: float = _f(0.0, _non_negative)
    jitter_s: float = _f(0.0, _non_negative)
    loss: float = _f(0.0, _probability)
    ramp: bool = _f(False)


@dataclass(frozen=True)
class DelayParams:
    """One direction's delay profile: the full definitions, draw order and moments are in ``netem.profiles``.

    kind (delay d_n of packet n, clipped at 0; jitter_s is the standard deviation, as netem's):
      constant:      base_s
      uniform:       base_s + U(-spread_s, +spread_s)   (the paper's "constant plus variation";
                                                          netem "delay base spread")
      normal:        base_s + jitter_s * N(0, 1)
      pareto:        base_s + jitter_s * (standardised Pareto, shape 3, netem's table shape)
      paretonormal:  base_s + jitter_s * (standardised 0.25 normal + 0.75 pareto, netem's shape)
      schedule:      piecewise steps and ramps over time, ``segments`` (array of DelaySegment tables)
      trace:         replay of a CSV (columns delay_s, lost; one row per packet) at ``trace_path``,
                     looping if ``trace_loop``; a relative path is looked up in the working
                     directory, then in ``netem/traces/``.
    correlation: lag-1 correlation of successive delays through an AR(1) Gaussian copula (keeps
      each packet's distribution exactly; unlike netem's, it does not shrink the variance).
    loss_model bernoulli: each packet is lost with probability ``loss``.
    loss_model gilbert-elliott (netem "loss gemodel p r 1-h 1-k"): two-state Markov chain,
      good->bad ge_p, bad->good ge_r, loss probability ge_loss_good (1-k) and ge_loss_bad (1-h).
    duplicate: probability that a delivered packet is sent twice (the copy gets its own delay).
    reorder: let jitter swap packets (off: a packet never leaves before its predecessor, so
      jitter stretches departures instead, as a FIFO link does).
    """

    kind: Literal["constant", "uniform", "normal", "pareto", "paretonormal", "schedule", "trace"] = _f("constant")
    base_s: float = _f(0.1, _non_negative)
    spread_s: float = _f(0.0, _non_negative)
    jitter_s: float = _f(0.0, _non_negative)
    correlation: float = _f(0.0, _correlation)
    loss: float = _f(0.0, _probability)
    loss_model: Literal["bernoulli", "gilbert-elliott"] = _f("bernoulli")
    ge_p: float = _f(0.0, _unit_interval)
    ge_r: float = _f(1.0, _unit_interval)
    ge_loss_good: float = _f(0.0, _unit_interval)
    ge_loss_bad: float = _f(1.0, _unit_interval)
    duplicate: float = _f(0.0, _probability)
    seed: int = _f(1)
    reorder: bool = _f(False)
    segments: tuple[DelaySegment, ...] = _f(())
    trace_path: str = _f("")
    trace_loop: bool = _f(True)


def _check_shape(kind: str, base_s: float, spread_s: float, jitter_s: float, where: str) -> None:
    if kind == "constant" and spread_s != 0.0:
        raise ScenarioError(f"{where}.spread_s: must be 0 for kind 'constant' (use kind 'uniform')")
    if kind in ("constant", "uniform") and jitter_s != 0.0:
        raise ScenarioError(f"{where}.jitter_s: must be 0 for kind {kind!r} (jitter_s is the standard deviation of "
                            "kinds 'normal', 'pareto', 'paretonormal'; kind 'uniform' uses spread_s)")
    if kind == "uniform" and spread_s > base_s:
        raise ScenarioError(f"{where}.spread_s: must not exceed base_s ({base_s}), got {spread_s}")
    if kind in ("normal", "pareto", "paretonormal") and spread_s != 0.0:
        raise ScenarioError(f"{where}.spread_s: must be 0 for kind {kind!r} (its jitter is jitter_s, "
                            "the standard deviation)")


def validate_delay(d: DelayParams, where: str) -> DelayParams:
    """Cross-field checks of one direction's profile; errors name ``where.key``. Returns ``d``."""
    defaults = DelayParams()
    if d.kind in SEGMENT_KINDS:
        _check_shape(d.kind, d.base_s, d.spread_s, d.jitter_s, where)
        if d.kind == "constant" and d.correlation != 0.0:
            raise ScenarioError(f"{where}.correlation: must be 0 for kind 'constant' (nothing to correlate)")
    else:
        for key in ("spread_s", "jitter_s"):
            if getattr(d, key) != 0.0:
                raise ScenarioError(f"{where}.{key}: must be 0 for kind {d.kind!r}"
                                    + (" (set it per segment)" if d.kind == "schedule" else " (the trace gives the delays)"))
    if d.kind != "schedule" and d.segments:
        raise ScenarioError(f"{where}.segments: only used with kind 'schedule'")
    if d.kind != "trace" and d.trace_path:
        raise ScenarioError(f"{where}.trace_path: only used with kind 'trace'")
    if d.loss_model == "gilbert-elliott":
        if d.loss != 0.0:
            raise ScenarioError(f"{where}.loss: must be 0 with loss_model 'gilbert-elliott' (use ge_p, ge_r, "
                                "ge_loss_good, ge_loss_bad)")
        if d.ge_r <= 0.0:
            raise ScenarioError(f"{where}.ge_r: must be > 0 (the bad state would never end), got {d.ge_r}")
        if d.kind == "trace":
            raise ScenarioError(f"{where}.loss_model: must be 'bernoulli' for kind 'trace' (the trace gives the losses)")
    else:
        for key in ("ge_p", "ge_r", "ge_loss_good", "ge_loss_bad"):
            if getattr(d, key) != getattr(defaults, key):
                raise ScenarioError(f"{where}.{key}: only used with loss_model = 'gilbert-elliott'")
    if d.kind == "schedule":
        if not d.segments:
            raise ScenarioError(f"{where}.segments: kind 'schedule' needs at least one segment")
        if d.loss != 0.0:
            raise ScenarioError(f"{where}.loss: must be 0 for kind 'schedule' (set loss per segment)")
        for i, seg in enumerate(d.segments):
            w = f"{where}.segments[{i}]"
            _check_shape(seg.kind, seg.base_s, seg.spread_s, seg.jitter_s, w)
            if d.loss_model == "gilbert-elliott" and seg.loss != 0.0:
                raise ScenarioError(f"{w}.loss: must be 0 with loss_model 'gilbert-elliott'")
            if i == 0 and seg.start_s != 0.0:
                raise ScenarioError(f"{w}.start_s: the first segment must start at 0, got {seg.start_s}")
            if i > 0 and seg.start_s <= d.segments[i - 1].start_s:
                raise ScenarioError(f"{w}.start_s: must be later than segments[{i - 1}].start_s "
                                    f"({d.segments[i - 1].start_s}), got {seg.start_s}")
            if seg.ramp:
                if i == len(d.segments) - 1:
                    raise ScenarioError(f"{w}.ramp: the last segment has no next segment to ramp to")
                if d.segments[i + 1].kind != seg.kind:
                    raise ScenarioError(f"{w}.ramp: a ramp needs the next segment to have the same kind "
                                        f"({seg.kind!r}), got {d.segments[i + 1].kind!r}")
    if d.kind == "trace":
        if not d.trace_path:
            raise ScenarioError(f"{where}.trace_path: required when kind = 'trace'")
        if d.loss != 0.0:
            raise ScenarioError(f"{where}.loss: must be 0 for kind 'trace' (the trace gives the losses)")
        if d.correlation != 0.0:
            raise ScenarioError(f"{where}.correlation: must be 0 for kind 'trace'")
        try:
            load_trace(d.trace_path)
        except ValueError as e:
            raise ScenarioError(f"{where}.trace_path: {e}") from None
    return d


@dataclass(frozen=True)
class DelayPair:
    forward: DelayParams = field(default_factory=DelayParams)
    backward: DelayParams = field(default_factory=lambda: DelayParams(seed=2))


@dataclass(frozen=True)
class LinkParams:
    """Receiver design against jitter and loss (docs/paper-notes.md, finding 3).

    playout: a delay regulator on each receiver: packet seq is used at local tick
      seq + (largest arrival offset seen in the last playout_window_s), so bounded jitter becomes
      a constant delay. Off: each side uses the newest packet that has arrived.
    playout_quantile: 1 plays at the window's largest offset (no packet ever late); q < 1 at its
      q-quantile, dropping the later packets as late (for heavy-tailed jitter).
    playout_release_s: the regulated delay drops by at most one tick per this long (0: at once).
    playout_headroom_s: added to the largest offset seen; the delay grows only when a packet comes
      later than that (the real-time processes, whose peers are now and then held off by the OS for a
      few ms, want a few ms; 0 keeps the simulated delays exactly the profile's).
    reanchor: the virtual slave takes the master's nominal model state carried by each command
      instead of only double-integrating the received current (robust to loss and skips).
    """

    playout: bool = _f(True)
    playout_window_s: float = _f(5.0, _playout_window)
    playout_quantile: float = _f(1.0, lambda v: None if 0.0 < v <= 1.0 else "must be in (0, 1]")
    playout_release_s: float = _f(1.0, _playout_delay)
    playout_headroom_s: float = _f(0.0, _playout_delay)
    reanchor: bool = _f(True)
