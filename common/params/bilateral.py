"""Typed, frozen parameters of the bilateral extension (issue 12): master device, operator, force
feedback, slave-side estimation and the free-motion calibration.

Tables (TOML spelling), SI units with the unit in the name, as in :mod:`common.params`:

    [master]          kind = "reference" (today's scripted master) | "device" (a second motor held by
                      the operator), acceleration_cutoff_rad_s (feed-forward filter of the device reference)
    [master.device]   the master device's true parameters (the keys of [plant])
    [master.nominal]  its nominal a_n, K_n (the keys of [nominal])
    [operator]        hand_mass_kg, hand_stiffness_n_per_m, hand_damping_n_s_per_m (intention: [reference]);
                      approach, approach_from_m, approach_speed_m_per_s (an exploratory approach)
    [feedback]        mode = "none" | "direct" | "model", the model-update bounds and the provisional wall
                      (master/feedback.py)
    [estimator]       reaction-force observer, contact detection, recursive least squares
                      (common/force_estimate.py, slave/environment_estimator.py)
    [calibration]     the free-motion calibration run that identifies the force model

They are fields of :class:`common.params.Scenario` (``scenario.master``, ``scenario.feedback``, ...),
loaded and validated with the rest of a scenario; the defaults (master.kind = "reference",
feedback.mode = "none") are today's scripted master, whose series do not change. :func:`bilateral_from_dict`
loads and validates the tables on their own, with the same error style (``feedback.mode: must be one
of ...``, ``unknown key operator.hand_mas_kg (known in operator: ...)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

from common.params.motion import NominalParams, PlantParams, ReferenceParams
from common.params.schema import ScenarioError, build_table, _f, _non_negative, _positive

MAX_SAMPLES = 1_000_000
SAMPLES_REASON = " (a count of estimator samples no run reaches, 1000 s of them at 1 kHz, is a mistake)"


def _forgetting(v: float) -> str | None:
    return None if 0.9 <= v <= 1.0 else "must be in [0.9, 1]"


def _open_unit(v: float) -> str | None:
    return None if 0.0 < v < 1.0 else "must be in (0, 1)"


@dataclass(frozen=True)
class MasterParams:
    """kind = "reference": the master runs the [reference] generator (today, the default).
    kind = "device": a second simulated motor, held by the operator, whose measured position is the
    reference; acceleration_cutoff_rad_s filters the device's second difference for the feed-forward."""

    kind: Literal["reference", "device"] = _f("reference")
    acceleration_cutoff_rad_s: float = _f(500.0, _positive)
    device: PlantParams = field(default_factory=PlantParams)
    nominal: NominalParams = field(default_factory=NominalParams)


@dataclass(frozen=True)
class OperatorParams:
    """The hand: mass rigidly on the device, spring-damper toward the intended trajectory.

    approach: an exploratory approach before the task (master/reference.ExploratoryApproach): to approach_from_m,
    on at approach_speed_m_per_s until the arm's force k_h (x_int - x) + b_h (v_int - v) reaches
    approach_feel_force_n (the wall felt) or it is approach_depth_m past approach_from_m (no wall felt so far: the
    operator gives up exploring; without force feedback the only end), back to approach_from_m and into the
    [reference] trajectory."""

    hand_mass_kg: float = _f(0.3, _non_negative)
    hand_stiffness_n_per_m: float = _f(1000.0, _positive)
    hand_damping_n_s_per_m: float = _f(20.0, _non_negative)
    approach: bool = _f(False)
    approach_from_m: float = _f(0.0)
    approach_speed_m_per_s: float = _f(0.002, _positive)
    approach_feel_force_n: float = _f(1.5, _positive)
    approach_depth_m: float = _f(0.0035, _positive)


