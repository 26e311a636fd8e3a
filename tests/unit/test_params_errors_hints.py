"""What a student's scenario file gets wrong, said so that it can be mended: a key above its table header, a delay
written with its unit, a loss written in per cent."""

import pytest

from common.params import ScenarioError
from common.params.scenario import load_toml


def _error(tmp_path, text: str) -> str:
    p = tmp_path / "mine.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as e:
        load_toml(p)
    return str(e.value)


def test_a_key_without_its_table_header_names_the_tables_it_belongs_to(tmp_path):
    msg = _error(tmp_path, "stiffness_n_per_m = 20000.0\nwall_position_m = 0.004\n")
    assert "unknown key stiffness_n_per_m" in msg and "stiffness_n_per_m is a key of [environment]:" in msg
    msg = _error(tmp_path, "enabled = true\n")
    assert "enabled is a key of [cdob], [dob], [environment], [smc]: is a table header missing" in msg


def test_a_delay_with_its_unit_says_the_unit_is_in_the_key(tmp_path):
    msg = _error(tmp_path, '[delay.forward]\nbase_s = "300ms"\n')
    assert "delay.forward.base_s: must be a number in SI units" in msg and "base_s = 0.3" in msg


def test_a_loss_in_per_cent_says_it_is_a_fraction(tmp_path):
    assert "delay.forward.loss: must be in [0, 1): a fraction (5 % is 0.05)" in _error(tmp_path, "[delay.forward]\nloss = 5\n")
