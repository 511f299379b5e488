"""The generic CEM on known quadratics: accuracy, bounds, NaN handling, seeds, warm starts."""

import pytest
import torch

from ropedyn.actions import ACTION_HIGH, ACTION_LOW
from ropedyn.planning import (
    CEMConfig,
    CEMOptimizer,
    gaussian_kl,
    score_one_at_a_time,
    shift_warm_start,
)


def bounds(h: int) -> tuple[torch.Tensor, torch.Tensor]:
    low = torch.tensor(ACTION_LOW, dtype=torch.float32).expand(h, 4).clone()
    high = torch.tensor(ACTION_HIGH, dtype=torch.float32).expand(h, 4).clone()
    return low, high


def quadratic(target: torch.Tensor, scale: torch.Tensor):
    """Cost of candidates N x H x A: squared distance to target in range-normalised units."""

    def cost(c: torch.Tensor) -> torch.Tensor:
        return (((c - target) / scale) ** 2).sum(dim=(1, 2))

    return cost


def make(h: int, seed: int = 0, **overrides) -> CEMOptimizer:
    low, high = bounds(h)
    return CEMOptimizer(CEMConfig(**overrides), low, high, torch.Generator().manual_seed(seed))


FRACTIONS = torch.tensor([[0.3, 0.6, 0.2, 0.7], [0.8, 0.4, 0.5, 0.15]])


def test_finds_quadratic_minimum_h2():
    low, high = bounds(2)
    rng = high - low
    target = low + rng * FRACTIONS
    opt = make(2, elites=20, max_iterations=30)
    result = opt.optimize(quadratic(target, rng))
    assert ((result.best - target).abs() / rng).max() < 0.05
    assert ((result.mean - target).abs() / rng).max() < 0.05
    assert result.best.shape == (2, 4) and result.cov.shape == (8, 8)
    assert len(result.costs) == result.iterations
    assert result.best_cost == pytest.approx(min(result.costs))


def test_respects_bounds_and_finds_boundary_minimum():
    low, high = bounds(2)
    rng = high - low
    target = low + rng * FRACTIONS
    target[0, 0] = -20.0  # x below its bound 0
    target[1, 2] = 0.5  # l above its bound 0.15
    seen = []
    opt = make(2, elites=20, max_iterations=30)
    result = opt.optimize(quadratic(target, rng), callback=lambda i, c, v: seen.append(c.clone()))
    scored = torch.cat(seen)
    assert (scored >= low).all() and (scored <= high).all()
    assert float(result.best[0, 0]) == pytest.approx(0.0, abs=0.02 * 50)
    assert float(result.best[1, 2]) == pytest.approx(0.15, abs=0.02 * 0.14)


def test_nan_costs_never_become_elites():
    low, high = bounds(1)
    rng = high - low
    target = low + rng * FRACTIONS[:1]
    base = quadratic(target, rng)
    wall = 0.5 * 50  # every candidate with x < 25, where the minimum lies (x* = 15), is NaN

    def cost(c: torch.Tensor) -> torch.Tensor:
        v = base(c)
        return torch.where(c[:, 0, 0] < wall, torch.full_like(v, float("nan")), v)

    nan_fraction = []

    def watch(i, c, v):
        nan_fraction.append(float(v.isnan().float().mean()))

    result = make(1).optimize(cost, callback=watch)
    assert nan_fraction[0] > 0.3  # the uniform start really put many candidates in the NaN half
    assert float(result.best[0, 0]) >= wall and result.best_cost == result.best_cost
    assert float(result.mean[0, 0]) >= wall  # a fit to finite elites only stays right of the wall
    assert float(result.mean[0, 0]) == pytest.approx(wall, abs=0.05 * 50)


def test_all_nan_raises():
    with pytest.raises(RuntimeError, match="NaN"):
        make(1).optimize(lambda c: torch.full((c.shape[0],), float("nan")))


