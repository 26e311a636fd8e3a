"""The compiled build (setup.py, mypyc) against the pure-Python source: the same series to the bit, and a
stale build never run (common/build_info.py).

``TELEOP_REQUIRE_COMPILED=1`` (CI) makes a pure-Python install fail here instead of skipping the
comparison: CI must measure and test what users get from ``pip install``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from common import build_info

ROOT = Path(__file__).resolve().parents[2]
# Every built-in scenario, shortened, and one through the fault schedule (stalls, outage, e-stop, arm, burst loss,
# a new master): the paths a compiled module could take differently.
DIGEST_SCRIPT = r"""
import hashlib, json, sys
import numpy as np
from common import build_info
from common.lab.lockstep import simulate
from common.params import apply_overrides
from common.scenarios import builtin_names, load_scenario

FAULTS = ('faults.events=[{kind="master_stall", start_s=0.5, duration_s=0.05}, {kind="slave_stall", start_s=0.8, '
          'duration_s=0.06}, {kind="link_outage", start_s=1.0, duration_s=0.1, direction="both"}, {kind="estop", '
          'start_s=1.2, duration_s=0.2, station="viz"}, {kind="arm", start_s=1.5, station="master"}, '
          '{kind="master_crash", start_s=1.7, duration_s=0.1}, {kind="burst_loss", start_s=1.8, duration_s=0.3, '
          'direction="backward", loss=0.3, seed=5}]')

def digest(series):
    h = hashlib.sha256()
    for name in sorted(series):
        a = np.ascontiguousarray(series[name], dtype="<f8")
        h.update(name.encode() + b"\0" + np.where(np.isnan(a), np.nan, a).tobytes())
    return h.hexdigest()

out = {"build": build_info.build()}
for name in builtin_names():
    out[name] = digest(simulate(apply_overrides(load_scenario(name), ["run.duration_s=5.0"])).series)
out["faults"] = digest(simulate(apply_overrides(load_scenario("paper-contact-sine-variable"),
                                                ["run.duration_s=5.0", FAULTS])).series)
print(json.dumps(out))
"""


def _run(code: str, env_extra: dict[str, str], cwd: Path, pythonpath: Path | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != build_info.PURE_ENV}
    env.update(env_extra)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run([sys.executable, "-W", "always::RuntimeWarning", "-c", code], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=600)


def _compiled_or_skip() -> None:
    if build_info.build() != "compiled":
        msg = f"the installed build is {build_info.describe()}, not compiled"
        if os.environ.get("TELEOP_REQUIRE_COMPILED") == "1":
            pytest.fail(msg + " (TELEOP_REQUIRE_COMPILED=1): pip install -e . with a C compiler")
        pytest.skip(msg)


def _in_both_builds(script: str, cwd: Path) -> tuple[dict, dict]:
    """The JSON ``script`` prints, run in the compiled build and in the pure one (its "build" checked, then left out)."""
    _compiled_or_skip()
    compiled = _run(script, {}, cwd)
    pure = _run(script, {build_info.PURE_ENV: "1"}, cwd)
    assert compiled.returncode == 0, compiled.stderr
    assert pure.returncode == 0, pure.stderr
    a, b = json.loads(compiled.stdout), json.loads(pure.stdout)
    assert a.pop("build") == "compiled" and b.pop("build") == "pure"
    return a, b


def test_compiled_and_pure_python_give_bit_identical_series(tmp_path):
    a, b = _in_both_builds(DIGEST_SCRIPT, tmp_path)
    assert len(a) >= 7, a  # every built-in and the fault run: not a void comparison
    assert a == b


# The decoder of what the network brings (untrusted): the same verdict on every message in both builds, for
# messages of this encoder's layouts with bytes flipped, general msgpack maps of every kind (command, state, model,
# operator sample, telemetry batch, latch) with wrong types and ranges in every field, and random bytes (a compiled module checks its annotated types: a refusal must stay a refusal, with the
# same reason, never an exception).
FUZZ_SCRIPT = r"""
import hashlib, json, random
import msgpack
from common import build_info
from common.codec import Decoder, Limits, encode_command, encode_state
from common.messages import Command, SlaveState

rng = random.Random(7)
dec = Decoder(Limits(current_a=5.0))
odd = [0, 1, -1, 2**53, 2**63 - 1, -2**63, 2**64 - 1, 1.5, float("nan"), float("inf"), -0.0, 1e300, True, False,
       None, "x", b"b", [1], {"a": 1}, 3]
kinds = {"cmd": ["n", "e", "tick", "t", "ts", "i", "xn", "vn", "xr", "vr"],
         "state": ["n", "e", "tick", "t", "ts", "cseq", "x", "xd", "mode", "latch", "f"],
         "model": ["n", "e", "ts", "tick", "kw", "cw", "xw", "sk", "sc", "sx", "sr", "ns", "cv"],
         "op": ["n", "e", "tb", "x"], "tel": ["role", "n", "row0", "rows", "cols"],
         "engage": [], "release": [], "arm": []}
cols = [{"x": bytes(16)}, {"x": b"12"}, {1: b""}, "s", {"y": 3}, {"x": bytes(8), "y": bytes(8)}]
layouts = [encode_command(3, Command(4, 0.004, 1.0, 0.1, 0.2, 0.3, 0.4), 12.5, 99),
           encode_state(3, SlaveState(4, 0.004, 2, 0.1, 0.2, 7.0), 12.5, 99, 1, 2)]
