"""Package metadata: the version, LICENSE, CHANGELOG.md, CITATION.cff, the command line's help,
that the project's files cite its own design page (docs/design.md), not an outside brief,
and that results/ keeps within its budget."""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import ropedyn
from ropedyn.cli import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[1]

# The word an outside brief's section references used; project files point at docs/design.md.
BRIEF_WORD = "SP" + "EC"
BRIEF_REFERENCE = re.compile(rb"\b" + BRIEF_WORD.encode() + rb"\b")


def test_version_flag_prints_the_package_version() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "ropedyn", "--version"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"ropedyn {ropedyn.__version__}\n"
    assert ropedyn.__version__ == "0.1.0"


def test_pyproject_names_the_same_version_and_the_license() -> None:
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert re.search(r'^version = "([^"]+)"$', text, re.M).group(1) == ropedyn.__version__
    assert re.search(r'^license = "MIT"$', text, re.M)
    assert re.search(r'^license-files = \[.*"LICENSE".*\]$', text, re.M)


def test_license_is_mit() -> None:
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License")
    assert "Copyright (c) 2026 the ropedyn authors" in text


def test_changelog_has_unreleased_and_the_current_version() -> None:
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert "## [Unreleased]" in text
    assert re.search(rf"^## \[{re.escape(ropedyn.__version__)}\] - \d{{4}}-\d\d-\d\d$", text, re.M)


def test_citation_file_names_the_version_and_the_paper() -> None:
    text = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    try:
        import yaml
    except ImportError:  # no YAML parser: check the keys as text
        assert re.search(r"^cff-version: 1\.2\.0$", text, re.M)
        version = re.search(r"^version: \"?([^\"\s]+)\"?$", text, re.M).group(1)
        assert version == ropedyn.__version__
        assert re.search(r"^title: ", text, re.M) and re.search(r"^authors:", text, re.M)
        assert re.search(r"^references:", text, re.M)
        assert "Locally Linear Latent Dynamics" in text
        return
    cff = yaml.safe_load(text)
    assert cff["cff-version"] == "1.2.0"
    assert str(cff["version"]) == ropedyn.__version__
    assert cff["license"] == "MIT"
    assert cff["title"] and cff["authors"] and cff["message"]
    (paper,) = cff["references"]
    assert paper["title"] == (
        "Deformable Linear Object Prediction Using Locally Linear Latent Dynamics"
    )
    assert [a["family-names"] for a in paper["authors"]] == [
        "Zhang",
        "Schmeckpeper",
        "Chaudhari",
        "Daniilidis",
    ]
    assert paper["year"] == 2021


def tracked_files() -> list[str]:
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    done = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, timeout=60)
    if done.returncode != 0:
        pytest.skip("not a git checkout")
    return [p for p in done.stdout.decode("utf-8").split("\0") if p]


def test_no_tracked_file_cites_an_outside_brief() -> None:
    found = []
    for path in tracked_files():
        file = ROOT / path
        if not file.is_file():  # deleted in the working tree, not yet committed
            continue
        data = file.read_bytes()
        if b"\0" in data[:8192]:  # binary: weights, figures, data
            continue
        for number, line in enumerate(data.splitlines(), 1):
            if BRIEF_REFERENCE.search(line):
                found.append(f"{path}:{number}: {line.decode('utf-8', 'replace').strip()}")
    assert not found, "cite docs/design.md instead:\n" + "\n".join(found)


def subcommand_help(name: str) -> str:
    parser = build_parser(name)
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices[name].format_help()


def test_plan_help_shows_defaults() -> None:
    text = " ".join(subcommand_help("plan").split())  # unwrapped
    assert "CEM samples N (default: 100)" in text
    assert "CEM elites K (default: 50)" in text
    assert "planning cost (docs/planning.md) (default: latent)" in text
    assert "in m (default: 0.02)" in text


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_command_help_shows_defaults_cleanly(name: str) -> None:
    text = " ".join(subcommand_help(name).split())
    for ugly in ("(default: None)", "(default: False)", "(default: True)", "(default: [])"):
        assert ugly not in text
    # an option whose help already names its default gets no second one
    assert not re.search(r"default[^()]*\) \(default: ", text)


def test_top_level_help_is_written_for_users() -> None:
    text = " ".join(build_parser().format_help().split())
    assert "ropedyn.commands" not in text
    assert "Learn how a rope moves from 50 x 50 binary masks" in text
    assert "ropedyn COMMAND --help" in text


def test_ci_runs_the_readme_command_and_the_suite_benchmark_times_it() -> None:
    """.ci/run is the README's first command, line for line, and benchmarks/suite.py splits
    that same command into its set-up and its tests (so the recorded times are of it)."""
    import importlib.util

    readme = (ROOT / "README.md").read_text()
    command = readme.split("```bash\n", 1)[1].split("# 2.", 1)[0].split("\n", 1)[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert command.strip() and command in ci
    spec = importlib.util.spec_from_file_location("suite", ROOT / "benchmarks" / "suite.py")
    suite = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        spec.loader.exec_module(suite)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    setup, tests = suite.readme_command()
    assert tests == "PYTHONDONTWRITEBYTECODE= .venv/bin/python -m pytest -q"
    assert setup.startswith("python3 -m venv .venv && ") and "pip install" in setup
    assert " ".join(f"{setup} && {tests}".split()) == " ".join(command.replace("\\\n", " ").split())


RESULTS_BUDGET = 5 * 2**20
"""results/ keeps what the docs cite (docs/studies/index.md says what was removed and why):
at most a quarter of the 20 MiB it once held."""


def test_results_keep_within_their_budget() -> None:
    """The tracked files under results/ (a checkout may hold untracked run outputs there)."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "results"], cwd=ROOT, capture_output=True, text=True
    )
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    files = [ROOT / name for name in listed.stdout.split("\0") if name]
    total = sum(f.stat().st_size for f in files if f.is_file())
    assert files and total <= RESULTS_BUDGET, f"results/ holds {total / 2**20:.2f} MiB"
