"""[dob], [cdob], [controller], [smc]: the observers' cutoffs and the control laws' gains.

    DOB/CDOB:  low-pass g / (s + g) with g = cutoff_rad_s
    master PD: a_ref = ff a_r + kp (x_r - x^) + kd (v_r - v^)
    SMC:       the paper's discrete-time sliding mode (alpha, beta, lambda, mu; slave/smc.py)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from common.params.schema import ScenarioError, _f, _non_negative, _positive

@dataclass(frozen=True)
class DobParams:
    enabled: bool = _f(True)
    cutoff_rad_s: float = _f(500.0, _positive)


def _history(v: float) -> str | None:
    return None if 0 < v <= 60.0 else "must be in (0, 60] s (a ring of that many ticks of the model's history)"


@dataclass(frozen=True)
class CdobParams:
    """The master's CDOB (master/cdob.py). ``lag_compensation``: take the slave state's departure from the
    nominal model at the command it played (its command_seq), kept for ``lag_history_s``, instead of at the
    model of now (the printed CDOB, docs/paper-notes.md). The compensation is gated by the slave's departure
    from the model, its peak |q_d - q_n[c]| released with the time constant ``lag_gate_release_s``: whole
    below ``lag_gate_full_m``, none above ``lag_gate_zero_m``, linear between; 1 m for both
    (the default) gates nothing a stage can do (docs/paper-notes.md: what a gate of 50 / 100 um buys).
    ``enabled = false``: no CDOB, the PD on the delayed slave state itself (x^ = q_d), the classical delayed PD the
    CDOB answers for (for teaching it: with the round trip in its loop the PD is unstable at the paper's gains)."""

    enabled: bool = _f(True)
    cutoff_rad_s: float = _f(500.0, _positive)
    lag_compensation: bool = _f(False)
    lag_history_s: float = _f(2.0, _history)
    lag_gate_full_m: float = _f(1.0, _positive)
    lag_gate_zero_m: float = _f(1.0, _positive)
    lag_gate_release_s: float = _f(0.25, _positive)


def validate_cdob(c: CdobParams) -> None:
    if not c.lag_gate_full_m <= c.lag_gate_zero_m:
        raise ScenarioError(f"cdob.lag_gate_full_m: must not exceed cdob.lag_gate_zero_m ({c.lag_gate_zero_m}), "
                            f"got {c.lag_gate_full_m}")


@dataclass(frozen=True)
class ControllerParams:
    """Master PD in acceleration units: a_ref = ff * a_r + kp (x_r - x^) + kd (v_r - v^)."""

    kp: float = _f(400.0, _non_negative)
    kd: float = _f(40.0, _non_negative)
    feedforward: bool = _f(True)


@dataclass(frozen=True)
class SmcParams:
    enabled: bool = _f(True)
    form: Literal["paper", "equivalent"] = _f("equivalent")
    injection: Literal["inside_dob", "outside_dob"] = _f("inside_dob")
    alpha: float = _f(5.0, _non_negative)
    beta: float = _f(1.0, _positive)
    lambda_: float = _f(10.0, _non_negative, toml_key="lambda")
    mu: float = _f(0.001, _non_negative)
