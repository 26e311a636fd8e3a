"""What a run set against its built-in: the parameters of its resolved scenario that differ from the built-in of
the same name, as ``key = value (built-in: value)`` lines for a report, a comparison or a sweep's table.

A scenario is a tree of tables (common/params); both are flattened to dotted keys (``smc.lambda``) and compared by
value. A run whose name is no built-in (a scenario file of the user's) is compared with nothing: its report says
so, and its every parameter is in the run's resolved scenario.
"""

from __future__ import annotations

from typing import Any, Mapping

MAX_VALUE_CHARS = 60  # a longer value (a fault schedule, a wall schedule) is cut, its whole in the JSON


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _text(v: Any) -> str:
    t = ("true" if v else "false") if isinstance(v, bool) else (f"{v:g}" if isinstance(v, float) else str(v))
    return t if len(t) <= MAX_VALUE_CHARS else t[:MAX_VALUE_CHARS - 3] + "..."


def builtin_changes(resolved: Mapping[str, Any] | None) -> list[str] | None:
    """``key = value (built-in: value)`` for each parameter of ``resolved`` unlike its built-in's, in key order
    (``[]``: the built-in as it is); None when its name is no built-in (or there is no scenario)."""
    from common.scenarios import builtin_names, load_scenario

    if not resolved or resolved.get("name") not in builtin_names():
        return None
    base = flatten(load_scenario(str(resolved["name"])).to_dict())
    now = flatten(resolved)
    out = []
    for key in sorted(set(base) | set(now)):
        if key in ("name", "description"):
            continue
        a, b = base.get(key), now.get(key)
        if a != b:
            out.append(f"{key} = {_text(b)} (built-in: {_text(a)})")
    return out
