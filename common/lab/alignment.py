"""The master's columns joined to the slave's rows at the command the slave played.

For slave row j, ``c_j`` is the master tick of the command in force (``cseq``, or ``tick - delay_forward / T``:
common.lab.metrics.command_ticks); each master column v gives ``v[row of master tick c_j]`` (NaN where there is
none), named ``master_<v>`` where the slave has a column of that name. With the offset between the two loops'
tick origins, ``x_master_now`` is the master's reference at the slave's instant. Used by the runs loader
(common/lab/runs.py) and the recorder (common/lab/recorder.py) alike.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from common.lab.metrics import command_ticks


def _lookup(mt: np.ndarray, want: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row index, hit) of each wanted tick in the sorted tick column ``mt``."""
    ok = np.isfinite(want)
    pos = np.searchsorted(mt, np.where(ok, want, -1.0))
    posc = np.clip(pos, 0, max(mt.size - 1, 0))
    hit = ok & (pos < mt.size) & (mt[posc] == want) if mt.size else np.zeros(want.size, bool)
    return posc, hit


def align_master(slave: Mapping[str, np.ndarray], master: Mapping[str, np.ndarray] | None,
                 period_s: float, master_offset_ticks: int | None = None) -> tuple[dict[str, np.ndarray], str]:
    """The slave's rows with the master's columns at the master tick of the command in force (NaN where
    none, or where the master has no such row). Returns (series, alignment).

    With ``master_offset_ticks`` (master tick = slave tick + offset at the same instant, from the two
    loops' tick-0 instants) the series also gets ``x_master_now``: x_r at the slave's instant, the
    simulator's ``x_master``."""
    series = {k: np.asarray(v) for k, v in slave.items()}
    if not master or "tick" not in master:
        return series, "none"
    if master_offset_ticks is not None and "x_master" in master and "tick" in slave:
        mt0 = np.asarray(master["tick"], dtype=np.float64)
        o = np.argsort(mt0, kind="stable")
        posc, hit = _lookup(mt0[o], np.asarray(slave["tick"], dtype=np.float64) + master_offset_ticks)
        now = np.full(hit.size, np.nan)
        now[hit] = np.asarray(master["x_master"], dtype=np.float64)[o][posc[hit]]
        series["x_master_now"] = now
    c = command_ticks(slave, period_s)
    if not np.isfinite(c).any():
        return series, "none"
    mt = np.asarray(master["tick"], dtype=np.float64)
    order = np.argsort(mt, kind="stable")
    mt = mt[order]
    posc, hit = _lookup(mt, c)
    for name, v in master.items():
        if name in ("tick", "time_s"):
            continue
        v = np.asarray(v)[order]
        if v.dtype.kind not in "fiub":
            continue
        col = np.full(c.size, np.nan)
        col[hit] = v[posc[hit]]
        series[name if name not in slave else f"master_{name}"] = col
    return series, "cseq"
