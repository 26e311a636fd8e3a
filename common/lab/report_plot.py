"""The plumbing of the report figures (common/lab/report_figures.py, common/lab/report_force.py, common/lab/sweep/plot.py).

Every figure is a :class:`matplotlib.figure.Figure` on the Agg canvas, never pyplot, so nothing global
is touched; fixed size :data:`FIG_SIZE_IN` at :data:`FIG_DPI`, i.e. :data:`FIG_PIXELS`. Every plotted
data line carries its source as its gid (see :func:`plot_line`), so a test or a caller can find it with
:func:`line_by_gid`. The metrics window (:func:`metrics_window`, common.lab.metrics) is shaded and the y
scale zoomed to it where the start-up transient would swamp the scale; live profile switches are drawn
as vertical lines (gid ``switch:N``); titles name the paper figure a plot corresponds to.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from common.lab.metrics import compute_metrics
from common.lab.report import MM, RunInfo

FIG_SIZE_IN = (10.0, 6.5)
FIG_DPI = 120
FIG_PIXELS = (int(round(FIG_SIZE_IN[0] * FIG_DPI)), int(round(FIG_SIZE_IN[1] * FIG_DPI)))  # (width, height)

COLORS = {
    "x_master": "0.35",
    "x_master_delayed": "tab:blue",
    "x_slave": "tab:red",
    "x_virtual": "tab:green",
    "e_trk": "tab:red",
    "e_mf": "tab:green",
    "i_command": "tab:blue",
    "u_smc": "tab:orange",
    "current": "0.45",
    "dob_estimate": "tab:purple",
    "f_env": "tab:brown",
    "delay_forward": "tab:blue",
    "delay_backward": "tab:orange",
    "compensated": "tab:blue",
    "uncompensated": "tab:red",
}


def new_figure(nrows: int, height_ratios=None):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIG_SIZE_IN, dpi=FIG_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False, gridspec_kw={"height_ratios": height_ratios})[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t [s]")
    return fig, list(axes)


def plot_line(ax, t, y, gid: str, label: str, factor: float, **kw):
    (line,) = ax.plot(t, np.asarray(y, dtype=np.float64) * factor, label=label, gid=gid,
                      color=kw.pop("color", COLORS.get(gid.split(":")[0])), **kw)
    return line


def legend(ax, **kw) -> None:
    """A legend for the axes, if anything on them has a label (a recording may lack the columns), outside the
    data: to the right of the axes, one column (the callers' placement keywords are not used)."""
    if any(not h.get_label().startswith("_") for h in ax.lines):
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def metrics_window(series: Mapping[str, np.ndarray], info: RunInfo) -> tuple[float, float]:
    """(start, end) of the metrics window (common.lab.metrics); (inf, -inf) when there is none."""
    m = compute_metrics(dict(series), info.metrics_start_s, info.period_s)
    if not m.window_ticks:
        return math.inf, -math.inf
    return m.window_start_s, m.window_end_s


def shade_metrics_window(ax, info: RunInfo, t, win: tuple[float, float]) -> None:
    t = np.asarray(t)
    if not t.size:
        return
    t0, t1 = win
    if not math.isfinite(t0):
        ax.axvspan(t[0], t[-1], color="0.5", alpha=0.12, lw=0, label="no metrics window (no command played)")
        return
    if t0 > t[0]:
        ax.axvspan(t[0], min(t0, t[-1]), color="0.5", alpha=0.12, lw=0,
                   label=f"t < {t0:.2f} s ({info.metrics_start_s:g} s after the first command): not in metrics")
    if t1 < t[-1]:
        ax.axvspan(t1, t[-1], color="0.5", alpha=0.12, lw=0, label="_after the last command")


def supervision_spans(series: Mapping[str, np.ndarray]) -> list[tuple[float, float]]:
    """(start, end) of each span in which the slave rested (column ``resting``: stopped, held or torque off by
    its supervision) after it had played a command (``command_seq`` or ``cseq`` >= 0): the trips and rests
    the warnings name (common/lab/supervision_warnings.py)."""
    if "resting" not in series or "time_s" not in series:
        return []
    t = np.asarray(series["time_s"], dtype=np.float64)
    rest = np.asarray(series["resting"], dtype=np.float64) > 0.5
    seq = series.get("command_seq", series.get("cseq"))
    if seq is not None:
        played = np.maximum.accumulate(np.nan_to_num(np.asarray(seq, dtype=np.float64), nan=-1.0)) >= 0
        rest &= played
    edges = np.diff(np.concatenate(([0], rest.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends)]


def shade_supervision(ax, series: Mapping[str, np.ndarray], label: bool = True, run: str = "") -> None:
    """A red span over each of :func:`supervision_spans` (gid ``supervision:N``, or ``supervision:RUN:N`` with its
    label naming the run where a figure draws more than one)."""
    for i, (a, b) in enumerate(supervision_spans(series)):
        ax.axvspan(a, b, color="tab:red", alpha=0.15, lw=0, gid=f"supervision:{run}:{i}" if run else f"supervision:{i}",
                   label=(f"{run + ': ' if run else ''}slave stopped by its supervision (see the warnings)"
                          if label and i == 0 else "_nolegend_"))


def zoom_to_metrics_window(ax, t, ys, info: RunInfo, win: tuple[float, float], margin: float = 0.12) -> None:
    """y limits from the data in the metrics window (the start-up transient would swamp the
    scale); says so on the axes when data outside the window are clipped."""
    t = np.asarray(t)
    sel = (t >= win[0] - 1e-12) & (t <= win[1] + 1e-12)
    inside = np.concatenate([np.asarray(y)[sel] for y in ys]) if ys else np.empty(0)
    inside = inside[np.isfinite(inside)]
    if inside.size == 0:
        return
    lo, hi = float(inside.min()), float(inside.max())
    lo, hi = min(lo, 0.0), max(hi, 0.0)
    pad = margin * (hi - lo) if hi > lo else 1.0
    lo, hi = lo - pad, hi + pad
    everything = np.concatenate([np.asarray(y) for y in ys])
    everything = everything[np.isfinite(everything)]
    if everything.size and (everything.min() < lo or everything.max() > hi):
        ax.set_ylim(lo, hi)
        ax.text(0.99, 0.03, f"y scale: the metrics window; data outside it clipped "
                f"(full range {everything.min():.0f} to {everything.max():.0f})",
                transform=ax.transAxes, fontsize=7, color="0.35", va="bottom", ha="right")


def line_by_gid(fig, gid: str):
    """The Line2D of a figure whose gid is ``gid`` (KeyError if none)."""
    for ax in fig.axes:
        for line in ax.lines:
            if line.get_gid() == gid:
                return line
    raise KeyError(gid)


def paper_figure(info: RunInfo, what: str, smc: bool | None = None) -> str:
    """The paper figure a plot corresponds to, as a 'cf. paper Fig. N' text ('' when none)."""
    smc = info.smc_enabled if smc is None else smc
    tri = info.reference_kind == "triangle"
    if what == "positions":
        if info.environment_enabled is None:
            return ""
        if not info.environment_enabled:
            return "cf. paper Fig. 4/7 layout, free motion" if not tri else "cf. paper Fig. 9 layout, free motion"
        if smc is False:
            return "cf. paper Fig. 4"
        return "cf. paper Fig. 9" if tri else "cf. paper Fig. 7"
    if what == "errors":
        return "cf. paper Fig. 10" if tri else "cf. paper Fig. 8"
    return ""


def smc_text(info: RunInfo, smc: bool | None = None) -> str:
    smc = info.smc_enabled if smc is None else smc
    if smc is None:
        return "SMC unknown"
    return "SMC on" + (f" ({info.smc_form})" if info.smc_form else "") if smc else "SMC off (uncompensated)"


def env_short(info: RunInfo) -> str:
    if info.environment_enabled is None:
        return "environment unknown"
    return f"wall at {info.wall_position_m * MM:g} mm" if info.wall_position_m is not None else "free motion"


def title(fig, what: str, info: RunInfo, cf: str, ax=None) -> None:
    """A one-line title (what, and the paper figure it corresponds to) and, as the first axes' caption, the
    run: its name, the SMC, the environment and the delays (:func:`caption`)."""
    fig.suptitle(f"{what}" + (f" ({cf})" if cf else ""))
    sub = ", ".join(b for b in (info.name, smc_text(info), env_short(info)) if b)
    ax = ax if ax is not None else fig.axes[0]
    ax.set_title(sub + "; " + delay_line(info).strip(), fontsize=8, loc="left", color="0.3")


def caption(fig) -> str:
    """The run's caption of a figure (the first axes' left title)."""
    return fig.axes[0].get_title(loc="left")


def delay_line(info: RunInfo) -> str:
    text = f"forward {info.delay_forward}; backward {info.delay_backward}"
    if info.switches:
        text += f"; {len(info.switches)} live switch{'es' if len(info.switches) > 1 else ''} (dotted lines)"
    return f"\ndelay: {text}"


def mark_switches(ax, info: RunInfo, label: bool = True) -> None:
    """A vertical line at each live profile switch with a known instant (gid ``switch:N``)."""
    for i, w in enumerate(info.switches):
        if w.get("t_s") is None:
            continue
        ax.axvline(float(w["t_s"]), color="tab:purple", lw=1.0, ls=":", gid=f"switch:{i}",
                   label=f"netem set {w['direction']} at {float(w['t_s']):.2f} s" if label else "_nolegend_")


STYLE_FILE = Path(__file__).with_name("teleop.mplstyle")
FORMATS = ("png", "pdf", "svg")
#: what each format may carry that would make two writes of one figure differ (a date, the software)
_METADATA = {"png": {"Software": None}, "pdf": {"Creator": None, "Producer": None, "CreationDate": None},
             "svg": {"Creator": None, "Date": None}}


def style():
    """The package's figure style (:data:`STYLE_FILE`) as a context: build figures inside it (matplotlib
    reads most settings when an artist is made)."""
    import matplotlib

    return matplotlib.rc_context(fname=str(STYLE_FILE))


def save_figures(figures: Mapping[str, Any], out_dir: Path, fmt: str = "png") -> dict[str, Path]:
    """Write each figure as ``<name>.<fmt>`` (png: exactly :data:`FIG_PIXELS`; pdf and svg: vector, the same
    size in inches) and return the paths."""
    if fmt not in FORMATS:
        raise ValueError(f"figure format: one of {', '.join(FORMATS)}, got {fmt!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, fig in figures.items():
        path = out_dir / f"{name}.{fmt}"
        fig.savefig(path, dpi=FIG_DPI, format=fmt, metadata=_METADATA[fmt])
        paths[name] = path
    return paths


def png_size(path: str | Path) -> tuple[int, int]:
    """(width, height) in pixels from a PNG's IHDR chunk."""
    import struct

    with open(path, "rb") as fh:
        head = fh.read(24)
    if head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        raise ValueError(f"{path}: not a PNG file")
    return struct.unpack(">II", head[16:24])
