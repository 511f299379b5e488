"""A generic batched cross-entropy method over boxed action sequences (docs/design.md, Planner).

This module knows nothing of ropes: it minimises any cost over sequences of shape H x A inside
[lower, upper], some of whose dimensions may be angles (`periodic`: wrapped, never clipped). The
rope-specific parts (the costs to the goal mask, grasp points on the rope) live in `rope_cost`
and reach the optimiser as `cost_fn` and a `SampleConstraint`.

Algorithm 1 of the paper: Q = uniform over the bounds; repeat { sample N from Q, score, keep the
K lowest, fit a multivariate normal Q' to them; stop when KL(Q' || Q) < threshold, else Q = Q' }.
Internally everything runs in box-normalised coordinates z = (u - lower) / (upper - lower), in
float64, so one covariance regulariser and one KL threshold suit dimensions of any unit (pixels,
metres, radians); KL is invariant under this affine map, so the stopping rule is unchanged.

Periodic dimensions have period 1 in those coordinates. A sample is wrapped into [0, 1); the
elites are unwrapped around their circular mean before the normal is fitted, so a cluster that
straddles the seam (theta near 0 and near 2 pi) fits as one narrow Gaussian, not a wide one.

A constraint (e.g. "the first grasp point lies on the rope") shapes the search as Algorithm 1
intends: the uniform first iteration comes from the constraint's own sampler (uniform over the
feasible set), and later samples that are infeasible are redrawn from the same Gaussian, up to
`CEMConfig.max_resamples` times; only the few still infeasible after that are repaired.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import torch
from torch import Tensor

CostFn = Callable[[Tensor], Tensor]
Callback = Callable[[int, Tensor, Tensor], None]


class SampleConstraint(Protocol):
    """A feasible set for candidates N x H x A (raw units), known to the optimiser by sampling.

    initial(uniform, generator): the first iteration's candidates, given N uniform ones to
        change where the set asks for it (e.g. grasp points drawn uniformly over rope pixels).
    feasible(candidates): bool, shape N.
    repair(candidates, generator): candidates made feasible, for those the resampling missed.
    """

    def initial(self, uniform: Tensor, generator: torch.Generator) -> Tensor: ...

    def feasible(self, candidates: Tensor) -> Tensor: ...

    def repair(self, candidates: Tensor, generator: torch.Generator) -> Tensor: ...


@dataclass
class CEMConfig:
    """Settings of the cross-entropy method; defaults are the paper's where it gives them."""

    population: int = 100
    """Candidates N sampled per iteration (the paper's Algorithm 1: N = 100)."""
    elites: int = 50
    """Lowest-cost candidates K the next Gaussian is fitted to (Algorithm 1: K = 50)."""
    max_iterations: int = 20
    """Safety cap on iterations (the paper gives none); the KL stop usually ends a 4-D search
    (H = 1) well before it, so the cap rarely binds there."""
    kl_threshold: float = 0.1
    """Stop when KL(Q_new || Q_old) < this (Algorithm 1; the paper gives no value). 0.1 nats is
    above the noise of refitting 50 elites in 4 dimensions near convergence (a few 0.01) and
    below one shrinking step (about 0.6 when the variance drops to 40 %). KL noise grows with
    the dimension H * A, so raise it for long horizons."""
    cov_reg: float = 1e-4
    """Added to the diagonal of every fitted covariance, in units of the squared bound range
    (std floor about 1 % of each range: 0.5 px, 1.4 mm, 0.06 rad for rope actions); keeps the
    Cholesky factor defined when elites are (near) collinear or fewer than H * A."""
    init_std_frac: float = 0.1
    """Std of the first Gaussian when warm-started, as a fraction of each bound range (a uniform
    over the box has 1 / sqrt(12) = 0.29); a warm start already points near the answer."""
    alpha: float = 0.0
    """Momentum: Q_new = alpha * Q_old + (1 - alpha) * fit, for mean and covariance alike."""
    warm_start: bool = False
    """When True and `optimize` gets no x0, start from the shifted mean of the previous call
    (receding horizon, TD-MPC2 style); `reset()` forgets it."""
    max_resamples: int = 10
    """Rounds of redrawing infeasible samples from the same Gaussian (rejection sampling, as
    Algorithm 1 intends) before the rest are repaired by the constraint. With the Gaussian
    pulled off the rope, redrawing leaves only a small share of the draws to repair, where
    without it most would be (tests/planning/test_sampling_costs.py)."""

    def __post_init__(self) -> None:
        if not isinstance(self.max_resamples, int) or self.max_resamples < 0:
            raise ValueError(
                f"CEMConfig.max_resamples must be an integer >= 0, got {self.max_resamples!r}"
            )
        for name in ("population", "elites", "max_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"CEMConfig.{name} must be a positive integer, got {value!r}")
        if self.elites > self.population:
            raise ValueError(
                f"CEMConfig.elites={self.elites} must not exceed population={self.population}"
            )
        for name in ("kl_threshold", "cov_reg", "init_std_frac"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"CEMConfig.{name} must be positive, got {value!r}")
        if not 0.0 <= self.alpha < 1.0:
            raise ValueError(f"CEMConfig.alpha must be in [0, 1), got {self.alpha!r}")


@dataclass
class CEMResult:
    """Outcome of one `CEMOptimizer.optimize` call (raw action units throughout)."""

    best: Tensor
    """Lowest-cost candidate scored over all iterations, shape H x A."""
    best_cost: float
    mean: Tensor
    """Mean of the last fitted Gaussian, shape H x A."""
    cov: Tensor
    """Covariance of the last fitted Gaussian over the flattened sequence, shape HA x HA."""
    iterations: int
    costs: list[float] = field(default_factory=list)
    """Best (lowest finite) cost of each iteration, one entry per iteration."""
    converged: bool = False
    """True when the KL stop fired before max_iterations."""


def gaussian_kl(mean_p: Tensor, cov_p: Tensor, mean_q: Tensor, cov_q: Tensor) -> Tensor:
    """KL(P || Q) between multivariate normals in closed form (nats).

    mean_*: shape D; cov_*: shape D x D, symmetric positive definite. Returns a scalar tensor:
    0.5 * [tr(Sq^-1 Sp) + (mq - mp)^T Sq^-1 (mq - mp) - D + ln det Sq - ln det Sp].
    """
    chol_q = torch.linalg.cholesky(cov_q)
    chol_p = torch.linalg.cholesky(cov_p)
    d = mean_p.shape[-1]
    trace = torch.cholesky_solve(cov_p, chol_q).diagonal().sum()
    diff = (mean_q - mean_p).unsqueeze(-1)
    maha = (diff * torch.cholesky_solve(diff, chol_q)).sum()
    logdet_q = 2.0 * chol_q.diagonal().log().sum()
    logdet_p = 2.0 * chol_p.diagonal().log().sum()
    return 0.5 * (trace + maha - d + logdet_q - logdet_p)


def circular_mean(z: Tensor) -> Tensor:
    """Circular mean of values with period 1 along dim 0 (shape K x D -> D), in [0, 1)."""
    angle = 2 * torch.pi * z
    mean = torch.atan2(angle.sin().mean(dim=0), angle.cos().mean(dim=0)) / (2 * torch.pi)
    mean = mean % 1.0  # -1e-17 % 1.0 is 1.0 in floating point: fold it back to 0
    return torch.where(mean >= 1.0, torch.zeros_like(mean), mean)


def unwrap_around(z: Tensor, centre: Tensor) -> Tensor:
    """Shift values of period 1 by whole periods into [centre - 0.5, centre + 0.5)."""
    return centre + (z - centre + 0.5) % 1.0 - 0.5


def shift_warm_start(mean: Tensor, lower: Tensor, upper: Tensor) -> Tensor:
    """Receding-horizon warm start: drop the first step and repeat the last (TD-MPC2 style).

    mean, lower, upper: shape H x A. Returns shape H x A, clamped to the bounds. For H = 1 the
    only step is both the first and the last, so the mean comes back unchanged.
    """
    shifted = torch.cat([mean[1:], mean[-1:]], dim=0)
    return torch.clamp(shifted, lower.to(shifted), upper.to(shifted))


def score_one_at_a_time(
    cost_fn_single: Callable[[Tensor], Tensor | float], candidates: Tensor
) -> Tensor:
    """Score N candidates (shape N x H x A) by calling a single-candidate cost in a Python loop.

    cost_fn_single takes shape H x A and returns a scalar. This is the reference planner's mode
    (one model call per candidate) and exists only to measure the batched path against it; never
    use it inside the planner. Returns costs, shape N, float64.
    """
    return torch.tensor(
        [float(cost_fn_single(c)) for c in candidates],
        dtype=torch.float64,
        device=candidates.device,
    )


class CEMOptimizer:
    """Batched CEM over sequences of shape H x A inside [lower, upper] (mbrl-lib style interface).

    One `cost_fn` call per iteration on all N candidates; samples outside the box are clipped to
    it, not resampled: clipping is bounded in time and puts mass on the boundary, where the
    optimum of a boxed problem often lies. Periodic dimensions (angles) are wrapped instead.
    The random stream comes only from `generator`.
    """

    def __init__(
        self,
        config: CEMConfig,
        lower: Tensor,
        upper: Tensor,
        generator: torch.Generator | None = None,
        device: torch.device | str = "cpu",
        periodic: Tensor | None = None,
    ) -> None:
        """lower, upper: shape H x A (their dtype is the candidates' dtype).

        generator: the only source of randomness; it must live on `device`. None -> a new one
        seeded 0, so that runs are reproducible by default. periodic: bool, shape H x A (or A,
        broadcast over H): dimensions whose [lower, upper) is one period, e.g. an angle in
        [0, 2 pi); None -> none.
        """
        self.config = config
        self.device = torch.device(device)
        lower = torch.as_tensor(lower, device=self.device)
        upper = torch.as_tensor(upper, device=self.device)
        if lower.ndim != 2 or lower.shape != upper.shape:
            raise ValueError(
                f"lower and upper must both have shape H x A, got {tuple(lower.shape)} "
                f"and {tuple(upper.shape)}"
            )
        if not (upper > lower).all():
            idx = tuple(int(i) for i in torch.nonzero(~(upper > lower))[0])
            raise ValueError(
                f"upper must exceed lower everywhere; at {idx}: {lower[idx]} >= {upper[idx]}"
            )
        self.dtype = lower.dtype if lower.is_floating_point() else torch.float32
        self.lower, self.upper = lower.to(self.dtype), upper.to(self.dtype)
        self.shape = tuple(lower.shape)
        self.dim = lower.numel()
        # Normalised-coordinate maps, float64: z = (u - low) / range.
        self._low = self.lower.double().reshape(-1)
        self._range = (self.upper.double() - self.lower.double()).reshape(-1)
        if generator is None:
            generator = torch.Generator(device=self.device).manual_seed(0)
        self.generator = generator
        if periodic is None:
            periodic = torch.zeros(self.shape, dtype=torch.bool)
        periodic = torch.as_tensor(periodic, dtype=torch.bool, device=self.device)
        self.periodic = periodic.expand(self.shape).reshape(-1).clone()  # shape D
        self._previous_mean: Tensor | None = None

    def reset(self) -> None:
        """Forget the previous solution, so the next call starts cold (or from its own x0)."""
        self._previous_mean = None

    def _into_box(self, z: Tensor) -> Tensor:
        """Unit coordinates into the unit box: periodic dimensions wrapped, the others clipped."""
        return torch.where(self.periodic, z % 1.0, z.clamp(0.0, 1.0))

    def _to_raw(self, z: Tensor) -> Tensor:
        u = (self._low + self._into_box(z) * self._range).to(self.dtype)
        return torch.clamp(u.reshape(-1, *self.shape), self.lower, self.upper)  # after rounding

    def _to_unit(self, u: Tensor) -> Tensor:
        return self._into_box((u.double().reshape(u.shape[0], -1) - self._low) / self._range)

    def _draw(self, n: int, mean: Tensor | None, chol: Tensor | None) -> Tensor:
        """n samples in unit coordinates, shape n x D: uniform if mean is None, else normal."""
        opts = {"generator": self.generator, "device": self.device, "dtype": torch.float64}
        if mean is None:
            return torch.rand(n, self.dim, **opts)
        return self._into_box(mean + torch.randn(n, self.dim, **opts) @ chol.T)

    def _sample(
        self, mean: Tensor | None, chol: Tensor | None, constraint: SampleConstraint | None
    ) -> Tensor:
        """The population in raw units, shape N x H x A, feasible under `constraint`."""
        candidates = self._to_raw(self._draw(self.config.population, mean, chol))
        if constraint is None:
            return candidates
        if mean is None:
            candidates = constraint.initial(candidates, self.generator)
        else:
            for _ in range(self.config.max_resamples):
                miss = ~constraint.feasible(candidates)
                n_miss = int(miss.sum())
                if n_miss == 0:
                    break
                candidates[miss] = self._to_raw(self._draw(n_miss, mean, chol))
        miss = ~constraint.feasible(candidates)
        if miss.any():
            candidates[miss] = constraint.repair(candidates[miss], self.generator)
        return torch.clamp(candidates, self.lower, self.upper)

    def _fit(
        self, elites: Tensor, mean: Tensor | None, cov: Tensor | None
    ) -> tuple[Tensor, Tensor]:
        """Maximum-likelihood normal of the elites (shape K x D, unit box), regularised.

        With momentum alpha > 0 it is blended with the previous Gaussian; after a uniform start
        there is no previous Gaussian to blend with.
        """
        cfg = self.config
        if self.periodic.any():  # unwrap each angle around the elites' circular mean
            centre = circular_mean(elites)
            if mean is not None:  # the same period as the previous mean, for KL and momentum
                centre = unwrap_around(centre, mean)
            elites = torch.where(self.periodic, unwrap_around(elites, centre), elites)
        new_mean = elites.mean(dim=0)
        centred = elites - new_mean
        eye = torch.eye(self.dim, dtype=torch.float64, device=self.device)
        new_cov = centred.T @ centred / elites.shape[0] + eye * cfg.cov_reg
        if mean is not None and cfg.alpha > 0:
            new_mean = cfg.alpha * mean + (1 - cfg.alpha) * new_mean
            new_cov = cfg.alpha * cov + (1 - cfg.alpha) * new_cov
        return new_mean, new_cov

    def optimize(
        self,
        cost_fn: CostFn,
        x0: Tensor | None = None,
        callback: Callback | None = None,
        constraint: SampleConstraint | None = None,
    ) -> CEMResult:
        """Minimise cost_fn over the box.

        cost_fn: candidates shape N x H x A -> costs shape N (lower is better); NaN and +-inf
            rank as the worst and never become elites.
        x0: shape H x A; the first iteration samples N(x0, (init_std_frac * range)^2) instead of
            the uniform. None -> uniform, or the shifted previous mean if config.warm_start.
        callback(iteration, candidates N x H x A, costs N): called after each scoring.
        constraint: the feasible set (see `SampleConstraint`): the uniform first iteration is
            its `initial`, later infeasible draws are redrawn, then repaired; None -> the box.
        """
        cfg = self.config
        if x0 is None and cfg.warm_start and self._previous_mean is not None:
            x0 = shift_warm_start(self._previous_mean, self.lower, self.upper)
        mean = cov = chol = None  # the unit-box Gaussian Q; None while Q is the uniform
        if x0 is not None:
            eye = torch.eye(self.dim, dtype=torch.float64, device=self.device)
            if tuple(x0.shape) != self.shape:
                raise ValueError(f"x0 must have shape {self.shape}, got {tuple(x0.shape)}")
            mean = self._to_unit(x0.to(self.device).unsqueeze(0))[0]
            cov = eye * cfg.init_std_frac**2
            chol = eye * cfg.init_std_frac
        best, best_cost, history, converged = None, float("inf"), [], False
        iteration = 0
        while iteration < cfg.max_iterations:
            candidates = self._sample(mean, chol, constraint)  # shape N x H x A
            z = self._to_unit(candidates)  # shape N x D
            costs = torch.as_tensor(cost_fn(candidates), device=self.device)
            if costs.shape != (cfg.population,):
                raise ValueError(
                    f"cost_fn must return shape ({cfg.population},), got {tuple(costs.shape)}"
                )
            if callback is not None:
                callback(iteration, candidates, costs)
            iteration += 1
            # Non-finite costs become +inf, and are then excluded from the elites outright.
            finite = torch.isfinite(costs)
            n_finite = int(finite.sum())
            if n_finite == 0:
                raise RuntimeError(
                    f"CEM iteration {iteration - 1}: all {cfg.population} costs are NaN or inf"
                )
            ranked = torch.where(
                finite, costs.double(), torch.full_like(costs, float("inf"), dtype=torch.float64)
            )
            order = torch.argsort(ranked, stable=True)[: min(cfg.elites, n_finite)]
            it_best = float(ranked[order[0]])
            history.append(it_best)
            if it_best < best_cost:
                best_cost, best = it_best, candidates[order[0]].clone()
            new_mean, new_cov = self._fit(z[order], mean, cov)
            # No stop after a uniform start: a Gaussian's KL to a bounded uniform is infinite.
            stop = (
                mean is not None
                and float(gaussian_kl(new_mean, new_cov, mean, cov)) < cfg.kl_threshold
            )
            mean, cov = new_mean, new_cov
            chol = torch.linalg.cholesky(cov)
            if stop:
                converged = True
                break
        raw_mean = self._to_raw(mean.unsqueeze(0))[0]
        scale = self._range.unsqueeze(0)
        raw_cov = (cov * scale * scale.T).to(self.dtype)  # D cov D with D = diag(range)
        self._previous_mean = raw_mean.clone()
        return CEMResult(
            best=best,
            best_cost=best_cost,
            mean=raw_mean,
            cov=raw_cov,
            iterations=iteration,
            costs=history,
            converged=converged,
        )
