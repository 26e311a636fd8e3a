"""Values that load but cannot mean what they say (issue 26): each gives a warning naming the limit.

On the resolved scenario (its dict, as every summary stores it), for a reference master (a device
master's positions are the operator's):

    travel   the reference's range (sines: offset_m -+ sum |amplitudes_m|, chirp: offset_m -+ |amplitude_m|,
             triangle: low_m .. high_m, step: initial_m, final_m) and plant.initial_position_m inside
             [safety.soft_min_m, safety.soft_max_m]: outside them the slave's limits stop it, the run is of
             the limits and not of the controller
    wall     environment.wall_position_m (enabled, and every scheduled wall_position_m) inside the soft
             limits: the slave can never reach a wall beyond them (the run has 0 N of contact)
    reach    (a reference master, the environment enabled) environment.wall_position_m beyond the top of the
             reference's range (above): the reference never reaches the wall, so the slave, which follows it,
             never touches it (0 N of contact in a run meant to be in contact)
    relay    each direction's delay (base_s + spread_s, a normal's base_s + 3 jitter_s, each schedule
             segment's) at most netem.limits.MAX_DELAY_S (10 s): the relay refuses a profile above it, so
             a real-time run of the scenario cannot be had; the simulator runs it

The verdict (common/lab/verdict.py) makes each a doubtful-run warning, so that ``teleop sim``, ``demo``,
``compare``, ``sweep`` and ``report`` all print it. Pure.
"""

from __future__ import annotations

from typing import Any, Mapping

MAX_DELAY_S = 10.0  # netem.limits.MAX_DELAY_S (tests/sim/test_verdicts.py checks they agree)


def _range(ref: Mapping[str, Any]) -> tuple[str, float, float] | None:
    kind = ref.get("kind")
    if kind == "sines":
        a = sum(abs(float(x)) for x in ref.get("amplitudes_m") or ())
        return "reference.offset_m -+ sum(reference.amplitudes_m)", float(ref["offset_m"]) - a, float(ref["offset_m"]) + a
    if kind == "chirp":
        a = abs(float(ref["amplitude_m"]))
        return "reference.offset_m -+ reference.amplitude_m", float(ref["offset_m"]) - a, float(ref["offset_m"]) + a
    if kind == "triangle":
        return "reference.low_m .. reference.high_m", float(ref["low_m"]), float(ref["high_m"])
    if kind == "step":
        lo, hi = sorted((float(ref["initial_m"]), float(ref["final_m"])))
        return "reference.initial_m, reference.final_m", lo, hi
    return None


def _delay_max(d: Mapping[str, Any]) -> list[tuple[str, float]]:
    kind = d.get("kind")
    if kind == "schedule":
        return [(f"segments[{i}]", float(s.get("base_s", 0.0)) + float(s.get("spread_s", 0.0)))
                for i, s in enumerate(d.get("segments") or ())]
    if kind == "trace":
        return []
    extra = 3.0 * float(d.get("jitter_s", 0.0)) if kind in ("normal", "paretonormal") else float(d.get("spread_s", 0.0))
    return [("base_s", float(d.get("base_s", 0.0)) + extra)]


def plausibility_warnings(scenario: Mapping[str, Any] | None) -> list[str]:
    sc = scenario if isinstance(scenario, Mapping) else {}
    out: list[str] = []
    safety = sc.get("safety") or {}
    lo, hi = safety.get("soft_min_m"), safety.get("soft_max_m")
    travel = (f"the slave's travel, safety.soft_min_m = {lo:g} m .. safety.soft_max_m = {hi:g} m"
              if lo is not None and hi is not None else "")
    if travel:
        lo, hi = float(lo), float(hi)
        if (sc.get("master") or {}).get("kind", "reference") == "reference":
            r = _range(sc.get("reference") or {})
            if r is not None and (r[1] < lo or r[2] > hi):
                out.append(f"implausible scenario: the reference spans {r[1]:g} .. {r[2]:g} m ({r[0]}), outside {travel}")
        x0 = (sc.get("plant") or {}).get("initial_position_m")
        if x0 is not None and not lo <= float(x0) <= hi:
            out.append(f"implausible scenario: plant.initial_position_m = {float(x0):g} m is outside {travel}")
        env = sc.get("environment") or {}
        if env.get("enabled"):
            walls = [("environment.wall_position_m", env.get("wall_position_m"))]
            walls += [(f"environment.schedule[{i}] wall_position_m", e.get("value"))
                      for i, e in enumerate(env.get("schedule") or ()) if e.get("parameter") == "wall_position_m"]
            for name, x in walls:
                if x is not None and not lo <= float(x) <= hi:
                    out.append(f"implausible scenario: {name} = {float(x):g} m is outside {travel}: the slave can "
                               "never reach the wall (no contact; positions are in metres)")
            x_w = env.get("wall_position_m")
            r = _range(sc.get("reference") or {}) if (sc.get("master") or {}).get("kind", "reference") == "reference" \
                else None
            start = float(x0) if x0 is not None else -float("inf")  # a slave that starts in the wall touches it
            if r is not None and x_w is not None and lo <= float(x_w) <= hi and float(x_w) > max(r[2], start) \
                    and not env.get("schedule"):
                out.append(f"implausible scenario: environment.wall_position_m = {float(x_w):g} m is beyond the "
                           f"reference's reach (at most {r[2]:g} m: {r[0]}): the slave never touches the wall "
                           "(no contact; disable [environment] for free motion)")
    for direction in ("forward", "backward"):
        d = (sc.get("delay") or {}).get(direction) or {}
        for where, v in _delay_max(d):
            if v > MAX_DELAY_S:
                out.append(f"implausible scenario: delay.{direction}.{where} asks for up to {v:g} s, above what the "
                           f"relay can apply (netem/limits.py MAX_DELAY_S = {MAX_DELAY_S:g} s): a real-time run "
                           "refuses it, only the simulator runs it")
    return out
