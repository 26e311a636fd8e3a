"""Build: the modules stepped every tick, compiled to C extensions by mypyc from the same Python source.

The per-tick code (models, observers, controllers, supervisors, playout, delay lines, the lockstep
loop) is ordinary typed Python; mypyc compiles it, so that the lockstep simulator and the real-time
processes run the one implementation, faster (``teleop bench sim_speed``). The compiled and the pure-Python
builds give bit-identical series (tests/deploy/test_build.py). ``TELEOP_PURE_PYTHON=1`` at install time
installs without compiling; a machine without a C compiler gets the pure-Python package too (the
extensions are optional). The build records its sources' digests, so that a source edited afterwards
runs from source, never stale (common/build_info.py). ``teleop --version`` says which build runs.
"""

from __future__ import annotations

import json
import os
import sys

from pathlib import Path

from setuptools import setup
from setuptools.command.build_ext import build_ext

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common.build_info import (COMPILED_MODULES, PURE_ENV, RECORD, compiled_outputs, source_digests,  # noqa: E402
                               source_path)


# The sources' digests as they were when the build began (a source edited during the build is then stale).
_DIGESTS = source_digests()


def _remove_compiled_build() -> None:
    """A pure-Python install over a compiled checkout: its extensions and record go, so that none runs."""
    RECORD.unlink(missing_ok=True)
    for path in compiled_outputs():
        path.unlink(missing_ok=True)


def _extensions() -> list:
    if os.environ.get(PURE_ENV, "") not in ("", "0"):
        _remove_compiled_build()
        return []
    try:
        from mypyc.build import mypycify
    except ImportError:  # built without the build requirements (e.g. --no-build-isolation): pure Python
        _remove_compiled_build()
        return []
    paths = [os.path.relpath(source_path(m)) for m in COMPILED_MODULES]
    exts = mypycify(["--ignore-missing-imports", "--follow-imports=silent", *paths], opt_level="3",
                    group_name="teleop_native")  # one shared library, teleop_native__mypyc
    for ext in exts:
        ext.optional = True  # no C compiler: the pure-Python package
    return exts


class BuildExtRecorded(build_ext):
    """build_ext that records the compiled sources' digests once every extension is built afresh (none or
    a partial build: no record, so that the build guard runs the sources, never an old extension)."""

    def run(self) -> None:
        record = RECORD if self.inplace else Path(self.build_lib) / "common" / RECORD.name
        record.unlink(missing_ok=True)  # (a wheel's build leaves the checkout's own record alone)
        outputs = [Path(self.get_ext_fullpath(e.name)) for e in self.extensions]
        for out in outputs:  # an output left by an earlier build must not pass for this one's
            out.unlink(missing_ok=True)
        super().run()
        if outputs and all(out.exists() for out in outputs):
            record.parent.mkdir(parents=True, exist_ok=True)
            record.write_text(json.dumps(_DIGESTS, indent=1) + "\n")


setup(ext_modules=_extensions(), cmdclass={"build_ext": BuildExtRecorded})
