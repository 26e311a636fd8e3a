"""docs/relay.md documents every delay kind with a picture (benchmarks/delay_kinds.py); the regulator plays
a bounded jitter's worst value (issue 26, item 7)."""

import typing
from pathlib import Path

import numpy as np
import pytest

from benchmarks import delay_kinds
from common.params.link import DelayParams

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_every_kind_is_documented_with_its_picture():
    kinds = typing.get_args(typing.get_type_hints(DelayParams)["kind"])
    text = (DOCS / "relay.md").read_text()
    assert set(delay_kinds.profiles()) == set(kinds)
    for kind in kinds:
        assert f"| `{kind}` |" in text, kind
    assert "![Per-packet delay of each kind" in text and (DOCS / "delay-kinds.png").is_file()


def test_the_regulator_plays_the_window_worst():
    f = delay_kinds.figures(delay_kinds.delays(delay_kinds.profiles()["uniform"], 10_000))
    assert f["mean_ms"] == pytest.approx(100.0, abs=1.0) and f["max_ms"] <= 120.0 + 1e-9
    assert f["played_median_ms"] == pytest.approx(120.0, abs=0.1)
    d = np.array([0.1, 0.2, np.nan, 0.1, 0.1])
    np.testing.assert_allclose(delay_kinds.played(d, window=2), [0.1, 0.2, 0.2, 0.1, 0.1])
