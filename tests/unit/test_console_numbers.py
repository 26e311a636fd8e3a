"""The console page's number formatters (common/console/static/console-draw.js and console.js), run in node: a
value that rounds to zero reads without a sign ("0 µm", not "-0 µm"); others as toFixed gives them."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from importlib import resources

import pytest

NODE = shutil.which("node")
FORMATTERS = {"console-draw.js": ("um", "ms", "newton", "mmText"), "console.js": ("mm",)}
CASES = [("um", -3e-7, "0 µm"), ("um", -4.6e-6, "-5 µm"), ("um", 0.0, "0 µm"), ("um", -0.0, "0 µm"),
         ("um", None, "–"), ("ms", -1e-4, "0 ms"), ("ms", 0.1024, "102 ms"), ("newton", -0.004, "0.00 N"),
         ("newton", -0.006, "-0.01 N"), ("mmText", -4e-7, "0.00 mm"), ("mmText", -0.05, "-50.00 mm"),
         ("mm", -4e-7, "0.00 mm"), ("mm", -0.05, "-50 mm", 0), ("mm", -4e-5, "0.0 mm", 1)]


def _functions(name: str) -> str:
    """Every one-line function of the page's file (the formatters and the helpers they call)."""
    text = resources.files("common.console").joinpath("static", name).read_text()
    found = re.findall(r"^function \w+\(.*\}$", text, re.M)
    missing = [fn for fn in FORMATTERS[name] if not any(f.startswith(f"function {fn}(") for f in found)]
    assert not missing, f"{name}: no one-line function {missing}"
    return "\n".join(found)


@pytest.mark.skipif(NODE is None, reason="node is not installed")
@pytest.mark.parametrize("name", sorted(FORMATTERS))
def test_a_value_that_rounds_to_zero_has_no_sign(name):
    cases = [c for c in CASES if c[0] in FORMATTERS[name]]
    calls = ", ".join(f"{c[0]}({json.dumps(c[1])}{''.join(f', {d}' for d in c[3:])})".replace("-0.0)", "-0)")
                      for c in cases)
    script = f"{_functions(name)}\nconsole.log(JSON.stringify([{calls}]));"
    out = subprocess.run([NODE, "-e", script], capture_output=True, text=True, timeout=30, check=True).stdout
    assert json.loads(out) == [c[2] for c in cases]
