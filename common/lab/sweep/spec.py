"""The sweep spec as typed frozen dataclasses: the axes, zips, samples and repeats of a study.

A spec is what a sweep file (``common.lab.sweep.load``) says: a base scenario, fixed overrides and the
dimensions to vary. Each dimension yields its values here; ``common.lab.sweep.expand`` takes their
product.

Range values: lin ``a + i (b - a) / (num - 1)``, log ``10^(log10 a + i (log10 b - log10 a) / (num - 1))``,
each rounded to 12 significant digits (lin [0, 1] by 0.1 gives 0.3, not 0.30000000000000004); on an integer key a lin range
must land on integers. Sample: random ``u_i ~ U(0, 1)``; lhs ``u_i = (pi(i) + U(0, 1)) / n`` with
pi an independent random permutation per key; the value ``a + u (b - a)`` (lin) or
``a (b / a)^u`` (log); drawn with Python's ``random.Random(seed).random()``, whose stream Python
keeps stable across versions (the permutation is our own Fisher-Yates on it).

:func:`key_type` is the type of a scenario key, from the dataclasses of ``common.params``: every
swept key is checked against it (unknown keys are named with the keys known in their table).
"""

from __future__ import annotations

import dataclasses
import math
import random
import typing
from dataclasses import dataclass
from typing import Any, Literal

from common.params import Scenario
from common.params.schema import ScenarioError, from_toml, toml_key

DEFAULT_SEED_KEYS = ("delay.forward.seed", "delay.backward.seed")


class SweepError(ScenarioError):
    """A sweep file, axis or value that cannot be used; the message names it."""


def _round12(v: float) -> float:
    return float(f"{v:.12g}")


# ----------------------------------------------------------------------------- scenario keys


def key_type(key: str) -> Any:
    """The Python type of a scenario leaf key ``table.key`` (SweepError naming it if there is none)."""
    parts = key.split(".")
    if not all(parts):
        raise SweepError(f"{key!r}: expected a scenario key table.key")
    cls, where = Scenario, ""
    for i, part in enumerate(parts):
        fields = {toml_key(f): f for f in dataclasses.fields(cls)}
        if part not in fields:
            raise SweepError(f"unknown key {key} (known in {where or 'scenario'}: {', '.join(sorted(fields))})")
        tp = typing.get_type_hints(cls)[fields[part].name]
        where = f"{where}.{part}" if where else part
        last = i == len(parts) - 1
        if dataclasses.is_dataclass(tp):
            if last:
                raise SweepError(f"{key} is a table: sweep one of its keys ({', '.join(toml_key(f) for f in dataclasses.fields(tp))})")
            cls = tp
            continue
        if not last:
            raise SweepError(f"{where} is not a table (in {key})")
        if len(parts) < 2:
            raise SweepError(f"{key!r}: expected a scenario key table.key (name and description are not swept)")
        if typing.get_origin(tp) is tuple and dataclasses.is_dataclass(typing.get_args(tp)[0]):
            raise SweepError(f"{key}: an array of tables cannot be swept")
        return tp
    raise AssertionError("unreachable")


def convert_value(key: str, value: Any, where: str) -> Any:
    """``value`` as the scenario key's type (float for a float key given 1000, ...), or SweepError."""
    try:
        return from_toml(value, key_type(key), where)
    except SweepError:
        raise
    except ScenarioError as e:
        raise SweepError(str(e)) from None


# ----------------------------------------------------------------------------- the spec


@dataclass(frozen=True)
class ListAxis:
    """Explicit values of one key."""

    key: str
    items: tuple[Any, ...]

    def values(self) -> tuple[Any, ...]:
        return self.items

    def describe(self) -> str:
        return f"{self.key} in {list(self.items)}"


