"""The trajectory and agent layers of the planner (docs/design.md, Planner: Algorithm 1).

Three layers, as in mbrl-lib: `cem.CEMOptimizer` minimises any cost over boxed H x A sequences;
`RopePlanner` owns the horizon, the action bounds (`ropedyn.actions`, shape H x 4) and the
random stream, and closes over a model: for a current and a goal mask it builds the cost
(predict the final mask, or latent state, of every candidate with one batched model call and
score it against the goal with one of `rope_cost.COSTS`) and the constraint (first-step grasp
points on the rope), runs the optimiser with theta as a periodic dimension, and returns the
lowest-cost sequence.

`plan_unbatched` scores the same candidates one model call at a time, the way the reference
planner does; it exists only to measure the batched path against it (benchmarks/plan.py).
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import torch
from torch import Tensor

from ropedyn.actions import ACTION_DIM, ACTION_HIGH, ACTION_LOW
from ropedyn.masks import as_mask
from ropedyn.models.base import MODES, LatentDynamicsModel
from ropedyn.planning.cem import (
    Callback,
    CEMConfig,
    CEMOptimizer,
    CEMResult,
    score_one_at_a_time,
)
from ropedyn.planning.rope_cost import (
    COST_INPUT,
    COSTS,
    GraspOnRope,
    MixedGoal,
    make_goal_cost,
)


@dataclass
class PlanResult:
    """One planning step. Tensors live on the planner's device."""

    action: Tensor
    """The action to execute now, the first step of `sequence`: shape 4, (x, y, l, theta)."""
    sequence: Tensor
    """The lowest-cost sequence scored, shape H x 4."""
    predicted_final: Tensor
    """The model's final mask under `sequence`, probabilities, shape 50 x 50."""
    cost: float
    """The planner's cost of `sequence` (its `cost` name), as the optimiser scored it."""
    iterations: int
    converged: bool
    """True when the KL stop fired before CEMConfig.max_iterations."""


@contextlib.contextmanager
def _native_cpu_kernels() -> Iterator[None]:
    with warnings.catch_warnings():
        # The flag setter also re-applies oneDNN's TF32 setting and warns that no Intel GPU
        # support is compiled in; that is irrelevant here.
        warnings.simplefilter("ignore", UserWarning)
        flags = torch.backends.mkldnn.flags(enabled=False)
        flags.__enter__()
    try:
        yield
    finally:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            flags.__exit__(None, None, None)


