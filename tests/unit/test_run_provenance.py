"""A run says what it set and what code ran it: the parameters unlike its built-in's (common/lab/scenario_diff.py)
and the build with the per-tick code's digest (common/build_info.py provenance), in its summary and its report."""

from __future__ import annotations

from common.build_info import code_digest, provenance
from common.lab.report import RunInfo, metrics_markdown, run_info
from common.lab.scenario_diff import builtin_changes
from conftest import scenario


def test_the_changes_against_the_builtin_are_named_with_both_values():
    assert builtin_changes(scenario("paper-contact-sine").to_dict()) == []
    changed = builtin_changes(scenario("paper-contact-sine", "smc.lambda=50", "cdob.lag_compensation=true").to_dict())
    assert changed == ["cdob.lag_compensation = true (built-in: false)", "smc.lambda = 50 (built-in: 10)"]
    own = dict(scenario("paper-contact-sine").to_dict(), name="my-stage")
    assert builtin_changes(own) is None and builtin_changes(None) is None


def test_the_code_digest_follows_the_per_tick_sources(monkeypatch):
    import common.build_info as bi

    d = code_digest()
    assert len(d) == 12 and provenance() == {"build": bi.describe(), "code": d}
    real = bi.source_digests()
    monkeypatch.setattr(bi, "source_digests", lambda: {**real, "slave.smc": "0" * 64})  # the SMC edited
    assert code_digest() != d


def test_a_report_says_what_was_set_and_what_ran_it():
    s = scenario("paper-contact-sine", "plant.mass_kg=0.8")
    md = {"scenario": s.to_dict(), "summary": {"provenance": {"build": "compiled", "code": "abcdef012345"}}}
    info = run_info(md)
    text = metrics_markdown({}, info)
    assert "- set against the built-in paper-contact-sine: plant.mass_kg = 0.8 (built-in: 0.55)" in text, text
    assert "- code: compiled build, per-tick code abcdef012345" in text
    assert "parameters: the built-in" not in text
    plain = metrics_markdown({}, run_info({"scenario": scenario("paper-contact-sine").to_dict()}))
    assert "- parameters: the built-in paper-contact-sine as it is" in plain and "- code:" not in plain
    assert "- code:" not in metrics_markdown({}, RunInfo())


def test_a_scenario_printed_as_json_edited_runs_and_is_checked_alike(tmp_path):
    import json

    import pytest

    from common.params.schema import ScenarioError
    from common.scenarios import load_scenario

    d = scenario("paper-free-sine").to_dict()
    d["plant"]["mass_kg"] = 0.7
    (tmp_path / "mine.json").write_text(json.dumps(d))
    s = load_scenario(str(tmp_path / "mine.json"))
    assert s.plant.mass_kg == 0.7 and builtin_changes(s.to_dict()) == ["plant.mass_kg = 0.7 (built-in: 0.55)"]
    (tmp_path / "bad.json").write_text(json.dumps({"plant": {"mass": 1.0}}))
    with pytest.raises(ScenarioError, match="unknown key plant.mass"):
        load_scenario(str(tmp_path / "bad.json"))
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ScenarioError, match="not valid JSON"):
        load_scenario(str(tmp_path / "broken.json"))