@dataclass(frozen=True)
class FeedbackParams:
    """Force rendering on the master device (master/feedback.py).

    model mode: the rendered stiffness, damping and wall position move toward the latest received
    model at most at the *_rate_* values, and only as far as the energy budget allows; the budget
    (energy dissipated by the rendered environment and not yet spent) is capped at
    energy_budget_max_j. passivity_damping_max_n_s_per_m bounds the passivity controller's damping.

    provisional_wall: before the first model, a wall is rendered as soon as the slave's force estimates
    (on its states) have stayed at or above provisional_force_n for provisional_onset_s, at the slave's
    position of the first of them, with provisional_stiffness_n_per_m and provisional_damping_n_s_per_m,
    under the same rules as a received model (met where the device is, passive); the first model
    refines it. Dropped if the slave reports pushing in past it with less than half that force.

    direct_timeout_s: direct mode: no new slave state for longer than this (the backward link lost: the
    master stays linked on the peers' liveliness) and nothing is rendered, rather than the last force held
    against a wall the slave may have left.
    """

    mode: Literal["none", "direct", "model"] = _f("none")
    stiffness_rate_n_per_m_per_s: float = _f(50000.0, _positive)
    damping_rate_n_s_per_m_per_s: float = _f(500.0, _positive)
    wall_rate_m_per_s: float = _f(0.01, _positive)
    energy_budget_max_j: float = _f(0.001, _non_negative)
    stiffness_max_n_per_m: float = _f(100000.0, _positive)
    damping_max_n_s_per_m: float = _f(200.0, _non_negative)
    force_max_n: float = _f(100.0, _positive)
    passivity_damping_max_n_s_per_m: float = _f(100.0, _non_negative)
    provisional_wall: bool = _f(True)
    provisional_force_n: float = _f(0.6, _positive)
    provisional_onset_s: float = _f(0.005, _non_negative)
    provisional_stiffness_n_per_m: float = _f(20000.0, _positive)
    provisional_damping_n_s_per_m: float = _f(20.0, _non_negative)
    direct_timeout_s: float = _f(0.05, _positive)


@dataclass(frozen=True)
class EstimatorParams:
    """Slave-side reaction-force observer, contact detector and environment RLS.

    force_cutoff_rad_s: the observer's filter Q; coulomb_smoothing_m_per_s: s(v) = sat(v / this);
    contact_force_on_n / _off_n, contact_on_s / _off_s: the detector's thresholds and durations;
    forgetting_factor, initial_covariance (P_0 = this x I in scaled units), position_scale_m,
    velocity_scale_m_per_s: the RLS; min_speed_m_per_s: slower samples are not used (stiction);
    min_samples: samples before the estimate is valid; converged_*: the convergence test;
    change_threshold (in residual standard deviations), change_samples (memory of the mean error),
    noise_floor_n: the change detector; model_period_s: how often the model is sent to the master.
    """

    force_cutoff_rad_s: float = _f(200.0, _positive)
    coulomb_smoothing_m_per_s: float = _f(0.001, _positive)
    contact_force_on_n: float = _f(0.6, _positive)
    contact_force_off_n: float = _f(0.3, _positive)
    contact_on_s: float = _f(0.005, _non_negative)
    contact_off_s: float = _f(0.005, _non_negative)
    forgetting_factor: float = _f(0.998, _forgetting)
    initial_covariance: float = _f(1e4, _positive)
    position_scale_m: float = _f(1e-3, _positive)
    velocity_scale_m_per_s: float = _f(1e-2, _positive)
    min_speed_m_per_s: float = _f(0.003, _non_negative)
    min_samples: int = _f(50, lambda v: None if 3 <= v <= MAX_SAMPLES else f"must be in [3, {MAX_SAMPLES}]{SAMPLES_REASON}")
    converged_stiffness_rel_std: float = _f(0.01, _open_unit)
    converged_wall_std_m: float = _f(5e-5, _positive)
    change_threshold: float = _f(2.0, _positive)
    change_samples: int = _f(20, lambda v: None if 2 <= v <= MAX_SAMPLES else f"must be in [2, {MAX_SAMPLES}]{SAMPLES_REASON}")
    noise_floor_n: float = _f(0.05, _positive)
    model_period_s: float = _f(0.02, _positive)


