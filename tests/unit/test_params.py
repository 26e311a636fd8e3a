"""Scenario loading: the defaults of docs/paper-notes.md built in, bad input refused with a message naming it."""

import pytest

from common.params import Scenario, apply_overrides, from_dict, load_toml
from common.params.schema import ScenarioError
from common.scenarios import builtin_names, load_scenario


def test_defaults_are_the_paper_like_set():
    s = Scenario()
    assert s.run.rate_hz == 1000.0 and s.run.period_s == 1e-3
    assert (s.nominal.mass_kg, s.nominal.force_constant_n_per_a) == (0.5, 20.0)
    assert (s.plant.mass_kg, s.plant.force_constant_n_per_a) == (0.55, 21.0)
    assert (s.plant.viscous_n_s_per_m, s.plant.coulomb_n) == (3.0, 0.5)
    assert s.plant.encoder_resolution_m == 1e-6 and s.plant.current_limit_a == 15.0
    assert s.dob.cutoff_rad_s == 500.0 and s.cdob.cutoff_rad_s == 500.0
    assert (s.controller.kp, s.controller.kd, s.controller.feedforward) == (400.0, 40.0, True)
    assert (s.smc.alpha, s.smc.beta, s.smc.lambda_, s.smc.mu) == (5.0, 1.0, 10.0, 0.001)
    assert s.delay.forward.base_s == 0.1 and s.delay.backward.base_s == 0.1


def test_builtins_exist_and_load():
    names = builtin_names()
    for n in ("paper-free-sine", "paper-contact-sine", "paper-contact-triangle", "paper-contact-sine-variable"):
        assert n in names
        assert load_scenario(n).name == n
    v = load_scenario("paper-contact-sine-variable")
    for d in (v.delay.forward, v.delay.backward):
        assert (d.kind, d.base_s, d.spread_s, d.loss) == ("uniform", 0.1, 0.02, 0.01)
    c = load_scenario("paper-contact-sine").environment
    assert (c.enabled, c.wall_position_m, c.stiffness_n_per_m, c.damping_n_s_per_m) == (True, 0.006, 5000.0, 20.0)


@pytest.mark.parametrize(
    "data, message",
    [
        ({"plant": {"mass_kg": -1.0}}, "plant.mass_kg: must be > 0"),
        ({"plant": {"masss_kg": 1.0}}, "unknown key plant.masss_kg"),
        ({"plants": {}}, "unknown key plants"),
        ({"smc": {"form": "magic"}}, "smc.form: must be one of"),
        ({"smc": {"lambda": "ten"}}, "smc.lambda: must be a number"),
        ({"environment": {"enabled": 1}}, "environment.enabled: must be true or false"),
        ({"delay": {"forward": {"loss": 1.5}}}, "delay.forward.loss: must be in [0, 1)"),
        ({"delay": {"forward": {"kind": "constant", "spread_s": 0.01}}}, "delay.forward.spread_s"),
        ({"reference": {"amplitudes_m": [0.1]}}, "must have the same length"),
        ({"reference": {"kind": "csv"}}, "reference.csv_path: required"),
        ({"dob": {"cutoff_rad_s": 5000.0}}, "dob.cutoff_rad_s"),
        ({"cdob": {"lag_compensation": 1}}, "cdob.lag_compensation: must be true or false"),
        ({"cdob": {"lag_history_s": 0.0}}, "cdob.lag_history_s: must be in (0, 60] s"),
        ({"cdob": {"lag_history_s": 61.0}}, "cdob.lag_history_s: must be in (0, 60] s"),
        ({"cdob": {"lag_gate_full_m": 0.0}}, "cdob.lag_gate_full_m: must be > 0"),
        ({"cdob": {"lag_gate_zero_m": float("nan")}}, "cdob.lag_gate_zero_m: must be finite"),
        ({"cdob": {"lag_gate_release_s": -1.0}}, "cdob.lag_gate_release_s: must be > 0"),
        ({"cdob": {"lag_gate_full_m": 2e-4, "lag_gate_zero_m": 1e-4}},
         "cdob.lag_gate_full_m: must not exceed cdob.lag_gate_zero_m"),
        ({"run": {"duration_s": float("inf")}}, "run.duration_s: must be finite"),
        ({"plant": 3}, "plant: must be a table"),
    ],
)
def test_bad_values_are_refused_by_name(data, message):
    with pytest.raises(ScenarioError) as e:
        from_dict(data)
    assert message in str(e.value)


def test_overrides_and_toml_files(tmp_path):
    s = apply_overrides(Scenario(), ["smc.lambda=20", "reference.kind=triangle", "delay.backward.base_s=0.05"])
    assert s.smc.lambda_ == 20.0 and s.reference.kind == "triangle" and s.delay.backward.base_s == 0.05
    with pytest.raises(ScenarioError, match="expected table.key=value"):
        apply_overrides(Scenario(), ["smc"])
    f = tmp_path / "mine.toml"
    f.write_text('[plant]\nmass_kg = 0.6\n[smc]\nenabled = false\n')
    s = load_scenario(str(f))
    assert s.name == "mine" and s.plant.mass_kg == 0.6 and not s.smc.enabled
    f.write_text("[plant\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_toml(f)
    with pytest.raises(ScenarioError, match="unknown scenario"):
        load_scenario("no-such-scenario")


def test_to_dict_round_trips():
    s = load_scenario("paper-contact-sine-variable")
    assert from_dict(s.to_dict()) == s


COMPONENTS = [("master/node.py", "MasterNode"), ("slave/node.py", "SlaveNode"),
              ("drives/simulated.py", "SimulatedDrive"),
              ("slave/monitor.py", "SafetyMonitor"), ("slave/limits.py", "SetpointLimits"),
              ("slave/environment_sensing.py", "EnvironmentSensing"), ("common/fault_schedule.py", "FaultSchedule")]


@pytest.mark.parametrize("path, name", COMPONENTS)
def test_components_are_given_their_tables_not_the_scenario(path, name):
    """A component takes the tables it uses (and the run's period), not the whole Scenario: its constructor's
    parameters are annotated, and none of them is a Scenario (the stations and supervisors compose them from it)."""
    import ast
    from pathlib import Path

    tree = ast.parse((Path(__file__).resolve().parents[2] / path).read_text())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == name)
    init = next(n for n in cls.body if isinstance(n, ast.FunctionDef) and n.name == "__init__")
    args = init.args.args[1:] + init.args.kwonlyargs
    assert args and all(a.annotation is not None for a in args), [a.arg for a in args]
    names = {n.id for a in args for n in ast.walk(a.annotation) if isinstance(n, ast.Name)}
    names |= {n.value for a in args for n in ast.walk(a.annotation) if isinstance(n, ast.Constant)
              and isinstance(n.value, str)}
    assert not any("Scenario" in n for n in names), (name, sorted(names))
