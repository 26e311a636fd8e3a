"""Which build of the per-tick modules runs: compiled by mypyc (setup.py) or pure Python, and a guard
that never lets a stale compiled module run.

Both builds run the same source. The compiled one records, when it is built, the SHA-256 of every
source it compiled (``common/_compiled_sources.json``). At the first import of the package (every
package's ``__init__`` imports ``common``) :func:`install_guard` compares the sources on disk with that
record: if one differs (the control law edited after the build), or ``TELEOP_PURE_PYTHON=1`` is set, an
import hook loads all of them from their ``.py`` files instead, so that what runs is what the source
says: a stale build is announced once (RuntimeWarning, "pip install -e . again"), never used.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
import warnings
from pathlib import Path

# The modules setup.py compiles (dotted, and in setup.py as paths).
COMPILED_MODULES = (
    "common.codec", "common.codec_layout", "common.event_log", "common.fault_schedule", "common.force_estimate",
    "common.lab.lockstep", "common.messages", "common.nominal", "common.playout", "common.rest_causes",
    "common.row_floats", "common.send_stamp", "common.stream_gate", "common.transport.arrivals",
    "common.transport.decoded", "common.transport.inbox", "common.transport.telemetry", "common.velocity",
    "drives.disturbance", "drives.encoder", "drives.environment", "drives.interface", "drives.load", "drives.plant",
    "drives.simulated", "master.cdob", "master.controller", "master.device_reference", "master.feedback",
    "master.haptic", "master.node", "master.operator", "master.operator_input", "master.process_tick",
    "master.reference", "master.station", "master.supervisor", "netem.delay_line", "netem.profiles", "slave.dob",
    "slave.encoder_plausibility", "slave.environment_estimator", "slave.environment_sensing", "slave.latch",
    "slave.limits", "slave.monitor", "slave.node", "slave.process_tick", "slave.smc", "slave.station",
    "slave.supervisor",
)
PACKAGES = ("common", "master", "slave", "netem", "drives")
SHARED_LIBRARY = "teleop_native__mypyc"  # setup.py's group: the compiled code of every module, one library
ROOT = Path(__file__).resolve().parent.parent
RECORD = ROOT / "common" / "_compiled_sources.json"
PURE_ENV = "TELEOP_PURE_PYTHON"


def source_path(module: str) -> Path:
    return ROOT.joinpath(*module.split(".")).with_suffix(".py")


def source_docstring(module: str) -> str:
    """A module's docstring as its source has it (a module compiled by mypyc keeps none at run time)."""
    import ast

    return ast.get_docstring(ast.parse(source_path(module).read_text())) or ""


def source_digests() -> dict[str, str]:
    """SHA-256 of each compiled module's source on disk (what setup.py records when it builds)."""
    return {m: hashlib.sha256(source_path(m).read_bytes()).hexdigest() for m in COMPILED_MODULES}


def compiled_outputs() -> list[Path]:
    """Every extension file beside the packages' sources, and the shared library: what a build leaves."""
    found: set[Path] = set()
    for sfx in importlib.machinery.EXTENSION_SUFFIXES:
        for pkg in PACKAGES:
            found.update((ROOT / pkg).rglob("*" + sfx))
        found.update(ROOT.glob(SHARED_LIBRARY + "*" + sfx))
    return sorted(found)


def extension_modules() -> set[str]:
    """The dotted names of the package modules that have an extension file on disk."""
    out = set()
    for p in compiled_outputs():
        rel = p.relative_to(ROOT)
        if rel.parts[0] in PACKAGES:
            out.add(".".join((*rel.parts[:-1], rel.name.split(".")[0])))
    return out


def stale_modules() -> list[str]:
    """Modules with an extension that must not run: every compiled one whose source changed since the build
    (all of them if the record is missing), and any extension of a module the build does not list (left by
    another commit's build, for instance after a checkout)."""
    present = extension_modules()
    if not present:
        return []
    unlisted = sorted(present - set(COMPILED_MODULES))
    try:
        recorded = json.loads(RECORD.read_text())
    except (OSError, ValueError):
        return unlisted + list(COMPILED_MODULES)
    now = source_digests()
    return unlisted + [m for m in COMPILED_MODULES if recorded.get(m) != now[m] or m not in present]


class _SourceFirst(importlib.abc.MetaPathFinder):
    """Loads the compiled modules (and any other package module with an extension) from their .py sources."""

    def __init__(self, modules: set[str]):
        self.modules = modules

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in self.modules:
            return None
        src = source_path(fullname)
        if not src.exists():
            raise ImportError(f"teleop: {fullname} is an extension without its source (a stale build): "
                              "remove the build's outputs (git clean -fX) and pip install -e . again")
        return importlib.util.spec_from_file_location(fullname, src)


class _Guard:
    installed = False  # install_guard ran in this process
    pure_reason = ""  # why the sources run instead of the extensions ("" if they do not)


def install_guard() -> None:
    if _Guard.installed:
        return
    _Guard.installed = True
    if os.environ.get(PURE_ENV, "") not in ("", "0"):
        reason = f"{PURE_ENV} is set"
    else:
        stale = stale_modules()
        if not stale:
            return
        reason = f"stale compiled build ({', '.join(stale[:3])}{' ...' if len(stale) > 3 else ''} changed since)"
        warnings.warn(f"teleop: {reason}: running the pure-Python source instead (slower); "
                      "`pip install -e .` again to rebuild", RuntimeWarning, stacklevel=3)
    _Guard.pure_reason = reason
    modules = set(COMPILED_MODULES) | extension_modules()
    loaded = sorted(m for m in modules if m in sys.modules)
    if loaded:  # too late to switch (imported before the guard): say so rather than run a mix
        raise ImportError(f"teleop: {reason}, but {loaded[0]} was imported before the build guard")
    sys.meta_path.insert(0, _SourceFirst(modules))


def is_compiled(module: str) -> bool:
    path = getattr(importlib.import_module(module), "__file__", "") or ""
    return path.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES))


def build() -> str:
    """'compiled' (every listed module an extension), 'pure' (none) or 'mixed' (a partial build: reinstall)."""
    flags = [is_compiled(m) for m in COMPILED_MODULES]
    return "compiled" if all(flags) else ("pure" if not any(flags) else "mixed")


def describe() -> str:
    b = build()
    return b + (f" ({_Guard.pure_reason})" if b == "pure" and _Guard.pure_reason else "")


def code_digest() -> str:
    """12 hex digits naming the per-tick code as it is on disk (every compiled module's source): two runs with
    the same digest ran the same control laws, observers and supervision."""
    h = hashlib.sha256()
    for m, d in sorted(source_digests().items()):
        h.update(f"{m}:{d}\n".encode())
    return h.hexdigest()[:12]


def provenance() -> dict[str, str]:
    """What a run's summary says of the code that ran it: the build (compiled, or pure and why) and the digest."""
    return {"build": describe(), "code": code_digest()}

