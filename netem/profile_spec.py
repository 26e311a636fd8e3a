"""One direction's delay profile on one line (``teleop netem set``, ``--forward`` / ``--backward``, the relay's
control plane): ``KIND key=value ...`` read into the same :class:`common.params.DelayParams` a scenario's
``[delay.forward]`` / ``[delay.backward]`` table gives, validated the same way, and written back
(:func:`format_profile_spec`, which :func:`parse_profile_spec` reads again to the same parameters). What the
parameters mean is netem/profiles.py.
"""

from __future__ import annotations

import dataclasses
import shlex
import tomllib
from typing import Any

from common.params.link import DelayParams, validate_delay
from common.params.schema import ScenarioError, build_table
from netem.limits import check_spec_size, split_words

_ALIASES = {
    "base": "base_s", "spread": "spread_s", "jitter": "jitter_s", "corr": "correlation",
    "dup": "duplicate", "model": "loss_model", "p": "ge_p", "r": "ge_r",
    "loss_good": "ge_loss_good", "loss_bad": "ge_loss_bad", "trace": "trace_path", "loop": "trace_loop",
}
_MODEL_ALIASES = {"ge": "gilbert-elliott", "gemodel": "gilbert-elliott", "gilbert": "gilbert-elliott"}
_TIME_KEYS = {"base_s", "spread_s", "jitter_s"}
_PROB_KEYS = {"correlation", "loss", "ge_p", "ge_r", "ge_loss_good", "ge_loss_bad", "duplicate"}
_UNITS = (("us", 1e-6), ("ms", 1e-3), ("s", 1.0))


def _spec_value(key: str, raw: str) -> Any:
    if key in _TIME_KEYS:
        for suffix, factor in _UNITS:
            if raw.endswith(suffix) and raw[: -len(suffix)].strip():
                try:
                    return float(raw[: -len(suffix)]) * factor
                except ValueError:
                    break
    if key in _PROB_KEYS and raw.endswith("%"):
        try:
            return float(raw[:-1]) / 100.0
        except ValueError:
            pass
    if key in ("reorder", "trace_loop") and raw.lower() in ("on", "off", "yes", "no", "1", "0"):
        return raw.lower() in ("on", "yes", "1")
    if key == "loss_model":
        return _MODEL_ALIASES.get(raw, raw)
    if key in ("kind", "trace_path"):
        return raw
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def parse_profile_spec(text: str, where: str = "profile", traces=None) -> DelayParams:
    """One direction's profile from one line: ``KIND key=value ...``, validated like a scenario table.

    Examples::

        constant base=0.1
        uniform base=0.1 spread=0.02 loss=0.01 seed=3
        normal base=100ms jitter=5ms corr=0.5 loss=1% reorder=on
        pareto base=5ms jitter=3ms model=ge p=0.01 r=0.3 loss_bad=1 dup=0.1%
        trace trace=wifi-congested.csv loop=off
        schedule segments='[{start_s=0, base_s=0.05}, {start_s=5, base_s=0.2, ramp=false}]'

    The first word is the kind (or give ``kind=``). Keys are the DelayParams keys (base_s, jitter_s,
    ...) or the short forms base, spread, jitter, corr, dup, model, p, r, loss_good, loss_bad, trace,
    loop. Times may carry s, ms or us; probabilities may be given in %; booleans as true/false/on/off;
    model may be bernoulli, gilbert-elliott or ge; other values are TOML (quote with '...' when they
    hold spaces). Unset keys keep the DelayParams defaults. Errors are ScenarioError naming the key.
    The text is at most netem.limits.MAX_SPEC_BYTES and split in linear time (netem.limits.split_words).
    With ``traces`` (a callable name -> Trace or None: the relay's control plane) a trace is accepted only by
    the name of one it returns; nothing else is looked up.
    """
    check_spec_size(text, where)
    words = split_words(text, where)
    table: dict[str, Any] = {}
    if words and "=" not in words[0]:
        table["kind"] = words.pop(0)
    for w in words:
        if "=" not in w:
            raise ScenarioError(f"{where}: expected key=value, got {w!r}")
        k, raw = w.split("=", 1)
        key = _ALIASES.get(k.strip(), k.strip())
        if key in table:
            raise ScenarioError(f"{where}.{key}: given twice")
        table[key] = _spec_value(key, raw.strip())
    if traces is not None and "trace_path" in table:
        name = table["trace_path"]
        if not isinstance(name, str) or traces(name) is None:
            raise ScenarioError(f"{where}.trace_path: {_short(name)!r} is not one of this relay's traces (give the "
                                "name of a shipped trace or of one in its --trace-dir; `teleop netem status` lists them)")
    return validate_delay(build_table(DelayParams, table, where), where)


def _short(v: Any, n: int = 80) -> str:
    t = str(v)
    return t if len(t) <= n else t[:n] + "..."


def format_profile_spec(params: DelayParams) -> str:
    """The one-line form of ``params`` (non-default keys only); parse_profile_spec reads it back."""
    defaults = DelayParams()
    out: list[str] = [params.kind]
    for f in dataclasses.fields(DelayParams):
        if f.name == "kind":
            continue
        v = getattr(params, f.name)
        if f.name == "base_s" and params.kind in ("trace", "schedule"):
            continue  # their delays are the file's or the segments': base_s is not used (docs/relay.md)
        if v == getattr(defaults, f.name) and f.name not in ("base_s", "seed"):
            continue
        if f.name == "segments":
            items = ", ".join("{" + ", ".join(f"{g.name} = {_toml(getattr(s, g.name))}"
                                              for g in dataclasses.fields(s)) + "}" for s in v)
            out.append(shlex.quote(f"segments=[{items}]"))
        elif isinstance(v, str):
            out.append(shlex.quote(f"{f.name}={v}"))
        else:
            out.append(f"{f.name}={_toml(v)}")
    return " ".join(out)


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)
