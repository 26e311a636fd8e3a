"""What a run's report says: its metadata made into :class:`RunInfo`, its metrics, the metric tables.

Everything here is a pure function of a run's time series (the columns of
:data:`common.lab.lockstep.COLUMNS`, SI units, one row per tick) and its metadata as
:func:`load_run` gives it (``common.lab.runs.load_run`` of any kind of run: ``{"scenario": the resolved
scenario or None, "profile_switches": [...], "relay_profiles": {...}, "alignment": ..., "summary":
...}``). What the metadata does not say is labelled "unknown", never taken from the defaults.

Metrics are :func:`common.lab.metrics.compute_metrics` over the series, with the keys ``teleop sim
--json`` prints (:func:`run_metrics`); the errors are

    e_trk = x_slave - x_master_delayed      e_mf = x_virtual - x_slave         (:func:`error_series`)

and the tables are Markdown: :func:`metrics_markdown` for a run, :func:`compare_markdown` for SMC on
vs off with the ratio uncompensated / compensated. The figures drawn from the same data are in
common/lab/report_figures.py (on the plumbing of common/lab/report_plot.py) and common/lab/report_force.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from common.lab.describe import UNKNOWN, describe_delay, describe_environment, describe_smc, describe_spec
from common.lab.metrics import compute_metrics, position_column
from common.lab.scenario_diff import builtin_changes

MM = 1e3
UM = 1e6
MS = 1e3

METRIC_ROWS = (  # key, label, unit, factor
    ("model_following_error_max_m", "model-following error max \\|e_mf\\|", "µm", UM),
    ("model_following_error_rms_m", "model-following error RMS", "µm", UM),
    ("tracking_error_max_m", "tracking error max \\|e_trk\\|", "µm", UM),
    ("tracking_error_rms_m", "tracking error RMS", "µm", UM),
    ("contact_force_max_n", "contact force max", "N", 1.0),
    ("duration_s", "duration", "s", 1.0),
    ("ticks", "ticks", "", 1),
)
RATIO_KEYS = tuple(k for k, *_ in METRIC_ROWS[:5])
WHOLE_RUN_ROWS = (  # label, window key, whole-run key, unit, factor (common.lab.metrics: t_first to t_last)
    ("model-following error max \\|e_mf\\|", "model_following_error_max_m", "run_model_following_error_max_m", "µm", UM),
    ("tracking error max \\|e_trk\\|", "tracking_error_max_m", "run_tracking_error_max_m", "µm", UM),
    ("contact force max", "contact_force_max_n", "run_contact_force_max_n", "N", 1.0),
    ("slave speed max", "speed_max_m_per_s", "run_speed_max_m_per_s", "mm/s", MM),
)

# ----------------------------------------------------------------------------- run data


@dataclass(frozen=True)
class RunInfo:
    """What the figures and tables need from a run's metadata ("unknown" where it does not say)."""

    name: str = "run"
    scenario_known: bool = False
    smc_enabled: bool | None = None
    smc_form: str | None = None
    smc_text: str = UNKNOWN
    environment_enabled: bool | None = None
    environment_text: str = UNKNOWN
    wall_position_m: float | None = None
    reference_kind: str | None = None
    metrics_start_s: float = 1.0
    period_s: float | None = None
    delay_forward: str = UNKNOWN
    delay_backward: str = UNKNOWN
    switches: tuple = ()
    alignment: str = "lockstep"
    summary: Mapping[str, Any] = field(default_factory=dict)
    master_device: bool = False  # master.kind = "device": x_master is the master device the operator holds
    changes: tuple[str, ...] | None = None  # what it set against its built-in (None: not a built-in's run)
    provenance: str = UNKNOWN  # the build and the per-tick code's digest that ran it

    @property
    def delay_text(self) -> str:
        text = f"forward {self.delay_forward}; backward {self.delay_backward}"
        for w in self.switches:
            at = f"{w['t_s']:.2f} s" if w.get("t_s") is not None else "an unknown instant"
            text += f"; {w['direction']} switched at {at} to {describe_spec(w.get('spec', ''))}"
        return text


