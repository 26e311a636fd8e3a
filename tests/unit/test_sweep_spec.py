"""Sweep files: the axes they expand to, and the refusals (naming the problem) before anything runs."""

import hashlib
import json
import subprocess
import sys
import textwrap

import pytest

from common.params import apply_overrides
from common.scenarios import load_scenario
from common.lab.sweep.expand import canonical, expand, grid, run_id
from common.lab.sweep.keep import parse_keep
from common.lab.sweep.load import load_sweep, spec_from_dict
from common.lab.sweep.spec import SweepError
from common.lab.sweep.studies import study_names


def spec(sweep, **top):
    return spec_from_dict({"scenario": "paper-contact-sine", **top, "sweep": sweep})


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_builtin_studies_load_and_expand():
    assert {"paper-delay-stiffness", "smc-gains"} <= set(study_names())
    pds = expand(load_sweep("paper-delay-stiffness"))
    assert len(pds.points) == 2 * 11 * 21
    delays = sorted({p.param("delay.forward.base_s") for p in pds.points})
    assert delays[0] == 0.0 and delays[-1] == 0.4 and len(delays) == 21 and 0.3 in delays
    stiff = sorted({p.param("environment.stiffness_n_per_m") for p in pds.points})
    assert stiff[0] == 1e3 and stiff[-1] == 1e5 and 1e4 in stiff
    for p in pds.points:  # the zip varies both directions together
        assert p.scenario.delay.forward.base_s == p.scenario.delay.backward.base_s == p.param("delay.forward.base_s")
        assert p.scenario.environment.stiffness_n_per_m == p.param("environment.stiffness_n_per_m")
    assert {p.scenario.smc.enabled for p in pds.points} == {True, False}
    gains = expand(load_sweep("smc-gains"))
    assert len(gains.points) == 7 * 9 and all(p.scenario.smc.enabled for p in gains.points)
    assert {p.scenario.smc.lambda_ for p in gains.points} == {1.0, 3.16227766017, 10.0, 31.6227766017, 100.0,
                                                             316.227766017, 1000.0}


def test_product_order_lists_ranges_and_types():
    s = spec({"smc.enabled": [True, False], "environment": {"stiffness_n_per_m": [1000, 2000]},
              "smc.mu": {"lin": [0.0, 0.002], "step": 0.001}})
    g = grid(s)
    assert len(g) == 12 and s.shape() == [2, 2, 3]
    assert g[0][0] == (("smc.enabled", True), ("environment.stiffness_n_per_m", 1000.0), ("smc.mu", 0.0))
    assert g[1][0][2] == ("smc.mu", 0.001) and g[3][0][1] == ("environment.stiffness_n_per_m", 2000.0)
    assert isinstance(g[0][0][1][1], float)  # an integer in TOML becomes the key's float


def test_zip_sample_and_repeat():
    s = spec({"zip": [{"delay.forward.base_s": [0.1, 0.2], "delay.backward.base_s": [0.3, 0.4]}],
              "sample": {"method": "lhs", "n": 5, "seed": 3, "smc.mu": {"lin": [0.0, 1.0]},
                         "smc.lambda": {"log": [1.0, 100.0]}},
              "repeat": {"count": 3, "first_seed": 10}})
    plan = expand(s)
    assert len(plan.points) == 2 * 5 * 3
    assert [(p.scenario.delay.forward.base_s, p.scenario.delay.backward.base_s) for p in plan.points[::15]] == \
        [(0.1, 0.3), (0.2, 0.4)]
    # repeats innermost: seed of key j at repeat i is first_seed + i * 2 + j
    assert [(p.repeat, p.scenario.delay.forward.seed, p.scenario.delay.backward.seed) for p in plan.points[:3]] == \
        [(0, 10, 11), (1, 12, 13), (2, 14, 15)]
    # Latin hypercube: one point in each of the n strata of each key, the same draw for the same seed
    mus = [p.scenario.smc.mu for p in plan.points[:15:3]]
    lams = [p.scenario.smc.lambda_ for p in plan.points[:15:3]]
    assert sorted(int(m * 5) for m in mus) == [0, 1, 2, 3, 4]
    assert sorted(int((__import__("math").log10(x) / 2) * 5) for x in lams) == [0, 1, 2, 3, 4]
    assert [p.run_id for p in expand(s).points] == [p.run_id for p in plan.points]
    other = spec({"sample": {"method": "random", "n": 5, "seed": 4, "smc.mu": {"lin": [0.0, 1.0]}}})
    assert len({p.scenario.smc.mu for p in expand(other).points}) == 5


