"""Run metrics as NOTES.md defines them, over t >= metrics_start_s (1 s by default).

    e_mf(t)  = x_vir(t) - x_act(t)                     model-following error (true position)
    e_trk(t) = x_slave(t) - x_master(t - D_c(t))       tracking error, D_c(t) the forward delay the
                                                       command stream actually experienced at t (the
                                                       slave's regulated playout delay; while a lost
                                                       command is bridged, x_master(t - D_c) is the
                                                       last command's x_r carried by its v_r)
    each as max |e| and RMS, in m; and the peak contact force in N.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Metrics:
    model_following_error_max_m: float
    model_following_error_rms_m: float
    tracking_error_max_m: float
    tracking_error_rms_m: float
    contact_force_max_n: float
    duration_s: float
    ticks: int

    def to_dict(self) -> dict:
        return asdict(self)


def _max_rms(e: np.ndarray) -> tuple[float, float]:
    e = e[np.isfinite(e)]
    if e.size == 0:
        return float("nan"), float("nan")
    return float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e)))


def compute_metrics(series: dict[str, np.ndarray], metrics_start_s: float) -> Metrics:
    t = series["time_s"]
    sel = t >= metrics_start_s - 1e-12
    e_mf = (series["x_virtual"] - series["x_slave"])[sel]
    e_trk = (series["x_slave"] - series["x_master_delayed"])[sel]
    mf_max, mf_rms = _max_rms(e_mf)
    trk_max, trk_rms = _max_rms(e_trk)
    f = series["f_env"][sel]
    period = float(t[1] - t[0]) if t.size > 1 else 0.0
    return Metrics(
        model_following_error_max_m=mf_max,
        model_following_error_rms_m=mf_rms,
        tracking_error_max_m=trk_max,
        tracking_error_rms_m=trk_rms,
        contact_force_max_n=float(np.max(f)) if f.size else 0.0,
        duration_s=float(t.size * period),
        ticks=int(t.size),
    )