h = hashlib.sha256()
for i in range(20000):
    r, kind = rng.random(), rng.choice(list(kinds))
    if r < 0.3:
        b = bytearray(rng.choice(layouts))
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        data = bytes(b)
    elif r < 0.4:
        data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 200)))
    else:
        m = {"v": 2 if rng.random() < 0.9 else rng.choice(odd), "k": kind if rng.random() < 0.9 else "x"}
        for key in kinds[kind]:
            if rng.random() < 0.97:
                m[key] = rng.choice([rng.randint(-5, 100), rng.uniform(-3, 3), rng.choice(odd), rng.choice(cols),
                                     rng.choice(("master", "slave"))])
        data = msgpack.packb(m)
    for decode in (dec.command, dec.state, dec.model, dec.latch, dec.operator, dec.telemetry):
        h.update(repr(decode(data)).encode())
print(json.dumps({"build": build_info.build(), "digest": h.hexdigest(), **dec.counts()}))
"""


def test_compiled_and_pure_python_decoders_give_the_same_verdicts(tmp_path):
    a, b = _in_both_builds(FUZZ_SCRIPT, tmp_path)
    assert a["accepted"] > 100 and a["dropped"]["out_of_range"] > 100 and a["dropped"]["bad_type"] > 100, a
    assert a == b


def test_the_build_reports_itself():
    b = build_info.build()
    assert b in ("compiled", "pure")  # never "mixed": the guard loads all from source or none
    cli = subprocess.run([sys.executable, "-m", "common.lab.cli", "--version"], capture_output=True, text=True,
                         timeout=60)
    assert cli.returncode == 0, cli.stderr
    assert b in cli.stdout, cli.stdout


def _copy_tree(dst: Path) -> None:
    """The packages with their built extensions, the shared library and the record, as installed."""
    for pkg in build_info.PACKAGES:
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    for lib in ROOT.glob(build_info.SHARED_LIBRARY + "*"):
        shutil.copy2(lib, dst / lib.name)


PROBE = ("import warnings, json; import common.lab.lockstep as l, slave.node as n; from common import build_info; "
         "print(json.dumps({'lockstep': l.__file__, 'node': n.__file__, 'build': build_info.describe()}))")


def test_a_source_edited_after_the_build_runs_from_source_never_stale(tmp_path):
    _compiled_or_skip()
    _copy_tree(tmp_path)
    fresh = _run(PROBE, {}, tmp_path, tmp_path)
    assert fresh.returncode == 0, fresh.stderr
    got = json.loads(fresh.stdout)
    assert got["build"] == "compiled" and got["node"].endswith(".so"), got
    assert "stale" not in fresh.stderr
    # A researcher edits the control law: every compiled module now loads from source, with a warning.
    node = tmp_path / "slave" / "node.py"
    node.write_text(node.read_text() + "\n# edited after the build\n")
    stale = _run(PROBE, {}, tmp_path, tmp_path)
    assert stale.returncode == 0, stale.stderr
    got = json.loads(stale.stdout)
    assert got["node"] == str(node) and got["lockstep"].endswith("lockstep.py"), got
    assert got["build"].startswith("pure (stale compiled build (slave.node changed since))"), got
    assert "RuntimeWarning" in stale.stderr and "pip install -e ." in stale.stderr, stale.stderr


def test_an_extension_the_build_does_not_list_makes_it_stale(tmp_path):
    """An extension of a module outside the list (another commit's build, after a checkout) is never run."""
    _compiled_or_skip()
    _copy_tree(tmp_path)
    shim = next((tmp_path / "slave").glob("node.*.so"))
    shutil.copy2(shim, tmp_path / "common" / "lab" / shim.name.replace("node", "verdict", 1))
    r = _run(PROBE + "; import common.lab.verdict as v; print(v.__file__)", {}, tmp_path, tmp_path)
    assert r.returncode == 0, r.stderr
    first, verdict = r.stdout.splitlines()
    got = json.loads(first)
    assert got["build"].startswith("pure (stale compiled build (common.lab.verdict"), got
    assert got["node"].endswith("node.py") and verdict.endswith("verdict.py"), (got, verdict)


def test_a_missing_record_counts_as_stale(tmp_path):
    _compiled_or_skip()
    _copy_tree(tmp_path)
    (tmp_path / "common" / build_info.RECORD.name).unlink()
    r = _run(PROBE, {}, tmp_path, tmp_path)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["node"].endswith("node.py") and got["build"].startswith("pure (stale"), got


def test_pure_python_on_request(tmp_path):
    r = _run(PROBE, {build_info.PURE_ENV: "1"}, tmp_path)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["node"].endswith("node.py") and got["lockstep"].endswith("lockstep.py"), got
    assert "stale" not in r.stderr


def test_the_record_lists_every_compiled_module():
    if not build_info.RECORD.exists():
        _compiled_or_skip()
    recorded = json.loads(build_info.RECORD.read_text())
    assert set(recorded) == set(build_info.COMPILED_MODULES)
    setup = (ROOT / "setup.py").read_text()
    assert "COMPILED_MODULES" in setup  # setup.py compiles exactly build_info's list
