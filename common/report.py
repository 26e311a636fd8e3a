"""Figures and metric tables of a run, in the style of the paper's Fig. 4 and 7-10.

Everything here is a pure function of a run's time series (the columns of
:data:`common.lockstep.COLUMNS`, SI units, one row per tick) and its metadata (the JSON that
``teleop sim --out`` stores under the Parquet schema key ``b"teleop"``: ``{"scenario":
Scenario.to_dict(), "summary": {...}}``). A real-time recording with the same column names works
too; columns it lacks are left out of the plots, and missing metadata falls back to the defaults
of :mod:`common.params` (no wall drawn, metrics from t >= 1 s).

Figures (each a :class:`matplotlib.figure.Figure` on the Agg canvas, never pyplot, so nothing
global is touched; fixed size :data:`FIG_SIZE_IN` at :data:`FIG_DPI`, i.e. :data:`FIG_PIXELS`):

    positions  x_master, x_master_delayed, x_slave, x_virtual in mm, the wall if enabled (Fig. 4/7/9)
    errors     e_trk = x_slave - x_master_delayed and e_mf = x_virtual - x_slave in um   (Fig. 8/10)
    control    i_command, u_smc, current in A; dob_estimate and f_env in N
    delays     delay_forward, delay_backward in ms

and for ``teleop compare`` (SMC on vs off on the same scenario):

    compare_errors     tracking and model-following errors, compensated vs uncompensated (Fig. 8/10)
    compare_positions  position responses of both runs (Fig. 7/9 above Fig. 4)

Every plotted data line carries its source as its gid (the column name, or ``e_trk``, ``e_mf``,
``wall``; in the comparison ``<name>:compensated`` / ``<name>:uncompensated``), so a test or a
caller can find it with :func:`line_by_gid`. The y data are the column times the unit factor in
the axis label (:data:`MM`, :data:`UM`, :data:`MS`); x data are ``time_s`` unchanged.

Metrics are :func:`common.metrics.compute_metrics` over the series, with the keys ``teleop sim
--json`` prints.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from common.metrics import compute_metrics

FIG_SIZE_IN = (10.0, 6.5)
FIG_DPI = 120
FIG_PIXELS = (int(round(FIG_SIZE_IN[0] * FIG_DPI)), int(round(FIG_SIZE_IN[1] * FIG_DPI)))  # (width, height)

MM = 1e3
UM = 1e6
MS = 1e3

REPORT_FIGURES = ("positions", "errors", "control", "delays")
COMPARE_FIGURES = ("compare_errors", "compare_positions")

METRIC_ROWS = (  # key, label, unit, factor
    ("model_following_error_max_m", "model-following error max \\|e_mf\\|", "um", UM),
    ("model_following_error_rms_m", "model-following error RMS", "um", UM),
    ("tracking_error_max_m", "tracking error max \\|e_trk\\|", "um", UM),
    ("tracking_error_rms_m", "tracking error RMS", "um", UM),
    ("contact_force_max_n", "contact force max", "N", 1.0),
    ("duration_s", "duration", "s", 1.0),
    ("ticks", "ticks", "", 1),
)
RATIO_KEYS = tuple(k for k, *_ in METRIC_ROWS[:5])

_COLORS = {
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


# ----------------------------------------------------------------------------- run data


@dataclass(frozen=True)
class RunInfo:
    """What the figures need from a run's metadata (defaults when it has none)."""

    name: str = "run"
    smc_enabled: bool | None = None
    smc_form: str | None = None
    environment_enabled: bool = False
    wall_position_m: float | None = None
    reference_kind: str | None = None
    metrics_start_s: float = 1.0
    delay_text: str = ""
    summary: Mapping[str, Any] = field(default_factory=dict)


def run_info(metadata: Mapping[str, Any] | None) -> RunInfo:
    md = metadata or {}
    sc = md.get("scenario") or {}
    summary = md.get("summary") or {}
    if not isinstance(sc, Mapping):  # a recording may store only the scenario's name
        sc = {"name": str(sc)}
    env = sc.get("environment") or {}
    smc = sc.get("smc") or {}
    run = sc.get("run") or {}
    ref = sc.get("reference") or {}
    env_on = bool(env.get("enabled", False))
    smc_on = smc.get("enabled", summary.get("smc"))
    return RunInfo(
        name=str(sc.get("name") or summary.get("scenario") or "run"),
        smc_enabled=None if smc_on is None else bool(smc_on),
        smc_form=smc.get("form"),
        environment_enabled=env_on,
        wall_position_m=float(env["wall_position_m"]) if env_on and "wall_position_m" in env else None,
        reference_kind=ref.get("kind"),
        metrics_start_s=float(run.get("metrics_start_s", 1.0)),
        delay_text=_delay_text(sc.get("delay") or {}),
        summary=summary,
    )


