"""Metrics of force feedback and environment estimation (issue 12, item 5), pure functions of series.

Series (one value per tick, SI units; the names phase 2 gives the simulator's columns):
    time_s, f_rendered (force the master device applies to the operator's hand, +: toward -x),
    f_env (true environment force on the slave at t_k), delay_forward (D_c(t) at the slave, s),
    x_device (true master device position), x_wall (true wall position), k_env (true stiffness),
    k_estimate, c_estimate, xw_estimate (the slave's estimate), x_slave, x_master_delayed.

    e_F[j]  = f_rendered[j - D_c[j] / T] - f_env[j]
        the force the operator felt when commanding the position the slave is at now, minus the force
        the slave feels now (aligned by the forward delay, exact under variable delay since D_c is the
        delay the command in force experienced); over the contact ticks f_env > 0 of the run's metrics
        window (common.lab.metrics: from metrics_start_s after the first command the slave played to the last
        one, the window of every other figure of the run): force_feedback_error_rms_n,
        force_feedback_error_max_n; environment_force_max_n = max f_env over the window.
    stiffness/damping/wall estimates: the final values.
    estimate_converged_s: from t0 = max(first contact, last change of k_env or x_wall), the time to the
        first tick after which |k_estimate / k_env - 1| <= 5 % holds to the end (NaN: not converged at the end).
    wall_estimate_converged_s: the same for |xw_estimate - x_wall| <= 0.2 mm.
    master_penetration_max_m: max (x_device - x_wall) over the window (0 if never past it).
    port energy E[k] = sum_{j<k} f_rendered[j] (x_device[j+1] - x_device[j]): the work the operator has
        done on the rendered environment (exact for a force held over each tick); negative when the
        feedback has returned more energy than it received. port_energy_min_j = min E.
    energy_burst_j: the largest drop of D = E - V over any interval, V the energy stored in the rendered
        wall (columns k_rendered, xw_rendered; V = 0 without them): energy the feedback handed back
        beyond what it had absorbed and still stores. The model renderer bounds it by its energy budget
        cap (master/feedback.py); delayed direct reflection does not bound it.
    stable: bounded and passive,
        bounded: every series finite and, over the window while the slave follows (``resting``
                 0: not stopped or held by its supervision), max |x_slave - x_master_delayed|
                 <= tracking_bound_m (1 mm,
                 five times the paper scenarios' 200 um bound: a runaway or a bouncing slave exceeds it);
        passive: min_t E(t) >= -energy_margin_j (1 mJ, about the energy of a 5000 N/m spring compressed
                 0.6 mm): the feedback never gave the operator more than that beyond what it took.
        Passivity of the feedback port with a passive operator implies a stable coupling (Colgate and
        Hogan 1988); a delayed force reflection that kicks the operator out of every contact, or bounces,
        is active and is flagged, a stable rendering stays near or above 0.

Ticks a process did not run (NaN in the lockstep series, no row in a real-time recording put on the
tick grid, :func:`fill_gaps`) carry the values of the last tick it ran: the force a device or a motor
applied was held over them (zero-order hold), so the port energy F (x_after - x_before) over a gap is
exact; the positions inside a gap are not known and do not count in the maxima.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping

import numpy as np

CONVERGED_REL_TOL = 0.05
CONVERGED_WALL_TOL_M = 0.2e-3
STARTED_COLUMNS = ("f_rendered", "x_device", "x_slave", "x_master_delayed", "f_env")
ENERGY_MARGIN_J = 1e-3
TRACKING_BOUND_M = 1e-3


@dataclass(frozen=True)
class BilateralMetrics:
    force_feedback_error_rms_n: float
    force_feedback_error_max_n: float
    environment_force_max_n: float
    stiffness_estimate_n_per_m: float
    damping_estimate_n_s_per_m: float
    wall_position_estimate_m: float
    estimate_converged_s: float
    wall_estimate_converged_s: float
    master_penetration_max_m: float
    port_energy_min_j: float
    energy_burst_j: float
    stable: bool

    def to_dict(self) -> dict:
        return asdict(self)


def aligned_force_error(f_rendered: np.ndarray, f_env: np.ndarray, delay_forward_s: np.ndarray,
                        period_s: float) -> np.ndarray:
    """e_F[j] = f_rendered[j - D_c[j] / T] - f_env[j]; NaN where no command is in force yet."""
    n = f_env.size
    j = np.arange(n)
    ok = np.isfinite(delay_forward_s)
    lag = np.zeros(n, dtype=np.int64)
    lag[ok] = np.rint(delay_forward_s[ok] / period_s).astype(np.int64)
    src = j - lag
    ok &= (src >= 0) & (src < n)
    e = np.full(n, np.nan)
    e[ok] = f_rendered[src[ok]] - f_env[ok]
    return e


def force_feedback_error(time_s, f_rendered, f_env, delay_forward_s, start_s: float,
                         end_s: float = float("inf")) -> tuple[float, float]:
    """(RMS, max |e_F|) over contact ticks (f_env > 0) with start_s <= t <= end_s (times of the series); NaN for a
    series of fewer than two ticks (a process that ran only at the very end)."""
    if len(time_s) < 2:
        return float("nan"), float("nan")
    period = float(time_s[1] - time_s[0])
    e = aligned_force_error(f_rendered, f_env, delay_forward_s, period)
    sel = (f_env > 0.0) & (time_s >= start_s - 1e-12) & (time_s <= end_s + 1e-12) & np.isfinite(e)
    if not sel.any():
        return float("nan"), float("nan")
    e = e[sel]
    return float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e)))


def first_contact_s(time_s, f_env) -> float:
    hit = np.flatnonzero(f_env > 0.0)
    return float(time_s[hit[0]]) if hit.size else float("nan")


def settled_after_s(time_s, ok, from_s: float) -> float:
    """Time from ``from_s`` to the first tick t >= from_s after which ``ok`` holds to the end; NaN if
    it does not hold at the end (or from_s is NaN)."""
    if not np.isfinite(from_s):
        return float("nan")
    idx = np.flatnonzero(time_s >= from_s - 1e-12)
    if idx.size == 0 or not ok[-1]:
        return float("nan")
    bad = np.flatnonzero(~ok[idx])
    start = idx[0] if bad.size == 0 else idx[bad[-1]] + 1
    return float(time_s[start] - from_s)


def last_change_s(time_s, truth) -> float:
    ch = np.flatnonzero(np.diff(truth) != 0.0)
    return float(time_s[ch[-1] + 1]) if ch.size else float("-inf")


def estimate_converged_s(time_s, k_estimate, k_env, f_env, rel_tol: float = CONVERGED_REL_TOL,
                         x_wall=None) -> float:
    t0 = max(first_contact_s(time_s, f_env), last_change_s(time_s, k_env),
             last_change_s(time_s, x_wall) if x_wall is not None else -np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = np.abs(k_estimate / k_env - 1.0) <= rel_tol
    return settled_after_s(time_s, ok, t0)


def wall_estimate_converged_s(time_s, xw_estimate, x_wall, k_env, f_env, tol_m: float = CONVERGED_WALL_TOL_M) -> float:
    t0 = max(first_contact_s(time_s, f_env), last_change_s(time_s, k_env), last_change_s(time_s, x_wall))
    with np.errstate(invalid="ignore"):
        ok = np.abs(xw_estimate - x_wall) <= tol_m
    return settled_after_s(time_s, ok, t0)


def fill_gaps(series: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each column's NaN carried forward from its last value that is not NaN (leading NaN stay): the
    ticks a process did not run hold what it last applied and measured (module docstring)."""
    out = {}
    for name, a in series.items():
        a = np.asarray(a, dtype=np.float64)
        bad = np.isnan(a)
        if bad.any() and not bad.all():
            idx = np.where(bad, 0, np.arange(a.size))
            np.maximum.accumulate(idx, out=idx)
            a = a[idx]
            first = np.argmax(~bad)
            a[:first] = np.nan
        out[name] = a
    return out


