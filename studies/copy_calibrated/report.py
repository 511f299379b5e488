"""Write docs/studies/copy-calibrated.md from results/copy_calibrated/calibration.json.

python studies/copy_calibrated/report.py [--check]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "studies"))
from generated import write_or_check  # noqa: E402  (the studies' page writer)

PAGE = ROOT / "docs" / "studies" / "copy-calibrated.md"
RESULT = ROOT / "results" / "copy_calibrated" / "calibration.json"


def page() -> str:
    r = json.loads(RESULT.read_text())
    m = r["machine"]
    grid, sigmas, ious = r["grid"], r["sigmas"], r["iou_step1"]
    shown = [t for t in grid if t in (0.1, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6)]
    best = r["iou_step1_best"]
    lines = [
        "# A fair copy: the copy baseline through a calibration",
        "",
        "**Question.** A model's probabilities are cut at a threshold chosen on validation data "
        "(a thicker rope, which overlaps a moved one more); `copy` is a binary mask and cannot "
        "profit from that. Does a copy blurred and cut the same way score higher, and so take "
        "away part of the models' lead over `copy`?",
        "",
        f"**Data.** The {r['n_windows']:,} one-step windows of the validation split of "
        f"`{r['data']}` (seed 0, the training file): it decides. **Budget**: one pass, seconds. "
        f"**Machine**: {m['cpu']}, {m['cores_available']} cores. **Rerun**: `python "
        "studies/copy_calibrated/calibrate.py --data train20k.h5`, then `python "
        "studies/copy_calibrated/report.py`.",
        "",
        "Mean step-1 IoU of x(t), blurred by a Gaussian of sigma pixels and cut at each "
        "threshold, against x(t+1) (sigma 0 is the raw copy; every threshold in (0, 1) cuts it "
        "alike):",
        "",
        "| sigma px | " + " | ".join(f"cut {t}" for t in shown) + " |",
        "|---|" + "---|" * len(shown),
    ]
    for sigma, row in zip(sigmas, ious, strict=True):
        cells = [f"{row[grid.index(t)]:.4f}" for t in shown]
        lines.append(f"| {sigma} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Verdict",
        "",
        f"The best pair is a {r['sigma']} px blur cut at {r['threshold']}: step-1 IoU "
        f"{best:.4f} against the raw copy's {r['iou_step1_copy']:.4f}, a gain of "
        f"{best - r['iou_step1_copy']:.4f}; wider blurs lose. Cutting the rope thicker does not "
        "help a copy, so the models' lead over `copy` is not their thresholds' doing. "
        "`copy_calibrated` ships with this pair (`ropedyn.evaluation.baselines.COPY_SIGMA`, "
        "`COPY_THRESHOLD`) and `ropedyn evaluate` reports it beside `copy` "
        "([../evaluation.md](../evaluation.md)).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return write_or_check(PAGE, page, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    raise SystemExit(main())
