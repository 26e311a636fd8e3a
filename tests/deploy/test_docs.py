"""The documentation stays true to the code: a short README, reference docs without a dated lab notebook (no dated
figures or remarks about the machine they were taken on, in the docs or in the code's docstrings and comments),
links that resolve, every repository path a doc or a module docstring names present, no file outside the
repository cited, and docs/protocol.md generated from the code (keys, schema, telemetry columns), with the codec's
schema docstring checked against the fields the codec really accepts."""

from __future__ import annotations

import ast
import glob
import io
import re
import subprocess
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = sorted((ROOT / "docs").glob("*.md"))
README_LIMIT = 12_000
# Docs other work in progress writes and the README links already (none now).
PENDING: dict[str, str] = {}


def test_readme_is_short():
    n = len((ROOT / "README.md").read_text())
    assert n <= README_LIMIT, n


def test_no_file_outside_the_repository_is_cited():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    hits = []
    for f in files:
        p = ROOT / f
        if p.suffix not in (".py", ".md", ".toml", ".yml", ".txt", ".json5") or not p.is_file() or f == "tests/deploy/test_docs.py":
            continue
        text = p.read_text(errors="replace")
        for bad in ("shared/paper", "NOTES.md"):
            if bad in text:
                hits.append(f"{f}: {bad}")
    assert not hits, hits


# A doc says what the software does and how to use it; figures of a machine (timings, a load, a VM) are what
# `teleop bench NAME` prints on the machine at hand, and the history of a figure is in git. The simulator's
# figures are the same on every machine and may stand.
DATED = re.compile(r"\b20\d\d-\d\d-\d\d\b")
MACHINE = re.compile(r"this VM|the VM (?:here|this)|\d-vCPU|vCPU VM|load average \d|other agents|quiet machine \(",
                     re.IGNORECASE)
COMMIT = re.compile(r"`[0-9a-f]{7,40}`")
PRODUCT = ("master", "slave", "netem", "common", "drives", "benchmarks", "examples")


def _lab_notes(text: str) -> list[str]:
    return [m.group(0) for rx in (DATED, MACHINE, COMMIT) for m in rx.finditer(text)]


def test_user_docs_hold_no_dated_lab_notes():
    hits = [f"{md.name}: {n}" for md in [ROOT / "README.md", *DOCS] for n in _lab_notes(md.read_text())]
    assert not hits, hits


def _comments_and_docstrings(path: Path) -> str:
    src = path.read_text()
    parts = [tok.string for tok in tokenize.generate_tokens(io.StringIO(src).readline) if tok.type == tokenize.COMMENT]
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            parts.append(ast.get_docstring(node) or "")
    return "\n".join(parts)


def _product_sources() -> list[Path]:
    return [ROOT / "setup.py", *(p for top in PRODUCT for p in sorted((ROOT / top).rglob("*.py")))]


def test_code_comments_hold_no_dated_figures_or_machine_remarks():
    hits = [f"{p.relative_to(ROOT)}: {n}" for p in _product_sources()
            for n in _lab_notes(_comments_and_docstrings(p)) if not COMMIT.fullmatch(n)]
    assert not hits, hits


def test_a_dated_figure_is_found():
    assert _lab_notes("p99 0.3 ms (2026-12-15, this VM)") == ["2026-12-15", "this VM"]
    assert _lab_notes("on the 2-vCPU shared VM, code at `d724fd9`") == ["2-vCPU", "`d724fd9`"]
    assert not _lab_notes("the drive's 50 ms setpoint watchdog; 1 kHz; issue 12")


# Repository paths in prose: a top-level folder of the repository, then a file (with its extension), a folder (a
# trailing /), or a module and a name in it (common/playout.StallMask: common/playout.py). Without either it is
# prose ("master/slave") or a key expression (teleop/<id>/netem/status), not a path.
TOPS = ("master", "slave", "netem", "common", "drives", "benchmarks", "tests", "examples", "docs", ".ci")
PATH = re.compile(r"(?<![\w./<>-])((?:%s)/(?:[\w*.\-/]*[\w*/])?)" % "|".join(re.escape(t) for t in TOPS))
TOP_FILES = re.compile(r"(?<![\w./-])(docker-compose[\w.-]*\.ya?ml|Dockerfile|setup\.py|pyproject\.toml)(?![\w-])")
EXTENSIONS = (".py", ".md", ".toml", ".yml", ".yaml", ".sh", ".json", ".json5", ".txt", ".csv", ".parquet", ".c",
              ".png", ".mplstyle", ".html", ".js", ".css")
# Named on purpose though not in a checkout: where it is.
NOT_IN_THE_REPOSITORY = {"netem/normal.c": "iproute2's source (netem's distribution tables)",
                         "common/_compiled_sources.json": "written by the compiled build (setup.py)"}


def named_paths(text: str) -> set[str]:
    out = set()
    for m in PATH.finditer(text):
        p = m.group(1).split("::")[0].rstrip(".")
        last = p.rsplit("/", 1)[-1]
        if p.endswith("/") or last.endswith(EXTENSIONS):
            out.add(p)
        elif "." in last:  # a module and a name in it
            out.add(p.split(".")[0] + ".py")
    return out | {m.group(1).rstrip(".") for m in TOP_FILES.finditer(text)}


