"""Simulated linear motor under a zero-order-hold current (the "true" plant of eq. 1-3).

    m x'' = K_t sat(i) - b x' - F_c sgn(x') - F_env(x, x') - F_ext(t)

integrated over each control period T in ``substeps`` steps of h = T / substeps: the velocity by
explicit Euler, the position by the trapezoid (exact for constant acceleration over h). Coulomb
friction follows Karnopp's stick-slip model: at rest the motor stays at rest while the other forces
stay within +-F_c, and a velocity that would cross zero within a sub-step stops at zero.
"""

from __future__ import annotations

from typing import cast

from common.params.motion import PlantParams
from drives.disturbance import ExternalForce
from drives.environment import KelvinVoigtWall, NoEnvironment
from drives.load import Load


class LinearMotor:
    __slots__ = ("x", "v", "m", "kt", "b", "fc", "i_max", "h", "n", "env", "ext", "f_env", "f_ext", "current_a",
                 "_wall")

    def __init__(self, p: PlantParams, period_s: float, environment: Load, external_force: Load):
        """``environment``: the load whose force_n(x, v) acts (drives/environment.py, or an operator's hand);
        ``external_force``: the load whose at(t) acts (drives/disturbance.py, or the operator's intention)."""
        self.x = p.initial_position_m
        self.v = 0.0
        self.m = p.mass_kg
        self.kt = p.force_constant_n_per_a
        self.b = p.viscous_n_s_per_m
        self.fc = p.coulomb_n
        self.i_max = p.current_limit_a
        self.n = p.substeps
        self.h = period_s / p.substeps
        self.env = environment
        self.ext = external_force
        self.f_env = 0.0
        self.f_ext = 0.0
        self.current_a = 0.0
        # The common case, a Kelvin-Voigt wall (or none) and no external force, runs an inlined copy of the
        # same arithmetic (_step_inline); the wall's parameters are read at each step (a wall may change).
        self._wall: str | None = None
        if isinstance(external_force, ExternalForce) and external_force.kind == "none":
            if type(environment) is KelvinVoigtWall:
                self._wall = "kelvin-voigt"
            elif type(environment) is NoEnvironment:
                self._wall = "none"

    def saturate(self, current_a: float) -> float:
        lim = self.i_max
        return lim if current_a > lim else (-lim if current_a < -lim else current_a)

    def step(self, current_a: float, t_s: float) -> None:
        """Advance from t_s to t_s + T with the (already saturated) current held constant."""
        if self._wall is not None:
            self._step_inline(current_a)
            return
        self.current_a = current_a
        x, v = self.x, self.v
        m, b, fc, h = self.m, self.b, self.fc, self.h
        f_drive = self.kt * current_a
        env, ext = self.env, self.ext
        f_env = 0.0
        f_ext = 0.0
        for s in range(self.n):
            f_env = env.force_n(x, v)
            f_ext = ext.at(t_s + s * h)
            fa = f_drive - b * v - f_env - f_ext
            if v > 0.0:
                v_new = v + (fa - fc) / m * h
                if v_new < 0.0:
                    v_new = 0.0
            elif v < 0.0:
                v_new = v + (fa + fc) / m * h
                if v_new > 0.0:
                    v_new = 0.0
            elif fa > fc:
                v_new = (fa - fc) / m * h
            elif fa < -fc:
                v_new = (fa + fc) / m * h
            else:
                v_new = 0.0
            x += 0.5 * (v + v_new) * h
            v = v_new
        self.x, self.v = x, v
        self.f_env = f_env
        self.f_ext = f_ext

    def _step_inline(self, current_a: float) -> None:
        """:meth:`step` for a Kelvin-Voigt wall or none and no external force, the wall's force_n and the
        external force inlined: the same operations in the same order (a zero external force is not
        subtracted: x - 0.0 is x), so the same floats, in a third of the time."""
        self.current_a = current_a
        x, v = self.x, self.v
        m, b, fc, h = self.m, self.b, self.fc, self.h
        f_drive = self.kt * current_a
        walled = self._wall != "none"  # (k a float either way: no boxed Optional read per sub-step)
        if walled:
            env = cast(KelvinVoigtWall, self.env)
            wall, k, c = env.wall_m, env.k, env.c
        else:
            wall, k, c = 0.0, 0.0, 0.0
        f_env = 0.0
        for _sub in range(self.n):  # (named: a loop variable called _ is boxed each pass)
            if not walled:
                fa = f_drive - b * v
            else:
                d = x - wall
                if d <= 0.0:
                    f_env = 0.0
                else:
                    f_env = k * d + c * v
                    if not f_env > 0.0:
                        f_env = 0.0
                fa = f_drive - b * v - f_env
            if v > 0.0:
                v_new = v + (fa - fc) / m * h
                if v_new < 0.0:
                    v_new = 0.0
            elif v < 0.0:
                v_new = v + (fa + fc) / m * h
                if v_new > 0.0:
                    v_new = 0.0
            elif fa > fc:
                v_new = (fa - fc) / m * h
            elif fa < -fc:
                v_new = (fa + fc) / m * h
            else:
                v_new = 0.0
            x += 0.5 * (v + v_new) * h
            v = v_new
        self.x, self.v = x, v
        self.f_env = f_env
        self.f_ext = 0.0
