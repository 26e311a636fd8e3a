"""Typed, frozen scenario parameters, loaded from TOML and validated on load.

Every quantity is in SI units and carries its unit in its name. The built-in defaults are the
"paper-like" parameter set of ``docs/paper-notes.md``. A scenario file only states what it
changes; an unknown table or key, a value of the wrong type or a value out of range is refused
with a :class:`ScenarioError` that names it (``plant.mass_kg: must be > 0, got -1``).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping

from common.params_bilateral import (CalibrationParams, EstimatorParams, FeedbackParams, MasterParams,
                                     OperatorParams, validate_bilateral)
from common.params_console import ConsoleParams, validate_console
from common.params_motion import NominalParams, PlantParams, ReferenceParams  # noqa: F401 (re-exported)
from common.params_faults import FaultsParams, validate_faults
from common.params_safety import DriveParams, SafetyParams, validate_safety
from common.params_start import StartParams
from common.paramtypes import (ScenarioError, _build, _check, _convert, _f, _non_negative,  # noqa: F401 (re-exported)
                               _positive, _probability, _to_dict, _toml_key, _unit_interval, generic_bound)
from common.trace_file import load_trace


MAX_RATE_HZ = 100_000.0  # a tick of 10 us: below it neither the Python loops nor the simulator's plant substeps keep up
SIM_BYTES_PER_TICK = 2000  # the lockstep simulator's peak memory per tick: its columns are lists of floats (32 B a
# value) until the run ends: about 1 kB a tick with the 25 columns of a scripted run, 2 kB with a bilateral run's 52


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


def _rate(v: float) -> str | None:
    return None if 0 < v <= MAX_RATE_HZ else f"must be in (0, {MAX_RATE_HZ:g}] Hz (the paper's rate is 1000)"


def memory_limit_bytes() -> int:
    """What a run may take: half of this machine's physical memory."""
    import os

    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")) // 2
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def check_run_size(run: "RunParams") -> None:
    """Refuse, before anything is allocated, a run whose series would not fit: duration_s x rate_hz ticks of
    SIM_BYTES_PER_TICK each against :func:`memory_limit_bytes`."""
    need = run.duration_s * run.rate_hz * SIM_BYTES_PER_TICK
    limit = memory_limit_bytes()
    if need > limit:
        raise ScenarioError(
            f"run.duration_s: {run.duration_s:g} s at run.rate_hz {run.rate_hz:g} is {run.duration_s * run.rate_hz:.3g} "
            f"ticks, about {need / 1e9:.3g} GB in the simulator ({SIM_BYTES_PER_TICK} B a tick), more than the "
            f"{limit / 1e9:.3g} GB allowed here (half the machine's memory); shorten the run or lower the rate")


@dataclass(frozen=True)
class RunParams:
    duration_s: float = _f(10.0, _positive, own_bound=True)  # check_run_size: by memory
    rate_hz: float = _f(1000.0, _rate)
    metrics_start_s: float = _f(1.0, _non_negative)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def ticks(self) -> int:
        return int(round(self.duration_s * self.rate_hz))


WALL_PARAMETERS = ("stiffness_n_per_m", "damping_n_s_per_m", "wall_position_m")


@dataclass(frozen=True)
class WallChange:
    """One step change of the wall during a run (``[[environment.schedule]]``): from ``time_s`` on,
    ``parameter`` (one of stiffness_n_per_m, damping_n_s_per_m, wall_position_m) is ``value``. Two
    parameters changing at once are two entries with the same time_s."""

    time_s: float = _f(0.0, _non_negative)
    parameter: Literal["stiffness_n_per_m", "damping_n_s_per_m", "wall_position_m"] = _f("stiffness_n_per_m")
    value: float = _f(0.0)