def test_run_id_is_the_hash_of_the_resolved_scenario():
    plan = expand(spec({"smc.mu": [0.001, 0.002]}))
    p = plan.points[0]
    assert p.run_id == hashlib.sha256(canonical(p.scenario).encode()).hexdigest()[:16]
    # the same parameters reached another way have the same id; the name does not count
    same = apply_overrides(load_scenario("paper-contact-sine"), ["smc.mu=0.001"])
    assert run_id(same) == p.run_id
    assert run_id(apply_overrides(same, ["smc.mu=0.0011"])) != p.run_id
    assert "name" not in json.loads(canonical(p.scenario))
    # stable across processes (no hash randomisation, no object ids)
    code = ("from common.lab.sweep.expand import expand; from common.lab.sweep.load import spec_from_dict; "
            "print(expand(spec_from_dict({'scenario': 'paper-contact-sine', 'sweep': {'smc.mu': [0.001]}})).points[0].run_id)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == p.run_id, r.stderr


@pytest.mark.parametrize("sweep, top, message", [
    ({"environment.stifness_n_per_m": [1.0]}, {}, "unknown key environment.stifness_n_per_m (known in environment: "),
    ({"enviroment": {"stiffness_n_per_m": [1.0]}}, {}, "unknown key sweep.enviroment"),
    ({"smc.enabled": []}, {}, "sweep.smc.enabled: empty axis"),
    ({"smc.mu": {"lin": [0.0, 1.0], "num": 0}}, {}, "sweep.smc.mu.num: must be >= 2, got 0 (an empty axis)"),
    ({"smc.mu": {"lin": [0.0, 1.0], "nun": 3}}, {}, "unknown key sweep.smc.mu.nun"),
    ({"smc.mu": {"lin": [0.0, 1.0], "step": 0.3}}, {}, "does not divide"),
    ({"smc.mu": 0.1}, {}, "sweep.smc.mu: an axis needs a list of values or a range table"),
    ({"smc.mu": [0.1], "smc": {"mu": [0.2]}}, {}, "smc.mu is swept twice"),
    ({"smc.mu": [0.1]}, {"set": ["smc.mu=0.2"]}, "smc.mu: both set and swept"),
    ({"smc.mu": [0.1]}, {"set": ["smc.muu=0.2"]}, "unknown key smc.muu"),
    ({"smc.mu": [0.1]}, {"scenaro": "x"}, "unknown key scenaro (known in the sweep file: "),
    ({"zip": [{"smc.mu": [0.1, 0.2], "smc.alpha": [1.0]}]}, {}, "same number of values, got smc.mu: 2, smc.alpha: 1"),
    ({"sample": {"n": 0, "smc.mu": {"lin": [0, 1]}}}, {}, "sweep.sample.n: must be >= 1, got 0"),
    ({"sample": {"n": 3, "plant.substeps": {"lin": [1, 8]}}}, {}, "plant.substeps is not a real-valued key"),
    ({"repeat": {"count": 0}}, {}, "sweep.repeat.count: must be >= 1, got 0"),
    ({"repeat": {"count": 2, "seed_keys": ["smc.mu"]}}, {}, "smc.mu is not an integer key"),
    ({"delay": [0.1]}, {}, "delay is a table: sweep one of its keys"),
    ({}, {}, "sweep: no axes"),
    ({"environment.stiffness_n_per_m": [1000.0, -1.0]}, {},
     "sweep point 1 (environment.stiffness_n_per_m=-1.0): environment.stiffness_n_per_m: must be >= 0, got -1.0"),
    ({"smc.mu": [0.1, 0.1]}, {}, "sweep points 0 and 1 (smc.mu=0.1) are the same scenario"),
])
def test_refusals_name_the_problem(sweep, top, message):
    with pytest.raises(SweepError) as e:
        expand(spec(sweep, **top))
    assert message in str(e.value)


def test_cli_refuses_a_misspelled_key_or_an_empty_axis_before_any_run(tmp_path):
    typo = write(tmp_path, """
        scenario = "paper-contact-sine"
        [sweep]
        "smc.enabled" = [true, false]
        "environment.stifness_n_per_m" = [1e3, 1e4]
        """, "typo.toml")
    empty = write(tmp_path, """
        scenario = "paper-contact-sine"
        [sweep]
        "smc.enabled" = [true, false]
        "environment.stiffness_n_per_m" = []
        """, "empty.toml")
    for path, message in ((typo, "unknown key environment.stifness_n_per_m (known in environment: damping_n_s_per_m"),
                          (empty, "sweep.environment.stiffness_n_per_m: empty axis (no values)")):
        out = tmp_path / f"out-{path.stem}"
        r = subprocess.run([sys.executable, "-m", "common.lab.cli", "sweep", str(path), "--out", str(out)],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r
        assert message in r.stderr and str(path) in r.stderr, r.stderr
        assert "runs" not in r.stdout and not out.exists()  # nothing ran, nothing written


def test_dry_run_prints_the_count_and_an_estimate(tmp_path):
    p = write(tmp_path, """
        scenario = "paper-contact-sine"
        set = ["run.duration_s=2.0"]
        [sweep]
        "smc.enabled" = [true, false]
        "delay.forward.base_s" = { lin = [0.0, 0.2], num = 3 }
        """)
    r = subprocess.run([sys.executable, "-m", "common.lab.cli", "sweep", str(p), "--dry-run", "--jobs", "2"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "6 runs (2 x 3)" in r.stdout and "estimated" in r.stdout and "12000 ticks" in r.stdout, r.stdout


def test_relative_scenario_file_and_list(tmp_path):
    (tmp_path / "base.toml").write_text('[environment]\nenabled = true\nstiffness_n_per_m = 1234.0\n')
    p = write(tmp_path, 'scenario = "base.toml"\n[sweep]\n"smc.mu" = [0.001]\n')
    assert expand(load_sweep(p)).points[0].scenario.environment.stiffness_n_per_m == 1234.0
    r = subprocess.run([sys.executable, "-m", "common.lab.cli", "sweep", "--list"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "paper-delay-stiffness" in r.stdout and "462 runs" in r.stdout, r


def test_keep_series_selectors():
    plan = expand(spec({"smc.enabled": [True, False], "smc.mu": [0.001, 0.002]}))
    pts = plan.points
    assert [parse_keep(["2"]).wants(p.index, p.scenario) for p in pts] == [True, True, False, False]
    sel = parse_keep(["smc.enabled=false,smc.mu=0.002"])
    assert [sel.wants(p.index, p.scenario) for p in pts] == [False, False, False, True]
    assert all(parse_keep(["all"]).wants(p.index, p.scenario) for p in pts)
    assert not parse_keep([]).any
    with pytest.raises(SweepError, match="unknown key smc.muu"):
        parse_keep(["smc.muu=1"])
