"""The bilateral tables load typed, with the defaults, and refuse bad input with a message naming the key."""

import pytest

from common.params.schema import ScenarioError
from common.params.bilateral import BilateralParams, bilateral_from_dict


def test_defaults():
    b = bilateral_from_dict({})
    assert b == BilateralParams()
    assert b.master.kind == "reference" and b.feedback.mode == "none"  # today's behaviour by default
    assert b.master.device.mass_kg == 0.55 and b.master.nominal.force_constant_n_per_a == 20.0
    assert (b.operator.hand_mass_kg, b.operator.hand_stiffness_n_per_m, b.operator.hand_damping_n_s_per_m) == (0.3, 1000.0, 20.0)
    assert b.estimator.contact_force_off_n < b.estimator.contact_force_on_n


def test_nested_tables_and_values():
    b = bilateral_from_dict({
        "master": {"kind": "device", "device": {"mass_kg": 0.8}, "nominal": {"mass_kg": 0.7}},
        "operator": {"hand_stiffness_n_per_m": 500},
        "feedback": {"mode": "model", "wall_rate_m_per_s": 0.02},
        "estimator": {"forgetting_factor": 0.99},
        "calibration": {"payload_kg": 0.0, "reference": {"amplitudes_m": [0.003], "frequencies_hz": [2.0],
                                                         "phases_rad": [0.0]}},
    })
    assert b.master.device.mass_kg == 0.8 and b.master.device.force_constant_n_per_a == 21.0
    assert b.master.nominal.mass_kg == 0.7
    assert b.operator.hand_stiffness_n_per_m == 500.0 and isinstance(b.operator.hand_stiffness_n_per_m, float)
    assert b.feedback.mode == "model" and b.feedback.wall_rate_m_per_s == 0.02
    assert b.calibration.reference.amplitudes_m == (0.003,)


@pytest.mark.parametrize("data, message", [
    ({"master": {"kind": "robot"}}, "master.kind: must be one of"),
    ({"operator": {"hand_mas_kg": 1.0}}, "unknown key operator.hand_mas_kg"),
    ({"operator": {"hand_stiffness_n_per_m": 0}}, "operator.hand_stiffness_n_per_m: must be > 0"),
    ({"feedback": {"mode": "wave"}}, "feedback.mode: must be one of"),
    ({"estimator": {"forgetting_factor": 0.5}}, "estimator.forgetting_factor: must be in [0.9, 1]"),
    ({"estimator": {"contact_force_off_n": 2.0}}, "estimator.contact_force_off_n: must be below"),
    ({"estimator": {"force_cutoff_rad_s": 900.0}}, "estimator.force_cutoff_rad_s"),
    ({"estimator": {"model_period_s": 1e-4}}, "estimator.model_period_s"),
    ({"feedback": {"mode": "direct"}}, "feedback.mode: 'direct' needs master.kind = 'device'"),
    ({"master": {"kind": "device"}, "feedback": {"force_max_n": 1000.0}}, "feedback.force_max_n"),
    ({"master": {"device": {"mass_kg": -1}}}, "master.device.mass_kg: must be > 0"),
    ({"calibration": {"settle_s": 10.0}}, "calibration.settle_s"),
    ({"calibration": {"reference": {"amplitudes_m": [0.001, 0.002, 0.003]}}}, "calibration.reference.amplitudes_m"),
])
def test_refused_with_the_key_named(data, message):
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        bilateral_from_dict(data)
