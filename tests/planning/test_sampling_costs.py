"""Sampling on the rope (uniform start, resampling), periodic theta, and the planning costs."""

import math

import pytest
import torch

from ropedyn.actions import ACTION_HIGH, ACTION_LOW
from ropedyn.config import get_preset
from ropedyn.evaluation.metrics import EMPTY_CHAMFER_PENALTY
from ropedyn.models import build_model
from ropedyn.planning import (
    COSTS,
    CEMConfig,
    CEMOptimizer,
    GraspOnRope,
    RopePlanner,
    bce_to_goal,
    chamfer_cost,
    make_goal_cost,
    snap_to_rope,
    uniform_on_rope,
)
from ropedyn.planning.cem import circular_mean, unwrap_around
from ropedyn.planning.rope_cost import blurred, latent_cost

LOW = torch.tensor(ACTION_LOW, dtype=torch.float32)
HIGH = torch.tensor(ACTION_HIGH, dtype=torch.float32)
RANGE = HIGH - LOW
TWO_PI = 2 * math.pi


def l_mask() -> torch.Tensor:
    """An L of 40 pixels: row 10, columns 5..24, then column 24, rows 11..30."""
    m = torch.zeros(50, 50)
    m[10, 5:25] = 1.0
    m[11:31, 24] = 1.0
    return m


