"""Built-in scenarios (TOML files beside this module) and lookup by name or path."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from common.params import Scenario, load_toml
from common.params.schema import ScenarioError


def builtin_names() -> list[str]:
    return sorted(p.name[: -len(".toml")] for p in resources.files(__package__).iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name (``paper-contact-sine``), a TOML file by path, or a JSON file (``.json``: what
    ``teleop scenarios NAME`` prints, edited: the same tables and keys, validated alike)."""
    path = Path(name_or_path)
    if path.suffix in (".toml", ".json") or path.exists():
        return load_toml(path)
    res = resources.files(__package__).joinpath(f"{name_or_path}.toml")
    if not res.is_file():
        raise ScenarioError(
            f"unknown scenario {name_or_path!r}: not a file, and not one of {', '.join(builtin_names())}"
        )
    with resources.as_file(res) as p:
        return load_toml(p)

