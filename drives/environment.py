"""Contact models of the environment the slave touches. They push, never pull.

Penetration delta = x - x_wall (> 0 in contact), rate delta' = x'.

    Kelvin-Voigt:   F = max(0, k delta + c delta')
    Hunt-Crossley:  F = max(0, k delta^n + c delta^n delta')        (no damping jump at contact)
"""

from __future__ import annotations

from common.params.environment import EnvironmentParams
from drives.load import Load


class Environment(Load):
    """F_env(x, x') of one contact model (the load's state-dependent part, drives/load.py)."""

    __slots__ = ()

    def force_n(self, x: float, v: float) -> float:
        raise NotImplementedError


class KelvinVoigtWall(Environment):
    __slots__ = ("wall_m", "k", "c")

    def __init__(self, p: EnvironmentParams):
        self.wall_m = p.wall_position_m
        self.k = p.stiffness_n_per_m
        self.c = p.damping_n_s_per_m

    def force_n(self, x: float, v: float) -> float:
        d = x - self.wall_m
        if d <= 0.0:
            return 0.0
        f = self.k * d + self.c * v
        return f if f > 0.0 else 0.0


class HuntCrossleyWall(Environment):
    __slots__ = ("wall_m", "k", "c", "n")

    def __init__(self, p: EnvironmentParams):
        self.wall_m = p.wall_position_m
        self.k = p.stiffness_n_per_m
        self.c = p.damping_n_s_per_m
        self.n = p.hunt_crossley_exponent

    def force_n(self, x: float, v: float) -> float:
        d = x - self.wall_m
        if d <= 0.0:
            return 0.0
        dn = d**self.n
        f = self.k * dn + self.c * dn * v
        return f if f > 0.0 else 0.0


class NoEnvironment(Environment):
    __slots__ = ()

    def force_n(self, x: float, v: float) -> float:
        return 0.0


def make_environment(p: EnvironmentParams) -> Environment:
    if not p.enabled:
        return NoEnvironment()
    if p.model == "hunt-crossley":
        return HuntCrossleyWall(p)
    return KelvinVoigtWall(p)
