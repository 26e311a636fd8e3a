"""Figures of a sweep's results table (matplotlib on the Agg canvas, as common/lab/report_plot.py).

heat map     a metric over two swept keys x, y: cell (i, j) = median of the metric over the ok runs
             with x = xs[i], y = ys[j] (and any other parameters: seeds, further axes); a cell with void runs
             (status "void") is hatched (gid "void:<panel>:<j>:<i>") and labelled with their count; one panel per
             value of the "smc" column (with SMC, without SMC) side by side on one colour scale
             (logarithmic when every value is > 0 and they span more than 20x); a cell without an ok
             run is blank. The image of panel "smc=on"/"smc=off"/"all" has that gid; its array is
             the matrix in display units (rows y, columns x, origin lower left).
seed spread  a metric over one swept key x: the median over the ok runs at each x (over the seeds of
             [sweep.repeat] and any other parameters), with the band from their 10th to 90th
             percentile (numpy's linear interpolation), one line per "smc" value; the lines have gids
             "median:<panel>", "band_low:<panel>", "band_high:<panel>", in display units. An x with void
             runs (status "void") has a cross on the axis' floor in the panel's colour (gid
             "void:<panel>:<i>", i the index of x among the swept values), labelled with their count, and
             a legend entry; the legend stands right of the axes, outside the data.

Display units: metrics ending _m in µm, ending _n in N; swept keys ending _s in ms, _m in mm (N/m
and the like as they are). ``*_data`` functions give the numbers in SI units, the figures scale them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from common.lab.report_plot import FIG_DPI, FIG_SIZE_IN, save_figures, style
from common.lab.sweep.spec import SweepError
from common.lab.sweep.table import read_table

BAND = (0.10, 0.90)
_PARAM_UNITS = (("_n_s_per_m", "N s/m", 1.0), ("_n_per_m", "N/m", 1.0), ("_n_per_a", "N/A", 1.0),
                ("_rad_s", "rad/s", 1.0), ("_hz", "Hz", 1.0), ("_kg", "kg", 1.0), ("_s", "ms", 1e3), ("_m", "mm", 1e3))
_METRIC_UNITS = (("_m", "µm", 1e6), ("_n", "N", 1.0), ("_s", "s", 1.0))
#: words for the keys a sweep usually plots (others: the key itself, with its unit)
_WORDS = {
    "model_following_error_max_m": "model-following error, max", "model_following_error_rms_m": "model-following error, RMS",
    "tracking_error_max_m": "tracking error, max", "tracking_error_rms_m": "tracking error, RMS",
    "contact_force_max_n": "contact force, max", "force_feedback_error_rms_n": "force-feedback error, RMS",
    "delay.forward.base_s": "forward delay", "delay.backward.base_s": "backward delay",
    "delay.forward.spread_s": "forward delay spread", "delay.backward.spread_s": "backward delay spread",
    "environment.stiffness_n_per_m": "wall stiffness", "environment.damping_n_s_per_m": "wall damping",
    "environment.wall_position_m": "wall position", "smc.lambda": "SMC λ", "smc.alpha": "SMC α", "smc.beta": "SMC β",
    "smc.mu": "SMC μ", "dob.cutoff_rad_s": "DOB cutoff", "cdob.cutoff_rad_s": "CDOB cutoff",
}


def unit(key: str, metric: bool = False) -> tuple[str, float]:
    for suffix, name, factor in (_METRIC_UNITS if metric else _PARAM_UNITS):
        if key.endswith(suffix):
            return name, factor
    return "", 1.0


def _label(key: str, metric: bool = False) -> str:
    """The key in words, with its display unit: "forward delay [ms]", "model-following error, max [µm]"."""
    name, _ = unit(key, metric)
    words = _WORDS.get(key, key)
    return f"{words} [{name}]" if name else words


def load(out_dir: str | Path) -> tuple[dict[str, list], dict[str, Any]]:
    out_dir = Path(out_dir)
    table = read_table(out_dir)
    if table is None or table.num_rows == 0:
        raise SweepError(f"{out_dir}: no sweep results there (results.parquet or parts/)")
    meta_file = out_dir / "sweep.json"
    meta = json.loads(meta_file.read_text()) if meta_file.is_file() else {}
    return table.to_pydict(), meta


def axis_keys(meta: dict[str, Any]) -> list[str]:
    """Candidate plot axes: the first key of each dimension, except smc.enabled (the panels)."""
    return [d[0] for d in meta.get("dimensions", []) if d and d[0] != "smc.enabled"]


def panels(cols: dict[str, list]) -> list[tuple[str, Any]]:
    values = set(cols["smc"])
    if values == {True, False}:
        return [("smc=on", True), ("smc=off", False)]
    return [("all", None)]


def _select(cols, metric, panel_value):
    ok = np.array([s == "ok" for s in cols["status"]])
    if panel_value is not None:
        ok &= np.array([v is panel_value or v == panel_value for v in cols["smc"]])
    m = np.array([np.nan if v is None else v for v in cols[metric]], dtype=np.float64)
    return ok & np.isfinite(m), m


def _check(cols, meta, metric, *keys):
    if metric not in cols:
        known = meta.get("metric_keys") or [c for c in cols if c.endswith(("_m", "_n"))]
        raise SweepError(f"--metric {metric}: not a metric of this table (known: {', '.join(known)})")
    for k in keys:
        if k not in cols or k not in meta.get("param_keys", list(cols)):
            raise SweepError(f"axis {k}: not a swept key of this sweep (swept: {', '.join(meta.get('param_keys', []))})")


def _categorical(values) -> bool:
    """A swept key whose values are words or booleans (smc.form, cdob.lag_compensation): an axis of categories."""
    return any(isinstance(v, (str, bool)) for v in values if v is not None)


def _axis(values: list) -> np.ndarray:
    """The sorted swept values as an axis: floats, or the values themselves for a categorical key."""
    return np.array(values, dtype=object) if _categorical(values) else np.array(values, dtype=float)


def heatmap_data(cols, metric: str, x: str, y: str, panel_value=None):
    """(xs, ys, Z median [len(ys), len(xs)], N runs per cell), SI units."""
    sel, m = _select(cols, metric, panel_value)
    xv, yv = cols[x], cols[y]
    xs = sorted({v for v in xv if v is not None})
    ys = sorted({v for v in yv if v is not None})
    xi, yi = {v: i for i, v in enumerate(xs)}, {v: i for i, v in enumerate(ys)}
    cells: dict[tuple[int, int], list[float]] = {}
    for k in np.flatnonzero(sel):
        cells.setdefault((yi[yv[k]], xi[xv[k]]), []).append(m[k])
    z = np.full((len(ys), len(xs)), np.nan)
    n = np.zeros((len(ys), len(xs)), dtype=int)
    for (j, i), vals in cells.items():
        z[j, i] = float(np.median(vals))
        n[j, i] = len(vals)
    return _axis(xs), _axis(ys), z, n


def void_cells(cols, x: str, y: str, panel_value=None) -> np.ndarray:
    """Void runs (status "void": no metrics window) per heat-map cell [len(ys), len(xs)], as heatmap_data's axes."""
    xv, yv = cols[x], cols[y]
    xs = sorted({v for v in xv if v is not None})
    ys = sorted({v for v in yv if v is not None})
    xi, yi = {v: i for i, v in enumerate(xs)}, {v: i for i, v in enumerate(ys)}
    n = np.zeros((len(ys), len(xs)), dtype=int)
    for k, status in enumerate(cols["status"]):
        if status == "void" and (panel_value is None or cols["smc"][k] == panel_value) \
                and xv[k] is not None and yv[k] is not None:
            n[yi[yv[k]], xi[xv[k]]] += 1
    return n


