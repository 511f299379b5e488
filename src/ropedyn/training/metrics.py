"""Per-epoch metrics: RUN_DIR/metrics.csv (one row per epoch) and TensorBoard in RUN_DIR/tb.

The CSV is rewritten from the checkpoint's history when a run resumes, so it always matches
the checkpoint, even when the run was interrupted between writing a row and a checkpoint.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from ropedyn.atomic import atomic_path, reporting_full_disk

# Loss terms logged per epoch; the E2C baselines add their VAE and KL terms, `lld-warp` its
# blurred prediction term and its term of the rope's true motion.
TERMS = (
    "total",
    "state",
    "action",
    "dyn",
    "pred",
    "pred_decoder",
    "pred_smooth",
    "pred_motion",
    "recon",
    "recon_next",
    "kl_prior",
    "kl_trans",
)
COLUMNS = (
    "global_epoch",
    "stage",
    "epoch",
    *(f"train_{t}" for t in TERMS),
    *(f"val_{t}" for t in TERMS),
    "best",
    "lr",
    "seconds",
    "samples_per_s",
)


class MetricsLog:
    """Writes history rows (dicts keyed by COLUMNS; missing terms stay empty)."""

    def __init__(self, run_dir: str | Path, tensorboard: bool = True) -> None:
        self.path = Path(run_dir) / "metrics.csv"
        self.tb_dir = Path(run_dir) / "tb"
        self.tensorboard = tensorboard
        self._writer = None

    def reset(self, rows: list[dict[str, Any]]) -> None:
        """Start the CSV afresh with `rows` (the history so far); drop later TensorBoard steps."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            for row in rows:
                writer.writerow(_csv_row(row))
        if self.tensorboard:
            from torch.utils.tensorboard import SummaryWriter  # slow import: only when used

            self.close()
            # purge_step hides events a crashed run logged after its last checkpoint
            self._writer = SummaryWriter(str(self.tb_dir), purge_step=len(rows) + 1)

    def append(self, row: dict[str, Any]) -> None:
        # A row cut short by a full disk is rewritten by `reset` when the run resumes.
        with reporting_full_disk(self.path), open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=COLUMNS).writerow(_csv_row(row))
        if self._writer is not None:
            step = row["global_epoch"]
            for key in COLUMNS[3:]:
                value = row.get(key)
                if isinstance(value, float) and math.isfinite(value):
                    self._writer.add_scalar(f"{row['stage']}/{key}", value, step)
            self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _csv_row(row: dict[str, Any]) -> dict[str, Any]:
    return {k: ("" if row.get(k) is None else row.get(k)) for k in COLUMNS}


def epoch_summary(run_dir: str | Path) -> tuple[int, float, dict[str, int]]:
    """(epochs, summed epoch seconds, epochs per stage) of RUN_DIR/metrics.csv; zeros and {}
    when it is missing (a run not started)."""
    path = Path(run_dir) / "metrics.csv"
    if not path.is_file():
        return 0, 0.0, {}
    rows, seconds, stages = 0, 0.0, {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            rows += 1
            seconds += float(row.get("seconds") or 0.0)
            stages[row["stage"]] = stages.get(row["stage"], 0) + 1
    return rows, seconds, stages
