"""Write a page generated from results files, or check that it is current (`--check`).

Every study page and the README's results block are written this way, so that a test can
fail when a page differs from what its results give.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def write_or_check(
    path: Path, text: Callable[[], str], description: str, argv: list[str] | None = None
) -> int:
    """`path` rewritten with text(), or with --check exit status 1 (and a line) when it
    differs; returns the exit status."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--check", action="store_true", help="only compare, write nothing")
    args = parser.parse_args(argv)
    want = text()
    name = path.relative_to(ROOT)
    if args.check:
        if not path.is_file() or path.read_text() != want:
            print(f"{name} is out of date with the results; run {sys.argv[0]}", file=sys.stderr)
            return 1
        return 0
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(want)
    print(f"wrote {name}")
    return 0
