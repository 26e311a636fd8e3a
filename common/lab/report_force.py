"""Figures and tables of force feedback (issue 12): ``teleop report``'s force figure and ``teleop compare
--feedback`` (the feedback modes side by side). Pure functions of a run's series, as common/lab/report.py.

The force figure (:func:`force_figure`, ``force.png``), from the bilateral columns of
:data:`common.lab.lockstep.BILATERAL_COLUMNS`:

    forces      f_rendered(t): the force the master device applies to the operator's hand;
                f_env(t): the true environment force on the slave;
                f_estimate(t - D_b(t)): the slave's force estimate as it arrives at the master (what direct
                  force reflection renders), D_b the backward delay in force there (``delay_backward``);
                rendered leads the slave's force by the forward delay, the delayed estimate lags it by the
                backward one: the model mode renders the wall where the device is, now
    error       e_F(t) = f_rendered(t - D_c) - f_env(t), the force-feedback error of
                common/lab/bilateral_metrics.py (aligned by the forward delay D_c), over contact ticks
    stiffness   the slave's estimate +- 2 standard deviations, the stiffness rendered on the master, the true one
    wall        the same for the wall position, with the device's position

Every line carries its source as its gid (``f_rendered``, ``f_env``, ``f_estimate_delayed``, ``e_F``,
``k_estimate``, ``k_rendered``, ``k_env``, ``xw_estimate``, ``xw_rendered``, ``x_wall``, ``x_device``;
in the comparison ``<gid>:<mode>``), found with common.lab.report_plot.line_by_gid.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from common.lab import report, report_plot
from common.lab.bilateral_metrics import aligned_force_error, fill_gaps

FORCE_COLUMNS = ("f_rendered", "f_env", "x_device")
MODES = ("none", "direct", "model")
BILATERAL_ROWS = (  # key, label, unit, factor
    ("force_feedback_error_rms_n", "force-feedback error RMS", "N", 1.0),
    ("force_feedback_error_max_n", "force-feedback error max", "N", 1.0),
    ("environment_force_max_n", "environment force max", "N", 1.0),
    ("stiffness_estimate_n_per_m", "stiffness estimate (final)", "N/m", 1.0),
    ("damping_estimate_n_s_per_m", "damping estimate (final)", "N s/m", 1.0),
    ("wall_position_estimate_m", "wall position estimate (final)", "mm", 1e3),
    ("estimate_converged_s", "stiffness within 5 % after", "s", 1.0),
    ("wall_estimate_converged_s", "wall within 0.2 mm after", "s", 1.0),
    ("master_penetration_max_m", "master penetration max", "mm", 1e3),
    ("port_energy_min_j", "port energy min", "mJ", 1e3),
    ("energy_burst_j", "energy burst max", "mJ", 1e3),
    ("stable", "stable (bounded and passive)", "", None),
)
_COLORS = {"f_rendered": "tab:blue", "f_env": "tab:brown", "f_estimate_delayed": "tab:purple", "e_F": "tab:red",
           "k_estimate": "tab:green", "k_rendered": "tab:blue", "k_env": "k", "xw_estimate": "tab:green",
           "xw_rendered": "tab:blue", "x_wall": "k", "x_device": "0.5", "none": "0.5", "direct": "tab:red",
           "model": "tab:blue"}


def has_force(series: Mapping[str, np.ndarray]) -> bool:
    return all(c in series for c in FORCE_COLUMNS)


def _period(t: np.ndarray) -> float:
    return float(t[1] - t[0]) if t.size > 1 else 1e-3


def delayed(values: np.ndarray, delay_s: np.ndarray, period_s: float) -> np.ndarray:
    """values[j - D[j] / T] (NaN where D is not known or reaches before the start)."""
    n = values.size
    ok = np.isfinite(delay_s)
    lag = np.zeros(n, dtype=np.int64)
    lag[ok] = np.rint(delay_s[ok] / period_s).astype(np.int64)
    src = np.arange(n) - lag
    ok &= (src >= 0) & (src < n)
    out = np.full(n, np.nan)
    out[ok] = values[src[ok]]
    return out


def _line(ax, t, y, gid, label, factor=1.0, **kw):
    (line,) = ax.plot(t, np.asarray(y, dtype=np.float64) * factor, label=label, gid=gid,
                      color=kw.pop("color", _COLORS.get(gid.split(":")[0])), **kw)
    return line


def _band(ax, t, mid, std, factor, gid, label, color):
    lo, hi = (mid - 2.0 * std) * factor, (mid + 2.0 * std) * factor
    ok = np.isfinite(lo) & np.isfinite(hi)
    if ok.any():
        ax.fill_between(t, np.where(ok, lo, np.nan), np.where(ok, hi, np.nan), color=color, alpha=0.2, lw=0,
                        gid=gid, label=label)


def force_figure(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None):
    info = report.run_info(metadata)
    s = fill_gaps(series)
    t = s["time_s"]
    T = _period(t)
    mode = ((metadata or {}).get("scenario") or {}).get("feedback", {}).get("mode", "?")
    fig, (ax_f, ax_e, ax_k, ax_x) = report_plot.new_figure(4, height_ratios=(1.6, 0.8, 1.0, 1.0))
    _line(ax_f, t, s["f_env"], "f_env", "wall force on the slave (true)", lw=1.4)
    _line(ax_f, t, s["f_rendered"], "f_rendered", f"force the master device renders\nto the operator ({mode})", lw=1.1)
    if "f_estimate" in s and "delay_backward" in s:
        _line(ax_f, t, delayed(s["f_estimate"], s["delay_backward"], T), "f_estimate_delayed",
              "slave's force estimate as it\nreaches the master, F̂(t − D_b)", lw=0.9, ls="--")
    ax_f.axhline(0.0, color="k", lw=0.6)
    ax_f.set_ylabel("force [N]\n(+: toward −x)")
    report_plot.legend(ax_f, loc="upper left", fontsize=7, framealpha=0.85)
    if "delay_forward" in s:
        e = aligned_force_error(s["f_rendered"], s["f_env"], s["delay_forward"], T)
        e = np.where(s["f_env"] > 0.0, e, np.nan)
        _line(ax_e, t, e, "e_F", "force-feedback error in contact,\nrendered(t − D_c) − wall force(t)", lw=0.9)
    ax_e.axhline(0.0, color="k", lw=0.6)
    ax_e.set_ylabel("error [N]")
    report_plot.legend(ax_e, loc="upper left", fontsize=7, framealpha=0.85)
    for ax, (est, std, rend, true, factor, unit, extra) in (
            (ax_k, ("k_estimate", "k_std", "k_rendered", "k_env", 1e-3, "stiffness [kN/m]", None)),
            (ax_x, ("xw_estimate", "xw_std", "xw_rendered", "x_wall", 1e3, "wall [mm]", "x_device"))):
        if est in s and std in s:
            _band(ax, t, s[est], s[std], factor, f"{est}:band", "estimate ± 2 standard deviations", _COLORS[est])
            _line(ax, t, s[est], est, "the slave's estimate", factor, lw=1.2)
        if rend in s:
            r = np.where(np.isfinite(s[rend]), s[rend], np.nan)
            _line(ax, t, r, rend, "rendered by the master device", factor, lw=1.0, ls="--")
        if true in s:
            _line(ax, t, s[true], true, "true", factor, lw=1.0, ls=":")
        if extra and extra in s:
            _line(ax, t, s[extra], extra, "master device position", factor, lw=0.6, alpha=0.7)
        ax.set_ylabel(unit)
        report_plot.legend(ax, loc="upper left", fontsize=7, framealpha=0.85, ncol=2)
    win = report_plot.metrics_window(s, info)
    for ax in (ax_f, ax_e, ax_k, ax_x):
        report_plot.shade_metrics_window(ax, info, t, win)
    ref = s.get("k_env")
    if ref is not None and np.isfinite(ref).any():
        k = float(np.nanmax(ref))
        ax_k.set_ylim(0.0, 2.0 * k * 1e-3)
    xw = s.get("x_wall")
    if xw is not None and np.isfinite(xw).any():
        ax_x.set_ylim(float(np.nanmin(xw)) * 1e3 - 1.5, float(np.nanmax(xw)) * 1e3 + 1.5)
    report_plot.title(fig, f"Force feedback ({mode}): rendered, true and delayed estimate", info, "")
    return fig


def _fmt(v: Any, factor) -> str:
    if factor is None:
        return str(v)
    try:
        x = float(v) * factor
    except (TypeError, ValueError):
        return "-"
    if not np.isfinite(x):
        return "nan"
    return f"{x:.0f}" if abs(x) >= 1000 else f"{x:.5g}"


def bilateral_markdown(metrics: Mapping[str, Any], title: str = "## Force feedback") -> str:
    lines = [title, "", "| metric | value | unit |", "|---|---:|---|"]
    for key, label, unit, factor in BILATERAL_ROWS:
        if key in metrics:
            lines.append(f"| {label} | {_fmt(metrics[key], factor)} | {unit} |")
    return "\n".join(lines) + "\n"


def compare_modes_markdown(by_mode: Mapping[str, Mapping[str, Any]], info: report.RunInfo,
                           figures: Mapping[str, str] | None = None) -> str:
    modes = list(by_mode)
    lines = [f"# Feedback modes compared: {info.name}", ""]
    if info.delay_text:
        lines.append(f"- delay: {info.delay_text}")
    lines.append(f"- metrics over each run's window, from {info.metrics_start_s:g} s after the first command the slave played "
                 "to the last (common/lab/bilateral_metrics.py)")
    lines += ["", "| metric | " + " | ".join(report.column_header(m, by_mode[m]) for m in modes) + " | unit |",
              "|---|" + "---:|" * len(modes) + "---|"]
    for key, label, unit, factor in BILATERAL_ROWS + tuple((k, lbl, u, f) for k, lbl, u, f in
                                                           (("model_following_error_max_m", "model-following error max", "µm", 1e6),
                                                            ("tracking_error_max_m", "tracking error max", "µm", 1e6))):
        lines.append(f"| {label} | " + " | ".join(_fmt(by_mode[m].get(key), factor) for m in modes) + f" | {unit} |")
    lines += report.column_notes(by_mode)
    if figures:
        lines += ["", "## Figures", ""]
        for name, file in figures.items():
            lines.append(f"![{name}]({file})")
    return "\n".join(lines) + "\n"


def compare_modes_figure(by_mode: Mapping[str, Mapping[str, np.ndarray]], metadata: Mapping[str, Any] | None):
    """Per mode: the slave's true force and the force rendered for it (aligned by the forward delay), the
    force-feedback error, and the port energy, the work the operator did on the feedback (negative: the
    feedback handed energy back). A mode whose slave its supervision stopped (a trip, a rest) has a dotted line in
    its colour where each stop begins (gid ``stop:<mode>:<i>``, named with its instant); a mode without a metrics
    window is called void in its label."""
    info = report.run_info(metadata)
    fig, (ax_f, ax_e, ax_w) = report_plot.new_figure(3, height_ratios=(1.4, 1.0, 1.0))
    t = win = None
    for mode, series in by_mode.items():
        s = fill_gaps(series)
        t = s["time_s"]
        win = report_plot.metrics_window(s, info)
        T = _period(t)
        color = _COLORS.get(mode)
        void = "" if np.isfinite(win[0]) else " (void run: no metrics window)"
        _line(ax_f, t, s["f_env"], f"f_env:{mode}", f"{mode}{void}: wall force on the slave", lw=1.3, color=color)
        for i, (a, _b) in enumerate(report_plot.supervision_spans(s)):
            for ax in (ax_f, ax_e, ax_w):
                ax.axvline(a, color=color, ls=":", lw=1.4, gid=f"stop:{mode}:{i}",
                           label=f"{mode}: slave stopped by its supervision at {a:.2f} s (see the notes)"
                           if ax is ax_f else "_nolegend_")
        rendered_at_slave = np.full(t.size, np.nan)
        if "delay_forward" in s:  # f_rendered(t - D_c): what the operator felt for the position the slave is at
            rendered_at_slave = delayed(s["f_rendered"], s["delay_forward"], T)
        if mode != "none":
            _line(ax_f, t, rendered_at_slave, f"f_rendered:{mode}", f"{mode}: rendered (t − D_c)", lw=0.9, ls="--",
                  color=color)
        e = np.where(s["f_env"] > 0.0, rendered_at_slave - s["f_env"], np.nan)
        _line(ax_e, t, e, f"e_F:{mode}", f"{mode}", lw=0.9, color=_COLORS.get(mode))
        w = np.concatenate(([0.0], np.cumsum(s["f_rendered"][:-1] * np.diff(s["x_device"]))))
        _line(ax_w, t, w, f"port_energy:{mode}", f"{mode}", 1e3, lw=1.0, color=_COLORS.get(mode))
    ax_f.set_ylabel("force [N]")
    ax_e.set_ylabel("force-feedback\nerror [N]")
    ax_w.set_ylabel("operator's work on\nthe feedback [mJ]")
    for ax in (ax_f, ax_e, ax_w):
        ax.axhline(0.0, color="k", lw=0.6)
        if t is not None:
            report_plot.shade_metrics_window(ax, info, t, win)
        report_plot.legend(ax, loc="upper left", fontsize=7, framealpha=0.85, ncol=2)
    lim = max((np.nanmax(np.abs(line.get_ydata()[t >= info.metrics_start_s])) for line in ax_e.lines
               if line.get_gid() == "e_F:model"), default=1.0)
    ax_e.set_ylim(-4.0 * lim, 4.0 * lim)  # the model mode's error visible; the others run off the scale
    report_plot.title(fig, f"Force feedback modes compared: {', '.join(by_mode)}", info, "")
    return fig
