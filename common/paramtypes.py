"""Building blocks of the typed scenario parameters (common.params and the tables beside it).

A parameter is a field of a frozen dataclass whose metadata may carry a validator (a function that
returns an error text or None) and the key's TOML spelling when it differs from the field name.
"""

from __future__ import annotations

from dataclasses import field
from typing import Any


class ScenarioError(ValueError):
    """A scenario table, key or value that cannot be used; the message names it."""


# Upper bounds every parameter of its kind has (common.params._build applies them after a key's own check);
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
