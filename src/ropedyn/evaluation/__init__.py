"""ropedyn.evaluation: metrics, batched rollouts and the centreline error (SPEC section 7).

from ropedyn.evaluation import predict_windows, iou
pred = predict_windows(model, masks, actions, mode="image")  # B x k x 1 x 50 x 50
scores = iou(pred[:, -1], masks[:, -1])                       # B

The `predict` and `evaluate` commands live in `predict.py` and `command.py`; figures in
`figures.py` (the only module that imports matplotlib, not imported here).
"""

from ropedyn.evaluation.centreline import centreline_error_m, rope_height
from ropedyn.evaluation.metrics import (
    EMPTY_CHAMFER_PENALTY,
    chamfer_px,
    iou,
    pixel_bce,
    pixel_mse,
    pixel_sse,
    squared_distance_to_mask,
    summarise,
)
from ropedyn.evaluation.rollouts import (
    METRICS,
    MODES,
    evaluate_windows,
    predict_windows,
    step_metrics,
)

__all__ = [
    "EMPTY_CHAMFER_PENALTY",
    "METRICS",
    "MODES",
    "centreline_error_m",
    "chamfer_px",
    "evaluate_windows",
    "iou",
    "pixel_bce",
    "pixel_mse",
    "pixel_sse",
    "predict_windows",
    "rope_height",
    "squared_distance_to_mask",
    "step_metrics",
    "summarise",
]
