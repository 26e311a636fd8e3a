"""Bilateral force feedback in the lockstep simulator: the figures of docs/bilateral.md, case by case.

Each case is a built-in bilateral scenario with overrides, run once (deterministic: the wall time is
the only figure that varies). ``teleop bench bilateral_figures`` prints them key by key;
``python -m benchmarks.bilateral_figures`` prints the Markdown table of the docs.
"""

from __future__ import annotations

import time

NAME = "bilateral_figures"
DESCRIPTION = "force feedback, environment estimate and position errors of the bilateral scenarios (docs/bilateral.md)"

NO_SAFETY = ("safety.soft_min_m=-5.0", "safety.soft_max_m=5.0", "safety.setpoint_speed_max_m_per_s=90.0",
             "safety.speed_limit_m_per_s=90.0", "safety.setpoint_acceleration_max_m_per_s2=1e6",
             "safety.force_limit_n=1e6", "safety.current_monitor_a=1e6", "safety.setpoint_limit_time_s=86400",
             "safety.following_error_window_m=90.0")


def _change(time_s: float, parameter: str, value: float) -> str:
    return f"environment.schedule=[{{time_s={time_s}, parameter='{parameter}', value={value}}}]"


def cases() -> list[tuple[str, str, tuple[str, ...]]]:
    """(label, scenario, overrides)."""
    out = []
    for mode in ("model", "direct", "none"):
        out.append((f"contact sine 5000 N/m, {mode}", "bilateral-contact-sine", (f"feedback.mode='{mode}'",)))
    out.append(("stiff wall 20 000 N/m, model", "bilateral-stiff-wall", ()))
    out.append(("stiff wall 20 000 N/m, direct", "bilateral-stiff-wall", ("feedback.mode='direct'",)))
    out.append(("stiff wall 20 000 N/m, direct, no safety limits", "bilateral-stiff-wall",
                ("feedback.mode='direct'", *NO_SAFETY)))
    for mode in ("model", "direct"):
        out.append((f"variable delay 100 +- 20 ms, 1 % loss, {mode}", "bilateral-contact-sine-variable",
                    (f"feedback.mode='{mode}'",)))
    for mode in ("model", "direct"):
        out.append((f"paper CDOB cutoff 500 rad/s, {mode}", "bilateral-contact-sine",
                    ("cdob.cutoff_rad_s=500", f"feedback.mode='{mode}'")))
    out.append(("changing wall: k 5000 -> 10000 at 4.65 s (in contact)", "bilateral-changing-wall", ()))
    out.append(("changing wall: k 5000 -> 2500 at 4.65 s (in contact)", "bilateral-changing-wall",
                (_change(4.65, "stiffness_n_per_m", 2500.0),)))
    out.append(("changing wall: x_w 6 -> 5.5 mm at 4.7 s (in contact)", "bilateral-changing-wall",
                (_change(4.7, "wall_position_m", 0.0055),)))
    out.append(("changing wall: x_w 6 -> 6.5 mm at 4.0 s (free space)", "bilateral-changing-wall",
                (_change(4.0, "wall_position_m", 0.0065),)))
    out.append(("Hunt-Crossley 2e5 N/m^1.5, 5e4 N s/m^2.5, model", "bilateral-contact-sine",
                ("environment.model='hunt-crossley'", "environment.stiffness_n_per_m=200000",
                 "environment.damping_n_s_per_m=50000")))
    for hand in ("hand_stiffness_n_per_m=300", "hand_stiffness_n_per_m=3000", "hand_damping_n_s_per_m=5"):
        for mode in ("model", "direct"):
            out.append((f"hand {hand}, {mode}", "bilateral-contact-sine", (f"operator.{hand}", f"feedback.mode='{mode}'")))
    return out


def figures(scenario: str, overrides: tuple[str, ...]) -> dict:
    import numpy as np

    from common.lab.lockstep import simulate
    from common.params import apply_overrides
    from common.scenarios import load_scenario

    s = apply_overrides(load_scenario(scenario), list(overrides))
    t0 = time.perf_counter()
    r = simulate(s)
    wall = time.perf_counter() - t0
    b, m, o = r.bilateral, r.metrics, r.series
    touch = np.asarray(o["f_env"]) > 0.0
    i0 = int(np.argmax(touch))
    free = np.flatnonzero(~touch[i0:])
    first = np.asarray(o["f_env"])[i0:i0 + int(free[0]) if free.size else touch.size]  # the first contact
    return {**b.to_dict(),
            "error_to_peak": b.force_feedback_error_rms_n / b.environment_force_max_n if b.environment_force_max_n else
            float("nan"),
            "converged_both_s": max(b.estimate_converged_s, b.wall_estimate_converged_s),
            "first_contact_force_max_n": float(np.nanmax(first)) if touch.any() else float("nan"),
            "model_following_error_max_m": m.model_following_error_max_m,
            "tracking_error_max_m": m.tracking_error_max_m,
            "slave_rests": dict(r.slave["counters"]["rests"]), "wall_s": wall}


def run(quick: bool = False) -> dict:
    chosen = cases()
    if quick:
        chosen = chosen[:5]
    return {label: figures(scen, over) for label, scen, over in chosen}


def markdown(results: dict) -> str:
    head = ("| case | e_F RMS N | e_F max N | F_env max N | RMS/peak | k^ N/m | c^ N s/m | x_w^ mm | conv. s | "
            "pen. mm | E min mJ | burst mJ | stable | mf um | trk um | 1st contact N | rests | wall s |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for label, f in results.items():
        lines.append(
            f"| {label} | {f['force_feedback_error_rms_n']:.3f} | {f['force_feedback_error_max_n']:.2f} | "
            f"{f['environment_force_max_n']:.2f} | {100 * f['error_to_peak']:.1f} % | {f['stiffness_estimate_n_per_m']:.0f} | "
            f"{f['damping_estimate_n_s_per_m']:.1f} | {1e3 * f['wall_position_estimate_m']:.4f} | {f['converged_both_s']:.3f} | "
            f"{1e3 * f['master_penetration_max_m']:.2f} | {1e3 * f['port_energy_min_j']:.3f} | {1e3 * f['energy_burst_j']:.4f} | "
            f"{f['stable']} | {1e6 * f['model_following_error_max_m']:.0f} | {1e6 * f['tracking_error_max_m']:.0f} | "
            f"{f['first_contact_force_max_n']:.1f} | {', '.join(f['slave_rests']) or '-'} | {f['wall_s']:.2f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(markdown(run()))
