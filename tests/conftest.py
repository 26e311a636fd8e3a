import os

import numpy as np
import pytest

from common.params import Scenario, apply_overrides
from common.scenarios import load_scenario

# A slave that is exactly the nominal model: no friction, ideal encoder, a_n and K_n true.
NOMINAL_PLANT = [
    "plant.mass_kg=0.5",
    "plant.force_constant_n_per_a=20.0",
    "plant.viscous_n_s_per_m=0.0",
    "plant.coulomb_n=0.0",
    "plant.encoder_resolution_m=0.0",
]


# Safety limits out of the way, for tests of the control law itself (a runaway, a drift of tens of mm):
# the slave's setpoint limits and measured-value monitors (slave/limits.py, slave/monitor.py) would
# otherwise stop what these tests want to see.
NO_SAFETY = [
    "safety.soft_min_m=-5.0",
    "safety.soft_max_m=5.0",
    "safety.setpoint_speed_max_m_per_s=90.0",
    "safety.speed_limit_m_per_s=90.0",
    "safety.setpoint_acceleration_max_m_per_s2=1e6",
    "safety.force_limit_n=1e6",
    "safety.current_monitor_a=1e6",
    "safety.setpoint_limit_time_s=86400",
    "safety.following_error_window_m=90.0",
]


@pytest.fixture(scope="session", autouse=True)
def credential_store(tmp_path_factory):
    """The authenticated default mode's per-user credentials (common.credentials) for the whole run, in a
    directory of the run's own (XDG_CONFIG_HOME, inherited by every process a test starts), never the user's."""
    base = tmp_path_factory.mktemp("xdg-config")
    old = os.environ.get("XDG_CONFIG_HOME")
    os.environ["XDG_CONFIG_HOME"] = str(base)
    yield base / "teleop"
    if old is None:
        os.environ.pop("XDG_CONFIG_HOME", None)
    else:
        os.environ["XDG_CONFIG_HOME"] = old


def missed_ticks(series, sel) -> tuple[int, int]:
    """(ticks the process did not run, ticks in all) over the span of the rows ``sel`` of a recorded series: a
    real-time recording has a row per tick run, so the gaps in its tick column are the ticks it missed."""
    ticks = np.asarray(series["tick"])
    inside = ticks[sel]
    if inside.size == 0:
        return 0, 0
    k0, k1 = int(inside.min()), int(inside.max())
    return (k1 - k0 + 1) - int(np.count_nonzero((ticks >= k0) & (ticks <= k1))), k1 - k0 + 1


def scenario(name: str, *overrides: str) -> Scenario:
    return apply_overrides(load_scenario(name), list(overrides))


@pytest.fixture
def nominal_overrides():
    return list(NOMINAL_PLANT)


TIERS = ("unit", "sim", "realtime", "deploy")  # tests/<tier>/test_*.py
FAST_TIERS = ("unit", "sim")  # `pytest tests/unit tests/sim`: no process loops (the README's fast command)


def tier_problems(items) -> list[str]:
    """A test outside the tier folders, or a real-time test in a fast tier, named (the tiers' rule)."""
    here = os.path.dirname(os.path.abspath(__file__))
    problems = []
    for item in items:
        rel = os.path.relpath(str(item.path), here).split(os.sep)
        if len(rel) != 2 or rel[0] not in TIERS:
            problems.append(f"{item.nodeid}: a test file belongs in one of tests/{{{','.join(TIERS)}}}/")
        elif rel[0] in FAST_TIERS and item.get_closest_marker("realtime") is not None:
            problems.append(f"{item.nodeid}: marked realtime, in the fast tier tests/{rel[0]}/ (move it to tests/realtime/)")
    return problems


def pytest_collection_modifyitems(config, items):
    problems = tier_problems(items)
    if problems:
        raise pytest.UsageError("tests out of their tier:\n  " + "\n  ".join(problems))