def test_same_seed_same_plan_different_seed_different_samples():
    low, high = bounds(2)
    cost = quadratic(low + (high - low) * FRACTIONS, high - low)
    first, second, other = [], [], []
    r1 = make(2, seed=3).optimize(cost, callback=lambda i, c, v: first.append(c.clone()))
    r2 = make(2, seed=3).optimize(cost, callback=lambda i, c, v: second.append(c.clone()))
    make(2, seed=4).optimize(cost, callback=lambda i, c, v: other.append(c.clone()))
    assert torch.equal(r1.best, r2.best) and torch.equal(r1.mean, r2.mean)
    assert r1.costs == r2.costs and all(
        torch.equal(a, b) for a, b in zip(first, second, strict=True)
    )
    assert not torch.equal(first[0], other[0])


def test_warm_start_converges_faster_than_cold():
    low, high = bounds(1)
    rng = high - low
    target = low + rng * FRACTIONS[:1]
    cost = quadratic(target, rng)
    cold = [make(1, seed=s).optimize(cost) for s in range(3)]
    warm = [make(1, seed=s).optimize(cost, x0=target) for s in range(3)]
    assert all(r.converged for r in warm)
    assert sum(r.iterations for r in warm) < sum(r.iterations for r in cold)


def test_reset_clears_warm_start():
    low, high = bounds(1)
    cost = quadratic(low + (high - low) * FRACTIONS[:1], high - low)
    gen = torch.Generator()
    opt = CEMOptimizer(CEMConfig(warm_start=True), low, high, gen)
    opt.optimize(cost)
    gen.manual_seed(7)
    warm_first = []
    opt.optimize(cost, callback=lambda i, c, v: warm_first.append(c.clone()))
    opt.reset()
    gen.manual_seed(7)
    reset_first = []
    opt.optimize(cost, callback=lambda i, c, v: reset_first.append(c.clone()))
    fresh_first = []
    fresh = CEMOptimizer(CEMConfig(warm_start=True), low, high, torch.Generator().manual_seed(7))
    fresh.optimize(cost, callback=lambda i, c, v: fresh_first.append(c.clone()))
    assert torch.equal(reset_first[0], fresh_first[0])
    assert not torch.equal(warm_first[0], fresh_first[0])


def test_gaussian_kl():
    g = torch.Generator().manual_seed(0)
    a = torch.randn(5, 5, generator=g, dtype=torch.float64)
    cov = a @ a.T + torch.eye(5, dtype=torch.float64)
    mean = torch.randn(5, generator=g, dtype=torch.float64)
    assert float(gaussian_kl(mean, cov, mean, cov)) == pytest.approx(0.0, abs=1e-10)
    # 1-D check against the textbook formula: ln(s2/s1) + (s1^2 + (m1-m2)^2) / (2 s2^2) - 1/2.
    one = torch.ones(1, dtype=torch.float64)
    kl = gaussian_kl(0 * one, 4 * one[:, None], 1 * one, 1 * one[:, None])
    assert float(kl) == pytest.approx(-0.6931471805599453 + (4 + 1) / 2 - 0.5)


def test_score_one_at_a_time_matches_batched():
    low, high = bounds(2)
    cost = quadratic(low + (high - low) * FRACTIONS, high - low)
    cands = low + (high - low) * torch.rand(10, 2, 4, generator=torch.Generator().manual_seed(1))
    single = score_one_at_a_time(lambda c: cost(c[None])[0], cands)
    torch.testing.assert_close(single, cost(cands).double())


def test_shift_warm_start():
    low, high = bounds(3)
    mean = low + (high - low) * torch.tensor([[0.1] * 4, [0.2] * 4, [0.3] * 4])
    shifted = shift_warm_start(mean, low, high)
    torch.testing.assert_close(shifted, torch.stack([mean[1], mean[2], mean[2]]))
    one = mean[:1]
    torch.testing.assert_close(shift_warm_start(one, low[:1], high[:1]), one)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"elites": 101}, "elites"),
        ({"population": 0}, "population"),
        ({"kl_threshold": 0.0}, "kl_threshold"),
    ],
)
def test_config_validation_names_field(overrides, field):
    with pytest.raises(ValueError, match=field):
        CEMConfig(**overrides)
