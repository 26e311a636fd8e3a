"""Words for what a run ran: its delay profiles, environment and SMC, from the resolved scenario (a dict).

Everything takes the plain dict form (``Scenario.to_dict()``, as stored in a recording) or a relay's
one-line profile spec, and returns text; a missing or unreadable part is "unknown", never a default
that the run may not have had.

    describe_delay({"kind": "uniform", "base_s": 0.1, "spread_s": 0.02, "loss": 0.01})
        -> "uniform 100 ms ± 20 ms, 1 % loss"
    describe_delay({"kind": "schedule", "segments": [{"start_s": 0, "base_s": 0.05, "ramp": True},
                                                     {"start_s": 5, "base_s": 0.2}]})
        -> "schedule: from 0 s constant 50 ms, ramping to; from 5 s constant 200 ms"
"""

from __future__ import annotations

from typing import Any, Mapping

UNKNOWN = "unknown"
JITTER_KINDS = ("normal", "pareto", "paretonormal")


def _ms(x: Any) -> str:
    return f"{1e3 * float(x):g} ms"


def _pct(x: Any) -> str:
    return f"{100 * float(x):g} %"


def _shape(d: Mapping[str, Any]) -> str:
    kind = d.get("kind", "constant")
    base = d.get("base_s", 0.1)
    if kind == "uniform":
        return f"uniform {_ms(base)} ± {_ms(d.get('spread_s', 0.0))}"
    if kind in JITTER_KINDS:
        return f"{kind} {_ms(base)}, std {_ms(d.get('jitter_s', 0.0))}"
    return f"constant {_ms(base)}"


def describe_delay(d: Mapping[str, Any] | None) -> str:
    """One direction's profile (the keys of common.params.DelayParams) in words."""
    if not isinstance(d, Mapping) or not d:
        return UNKNOWN
    kind = d.get("kind", "constant")
    if kind == "schedule":
        segs = d.get("segments") or []
        parts = []
        for seg in segs:
            text = f"from {float(seg.get('start_s', 0.0)):g} s {_shape(seg)}"
            if seg.get("loss"):
                text += f", {_pct(seg['loss'])} loss"
            if seg.get("ramp"):
                text += ", ramping to"
            parts.append(text)
        text = "schedule: " + "; ".join(parts) if parts else "schedule (no segments)"
    elif kind == "trace":
        text = f"trace {d.get('trace_path') or '?'}" + (" (looped)" if d.get("trace_loop", True) else "")
    else:
        text = _shape(d)
    if d.get("correlation"):
        text += f", correlation {float(d['correlation']):g}"
    if d.get("loss_model") == "gilbert-elliott":
        text += (f", Gilbert-Elliott loss p={float(d.get('ge_p', 0.0)):g} r={float(d.get('ge_r', 1.0)):g}"
                 f" loss_good={float(d.get('ge_loss_good', 0.0)):g} loss_bad={float(d.get('ge_loss_bad', 1.0)):g}")
    elif d.get("loss"):
        text += f", {_pct(d['loss'])} loss"
    if d.get("duplicate"):
        text += f", {_pct(d['duplicate'])} duplicated"
    if d.get("reorder"):
        text += ", reordering"
    return text


def describe_spec(spec: str) -> str:
    """A relay's one-line profile spec in words (the spec itself if it cannot be read here)."""
    try:
        import dataclasses

        from netem.profile_spec import parse_profile_spec

        return describe_delay(dataclasses.asdict(parse_profile_spec(spec)))
    except Exception:
        return spec


def describe_environment(scenario: Mapping[str, Any] | None) -> str:
    env = scenario.get("environment") if isinstance(scenario, Mapping) else None
    if not isinstance(env, Mapping):
        return UNKNOWN
    if not env.get("enabled", False):
        return "none (free motion)"
    return (f"{env.get('model', 'kelvin-voigt')} wall at {1e3 * float(env.get('wall_position_m', 0.0)):g} mm, "
            f"{float(env.get('stiffness_n_per_m', 0.0)):g} N/m, {float(env.get('damping_n_s_per_m', 0.0)):g} N s/m")


def describe_smc(scenario: Mapping[str, Any] | None) -> str:
    smc = scenario.get("smc") if isinstance(scenario, Mapping) else None
    if not isinstance(smc, Mapping):
        return UNKNOWN
    if not smc.get("enabled", True):
        return "off (uncompensated: DOB and CDOB only)"
    return f"on ({smc.get('form', '?')} form, {smc.get('injection', '?').replace('_', ' ')})"


def nominal_delay_s(d: Mapping[str, Any] | None) -> float | None:
    """A profile's delay at its start (base_s; a schedule's first segment); None for a trace or unknown."""
    if not isinstance(d, Mapping):
        return None
    kind = d.get("kind", "constant")
    if kind == "trace":
        return None
    if kind == "schedule":
        segs = d.get("segments") or []
        return float(segs[0].get("base_s", 0.1)) if segs else None
    return float(d.get("base_s", 0.1))
