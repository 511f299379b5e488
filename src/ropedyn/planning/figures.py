"""The planning overlay figure: actions drawn on x(t), beside the true, predicted and simulated
next masks. Drawn from arrays the trials already produced (no model or simulator here)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ropedyn.atomic import save_figure_atomic
from ropedyn.camera import Camera
from ropedyn.plotting import set_margins
from ropedyn.sim.config import SimConfig

TRUE_COLOUR, PLAN_COLOUR = "tab:blue", "tab:red"


def pixels_per_metre(camera: dict | None) -> float:
    """Image pixels per metre of table at the image centre, from two projected table points.

    The camera is oblique, so the scale varies over the image; the centre's is a fair single
    number for drawing drag lengths. camera None (data without a camera, e.g. the reference
    layout) -> the simulator's default camera.
    """
    cam = Camera.from_config(SimConfig()) if camera is None else Camera.from_dict(camera)
    centre = cam.backproject(np.array(cam.centre))  # table point under the image centre
    half = np.array([0.025, 0.0, 0.0])  # 5 cm along world x, i.e. along image x
    a, b = cam.project(np.stack([centre - half, centre + half]))
    return float(np.linalg.norm(b - a) / 0.05)


def arrow_delta(action: np.ndarray, ppm: float) -> tuple[float, float]:
    """Image displacement (dx, dy) in pixels of the drag of u = (x, y, l, theta).

    Image x is world x and image y is world -y, so theta (from world +x towards +y) turns
    clockwise on screen.
    """
    _, _, length, theta = np.asarray(action, dtype=np.float64)
    return length * ppm * np.cos(theta), -length * ppm * np.sin(theta)


@dataclass
class OverlayCase:
    label: str
    current: np.ndarray  # 50 x 50, x(t)
    true_next: np.ndarray  # 50 x 50, x(t+1)
    predicted: np.ndarray  # 50 x 50 probabilities under the planned action
    true_action: np.ndarray  # (4,)
    planned_action: np.ndarray  # (4,)
    simulated: np.ndarray | None = None  # 50 x 50, the planned action executed


def _show(ax, image: np.ndarray, title: str) -> None:
    # extent puts pixel (r, c) on [c, c + 1) x [r, r + 1), the action's pixel coordinates
    ax.imshow(image, cmap="gray", vmin=0, vmax=1, extent=(0, 50, 50, 0), interpolation="nearest")
    ax.set_title(title, fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def _arrow(ax, action: np.ndarray, ppm: float, colour: str, label: str) -> None:
    dx, dy = arrow_delta(action, ppm)
    x, y = float(action[0]), float(action[1])
    ax.annotate(
        "",
        xy=(x + dx, y + dy),
        xytext=(x, y),
        arrowprops={"arrowstyle": "->", "color": colour, "lw": 1.5},
    )
    ax.plot([x], [y], "o", color=colour, ms=3, label=label)


def overlay_figure(cases: list[OverlayCase], ppm: float, path: str | Path) -> Path:
    """One row per case: x(t) with both actions, true x(t+1), predicted x(t+1), and the
    simulated result of the planned action when any case has one. Saved as PNG at `path`."""
    if not cases:
        raise ValueError("overlay_figure needs at least one case")
    with_sim = any(c.simulated is not None for c in cases)
    cols = 4 if with_sim else 3
    fig = Figure(figsize=(2.2 * cols, 2.3 * len(cases)))
    axes = fig.subplots(len(cases), cols, squeeze=False)
    set_margins(fig, left=0.1, right=0.1, top=0.3, bottom=0.1, wspace=0.1, hspace=0.2)
    for row, case in zip(axes, cases, strict=True):
        _show(row[0], case.current, f"{case.label}: x(t)")
        _arrow(row[0], case.true_action, ppm, TRUE_COLOUR, "true action")
        _arrow(row[0], case.planned_action, ppm, PLAN_COLOUR, "planned")
        row[0].set_xlim(0, 50)
        row[0].set_ylim(50, 0)
        _show(row[1], case.true_next, "true x(t+1) (goal)")
        _show(row[2], case.predicted, "predicted x(t+1), planned")
        if with_sim:
            sim = case.simulated if case.simulated is not None else np.zeros((50, 50))
            _show(row[3], sim, "simulated, planned action")
    axes[0, 0].legend(loc="lower left", fontsize=6, framealpha=0.7)
    return save_figure_atomic(fig, path)


EPISODE_COLUMNS = 6


def episode_figure(
    episode, start_mask: np.ndarray, goal_mask: np.ndarray, ppm: float, label: str, path
) -> Path:
    """A multi-step episode (`goals.Episode`): the start, then the rope after each action, each
    panel showing the action executed from it (red), with the goal's outline; the goal last.
    Long episodes wrap onto several rows."""
    panels = [(start_mask, "start")]
    panels += [(m, f"after {j + 1}") for j, m in enumerate(episode.masks)]
    panels.append((goal_mask, "goal"))
    cols = min(EPISODE_COLUMNS, len(panels))
    rows = -(-len(panels) // cols)
    fig = Figure(figsize=(1.9 * cols, 2.0 * rows + 0.3))
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    set_margins(fig, left=0.1, right=0.1, top=0.6, bottom=0.1, wspace=0.1, hspace=0.2)
    for j, ax in enumerate(axes):
        if j >= len(panels):
            ax.axis("off")
            continue
        mask, title = panels[j]
        if j < len(panels) - 1:
            score = episode.start if j == 0 else episode.scores[j - 1]
            title += f": {100 * score['centreline_m']:.1f} cm"
        _show(ax, mask, title)
        centres = np.arange(50) + 0.5  # pixel (r, c) has its centre at (c + 0.5, r + 0.5)
        ax.contour(
            centres,
            centres,
            np.asarray(goal_mask, dtype=float),
            levels=[0.5],
            colors=TRUE_COLOUR,
            linewidths=0.6,
        )
        if j < len(episode.actions):
            _arrow(ax, episode.actions[j], ppm, PLAN_COLOUR, "executed")
        ax.set_xlim(0, 50)
        ax.set_ylim(50, 0)
    done = "reached" if episode.success_at is not None else "not reached"
    fig.suptitle(
        f"{label}: goal {done} after {episode.actions_taken} actions "
        "(blue: goal outline; centreline error per panel)",
        fontsize=8,
    )
    return save_figure_atomic(fig, path)


def success_figure(curves: dict[str, dict[str, dict]], path) -> Path:
    """Success rate against actions taken, one panel per goal distance k.

    curves: policy name -> k (str) -> plan.json's goal entry (success_curve, max_actions).
    """
    ks = sorted({k for by_k in curves.values() for k in by_k}, key=int)
    if not ks:
        raise ValueError("success_figure needs at least one goal distance")
    fig = Figure(figsize=(3.6 * len(ks), 3.0))
    axes = fig.subplots(1, len(ks), squeeze=False)[0]
    set_margins(fig, left=0.6, top=0.3, bottom=0.5, wspace=0.3)
    for ax, k in zip(axes, ks, strict=True):
        for name, by_k in curves.items():
            if k not in by_k:
                continue
            curve = by_k[k]["success_curve"]
            style = "--" if name in ("ground_truth", "random", "no_op") else "-"
            ax.plot(range(1, len(curve) + 1), curve, style, marker="o", ms=3, label=name)
        ax.set_title(f"goals {k} true actions away", fontsize=9)
        ax.set_xlabel("actions taken")
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return save_figure_atomic(fig, path)
