"""Typed, frozen scenario parameters, loaded from TOML and validated on load.

Every quantity is in SI units and carries its unit in its name. The built-in defaults are the
"paper-like" parameter set of ``shared/paper/NOTES.md``. A scenario file only states what it
changes; an unknown table or key, a value of the wrong type or a value out of range is refused
with a :class:`ScenarioError` that names it (``plant.mass_kg: must be > 0, got -1``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping


class ScenarioError(ValueError):
    """A scenario table, key or value that cannot be used; the message names it."""


def _positive(v: float) -> str | None:
    return None if v > 0 else "must be > 0"


def _non_negative(v: float) -> str | None:
    return None if v >= 0 else "must be >= 0"


def _probability(v: float) -> str | None:
    return None if 0.0 <= v < 1.0 else "must be in [0, 1)"


def _check(check, toml_key: str | None = None):
    """Field metadata: a validator returning an error text, and the TOML spelling of the key."""
    meta: dict[str, Any] = {}
    if check is not None:
        meta["check"] = check
    if toml_key is not None:
        meta["toml_key"] = toml_key
    return meta


def _f(default, check=None, toml_key=None):
    return field(default=default, metadata=_check(check, toml_key))


@dataclass(frozen=True)
class RunParams:
    duration_s: float = _f(10.0, _positive)
    rate_hz: float = _f(1000.0, _positive)
    metrics_start_s: float = _f(1.0, _non_negative)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def ticks(self) -> int:
        return int(round(self.duration_s * self.rate_hz))


@dataclass(frozen=True)
class PlantParams:
    """True (simulated) slave linear motor."""

    mass_kg: float = _f(0.55, _positive)
    force_constant_n_per_a: float = _f(21.0, _positive)
    viscous_n_s_per_m: float = _f(3.0, _non_negative)
    coulomb_n: float = _f(0.5, _non_negative)
    current_limit_a: float = _f(15.0, _positive)
    encoder_resolution_m: float = _f(1e-6, _non_negative)
    substeps: int = _f(8, lambda v: None if 1 <= v <= 1000 else "must be in [1, 1000]")
    initial_position_m: float = _f(0.0)


@dataclass(frozen=True)
class NominalParams:
    """Nominal model a_n, K_n used by every controller and observer (eq. 1-2)."""

    mass_kg: float = _f(0.5, _positive)
    force_constant_n_per_a: float = _f(20.0, _positive)


@dataclass(frozen=True)
class EnvironmentParams:
    enabled: bool = _f(False)
    model: Literal["kelvin-voigt", "hunt-crossley"] = _f("kelvin-voigt")
    wall_position_m: float = _f(0.006)
    stiffness_n_per_m: float = _f(5000.0, _non_negative)
    damping_n_s_per_m: float = _f(20.0, _non_negative)
    hunt_crossley_exponent: float = _f(1.5, _positive)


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


@dataclass(frozen=True)
class CdobParams:
    cutoff_rad_s: float = _f(500.0, _positive)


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


@dataclass(frozen=True)
class ReferenceParams:
    """Master reference. Which keys apply depends on ``kind``; the others must stay unset.

    sines:    offset_m + sum_i amplitudes_m[i] sin(2 pi frequencies_hz[i] t + phases_rad[i])
    triangle: low_m -> high_m -> low_m, period_s
    step:     initial_m until step_time_s, then final_m
    chirp:    offset_m + amplitude_m sin(2 pi (f0 t + (f1 - f0) t^2 / (2 chirp_duration_s)))
    csv:      linear interpolation of columns time_s, position_m of csv_path
    """

    kind: Literal["sines", "triangle", "step", "chirp", "csv"] = _f("sines")
    offset_m: float = _f(0.003)
    amplitudes_m: tuple[float, ...] = _f((0.004, 0.003))
    frequencies_hz: tuple[float, ...] = _f((0.5, 1.3))
    phases_rad: tuple[float, ...] = _f((0.0, 1.0))
    low_m: float = _f(0.0)
    high_m: float = _f(0.010)
    period_s: float = _f(2.0, _positive)
    initial_m: float = _f(0.0)
    final_m: float = _f(0.005)
    step_time_s: float = _f(0.5, _non_negative)
    amplitude_m: float = _f(0.003)
    f0_hz: float = _f(0.1, _non_negative)
    f1_hz: float = _f(5.0, _non_negative)
    chirp_duration_s: float = _f(10.0, _positive)
    csv_path: str = _f("")


DELAY_KINDS = ("constant", "uniform")


@dataclass(frozen=True)
class DelayParams:
    """One direction's delay profile (see ``netem.profiles``).

    constant: every packet base_s; uniform: base_s + U(-spread_s, +spread_s) per packet.
    loss: Bernoulli drop probability. reorder: let jitter swap packets (off: a packet never
    leaves before its predecessor, so jitter stretches departures instead, as a FIFO link does).
    """

    kind: Literal["constant", "uniform"] = _f("constant")
    base_s: float = _f(0.1, _non_negative)
    spread_s: float = _f(0.0, _non_negative)
    loss: float = _f(0.0, _probability)
    seed: int = _f(1)
    reorder: bool = _f(False)


@dataclass(frozen=True)
class DelayPair:
    forward: DelayParams = field(default_factory=DelayParams)
    backward: DelayParams = field(default_factory=lambda: DelayParams(seed=2))


@dataclass(frozen=True)
class LinkParams:
    """Receiver design against jitter and loss (NOTES.md finding 3).

    playout: a delay regulator on each receiver: packet seq is used at local tick
      seq + (largest arrival offset seen in the last playout_window_s), so bounded jitter becomes
      a constant delay. Off: each side uses the newest packet that has arrived.
    reanchor: the virtual slave takes the master's nominal model state carried by each command
      instead of only double-integrating the received current (robust to loss and skips).
    """

    playout: bool = _f(True)
    playout_window_s: float = _f(5.0, _positive)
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
    delay: DelayPair = field(default_factory=DelayPair)
    link: LinkParams = field(default_factory=LinkParams)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict with TOML key spellings (round-trips through :func:`from_dict`)."""
        return _to_dict(self)


