"""Free-motion calibration of a motor's force model, run in the simulator before a bilateral experiment.

The slave's reaction-force observer and the master device's current both need the motor's force
model F = K_t I - m x'' - b x' - F_c s(x') (slave/force_estimate.py). It is identified as a user
would on the bench: the paper's slave loop (DOB, SMC, the master's PD through a zero-delay link)
moves the motor through free space along ``calibration.reference`` for ``calibration.duration_s``,
once as it is and once with ``calibration.payload_kg`` added to its moving mass, and
:class:`slave.force_estimate.FreeMotionCalibration` solves the least-squares problem on the encoder
positions and applied currents of both runs (with payload_kg = 0: one run, K_t taken as the motor's
nominal force constant). Everything else of the calibration runs is at the defaults of
:mod:`common.params` (the loop only has to move the motor; the identification does not depend on it).

A calibration depends only on (motor parameters, [calibration], the estimator's Coulomb smoothing,
the period, the nominal force constant when K_t is not identified) and is deterministic, so it is
computed once per process and kept (:func:`calibrate`, :func:`calibration_cache_clear`): the slave's
motor and the master device take a fraction of a second each, which every bilateral run and every
feedback mode of a comparison would otherwise pay again.

On a real drive the same two runs are made on the hardware (with the payload clamped on) and the
resulting ForceModel is given to the observer; in this project the simulated drive's own parameters
are what the runs move, so the figures of docs/bilateral.md are what such a bench calibration gives.
"""

from __future__ import annotations

import dataclasses

from common.params import PlantParams, Scenario, apply_overrides
from common.params_bilateral import CalibrationParams
from slave.force_estimate import ForceModel, FreeMotionCalibration

_CACHE: dict[tuple, ForceModel] = {}


def calibrate(plant: PlantParams, cal: CalibrationParams, coulomb_smoothing_m_per_s: float, period_s: float,
              nominal_force_constant_n_per_a: float) -> ForceModel:
    """The motor ``plant``'s force model from the free-motion runs of ``cal`` (cached)."""
    identify = cal.payload_kg > 0.0
    key = (plant, cal, coulomb_smoothing_m_per_s, period_s, None if identify else nominal_force_constant_n_per_a)
    model = _CACHE.get(key)
    if model is not None:
        return model
    from common.lockstep import simulate  # the simulator itself calibrates bilateral runs: imported late

    calib = FreeMotionCalibration.from_params(cal, period_s, coulomb_smoothing_m_per_s)
    for payload in ((0.0, cal.payload_kg) if identify else (0.0,)):
        s = Scenario(name="calibration", plant=dataclasses.replace(plant, mass_kg=plant.mass_kg + payload),
                     reference=cal.reference)
        s = apply_overrides(s, [f"run.duration_s={cal.duration_s!r}", "run.metrics_start_s=0",
                                "delay.forward.base_s=0.0", "delay.backward.base_s=0.0",
                                f"run.rate_hz={1.0 / period_s!r}"])
        r = simulate(s)
        calib.start_run(payload, plant.initial_position_m)
        for x, i in zip(r.series["x_encoder"].tolist(), r.series["current"].tolist()):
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
