"""The motor, nominal-model and reference tables: ``[plant]``, ``[nominal]``, ``[reference]``.

They are apart from common/params/ because the bilateral tables (common/params/bilateral.py: the master
device is a motor, the calibration moves it along a reference) build on them and common.params builds its
Scenario on those: each module imports only the ones under it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from common.params.schema import _f, _non_negative, _positive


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
