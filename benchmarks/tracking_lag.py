"""The CDOB's round-trip lag (master/cdob.py, ``cdob.lag_compensation``): model-following and tracking error,
max and RMS, of the printed CDOB and of the lag-compensated one, in the lockstep simulator, on every built-in
scenario and on a wider set of plants, walls and links that are not built in: stages whose mass, force
constant and friction differ from the nominal model, pressing into stiff walls; asymmetric delays; jitter
with loss and reordering, loss in bursts, delay steps; master and slave stalls and a link outage. A case is
worse when its tracking or model-following max grows by more than ``WORSE_TOLERANCE_M`` (the encoder's 1 um
quantum).

Beside them, the CDOB's prediction error (what the estimate is for, eq. 8): the slave's position when it
played command c against the estimate x^ the master held at tick c, e_pred = x_s(c + D_f) - x^[c], max and
RMS over the metrics window. A form whose tracking is worse while its prediction is better on the same case
loses on tracking by what the PD does with a right estimate, not by a wrong one. And the master's share of the
tracking error, the model against the reference at the command the slave played, max |q_n[c] - x_r[c]| (``model
max``): e_trk = (x_s - q_n[c]) + (q_n[c] - x_r[c]), the first term the slave's own (its model-following error,
its virtual slave re-anchored on q_n[c]). The printed CDOB's share is its round-trip lag, the same on every stage
(docs/paper-notes.md).

Three forms: printed, compensated (the option with its default gate, which gates nothing), and gated (``GATE``:
the compensation fades out while the slave departs from the model by more than 50 um, master/cdob.py).
A case is worse for a form when that form's max grows; ``worse`` judges the compensated form, ``worse_gated``
the gated one.
"""

from __future__ import annotations

import math
import statistics

NAME = "tracking_lag"
DESCRIPTION = "CDOB round-trip lag: tracking and model-following error, printed vs lag-compensated CDOB"
WORSE_TOLERANCE_M = 1e-6
GATE = ["cdob.lag_gate_full_m=5e-05", "cdob.lag_gate_zero_m=0.0001", "cdob.lag_gate_release_s=0.25"]

# The slave's safety limits (setpoint and measured-value monitors) would stop a mismatched stage on a stiff
# wall (a rest is a void window); out of the way there, so that the control law is what is measured.
NO_SAFETY = ["safety.soft_min_m=-5.0", "safety.soft_max_m=5.0", "safety.setpoint_speed_max_m_per_s=90.0",
             "safety.speed_limit_m_per_s=90.0", "safety.setpoint_acceleration_max_m_per_s2=1e6",
             "safety.force_limit_n=1e6", "safety.current_monitor_a=1e6", "safety.setpoint_limit_time_s=86400",
             "safety.following_error_window_m=90.0"]
MISMATCHED = NO_SAFETY + ["plant.mass_kg=0.8", "plant.force_constant_n_per_a=17.0", "plant.viscous_n_s_per_m=10.0",
              "plant.coulomb_n=2.0"]
LIGHT = NO_SAFETY + ["plant.mass_kg=0.35", "plant.force_constant_n_per_a=24.0", "plant.coulomb_n=1.0"]
JITTER_LOSS = [f"delay.{d}.{k}" for d in ("forward", "backward")
               for k in ("kind='uniform'", "base_s=0.1", "spread_s=0.02", "loss=0.05")]
# A delay step each way at 3 s: forward 100 -> 200 ms, backward 200 -> 100 ms (its receiver keeps playing at the
# largest delay of the last link.playout_window_s, so the backward one drops 5 s later, inside the window too).
DELAY_STEP = [f"delay.{d}.{k}" for d, a, b in (("forward", 0.1, 0.2), ("backward", 0.2, 0.1))
              for k in ("kind='schedule'", "base_s=0.0",
                        f"segments=[{{start_s=0.0, base_s={a}}}, {{start_s=3.0, base_s={b}}}]")]
# Loss in bursts both ways (Gilbert-Elliott: a burst begins with probability 0.002 a packet, lasts 20 packets on
# average, every packet of it lost).
LOSS_BURSTS = [f"delay.{d}.{k}" for d in ("forward", "backward")
               for k in ("loss_model='gilbert-elliott'", "ge_p=0.002", "ge_r=0.05", "ge_loss_bad=1.0")]
MASTER_FAULTS = ('faults.events=[{kind="master_stall", start_s=2.0, duration_s=0.05}, {kind="link_outage", '
                 'start_s=4.0, duration_s=0.1, direction="both"}, {kind="burst_loss", start_s=6.0, duration_s=1.0, '
                 'direction="backward", loss=0.3, seed=5}]')