def doubtful_cells(cols, x: str, y: str, panel_value=None) -> np.ndarray:
    """Runs with metrics and warnings (a trip that cut the metrics window short, stalls, ...: the verdict's,
    common.lab.verdict) per heat-map cell [len(ys), len(xs)], as heatmap_data's axes."""
    xv, yv = cols[x], cols[y]
    xs = sorted({v for v in xv if v is not None})
    ys = sorted({v for v in yv if v is not None})
    xi, yi = {v: i for i, v in enumerate(xs)}, {v: i for i, v in enumerate(ys)}
    n = np.zeros((len(ys), len(xs)), dtype=int)
    warned = cols.get("warnings") or [None] * len(cols["status"])
    for k, status in enumerate(cols["status"]):
        if status == "ok" and warned[k] and (panel_value is None or cols["smc"][k] == panel_value) \
                and xv[k] is not None and yv[k] is not None:
            n[yi[yv[k]], xi[xv[k]]] += 1
    return n


def void_points(cols, x: str, panel_value=None) -> tuple[np.ndarray, np.ndarray]:
    """(xs, void runs at each x): every swept value of x (SI units) and how many of its runs are void."""
    xv = cols[x]
    xs = sorted({v for v in xv if v is not None})
    xi = {v: i for i, v in enumerate(xs)}
    n = np.zeros(len(xs), dtype=int)
    for k, status in enumerate(cols["status"]):
        if status == "void" and (panel_value is None or cols["smc"][k] == panel_value) and xv[k] is not None:
            n[xi[xv[k]]] += 1
    return _axis(xs), n


