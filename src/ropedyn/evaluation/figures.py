"""Figures of the evaluation, drawn from result files and arrays, never from live models.

Uses matplotlib's object API (`matplotlib.figure.Figure`, saved through the Agg canvas), so no
pyplot state, no display and no global backend switch; matplotlib is imported only here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ropedyn.atomic import save_figure_atomic
from ropedyn.plotting import set_margins

LABELS = {
    "iou": "IoU (higher is better)",
    "chamfer_px": "Chamfer distance (px)",
    "mse": "pixel MSE",
    "bce": "pixel BCE",
    "centreline_m": "centreline error (m), non-empty predictions",
    "centreline_m_all": "centreline error (m), empty charged",
    "empty_fraction": "fraction of empty predictions",
}
_CELL = 0.9  # inches per mask image


def _save(fig: Figure, path: str | Path) -> Path:
    """Save the figure; returns the file written. A path without a suffix gets .png, which
    savefig would add unasked, so that callers name the file that is really there."""
    path = Path(path)
    if not path.suffix:
        path = path.with_name(path.name + ".png")
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    return save_figure_atomic(fig, path)


def _show(ax: Any, mask: np.ndarray) -> None:
    """One 50 x 50 mask (probabilities or 0/1), black background, no ticks (labels stay)."""
    ax.imshow(mask, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])


def draw_rollout(
    truth: np.ndarray,
    pred: np.ndarray,
    ious: Sequence[float],
    path: str | Path,
    title: str = "",
) -> Path:
    """Two rows: truth x(0..k), and x(0) followed by the predictions x_pred(1..k).

    truth: (k + 1) x 50 x 50; pred: k x 50 x 50 probabilities; ious: k values (step titles)."""
    k = len(pred)
    fig = Figure(figsize=(_CELL * (k + 1) + 0.6, 2 * _CELL + 0.9))
    axes = fig.subplots(2, k + 1, squeeze=False)
    set_margins(
        fig, left=0.35, right=0.1, top=0.6 if title else 0.3, bottom=0.1, wspace=0.1, hspace=0.3
    )
    for t in range(k + 1):
        _show(axes[0, t], truth[t])
        axes[0, t].set_title(f"t={t}", fontsize=8)
        _show(axes[1, t], truth[0] if t == 0 else pred[t - 1])
        axes[1, t].set_title("input" if t == 0 else f"IoU {ious[t - 1]:.2f}", fontsize=8)
    axes[0, 0].set_ylabel("truth", fontsize=8)
    axes[1, 0].set_ylabel("prediction", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def _curve(entry: dict[str, Any], metric: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Mean and std (None: no band) per step of one metrics.json entry; null -> NaN."""
    value = entry[metric]
    if isinstance(value, dict):
        return np.asarray(value["mean"], dtype=float), np.asarray(value["std"], dtype=float)
    return np.asarray(value, dtype=float), None  # a plain per-step list (empty_fraction)


def draw_metric_curves(metrics: dict[str, Any], path: str | Path) -> Path:
    """Each metric against the step, one subplot per metric, one line (mean +- std) per run
    and one dashed line per baseline.

    metrics: the content of metrics.json (`ropedyn evaluate`); missing values (null) are gaps;
    files without "baselines" are drawn with the runs alone."""
    entries = [(n, r, False) for n, r in metrics["runs"].items()]
    entries += [(n, b, True) for n, b in metrics.get("baselines", {}).items()]
    names = [m for m in LABELS if any(m in r for _, r, _ in entries)]
    cols = min(3, len(names))
    rows = math.ceil(len(names) / cols)
    fig = Figure(figsize=(4.0 * cols, 3.0 * rows))
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    set_margins(fig, left=0.55, top=0.65, bottom=0.5, wspace=0.25, hspace=0.5)
    for ax, metric in zip(axes, names, strict=False):
        for run, result, is_baseline in entries:
            if metric not in result:
                continue
            steps = np.asarray(result["steps"])
            mean, std = _curve(result, metric)
            style = {"color": "0.3", "linestyle": "--"} if is_baseline else {}
            (line,) = ax.plot(steps, mean, marker="o", markersize=3, label=run, **style)
            if std is not None:
                ax.fill_between(steps, mean - std, mean + std, color=line.get_color(), alpha=0.2)
        ax.set_title(LABELS[metric], fontsize=9)
        ax.set_xlabel("prediction step")
        ax.grid(alpha=0.3)
    for ax in axes[len(names) :]:
        ax.set_visible(False)
    axes[0].legend(fontsize=8)
    split = metrics.get("data", {}).get("split", "")
    n = metrics.get("data", {}).get("n_windows", "")
    fig.suptitle(f"multi-step prediction, split {split!r}, {n} windows (mean +- std)", fontsize=10)
    return _save(fig, path)


def montage(tiles: np.ndarray, gap: int = 3) -> np.ndarray:
    """Tiles R x C x h x w -> one image (R h + (R-1) gap) x (C w + (C-1) gap), NaN in the gaps."""
    r, c, h, w = tiles.shape
    out = np.full((r * (h + gap) - gap, c * (w + gap) - gap), np.nan)
    for i in range(r):
        for j in range(c):
            out[i * (h + gap) : i * (h + gap) + h, j * (w + gap) : j * (w + gap) + w] = tiles[i, j]
    return out


def draw_comparison(
    truth: np.ndarray,
    preds: np.ndarray,
    names: Sequence[str],
    path: str | Path,
    case_labels: Sequence[str] | None = None,
) -> Path:
    """Rows t = 0..k; per case a column group: truth, then each run in the order given.

    truth: C x (k + 1) x 50 x 50 (C cases); preds: R x C x k x 50 x 50 (R runs, probabilities;
    `ropedyn evaluate` passes its runs and then its baselines, such as `copy`).
    Row 0 shows x(0), the input every prediction starts from. Each group is one image (a
    montage with blue gaps), which draws far faster than an axes per mask."""
    n_cases, k1, h, w = truth.shape
    columns = ["truth", *names]
    fig = Figure(figsize=(n_cases * len(columns) * _CELL + 1.0, k1 * _CELL + 1.0))
    axes = np.atleast_1d(fig.subplots(1, n_cases, squeeze=False)[0])
    cmap = colormaps["gray"].with_extremes(bad="#6b9bd1")  # gaps: blue, unlike any mask
    gap = 3
    for c, ax in enumerate(axes):
        tiles = np.empty((k1, len(columns), h, w))
        tiles[:, 0] = truth[c]
        tiles[0, 1:] = truth[c, 0]
        tiles[1:, 1:] = np.moveaxis(preds[:, c], 0, 1)  # k x R x h x w
        ax.imshow(montage(tiles, gap), cmap=cmap, vmin=0.0, vmax=1.0, interpolation="nearest")
        ax.xaxis.tick_top()
        ax.set_xticks(np.arange(len(columns)) * (w + gap) + w / 2 - 0.5, columns, fontsize=8)
        ax.set_yticks(np.arange(k1) * (h + gap) + h / 2 - 0.5, [f"t={t}" for t in range(k1)])
        ax.tick_params(length=0, labelsize=8, labelleft=c == 0)
        for spine in ax.spines.values():
            spine.set_visible(False)
        if case_labels is not None:
            ax.set_xlabel(case_labels[c], fontsize=9)
    set_margins(fig, left=0.5, right=0.1, top=0.4, bottom=0.4, wspace=0.05)
    return _save(fig, path)