def _delay_text(delay: Mapping[str, Any]) -> str:
    parts = []
    for name in ("forward", "backward"):
        d = delay.get(name)
        if not d:
            continue
        text = f"{name} {1e3 * float(d.get('base_s', 0.0)):.0f} ms"
        if d.get("kind") == "uniform":
            text += f" +- {1e3 * float(d.get('spread_s', 0.0)):.0f} ms"
        if d.get("loss"):
            text += f", {100 * float(d['loss']):g} % loss"
        parts.append(text)
    return "; ".join(parts)


def find_series_file(run: str | Path) -> Path:
    """A run directory's series.parquet (or series.csv), or the file itself."""
    p = Path(run)
    if p.is_dir():
        for name in ("series.parquet", "series.csv"):
            if (p / name).is_file():
                return p / name
        raise FileNotFoundError(f"{p}: no series.parquet or series.csv in this directory")
    if p.is_file():
        return p
    raise FileNotFoundError(f"{p}: no such run directory or series file")


def load_run(run: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any], Path]:
    """(series, metadata, series file) of a run directory or series file."""
    from common.timeseries import read_series

    path = find_series_file(run)
    series, metadata = read_series(path)
    if "time_s" not in series:
        raise ValueError(f"{path}: no time_s column")
    if not metadata and (path.parent / "metrics.json").is_file():  # CSV runs keep their summary beside
        try:
            metadata = {"summary": json.loads((path.parent / "metrics.json").read_text())}
        except json.JSONDecodeError:
            pass
    return series, metadata, path