def port_energy_j(f_rendered, x_device) -> np.ndarray:
    """E[k] = sum_{j<k} f_rendered[j] (x_device[j+1] - x_device[j]); E[0] = 0."""
    w = f_rendered[:-1] * np.diff(x_device)
    return np.concatenate(([0.0], np.cumsum(w)))


def energy_burst_j(f_rendered, x_device, k_rendered=None, xw_rendered=None) -> float:
    """Largest energy the feedback returned over any interval beyond what it had absorbed and stored:
    max over t1 <= t2 of D(t1) - D(t2), D = E - V, V = k_r (x - x_r)_+^2 / 2 the energy stored in the
    rendered wall (V = 0 when no rendered model is given: direct and none)."""
    d_e = port_energy_j(f_rendered, x_device)
    if k_rendered is not None:
        with np.errstate(invalid="ignore"):
            pen = x_device - xw_rendered
            v = np.where(pen > 0.0, 0.5 * k_rendered * pen * pen, 0.0)
        d_e = d_e - np.nan_to_num(v)
    return float(np.max(np.maximum.accumulate(d_e) - d_e))


def is_stable(series: Mapping[str, np.ndarray], start_s: float, energy_margin_j: float = ENERGY_MARGIN_J,
              tracking_bound_m: float = TRACKING_BOUND_M, end_s: float = float("inf")) -> tuple[bool, float]:
    """(stable, min port energy) by the criterion of the module docstring; the tracking bound applies
    over start_s <= t <= end_s (the window: the warm-up, master and slave starting apart, is excluded as in
    common.lab.metrics), the energy from the start."""
    cols = ("f_rendered", "x_device", "x_slave", "x_master_delayed", "f_env")
    finite = all(np.all(np.isfinite(series[c])) for c in cols)
    e = port_energy_j(series["f_rendered"], series["x_device"])
    e_min = float(np.min(e)) if finite else float("nan")
    t = series["time_s"]
    sel = (t >= start_s - 1e-12) & (t <= end_s + 1e-12)
    if "resting" in series:  # a slave stopped or held by its supervision does not follow: not a tracking error
        sel &= series["resting"] != 1.0
    trk = np.abs(series["x_slave"][sel] - series["x_master_delayed"][sel])
    bounded = finite and (trk.size == 0 or float(np.max(trk)) <= tracking_bound_m)
    return bool(bounded and e_min >= -energy_margin_j), e_min