@dataclass(frozen=True)
class EnvironmentParams:
    """The wall the slave touches (drives/environment.py); ``schedule``: its step changes during the run."""

    enabled: bool = _f(False)
    model: Literal["kelvin-voigt", "hunt-crossley"] = _f("kelvin-voigt")
    wall_position_m: float = _f(0.006)
    stiffness_n_per_m: float = _f(5000.0, _non_negative)
    damping_n_s_per_m: float = _f(20.0, _non_negative)
    hunt_crossley_exponent: float = _f(1.5, _positive)
    schedule: tuple[WallChange, ...] = _f(())


@dataclass(frozen=True)
class DisturbanceParams:
    """An external force on the slave besides the environment (for observer tests and demos)."""

    kind: Literal["none", "step", "ramp", "sine"] = _f("none")
    force_n: float = _f(0.0)
    rate_n_per_s: float = _f(0.0)
    frequency_hz: float = _f(1.0, _non_negative)
    start_s: float = _f(0.0, _non_negative)


@dataclass(frozen=True)
class DobParams:
    enabled: bool = _f(True)
    cutoff_rad_s: float = _f(500.0, _positive)


def _history(v: float) -> str | None:
    return None if 0 < v <= 60.0 else "must be in (0, 60] s (a ring of that many ticks of the model's history)"


@dataclass(frozen=True)
class CdobParams:
    """The master's CDOB (master/cdob.py). ``lag_compensation``: take the slave state's departure from the
    nominal model at the command it played (its command_seq), kept for ``lag_history_s``, instead of at the
    model of now (the printed CDOB, docs/paper-notes.md)."""

    cutoff_rad_s: float = _f(500.0, _positive)
    lag_compensation: bool = _f(False)
    lag_history_s: float = _f(2.0, _history)


@dataclass(frozen=True)
class ControllerParams:
    """Master PD in acceleration units: a_ref = ff * a_r + kp (x_r - x^) + kd (v_r - v^)."""

    kp: float = _f(400.0, _non_negative)
    kd: float = _f(40.0, _non_negative)
    feedforward: bool = _f(True)


@dataclass(frozen=True)
class SmcParams:
    enabled: bool = _f(True)
    form: Literal["paper", "equivalent"] = _f("equivalent")
    injection: Literal["inside_dob", "outside_dob"] = _f("inside_dob")
    alpha: float = _f(5.0, _non_negative)
    beta: float = _f(1.0, _positive)
    lambda_: float = _f(10.0, _non_negative, toml_key="lambda")
    mu: float = _f(0.001, _non_negative)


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


