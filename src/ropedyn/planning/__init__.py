"""Planning: a generic batched CEM (`cem`), the rope-specific costs and sampling (`rope_cost`),
and the planner that closes over a model (`planner`). The study (`protocol`: the paper's Table I
trials, `trials`, and multi-step goals, `goals`, executed in the simulator, `closed_loop`) is a
set of functions; `report` writes its results and `figures` draws them. `ropedyn plan`
(`ropedyn.commands.plan`) is a thin layer over them.
"""

from ropedyn.planning.cem import (
    CEMConfig,
    CEMOptimizer,
    CEMResult,
    SampleConstraint,
    gaussian_kl,
    score_one_at_a_time,
    shift_warm_start,
)
from ropedyn.planning.closed_loop import centreline_distance_m
from ropedyn.planning.planner import PlanResult, RopePlanner
from ropedyn.planning.rope_cost import (
    COSTS,
    GraspOnRope,
    bce_to_goal,
    chamfer_cost,
    make_goal_cost,
    make_rope_cost,
    rope_pixels,
    snap_to_rope,
    uniform_on_rope,
)

__all__ = [
    "COSTS",
    "CEMConfig",
    "CEMOptimizer",
    "CEMResult",
    "GraspOnRope",
    "PlanResult",
    "RopePlanner",
    "bce_to_goal",
    "centreline_distance_m",
    "gaussian_kl",
    "SampleConstraint",
    "chamfer_cost",
    "make_goal_cost",
    "make_rope_cost",
    "rope_pixels",
    "score_one_at_a_time",
    "shift_warm_start",
    "snap_to_rope",
    "uniform_on_rope",
]