def run_info(metadata: Mapping[str, Any] | None) -> RunInfo:
    from common.lab.runs import scenario_from_metadata

    md = metadata or {}
    sc = scenario_from_metadata(md)
    summary = md.get("summary") or {}
    if not isinstance(summary, Mapping):
        summary = {}
    name = (sc or {}).get("name") or summary.get("scenario") or (md.get("scenario") if isinstance(md.get("scenario"), str) else None)
    relay = md.get("relay_profiles") or {}
    delays = {}
    for d in ("forward", "backward"):
        if relay.get(d):
            delays[d] = describe_spec(relay[d])
        else:
            delays[d] = describe_delay(((sc or {}).get("delay") or {}).get(d))
    if sc is None:
        smc_on = summary.get("smc") if isinstance(summary.get("smc"), bool) else None
        return RunInfo(name=str(name or "run") + (" (scenario unknown)" if name else ""), smc_enabled=smc_on,
                       smc_text=UNKNOWN if smc_on is None else ("on, form unknown" if smc_on else "off"),
                       delay_forward=delays["forward"], delay_backward=delays["backward"],
                       switches=tuple(md.get("profile_switches") or ()), alignment=str(md.get("alignment", "none")),
                       summary=summary)
    env = sc.get("environment") or {}
    smc = sc.get("smc") or {}
    env_on = bool(env.get("enabled", False))
    changes = builtin_changes(sc)
    return RunInfo(
        name=str(name or "run"),
        scenario_known=True,
        smc_enabled=bool(smc.get("enabled", True)),
        smc_form=smc.get("form"),
        smc_text=describe_smc(sc),
        environment_enabled=env_on,
        environment_text=describe_environment(sc),
        wall_position_m=float(env["wall_position_m"]) if env_on and "wall_position_m" in env else None,
        reference_kind=(sc.get("reference") or {}).get("kind"),
        metrics_start_s=float((sc.get("run") or {}).get("metrics_start_s", 1.0)),
        period_s=1.0 / float((sc.get("run") or {}).get("rate_hz", 1000.0)),
        delay_forward=delays["forward"],
        delay_backward=delays["backward"],
        switches=tuple(md.get("profile_switches") or ()),
        alignment=str(md.get("alignment", "lockstep")),
        summary=summary,
        master_device=(sc.get("master") or {}).get("kind") == "device",
        changes=None if changes is None else tuple(changes),
        provenance=_provenance_text(md, summary),
    )


def _provenance_text(md: Mapping[str, Any], summary: Mapping[str, Any]) -> str:
    p = summary.get("provenance") or md.get("provenance")
    if not isinstance(p, Mapping):
        return UNKNOWN
    return f"{p.get('build', UNKNOWN)} build, per-tick code {p.get('code', UNKNOWN)}"


def load_run(run: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any], Path]:
    """(series, metadata, series file) of a run directory or series file of any kind
    (:func:`common.lab.runs.load_run`); the metadata has the resolved scenario (or None), the relay's
    profiles and switches and how the master's columns were aligned."""
    from common.lab.runs import load_run as _load

    r = _load(run)
    if "time_s" not in r.series:
        raise ValueError(f"{r.path}: no time_s column")
    return r.series, metadata_of(r), r.path


def metadata_of(r) -> dict[str, Any]:
    """The metadata dict the figure functions read, from a :class:`common.lab.runs.Run`."""
    return {**r.metadata, "scenario": r.scenario, "profile_switches": list(r.switches),
            "relay_profiles": dict(r.relay_profiles), "alignment": r.alignment, "kind": r.kind}