@dataclass(frozen=True)
class Scenario:
    name: str = "default"
    description: str = ""
    run: RunParams = field(default_factory=RunParams)
    plant: PlantParams = field(default_factory=PlantParams)
    nominal: NominalParams = field(default_factory=NominalParams)
    environment: EnvironmentParams = field(default_factory=EnvironmentParams)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    dob: DobParams = field(default_factory=DobParams)
    cdob: CdobParams = field(default_factory=CdobParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    smc: SmcParams = field(default_factory=SmcParams)
    reference: ReferenceParams = field(default_factory=ReferenceParams)
    start: StartParams = field(default_factory=StartParams)
    delay: DelayPair = field(default_factory=DelayPair)
    link: LinkParams = field(default_factory=LinkParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    drive: DriveParams = field(default_factory=DriveParams)
    faults: FaultsParams = field(default_factory=FaultsParams)
    # bilateral (common/params_bilateral.py): kind "reference" and mode "none" are today's master
    master: MasterParams = field(default_factory=MasterParams)
    operator: OperatorParams = field(default_factory=OperatorParams)
    feedback: FeedbackParams = field(default_factory=FeedbackParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    calibration: CalibrationParams = field(default_factory=CalibrationParams)
    console: ConsoleParams = field(default_factory=ConsoleParams)  # a person at the master (teleop console)

    @property
    def bilateral(self) -> bool:
        """A master device held by an operator (master.kind = "device"), the slave estimating its wall."""
        return self.master.kind == "device"

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict with TOML key spellings (round-trips through :func:`from_dict`)."""
        return _to_dict(self)


# ----------------------------------------------------------------------------- loading


def _validate(s: Scenario) -> Scenario:
    """Cross-field checks that no single key can make."""
    check_run_size(s.run)
    ref = s.reference
    if ref.kind == "sines" and not (len(ref.amplitudes_m) == len(ref.frequencies_hz) == len(ref.phases_rad)):
        raise ScenarioError(
            "reference.amplitudes_m, reference.frequencies_hz and reference.phases_rad must have the same length"
        )
    if ref.kind == "csv" and not ref.csv_path:
        raise ScenarioError("reference.csv_path: required when reference.kind = 'csv'")
    for name in ("forward", "backward"):
        validate_delay(getattr(s.delay, name), f"delay.{name}")
    gd_t = s.dob.cutoff_rad_s * s.run.period_s
    if gd_t > 2.0 / 3.0:
        raise ScenarioError(
            f"dob.cutoff_rad_s: {s.dob.cutoff_rad_s} rad/s is above 2/(3 T) = {2 / (3 * s.run.period_s):.0f} rad/s, "
            "the highest cutoff the sampled DOB can realise at this rate (see slave/dob.py)"
        )
    window_ticks = s.link.playout_window_s * s.run.rate_hz
    if window_ticks > MAX_PLAYOUT_WINDOW_TICKS:
        raise ScenarioError(
            f"link.playout_window_s: {s.link.playout_window_s:g} s at run.rate_hz {s.run.rate_hz:g} is "
            f"{window_ticks:.0f} ticks, more than {MAX_PLAYOUT_WINDOW_TICKS}: the receivers' stream gate and playout "
            "buffer hold up to the window's ticks of packets; shorten the window or lower the rate")
    if s.run.metrics_start_s >= s.run.duration_s:
        raise ScenarioError("run.metrics_start_s: must be shorter than run.duration_s")
    validate_safety(s.safety)
    validate_faults(s.faults, s.run.duration_s)
    validate_bilateral(s, s.run.period_s)
    validate_console(s.console, s.safety, s.run.period_s)
    _validate_schedule(s)
    return s


def _validate_schedule(s: Scenario) -> None:
    for i, ch in enumerate(s.environment.schedule):
        where = f"environment.schedule[{i}]"
        if not s.environment.enabled:
            raise ScenarioError(f"{where}: the wall changes, but environment.enabled is false")
        if ch.time_s >= s.run.duration_s:
            raise ScenarioError(f"{where}.time_s: {ch.time_s} s is not within the run ({s.run.duration_s} s)")
        if ch.parameter != "wall_position_m" and ch.value < 0.0:
            raise ScenarioError(f"{where}.value: {ch.parameter} must be >= 0, got {ch.value}")


def from_dict(data: Mapping[str, Any], base: Scenario | None = None) -> Scenario:
    return _validate(_build(Scenario, data, "", base))


def parse_override(text: str) -> tuple[list[str], Any]:
    """``table.key=value`` with a TOML value (bare words are taken as strings)."""
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected table.key=value")
    path, raw = text.split("=", 1)
    keys = [k.strip() for k in path.strip().split(".")]
    if len(keys) < 2 or not all(keys):
        raise ScenarioError(f"--set {text!r}: expected table.key=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return keys, value


def apply_overrides(scenario: Scenario, overrides: list[str]) -> Scenario:
    patch: dict[str, Any] = {}
    for text in overrides:
        keys, value = parse_override(text)
        node = patch
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {text!r}: {k} is not a table")
        node[keys[-1]] = value
    return from_dict(patch, base=scenario)


def load_toml(path: str | Path) -> Scenario:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    data.setdefault("name", path.stem)
    # An experiment file (common.experiment) carries a [network] table beside the scenario; the
    # processes take the file as their scenario, so that table is not part of it (and is validated
    # by ``teleop config check``, not here).
    data.pop("network", None)
    try:
        return from_dict(data)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
