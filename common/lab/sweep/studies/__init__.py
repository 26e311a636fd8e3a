"""Built-in sweep files (TOML beside this module), found by name: ``teleop sweep paper-delay-stiffness``."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from common.params.schema import ScenarioError


def study_names() -> list[str]:
    return sorted(p.name[: -len(".toml")] for p in resources.files(__package__).iterdir() if p.name.endswith(".toml"))


def study_path(name: str) -> Path:
    res = resources.files(__package__).joinpath(f"{name}.toml")
    if not res.is_file():
        raise ScenarioError(f"unknown sweep {name!r}: not a file, and not one of the built-in studies "
                            f"({', '.join(study_names())})")
    return Path(str(res))