@dataclass(frozen=True)
class CalibrationParams:
    """Free-motion calibration of the force model (slave/force_estimate.FreeMotionCalibration).

    Two free-motion runs of duration_s each along ``reference``; the second with payload_kg added to
    the moving mass. payload_kg = 0: a single run, the force constant taken as the nominal one.
    """

    payload_kg: float = _f(0.2, _non_negative)
    duration_s: float = _f(4.0, _positive)
    filter_cutoff_rad_s: float = _f(60.0, _positive)
    min_speed_m_per_s: float = _f(0.002, _non_negative)
    settle_s: float = _f(0.5, _non_negative)
    reference: ReferenceParams = field(default_factory=lambda: ReferenceParams(
        kind="sines", offset_m=0.0, amplitudes_m=(0.004, 0.002), frequencies_hz=(1.5, 4.0), phases_rad=(0.0, 0.0)))


@dataclass(frozen=True)
class BilateralParams:
    master: MasterParams = field(default_factory=MasterParams)
    operator: OperatorParams = field(default_factory=OperatorParams)
    feedback: FeedbackParams = field(default_factory=FeedbackParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    calibration: CalibrationParams = field(default_factory=CalibrationParams)


def validate_bilateral(b, period_s: float):
    """Cross-field checks that no single key can make; errors name the key. ``b``: a
    :class:`BilateralParams` or a :class:`common.params.Scenario` (which has the same tables). Returns ``b``."""
    e = b.estimator
    if e.contact_force_off_n >= e.contact_force_on_n:
        raise ScenarioError(f"estimator.contact_force_off_n: must be below contact_force_on_n "
                            f"({e.contact_force_on_n}) for hysteresis, got {e.contact_force_off_n}")
    if e.force_cutoff_rad_s * period_s > 2.0 / 3.0:
        raise ScenarioError(f"estimator.force_cutoff_rad_s: {e.force_cutoff_rad_s} rad/s is above 2/(3 T) = "
                            f"{2 / (3 * period_s):.0f} rad/s (the sampled observer's limit, slave/dob.py)")
    if e.model_period_s < period_s:
        raise ScenarioError(f"estimator.model_period_s: must be at least one period ({period_s} s), got {e.model_period_s}")
    if b.feedback.mode != "none" and b.master.kind != "device":
        raise ScenarioError(f"feedback.mode: {b.feedback.mode!r} needs master.kind = 'device' (a scripted master "
                            "has nothing to render a force on)")
    dev, nom = b.master.device, b.master.nominal
    peak = nom.force_constant_n_per_a * dev.current_limit_a
    if b.feedback.force_max_n > peak:
        raise ScenarioError(f"feedback.force_max_n: {b.feedback.force_max_n} N is more than the master device can "
                            f"produce (master.nominal.force_constant_n_per_a x master.device.current_limit_a = {peak:g} N)")
    c = b.calibration
    if c.settle_s >= c.duration_s:
        raise ScenarioError("calibration.settle_s: must be shorter than calibration.duration_s")
    ref = c.reference
    if ref.kind == "sines" and not (len(ref.amplitudes_m) == len(ref.frequencies_hz) == len(ref.phases_rad)):
        raise ScenarioError("calibration.reference.amplitudes_m, frequencies_hz and phases_rad must have the same length")
    return b


def bilateral_from_dict(data: Mapping[str, Any], period_s: float = 1e-3,
                        base: BilateralParams | None = None) -> BilateralParams:
    """The [master], [operator], [feedback], [estimator], [calibration] tables of a scenario."""
    return validate_bilateral(build_table(BilateralParams, data, "", base), period_s)
