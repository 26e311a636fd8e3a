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


def scenario(name: str, *overrides: str) -> Scenario:
    return apply_overrides(load_scenario(name), list(overrides))


@pytest.fixture
def nominal_overrides():
    return list(NOMINAL_PLANT)
