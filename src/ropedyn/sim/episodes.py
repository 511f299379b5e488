"""One episode of random pick-and-drag actions, as arrays (docs/design.md, Simulator).

An episode starts from a random smooth rope and runs for `max_episode_actions` actions. The data
is the no-loop subset: an action that drives the rope out of view or makes it cross itself is
not recorded. Such actions are common (a random drag often passes the grasped point across
the rope), and ending the episode at each would leave episodes too short for ten-step
windows, so they are avoided in two bounded ways: a drag whose straight path crosses the rope or
ends outside the view is redrawn before it is simulated, and one that still loops the rope or
leaves the view is undone (the exact state is restored) and redrawn, up to `max_redraws` times;
after that the episode ends. Everything random is drawn from a generator seeded by
(seed, episode index), so an episode's content does not depend on which process makes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ropedyn.actions import ACTION_HIGH, ACTION_LOW, IMAGE_SIZE
from ropedyn.sim.geometry import point_segment_distance
from ropedyn.sim.rope import RopeSim


@dataclass
class Episode:
    masks: np.ndarray  # T+1 x 50 x 50 uint8
    actions: np.ndarray  # T+1 x 4 float32; the last row is zeros (no action from the last frame)
    valid: np.ndarray  # T+1 bool; the last entry is False
    centrelines: np.ndarray  # T+1 x V x 3 float32
    sim_states: np.ndarray  # T+1 x S float64

    @property
    def n_transitions(self) -> int:
        return len(self.masks) - 1

    def truncated(self, n_transitions: int) -> Episode:
        """The first n_transitions transitions of this episode."""
        k = n_transitions + 1
        actions, valid = self.actions[:k].copy(), self.valid[:k].copy()
        actions[-1], valid[-1] = 0.0, False
        return Episode(self.masks[:k], actions, valid, self.centrelines[:k], self.sim_states[:k])

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            f: getattr(self, f) for f in ("masks", "actions", "valid", "centrelines", "sim_states")
        }

    @classmethod
    def from_arrays(cls, arrays) -> Episode:
        return cls(
            **{
                f: np.asarray(arrays[f])
                for f in ("masks", "actions", "valid", "centrelines", "sim_states")
            }
        )


def episode_rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(index)])


def sample_action(rng: np.random.Generator, mask: np.ndarray, p_off_rope: float) -> np.ndarray:
    """A random action (4,): the grasp point on a random rope pixel, or uniform over the image."""
    rows, cols = np.nonzero(mask)
    if len(rows) == 0 or rng.random() < p_off_rope:
        x, y = rng.uniform(0, IMAGE_SIZE, size=2)
    else:
        j = rng.integers(len(rows))
        x, y = cols[j] + rng.random(), rows[j] + rng.random()
    length = rng.uniform(ACTION_LOW[2], ACTION_HIGH[2])
    theta = rng.uniform(0, ACTION_HIGH[3])
    return np.array([x, y, length, theta])


def drag_looks_safe(sim: RopeSim, u: np.ndarray) -> bool:
    """Cheap pre-check: the drag's straight path stays in view and does not cross the rope.

    Segments within 1.5 grasp radii of the grasp point are ignored (the grasped part moves along).
    """
    c = sim.config
    start = sim.camera.backproject(u[:2], c.rope_radius)[:2]
    end = start + u[2] * np.array([np.cos(u[3]), np.sin(u[3])])
    px = sim.camera.project(np.array([end[0], end[1], c.rope_radius]))
    margin = c.view_margin_px + 1
    if not np.all((px >= margin) & (px <= c.image_size - margin)):
        return False
    line = sim.centreline()[:, :2]
    near, _ = point_segment_distance(start[None], line[:-1], line[1:])
    far = near[0] > 1.5 * c.grasp_radius
    a, b = line[:-1][far], line[1:][far]
    if len(a) == 0:
        return True

    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    d1, d2 = orient(a, b, start[None]), orient(a, b, end[None])
    d3, d4 = orient(start[None], end[None], a), orient(start[None], end[None], b)
    return not bool(np.any((d1 * d2 < 0) & (d3 * d4 < 0)))


def draw_action(
    sim: RopeSim, rng: np.random.Generator, mask: np.ndarray, max_draws: int = 20
) -> np.ndarray:
    """A random action that passes `drag_looks_safe` (the last draw if none does)."""
    u = sample_action(rng, mask, sim.config.p_off_rope)
    for _ in range(max_draws - 1):
        if drag_looks_safe(sim, u):
            break
        u = sample_action(rng, mask, sim.config.p_off_rope)
    return u


def simulate_episode(
    sim: RopeSim, seed: int, index: int, max_restarts: int = 20, max_redraws: int = 3
) -> Episode:
    """Simulate episode `index` of the dataset with this seed (at least one transition)."""
    rng = episode_rng(seed, index)
    c = sim.config
    for _ in range(max_restarts):
        mask = sim.reset(rng)
        masks, cls, states, actions, valid = [mask], [sim.centreline()], [sim.get_state()], [], []
        for _ in range(c.max_episode_actions):
            before = states[-1]
            for _ in range(max_redraws + 1):
                # Execute exactly the float32 action the dataset stores, so that restoring
                # sim_states[i] and executing actions[i] replays the transition bit for bit.
                u = draw_action(sim, rng, mask).astype(np.float32).astype(np.float64)
                result = sim.execute(u)
                kept = result.reason != "unstable" and sim.in_view() and not sim.crossed()
                if kept:
                    break
                sim.set_state(before)
            if not kept:
                break
            mask = sim.observe()
            actions.append(u)
            valid.append(result.valid)
            masks.append(mask)
            cls.append(sim.centreline())
            states.append(sim.get_state())
        if actions:
            actions.append(np.zeros(4))
            valid.append(False)
            return Episode(
                np.stack(masks).astype(np.uint8),
                np.stack(actions).astype(np.float32),
                np.array(valid, dtype=bool),
                np.stack(cls).astype(np.float32),
                np.stack(states),
            )
    raise RuntimeError(f"episode {index}: no transition in {max_restarts} restarts")