def spread_data(cols, metric: str, x: str, panel_value=None, band=BAND):
    """(xs, median, low, high, n) at each x with an ok run, SI units."""
    sel, m = _select(cols, metric, panel_value)
    groups: dict[Any, list[float]] = {}
    for k in np.flatnonzero(sel):
        groups.setdefault(cols[x][k], []).append(m[k])
    xs = sorted(groups)
    med = [float(np.median(groups[v])) for v in xs]
    lo = [float(np.quantile(groups[v], band[0])) for v in xs]
    hi = [float(np.quantile(groups[v], band[1])) for v in xs]
    return (_axis(xs), np.array(med), np.array(lo), np.array(hi),
            np.array([len(groups[v]) for v in xs]))


def _figure(ncols: int):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIG_SIZE_IN, dpi=FIG_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, list(np.atleast_1d(fig.subplots(1, ncols, squeeze=False)[0]))


def _norm(values: np.ndarray):
    from matplotlib.colors import LogNorm, Normalize

    v = values[np.isfinite(values)]
    if v.size == 0:
        return Normalize(0.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    if lo > 0 and hi / lo > 20:
        return LogNorm(lo, hi)
    return Normalize(lo, hi if hi > lo else lo + 1.0)


def _luminance(rgba) -> float:
    r, g, b = rgba[:3]
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def _num(v: float) -> str:
    """Three significant digits, without an exponent from 0.001 to a million: 5000, 30000, 23.9, 2810."""
    r = float(f"{v:.3g}")
    return f"{r:.3g}" if r != 0.0 and not 1e-3 <= abs(r) < 1e6 else f"{r:f}".rstrip("0").rstrip(".")


def _word(v: Any) -> str:
    return ("true" if v else "false") if isinstance(v, bool) else str(v)


def _ticks(values: np.ndarray, key: str) -> list[str]:
    if values.dtype == object:
        return [_word(v) for v in values]
    _, f = unit(key)
    return [_num(v * f) for v in values]


def heatmap_figure(cols, meta, metric: str, x: str, y: str):
    from matplotlib.patches import Patch, Rectangle

    _check(cols, meta, metric, x, y)
    pans = panels(cols)
    mname, mf = unit(metric, metric=True)
    data = [(name, *heatmap_data(cols, metric, x, y, val)) for name, val in pans]
    norm = _norm(np.concatenate([d[3].ravel() * mf for d in data]))
    fig, axes = _figure(len(pans))
    titles = {"smc=on": "with SMC", "smc=off": "without SMC", "all": ""}
    per_cell = max(int(d[4].max()) for d in data)
    for ax, (name, xs, ys, z, n) in zip(axes, data):
        img = np.ma.masked_invalid(z * mf)
        im = ax.imshow(img, origin="lower", aspect="auto", norm=norm, cmap="viridis", interpolation="nearest")
        im.set_gid(f"heatmap:{name}")
        ax.grid(False)
        ax.set_xticks(range(len(xs)), _ticks(xs, x), rotation=90 if len(xs) > 8 else 0, fontsize=9)
        ax.set_yticks(range(len(ys)), _ticks(ys, y), fontsize=9)
        ax.set_xlabel(_label(x))
        ax.set_ylabel(_label(y))
        ax.set_title(titles[name])
        panel = {"smc=on": True, "smc=off": False}.get(name)
        nv = void_cells(cols, x, y, panel)
        nd = doubtful_cells(cols, x, y, panel)
        for j, i in zip(*np.nonzero(nv)):  # a void run has no metric: the cell is hatched and says so
            ax.add_patch(Rectangle((i - 0.5, j - 0.5), 1.0, 1.0, fill=False, hatch="///", edgecolor="0.35", lw=0.0,
                                   gid=f"void:{name}:{j}:{i}"))
        for j, i in zip(*np.nonzero(nd)):  # a doubtful run's metric is in the median: the cell is framed, says so
            ax.add_patch(Rectangle((i - 0.46, j - 0.46), 0.92, 0.92, fill=False, edgecolor="tab:red", ls=":", lw=1.5,
                                   gid=f"doubtful:{name}:{j}:{i}"))
        if z.size <= 150:
            for j in range(z.shape[0]):
                for i in range(z.shape[1]):
                    txt = "n/a" if n[j, i] == 0 else _num(z[j, i] * mf)
                    if nv[j, i]:
                        txt = f"{nv[j, i]} void" if n[j, i] == 0 else f"{txt}\n({nv[j, i]} void)"
                    if nd[j, i]:
                        txt = f"{txt}\n({nd[j, i]} doubtful)"
                    dark = n[j, i] > 0 and _luminance(im.cmap(norm(z[j, i] * mf))) < 0.5
                    ax.text(i, j, txt, ha="center", va="center", fontsize=8, color="w" if dark else "k",
                            bbox=dict(fc="w", ec="none", alpha=0.9) if nv[j, i] and n[j, i] == 0 else None)
        handles = []
        if nv.any():
            handles.append(Patch(fill=False, hatch="///", edgecolor="0.35",
                                 label="void runs: no metrics window (a trip, or no command played)"))
        if nd.any():
            handles.append(Patch(fill=False, edgecolor="tab:red", ls=":", lw=1.5,
                                 label="doubtful runs: metrics with warnings (a trip cut the window short, ...: "
                                       "the table's warnings)"))
        if handles:
            ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.18), fontsize=8, frameon=False)
    fig.colorbar(axes[-1].images[0], ax=axes, label=_label(metric, metric=True) if mname else metric)
    how = f"median of up to {per_cell} runs per cell" if per_cell > 1 else "one run per cell"
    fig.suptitle(f"{meta.get('name', 'sweep')}: {_WORDS.get(metric, metric)} ({how})")
    return fig


