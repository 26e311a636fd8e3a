"""The tables ``teleop bench cpu`` prints (benchmarks/cpu.py): one round's floors and roles, the slave's two
phases on the tick grid, and the rounds' ratios with their medians."""

from __future__ import annotations

import numpy as np


def _us(v) -> str:
    if v is None:
        return "-"
    us = v * 1e6
    return f"{us:.1f}" if us < 10 else f"{us:.0f}"


def format_phases(phases: dict) -> str:
    lines = ["the slave's phase on the tick grid, the same scenario and length (master, slave, relay, router):"]
    for name, p in phases.items():
        label = "in phase (the default)" if name == "in_phase" else "half a period later"
        lines.append(f"  {label:24s} CPU {p['master_percent']:.1f} / {p['slave_percent']:.1f} / "
                     f"{p['relay_percent']:.1f} / {p['router_percent']:.1f} %, sum {p['sum_percent']:.1f} %; lateness "
                     f"p99 {_us(p['master_lateness_p99_s'])} / {_us(p['slave_lateness_p99_s'])} us; skipped "
                     f"{p['master_skipped']} / {p['slave_skipped']}; relay departure error p99 "
                     f"{_us(p['relay_departure_error_p99_s'])} us")
    return "\n".join(lines)


def format_table(fl: dict, dm: dict) -> str:
    bare, zen = fl["bare_percent"], fl["zenoh_percent"]
    rel = fl["relay_percent"]
    lines = ["| process | CPU % of a core | / bare loop | / put+subscribe floor | / relay floor | "
             "compute p50 / p99 (us) | lateness p99 (us) | skipped ticks |", "|---|---|---|---|---|---|---|---|"]
    b = fl["bare"]
    lines.append(f"| floor: bare 1 kHz loop | {bare:.1f} | 1.00 | - | - | {_us(b['compute_p50_s'])} / "
                 f"{_us(b['compute_p99_s'])} | {_us(b['lateness_p99_s'])} | {b['skipped']} |")
    for i, z in enumerate(fl["zenoh"]):
        lines.append(f"| floor: loop + put + subscriber ({'ab'[i]}) | {z['cpu']['process_percent']:.1f} | "
                     f"{z['cpu']['process_percent'] / bare:.2f} | {z['cpu']['process_percent'] / zen:.2f} | - | "
                     f"{_us(z['compute_p50_s'])} / {_us(z['compute_p99_s'])} | {_us(z['lateness_p99_s'])} | "
                     f"{z['skipped']} |")
    rf = fl["relay"]
    lines.append(f"| floor: relay, forwarding at once | {rel:.1f} | {rel / bare:.2f} | {rel / zen:.2f} | 1.00 | "
                 f"{_us(rf['compute_p50_s'])} / {_us(rf['compute_p99_s'])} | {_us(rf['lateness_p99_s'])} | "
                 f"{rf['skipped']} |")
    for role, r in dm["roles"].items():
        name = "relay" if role == "netem" else role
        to_relay = f"{r['cpu_percent'] / rel:.2f}" if role == "netem" else "-"
        if role == "router":  # the demo's router: its own row, no floor of its own
            lines.append(f"| router (the demo's) | {r['cpu_percent']:.1f} | - | - | - | - | - | - |")
            continue
        comp = (f"{_us(r['compute_p50_s'])} / {_us(r['compute_p99_s'])}" if "compute_p50_s" in r else "-")
        lines.append(f"| {name} | {r['cpu_percent']:.1f} | {r['cpu_percent'] / bare:.2f} | "
                     f"{r['cpu_percent'] / zen:.2f} | {to_relay} | {comp} | {_us(r.get('lateness_p99_s'))} | "
                     f"{r.get('skipped', '-')} |")
    lines.append("")
    busy = [f"{n} {p:.1f}" for n, p in rf["cpu"]["threads"].items() if p >= 0.05][:6]
    lines.append(f"relay floor threads (% of a core): {', '.join(busy) or '-'}")
    for role, r in dm["roles"].items():
        busy = [f"{n} {p:.1f}" for n, p in r["threads"].items() if p >= 0.05][:6]
        lines.append(f"{'relay' if role == 'netem' else role} threads (% of a core): {', '.join(busy) or '-'}")
    return "\n".join(lines)


def medians(rounds: list[dict]) -> dict:
    """Each figure's median over the rounds."""
    return {k: float(np.median([r[k] for r in rounds])) for k in rounds[0]}


def format_rounds(rounds: list[dict], label: str) -> str:
    """The rounds' figures, one line each, and their medians (each figure's median over the rounds)."""
    lines = [f"{label}: each round's floors, then its demo (ratios to that round's floors)",
             "| round | floor put+sub % | master % (ratio) | slave % (ratio) | relay % (/ relay floor) | "
             "lateness p99 master / slave / floor (us) | skipped master / slave / floor |", "|---|---|---|---|---|---|---|"]
    med = medians(rounds)
    for name, r in [*((str(i + 1), r) for i, r in enumerate(rounds)), ("median", med)]:
        lines.append(f"| {name} | {r['floor_put_subscribe_percent']:.1f} | {r['master_percent']:.1f} "
                     f"({r['master_ratio']:.2f}x) | {r['slave_percent']:.1f} ({r['slave_ratio']:.2f}x) | "
                     f"{r['relay_percent']:.1f} ({r['relay_ratio_to_relay_floor']:.2f}x) | "
                     f"{_us(r['master_lateness_p99_s'])} / {_us(r['slave_lateness_p99_s'])} / "
                     f"{_us(r['floor_lateness_p99_s'])} | {r['master_skipped']:g} / {r['slave_skipped']:g} / "
                     f"{r['floor_skipped']:g} |")
    return "\n".join(lines)
