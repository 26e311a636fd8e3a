"""Loading a sweep file (TOML) into a :class:`~common.lab.sweep.spec.SweepSpec`, checked whole.

    name = "paper-delay-stiffness"          # optional (default: the file's stem)
    description = "..."                      # optional
    scenario = "paper-contact-sine"          # built-in name, or a TOML file (relative to this file)
    set = ["run.duration_s=10"]              # --set-style overrides of the base (optional)

    [sweep]
    "smc.enabled" = [true, false]                                  # explicit list
    "environment.stiffness_n_per_m" = { log = [1e3, 1e5], num = 11 }   # num points, log spaced
    "smc.mu" = { lin = [0.0, 0.01], step = 0.001 }                  # linear, by num or by step

    [[sweep.zip]]                            # keys varied together (same number of values)
    "delay.forward.base_s" = { lin = [0.0, 0.4], num = 21 }
    "delay.backward.base_s" = { lin = [0.0, 0.4], num = 21 }

    [sweep.sample]                           # n points drawn at once over the ranges
    method = "lhs"                           # "lhs" (Latin hypercube) or "random"
    n = 20
    seed = 1
    "smc.lambda" = { log = [1.0, 100.0] }
    "smc.alpha" = { lin = [1.0, 10.0] }

    [sweep.repeat]                           # every point repeated over seeds
    count = 10
    seed_keys = ["delay.forward.seed", "delay.backward.seed"]   # the default
    first_seed = 1                           # seed of key j at repeat i: first_seed + i * len(seed_keys) + j

Dotted keys may be quoted (``"smc.mu" = ...``) or written as nested tables (``smc.mu = ...``).
The grid is the Cartesian product of the dimensions (each plain axis, each zip, the sample) in
the order of the file, the first outermost, with the repeats innermost (see ``expand``).

Everything is checked on load: an unknown key in the file or in an axis is named with the keys
known there, an empty axis, a zero count, mismatched zip lengths, a key swept twice or both set and
swept are refused (:class:`~common.lab.sweep.spec.SweepError`, a :class:`~common.params.ScenarioError`).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any, Mapping

from common.params import Scenario
from common.params.schema import ScenarioError
from common.lab.sweep.spec import (DEFAULT_SEED_KEYS, Axis, Dimension, ListAxis, RangeAxis, Repeat, Sample, SampleRange,
                               SweepError, SweepSpec, Zip, convert_value, key_type)

FILE_KEYS = ("description", "name", "scenario", "set", "sweep")
RESERVED = ("repeat", "sample", "zip")  # sub-tables of [sweep] that are not axes
RANGE_KEYS = ("lin", "log", "num", "step", "values")
SAMPLE_KEYS = ("method", "n", "seed")
REPEAT_KEYS = ("count", "first_seed", "seed_keys")


def _unknown(table: Mapping, known, where: str) -> None:
    extra = sorted(set(table) - set(known))
    if extra:
        raise SweepError(f"unknown key {where}{extra[0]} (known in {where.rstrip('.') or 'the sweep file'}: "
                         f"{', '.join(sorted(known))})")


def _is_range(v: Any) -> bool:
    return isinstance(v, Mapping) and any(k in v for k in RANGE_KEYS)


def _flatten(table: Mapping, prefix: str, reserved: tuple[str, ...], label: str = "sweep") -> list[tuple[str, Any]]:
    """(dotted key, list or range table) of every axis under ``table``; nested tables are dotted keys."""
    out = []
    tables = sorted(f.name for f in dataclasses.fields(Scenario) if f.name not in ("name", "description"))
    for k, v in table.items():
        if not prefix and k in reserved:
            continue
        if not prefix and reserved and k.split(".")[0] not in tables:
            raise SweepError(f"unknown key {label}.{k.split('.')[0]} (known in {label}: the scenario tables {', '.join(tables)}, "
                             f"and {', '.join(reserved)})")
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, list) or _is_range(v):
            out.append((key, v))
        elif isinstance(v, Mapping):
            if not v:
                raise SweepError(f"{label}.{key}: empty table (no axis in it)")
            out += _flatten(v, key, reserved, label)
        else:
            raise SweepError(f"{label}.{key}: an axis needs a list of values or a range table "
                             f"({{lin = [a, b], num = n}}), got {v!r} (a fixed value goes in set)")
    return out


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SweepError(f"{where}: must be a finite number, got {v!r}")
    return float(v)


def _count(v: Any, where: str, least: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise SweepError(f"{where}: must be an integer, got {v!r}")
    if v < least:
        raise SweepError(f"{where}: must be >= {least}, got {v}" + (" (an empty axis)" if v == 0 else ""))
    return v


def _bounds(spec: Mapping, where: str) -> tuple[str, float, float]:
    scales = [s for s in ("lin", "log") if s in spec]
    if len(scales) != 1:
        raise SweepError(f"{where}: give exactly one of lin = [a, b] or log = [a, b]")
    scale = scales[0]
    ab = spec[scale]
    if not isinstance(ab, list) or len(ab) != 2:
        raise SweepError(f"{where}.{scale}: must be [start, stop], got {ab!r}")
    a, b = _number(ab[0], f"{where}.{scale}[0]"), _number(ab[1], f"{where}.{scale}[1]")
    if scale == "log" and (a <= 0 or b <= 0):
        raise SweepError(f"{where}.log: both ends must be > 0, got {ab!r}")
    return scale, a, b


def _axis(key: str, v: Any, where: str) -> Axis:
    tp = key_type(key)
    if isinstance(v, Mapping) and "values" in v:
        _unknown(v, ("values",), f"{where}.")
        v = v["values"]
        if not isinstance(v, list):
            raise SweepError(f"{where}.values: must be a list, got {v!r}")
    if isinstance(v, list):
        if not v:
            raise SweepError(f"{where}: empty axis (no values)")
        return ListAxis(key, tuple(convert_value(key, x, f"{where}[{i}]") for i, x in enumerate(v)))
    _unknown(v, RANGE_KEYS, f"{where}.")
    scale, a, b = _bounds(v, where)
    if ("num" in v) == ("step" in v):
        raise SweepError(f"{where}: give exactly one of num (number of points) or step")
    if "num" in v:
        num = _count(v["num"], f"{where}.num", 0)
        if num == 0:
            raise SweepError(f"{where}.num: must be >= 2, got 0 (an empty axis)")
        if num < 2:
            raise SweepError(f"{where}.num: must be >= 2 for a range, got {num} (one value: use a list)")
    else:
        if scale == "log":
            raise SweepError(f"{where}.step: a log range takes num, not step")
        step = _number(v["step"], f"{where}.step")
        if step <= 0:
            raise SweepError(f"{where}.step: must be > 0, got {step}")
        steps = abs(b - a) / step
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 1:
            raise SweepError(f"{where}.step: {step} does not divide {a}..{b} into whole steps")
        num = int(round(steps)) + 1
    integer = tp is int
    if tp not in (int, float):
        raise SweepError(f"{where}: a range needs a numeric key, {key} is {getattr(tp, '__name__', tp)}; use a list")
    axis = RangeAxis(key, scale, a, b, num, integer)
    if integer:
        if scale == "log":
            raise SweepError(f"{where}: {key} is an integer key; a log range is not (use a list)")
        exact = [a + i * (b - a) / (num - 1) for i in range(num)]
        if any(abs(x - round(x)) > 1e-9 for x in exact):
            raise SweepError(f"{where}: {key} is an integer key and the range does not land on integers")
    return axis


def _sample(t: Any, where: str) -> Sample:
    if not isinstance(t, Mapping):
        raise SweepError(f"{where}: must be a table, got {t!r}")
    method = t.get("method", "lhs")
    if method not in ("random", "lhs"):
        raise SweepError(f"{where}.method: must be one of 'random', 'lhs', got {method!r}")
    if "n" not in t:
        raise SweepError(f"{where}.n: required (the number of points)")
    n = _count(t["n"], f"{where}.n", 1)
    seed = t.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise SweepError(f"{where}.seed: must be an integer, got {seed!r}")
    ranges = []
    for key, v in _flatten(t, "", SAMPLE_KEYS, where):
        w = f"{where}.{key}"
        tp = key_type(key)
        if not _is_range(v):
            raise SweepError(f"{w}: a sample draws from a range {{lin = [a, b]}} or {{log = [a, b]}}, got {v!r}")
        _unknown(v, ("lin", "log"), f"{w}.")
        if tp is not float:
            raise SweepError(f"{w}: {key} is not a real-valued key; sample only real-valued keys")
        scale, a, b = _bounds(v, w)
        ranges.append(SampleRange(key, scale, a, b))
    if not ranges:
        raise SweepError(f"{where}: no ranges to sample (add e.g. \"smc.mu\" = {{ lin = [0.0, 0.01] }})")
    return Sample(method, n, seed, tuple(ranges))


def _repeat(t: Any, where: str) -> Repeat:
    if not isinstance(t, Mapping):
        raise SweepError(f"{where}: must be a table, got {t!r}")
    _unknown(t, REPEAT_KEYS, f"{where}.")
    if "count" not in t:
        raise SweepError(f"{where}.count: required (the number of seeds)")
    count = _count(t["count"], f"{where}.count", 1)
    keys = t.get("seed_keys", list(DEFAULT_SEED_KEYS))
    if not isinstance(keys, list) or not keys or not all(isinstance(k, str) for k in keys):
        raise SweepError(f"{where}.seed_keys: must be a non-empty list of keys, got {keys!r}")
    for k in keys:
        if key_type(k) is not int:
            raise SweepError(f"{where}.seed_keys: {k} is not an integer key")
    first = t.get("first_seed", 1)
    if isinstance(first, bool) or not isinstance(first, int):
        raise SweepError(f"{where}.first_seed: must be an integer, got {first!r}")
    return Repeat(count, tuple(keys), first)


def spec_from_dict(data: Mapping[str, Any], default_name: str = "sweep", base_dir: Path | None = None,
                   source: str = "") -> SweepSpec:
    from common.params import parse_override
    from common.scenarios import load_scenario

    _unknown(data, FILE_KEYS, "")
    for k in ("name", "description", "scenario"):
        if k in data and not isinstance(data[k], str):
            raise SweepError(f"{k}: must be a string, got {data[k]!r}")
    if "scenario" not in data:
        raise SweepError("scenario: required (a built-in scenario name or a scenario TOML file)")
    scenario = data["scenario"]
    if Path(scenario).suffix == ".toml" and base_dir is not None and not Path(scenario).is_absolute():
        scenario = str((base_dir / scenario).resolve())
    overrides = data.get("set", [])
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise SweepError(f"set: must be a list of \"table.key=value\" strings, got {overrides!r}")
    load_scenario(scenario)
    for text in overrides:  # key and type here; cross-field checks per point, with the swept values
        try:
            keys, value = parse_override(text)
            convert_value(".".join(keys), value, ".".join(keys))
        except ScenarioError as e:
            raise SweepError(f"set: {e}") from None
    sweep = data.get("sweep")
    if not isinstance(sweep, Mapping):
        raise SweepError("sweep: required, a table of axes")
    dims: list[Dimension] = [_axis(k, v, f"sweep.{k}") for k, v in _flatten(sweep, "", RESERVED)]
    zips = sweep.get("zip", [])
    if isinstance(zips, Mapping):
        zips = [zips]
    if not isinstance(zips, list):
        raise SweepError(f"sweep.zip: must be a table or an array of tables, got {zips!r}")
    for i, z in enumerate(zips):
        w = f"sweep.zip[{i}]"
        if not isinstance(z, Mapping):
            raise SweepError(f"{w}: must be a table, got {z!r}")
        axes = tuple(_axis(k, v, f"{w}.{k}") for k, v in _flatten(z, "", (), w))
        if len(axes) < 2:
            raise SweepError(f"{w}: a zip varies at least two keys together, got {len(axes)}")
        lens = [len(a.values()) for a in axes]
        if len(set(lens)) > 1:
            raise SweepError(f"{w}: the keys must have the same number of values, got "
                             + ", ".join(f"{a.key}: {n}" for a, n in zip(axes, lens)))
        dims.append(Zip(axes))
    if "sample" in sweep:
        dims.append(_sample(sweep["sample"], "sweep.sample"))
    repeat = _repeat(sweep["repeat"], "sweep.repeat") if "repeat" in sweep else None
    if not dims and repeat is None:
        raise SweepError("sweep: no axes (nothing to sweep)")
    spec = SweepSpec(data.get("name", default_name), data.get("description", ""), scenario, tuple(overrides),
                     tuple(dims), repeat, source)
    seen: set[str] = set()
    for k in spec.keys():
        if k in seen:
            raise SweepError(f"sweep: {k} is swept twice")
        seen.add(k)
    fixed = {o.split("=", 1)[0].strip() for o in overrides}
    both = sorted(seen & fixed)
    if both:
        raise SweepError(f"{both[0]}: both set and swept (drop it from set)")
    return spec


def load_sweep(path: str | Path) -> SweepSpec:
    """A sweep file by path, or a built-in study by name (see :mod:`common.lab.sweep.studies`)."""
    from common.lab.sweep.studies import study_path

    p = Path(path)
    if not p.exists() and p.suffix != ".toml":
        p = study_path(str(path))
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise SweepError(f"{p}: no such sweep file") from None
    except tomllib.TOMLDecodeError as e:
        raise SweepError(f"{p}: not valid TOML: {e}") from None
    try:
        return spec_from_dict(data, p.stem, p.parent, str(p))
    except ScenarioError as e:
        raise SweepError(f"{p}: {e}") from None
