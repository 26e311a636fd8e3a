"""Which runs keep their time series (``--keep-series``): none by default.

Each selector is one of
    all                  every run
    N                    the first N runs in the sweep's order (run_index < N)
    KEY=VALUE[,KEY=VALUE...]   runs whose resolved scenario has every KEY equal to VALUE (any
                         scenario key, swept or not; VALUE in TOML syntax, as --set)
A run is kept if any selector selects it. The choice depends only on the point, never on which
worker runs it or when, so it is the same on every executor and on --resume.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from common.params import Scenario, parse_override
from common.params.schema import ScenarioError, toml_key
from common.lab.sweep.spec import SweepError, convert_value


def scenario_value(scenario: Scenario, key: str) -> Any:
    """The value of ``table.key`` in a resolved scenario (tuples as tuples)."""
    node: Any = scenario
    for part in key.split("."):
        names = {toml_key(f): f.name for f in dataclasses.fields(node)}
        node = getattr(node, names[part])
    return node


@dataclass(frozen=True)
class KeepSeries:
    all: bool = False
    first: int = 0
    matches: tuple[tuple[tuple[str, Any], ...], ...] = ()  # each: (key, value) conditions, all must hold

    @property
    def any(self) -> bool:
        return self.all or self.first > 0 or bool(self.matches)

    def wants(self, index: int, scenario: Scenario) -> bool:
        if self.all or index < self.first:
            return True
        return any(all(scenario_value(scenario, k) == v for k, v in conds) for conds in self.matches)


def parse_keep(selectors: list[str]) -> KeepSeries:
    every, first, matches = False, 0, []
    for sel in selectors:
        text = sel.strip()
        if text == "all":
            every = True
        elif text.isdigit():
            first = max(first, int(text))
        else:
            conds = []
            for part in text.split(","):
                try:
                    keys, value = parse_override(part)
                except ScenarioError:
                    raise SweepError(f"--keep-series {sel!r}: expected all, a count N, or KEY=VALUE[,KEY=VALUE]") from None
                key = ".".join(keys)
                conds.append((key, convert_value(key, value, f"--keep-series {key}")))
            matches.append(tuple(conds))
    return KeepSeries(every, first, tuple(matches))
