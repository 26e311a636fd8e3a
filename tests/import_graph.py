"""The project's import graph read from the sources (ast): every import of a project module, at module level or
inside a function, and the layers of common/lab/__init__.py.

An import ``from a.b import c`` is an edge to the module ``a.b.c`` if there is one, else to ``a.b``; a relative
import is resolved against its package. :func:`circles` gives the strongly connected components of more than
one module (Tarjan). ``python tests/import_graph.py [ROOT]`` prints the modules, lines and imports per layer.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

PACKAGES = ("common", "master", "slave", "netem", "drives", "benchmarks")
LAYERS = ("roof", "roles", "drives", "floor")  # top to bottom


@dataclass(frozen=True)
class Import:
    importer: str
    imported: str
    line: int
    in_function: bool


def layer(module: str) -> str:
    """The layer of a project module (the import-linter contracts of pyproject.toml say the same)."""
    top = module.split(".")[0]
    if top == "benchmarks" or module == "common.lab" or module.startswith("common.lab."):
        return "roof"
    if top in ("master", "slave", "netem"):
        return "roles"
    return "drives" if top == "drives" else "floor"


def modules(root: Path) -> dict[str, Path]:
    """Dotted name -> source file of every module of the project's packages under ``root``."""
    found = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    parts = name.split(".")
    while parts:
        if ".".join(parts) in known:
            return ".".join(parts)
        parts.pop()
    return None


def imports(root: Path) -> list[Import]:
    """Every import of a project module by a project module (not of itself), module and function level."""
    known = modules(root)
    out = []
    for name, path in known.items():
        tree = ast.parse(path.read_text(), str(path))
        in_function = {id(node) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                       for node in ast.walk(f) if isinstance(node, (ast.Import, ast.ImportFrom))}
        package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                wanted = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
                wanted = [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            targets = {_resolve(w, known) for w in wanted} - {None, name}
            out += [Import(name, t, node.lineno, id(node) in in_function) for t in sorted(targets)]
    return out


def circles(edges: list[Import]) -> list[list[str]]:
    """The import circles: strongly connected components of more than one module, each sorted."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        graph.setdefault(e.importer, set()).add(e.imported)
        graph.setdefault(e.imported, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]  # iterative Tarjan: no recursion limit
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def upward(edges: list[Import]) -> list[Import]:
    """Imports of a higher layer, and imports between master, slave and netem."""
    rank = {name: i for i, name in enumerate(reversed(LAYERS))}
    return [e for e in edges if rank[layer(e.imported)] > rank[layer(e.importer)]
            or (layer(e.importer) == layer(e.imported) == "roles"
                and e.importer.split(".")[0] != e.imported.split(".")[0])]


def summary(root: Path) -> str:
    """Per layer: its modules, their lines, and their imports of project modules (of which in functions)."""
    known = modules(root)
    edges = imports(root)
    rows = ["layer   modules   lines  imports  in functions  module list"]
    for name in LAYERS:
        mods = sorted(m for m in known if layer(m) == name)
        lines = sum(len(known[m].read_text().splitlines()) for m in mods)
        own = [e for e in edges if layer(e.importer) == name]
        rows.append(f"{name:7s} {len(mods):7d} {lines:7d} {len(own):8d} {sum(e.in_function for e in own):13d}  "
                    + " ".join(mods))
    rows.append(f"circles: {circles(edges)}; imports running up: {[(e.importer, e.imported) for e in upward(edges)]}")
    return "\n".join(rows)


if __name__ == "__main__":
    print(summary(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent))
