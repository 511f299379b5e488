"""Rigid copies of simulated episodes: the same rope motions, turned and moved on the table.

A rope dragged over a flat table with isotropic friction moves the same way when the whole scene
is turned about the table normal or slid along the table: the physics has no preferred direction
or place on the table. So an episode whose centrelines are all turned by one angle phi about a
vertical axis and moved by one offset t, then drawn through the same camera by the simulator's
own rasteriser, is an episode the simulator could have produced. Unlike shifting or mirroring the
image vertically, which the oblique camera does not allow (docs/studies/copy-baseline.md), these
copies are exact: their masks are the simulator's masks of the moved rope, and their actions
follow it.
The grasp pixel is back-projected onto the plane of the rope's axis, moved, and projected again.
theta turns by phi, and l does not change.

A copy is kept only where the simulator would have kept it: every centreline vertex of every
frame stays `view_margin_px` inside the image (the rule that ends a simulated episode), and
every valid action's grasp pixel stays inside the action bounds. (phi, t) is drawn until one
fits, up to `max_tries`. An episode that fits nowhere after that gets fewer copies, and the count
is reported. Needs the file's centrelines, camera and simulator settings, which simulated files
carry and imported reference data does not.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ropedyn.actions import ACTION_HIGH, ACTION_LOW, wrap_angle
from ropedyn.camera import Camera
from ropedyn.data.format import DatasetError, RopeData

TRANSLATION_M = 0.1
"""Offsets t are drawn uniformly from [-0.1, 0.1] m on both table axes, about a sixth of the
view's width: a copy stays near where the simulator put its rope, so copies keep the data's
spread of positions (and of perspective) while the turn gives every shape every heading."""


@dataclass(frozen=True)
class RigidCopies:
    data: RopeData | None
    """The copies as one dataset (no sim_states: the simulator's state is not moved), or None
    when no episode fits anywhere."""
    wanted: int
    """Copies asked for: copies per episode x episodes."""
    made: int
    """Copies made; wanted - made did not fit in the view after max_tries draws."""


def _check_episodes(data: RopeData, episodes: np.ndarray) -> None:
    bad = episodes[(episodes < 0) | (episodes >= data.n_episodes)]
    if bad.size:
        n = data.n_episodes
        raise DatasetError(f"episode {int(bad[0])} is not in a dataset of {n} episodes")


def select_episodes(data: RopeData, episodes: np.ndarray) -> RopeData:
    """The episodes `episodes` (indices, in that order) of `data` as a dataset of their own."""
    episodes = np.asarray(episodes, dtype=np.int64)
    if episodes.size == 0:
        raise DatasetError("select_episodes needs at least one episode")
    _check_episodes(data, episodes)
    ends = np.append(data.episode_starts[1:], data.n_frames)
    frames = np.concatenate([np.arange(data.episode_starts[e], ends[e]) for e in episodes])
    lengths = ends[episodes] - data.episode_starts[episodes]
    optional = {
        name: None if getattr(data, name) is None else getattr(data, name)[frames]
        for name in ("centrelines", "sim_states")
    }
    return RopeData(
        masks=data.masks[frames],
        actions=data.actions[frames],
        valid=data.valid[frames],
        episode_starts=np.concatenate([[0], np.cumsum(lengths)[:-1]]),
        source=data.source,
        seed=data.seed,
        settings=data.settings,
        camera=data.camera,
        **optional,
    )


def missing_for_copies(data: RopeData) -> str | None:
    """Why `data` cannot be copied ("this 'reference' dataset has no centrelines, camera"), or
    None: copies need the centrelines, the camera and the simulator settings of a simulated file.
    """
    sim = data.settings.get("sim") if isinstance(data.settings, dict) else None
    missing = [
        what
        for what, absent in (
            ("centrelines", data.centrelines is None),
            ("camera", data.camera is None),
            ("simulator settings (settings['sim'])", not isinstance(sim, dict)),
        )
        if absent
    ]
    return f"this {data.source!r} dataset has no {', '.join(missing)}" if missing else None


def _sim_settings(data: RopeData) -> dict:
    missing = missing_for_copies(data)
    if missing is not None:
        raise DatasetError(
            f"rigid copies need the rope's centrelines, the camera and the simulator settings of a "
            f"simulated file; {missing} (an imported reference dataset cannot be re-drawn: turn "
            "train.augment_world off)"
        )
    return data.settings["sim"]


@dataclass(frozen=True)
class RigidMotion:
    """Turn by phi (radians, anticlockwise seen from above) about `centre`, then move by `offset`
    (both (2,) metres on the table)."""

    phi: float
    centre: np.ndarray
    offset: np.ndarray

    def points(self, xy: np.ndarray) -> np.ndarray:
        """Table points (..., 2) -> the moved points (..., 2)."""
        c, s = math.cos(self.phi), math.sin(self.phi)
        rel = np.asarray(xy, dtype=np.float64) - self.centre
        x, y = rel[..., 0], rel[..., 1]
        turned = np.stack([c * x - s * y, s * x + c * y], axis=-1)
        return turned + self.centre + self.offset

    def centrelines(self, lines: np.ndarray) -> np.ndarray:
        """Centrelines (..., V, 3) -> moved (heights unchanged), float64."""
        moved = np.array(lines, dtype=np.float64)
        moved[..., :2] = self.points(moved[..., :2])
        return moved

    def actions(self, u: np.ndarray, camera: Camera, height: float) -> np.ndarray:
        """Actions (..., 4) -> the actions of the moved scene: the grasp pixel back-projected onto
        the plane z = height (the rope's axis), moved and projected; theta turned by phi."""
        u = np.array(u, dtype=np.float64)
        table = camera.backproject(u[..., :2], height)
        table[..., :2] = self.points(table[..., :2])
        u[..., :2] = camera.project(table)
        u[..., 3] = wrap_angle(u[..., 3] + self.phi)
        return u


def _inside(points: np.ndarray, low, high) -> bool:
    return bool(((points >= low) & (points <= high)).all())


def rigid_copies(
    data: RopeData,
    copies: int,
    seed: int,
    episodes: np.ndarray | None = None,
    max_tries: int = 64,
) -> RigidCopies:
    """`copies` rigid copies of each of `episodes` (default: all), drawn from `seed`.

    Copy j of episode e uses its own generator seeded (seed, e, j), so a copy does not change when
    other episodes are added or left out."""
    from ropedyn.sim.raster import MaskRasteriser  # loads the sim package (and MuJoCo) only here

    if isinstance(copies, bool) or not isinstance(copies, int) or copies < 0:
        raise ValueError(f"copies must be an integer >= 0, got {copies!r}")
    sim = _sim_settings(data)  # the file's own settings, read field by field as the file has them
    camera = Camera.from_dict(data.camera)
    height = float(sim["rope_radius"])
    margin = float(sim["view_margin_px"])
    raster = MaskRasteriser(
        camera,
        height,
        float(sim["mask_halfwidth"]),
        int(sim["supersample"]),
        float(sim["coverage_threshold"]),
    )
    episodes = np.arange(data.n_episodes) if episodes is None else np.asarray(episodes, np.int64)
    _check_episodes(data, episodes)
    ends = np.append(data.episode_starts[1:], data.n_frames)
    size = np.array([camera.width, camera.height], dtype=np.float64)
    parts: list[RopeData] = []
    for e in episodes:
        frames = np.arange(data.episode_starts[e], ends[e])
        lines = data.centrelines[frames].astype(np.float64)  # (n, V, 3)
        actions = data.actions[frames].astype(np.float64)
        valid = data.valid[frames]
        centre = lines[..., :2].reshape(-1, 2).mean(axis=0)
        for j in range(copies):
            rng = np.random.default_rng([seed, int(e), j])
            for _ in range(max_tries):
                motion = RigidMotion(
                    float(rng.uniform(0.0, 2.0 * math.pi)),
                    centre,
                    rng.uniform(-TRANSLATION_M, TRANSLATION_M, size=2),
                )
                moved = motion.centrelines(lines)
                if not _inside(camera.project(moved), margin, size - margin):
                    continue
                new_actions = actions.copy()
                new_actions[valid] = motion.actions(actions[valid], camera, height)
                if not _inside(new_actions[valid, :2], ACTION_LOW[:2], ACTION_HIGH[:2]):
                    continue
                new_actions[~valid, 3] = wrap_angle(actions[~valid, 3] + motion.phi)
                parts.append(
                    RopeData(
                        masks=np.stack([raster.rasterise(line) for line in moved]),
                        actions=new_actions.astype(np.float32),
                        valid=valid,
                        episode_starts=np.zeros(1, dtype=np.int64),
                        centrelines=moved.astype(np.float32),
                        source=data.source,
                        seed=data.seed,
                        settings=data.settings,
                        camera=data.camera,
                    )
                )
                break
    wanted = copies * len(episodes)
    return RigidCopies(RopeData.concat(parts) if parts else None, wanted, len(parts))


def with_rigid_copies(
    data: RopeData, episodes: np.ndarray, copies: int, seed: int
) -> tuple[RopeData, RigidCopies]:
    """Episodes `episodes` of `data` followed by `copies` rigid copies of each (no sim_states).

    The training split's data under `train.augment_world`: the copies are made from these
    episodes only, so none of them shows a validation or test episode."""
    base = dataclasses.replace(select_episodes(data, episodes), sim_states=None)
    made = rigid_copies(data, copies, seed, episodes)
    return (base if made.data is None else RopeData.concat([base, made.data])), made
