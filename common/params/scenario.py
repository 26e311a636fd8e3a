"""The scenario: every table of the parameters (common/params/*.py) in one typed, frozen record, loaded from TOML
and validated on load.

Every quantity is in SI units and carries its unit in its name. The built-in defaults are the
"paper-like" parameter set of ``docs/paper-notes.md``. A scenario file only states what it
changes; an unknown table or key, a value of the wrong type or a value out of range is refused
with a :class:`ScenarioError` that names it (``plant.mass_kg: must be > 0, got -1``).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from common.params.bilateral import (CalibrationParams, EstimatorParams, FeedbackParams, MasterParams,
                                     OperatorParams, validate_bilateral)
from common.params.console import ConsoleParams, validate_console
from common.params.control import CdobParams, ControllerParams, DobParams, SmcParams, validate_cdob
from common.params.environment import DisturbanceParams, EnvironmentParams
from common.params.faults import FaultsParams, validate_faults
from common.params.link import MAX_PLAYOUT_WINDOW_TICKS, DelayPair, LinkParams, validate_delay
from common.params.motion import NominalParams, PlantParams, ReferenceParams
from common.params.run import RunParams, check_run_size
from common.params.safety import DriveParams, SafetyParams, validate_safety
from common.params.schema import ScenarioError, build_table, _to_dict
from common.params.start import StartParams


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
    # bilateral (common/params/bilateral.py): kind "reference" and mode "none" are today's master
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
    validate_cdob(s.cdob)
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
    return _validate(build_table(Scenario, data, "", base))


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
    """A scenario file in TOML, or in JSON (``.json``: what ``teleop scenarios NAME`` prints, edited)."""
    path = Path(path)
    as_json = path.suffix == ".json"
    try:
        data = json.loads(path.read_text()) if as_json else tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise ScenarioError(f"{path}: not valid {'JSON' if as_json else 'TOML'}: {e}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: not a scenario (a table of tables)")
    data.setdefault("name", path.stem)
    # An experiment file (common.experiment) carries a [network] table beside the scenario; the
    # processes take the file as their scenario, so that table is not part of it (and is validated
    # by ``teleop config check``, not here).
    data.pop("network", None)
    try:
        return from_dict(data)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
