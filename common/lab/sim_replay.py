"""The lockstep simulator run as a real-time run ran, for the comparison of the two (``teleop demo``, ``teleop replay``).

A run directory of the processes' outputs (``teleop demo --out``, or master, slave and relay started with ``--out``
on one host) holds what the simulator needs to run the same run: the link as the receivers had it (their arrival
logs, else the relay's per-packet record: :func:`replay_link`) and the ticks the processes did not run
(:func:`stall_events`: each becomes a stall fault, so the simulated motor runs on under the held current as the
real one did). :func:`compare_with_sim` runs it and adds to a run's summary

    sim_link, sim_link_replayed   which link the simulator ran (in words; what was replayed)
    sim_stalls                    the stalls put in: events and ticks
    sim                           the simulator's metrics (METRIC_KEYS; a bilateral run's force metrics too)
    vs_sim                        run / simulator, per error metric (and BILATERAL_RATIO_KEYS)

The simulator is deterministic: the same directory gives the same figures, so what is left between a run and its
simulation is what the simulator does not model (the operating system's timing inside a tick, the way a packet
takes from the relay to its receiver within a tick).
"""

from __future__ import annotations

from pathlib import Path

# the bilateral metrics compared with the simulator's (ratio demo / sim)
BILATERAL_RATIO_KEYS = ("force_feedback_error_rms_n", "force_feedback_error_max_n", "environment_force_max_n",
                        "stiffness_estimate_n_per_m", "damping_estimate_n_s_per_m", "wall_position_estimate_m",
                        "estimate_converged_s", "master_penetration_max_m")

METRIC_KEYS = ("model_following_error_max_m", "model_following_error_rms_m", "tracking_error_max_m",
               "tracking_error_rms_m", "contact_force_max_n", "duration_s", "ticks")


def stall_events(out: Path, s) -> tuple:
    """The run's own stalls as the simulator's faults: each gap in a process's recorded ticks that its next
    row's ``skipped`` counts (the slave's, and a device master's: they do not compute the ticks they missed)
    becomes a ``slave_stall`` / ``master_stall`` over those ticks, and so does a late start (ticks before the
    first row, which its ``skipped`` counts), so that the simulator is compared on the run that happened (a
    single missed tick moves the force-feedback error measurably)."""
    import numpy as np

    from common.lab.verdict import leading_late_ticks
    from common.params.faults import FaultEvent
    from common.timeseries import read_series

    T, events = s.run.period_s, []
    roles = ("slave", "master") if s.master.kind == "device" else ("slave",)
    for role in roles:
        try:
            series, _md = read_series(out / f"{role}.parquet")
        except Exception:
            continue
        k = np.asarray(series["tick"], dtype=np.float64)
        sk = np.asarray(series["skipped"], dtype=np.float64) if "skipped" in series else None
        late = leading_late_ticks(series) if sk is not None else 0  # a late start: ticks 0..late-1
        if late:
            events.append(FaultEvent(kind=f"{role}_stall", start_s=0.0, duration_s=late * T))
        for i in np.flatnonzero(np.diff(k) > 1):
            n = int(k[i + 1] - k[i] - 1)
            if sk is not None and abs(sk[i + 1] - n) > 0.5:
                continue  # lost telemetry, not a stall
            events.append(FaultEvent(kind=f"{role}_stall", start_s=(k[i] + 1) * T, duration_s=n * T))
    return tuple(events)



def replay_link(out: Path, s_sim, summary: dict):
    """The simulator's scenario with the link this run had, and summary["sim_link"] saying which: as its
    receivers recorded their arrivals (netem.replay.received_link: the relay's lateness and the way from the
    relay to the receiver both in it), else as the relay's record has it (netem.replay.replayed_link: its
    departure errors and live profile switches), else the scenario's profiles."""
    import dataclasses

    from netem.replay import ON_TIME_S, received_link, replayed_link

    try:
        link = replayed_link(out, s_sim.delay, s_sim.run.period_s)
    except Exception as e:  # a missing, truncated or foreign record: the profiles, and why
        summary["sim_link"] = (f"the scenario's profiles (no relay record to replay: {e})"
                               + ("; without the live switches of this run (teleop netem set): not the same link"
                                  if summary.get("profile_switches") else ""))
        return s_sim
    summary["sim_link_replayed"] = {"segments": list(link.segments), "late_packets": list(link.late_packets),
                                    "dropped": list(link.dropped), "on_time_s": ON_TIME_S}
    relay = (f"{link.late_packets[0]} + {link.late_packets[1]} packets left the relay more than "
             f"{ON_TIME_S * 1e3:g} ms after their intended departure")
    try:
        delay, segments, lost = received_link(out, s_sim.delay, s_sim.run.period_s)
    except Exception as e:  # no arrival logs (an older recording), a reordering link: the relay's record
        summary["sim_link"] = (f"the link this run's relay applied, replayed from its record ({link.segments[0]} + "
                               f"{link.segments[1]} segments; {relay}; the way from the relay to the receivers "
                               f"not in it: {e})")
        return dataclasses.replace(s_sim, delay=link.delay)
    summary["sim_link"] = (f"the link as this run's receivers had it, replayed from their arrivals ({segments[0]} + "
                           f"{segments[1]} segments, {lost[0]} + {lost[1]} packets lost; {relay})")
    summary["sim_link_replayed"].update(received=True, received_segments=list(segments), received_lost=list(lost))
    return dataclasses.replace(s_sim, delay=delay)


ERROR_KEYS = ("model_following_error_max_m", "model_following_error_rms_m", "tracking_error_max_m",
              "tracking_error_rms_m")


def compare_with_sim(out: Path, s_sim, summary: dict, direct: bool = False, operator_samples=None):
    """Run ``s_sim`` (the run's scenario, its duration the run's) in the simulator as the run in ``out`` went, add
    its figures to ``summary`` (the run's: its metrics and ``profile_switches``) as the module says, and return the
    simulator's result (common.lab.lockstep.SimResult). ``direct``: the run had no relay; the simulator's link is
    then a zero delay. ``operator_samples``: a person's input, by tick (master.operator_trace.samples_by_tick)."""
    import dataclasses

    from common.lab.lockstep import simulate

    if direct:  # no relay: compare with the simulator on a zero-delay link
        from common.params.link import DelayPair, DelayParams

        s_sim = dataclasses.replace(s_sim, delay=DelayPair(DelayParams(base_s=0.0), DelayParams(base_s=0.0, seed=2)))
        summary["sim_link"] = "zero delay (direct run)"
    else:
        s_sim = replay_link(out, s_sim, summary)
    stalls = stall_events(out, s_sim)
    if stalls:  # the ticks the processes did not run, not run in the simulator either (ZOH, watchdogs)
        from common.params.faults import FaultsParams

        s_sim = dataclasses.replace(s_sim, faults=FaultsParams(s_sim.faults.events + stalls))
    summary["sim_stalls"] = {"events": len(stalls), "ticks": int(round(sum(e.duration_s for e in stalls)
                                                                            / s_sim.run.period_s))}
    res = simulate(s_sim, operator_samples)
    sm = res.metrics.to_dict()
    summary["sim"] = {k: sm[k] for k in METRIC_KEYS}
    summary["vs_sim"] = {k: (summary[k] / sm[k] if sm[k] else float("nan")) for k in ERROR_KEYS}
    if res.bilateral is not None:
        bm = res.bilateral.to_dict()
        summary["sim"].update(bm)
        summary["vs_sim"].update({k: (summary[k] / v if v and k in summary else float("nan"))
                                  for k, v in bm.items() if k in BILATERAL_RATIO_KEYS})
    return res
