"""The delay kinds of netem/profiles.py as distributions: per kind, the per-packet delays of a 1 kHz stream,
their mean, standard deviation, 50th / 99th percentile and maximum, and what the receivers' delay regulator
plays (common/playout.py: the largest delay of the last link.playout_window_s, 5 s by default).

Each kind at the parameters docs/relay.md shows (100 ms mean, 20 ms of spread or jitter), drawn with
``reorder = true`` (the profile's own delays; a FIFO link stretches them, docs/relay.md), seed 1:

    constant      base_s = 0.1
    uniform       base_s = 0.1, spread_s = 0.02            (100 ms +- 20 ms)
    normal        base_s = 0.1, jitter_s = 0.02
    pareto        base_s = 0.1, jitter_s = 0.02
    paretonormal  base_s = 0.1, jitter_s = 0.02
    schedule      uniform 100 +- 20 ms, then from 30 s constant 150 ms
    trace         netem/traces/wifi-congested.csv

``teleop bench delay_kinds`` prints the figures; ``python -m benchmarks.delay_kinds --out docs/delay-kinds.png``
also draws the histograms (the picture in docs/relay.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

DESCRIPTION = "per-packet delay distribution of every delay kind and the delay the regulator plays (docs/relay.md)"
PACKETS = 60_000  # 60 s at 1 kHz
WINDOW_PACKETS = 5_000  # link.playout_window_s = 5 s at 1 kHz
TRACES = Path(__file__).resolve().parents[1] / "netem" / "traces"


def profiles() -> dict:
    from common.params.link import DelayParams, DelaySegment

    common = {"base_s": 0.1, "seed": 1, "reorder": True}
    return {
        "constant": DelayParams(kind="constant", **common),
        "uniform": DelayParams(kind="uniform", spread_s=0.02, **common),
        "normal": DelayParams(kind="normal", jitter_s=0.02, **common),
        "pareto": DelayParams(kind="pareto", jitter_s=0.02, **common),
        "paretonormal": DelayParams(kind="paretonormal", jitter_s=0.02, **common),
        "schedule": DelayParams(kind="schedule", base_s=0.0, seed=1, reorder=True, segments=(
            DelaySegment(start_s=0.0, kind="uniform", base_s=0.1, spread_s=0.02),
            DelaySegment(start_s=30.0, kind="constant", base_s=0.15))),
        "trace": DelayParams(kind="trace", base_s=0.0, seed=1, reorder=True,
                             trace_path=str(TRACES / "wifi-congested.csv")),
    }


def delays(params, n: int = PACKETS, period_s: float = 1e-3) -> np.ndarray:
    """Delays of n packets sent every period_s (NaN: lost)."""
    from common.params.link import validate_delay
    from netem.profiles import LinkSchedule

    link = LinkSchedule(validate_delay(params, "delay"))
    out = np.empty(n)
    for k in range(n):
        lost, d = link.draw(k * period_s)
        out[k] = np.nan if lost else d
    return out


def played(d: np.ndarray, window: int = WINDOW_PACKETS) -> np.ndarray:
    """The regulator's delay per packet: the largest delay among the last ``window`` packets delivered."""
    from numpy.lib.stride_tricks import sliding_window_view

    x = np.where(np.isfinite(d), d, -np.inf)
    pad = np.concatenate((np.full(window - 1, -np.inf), x))
    return sliding_window_view(pad, window).max(axis=1)


def figures(d: np.ndarray) -> dict:
    ok = d[np.isfinite(d)]
    p = played(d)
    return {"mean_ms": 1e3 * float(ok.mean()), "std_ms": 1e3 * float(ok.std()),
            "p50_ms": 1e3 * float(np.median(ok)), "p99_ms": 1e3 * float(np.percentile(ok, 99)),
            "max_ms": 1e3 * float(ok.max()), "lost_percent": 100.0 * float(np.mean(~np.isfinite(d))),
            "played_median_ms": 1e3 * float(np.median(p[WINDOW_PACKETS:]))}


def run(quick: bool = False) -> dict:
    n = PACKETS // 6 if quick else PACKETS
    return {kind: figures(delays(params, n)) for kind, params in profiles().items()}


def figure(samples: dict):
    from common.lab import report_plot

    with report_plot.style():
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(10.0, 7.5), dpi=report_plot.FIG_DPI, layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(4, 2).ravel()
        for ax, (kind, d) in zip(axes, samples.items()):
            ok = 1e3 * d[np.isfinite(d)]
            hi = min(float(ok.max()), float(np.percentile(ok, 99.9)) * 1.2) + 5.0
            ax.hist(ok, bins=np.linspace(max(0.0, float(ok.min()) - 5.0), hi, 120), color="tab:blue",
                    density=True, gid=f"hist:{kind}")
            play = 1e3 * float(np.median(played(d)[WINDOW_PACKETS:]))
            ax.axvline(play, color="tab:red", ls="--", lw=1.2)
            ax.set_title(f"{kind}: p50 {np.median(ok):.0f} ms, p99 {np.percentile(ok, 99):.0f} ms, played {play:.0f} ms",
                         loc="left")
            ax.set_yticks([])
            ax.set_xlabel("delay [ms]")
        axes[-1].axis("off")
        fig.suptitle("Per-packet delay of each kind (histogram) and the delay the regulator plays (dashed)")
    return fig


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=DESCRIPTION)
    p.add_argument("--out", type=Path, default=Path("docs/delay-kinds.png"), help="the PNG to write")
    args = p.parse_args(argv)
    samples = {kind: delays(params) for kind, params in profiles().items()}
    fig = figure(samples)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, format="png", metadata={"Software": None})
    for kind, d in samples.items():
        f = figures(d)
        print(f"{kind:13s} " + "  ".join(f"{k} {v:.1f}" for k, v in f.items()))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
