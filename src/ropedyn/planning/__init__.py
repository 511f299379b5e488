"""Planning: a generic batched CEM (`cem`), the rope-specific cost and sampling (`rope_cost`),
and the planner that closes over a model (`planner`). `ropedyn plan` (`command`) runs the
paper's Table I trials (`trials`), in the simulator too (`closed_loop`), with a figure (`figures`).
"""

from ropedyn.planning.cem import (
    CEMConfig,
    CEMOptimizer,
    CEMResult,
    gaussian_kl,
    score_one_at_a_time,
    shift_warm_start,
)
from ropedyn.planning.closed_loop import centreline_distance_m
from ropedyn.planning.planner import PlanResult, RopePlanner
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
    "PlanResult",
    "RopePlanner",
    "bce_to_goal",
    "centreline_distance_m",
    "gaussian_kl",
    "make_rope_cost",
    "make_snap_transform",
    "rope_pixels",
    "score_one_at_a_time",
    "shift_warm_start",
    "snap_to_rope",
]
