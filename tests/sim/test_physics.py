"""Physics honesty: random ropes, drags that do what they say, misses, rest, exact state."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ropedyn.sim import RopeSim, SimConfig

from .helpers import angle_deg, is_connected8, mask_scores, pixel_of, touches_border, wavy_shape

# (amplitude, phase, tilt) of the laid shapes, and (vertex, l, theta) of the drags tested on them
SHAPES = [(0.8, 0.5, 0.2), (0.5, 2.0, -0.4), (1.0, 4.0, 1.2)]
DRAGS = [(4, 0.08, 0.3), (10, 0.15, 2.0), (15, 0.05, 4.0), (7, 0.12, 5.5)]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reset_gives_a_clean_rope_in_view(sim: RopeSim, seed: int) -> None:
    mask = sim.reset(np.random.default_rng(seed))
    assert mask.sum() > 0 and is_connected8(mask) and not touches_border(mask)
    assert sim.in_view() and not sim.crossed() and not sim.unstable()
    np.testing.assert_array_equal(mask, sim.observe())


def test_reset_is_determined_by_the_generator(sim: RopeSim) -> None:
    sim.reset(np.random.default_rng(5))
    first = sim.get_state()
    sim.reset(np.random.default_rng(6))
    assert not np.array_equal(sim.get_state(), first)
    sim.reset(np.random.default_rng(5))
    np.testing.assert_array_equal(sim.get_state(), first)


def test_set_shape_lays_the_rope_where_asked(sim: RopeSim) -> None:
    shape = wavy_shape(sim, *SHAPES[0])
    sim.set_shape(shape)
    line = sim.centreline()
    # The cable's elastic rest shape is straight: at the default stiffness (bending length
    # about 5 cm, docs/simulator.md) a laid wavy shape springs back by up to about 1.3 cm while
    # it settles, and only towards straight; friction holds the rest.
    assert np.abs(line[:, :2] - shape).max() < 0.015
    assert total_turn(line[:, :2]) <= total_turn(shape) + 1e-6
    assert np.abs(line[:, 2] - sim.config.rope_radius).max() < 5e-4  # lying on the table


def total_turn(vertices: np.ndarray) -> float:
    """Sum of the absolute turning angles of a planar polyline (V, 2), radians."""
    d = np.diff(vertices, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    return float(np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi).sum())


def test_a_softer_rope_keeps_the_laid_shape() -> None:
    soft = RopeSim(SimConfig(bend_stiffness=3e3, twist_stiffness=3e3, joint_damping=2e-5))
    shape = wavy_shape(soft, *SHAPES[0])
    soft.set_shape(shape)
    assert np.abs(soft.centreline()[:, :2] - shape).max() < 1e-3  # well under a mm


@pytest.mark.parametrize("shape", SHAPES)
def test_drag_moves_the_grasped_point_by_l_along_theta(sim: RopeSim, shape) -> None:
    vertices = wavy_shape(sim, *shape)
    for vertex, length, theta in DRAGS:
        sim.set_shape(vertices)
        before = sim.centreline()
        x, y = pixel_of(sim, vertices[vertex])
        result = sim.execute(np.array([x, y, length, theta]))
        assert result.valid and result.reason == "ok", result
        want = length * np.array([np.cos(theta), np.sin(theta)])
        tolerance = 0.3 * length + 0.005
        # The gripper's account of the grasped body, from grasp to release ...
        assert np.linalg.norm(result.displacement - want) <= tolerance
        assert angle_deg(result.displacement, want) <= 20
        # ... and the settled rope's: the vertex nearest the grasp point moved along.
        k = int(np.argmin(np.linalg.norm(before[:, :2] - result.grasp_point[:2], axis=1)))
        moved = sim.centreline()[k, :2] - before[k, :2]
        assert np.linalg.norm(moved - want) <= tolerance, (vertex, length, theta, moved, want)
        assert angle_deg(moved, want) <= 20
        # Far parts of the rope move less than the grasped point.
        assert np.linalg.norm(sim.centreline()[:, :2] - before[:, :2], axis=1).max() <= (
            length + tolerance
        )


def test_short_drag_moves_a_little(sim: RopeSim) -> None:
    vertices = wavy_shape(sim, *SHAPES[1])
    sim.set_shape(vertices)
    x, y = pixel_of(sim, vertices[9])
    result = sim.execute(np.array([x, y, 0.01, 1.0]))
    assert result.valid
    assert np.linalg.norm(result.displacement - 0.01 * np.array([np.cos(1.0), np.sin(1.0)])) <= (
        0.3 * 0.01 + 0.005
    )


def test_missed_grasp_changes_nothing(sim: RopeSim) -> None:
    vertices = wavy_shape(sim, *SHAPES[0])
    sim.set_shape(vertices)
    state, mask = sim.get_state(), sim.observe()
    for x, y in [(1.0, 1.0), (49.0, 2.0), (2.0, 48.0)]:
        body, _, distance = sim.locate_grasp(x, y)
        assert body == -1 and distance > sim.config.grasp_radius
        result = sim.execute(np.array([x, y, 0.1, 1.0]))
        assert not result.valid and result.reason == "missed" and result.grasped_body == -1
        np.testing.assert_array_equal(result.displacement, 0.0)
        assert np.array_equal(sim.get_state(), state)  # bit for bit
        assert np.array_equal(sim.observe(), mask)


def test_rope_is_at_rest_after_an_action(sim: RopeSim) -> None:
    """After execute the rope is at rest: more physics barely moves it.

    Settling stops once every vertex is slower than settle_speed (or at settle_max_time; the
    soft friction of MuJoCo lets a bent rope creep at about a mm/s, so the time limit is
    sometimes what ends it). Either way the frame recorded is a rest state.
    """
    c = sim.config
    vertices = wavy_shape(sim, *SHAPES[2])
    for vertex, length, theta in DRAGS:
        sim.set_shape(vertices)
        x, y = pixel_of(sim, vertices[vertex])
        assert sim.execute(np.array([x, y, length, theta])).valid
        np.testing.assert_array_equal(sim.data.qvel, 0.0)
        rest, mask = sim.centreline(), sim.observe()
        for _ in range(round(0.3 / c.timestep)):  # 0.3 s more physics
            mujoco.mj_step(sim.model, sim.data)
        drift_px = np.abs(sim.camera.project(sim.centreline()) - sim.camera.project(rest)).max()
        assert drift_px < 0.25, f"the rope crept {drift_px:.3f} px in 0.3 s after settling"
        # A sub-pixel drift can still flip a pixel or two on the coverage threshold.
        assert mask_scores(sim.observe(), mask)[1] <= 0.25


def test_state_restore_and_replay_are_exact(sim: RopeSim) -> None:
    sim.reset(np.random.default_rng(3))
    mask0, state0 = sim.observe(), sim.get_state()
    rows, cols = np.nonzero(mask0)
    u = np.array([cols[len(cols) // 3] + 0.5, rows[len(rows) // 3] + 0.5, 0.1, 2.5])
    first = sim.execute(u)
    assert first.reason == "ok"
    state1, mask1 = sim.get_state(), sim.observe()
    assert not np.array_equal(state1, state0)

    sim.set_state(state0)
    assert np.array_equal(sim.get_state(), state0) and np.array_equal(sim.observe(), mask0)
    again = sim.execute(u)
    assert again.reason == first.reason
    np.testing.assert_array_equal(again.displacement, first.displacement)
    assert np.array_equal(sim.get_state(), state1) and np.array_equal(sim.observe(), mask1)

    # A second simulator, as in another process, replays the same state the same way.
    other = RopeSim(sim.config)
    other.set_state(state0)
    other.execute(u)
    assert np.array_equal(other.get_state(), state1)
