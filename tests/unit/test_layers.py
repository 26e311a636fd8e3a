"""The floor and the roof (common/lab/__init__.py): ``lint-imports`` keeps the contracts of pyproject.toml, a wrong
import or an import circle breaks them with a message naming it, and the product code has no import circle and no
import running up a layer (tests/import_graph.py: every import, at module level and inside functions, read with
ast)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from import_graph import PACKAGES, circles, imports, layer, modules, upward

ROOT = Path(__file__).resolve().parents[2]
LINT = shutil.which("lint-imports") or str(Path(sys.executable).parent / "lint-imports")
CONTRACTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]


def _lint(root: Path) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(root), "PATH": str(Path(sys.executable).parent), "LANG": "C.UTF-8"}
    return subprocess.run([LINT, "--no-cache", "--no-logo"], cwd=root, env=env, capture_output=True, text=True,
                          timeout=300)


def _copy(tmp_path: Path) -> Path:
    """The project's packages and pyproject.toml under tmp_path (sources only)."""
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.c"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def _append(path: Path, line: str) -> None:
    path.write_text(path.read_text() + f"\n{line}\n")


def test_lint_imports_keeps_the_layer_contracts():
    assert {c["type"] for c in CONTRACTS} == {"layers", "forbidden", "acyclic_siblings"}
    r = _lint(ROOT)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert f"Contracts: {len(CONTRACTS)} kept, 0 broken." in out, out
    for c in CONTRACTS:
        assert f"{c['name']} KEPT" in " ".join(out.split()), out


@pytest.mark.parametrize("module, line, named", [
    ("common/codec.py", "import master.station", ("common.codec -> master.station",)),  # the floor into a role
    ("common/velocity.py", "from common.lab import runs", ("common.velocity -> common.lab.runs",)),  # into the roof
    ("slave/node.py", "import common.lab.lockstep", ("slave.node -> common.lab.lockstep",)),  # a role into the roof
    ("master/cdob.py", "import slave.dob", ("master.cdob -> slave.dob",)),  # one role into another
    ("drives/plant.py", "import slave.node", ("drives.plant -> slave.node",)),  # drives under the roles
    # a circle inside the floor, through a function-level import: no layer is crossed, the acyclic contract names it
    ("common/messages.py", "def _late():\n    from common import codec  # noqa", ("No cycles are allowed in common.",
                                                                                "- .messages -> .codec")),
    # a circle between two sub-packages of the roof
    ("common/lab/sweep/spec.py", "import common.lab.commands.sweep", ("No cycles are allowed in common.lab.",)),
])
def test_a_wrong_import_breaks_the_contracts_with_a_message_naming_it(tmp_path, module, line, named):
    root = _copy(tmp_path)  # the tree as it is keeps them (the test above); one wrong import added
    _append(root / module, line)
    r = _lint(root)
    out = r.stdout + r.stderr
    assert r.returncode != 0, out
    assert "BROKEN" in out, out
    for text in named:
        assert text in out, out


def test_the_product_code_has_no_import_circle_and_no_import_running_up():
    found = imports(ROOT)
    # not a void scan: it sees the module-level and the function-level imports it is meant to judge
    assert len(found) > 300 and sum(e.in_function for e in found) > 50
    assert any(e.importer == "master.station" and e.imported == "master.haptic" and e.in_function for e in found)
    assert any(e.importer == "common.lab.lockstep" and e.imported == "master.station" and not e.in_function
               for e in found)
    assert circles(found) == []
    assert [(e.importer, e.imported, e.line) for e in upward(found)] == []


def test_the_scan_finds_a_circle_through_a_function_level_import(tmp_path):
    root = _copy(tmp_path)
    assert circles(imports(root)) == []
    _append(root / "common" / "messages.py", "def _late():\n    from common import codec  # noqa\n")
    got = circles(imports(root))
    assert any({"common.messages", "common.codec"} <= set(c) for c in got), got


def test_every_module_is_in_a_layer_and_each_layer_has_its_parts():
    names = modules(ROOT)
    by_layer = {}
    for m in names:
        by_layer.setdefault(layer(m), set()).add(m)
    assert {"common.lab.lockstep", "common.lab.cli", "common.lab.runs", "benchmarks.runner"} <= by_layer["roof"]
    assert {"master.station", "slave.station", "netem.relay"} <= by_layer["roles"]
    assert {"common.params", "common.codec", "common.playout", "common.stream_gate", "common.force_estimate",
            "common.rtloop", "common.transport.endpoint"} <= by_layer["floor"]
    assert "drives.interface" in by_layer["drives"]


def test_the_process_harness_is_apart_from_the_demo_command():
    """``teleop demo`` is a command of the CLI; the processes it starts are started by the roof's harness
    (common/lab/harness), which the tests, the benchmarks and ``teleop console`` use without the command."""
    import ast

    found = imports(ROOT)
    harness = [e for e in found if e.importer.startswith("common.lab.harness.")]
    assert {e.imported for e in harness} >= {"common.lab.harness.processes"}, harness  # not a void scan
    assert [e for e in harness if e.imported.startswith("common.lab.commands")] == []
    users = {e.importer for e in found if e.imported.startswith("common.lab.harness.")}
    assert {"common.lab.commands.demo", "common.lab.commands.console", "benchmarks.soak"} <= users, users
    assert [e.importer for e in found if e.imported == "common.lab.commands.demo"] == []  # only the CLI's table
    command = ast.parse((ROOT / "common" / "lab" / "commands" / "demo.py").read_text())
    assert {f.name for f in command.body if isinstance(f, ast.FunctionDef)} <= {"configure", "run", "_run",
                                                                                "exit_code", "finish"}
    cli_names = {"finish", "exit_code"}
    for path in sorted((ROOT / "tests").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "common.lab.commands.demo":
                names = {a.name for a in node.names}
                assert names <= cli_names, f"{path.relative_to(ROOT)}:{node.lineno} takes {names - cli_names} " \
                                           f"from the demo command, not from common.lab.harness"


def test_no_module_takes_a_private_name_from_another_package():
    """A name with a leading underscore is its package's own: a module of another package (the roof's sweep of
    the floor's schema, a drive of the messages, the relay of its scheduler) imports only public names."""
    import ast

    names = modules(ROOT)
    taken = []
    for name, path in names.items():
        package = name.rsplit(".", 1)[0] if path.name != "__init__.py" else name
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module in names and not node.level:
                home = node.module.rsplit(".", 1)[0] if names[node.module].name != "__init__.py" else node.module
                taken += [(name, node.module, a.name) for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__") and home != package]
    assert taken == []
    # the scan sees a package's own private imports (the schema's helpers within common.params)
    assert any(n.module == "common.params.schema" and any(a.name == "_f" for a in n.names)
               for n in ast.walk(ast.parse((ROOT / "common" / "params" / "link.py").read_text()))
               if isinstance(n, ast.ImportFrom))
