"""docs/figures are what docs/figures/make.sh makes: the script runs from a clean state, writes both figures (a PDF
with the trip's shaded span, an SVG heat map with its hatched void cells), and with the matplotlib the committed
ones were made with (make.sh's MATPLOTLIB) they are byte for byte the committed files."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIGURES = ROOT / "docs" / "figures"
NAMES = ("report-errors-force-trip.pdf", "sweep-heatmap-void-cells.svg")


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("figures")
    teleop = f"{sys.executable} -m common.lab.cli"
    r = subprocess.run(["bash", str(FIGURES / "make.sh"), str(out)], cwd=ROOT, capture_output=True, text=True,
                       env={**os.environ, "TELEOP": teleop}, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


def test_make_sh_writes_both_figures_as_the_docs_describe_them(made):
    pdf, svg = (made / n for n in NAMES)
    assert pdf.read_bytes().startswith(b"%PDF") and pdf.stat().st_size > 10_000
    text = svg.read_text()
    assert text.startswith("<?xml") and "</svg>" in text
    # the void cells of the SMC runs at 30 kN/m, hatched (the heat map's gid per void cell)
    voids = re.findall(r'id="(void:[^"]*)"', text)
    assert len(voids) == 2 and all(v.startswith("void:smc=on:") for v in voids), voids
    assert text.count("1 void") == 2


def test_the_committed_figures_are_what_make_sh_makes(made):
    import matplotlib

    want = re.search(r"^MATPLOTLIB=(\S+)$", (FIGURES / "make.sh").read_text(), re.M).group(1)
    if matplotlib.__version__ != want:
        pytest.skip(f"the committed figures were made with matplotlib {want}, this is {matplotlib.__version__}")
    for n in NAMES:
        assert (made / n).read_bytes() == (FIGURES / n).read_bytes(), f"docs/figures/{n} is not what make.sh makes"
