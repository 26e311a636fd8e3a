"""Lockstep simulator speed against a baseline tree, in one run: the built-in scenarios, alternating.

``TELEOP_BASELINE_TREE=/path/to/old/checkout teleop bench sim_speed_ab`` (for instance a ``git archive`` of
main unpacked somewhere): in each round a fresh process of the baseline tree and one of this tree (same
interpreter, the tree as its working directory so that its packages are imported) simulate each built-in
scenario (scripted and bilateral) 3 times (10 s at 1 kHz) and report the best loop wall time
(``SimResult.wall_time_s``; a bilateral run's calibration, before the loop, is not in it);
rounds alternate so that the machine's load falls on both alike. Figures: best and median over the
rounds, per tree, and their ratio this / baseline.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

NAME = "sim_speed_ab"
DESCRIPTION = "lockstep simulator wall time, this tree against TELEOP_BASELINE_TREE, alternating rounds"

SCENARIOS = ("paper-contact-sine", "paper-contact-sine-variable", "paper-contact-triangle", "paper-free-sine",
             "bilateral-contact-sine", "bilateral-contact-sine-variable", "bilateral-stiff-wall",
             "bilateral-changing-wall")
_CODE = r'''
import json
from common.lab.lockstep import simulate
from common.params import apply_overrides
from common.scenarios import load_scenario
out = {}
for name in NAMES:
    s = apply_overrides(load_scenario(name), ["run.duration_s=10.0"])
    out[name] = min(simulate(s).wall_time_s for _ in range(3))
print(json.dumps(out))
'''


def _round(tree: Path) -> dict:
    code = _CODE.replace("NAMES", repr(SCENARIOS))
    r = subprocess.run([sys.executable, "-c", code], cwd=tree, capture_output=True, text=True, check=True,
                       env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    return json.loads(r.stdout)


def run(quick: bool = False) -> dict:
    base = os.environ.get("TELEOP_BASELINE_TREE")
    if not base:
        return {"skipped": "set TELEOP_BASELINE_TREE to a checkout of the baseline (e.g. a git archive of main)"}
    trees = {"baseline": Path(base), "this": Path(__file__).resolve().parents[1]}
    res: dict[str, list] = {t: [] for t in trees}
    for _ in range(3 if quick else 8):
        for t, d in trees.items():
            res[t].append(_round(d))
    out = {"baseline_tree": str(trees["baseline"]), "rounds": len(res["this"])}
    for name in SCENARIOS:
        b = [r[name] for r in res["baseline"]]
        m = [r[name] for r in res["this"]]
        out[name] = {"baseline_best_s": min(b), "this_best_s": min(m), "ratio_best": min(m) / min(b),
                     "baseline_median_s": statistics.median(b), "this_median_s": statistics.median(m),
                     "ratio_median": statistics.median(m) / statistics.median(b)}
    return out