@dataclass(frozen=True)
class RangeAxis:
    """num points from start to stop, both included, lin or log spaced (see the module docstring)."""

    key: str
    scale: Literal["lin", "log"]
    start: float
    stop: float
    num: int
    integer: bool = False  # the key is an integer key: the points are ints

    def values(self) -> tuple[Any, ...]:
        n, a, b = self.num, self.start, self.stop
        if self.scale == "lin":
            vals = [a + i * (b - a) / (n - 1) for i in range(n)]
        else:
            la, lb = math.log10(a), math.log10(b)
            vals = [10.0 ** (la + i * (lb - la) / (n - 1)) for i in range(n)]
        vals = [_round12(v) for v in vals]
        vals[0], vals[-1] = float(a), float(b)
        return tuple(int(round(v)) for v in vals) if self.integer else tuple(vals)

    def describe(self) -> str:
        return f"{self.key} {self.scale} {self.start:g}..{self.stop:g} ({self.num})"


Axis = ListAxis | RangeAxis


@dataclass(frozen=True)
class Zip:
    """Keys varied together: point i takes value i of every axis."""

    axes: tuple[Axis, ...]

    def describe(self) -> str:
        return "zip(" + ", ".join(a.describe() for a in self.axes) + ")"


@dataclass(frozen=True)
class SampleRange:
    key: str
    scale: Literal["lin", "log"]
    low: float
    high: float


@dataclass(frozen=True)
class Sample:
    """n points over the ranges at once, seeded: independent uniform draws or a Latin hypercube."""

    method: Literal["random", "lhs"]
    n: int
    seed: int
    ranges: tuple[SampleRange, ...]

    def points(self) -> list[tuple[float, ...]]:
        """n tuples, one value per range (in the order of ``ranges``)."""
        rng = random.Random(self.seed)
        cols = []
        for _ in self.ranges:
            if self.method == "random":
                u = [rng.random() for _ in range(self.n)]
            else:
                perm = list(range(self.n))
                for i in range(self.n - 1, 0, -1):  # Fisher-Yates on random(), stable across Pythons
                    j = int(rng.random() * (i + 1))
                    perm[i], perm[j] = perm[j], perm[i]
                u = [(perm[i] + rng.random()) / self.n for i in range(self.n)]
            cols.append(u)
        out = []
        for i in range(self.n):
            row = []
            for r, u in zip(self.ranges, cols):
                row.append(r.low + u[i] * (r.high - r.low) if r.scale == "lin" else r.low * (r.high / r.low) ** u[i])
            out.append(tuple(row))
        return out

    def describe(self) -> str:
        return f"{self.method}({self.n}, seed {self.seed}: " + ", ".join(r.key for r in self.ranges) + ")"


Dimension = ListAxis | RangeAxis | Zip | Sample


@dataclass(frozen=True)
class Repeat:
    count: int
    seed_keys: tuple[str, ...]
    first_seed: int

    def seeds(self, i: int) -> tuple[int, ...]:
        return tuple(self.first_seed + i * len(self.seed_keys) + j for j in range(len(self.seed_keys)))


@dataclass(frozen=True)
class SweepSpec:
    name: str
    description: str
    scenario: str  # a built-in scenario name, or the resolved path of a scenario file
    overrides: tuple[str, ...]
    dimensions: tuple[Dimension, ...]
    repeat: Repeat | None
    source: str = ""  # the sweep file it was loaded from

    def keys(self) -> list[str]:
        """Every swept key in column order (the seed keys of the repeats last)."""
        out: list[str] = []
        for d in self.dimensions:
            if isinstance(d, Zip):
                out += [a.key for a in d.axes]
            elif isinstance(d, Sample):
                out += [r.key for r in d.ranges]
            else:
                out.append(d.key)
        if self.repeat is not None:
            out += list(self.repeat.seed_keys)
        return out

    def shape(self) -> list[int]:
        """Length of each dimension, then the repeat count."""
        n = [d.n if isinstance(d, Sample) else len(d.axes[0].values()) if isinstance(d, Zip) else len(d.values())
             for d in self.dimensions]
        return n + ([self.repeat.count] if self.repeat else [])

    def describe(self) -> str:
        parts = [d.describe() for d in self.dimensions]
        if self.repeat:
            parts.append(f"{self.repeat.count} seeds ({', '.join(self.repeat.seed_keys)})")
        return " x ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