# A slave stall: the drive holds the last current for 60 ms, and where the slave lands depends on that current's
# chance value at the instant (quantisation noise through the DOB and SMC), millimetres apart for starts 1 ms
# apart, with either CDOB. So this case is eight stalls 1 ms apart, each a run, and its figures the median.
SLAVE_STALLS = [[f'faults.events=[{{kind="slave_stall", start_s={3.0 + 0.001 * i:.3f}, duration_s=0.06}}]']
                for i in range(8)]

BUILTINS = ["paper-contact-sine", "paper-contact-sine-variable", "paper-contact-triangle", "paper-free-sine",
            "bilateral-contact-sine", "bilateral-contact-sine-variable", "bilateral-stiff-wall",
            "bilateral-changing-wall"]

WIDER: list[tuple[str, str, list[str]]] = [
    ("mismatched stage, 50 kN/m wall", "paper-contact-sine", MISMATCHED + ["environment.stiffness_n_per_m=50000.0"]),
    ("mismatched stage, 200 kN/m wall", "paper-contact-sine",
     MISMATCHED + ["environment.stiffness_n_per_m=200000.0", "environment.damping_n_s_per_m=50.0"]),
    ("light stage, 50 kN/m wall", "paper-contact-sine", LIGHT + ["environment.stiffness_n_per_m=50000.0"]),
    ("mismatched stage, hunt-crossley wall", "paper-contact-triangle",
     MISMATCHED + ["environment.model='hunt-crossley'", "environment.stiffness_n_per_m=30000.0"]),
    ("mismatched stage, free motion", "paper-free-sine", MISMATCHED),
    ("asymmetric 20 / 250 ms", "paper-contact-sine", ["delay.forward.base_s=0.02", "delay.backward.base_s=0.25"]),
    ("asymmetric 250 / 20 ms", "paper-contact-sine", ["delay.forward.base_s=0.25", "delay.backward.base_s=0.02"]),
    ("asymmetric 300 / 300 ms, mismatched", "paper-contact-triangle",
     MISMATCHED + ["delay.forward.base_s=0.3", "delay.backward.base_s=0.3"]),
    ("jitter 100 +- 20 ms, 5 % loss", "paper-contact-sine", JITTER_LOSS),
    ("jitter normal 30 ms, reorder, 2 % loss", "paper-contact-sine",
     [f"delay.{d}.{k}" for d in ("forward", "backward")
      for k in ("kind='normal'", "base_s=0.1", "jitter_s=0.03", "loss=0.02", "reorder=true")]),
    ("jitter + loss, mismatched, 50 kN/m wall", "paper-contact-sine",
     JITTER_LOSS + MISMATCHED + ["environment.stiffness_n_per_m=50000.0"]),
    ("delay step 100 -> 200 ms forward, 200 -> 100 back", "paper-contact-sine", DELAY_STEP),
    ("delay step, mismatched, 50 kN/m wall", "paper-contact-sine",
     DELAY_STEP + MISMATCHED + ["environment.stiffness_n_per_m=50000.0"]),
    ("loss bursts (gilbert-elliott) both ways", "paper-contact-sine", LOSS_BURSTS),
    ("master stall, outage, burst loss", "paper-contact-sine-variable", [MASTER_FAULTS]),
    ("master faults, mismatched, 50 kN/m wall", "paper-contact-sine",
     [MASTER_FAULTS] + MISMATCHED + ["environment.stiffness_n_per_m=50000.0"]),
    ("no SMC (DOB + CDOB)", "paper-contact-sine", ["smc.enabled=false"]),
    ("CDOB cutoff 100 rad/s", "paper-contact-sine", ["cdob.cutoff_rad_s=100.0"]),
    ("CDOB cutoff 5000 rad/s", "paper-contact-sine", ["cdob.cutoff_rad_s=5000.0"]),
]


VARIED: list[tuple[str, str, list[str], list[list[str]]]] = [  # (name, scenario, overrides, variants)
    ("slave stall 60 ms (median of 8)", "paper-contact-sine-variable", [], SLAVE_STALLS),
    ("slave stall, mismatched, 50 kN/m (median of 8)", "paper-contact-sine",
     MISMATCHED + ["environment.stiffness_n_per_m=50000.0"], SLAVE_STALLS),
]


def cases(quick: bool = False) -> list[tuple[str, str, list[str], list[list[str]]]]:
    """Every case as (name, scenario, overrides, variants); its figures are the median over the variants."""
    out = [(n, n, [], [[]]) for n in BUILTINS] + [(n, b, ov, [[]]) for n, b, ov in WIDER] + VARIED
    if quick:  # the smoke run: two scripted built-ins and two of the wider set
        return [out[0], out[2], out[len(BUILTINS)], out[len(BUILTINS) + 8]]
    return out


