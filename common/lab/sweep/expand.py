"""A sweep spec expanded into its runs: every point resolved to a validated Scenario, with its run id.

Order: the Cartesian product of the dimensions in the file's order (the first outermost, as
``itertools.product``), each point repeated over the seeds innermost; ``index`` counts in that order.

Run id: the first 16 hex digits of SHA-256 over the resolved scenario's canonical form, i.e.
``json.dumps(scenario.to_dict() without name and description, sort_keys=True,
separators=(",", ":"))`` (floats as Python's shortest round-trip repr). It depends on nothing but
the parameters the simulator sees, so it is the same wherever and in whatever order the run
happens, and two sweeps that share a point share its id. Two points of one sweep that resolve to
the same scenario are refused.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from typing import Any

from common.params import Scenario, from_dict, parse_override
from common.params.schema import ScenarioError
from common.lab.sweep.spec import ListAxis, RangeAxis, Sample, SweepError, SweepSpec, Zip, convert_value


@dataclass(frozen=True)
class Point:
    index: int
    params: tuple[tuple[str, Any], ...]  # (swept key, value) in the spec's column order
    repeat: int | None  # repeat number, None without [sweep.repeat]
    scenario: Scenario
    run_id: str

    def param(self, key: str) -> Any:
        return dict(self.params)[key]

    def label(self) -> str:
        return ", ".join(f"{k}={v!r}" for k, v in self.params)


@dataclass(frozen=True)
class Plan:
    spec: SweepSpec
    base: Scenario  # the base scenario with the spec's overrides
    points: tuple[Point, ...]


def canonical(scenario: Scenario) -> str:
    d = scenario.to_dict()
    d.pop("name", None)
    d.pop("description", None)
    return json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_id(scenario: Scenario) -> str:
    return hashlib.sha256(canonical(scenario).encode()).hexdigest()[:16]


def _dimension_values(d) -> list[tuple[tuple[str, Any], ...]]:
    """Each entry: the (key, value) pairs one step of this dimension sets."""
    if isinstance(d, (ListAxis, RangeAxis)):
        return [((d.key, v),) for v in d.values()]
    if isinstance(d, Zip):
        cols = [a.values() for a in d.axes]
        return [tuple((a.key, col[i]) for a, col in zip(d.axes, cols)) for i in range(len(cols[0]))]
    if isinstance(d, Sample):
        return [tuple((r.key, convert_value(r.key, v, f"sweep.sample.{r.key}")) for r, v in zip(d.ranges, row))
                for row in d.points()]
    raise TypeError(f"unknown dimension {d!r}")


def grid(spec: SweepSpec) -> list[tuple[tuple[tuple[str, Any], ...], int | None]]:
    """(params, repeat) of every point, in index order, before resolution."""
    dims = [_dimension_values(d) for d in spec.dimensions]
    out = []
    for combo in itertools.product(*dims):
        params = tuple(kv for step in combo for kv in step)
        if spec.repeat is None:
            out.append((params, None))
        else:
            for i in range(spec.repeat.count):
                out.append((params + tuple(zip(spec.repeat.seed_keys, spec.repeat.seeds(i))), i))
    return out


def _patch(params, patch: dict[str, Any] | None = None) -> dict[str, Any]:
    """``params`` ((dotted key, value) pairs) as a nested table, over a copy of ``patch``."""
    patch = json.loads(json.dumps(patch)) if patch else {}
    for key, value in params:
        node = patch
        *tables, leaf = key.split(".")
        for t in tables:
            node = node.setdefault(t, {})
        node[leaf] = list(value) if isinstance(value, tuple) else value
    return patch


def expand(spec: SweepSpec) -> Plan:
    """Every point resolved and validated (SweepError naming the point and the key otherwise).

    A point's scenario is the base scenario with the spec's ``set`` and the point's values applied
    together, so a cross-field rule (reference.kind = "csv" needs a csv_path) may be met by an axis.
    """
    from common.scenarios import load_scenario

    loaded = load_scenario(spec.scenario)
    fixed = _patch([(".".join(k), v) for k, v in map(parse_override, spec.overrides)])
    try:
        base = from_dict(fixed, base=loaded)
    except ScenarioError:
        base = loaded  # valid only with the swept values; used for its name and as a fallback
    points = []
    seen: dict[str, int] = {}
    for index, (params, repeat) in enumerate(grid(spec)):
        label = ", ".join(f"{k}={v!r}" for k, v in params)
        try:
            scenario = from_dict(_patch(params, fixed), base=loaded)
        except ScenarioError as e:
            raise SweepError(f"sweep point {index} ({label}): {e}") from None
        rid = run_id(scenario)
        if rid in seen:
            raise SweepError(f"sweep points {seen[rid]} and {index} ({label}) are the same scenario "
                             "(a value listed twice?)")
        seen[rid] = index
        points.append(Point(index, params, repeat, scenario, rid))
    return Plan(spec, base, tuple(points))
