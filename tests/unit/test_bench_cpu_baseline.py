"""teleop bench cpu's baseline tree (TELEOP_BASELINE_TREE): the demo phase run by that tree's own code, in a
process whose working directory and import path are that tree; a tree whose demo fails fails the benchmark."""

from __future__ import annotations

import json

import pytest

from benchmarks.cpu import baseline_demo

FAKE = '''
import os


def demo(duration_s):
    return {"exit_codes": {"master": 0}, "cwd": os.getcwd(), "file": __file__,
            "roles": {"master": {"cpu_percent": 21.5, "duration_s": duration_s}}}
'''


def _tree(tmp_path, body: str):
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "__init__.py").write_text("")
    (tmp_path / "benchmarks" / "cpu.py").write_text(body)
    return tmp_path


def test_the_baseline_demo_is_the_trees_own(tmp_path):
    tree = _tree(tmp_path, FAKE)
    got = baseline_demo(tree, 4.0)
    assert got["roles"]["master"] == {"cpu_percent": 21.5, "duration_s": 4.0}
    assert got["cwd"] == str(tree) and got["file"] == str(tree / "benchmarks" / "cpu.py")
    json.dumps(got)


def test_a_baseline_whose_demo_fails_fails_the_benchmark(tmp_path):
    tree = _tree(tmp_path, "def demo(duration_s):\n    raise RuntimeError('no demo here')\n")
    with pytest.raises(RuntimeError, match="(?s)baseline tree .*'s demo failed.*no demo here"):
        baseline_demo(tree, 4.0)
