"""Typed, frozen scenario parameters, loaded from TOML and validated on load.

Every quantity is in SI units and carries its unit in its name. A scenario file only states what it changes; an
unknown table or key, a value of the wrong type or a value out of range is refused with a :class:`ScenarioError`
that names it (``plant.mass_kg: must be > 0, got -1``). The package:

    schema       the machinery: a parameter is a dataclass field with a validator; tables built from TOML
    scenario     Scenario (every table), cross-table checks, loading (TOML, --set overrides)
    run          [run]                          motion       [plant], [nominal], [reference]
    environment  [environment], [disturbance]   control      [dob], [cdob], [controller], [smc]
    link         [delay.*], [link]              safety       [safety], [drive]
    start        [start]                        faults       [faults]
    bilateral    [master], [operator], [feedback], [estimator], [calibration]
    console      [console]
    ticks        seconds to ticks, the one rounding every component uses

A table is imported from its module; this face hands on only what loads a scenario.
"""

from common.params.scenario import Scenario, apply_overrides, from_dict, load_toml, parse_override
from common.params.schema import ScenarioError

__all__ = ["Scenario", "ScenarioError", "apply_overrides", "from_dict", "load_toml", "parse_override"]
