"""RopePlanner: reaches a known goal, reproducible, grasps on the rope, batched == unbatched."""

import dataclasses

import pytest
import torch

from ropedyn.actions import ACTION_HIGH, ACTION_LOW
from ropedyn.config import get_preset
from ropedyn.models import build_model
from ropedyn.planning import CEMConfig, PlanResult, RopePlanner

PX_PER_M = 200.0  # the fake model's drag scale: 0.15 m -> 30 px


class BlobModel:
    """A stand-in model whose prediction is a known function of the action.

    rollout(x0, u) ignores x0 and draws, for every step, a blob at the drag's end point
    (x, y) + l * PX_PER_M * (cos theta, -sin theta) and a fainter one at the grasp point, so
    the action is identifiable from the picture. It records every action batch it is given.
    """

    def __init__(self, sigma: float = 3.0) -> None:
        self.sigma = sigma
        self.calls: list[torch.Tensor] = []
        centres = torch.arange(50, dtype=torch.float32) + 0.5
        self.ys, self.xs = torch.meshgrid(centres, centres, indexing="ij")

    def _blob(self, p: torch.Tensor) -> torch.Tensor:
        """p: shape ... x 2 (x, y) -> ... x 50 x 50."""
        dx = self.xs - p[..., 0, None, None]
        dy = self.ys - p[..., 1, None, None]
        return torch.exp(-(dx**2 + dy**2) / (2 * self.sigma**2))

    def rollout(self, x0: torch.Tensor, u: torch.Tensor, mode: str = "latent") -> torch.Tensor:
        assert x0.shape == (u.shape[0], 1, 50, 50) and mode in ("latent", "image")
        self.calls.append(u.detach().clone())
        u = u.float()
        direction = torch.stack([torch.cos(u[..., 3]), -torch.sin(u[..., 3])], dim=-1)
        end = u[..., :2] + u[..., 2:3] * PX_PER_M * direction  # shape B x H x 2
        image = torch.maximum(self._blob(end), 0.6 * self._blob(u[..., :2]))
        return (0.01 + 0.98 * image).unsqueeze(2)  # shape B x H x 1 x 50 x 50


def rope() -> torch.Tensor:
    """A straight rope along row 25, columns 5..44."""
    m = torch.zeros(50, 50)
    m[25, 5:45] = 1.0
    return m


TRUE_ACTION = torch.tensor([20.5, 25.5, 0.08, 1.0])  # grasp on the rope; end at (29.1, 12.0)


def goal_of(model: BlobModel, action: torch.Tensor) -> torch.Tensor:
    pred = model.rollout(torch.zeros(1, 1, 50, 50), action.reshape(1, 1, 4))
    model.calls.clear()
    return (pred[0, 0, 0] > 0.3).float()


def end_point(u: torch.Tensor) -> torch.Tensor:
    return u[:2] + u[2] * PX_PER_M * torch.stack([torch.cos(u[3]), -torch.sin(u[3])])


def planner(model, seed: int = 0, **kwargs) -> RopePlanner:
    return RopePlanner(model, generator=torch.Generator().manual_seed(seed), **kwargs)


def test_finds_the_action_that_reaches_the_goal() -> None:
    model = BlobModel()
    goal = goal_of(model, TRUE_ACTION)  # two discs of radius 4.6 px (grasp) and 3.6 px (end)
    for seed in (0, 1):
        result = planner(model, seed).plan(rope(), goal)
        assert isinstance(result, PlanResult)
        u = result.action
        # The KL stop ends some searches a little early; 2.5 px is well inside the discs.
        assert (u[:2] - TRUE_ACTION[:2]).norm() < 2.5, u
        assert (end_point(u) - end_point(TRUE_ACTION)).norm() < 2.5, u
        assert result.converged and 1 < result.iterations <= CEMConfig().max_iterations
        # the reported prediction is the model's, and its cost the BCE the optimiser saw
        expected = model.rollout(torch.zeros(1, 1, 50, 50), result.sequence[None])[0, -1, 0]
        assert torch.allclose(result.predicted_final, expected)
        assert result.cost == pytest.approx(
            planner(model).make_cost_fn(rope(), goal)(result.sequence[None]).item(), rel=1e-5
        )


def test_same_seed_same_plan_and_reset_reseeds() -> None:
    model = BlobModel()
    goal = goal_of(model, TRUE_ACTION)
    a = planner(model, 7).plan(rope(), goal)
    b = planner(model, 7).plan(rope(), goal)
    assert torch.equal(a.sequence, b.sequence) and a.cost == b.cost
    p = planner(model, 7)
    first = p.plan(rope(), goal)
    p.reset(seed=7)
    again = p.plan(rope(), goal)
    assert torch.equal(first.sequence, again.sequence)
    assert not torch.equal(planner(model, 8).plan(rope(), goal).sequence, a.sequence)


