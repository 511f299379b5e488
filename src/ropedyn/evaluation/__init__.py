"""ropedyn.evaluation: metrics, batched rollouts and the centreline error.

What is measured, and why: docs/design.md, Evaluation.

from ropedyn.evaluation import predict_windows, iou
pred = predict_windows(model, masks, actions, mode="image")  # B x k x 1 x 50 x 50
scores = iou(pred[:, -1], masks[:, -1])                       # B

The evaluation protocol's pieces (windows, per-step summaries, metrics.json / metrics.csv, the
figures drawn from them) are in `protocol.py`, which the `predict` and `evaluate` commands
(`ropedyn.commands`) call; baselines in `baselines.py`, autoencoder reconstruction and live
latent units in `reconstruction.py`, text tables in `tables.py`, figures in `figures.py` (the
only module that imports matplotlib, not imported here).
"""

from ropedyn.evaluation.baselines import BASELINES, CopyBaseline
from ropedyn.evaluation.centreline import (
    centreline_error_m,
    empty_centreline_penalty_m,
    rope_height,
)
from ropedyn.evaluation.metrics import (
    EMPTY_CHAMFER_PENALTY,
    chamfer_px,
    empty_masks,
    iou,
    pixel_bce,
    pixel_mse,
    pixel_sse,
    squared_distance_to_mask,
    summarise,
)
from ropedyn.evaluation.reconstruction import live_units, reconstruct, reconstruction_summary
from ropedyn.evaluation.rollouts import (
    METRICS,
    MODES,
    evaluate_windows,
    predict_windows,
    step_metrics,
)

__all__ = [
    "BASELINES",
    "EMPTY_CHAMFER_PENALTY",
    "METRICS",
    "MODES",
    "CopyBaseline",
    "centreline_error_m",
    "chamfer_px",
    "empty_centreline_penalty_m",
    "empty_masks",
    "evaluate_windows",
    "iou",
    "live_units",
    "pixel_bce",
    "pixel_mse",
    "pixel_sse",
    "predict_windows",
    "reconstruct",
    "reconstruction_summary",
    "rope_height",
    "squared_distance_to_mask",
    "step_metrics",
    "summarise",
]
