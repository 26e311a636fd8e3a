"""Free-motion calibration of a motor's force model, a run on its drive before a bilateral experiment.

The slave's reaction-force observer and the master device's current both need the motor's force
model F = K_t I - m x'' - b x' - F_c s(x') (common/force_estimate.py). It is identified as a user
would on the bench: the paper's slave loop (DOB, SMC, the master's PD through a zero-delay link: the
two stations, master/station.py and slave/station.py, stepped together by :func:`free_motion_run`, which
reads and writes the motor through its drive interface, drives/interface.MotorDrive) moves the motor
through free space along ``calibration.reference`` for ``calibration.duration_s``,
once as it is and once with ``calibration.payload_kg`` added to its moving mass, and
:class:`common.force_estimate.FreeMotionCalibration` solves the least-squares problem on the encoder
positions and applied currents of both runs (with payload_kg = 0: one run, K_t taken as the motor's
nominal force constant). Everything else of the calibration runs is at the defaults of
:mod:`common.params` (the loop only has to move the motor; the identification does not depend on it).

A calibration depends only on (motor parameters, [calibration], the estimator's Coulomb smoothing,
the period, the nominal force constant when K_t is not identified) and is deterministic, so it is
computed once per process and kept (:func:`calibrate`, :func:`calibration_cache_clear`): the slave's
motor and the master device each take a few hundred thousand control ticks, which every bilateral
run and every feedback mode of a comparison would otherwise pay again.

On a real drive the same two runs are made on the hardware (:func:`free_motion_run` on that drive, with
the payload clamped on) and the resulting ForceModel is given to the observer; in this project the
simulated drive (drives/simulated.py) on the motor's parameters is what the runs move, so the figures of
docs/bilateral.md are what such a bench calibration gives.
"""

from __future__ import annotations

import dataclasses
from typing import Final

from common.messages import StateMessage
from common.params.motion import PlantParams
from common.params import Scenario, apply_overrides
from common.params.bilateral import CalibrationParams
from drives.interface import MotorDrive
from drives.simulated import slave_motor
from master.station import MasterInputs, MasterStation
from master.supervisor import MasterSupervisor
from netem.delay_line import DelayLine
from common.force_estimate import ForceModel, FreeMotionCalibration
from slave.station import SlaveInputs, SlaveStation
from slave.supervisor import SlaveSupervisor

_CACHE: dict[tuple, ForceModel] = {}
_EPOCH: Final = 1


def calibration_scenario(plant: PlantParams, cal: CalibrationParams, period_s: float,
                         payload_kg: float = 0.0) -> Scenario:
    """The scenario of one free-motion run: ``plant`` with ``payload_kg`` added to its moving mass, moved
    along ``cal.reference`` for ``cal.duration_s`` through a zero-delay link, everything else at the
    defaults."""
    s = Scenario(name="calibration", plant=dataclasses.replace(plant, mass_kg=plant.mass_kg + payload_kg),
                 reference=cal.reference)
    return apply_overrides(s, [f"run.duration_s={cal.duration_s!r}", "run.metrics_start_s=0",
                               "delay.forward.base_s=0.0", "delay.backward.base_s=0.0",
                               f"run.rate_hz={1.0 / period_s!r}"])


def free_motion_run(s: Scenario, drive: MotorDrive) -> tuple[list[float], list[float]]:
    """The encoder positions and applied currents of the free-motion run ``s`` on ``drive`` (tick by tick:
    the master station's command goes to the slave station on the same tick, its state back to the master
    on the next, through delay lines on ``s``'s link profiles)."""
    T = s.run.period_s
    master = MasterStation(s, MasterSupervisor(s, epoch=_EPOCH))
    slave = SlaveStation(s, SlaveSupervisor(s, epoch=_EPOCH), drive)
    fwd, bwd = DelayLine(s.delay.forward), DelayLine(s.delay.backward)
    node = slave.supervisor.node
    x_enc: list[float] = []
    current: list[float] = []
    for k in range(s.run.ticks):
        t = k * T
        msg, _ = master.tick(k, MasterInputs(bwd.deliver(t), [], [], True))
        if msg is not None:
            fwd.send(t, msg)
        out, _ = slave.tick(k, SlaveInputs(fwd.deliver(t), [], True))
        bwd.send(t, StateMessage(k, _EPOCH, t, out.mode, out.latch, out.state))
        x_enc.append(node.position_encoder_m)
        current.append(node.current_a)
    return x_enc, current


def calibrate(plant: PlantParams, cal: CalibrationParams, coulomb_smoothing_m_per_s: float, period_s: float,
              nominal_force_constant_n_per_a: float) -> ForceModel:
    """The motor ``plant``'s force model from the free-motion runs of ``cal`` on its simulated drive (cached)."""
    identify = cal.payload_kg > 0.0
    key = (plant, cal, coulomb_smoothing_m_per_s, period_s, None if identify else nominal_force_constant_n_per_a)
    model = _CACHE.get(key)
    if model is not None:
        return model
    calib = FreeMotionCalibration.from_params(cal, period_s, coulomb_smoothing_m_per_s)
    for payload in ((0.0, cal.payload_kg) if identify else (0.0,)):
        s = calibration_scenario(plant, cal, period_s, payload)
        x_enc, current = free_motion_run(s, slave_motor(s))
        calib.start_run(payload, plant.initial_position_m)
        for x, i in zip(x_enc, current):
            calib.step(x, i)
    model = calib.solve(None if identify else nominal_force_constant_n_per_a)
    _CACHE[key] = model
    return model


def slave_force_model(s: Scenario) -> ForceModel:
    """The slave motor's calibrated force model (``[plant]``, nominal K_n)."""
    return calibrate(s.plant, s.calibration, s.estimator.coulomb_smoothing_m_per_s, s.run.period_s,
                     s.nominal.force_constant_n_per_a)


def device_force_model(s: Scenario) -> ForceModel:
    """The master device's calibrated force model (``[master.device]`` without the operator's hand)."""
    return calibrate(s.master.device, s.calibration, s.estimator.coulomb_smoothing_m_per_s, s.run.period_s,
                     s.master.nominal.force_constant_n_per_a)


def calibration_cache_clear() -> None:
    _CACHE.clear()