def test_every_scored_grasp_point_lies_on_the_rope() -> None:
    model = BlobModel()
    mask = rope()
    seen: list[torch.Tensor] = []
    p = planner(model, 3, horizon=2)
    result = p.plan(mask, goal_of(model, TRUE_ACTION), callback=lambda i, c, v: seen.append(c))
    assert len(seen) == result.iterations
    scored = torch.cat([c[:, 0, :2] for c in seen] + [u[:, 0, :2] for u in model.calls])
    idx = scored.floor().long().clamp(0, 49)
    assert mask[idx[:, 1], idx[:, 0]].all()
    everything = torch.cat(seen)
    low, high = torch.tensor(ACTION_LOW), torch.tensor(ACTION_HIGH)
    assert (everything >= low.float()).all() and (everything <= high.float()).all()
    assert result.sequence.shape == (2, 4) and torch.equal(result.action, result.sequence[0])
    assert result.predicted_final.shape == (50, 50)


def test_batched_and_unbatched_give_the_same_costs() -> None:
    torch.manual_seed(0)
    tiny = build_model("lld", get_preset("tiny").model_config).eval()
    g = torch.Generator().manual_seed(5)
    low, high = torch.tensor(ACTION_LOW).float(), torch.tensor(ACTION_HIGH).float()
    for model, horizon in ((BlobModel(), 1), (tiny, 1), (tiny, 3)):
        p = planner(model, horizon=horizon)
        candidates = low + (high - low) * torch.rand(20, horizon, 4, generator=g)
        goal = goal_of(BlobModel(), TRUE_ACTION)
        batched = p.make_cost_fn(rope(), goal)(candidates)
        unbatched = p.make_cost_fn(rope(), goal, batched=False)(candidates)
        assert batched.shape == unbatched.shape == (20,)
        torch.testing.assert_close(batched.double(), unbatched, rtol=1e-5, atol=1e-6)


def test_model_calls_batched_once_per_iteration_unbatched_once_per_candidate() -> None:
    model = BlobModel()
    goal = goal_of(model, TRUE_ACTION)
    cfg = CEMConfig(population=10, elites=5, max_iterations=3, kl_threshold=1e-9)
    result = planner(model, cem_config=cfg).plan(rope(), goal)
    assert [c.shape[0] for c in model.calls] == [10, 10, 10, 1]  # + the final prediction
    model.calls.clear()
    result_u = planner(model, cem_config=cfg).plan_unbatched(rope(), goal)
    assert [c.shape[0] for c in model.calls] == [1] * 31
    assert result_u.iterations == result.iterations == 3


@pytest.mark.parametrize("dynamics", ["latent", "image"])
def test_latent_shortcut_matches_the_models_rollout(dynamics: str) -> None:
    torch.manual_seed(1)
    config = dataclasses.replace(get_preset("tiny").model_config, dynamics=dynamics)
    model = build_model("lld", config).eval()
    x0 = rope().reshape(1, 1, 50, 50)
    u = (
        torch.tensor(ACTION_LOW).float()
        + torch.rand(6, 3, 4) * torch.tensor(ACTION_HIGH - ACTION_LOW).float()
    )
    for mode in ("latent", "image"):
        got = planner(model, mode=mode, horizon=3).predict_final(x0, u)
        with torch.no_grad():
            want = model.rollout(x0.expand(6, 1, 50, 50), u, mode)[:, -1]
        assert got.shape == (6, 1, 50, 50)
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)


def test_warm_start_centres_the_first_population() -> None:
    model = BlobModel()
    seen = []
    p = planner(model)
    p.plan(rope(), goal_of(model, TRUE_ACTION), TRUE_ACTION[None], lambda i, c, v: seen.append(c))
    spread = (seen[0][:, 0] - TRUE_ACTION).abs().median(dim=0).values
    assert spread[0] < 10 and spread[3] < 1.0  # a uniform start would give about 12.5 and 1.6


def test_bad_arguments_are_named() -> None:
    model = BlobModel()
    with pytest.raises(ValueError, match="horizon"):
        RopePlanner(model, horizon=0)
    with pytest.raises(ValueError, match="mode"):
        RopePlanner(model, mode="pixels")
    with pytest.raises(ValueError, match="current_mask must be one 50 x 50"):
        RopePlanner(model).plan(torch.zeros(40, 40), rope())
    with pytest.raises(ValueError, match="empty"):
        RopePlanner(model).plan(torch.zeros(50, 50), rope())
