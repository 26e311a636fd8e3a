"""The simulated linear motor behind the drive interface (drives/interface.py): plant, wall, disturbance, encoder.

With the current setpoint I_w written at tick k_w (time t_w = k_w T) and held (zero-order hold):

    write(t_w, I_w, enabled):  I = sat(I_w) if enabled and no fault latched, else 0;
                               the plant is integrated over [t_w, t_w + T] under I at once
    read(t):                   the plant is integrated on, period by period, from where it is to t, still
                               under I: a controller that was not run for a while (a stalled process) finds
                               the motor where the held current took it, as a real drive would. From
                               t_w + W on (W: drive.setpoint_watchdog_s) the drive latches the fault
                               "setpoint_timeout" and the current is 0 (torque off) until reset_fault().
                               Returns (t, x_enc(t), fault).

On every tick the loop runs on time this is exactly the old lockstep order (encoder at t_k, plant
stepped over [t_k, t_{k+1}] under the current computed at t_k), so series are unchanged. Times are
whole ticks (t = k T); the plant's sub-steps keep their clock tick * T.

An encoder that sticks (the ``encoder_stuck`` faults of ``[[faults.events]]``, the slave's motor only): over
each window of ticks [k_0, k_1) the reading is the one of tick k_0, whatever the axis does.

Wall changes (``[[environment.schedule]]``, the scenario's own wall only): a change due at time
t_c takes effect for the first period that starts at or after t_c (tick ceil(t_c / T)).

What the drive drives is given by its arguments (the plant, the rate, the watchdog, the two loads):
:func:`slave_motor` builds the slave's motor (``[plant]``, the ``[environment]`` wall, the ``[disturbance]``); the
master device (master/haptic.py, ``device_drive``) is the same drive on ``[master.device]`` with the operator's hand as its
environment and external force.

The attributes ``position_m``, ``velocity_m_per_s``, ``environment_force_n`` and ``current_a`` are the
simulation's ground truth, for recording; a controller never reads them (it gets ``read()``).
"""

from __future__ import annotations

import math
from typing import ClassVar

from common.params.motion import PlantParams
from common.params import Scenario
from common.params.ticks import first_tick_at
from drives.disturbance import ExternalForce
from drives.encoder import Encoder
from drives.environment import make_environment
from drives.interface import FAULT_SETPOINT_TIMEOUT, DriveFeedback
from drives.load import Load
from drives.plant import LinearMotor



