"""The bounds of the built-in wall study (``bilateral-walls``, issue 23 item 3), checked on a row of its table.

A row (common.lab.sweep.worker.run_metrics, model-mediated feedback) is within bounds when

    force      the force-feedback error over the run's metrics window is within FORCE_ERROR_FRACTION (10 %) RMS of
               the window's peak environment force, for walls up to STIFF_N_PER_M (15 000 N/m), within
               STIFF_FORCE_ERROR_FRACTION (20 %) beyond; and the run is stable (bounded and passive). Where the
               first contact's blind span (below) reaches into the window (as shipped, with the exploratory
               approach, on no wall of the study; with the sine as the approach, operator.approach = false and a
               1 s window, the walls at 8 mm, whose first crest is at 2.4 s), over the contacts after the first
    estimates  where the slave is in contact long enough, an unbroken contact of LONG_ENOUGH_S (0.3 s: 300
               samples, six times the estimator's 50-sample minimum, so that the recursive least squares has
               seen a loading and an unloading), the stiffness estimate within ESTIMATE_REL_TOL (5 %) of the
               wall's and the wall position within WALL_TOL_M (0.2 mm)
    rests      the slave did not rest; a rest on a measured-value limit names the [safety] key to raise

The first contact has a blind span: the master hears of the wall no sooner than the backward delay after the slave
touched it, and the slave's contact ticks it could render begin D_f + D_b after the contact's onset (200 ms here;
``first_contact_blind_end_s`` in the table); with the sine as the approach the first contacts at 8 mm last
0.24-0.27 s, nearly all of them blind (docs/bilateral.md).
Where it lies in the window its error is in ``bilateral.force_feedback_error_rms_n``, in the same table.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

FORCE_ERROR_FRACTION = 0.10
STIFF_FORCE_ERROR_FRACTION = 0.20
STIFF_N_PER_M = 15_000.0
LONG_ENOUGH_S = 0.3
ESTIMATE_REL_TOL = 0.05
WALL_TOL_M = 0.2e-3


def long_enough(row: Mapping[str, Any]) -> bool:
    return float(row["contact_longest_s"]) >= LONG_ENOUGH_S


def blind_in_window(row: Mapping[str, Any]) -> bool:
    """Whether the first contact's blind span ends inside the metrics window (or the row has no such figure: a void
    run, no contact)."""
    end, start = row.get("first_contact_blind_end_s"), row.get("window_start_s")
    if end is None or start is None or not (math.isfinite(float(end)) and math.isfinite(float(start))):
        return True
    return float(end) > float(start)


def problems(row: Mapping[str, Any]) -> list[str]:
    """What of the bounds a model-mode row of the wall study does not meet (empty: all met)."""
    k, xw = float(row["environment.stiffness_n_per_m"]), float(row["environment.wall_position_m"])
    out = []
    if row.get("slave_rests"):
        out.append(f"the slave rested ({row['slave_rest_causes']}); raise {row['limits_to_raise'] or 'nothing: not a limit'}")
    if not row.get("bilateral.stable"):
        out.append("not stable")
    frac = STIFF_FORCE_ERROR_FRACTION if k > STIFF_N_PER_M else FORCE_ERROR_FRACTION
    where = "after the first contact" if blind_in_window(row) else "over the window"
    if where == "over the window":
        e, f = row["bilateral.force_feedback_error_rms_n"], row["bilateral.environment_force_max_n"]
    else:
        e, f = row["after_first_contact.force_feedback_error_rms_n"], row["after_first_contact.environment_force_max_n"]
    if e is None or f is None or not (math.isfinite(e) and math.isfinite(f)) or f <= 0:
        out.append("no contact after the first one")
    elif e > frac * f:
        out.append(f"force error {where} {e:.3f} N RMS is {100 * e / f:.1f} % of {f:.2f} N (bound {100 * frac:g} %)")
    if long_enough(row):
        ke = float(row["bilateral.stiffness_estimate_n_per_m"])
        if not abs(ke / k - 1.0) <= ESTIMATE_REL_TOL:
            out.append(f"stiffness estimate {ke:.0f} N/m is {100 * (ke / k - 1):+.1f} % off {k:.0f}")
        xe = float(row["bilateral.wall_position_estimate_m"])
        if not abs(xe - xw) <= WALL_TOL_M:
            out.append(f"wall estimate {1e3 * xe:.3f} mm is {1e3 * (xe - xw):+.3f} mm off {1e3 * xw:g} mm")
    return out
