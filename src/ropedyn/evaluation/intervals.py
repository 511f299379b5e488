"""95% intervals that resample whole episodes (a cluster bootstrap).

Windows of one episode share most of their frames (neighbouring ten-step windows share nine
steps), so they are not independent draws: an interval that treats each window as one is too
narrow. Here every resample draws the file's episodes with replacement, each drawn episode
bringing all of its windows, and the statistic (a mean per step) is recomputed; the interval is
the 2.5th and 97.5th percentiles over `RESAMPLES` resamples from a fixed seed.
"""

from __future__ import annotations

import numpy as np

RESAMPLES = 1000
"""Bootstrap resamples per interval."""
SEED = 0
"""The bootstrap's one seed: the same windows give the same intervals."""


def episode_intervals(
    values: np.ndarray, episodes: np.ndarray, resamples: int = RESAMPLES, seed: int = SEED
) -> list[list[float] | None]:
    """Per column of `values` (N x k; NaN left out), the 95% interval [low, high] of its mean
    under resampling the episodes (N,) its rows belong to; None where fewer than two episodes
    have a finite value."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    episodes = np.asarray(episodes)
    if episodes.shape != (values.shape[0],):
        raise ValueError(
            f"episodes must have one entry per row of values ({values.shape[0]}), "
            f"got shape {episodes.shape}"
        )
    if resamples < 1:
        raise ValueError(f"resamples must be at least 1, got {resamples}")
    labels, index = np.unique(episodes, return_inverse=True)
    rng = np.random.default_rng(seed)
    # how many times each episode is drawn in each resample: R x E
    counts = rng.multinomial(len(labels), np.full(len(labels), 1.0 / len(labels)), resamples)
    weights = counts[:, index].astype(np.float64)  # R x N
    out: list[list[float] | None] = []
    for column in values.T:
        finite = np.isfinite(column)
        if len(np.unique(index[finite])) < 2:
            out.append(None)
            continue
        w = weights[:, finite]
        total = w.sum(axis=1)
        means = (w @ column[finite])[total > 0] / total[total > 0]
        low, high = np.percentile(means, [2.5, 97.5])
        out.append([float(low), float(high)])
    return out