# ----------------------------------------------------------------------------- loading


def _toml_key(f: dataclasses.Field) -> str:
    return f.metadata.get("toml_key", f.name)


def _to_dict(obj) -> Any:
    if dataclasses.is_dataclass(obj):
        return {_toml_key(f): _to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return list(obj)
    return obj


def _convert(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ScenarioError(f"{where}: must be one of {', '.join(map(repr, allowed))}, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{where}: must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{where}: must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ScenarioError(f"{where}: must be finite, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: must be a string, got {value!r}")
        return value
    if origin is tuple:
        (item_tp, _ellipsis) = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{where}: must be a list, got {value!r}")
        return tuple(_convert(v, item_tp, f"{where}[{i}]") for i, v in enumerate(value))
    raise TypeError(f"unsupported parameter type {tp!r} at {where}")  # programming error


def _build(cls, table: Any, where: str, base=None):
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{where or 'scenario'}: must be a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {_toml_key(f): f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ScenarioError(
            f"unknown key {prefix}{unknown[0]} (known in {where or 'scenario'}: {', '.join(sorted(fields))})"
        )
    base = base if base is not None else cls()
    values = {}
    for key, f in fields.items():
        path = f"{where}.{key}" if where else key
        current = getattr(base, f.name)
        if key not in table:
            values[f.name] = current
            continue
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            values[f.name] = _build(tp, table[key], path, current)
            continue
        v = _convert(table[key], tp, path)
        check = f.metadata.get("check")
        if check is not None:
            problem = check(v)
            if problem:
                raise ScenarioError(f"{path}: {problem}, got {table[key]!r}")
        values[f.name] = v
    return cls(**values)


def _validate(s: Scenario) -> Scenario:
    """Cross-field checks that no single key can make."""
    ref = s.reference
    if ref.kind == "sines" and not (len(ref.amplitudes_m) == len(ref.frequencies_hz) == len(ref.phases_rad)):
        raise ScenarioError(
            "reference.amplitudes_m, reference.frequencies_hz and reference.phases_rad must have the same length"
        )
    if ref.kind == "csv" and not ref.csv_path:
        raise ScenarioError("reference.csv_path: required when reference.kind = 'csv'")
    for name in ("forward", "backward"):
        d: DelayParams = getattr(s.delay, name)
        if d.kind == "constant" and d.spread_s != 0.0:
            raise ScenarioError(f"delay.{name}.spread_s: must be 0 for kind 'constant' (use kind 'uniform')")
        if d.spread_s > d.base_s:
            raise ScenarioError(f"delay.{name}.spread_s: must not exceed base_s ({d.base_s}), got {d.spread_s}")
    gd_t = s.dob.cutoff_rad_s * s.run.period_s
    if gd_t > 2.0 / 3.0:
        raise ScenarioError(
            f"dob.cutoff_rad_s: {s.dob.cutoff_rad_s} rad/s is above 2/(3 T) = {2 / (3 * s.run.period_s):.0f} rad/s, "
            "the highest cutoff the sampled DOB can realise at this rate (see slave/dob.py)"
        )
    if s.run.metrics_start_s >= s.run.duration_s:
        raise ScenarioError("run.metrics_start_s: must be shorter than run.duration_s")
    return s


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
    try:
        return from_dict(data)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
