"""The lockstep simulator's fault schedule (``[[faults.events]]``): what goes wrong, when, for how long.

Every event has a ``kind``, a ``start_s`` and a ``duration_s`` (the window [start_s, start_s +
duration_s) on the scenario's clock) and only the keys of its kind (the others must stay unset):

    link_outage      direction: every packet sent in the window on that link is lost
    burst_loss       direction, loss, seed: each packet sent in the window is lost with probability loss
    master_crash     restart: the master process is gone for the window (no token, no packets), then
                     a new one starts (a new epoch, its own tick counter) if restart
    master_stall     the master process is not run in the window, then computes the missed ticks at once
    slave_stall      the slave process is not run in the window: the motor runs on under the last current
    estop            station: engaged at start_s, released at start_s + duration_s (0: never)
    arm              station: the master re-arms the slave at start_s (duration_s must be 0)
    forged_commands  current_a, position_m, velocity_m_per_s, lead_s, epoch: a command stream injected at
                     the slave each tick of the window, for the tick due there now plus lead_s, so that
                     it arrives after the genuine command of that tick and takes its place (a current
                     bomb: current_a = 15 A toward position_m = 0.049 m); epoch "same" copies the
                     master's, "new" is a sender of its own
    master_gain      kp_factor, kd_factor: the master's PD gains are multiplied over the window (a bug)
    replay           age_s: each tick of the window, the command the master sent age_s earlier is sent again
    encoder_stuck    the slave's encoder stops counting: over the window it reports the reading of the window's
                     first tick (a stuck read head, a frozen position register), whatever the axis does; after it the
                     true reading again (drives/simulated.py applies it)

The schedule is deterministic (burst loss from its own seeded generator): the same scenario gives
bit-identical series.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from common.params.schema import ScenarioError, _f, _non_negative, _positive, _unit_interval

FAULT_KINDS = ("link_outage", "burst_loss", "master_crash", "master_stall", "slave_stall", "estop", "arm",
               "forged_commands", "master_gain", "replay", "encoder_stuck")

# The keys each kind uses besides kind, start_s and duration_s.
KIND_KEYS = {
    "link_outage": ("direction",),
    "burst_loss": ("direction", "loss", "seed"),
    "master_crash": ("restart",),
    "master_stall": (),
    "slave_stall": (),
    "estop": ("station",),
    "arm": ("station",),
    "forged_commands": ("current_a", "position_m", "velocity_m_per_s", "lead_s", "epoch"),
    "master_gain": ("kp_factor", "kd_factor"),
    "replay": ("age_s",),
    "encoder_stuck": (),
}


def _station(v: str) -> str | None:
    if not v or any(c in v for c in "/*$?# "):
        return "must be a non-empty name without / * $ ? # or spaces"
    return None


@dataclass(frozen=True)
class FaultEvent:
    kind: str = _f("link_outage", lambda v: None if v in FAULT_KINDS else f"must be one of {', '.join(FAULT_KINDS)}")
    start_s: float = _f(0.0, _non_negative)
    duration_s: float = _f(0.0, _non_negative)
    direction: str = _f("both", lambda v: None if v in ("forward", "backward", "both")
                        else "must be 'forward', 'backward' or 'both'")
    loss: float = _f(0.5, _unit_interval)
    seed: int = _f(1)
    restart: bool = _f(True)
    station: str = _f("master", _station)
    current_a: float = _f(0.0)
    position_m: float = _f(0.0)
    velocity_m_per_s: float = _f(0.0)
    lead_s: float = _f(0.0, _non_negative)
    epoch: str = _f("same", lambda v: None if v in ("same", "new") else "must be 'same' or 'new'")
    kp_factor: float = _f(1.0, _positive)
    kd_factor: float = _f(1.0, _positive)
    age_s: float = _f(0.4, _positive)

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class FaultsParams:
    events: tuple[FaultEvent, ...] = _f(())


def validate_faults(p: FaultsParams, duration_s: float) -> None:
    defaults = FaultEvent()
    common = ("kind", "start_s", "duration_s")
    for i, e in enumerate(p.events):
        where = f"faults.events[{i}]"
        used = KIND_KEYS[e.kind]
        for f in fields(FaultEvent):
            if f.name in common or f.name in used:
                continue
            if getattr(e, f.name) != getattr(defaults, f.name):
                raise ScenarioError(f"{where}.{f.name}: not used by kind {e.kind!r} (it uses: "
                                    f"{', '.join(used) or 'only start_s and duration_s'})")
        if e.start_s >= duration_s:
            raise ScenarioError(f"{where}.start_s: {e.start_s} s is not within the run ({duration_s} s)")
        if e.kind == "arm" and e.duration_s != 0.0:
            raise ScenarioError(f"{where}.duration_s: an arm is an instant (0), got {e.duration_s}")
        if e.kind not in ("arm", "estop") and e.duration_s <= 0.0:
            raise ScenarioError(f"{where}.duration_s: must be > 0 for kind {e.kind!r}")


def refuse_in_real_time(p: FaultsParams, command: str) -> None:
    """A real-time run (``teleop slave``, ``master``, ``demo``) does not inject the schedule: the simulator's
    fault injector (common/fault_schedule.py) steps with the lockstep loop, and a real run has nothing that
    would apply it. Refused at start, so that a run never silently goes without the faults it was given."""
    if p.events:
        kinds = ", ".join(sorted({e.kind for e in p.events}))
        raise ScenarioError(
            f"faults.events: the scenario's [faults] table ({len(p.events)} [[faults.events]]: {kinds}) is applied "
            f"only by the simulator, and `teleop {command}` would run without it: run it with `teleop sim`, or "
            "leave the table out of a real-time run (--set 'faults.events=[]')")
