"""The centreline study's page and the README's centreline tables are what the results say."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_centreline_tables_are_generated_from_the_results() -> None:
    script = ROOT / "studies" / "centreline" / "report.py"
    done = subprocess.run(
        [sys.executable, str(script), "--check"], capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr
