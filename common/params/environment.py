"""[environment] and [disturbance]: the wall the slave touches (drives/environment.py) and its step changes,
and an external force besides it.

    Kelvin-Voigt:   F_e = K_e (x - x_w) + B_e v            while x > x_w (in contact), 0 otherwise
    Hunt-Crossley:  F_e = K_e d^n + B_e d^n v,  d = x - x_w
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from common.params.schema import _f, _non_negative, _positive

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
