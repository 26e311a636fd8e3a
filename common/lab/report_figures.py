"""The report figures of a run, in the style of the paper's Fig. 4 and 7-10, and of an SMC on / off comparison.

Each is a pure function of a run's time series (the columns of :data:`common.lab.lockstep.COLUMNS`, SI units,
one row per tick) and its metadata (common.lab.report): columns a recording lacks are left out, what the
metadata does not say is labelled "unknown" (no wall drawn, no "free motion" claimed).

    positions  x_master, x_master_delayed, x_slave, x_virtual in mm, the wall if enabled (Fig. 4/7/9)
    errors     e_trk = x_slave - x_master_delayed and e_mf = x_virtual - x_slave in µm   (Fig. 8/10)
    control    i_command, u_smc, current in A; dob_estimate and f_env in N
    delays     delay_forward, delay_backward in ms

and for ``teleop compare`` (SMC on vs off on the same scenario):

    compare_errors     tracking and model-following errors, compensated vs uncompensated (Fig. 8/10)
    compare_positions  position responses of both runs (Fig. 7/9 above Fig. 4)

Line gids are the column name, or ``e_trk``, ``e_mf``, ``wall``; in the comparison ``<name>:compensated``
/ ``<name>:uncompensated``. The y data are the column times the unit factor in the axis label
(:data:`common.lab.report.MM`, ``UM``, ``MS``); x data are ``time_s`` unchanged.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from common.lab.report import MM, MS, UM, RunInfo, error_series, run_info
from common.lab.report_plot import (COLORS, delay_line, env_short, legend, mark_switches, metrics_window, new_figure,
                                paper_figure, plot_line, shade_metrics_window, shade_supervision, smc_text, title,
                                zoom_to_metrics_window)

REPORT_FIGURES = ("positions", "errors", "control", "delays")
COMPARE_FIGURES = ("compare_errors", "compare_positions")


def position_lines(ax, series, info: RunInfo, suffix: str = "") -> None:
    t = series["time_s"]
    master = "master device (held by the operator)" if info.master_device else "master reference"
    labels = {
        "x_master": (f"{master} at the command played, x_r(t − D_c)" if info.alignment == "cseq"
                     else f"{master}, x_r(t)"),
        "x_master_delayed": f"{master} as the slave plays it, x_r(t − D_c(t))",
        "x_slave": "slave (true position)",
        "x_virtual": "virtual slave (no environment)",
    }
    styles = {"x_master": {"lw": 1.0, "ls": ":"}, "x_master_delayed": {"lw": 1.6, "ls": "--"},
              "x_slave": {"lw": 1.3}, "x_virtual": {"lw": 1.0, "ls": "-."}}
    for col in ("x_master", "x_master_delayed", "x_slave", "x_virtual"):
        if col == "x_master" and "x_master_now" in series:  # a real-time run whose clocks could be related
            plot_line(ax, t, series["x_master_now"], col + suffix, f"{master}, x_r(t) (the two loops' clocks "
                      "related, to about a tick)", MM, **styles[col])
        elif col in series:
            plot_line(ax, t, series[col], col + suffix, labels[col], MM, **styles[col])
    if info.wall_position_m is not None:
        ax.axhline(info.wall_position_m * MM, color="k", lw=1.2, ls=(0, (6, 3)), gid="wall" + suffix,
                   label=f"wall at {info.wall_position_m * MM:g} mm")
    ax.set_ylabel("position [mm]")


def positions_figure(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None):
    info = run_info(metadata)
    fig, (ax,) = new_figure(1)
    position_lines(ax, series, info)
    mark_switches(ax, info)
    shade_supervision(ax, series)
    fig.legend(handles=ax.lines + [p for p in ax.patches if (p.get_gid() or "") == "supervision:0"],
               loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    title(fig, "Slave position responses", info, paper_figure(info, "positions"))
    return fig


def errors_figure(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None):
    info = run_info(metadata)
    t = series["time_s"]
    err = error_series(series)
    win = metrics_window(series, info)
    fig, axes = new_figure(2)
    spec = (
        ("e_trk", "tracking error, slave − delayed reference", "tracking error [µm]"),
        ("e_mf", "model-following error, virtual slave − slave", "model-following error [µm]"),
    )
    for ax, (gid, label, ylabel) in zip(axes, spec):
        shade_metrics_window(ax, info, t, win)
        shade_supervision(ax, series)
        if gid in err:
            plot_line(ax, t, err[gid], gid, label, UM, lw=1.0)
            zoom_to_metrics_window(ax, t, [err[gid] * UM], info, win)
        mark_switches(ax, info, label=False)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(ylabel)
    handles = [h for a in axes for h in a.lines if h.get_gid() in err] + axes[0].patches[:1]
    handles += [p for p in axes[0].patches if (p.get_gid() or "") == "supervision:0"]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    title(fig, "Tracking and model-following errors", info, paper_figure(info, "errors"))
    return fig


def control_figure(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None):
    info = run_info(metadata)
    t = series["time_s"]
    fig, (ax_i, ax_f) = new_figure(2)
    for col, label, kw in (
        ("current", "motor current applied\n(DOB compensation included, saturated)", {"lw": 0.9}),
        ("u_smc", "model-following SMC current", {"lw": 0.8, "alpha": 0.9}),
        ("i_command", "master's command current\nin force at the slave", {"lw": 1.6}),
    ):
        if col in series:
            plot_line(ax_i, t, series[col], col, label, 1.0, **kw)
    ax_i.axhline(0.0, color="k", lw=0.6)
    shade_supervision(ax_i, series)
    shade_supervision(ax_f, series, label=False)
    ax_i.set_ylabel("current [A]")
    legend(ax_i, loc="upper left", fontsize=8, framealpha=0.85)
    for col, label, kw in (
        ("dob_estimate", "disturbance observer's estimate", {"lw": 1.2}),
        ("f_env", "wall force on the slave", {"lw": 1.0, "ls": "--"}),
    ):
        if col in series:
            plot_line(ax_f, t, series[col], col, label, 1.0, **kw)
    ax_f.axhline(0.0, color="k", lw=0.6)
    ax_f.set_ylabel("force [N]")
    legend(ax_f, loc="upper left", fontsize=8, framealpha=0.85)
    title(fig, "Slave control signals", info, "")
    return fig


def delays_figure(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None,
                  raw: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None):
    """The effective (played) delay per direction; with ``raw`` (a relay record: direction -> (departure on the
    run's time axis, held delay) per packet, common/lab/report_delay.raw_delay_points) each packet's raw delay
    under it as dots (gid ``raw:<direction>``, rasterized in a vector file: thousands of points)."""
    info = run_info(metadata)
    t = series["time_s"]
    fig, (ax,) = new_figure(1)
    for direction in ("forward", "backward"):
        color = COLORS.get(f"delay_{direction}")
        if raw and direction in raw and raw[direction][0].size:
            dep, held = raw[direction]
            ax.plot(dep, np.asarray(held) * MS, ls="none", marker=".", ms=1.5, alpha=0.35, color=color,
                    gid=f"raw:{direction}", rasterized=True, label=f"{direction}: raw delay of each packet\n(relay record)")
    for col, label, kw in (
        ("delay_forward", "forward: age of the command\nin force at the slave (played)", {"lw": 1.4}),
        ("delay_backward", "backward: age of the slave's state\nin use at the master", {"lw": 1.0, "ls": "--"}),
    ):
        if col in series:
            plot_line(ax, t, series[col], col, label, MS, **kw)
    mark_switches(ax, info)
    ax.set_ylabel("delay [ms]")
    ax.set_ylim(bottom=0.0)
    legend(ax, loc="lower right", fontsize=8, framealpha=0.85)
    leg = ax.get_legend()
    for h in (getattr(leg, "legend_handles", None) or getattr(leg, "legendHandles", None) or []) if leg else []:
        if getattr(h, "get_marker", lambda: None)() == ".":  # the raw packets' dots, readable in the legend
            h.set_markersize(8)
            h.set_alpha(0.8)
    title(fig, "Raw and effective delays" if raw else "Effective delays, as each receiver plays them", info, "")
    return fig


def report_figures(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None,
                   raw: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None) -> dict[str, Any]:
    """name -> Figure for :data:`REPORT_FIGURES`."""
    return {
        "positions": positions_figure(series, metadata),
        "errors": errors_figure(series, metadata),
        "control": control_figure(series, metadata),
        "delays": delays_figure(series, metadata, raw),
    }


def compare_errors_figure(compensated: Mapping[str, np.ndarray], uncompensated: Mapping[str, np.ndarray],
                          metadata: Mapping[str, Any] | None):
    """Tracking error (top) and model-following error (bottom), SMC on vs off, in µm; each run's maximum over its own
    metrics window (the table's), the spans a run's slave was stopped by its supervision shaded and named."""
    info = run_info(metadata)
    win = metrics_window(compensated, info)
    wins = {"compensated": win, "uncompensated": metrics_window(uncompensated, info)}
    who = {"compensated": "with SMC", "uncompensated": "without SMC"}
    fig, axes = new_figure(3, height_ratios=(1.0, 1.0, 0.8))
    runs = (("uncompensated", uncompensated, {"lw": 1.0}), ("compensated", compensated, {"lw": 1.4}))
    spec = (("e_trk", "tracking\nerror [µm]"), ("e_mf", "model-following\nerror [µm]"))
    for ax, (gid, ylabel) in zip(axes, spec):
        shade_metrics_window(ax, info, compensated["time_s"], win)
        for which, series, _kw in runs:
            shade_supervision(ax, series, run=who[which])
        ys = []
        for which, series, kw in runs:
            err = error_series(series)
            if gid in err:
                ts = series["time_s"]
                w0, w1 = wins[which]
                inside = err[gid][(ts >= w0 - 1e-12) & (ts <= w1 + 1e-12)]
                m = np.nanmax(np.abs(inside), initial=0.0) if np.isfinite(inside).any() else float("nan")
                plot_line(ax, series["time_s"], err[gid], f"{gid}:{which}",
                      f"{'with' if which == 'compensated' else 'without'} SMC, max {m * UM:.1f} µm",
                      UM, color=COLORS[which], **kw)
                ys.append(err[gid] * UM)
        zoom_to_metrics_window(ax, compensated["time_s"], ys, info, win)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(ylabel)
        legend(ax, loc="upper left", fontsize=8, framealpha=0.85)
    # The compensated errors alone: on the shared scale they are a flat line.
    ax = axes[2]
    shade_metrics_window(ax, info, compensated["time_s"], win)
    shade_supervision(ax, compensated, run=who["compensated"])
    err = error_series(compensated)
    ys = []
    for gid, label, kw in (("e_trk", "tracking error, with SMC", {"lw": 1.2, "color": "tab:blue"}),
                           ("e_mf", "model-following error,\nwith SMC", {"lw": 1.0, "color": "tab:green"})):
        if gid in err:
            plot_line(ax, compensated["time_s"], err[gid], f"{gid}:compensated:zoom", label, UM, **kw)
            ys.append(err[gid] * UM)
    zoom_to_metrics_window(ax, compensated["time_s"], ys, info, win)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("with SMC\nonly [µm]")
    legend(ax, loc="upper left", fontsize=8, framealpha=0.85, ncol=2)
    fig.suptitle(f"Errors with and without the SMC ({paper_figure(info, 'errors')})")
    axes[0].set_title(f"{info.name}, {env_short(info)}; {delay_line(info).strip()}", fontsize=8, loc="left",
                      color="0.3")
    return fig


def compare_positions_figure(compensated: Mapping[str, np.ndarray], uncompensated: Mapping[str, np.ndarray],
                             metadata: Mapping[str, Any] | None):
    """Position responses with the SMC (top) and without it (bottom), same axes, in mm."""
    info = run_info(metadata)
    fig, axes = new_figure(2)
    for ax, (which, series, smc) in zip(axes, (("compensated", compensated, True), ("uncompensated", uncompensated, False))):
        position_lines(ax, series, info, suffix=f":{which}")
        for line in ax.lines:  # one run per panel: keep the column name in the legend short
            line.set_label(line.get_label().split(":")[0])
        ax.set_title(f"{smc_text(info, smc)} ({paper_figure(info, 'positions', smc)})", fontsize=9, loc="right")
    fig.legend(handles=axes[0].lines, loc="outside lower center", ncol=3, fontsize=8, frameon=False)  # 5 cut both ends
    lo = min(a.get_ylim()[0] for a in axes)
    hi = max(a.get_ylim()[1] for a in axes)
    for a in axes:
        a.set_ylim(lo, hi)
    fig.suptitle("Slave position responses with and without the SMC")
    axes[0].set_title(f"{info.name}, {env_short(info)}; {delay_line(info).strip()}", fontsize=8, loc="left",
                      color="0.3")
    return fig


def compare_figures(compensated: Mapping[str, np.ndarray], uncompensated: Mapping[str, np.ndarray],
                    metadata: Mapping[str, Any] | None) -> dict[str, Any]:
    """name -> Figure for :data:`COMPARE_FIGURES`; ``metadata`` is the compensated run's."""
    return {
        "compare_errors": compare_errors_figure(compensated, uncompensated, metadata),
        "compare_positions": compare_positions_figure(compensated, uncompensated, metadata),
    }
