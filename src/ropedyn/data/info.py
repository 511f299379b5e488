"""A readable summary of a dataset file, or the same as JSON (`ropedyn info FILE`)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from ropedyn.actions import ACTION_NAMES
from ropedyn.data.format import FORMAT_VERSION, RopeData


def summarise(data: RopeData) -> dict[str, Any]:
    """Counts and statistics of a dataset, as plain JSON-ready values.

    transitions = frames - episodes (an episode of n frames has n - 1 transitions);
    valid_fraction = valid_transitions / transitions (0 when there are none).
    """
    lengths = data.episode_lengths()
    transitions = data.n_frames - data.n_episodes
    n_valid = int(data.valid.sum())
    valid_u = data.actions[data.valid].astype(np.float64)
    return {
        "source": data.source,
        "format_version": FORMAT_VERSION,
        "frames": data.n_frames,
        "transitions": transitions,
        "valid_transitions": n_valid,
        "valid_fraction": n_valid / transitions if transitions else 0.0,
        "episodes": data.n_episodes,
        "episode_length": {
            "min": int(lengths.min()),
            "mean": float(lengths.mean()),
            "max": int(lengths.max()),
        },
        "rope_pixels_mean": float(data.masks.sum(axis=(1, 2)).mean()),
        "valid_action_range": {
            name: [float(valid_u[:, j].min()), float(valid_u[:, j].max())] if n_valid else None
            for j, name in enumerate(ACTION_NAMES)
        },
        "seed": data.seed,
        "has_centrelines": data.centrelines is not None,
        "centreline_vertices": None if data.centrelines is None else data.centrelines.shape[1],
        "has_sim_states": data.sim_states is not None,
        "sim_state_size": None if data.sim_states is None else data.sim_states.shape[1],
        "camera": data.camera,
        "settings": data.settings,
    }


def _short(value: Any, width: int = 70) -> str:
    """One-line rendering of a setting or camera value, rounded and cut to `width`."""

    def rounded(v: Any) -> Any:
        if isinstance(v, float):
            return float(f"{v:.4g}")
        if isinstance(v, list):
            return [rounded(x) for x in v]
        if isinstance(v, dict):
            return {k: rounded(x) for k, x in v.items()}
        return v

    text = json.dumps(rounded(value))
    return text if len(text) <= width else text[: width - 3] + "..."


def format_summary(summary: dict[str, Any]) -> str:
    """The text `ropedyn info` prints for a `summarise` result (plus optional file keys)."""
    s = summary
    ep = s["episode_length"]
    cl, st = s["has_centrelines"], s["has_sim_states"]
    lines = []
    if "file" in s:
        kb = s["file_bytes"] / 1e3
        size = f"{kb / 1e3:.1f} MB" if kb >= 1e3 else f"{kb:.0f} kB"
        size += f", {s['compression'] or 'uncompressed'}"
        lines.append(f"file             {s['file']} ({size})")
    lines += [
        f"source           {s['source']}",
        f"format version   {s['format_version']}",
        f"frames           {s['frames']}",
        f"transitions      {s['transitions']}",
        f"valid            {s['valid_transitions']} of {s['transitions']} transitions "
        f"({100 * s['valid_fraction']:.1f}%)",
        f"episodes         {s['episodes']}, length min {ep['min']} / mean {ep['mean']:.1f} / "
        f"max {ep['max']} frames",
        f"rope pixels      {s['rope_pixels_mean']:.1f} per mask on average",
        f"seed             {s['seed'] if s['seed'] >= 0 else 'none'}",
        "centrelines      " + (f"yes, {s['centreline_vertices']} vertices" if cl else "no"),
        "sim states       " + (f"yes, size {s['sim_state_size']}" if st else "no"),
    ]
    for name, rng in s["valid_action_range"].items():
        if rng is not None:
            lines.append(f"action {name:<9} {rng[0]:.4g} .. {rng[1]:.4g} (valid rows)")
    if s["camera"] is None:
        lines.append("camera           none")
    else:
        lines.append("camera")
        lines += [f"  {key:<14} {_short(value)}" for key, value in s["camera"].items()]
    if s["settings"]:
        lines.append("settings")
        lines += [f"  {key:<14} {_short(value)}" for key, value in s["settings"].items()]
    return "\n".join(lines)