class SimulatedDrive:
    __slots__ = ("plant", "encoder", "period_s", "_tick", "_held", "_write_tick", "_watchdog_ticks", "fault",
                 "trips", "held_ticks", "_changes", "_stuck", "_stuck_reading")

    def __init__(self, plant: PlantParams, period_s: float, setpoint_watchdog_s: float, environment: Load,
                 external_force: Load, wall_changes: list[tuple[int, str, float]] | None = None,
                 encoder_stuck: list[tuple[int, int]] | None = None):
        """``plant``: the motor's true parameters; ``environment``: the load whose ``force_n(x, v)`` acts;
        ``external_force``: the load whose ``at(t)`` acts (drives/load.py); ``setpoint_watchdog_s``: W above;
        ``wall_changes``: (tick, parameter, value) in time order, of ``environment`` (:func:`slave_motor`);
        ``encoder_stuck``: the windows [k_0, k_1) in which the encoder reports the reading of k_0."""
        T = period_s
        self.period_s = T
        self._changes: list[tuple[int, str, float]] = list(wall_changes) if wall_changes else []
        self.plant = LinearMotor(plant, T, environment, external_force)
        self.encoder = Encoder(plant.encoder_resolution_m)
        self._tick = 0  # the plant's state is at t = _tick T
        self._held = 0.0
        self._write_tick = -1  # tick of the last write (-1: none yet; an int, not None: no object per write)
        self._watchdog_ticks = max(1, first_tick_at(setpoint_watchdog_s, T))
        self.fault: str | None = None  # the latched fault (drives/interface.py)
        self.trips = 0  # setpoint watchdog trips
        self.held_ticks = 0  # periods integrated under a held current without a new write (a stalled controller)
        self._stuck: list[tuple[int, int]] = list(encoder_stuck) if encoder_stuck else []
        self._stuck_reading = math.nan  # the reading the encoder is stuck at (NaN: not stuck)

    # ----------------------------------------------------------------------------- interface

    def read(self, time_s: float) -> DriveFeedback:
        k = round(time_s / self.period_s)
        position = self.sample(time_s)
        return DriveFeedback(k * self.period_s, position, self.fault)

    def sample(self, time_s: float) -> float:
        """What :meth:`read` gives as its position, without the feedback object (its fault: :attr:`fault`,
        read after this): for the stations, which sample a simulated drive natively every tick."""
        k = round(time_s / self.period_s)
        if k > self._tick:
            self._advance(k)
        if self._stuck:
            return self._stuck_sample(k)
        return self.encoder.read(self.plant.x)

    def _stuck_sample(self, k: int) -> float:
        x = self.encoder.read(self.plant.x)
        for k0, k1 in self._stuck:
            if k0 <= k < k1:
                if math.isnan(self._stuck_reading):
                    self._stuck_reading = x
                return self._stuck_reading
        self._stuck_reading = math.nan
        return x

    def write(self, time_s: float, current_a: float, enabled: bool = True) -> None:
        k = round(time_s / self.period_s)
        if k > self._tick:
            self._advance(k)
        self._write_tick = k
        if enabled and self.fault is None:
            self._held = self.plant.saturate(current_a)
        else:
            self._held = 0.0
        if self._changes and self._changes[0][0] <= k:
            self._change_wall(k)
        self.plant.step(self._held, k * self.period_s)
        self._tick = k + 1

    def reset_fault(self) -> None:
        self.fault = None

    # ----------------------------------------------------------------------------- simulation

    def _advance(self, k: int) -> None:
        """Integrate the periods [_tick, k) under the held current (the controller did not write)."""
        plant, T, wd = self.plant, self.period_s, self._watchdog_ticks
        j = self._tick
        while j < k:
            if self._write_tick >= 0 and self.fault is None and j - self._write_tick >= wd:
                self.fault = FAULT_SETPOINT_TIMEOUT
                self.trips += 1
                self._held = 0.0
            if self._changes and self._changes[0][0] <= j:
                self._change_wall(j)
            plant.step(self._held, j * T)
            j += 1
        self.held_ticks += k - self._tick
        self._tick = k

    _ATTRIBUTE: ClassVar[dict[str, str]] = {"stiffness_n_per_m": "k", "damping_n_s_per_m": "c", "wall_position_m": "wall_m"}

    def _change_wall(self, k: int) -> None:
        """The wall changes due by the period starting at tick k."""
        env, changes = self.plant.env, self._changes
        while changes and changes[0][0] <= k:
            _k, name, value = changes.pop(0)
            setattr(env, self._ATTRIBUTE[name], value)

    @property
    def position_m(self) -> float:
        return self.plant.x

    @property
    def velocity_m_per_s(self) -> float:
        return self.plant.v

    @property
    def environment_force_n(self) -> float:
        return self.plant.f_env

    @property
    def current_a(self) -> float:
        return self._held


def slave_motor(s: Scenario) -> SimulatedDrive:
    """The slave's motor: ``[plant]`` against the ``[environment]`` wall with its ``[[environment.schedule]]``
    changes (each due at the first tick at or after its time; same-time changes in file order), under the
    ``[disturbance]``, at the run's rate, with ``[drive]``'s setpoint watchdog and the ``encoder_stuck`` windows of
    ``[[faults.events]]``."""
    T = s.run.period_s
    due = sorted(s.environment.schedule, key=lambda c: c.time_s)  # stable: same-time entries in file order
    changes: list[tuple[int, str, float]] = [(first_tick_at(c.time_s, T), c.parameter, c.value) for c in due]
    stuck = [(first_tick_at(e.start_s, T), first_tick_at(e.start_s + e.duration_s, T))
             for e in s.faults.events if e.kind == "encoder_stuck"]
    return SimulatedDrive(s.plant, T, s.drive.setpoint_watchdog_s, make_environment(s.environment),
                          ExternalForce(s.disturbance), changes, stuck)
