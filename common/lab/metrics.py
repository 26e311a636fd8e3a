"""Run metrics: one definition for every kind of run (simulator, demo, separate processes, ``teleop record``).

The input is the slave's per-tick series (the columns of :data:`common.lab.lockstep.COLUMNS`, SI units; a
real-time recording adds ``tick``, ``resting`` and perhaps ``cseq``). Rows may be missing (a stalled
slave does not compute the ticks it missed) and values may be NaN (ticks the slave did not run):

    T            the period: the caller's ``period_s`` (run.rate_hz), else the median spacing of time_s per tick
    k            the tick column, else round(time_s / T)
    in force(k)  a command is in force at the slave: delay_forward(k) finite, cseq(k) >= 0 and resting(k) = 0
                 (each where the series has that column)
    t_first      time of the first tick in force (the first command played)
    t_last       time of the last tick at which a new command was played (cseq changed), or, without a cseq
                 column, of the last tick in force
    window       t_first + metrics_start_s <= t <= t_last

    e_mf(t)  = x_virtual(t) - x_slave(t)                model-following error (true position)
    e_trk(t) = x_slave(t) - x_master_delayed(t)         tracking error; x_master_delayed = x_master(t - D_c(t)),
                                                        the reference of the command the slave played (its
                                                        master tick cseq), carried forward by its velocity while
                                                        a lost successor is bridged

each as max |e| and RMS over the finite samples in the window, in m (x_slave is the simulated drive's true
position; a real drive gives none, its rows carry NaN there, and the errors are then taken on x_encoder, the
position the slave measured: ``position_source`` says which); the peak contact force f_env and the
peak slave speed |v_slave| in the window, in N and m/s. The whole run's figures (``run_*``) are the same maxima
over t_first <= t <= t_last: the start-up the window leaves out included (:func:`hidden_transients` names a
whole-run peak more than TRANSIENT_RATIO times the window's). ``duration_s`` is (last tick - first tick + 1) T from the tick column, ``ticks`` the rows
present, ``missing_ticks`` the rows a gap-free series would have more. An empty window (no command
played, or none early enough) gives NaN metrics: never a perfect-looking zero.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping

import numpy as np

NAN = float("nan")


@dataclass(frozen=True)
class Metrics:
    model_following_error_max_m: float
    model_following_error_rms_m: float
    tracking_error_max_m: float
    tracking_error_rms_m: float
    contact_force_max_n: float
    duration_s: float
    ticks: int
    first_command_s: float = NAN  # t_first (NaN: no command was ever in force)
    window_start_s: float = NAN
    window_end_s: float = NAN
    window_ticks: int = 0  # rows in the window
    in_force_ticks: int = 0  # rows with a command in force, from t_first to t_last
    span_ticks: int = 0  # ticks from t_first to t_last (a gap-free series has this many rows there)
    missing_ticks: int = 0  # gaps in the tick column
    speed_max_m_per_s: float = NAN  # peak |v_slave| in the window
    # the whole run, t_first <= t <= t_last (the window and the start-up before it)
    run_model_following_error_max_m: float = NAN
    run_tracking_error_max_m: float = NAN
    run_contact_force_max_n: float = NAN
    run_speed_max_m_per_s: float = NAN
    position_source: str = "x_slave"  # the position the errors are taken on (position_column)

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def void(self) -> bool:
        """No metrics window: no command played, or none early enough to leave one."""
        return self.window_ticks == 0


TRANSIENT_RATIO = 1.5  # a whole-run peak above this many times the window's: a transient the window hides


def hidden_transients(m: "Metrics") -> list[str]:
    """Texts for each whole-run peak (force, speed) above TRANSIENT_RATIO times the window's."""
    out = []
    for what, unit, win, run in (("contact force", "N", m.contact_force_max_n, m.run_contact_force_max_n),
                                 ("slave speed", "m/s", m.speed_max_m_per_s, m.run_speed_max_m_per_s)):
        if np.isfinite(run) and np.isfinite(win) and run > TRANSIENT_RATIO * win and run > 0.0:
            where = (f"is {run / win:.1f}x the metrics window's ({win:.3g} {unit})" if win > 0 else
                     f"lies outside the metrics window, which has none (0 {unit})")
            out.append(f"the whole run's peak {what} ({run:.3g} {unit}) {where}: a transient the window leaves out")
    return out


def _peak(x: np.ndarray) -> float:
    x = np.abs(x[np.isfinite(x)])
    return float(np.max(x)) if x.size else NAN


def _max_rms(e: np.ndarray) -> tuple[float, float]:
    e = e[np.isfinite(e)]
    if e.size == 0:
        return NAN, NAN
    return float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e)))


def series_period_s(series: Mapping[str, np.ndarray]) -> float:
    """T from the series: the median of diff(time_s) / diff(tick) (or of diff(time_s)), NaN if undefined."""
    t = np.asarray(series.get("time_s", ()), dtype=np.float64)
    if t.size < 2:
        return NAN
    dt = np.diff(t)
    if "tick" in series:
        dk = np.diff(np.asarray(series["tick"], dtype=np.float64))
        ok = np.isfinite(dt) & np.isfinite(dk) & (dk > 0)
        dt = dt[ok] / dk[ok]
    dt = dt[np.isfinite(dt) & (dt > 0)]
    if not dt.size:
        return NAN
    T = float(np.median(dt))
    ft = t[np.isfinite(t)]
    steps = round((ft[-1] - ft[0]) / T) if ft.size > 1 else 0
    return float((ft[-1] - ft[0]) / steps) if steps > 0 else T  # the mean spacing: no rounding error of a median


