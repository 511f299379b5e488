"""The documentation site builds strictly, and the Python examples of docs/*.md run.

A ```python block of docs/*.md runs as written; one that cannot run alone starts with the line
`# not run: <why>` (docs/architecture.md, "Documentation"). docs/studies/ and docs/results/
hold records of runs, not examples, and are only built.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
NOT_RUN = "# not run:"
PRELUDE = "import torch; torch.set_num_threads(1)\n"

# an opening fence (possibly indented, as in a list item), its info string, and the body up to
# the closing fence of the same indentation and length or more
_FENCE = re.compile(
    r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})[ \t]*(?P<info>[^\n`]*)\n"
    r"(?P<body>.*?)"
    r"^(?P=indent)(?P=fence)[`~]*[ \t]*$",
    re.MULTILINE | re.DOTALL,
)


def python_blocks() -> list[tuple[str, str]]:
    """(id 'page.md:line', code) of every python block of docs/*.md, marked ones included."""
    blocks = []
    for page in sorted(DOCS.glob("*.md")):
        text = page.read_text()
        for m in _FENCE.finditer(text):
            info = m["info"].strip().split()
            if not info or info[0].lstrip(".{").lower() not in ("python", "py"):
                continue
            line = text.count("\n", 0, m.start()) + 1
            blocks.append((f"{page.name}:{line}", textwrap.dedent(m["body"])))
    return blocks


def is_marked_not_run(code: str) -> bool:
    first = next((line.strip() for line in code.splitlines() if line.strip()), "")
    return first.startswith(NOT_RUN)


BLOCKS = python_blocks()
RUNNABLE = [(name, code) for name, code in BLOCKS if not is_marked_not_run(code)]


def test_the_examples_are_found():
    assert RUNNABLE, "no runnable ```python block found in docs/*.md: is the parser broken?"
    for name, code in BLOCKS:
        if is_marked_not_run(code):
            first = next(line for line in code.splitlines() if line.strip()).strip()
            assert first[len(NOT_RUN) :].strip(), f"{name}: '# not run:' without a reason"


@pytest.mark.slow
@pytest.mark.parametrize("name, code", RUNNABLE, ids=[name for name, _ in RUNNABLE])
def test_python_example_runs(name, code, tmp_path):
    script = tmp_path / "example.py"
    script.write_text(PRELUDE + code)
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(script)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, (
        f"the ```python block at docs/{name} exits {proc.returncode} (mark it '{NOT_RUN} <why>' "
        f"as its first line if it cannot run alone):\n{proc.stdout}\n{proc.stderr}"
    )


def test_every_page_is_in_the_nav():
    yaml = pytest.importorskip("yaml")
    nav = yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"]

    def pages(entries):
        for entry in entries:
            value = next(iter(entry.values())) if isinstance(entry, dict) else entry
            if isinstance(value, list):
                yield from pages(value)
            else:
                yield value

    listed = set(pages(nav))
    missing = sorted(p.name for p in DOCS.glob("*.md") if p.name not in listed)
    assert not missing, f"docs pages missing from mkdocs.yml's nav: {missing}"
    assert "studies/index.md" in listed


@pytest.mark.slow
def test_site_builds_strictly(tmp_path):
    if not all(importlib.util.find_spec(name) for name in ("mkdocs", "mkdocstrings")):
        pytest.skip("mkdocs and mkdocstrings are not installed: pip install -e '.[dev]'")
    site = tmp_path / "site"
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    api = (site / "api" / "index.html").read_text()
    for name in ("RopePlanner", "CEMConfig", "load_run", "RopeEnv", "build_model"):
        assert name in api, f"{name} is not rendered in the API reference"
