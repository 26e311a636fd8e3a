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
    no wall  [environment] not enabled while its wall is set otherwise than the defaults: the run is in free
             motion (the default has no wall), which a file that sets a wall did not mean
    stage    plant.mass_kg and plant.force_constant_n_per_a within a factor MISMATCH_FACTOR of the nominal
             model's: the DOB and the SMC answer for a stage unlike its model by tens of %, not by orders of
             magnitude (a unit off: grams for kilograms)
    lag      with cdob.lag_compensation, the round trip (both directions' largest delay, above) within
             cdob.lag_history_s: the history holds no state's command beyond it, so the option does nothing

The verdict (common/lab/verdict.py) makes each a doubtful-run warning, so that ``teleop sim``, ``demo``,
``compare``, ``sweep`` and ``report`` all print it. Pure.
"""

from __future__ import annotations

from typing import Any, Mapping

MAX_DELAY_S = 10.0  # netem.limits.MAX_DELAY_S (tests/sim/test_verdicts.py checks they agree)
MISMATCH_FACTOR = 3.0  # plant against nominal (the mismatched stages studied are within 1.6x)
_WALL_KEYS = ("model", "wall_position_m", "stiffness_n_per_m", "damping_n_s_per_m", "hunt_crossley_exponent")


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
    round_trip = 0.0
    for direction in ("forward", "backward"):
        d = (sc.get("delay") or {}).get(direction) or {}
        most = 0.0
        for where, v in _delay_max(d):
            most = max(most, v)
            if v > MAX_DELAY_S:
                out.append(f"implausible scenario: delay.{direction}.{where} asks for up to {v:g} s, above what the "
                           f"relay can apply (netem/limits.py MAX_DELAY_S = {MAX_DELAY_S:g} s): a real-time run "
                           "refuses it, only the simulator runs it")
        round_trip += most
    out += _environment_unused(sc.get("environment") or {})
    out += _stage_mismatch(sc.get("plant") or {}, sc.get("nominal") or {})
    cdob = sc.get("cdob") or {}
    history = cdob.get("lag_history_s")
    if cdob.get("lag_compensation") and isinstance(history, (int, float)) and round_trip > float(history):
        out.append(f"implausible scenario: cdob.lag_compensation with a round trip of up to {round_trip:g} s, longer "
                   f"than cdob.lag_history_s = {float(history):g} s: the history holds none of the commands the "
                   "states come back with, so the compensation does nothing; raise cdob.lag_history_s above it")
    return out


def _environment_unused(env: Mapping[str, Any]) -> list[str]:
    if not env or env.get("enabled"):
        return []
    from common.params.environment import EnvironmentParams

    default = EnvironmentParams()
    changed = [k for k in _WALL_KEYS if k in env and env[k] != getattr(default, k)]
    if env.get("schedule"):
        changed.append("schedule")
    if not changed:
        return []
    return [f"implausible scenario: [environment] sets {', '.join('environment.' + k for k in changed)} but is not "
            "enabled (environment.enabled = false, the default: no wall): the run is in free motion; give "
            "environment.enabled = true for the wall"]


def _stage_mismatch(plant: Mapping[str, Any], nominal: Mapping[str, Any]) -> list[str]:
    out = []
    for key, what in (("mass_kg", "kg"), ("force_constant_n_per_a", "N/A")):
        p, n = plant.get(key), nominal.get(key)
        if isinstance(p, (int, float)) and isinstance(n, (int, float)) and p > 0 and n > 0:
            ratio = float(p) / float(n)
            if not 1.0 / MISMATCH_FACTOR <= ratio <= MISMATCH_FACTOR:
                out.append(f"implausible scenario: plant.{key} = {float(p):g} {what} is {ratio:.3g}x nominal.{key} = "
                           f"{float(n):g} {what}: the DOB and the SMC answer for a stage unlike its model by tens of "
                           f"%, not by {ratio:.3g}x (a unit off? SI units: kg, N/A); the trips that follow name "
                           "other causes")
    return out
