"""The command layer is thin and one-way: library code never imports the CLI or a command."""

import ast
from pathlib import Path

import ropedyn

SRC = Path(ropedyn.__file__).parent


def imported_modules(path: Path, root: Path = SRC.parent) -> set[str]:
    """Every module an `import` or `from ... import` in `path` names (relative ones resolved
    against the package of `path` under `root`)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = ".".join(path.relative_to(root).with_suffix("").parts[:-1])
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against this file's package
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def library_files() -> list[Path]:
    commands = SRC / "commands"
    return [
        p
        for p in sorted(SRC.rglob("*.py"))
        if commands not in p.parents and p != SRC / "cli.py" and p != SRC / "__main__.py"
    ]


def test_library_code_imports_no_command_and_not_the_cli() -> None:
    files = library_files()
    assert len(files) > 20  # the scan sees the package
    bad = {}
    for path in files:
        names = imported_modules(path)
        hits = sorted(
            n
            for n in names
            if n in ("ropedyn.cli", "ropedyn.commands")
            or n.startswith(("ropedyn.cli.", "ropedyn.commands."))
        )
        text = path.read_text()
        if "importlib" in text and ("ropedyn.commands" in text or "ropedyn.cli" in text):
            hits.append("importlib of a command or the CLI")
        if hits:
            bad[str(path.relative_to(SRC))] = hits
    assert not bad, f"library modules that import the command layer: {bad}"


def test_every_command_module_is_in_the_table() -> None:
    from ropedyn.cli import COMMANDS

    modules = {module for module, _ in COMMANDS.values()}
    assert all(m.startswith("ropedyn.commands.") for m in modules)
    on_disk = {
        f"ropedyn.commands.{p.stem}"
        for p in (SRC / "commands").glob("*.py")
        if p.stem not in ("__init__", "options")
    }
    assert modules == on_disk


def test_library_code_imports_no_study() -> None:
    """The study scripts (studies/) may import ropedyn; ropedyn never imports them."""
    bad = {
        str(path.relative_to(SRC)): hits
        for path in sorted(SRC.rglob("*.py"))
        if (
            hits := sorted(
                n for n in imported_modules(path) if n == "studies" or n.startswith("studies.")
            )
        )
    }
    assert not bad, f"library modules that import a study: {bad}"


def test_the_scan_sees_absolute_and_relative_imports(tmp_path) -> None:
    probe = tmp_path / "ropedyn" / "data" / "probe.py"
    probe.parent.mkdir(parents=True)
    probe.write_text("from ..cli import main\nimport ropedyn.commands.plan\nfrom . import format\n")
    names = imported_modules(probe, root=tmp_path)
    assert {"ropedyn.cli", "ropedyn.commands.plan", "ropedyn.data.format"} <= names


# Scripts with their own argparse `main`: their messages may name their own flags.
SCRIPTS = {"pretrained/export.py"}


def test_library_errors_name_arguments_not_flags() -> None:
    """Messages raised by library code speak of its arguments (force_new=True); the commands
    turn them into flags (`options.in_flags`)."""
    import re

    flag = re.compile(r"(^|[\s(])--[a-z][a-z-]+")
    offenders = []
    for path in library_files():
        if str(path.relative_to(SRC)) in SCRIPTS:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Raise) or node.exc is None:
                continue
            for const in ast.walk(node.exc):
                if isinstance(const, ast.Constant) and isinstance(const.value, str):
                    if flag.search(const.value):
                        offenders.append(f"{path.relative_to(SRC)}:{node.lineno}: {const.value}")
    assert not offenders, "\n".join(offenders)
