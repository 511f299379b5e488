"""Planning: a generic batched CEM (`cem`) and the rope-specific cost and sampling (`rope_cost`)."""

from ropedyn.planning.cem import (
    CEMConfig,
    CEMOptimizer,
    CEMResult,
    gaussian_kl,
    score_one_at_a_time,
    shift_warm_start,
)
from ropedyn.planning.rope_cost import (
    bce_to_goal,
    make_rope_cost,
    make_snap_transform,
    rope_pixels,
    snap_to_rope,
)

__all__ = [
    "CEMConfig",
    "CEMOptimizer",
    "CEMResult",
    "bce_to_goal",
    "gaussian_kl",
    "make_rope_cost",
    "make_snap_transform",
    "rope_pixels",
    "score_one_at_a_time",
    "shift_warm_start",
    "snap_to_rope",
]
