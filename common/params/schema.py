"""Building blocks of the typed scenario parameters (common.params and the tables beside it).

A parameter is a field of a frozen dataclass whose metadata may carry a validator (a function that
returns an error text or None) and the key's TOML spelling when it differs from the field name.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import field
from typing import Any, Literal, Mapping


class ScenarioError(ValueError):
    """A scenario table, key or value that cannot be used; the message names it."""


# Upper bounds every parameter of its kind has (common.params.build_table applies them after a key's own check);
# each comes with the reason it is given in the error.
MAX_TIME_S = 86_400.0
MAX_TIME_REASON = ("at most 86400 s (a day): no run lasts longer, and a time beyond it would only become a "
                   "tick count or a buffer without bound")
MAX_ITEMS = 10_000
MAX_ITEMS_REASON = ("at most 10000 entries: a schedule is walked through while the run steps and is carried "
                    "in every summary's resolved_scenario")
MAX_INT = (1 << 53) - 1
MAX_INT_REASON = "must be in [-(2**53 - 1), 2**53 - 1]: the JSON summaries' readers keep integers exactly up to 2**53"


def generic_bound(name: str, value: object) -> str | None:
    """The bound of a field by its kind: a time (name ending in ``_s``, not a rate ``_per_s`` or ``_rad_s``), a
    list, an integer; None within it."""
    if isinstance(value, bool):
        return None
    if (isinstance(value, float) and name.endswith("_s") and not name.endswith(("_per_s", "_rad_s"))
            and value > MAX_TIME_S):
        return MAX_TIME_REASON
    if isinstance(value, tuple) and len(value) > MAX_ITEMS:
        return f"{MAX_ITEMS_REASON}, got {len(value)}"
    if isinstance(value, int) and not -MAX_INT <= value <= MAX_INT:
        return MAX_INT_REASON
    return None


def _positive(v: float) -> str | None:
    return None if v > 0 else "must be > 0"


def _non_negative(v: float) -> str | None:
    return None if v >= 0 else "must be >= 0"


def _probability(v: float) -> str | None:
    if 1.0 <= v < 100.0:
        return f"must be in [0, 1): a fraction ({v:g} % is {v / 100.0:g})"
    return None if 0.0 <= v < 1.0 else "must be in [0, 1)"


def _unit_interval(v: float) -> str | None:
    return None if 0.0 <= v <= 1.0 else "must be in [0, 1]"


def _check(check, toml_key: str | None = None, own_bound: bool = False):
    """Field metadata: a validator returning an error text, the TOML spelling of the key, and whether a
    cross-field check bounds it instead of :func:`generic_bound` (run.duration_s: by memory)."""
    meta: dict[str, Any] = {"own_bound": True} if own_bound else {}
    if check is not None:
        meta["check"] = check
    if toml_key is not None:
        meta["toml_key"] = toml_key
    return meta


def _f(default, check=None, toml_key=None, own_bound=False):
    return field(default=default, metadata=_check(check, toml_key, own_bound))


# ----------------------------------------------------------------------------- loading a table


def toml_key(f: dataclasses.Field) -> str:
    """The field's key in TOML (``lambda`` for ``lambda_``)."""
    return f.metadata.get("toml_key", f.name)


def _to_dict(obj) -> Any:
    if dataclasses.is_dataclass(obj):
        return {toml_key(f): _to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [_to_dict(v) for v in obj]
    return obj


def from_toml(value: Any, tp: Any, where: str) -> Any:
    """``value`` read from TOML as the field type ``tp``, or ScenarioError naming ``where``."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ScenarioError(f"{where}: must be one of {', '.join(map(repr, allowed))}, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{where}: must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            unit = (" in SI units, the unit the key's name ends with (a delay of 300 ms: base_s = 0.3)"
                    if isinstance(value, str) else "")
            raise ScenarioError(f"{where}: must be a number{unit}, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ScenarioError(f"{where}: must be finite, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: must be a string, got {value!r}")
        return value
    if origin is tuple:
        (item_tp, _ellipsis) = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{where}: must be a list, got {value!r}")
        if dataclasses.is_dataclass(item_tp):  # an array of tables, e.g. delay.*.segments
            return tuple(v if isinstance(v, item_tp) else build_table(item_tp, v, f"{where}[{i}]")
                         for i, v in enumerate(value))
        return tuple(from_toml(v, item_tp, f"{where}[{i}]") for i, v in enumerate(value))
    raise TypeError(f"unsupported parameter type {tp!r} at {where}")  # programming error


def build_table(cls, table: Any, where: str, base=None):
    """The dataclass ``cls`` from its TOML table (over ``base``, a table of it already built), each key checked and
    converted, ScenarioError naming the key (``where``) otherwise."""
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{where or 'scenario'}: must be a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {toml_key(f): f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        prefix = f"{where}." if where else ""
        tables = sorted(k for k, f in fields.items() if dataclasses.is_dataclass(hints.get(f.name))
                        and unknown[0] in {toml_key(g) for g in dataclasses.fields(hints[f.name])})
        full = [f"{where}.{t}" if where else t for t in tables]
        hint = (f"; {unknown[0]} is a key of [{'], ['.join(full)}]: is a table header missing above it?"
                if tables else "")
        raise ScenarioError(
            f"unknown key {prefix}{unknown[0]} (known in {where or 'scenario'}: {', '.join(sorted(fields))}){hint}"
        )
    base = base if base is not None else cls()
    values = {}
    for key, f in fields.items():
        path = f"{where}.{key}" if where else key
        current = getattr(base, f.name)
        if key not in table:
            values[f.name] = current
            continue
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            values[f.name] = build_table(tp, table[key], path, current)
            continue
        v = from_toml(table[key], tp, path)
        check = f.metadata.get("check")
        if check is not None:
            problem = check(v)
            if problem:
                raise ScenarioError(f"{path}: {problem}, got {table[key]!r}")
        problem = None if f.metadata.get("own_bound") else generic_bound(f.name, v)
        if problem:
            raise ScenarioError(f"{path}: {problem}" + ("" if isinstance(v, tuple) else f", got {table[key]!r}"))
        values[f.name] = v
    return cls(**values)