def spread_figure(cols, meta, metric: str, x: str, band=BAND):
    _check(cols, meta, metric, x)
    mname, mf = unit(metric, metric=True)
    _, xf = unit(x)
    fig, (ax,) = _figure(1)
    colors = {"smc=on": "tab:blue", "smc=off": "tab:red", "all": "tab:blue"}
    labels = {"smc=on": "with SMC", "smc=off": "without SMC", "all": "all runs"}
    categories = _axis(sorted({v for v in cols[x] if v is not None}))
    if categories.dtype == object:  # words or booleans: one place each, in their order
        place = {v: float(i) for i, v in enumerate(categories)}
        xf = 1.0
    else:
        place = None
    void_label = {"smc=on": "with SMC: ", "smc=off": "without SMC: ", "all": ""}
    every = []
    for name, val in panels(cols):
        xs, med, lo, hi, n = spread_data(cols, metric, x, val, band)
        if place is not None:
            xs = np.array([place[v] for v in xs], dtype=float)
        c = colors[name]
        ax.fill_between(xs * xf, lo * mf, hi * mf, color=c, alpha=0.2, lw=0)
        ax.plot(xs * xf, med * mf, color=c, marker="o", ms=3, gid=f"median:{name}", label=f"{labels[name]} (median)")
        ax.plot(xs * xf, lo * mf, color=c, lw=0.6, gid=f"band_low:{name}")
        ax.plot(xs * xf, hi * mf, color=c, lw=0.6, gid=f"band_high:{name}",
                label=f"{int(band[0] * 100)}-{int(band[1] * 100)} % of {int(n.max()) if n.size else 0} runs per point")
        every += [xs, med, lo, hi]
        vx, nv = void_points(cols, x, val)
        if place is not None:
            vx = np.array([place[v] for v in vx], dtype=float)
        floor = ax.get_xaxis_transform()  # x in data, y in axes fractions: the axis' floor, whatever the scale
        for j, i in enumerate(np.flatnonzero(nv)):  # a void run has no metric: its x is marked and counted
            lift = 0.12 if name == "smc=off" else 0.03  # a row per panel: two panels' marks at one x stay apart
            ax.plot([vx[i] * xf], [lift], transform=floor, ls="none", marker="x", ms=7, mew=1.5, color=c, clip_on=False,
                    gid=f"void:{name}:{i}", label=f"{void_label[name]}void runs, no metrics\n(a trip, or no command "
                                                  "played)" if j == 0 else "_nolegend_")
            ax.text(vx[i] * xf, lift + 0.02, f"{nv[i]} void", transform=floor, color=c, fontsize=8, va="bottom",
                    ha="center", gid=f"void_label:{name}:{i}")
    xs_all = np.concatenate(every[0::4]) if every else np.empty(0)
    ys_all = np.concatenate([np.concatenate(every[i::4]) for i in (1, 2, 3)]) if every else np.empty(0)
    if place is not None:
        ax.set_xticks(range(len(categories)), _ticks(categories, x))
        ax.set_xlim(-0.5, len(categories) - 0.5)
    elif xs_all.size and xs_all.min() > 0 and xs_all.max() / xs_all.min() >= 20:
        ax.set_xscale("log")
    fin = ys_all[np.isfinite(ys_all)]
    if fin.size and fin.min() > 0 and fin.max() / fin.min() >= 30:
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel(_label(x))
    ax.set_ylabel(_label(metric, metric=True) if mname else metric)
    seeds = meta.get("seed_keys") or []
    over = "seeds (" + ", ".join(seeds) + ")" if seeds else "the other parameters"
    others = [k for k in axis_keys(meta) if k != x]
    if seeds and others:
        over += " and " + ", ".join(others)
    ax.set_title(f"{meta.get('name', 'sweep')}: {_WORDS.get(metric, metric)} over {_WORDS.get(x, x)}; spread over {over}",
                 fontsize=9)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)  # outside the data
    return fig


def where_rows(cols: dict[str, list], conditions: list[str]) -> dict[str, list]:
    """The rows whose KEY equals VALUE for every ``KEY=VALUE`` of ``conditions`` (a number compared as a number,
    else as text); SweepError naming a condition whose key the table has not, or that leaves no row."""
    n = len(cols["status"])
    keep = np.ones(n, dtype=bool)
    for cond in conditions:
        key, sep, text = cond.partition("=")
        if not sep or key not in cols:
            raise SweepError(f"--where {cond}: expected KEY=VALUE with a column of this table as KEY")
        try:
            want: Any = float(text)
            hit = [v is not None and not isinstance(v, str) and float(v) == want for v in cols[key]]
        except ValueError:
            hit = [str(v) == text for v in cols[key]]
        keep &= np.array(hit, dtype=bool)
    if conditions and not keep.any():
        raise SweepError(f"--where {' '.join(conditions)}: no row of this table")
    idx = np.flatnonzero(keep)
    return {k: [v[i] for i in idx] for k, v in cols.items()}


def plot_sweep(out_dir: str | Path, fig_dir: str | Path | None = None, metric: str = "model_following_error_max_m",
               x: str | None = None, y: str | None = None, fmt: str = "png",
               where: list[str] | None = None) -> dict[str, Path]:
    """Draw the heat map (if there are two axes) and the spread plot of the rows ``where`` selects (all by
    default) in the package's style; returns the paths (``fmt``: png, pdf or svg)."""
    cols, meta = load(out_dir)
    if where:
        cols = where_rows(cols, where)
        meta = dict(meta, name=f"{meta.get('name', 'sweep')} [{', '.join(where)}]")
    axes = axis_keys(meta)
    x = x or (axes[0] if axes else None)
    if x is None:
        raise SweepError("this sweep has no axis to plot over (only repeats); give --x KEY")
    y = y or next((k for k in axes if k != x), None)
    with style():
        figs = {f"spread-{metric}": spread_figure(cols, meta, metric, x)}
        if y is not None:
            figs[f"heatmap-{metric}"] = heatmap_figure(cols, meta, metric, x, y)
        return save_figures(figs, Path(fig_dir) if fig_dir else Path(out_dir) / "plots", fmt)