class RopePlanner:
    """CEM planning of pick-and-drag sequences towards a goal mask with a learned model.

    model: a `LatentDynamicsModel` (or anything with its `rollout(x0, u, mode)`), in eval mode,
    on `device`. horizon: H, actions per sequence (Algorithm 1: H = 1). mode: how multi-step
    sequences are predicted, 'latent' (encode once, step in latent space) or 'image' (decode and
    re-encode each step); for H = 1 both are the same one-step prediction. generator: the only
    random stream (sampling and grasp jitter), on `device`; None -> seeded 0.
    cpu_onednn: let torch use its oneDNN (mkldnn) CPU kernels while predicting. Off by default:
    the default preset's transposed-conv decoder, which takes most of a plan's time, runs
    faster on a CPU with torch's native kernels (benchmarks/plan.py measures both); the
    results agree to float rounding.
    cost: one of `rope_cost.COSTS` ('bce' is the paper's); 'latent' compares latent states and
    never decodes a candidate.
    """

    def __init__(
        self,
        model,
        cem_config: CEMConfig | None = None,
        horizon: int = 1,
        mode: str = "latent",
        generator: torch.Generator | None = None,
        device: torch.device | str = "cpu",
        cpu_onednn: bool = False,
        cost: str = "bce",
    ) -> None:
        if cost not in COSTS:
            raise ValueError(f"cost={cost!r}: must be one of {', '.join(COSTS)}")
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        if mode not in MODES:
            raise ValueError(f"mode={mode!r}: must be one of {', '.join(MODES)}")
        self.model = model
        self.config = cem_config or CEMConfig()
        self.horizon = horizon
        self.mode = mode
        self.cost = cost
        self.device = torch.device(device)
        self.cpu_onednn = bool(cpu_onednn)
        if generator is None:
            generator = torch.Generator(device=self.device).manual_seed(0)
        self.generator = generator
        low = torch.tensor(ACTION_LOW, dtype=torch.float32, device=self.device)
        high = torch.tensor(ACTION_HIGH, dtype=torch.float32, device=self.device)
        self.lower = low.expand(horizon, ACTION_DIM).clone()  # shape H x 4
        self.upper = high.expand(horizon, ACTION_DIM).clone()
        periodic = torch.tensor([False, False, False, True])  # theta is an angle
        self.optimizer = CEMOptimizer(
            self.config, self.lower, self.upper, self.generator, self.device, periodic
        )

    def reset(self, seed: int | None = None) -> None:
        """Forget the previous solution (warm starts); with a seed, also reseed the generator."""
        self.optimizer.reset()
        if seed is not None:
            self.generator.manual_seed(int(seed))

    # -- prediction --------------------------------------------------------------------------
    def predictor(self, current: Tensor, output: str = "mask") -> Callable[[Tensor], Tensor]:
        """`predict_final` closed over one current mask (1 x 1 x 50 x 50), encoded only once.

        The returned function maps N x H x 4 -> N x 1 x 50 x 50 (output 'mask'), to the
        final latent states N x p (output 'latent', which never decodes) or to both as a pair
        (output 'both'); it is the batched cost's model call, once per CEM iteration.
        """
        if output == "latent":
            return self._latent_predictor(current)
        if output == "both":
            latent, mask = self._latent_predictor(current), self.predictor(current, "mask")
            if self.model.decoder_sees_previous_mask:
                return lambda actions: (latent(actions), mask(actions))

            def both(actions: Tensor) -> tuple[Tensor, Tensor]:
                g = latent(actions)
                with torch.no_grad(), self._cpu_kernels():
                    return g, self.model.decode(g)

            return both
        latent = (
            self.mode == "latent"
            and isinstance(self.model, LatentDynamicsModel)
            and not self.model.decoder_sees_previous_mask  # it needs every decoded step
        )
        if latent:
            # What rollout(x0, u, "latent")[:, -1] computes, without encoding N copies of one
            # mask and decoding the H - 1 intermediate states: encoding the copies would take
            # much of each population's time (benchmarks/plan.py).
            with torch.no_grad(), self._cpu_kernels():
                g0 = self.model.encode(current)  # shape 1 x p

        def predict(actions: Tensor) -> Tensor:
            n = actions.shape[0]
            x0 = current.expand(n, *current.shape[1:])  # a view: N copies without a copy
            with torch.no_grad(), self._cpu_kernels():
                if not latent:
                    return self.model.rollout(x0, actions, mode=self.mode)[:, -1]
                x_in = None if self.model.supports_latent_rollout else x0
                g_final = self.model.latent_rollout(g0.expand(n, -1), actions, x_in)[:, -1]
                return self.model.decode(g_final)  # shape N x 1 x 50 x 50

        return predict

    def _latent_predictor(self, current: Tensor) -> Callable[[Tensor], Tensor]:
        if not isinstance(self.model, LatentDynamicsModel):
            raise ValueError(
                "the 'latent' cost needs a LatentDynamicsModel (encode, latent_rollout)"
            )
        with torch.no_grad(), self._cpu_kernels():
            g0 = self.model.encode(current)  # shape 1 x p

        def predict(actions: Tensor) -> Tensor:
            n = actions.shape[0]
            x0 = current.expand(n, *current.shape[1:])
            x_in = None if self.model.supports_latent_rollout else x0
            with torch.no_grad(), self._cpu_kernels():
                return self.model.latent_rollout(g0.expand(n, -1), actions, x_in)[:, -1]

        return predict

    def _model_input(self, mask: Tensor, name: str) -> Tensor:
        """One mask (see `ropedyn.masks.as_mask`; numpy is fine) -> float 1 x 1 x 50 x 50."""
        return as_mask(mask, name).to(self.device, torch.float32)[None, None]

    def encode_goal(self, goal: Tensor) -> Tensor:
        """The latent state of a goal mask (50 x 50), shape p: the 'latent' cost's target."""
        with torch.no_grad(), self._cpu_kernels():
            return self.model.encode(self._model_input(goal, "goal_mask"))[0]

    def predict_final(self, current: Tensor, actions: Tensor) -> Tensor:
        """Final predicted masks of N sequences from one current mask, in one batched call.

        current: shape 1 x 1 x 50 x 50; actions: shape N x H x 4. Returns probabilities,
        shape N x 1 x 50 x 50 (the last of the H predicted steps). No autograd. Any object
        with `rollout` works; a `LatentDynamicsModel` in 'latent' mode takes a shortcut with
        the same result (up to float rounding).
        """
        return self.predictor(current)(actions)

    def _cpu_kernels(self) -> contextlib.AbstractContextManager:
        """Switch oneDNN off for the prediction (restored afterwards), unless asked for."""
        if self.cpu_onednn or self.device.type != "cpu":
            return contextlib.nullcontext()
        return _native_cpu_kernels()

    def make_cost_fn(
        self, current_mask: Tensor, goal_mask: Tensor, batched: bool = True
    ) -> Callable[[Tensor], Tensor]:
        """The optimiser's cost: candidates N x H x 4 -> the planner's cost of each, shape N.

        batched=False scores them one at a time, each by a whole model call from the mask
        (encoding included), as the reference does.
        """
        current = self._model_input(current_mask, "current_mask")
        goal = as_mask(goal_mask, "goal_mask").to(self.device, torch.float32)
        output = COST_INPUT[self.cost]
        target = goal
        # a model that measures distances between its own states (`latent_distance`) does so
        distance = getattr(self.model, "latent_distance", None)
        if output == "latent":
            target = self.encode_goal(goal)
        elif output == "both":
            g0 = self.encode_goal(current)
            target = MixedGoal.from_current(
                self.encode_goal(goal), goal, g0, current[0, 0], distance
            )
        if batched:
            return make_goal_cost(self.cost, self.predictor(current, output), target, distance)
        # A fresh predictor per candidate: each call encodes the current mask again.
        single = make_goal_cost(
            self.cost, lambda u: self.predictor(current, output)(u), target, distance
        )
        return lambda candidates: score_one_at_a_time(lambda c: single(c[None])[0], candidates)

    # -- planning ----------------------------------------------------------------------------
    def plan(
        self,
        current_mask: Tensor,
        goal_mask: Tensor,
        warm_start: Tensor | None = None,
        callback: Callback | None = None,
    ) -> PlanResult:
        """Algorithm 1 from current_mask (50 x 50) towards goal_mask (50 x 50, binary).

        warm_start: shape H x 4, the first Gaussian's mean (None: uniform, or the shifted
        previous mean when CEMConfig.warm_start). callback(iteration, candidates N x H x 4,
        costs N) sees every scored population.
        """
        return self._plan(current_mask, goal_mask, warm_start, callback, batched=True)

    def plan_unbatched(
        self,
        current_mask: Tensor,
        goal_mask: Tensor,
        warm_start: Tensor | None = None,
        callback: Callback | None = None,
    ) -> PlanResult:
        """`plan` with every candidate scored by its own model call (the reference planner's
        mode, `score_one_at_a_time`); for speed comparisons only."""
        return self._plan(current_mask, goal_mask, warm_start, callback, batched=False)

    def _plan(
        self,
        current_mask: Tensor,
        goal_mask: Tensor,
        warm_start: Tensor | None,
        callback: Callback | None,
        batched: bool,
    ) -> PlanResult:
        current = self._model_input(current_mask, "current_mask")
        cost_fn = self.make_cost_fn(current, goal_mask, batched)
        on_rope = GraspOnRope(current[0, 0])
        if warm_start is not None:
            warm_start = torch.as_tensor(warm_start, device=self.device).to(self.lower.dtype)
        result: CEMResult = self.optimizer.optimize(cost_fn, warm_start, callback, on_rope)
        sequence = result.best  # shape H x 4
        final = self.predict_final(current, sequence[None])[0, 0]  # shape 50 x 50
        return PlanResult(
            action=sequence[0].clone(),
            sequence=sequence,
            predicted_final=final,
            cost=result.best_cost,
            iterations=result.iterations,
            converged=result.converged,
        )