def ticks_of(series: Mapping[str, np.ndarray], period_s: float) -> np.ndarray:
    """The tick column (float64), or round(time_s / T)."""
    if "tick" in series:
        return np.asarray(series["tick"], dtype=np.float64)
    t = np.asarray(series["time_s"], dtype=np.float64)
    if not np.isfinite(period_s) or period_s <= 0:
        return np.arange(t.size, dtype=np.float64)
    return np.round(t / period_s)


def in_force_mask(series: Mapping[str, np.ndarray]) -> np.ndarray:
    """Rows at which a command is in force at the slave (see the module docstring)."""
    n = np.asarray(series["time_s"]).size
    m = np.ones(n, dtype=bool)
    if "delay_forward" in series:
        m &= np.isfinite(np.asarray(series["delay_forward"], dtype=np.float64))
    if "cseq" in series:
        c = np.asarray(series["cseq"], dtype=np.float64)
        m &= np.isfinite(c) & (c >= 0)
    if "resting" in series:
        m &= ~(np.asarray(series["resting"], dtype=np.float64) > 0.5)
    return m


def command_ticks(series: Mapping[str, np.ndarray], period_s: float) -> np.ndarray:
    """Per row, the master tick of the reference x_master_delayed stands for: the cseq column, else
    tick - delay_forward / T (equal to cseq while a command is fresh; cseq plus the ticks it has been held
    for while bridging a lost one, which is what x_master_delayed is then carried forward to). NaN where no
    command is in force."""
    k = ticks_of(series, period_s)
    if "cseq" in series:
        c = np.asarray(series["cseq"], dtype=np.float64).copy()
    elif "delay_forward" in series and np.isfinite(period_s) and period_s > 0:
        c = k - np.round(np.asarray(series["delay_forward"], dtype=np.float64) / period_s)
    else:
        return np.full(k.size, np.nan)
    c[~in_force_mask(series)] = np.nan
    return c


def position_column(series: Mapping[str, np.ndarray]) -> str:
    """The slave position the errors are taken on: ``x_slave`` (the simulated drive's true position) where the
    series has a finite one, else ``x_encoder`` where it has that (a real drive: no ground truth)."""
    xs = series.get("x_slave")
    if xs is not None and np.isfinite(np.asarray(xs, dtype=np.float64)).any():
        return "x_slave"
    return "x_encoder" if "x_encoder" in series else "x_slave"


def compute_metrics(series: Mapping[str, np.ndarray], metrics_start_s: float,
                    period_s: float | None = None) -> Metrics:
    t = np.asarray(series["time_s"], dtype=np.float64)
    T = float(period_s) if period_s else series_period_s(series)
    k = ticks_of(series, T)
    n = int(t.size)
    fin_k = k[np.isfinite(k)]
    if fin_k.size and np.isfinite(T):
        span_all = float(fin_k.max() - fin_k.min() + 1)
        duration = span_all * T
        missing = int(span_all - np.unique(fin_k).size)
    else:
        duration, missing = 0.0, 0
    force = in_force_mask(series) & np.isfinite(t)
    idx = np.flatnonzero(force)
    if idx.size == 0:
        return Metrics(NAN, NAN, NAN, NAN, NAN, duration, n, missing_ticks=missing)
    first, last = int(idx[0]), int(idx[-1])
    if "cseq" in series:
        c = np.asarray(series["cseq"], dtype=np.float64)
        new = np.flatnonzero(force[1:] & (np.diff(c) != 0)) + 1
        new = new[new >= first]
        last = int(new[-1]) if new.size else first
    t_first, t_last = float(t[first]), float(t[last])
    start = t_first + float(metrics_start_s)
    sel = (t >= start - 1e-12) & (t <= t_last + 1e-12)
    span = int(round(k[last] - k[first])) + 1 if np.isfinite(k[last]) and np.isfinite(k[first]) else 0

    def col(name: str) -> np.ndarray:
        return np.asarray(series[name], dtype=np.float64)[sel] if name in series else np.full(int(sel.sum()), np.nan)

    pos = position_column(series)
    mf_max, mf_rms = _max_rms(col("x_virtual") - col(pos))
    trk_max, trk_rms = _max_rms(col(pos) - col("x_master_delayed"))
    f = col("f_env")
    f = f[np.isfinite(f)]
    whole = (t >= t_first - 1e-12) & (t <= t_last + 1e-12)

    def run_col(name: str) -> np.ndarray:
        return np.asarray(series[name], dtype=np.float64)[whole] if name in series else np.full(int(whole.sum()), np.nan)

    fr = run_col("f_env")
    fr = fr[np.isfinite(fr)]
    return Metrics(
        model_following_error_max_m=mf_max,
        model_following_error_rms_m=mf_rms,
        tracking_error_max_m=trk_max,
        tracking_error_rms_m=trk_rms,
        contact_force_max_n=float(np.max(f)) if f.size else NAN,
        duration_s=duration,
        ticks=n,
        first_command_s=t_first,
        window_start_s=start,
        window_end_s=t_last,
        window_ticks=int(sel.sum()),
        in_force_ticks=int(np.sum(force[first:last + 1])),
        span_ticks=span,
        missing_ticks=missing,
        speed_max_m_per_s=_peak(col("v_slave")),
        run_model_following_error_max_m=_peak(run_col("x_virtual") - run_col(pos)),
        run_tracking_error_max_m=_peak(run_col(pos) - run_col("x_master_delayed")),
        run_contact_force_max_n=float(np.max(fr)) if fr.size else NAN,
        run_speed_max_m_per_s=_peak(run_col("v_slave")),
        position_source=pos,
    )