def _exists(p: str) -> bool:
    return bool(glob.glob(str(ROOT / p))) if any(c in p for c in "*?[") else (ROOT / p).exists()


def test_every_path_a_doc_names_exists():
    missing = [f"{md.name}: {p}" for md in [ROOT / "README.md", *DOCS] for p in sorted(named_paths(md.read_text()))
               if p not in NOT_IN_THE_REPOSITORY and not _exists(p)]
    assert not missing, missing


def test_every_path_a_module_docstring_names_exists():
    missing = []
    for path in [*_product_sources(), *sorted((ROOT / "tests").glob("*.py"))]:
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        missing += [f"{path.relative_to(ROOT)}: {p}" for p in sorted(named_paths(doc))
                    if p not in NOT_IN_THE_REPOSITORY and not _exists(p)]
    assert not missing, missing


def test_the_module_map_names_files_that_exist():
    """design.md's "Where things are" names a folder's files by their bare names (`cdob.py`) in its row."""
    text = (ROOT / "docs" / "design.md").read_text()
    missing = []
    for row in re.findall(r"^\| `(\w+)/` \|(.*)$", text, re.MULTILINE):
        folder, rest = row
        for name in re.findall(r"`([\w*]+\.py)`", rest):
            if not glob.glob(str(ROOT / folder / name)) and not glob.glob(str(ROOT / folder / "**" / name), recursive=True):
                missing.append(f"{folder}/{name}")
    assert not missing, missing


def test_a_missing_path_is_found():
    assert named_paths("see `master/device_drive.py` and common/playout.StallMask, master/slave, "
                       "teleop/<id>/netem/status, tests/test_x.py::test_y, examples/, docker-compose.rt.yml, the Dockerfile.") == {
        "master/device_drive.py", "common/playout.py", "tests/test_x.py", "examples/", "docker-compose.rt.yml",
        "Dockerfile"}
    assert not _exists("master/device_drive.py") and _exists("common/params/*.py")


def _links(md: Path) -> list[str]:
    return [m for m in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", md.read_text()) if "://" not in m]


def test_links_resolve():
    broken = []
    for md in [ROOT / "README.md", *DOCS]:
        for link in _links(md):
            target = (md.parent / link).resolve()
            rel = target.relative_to(ROOT).as_posix() if target.is_relative_to(ROOT) else str(target)
            if not target.exists() and rel not in PENDING:
                broken.append(f"{md.name}: {link}")
    assert not broken, broken


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_anchors_resolve():
    broken = []
    for md in [ROOT / "README.md", *DOCS]:
        for link, anchor in re.findall(r"\]\(([^)#\s]*)#([^)\s]+)\)", md.read_text()):
            target = (md.parent / link) if link else md
            if "://" in link or not target.is_file():
                continue
            slugs = {_slug(h) for h in re.findall(r"^#+ (.+)$", target.read_text(), re.MULTILINE)}
            if anchor not in slugs:
                broken.append(f"{md.name}: {link}#{anchor}")
    assert not broken, broken
    assert _slug("Measuring and judging runs") == "measuring-and-judging-runs"
    assert _slug("Defaults under every session (`common/transport/config.py`)") == \
        "defaults-under-every-session-commontransportconfigpy"


def test_protocol_doc_is_generated_from_the_code():
    from common.lab.protocol_doc import render

    assert (ROOT / "docs" / "protocol.md").read_text() == render(), \
        "docs/protocol.md is stale: python -m common.lab.protocol_doc > docs/protocol.md"


def test_every_key_expression_is_documented():
    from common.lab.protocol_doc import KEY_ROLES, keys_members

    assert keys_members() == set(KEY_ROLES)


def _documented_fields(block: str) -> set[str]:
    names = set()
    for line in block.splitlines():
        m = re.match(r"^\s{6}(\w+\s*(?:=\s*\"[^\"]*\"\s*)?,[^\n]*?)(?:\s{2,}.*)?$", line)  # v, k = "state", n, ts
        if m:
            names |= {p.split("=")[0].strip() for p in m.group(1).split(",")}
            continue
        m = re.match(r"^\s{6}(\w+)\s+(?:int|float|str|map|bool)\b", line)
        if m:
            names.add(m.group(1))
    return names


@pytest.mark.parametrize("kind, attr", [("command", "_CMD_KEYS"), ("state", "_STATE_F_KEYS"), ("model", "_MODEL_KEYS"),
                                        ("engage / release / arm", "_LATCH_KEYS"), ("telemetry", "_TEL_KEYS")])
def test_schema_docstring_matches_the_codec(kind, attr):
    import common.codec as codec
    from common.build_info import source_docstring

    doc = source_docstring("common.codec")  # the compiled module keeps no docstring
    blocks = re.split(r"\n    (?=\S)", doc[doc.index("Schema version"):])
    (block,) = [b for b in blocks if b.startswith(kind)]
    assert _documented_fields(block) == set(getattr(codec, attr)), kind