def on_tick_grid(recordings, period_s: float, ticks: int | None = None) -> dict[str, np.ndarray]:
    """The real-time processes' recordings (each a dict of columns with a ``tick`` column, rows only for
    the ticks the process ran) on one grid of ticks 0 .. n-1, NaN where a process did not run (filled by
    :func:`compute_bilateral_metrics`); a column in several recordings is taken from the last one."""
    n = ticks if ticks is not None else 1 + max(int(np.nanmax(r["tick"])) for r in recordings if len(r["tick"]))
    out: dict[str, np.ndarray] = {"time_s": np.arange(n) * period_s}
    for r in recordings:
        tick = np.asarray(r["tick"], dtype=np.int64)
        ok = (tick >= 0) & (tick < n)
        for name, col in r.items():
            if name in ("tick", "time_s"):
                continue
            a = np.full(n, np.nan)
            a[tick[ok]] = np.asarray(col, dtype=np.float64)[ok]
            out[name] = a
    return out


def compute_bilateral_metrics(series: Mapping[str, np.ndarray], metrics_start_s: float,
                              period_s: float | None = None) -> BilateralMetrics:
    """The figures of the module docstring over the run's metrics window (common.lab.metrics.compute_metrics of
    the same series: metrics_start_s after the first command the slave played, to the last one); gaps (NaN)
    are filled first (:func:`fill_gaps`), and ticks before both processes ran (a real-time recording's
    first rows) are left out."""
    from common.lab.metrics import compute_metrics

    w = compute_metrics(series, metrics_start_s, period_s)
    start, end = w.window_start_s, w.window_end_s
    if not (np.isfinite(start) and np.isfinite(end)):  # no command played: an empty window
        start, end = float("inf"), float("-inf")
    series = fill_gaps(series)
    ran = np.ones(series["time_s"].size, dtype=bool)
    for c in STARTED_COLUMNS:
        ran &= ~np.isnan(series[c])
    i0 = int(np.argmax(ran)) if ran.any() else 0
    if i0:
        series = {k: v[i0:] for k, v in series.items()}
    t = series["time_s"]
    f_env = series["f_env"]
    rms, mx = force_feedback_error(t, series["f_rendered"], f_env, series["delay_forward"], start, end)
    sel = (t >= start - 1e-12) & (t <= end + 1e-12)
    pen = series["x_device"][sel] - series["x_wall"][sel]
    stable, e_min = is_stable(series, start, end_s=end)
    # the rendered wall is there in model mode only (columns k_rendered, xw_rendered)
    rendered = (series["k_rendered"], series["xw_rendered"]) if "k_rendered" in series else ()
    return BilateralMetrics(
        force_feedback_error_rms_n=rms,
        force_feedback_error_max_n=mx,
        environment_force_max_n=float(np.max(f_env[sel])) if sel.any() else float("nan"),
        stiffness_estimate_n_per_m=float(series["k_estimate"][-1]),
        damping_estimate_n_s_per_m=float(series["c_estimate"][-1]),
        wall_position_estimate_m=float(series["xw_estimate"][-1]),
        estimate_converged_s=estimate_converged_s(t, series["k_estimate"], series["k_env"], f_env,
                                                  x_wall=series["x_wall"]),
        wall_estimate_converged_s=wall_estimate_converged_s(t, series["xw_estimate"], series["x_wall"],
                                                            series["k_env"], f_env),
        master_penetration_max_m=max(float(np.max(pen)), 0.0) if pen.size else float("nan"),
        port_energy_min_j=e_min,
        energy_burst_j=energy_burst_j(series["f_rendered"], series["x_device"], *rendered),
        stable=stable,
    )