def pixel_counts(points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Number of points (x, y), shape N x 2, in each rope pixel (row-major order), shape P."""
    idx = points.floor().long()
    flat = torch.bincount(idx[:, 1] * 50 + idx[:, 0], minlength=2500)
    return flat[mask.reshape(-1) > 0.5]


def on_mask(points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    idx = points.floor().long().clamp(0, 49)
    return mask[idx[:, 1], idx[:, 0]] > 0.5


def uniform_actions(n: int, h: int, seed: int) -> torch.Tensor:
    u = torch.rand(n, h, 4, generator=torch.Generator().manual_seed(seed))
    return LOW + RANGE * u


def optimizer(seed: int, periodic=None, **overrides) -> CEMOptimizer:
    gen = torch.Generator().manual_seed(seed)
    return CEMOptimizer(CEMConfig(**overrides), LOW[None], HIGH[None], gen, periodic=periodic)


# -- 1. the first iteration: uniform over rope pixels -------------------------------------------


def test_first_iteration_is_uniform_over_rope_pixels() -> None:
    mask = l_mask()
    n, p = 40_000, 40
    seen = []
    opt = optimizer(0, population=n, max_iterations=1)
    opt.optimize(
        lambda c: torch.zeros(c.shape[0]),
        callback=lambda i, c, v: seen.append(c.clone()),
        constraint=GraspOnRope(mask),
    )
    assert len(seen) == 1
    grasp = seen[0][:, 0, :2]
    assert on_mask(grasp, mask).all()
    counts = pixel_counts(grasp, mask).double()
    assert counts.shape == (p,) and counts.sum() == n
    expected = n / p  # 1000 per pixel
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 100.0, chi2  # 39 degrees of freedom: mean 39, sd 8.8
    assert float(counts.max() / counts.min()) < 1.3
    # Inside its pixel a point is uniform too: mean offset 1/2, and it covers the pixel.
    offset = grasp - grasp.floor()
    torch.testing.assert_close(offset.mean(dim=0), torch.tensor([0.5, 0.5]), atol=0.01, rtol=0)
    assert (offset.min(dim=0).values < 0.01).all() and (offset.max(dim=0).values > 0.99).all()
    # l and theta keep the optimiser's uniform draw over their bounds.
    rest = (seen[0][:, 0, 2:] - LOW[2:]) / RANGE[2:]
    torch.testing.assert_close(rest.mean(dim=0), torch.tensor([0.5, 0.5]), atol=0.01, rtol=0)


def test_initial_changes_only_the_first_grasp_point() -> None:
    mask = l_mask()
    uniform = uniform_actions(2000, 2, seed=1)
    out = GraspOnRope(mask).initial(uniform, torch.Generator().manual_seed(2))
    assert on_mask(out[:, 0, :2], mask).all()
    assert torch.equal(out[:, 0, 2:], uniform[:, 0, 2:])
    assert torch.equal(out[:, 1], uniform[:, 1])
    assert not on_mask(uniform[:, 0, :2], mask).all()  # the input really was off the rope
    a = uniform_on_rope(50, mask, torch.Generator().manual_seed(3))
    b = uniform_on_rope(50, mask, torch.Generator().manual_seed(3))
    assert torch.equal(a, b)


def test_snapping_uniform_points_is_far_from_uniform() -> None:
    """The old start (snap uniform points over the image) favours the ends and the corner."""
    mask = l_mask()
    n, p = 40_000, 40
    snapped = snap_to_rope(uniform_actions(n, 1, seed=4), mask, torch.Generator().manual_seed(5))
    snapped_counts = pixel_counts(snapped[:, 0, :2], mask).double()
    fair = pixel_counts(uniform_on_rope(n, mask, torch.Generator().manual_seed(5)), mask).double()
    top5 = lambda c: float(c.sort(descending=True).values[:5].sum() / n)  # noqa: E731
    assert top5(snapped_counts) > 2 * 5 / p  # more than twice the uniform share of 12.5 %
    assert top5(fair) < 1.1 * 5 / p
    assert float(snapped_counts.max() / snapped_counts.min()) > 10


# -- 2. later iterations: infeasible draws are redrawn, few are repaired ------------------------


class CountingGrasp(GraspOnRope):
    """GraspOnRope that counts the candidates it is asked to repair."""

    def __init__(self, mask: torch.Tensor) -> None:
        super().__init__(mask)
        self.repaired = 0

    def repair(self, candidates, generator):
        self.repaired += len(candidates)
        return super().repair(candidates, generator)


def repaired_fraction(max_resamples: int) -> float:
    """Fraction of the later iterations' candidates that were repaired, over three seeds.

    The cost pulls the grasp point to (21, 13), 2.5 px below the top arm of the L: the
    Gaussian keeps sending many draws off the rope."""
    mask = l_mask()
    target = torch.tensor([21.0, 13.0, 0.08, 3.0])
    cost = lambda c: (((c[:, 0] - target) / RANGE) ** 2).sum(dim=1)  # noqa: E731
    scored, repaired = 0, 0
    for seed in range(3):
        constraint = CountingGrasp(mask)
        seen = []
        opt = optimizer(seed, max_resamples=max_resamples, max_iterations=10, kl_threshold=1e-9)
        result = opt.optimize(
            cost, callback=lambda i, c, v, s=seen: s.append(c.clone()), constraint=constraint
        )
        assert len(seen) == 10
        every = torch.cat(seen)
        assert on_mask(every[:, 0, :2], mask).all()  # every scored candidate is feasible
        assert constraint.feasible(every).all()
        assert on_mask(result.best[:, :2], mask).all()
        # The best grasp is on the top arm, as near (21, 13) as the rope allows.
        assert abs(float(result.best[0, 0]) - 21.0) < 1.5 and 10 <= float(result.best[0, 1]) < 11
        scored += sum(len(c) for c in seen[1:])  # the first iteration never repairs
        repaired += constraint.repaired
    return repaired / scored


def test_resampling_leaves_few_candidates_to_repair() -> None:
    without = repaired_fraction(max_resamples=0)
    with_default = repaired_fraction(max_resamples=CEMConfig().max_resamples)
    assert without > 0.4, without  # most draws of this Gaussian miss the rope
    assert with_default < 0.25 * without, (with_default, without)
    assert with_default < 0.15


@pytest.mark.parametrize("bad", [-1, 1.5])
def test_max_resamples_is_validated(bad) -> None:
    with pytest.raises(ValueError, match="max_resamples"):
        CEMConfig(max_resamples=bad)


# -- 3. periodic theta ----------------------------------------------------------------------


THETA_STAR = 0.05


def periodic_cost(c: torch.Tensor) -> torch.Tensor:
    """Minimised at theta = 0.05 rad (periodic distance) and (x, y, l) = (30, 20, 0.1)."""
    u = c[:, 0]
    rest = torch.tensor([30.0, 20.0, 0.1])
    return 1 - torch.cos(u[:, 3] - THETA_STAR) + (((u[:, :3] - rest) / RANGE[:3]) ** 2).sum(1)


def angle_gap(a: float, b: float) -> float:
    d = (a - b) % TWO_PI
    return min(d, TWO_PI - d)


def theta_runs(periodic):
    """Theta of all scored samples and the results over three seeds."""
    thetas, results = [], []
    for seed in range(3):
        seen = []
        opt = optimizer(seed, periodic=periodic)
        results.append(opt.optimize(periodic_cost, callback=lambda i, c, v, s=seen: s.append(c)))
        thetas.append(torch.cat(seen)[:, 0, 3])
    return torch.cat(thetas), results


def test_periodic_theta_wraps_across_the_seam() -> None:
    theta, results = theta_runs([False, False, False, True])
    for r in results:
        assert angle_gap(float(r.best[0, 3]), THETA_STAR) < 0.1, r.best
        assert angle_gap(float(r.mean[0, 3]), THETA_STAR) < 0.1, r.mean
        assert 0.0 <= float(r.mean[0, 3]) < TWO_PI  # the mean comes back wrapped
        assert (r.best[0, :3] - torch.tensor([30.0, 20.0, 0.1])).abs().div(RANGE[:3]).max() < 0.05
    assert (theta >= 0).all() and (theta <= TWO_PI + 1e-6).all()
    # One Gaussian straddles the seam: many samples just above 0 and just below 2 pi.
    assert float((theta < 0.05).float().mean()) > 0.05
    assert float((theta > TWO_PI - 0.2).float().mean()) > 0.05
    # Wrapping puts no mass on the bounds themselves ...
    at_bound = ((theta < 1e-6) | (theta > TWO_PI - 1e-6)).float().mean()
    assert float(at_bound) < 1e-3
    # ... while clipping the same search piles it up there.
    clipped, _ = theta_runs(None)
    clipped_at_bound = ((clipped < 1e-6) | (clipped > TWO_PI - 1e-6)).float().mean()
    assert float(clipped_at_bound) > 0.05


def test_circular_mean_and_unwrap_around() -> None:
    z = torch.tensor([[0.95, 0.30], [0.05, 0.40]], dtype=torch.float64)
    m = circular_mean(z)
    assert m.shape == (2,)
    assert min(float(m[0]) % 1.0, 1.0 - float(m[0]) % 1.0) < 1e-9  # 0 (mod 1), not 0.5
    assert float(m[1]) == pytest.approx(0.35, abs=1e-9)
    assert float(circular_mean(torch.tensor([[0.9], [0.2]], dtype=torch.float64))[0]) == (
        pytest.approx(0.05, abs=1e-9)
    )
    got = unwrap_around(torch.tensor([0.95, 0.05, 0.4, 0.6]), torch.tensor(0.02))
    torch.testing.assert_close(got, torch.tensor([-0.05, 0.05, 0.4, -0.4]))
    got = unwrap_around(torch.tensor([0.05, 0.95]), torch.tensor(1.0))
    torch.testing.assert_close(got, torch.tensor([1.05, 0.95]))
    # Elements stay at their value mod 1, within half a period of the centre.
    x = torch.rand(100, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * 3
    centre = torch.tensor(0.7, dtype=torch.float64)
    y = unwrap_around(x, centre)
    assert ((y - centre).abs() <= 0.5 + 1e-12).all()
    shift = y - x
    torch.testing.assert_close(shift, shift.round(), atol=1e-9, rtol=0)  # whole periods


# -- 4. the costs -------------------------------------------------------------------------


def thin_goal() -> torch.Tensor:
    """A one-pixel-thin straight rope along row 20, columns 10..39."""
    g = torch.zeros(50, 50)
    g[20, 10:40] = 1.0
    return g


SHIFTS = (0, 1, 3, 6)


def shifted(goal: torch.Tensor) -> torch.Tensor:
    """The goal moved down by each of SHIFTS rows, shape 4 x 1 x 50 x 50."""
    return torch.stack([torch.roll(goal, s, dims=0) for s in SHIFTS])[:, None]


def test_chamfer_grows_with_the_miss_and_bce_goes_flat() -> None:
    goal = thin_goal()
    preds = shifted(goal)
    chamfer = chamfer_cost(preds, goal)
    # A shift of s rows puts every pixel s px from the other mask, both ways.
    torch.testing.assert_close(chamfer, torch.tensor([0.0, 1.0, 3.0, 6.0]), atol=1e-5, rtol=0)
    assert (chamfer.diff() > 0).all()
    bce = bce_to_goal(preds, goal)
    assert float(bce[0]) < 1e-4
    # BCE cannot tell a near miss from a far one: 3 and 6 px (and 1 px) cost the same.
    assert float(bce[3] / bce[2]) == pytest.approx(1.0, abs=0.01)
    assert float(bce[2] / bce[1]) == pytest.approx(1.0, abs=0.01)
    assert float(chamfer[3] / chamfer[2]) > 1.5
    blur = make_goal_cost("blur", lambda a: preds, goal)(torch.zeros(4, 1, 4))
    assert blur[1] < blur[2] < blur[3]
    assert blur[0] < blur[1]
    # The same numbers come through make_goal_cost for bce and chamfer.
    torch.testing.assert_close(make_goal_cost("bce", lambda a: preds, goal)(None), bce)
    torch.testing.assert_close(make_goal_cost("chamfer", lambda a: preds, goal)(None), chamfer)


def test_blurred_goal_is_one_on_the_rope_and_decays_as_a_gaussian() -> None:
    goal = thin_goal()
    soft = blurred(goal)
    assert soft.shape == (50, 50)
    assert float(soft.max()) == pytest.approx(1.0, abs=1e-6)
    assert (soft[20, 15:35] > 0.99).all()  # the rope, away from its ends
    assert (soft[goal > 0.5] > 0.5).all()  # its ends too, at about half
    # Across the rope's middle, the profile is the Gaussian of sigma 1.5 px, cut at 5 px.
    column = soft[:, 25]
    for d in range(6):
        want = math.exp(-(d**2) / (2 * 1.5**2))
        assert float(column[20 + d]) == pytest.approx(want, abs=1e-3), d
        assert float(column[20 - d]) == pytest.approx(want, abs=1e-3), d
    assert (column[20:27].diff() < 0).all()
    assert float(column[:14].abs().max()) < 1e-6 and float(column[27:].abs().max()) < 1e-6
    assert float(soft[20, :3].abs().max()) < 1e-6  # far beyond the rope's left end


def test_empty_prediction_gets_the_finite_chamfer_penalty() -> None:
    goal = thin_goal()
    costs = chamfer_cost(torch.stack([torch.zeros(50, 50), goal]), goal)
    assert torch.isfinite(costs).all()
    assert float(costs[0]) == pytest.approx(EMPTY_CHAMFER_PENALTY)
    assert float(costs[1]) == pytest.approx(0.0, abs=1e-6)
    # Mass below 0.5 everywhere: the backward term takes the penalty, the forward one not.
    faint = 0.3 * goal
    assert float(chamfer_cost(faint[None], goal)[0]) == pytest.approx(
        0.5 * EMPTY_CHAMFER_PENALTY, abs=1e-4
    )


@pytest.mark.parametrize("name", ["bce", "blur", "chamfer"])
def test_nan_predictions_pass_through_as_nan(name: str) -> None:
    goal = thin_goal()
    preds = torch.stack([goal, goal, goal])[:, None].clone()
    preds[0] = float("nan")  # all NaN
    preds[1, 0, 0, 0] = float("nan")  # one NaN pixel in an otherwise perfect prediction
    costs = make_goal_cost(name, lambda a: preds, goal)(torch.zeros(3, 1, 4))
    assert torch.isfinite(costs[2])
    assert costs[:2].isnan().all(), costs


def test_latent_cost_is_squared_distance() -> None:
    gen = torch.Generator().manual_seed(0)
    g_pred = torch.randn(7, 16, generator=gen)
    g_goal = torch.randn(16, generator=gen)
    want = ((g_pred - g_goal) ** 2).sum(dim=1)
    torch.testing.assert_close(latent_cost(g_pred, g_goal), want)
    torch.testing.assert_close(latent_cost(g_pred, g_goal[None]), want)
    assert float(latent_cost(g_goal[None], g_goal)[0]) == 0.0
    via = make_goal_cost("latent", lambda a: g_pred, g_goal)(torch.zeros(7, 1, 4))
    torch.testing.assert_close(via, want)
    g_pred[3] = float("nan")
    assert make_goal_cost("latent", lambda a: g_pred, g_goal)(None)[3].isnan()


def test_unknown_cost_is_named() -> None:
    assert COSTS == ("bce", "blur", "chamfer", "latent", "mixed")
    with pytest.raises(ValueError, match="nope.*bce, blur, chamfer, latent"):
        make_goal_cost("nope", lambda a: a, thin_goal())


# -- 5. the planner with each cost on a tiny model ------------------------------------------


def tiny_model():
    """The tiny preset's model with a random L0, so that the latent state moves with u (an
    untrained model starts at "nothing moves", which would make every candidate cost the same)."""
    torch.manual_seed(0)
    model = build_model("lld", get_preset("tiny").model_config).eval()
    with torch.no_grad():
        model.dynamics.l0.normal_(0.0, 1.0)
    return model


def straight(row: int) -> torch.Tensor:
    m = torch.zeros(50, 50)
    m[row, 5:45] = 1.0
    return m


@pytest.mark.parametrize("cost", ["latent", "chamfer", "mixed"])
def test_planner_plans_with_each_cost(cost: str) -> None:
    model = tiny_model()
    current, goal = straight(25), straight(15)
    decoded = []
    decode = model.decode
    model.decode = lambda g: (decoded.append(g.shape[0]), decode(g))[1]
    cfg = CEMConfig(population=20, elites=5, max_iterations=3)
    gen = torch.Generator().manual_seed(0)
    planner = RopePlanner(model, cfg, cost=cost, generator=gen)
    seen = []
    result = planner.plan(current, goal, callback=lambda i, c, v: seen.append(v))
    del model.decode
    u = result.action
    assert u.shape == (4,) and torch.isfinite(u).all()
    assert (u >= LOW).all() and (u <= HIGH).all()
    assert on_mask(u[None, :2], current).all()
    assert result.predicted_final.shape == (50, 50)
    # The candidates' costs differ, and the plan's cost is the lowest one scored.
    costs = torch.cat(seen)
    assert float(costs.std()) > 0
    assert result.cost == pytest.approx(float(costs.min()))
    # ... and it is the named cost of the returned sequence.
    if cost == "latent":
        with torch.no_grad():
            g_goal = model.encode(goal[None, None])
            g_final = model.latent_rollout(model.encode(current[None, None]), u[None, None])
        want = float(((g_final[:, -1] - g_goal) ** 2).sum())
        # The latent cost never decodes a candidate: one decode, of the final prediction.
        assert decoded == [1]
    else:
        with torch.no_grad():
            pred = model.rollout(current[None, None], u[None, None], mode="latent")[:, -1]
        want = float(chamfer_cost(pred, goal)[0])
        if cost == "mixed":  # each term relative to doing nothing
            with torch.no_grad():
                g0, g_goal = model.encode(current[None, None]), model.encode(goal[None, None])
                g_final = model.latent_rollout(g0, u[None, None])[:, -1]
            no_op_latent = float(((g0 - g_goal) ** 2).sum())
            no_op_chamfer = float(chamfer_cost(current[None], goal)[0])
            assert no_op_chamfer == pytest.approx(10.0)  # the rope 10 rows from the goal
            want = want / no_op_chamfer + float(((g_final - g_goal) ** 2).sum()) / no_op_latent
        assert decoded == [20, 20, 20, 1]
    assert result.cost == pytest.approx(want, rel=1e-4, abs=1e-6)


def test_planner_rejects_an_unknown_cost() -> None:
    with pytest.raises(ValueError, match="bogus.*bce, blur, chamfer, latent"):
        RopePlanner(tiny_model(), cost="bogus")
