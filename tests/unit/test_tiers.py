"""The tests' tiers (tests/conftest.py): every test file in tests/{unit,sim,realtime,deploy}/, and no real-time test
in the fast tiers that the README runs alone (`pytest tests/unit tests/sim`)."""

from pathlib import Path

import pytest

from conftest import tier_problems

TESTS = Path(__file__).resolve().parents[1]


class _Item:
    def __init__(self, rel: str, realtime: bool):
        self.path = TESTS / rel
        self.nodeid = f"tests/{rel}::test_x"
        self._realtime = realtime

    def get_closest_marker(self, name):
        return object() if (name == "realtime" and self._realtime) else None


def test_tests_in_their_tiers_pass():
    assert tier_problems([_Item("unit/test_a.py", False), _Item("sim/test_b.py", False),
                          _Item("realtime/test_c.py", True), _Item("deploy/test_d.py", True)]) == []


@pytest.mark.parametrize("rel,realtime,says", [
    ("test_flat.py", False, "belongs in one of tests/"),
    ("misc/test_other.py", False, "belongs in one of tests/"),
    ("unit/deeper/test_e.py", False, "belongs in one of tests/"),
    ("unit/test_loop.py", True, "marked realtime, in the fast tier tests/unit/"),
    ("sim/test_loop.py", True, "marked realtime, in the fast tier tests/sim/"),
])
def test_a_test_out_of_its_tier_is_named(rel, realtime, says):
    (problem,) = tier_problems([_Item(rel, realtime)])
    assert says in problem and rel in problem


def test_every_test_file_of_the_tree_is_in_a_tier():
    flat = sorted(p.name for p in TESTS.glob("test_*.py"))
    assert flat == [], f"test files outside the tiers: {flat}"
    for tier in ("unit", "sim", "realtime", "deploy"):
        assert list((TESTS / tier).glob("test_*.py")), f"tests/{tier}/ is empty"
