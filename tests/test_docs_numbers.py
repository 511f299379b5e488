"""The README's results and the generated study pages are what the results files say, and
the README's Python blocks run as written."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "study", ["centreline", "oracle", "copy_calibrated", "paper_preset", "fair_baselines"]
)
def test_study_pages_are_generated_from_the_results(study) -> None:
    script = ROOT / "studies" / study / "report.py"
    done = subprocess.run(
        [sys.executable, str(script), "--check"], capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr


def test_readme_results_are_generated_from_the_results() -> None:
    done = subprocess.run(
        [sys.executable, str(ROOT / "studies" / "readme.py"), "--check"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr


def _python_blocks(text: str) -> list[str]:
    blocks, inside, lines = [], False, []
    for line in text.splitlines():
        if line.strip() == "```python":
            inside, lines = True, []
        elif inside and line.strip() == "```":
            inside = False
            blocks.append("\n".join(lines))
        elif inside:
            lines.append(line)
    return blocks


@pytest.mark.slow
def test_readme_python_blocks_run_as_written(tmp_path) -> None:
    """The quickstart (shipped model, ten-step prediction, one planned drag executed in the
    simulator) and the data-format example, each in a fresh interpreter in an empty folder."""
    blocks = _python_blocks((ROOT / "README.md").read_text())
    assert len(blocks) == 2
    outputs = []
    for i, code in enumerate(blocks):
        done = subprocess.run(
            [sys.executable, "-c", "import torch; torch.set_num_threads(1)\n" + code],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            timeout=300,
        )
        assert done.returncode == 0, f"README python block {i + 1}:\n{done.stderr}"
        outputs.append(done.stdout)
    assert "predicted mask IoU at steps 1, 5, 10:" in outputs[0]
    assert "the rope ends" in outputs[0] and "cm from the goal" in outputs[0]
    assert outputs[1].strip() == "3"  # the frames written and read back