def error_series(series: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """e_trk and e_mf in m, as common.lab.metrics defines them (only those the columns allow; on x_encoder where
    the series has no true position, a real drive's: ``position_column``)."""
    out = {}
    pos = position_column(series)
    if pos in series and "x_master_delayed" in series:
        out["e_trk"] = np.asarray(series[pos]) - np.asarray(series["x_master_delayed"])
    if "x_virtual" in series and pos in series:
        out["e_mf"] = np.asarray(series["x_virtual"]) - np.asarray(series[pos])
    return out


# ----------------------------------------------------------------------------- metrics


def run_metrics(series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None) -> dict[str, Any]:
    """The keys of ``teleop sim --json``: scenario, smc, the metrics (recomputed from the series with
    common.lab.metrics.compute_metrics), and wall_time_s / link when the stored summary has them."""
    info = run_info(metadata)
    m = compute_metrics(dict(series), info.metrics_start_s, info.period_s).to_dict()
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
    return f"{v:.1f}" if unit == "µm" else f"{v:.2f}"


def ratio(uncompensated: Mapping[str, Any], compensated: Mapping[str, Any]) -> dict[str, float | None]:
    """uncompensated / compensated for each error and force metric (None when undefined)."""
    out: dict[str, float | None] = {}
    for k in RATIO_KEYS:
        a, b = uncompensated.get(k), compensated.get(k)
        r = float(a) / float(b) if a is not None and b is not None and float(b) != 0.0 else float("nan")
        out[k] = r if math.isfinite(r) else None
    return out


def _describe_lines(info: RunInfo) -> list[str]:
    lines = [f"- SMC: {info.smc_text}", f"- environment: {info.environment_text}",
             f"- delay forward: {info.delay_forward}", f"- delay backward: {info.delay_backward}"]
    if info.changes is None:
        if info.scenario_known:
            lines.append("- parameters: a scenario of its own (no built-in of that name): every one is in the "
                         "resolved scenario")
    elif info.changes:
        lines.append(f"- set against the built-in {info.name}: " + "; ".join(info.changes))
    else:
        lines.append(f"- parameters: the built-in {info.name} as it is")
    if info.provenance != UNKNOWN:
        lines.append(f"- code: {info.provenance}")
    for w in info.switches:
        at = f"{w['t_s']:.3f} s" if w.get("t_s") is not None else "an unknown instant"
        lines.append(f"- profile switch (teleop netem set) at {at}: {w['direction']} to "
                     f"{describe_spec(w.get('spec', ''))}")
    return lines


def _window_line(metrics: Mapping[str, Any], info: RunInfo) -> str:
    t0, t1, tf = metrics.get("window_start_s"), metrics.get("window_end_s"), metrics.get("first_command_s")
    if t0 is None or not math.isfinite(float(t0)):
        return "- metrics window: none (no command was played)"
    return (f"- metrics window: {float(t0):.3f} s to {float(t1):.3f} s ({info.metrics_start_s:g} s after the first "
            f"command played, at {float(tf):.3f} s, to the last; docs/paper-notes.md)")


def _warning_lines(warnings) -> list[str]:
    """The report's warnings section, always there: the warnings or an explicit "no warnings", and the rules."""
    from common.lab.verdict import rules_text

    body = [f"- {w}" for w in warnings] if warnings else ["- no warnings: none of the verdict's rules fired"]
    return ["", "## Warnings", ""] + body + ["", f"Rules: {rules_text()}."]


def column_header(name: str, summary: Mapping[str, Any]) -> str:
    """A comparison's column name, marked when its run is void or has warnings (the notes below the table)."""
    n = len(summary.get("warnings") or [])
    return f"{name} (void)" if summary.get("void") else (f"{name} ({n} warning{'s' if n > 1 else ''})" if n else name)


def column_notes(summaries: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """One note per column of a comparison: its run's warnings (a void run's NaN is not a result), or none."""
    lines = ["", "Notes per column:", ""]
    for name, s in summaries.items():
        ws = list(s.get("warnings") or [])
        lines += [f"- {name}: {w}" for w in ws] if ws else [f"- {name}: no warnings"]
    return lines


def metrics_markdown(metrics: Mapping[str, Any], info: RunInfo, source: str = "", figures: Mapping[str, str] | None = None,
                     warnings=None) -> str:
    lines = [f"# Run report: {info.name}", ""]
    if source:
        lines.append(f"- series: `{source}`")
    lines += _describe_lines(info)
    if info.alignment == "cseq":
        lines.append("- master columns: joined at the command tick the slave played (cseq); x_master there is "
                     "x_r(t - D_c), the figure's x_r(t) is from the two loops' clocks where they could be related")
    lines.append(_window_line(metrics, info))
    if metrics.get("position_source") == "x_encoder":
        lines.append("- errors taken on the encoder (x_encoder): the drive gives no true position, and the contact "
                     "force is not measured")
    lines += _warning_lines(warnings)
    lines += ["", "| metric | value | unit |", "|---|---:|---|"]
    for key, label, unit, factor in METRIC_ROWS:
        lines.append(f"| {label} | {_fmt(metrics.get(key), unit, factor)} | {unit} |")
    lines += ["", "Peaks over the window and over the whole run (first to last command played, the start-up "
              "the window leaves out included; the figures shade what lies outside the window):", "",
              "| peak | window | whole run | unit |", "|---|---:|---:|---|"]
    for label, wkey, rkey, unit, factor in WHOLE_RUN_ROWS:
        lines.append(f"| {label} | {_fmt(metrics.get(wkey), unit, factor)} | {_fmt(metrics.get(rkey), unit, factor)} "
                     f"| {unit} |")
    if figures:
        lines += ["", "## Figures", ""]
        for name, file in figures.items():
            lines.append(f"![{name}]({file})")
    return "\n".join(lines) + "\n"


def compare_markdown(compensated: Mapping[str, Any], uncompensated: Mapping[str, Any], info: RunInfo,
                     figures: Mapping[str, str] | None = None) -> str:
    r = ratio(uncompensated, compensated)
    lines = [f"# SMC on vs off: {info.name}", ""]
    lines.append("- compensated: model-following SMC " + info.smc_text)
    lines.append("- uncompensated: SMC off (DOB + CDOB only), otherwise the same scenario")
    lines += _describe_lines(info)[1:]
    lines.append(_window_line(compensated, info))
    lines += ["", f"| metric | {column_header('compensated', compensated)} | "
              f"{column_header('uncompensated', uncompensated)} | unit | ratio uncomp/comp |", "|---|---:|---:|---|---:|"]
    for key, label, unit, factor in METRIC_ROWS:
        rv = r.get(key)
        rtxt = f"{rv:.1f}" if rv is not None else ("-" if key not in r else "n/a")
        lines.append(f"| {label} | {_fmt(compensated.get(key), unit, factor)} | "
                     f"{_fmt(uncompensated.get(key), unit, factor)} | {unit} | {rtxt} |")
    lines += column_notes({"compensated": compensated, "uncompensated": uncompensated})
    if figures:
        lines += ["", "## Figures", ""]
        for name, file in figures.items():
            lines.append(f"![{name}]({file})")
    return "\n".join(lines) + "\n"