def error_series(series: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """e_trk and e_mf in m, as common.metrics defines them (only those the columns allow)."""
    out = {}
    if "x_slave" in series and "x_master_delayed" in series:
        out["e_trk"] = np.asarray(series["x_slave"]) - np.asarray(series["x_master_delayed"])
    if "x_virtual" in series and "x_slave" in series:
        out["e_mf"] = np.asarray(series["x_virtual"]) - np.asarray(series["x_slave"])
    return out


# ----------------------------------------------------------------------------- metrics


def run_metrics(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None) -> dict[str, Any]:
    """The keys of ``teleop sim --json``: scenario, smc, the metrics (recomputed from the series),
    and wall_time_s / link when the stored summary has them."""
    info = run_info(metadata)
    m = compute_metrics(dict(series), info.metrics_start_s).to_dict()
    out: dict[str, Any] = {"scenario": info.name, "smc": info.smc_enabled, **m}
    for k in ("wall_time_s", "link"):
        if k in info.summary:
            out[k] = info.summary[k]
    return out


def _fmt(value: Any, unit: str, factor: float) -> str:
    if value is None:
        return "-"
    if unit == "":
        return str(int(value))
    v = float(value) * factor
    if not math.isfinite(v):
        return "nan"
    return f"{v:.1f}" if unit == "um" else f"{v:.2f}"


def ratio(uncompensated: Mapping[str, Any], compensated: Mapping[str, Any]) -> dict[str, float | None]:
    """uncompensated / compensated for each error and force metric (None when undefined)."""
    out: dict[str, float | None] = {}
    for k in RATIO_KEYS:
        a, b = uncompensated.get(k), compensated.get(k)
        r = float(a) / float(b) if a is not None and b is not None and float(b) != 0.0 else float("nan")
        out[k] = r if math.isfinite(r) else None
    return out


def metrics_markdown(metrics: Mapping[str, Any], info: RunInfo, source: str = "", figures: Mapping[str, str] | None = None) -> str:
    smc = "on" + (f" ({info.smc_form})" if info.smc_form else "") if info.smc_enabled else "off" if info.smc_enabled is False else "unknown"
    lines = [f"# Run report: {info.name}", ""]
    if source:
        lines.append(f"- series: `{source}`")
    lines.append(f"- SMC: {smc}")
    lines.append("- environment: " + (f"wall at {info.wall_position_m * MM:g} mm" if info.wall_position_m is not None else "none"))
    if info.delay_text:
        lines.append(f"- delay: {info.delay_text}")
    lines.append(f"- metrics over t >= {info.metrics_start_s:g} s (NOTES.md definitions)")
    lines += ["", "| metric | value | unit |", "|---|---:|---|"]
    for key, label, unit, factor in METRIC_ROWS:
        lines.append(f"| {label} | {_fmt(metrics.get(key), unit, factor)} | {unit} |")
    if figures:
        lines += ["", "## Figures", ""]
        for name, file in figures.items():
            lines.append(f"![{name}]({file})")
    return "\n".join(lines) + "\n"


def compare_markdown(compensated: Mapping[str, Any], uncompensated: Mapping[str, Any], info: RunInfo,
                     figures: Mapping[str, str] | None = None) -> str:
    r = ratio(uncompensated, compensated)
    lines = [f"# SMC on vs off: {info.name}", ""]
    lines.append("- compensated: model-following SMC on" + (f" ({info.smc_form})" if info.smc_form else ""))
    lines.append("- uncompensated: SMC off (DOB + CDOB only), otherwise the same scenario")
    lines.append("- environment: " + (f"wall at {info.wall_position_m * MM:g} mm" if info.wall_position_m is not None else "none"))
    if info.delay_text:
        lines.append(f"- delay: {info.delay_text}")
    lines.append(f"- metrics over t >= {info.metrics_start_s:g} s (NOTES.md definitions)")
    lines += ["", "| metric | compensated | uncompensated | unit | ratio uncomp/comp |", "|---|---:|---:|---|---:|"]
    for key, label, unit, factor in METRIC_ROWS:
        rv = r.get(key)
        rtxt = f"{rv:.1f}" if rv is not None else ("-" if key not in r else "n/a")
        lines.append(f"| {label} | {_fmt(compensated.get(key), unit, factor)} | "
                     f"{_fmt(uncompensated.get(key), unit, factor)} | {unit} | {rtxt} |")
    if figures:
        lines += ["", "## Figures", ""]
        for name, file in figures.items():
            lines.append(f"![{name}]({file})")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- figures


def _new_figure(nrows: int, height_ratios=None):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIG_SIZE_IN, dpi=FIG_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False, gridspec_kw={"height_ratios": height_ratios})[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t [s]")
    return fig, list(axes)


def _plot(ax, t, y, gid: str, label: str, factor: float, **kw):
    (line,) = ax.plot(t, np.asarray(y, dtype=np.float64) * factor, label=label, gid=gid,
                      color=kw.pop("color", _COLORS.get(gid.split(":")[0])), **kw)
    return line


def _legend(ax, **kw) -> None:
    """A legend for the axes, if anything on them has a label (a recording may lack the columns)."""
    if any(not h.get_label().startswith("_") for h in ax.lines):
        ax.legend(**kw)


def _shade_metrics_window(ax, info: RunInfo, t) -> None:
    if t.size and info.metrics_start_s > t[0]:
        ax.axvspan(t[0], min(info.metrics_start_s, t[-1]), color="0.5", alpha=0.12, lw=0,
                   label=f"t < {info.metrics_start_s:g} s: not in metrics")


def _zoom_to_metrics_window(ax, t, ys, info: RunInfo, margin: float = 0.12) -> None:
    """y limits from the data in the metrics window (the start-up transient would swamp the
    scale); says so on the axes when data outside the window are clipped."""
    sel = t >= info.metrics_start_s - 1e-12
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
        ax.text(0.99, 0.03, f"y scale: t >= {info.metrics_start_s:g} s; start-up transient clipped "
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
        if not info.environment_enabled:
            return "cf. paper Fig. 4/7 layout, free motion" if not tri else "cf. paper Fig. 9 layout, free motion"
        if smc is False:
            return "cf. paper Fig. 4"
        return "cf. paper Fig. 9" if tri else "cf. paper Fig. 7"
    if what == "errors":
        return "cf. paper Fig. 10" if tri else "cf. paper Fig. 8"
    return ""


def _smc_text(info: RunInfo, smc: bool | None = None) -> str:
    smc = info.smc_enabled if smc is None else smc
    if smc is None:
        return ""
    return "SMC on" + (f" ({info.smc_form})" if info.smc_form else "") if smc else "SMC off (uncompensated)"


def _title(fig, what: str, info: RunInfo, cf: str) -> None:
    sub = ", ".join(b for b in (info.name, _smc_text(info)) if b)
    fig.suptitle(f"{what}" + (f" ({cf})" if cf else "") + (f"\n{sub}" if sub else "") + _delay_line(info), fontsize=11)


def _delay_line(info: RunInfo) -> str:
    return f"\ndelay: {info.delay_text}" if info.delay_text else ""


def _position_lines(ax, series, info: RunInfo, suffix: str = "") -> None:
    t = series["time_s"]
    labels = {
        "x_master": "x_master: master reference x_r(t)",
        "x_master_delayed": "x_master_delayed: x_r(t - D_c(t)), ideal slave reference",
        "x_slave": "x_slave: actual slave",
        "x_virtual": "x_virtual: virtual slave (no environment)",
    }
    styles = {"x_master": {"lw": 1.0, "ls": ":"}, "x_master_delayed": {"lw": 1.6, "ls": "--"},
              "x_slave": {"lw": 1.3}, "x_virtual": {"lw": 1.0, "ls": "-."}}
    for col in ("x_master", "x_master_delayed", "x_slave", "x_virtual"):
        if col in series:
            _plot(ax, t, series[col], col + suffix, labels[col], MM, **styles[col])
    if info.wall_position_m is not None:
        ax.axhline(info.wall_position_m * MM, color="k", lw=1.2, ls=(0, (6, 3)), gid="wall" + suffix,
                   label=f"wall at {info.wall_position_m * MM:g} mm")
    ax.set_ylabel("position [mm]")


def positions_figure(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None):
    info = run_info(metadata)
    fig, (ax,) = _new_figure(1)
    _position_lines(ax, series, info)
    fig.legend(handles=ax.lines, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    _title(fig, "Slave position responses", info, paper_figure(info, "positions"))
    return fig


def errors_figure(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None):
    info = run_info(metadata)
    t = series["time_s"]
    err = error_series(series)
    fig, axes = _new_figure(2)
    spec = (
        ("e_trk", "e_trk = x_slave - x_master_delayed", "tracking error [um]"),
        ("e_mf", "e_mf = x_virtual - x_slave", "model-following error [um]"),
    )
    for ax, (gid, label, ylabel) in zip(axes, spec):
        _shade_metrics_window(ax, info, t)
        if gid in err:
            _plot(ax, t, err[gid], gid, label, UM, lw=1.0)
            _zoom_to_metrics_window(ax, t, [err[gid] * UM], info)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(ylabel)
    handles = [h for a in axes for h in a.lines if h.get_gid() in err] + axes[0].patches[:1]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    _title(fig, "Tracking and model-following errors", info, paper_figure(info, "errors"))
    return fig


def control_figure(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None):
    info = run_info(metadata)
    t = series["time_s"]
    fig, (ax_i, ax_f) = _new_figure(2)
    for col, label, kw in (
        ("current", "current: applied motor current (incl. DOB compensation, saturated)", {"lw": 0.9}),
        ("u_smc", "u_smc: model-following SMC current", {"lw": 0.8, "alpha": 0.9}),
        ("i_command", "i_command: i_c from the master, in force at the slave", {"lw": 1.6}),
    ):
        if col in series:
            _plot(ax_i, t, series[col], col, label, 1.0, **kw)
    ax_i.axhline(0.0, color="k", lw=0.6)
    ax_i.set_ylabel("current [A]")
    _legend(ax_i, loc="upper left", fontsize=8, framealpha=0.85)
    for col, label, kw in (
        ("dob_estimate", "dob_estimate: DOB disturbance estimate tau^_dis", {"lw": 1.2}),
        ("f_env", "f_env: environment (wall) force", {"lw": 1.0, "ls": "--"}),
    ):
        if col in series:
            _plot(ax_f, t, series[col], col, label, 1.0, **kw)
    ax_f.axhline(0.0, color="k", lw=0.6)
    ax_f.set_ylabel("force [N]")
    _legend(ax_f, loc="upper left", fontsize=8, framealpha=0.85)
    _title(fig, "Slave control signals", info, "")
    return fig


def delays_figure(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None):
    info = run_info(metadata)
    t = series["time_s"]
    fig, (ax,) = _new_figure(1)
    for col, label, kw in (
        ("delay_forward", "delay_forward: age of the command in force at the slave", {"lw": 1.4}),
        ("delay_backward", "delay_backward: age of the slave state in use at the master", {"lw": 1.0, "ls": "--"}),
    ):
        if col in series:
            _plot(ax, t, series[col], col, label, MS, **kw)
    ax.set_ylabel("delay [ms]")
    ax.set_ylim(bottom=0.0)
    _legend(ax, loc="lower right", fontsize=8, framealpha=0.85)
    _title(fig, "Effective delays (as used by each receiver)", info, "")
    return fig


def report_figures(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None) -> dict[str, Any]:
    """name -> Figure for :data:`REPORT_FIGURES`."""
    return {
        "positions": positions_figure(series, metadata),
        "errors": errors_figure(series, metadata),
        "control": control_figure(series, metadata),
        "delays": delays_figure(series, metadata),
    }


def compare_errors_figure(compensated: Mapping[str, np.ndarray], uncompensated: Mapping[str, np.ndarray],
                          metadata: Mapping[str, Any] | None):
    """Tracking error (top) and model-following error (bottom), SMC on vs off, in um."""
    info = run_info(metadata)
    fig, axes = _new_figure(3, height_ratios=(1.0, 1.0, 0.8))
    runs = (("uncompensated", uncompensated, {"lw": 1.0}), ("compensated", compensated, {"lw": 1.4}))
    spec = (("e_trk", "tracking error\ne_trk [um]"), ("e_mf", "model-following\nerror e_mf [um]"))
    for ax, (gid, ylabel) in zip(axes, spec):
        _shade_metrics_window(ax, info, compensated["time_s"])
        ys = []
        for which, series, kw in runs:
            err = error_series(series)
            if gid in err:
                m = np.nanmax(np.abs(err[gid][series["time_s"] >= info.metrics_start_s - 1e-12]), initial=0.0)
                _plot(ax, series["time_s"], err[gid], f"{gid}:{which}",
                      f"{which} ({'SMC on' if which == 'compensated' else 'SMC off'}), max |{gid}| = {m * UM:.1f} um",
                      UM, color=_COLORS[which], **kw)
                ys.append(err[gid] * UM)
        _zoom_to_metrics_window(ax, compensated["time_s"], ys, info)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(ylabel)
        _legend(ax, loc="upper left", fontsize=8, framealpha=0.85)
    # The compensated errors alone: on the shared scale they are a flat line.
    ax = axes[2]
    _shade_metrics_window(ax, info, compensated["time_s"])
    err = error_series(compensated)
    ys = []
    for gid, label, kw in (("e_trk", "e_trk, compensated", {"lw": 1.2, "color": "tab:blue"}),
                           ("e_mf", "e_mf, compensated", {"lw": 1.0, "color": "tab:green"})):
        if gid in err:
            _plot(ax, compensated["time_s"], err[gid], f"{gid}:compensated:zoom", label, UM, **kw)
            ys.append(err[gid] * UM)
    _zoom_to_metrics_window(ax, compensated["time_s"], ys, info)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("compensated\nonly [um]")
    _legend(ax, loc="upper left", fontsize=8, framealpha=0.85, ncol=2)
    fig.suptitle(f"Compensated and uncompensated errors ({paper_figure(info, 'errors')})\n{info.name}"
                 + _delay_line(info), fontsize=11)
    return fig


def compare_positions_figure(compensated: Mapping[str, np.ndarray], uncompensated: Mapping[str, np.ndarray],
                             metadata: Mapping[str, Any] | None):
    """Position responses with the SMC (top) and without it (bottom), same axes, in mm."""
    info = run_info(metadata)
    fig, axes = _new_figure(2)
    for ax, (which, series, smc) in zip(axes, (("compensated", compensated, True), ("uncompensated", uncompensated, False))):
        _position_lines(ax, series, info, suffix=f":{which}")
        for line in ax.lines:  # one run per panel: keep the column name in the legend short
            line.set_label(line.get_label().split(":")[0])
        ax.set_title(f"{_smc_text(info, smc)} ({paper_figure(info, 'positions', smc)})", fontsize=10)
    fig.legend(handles=axes[0].lines, loc="outside lower center", ncol=5, fontsize=8, frameon=False)
    lo = min(a.get_ylim()[0] for a in axes)
    hi = max(a.get_ylim()[1] for a in axes)
    for a in axes:
        a.set_ylim(lo, hi)
    fig.suptitle(f"Slave position responses, SMC on vs off\n{info.name}" + _delay_line(info), fontsize=11)
    return fig


def compare_figures(compensated: Mapping[str, np.ndarray], uncompensated: Mapping[str, np.ndarray],
                    metadata: Mapping[str, Any] | None) -> dict[str, Any]:
    """name -> Figure for :data:`COMPARE_FIGURES`; ``metadata`` is the compensated run's."""
    return {
        "compare_errors": compare_errors_figure(compensated, uncompensated, metadata),
        "compare_positions": compare_positions_figure(compensated, uncompensated, metadata),
    }


def save_figures(figures: Mapping[str, Any], out_dir: Path) -> dict[str, Path]:
    """Write each figure as ``<name>.png`` (exactly :data:`FIG_PIXELS`) and return the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, fig in figures.items():
        path = out_dir / f"{name}.png"
        fig.savefig(path, dpi=FIG_DPI, format="png", metadata={"Software": None})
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