def _measure(base: str, overrides: list[str], on: bool, duration_s: float | None) -> dict[str, float]:
    from common.lab.lockstep import simulate
    from common.params import apply_overrides
    from common.scenarios import load_scenario

    extra = [f"cdob.lag_compensation={'true' if on else 'false'}"]
    if duration_s is not None:
        extra.append(f"run.duration_s={duration_s}")
    r = simulate(apply_overrides(load_scenario(base), overrides + extra))
    m = r.metrics
    pred_max, pred_rms = _at_command(r.series, m.window_start_s, m.window_end_s, "x_slave", "x_estimate")
    model_max, _ = _at_command(r.series, m.window_start_s, m.window_end_s, None, "x_model")
    return {"mf_max_um": m.model_following_error_max_m * 1e6, "mf_rms_um": m.model_following_error_rms_m * 1e6,
            "trk_max_um": m.tracking_error_max_m * 1e6, "trk_rms_um": m.tracking_error_rms_m * 1e6,
            "pred_max_um": pred_max * 1e6, "pred_rms_um": pred_rms * 1e6, "model_max_um": model_max * 1e6}


def _at_command(series: dict, start_s: float, end_s: float, slave: str | None, master: str) -> tuple[float, float]:
    """Max and RMS over the window of ``slave``(k) - ``master``[c(k)], c(k) the command in force at slave tick k
    (a row is a tick): the prediction error with x_slave and x_estimate. ``slave`` None: the master's column
    against its reference at c(k), x_model[c] - x_master[c], the master's share of the tracking error
    (e_trk = (x_s - q_n[c]) + (q_n[c] - x_r[c])). nan if no row has both."""
    import numpy as np

    t = series["time_s"]
    c = series["command_seq"]
    rows = np.flatnonzero((t >= start_s - 1e-12) & (t <= end_s + 1e-12) & np.isfinite(c) & (c >= 0))
    at = c[rows].astype(np.int64)
    if slave is None:
        e = series[master][at] - series["x_master"][at]
    else:
        e = series[slave][rows] - series[master][at]
    e = e[np.isfinite(e)]
    if e.size == 0:
        return math.nan, math.nan
    return float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e)))


def _median(base: str, overrides: list[str], variants: list[list[str]], on: bool,
            duration_s: float | None) -> dict[str, float]:
    runs = [_measure(base, overrides + v, on, duration_s) for v in variants]
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def table(quick: bool = False) -> list[dict]:
    rows = []
    for name, base, ov, variants in cases(quick):
        off = _median(base, ov, variants, False, 4.0 if quick else None)
        on = _median(base, ov, variants, True, 4.0 if quick else None)
        gated = _median(base, ov + GATE, variants, True, 4.0 if quick else None)
        tol = WORSE_TOLERANCE_M * 1e6
        rows.append({"case": name, "scenario": base, "printed": off, "compensated": on, "gated": gated,
                     "worse": [k for k in ("trk_max_um", "mf_max_um") if not (on[k] <= off[k] + tol)],
                     "worse_gated": [k for k in ("trk_max_um", "mf_max_um") if not (gated[k] <= off[k] + tol)]})
    return rows


def format_table(rows: list[dict]) -> str:
    lines = ["| case (um, printed -> compensated -> gated) | mf max | trk max | trk RMS | pred. max | pred. RMS "
             "| model max | worse | worse gated |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        a, b, c = r["printed"], r["compensated"], r["gated"]
        cells = [f"{a[k]:.1f} -> {b[k]:.1f} -> {c[k]:.1f}"
                 for k in ("mf_max_um", "trk_max_um", "trk_rms_um", "pred_max_um", "pred_rms_um", "model_max_um")]
        lines.append(f"| {r['case']} | {' | '.join(cells)} | {', '.join(r['worse']) or '-'} | "
                     f"{', '.join(r['worse_gated']) or '-'} |")
    return "\n".join(lines)


def run(quick: bool = False) -> dict:
    rows = table(quick)
    print(format_table(rows), flush=True)
    bad = [r["case"] for r in rows if r["worse"]]
    bad_gated = [r["case"] for r in rows if r["worse_gated"]]
    forms = ("printed", "compensated", "gated")
    nan = [r["case"] for r in rows if any(math.isnan(v) for f in forms for v in r[f].values())]
    return {"cases": len(rows), "worse": bad or "none", "worse_gated": bad_gated or "none", "void": nan or "none",
            "rows": {r["case"]: {f: r[f] for f in forms} for r in rows}}
